//! Is a registration's short step the basin or the cost's minimum? Each pair of a sequence is
//! registered three times: from the true step, from the true previous step (a perfect
//! constant-velocity guess) and from 0.7 × the true step (a short guess, as a chain of short
//! steps gives); the median ratio of estimated to true step length of each says which.
//!
//! `cargo build --workspace --release --example step_bias`, then
//! `./target/release/examples/step_bias ../shared/data/doppler-real rs105_radar2 [EVERY [CONFIG]]`
//! (every EVERY-th pair, default 4; CONFIG a baselines TOML with the keys to change).

use ronet_data::geometry::{Pose, translation};
use ronet_data::{CropConfig, load_sequences};
use ronet_eval::baselines::cloud::Cloud;
use ronet_eval::baselines::gicp::gicp;
use ronet_eval::baselines::icp::icp_point_to_point;
use ronet_eval::baselines::ndt::ndt;
use ronet_eval::baselines::{BaselineConfig, RadarFrame};
use ronet_eval::odometry::read_scans;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let (root, name) = (&args[1], &args[2]);
    let set = load_sequences(root.as_ref())?;
    let seq = set
        .sequences
        .iter()
        .find(|s| &s.name == name)
        .ok_or_else(|| anyhow::anyhow!("no sequence {name}"))?;
    let cfg = match args.get(4) {
        Some(path) => BaselineConfig::read(path.as_ref())?,
        None => BaselineConfig::default(),
    };
    let frames: Vec<RadarFrame> = read_scans(seq, &CropConfig::default())?
        .iter()
        .map(|scan| RadarFrame::sampled(&scan.cloud, &cfg.input, scan.time_s))
        .collect();
    type Register<'a> = Box<dyn Fn(&Cloud, &Cloud, &Pose) -> Option<Pose> + 'a>;
    let methods: Vec<(&str, Register)> = vec![
        (
            "icp-po2po",
            Box::new(|s, t, g| {
                icp_point_to_point(s, t, g, &cfg.icp_po2po)
                    .ok()
                    .map(|x| x.pose)
            }),
        ),
        (
            "gicp",
            Box::new(|s, t, g| gicp(s, t, g, &cfg.gicp).ok().map(|x| x.pose)),
        ),
        (
            "ndt",
            Box::new(|s, t, g| ndt(s, &t.points, g, &cfg.ndt).ok().map(|x| x.pose)),
        ),
    ];
    let every = args.get(3).and_then(|s| s.parse().ok()).unwrap_or(4);
    for (method, register) in &methods {
        let (mut from_true, mut from_previous, mut along, mut from_short) =
            (vec![], vec![], vec![], vec![]);
        for k in (1..frames.len() - 1).step_by(every) {
            let (s, t) = (&frames[k].cloud, &frames[k + 1].cloud);
            let truth = seq.target(k);
            let length = translation(&truth).norm();
            if length < 0.5 {
                continue;
            }
            if let Some(p) = register(s, t, &truth) {
                from_true.push(translation(&p).norm() / length);
                along.push(translation(&p).dot(&translation(&truth)) / length - length);
            }
            if let Some(p) = register(s, t, &seq.target(k - 1)) {
                from_previous.push(translation(&p).norm() / length);
            }
            let mut short = truth;
            short.fixed_view_mut::<3, 1>(0, 3).scale_mut(0.7);
            if let Some(p) = register(s, t, &short) {
                from_short.push(translation(&p).norm() / length);
            }
        }
        println!(
            "{method}: {} pairs; estimated / true step length, median: from the true step {:.3}, from the true previous step {:.3}, from 0.7 x the true step {:.3}; along-track error from the true step, median {:.3} m",
            from_true.len(),
            median(from_true),
            median(from_previous),
            median(from_short),
            median(along)
        );
    }
    Ok(())
}
