//! Small building blocks shared by the modules: channel-last BatchNorm (or a per-frame GroupNorm
//! or per-point LayerNorm), the PointNet shared MLP (linear without bias + norm + ReLU, as the
//! authors' 1×1 convolutions), and plain MLPs with LeakyReLU(0.1) (CAM and heads) or ReLU (weight
//! nets).

use burn::module::{Param, RunningState};
use burn::nn::{Linear, LinearConfig};
use burn::prelude::*;
use burn::tensor::activation::relu;

use crate::choices::NormKind;
use crate::ops;

/// `linear` on the last axis of any-rank `x`, run as one 2-D matmul (Burn's `Linear` on a rank-4
/// input runs a batched matmul per leading index, ~2.5× slower on Flex).
pub fn linear_rows<const D: usize>(linear: &Linear, x: Tensor<D>) -> Tensor<D> {
    let mut dims = x.dims();
    let d_in = dims[D - 1];
    let rows = x.shape().num_elements() / d_in.max(1);
    let out: Tensor<2> = linear.forward(x.reshape([rows, d_in]));
    dims[D - 1] = out.dims()[1];
    out.reshape(dims)
}

/// The normalization of a [`PointMlp`] layer over the last axis of a channel-last tensor `[..., C]`
/// ([`NormKind`]): BatchNorm (PyTorch defaults: ε 1e-5, momentum 0.1; batch statistics on autodiff
/// devices, i.e. in training, running statistics otherwise), or a per-frame GroupNorm or a
/// per-point LayerNorm, which compute the same statistics in training and inference and never mix
/// the frames of a batch (axis 0 indexes frames everywhere a `PointMlp` runs).
#[derive(Module, Debug)]
pub struct ChannelNorm {
    gamma: Param<Tensor<1>>,
    beta: Param<Tensor<1>>,
    /// Running mean and variance (BatchNorm only; the names of the checkpoints before the other
    /// norms existed).
    running_mean: Option<RunningState<Tensor<1>>>,
    running_var: Option<RunningState<Tensor<1>>>,
    #[module(skip)]
    kind: NormKind,
    /// Channel groups of the GroupNorm (1 for the others).
    groups: usize,
}

const NORM_EPS: f64 = 1e-5;
const NORM_MOMENTUM: f64 = 0.1;
/// A GroupNorm uses the largest of these that divides its channels.
const GROUP_COUNTS: [usize; 4] = [8, 4, 2, 1];

impl ChannelNorm {
    pub fn new(channels: usize, kind: NormKind, device: &Device) -> ChannelNorm {
        let batch = kind == NormKind::Batch;
        let groups = match kind {
            NormKind::Group => GROUP_COUNTS
                .into_iter()
                .find(|g| channels.is_multiple_of(*g))
                .unwrap_or(1),
            _ => 1,
        };
        ChannelNorm {
            gamma: Param::from_tensor(Tensor::ones([channels], device)),
            beta: Param::from_tensor(Tensor::zeros([channels], device)),
            running_mean: batch.then(|| RunningState::new(Tensor::zeros([channels], device))),
            running_var: batch.then(|| RunningState::new(Tensor::ones([channels], device))),
            kind,
            groups,
        }
    }

    /// # Shapes
    /// - `x`: `[..., C]` → same shape
    pub fn forward<const D: usize>(&self, x: Tensor<D>) -> Tensor<D> {
        let dims = x.dims();
        let channels = dims[D - 1];
        let rows = x.shape().num_elements() / channels;
        let flat: Tensor<2> = x.reshape([rows, channels]);
        let gamma = self.gamma.val().unsqueeze_dim(0);
        let beta = self.beta.val().unsqueeze_dim(0);
        let out = match self.kind {
            NormKind::Batch => {
                let (mean, var) = self.batch_statistics(&flat, rows);
                (flat - mean) * (gamma / (var + NORM_EPS).sqrt()) + beta
            }
            NormKind::Group => self.standardise(flat, dims[0]) * gamma + beta,
            // A LayerNorm is a GroupNorm with one group over each row alone.
            NormKind::Layer => self.standardise(flat, rows) * gamma + beta,
        };
        out.reshape(dims)
    }

    /// `relu(self.forward(x))`; in training, a BatchNorm on Flex runs as one op
    /// ([`ops::batch_norm_rows`]: two passes each way instead of a dozen).
    pub fn forward_relu<const D: usize>(&self, x: Tensor<D>) -> Tensor<D> {
        let device = x.device();
        let fused =
            self.kind == NormKind::Batch && device.is_autodiff() && ops::fuses_layer_ops(&device);
        if !fused {
            return relu(self.forward(x));
        }
        let dims = x.dims();
        let channels = dims[D - 1];
        let rows = x.shape().num_elements() / channels;
        let (out, mean, var) = ops::batch_norm_rows(
            x.reshape([rows, channels]),
            self.gamma.val(),
            self.beta.val(),
            true,
        );
        self.update_running(mean, var, rows);
        out.reshape(dims)
    }

    /// Mean and variance `[1, C]`: of the batch (updating the running ones) in training, the
    /// running ones otherwise.
    fn batch_statistics(&self, flat: &Tensor<2>, rows: usize) -> (Tensor<2>, Tensor<2>) {
        let device = flat.device();
        if device.is_autodiff() {
            let mean = flat.clone().mean_dim(0); // [1, C]
            let var = (flat.clone() - mean.clone()).powi_scalar(2).mean_dim(0);
            self.update_running(
                mean.clone().squeeze_dim(0),
                var.clone().squeeze_dim(0),
                rows,
            );
            (mean, var)
        } else {
            let (running_mean, running_var) = self.running();
            let mean = running_mean.value().to_device(&device).unsqueeze_dim(0);
            let var = running_var.value().to_device(&device).unsqueeze_dim(0);
            (mean, var)
        }
    }

