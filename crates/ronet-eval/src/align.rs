//! Umeyama alignment (Umeyama 1991, "Least-squares estimation of transformation parameters between
//! two point patterns"), rigid (SE(3)) variant, on nalgebra's SVD.

use nalgebra::{Matrix3, Vector3};
use ronet_data::geometry::Pose;

/// The rigid transform `gt_from_est` minimising `Σ |gt_i − (R est_i + t)|²`. Identity for fewer than
/// two points; for degenerate (collinear) sets it still returns a proper rotation (det +1).
pub fn umeyama_se3(est: &[Vector3<f64>], gt: &[Vector3<f64>]) -> Pose {
    assert_eq!(est.len(), gt.len(), "alignment needs paired points");
    let n = est.len();
    if n < 2 {
        let mut p = Pose::identity();
        if n == 1 {
            p.fixed_view_mut::<3, 1>(0, 3).copy_from(&(gt[0] - est[0]));
        }
        return p;
    }
    let mean = |v: &[Vector3<f64>]| v.iter().sum::<Vector3<f64>>() / n as f64;
    let (mu_x, mu_y) = (mean(est), mean(gt));
    let mut sigma = Matrix3::zeros();
    for (x, y) in est.iter().zip(gt) {
        sigma += (y - mu_y) * (x - mu_x).transpose();
    }
    sigma /= n as f64;
    let svd = sigma.svd(true, true);
    let (u, v_t) = (svd.u.expect("requested U"), svd.v_t.expect("requested Vᵀ"));
    let mut s = Matrix3::identity();
    if (u.determinant() * v_t.determinant()) < 0.0 {
        s[(2, 2)] = -1.0;
    }
    let r = u * s * v_t;
    let t = mu_y - r * mu_x;
    let mut p = Pose::identity();
    p.fixed_view_mut::<3, 3>(0, 0).copy_from(&r);
    p.fixed_view_mut::<3, 1>(0, 3).copy_from(&t);
    p
}

#[cfg(test)]
mod tests {
    use super::*;
    use ronet_data::geometry::{pose_from_ypr, transform_point_f32};

    #[test]
    fn recovers_a_known_rigid_transform() {
        let a = pose_from_ypr(Vector3::new(3.0, -1.0, 0.5), 0.7, 0.1, -0.2);
        let est: Vec<Vector3<f64>> = (0..30)
            .map(|i| Vector3::new(i as f64, (i as f64 * 0.3).sin() * 4.0, 0.1 * (i % 4) as f64))
            .collect();
        let gt: Vec<Vector3<f64>> = est
            .iter()
            .map(|p| {
                let q = transform_point_f32(&a, [p.x as f32, p.y as f32, p.z as f32]);
                Vector3::new(q[0] as f64, q[1] as f64, q[2] as f64)
            })
            .collect();
        let found = umeyama_se3(&est, &gt);
        assert!((found - a).abs().max() < 1e-5, "{found}");
    }

    #[test]
    fn collinear_points_still_give_a_rotation() {
        let est: Vec<Vector3<f64>> = (0..10).map(|i| Vector3::new(i as f64, 0.0, 0.0)).collect();
        let found = umeyama_se3(&est, &est);
        let r = found.fixed_view::<3, 3>(0, 0).into_owned();
        assert!((r.determinant() - 1.0).abs() < 1e-9);
        assert!(found.iter().all(|v| v.is_finite()));
    }
}
