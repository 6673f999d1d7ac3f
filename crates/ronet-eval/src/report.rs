//! `evaluate`: sequences of ground-truth and estimated poses → a [`Report`] with the paper's columns,
//! rendered as a terminal/Markdown table, CSV and JSON.

use std::fmt::Write as _;

use ronet_data::geometry::Pose;
use serde::Serialize;

use crate::error::{EvalError, Result};
use crate::metric::{
    Averaging, ErrorStats, Protocol, Segment, absolute_errors, cumulative_distance, pair_errors,
    segments,
};

/// One sequence to evaluate: poses of frame k in frame 0 (any fixed frame) for both sides.
#[derive(Debug, Clone, Copy)]
pub struct SequenceInput<'a> {
    pub name: &'a str,
    pub gt: &'a [Pose],
    pub est: &'a [Pose],
}

/// Mean errors of the segments of one length.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LengthResult {
    pub length_m: f64,
    pub segments: usize,
    /// m/m
    pub t_rel: Option<f64>,
    /// deg/m
    pub r_rel: Option<f64>,
}

/// The result of one sequence. `t_rel` in m/m and `r_rel` in deg/m (the paper's units); `None` when the
/// sequence has no segment (it is then left out of the mean).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SequenceResult {
    pub name: String,
    pub frames_gt: usize,
    pub frames_est: usize,
    pub path_length_m: f64,
    pub segments: usize,
    pub t_rel: Option<f64>,
    pub r_rel: Option<f64>,
    pub t_rel_percent: Option<f64>,
    pub r_rel_deg_per_100m: Option<f64>,
    pub per_length: Vec<LengthResult>,
    /// Per-pair relative translation error (m) and rotation error (deg).
    pub rte_m: Option<ErrorStats>,
    pub rae_deg: Option<ErrorStats>,
    /// Absolute trajectory error (m) after the protocol's alignment.
    pub ate_m: Option<ErrorStats>,
    #[serde(skip)]
    pub segment_list: Vec<Segment>,
}

/// The combined result over sequences.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MeanResult {
    pub t_rel: Option<f64>,
    pub r_rel: Option<f64>,
    pub t_rel_percent: Option<f64>,
    pub r_rel_deg_per_100m: Option<f64>,
    /// Sequences that have segments (the ones averaged).
    pub sequences: usize,
    pub segments: usize,
    pub averaging: Averaging,
}

/// Everything `evaluate` produces.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Report {
    pub preset: String,
    pub protocol: Protocol,
    pub sequences: Vec<SequenceResult>,
    pub mean: MeanResult,
    /// Per length, pooled over all sequences.
    pub per_length: Vec<LengthResult>,
    /// What the evaluation had to adapt to (short estimates, sequences without segments).
    pub notes: Vec<String>,
}

/// Options beyond the protocol.
#[derive(Debug, Clone, Default)]
pub struct EvalOptions {
    /// Ignore estimate poses beyond the ground truth instead of failing.
    pub allow_longer: bool,
}

fn mean(values: impl Iterator<Item = f64>) -> Option<f64> {
    let (sum, n) = values.fold((0.0, 0usize), |(s, n), v| (s + v, n + 1));
    (n > 0).then(|| sum / n as f64)
}

fn per_length(protocol: &Protocol, segs: &[&Segment]) -> Vec<LengthResult> {
    protocol
        .segment_lengths_m
        .iter()
        .map(|&len| {
            let of_len: Vec<&&Segment> = segs.iter().filter(|s| s.length_m == len).collect();
            LengthResult {
                length_m: len,
                segments: of_len.len(),
                t_rel: mean(of_len.iter().map(|s| s.t_err)),
                r_rel: mean(of_len.iter().map(|s| s.r_err.to_degrees())),
            }
        })
        .collect()
}

