//! Host kernels of the fused Mamba-1 selective scan (`selective_scan_fn` of mamba_ssm 1.1.1 with
//! `delta_softplus = True`), the reference the naive tensor loop is checked against:
//!
//! ```text
//! Δ_t   = softplus(delta_t + delta_bias)                      [E]
//! h_t   = exp(Δ_t A) ⊙ h_{t−1} + (Δ_t u_t) B_t,  h_{−1} = 0    [E, N]
//! out_t = (h_t C_t + D ⊙ u_t) ⊙ SiLU(z_t)                      [E]
//! ```
//!
//! Fusing the discretisation, the `D` skip and the gate keeps the `[S, L, E, N]` tensors out of
//! memory. The backward recomputes each channel's states and runs the adjoint recurrence
//! `g_t = ∂out/∂h_t + exp(Δ_{t+1} A) ⊙ g_{t+1}` in reverse (Mamba's `selective_scan_bwd`).
//! Sequences run in parallel; `exp` is a vectorisable polynomial (relative error about 1e-7); on
//! x86-64 CPUs with AVX2 or AVX-512 the per-sequence kernels run a build of themselves for it, with
//! fused multiply-add: float rounding away from the baseline build's bits ([`Isa`]).

use rayon::prelude::*;

pub use super::scan_math::fast_exp;
use super::scan_math::{exp_with, lane_sum, madd, sigmoid_with, softplus};
pub(crate) use super::scan_math::{sigmoid, transpose};

/// Sizes of one scan: `s` sequences of `l` steps, `e` channels, `n` states per channel.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ScanDims {
    pub s: usize,
    pub l: usize,
    pub e: usize,
    pub n: usize,
}

/// Row-major inputs: `u`, `delta`, `z` `[S, L, E]`; `delta_bias`, `d` `[E]`; `a` `[E, N]`;
/// `b`, `c` `[S, L, N]`.
#[derive(Debug, Clone, Copy)]
pub struct ScanSlices<'a> {
    pub u: &'a [f32],
    pub delta: &'a [f32],
    pub delta_bias: &'a [f32],
    pub a: &'a [f32],
    pub b: &'a [f32],
    pub c: &'a [f32],
    pub d: &'a [f32],
    pub z: &'a [f32],
}

/// Gradients, laid out like the inputs.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ScanGrads {
    pub u: Vec<f32>,
    pub delta: Vec<f32>,
    pub delta_bias: Vec<f32>,
    pub a: Vec<f32>,
    pub b: Vec<f32>,
    pub c: Vec<f32>,
    pub d: Vec<f32>,
    pub z: Vec<f32>,
}

/// Per-step, per-channel values of one sequence: `Δ` and `SiLU(z)`, `[L, E]`.
#[inline(always)]
fn step_values<const FMA: bool>(
    x: &ScanSlices<'_>,
    seq: usize,
    dims: ScanDims,
) -> (Vec<f32>, Vec<f32>) {
    let (l, e) = (dims.l, dims.e);
    let delta = &x.delta[seq * l * e..][..l * e];
    let z = &x.z[seq * l * e..][..l * e];
    // Row by row, so the bias is a plain slice beside each row and both loops vectorise (a cycled
    // bias iterator does not).
    let mut dt = vec![0.0f32; l * e];
    for (out, row) in dt.chunks_exact_mut(e).zip(delta.chunks_exact(e)) {
        for ((o, &v), &b) in out.iter_mut().zip(row).zip(x.delta_bias) {
            *o = softplus::<FMA>(v + b);
        }
    }
    let mut gate = vec![0.0f32; l * e];
    for (o, &v) in gate.iter_mut().zip(z) {
        *o = v * sigmoid_with::<FMA>(v);
    }
    (dt, gate)
}

/// The forward: `out [S, L, E]`.
pub fn scan_forward(x: &ScanSlices<'_>, dims: ScanDims) -> Vec<f32> {
    let scan = Scan::new(x, dims);
    let mut out = vec![0.0f32; dims.s * dims.l * dims.e];
    out.par_chunks_mut(dims.l * dims.e)
        .enumerate()
        .for_each(|(seq, out)| forward_seq(&scan, seq, out));
    out
}

