//! Checkpoints: round trip, and every bad case with its error.

mod common;

use burn::prelude::*;
use ronet_model::checkpoint::{config_path, load, save};
use ronet_model::{ModelConfig, ModelError, PairBatch};

fn outputs(model: &ronet_model::CaoRonet, seed: u64) -> Vec<f32> {
    let config = model.config();
    let (frames, _) = common::sequence(config, 5, seed);
    let device = Device::flex();
    let batch =
        PairBatch::from_frames(frames.windows(2).map(|w| (&w[0], &w[1])), config, &device).unwrap();
    let out = model.forward_clips(&batch, 5);
    let mut v = out
        .rotation
        .into_data()
        .convert::<f32>()
        .try_into_vec::<f32>()
        .unwrap();
    v.extend(
        out.translation
            .into_data()
            .convert::<f32>()
            .try_into_vec::<f32>()
            .unwrap(),
    );
    v
}

#[test]
fn round_trip_gives_identical_outputs() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("model.bpk");
    let device = Device::flex();
    device.seed(3);
    let model = ModelConfig::tiny().init(&device);
    save(&model, &path).unwrap();
    assert!(config_path(&path).is_file());
    let loaded = load(&path, &device).unwrap();
    assert_eq!(loaded.config(), model.config());
    assert_eq!(outputs(&loaded, 1), outputs(&model, 1));
    // Nothing but the two files is left behind (no temp files).
    let names: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(names.len(), 2, "{names:?}");
}

#[test]
fn rejects_missing_config() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("model.bpk");
    save(&ModelConfig::tiny().init(&Device::flex()), &path).unwrap();
    std::fs::remove_file(config_path(&path)).unwrap();
    let err = load(&path, &Device::flex()).unwrap_err();
    assert!(matches!(err, ModelError::MissingConfig { .. }), "{err}");
    assert!(err.to_string().contains("model.toml"), "{err}");
}

#[test]
fn rejects_malformed_config_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("model.bpk");
    save(&ModelConfig::tiny().init(&Device::flex()), &path).unwrap();
    let text = std::fs::read_to_string(config_path(&path)).unwrap();
    std::fs::write(
        config_path(&path),
        text.replace("num_points = 48", "num_points = \"many\""),
    )
    .unwrap();
    let err = load(&path, &Device::flex()).unwrap_err().to_string();
    assert!(
        err.contains("model.toml") && err.contains("num_points"),
        "{err}"
    );
}

/// The checkpoint's TOML without its `[checksum]` table (as checkpoints were before it).
fn strip_checksum(weights: &std::path::Path) {
    let text = std::fs::read_to_string(config_path(weights)).unwrap();
    let config = text.split("\n[checksum]").next().unwrap();
    std::fs::write(config_path(weights), config).unwrap();
}

#[test]
fn rejects_truncated_weights() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("model.bpk");
    save(&ModelConfig::tiny().init(&Device::flex()), &path).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    std::fs::write(&path, &bytes[..bytes.len() / 2]).unwrap();
    let err = load(&path, &Device::flex()).unwrap_err();
    assert!(matches!(err, ModelError::ChecksumMismatch { .. }), "{err}");
    assert!(err.to_string().contains("model.bpk"), "{err}");
    // Without a checksum (an older checkpoint) the reader itself refuses the file.
    strip_checksum(&path);
    let err = load(&path, &Device::flex()).unwrap_err();
    assert!(matches!(err, ModelError::BadWeights { .. }), "{err}");
    assert!(err.to_string().contains("model.bpk"), "{err}");
}

/// 64 flipped bytes inside the weights loaded silently (t_rel 1190 instead of
/// 1.60), and so did `features` swapped in model.toml. Both are refused; an older checkpoint
/// without checksums still loads, and an edited config loads once its `config_crc32` is deleted.
#[test]
fn flipped_weight_bytes_and_an_edited_config_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("model.bpk");
    let device = Device::flex();
    let mut config = ModelConfig::tiny();
    config.features = vec![ronet_data::Field::Vr, ronet_data::Field::Rcs];
    save(&config.init(&device), &path).unwrap();
    let good = std::fs::read(&path).unwrap();
    let mut flipped = good.clone();
    let middle = flipped.len() / 2;
    for b in &mut flipped[middle..middle + 64] {
        *b ^= 0x5a;
    }
    std::fs::write(&path, &flipped).unwrap();
    let err = load(&path, &device).unwrap_err();
    assert!(
        matches!(
            err,
            ModelError::ChecksumMismatch {
                what: "the weights file",
                ..
            }
        ) && err.to_string().contains("model.bpk"),
        "{err}"
    );
    std::fs::write(&path, &good).unwrap();
    let toml_path = config_path(&path);
    let text = std::fs::read_to_string(&toml_path).unwrap();
    let swapped = text.replace(
        r#"features = ["v_r", "rcs"]"#,
        r#"features = ["rcs", "v_r"]"#,
    );
    assert_ne!(swapped, text);
    std::fs::write(&toml_path, &swapped).unwrap();
    let err = load(&path, &device).unwrap_err();
    assert!(
        matches!(
            err,
            ModelError::ChecksumMismatch {
                what: "the config",
                ..
            }
        ) && err.to_string().contains("model.toml")
            && err.to_string().contains("config_crc32"),
        "{err}"
    );
    // On purpose: without the config line the edited config loads (the weights are still checked).
    let kept: String = swapped
        .lines()
        .filter(|l| !l.starts_with("config_crc32"))
        .map(|l| format!("{l}\n"))
        .collect();
    std::fs::write(&toml_path, kept).unwrap();
    assert!(load(&path, &device).is_ok());
    // Comments and layout are not the config: a re-indented, commented file still verifies.
    std::fs::write(&toml_path, text.replace("preset = ", "# note\npreset = ")).unwrap();
    assert!(load(&path, &device).is_ok());
    strip_checksum(&path);
    assert!(load(&path, &device).is_ok(), "an older checkpoint loads");
}