/// Scores one sequence's trajectory.
pub fn score_sequence(
    input: &SequenceInput<'_>,
    protocol: &Protocol,
    options: &EvalOptions,
    notes: &mut Vec<String>,
) -> Result<SequenceResult> {
    let SequenceInput { name, gt, est } = *input;
    if est.len() > gt.len() {
        if !options.allow_longer {
            return Err(EvalError::EstimateLonger {
                sequence: name.to_owned(),
                est: est.len(),
                gt: gt.len(),
            });
        }
        notes.push(format!(
            "{name}: estimate has {} poses, ground truth {}; extra poses ignored",
            est.len(),
            gt.len()
        ));
    } else if est.len() < gt.len() {
        notes.push(format!(
            "{name}: estimate has {} of {} poses; evaluated the overlap",
            est.len(),
            gt.len()
        ));
    }
    let segment_list = segments(gt, est, protocol);
    let (rte, rae) = pair_errors(gt, est);
    let path_length_m = cumulative_distance(gt).last().copied().unwrap_or(0.0);
    if segment_list.is_empty() {
        let shortest = protocol
            .segment_lengths_m
            .iter()
            .copied()
            .fold(f64::INFINITY, f64::min);
        notes.push(format!(
            "{name}: no segment fits (path {path_length_m:.1} m, shortest segment {shortest} m): 0 segments, left out of the mean"
        ));
    }
    let t_rel = mean(segment_list.iter().map(|s| s.t_err));
    let r_rel = mean(segment_list.iter().map(|s| s.r_err.to_degrees()));
    let refs: Vec<&Segment> = segment_list.iter().collect();
    Ok(SequenceResult {
        name: name.to_owned(),
        frames_gt: gt.len(),
        frames_est: est.len(),
        path_length_m,
        segments: segment_list.len(),
        t_rel,
        r_rel,
        t_rel_percent: t_rel.map(|t| 100.0 * t),
        r_rel_deg_per_100m: r_rel.map(|r| 100.0 * r),
        per_length: per_length(protocol, &refs),
        rte_m: ErrorStats::of(&rte),
        rae_deg: ErrorStats::of(&rae),
        ate_m: ErrorStats::of(&absolute_errors(gt, est, protocol.ate_alignment)),
        segment_list,
    })
}

/// Scores trajectories with the protocol (`ronet-eval --est --gt`, and [`crate::evaluate`] after it
/// runs the odometers).
pub fn score(
    inputs: &[SequenceInput<'_>],
    protocol: &Protocol,
    options: &EvalOptions,
) -> Result<Report> {
    protocol.validate()?;
    let mut notes = Vec::new();
    let sequences = inputs
        .iter()
        .map(|input| score_sequence(input, protocol, options, &mut notes))
        .collect::<Result<Vec<_>>>()?;
    let all: Vec<&Segment> = sequences.iter().flat_map(|s| &s.segment_list).collect();
    let (t_rel, r_rel) = match protocol.averaging {
        Averaging::SequenceMean => (
            mean(sequences.iter().filter_map(|s| s.t_rel)),
            mean(sequences.iter().filter_map(|s| s.r_rel)),
        ),
        Averaging::Pooled => (
            mean(all.iter().map(|s| s.t_err)),
            mean(all.iter().map(|s| s.r_err.to_degrees())),
        ),
    };
    let mean = MeanResult {
        t_rel,
        r_rel,
        t_rel_percent: t_rel.map(|t| 100.0 * t),
        r_rel_deg_per_100m: r_rel.map(|r| 100.0 * r),
        sequences: sequences.iter().filter(|s| s.segments > 0).count(),
        segments: all.len(),
        averaging: protocol.averaging,
    };
    Ok(Report {
        preset: protocol.preset.clone(),
        protocol: protocol.clone(),
        per_length: per_length(protocol, &all),
        sequences,
        mean,
        notes,
    })
}

/// A report with the name it goes by in tables (a method, or the estimate's file name).
#[derive(Debug, Clone)]
pub struct MethodReport {
    pub method: String,
    pub report: Report,
    /// Time per frame of the method, where it was measured.
    pub ms_per_frame: Option<f64>,
    /// For a randomized method run with several seeds (`ronet-eval --seeds`), each run: `report`
    /// is then their mean. Empty for a single run.
    pub runs: Vec<SeededRun>,
}

/// One run of a randomized method among several: its seed and what it scored.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SeededRun {
    pub seed: u64,
    /// Per sequence, in the report's order.
    pub t_rel: Vec<Option<f64>>,
    pub r_rel: Vec<Option<f64>>,
    pub mean_t_rel: Option<f64>,
    pub mean_r_rel: Option<f64>,
    pub ms_per_frame: Option<f64>,
    pub notes: Vec<String>,
}

