//! Network behaviour: shapes per preset, gradients reach every parameter, determinism, the tiny
//! preset overfitting one clip, and every ablation switch.

mod common;

use std::sync::{Mutex, MutexGuard};

use burn::module::{Module, ModuleVisitor, Param};
use burn::optim::{AdamConfig, GradientsParams};
use burn::prelude::*;
use ronet_model::config::{ClipWindowMode, FeatureScaling, NormKind, WindowKind};
use ronet_model::loss::{LossWeights, PoseTargets, TranslationNorm};
use ronet_model::{CaoRonet, ModelConfig, PairBatch};

use common::floats;

fn batch(
    config: &ModelConfig,
    pairs: usize,
    seed: u64,
    device: &Device,
) -> (PairBatch, PoseTargets) {
    let (frames, targets) = common::sequence(config, pairs, seed);
    let batch =
        PairBatch::from_frames(frames.windows(2).map(|w| (&w[0], &w[1])), config, device).unwrap();
    (batch, PoseTargets::from_poses(&targets, device))
}

/// Seeding a device and drawing the initial parameters must not interleave with another test's
/// draws (the flex RNG is shared by the whole process): every test that builds a model holds this.
static DEVICE_RNG: Mutex<()> = Mutex::new(());

fn rng_lock() -> MutexGuard<'static, ()> {
    DEVICE_RNG
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner())
}

#[test]
fn output_shapes_for_each_preset_and_batch_size() {
    let _rng = rng_lock();
    let device = Device::flex();
    for (preset, sizes) in [
        ("tiny", vec![1, 4]),
        ("small", vec![1, 3]),
        ("paper", vec![1, 2]),
    ] {
        let config = ModelConfig::preset(preset).unwrap();
        let model = config.init(&device);
        for b in sizes {
            let (input, _) = batch(&config, b, 1, &device);
            let encoding = model.encode_pairs(&input);
            assert_eq!(
                encoding.state.dims(),
                [b, config.state_channels()],
                "{preset} B={b}"
            );
            let out = model.forward_clips(&input, 1);
            assert_eq!(out.rotation.dims(), [b, 4], "{preset} B={b}");
            assert_eq!(out.translation.dims(), [b, 3], "{preset} B={b}");
            let norms: Vec<f32> = floats(out.rotation.powi_scalar(2).sum_dim(1));
            assert!(
                norms.iter().all(|n| (n - 1.0).abs() < 1e-4),
                "{preset}: unit quaternions"
            );
        }
    }
}

/// Checks every trainable parameter's gradient.
struct GradientCheck<'a> {
    grads: &'a GradientsParams,
    path: Vec<String>,
    problems: Vec<String>,
    checked: usize,
}

impl ModuleVisitor for GradientCheck<'_> {
    fn enter_module(&mut self, name: &str, _: &str) {
        self.path.push(name.into());
    }
    fn exit_module(&mut self, _: &str, _: &str) {
        self.path.pop();
    }
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        let path = self.path.join(".");
        if self.path.last().is_some_and(|n| n.starts_with("running_")) {
            return;
        }
        self.checked += 1;
        match self.grads.get::<D>(param.id) {
            None => self.problems.push(format!("{path}: no gradient")),
            Some(g) => {
                let values = floats(g);
                if values.iter().any(|v| !v.is_finite()) {
                    self.problems.push(format!("{path}: non-finite gradient"));
                } else if values.iter().all(|&v| v == 0.0) {
                    self.problems.push(format!("{path}: gradient is all zero"));
                }
            }
        }
    }
}

/// The gradient problems of every trainable parameter of `model` under `loss`, and how many
/// parameter tensors were checked.
fn gradient_problems(model: &CaoRonet, loss: Tensor<1>) -> (Vec<String>, usize) {
    let grads = GradientsParams::from_grads(loss.backward(), model);
    let mut check = GradientCheck {
        grads: &grads,
        path: Vec::new(),
        problems: Vec::new(),
        checked: 0,
    };
    model.visit(&mut check);
    (check.problems, check.checked)
}

#[test]
fn every_parameter_of_tiny_gets_a_finite_non_zero_gradient() {
    let _rng = rng_lock();
    let device = Device::flex().autodiff();
    device.seed(5);
    let config = ModelConfig::tiny();
    let model = config.init(&device);
    let (input, targets) = batch(&config, 5, 2, &device);
    let out = model.forward_clips(&input, 5);
    let loss = LossWeights::new(&device)
        .loss(&out, &targets, TranslationNorm::L2)
        .total;
    let (problems, checked) = gradient_problems(&model, loss);
    eprintln!("{checked} trainable parameter tensors checked");
    assert!(checked > 50, "only {checked} parameters visited");
    assert!(problems.is_empty(), "{problems:#?}");
}

