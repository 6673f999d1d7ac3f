//! What training optimizes, the [`Trainee`] (the network and the loss's two learnable weights,
//! which stay out of the network and of its inference checkpoints), and its optimizer steps, as
//! both training loops take them:
//!
//! * `clip-window` (ronet's): one step per batch of clips, the loss of every pair of the clips
//!   together, gradients through each clip's window (the trainer calls
//!   [`CaoRonet::forward_clips`], then [`optimizer_step`]);
//! * `authors` ([`authors_clip_steps`], `clip_util_odm.train_one_epoch_seq` of the authors' code):
//!   for each position j of the clips in turn, pair j of every clip with the clips' earlier
//!   states as constants (the history detached), its loss, backward and one step: L steps per
//!   batch, no gradient across the window.
//!
//! [`named_values`] and [`named_gradients`] give the parameters and their gradients by path (the
//! network's paths, and `loss_weights.w_t` / `loss_weights.w_q`), for
//! `import::to_authors` to write in the authors' names and layouts (`ronet-model
//! train-step`, the training parity tests).

use std::collections::BTreeMap;

use burn::module::ParamId;
use burn::optim::{GradientsParams, ModuleOptimizer};
use burn::prelude::*;
use burn::store::ModuleSnapshot;

use crate::batch::PairBatch;
use crate::config::Compat;
use crate::loss::{LossParts, LossWeights, NamedLossWeights, PoseTargets, TranslationNorm};
use crate::network::{CaoRonet, Window};
use crate::npy::Array;

/// The network and the learnable loss weights: what the optimizer steps and a run's `last/`
/// holds. An inference checkpoint is the network alone.
#[derive(Module, Debug)]
pub struct Trainee {
    pub network: CaoRonet,
    pub loss_weights: LossWeights,
}

impl Trainee {
    /// `network` with the loss weights at their initial values (on `device`).
    pub fn new(network: CaoRonet, device: &Device) -> Trainee {
        Trainee {
            network,
            loss_weights: LossWeights::new(device),
        }
    }

    /// The learnable loss log-variances `(w_t, w_q)` as numbers.
    pub fn loss_weight_values(&self) -> (f32, f32) {
        let w = &self.loss_weights;
        (
            w.w_t.val().into_scalar::<f32>(),
            w.w_q.val().into_scalar::<f32>(),
        )
    }

    /// Every tensor by the path the import map and older checkpoints give it: the network's own
    /// paths, and `loss_weights.w_t` / `loss_weights.w_q`.
    pub(crate) fn snapshots(&self) -> Vec<burn::store::burn_pack::Tensor> {
        let named = NamedLossWeights {
            loss_weights: self.loss_weights.clone(),
        };
        let mut all = self.network.collect(None, None, false);
        all.extend(named.collect(None, None, false));
        all
    }
}

/// The loss of one step and its two terms (the translation term as configured: the authors'
/// `loss_x`, their `loss_q` the rotation term).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepLoss {
    pub total: f32,
    pub translation: f32,
    pub rotation: f32,
}

impl StepLoss {
    /// The mean of several steps' losses (what the trainer records of the authors' loop).
    pub fn mean(losses: &[StepLoss]) -> StepLoss {
        let n = losses.len().max(1) as f32;
        let mean = |f: fn(&StepLoss) -> f32| losses.iter().map(f).sum::<f32>() / n;
        StepLoss {
            total: mean(|s| s.total),
            translation: mean(|s| s.translation),
            rotation: mean(|s| s.rotation),
        }
    }

    pub fn of(parts: &LossParts) -> StepLoss {
        StepLoss {
            total: parts.total.clone().into_scalar(),
            translation: parts.translation.clone().into_scalar(),
            rotation: parts.rotation.clone().into_scalar(),
        }
    }
}

/// A step whose loss is not a finite number; nothing was applied.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[error("the loss of step {step} of the clip is {loss}")]
pub struct NonFiniteStep {
    /// 0-based position in the clip.
    pub step: usize,
    pub loss: f32,
}

/// The gradients of `parts.total` by parameter, with the network's shared parameters tied
/// ([`tie_shared`]).
pub fn gradients(trainee: &Trainee, parts: &LossParts) -> GradientsParams {
    let mut grads = GradientsParams::from_grads(parts.total.backward(), trainee);
    tie_shared(&trainee.network, &mut grads);
    grads
}

