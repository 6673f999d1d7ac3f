//! Small building blocks shared by the modules: channel-last BatchNorm, the PointNet shared MLP
//! (linear without bias + BatchNorm + ReLU, OFFICIAL_CODE_NOTES §2.1), and plain MLPs with
//! LeakyReLU(0.1) (CAM and heads) or ReLU (weight nets).

use burn::module::{Param, RunningState};
use burn::nn::{Linear, LinearConfig};
use burn::prelude::*;
use burn::tensor::activation::{leaky_relu, relu};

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

/// BatchNorm over the last axis of a channel-last tensor `[..., C]` (PyTorch defaults: ε 1e-5,
/// momentum 0.1). Batch statistics on autodiff devices (training), running statistics otherwise.
#[derive(Module, Debug)]
pub struct ChannelNorm {
    gamma: Param<Tensor<1>>,
    beta: Param<Tensor<1>>,
    running_mean: RunningState<Tensor<1>>,
    running_var: RunningState<Tensor<1>>,
}

const NORM_EPS: f64 = 1e-5;
const NORM_MOMENTUM: f64 = 0.1;

impl ChannelNorm {
    pub fn new(channels: usize, device: &Device) -> ChannelNorm {
        ChannelNorm {
            gamma: Param::from_tensor(Tensor::ones([channels], device)),
            beta: Param::from_tensor(Tensor::zeros([channels], device)),
            running_mean: RunningState::new(Tensor::zeros([channels], device)),
            running_var: RunningState::new(Tensor::ones([channels], device)),
        }
    }

    /// # Shapes
    /// - `x`: `[..., C]` → same shape
    pub fn forward<const D: usize>(&self, x: Tensor<D>) -> Tensor<D> {
        let dims = x.dims();
        let channels = dims[D - 1];
        let rows = x.shape().num_elements() / channels;
        let flat: Tensor<2> = x.reshape([rows, channels]);
        let (mean, var) = if flat.device().is_autodiff() {
            let mean = flat.clone().mean_dim(0); // [1, C]
            let var = (flat.clone() - mean.clone()).powi_scalar(2).mean_dim(0);
            self.update_running(&mean, &var, rows);
            (mean, var)
        } else {
            let device = flat.device();
            let mean = self
                .running_mean
                .value()
                .to_device(&device)
                .unsqueeze_dim(0);
            let var = self.running_var.value().to_device(&device).unsqueeze_dim(0);
            (mean, var)
        };
        let scale = self.gamma.val().unsqueeze_dim(0) / (var + NORM_EPS).sqrt();
        let out = (flat - mean) * scale + self.beta.val().unsqueeze_dim(0);
        out.reshape(dims)
    }

    fn update_running(&self, mean: &Tensor<2>, var: &Tensor<2>, rows: usize) {
        let device = mean.device();
        let unbiased = rows as f64 / (rows.max(2) - 1) as f64;
        let mean = mean.clone().detach().squeeze_dim::<1>(0);
        let var = var.clone().detach().squeeze_dim::<1>(0) * unbiased;
        let old_mean = self.running_mean.value_sync().to_device(&device);
        let old_var = self.running_var.value_sync().to_device(&device);
        self.running_mean
            .update((old_mean * (1.0 - NORM_MOMENTUM) + mean * NORM_MOMENTUM).detach());
        self.running_var
            .update((old_var * (1.0 - NORM_MOMENTUM) + var * NORM_MOMENTUM).detach());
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
    pub fn new(input: usize, widths: &[usize], device: &Device) -> PointMlp {
        let mut linears = Vec::new();
        let mut norms = Vec::new();
        let mut d_in = input;
        for &w in widths {
            linears.push(LinearConfig::new(d_in, w).with_bias(false).init(device));
            norms.push(ChannelNorm::new(w, device));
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
            x = relu(norm.forward(linear_rows(linear, x)));
        }
        x
    }

    /// Norm + ReLU of the first layer applied to an already computed first linear output, then
    /// the remaining layers (for factorised first layers).
    pub fn finish_first<const D: usize>(&self, first_linear_out: Tensor<D>) -> Tensor<D> {
        let x = relu(self.norms[0].forward(first_linear_out));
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
            leaky_relu(x, 0.1)
        } else {
            relu(x)
        }
    }
}
