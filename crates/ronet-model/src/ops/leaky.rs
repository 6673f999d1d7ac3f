//! Host kernels of LeakyReLU, `out = x` where `x ≥ 0`, else `slope · x` (0 < slope < 1), and its
//! backward from the output (whose sign is the input's). Burn's version is three passes forward (a
//! comparison, a scaled copy, a masked select) and three backward, on one thread; here one each,
//! on every core.

use rayon::prelude::*;

/// Elements per parallel task.
const CHUNK: usize = 64 * 1024;

pub fn leaky_forward(x: &[f32], slope: f32) -> Vec<f32> {
    let mut out = vec![0.0f32; x.len()];
    out.par_chunks_mut(CHUNK)
        .zip(x.par_chunks(CHUNK))
        .for_each(|(out, x)| {
            for (o, &v) in out.iter_mut().zip(x) {
                *o = if v < 0.0 { v * slope } else { v };
            }
        });
    out
}

/// `∂x` for `grad_out`, from the forward's output.
pub fn leaky_backward(out: &[f32], grad_out: &[f32], slope: f32) -> Vec<f32> {
    assert_eq!(
        out.len(),
        grad_out.len(),
        "leaky relu backward: sizes differ"
    );
    let mut gx = vec![0.0f32; out.len()];
    gx.par_chunks_mut(CHUNK)
        .zip(out.par_chunks(CHUNK).zip(grad_out.par_chunks(CHUNK)))
        .for_each(|(gx, (out, grad))| {
            for ((g, &o), &go) in gx.iter_mut().zip(out).zip(grad) {
                *g = if o < 0.0 { go * slope } else { go };
            }
        });
    gx
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn slope_below_zero_identity_above() {
        let x = [-2.0, -0.5, 0.0, 0.25, 3.0];
        assert_eq!(leaky_forward(&x, 0.1), [-0.2, -0.05, 0.0, 0.25, 3.0]);
        let out = leaky_forward(&x, 0.1);
        // Gradient 1 at x = 0, as Burn's (its mask is x < 0).
        assert_eq!(
            leaky_backward(&out, &[1.0; 5], 0.1),
            [0.1, 0.1, 1.0, 1.0, 1.0]
        );
    }
}
