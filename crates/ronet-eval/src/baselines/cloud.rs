//! A radar frame as the classical methods see it: points (and radial velocities where the data has
//! them) with a k-d tree, and per-point local geometry (normals, covariances) from neighbours.

use std::num::NonZero;

use kiddo::{ImmutableKdTree, SquaredEuclidean};
use nalgebra::{Matrix3, SymmetricEigen, Vector3};

/// Up to this many points a nearest-neighbour query scans all of them (vectorised), which beats
/// the k-d tree's leaf scans for radar-frame sizes (~4× at 256 points).
const SCAN_MAX_POINTS: usize = 512;

/// Points of one frame with a k-d tree over them.
pub struct Cloud {
    pub points: Vec<Vector3<f64>>,
    tree: Option<ImmutableKdTree<f64, 3>>,
    /// f32 coordinates, axis by axis, for the scanning nearest-neighbour query of small clouds.
    scan: Option<[Vec<f32>; 3]>,
}

impl std::fmt::Debug for Cloud {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Cloud({} points)", self.points.len())
    }
}

impl Cloud {
    pub fn new(points: Vec<Vector3<f64>>) -> Cloud {
        let raw: Vec<[f64; 3]> = points.iter().map(|p| [p.x, p.y, p.z]).collect();
        let tree = (!raw.is_empty()).then(|| ImmutableKdTree::new_from_slice(&raw));
        let scan = (points.len() <= SCAN_MAX_POINTS)
            .then(|| [0, 1, 2].map(|axis| points.iter().map(|p| p[axis] as f32).collect()));
        Cloud { points, tree, scan }
    }

    pub fn len(&self) -> usize {
        self.points.len()
    }

    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// The nearest point: (index, squared distance).
    pub fn nearest(&self, q: &Vector3<f64>) -> Option<(usize, f64)> {
        if let Some(axes) = &self.scan {
            let j = nearest_by_scan(axes, q)?;
            return Some((j, (self.points[j] - q).norm_squared()));
        }
        let tree = self.tree.as_ref()?;
        let n = tree.nearest_one::<SquaredEuclidean>(&[q.x, q.y, q.z]);
        Some((n.item as usize, n.distance))
    }

    /// Nearest-neighbour pairs of `source` points moved by `t`: `(moved point, index here, squared
    /// distance)` for every pair closer than `max_d2` — the correspondence step shared by every ICP.
    pub fn matches<'a>(
        &'a self,
        source: &'a [Vector3<f64>],
        t: &'a ronet_data::Pose,
        max_d2: f64,
    ) -> impl Iterator<Item = (Vector3<f64>, usize, f64)> + 'a {
        source.iter().filter_map(move |p| {
            let pt = ronet_data::geometry::transform_point(t, p);
            self.nearest(&pt)
                .filter(|&(_, d2)| d2 <= max_d2)
                .map(|(j, d2)| (pt, j, d2))
        })
    }

    /// The `k` nearest points, nearest first.
    pub fn knn(&self, q: &Vector3<f64>, k: usize) -> Vec<(usize, f64)> {
        let (Some(tree), Some(k)) = (self.tree.as_ref(), NonZero::new(k.min(self.len()))) else {
            return Vec::new();
        };
        tree.nearest_n::<SquaredEuclidean>(&[q.x, q.y, q.z], k)
            .into_iter()
            .map(|n| (n.item as usize, n.distance))
            .collect()
    }

    /// The normal of the plane every point lies on, for a planar scan (a 2-D sensor: z = 0), else
    /// `None`: the spread across it is at most 1e-6 of the spread within it.
    pub fn scan_plane(&self) -> Option<Vector3<f64>> {
        if self.len() < 3 {
            return None;
        }
        let (_, c) = mean_covariance(self.points.iter());
        let (values, vectors) = sorted_eigen(&c);
        (values[1] > 0.0 && values[0] <= 1e-6 * values[1]).then(|| vectors.column(0).into_owned())
    }

    /// Mean and covariance of each point's `k` nearest neighbours (itself included).
    pub fn local_covariances(&self, k: usize) -> Vec<(Vector3<f64>, Matrix3<f64>)> {
        self.points
            .iter()
            .map(|p| mean_covariance(self.knn(p, k).iter().map(|&(i, _)| &self.points[i])))
            .collect()
    }
}

const LANES: usize = 8;

