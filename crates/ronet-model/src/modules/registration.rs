//! CAM resilience registration (paper §III-C, Eq. 4–6; docs/architecture.md §3.5), run for Q1→Q2
//! and R1→R2 with separate weights.
//!
//! For each source point i its K nearest target points j; `q = [f; x]`;
//! `d_ij = α ⊙ (q_ij − q_i)/(σ + ε) + β_aff` with σ the (unbiased) standard deviation over all
//! entries of the sample (code); `h_ij = MLP([q_i; q_ij; d_ij])` (LeakyReLU 0.1 after every layer);
//! `s_ij = cos(f_i, f_j)` on the local channels; `w^d = WeightNet(x_j − x_i)`, `w^f = WeightNet(s_ij)`
//! (ReLU, ≥ 0); `e_i = β Σ_j h ⊙ w^f + (1 − β) Σ_j h ⊙ w^d`, β learnable (init 0.5) multiplying the
//! feature term as in the paper (the code's `alph` multiplies the distance term).
//!
//! The first layer of `h` is factorised per point (`W_a q_i + W_b q_j + W_c d_ij` with `d` linear in
//! `q_j − q_i`), the same function at a fraction of the cost.

use burn::module::Param;
use burn::prelude::*;
use serde::{Deserialize, Serialize};

use super::layers::{Activation, Mlp};
use crate::ops::{gather_groups, knn};

/// CAM resilience registration (docs/architecture.md §3.5).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RegistrationConfig {
    /// Neighbours in the target set.
    pub k: usize,
    /// Widths of the matching MLP `h` (LeakyReLU 0.1); its last width is the embedding size.
    pub mlp: Vec<usize>,
    /// Hidden width of the two weight nets.
    pub weight_hidden: usize,
    /// Feature-similarity weighting `w^f` (Tab. B "Feature"); `false` = distance matching only.
    pub feature_matching: bool,
}

impl RegistrationConfig {
    pub fn out_channels(&self) -> usize {
        *self
            .mlp
            .last()
            .expect("registration.mlp is validated non-empty")
    }
}

const SIGMA_EPS: f64 = 1e-5;
const COS_EPS: f64 = 1e-8;

#[derive(Module, Debug)]
pub struct Registration {
    mlp: Mlp,
    distance_weights: Mlp,
    feature_weights: Option<Mlp>,
    affine_scale: Param<Tensor<1>>,
    affine_shift: Param<Tensor<1>>,
    beta: Option<Param<Tensor<1>>>,
    k: usize,
    local_channels: usize,
}

impl RegistrationConfig {
    /// `channels` = per-point feature width (2C); `local_channels` = C (the cosine's channels).
    pub fn init(&self, channels: usize, local_channels: usize, device: &Device) -> Registration {
        let q = channels + 3;
        let out = self.out_channels();
        let hidden = [self.weight_hidden, self.weight_hidden, out];
        let feature_weights = self
            .feature_matching
            .then(|| Mlp::new(1, &hidden, Activation::Relu, true, device));
        Registration {
            mlp: Mlp::new(3 * q, &self.mlp, Activation::LeakyRelu, true, device),
            distance_weights: Mlp::new(3, &hidden, Activation::Relu, true, device),
            feature_weights,
            affine_scale: Param::from_tensor(Tensor::ones([q], device)),
            affine_shift: Param::from_tensor(Tensor::zeros([q], device)),
            beta: self
                .feature_matching
                .then(|| Param::from_tensor(Tensor::from_floats([0.5], device))),
            k: self.k,
            local_channels,
        }
    }
}

impl Registration {
    /// The id of β (the CAM's feature-term weight), where the registration has one.
    pub(crate) fn beta_id(&self) -> Option<burn::module::ParamId> {
        self.beta.as_ref().map(|p| p.id)
    }
}