/// Frames with fewer points than N are padded with whole-point duplicates (ronet_data::preprocess):
/// neighbours at distance 0 and identical neighbourhoods must not make a gradient NaN (sqrt at 0).
#[test]
fn padded_frames_give_finite_gradients() {
    let _rng = rng_lock();
    let device = Device::flex().autodiff();
    device.seed(5);
    let config = ModelConfig::tiny();
    let model = config.init(&device);
    let (mut frames, targets) = common::sequence(&config, 5, 2);
    let f = config.features.len();
    for (k, frame) in frames.iter_mut().enumerate() {
        // Frame k keeps 3 + k distinct points (as FPS padding does: cycling through them).
        let distinct = 3 + k;
        for i in distinct..frame.positions.len() {
            frame.positions[i] = frame.positions[i % distinct];
            for c in 0..f {
                frame.features[i * f + c] = frame.features[(i % distinct) * f + c];
            }
        }
        frame.valid_points = distinct;
    }
    let input = PairBatch::from_frames(frames.windows(2).map(|w| (&w[0], &w[1])), &config, &device)
        .unwrap();
    let targets = PoseTargets::from_poses(&targets, &device);
    let out = model.forward_clips(&input, 5);
    let loss = LossWeights::new(&device)
        .loss(&out, &targets, TranslationNorm::L2)
        .total;
    let (problems, _) = gradient_problems(&model, loss);
    let non_finite: Vec<_> = problems
        .iter()
        .filter(|p| p.contains("non-finite"))
        .collect();
    assert!(non_finite.is_empty(), "{non_finite:#?}");
}

#[test]
fn same_seed_gives_identical_outputs() {
    let _rng = rng_lock();
    let run = |seed: u64| {
        let device = Device::flex();
        device.seed(seed);
        let config = ModelConfig::tiny();
        let model = config.init(&device);
        let (input, _) = batch(&config, 5, 3, &device);
        let out = model.forward_clips(&input, 5);
        (floats(out.rotation), floats(out.translation))
    };
    assert_eq!(run(11), run(11));
    assert_ne!(run(11), run(12));
}

#[test]
fn a_residual_rotation_head_starts_at_the_identity() {
    let _rng = rng_lock();
    let device = Device::flex();
    device.seed(4);
    let mut config = ModelConfig::tiny();
    config.head.rotation_residual_scale = 0.01;
    let model = config.init(&device);
    let (input, _) = batch(&config, 5, 2, &device);
    let out = model.forward_clips(&input, 5);
    let q = floats(out.rotation);
    assert!(!q.is_empty());
    for row in q.chunks(4) {
        assert_eq!(row, [1.0, 0.0, 0.0, 0.0]);
    }
    // The translation head is not affected.
    assert!(floats(out.translation).iter().any(|&t| t != 0.0));
}

#[test]
fn a_residual_rotation_head_learns() {
    let _rng = rng_lock();
    let device = Device::flex().autodiff();
    device.seed(4);
    let mut config = ModelConfig::tiny();
    config.head.rotation_residual_scale = 0.01;
    let mut model = config.init(&device);
    let (input, targets) = batch(&config, 5, 2, &device);
    let out = model.forward_clips(&input, 5);
    let loss = LossWeights::new(&device)
        .loss(&out, &targets, TranslationNorm::L2)
        .total;
    let grads = GradientsParams::from_grads(loss.backward(), &model);
    model = AdamConfig::new().init().step(1e-3, model, grads);
    let q = floats(model.forward_clips(&input, 5).rotation);
    assert!(
        q.chunks(4).all(|row| row != [1.0, 0.0, 0.0, 0.0]),
        "one step left the rotation at the identity"
    );
}

#[test]
fn tiny_overfits_one_clip() {
    let _rng = rng_lock();
    let device = Device::flex().autodiff();
    device.seed(1);
    let config = ModelConfig::tiny();
    let mut model: CaoRonet = config.init(&device);
    let (input, targets) = batch(&config, 5, 4, &device);
    let mut optim = AdamConfig::new().init();
    let error = |model: &CaoRonet| {
        let out = model.forward_clips(&input, 5);
        let parts = LossWeights::new(&device).loss(&out, &targets, TranslationNorm::L2);
        (
            parts.total,
            parts.translation.into_scalar::<f32>() + parts.rotation.into_scalar::<f32>(),
        )
    };
    let (_, first) = error(&model);
    let mut last = first;
    for _ in 0..300 {
        let (loss, err) = error(&model);
        last = err;
        let grads = GradientsParams::from_grads(loss.backward(), &model);
        model = optim.step(3e-3, model, grads);
    }
    eprintln!("tiny overfit: translation + rotation error {first:.4} → {last:.4} in 300 steps");
    assert!(
        last < first / 10.0,
        "translation + rotation error {first} → {last}"
    );
}

