//! SE(3) helpers on nalgebra 4x4 matrices. Transforms are named `a_from_b`: they map b coordinates into a.

use nalgebra::{Matrix3, Matrix4, Rotation3, Vector3};

/// A homogeneous rigid transform (4x4, f64). Kept as a matrix so ground truth is used exactly as stored.
pub type Pose = Matrix4<f64>;

/// Largest accepted deviation of a rotation block from orthonormal (`max |RᵀR − I|`, `|det − 1|`),
/// and of a bottom row from `0 0 0 1`. Six printed decimals give about 1e-6; a block off by more
/// than this is not a rotation.
pub const RIGID_TOLERANCE: f64 = 1e-3;

/// Why `p` is not a rigid transform within [`RIGID_TOLERANCE`] (every pose reader checks this),
/// or `None` for one that is.
pub fn rigid_violation(p: &Pose) -> Option<String> {
    let r = rotation(p);
    let off = (r.transpose() * r - Matrix3::identity()).abs().max();
    let det = r.determinant();
    if off > RIGID_TOLERANCE || (det - 1.0).abs() > RIGID_TOLERANCE {
        return Some(format!(
            "the rotation block is not a rotation: max |RᵀR − I| = {off:.2e}, det = {det:.6} \
             (tolerance {RIGID_TOLERANCE:e})"
        ));
    }
    let bottom = [p[(3, 0)], p[(3, 1)], p[(3, 2)], p[(3, 3)]];
    let off_bottom = bottom
        .iter()
        .zip([0.0, 0.0, 0.0, 1.0])
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    if off_bottom > RIGID_TOLERANCE {
        return Some(format!("the bottom row is {bottom:?}, not [0, 0, 0, 1]"));
    }
    None
}

/// A pose from 12 row-major numbers of a 3x4 `[R | t]`.
pub fn pose_from_3x4(v: &[f64; 12]) -> Pose {
    let mut m = Pose::identity();
    for r in 0..3 {
        for c in 0..4 {
            m[(r, c)] = v[4 * r + c];
        }
    }
    m
}

/// A pose from 16 row-major numbers.
pub fn pose_from_4x4(v: &[f64; 16]) -> Pose {
    Pose::from_row_slice(v)
}

/// The 12 row-major numbers of the top 3x4 block.
pub fn pose_to_3x4(p: &Pose) -> [f64; 12] {
    let mut out = [0.0; 12];
    for r in 0..3 {
        for c in 0..4 {
            out[4 * r + c] = p[(r, c)];
        }
    }
    out
}

/// Inverse of a rigid transform: `[Rᵀ | −Rᵀt]`. For nearly-rigid matrices read from files use
/// [`inverse`], which does not assume an orthonormal block.
pub fn rigid_inverse(p: &Pose) -> Pose {
    let r = rotation(p);
    let t = translation(p);
    let rt = r.transpose();
    let mut out = Pose::identity();
    out.fixed_view_mut::<3, 3>(0, 0).copy_from(&rt);
    out.fixed_view_mut::<3, 1>(0, 3).copy_from(&(-(rt * t)));
    out
}

/// The exact matrix inverse (falls back to [`rigid_inverse`] for a singular matrix, which a rigid
/// transform never is).
pub fn inverse(p: &Pose) -> Pose {
    p.try_inverse().unwrap_or_else(|| rigid_inverse(p))
}

pub fn rotation(p: &Pose) -> Matrix3<f64> {
    p.fixed_view::<3, 3>(0, 0).into_owned()
}

pub fn translation(p: &Pose) -> Vector3<f64> {
    p.fixed_view::<3, 1>(0, 3).into_owned()
}

/// Rotation angle of the 3x3 block in radians, `acos((trace − 1) / 2)` clamped to [0, π].
pub fn rotation_angle(p: &Pose) -> f64 {
    let r = rotation(p);
    ((r.trace() - 1.0) / 2.0).clamp(-1.0, 1.0).acos()
}

/// Heading change about z in radians, `atan2(R₁₀, R₀₀)` (the yaw of [`pose_from_ypr`]).
/// Length of the path through the poses' positions, in metres.
pub fn path_length(poses: &[Pose]) -> f64 {
    poses
        .windows(2)
        .map(|w| (translation(&w[1]) - translation(&w[0])).norm())
        .sum()
}

pub fn yaw(p: &Pose) -> f64 {
    p[(1, 0)].atan2(p[(0, 0)])
}

/// `[R | t]` from intrinsic yaw (about z), pitch (about y), roll (about x), in radians: R = Rz·Ry·Rx.
pub fn pose_from_ypr(translation: Vector3<f64>, yaw: f64, pitch: f64, roll: f64) -> Pose {
    let r = Rotation3::from_euler_angles(roll, pitch, yaw);
    let mut m = Pose::identity();
    m.fixed_view_mut::<3, 3>(0, 0).copy_from(r.matrix());
    m.fixed_view_mut::<3, 1>(0, 3).copy_from(&translation);
    m
}

/// Applies a pose to a point.
pub fn transform_point_f32(p: &Pose, x: [f32; 3]) -> [f32; 3] {
    let v = transform_point(p, &Vector3::new(x[0] as f64, x[1] as f64, x[2] as f64));
    [v.x as f32, v.y as f32, v.z as f32]
}

/// Applies a pose to an f64 point: `R x + t`.
pub fn transform_point(p: &Pose, x: &Vector3<f64>) -> Vector3<f64> {
    p.fixed_view::<3, 3>(0, 0) * x + p.fixed_view::<3, 1>(0, 3)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rigid_inverse_matches_matrix_inverse() {
        let p = pose_from_ypr(Vector3::new(1.0, -2.0, 0.5), 0.3, -0.1, 0.05);
        let diff = (rigid_inverse(&p) - inverse(&p)).abs().max();
        assert!(diff < 1e-12, "{diff}");
        assert!((rotation_angle(&(p * inverse(&p)))).abs() < 1e-7);
    }

    #[test]
    fn ypr_is_z_then_y_then_x() {
        let p = pose_from_ypr(Vector3::zeros(), std::f64::consts::FRAC_PI_2, 0.0, 0.0);
        let x = transform_point_f32(&p, [1.0, 0.0, 0.0]);
        assert!((x[1] - 1.0).abs() < 1e-6 && x[0].abs() < 1e-6);
        assert!((rotation_angle(&p) - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
    }

    #[test]
    fn row_major_round_trip() {
        let v: [f64; 12] = std::array::from_fn(|i| i as f64);
        assert_eq!(pose_to_3x4(&pose_from_3x4(&v)), v);
        assert_eq!(pose_from_3x4(&v)[(1, 3)], 7.0);
    }
}