/// One scan's inputs, with `A` as `[N, E]` so that every inner loop runs over the channels
/// (contiguous, vectorised), and the instruction set its kernels run on.
struct Scan<'a> {
    x: &'a ScanSlices<'a>,
    a_t: Vec<f32>,
    dims: ScanDims,
    isa: Isa,
}

impl<'a> Scan<'a> {
    fn new(x: &'a ScanSlices<'a>, dims: ScanDims) -> Scan<'a> {
        let a_t = transpose(x.a, dims.e, dims.n);
        Scan {
            x,
            a_t,
            dims,
            isa: Isa::best(),
        }
    }
}

/// The builds of the per-sequence kernels: the target's baseline, and on x86-64 AVX2 (8 lanes)
/// and AVX-512 (16 lanes), both with fused multiply-add, where the CPU has them. The kernels
/// reorder no sums (their horizontal sums have eight explicit accumulators in every build), so
/// the two FMA builds give the same bits, and the baseline build those of the same arithmetic
/// with separate products and sums (tested; the two differ by float rounding).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Isa {
    Baseline,
    #[cfg(target_arch = "x86_64")]
    Avx2,
    #[cfg(target_arch = "x86_64")]
    Avx512,
}

impl Isa {
    /// The widest build this CPU runs.
    fn best() -> Isa {
        #[cfg(target_arch = "x86_64")]
        {
            use std::arch::is_x86_feature_detected as has;
            if has!("avx512f") && has!("fma") {
                return Isa::Avx512;
            }
            if has!("avx2") && has!("fma") {
                return Isa::Avx2;
            }
        }
        Isa::Baseline
    }
}

/// [`forward_one`], built for `scan.isa`. (A `#[target_feature]` function around a closure
/// would not do: the closure's body is compiled apart, without the feature.)
fn forward_seq(scan: &Scan<'_>, seq: usize, out: &mut [f32]) {
    match scan.isa {
        Isa::Baseline => forward_one::<false>(scan, seq, out),
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2 => {
            #[target_feature(enable = "avx2,fma")]
            fn avx2(scan: &Scan<'_>, seq: usize, out: &mut [f32]) {
                forward_one::<true>(scan, seq, out)
            }
            // SAFETY: `Isa::best` found AVX2 and FMA on this CPU.
            #[allow(unsafe_code)]
            unsafe {
                avx2(scan, seq, out)
            }
        }
        #[cfg(target_arch = "x86_64")]
        Isa::Avx512 => {
            #[target_feature(enable = "avx512f,fma")]
            fn avx512(scan: &Scan<'_>, seq: usize, out: &mut [f32]) {
                forward_one::<true>(scan, seq, out)
            }
            // SAFETY: `Isa::best` found AVX-512F and FMA on this CPU.
            #[allow(unsafe_code)]
            unsafe {
                avx512(scan, seq, out)
            }
        }
    }
}

/// [`backward_one`], built for `scan.isa`.
fn backward_seq(scan: &Scan<'_>, seq: usize, g_out: &[f32], g: SeqGrads<'_>) {
    match scan.isa {
        Isa::Baseline => backward_one::<false>(scan, seq, g_out, g),
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2 => {
            #[target_feature(enable = "avx2,fma")]
            fn avx2(scan: &Scan<'_>, seq: usize, g_out: &[f32], g: SeqGrads<'_>) {
                backward_one::<true>(scan, seq, g_out, g)
            }
            // SAFETY: `Isa::best` found AVX2 and FMA on this CPU.
            #[allow(unsafe_code)]
            unsafe {
                avx2(scan, seq, g_out, g)
            }
        }
        #[cfg(target_arch = "x86_64")]
        Isa::Avx512 => {
            #[target_feature(enable = "avx512f,fma")]
            fn avx512(scan: &Scan<'_>, seq: usize, g_out: &[f32], g: SeqGrads<'_>) {
                backward_one::<true>(scan, seq, g_out, g)
            }
            // SAFETY: `Isa::best` found AVX-512F and FMA on this CPU.
            #[allow(unsafe_code)]
            unsafe {
                avx512(scan, seq, g_out, g)
            }
        }
    }
}