impl Registration {
    /// # Shapes
    /// - `source_xyz [B, P1, 3]`, `source_f [B, P1, 2C]`, `target_xyz [B, P2, 3]`, `target_f [B, P2, 2C]`
    /// - output `e`: `[B, P1, D_e]`
    pub fn forward(
        &self,
        source_xyz: Tensor<3>,
        source_f: Tensor<3>,
        target_xyz: Tensor<3>,
        target_f: Tensor<3>,
    ) -> Tensor<3> {
        let [batch, p1, channels] = source_f.dims();
        let q_dim = channels + 3;
        let [_, p2, target_channels] = target_f.dims();
        assert_eq!(
            (
                channels,
                target_channels,
                source_xyz.dims(),
                target_xyz.dims()
            ),
            (
                self.affine_scale.dims()[0] - 3,
                channels,
                [batch, p1, 3],
                [batch, p2, 3]
            ),
            "registration inputs: [B, P1, 3], [B, P1, 2C], [B, P2, 3], [B, P2, 2C]"
        );
        let idx = knn(target_xyz.clone(), source_xyz.clone(), self.k); // [B, P1, K]
        let q_i = Tensor::cat(vec![source_f.clone(), source_xyz.clone()], 2); // [B, P1, q]
        let q_t = Tensor::cat(vec![target_f.clone(), target_xyz.clone()], 2); // [B, P2, q]
        let q_j = gather_groups(q_t.clone(), idx.clone()); // [B, P1, K, q]

        // σ: unbiased std over all n·K·q entries of each sample (as the authors' code), summed
        // axis by axis. One reduce over the difference reshaped to `[B, P1·K·q]` came out wrong on
        // wgpu (Burn 0.22.1's fused reduce of that reshaped broadcast: σ less than half the true one
        // on the `paper` network; the parity test on wgpu caught it), and shorter sums round less.
        let diff = q_j - q_i.clone().unsqueeze_dim::<4>(2); // [B, P1, K, q]
        let count = (p1 * self.k * q_dim) as f64;
        let total = |t: Tensor<4>| t.sum_dim(3).sum_dim(2).sum_dim(1); // [B, 1, 1, 1]
        let mean = total(diff.clone()) / count;
        let var = total((diff - mean).powi_scalar(2)) / (count - 1.0).max(1.0);
        // var = 0 for identical neighbourhoods (padding): keep sqrt off 0 for a finite gradient.
        let inv_sigma = ((var + SIGMA_EPS * SIGMA_EPS).sqrt() + SIGMA_EPS)
            .recip()
            .reshape([batch, 1, 1]); // [B, 1, 1]

        let first = &self.mlp.linears[0];
        let weight = first.weight.val(); // [3q, h1]
        let w_a = weight.clone().narrow(0, 0, q_dim);
        let w_b = weight.clone().narrow(0, q_dim, q_dim);
        let w_c = weight.narrow(0, 2 * q_dim, q_dim);
        let w_c_scaled = w_c.clone() * self.affine_scale.val().unsqueeze_dim::<2>(1); // diag(α) W_c
        let h1 = w_a.dims()[1];
        let shift = self.affine_shift.val().unsqueeze_dim::<2>(0).matmul(w_c); // [1, h1]: β_aff W_c
        let bias = first
            .bias
            .as_ref()
            .map(|b| b.val())
            .expect("mlp layers have a bias");
        let per_point = |q: Tensor<3>, w: Tensor<2>| {
            let [b, p, _] = q.dims();
            q.reshape([b * p, q_dim]).matmul(w).reshape([b, p, h1])
        };
        let source_term = per_point(q_i.clone(), w_a)
            - per_point(q_i, w_c_scaled.clone()) * inv_sigma.clone()
            + (shift + bias.unsqueeze_dim(0)).unsqueeze_dim(0);
        let target_term = per_point(q_t.clone(), w_b) + per_point(q_t, w_c_scaled) * inv_sigma;
        let layer1 = gather_groups(target_term, idx.clone()) + source_term.unsqueeze_dim::<4>(2);
        let h = self.mlp.forward_from(1, layer1); // [B, P1, K, D_e]

        let rel_xyz = gather_groups(target_xyz, idx.clone()) - source_xyz.unsqueeze_dim::<4>(2);
        let distance_term = (h.clone() * self.distance_weights.forward(rel_xyz)).sum_dim(2);
        let [_, _, _, d_e] = h.dims();
        let distance_term = distance_term.reshape([batch, p1, d_e]);
        match (&self.feature_weights, &self.beta) {
            (Some(weights), Some(beta)) => {
                let sim = self.cosine(source_f, target_f, idx); // [B, P1, K, 1]
                let feature_term = (h * weights.forward(sim))
                    .sum_dim(2)
                    .reshape([batch, p1, d_e]);
                let beta = beta.val().reshape([1, 1, 1]);
                feature_term * beta.clone() + distance_term * (beta.neg() + 1.0)
            }
            _ => distance_term,
        }
    }

    /// `cos(f_i, f_j)` over the first C (local) channels → `[B, P1, K, 1]`.
    fn cosine(&self, source_f: Tensor<3>, target_f: Tensor<3>, idx: Tensor<3, Int>) -> Tensor<4> {
        let c = self.local_channels;
        let unit = |f: Tensor<3>| {
            let f = f.narrow(2, 0, c);
            // sqrt(|f|² + ε²) ≈ max(|f|, ε) but with a gradient at f = 0 (a ReLU can zero f).
            let norm = (f.clone().powi_scalar(2).sum_dim(2) + COS_EPS * COS_EPS).sqrt();
            f / norm
        };
        let target = gather_groups(unit(target_f), idx); // [B, P1, K, C]
        (target * unit(source_f).unsqueeze_dim::<4>(2)).sum_dim(3)
    }
}
