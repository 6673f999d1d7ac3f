//! Pose heads (docs/architecture.md §3.10): `[mean over points of the propagation output; ĝ_t]` →
//! hidden layers (LeakyReLU 0.1) → a unit quaternion (w, x, y, z) and a translation.

use burn::nn::{Initializer, LinearConfig};
use burn::prelude::*;
use serde::{Deserialize, Serialize};

use super::layers::{Activation, Mlp};

/// Pose heads (docs/architecture.md §3.10).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PoseHeadConfig {
    /// Hidden widths shared by the quaternion and the translation head.
    pub hidden: Vec<usize>,
    /// `0` (the paper and the authors' code): `q = normalize(raw)`. `s > 0` (ours, off in every
    /// preset): `q = normalize((1 + raw_w, s·raw_x, s·raw_y, s·raw_z))`, a rotation that starts at the
    /// identity (the quaternion layer is initialised to zero) and whose axis part moves `s` times
    /// finer per optimizer step; absent = 0.
    #[serde(default)]
    pub rotation_residual_scale: f64,
}

/// The code's normalization: `q / (sqrt(Σq² + 1e-10) + 1e-10)`.
const QUAT_EPS: f64 = 1e-10;

#[derive(Module, Debug)]
pub struct PoseHead {
    rotation: Mlp,
    translation: Mlp,
    /// See [`PoseHeadConfig::rotation_residual_scale`].
    #[module(skip)]
    residual_scale: f64,
}

impl PoseHeadConfig {
    pub fn init(&self, input: usize, device: &Device) -> PoseHead {
        let widths = |out: usize| self.hidden.iter().copied().chain([out]).collect::<Vec<_>>();
        let mut rotation = Mlp::new(input, &widths(4), Activation::LeakyRelu, false, device);
        if self.rotation_residual_scale > 0.0 {
            // The residual starts at zero: the untrained head predicts the identity, not a random
            // rotation of about a degree that the first steps would have to unlearn.
            let last = rotation
                .linears
                .last_mut()
                .expect("the head has an output layer");
            let [d_in, d_out] = last.weight.dims();
            *last = LinearConfig::new(d_in, d_out)
                .with_initializer(Initializer::Zeros)
                .init(device);
        }
        PoseHead {
            rotation,
            translation: Mlp::new(input, &widths(3), Activation::LeakyRelu, false, device),
            residual_scale: self.rotation_residual_scale,
        }
    }
}

impl PoseHead {
    /// # Shapes
    /// - `x`: `[B, 2 D_s]` → (`q [B, 4]` unit, w x y z; `t [B, 3]` in metres)
    pub fn forward(&self, x: Tensor<2>) -> (Tensor<2>, Tensor<2>) {
        let expected = self.rotation.linears[0].weight.dims()[0];
        assert_eq!(
            x.dims()[1],
            expected,
            "pose head input must be [B, {expected}]"
        );
        let mut q = self.rotation.forward(x.clone());
        if self.residual_scale > 0.0 {
            let s = self.residual_scale as f32;
            let device = q.device();
            let scale = Tensor::<1>::from_floats([1.0, s, s, s], &device).unsqueeze_dim(0);
            let identity = Tensor::<1>::from_floats([1.0, 0.0, 0.0, 0.0], &device).unsqueeze_dim(0);
            q = q * scale + identity;
        }
        let norm = (q.clone().powi_scalar(2).sum_dim(1) + QUAT_EPS).sqrt() + QUAT_EPS;
        (q / norm, self.translation.forward(x))
    }
}