#[test]
fn rejects_weights_of_another_preset() {
    let dir = tempfile::tempdir().unwrap();
    let device = Device::flex();
    let tiny = dir.path().join("tiny.bpk");
    let small = dir.path().join("small.bpk");
    save(&ModelConfig::tiny().init(&device), &tiny).unwrap();
    save(&ModelConfig::small().init(&device), &small).unwrap();
    // small's weights beside tiny's config, and the other way round (no checksums, which would
    // refuse the pairing before the network does).
    strip_checksum(&tiny);
    std::fs::copy(config_path(&tiny), config_path(&small)).unwrap();
    let err = load(&small, &device).unwrap_err();
    assert!(matches!(err, ModelError::Mismatch { .. }), "{err}");
    assert!(err.to_string().contains("tiny"), "{err}");
    let mut config = ModelConfig::tiny();
    config.registration.mlp = vec![32, 64];
    std::fs::write(config_path(&tiny), config.to_toml()).unwrap();
    let err = load(&tiny, &device).unwrap_err();
    assert!(matches!(err, ModelError::Mismatch { .. }), "{err}");
}

/// The committed model was written while the loss weights were part of the network: it still
/// loads (the same outputs as a network saved without them), and its trained loss weights are read
/// from inside it. A checkpoint written now holds the network alone; training's loss weights go
/// beside it and come back exactly.
#[test]
fn the_loss_weights_stay_out_of_an_inference_checkpoint_and_old_ones_still_load() {
    use ronet_model::checkpoint::{
        load_loss_weights, load_trainee, loss_weights_path, save_trainee,
    };
    let device = Device::flex();
    let old = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../models/ronet-small-synth/model.bpk");
    let model = load(&old, &device).expect("the committed model loads");
    let inside = load_loss_weights(&old, &device)
        .unwrap()
        .expect("its loss weights are inside it");
    let (w_t, w_q) = (
        inside.w_t.val().into_scalar::<f32>(),
        inside.w_q.val().into_scalar::<f32>(),
    );
    assert!(
        (w_t, w_q) != (0.0, -2.5),
        "trained, not the initial values: {w_t} {w_q}"
    );

    let dir = tempfile::tempdir().unwrap();
    let plain = dir.path().join("model.bpk");
    save(&model, &plain).unwrap();
    assert!(!loss_weights_path(&plain).exists());
    assert!(
        load_loss_weights(&plain, &device).unwrap().is_none(),
        "no loss weights inside"
    );
    let again = load(&plain, &device).unwrap();
    assert_eq!(outputs(&model, 3), outputs(&again, 3));
    let old_size = std::fs::metadata(&old).unwrap().len();
    let new_size = std::fs::metadata(&plain).unwrap().len();
    assert!(
        new_size < old_size,
        "{new_size} bytes, the old file {old_size}"
    );

    let trainee = ronet_model::training::Trainee {
        network: again,
        loss_weights: inside,
    };
    let with_loss = dir.path().join("run").join("model.bpk");
    std::fs::create_dir_all(with_loss.parent().unwrap()).unwrap();
    save_trainee(&trainee, &with_loss).unwrap();
    assert!(loss_weights_path(&with_loss).is_file());
    let back = load_trainee(&with_loss, &device).unwrap();
    assert_eq!(back.loss_weight_values(), (w_t, w_q));
    assert_eq!(outputs(&back.network, 3), outputs(&model, 3));

    // A damaged loss-weights file is named, not silently replaced by fresh weights.
    std::fs::write(loss_weights_path(&with_loss), b"not a burnpack").unwrap();
    let err = load_trainee(&with_loss, &device).unwrap_err().to_string();
    assert!(err.contains("model.loss.bpk"), "{err}");
    // Nor is a burnpack without them (here: the network's own weights).
    std::fs::copy(&with_loss, loss_weights_path(&with_loss)).unwrap();
    let err = load_trainee(&with_loss, &device).unwrap_err().to_string();
    assert!(
        err.contains("model.loss.bpk") && err.contains("loss_weights"),
        "{err}"
    );
}