/// One sequence of the forward into its `out [L, E]`.
#[inline(always)]
fn forward_one<const FMA: bool>(scan: &Scan<'_>, seq: usize, out: &mut [f32]) {
    // The slices by value: read through `scan`, LLVM would have to assume that the writes below
    // could change them, and re-reads them in the inner loops (~20 % slower backward).
    let (x, a_t, dims) = (&{ *scan.x }, scan.a_t.as_slice(), scan.dims);
    let ScanDims { l, e, n, .. } = dims;
    let (dt, gate) = step_values::<FMA>(x, seq, dims);
    let u = &x.u[seq * l * e..][..l * e];
    let (b, c) = (&x.b[seq * l * n..][..l * n], &x.c[seq * l * n..][..l * n]);
    let mut h = vec![0.0f32; n * e]; // [N, E]
    let mut drive = vec![0.0f32; e];
    for t in 0..l {
        let (dt, u) = (&dt[t * e..][..e], &u[t * e..][..e]);
        let y = &mut out[t * e..][..e];
        for (((y, &u), &d), (drive, &dt)) in
            y.iter_mut().zip(u).zip(x.d).zip(drive.iter_mut().zip(dt))
        {
            *y = d * u;
            *drive = dt * u;
        }
        for j in 0..n {
            let (b_j, c_j) = (b[t * n + j], c[t * n + j]);
            let (h, a) = (&mut h[j * e..][..e], &a_t[j * e..][..e]);
            for ((h, y), ((&a, &dt), &drive)) in h
                .iter_mut()
                .zip(y.iter_mut())
                .zip(a.iter().zip(dt).zip(&drive))
            {
                *h = madd::<FMA>(exp_with::<FMA>(dt * a), *h, drive * b_j);
                *y = madd::<FMA>(*h, c_j, *y);
            }
        }
        for (y, &g) in y.iter_mut().zip(&gate[t * e..][..e]) {
            *y *= g;
        }
    }
}

/// Sequences per partial sum of the shared (per-channel) gradients. The partial sums are added in
/// block order, so the result does not depend on how rayon schedules the blocks: training is
/// bitwise reproducible, which `--resume` relies on.
pub(crate) const SUM_BLOCK: usize = 8;

/// Adds per-block partial sums in their order.
pub(crate) fn sum_in_order(parts: Vec<Vec<f32>>, len: usize) -> Vec<f32> {
    let mut total = vec![0.0f32; len];
    for part in parts {
        total.iter_mut().zip(part).for_each(|(t, p)| *t += p);
    }
    total
}

/// The backward for `grad_out [S, L, E]`.
pub fn scan_backward(x: &ScanSlices<'_>, grad_out: &[f32], dims: ScanDims) -> ScanGrads {
    let ScanDims { l, e, n, .. } = dims;
    let scan = Scan::new(x, dims);
    let mut g = ScanGrads::zeroed(dims);
    // Per-channel gradients summed over sequences: [dA as [N, E] | dD (E) | d delta_bias (E)].
    let shared_len = e * n + 2 * e;
    let (ble, bln) = (SUM_BLOCK * l * e, SUM_BLOCK * l * n);
    let parts: Vec<Vec<f32>> =
        g.u.par_chunks_mut(ble)
            .zip(g.delta.par_chunks_mut(ble))
            .zip(g.z.par_chunks_mut(ble))
            .zip(g.b.par_chunks_mut(bln).zip(g.c.par_chunks_mut(bln)))
            .enumerate()
            .map(|(block, (((gu, gd), gz), (gb, gc)))| {
                let mut shared = vec![0.0f32; shared_len];
                let seqs = gu
                    .chunks_mut(l * e)
                    .zip(gd.chunks_mut(l * e))
                    .zip(gz.chunks_mut(l * e))
                    .zip(gb.chunks_mut(l * n).zip(gc.chunks_mut(l * n)));
                for (i, (((gu, gd), gz), (gb, gc))) in seqs.enumerate() {
                    let seq = block * SUM_BLOCK + i;
                    let out = SeqGrads {
                        u: gu,
                        delta: gd,
                        z: gz,
                        b: gb,
                        c: gc,
                        shared: &mut shared,
                    };
                    let g_out = &grad_out[seq * l * e..][..l * e];
                    backward_seq(&scan, seq, g_out, out);
                }
                shared
            })
            .collect();
    g.set_shared(&sum_in_order(parts, shared_len), dims);
    g
}

