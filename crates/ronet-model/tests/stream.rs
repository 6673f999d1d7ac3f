//! The streaming odometer: push-by-push equals the batched sequence API, and the clip window
//! resets every L pairs from the sequence start and at every new sequence.

mod common;

use burn::prelude::*;
use ronet_data::geometry::Pose;
use ronet_model::config::WindowKind;
use ronet_model::{ModelConfig, StreamingNetwork};

fn close(a: &[Pose], b: &[Pose]) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| (x - y).abs().max() < 1e-5)
}

fn odometer(window: WindowKind) -> StreamingNetwork {
    let device = Device::flex();
    device.seed(8);
    let mut config = ModelConfig::tiny();
    config.clip_window.window = window;
    StreamingNetwork::new(config.init(&device), &device)
}

#[test]
fn pushing_frames_equals_the_batched_sequence_api() {
    for window in [WindowKind::Clip, WindowKind::Sliding] {
        let mut odo = odometer(window);
        let (frames, _) = common::sequence(odo.model().config(), 12, 1);
        let mut pushed = Vec::new();
        for frame in frames.iter().cloned() {
            if let Some(pose) = odo.push(frame).unwrap() {
                pushed.push(pose);
            }
        }
        assert_eq!(pushed.len(), 12);
        let batched = odo.run_sequence(&frames, 5).unwrap();
        assert!(
            close(&pushed, &batched),
            "{window:?}: push and run_sequence differ"
        );
    }
}

#[test]
fn clip_window_resets_every_l_pairs_and_at_a_new_sequence() {
    let mut odo = odometer(WindowKind::Clip);
    let length = odo.model().config().clip_window.length;
    let (frames, _) = common::sequence(odo.model().config(), 2 * length + 2, 2);
    let whole = odo.run_sequence(&frames, 4).unwrap();
    // Pair L starts a new window: the same as a fresh sequence starting at frame L.
    let fresh = odo.run_sequence(&frames[length..], 4).unwrap();
    assert!(close(&whole[length..length + 3], &fresh[..3]));
    // Pair 1 has a window of two states and differs from a fresh start at frame 1.
    let from_one = odo.run_sequence(&frames[1..], 4).unwrap();
    assert!(
        !close(&whole[1..2], &from_one[..1]),
        "the window must change the pose"
    );
    // reset() starts over: pushing again gives the first run's poses.
    odo.reset();
    let mut again = Vec::new();
    for frame in frames.iter().cloned() {
        again.extend(odo.push(frame).unwrap());
    }
    assert!(close(&again, &whole));
}

#[test]
fn sliding_window_keeps_the_last_l_states() {
    let mut odo = odometer(WindowKind::Sliding);
    let length = odo.model().config().clip_window.length;
    let (frames, _) = common::sequence(odo.model().config(), 2 * length, 3);
    let whole = odo.run_sequence(&frames, 4).unwrap();
    // Pair L sees states 1..=L: not the same as a fresh start at frame L.
    let fresh = odo.run_sequence(&frames[length..], 4).unwrap();
    assert!(!close(&whole[length..length + 1], &fresh[..1]));
    // But the same as a fresh start at frame 1 (whose pair L−1 sees the same L states).
    let from_one = odo.run_sequence(&frames[1..], 4).unwrap();
    assert!(close(
        &whole[length..length + 1],
        &from_one[length - 1..length]
    ));
}

#[test]
fn rejects_frames_of_the_wrong_size() {
    let mut odo = odometer(WindowKind::Clip);
    let mut config = odo.model().config().clone();
    config.num_points = 10;
    let (frames, _) = common::sequence(&config, 1, 4);
    let err = odo.push(frames[0].clone()).unwrap_err().to_string();
    assert!(err.contains("10 points") && err.contains("48"), "{err}");
}

#[test]
fn a_model_from_a_training_device_runs_in_inference_mode() {
    let train_device = Device::flex().autodiff();
    train_device.seed(8);
    let model = ModelConfig::tiny().init(&train_device);
    let (frames, _) = common::sequence(model.config(), 6, 5);
    let mut from_training = StreamingNetwork::new(model.clone(), &train_device);
    let mut plain = StreamingNetwork::new(model, &Device::flex());
    let a = from_training.run_sequence(&frames, 3).unwrap();
    // Batch statistics would make a pair's pose depend on its batch-mates: compare batch sizes too.
    let b = plain.run_sequence(&frames, 1).unwrap();
    assert!(close(&a, &b));
}

/// With `compat = "authors-code"` the window keeps refined states and a window's first state is
/// not refined: streaming, the batched sequence API and `forward_clips` still agree, and the
/// poses differ from ronet's window with the same weights.
#[test]
fn the_authors_window_agrees_across_the_three_apis() {
    use ronet_model::PairBatch;
    use ronet_model::config::Compat;
    use ronet_model::pose::output_poses;

    let device = Device::flex();
    device.seed(8);
    let mut config = ModelConfig::tiny();
    config.compat = Compat::AuthorsCode;
    let model = config.init(&device);
    let (frames, _) = common::sequence(&config, 10, 1);

    let mut odo = StreamingNetwork::new(model.clone(), &device);
    let pushed: Vec<Pose> = frames
        .iter()
        .cloned()
        .filter_map(|f| odo.push(f).unwrap())
        .collect();
    let batched = odo.run_sequence(&frames, 4).unwrap();
    assert!(close(&pushed, &batched), "push and run_sequence differ");

    let batch = PairBatch::from_frames(frames.windows(2).map(|w| (&w[0], &w[1])), &config, &device)
        .unwrap();
    let clips = output_poses(&model.forward_clips(&batch, 10));
    assert!(close(&pushed, &clips), "push and forward_clips differ");

    let ronet = model.clone().with_quirks(Compat::Ronet.quirks());
    let ronet_poses = StreamingNetwork::new(ronet, &device)
        .run_sequence(&frames, 4)
        .unwrap();
    assert!(
        !close(&pushed, &ronet_poses),
        "the compat mode changed nothing"
    );
}