/// One optimizer step on `parts.total` at `lr`.
pub fn optimizer_step(
    trainee: Trainee,
    optim: &mut ModuleOptimizer,
    lr: f64,
    parts: &LossParts,
) -> Trainee {
    let grads = gradients(&trainee, parts);
    optim.step(lr, trainee, grads)
}

/// The authors' code has one CAM `alph` for both scales, which the import turns into the β of
/// each registration (β = 1 − alph): with `compat = "authors-code"` both β get the sum of their
/// gradients, so that they stay one parameter through training (they start equal).
pub fn tie_shared(model: &CaoRonet, grads: &mut GradientsParams) {
    if model.config().compat != Compat::AuthorsCode {
        return;
    }
    let ids = [
        model.registration_dense.beta_id(),
        model.registration_large.as_ref().and_then(|r| r.beta_id()),
    ];
    let [Some(dense), Some(large)] = ids else {
        return;
    };
    if let (Some(a), Some(b)) = (grads.get::<1>(dense), grads.get::<1>(large)) {
        let sum = a + b;
        grads.register(dense, sum.clone());
        grads.register(large, sum);
    }
}

/// The authors' loop on a batch of clips of `clip_len` pairs (clip-major: pair j of clip i is
/// row `i·clip_len + j`): `clip_len` optimizer steps at `lr`, step j on pair j of every clip.
/// Each clip's window starts empty at pair 0, as at every clip start. Returns the network after
/// the last step and each step's loss; a non-finite loss stops the clip before its step.
pub fn authors_clip_steps(
    mut trainee: Trainee,
    optim: &mut ModuleOptimizer,
    lr: f64,
    batch: &PairBatch,
    targets: &PoseTargets,
    clip_len: usize,
    norm: TranslationNorm,
) -> Result<(Trainee, Vec<StepLoss>), NonFiniteStep> {
    let rows = batch.len();
    assert!(
        clip_len > 0 && rows.is_multiple_of(clip_len),
        "{rows} pairs are not clips of {clip_len}"
    );
    let clips = rows / clip_len;
    let mut window = Window::default();
    let mut losses = Vec::with_capacity(clip_len);
    for j in 0..clip_len {
        let at: Vec<usize> = (0..clips).map(|i| i * clip_len + j).collect();
        let pairs = batch.select(&at);
        let model = &trainee.network;
        let encoding = model.encode_pairs(&pairs);
        let refined = model.advance_window(&mut window, encoding.state);
        let output = model.predict(encoding.pooled, refined);
        let parts = trainee
            .loss_weights
            .loss(&output, &targets.select(&at), norm);
        let loss = StepLoss::of(&parts);
        if !loss.total.is_finite() {
            return Err(NonFiniteStep {
                step: j,
                loss: loss.total,
            });
        }
        trainee = optimizer_step(trainee, optim, lr, &parts);
        window.detach();
        losses.push(loss);
    }
    Ok((trainee, losses))
}

/// Every parameter and running statistic of `trainee` by path: shape and values.
pub fn named_values(trainee: &Trainee) -> BTreeMap<String, Array> {
    trainee
        .snapshots()
        .into_iter()
        .map(|t| {
            let bytes = t.to_bytes().expect("a module's tensor has bytes");
            let values = bytes
                .chunks_exact(4)
                .map(|b| f32::from_ne_bytes([b[0], b[1], b[2], b[3]]))
                .collect();
            let array = Array {
                shape: t.shape.to_vec(),
                values,
            };
            (t.name, array)
        })
        .collect()
}

/// The gradient of each parameter of `trainee` that has one in `grads`, by path.
pub fn named_gradients(trainee: &Trainee, grads: &GradientsParams) -> BTreeMap<String, Array> {
    let mut out = BTreeMap::new();
    for t in trainee.snapshots() {
        let Some(id) = t.param_id.map(ParamId::from) else {
            continue;
        };
        let values = match t.shape.len() {
            1 => grads.get::<1>(id).map(values_of),
            2 => grads.get::<2>(id).map(values_of),
            3 => grads.get::<3>(id).map(values_of),
            4 => grads.get::<4>(id).map(values_of),
            rank => panic!("{}: a parameter of rank {rank}", t.name),
        };
        if let Some(values) = values {
            let shape = t.shape.to_vec();
            out.insert(t.name, Array { shape, values });
        }
    }
    out
}

fn values_of<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data()
        .convert::<f32>()
        .try_into_vec::<f32>()
        .expect("float tensor")
}
