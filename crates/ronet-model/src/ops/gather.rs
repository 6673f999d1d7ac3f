//! Host kernels of a row gather, `out[m] = values[index[m]]` for `values [R, C]`, and its backward,
//! `∂values[r] = Σ_{m: index[m] = r} ∂out[m]`. Burn's `select` backward adds the rows one after
//! another on one thread into a fresh zeroed tensor; here each destination row sums its own
//! sources, rows in parallel, in the same order (ascending `m`, from zero), so the sums are the
//! same bits.

use rayon::prelude::*;

/// Rows per parallel task.
const ROWS_PER_TASK: usize = 256;

/// `values [R, C]` rows picked by `index [M]` → `[M, C]`.
pub fn gather_forward(values: &[f32], channels: usize, index: &[usize]) -> Vec<f32> {
    let rows = values.len() / channels.max(1);
    if channels == 0 {
        return Vec::new();
    }
    if let Some(&bad) = index.iter().find(|&&i| i >= rows) {
        panic!("gather: row {bad} of {rows}");
    }
    // Every row is written once, so the output is not zeroed first (a pass over it on one
    // thread, 1.4 % of a `paper` forward).
    let len = index.len() * channels;
    let mut out = Vec::<f32>::with_capacity(len);
    out.spare_capacity_mut()[..len]
        .par_chunks_mut(ROWS_PER_TASK * channels)
        .zip(index.par_chunks(ROWS_PER_TASK))
        .for_each(|(out, index)| {
            for (row, &i) in out.chunks_exact_mut(channels).zip(index) {
                row.write_copy_of_slice(&values[i * channels..][..channels]);
            }
        });
    // SAFETY: the loop above wrote all `len` elements: `index.len()` rows of `channels`.
    #[allow(unsafe_code)]
    unsafe {
        out.set_len(len)
    };
    out
}

/// `∂values [R, C]` for `grad_out [M, C]`.
pub fn gather_backward(
    grad_out: &[f32],
    channels: usize,
    index: &[usize],
    rows: usize,
) -> Vec<f32> {
    let mut grad = vec![0.0f32; rows * channels];
    if channels == 0 {
        return grad;
    }
    // The sources of each destination row, in ascending order (a counting sort).
    let mut start = vec![0usize; rows + 1];
    for &i in index {
        assert!(i < rows, "gather: row {i} of {rows}");
        start[i + 1] += 1;
    }
    for r in 0..rows {
        start[r + 1] += start[r];
    }
    let mut next = start.clone();
    let mut sources = vec![0usize; index.len()];
    for (m, &i) in index.iter().enumerate() {
        sources[next[i]] = m;
        next[i] += 1;
    }
    grad.par_chunks_mut(ROWS_PER_TASK * channels)
        .enumerate()
        .for_each(|(task, grad)| {
            for (k, row) in grad.chunks_exact_mut(channels).enumerate() {
                let r = task * ROWS_PER_TASK + k;
                for &m in &sources[start[r]..start[r + 1]] {
                    let src = &grad_out[m * channels..][..channels];
                    row.iter_mut().zip(src).for_each(|(g, s)| *g += s);
                }
            }
        });
    grad
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn picks_rows_and_adds_gradients_in_source_order() {
        let values = [0.0, 1.0, 10.0, 11.0, 20.0, 21.0];
        let index = [2, 0, 2, 2];
        assert_eq!(
            gather_forward(&values, 2, &index),
            [20.0, 21.0, 0.0, 1.0, 20.0, 21.0, 20.0, 21.0]
        );
        let grad_out = [1.0, 2.0, 3.0, 4.0, 1e8, 1.0, -1e8, 1.0];
        // Row 2 gets ((0 + 1) + 1e8) − 1e8 = 0 in f32 (source order), not 1.
        let sequential = {
            let mut g = [0.0f32; 6];
            for (m, &i) in index.iter().enumerate() {
                g[2 * i] += grad_out[2 * m];
                g[2 * i + 1] += grad_out[2 * m + 1];
            }
            g
        };
        assert_eq!(gather_backward(&grad_out, 2, &index, 3), sequential);
        assert_eq!(sequential[4], 0.0);
    }
}
