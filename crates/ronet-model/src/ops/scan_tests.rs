//! Tests of `scan.rs`.

use super::*;

/// Deterministic values in (−1, 1).
pub(crate) fn values(len: usize, seed: u32) -> Vec<f32> {
    let mut state = seed.wrapping_mul(2_654_435_761).max(1);
    (0..len)
        .map(|_| {
            state ^= state << 13;
            state ^= state >> 17;
            state ^= state << 5;
            (state as f32 / u32::MAX as f32) * 2.0 - 1.0
        })
        .collect()
}

/// Every build of the kernels this CPU runs ([`Isa`]) against the same bodies inlined here,
/// built for the baseline target, with the build's arithmetic, and the parallel drivers
/// against them: every output and gradient bit for bit. E = 37 leaves tails of every vector
/// width.
#[test]
fn every_vector_build_gives_the_bits_of_its_arithmetic() {
    let dims = ScanDims {
        s: 3,
        l: 7,
        e: 37,
        n: 5,
    };
    let ScanDims { s, l, e, n } = dims;
    let seqs = |w: usize, seed: u32| values(s * l * w, seed);
    let a: Vec<f32> = values(e * n, 4)
        .iter()
        .map(|v| -1.5 * v.abs() - 0.1)
        .collect();
    let (u, delta, b, c, z) = (seqs(e, 1), seqs(e, 2), seqs(n, 5), seqs(n, 6), seqs(e, 8));
    let (delta_bias, d, g_out) = (values(e, 3), values(e, 7), seqs(e, 9));
    let x = ScanSlices {
        u: &u,
        delta: &delta,
        delta_bias: &delta_bias,
        a: &a,
        b: &b,
        c: &c,
        d: &d,
        z: &z,
    };
    let bits = |v: &[f32]| v.iter().map(|f| f.to_bits()).collect::<Vec<_>>();
    let all = |g: &ScanGrads| {
        [&g.u, &g.delta, &g.delta_bias, &g.a, &g.b, &g.c, &g.d, &g.z].map(|v| bits(v))
    };
    assert!(
        s <= SUM_BLOCK,
        "one block: its shared sums run in sequence order"
    );
    // The forward and backward, one sequence after another, with `run` per sequence.
    let forward = |run: &dyn Fn(usize, &mut [f32])| {
        let mut out = vec![0.0f32; s * l * e];
        for (seq, out) in out.chunks_mut(l * e).enumerate() {
            run(seq, out);
        }
        out
    };
    let backward = |run: &dyn Fn(usize, &[f32], SeqGrads<'_>)| {
        let mut g = ScanGrads::zeroed(dims);
        let mut shared = vec![0.0f32; e * n + 2 * e];
        for seq in 0..s {
            let (le, ln) = (
                seq * l * e..(seq + 1) * l * e,
                seq * l * n..(seq + 1) * l * n,
            );
            let out = SeqGrads {
                u: &mut g.u[le.clone()],
                delta: &mut g.delta[le.clone()],
                z: &mut g.z[le.clone()],
                b: &mut g.b[ln.clone()],
                c: &mut g.c[ln],
                shared: &mut shared,
            };
            run(seq, &g_out[le], out);
        }
        g.set_shared(&sum_in_order(vec![shared], e * n + 2 * e), dims);
        g
    };

    // The references, inlined here and built for the baseline target: with separate products
    // and sums, and with them fused (`f32::mul_add`, correctly rounded in software).
    let scan = Scan::new(&x, dims);
    let separate = (
        forward(&|seq, out| forward_one::<false>(&scan, seq, out)),
        backward(&|seq, g_out, g| backward_one::<false>(&scan, seq, g_out, g)),
    );
    let fused = (
        forward(&|seq, out| forward_one::<true>(&scan, seq, out)),
        backward(&|seq, g_out, g| backward_one::<true>(&scan, seq, g_out, g)),
    );
    // The two arithmetics agree to float rounding.
    let close = |a: &[f32], b: &[f32], what: &str| {
        let scale = a.iter().fold(0.0f32, |m, v| m.max(v.abs())).max(1e-6);
        let worst = a
            .iter()
            .zip(b)
            .fold(0.0f32, |m, (x, y)| m.max((x - y).abs()));
        assert!(
            worst <= 1e-5 * scale,
            "{what}: fused and separate differ by {worst} (scale {scale})"
        );
    };
    close(&separate.0, &fused.0, "out");
    for (i, (a, b)) in all(&separate.1).iter().zip(all(&fused.1)).enumerate() {
        let (a, b) = (
            a.iter().map(|&v| f32::from_bits(v)),
            b.iter().map(|&v| f32::from_bits(v)),
        );
        close(
            &a.collect::<Vec<_>>(),
            &b.collect::<Vec<_>>(),
            &format!("gradient {i}"),
        );
    }
    let mut builds = vec![Isa::Baseline];
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::is_x86_feature_detected as has;
        if has!("avx2") && has!("fma") {
            builds.push(Isa::Avx2);
        }
        if has!("avx512f") && has!("fma") {
            builds.push(Isa::Avx512);
        }
    }
    assert!(builds.contains(&Isa::best()));
    let want = |isa: Isa| {
        if isa == Isa::Baseline {
            &separate
        } else {
            &fused
        }
    };
    for isa in builds {
        let scan = Scan {
            isa,
            ..Scan::new(&x, dims)
        };
        let out = forward(&|seq, out| forward_seq(&scan, seq, out));
        assert_eq!(bits(&out), bits(&want(isa).0), "{isa:?} forward");
        let grads = backward(&|seq, g_out, g| backward_seq(&scan, seq, g_out, g));
        assert_eq!(all(&grads), all(&want(isa).1), "{isa:?} backward");
    }
    let best = want(Isa::best());
    assert_eq!(bits(&scan_forward(&x, dims)), bits(&best.0));
    assert_eq!(all(&scan_backward(&x, &g_out, dims)), all(&best.1));
}

#[test]
fn fast_exp_is_accurate_over_the_useful_range() {
    check_exp_and_softplus(exp_with::<false>, softplus::<false>);
    check_exp_and_softplus(exp_with::<true>, softplus::<true>);
}

fn check_exp_and_softplus(exp: fn(f32) -> f32, softplus: fn(f32) -> f32) {
    let mut worst = 0.0f64;
    for i in -8700..=8800 {
        let x = i as f32 * 0.01;
        let (got, want) = (exp(x) as f64, (x as f64).exp());
        worst = worst.max(((got - want) / want).abs());
    }
    assert!(worst < 4e-7, "relative error {worst}");
    assert_eq!(exp(-1000.0), exp(-87.0)); // clamped, never NaN or denormal garbage
    for i in -3000..=3000 {
        let x = i as f32 * 0.01;
        let want = if x > 20.0 {
            x as f64
        } else {
            (x as f64).exp().ln_1p()
        };
        let got = softplus(x) as f64;
        assert!(
            (got - want).abs() <= 5e-7 * want.max(1e-3),
            "softplus({x}) = {got}, want {want}"
        );
    }
}
