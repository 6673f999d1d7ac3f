//! Each classical method on one real VoD frame pair (~250 points after the crop): delft_24 frames
//! 100 → 101 of `../shared/data/vod-real-xyz` (or a synthetic pair when the data is absent).
//! Run: `cargo bench -p ronet-eval --bench baselines`.

use std::hint::black_box;
use std::path::Path;

use criterion::{Criterion, criterion_group, criterion_main};
use ronet_data::geometry::Pose;
use ronet_data::{PreprocessConfig, load_sequences};
use ronet_eval::baselines::cloud::Cloud;
use ronet_eval::baselines::gicp::gicp;
use ronet_eval::baselines::icp::{icp_point_to_plane, icp_point_to_point};
use ronet_eval::baselines::ndt::ndt;
use ronet_eval::baselines::run::load_frames;
use ronet_eval::baselines::{BaselineConfig, Method, odometer};

fn pair() -> (
    ronet_eval::baselines::run::FrameData,
    ronet_eval::baselines::run::FrameData,
) {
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
    let frames = load_frames(
        &seq,
        &PreprocessConfig {
            features: vec![],
            ..Default::default()
        },
        &BaselineConfig::default().input,
    )
    .expect("frames");
    (frames[100].clone(), frames[101].clone())
}

fn bench(c: &mut Criterion) {
    let (a, b) = pair();
    println!("points: {} and {}", a.points.len(), b.points.len());
    let (s, t) = (Cloud::new(a.points.clone()), Cloud::new(b.points.clone()));
    let guess = Pose::identity();
    let cfg = BaselineConfig::default();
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
    // KISS registers against its map: time the second frame after the first built the map.
    c.bench_function("kiss frame (k-d trees built inside)", |bn| {
        bn.iter(|| {
            let mut odo = odometer(Method::Kiss, &cfg);
            odo.push(a.to_frame());
            odo.push(black_box(b.to_frame()))
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
