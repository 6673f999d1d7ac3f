//! `ronet-train` end to end on the `tiny` preset and a small synthetic tree: a run directory with
//! best and last checkpoints, resume to the identical result, refusal to overwrite, a non-finite
//! loss stopping with the last good checkpoint intact, and the summary.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use burn::module::{Module, ModuleVisitor, Param};
use burn::prelude::*;
use ronet_data::synth::{SynthOptions, generate};
use ronet_train::{Backend, RunDir, TrainConfig, TrainError, TrainOptions, train};

/// 5 synthetic sequences × 120 frames (synth_03 is the validation sequence, synth_04 test), made
/// once per test binary.
fn data() -> &'static Path {
    static DATA: OnceLock<(tempfile::TempDir, PathBuf)> = OnceLock::new();
    &DATA
        .get_or_init(|| {
            let dir = tempfile::tempdir().unwrap();
            let root = synth_tree(dir.path());
            (dir, root)
        })
        .1
}

/// Writes the 5 × 120-frame synthetic tree into `dir/synth`.
fn synth_tree(dir: &Path) -> PathBuf {
    let root = dir.join("synth");
    let options = SynthOptions::vod_like(5, 120, 3);
    generate(&root, &options, false).unwrap();
    root
}

/// The backend RNG that initialises parameters is process-wide: tests that compare runs must not
/// initialise models concurrently, so every test here holds this lock.
fn serial() -> std::sync::MutexGuard<'static, ()> {
    static LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());
    LOCK.lock().unwrap_or_else(|e| e.into_inner())
}

fn tiny(edit: impl FnOnce(&mut TrainConfig)) -> (TrainConfig, PathBuf) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/tiny.toml");
    let mut config = TrainConfig::read(&path).unwrap();
    config.data.root = data().to_owned();
    config.training.max_steps_per_epoch = 4;
    config.training.checkpoint_every_steps = 3;
    edit(&mut config);
    (config, path)
}

fn options(run_dir: &Path) -> TrainOptions {
    TrainOptions {
        run_dir: run_dir.to_owned(),
        backend: Backend::Flex,
        resume: false,
        overwrite: false,
        progress: false,
        stop_after_steps: None,
    }
}

/// Every parameter and buffer value of a checkpoint, in visiting order (file bytes also hold the
/// parameter ids, which differ between runs).
fn weights(path: &Path) -> Vec<u32> {
    struct Collect(Vec<u32>);
    impl ModuleVisitor for Collect {
        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
            let data = param.val().into_data().convert::<f32>();
            self.0
                .extend(data.as_slice::<f32>().unwrap().iter().map(|v| v.to_bits()));
        }
    }
    let model = ronet_model::checkpoint::load(path, &Device::flex()).unwrap();
    let mut collect = Collect(Vec::new());
    model.visit(&mut collect);
    collect.0
}

/// metrics.csv without the timing columns (pairs/s, data fraction, eval seconds, seconds).
fn metrics_without_timing(run: &Path) -> Vec<String> {
    std::fs::read_to_string(run.join("metrics.csv"))
        .unwrap()
        .lines()
        .map(|l| l.split(',').take(13).collect::<Vec<_>>().join(","))
        .collect()
}