impl ScanGrads {
    /// The per-sequence gradients zeroed, the per-channel ones empty.
    fn zeroed(dims: ScanDims) -> ScanGrads {
        let ScanDims { s, l, e, n } = dims;
        ScanGrads {
            u: vec![0.0; s * l * e],
            delta: vec![0.0; s * l * e],
            b: vec![0.0; s * l * n],
            c: vec![0.0; s * l * n],
            z: vec![0.0; s * l * e],
            ..ScanGrads::default()
        }
    }

    /// The per-channel gradients from their sum over the sequences,
    /// `[dA as [N, E] | dD (E) | d delta_bias (E)]`.
    fn set_shared(&mut self, shared: &[f32], dims: ScanDims) {
        let ScanDims { e, n, .. } = dims;
        self.a = transpose(&shared[..e * n], n, e);
        self.d = shared[e * n..e * n + e].to_vec();
        self.delta_bias = shared[e * n + e..].to_vec();
    }
}

struct SeqGrads<'a> {
    u: &'a mut [f32],
    delta: &'a mut [f32],
    z: &'a mut [f32],
    b: &'a mut [f32],
    c: &'a mut [f32],
    /// `[dA as [N, E] | dD (E) | d delta_bias (E)]`.
    shared: &'a mut [f32],
}

/// One sequence of the backward for its `g_out [L, E]`: its gradients into `g`, the per-channel
/// ones added to `g.shared`.
#[inline(always)]
fn backward_one<const FMA: bool>(scan: &Scan<'_>, seq: usize, g_out: &[f32], g: SeqGrads<'_>) {
    // The slices by value: read through `scan`, LLVM would have to assume that the writes below
    // could change them, and re-reads them in the inner loops (~20 % slower backward).
    let (x, a_t, dims) = (&{ *scan.x }, scan.a_t.as_slice(), scan.dims);
    let ScanDims { l, e, n, .. } = dims;
    let (dt, gate) = step_values::<FMA>(x, seq, dims);
    let u = &x.u[seq * l * e..][..l * e];
    let (delta_in, z) = (
        &x.delta[seq * l * e..][..l * e],
        &x.z[seq * l * e..][..l * e],
    );
    let (b, c) = (&x.b[seq * l * n..][..l * n], &x.c[seq * l * n..][..l * n]);
    let (shared_a, rest) = g.shared.split_at_mut(e * n);
    let (shared_d, shared_bias) = rest.split_at_mut(e);
    let ne = n * e;
    // hs[t] = h_{t−1} ([N, E], hs[0] = 0), hs[t + 1] = h_t; decay[t] = exp(Δ_t A).
    let (mut hs, mut decay) = (vec![0.0f32; (l + 1) * ne], vec![0.0f32; l * ne]);
    for t in 0..l {
        let (before, after) = hs.split_at_mut((t + 1) * ne);
        let (h_prev, h_t) = (&before[t * ne..], &mut after[..ne]);
        let (dt, u) = (&dt[t * e..][..e], &u[t * e..][..e]);
        for j in 0..n {
            let b_j = b[t * n + j];
            let rows = (
                &h_prev[j * e..][..e],
                &mut h_t[j * e..][..e],
                &mut decay[t * ne + j * e..][..e],
            );
            for (((&prev, h), dec), ((&a, &dt), &u)) in rows
                .0
                .iter()
                .zip(rows.1)
                .zip(rows.2)
                .zip(a_t[j * e..][..e].iter().zip(dt).zip(u))
            {
                *dec = exp_with::<FMA>(dt * a);
                *h = madd::<FMA>(*dec, prev, dt * u * b_j);
            }
        }
    }
    let mut carry = vec![0.0f32; ne]; // exp(Δ_{t+1} A) ⊙ ∂/∂h_{t+1}, [N, E]
    let (mut gy, mut g_delta, mut g_u) = (vec![0.0f32; e], vec![0.0f32; e], vec![0.0f32; e]);
    let (mut tmp_c, mut tmp_b, mut y0) = (vec![0.0f32; e], vec![0.0f32; e], vec![0.0f32; e]);
    for t in (0..l).rev() {
        let i0 = t * e;
        let (dt, u_t) = (&dt[i0..][..e], &u[i0..][..e]);
        let (h_prev, h_t) = (&hs[t * ne..][..ne], &hs[(t + 1) * ne..][..ne]);
        // out = y1 · SiLU(z), y1 = h_t C_t + D u. The sum over the states runs over rows of h_t
        // (contiguous in the channels), in the order of j.
        y0.fill(0.0);
        for j in 0..n {
            let c_j = c[t * n + j];
            for (y, &h) in y0.iter_mut().zip(&h_t[j * e..][..e]) {
                *y = madd::<FMA>(h, c_j, *y);
            }
        }
        let gate_in = GateStep {
            y0: &y0,
            d: x.d,
            u: u_t,
            z: &z[i0..][..e],
            g_out: &g_out[i0..][..e],
            gate: &gate[i0..][..e],
        };
        gate_backward::<FMA>(
            gate_in,
            &mut g.z[i0..][..e],
            &mut gy,
            shared_d,
            &mut g_u,
            &mut g_delta,
        );
        for j in 0..n {
            let (b_j, c_j) = (b[t * n + j], c[t * n + j]);
            let r = j * e..(j + 1) * e;
            let rows = StateRows {
                h_prev: &h_prev[r.clone()],
                h: &h_t[r.clone()],
                decay: &decay[t * ne..][r.clone()],
                a: &a_t[r.clone()],
                dt,
                u: u_t,
                gy: &gy,
            };
            let (carry, shared_a) = (&mut carry[r.clone()], &mut shared_a[r]);
            state_backward::<FMA>(
                rows,
                (b_j, c_j),
                carry,
                shared_a,
                &mut g_delta,
                &mut g_u,
                &mut tmp_c,
                &mut tmp_b,
            );
            g.c[t * n + j] = lane_sum(&tmp_c);
            g.b[t * n + j] = lane_sum(&tmp_b);
        }
        delta_backward::<FMA>(
            (&g_delta, &g_u),
            (&delta_in[i0..][..e], x.delta_bias),
            &mut g.delta[i0..][..e],
            shared_bias,
            &mut g.u[i0..][..e],
        );
    }
}

