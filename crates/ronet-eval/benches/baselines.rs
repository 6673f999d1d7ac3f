//! Each classical method on one real VoD frame pair (~250 points after the crop): delft_24 frames
//! 100 → 101 of `../shared/data/vod-real-xyz` (or a synthetic pair when the data is absent); KISS
//! and kiss-doppler on one frame against the local map of the 61 before it (kiss-doppler on a
//! synthetic drive, which has v_r: the real VoD clips are xyz only).
//! Run: `cargo bench -p ronet-eval --bench baselines`.

use std::hint::black_box;
use std::path::Path;
use std::time::{Duration, Instant};

use criterion::{Criterion, criterion_group, criterion_main};
use ronet_data::geometry::Pose;
use ronet_data::{CropConfig, load_sequences};
use ronet_eval::baselines::cloud::Cloud;
use ronet_eval::baselines::gicp::gicp;
use ronet_eval::baselines::icp::{icp_point_to_plane, icp_point_to_point};
use ronet_eval::baselines::ndt::ndt;
use ronet_eval::baselines::{BaselineConfig, Method, RadarFrame, odometer};
use ronet_eval::odometry::{Odometer, Scan, read_scans};

/// Frames 40..=101 of the real clip delft_24, or of a synthetic drive when the data is absent.
fn frames() -> Vec<Scan> {
    let real =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/vod-real-xyz/delft_24");
    let dir;
    let root = if real.is_dir() {
        real
    } else {
        eprintln!("vod-real-xyz not found; benchmarking a synthetic pair instead");
        dir = tempfile::tempdir().expect("temp dir");
        let options = ronet_data::synth::SynthOptions::vod_like(1, 120, 0);
        ronet_data::synth::generate(&dir.path().join("s"), &options, false).expect("synth");
        dir.path().join("s")
    };
    let seq = load_sequences(&root)
        .expect("sequence loads")
        .sequences
        .remove(0);
    let frames = read_scans(&seq, &CropConfig::default()).expect("frames");
    frames[40..=101].to_vec()
}

/// 62 frames of a synthetic VoD-like drive, with radial velocities.
fn doppler_frames() -> Vec<Scan> {
    let dir = tempfile::tempdir().expect("temp dir");
    let options = ronet_data::synth::SynthOptions::vod_like(1, 62, 0);
    ronet_data::synth::generate(&dir.path().join("s"), &options, false).expect("synth");
    let seq = load_sequences(&dir.path().join("s"))
        .expect("sequence loads")
        .sequences
        .remove(0);
    read_scans(&seq, &CropConfig::default()).expect("frames")
}

/// The odometer's time for the last of `frames` after the others built its map: what
/// `ronet-eval` times, the method's sampling of the cropped scan included.
fn warm_frame(c: &mut Criterion, name: &str, method: Method, frames: &[Scan]) {
    let cfg = BaselineConfig::default();
    let (last, before) = frames.split_last().expect("frames");
    c.bench_function(name, |bn| {
        bn.iter_custom(|iters| {
            let mut total = Duration::ZERO;
            for _ in 0..iters {
                let mut odo = odometer(method, &cfg).expect("a method without a mean step");
                for f in before {
                    odo.push(f).expect("a step");
                }
                let start = Instant::now();
                black_box(odo.push(black_box(last)).expect("a step"));
                total += start.elapsed();
            }
            total
        })
    });
}

fn bench(c: &mut Criterion) {
    let all = frames();
    let cfg = BaselineConfig::default();
    let sampled = |scan: &Scan| RadarFrame::sampled(&scan.cloud, &cfg.input, scan.time_s).cloud;
    let (s, t): (Cloud, Cloud) = (sampled(&all[60]), sampled(&all[61]));
    println!("points: {} and {}", s.len(), t.len());
    let guess = Pose::identity();
    c.bench_function("icp-po2po pair", |bn| {
        bn.iter(|| icp_point_to_point(black_box(&s), &t, &guess, &cfg.icp_po2po))
    });
    c.bench_function("icp-po2pl pair", |bn| {
        bn.iter(|| icp_point_to_plane(black_box(&s), &t, &guess, &cfg.icp_po2pl))
    });
    c.bench_function("gicp pair", |bn| {
        bn.iter(|| gicp(black_box(&s), &t, &guess, &cfg.gicp))
    });
    c.bench_function("ndt pair", |bn| {
        bn.iter(|| ndt(black_box(&s), &t.points, &guess, &cfg.ndt))
    });
    let doppler = doppler_frames();
    println!(
        "kiss-doppler frame: {} points, v_r {}",
        doppler[61].cloud.len(),
        doppler[61].cloud.column(ronet_data::Field::Vr).is_some()
    );
    warm_frame(c, "kiss frame, warm map", Method::Kiss, &all);
    warm_frame(
        c,
        "kiss-doppler frame, warm map",
        Method::KissDoppler,
        &doppler,
    );
}

criterion_group!(benches, bench);
criterion_main!(benches);