#[test]
fn tiny_run_writes_a_complete_run_directory() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    let (config, path) = tiny(|_| {});
    let outcome = train(&config, &path, &options(&run)).unwrap();
    assert_eq!(outcome.state.history.len(), 2);
    assert_eq!(outcome.state.global_step, 8);
    for file in [
        "config.toml",
        "model.bpk",
        "model.toml",
        "metrics.csv",
        "levels.csv",
        "curves.svg",
        "curves.png",
        "train.log",
        "last/model.bpk",
        "last/model.toml",
        "last/optimizer.bpk",
        "last/state.toml",
    ] {
        assert!(run.join(file).is_file(), "{file} missing");
    }
    let metrics = metrics_without_timing(&run);
    assert_eq!(metrics.len(), 3, "header + one row per epoch: {metrics:?}");
    assert!(metrics[0].starts_with(
        "epoch,step,pairs,loss,loss_t,loss_q,lr,w_t,w_q,val_t_rel,val_r_rel,fit_t_rel,fit_r_rel"
    ));
    // Every epoch validates (tiny: every_epochs = 1): pairs seen grow by the epoch's 4 steps of
    // `batch_clips` clips, and the fit columns are filled.
    let pairs_per_epoch = 4 * config.training.batch_clips * config.training.clip_len;
    for (i, row) in metrics[1..].iter().enumerate() {
        let cols: Vec<&str> = row.split(',').collect();
        assert_eq!(cols[2], ((i + 1) * pairs_per_epoch).to_string(), "{row}");
        assert!(cols[11].parse::<f64>().unwrap().is_finite(), "{row}");
        assert!(cols[12].parse::<f64>().unwrap().is_finite(), "{row}");
    }
    // The classical levels: icp-po2po, kiss, doppler-icp on validation and fit.
    let levels = std::fs::read_to_string(run.join("levels.csv")).unwrap();
    for line in [
        "validation,icp-po2po,",
        "validation,kiss,",
        "validation,doppler-icp,",
        "fit,icp-po2po,",
    ] {
        assert!(levels.contains(line), "{line} missing from {levels}");
    }
    let curves = ronet_train::curves::read_run(&run).unwrap();
    assert_eq!(curves.curve.validation.len(), 2);
    assert_eq!(curves.curve.fit.len(), 2);
    assert_eq!(curves.levels.len(), 6);
    let overlay = dir.path().join("overlay");
    ronet_train::curves::write(&overlay, &[curves.clone(), curves]).unwrap();
    assert!(overlay.with_extension("svg").is_file() && overlay.with_extension("png").is_file());
    let best = outcome.state.best.unwrap();
    assert!(best.t_rel.is_finite() && best.r_rel.is_finite());
    // The best checkpoint loads and is the model the validation row reports.
    let model = ronet_model::checkpoint::load(&run.join("model.bpk"), &Device::flex()).unwrap();
    assert_eq!(model.config().preset, "tiny");
    // No stray temporary files.
    let leftovers: Vec<_> = std::fs::read_dir(&run)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with('.') && n != ".ronet-output")
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");

    // The same run directory again without --resume is refused, nothing touched.
    let before = std::fs::read(run.join("last/model.bpk")).unwrap();
    let err = train(&config, &path, &options(&run)).unwrap_err();
    assert!(matches!(err, TrainError::RunExists { .. }), "{err}");
    assert_eq!(before, std::fs::read(run.join("last/model.bpk")).unwrap());
    // --resume with a different experiment is refused and names the key.
    let (other, _) = tiny(|c| c.optimizer.lr = 0.1);
    let err = train(
        &other,
        &path,
        &TrainOptions {
            resume: true,
            ..options(&run)
        },
    )
    .unwrap_err();
    assert!(err.to_string().contains("optimizer.lr"), "{err}");
}

