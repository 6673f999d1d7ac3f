//! Reading + preprocessing one real VoD frame: parse the `.bin`, FoV + height crop, FPS to 256.
//!
//! Uses frame 01047 of `../shared/data/vod-example` (352 points); falls back to a synthetic frame of
//! the same size when the real data is absent. Run: `cargo bench -p ronet-data --bench preprocess`.

use std::hint::black_box;
use std::path::{Path, PathBuf};

use criterion::{Criterion, criterion_group, criterion_main};
use ronet_data::synth::{SynthOptions, generate};
use ronet_data::{Calib, Field, PointCloud, PreprocessConfig, VodRoot};

/// A radar file and its calib: the real one, or a synthetic frame written to a temp dir.
fn frame() -> (PathBuf, Calib, Option<tempfile::TempDir>) {
    let real = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/vod-example");
    if real.is_dir() {
        let vod = VodRoot::open(&real).expect("vod-example opens");
        return (
            vod.radar_path(1047),
            vod.read_calib(1047).expect("calib"),
            None,
        );
    }
    eprintln!("vod-example not found; benchmarking a synthetic frame instead");
    let dir = tempfile::tempdir().expect("temp dir");
    let options = SynthOptions::vod_like(1, 2, 0);
    generate(&dir.path().join("s"), &options, false).expect("synth");
    let vod = VodRoot::open(&dir.path().join("s")).expect("synthetic tree opens");
    (vod.radar_path(1), Calib::vod(), Some(dir))
}

fn bench(c: &mut Criterion) {
    let (path, calib, _keep) = frame();
    let config = PreprocessConfig::default();
    let bytes = std::fs::read(&path).expect("frame readable");
    c.bench_function("read+parse+crop+fps256 (one VoD frame)", |b| {
        b.iter(|| {
            let cloud = PointCloud::read_bin(black_box(&path), &Field::VOD).expect("frame parses");
            config
                .run(&cloud, Some(&calib), "bench")
                .expect("frame samples")
        })
    });
    c.bench_function("parse only (in memory)", |b| {
        b.iter(|| {
            PointCloud::from_bin_bytes(&path, black_box(&bytes), &Field::VOD).expect("parses")
        })
    });
    let cloud = PointCloud::from_bin_bytes(&path, &bytes, &Field::VOD).expect("parses");
    c.bench_function("crop only", |b| {
        b.iter(|| config.crop(black_box(&cloud), Some(&calib)))
    });
    let cropped = config.crop(&cloud, Some(&calib));
    c.bench_function("fps256 + features only", |b| {
        b.iter(|| {
            config
                .sample(black_box(&cropped), 0, "bench")
                .expect("samples")
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
