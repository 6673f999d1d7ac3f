//! Model summary: trainable parameters per module and estimated FLOPs per frame pair (batch 1).
//!
//! FLOPs count matrix products at 2 per multiply-add, like `torch.utils.flop_counter` in
//! docs/architecture.md §3 (element-wise ops, the scan, sorting and FPS are not counted), with COM
//! on a full window of L states. `nominal` is the network as written (the authors' count: 71 GFLOP
//! for `paper`); `executed` is what ronet computes after factorising the first layer of every
//! per-neighbour MLP and the aggregation's `LN + in_proj` to once per point (same function).

use std::fmt;

use burn::module::{Module, ModuleVisitor, Param, ParamId};
use burn::prelude::Tensor;

use crate::config::{ClipWindowMode, MambaSizes, ModelConfig, SetAbstractionConfig};
use crate::modules::mamba::MambaConfig;
use crate::network::CaoRonet;

#[derive(Debug, Clone, PartialEq)]
pub struct SummaryRow {
    pub module: &'static str,
    pub parameters: usize,
    pub nominal_flops: f64,
    pub executed_flops: f64,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Summary {
    pub preset: String,
    pub rows: Vec<SummaryRow>,
}

fn opt<M: Module>(module: &Option<M>) -> usize {
    module.as_ref().map(count_trainable).unwrap_or(0)
}

impl Summary {
    pub fn of(model: &CaoRonet) -> Summary {
        let c = model.config();
        let f = Flops::new(c);
        let row = |module, parameters, (nominal_flops, executed_flops): (f64, f64)| SummaryRow {
            module,
            parameters,
            nominal_flops,
            executed_flops,
        };
        let rows = vec![
            row("backbone", count_trainable(&model.backbone), f.backbone()),
            row(
                "local completion (LCM)",
                opt(&model.completion),
                f.completion(),
            ),
            row(
                "registration (CAM)",
                count_trainable(&model.registration_dense) + opt(&model.registration_large),
                f.registration(),
            ),
            row(
                "aggregation (CAM)",
                opt(&model.aggregation_dense) + opt(&model.aggregation_large),
                f.aggregation(),
            ),
            row("propagation", opt(&model.propagation), f.propagation()),
            row(
                "clip-window optimizer (COM)",
                count_trainable(&model.clip_window),
                f.clip_window(),
            ),
            row("pose heads", count_trainable(&model.head), f.head()),
        ];
        Summary {
            preset: c.preset.clone(),
            rows,
        }
    }

    pub fn parameters(&self) -> usize {
        self.rows.iter().map(|r| r.parameters).sum()
    }

    pub fn nominal_flops(&self) -> f64 {
        self.rows.iter().map(|r| r.nominal_flops).sum()
    }

    pub fn executed_flops(&self) -> f64 {
        self.rows.iter().map(|r| r.executed_flops).sum()
    }
}

impl fmt::Display for Summary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "model `{}`: parameters and FLOPs per frame pair (batch 1)",
            self.preset
        )?;
        writeln!(
            f,
            "| module | parameters | nominal GFLOP | executed GFLOP |"
        )?;
        writeln!(f, "|---|---:|---:|---:|")?;
        for r in &self.rows {
            writeln!(
                f,
                "| {} | {} | {:.3} | {:.3} |",
                r.module,
                r.parameters,
                r.nominal_flops / 1e9,
                r.executed_flops / 1e9
            )?;
        }
        writeln!(
            f,
            "| **total** | **{}** | **{:.2}** | **{:.2}** |",
            self.parameters(),
            self.nominal_flops() / 1e9,
            self.executed_flops() / 1e9
        )
    }
}

/// Analytic FLOP counts, `(nominal, executed)` per module.
struct Flops<'a> {
    c: &'a ModelConfig,
}

/// 2 · rows · Σ (in · out) over a chain of widths.
fn chain(rows: f64, input: usize, widths: &[usize]) -> f64 {
    let mut d_in = input;
    let mut macs = 0.0;
    for &w in widths {
        macs += (d_in * w) as f64;
        d_in = w;
    }
    2.0 * rows * macs
}