#[test]
fn init_from_starts_from_the_checkpoints_weights_and_refuses_another_network() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    let first = dir.path().join("first");
    let (config, path) = tiny(|c| c.training.normalize_features = true);
    train(&config, &path, &options(&first)).unwrap();
    let ckpt = first.join("model.bpk");

    // A rate of 1e-30 leaves the weights where they start: they are the checkpoint's, not a fresh
    // initialisation of this run's seed (which would differ almost everywhere). Only the
    // BatchNorm running statistics move, with the training batches (under 1 % of the values).
    let second = dir.path().join("second");
    let (warm, _) = tiny(|c| {
        c.seed = 7;
        c.training.normalize_features = true;
        c.training.epochs = 1;
        c.optimizer.lr = 1e-30;
        c.training.init_from = Some(ckpt.clone());
        c.training.init_pairs_seen = 1000;
    });
    let outcome = train(&warm, &path, &options(&second)).unwrap();
    let (a, b) = (weights(&ckpt), weights(&second.join("last/model.bpk")));
    assert_eq!(a.len(), b.len());
    let far = a
        .iter()
        .zip(&b)
        .filter(|(x, y)| (f32::from_bits(**x) - f32::from_bits(**y)).abs() > 1e-20)
        .count();
    assert!(far * 100 < a.len(), "{far} of {} values moved", a.len());
    // Pairs seen start at init_pairs_seen; the run's config records where it started.
    let per_step = config.training.batch_clips * config.training.clip_len;
    assert_eq!(outcome.state.pairs_seen, 1000 + 4 * per_step);
    let recorded = std::fs::read_to_string(second.join("config.toml")).unwrap();
    assert!(recorded.contains("init_from") && recorded.contains("init_pairs_seen = 1000"));
    let log = std::fs::read_to_string(second.join("train.log")).unwrap();
    assert!(log.contains("weights from"), "{log}");
    // The checkpoint's input scaling is kept, not recomputed.
    let theirs = ronet_model::checkpoint::load(&ckpt, &Device::flex()).unwrap();
    let ours = ronet_model::checkpoint::load(&second.join("model.bpk"), &Device::flex()).unwrap();
    assert_eq!(theirs.config(), ours.config());

    // Another network, or inputs scaled differently: refused before a run directory exists.
    for (edit, key) in [
        (
            Box::new(|c: &mut TrainConfig| {
                c.model
                    .overrides
                    .insert("norm".into(), toml::Value::String("group".into()));
            }) as Box<dyn Fn(&mut TrainConfig)>,
            "norm",
        ),
        (
            Box::new(|c: &mut TrainConfig| c.training.normalize_features = false),
            "feature_scaling",
        ),
    ] {
        let refused = dir.path().join(format!("refused-{key}"));
        let (other, _) = tiny(|c| {
            c.training.normalize_features = true;
            c.training.init_from = Some(ckpt.clone());
            edit(c);
        });
        let err = train(&other, &path, &options(&refused)).unwrap_err();
        assert!(
            matches!(err, TrainError::IncompatibleInit { .. }) && err.to_string().contains(key),
            "{err}"
        );
        assert!(
            !refused.exists(),
            "a refused warm start created {refused:?}"
        );
    }
}

#[test]
fn resume_after_a_crash_gives_the_same_result_as_an_uninterrupted_run() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    let (config, path) = tiny(|_| {});
    let whole = dir.path().join("whole");
    train(&config, &path, &options(&whole)).unwrap();

    // Crash after 5 steps: epoch 1 ended at step 4 with a checkpoint (the step-3 one is older);
    // step 5 is lost and redone.
    let broken = dir.path().join("broken");
    let crashed = train(
        &config,
        &path,
        &TrainOptions {
            stop_after_steps: Some(5),
            ..options(&broken)
        },
    )
    .unwrap();
    assert_eq!(crashed.state.global_step, 5);
    let (state, _) = RunDir::new(&broken).read_state().unwrap().unwrap();
    assert_eq!(state.global_step, 4, "epoch 1 ended at step 4");
    // The run's record edited by hand, and resumed with the same edit: refused (it was accepted,
    // and the record then said the first epochs ran with the edited value).
    let record = broken.join("config.toml");
    let original = std::fs::read_to_string(&record).unwrap();
    let mut edited = config.clone();
    edited.optimizer.weight_decay *= 2.0;
    std::fs::write(&record, edited.to_toml()).unwrap();
    let err = train(
        &edited,
        &path,
        &TrainOptions {
            resume: true,
            ..options(&broken)
        },
    )
    .unwrap_err();
    assert!(matches!(err, TrainError::RunConfigEdited { .. }), "{err}");
    std::fs::write(&record, format!("# a note of mine\n{original}")).unwrap();
    let resumed = train(
        &config,
        &path,
        &TrainOptions {
            resume: true,
            ..options(&broken)
        },
    )
    .unwrap();
    assert_eq!(resumed.state.global_step, 8);
    for file in ["last/model.bpk", "model.bpk"] {
        assert!(
            weights(&whole.join(file)) == weights(&broken.join(file)),
            "{file} differs between the uninterrupted and the resumed run"
        );
    }
    assert_eq!(
        metrics_without_timing(&whole),
        metrics_without_timing(&broken)
    );
}

