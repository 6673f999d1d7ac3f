//! The network's pose output and the pose ↔ (quaternion, translation) conversions of the heads,
//! the targets and inference.

use burn::prelude::*;
use nalgebra::{Matrix3, Matrix4, Quaternion, Rotation3, UnitQuaternion, Vector3};
use ronet_data::geometry::Pose;

/// Predicted relative poses `T = target_from_source`.
#[derive(Debug, Clone)]
pub struct PoseOutput {
    /// Unit quaternions (w, x, y, z), `[B, 4]`.
    pub rotation: Tensor<2>,
    /// Translations in metres, `[B, 3]`.
    pub translation: Tensor<2>,
}

/// `(q = [w, x, y, z]` with `w ≥ 0`, `t)` of a rigid transform.
pub fn quaternion_translation(pose: &Pose) -> ([f64; 4], [f64; 3]) {
    let r: Matrix3<f64> = pose.fixed_view::<3, 3>(0, 0).into_owned();
    let q = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
    let mut coords = [q.w, q.i, q.j, q.k];
    if coords[0] < 0.0 {
        coords = coords.map(|v| -v);
    }
    (coords, [pose[(0, 3)], pose[(1, 3)], pose[(2, 3)]])
}

/// The rigid transform of a (not necessarily unit) quaternion `[w, x, y, z]` and a translation.
pub fn pose_from_quaternion(q: [f64; 4], t: [f64; 3]) -> Pose {
    let unit = UnitQuaternion::from_quaternion(Quaternion::new(q[0], q[1], q[2], q[3]));
    let mut pose = Matrix4::identity();
    pose.fixed_view_mut::<3, 3>(0, 0)
        .copy_from(unit.to_rotation_matrix().matrix());
    pose.fixed_view_mut::<3, 1>(0, 3)
        .copy_from(&Vector3::from(t));
    pose
}

/// Host poses of a [`PoseOutput`].
pub fn output_poses(output: &PoseOutput) -> Vec<Pose> {
    let read = |t: Tensor<2>| -> Vec<f64> {
        t.into_data()
            .convert::<f64>()
            .try_into_vec::<f64>()
            .expect("f64 pose data")
    };
    let (q, t) = (
        read(output.rotation.clone()),
        read(output.translation.clone()),
    );
    q.chunks_exact(4)
        .zip(t.chunks_exact(3))
        .map(|(q, t)| pose_from_quaternion([q[0], q[1], q[2], q[3]], [t[0], t[1], t[2]]))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use ronet_data::geometry::pose_from_ypr;

    #[test]
    fn quaternion_round_trip_keeps_w_non_negative() {
        for (yaw, pitch, roll) in [(0.0, 0.0, 0.0), (3.0, 0.1, -0.2), (-3.1, 0.0, 0.05)] {
            let pose = pose_from_ypr(Vector3::new(1.0, -2.0, 0.5), yaw, pitch, roll);
            let (q, t) = quaternion_translation(&pose);
            assert!(q[0] >= 0.0);
            let back = pose_from_quaternion(q, t);
            assert!((back - pose).abs().max() < 1e-12);
        }
        // Identity: (1, 0, 0, 0).
        let (q, _) = quaternion_translation(&Matrix4::identity());
        assert_eq!(q, [1.0, 0.0, 0.0, 0.0]);
    }
}
