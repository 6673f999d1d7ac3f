//! Which half of an estimate's pose makes its drift: each pair's estimated step `D = [R | t]` is
//! recombined with the true one — the estimated rotation with the true translation, the true
//! rotation with the estimated translation — and the three trajectories scored with the paper's
//! protocol. A method whose t_rel falls to the true-rotation row's drifts by heading, not by speed.
//! A second table splits the pairs by their true step length and gives the mean length of the
//! translation error and its mean component along the true step (a speed bias; stopped pairs are
//! where a small absolute error is all drift).
//!
//! `cargo build --workspace --release --example error_split`, then
//! `ronet-eval --ckpt MODEL --split SPLIT --out DIR` and
//! `./target/release/examples/error_split ROOT DIR/trajectories/kitti/ronet [SEQUENCE ...]`
//! (every sequence with an estimate in the folder when none is named).

use anyhow::{Context, bail};
use ronet_data::geometry::{Pose, inverse, translation};
use ronet_data::load_sequences;
use ronet_eval::{EvalOptions, Preset, Protocol, SequenceInput, Trajectory, score};

/// The step of each pair, `inv(P_k) · P_{k+1}`.
fn steps(poses: &[Pose]) -> Vec<Pose> {
    poses.windows(2).map(|w| inverse(&w[0]) * w[1]).collect()
}

/// Poses from steps, starting at the identity.
fn chain(steps: &[Pose]) -> Vec<Pose> {
    let mut poses = vec![Pose::identity()];
    for d in steps {
        poses.push(poses.last().expect("starts with the identity") * d);
    }
    poses
}

/// The rotation of `r` with the translation of `t`.
fn combine(r: &Pose, t: &Pose) -> Pose {
    let mut out = *r;
    out.fixed_view_mut::<3, 1>(0, 3)
        .copy_from(&t.fixed_view::<3, 1>(0, 3));
    out
}

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    if args.len() < 3 {
        bail!("usage: error_split ROOT EST_DIR [SEQUENCE ...]");
    }
    let (root, est_dir) = (&args[1], std::path::Path::new(&args[2]));
    let set = load_sequences(root.as_ref())?;
    let wanted = &args[3..];
    let mut rows: Vec<(String, Vec<Pose>, [Vec<Pose>; 3])> = Vec::new();
    let mut by_length = vec![(0usize, 0.0f64, 0.0f64); STEP_BINS_M.len() - 1];
    for seq in &set.sequences {
        let path = est_dir.join(format!("{}.txt", seq.name));
        if !(wanted.is_empty() && path.exists() || wanted.contains(&seq.name)) {
            continue;
        }
        let est = Trajectory::read(&path, None).with_context(|| path.display().to_string())?;
        if est.len() != seq.poses.len() {
            bail!(
                "{}: {} poses, the sequence has {}",
                path.display(),
                est.len(),
                seq.poses.len()
            );
        }
        let (gt_steps, est_steps) = (steps(&seq.poses), steps(&est.poses));
        for (g, e) in gt_steps.iter().zip(&est_steps) {
            let (tg, te) = (translation(g), translation(e));
            let length = tg.norm();
            if let Some(bin) = STEP_BINS_M
                .windows(2)
                .position(|w| (w[0]..w[1]).contains(&length))
            {
                let err = te - tg;
                let along = if length > 0.0 {
                    err.dot(&tg) / length
                } else {
                    0.0
                };
                let b = &mut by_length[bin];
                *b = (b.0 + 1, b.1 + err.norm(), b.2 + along);
            }
        }
        let mixed = |f: fn(&Pose, &Pose) -> Pose| -> Vec<Pose> {
            let steps: Vec<Pose> = gt_steps
                .iter()
                .zip(&est_steps)
                .map(|(g, e)| f(g, e))
                .collect();
            chain(&steps)
        };
        let hybrids = [
            mixed(|_, e| *e),
            mixed(|g, e| combine(e, g)),
            mixed(combine),
        ];
        rows.push((seq.name.clone(), seq.poses.clone(), hybrids));
    }
    if rows.is_empty() {
        bail!(
            "no estimate in {} for the sequences of {root}",
            est_dir.display()
        );
    }
    let protocol = Protocol::preset(Preset::Vod);
    let labels = [
        "estimate",
        "estimated rotation, true translation",
        "true rotation, estimated translation",
    ];
    println!(
        "| trajectory | {} | mean t_rel / r_rel |",
        rows.iter()
            .map(|r| r.0.as_str())
            .collect::<Vec<_>>()
            .join(" | ")
    );
    println!("|---|{}---|", "---|".repeat(rows.len()));
    for (i, label) in labels.iter().enumerate() {
        let inputs: Vec<SequenceInput> = rows
            .iter()
            .map(|(name, gt, hybrids)| SequenceInput {
                name,
                gt,
                est: &hybrids[i],
            })
            .collect();
        let report = score(&inputs, &protocol, &EvalOptions::default())?;
        let cells: Vec<String> = report
            .sequences
            .iter()
            .map(|s| {
                format!(
                    "{:.4} / {:.4}",
                    s.t_rel.unwrap_or(f64::NAN),
                    s.r_rel.unwrap_or(f64::NAN)
                )
            })
            .collect();
        println!(
            "| {label} | {} | {:.4} / {:.4} |",
            cells.join(" | "),
            report.mean.t_rel.unwrap_or(f64::NAN),
            report.mean.r_rel.unwrap_or(f64::NAN)
        );
    }
    println!(
        "\n| true step (m) | pairs | mean translation error (m) | mean error along the step (m) |"
    );
    println!("|---|---:|---:|---:|");
    for (w, (n, err, along)) in STEP_BINS_M.windows(2).zip(&by_length) {
        if *n > 0 {
            let k = *n as f64;
            println!(
                "| {:.2}–{:.2} | {n} | {:.4} | {:+.4} |",
                w[0],
                w[1],
                err / k,
                along / k
            );
        }
    }
    Ok(())
}

/// Bins of the true step length for the second table (m per pair; 0.4 m is 5.2 m/s at 13 Hz).
const STEP_BINS_M: [f64; 7] = [0.0, 0.02, 0.1, 0.2, 0.4, 0.6, 10.0];