    fn running(&self) -> (&RunningState<Tensor<1>>, &RunningState<Tensor<1>>) {
        self.running_mean
            .as_ref()
            .zip(self.running_var.as_ref())
            .expect("a BatchNorm is built with running statistics")
    }

    /// Moves the running statistics towards the batch mean and (biased) variance `[C]` of `rows`
    /// rows, PyTorch's way: momentum 0.1, the variance made unbiased. Every update must come from
    /// the same thread: Burn's `RunningState` keeps one value per thread and averages them
    /// (`backend::setup_threads` keeps the binaries' training steps on the main thread).
    fn update_running(&self, mean: Tensor<1>, var: Tensor<1>, rows: usize) {
        let (running_mean, running_var) = self.running();
        let unbiased = rows as f64 / (rows.max(2) - 1) as f64;
        let update = |state: &RunningState<Tensor<1>>, batch: Tensor<1>, factor: f64| {
            let batch = batch.detach() * factor;
            let old = state.value_sync().to_device(&batch.device());
            state.update((old * (1.0 - NORM_MOMENTUM) + batch * NORM_MOMENTUM).detach());
        };
        update(running_mean, mean, 1.0);
        update(running_var, var, unbiased);
    }

    /// The rows `[R, C]` cut into `units` equal runs of rows (frames, or single points), each run
    /// standardised per group of channels.
    fn standardise(&self, flat: Tensor<2>, units: usize) -> Tensor<2> {
        let [rows, channels] = flat.dims();
        let g = self.groups;
        let grouped: Tensor<4> = flat.reshape([units, rows / units.max(1), g, channels / g]);
        let mean = grouped.clone().mean_dim(3).mean_dim(1); // [U, 1, G, 1]
        let centred = grouped - mean;
        let var = centred.clone().powi_scalar(2).mean_dim(3).mean_dim(1);
        (centred / (var + NORM_EPS).sqrt()).reshape([rows, channels])
    }
}

/// Shared MLP of PointNet: per layer linear (no bias) → [`ChannelNorm`] → ReLU, on the last axis.
#[derive(Module, Debug)]
pub struct PointMlp {
    pub(crate) linears: Vec<Linear>,
    norms: Vec<ChannelNorm>,
}

impl PointMlp {
    /// `input` channels, then one layer per entry of `widths`.
    pub fn new(input: usize, widths: &[usize], norm: NormKind, device: &Device) -> PointMlp {
        let mut linears = Vec::new();
        let mut norms = Vec::new();
        let mut d_in = input;
        for &w in widths {
            linears.push(LinearConfig::new(d_in, w).with_bias(false).init(device));
            norms.push(ChannelNorm::new(w, norm, device));
            d_in = w;
        }
        PointMlp { linears, norms }
    }

    pub fn out_channels(&self) -> usize {
        self.linears.last().map(|l| l.weight.dims()[1]).unwrap_or(0)
    }

    /// # Shapes
    /// - `x`: `[..., C_in]` → `[..., widths.last()]`
    pub fn forward<const D: usize>(&self, x: Tensor<D>) -> Tensor<D> {
        self.forward_from(0, x)
    }

    /// Layers from `first` on; layer `first - 1`'s linear output is `x` (see [`Self::finish_first`]).
    pub fn forward_from<const D: usize>(&self, first: usize, mut x: Tensor<D>) -> Tensor<D> {
        for (linear, norm) in self.linears.iter().zip(&self.norms).skip(first) {
            x = norm.forward_relu(linear_rows(linear, x));
        }
        x
    }

    /// Norm + ReLU of the first layer applied to an already computed first linear output, then
    /// the remaining layers (for factorised first layers).
    pub fn finish_first<const D: usize>(&self, first_linear_out: Tensor<D>) -> Tensor<D> {
        let x = self.norms[0].forward_relu(first_linear_out);
        self.forward_from(1, x)
    }
}

/// Activation of a [`Mlp`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Activation {
    Relu,
    LeakyRelu,
}

/// Linear layers with bias and an activation after each (optionally not after the last).
#[derive(Module, Debug)]
pub struct Mlp {
    pub(crate) linears: Vec<Linear>,
    leaky: bool,
    activate_last: bool,
}

impl Mlp {
    pub fn new(
        input: usize,
        widths: &[usize],
        activation: Activation,
        activate_last: bool,
        device: &Device,
    ) -> Mlp {
        let mut d_in = input;
        let linears = widths
            .iter()
            .map(|&w| {
                let l = LinearConfig::new(d_in, w).init(device);
                d_in = w;
                l
            })
            .collect();
        Mlp {
            linears,
            leaky: activation == Activation::LeakyRelu,
            activate_last,
        }
    }

    /// # Shapes
    /// - `x`: `[..., C_in]` → `[..., widths.last()]`
    pub fn forward<const D: usize>(&self, x: Tensor<D>) -> Tensor<D> {
        self.forward_from(0, x)
    }

    /// Layers from `first` on (the output of layer `first - 1`, activation not yet applied, is `x`
    /// when `first > 0`).
    pub fn forward_from<const D: usize>(&self, first: usize, mut x: Tensor<D>) -> Tensor<D> {
        let last = self.linears.len().saturating_sub(1);
        if first > 0 {
            x = self.activate(x);
        }
        for (i, linear) in self.linears.iter().enumerate().skip(first) {
            x = linear_rows(linear, x);
            if i < last || self.activate_last {
                x = self.activate(x);
            }
        }
        x
    }

    fn activate<const D: usize>(&self, x: Tensor<D>) -> Tensor<D> {
        if self.leaky {
            ops::leaky_relu(x, 0.1)
        } else {
            relu(x)
        }
    }
}
