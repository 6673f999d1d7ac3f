//! Parity with the authors' model: `../shared/parity` (made with their unmodified code, see
//! docs/authors-code.md) imported and compared submodule by submodule, for the single pair and the
//! 5-pair clip with history, on flex and ndarray (and wgpu with `--features wgpu`). Skipped with one
//! line when the fixture is absent.
//! Release builds only in practice (the `paper` network in a debug build takes minutes).

use std::path::PathBuf;

use burn::prelude::*;
use ronet_model::import::{ImportError, import_pytorch};
use ronet_model::parity::{self, Fixture};

/// max |ronet − authors| ≤ this × max |authors| for every compared tensor.
const TOLERANCE: f32 = 1e-4;

fn fixture() -> Option<Fixture> {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/parity");
    if !dir.join("weights.pth").is_file() {
        eprintln!("skipped: no parity fixture at {}", dir.display());
        return None;
    }
    Some(Fixture::open(&dir).expect("fixture manifest"))
}

fn check(device: Device) {
    let Some(fixture) = fixture() else { return };
    let model = parity::import_fixture(&fixture, &device).expect("import");
    let comparisons = parity::compare(&model, &fixture, &device).expect("compare");
    let table = parity::table(&comparisons);
    println!("{table}");
    let failed: Vec<_> = comparisons
        .iter()
        .filter(|c| !c.within(TOLERANCE))
        .map(|c| c.name.clone())
        .collect();
    assert!(
        failed.is_empty(),
        "beyond {TOLERANCE:e}: {failed:?}\n{table}"
    );
    // The 5 pairs of the clip, the single pair and every module above were compared.
    assert!(comparisons.len() >= 25, "{table}");
}

#[test]
fn flex_computes_the_authors_function() {
    check(Device::flex());
}

/// The parity clip is encoded pair by pair ([`parity::clip_forward`]); the 5 pairs batched (how
/// training and `run_sequence` encode) must give the same poses.
#[test]
fn only_the_batch_size_differs() {
    let Some(fixture) = fixture() else { return };
    let device = Device::flex();
    let model = parity::import_fixture(&fixture, &device).expect("import");
    let clip = parity::clip_batch(&fixture, &device).expect("clip");
    let one_by_one = parity::clip_forward(&model, &clip);
    let batched = model.forward_clips(&clip, clip.len());
    for (name, ours, theirs) in [
        ("q", batched.rotation, one_by_one.rotation),
        ("t", batched.translation, one_by_one.translation),
    ] {
        let c = parity::Comparison::of(name, ours, theirs);
        assert!(c.within(1e-5), "{c:?}");
    }
}

#[test]
#[allow(deprecated)] // NdArray is deprecated upstream; ronet still supports it
fn ndarray_computes_the_authors_function() {
    check(Device::ndarray());
}

/// The CubeCL kernels and Burn's GPU backend (the CI's wgpu stage, Mesa's software Vulkan).
#[cfg(feature = "wgpu")]
#[test]
fn wgpu_computes_the_authors_function() {
    let device = ronet_model::Backend::Wgpu
        .device()
        .expect("the wgpu tests need a Vulkan adapter (apt-get install mesa-vulkan-drivers)");
    check(device);
}

#[test]
fn a_truncated_or_missing_pth_names_the_file() {
    let Some(fixture) = fixture() else { return };
    let dir = tempfile::tempdir().unwrap();
    let bytes = std::fs::read(fixture.weights()).unwrap();
    for (name, len) in [
        ("half.pth", bytes.len() / 2),
        ("head.pth", 100),
        ("empty.pth", 0),
    ] {
        let path = dir.path().join(name);
        std::fs::write(&path, &bytes[..len]).unwrap();
        let err = import_pytorch(&path, &Device::flex())
            .map(|_| ())
            .unwrap_err();
        assert!(err.to_string().contains(name), "{name}: {err}");
        assert!(
            matches!(
                err,
                ImportError::Unreadable { .. } | ImportError::Read { .. }
            ),
            "{name}: {err:?}"
        );
    }
    let missing = dir.path().join("nowhere.pth");
    let err = import_pytorch(&missing, &Device::flex())
        .map(|_| ())
        .unwrap_err();
    assert!(err.to_string().contains("nowhere.pth"), "{err}");
}

