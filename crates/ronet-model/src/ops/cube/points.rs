//! FPS, kNN and ball query kernels.

use cubecl::prelude::*;

#[cube]
pub(crate) fn squared_distance<F: Float>(points: &Tensor<F>, i: usize, x: F, y: F, z: F) -> F {
    let dx = points[i * 3] - x;
    let dy = points[i * 3 + 1] - y;
    let dz = points[i * 3 + 2] - z;
    dx * dx + dy * dy + dz * dz
}

/// FPS of cloud `CUBE_POS_X` (see `ronet_data::neighbors::fps_cycled`).
#[cube(launch)]
pub(crate) fn fps_kernel<F: Float, I: Int>(
    points: &Tensor<F>,
    dist: &mut Tensor<F>,
    out: &mut Tensor<I>,
    #[comptime] block: usize,
    #[define(F, I)] _dtypes: [ElemType; 2],
) {
    let b = CUBE_POS_X as usize;
    let tid = UNIT_POS_X as usize;
    let n = points.shape(1);
    let m = out.shape(1);
    let cloud = b * n;
    let mut sd = Shared::<[F]>::new_slice(block);
    let mut si = Shared::<[u32]>::new_slice(block);
    let mut j = tid;
    while j < n {
        dist[cloud + j] = F::new(3.0e38);
        j += block;
    }
    let mut picks = m;
    if n < m {
        picks = n;
    }
    let mut far = 0u32;
    for k in 0..picks {
        if tid == 0 {
            out[b * m + k] = I::cast_from(far);
        }
        let f = cloud + far as usize;
        let px = points[f * 3];
        let py = points[f * 3 + 1];
        let pz = points[f * 3 + 2];
        let mut best_d = F::new(-1.0);
        let mut best_i = u32::cast_from(n);
        let mut j = tid;
        while j < n {
            let d = squared_distance::<F>(points, cloud + j, px, py, pz);
            let mut dj = dist[cloud + j];
            if d < dj {
                dj = d;
                dist[cloud + j] = d;
            }
            if dj > best_d {
                best_d = dj;
                best_i = j as u32;
            }
            j += block;
        }
        sd[tid] = best_d;
        si[tid] = best_i;
        sync_cube();
        let mut stride = (block / 2).runtime();
        while stride > 0 {
            if tid < stride {
                let od = sd[tid + stride];
                let oi = si[tid + stride];
                let md = sd[tid];
                let mi = si[tid];
                if od > md || (od == md && oi < mi) {
                    sd[tid] = od;
                    si[tid] = oi;
                }
            }
            sync_cube();
            stride /= 2;
        }
        far = si[0];
        sync_cube();
    }
    // m > n: the whole FPS order again and again.
    if tid == 0 {
        let mut k = picks;
        while k < m {
            out[b * m + k] = out[b * m + k - n];
            k += 1;
        }
    }
}

/// The `k` nearest points of query `ABSOLUTE_POS` with `d² < max_d2`, nearest first, lower index on
/// ties (or with `first_in_order` the first `k` in point order), padded with the first of them;
/// with none inside, the nearest point of all `k` times (see
/// `ronet_data::neighbors::{knn, knn_excluding, ball_query, ball_query_first}`).
#[cube(launch)]
pub(crate) fn neighbors_kernel<F: Float, I: Int>(
    points: &Tensor<F>,
    queries: &Tensor<F>,
    out: &mut Tensor<I>,
    max_d2: f32,
    #[comptime] k: usize,
    #[comptime] exclude_self: bool,
    #[comptime] first_in_order: bool,
    #[define(F, I)] _dtypes: [ElemType; 2],
) {
    let pos = ABSOLUTE_POS;
    let n = points.shape(1);
    let q = queries.shape(1);
    if pos >= queries.shape(0) * q {
        terminate!();
    }
    let cloud = (pos / q) * n;
    let own = pos % q;
    let qx = queries[pos * 3];
    let qy = queries[pos * 3 + 1];
    let qz = queries[pos * 3 + 2];
    let limit = F::cast_from(max_d2);
    let mut bd = Array::<F>::new(k);
    let mut bi = Array::<u32>::new(k);
    let mut count = 0usize;
    let mut near_d = F::new(3.0e38);
    let mut near_i = 0u32;
    for i in 0..n {
        let mut allowed = true;
        if exclude_self {
            allowed = i != own;
        }
        if allowed {
            let d = squared_distance::<F>(points, cloud + i, qx, qy, qz);
            if d < near_d {
                near_d = d;
                near_i = i as u32;
            }
            if first_in_order {
                if d < limit && count < k {
                    bd[count] = d;
                    bi[count] = i as u32;
                    count += 1;
                }
            } else if d < limit && (count < k || d < bd[k - 1]) {
                let mut j = count;
                if count == k {
                    j = k - 1;
                }
                loop {
                    if j == 0 {
                        break;
                    }
                    if bd[j - 1] <= d {
                        break;
                    }
                    bd[j] = bd[j - 1];
                    bi[j] = bi[j - 1];
                    j -= 1;
                }
                bd[j] = d;
                bi[j] = i as u32;
                if count < k {
                    count += 1;
                }
            }
        }
    }
    for j in 0..k {
        let mut idx = near_i;
        if count > 0 {
            idx = bi[0];
            if j < count {
                idx = bi[j];
            }
        }
        out[pos * k + j] = I::cast_from(idx);
    }
}
