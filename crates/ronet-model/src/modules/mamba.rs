//! Mamba-1 block (Gu & Dao 2023; `mamba_ssm` 1.1.1 `Mamba`), used by CAM aggregation (d_model 512,
//! d_state 16, d_conv 4) and COM (d_model 256, d_state 64, d_conv 2), docs/architecture.md §3
//! "Mamba block":
//!
//! `[x, z] = in_proj(u)`; `x = SiLU(causal depthwise conv1d(x))`; `[δ, B, C] = x_proj(x)`;
//! `Δ = softplus(dt_proj(δ))`; `A = −exp(A_log)`; scan `h_t = exp(Δ_t A) ⊙ h_{t−1} + Δ_t B_t x_t`,
//! `y_t = h_t C_t + D ⊙ x_t`; `out_proj(y ⊙ SiLU(z))`.
//!
//! Initialisation as `mamba_ssm`: `A_log = log(1..N)` per channel, `D = 1`, `dt_proj.W ~ U(±R^-½)`,
//! `dt_proj.b = softplus⁻¹(Δ₀)` with Δ₀ log-uniform in [1e-3, 1e-1]; other layers PyTorch defaults.
//! (The authors' COM re-initialises these layers to trunc-normal 0.02 with a zero dt bias, a side
//! effect of a blanket `apply(_init_weights)`; we keep Mamba's own init in both places.)

use burn::module::Param;
use burn::nn::{Linear, LinearConfig};
use burn::prelude::*;
use burn::tensor::Distribution;
use serde::{Deserialize, Serialize};

use super::layers::linear_rows;
use crate::ops::{ScanInput, causal_conv_silu, selective_scan};

/// Mamba sizes; `d_model` comes from where the block sits.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MambaSizes {
    pub d_state: usize,
    pub d_conv: usize,
    pub expand: usize,
}

/// Sizes of one Mamba block.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MambaConfig {
    pub d_model: usize,
    pub d_state: usize,
    pub d_conv: usize,
    pub expand: usize,
}

impl MambaConfig {
    pub fn new(d_model: usize, sizes: MambaSizes) -> MambaConfig {
        MambaConfig {
            d_model,
            d_state: sizes.d_state,
            d_conv: sizes.d_conv,
            expand: sizes.expand,
        }
    }

    /// E = expand · d_model.
    pub fn d_inner(&self) -> usize {
        self.expand * self.d_model
    }

    /// R = ceil(d_model / 16).
    pub fn dt_rank(&self) -> usize {
        self.d_model.div_ceil(16)
    }

    pub fn init(&self, device: &Device) -> Mamba {
        let (d, e, n, r, k) = (
            self.d_model,
            self.d_inner(),
            self.d_state,
            self.dt_rank(),
            self.d_conv,
        );
        let bound = 1.0 / (k as f64).sqrt(); // PyTorch Conv1d default for fan_in = k (depthwise)
        let conv_weight = Tensor::random([k, e], Distribution::Uniform(-bound, bound), device);
        let conv_bias = Tensor::random([e], Distribution::Uniform(-bound, bound), device);
        let mut dt_proj = LinearConfig::new(r, e).init(device);
        let dt_bound = (r as f64).powf(-0.5);
        dt_proj.weight = Param::from_tensor(Tensor::random(
            [r, e],
            Distribution::Uniform(-dt_bound, dt_bound),
            device,
        ));
        // Δ₀ = exp(U(ln 1e-3, ln 1e-1)), bias = Δ₀ + ln(1 − exp(−Δ₀)) = softplus⁻¹(Δ₀).
        let dt0 = Tensor::<1>::random(
            [e],
            Distribution::Uniform(1e-3f64.ln(), 1e-1f64.ln()),
            device,
        )
        .exp()
        .clamp_min(1e-4);
        let inv_softplus = dt0.clone() + (-(dt0.neg().exp()) + 1.0).log();
        dt_proj.bias = Some(Param::from_tensor(inv_softplus));
        let a_log = Tensor::<1, Int>::arange(1..n as i64 + 1, device)
            .float()
            .log()
            .unsqueeze_dim::<2>(0)
            .repeat_dim(0, e); // [E, N]
        Mamba {
            in_proj: LinearConfig::new(d, 2 * e).with_bias(false).init(device),
            conv_weight: Param::from_tensor(conv_weight),
            conv_bias: Param::from_tensor(conv_bias),
            x_proj: LinearConfig::new(e, r + 2 * n)
                .with_bias(false)
                .init(device),
            dt_proj,
            a_log: Param::from_tensor(a_log),
            d_skip: Param::from_tensor(Tensor::ones([e], device)),
            out_proj: LinearConfig::new(e, d).with_bias(false).init(device),
        }
    }
}

