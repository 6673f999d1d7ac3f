//! Gauss–Newton on SE(3) with left-multiplicative increments `T ← exp(δ) · T`, `δ = [ω, v]`.
//!
//! A residual of a transformed point `p' = T p` moves as `∂p'/∂δ = [−[p']×, I]`; every registration
//! method accumulates its residuals into one [`NormalEquations`] and takes a damped step.

use std::ops::AddAssign;

use nalgebra::{Matrix3, Matrix6, Rotation3, SMatrix, SymmetricEigen, Vector3, Vector6};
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

/// A direction of the increment whose information is below this fraction of the best-determined
/// one (after the rotation is put in metres at the points' lever arm) is unobservable: the scan
/// cannot tell it (a translation in the plane of a planar scan for point-to-plane residuals, along
/// a corridor, a rotation about a line), and the step leaves it at the guess instead of fitting noise.
pub const MIN_INFORMATION_RATIO: f64 = 1e-6;

/// The axes of `δ = [ω, v]`, in order.
pub const AXES: [&str; 6] = ["roll", "pitch", "yaw", "x", "y", "z"];

/// The axes that the unobservable directions of a solve run along (a bit per axis of [`AXES`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Unobservable(u8);

impl Unobservable {
    pub fn is_empty(self) -> bool {
        self.0 == 0
    }

    pub fn contains(self, axis: &str) -> bool {
        AXES.iter()
            .position(|a| *a == axis)
            .is_some_and(|i| self.0 & (1 << i) != 0)
    }

    /// Only the rotation axes (for a method whose translation comes from elsewhere).
    pub fn rotation_only(self) -> Unobservable {
        Unobservable(self.0 & 0b111)
    }

    fn mark(&mut self, direction: &Vector6<f64>) {
        for (i, v) in direction.iter().enumerate() {
            // A unit vector has a component of at least 1/√6 ≈ 0.41 on some axis.
            if v.abs() >= 0.4 {
                self.0 |= 1 << i;
            }
        }
    }
}

impl std::fmt::Display for Unobservable {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let names: Vec<&str> = (0..6)
            .filter(|i| self.0 & (1 << i) != 0)
            .map(|i| AXES[i])
            .collect();
        f.write_str(&names.join(", "))
    }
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

    /// The damped step `δ = −(H + λ·(diag(H) + ε) ) ⁻¹ g` when every direction is observable
    /// (information at least [`MIN_INFORMATION_RATIO`] of the best); otherwise the step within the
    /// observable directions only (zero along the others, which stay at the guess), and which axes
    /// those others run along.
    pub fn step(&self, lambda: f64) -> (Vector6<f64>, Unobservable) {
        let unobservable = self.unobservable_step();
        if let Some((delta, axes)) = unobservable {
            return (delta, axes);
        }
        let mut a = self.h;
        for i in 0..6 {
            a[(i, i)] += lambda * (self.h[(i, i)] + 1e-6);
        }
        let delta = match a.cholesky() {
            Some(c) => -c.solve(&self.g),
            None => Vector6::zeros(),
        };
        (delta, Unobservable::default())
    }

    /// The least-squares step restricted to the observable directions, when some are not.
    fn unobservable_step(&self) -> Option<(Vector6<f64>, Unobservable)> {
        // Rotation in metres at the lever arm `L` (L² ≈ the mean |p|² of point residuals), so the
        // two blocks compare: H_s = D H D with D = diag(1/L, 1/L, 1/L, 1, 1, 1).
        let rot = self.h.fixed_view::<3, 3>(0, 0).trace();
        let trans = self.h.fixed_view::<3, 3>(3, 3).trace();
        if !(rot.is_finite() && trans.is_finite()) || rot <= 0.0 || trans <= 0.0 {
            return None;
        }
        let lever = (1.5 * rot / trans).sqrt();
        let d = Vector6::new(1.0 / lever, 1.0 / lever, 1.0 / lever, 1.0, 1.0, 1.0);
        let hs = Matrix6::from_fn(|i, j| self.h[(i, j)] * d[i] * d[j]);
        let eigen = SymmetricEigen::new(hs);
        let max = eigen.eigenvalues.max();
        if max.is_nan() || max <= 0.0 || eigen.eigenvalues.min() >= MIN_INFORMATION_RATIO * max {
            return None;
        }
        let gs = self.g.component_mul(&d);
        let mut delta_s = Vector6::zeros();
        let mut axes = Unobservable::default();
        for (i, &lambda) in eigen.eigenvalues.iter().enumerate() {
            let v = eigen.eigenvectors.column(i).into_owned();
            if lambda >= MIN_INFORMATION_RATIO * max {
                delta_s -= v * (v.dot(&gs) / lambda);
            } else {
                axes.mark(&v);
            }
        }
        Some((delta_s.component_mul(&d), axes))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Point residuals on a plane z = 0 with their normals as residual directions (point-to-plane
    /// on a planar scan): x, y and yaw are unobservable, z, roll and pitch are not.
    #[test]
    fn a_planar_point_to_plane_problem_names_its_unobservable_directions() {
        let mut ne = NormalEquations::default();
        let n = Vector3::z();
        for i in 0..40 {
            let p = Vector3::new(
                5.0 + (i % 8) as f64 * 3.0,
                -10.0 + (i / 8) as f64 * 5.0,
                0.0,
            );
            let j = point_jacobian(&p).transpose() * n;
            ne.add1(&j, 0.01 * (i % 3) as f64, 1.0);
        }
        let (delta, axes) = ne.step(1e-4);
        for a in ["x", "y", "yaw"] {
            assert!(axes.contains(a), "{axes}");
        }
        for a in ["z", "roll", "pitch"] {
            assert!(!axes.contains(a), "{axes}");
        }
        // The unobservable part of the step is zero: it stays at the guess.
        assert!(delta[2].abs() < 1e-12 && delta[3].abs() < 1e-12 && delta[4].abs() < 1e-12);
        assert!(delta[5].abs() > 1e-4, "{delta}");
        // A well-spread 3-D problem takes the ordinary damped step and reports nothing.
        let mut full = NormalEquations::default();
        for i in 0..40 {
            let p = Vector3::new(5.0 + (i % 8) as f64, (i % 5) as f64 - 2.0, (i % 3) as f64);
            full.add_point(&p, &Vector3::new(0.01, 0.0, -0.02), 1.0);
        }
        assert!(full.step(1e-4).1.is_empty());
    }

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