/// One epoch of 5 steps with a checkpoint every 2.
fn five_steps(c: &mut TrainConfig) {
    c.training.epochs = 1;
    c.training.max_steps_per_epoch = 5;
    c.training.checkpoint_every_steps = 2;
}

/// [`five_steps`] and `edit`: trained whole, and stopped
/// after 3 steps (the mid-epoch checkpoint at step 2 stays) then resumed, the two end with the same
/// weights and metrics. Returns the whole run's directory.
fn mid_epoch_resume_is_exact(dir: &Path, edit: impl FnOnce(&mut TrainConfig)) -> PathBuf {
    let (config, path) = tiny(|c| {
        five_steps(c);
        edit(c);
    });
    let whole = dir.join("whole");
    train(&config, &path, &options(&whole)).unwrap();
    let broken = dir.join("broken");
    let stop = TrainOptions {
        stop_after_steps: Some(3),
        ..options(&broken)
    };
    train(&config, &path, &stop).unwrap();
    let (state, _) = RunDir::new(&broken).read_state().unwrap().unwrap();
    assert_eq!(
        (state.epoch, state.step_in_epoch),
        (0, 2),
        "mid-epoch checkpoint"
    );
    let resume = TrainOptions {
        resume: true,
        ..options(&broken)
    };
    train(&config, &path, &resume).unwrap();
    // (This caught BatchNorm running statistics saved one update late.)
    assert!(weights(&whole.join("last/model.bpk")) == weights(&broken.join("last/model.bpk")));
    assert_eq!(
        metrics_without_timing(&whole),
        metrics_without_timing(&broken)
    );
    whole
}

#[test]
fn resume_from_a_mid_epoch_checkpoint_is_exact() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    // The turn-weighted clip order must be as reproducible as the uniform one, and so must the
    // recipe switches: a per-step schedule, AdamW, input scaling, a per-frame norm.
    let whole = mid_epoch_resume_is_exact(dir.path(), |c| {
        c.training.turn_weight_per_deg = 2.0;
        c.optimizer.schedule = ronet_train::config::Schedule::Cosine;
        c.optimizer.warmup_steps = 2;
        c.optimizer.weight_decay_mode = ronet_train::config::WeightDecayMode::Decoupled;
        c.training.normalize_features = true;
        c.model
            .overrides
            .insert("norm".into(), toml::Value::String("group".into()));
    });
    // The input scaling is the training split's, stored with the checkpoint: v_r (negated by the
    // flip) unshifted, RCS (dBsm, negative on average) shifted.
    let model = ronet_model::checkpoint::load(&whole.join("model.bpk"), &Device::flex()).unwrap();
    let scaling = model
        .config()
        .feature_scaling
        .clone()
        .expect("feature_scaling stored");
    assert_eq!(scaling.len(), 2, "{scaling:?}");
    assert_eq!(scaling[0].shift, 0.0, "{scaling:?}");
    assert!(
        scaling[0].scale > 0.5 && scaling[1].shift < -1.0 && scaling[1].scale > 1.0,
        "{scaling:?}"
    );
    assert_eq!(model.config().norm, ronet_model::config::NormKind::Group);
}

/// `training.loop = "authors"`: L optimizer steps per batch (the plan's summed rate counts them),
/// a different model from the clip-window loop's, and a mid-epoch resume as exact as that loop's.
#[test]
fn the_authors_loop_resumes_exactly() {
    use ronet_train::config::TrainingLoop;
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    let whole = mid_epoch_resume_is_exact(dir.path(), |c| {
        c.training.training_loop = TrainingLoop::Authors;
    });
    let log = std::fs::read_to_string(whole.join("train.log")).unwrap();
    assert!(log.contains("authors' loop: 5 optimizer steps"), "{log}");
    let (config, path) = tiny(five_steps);
    let mut authors = config.clone();
    authors.training.training_loop = TrainingLoop::Authors;
    let ratio = authors.summed_learning_rate(5, 5) / config.summed_learning_rate(5, 5);
    assert!((ratio - 5.0).abs() < 1e-9, "{ratio}");
    let clip_window = dir.path().join("clip-window");
    train(&config, &path, &options(&clip_window)).unwrap();
    assert!(weights(&whole.join("last/model.bpk")) != weights(&clip_window.join("last/model.bpk")));
}