/// Index of the point nearest to `q` (squared f32 distance, lowest index on ties), scanning eight
/// points at a time with a running minimum per lane; `None` for no points.
fn nearest_by_scan(axes: &[Vec<f32>; 3], q: &Vector3<f64>) -> Option<usize> {
    let [xs, ys, zs] = axes;
    let (qx, qy, qz) = (q.x as f32, q.y as f32, q.z as f32);
    let d2 = |i: usize| {
        let (dx, dy, dz) = (xs[i] - qx, ys[i] - qy, zs[i] - qz);
        dx * dx + dy * dy + dz * dz
    };
    let body = xs.len() / LANES * LANES;
    let (mut best_d, mut best_i) = ([f32::INFINITY; LANES], [u32::MAX; LANES]);
    for base in (0..body).step_by(LANES) {
        let (x, y, z) = (
            &xs[base..base + LANES],
            &ys[base..base + LANES],
            &zs[base..base + LANES],
        );
        for lane in 0..LANES {
            let (dx, dy, dz) = (x[lane] - qx, y[lane] - qy, z[lane] - qz);
            let d = dx * dx + dy * dy + dz * dz;
            let better = d < best_d[lane];
            best_d[lane] = if better { d } else { best_d[lane] };
            best_i[lane] = if better {
                (base + lane) as u32
            } else {
                best_i[lane]
            };
        }
    }
    let mut best: Option<(f32, usize)> = None;
    let candidates = (best_d.into_iter().zip(best_i))
        .filter(|&(_, i)| i != u32::MAX)
        .map(|(d, i)| (d, i as usize));
    for (d, i) in candidates.chain((body..xs.len()).map(|i| (d2(i), i))) {
        if best.is_none_or(|(bd, bi)| d < bd || (d == bd && i < bi)) {
            best = Some((d, i));
        }
    }
    best.map(|(_, i)| i)
}

/// Mean and (population) covariance of points.
pub fn mean_covariance<'a>(
    points: impl Iterator<Item = &'a Vector3<f64>> + Clone,
) -> (Vector3<f64>, Matrix3<f64>) {
    let n = points.clone().count().max(1) as f64;
    let mean = points.clone().sum::<Vector3<f64>>() / n;
    let cov = points
        .map(|p| (p - mean) * (p - mean).transpose())
        .sum::<Matrix3<f64>>()
        / n;
    (mean, cov)
}

/// Eigen-decomposition with eigenvalues ascending.
pub fn sorted_eigen(c: &Matrix3<f64>) -> (Vector3<f64>, Matrix3<f64>) {
    let e = SymmetricEigen::new(*c);
    let mut idx = [0, 1, 2];
    idx.sort_by(|&a, &b| e.eigenvalues[a].total_cmp(&e.eigenvalues[b]));
    let values = Vector3::new(
        e.eigenvalues[idx[0]],
        e.eigenvalues[idx[1]],
        e.eigenvalues[idx[2]],
    );
    let vectors = Matrix3::from_columns(&[
        e.eigenvectors.column(idx[0]),
        e.eigenvectors.column(idx[1]),
        e.eigenvectors.column(idx[2]),
    ]);
    (values, vectors)
}

/// A covariance with its eigenvalues floored at `min_ratio` of the largest (and at `min_abs`), so
/// that its inverse exists; `plane_to_plane` replaces them by (ε, 1, 1) as GICP does. In a planar
/// scan (`scan_plane`, a 2-D sensor) every neighbourhood is flat along the scan's normal, which
/// says nothing about the scene: there the shape is the line within the scan plane, (1, ε, 1) for
/// (scan normal, in-plane normal, line), so the registration sees the scene's structure.
pub fn regularise(
    c: &Matrix3<f64>,
    min_ratio: f64,
    min_abs: f64,
    plane_to_plane: bool,
    scan_plane: Option<&Vector3<f64>>,
) -> Matrix3<f64> {
    let (values, vectors) = sorted_eigen(c);
    let v = if plane_to_plane && scan_plane.is_some() {
        Vector3::new(1.0, min_ratio, 1.0)
    } else if plane_to_plane {
        Vector3::new(min_ratio, 1.0, 1.0)
    } else {
        let floor = (values[2] * min_ratio).max(min_abs);
        values.map(|x| x.max(floor))
    };
    vectors * Matrix3::from_diagonal(&v) * vectors.transpose()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A deterministic pseudo-random cloud (an LCG; no test dependency needed).
    fn cloud(n: usize, seed: u64) -> Vec<Vector3<f64>> {
        let mut state = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        let mut next = move || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 11) as f64 / (1u64 << 53) as f64 * 80.0 - 40.0
        };
        (0..n)
            .map(|_| Vector3::new(next(), next(), next() * 0.1))
            .collect()
    }

    #[test]
    fn nearest_equals_brute_force_for_scanned_and_tree_clouds() {
        for (n, seed) in [(1, 1), (7, 2), (256, 3), (513, 4), (2000, 5)] {
            let c = Cloud::new(cloud(n, seed));
            for q in cloud(50, seed + 100) {
                let (j, d2) = c.nearest(&q).unwrap();
                let best = c
                    .points
                    .iter()
                    .map(|p| (p - q).norm_squared())
                    .fold(f64::INFINITY, f64::min);
                assert!(
                    (d2 - best).abs() <= 1e-6 * best.max(1.0),
                    "n {n}: got {d2}, best {best}"
                );
                assert_eq!((c.points[j] - q).norm_squared(), d2);
            }
        }
        assert!(Cloud::new(Vec::new()).nearest(&Vector3::zeros()).is_none());
    }
}