fn mean_of(values: impl Iterator<Item = Option<f64>>) -> Option<f64> {
    mean(values.flatten())
}

fn mean_stats(stats: &[Option<ErrorStats>]) -> Option<ErrorStats> {
    let all: Vec<&ErrorStats> = stats.iter().flatten().collect();
    let m = |f: fn(&ErrorStats) -> f64| mean(all.iter().map(|s| f(s)));
    Some(ErrorStats {
        mean: m(|s| s.mean)?,
        median: m(|s| s.median)?,
        rmse: m(|s| s.rmse)?,
        max: m(|s| s.max)?,
    })
}

fn mean_lengths(lengths: &[&[LengthResult]]) -> Vec<LengthResult> {
    lengths[0]
        .iter()
        .enumerate()
        .map(|(i, first)| LengthResult {
            length_m: first.length_m,
            segments: first.segments,
            t_rel: mean_of(lengths.iter().map(|l| l[i].t_rel)),
            r_rel: mean_of(lengths.iter().map(|l| l[i].r_rel)),
        })
        .collect()
}

/// The runs of one method with different seeds (the same sequences and protocol) as one report:
/// every number the mean over the runs (the statistics of each sequence's errors too: the mean of
/// each run's median, and so on); the notes say how many runs, their seeds and each sequence's
/// range of t_rel, then the first run's own notes. `None` for no runs.
pub fn mean_of_runs(runs: &[(u64, MethodReport)]) -> Option<MethodReport> {
    let (first_seed, first) = runs.first()?;
    let reports: Vec<&Report> = runs.iter().map(|(_, r)| &r.report).collect();
    let sequences = first
        .report
        .sequences
        .iter()
        .enumerate()
        .map(|(i, s)| {
            let of = |f: fn(&SequenceResult) -> Option<f64>| {
                mean_of(reports.iter().map(|r| f(&r.sequences[i])))
            };
            let stats = |f: fn(&SequenceResult) -> Option<ErrorStats>| {
                mean_stats(
                    &reports
                        .iter()
                        .map(|r| f(&r.sequences[i]))
                        .collect::<Vec<_>>(),
                )
            };
            let lengths: Vec<&[LengthResult]> = reports
                .iter()
                .map(|r| &r.sequences[i].per_length[..])
                .collect();
            SequenceResult {
                name: s.name.clone(),
                frames_gt: s.frames_gt,
                frames_est: s.frames_est,
                path_length_m: s.path_length_m,
                segments: s.segments,
                t_rel: of(|s| s.t_rel),
                r_rel: of(|s| s.r_rel),
                t_rel_percent: of(|s| s.t_rel_percent),
                r_rel_deg_per_100m: of(|s| s.r_rel_deg_per_100m),
                per_length: mean_lengths(&lengths),
                rte_m: stats(|s| s.rte_m),
                rae_deg: stats(|s| s.rae_deg),
                ate_m: stats(|s| s.ate_m),
                segment_list: Vec::new(),
            }
        })
        .collect::<Vec<_>>();
    let means = |f: fn(&MeanResult) -> Option<f64>| mean_of(reports.iter().map(|r| f(&r.mean)));
    let mean = MeanResult {
        t_rel: means(|m| m.t_rel),
        r_rel: means(|m| m.r_rel),
        t_rel_percent: means(|m| m.t_rel_percent),
        r_rel_deg_per_100m: means(|m| m.r_rel_deg_per_100m),
        ..first.report.mean.clone()
    };
    let seeds: Vec<u64> = runs.iter().map(|(seed, _)| *seed).collect();
    let ranges: Vec<String> = sequences
        .iter()
        .enumerate()
        .filter_map(|(i, s)| {
            let t: Vec<f64> = reports
                .iter()
                .filter_map(|r| r.sequences[i].t_rel)
                .collect();
            let lo = t.iter().copied().fold(f64::INFINITY, f64::min);
            let hi = t.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            (!t.is_empty()).then(|| format!("{} {lo:.4}–{hi:.4}", s.name))
        })
        .collect();
    let mut notes = vec![format!(
        "mean of {} runs with the seeds {} (the trajectories and plots are the first's); t_rel per sequence from the best run to the worst: {}",
        runs.len(),
        seeds
            .iter()
            .map(u64::to_string)
            .collect::<Vec<_>>()
            .join(", "),
        ranges.join(", ")
    )];
    notes.extend(
        first
            .report
            .notes
            .iter()
            .map(|n| format!("seed {first_seed}: {n}")),
    );
    let report = Report {
        preset: first.report.preset.clone(),
        protocol: first.report.protocol.clone(),
        per_length: mean_lengths(
            &reports
                .iter()
                .map(|r| &r.per_length[..])
                .collect::<Vec<_>>(),
        ),
        sequences,
        mean,
        notes,
    };
    Some(MethodReport {
        method: first.method.clone(),
        report,
        ms_per_frame: mean_of(runs.iter().map(|(_, r)| r.ms_per_frame)),
        runs: runs
            .iter()
            .map(|(seed, r)| SeededRun {
                seed: *seed,
                t_rel: r.report.sequences.iter().map(|s| s.t_rel).collect(),
                r_rel: r.report.sequences.iter().map(|s| s.r_rel).collect(),
                mean_t_rel: r.report.mean.t_rel,
                mean_r_rel: r.report.mean.r_rel,
                ms_per_frame: r.ms_per_frame,
                notes: r.report.notes.clone(),
            })
            .collect(),
    })
}

