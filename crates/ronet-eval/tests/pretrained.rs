//! The committed model `models/ronet-small-synth`: it loads, its README's scores are what
//! `ronet-eval --ckpt` prints on freshly generated data, and it runs on a root it was not trained on.

use std::path::{Path, PathBuf};
use std::process::Command;

use ronet_data::synth::{SynthOptions, generate};

/// The sequence the README's test row is for (the straight drive of the synthetic test split).
const SEQUENCE: &str = "synth_12";

fn model_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/ronet-small-synth")
}

/// `ronet-eval --ckpt <the committed model> --data ROOT ARGS --json`.
fn eval(root: &Path, args: &[&str]) -> serde_json::Value {
    let out = Command::new(env!("CARGO_BIN_EXE_ronet-eval"))
        .arg("--ckpt")
        .arg(model_dir().join("model.bpk"))
        .arg("--data")
        .arg(root)
        .args(args)
        .arg("--json")
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "ronet-eval --data {} {args:?}: {}",
        root.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

/// `(t_rel, r_rel)` of the `ronet` row of a `--json` report.
fn ronet_mean(report: &serde_json::Value) -> (f64, f64) {
    let row = report["methods"]
        .as_array()
        .unwrap()
        .iter()
        .find(|m| m["method"] == "ronet")
        .expect("a ronet row");
    let mean = &row["mean"];
    (
        mean["t_rel"].as_f64().expect("t_rel"),
        mean["r_rel"].as_f64().expect("r_rel"),
    )
}

/// `(t_rel, r_rel)` of the README's row `| synth_12 | t | r |`.
fn readme_scores() -> (f64, f64) {
    let readme = std::fs::read_to_string(model_dir().join("README.md")).unwrap();
    let prefix = format!("| {SEQUENCE} |");
    let line = readme
        .lines()
        .find(|l| l.starts_with(&prefix))
        .unwrap_or_else(|| panic!("no `{prefix}` row in the model's README"));
    let cells: Vec<f64> = line
        .split('|')
        .skip(2)
        .filter_map(|c| c.trim().parse().ok())
        .collect();
    assert!(cells.len() >= 2, "`{line}` has no t_rel and r_rel");
    (cells[0], cells[1])
}

#[test]
fn committed_model_scores_what_its_readme_says() {
    // The 15-sequence tree of `ronet-data synth --out DIR --sequences 15` (the defaults otherwise).
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("synth-vod-15");
    let options = SynthOptions::vod_like(15, 300, 0);
    generate(&root, &options, false).unwrap();
    let report = eval(&root, &["--seqs", SEQUENCE]);
    let (t_rel, r_rel) = ronet_mean(&report);
    let (readme_t, readme_r) = readme_scores();
    eprintln!("{SEQUENCE}: t_rel {t_rel:.4}, r_rel {r_rel:.4} (README {readme_t}, {readme_r})");
    assert!(
        (t_rel - readme_t).abs() < 1e-3 && (r_rel - readme_r).abs() < 1e-3,
        "{SEQUENCE}: t_rel {t_rel}, r_rel {r_rel}; the README says {readme_t}, {readme_r}"
    );
}

#[test]
fn committed_model_runs_on_a_root_it_was_not_trained_on() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/doppler-real");
    if !root.is_dir() {
        eprintln!(
            "skipping: {} not found (real data lives in ../shared/data)",
            root.display()
        );
        return;
    }
    // Its run's validation sequences (synth_07, synth_09) are not in this root: they must not
    // matter outside `--split validation`.
    let report = eval(&root, &["--split", "all", "--seqs", "nus_0061_front"]);
    let (t_rel, r_rel) = ronet_mean(&report);
    assert!(t_rel.is_finite() && r_rel.is_finite(), "{t_rel} {r_rel}");
}