#[test]
fn every_ablation_switch_builds_and_runs() {
    let _rng = rng_lock();
    let device = Device::flex().autodiff();
    type Switch = (&'static str, fn(&mut ModelConfig));
    let switches: [Switch; 11] = [
        ("GroupNorm", |c| c.norm = NormKind::Group),
        ("LayerNorm", |c| c.norm = NormKind::Layer),
        ("LCM off", |c| c.completion.enabled = false),
        ("LCM as in the code", |c| c.completion.feature_mlp = false),
        ("hierarchy off", |c| c.large_scale_points = 0),
        ("feature matching off", |c| {
            c.registration.feature_matching = false
        }),
        ("aggregation off", |c| c.aggregation.enabled = false),
        ("propagation off", |c| c.propagation.enabled = false),
        ("COM off", |c| c.clip_window.mode = ClipWindowMode::Off),
        ("COM uni-directional", |c| {
            c.clip_window.mode = ClipWindowMode::Unidirectional
        }),
        ("COM cross-attention, sliding window", |c| {
            c.clip_window.mode = ClipWindowMode::CrossAttention;
            c.clip_window.window = WindowKind::Sliding;
        }),
    ];
    for (name, switch) in switches {
        let mut config = ModelConfig::tiny();
        switch(&mut config);
        config.validate().unwrap();
        let model = config.init(&device);
        let (input, targets) = batch(&config, 5, 6, &device);
        let out = model.forward_clips(&input, 5);
        assert_eq!(out.translation.dims(), [5, 3], "{name}");
        let loss = LossWeights::new(&device)
            .loss(&out, &targets, TranslationNorm::L1)
            .total;
        let value = loss.clone().into_scalar::<f32>();
        assert!(value.is_finite(), "{name}: loss {value}");
        let _ = loss.backward();
    }
}

/// In training mode a BatchNorm's output for a pair depends on the rest of the batch; a per-frame
/// GroupNorm's and a per-point LayerNorm's do not.
#[test]
fn only_batch_norm_mixes_the_pairs_of_a_batch() {
    let _rng = rng_lock();
    let device = Device::flex().autodiff();
    for (norm, mixes) in [
        (NormKind::Batch, true),
        (NormKind::Group, false),
        (NormKind::Layer, false),
    ] {
        let mut config = ModelConfig::tiny();
        config.norm = norm;
        device.seed(3);
        let model = config.init(&device);
        let (frames, _) = common::sequence(&config, 4, 11);
        let (other, _) = common::sequence(&config, 4, 12);
        let first_pair = |mates: &[ronet_data::SampledFrame]| {
            let pairs = std::iter::once((&frames[0], &frames[1]))
                .chain(mates.windows(2).map(|w| (&w[0], &w[1])));
            let batch = PairBatch::from_frames(pairs, &config, &device).unwrap();
            floats(model.forward_clips(&batch, 1).translation.narrow(0, 0, 1))
        };
        let (a, b) = (first_pair(&frames[1..]), first_pair(&other));
        let differs = a.iter().zip(&b).any(|(x, y)| (x - y).abs() > 1e-5);
        assert_eq!(differs, mixes, "{norm:?}: {a:?} vs {b:?}");
    }
}

/// `feature_scaling` is `(f − shift) / scale` in front of the network: the same as an unscaled
/// network fed the scaled features.
#[test]
fn feature_scaling_scales_the_inputs() {
    let _rng = rng_lock();
    let device = Device::flex();
    let mut config = ModelConfig::tiny();
    let plain = config.init(&device);
    let scaling = [(0.5f32, 2.0f32), (-10.0, 4.0)];
    config.feature_scaling = Some(
        scaling
            .iter()
            .map(|&(shift, scale)| FeatureScaling { shift, scale })
            .collect(),
    );
    config.validate().unwrap();
    // The same weights with the scaling in the config, as a checkpoint carries it.
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("model.bpk");
    ronet_model::checkpoint::save(&plain, &path).unwrap();
    std::fs::write(dir.path().join("model.toml"), config.to_toml()).unwrap();
    let scaled = ronet_model::checkpoint::load(&path, &device).unwrap();
    assert_eq!(scaled.config(), &config);
    let (frames, _) = common::sequence(&config, 3, 21);
    let mut by_hand = frames.clone();
    for frame in &mut by_hand {
        for row in frame.features.chunks_exact_mut(2) {
            for (v, &(shift, scale)) in row.iter_mut().zip(&scaling) {
                *v = (*v - shift) / scale;
            }
        }
    }
    let run = |model: &CaoRonet, frames: &[ronet_data::SampledFrame]| {
        let batch =
            PairBatch::from_frames(frames.windows(2).map(|w| (&w[0], &w[1])), &config, &device)
                .unwrap();
        floats(model.forward_clips(&batch, 1).translation)
    };
    let (a, b) = (run(&scaled, &frames), run(&plain, &by_hand));
    for (x, y) in a.iter().zip(&b) {
        assert!((x - y).abs() <= 1e-5 * (1.0 + y.abs()), "{a:?} vs {b:?}");
    }
    let mut bad = config.clone();
    bad.feature_scaling = Some(vec![FeatureScaling {
        shift: 0.0,
        scale: 1.0,
    }]);
    assert!(
        bad.validate()
            .unwrap_err()
            .to_string()
            .contains("feature_scaling")
    );
}