fn cell(v: Option<f64>, digits: usize) -> String {
    v.map_or_else(|| "n/a".to_owned(), |x| format!("{x:.digits$}"))
}

/// The paper's layout: one row per method, a (t_rel, r_rel) column pair per sequence, then the mean
/// (t_rel in m/m, r_rel in deg/m), then ms/frame.
pub fn markdown_table(rows: &[MethodReport]) -> String {
    let Some(first) = rows.first() else {
        return String::new();
    };
    let names: Vec<&str> = first
        .report
        .sequences
        .iter()
        .map(|s| s.name.as_str())
        .collect();
    let mut out = String::from("| method |");
    for n in &names {
        let _ = write!(out, " {n} t_rel | {n} r_rel |");
    }
    out.push_str(" mean t_rel | mean r_rel | ms/frame |\n|---|");
    out.push_str(&"---|---|".repeat(names.len() + 1));
    out.push_str("---|\n");
    for row in rows {
        match row.runs.len() {
            0 => {
                let _ = write!(out, "| {} |", row.method);
            }
            n => {
                let _ = write!(out, "| {} (mean of {n} seeds) |", row.method);
            }
        }
        for s in &row.report.sequences {
            let _ = write!(out, " {} | {} |", cell(s.t_rel, 4), cell(s.r_rel, 4));
        }
        let m = &row.report.mean;
        let _ = writeln!(
            out,
            " {} | {} | {} |",
            cell(m.t_rel, 4),
            cell(m.r_rel, 4),
            cell(row.ms_per_frame, 2)
        );
    }
    out
}

