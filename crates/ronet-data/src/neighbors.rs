//! Reference point-neighbourhood algorithms: farthest point sampling, kNN and ball query.
//!
//! These plain-Rust versions are the *specification* of the model crate's custom backend ops: every
//! backend must return exactly the same indices. The rules, shared by all three:
//!
//! * Distances are squared Euclidean in `f32`, computed as `dx*dx + dy*dy + dz*dz` (left to right,
//!   no fused multiply-add) with `dx = a.x - b.x`.
//! * Ties are broken by the lower point index.

/// Squared distance with the evaluation order every backend must follow.
#[inline]
pub fn squared_distance(a: [f32; 3], b: [f32; 3]) -> f32 {
    let dx = a[0] - b[0];
    let dy = a[1] - b[1];
    let dz = a[2] - b[2];
    dx * dx + dy * dy + dz * dz
}

/// Farthest point sampling: `m` indices into `points`, the first being `start`.
///
/// Each next pick is the point whose distance to the picked set (the minimum over picks so far) is
/// largest, lowest index on ties. Once every distinct point is picked all distances are 0 and the rule
/// keeps picking the lowest such index; callers that need `m > n` should use [`fps_cycled`] instead.
/// Panics if `points` is empty or `start` is out of range (callers check; these are bugs, not input).
pub fn farthest_point_sample(points: &[[f32; 3]], m: usize, start: usize) -> Vec<usize> {
    assert!(
        start < points.len(),
        "FPS start {start} out of range for {} points",
        points.len()
    );
    let mut picked = Vec::with_capacity(m);
    if m == 0 {
        return picked;
    }
    let mut dist = vec![f32::INFINITY; points.len()];
    let mut last = start;
    picked.push(start);
    while picked.len() < m {
        let p = points[last];
        let mut best = 0;
        let mut best_d = f32::NEG_INFINITY;
        for (i, (q, d)) in points.iter().zip(dist.iter_mut()).enumerate() {
            let di = squared_distance(*q, p);
            if di < *d {
                *d = di;
            }
            if *d > best_d {
                best_d = *d;
                best = i;
            }
        }
        picked.push(best);
        last = best;
    }
    picked
}

/// `m` indices covering every point: FPS order over all `n` points, repeated cyclically when `m > n`
/// (so padding duplicates whole points in FPS order), or plain FPS when `m <= n`.
pub fn fps_cycled(points: &[[f32; 3]], m: usize, start: usize) -> Vec<usize> {
    let n = points.len();
    if m <= n {
        return farthest_point_sample(points, m, start);
    }
    let order = farthest_point_sample(points, n, start);
    (0..m).map(|i| order[i % n]).collect()
}

/// The `k` nearest points of `query`, nearest first (ties: lower index). If `k` exceeds the number of
/// points the list is padded with the nearest. Returns `(index, squared distance)` pairs.
pub fn knn(points: &[[f32; 3]], query: [f32; 3], k: usize) -> Vec<(usize, f32)> {
    nearest_within(points, query, k, f32::INFINITY, |_| true)
}

/// Like [`knn`] but never returns the point with index `exclude` (a point's neighbours in its own set).
pub fn knn_excluding(
    points: &[[f32; 3]],
    query: [f32; 3],
    k: usize,
    exclude: usize,
) -> Vec<(usize, f32)> {
    nearest_within(points, query, k, f32::INFINITY, |i| i != exclude)
}

/// Ball query: the `k` nearest points with squared distance `< radius²`, nearest first (ties: lower
/// index), padded with the nearest one when fewer are inside. With none inside the ball, the single
/// nearest point is repeated `k` times, so a group is never empty.
pub fn ball_query(
    points: &[[f32; 3]],
    query: [f32; 3],
    radius: f32,
    k: usize,
) -> Vec<(usize, f32)> {
    let inside = nearest_within(points, query, k, radius * radius, |_| true);
    if inside.is_empty() {
        return nearest_repeated(points, query, k);
    }
    inside
}

