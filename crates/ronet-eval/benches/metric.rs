//! The `vod` metric over one 2,000-frame trajectory (about 600 m, 1,200 segments), the acceptance
//! bound being 10 ms; plus the full `score` with RTE/RAE and ATE.
//! Run: `cargo bench -p ronet-eval --bench metric`.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::Vector3;
use ronet_data::geometry::{Pose, pose_from_ypr};
use ronet_eval::metric::segments;
use ronet_eval::{EvalOptions, Preset, Protocol, SequenceInput, score};

fn trajectory(n: usize, yaw_bias: f64, scale: f64) -> Vec<Pose> {
    let mut poses = vec![Pose::identity()];
    for k in 1..n {
        let yaw = 0.01 * (k as f64 * 0.01).sin() + yaw_bias;
        let step = pose_from_ypr(Vector3::new(0.3 * scale, 0.0, 0.0), yaw, 0.0, 0.0);
        let last = *poses.last().expect("non-empty");
        poses.push(last * step);
    }
    poses
}

fn bench(c: &mut Criterion) {
    let gt = trajectory(2000, 0.0, 1.0);
    let est = trajectory(2000, 0.0002, 1.01);
    let protocol = Protocol::preset(Preset::Vod);
    println!("segments: {}", segments(&gt, &est, &protocol).len());
    c.bench_function("vod segments t_rel/r_rel, 2000 frames", |b| {
        b.iter(|| segments(black_box(&gt), black_box(&est), &protocol))
    });
    let inputs = [SequenceInput {
        name: "s",
        gt: &gt,
        est: &est,
    }];
    c.bench_function("evaluate (segments + RTE/RAE + ATE), 2000 frames", |b| {
        b.iter(|| score(black_box(&inputs), &protocol, &EvalOptions::default()).expect("evaluates"))
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