/// Per-sequence details of one report: segments, %, deg/100 m, RTE, RAE, ATE.
pub fn details_table(report: &Report) -> String {
    let mut out = String::from(
        "| sequence | frames | path (m) | segments | t_rel (m/m) | r_rel (deg/m) | t_rel (%) | r_rel (deg/100 m) | RTE mean (m) | RAE mean (deg) | ATE RMSE (m) |\n|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for s in &report.sequences {
        let _ = writeln!(
            out,
            "| {} | {} | {:.1} | {} | {} | {} | {} | {} | {} | {} | {} |",
            s.name,
            s.frames_gt,
            s.path_length_m,
            s.segments,
            cell(s.t_rel, 4),
            cell(s.r_rel, 4),
            cell(s.t_rel_percent, 2),
            cell(s.r_rel_deg_per_100m, 2),
            cell(s.rte_m.map(|e| e.mean), 4),
            cell(s.rae_deg.map(|e| e.mean), 4),
            cell(s.ate_m.map(|e| e.rmse), 3),
        );
    }
    let m = &report.mean;
    let _ = writeln!(
        out,
        "| mean ({}) | | | {} | {} | {} | {} | {} | | | |",
        match m.averaging {
            Averaging::SequenceMean => "of sequences",
            Averaging::Pooled => "pooled",
        },
        m.segments,
        cell(m.t_rel, 4),
        cell(m.r_rel, 4),
        cell(m.t_rel_percent, 2),
        cell(m.r_rel_deg_per_100m, 2),
    );
    out
}

/// One CSV row per method and sequence, plus a `mean` row per method; `seeds` is how many runs
/// (`--seeds`) each number is the mean of.
pub fn csv(rows: &[MethodReport]) -> String {
    let mut out = String::from(
        "method,sequence,frames,segments,t_rel_m_per_m,r_rel_deg_per_m,t_rel_percent,r_rel_deg_per_100m,rte_mean_m,rae_mean_deg,ate_rmse_m,ms_per_frame,seeds\n",
    );
    let f = |v: Option<f64>| v.map_or_else(String::new, |x| format!("{x}"));
    for row in rows {
        let ms = f(row.ms_per_frame);
        let seeds = row.runs.len().max(1);
        for s in &row.report.sequences {
            let _ = writeln!(
                out,
                "{},{},{},{},{},{},{},{},{},{},{},{ms},{seeds}",
                row.method,
                s.name,
                s.frames_gt,
                s.segments,
                f(s.t_rel),
                f(s.r_rel),
                f(s.t_rel_percent),
                f(s.r_rel_deg_per_100m),
                f(s.rte_m.map(|e| e.mean)),
                f(s.rae_deg.map(|e| e.mean)),
                f(s.ate_m.map(|e| e.rmse)),
            );
        }
        let m = &row.report.mean;
        let _ = writeln!(
            out,
            "{},mean,,{},{},{},{},{},,,,{ms},{seeds}",
            row.method,
            m.segments,
            f(m.t_rel),
            f(m.r_rel),
            f(m.t_rel_percent),
            f(m.r_rel_deg_per_100m)
        );
    }
    out
}

/// The JSON document of `--json` for a single report:
/// `{"preset", "protocol", "sequences": [...], "mean": {...}, "per_length", "notes"}`.
pub fn report_json(report: &Report) -> serde_json::Value {
    serde_json::to_value(report).expect("a report serialises")
}

/// The JSON document for several methods: `{"preset", "methods": [{"method", "sequences", "mean",
/// "ms_per_frame", "notes", "runs"}]}` (`runs`: each seed's scores with `--seeds`, else empty).
pub fn methods_json(rows: &[MethodReport]) -> serde_json::Value {
    let methods: Vec<serde_json::Value> = rows
        .iter()
        .map(|r| {
            serde_json::json!({
                "method": r.method,
                "sequences": r.report.sequences,
                "mean": r.report.mean,
                "ms_per_frame": r.ms_per_frame,
                "notes": r.report.notes,
                "runs": r.runs,
            })
        })
        .collect();
    let preset = rows
        .first()
        .map(|r| r.report.preset.clone())
        .unwrap_or_default();
    let protocol = rows.first().map(|r| r.report.protocol.clone());
    serde_json::json!({ "preset": preset, "protocol": protocol, "methods": methods })
}