impl Flops<'_> {
    fn new(c: &ModelConfig) -> Flops<'_> {
        Flops { c }
    }

    /// A set abstraction over `points` points with `f` input features.
    fn set_abstraction(sa: &SetAbstractionConfig, points: usize, f: usize) -> (f64, f64) {
        let (mut nominal, mut executed) = (0.0, 0.0);
        let p = points as f64;
        for scale in &sa.scales {
            let rows = p * scale.k as f64;
            let first = sa.group_mlp[0];
            let rest = chain(rows, first, &sa.group_mlp[1..]);
            let point = chain(p, *sa.group_mlp.last().unwrap(), &sa.point_mlp);
            nominal += chain(rows, 3 + f, &[first]) + rest + point;
            executed += chain(p, 3 + f, &[first]) + chain(p, 3, &[first]) + rest + point;
        }
        (nominal, executed)
    }

    fn backbone(&self) -> (f64, f64) {
        let (n, e) =
            Self::set_abstraction(&self.c.backbone, self.c.num_points, self.c.features.len());
        (2.0 * n, 2.0 * e) // both frames
    }

    fn completion(&self) -> (f64, f64) {
        let lcm = &self.c.completion;
        if !lcm.enabled {
            return (0.0, 0.0);
        }
        let (m, c) = (lcm.anchors as f64, self.c.local_channels());
        let mlp = if lcm.feature_mlp {
            chain(m, c, &[c, c])
        } else {
            0.0
        };
        let attention = 2.0 * chain(m, c, &[c]) + 2.0 * m * m * (c + 3) as f64;
        let both = 2.0 * (mlp + attention);
        (both, both)
    }

    fn scales(&self) -> Vec<usize> {
        let mut s = vec![self.c.dense_points()];
        if self.c.large_scale_points > 0 {
            s.push(self.c.large_scale_points);
        }
        s
    }

    fn registration(&self) -> (f64, f64) {
        let reg = &self.c.registration;
        let q = self.c.frame_channels() + 3;
        let d_e = reg.out_channels();
        let (mut nominal, mut executed) = (0.0, 0.0);
        for points in self.scales() {
            let rows = (points * reg.k) as f64;
            let h = [reg.weight_hidden, reg.weight_hidden, d_e];
            let nets = chain(rows, 3, &h)
                + if reg.feature_matching {
                    chain(rows, 1, &h)
                } else {
                    0.0
                };
            let rest = chain(rows, reg.mlp[0], &reg.mlp[1..]) + nets;
            nominal += chain(rows, 3 * q, &[reg.mlp[0]]) + rest;
            executed += 4.0 * chain(points as f64, q, &[reg.mlp[0]]) + rest; // W_a, W_b, 2× W_c
        }
        (nominal, executed)
    }

    /// One Mamba over `tokens` tokens, split into `(in_proj, everything else)`.
    fn mamba(d: usize, sizes: MambaSizes, tokens: f64) -> (f64, f64) {
        let m = MambaConfig::new(d, sizes);
        let (e, n, r) = (m.d_inner(), m.d_state, m.dt_rank());
        let in_proj = chain(tokens, d, &[2 * e]);
        let rest = chain(tokens, e, &[r + 2 * n])
            + chain(tokens, r, &[e])
            + chain(tokens, e, &[d])
            + 2.0 * tokens * (e * m.d_conv) as f64;
        (in_proj, rest)
    }

    fn aggregation(&self) -> (f64, f64) {
        let agg = &self.c.aggregation;
        if !agg.enabled {
            return (0.0, 0.0);
        }
        let d = self.c.registration.out_channels();
        let (mut nominal, mut executed) = (0.0, 0.0);
        for points in self.scales() {
            let tokens = (points * 3 * agg.k) as f64;
            let (in_proj, rest) = Self::mamba(d, agg.mamba, tokens);
            let (in_proj_points, _) = Self::mamba(d, agg.mamba, points as f64);
            let mlp = chain(points as f64, 2 * d, &[d]);
            nominal += in_proj + rest + mlp;
            executed += in_proj_points + rest + mlp;
        }
        (nominal, executed)
    }

    fn propagation(&self) -> (f64, f64) {
        let prop = &self.c.propagation;
        if !prop.enabled {
            return (0.0, 0.0);
        }
        let f = self.c.frame_channels() + self.c.registration.out_channels();
        Self::set_abstraction(&prop.set_abstraction, self.c.matched_points(), f)
    }

    fn clip_window(&self) -> (f64, f64) {
        let com = &self.c.clip_window;
        let d = self.c.state_channels();
        let t = com.length as f64;
        let ffn = chain(t, d, &[d * com.ffn_ratio, d]);
        let per_block = match com.mode {
            ClipWindowMode::Off => 0.0,
            ClipWindowMode::Unidirectional | ClipWindowMode::Bidirectional => {
                let (a, b) = Self::mamba(d, com.mamba, t);
                let directions = if com.mode == ClipWindowMode::Bidirectional {
                    2.0
                } else {
                    1.0
                };
                directions * (a + b) + ffn
            }
            ClipWindowMode::CrossAttention => {
                chain(1.0, d, &[d]) * 2.0
                    + 2.0 * chain(t, d, &[d])
                    + 4.0 * t * d as f64
                    + chain(1.0, d, &[d * com.ffn_ratio, d])
            }
        };
        let total = per_block * com.blocks as f64;
        (total, total)
    }

    fn head(&self) -> (f64, f64) {
        let d = 2 * self.c.state_channels();
        let widths = |out| {
            self.c
                .head
                .hidden
                .iter()
                .copied()
                .chain([out])
                .collect::<Vec<_>>()
        };
        let f = chain(1.0, d, &widths(4)) + chain(1.0, d, &widths(3));
        (f, f)
    }
}

/// One trainable parameter: its module path (`registration_dense.mlp.linears.0.weight`), id and size.
#[derive(Debug, Clone, PartialEq)]
pub struct ParamInfo {
    pub path: String,
    pub id: ParamId,
    pub elements: usize,
}

/// Every trainable parameter of a module (BatchNorm running statistics excluded, unlike Burn's
/// `num_params`).
pub fn trainable_parameters<M: Module>(module: &M) -> Vec<ParamInfo> {
    let mut visitor = Trainable::default();
    module.visit(&mut visitor);
    visitor.params
}

/// Number of trainable parameters of a module.
pub fn count_trainable<M: Module>(module: &M) -> usize {
    trainable_parameters(module)
        .iter()
        .map(|p| p.elements)
        .sum()
}

#[derive(Default)]
struct Trainable {
    path: Vec<String>,
    params: Vec<ParamInfo>,
}

impl ModuleVisitor for Trainable {
    fn enter_module(&mut self, name: &str, _container: &str) {
        self.path.push(name.to_string());
    }

    fn exit_module(&mut self, _name: &str, _container: &str) {
        self.path.pop();
    }

    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        if self
            .path
            .last()
            .is_some_and(|name| name.starts_with("running_"))
        {
            return;
        }
        self.params.push(ParamInfo {
            path: self.path.join("."),
            id: param.id,
            elements: param.lazy_shape().num_elements(),
        });
    }
}