#[test]
fn non_finite_loss_stops_and_keeps_the_last_good_checkpoint() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    let (config, path) = tiny(|c| {
        c.training.epochs = 3;
        c.training.max_steps_per_epoch = 2;
        c.training.checkpoint_every_steps = 0;
    });
    train(&config, &path, &options(&run)).unwrap();
    let good = std::fs::read(run.join("last/model.bpk")).unwrap();
    // Continue with an absurd learning rate (epochs may change on resume; lr may not, so edit
    // the recorded config to provoke it, in a run recorded before config.toml had a checksum:
    // without the checksum's line in its state, as those runs still resume).
    let (mut bad, _) = tiny(|c| {
        c.training.epochs = 6;
        c.training.max_steps_per_epoch = 2;
        c.training.checkpoint_every_steps = 0;
    });
    bad.optimizer.lr = 1e30;
    std::fs::write(run.join("config.toml"), bad.to_toml()).unwrap();
    let state = run.join("last/state.toml");
    let text = std::fs::read_to_string(&state).unwrap();
    assert!(text.contains("config_crc32"), "{text}");
    let without: String = text
        .lines()
        .filter(|l| !l.starts_with("config_crc32"))
        .map(|l| format!("{l}\n"))
        .collect();
    std::fs::write(&state, without).unwrap();
    let err = train(
        &bad,
        &path,
        &TrainOptions {
            resume: true,
            ..options(&run)
        },
    )
    .unwrap_err();
    assert!(
        matches!(err, TrainError::NonFiniteLoss { .. }),
        "expected a non-finite loss, got: {err}"
    );
    assert!(err.to_string().contains("last good checkpoint"), "{err}");
    // The kept checkpoint is the last good one and loads.
    let kept = std::fs::read(run.join("last/model.bpk")).unwrap();
    assert!(kept == good, "the last checkpoint was overwritten");
    ronet_model::checkpoint::load(&run.join("last/model.bpk"), &Device::flex()).unwrap();
    let log = std::fs::read_to_string(run.join("train.log")).unwrap();
    assert!(log.contains("non-finite loss"), "{log}");
}

/// A frame that the crop leaves empty (here one in a training and one in the
/// validation sequence) splits its sequence instead of stopping the run, and train.log says where.
#[test]
fn a_frame_the_crop_empties_is_split_around_and_logged() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    let root = synth_tree(dir.path());
    let set = ronet_data::load_sequences(&root).unwrap();
    let frame_of = |name: &str, k: usize| {
        let seq = set.sequences.iter().find(|s| s.name == name).unwrap();
        seq.frames[k].radar_path.clone()
    };
    // One point 9 m up (the crop keeps -3..3 m): nothing is left of these frames.
    let above: Vec<u8> = [5.0f32, 0.0, 9.0, 0.0, 0.0, 0.0, 0.0]
        .iter()
        .flat_map(|v| v.to_le_bytes())
        .collect();
    let (train_frame, validation_frame) = (frame_of("synth_00", 20), frame_of("synth_03", 112));
    std::fs::write(&train_frame, &above).unwrap();
    std::fs::write(&validation_frame, &above).unwrap();
    let (config, path) = tiny(|c| {
        c.data.root = root.clone();
        c.training.epochs = 1;
        c.validation.every_epochs = 1;
    });
    let run = dir.path().join("run");
    train(&config, &path, &options(&run)).expect("the run goes on around the empty frames");
    let log = std::fs::read_to_string(run.join("train.log")).unwrap();
    for (sequence, frame) in [("synth_00", &train_frame), ("synth_03", &validation_frame)] {
        let name = frame.file_stem().unwrap().to_str().unwrap();
        let note = format!("note: {sequence}: frame {name} has no point left after the crop");
        assert!(log.contains(&note), "{note}\n{log}");
    }
}