/// The README's commands: `ronet-model import` of the fixture's weights, then `ronet-model
/// forward` on its input pair, whose `odm_q.npy` / `odm_t.npy` are the authors' outputs.
#[test]
fn import_then_forward_from_the_command_line() {
    let Some(fixture) = fixture() else { return };
    let bin = env!("CARGO_BIN_EXE_ronet-model");
    let dir = tempfile::tempdir().unwrap();
    let model = dir.path().join("authors");
    let run = |args: &[&std::ffi::OsStr]| {
        let out = std::process::Command::new(bin).args(args).output().unwrap();
        let text = format!(
            "{}{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        );
        (out.status.success(), text)
    };
    let weights = fixture.weights();
    let import = [
        "import".as_ref(),
        "--pytorch".as_ref(),
        weights.as_os_str(),
        "--out".as_ref(),
        model.as_os_str(),
    ];
    let (ok, text) = run(&import);
    assert!(ok, "{text}");
    let written = std::fs::read(model.join("model.bpk")).unwrap();
    // The network alone in model.bpk; the authors' w_x and w_q beside it, for train-step.
    let weights_file = model.join("model.bpk");
    let loss = ronet_model::checkpoint::load_loss_weights(&weights_file, &Device::flex())
        .unwrap()
        .expect("model.loss.bpk beside the import");
    assert!(model.join("model.loss.bpk").is_file());
    for (ours, name) in [(loss.w_t.val(), "out_a.w_x"), (loss.w_q.val(), "out_a.w_q")] {
        let theirs = fixture.array(name).unwrap().values[0];
        assert_eq!(ours.into_scalar::<f32>(), theirs, "{name}");
    }
    // A second import does not replace the first.
    let (ok, text) = run(&import);
    assert!(!ok && text.contains("not replacing"), "{text}");
    assert_eq!(std::fs::read(model.join("model.bpk")).unwrap(), written);
    // Nor a model.toml that someone else wrote, alone in the folder.
    let foreign = dir.path().join("foreign");
    std::fs::create_dir(&foreign).unwrap();
    std::fs::write(foreign.join("model.toml"), "# my notes\n").unwrap();
    let mut into_foreign = import;
    into_foreign[4] = foreign.as_os_str();
    let (ok, text) = run(&into_foreign);
    assert!(!ok && text.contains("model.toml exists"), "{text}");
    assert_eq!(
        std::fs::read_to_string(foreign.join("model.toml")).unwrap(),
        "# my notes\n"
    );
    assert!(!foreign.join("model.bpk").exists());

    let inputs = weights.parent().unwrap();
    let out = dir.path().join("out");
    let (ok, text) = run(&[
        "forward".as_ref(),
        "--ckpt".as_ref(),
        model.as_os_str(),
        "--inputs".as_ref(),
        inputs.as_os_str(),
        "--out".as_ref(),
        out.as_os_str(),
    ]);
    assert!(ok, "{text}");
    for name in ["odm_q", "odm_t"] {
        let ours = ronet_model::npy::Array::read(&out.join(format!("{name}.npy"))).unwrap();
        let theirs = fixture.array(&format!("out_a.{name}")).unwrap();
        assert_eq!(ours.shape, theirs.shape, "{name}");
        let diff = ours
            .values
            .iter()
            .zip(&theirs.values)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f32::max);
        assert!(diff <= 1e-4, "{name}: max abs diff {diff}");
    }
    // A folder without the pair is refused with the file named.
    let (ok, text) = run(&[
        "forward".as_ref(),
        "--ckpt".as_ref(),
        model.as_os_str(),
        "--inputs".as_ref(),
        inputs.join("clip").as_os_str(),
        "--out".as_ref(),
        out.as_os_str(),
    ]);
    assert!(!ok && text.contains("pc1.npy"), "{text}");
    // A point at x = 1e20 is refused as the radar readers refuse it (it panicked inside Burn).
    let far = dir.path().join("far");
    std::fs::create_dir(&far).unwrap();
    for name in ["pc2.npy", "ft1.npy", "ft2.npy"] {
        std::fs::copy(inputs.join(name), far.join(name)).unwrap();
    }
    let mut pc1 = ronet_model::npy::Array::read(&inputs.join("pc1.npy")).unwrap();
    pc1.values[7] = 1e20;
    std::fs::write(
        far.join("pc1.npy"),
        ronet_model::npy::to_bytes(&pc1.shape, &pc1.values),
    )
    .unwrap();
    let (ok, text) = run(&[
        "forward".as_ref(),
        "--ckpt".as_ref(),
        model.as_os_str(),
        "--inputs".as_ref(),
        far.as_os_str(),
        "--out".as_ref(),
        dir.path().join("out-far").as_os_str(),
    ]);
    assert!(
        !ok && text.contains("pc1.npy: channel 0 (x) of point 7 is 100000000000000000000")
            && !text.contains("panicked"),
        "{text}"
    );
}