#[derive(Module, Debug)]
pub struct Mamba {
    pub(crate) in_proj: Linear,
    /// Depthwise causal convolution, `[d_conv, E]` (tap 0 = oldest).
    conv_weight: Param<Tensor<2>>,
    conv_bias: Param<Tensor<1>>,
    x_proj: Linear,
    dt_proj: Linear,
    a_log: Param<Tensor<2>>,
    d_skip: Param<Tensor<1>>,
    out_proj: Linear,
}

impl Mamba {
    /// # Shapes
    /// - `u`: `[S, L, D]` (S sequences of L steps) → `[S, L, D]`
    pub fn forward(&self, u: Tensor<3>) -> Tensor<3> {
        let (x, z) = self.in_projection(u);
        self.forward_projected(x, z)
    }

    /// `in_proj` as its two halves `(x, z)`, each `[..., E]` and contiguous (narrowing one
    /// `[..., 2E]` output instead leaves strided views that every later pass reads slowly).
    pub fn in_projection<const D: usize>(&self, u: Tensor<D>) -> (Tensor<D>, Tensor<D>) {
        let mut dims = u.dims();
        let d_in = dims[D - 1];
        let rows = u.shape().num_elements() / d_in.max(1);
        let weight = self.in_proj.weight.val(); // [D, 2E]
        let e = weight.dims()[1] / 2;
        let u: Tensor<2> = u.reshape([rows, d_in]);
        dims[D - 1] = e;
        let x = u
            .clone()
            .matmul(weight.clone().narrow(1, 0, e))
            .reshape(dims);
        let z = u.matmul(weight.narrow(1, e, e)).reshape(dims);
        (x, z)
    }

    /// The block after [`Self::in_projection`], for callers that computed it more cheaply.
    ///
    /// # Shapes
    /// - `x`, `z`: `[S, L, E]` → `[S, L, D]`
    pub fn forward_projected(&self, x: Tensor<3>, z: Tensor<3>) -> Tensor<3> {
        let [s, l, e] = x.dims();
        let n = self.a_log.dims()[1]; // d_state
        let r = self.dt_proj.weight.dims()[0]; // dt_rank
        let x = causal_conv_silu(x, self.conv_weight.val(), self.conv_bias.val()); // [S, L, E]
        let proj = linear_rows(&self.x_proj, x.clone()); // [S, L, R + 2N]
        let dt = proj.clone().narrow(2, 0, r);
        let b = proj.clone().narrow(2, r, n);
        let c = proj.narrow(2, r + n, n);
        // dt_proj without its bias: the bias and the softplus are fused into the scan.
        let delta = dt
            .reshape([s * l, r])
            .matmul(self.dt_proj.weight.val())
            .reshape([s, l, e]);
        let delta_bias = self
            .dt_proj
            .bias
            .as_ref()
            .expect("dt_proj has a bias")
            .val();
        let a = self.a_log.val().exp().neg(); // [E, N]
        let d = self.d_skip.val();
        let y = selective_scan(ScanInput {
            u: x,
            delta,
            delta_bias,
            a,
            b,
            c,
            d,
            z,
        }); // [S, L, E]
        let out = linear_rows(&self.out_proj, y);
        debug_assert_eq!(out.dims()[..2], [s, l]);
        out
    }
}