#[test]
fn two_runs_with_one_seed_are_bitwise_identical() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    let (config, path) = tiny(|c| {
        c.training.epochs = 1;
        c.training.max_steps_per_epoch = 2;
        c.training.checkpoint_every_steps = 0;
    });
    let a = dir.path().join("a");
    let b = dir.path().join("b");
    train(&config, &path, &options(&a)).unwrap();
    train(&config, &path, &options(&b)).unwrap();
    assert_eq!(metrics_without_timing(&a), metrics_without_timing(&b));
    let (wa, wb) = (
        weights(&a.join("last/model.bpk")),
        weights(&b.join("last/model.bpk")),
    );
    let diff = wa.iter().zip(&wb).filter(|(x, y)| x != y).count();
    assert_eq!(diff, 0, "{diff} of {} weights differ", wa.len());
}

#[test]
fn overwrite_removes_only_what_a_run_wrote_and_never_a_foreign_folder() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    let (config, path) = tiny(|c| c.training.epochs = 1);
    let overwrite = |run: &Path| TrainOptions {
        overwrite: true,
        ..options(run)
    };
    // A folder that is not a run directory: a config.toml beside someone's files (a project
    // folder, the working directory). Refused, nothing removed.
    let project = dir.path().join("project");
    std::fs::create_dir_all(project.join("src")).unwrap();
    std::fs::write(project.join("config.toml"), "[package]\n").unwrap();
    std::fs::write(project.join("thesis.tex"), "chapter 1").unwrap();
    std::fs::write(project.join("src/main.rs"), "fn main() {}").unwrap();
    let err = train(&config, &path, &overwrite(&project)).unwrap_err();
    assert!(err.to_string().contains("did not write"), "{err}");
    for file in ["config.toml", "thesis.tex", "src/main.rs"] {
        assert!(project.join(file).is_file(), "{file} was removed");
    }
    // A run directory with a file of the user's put into it: refused, naming it.
    let run = dir.path().join("run");
    train(&config, &path, &options(&run)).unwrap();
    std::fs::write(run.join("notes.md"), "my notes").unwrap();
    let before = std::fs::read(run.join("model.bpk")).unwrap();
    let err = train(&config, &path, &overwrite(&run)).unwrap_err();
    assert!(err.to_string().contains("notes.md"), "{err}");
    assert_eq!(std::fs::read(run.join("model.bpk")).unwrap(), before);
    assert!(run.join("notes.md").is_file());
    // Without it, --overwrite replaces the run.
    std::fs::remove_file(run.join("notes.md")).unwrap();
    train(&config, &path, &overwrite(&run)).unwrap();
    assert!(run.join(".ronet-output").is_file() && run.join("last/state.toml").is_file());
}

#[test]
fn a_run_without_its_resumable_checkpoint_is_not_replaced_silently() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    let (config, path) = tiny(|c| c.training.epochs = 1);
    train(&config, &path, &options(&run)).unwrap();
    std::fs::remove_dir_all(run.join("last")).unwrap();
    let before = std::fs::read(run.join("model.bpk")).unwrap();
    let err = train(&config, &path, &options(&run)).unwrap_err();
    assert!(
        matches!(err, TrainError::RunWithoutCheckpoint { .. })
            && err.to_string().contains("model.bpk")
            && err.to_string().contains("--overwrite"),
        "{err}"
    );
    assert_eq!(std::fs::read(run.join("model.bpk")).unwrap(), before);
}

#[test]
fn a_validation_sequence_too_short_for_the_metric_is_refused_before_training() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    // 12 frames: a few metres, under the vod protocol's shortest segment (20 m).
    let root = dir.path().join("short");
    generate(&root, &SynthOptions::vod_like(5, 12, 3), false).unwrap();
    let (config, path) = tiny(|c| c.data.root = root.clone());
    let run = dir.path().join("run");
    let err = train(&config, &path, &options(&run)).unwrap_err();
    let text = err.to_string();
    assert!(
        matches!(err, TrainError::Config { .. })
            && text.contains("data.validation")
            && text.contains("synth_03")
            && text.contains("20 m"),
        "{text}"
    );
    assert!(!run.exists(), "the run started: {run:?}");
}
