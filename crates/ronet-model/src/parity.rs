//! Parity against the authors' model: a fixture made with their unmodified code (seeded weights,
//! fixed inputs, the inputs and outputs of its main submodules, the outputs of one pair and of a
//! 5-pair clip with history; its layout is in docs/authors-code.md) and the ronet network imported
//! from the same weights. Each submodule runs on the fixture's own inputs, so a difference shows
//! where it arises instead of everywhere after it.
//!
//! The authors' tensors are channel-first `[B, C, points]` where ronet's are `[B, points, C]`.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use burn::prelude::*;

use crate::batch::PairBatch;
use crate::import::{ImportError, import_pytorch};
use crate::network::{CaoRonet, PairEncoding};
use crate::npy::{Array, NpyError};
use crate::pose::PoseOutput;

#[derive(Debug, thiserror::Error)]
pub enum ParityError {
    #[error(transparent)]
    Npy(#[from] NpyError),
    #[error(transparent)]
    Import(#[from] ImportError),
    #[error("{path}: {message}")]
    Fixture { path: PathBuf, message: String },
}

/// The fixture directory, with the manifest's `same_as` aliases resolved.
#[derive(Debug)]
pub struct Fixture {
    dir: PathBuf,
    /// `acts_a/x.npy` → the file holding the identical array.
    aliases: HashMap<String, String>,
}

impl Fixture {
    pub fn open(dir: &Path) -> Result<Fixture, ParityError> {
        let manifest = dir.join("activations_manifest.tsv");
        let text = std::fs::read_to_string(&manifest).map_err(|e| ParityError::Fixture {
            path: manifest.clone(),
            message: e.to_string(),
        })?;
        let mut aliases = HashMap::new();
        for line in text.lines().skip(1) {
            let cols: Vec<&str> = line.split('\t').collect();
            let (Some(file), Some(status)) = (cols.first(), cols.last()) else {
                continue;
            };
            if let Some(target) = status.strip_prefix("same_as:") {
                aliases.insert(file.to_string(), target.to_string());
            }
        }
        Ok(Fixture {
            dir: dir.into(),
            aliases,
        })
    }

    pub fn weights(&self) -> PathBuf {
        self.dir.join("weights.pth")
    }

    /// An array by its name in the fixture (`pc1`, `acts_a/encoder.call0.out0`).
    pub fn array(&self, name: &str) -> Result<Array, ParityError> {
        let mut file = format!("{name}.npy");
        while let Some(target) = self.aliases.get(&file) {
            file = target.clone();
        }
        Ok(Array::read(&self.dir.join(file))?)
    }

    fn tensor<const D: usize>(
        &self,
        name: &str,
        device: &Device,
    ) -> Result<Tensor<D>, ParityError> {
        let array = self.array(name)?;
        if array.shape.len() != D {
            return Err(ParityError::Fixture {
                path: self.dir.join(format!("{name}.npy")),
                message: format!("shape {:?}, expected {D} axes", array.shape),
            });
        }
        Ok(array.tensor(device))
    }

    /// A channel-first `[B, C, P]` array as ronet's `[B, P, C]`.
    fn points(&self, name: &str, device: &Device) -> Result<Tensor<3>, ParityError> {
        Ok(self.tensor::<3>(name, device)?.swap_dims(1, 2))
    }
}

/// One compared tensor.
#[derive(Debug, Clone)]
pub struct Comparison {
    /// Which output (the authors' module name and ronet's, or the network's output).
    pub name: String,
    pub max_abs_diff: f32,
    /// Max |value| of the authors' tensor.
    pub max_abs_reference: f32,
}

impl Comparison {
    /// `ronet` against `reference` (same shape).
    pub fn of<const D: usize>(name: &str, ronet: Tensor<D>, reference: Tensor<D>) -> Comparison {
        assert_eq!(ronet.dims(), reference.dims(), "{name}: shapes differ");
        let values = |t: Tensor<D>| {
            t.into_data()
                .convert::<f32>()
                .try_into_vec::<f32>()
                .expect("floats")
        };
        let (ours, theirs) = (values(ronet), values(reference));
        let max_abs_diff = ours
            .iter()
            .zip(&theirs)
            .map(|(a, b)| {
                if a.is_finite() {
                    (a - b).abs()
                } else {
                    f32::INFINITY
                }
            })
            .fold(0.0, f32::max);
        let max_abs_reference = theirs.iter().map(|v| v.abs()).fold(0.0, f32::max);
        Comparison {
            name: name.into(),
            max_abs_diff,
            max_abs_reference,
        }
    }

    /// The difference relative to the reference's largest value.
    pub fn relative(&self) -> f32 {
        self.max_abs_diff / self.max_abs_reference.max(f32::MIN_POSITIVE)
    }

    /// Whether [`Self::relative`] is at most `tolerance` (never for a non-finite difference).
    pub fn within(&self, tolerance: f32) -> bool {
        self.relative() <= tolerance
    }
}

/// The fixture's weights imported into ronet on `device`.
pub fn import_fixture(fixture: &Fixture, device: &Device) -> Result<CaoRonet, ParityError> {
    Ok(import_pytorch(&fixture.weights(), device)?.network)
}

/// Every submodule of the single pair (case a), each on the fixture's inputs, then the network's
/// outputs for the pair and for each of the 5 pairs of the clip with history.
pub fn compare(
    model: &CaoRonet,
    fixture: &Fixture,
    device: &Device,
) -> Result<Vec<Comparison>, ParityError> {
    let mut out = Vec::new();
    let pair = [
        (
            fixture.points("pc1", device)?,
            fixture.points("ft1", device)?,
        ),
        (
            fixture.points("pc2", device)?,
            fixture.points("ft2", device)?,
        ),
    ];
    compare_frame_modules(model, fixture, device, &pair, &mut out)?;
    compare_cam(model, fixture, device, &mut out)?;
    compare_propagation_and_heads(model, fixture, device, &mut out)?;
    compare_clip_window(model, fixture, device, &mut out)?;
    compare_outputs(model, fixture, device, pair, &mut out)?;
    Ok(out)
}

/// The backbone and LCM of each frame.
fn compare_frame_modules(
    model: &CaoRonet,
    f: &Fixture,
    device: &Device,
    pair: &[(Tensor<3>, Tensor<3>); 2],
    out: &mut Vec<Comparison>,
) -> Result<(), ParityError> {
    let [(pc1, ft1), (pc2, ft2)] = pair;
    for (call, xyz, ft) in [(0, pc1, ft1), (1, pc2, ft2)] {
        let ours = model.backbone.forward(xyz.clone(), ft.clone());
        let theirs = f.points(&format!("acts_a/mse_layer.call{call}.out0"), device)?;
        out.push(Comparison::of(
            &format!("backbone (mse_layer call {call})"),
            ours,
            theirs,
        ));
    }

    if let Some(lcm) = &model.completion {
        for (call, xyz) in [(0, pc1), (1, pc2)] {
            let features = f.tensor::<3>(&format!("acts_a/encoder.call{call}.in0"), device)?;
            let n = features.dims()[1];
            let (new_xyz, new_f) = lcm.forward(xyz.clone(), features);
            let m = new_f.dims()[1] - n;
            let prefix = format!("acts_a/encoder.call{call}");
            out.push(Comparison::of(
                &format!("LCM features (encoder call {call} out0)"),
                new_f.narrow(1, n, m),
                f.tensor::<3>(&format!("{prefix}.out0"), device)?,
            ));
            out.push(Comparison::of(
                &format!("LCM points (encoder call {call} out1)"),
                new_xyz.narrow(1, n, m),
                f.tensor::<3>(&format!("{prefix}.out1"), device)?,
            ));
        }
    }

    Ok(())
}

/// CAM at both scales: registration and aggregation.
fn compare_cam(
    model: &CaoRonet,
    f: &Fixture,
    device: &Device,
    out: &mut Vec<Comparison>,
) -> Result<(), ParityError> {
    let input = |k: usize| f.points(&format!("acts_a/fc_layer.call0.in{k}"), device);
    let scales = [
        (&model.registration_dense, &model.aggregation_dense, 0),
        (
            model
                .registration_large
                .as_ref()
                .expect("authors' network has the large scale"),
            &model.aggregation_large,
            4,
        ),
    ];
    let mut cam = Vec::new();
    for (registration, aggregation, first) in scales {
        let (xyz1, xyz2) = (input(first)?, input(first + 1)?);
        let (f1, f2) = (input(first + 2)?, input(first + 3)?);
        let e = registration.forward(xyz1.clone(), f1, xyz2, f2);
        cam.push(match aggregation {
            Some(agg) => agg.forward(xyz1, e),
            None => e,
        });
    }
    out.push(Comparison::of(
        "CAM: registration + aggregation, Q then R (fc_layer)",
        Tensor::cat(cam, 1),
        f.points("acts_a/fc_layer.call0.out0", device)?,
    ));

    Ok(())
}

/// The propagation and the heads, each on the fixture's inputs.
fn compare_propagation_and_heads(
    model: &CaoRonet,
    f: &Fixture,
    device: &Device,
    out: &mut Vec<Comparison>,
) -> Result<(), ParityError> {
    if let Some(prop) = &model.propagation {
        let xyz = f.points("acts_a/mse_layer2.call0.in0", device)?;
        let features = f.points("acts_a/mse_layer2.call0.in1", device)?;
        let c = features.dims()[2];
        let frame = model.config().frame_channels();
        let ours = prop.forward(
            xyz,
            features.clone().narrow(2, 0, frame),
            features.narrow(2, frame, c - frame),
        );
        out.push(Comparison::of(
            "propagation (mse_layer2)",
            ours,
            f.points("acts_a/mse_layer2.call0.out0", device)?,
        ));
    }

    let head_in = f.tensor::<3>("acts_a/mp_q.0.call0.in0", device)?;
    let width = head_in.dims()[2];
    let head_in: Tensor<2> = head_in.reshape([1, width]);
    let (q, t) = model.head.forward(head_in);
    out.push(Comparison::of(
        "heads: q (mp_q, normalized)",
        q,
        f.tensor::<2>("out_a.odm_q", device)?,
    ));
    out.push(Comparison::of(
        "heads: t (mp_t)",
        t,
        f.tensor::<2>("out_a.odm_t", device)?,
    ));

    Ok(())
}

/// COM on the fixture's windows of 2 to 5 states.
fn compare_clip_window(
    model: &CaoRonet,
    f: &Fixture,
    device: &Device,
    out: &mut Vec<Comparison>,
) -> Result<(), ParityError> {
    for j in 1..5 {
        let window = f.tensor::<3>(&format!("acts_clip/call{j}/attn.0.call0.in0"), device)?;
        let theirs = f.tensor::<3>(&format!("acts_clip/call{j}/attn.4.call0.out0"), device)?;
        let d = theirs.dims()[2];
        // The code's window is newest-first and reads row 0; ronet's is chronological and reads
        // the last row (the bidirectional blocks commute with the flip).
        let ours = model.clip_window.forward(window.flip([1]));
        out.push(Comparison::of(
            &format!("COM, window of {} (attn.0..4, clip call {j})", j + 1),
            ours,
            theirs.narrow(1, 0, 1).reshape([1, d]),
        ));
    }

    Ok(())
}

/// The whole network: the pair, and the clip with history.
fn compare_outputs(
    model: &CaoRonet,
    f: &Fixture,
    device: &Device,
    pair: [(Tensor<3>, Tensor<3>); 2],
    out: &mut Vec<Comparison>,
) -> Result<(), ParityError> {
    let [(pc1, ft1), (pc2, ft2)] = pair;
    let ones = |b: usize, n: usize| Tensor::<2>::ones([b, n], device);
    let n = pc1.dims()[1];
    let pair = PairBatch {
        source_xyz: pc1,
        source_features: ft1,
        target_xyz: pc2,
        target_features: ft2,
        source_valid: ones(1, n),
    };
    let output = model.forward_clips(&pair, 1);
    out.push(Comparison::of(
        "pair: odm_q",
        output.rotation,
        f.tensor::<2>("out_a.odm_q", device)?,
    ));
    out.push(Comparison::of(
        "pair: odm_t",
        output.translation,
        f.tensor::<2>("out_a.odm_t", device)?,
    ));

    let clip = clip_batch(f, device)?;
    let pairs = clip.len();
    let output = clip_forward(model, &clip);
    for j in 0..pairs {
        out.push(Comparison::of(
            &format!("clip call {j}: odm_q"),
            output.rotation.clone().narrow(0, j, 1),
            f.tensor::<2>(&format!("clip/call{j}.odm_q"), device)?,
        ));
        out.push(Comparison::of(
            &format!("clip call {j}: odm_t"),
            output.translation.clone().narrow(0, j, 1),
            f.tensor::<2>(&format!("clip/call{j}.odm_t"), device)?,
        ));
    }
    Ok(())
}

/// [`CaoRonet::forward_clips`] on the fixture's clip with its pairs encoded one at a time, as the
/// authors' code runs them: batched, the `paper` network's aggregation tokens of 5 pairs are one
/// 157 MB tensor, past the 128 MiB a buffer may have on Mesa's software Vulkan (the CI's wgpu
/// stage). `only_the_batch_size_differs` (tests/parity.rs) checks that the batched clip is the same.
pub fn clip_forward(model: &CaoRonet, clip: &PairBatch) -> PoseOutput {
    let pairs = clip.len();
    let encodings = (0..pairs)
        .map(|j| model.encode_pairs(&clip.narrow(j, 1)))
        .collect();
    model.clip_poses(PairEncoding::cat(encodings), pairs)
}

/// The fixture's clip: frames 0..5 as the 5 pairs of one clip.
pub fn clip_batch(f: &Fixture, device: &Device) -> Result<PairBatch, ParityError> {
    let frames_pc = f.points("clip/frames_pc", device)?;
    let frames_ft = f.points("clip/frames_ft", device)?;
    let [frames, n, _] = frames_pc.dims();
    let pairs = frames - 1;
    Ok(PairBatch {
        source_xyz: frames_pc.clone().narrow(0, 0, pairs),
        source_features: frames_ft.clone().narrow(0, 0, pairs),
        target_xyz: frames_pc.narrow(0, 1, pairs),
        target_features: frames_ft.narrow(0, 1, pairs),
        source_valid: Tensor::ones([pairs, n], device),
    })
}

/// How much one of the code's behaviours moves the outputs.
#[derive(Debug, Clone)]
pub struct Effect {
    /// Which behaviour was switched to ronet's (or "all of them").
    pub name: String,
    /// Max |Δ| over the 5 clip pairs (pair 0 is the single pair) of the quaternion's components.
    pub rotation: f32,
    /// The same for the translation, in metres.
    pub translation: f32,
}

/// Each [`CodeQuirks`](crate::config::CodeQuirks) switch of `model` turned to ronet's alone,
/// then all of them: the change of the clip's outputs.
pub fn quirk_effects(
    model: &CaoRonet,
    fixture: &Fixture,
    device: &Device,
) -> Result<Vec<Effect>, ParityError> {
    let clip = clip_batch(fixture, device)?;
    let base = clip_forward(model, &clip);
    let max_diff = |a: Tensor<2>, b: Tensor<2>| (a - b).abs().max().into_scalar::<f32>();
    let mut variants = Vec::new();
    let quirks = model.quirks();
    let count = {
        let mut q = quirks;
        q.switches().len()
    };
    for i in 0..count {
        let mut q = quirks;
        let (name, switch) = q.switches().into_iter().nth(i).expect("a switch");
        *switch = false;
        variants.push((name.to_string(), q));
    }
    variants.push((
        "all of them (ronet's network, same weights)".into(),
        Default::default(),
    ));
    let mut effects = Vec::new();
    for (name, q) in variants {
        let out = clip_forward(&model.clone().with_quirks(q), &clip);
        effects.push(Effect {
            name,
            rotation: max_diff(out.rotation, base.rotation.clone()),
            translation: max_diff(out.translation, base.translation.clone()),
        });
    }
    Ok(effects)
}

/// [`quirk_effects`] as a Markdown table.
pub fn effects_table(effects: &[Effect]) -> String {
    let mut s = String::from(
        "| switched to ronet's | max abs change of q | max abs change of t (m) |\n|---|---:|---:|\n",
    );
    for e in effects {
        s.push_str(&format!(
            "| {} | {:.2e} | {:.2e} |\n",
            e.name, e.rotation, e.translation
        ));
    }
    s
}

/// The comparisons as a Markdown table.
pub fn table(comparisons: &[Comparison]) -> String {
    let mut s = String::from(
        "| output | max abs diff | max abs value | relative |\n|---|---:|---:|---:|\n",
    );
    for c in comparisons {
        s.push_str(&format!(
            "| {} | {:.2e} | {:.3e} | {:.2e} |\n",
            c.name,
            c.max_abs_diff,
            c.max_abs_reference,
            c.relative()
        ));
    }
    s
}