/// The softplus of one step, backward: `Δ = softplus(delta + bias)`, so `∂delta = ∂Δ ·
/// σ(delta + bias)`, which is also added to `∂bias`; `∂u` is copied out. Separate output
/// arguments, as in [`gate_backward`].
#[inline(always)]
fn delta_backward<const FMA: bool>(
    (g_dt, g_u): (&[f32], &[f32]),
    (delta, bias): (&[f32], &[f32]),
    g_delta: &mut [f32],
    g_bias: &mut [f32],
    g_u_out: &mut [f32],
) {
    let e = g_delta.len();
    let (g_dt, g_u, delta, bias) = (&g_dt[..e], &g_u[..e], &delta[..e], &bias[..e]);
    let (g_bias, g_u_out) = (&mut g_bias[..e], &mut g_u_out[..e]);
    for ch in 0..e {
        g_delta[ch] = g_dt[ch] * sigmoid_with::<FMA>(delta[ch] + bias[ch]);
        g_bias[ch] += g_delta[ch];
        g_u_out[ch] = g_u[ch];
    }
}

/// One step's per-channel inputs to [`gate_backward`], each `[E]`.
struct GateStep<'a> {
    y0: &'a [f32],
    d: &'a [f32],
    u: &'a [f32],
    z: &'a [f32],
    g_out: &'a [f32],
    gate: &'a [f32],
}

