//! Gauss–Newton on SE(3) with left-multiplicative increments `T ← exp(δ) · T`, `δ = [ω, v]`.
//!
//! A residual of a transformed point `p' = T p` moves as `∂p'/∂δ = [−[p']×, I]`; every registration
//! method accumulates its residuals into one [`NormalEquations`] and takes a damped step.

use std::ops::AddAssign;

use nalgebra::{Matrix3, Matrix6, Rotation3, SMatrix, Vector3, Vector6};
use ronet_data::geometry::Pose;

pub type Jacobian3 = SMatrix<f64, 3, 6>;

/// `[v]×`, the cross-product matrix.
pub fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

/// Jacobian of a transformed point with respect to the increment.
pub fn point_jacobian(p: &Vector3<f64>) -> Jacobian3 {
    let mut j = Jacobian3::zeros();
    j.fixed_view_mut::<3, 3>(0, 0).copy_from(&(-skew(p)));
    j.fixed_view_mut::<3, 3>(0, 3)
        .copy_from(&Matrix3::identity());
    j
}

/// `exp(δ)` with the rotation from the axis-angle `ω` and the translation `v`.
pub fn exp_se3(delta: &Vector6<f64>) -> Pose {
    let r = Rotation3::new(Vector3::new(delta[0], delta[1], delta[2]));
    let mut p = Pose::identity();
    p.fixed_view_mut::<3, 3>(0, 0).copy_from(r.matrix());
    p.fixed_view_mut::<3, 1>(0, 3)
        .copy_from(&Vector3::new(delta[3], delta[4], delta[5]));
    p
}

/// `H = Σ Jᵀ W J`, `g = Σ Jᵀ W r`, and the cost `Σ rᵀ W r`.
#[derive(Debug, Clone)]
pub struct NormalEquations {
    pub h: Matrix6<f64>,
    pub g: Vector6<f64>,
    pub cost: f64,
    pub residuals: usize,
}

impl Default for NormalEquations {
    fn default() -> Self {
        Self {
            h: Matrix6::zeros(),
            g: Vector6::zeros(),
            cost: 0.0,
            residuals: 0,
        }
    }
}

impl NormalEquations {
    /// A 3-vector residual with weight matrix `w` (symmetric, positive semi-definite).
    pub fn add3(&mut self, j: &Jacobian3, r: &Vector3<f64>, w: &Matrix3<f64>) {
        let jt_w = j.transpose() * w;
        self.h += jt_w * j;
        self.g += jt_w * r;
        self.cost += (r.transpose() * w * r)[0];
        self.residuals += 1;
    }

    /// A point residual `r = p' − q` of the transformed point `p'` with scalar weight `w`: the same as
    /// `add3(&point_jacobian(p'), r, w·I)`, in closed form (`JᵀJ = [[|p|²I − ppᵀ, [p]×], [−[p]×, I]]`).
    pub fn add_point(&mut self, p: &Vector3<f64>, r: &Vector3<f64>, w: f64) {
        let px = skew(p);
        let ww = Matrix3::identity() * p.norm_squared() - p * p.transpose();
        self.h.fixed_view_mut::<3, 3>(0, 0).add_assign(ww * w);
        self.h.fixed_view_mut::<3, 3>(0, 3).add_assign(px * w);
        self.h.fixed_view_mut::<3, 3>(3, 0).add_assign(px * (-w));
        self.h
            .fixed_view_mut::<3, 3>(3, 3)
            .add_assign(Matrix3::identity() * w);
        self.g
            .fixed_view_mut::<3, 1>(0, 0)
            .add_assign(p.cross(r) * w);
        self.g.fixed_view_mut::<3, 1>(3, 0).add_assign(r * w);
        self.cost += w * r.norm_squared();
        self.residuals += 1;
    }

    /// A scalar residual `r` with row Jacobian `j` and weight `w`.
    pub fn add1(&mut self, j: &Vector6<f64>, r: f64, w: f64) {
        self.h += w * j * j.transpose();
        self.g += w * r * j;
        self.cost += w * r * r;
        self.residuals += 1;
    }

    /// The damped step `δ = −(H + λ·(diag(H) + ε) ) ⁻¹ g`; damping keeps unobservable directions
    /// (collinear points, a plane) at zero instead of producing NaN.
    pub fn step(&self, lambda: f64) -> Vector6<f64> {
        let mut a = self.h;
        for i in 0..6 {
            a[(i, i)] += lambda * (self.h[(i, i)] + 1e-6);
        }
        match a.cholesky() {
            Some(c) => -c.solve(&self.g),
            None => Vector6::zeros(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn closed_form_point_residual_matches_the_generic_one() {
        let (p, r) = (Vector3::new(3.0, -1.0, 0.5), Vector3::new(0.1, 0.2, -0.3));
        let (mut a, mut b) = (NormalEquations::default(), NormalEquations::default());
        a.add_point(&p, &r, 0.7);
        b.add3(&point_jacobian(&p), &r, &(Matrix3::identity() * 0.7));
        assert!((a.h - b.h).abs().max() < 1e-12 && (a.g - b.g).abs().max() < 1e-12);
    }

    #[test]
    fn point_jacobian_matches_finite_differences() {
        let p = Vector3::new(1.0, -2.0, 0.5);
        let j = point_jacobian(&p);
        for k in 0..6 {
            let mut d = Vector6::zeros();
            d[k] = 1e-7;
            let moved = exp_se3(&d) * p.push(1.0);
            let fd = (moved.xyz() - p) / 1e-7;
            assert!((fd - j.column(k)).norm() < 1e-5, "column {k}");
        }
    }
}