/// Ball query as pointnet2's CUDA op (the authors' code): the first `k` points in index order with
/// squared distance `< radius²`, padded with the first one found. With none inside the ball, the
/// single nearest point is repeated `k` times, as in [`ball_query`] (pointnet2 returns index 0;
/// every query of the network is itself a point of the cloud, so this case does not arise there).
pub fn ball_query_first(
    points: &[[f32; 3]],
    query: [f32; 3],
    radius: f32,
    k: usize,
) -> Vec<(usize, f32)> {
    let max_d2 = radius * radius;
    let mut found: Vec<(usize, f32)> = points
        .iter()
        .enumerate()
        .map(|(i, p)| (i, squared_distance(*p, query)))
        .filter(|&(_, d)| d < max_d2)
        .take(k)
        .collect();
    match found.first() {
        Some(&first) => found.resize(k, first),
        None => return nearest_repeated(points, query, k),
    }
    found
}

/// A ball query's answer when nothing lies inside: the nearest point `k` times.
fn nearest_repeated(points: &[[f32; 3]], query: [f32; 3], k: usize) -> Vec<(usize, f32)> {
    let nearest = knn(points, query, 1);
    nearest.first().map(|&n| vec![n; k]).unwrap_or_default()
}

fn nearest_within(
    points: &[[f32; 3]],
    query: [f32; 3],
    k: usize,
    max_d2: f32,
    allowed: impl Fn(usize) -> bool,
) -> Vec<(usize, f32)> {
    let mut best: Vec<(usize, f32)> = Vec::with_capacity(k + 1);
    if k == 0 {
        return best;
    }
    for (i, p) in points.iter().enumerate() {
        if !allowed(i) {
            continue;
        }
        let d = squared_distance(*p, query);
        if d >= max_d2 || (best.len() == k && d >= best[k - 1].1) {
            continue;
        }
        // Insert after every entry with distance <= d: equal distances keep index order.
        let at = best.partition_point(|&(_, bd)| bd <= d);
        best.insert(at, (i, d));
        best.truncate(k);
    }
    if let Some(&nearest) = best.first() {
        best.resize(k, nearest);
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn cloud(n: usize, seed: u64) -> Vec<[f32; 3]> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        (0..n)
            .map(|_| std::array::from_fn(|_| rng.random_range(-30.0f32..30.0)))
            .collect()
    }

    /// FPS straight from its definition, O(m² n).
    fn fps_brute_force(points: &[[f32; 3]], m: usize, start: usize) -> Vec<usize> {
        let mut picked = vec![start];
        while picked.len() < m {
            let min_to_picked = |i: usize| {
                picked
                    .iter()
                    .map(|&j| squared_distance(points[i], points[j]))
                    .fold(f32::INFINITY, f32::min)
            };
            let mut best = 0;
            for i in 1..points.len() {
                if min_to_picked(i) > min_to_picked(best) {
                    best = i;
                }
            }
            picked.push(best);
        }
        picked
    }

    #[test]
    fn fps_matches_brute_force_on_random_clouds() {
        for seed in 0..20 {
            let pts = cloud(50 + 13 * seed as usize, seed);
            let start = seed as usize % pts.len();
            assert_eq!(
                farthest_point_sample(&pts, 40, start),
                fps_brute_force(&pts, 40, start),
                "seed {seed}"
            );
        }
    }

    #[test]
    fn fps_breaks_ties_by_lower_index() {
        // Points 1 and 2 are equally far from point 0; 1 wins.
        let pts = [
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [-1.0, 0.0, 0.0],
            [0.1, 0.0, 0.0],
        ];
        assert_eq!(farthest_point_sample(&pts, 3, 0), vec![0, 1, 2]);
    }

    #[test]
    fn fps_picks_distinct_points_first() {
        let pts = cloud(30, 7);
        let mut idx = farthest_point_sample(&pts, 30, 3);
        idx.sort_unstable();
        assert_eq!(idx, (0..30).collect::<Vec<_>>());
    }

    #[test]
    fn cycled_fps_pads_with_whole_fps_order() {
        let pts = cloud(5, 1);
        let idx = fps_cycled(&pts, 12, 0);
        assert_eq!(&idx[..5], &farthest_point_sample(&pts, 5, 0)[..]);
        assert_eq!(&idx[5..10], &idx[..5]);
        assert_eq!(&idx[10..], &idx[..2]);
    }

    #[test]
    fn knn_matches_sorting_everything() {
        let pts = cloud(200, 3);
        for q in cloud(20, 4) {
            let mut all: Vec<(usize, f32)> = pts
                .iter()
                .enumerate()
                .map(|(i, p)| (i, squared_distance(*p, q)))
                .collect();
            all.sort_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)));
            assert_eq!(knn(&pts, q, 16), all[..16].to_vec());
        }
    }

    #[test]
    fn knn_excluding_skips_the_point_itself() {
        let pts = cloud(50, 5);
        let nn = knn_excluding(&pts, pts[7], 8, 7);
        assert!(nn.iter().all(|&(i, _)| i != 7));
        assert_eq!(nn, knn(&pts, pts[7], 9)[1..].to_vec());
    }

    #[test]
    fn knn_pads_with_nearest_when_k_exceeds_n() {
        let pts = [[0.0, 0.0, 0.0], [2.0, 0.0, 0.0]];
        let nn: Vec<usize> = knn(&pts, [1.5, 0.0, 0.0], 4)
            .into_iter()
            .map(|p| p.0)
            .collect();
        assert_eq!(nn, vec![1, 0, 1, 1]);
    }

    #[test]
    fn ball_query_keeps_inside_and_pads_with_nearest() {
        let pts = [
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [3.0, 0.0, 0.0],
            [0.5, 0.0, 0.0],
        ];
        let bq: Vec<usize> = ball_query(&pts, [0.0; 3], 2.0, 5)
            .into_iter()
            .map(|p| p.0)
            .collect();
        assert_eq!(bq, vec![0, 3, 1, 0, 0]);
        // Strictly inside: a point exactly at the radius is out.
        let bq: Vec<usize> = ball_query(&pts, [0.0; 3], 1.0, 3)
            .into_iter()
            .map(|p| p.0)
            .collect();
        assert_eq!(bq, vec![0, 3, 0]);
        // None inside: the nearest point repeated.
        let bq: Vec<usize> = ball_query(&pts, [10.0, 0.0, 0.0], 1.0, 2)
            .into_iter()
            .map(|p| p.0)
            .collect();
        assert_eq!(bq, vec![2, 2]);
    }

    #[test]
    fn ball_query_first_takes_point_order_and_pads_with_the_first() {
        let pts = [
            [3.0, 0.0, 0.0],
            [1.5, 0.0, 0.0],
            [0.0, 0.0, 0.0],
            [0.5, 0.0, 0.0],
            [1.0, 0.0, 0.0],
        ];
        let first = |q: [f32; 3], r: f32, k: usize| -> Vec<usize> {
            ball_query_first(&pts, q, r, k)
                .into_iter()
                .map(|p| p.0)
                .collect()
        };
        // In index order, not by distance: 1 (1.5 m) comes before 2 (0 m).
        assert_eq!(first([0.0; 3], 2.0, 3), vec![1, 2, 3]);
        assert_eq!(first([0.0; 3], 2.0, 6), vec![1, 2, 3, 4, 1, 1]);
        // Strictly inside, as the nearest variant.
        assert_eq!(first([0.0; 3], 1.0, 3), vec![2, 3, 2]);
        // None inside: the nearest point repeated.
        assert_eq!(first([10.0, 0.0, 0.0], 1.0, 2), vec![0, 0]);
    }
}
