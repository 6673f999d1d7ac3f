//! Every TOML file under `configs/` parses as what it is and round-trips key for key.

use std::path::{Path, PathBuf};

use ronet_data::synth::Profile;
use ronet_eval::baselines::BaselineConfig;
use ronet_model::ModelConfig;
use ronet_train::TrainConfig;

fn toml_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.is_dir() {
            toml_files(&path, out);
        } else if path.extension().is_some_and(|e| e == "toml") {
            out.push(path);
        }
    }
}

/// Parses `text` as T, serialises it back and compares both as TOML values (every key, every value).
fn round_trip<T: serde::de::DeserializeOwned + serde::Serialize>(path: &Path, text: &str) {
    let parsed: T = toml::from_str(text).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let original: toml::Value = toml::from_str(text).unwrap();
    let again: toml::Value = toml::from_str(&toml::to_string(&parsed).unwrap()).unwrap();
    assert_eq!(original, again, "{} does not round-trip", path.display());
}

#[test]
fn every_config_parses_and_round_trips_key_for_key() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs");
    let mut files = Vec::new();
    toml_files(&root, &mut files);
    files.sort();
    let mut checked = Vec::new();
    for path in &files {
        let text = std::fs::read_to_string(path).unwrap();
        let kind = path
            .parent()
            .unwrap()
            .file_name()
            .unwrap()
            .to_string_lossy();
        let name = path.file_name().unwrap().to_string_lossy();
        match (kind.as_ref(), name.as_ref()) {
            ("model", _) => {
                round_trip::<ModelConfig>(path, &text);
                ModelConfig::from_toml(&text, &path.display().to_string()).unwrap();
            }
            ("synth", _) => round_trip::<Profile>(path, &text),
            (_, "baselines.toml") => round_trip::<BaselineConfig>(path, &text),
            _ => {
                round_trip::<TrainConfig>(path, &text);
                let config = TrainConfig::read(path).unwrap();
                config.model_config(path).unwrap();
            }
        }
        checked.push(path.strip_prefix(&root).unwrap().display().to_string());
    }
    eprintln!("{} configs checked: {}", checked.len(), checked.join(", "));
    for required in [
        "vod.toml",
        "synth.toml",
        "quickstart.toml",
        "tiny.toml",
        "vod-real-xyz.toml",
    ] {
        assert!(checked.iter().any(|c| c == required), "{required} missing");
    }
}

#[test]
fn shipped_experiments_are_what_they_say() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs");
    let vod = TrainConfig::read(&root.join("vod.toml")).unwrap();
    assert_eq!(vod.model.preset, "paper");
    assert_eq!(vod.training.epochs, 60);
    assert_eq!(vod.training.batch_clips, 16);
    assert_eq!(vod.optimizer.lr, 1e-3);
    assert_eq!(vod.optimizer.lr_decay, 0.9);
    let synth = TrainConfig::read(&root.join("synth.toml")).unwrap();
    assert_eq!(synth.model.preset, "small");
    // The shipped model's run: 100,000 training pairs, not bounded by time.
    let t = &synth.training;
    assert_eq!(
        t.epochs * t.max_steps_per_epoch * t.batch_clips * t.clip_len,
        100_000
    );
    assert_eq!(t.max_minutes, 0.0);
    let real = TrainConfig::read(&root.join("vod-real-xyz.toml")).unwrap();
    let model = real.model_config(&root.join("vod-real-xyz.toml")).unwrap();
    assert!(model.features.is_empty(), "the real clips are xyz only");
}

#[test]
fn unknown_keys_and_bad_values_name_the_file() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs");
    let text = std::fs::read_to_string(root.join("tiny.toml")).unwrap();
    let path = Path::new("bad.toml");
    let err = TrainConfig::parse(&text.replace("[training]", "[training]\nepoch = 3"), path)
        .unwrap_err()
        .to_string();
    assert!(err.contains("bad.toml") && err.contains("epoch"), "{err}");
    let err = TrainConfig::parse(&text.replace("lr = 0.003", "lr = -1.0"), path)
        .unwrap_err()
        .to_string();
    assert!(err.contains("optimizer.lr"), "{err}");
    let bad_weight = text.replace("turn_weight_per_deg = 0.0", "turn_weight_per_deg = -2.0");
    assert_ne!(bad_weight, text);
    let err = TrainConfig::parse(&bad_weight, path)
        .unwrap_err()
        .to_string();
    assert!(err.contains("training.turn_weight_per_deg"), "{err}");
    let err = TrainConfig::parse(
        &text.replace("[model.overrides]", "[model.overrides]\nnum_pointz = 3"),
        path,
    )
    .unwrap_err()
    .to_string();
    assert!(err.contains("num_pointz"), "{err}");
}

/// `optimizer.beta_1 = 1.5` trained, and `z_min_m` above `z_max_m` only showed as
/// "0 points left" on some frame. Every value is checked at load, naming the file and the key,
/// all problems at once.
#[test]
fn values_out_of_range_are_refused_at_load() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs");
    let text = std::fs::read_to_string(root.join("tiny.toml")).unwrap();
    let path = Path::new("bad.toml");
    for (from, to, needles) in [
        (
            "beta_1 = 0.9",
            "beta_1 = 1.5",
            &["optimizer.beta_1", "1.5"][..],
        ),
        (
            "z_min_m = -3.0",
            "z_min_m = 5.0",
            &["crop.z_min_m", "crop.z_max_m"][..],
        ),
        (
            "epsilon = 1e-8",
            "epsilon = 0.0",
            &["optimizer.epsilon"][..],
        ),
        (
            "offset_translation_std_m = 0.01",
            "offset_translation_std_m = nan",
            &["augment.offset_translation_std_m"][..],
        ),
        (
            "max_minutes = 0.0",
            "max_minutes = inf",
            &["training.max_minutes"][..],
        ),
    ] {
        let bad = text.replacen(from, to, 1);
        assert_ne!(bad, text, "{from}");
        let err = TrainConfig::parse(&bad, path).unwrap_err().to_string();
        assert!(err.contains("bad.toml"), "{err}");
        for needle in needles {
            assert!(err.contains(needle), "{needle}: {err}");
        }
    }
    // Two problems are both named.
    let bad = text
        .replace("beta_1 = 0.9", "beta_1 = 1.5")
        .replace("epochs = 2", "epochs = 0");
    let err = TrainConfig::parse(&bad, path).unwrap_err().to_string();
    assert!(
        err.contains("beta_1") && err.contains("training.epochs"),
        "{err}"
    );
}

/// `--summary --json`: the parameters and GFLOP of the `small` network of `configs/synth.toml`;
/// `configs/vod.toml` trains with the authors' loop, 5 optimizer steps per batch.
#[test]
fn summary_prints_parameters_gflop_and_the_training_loop() {
    let summary = |config: &str| -> serde_json::Value {
        let path = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../configs")
            .join(config);
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_ronet-train"))
            .args(["--config", path.to_str().unwrap(), "--summary", "--json"])
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(out.status.success(), "{stderr}");
        serde_json::from_slice(&out.stdout).unwrap()
    };
    let json = summary("synth.toml");
    assert_eq!(json["parameters"], 1_229_589);
    let gflop = json["gflop_per_pair"].as_f64().unwrap();
    assert!((3.0..3.5).contains(&gflop), "{gflop}");
    assert!(json["modules"].as_array().unwrap().len() >= 7);
    assert_eq!(json["training"]["loop"], "clip-window");
    let vod = summary("vod.toml");
    assert_eq!(vod["training"]["loop"], "authors");
    assert_eq!(vod["training"]["optimizer_steps_per_batch"], 5);
}