/// The gate and the `D` skip of one step, backward: `out = y1 · SiLU(z)`, `y1 = y0 + D u`,
/// `SiLU'(z) = σ(z)(1 + z(1 − σ(z)))`. Writes `∂z`, `gy = ∂out/∂y1`, starts `∂u` and `∂Δ`, adds
/// `∂D`. The outputs are separate arguments so that LLVM knows they do not overlap (it keeps
/// that when it inlines the function) and vectorises the loop without run-time overlap checks.
#[inline(always)]
fn gate_backward<const FMA: bool>(
    x: GateStep<'_>,
    g_z: &mut [f32],
    gy: &mut [f32],
    shared_d: &mut [f32],
    g_u: &mut [f32],
    g_delta: &mut [f32],
) {
    let e = g_z.len();
    let (y0, d, u, z, g_out, gate) = (
        &x.y0[..e],
        &x.d[..e],
        &x.u[..e],
        &x.z[..e],
        &x.g_out[..e],
        &x.gate[..e],
    );
    let (gy, shared_d, g_u, g_delta) = (
        &mut gy[..e],
        &mut shared_d[..e],
        &mut g_u[..e],
        &mut g_delta[..e],
    );
    for ch in 0..e {
        let y1 = madd::<FMA>(d[ch], u[ch], y0[ch]);
        let (zi, go) = (z[ch], g_out[ch]);
        let sig = sigmoid_with::<FMA>(zi);
        g_z[ch] = go * y1 * sig * madd::<FMA>(zi, 1.0 - sig, 1.0);
        gy[ch] = go * gate[ch];
        shared_d[ch] = madd::<FMA>(gy[ch], u[ch], shared_d[ch]);
        g_u[ch] = gy[ch] * d[ch];
        g_delta[ch] = 0.0;
    }
}

/// One state's rows of one step, each `[E]`: `h_{t−1}`, `h_t`, `exp(Δ_t A)`, `A`, and the step's
/// `Δ`, `u` and `gy`.
struct StateRows<'a> {
    h_prev: &'a [f32],
    h: &'a [f32],
    decay: &'a [f32],
    a: &'a [f32],
    dt: &'a [f32],
    u: &'a [f32],
    gy: &'a [f32],
}

/// One state `j` of one step, backward, for `(B_t[j], C_t[j])`: `∂h_t = gy C + carry`, adds
/// `∂Δ`, `∂u` and `∂A`, writes the terms of `∂C_t[j]`, `∂B_t[j]` per channel and the next
/// `carry = exp(Δ_t A) ⊙ ∂h_t`. Separate output arguments, as in [`gate_backward`].
#[inline(always)]
#[allow(clippy::too_many_arguments)] // each output its own argument: see gate_backward
fn state_backward<const FMA: bool>(
    x: StateRows<'_>,
    (b_j, c_j): (f32, f32),
    carry: &mut [f32],
    shared_a: &mut [f32],
    g_delta: &mut [f32],
    g_u: &mut [f32],
    tmp_c: &mut [f32],
    tmp_b: &mut [f32],
) {
    let e = carry.len();
    let (h_prev, h, decay, a, dt, u, gy) = (
        &x.h_prev[..e],
        &x.h[..e],
        &x.decay[..e],
        &x.a[..e],
        &x.dt[..e],
        &x.u[..e],
        &x.gy[..e],
    );
    let (shared_a, g_delta, g_u, tmp_c, tmp_b) = (
        &mut shared_a[..e],
        &mut g_delta[..e],
        &mut g_u[..e],
        &mut tmp_c[..e],
        &mut tmp_b[..e],
    );
    for ch in 0..e {
        let gh = madd::<FMA>(gy[ch], c_j, carry[ch]);
        tmp_c[ch] = gy[ch] * h[ch];
        let dec = decay[ch];
        let g_exponent = gh * h_prev[ch] * dec; // ∂/∂(Δ A) of exp(Δ A) h_{t−1}
        g_delta[ch] += madd::<FMA>(g_exponent, a[ch], gh * b_j * u[ch]);
        shared_a[ch] = madd::<FMA>(g_exponent, dt[ch], shared_a[ch]);
        tmp_b[ch] = gh * dt[ch] * u[ch];
        g_u[ch] = madd::<FMA>(gh * dt[ch], b_j, g_u[ch]);
        carry[ch] = dec * gh;
    }
}

#[cfg(test)]
#[path = "scan_tests.rs"]
pub(crate) mod tests;
