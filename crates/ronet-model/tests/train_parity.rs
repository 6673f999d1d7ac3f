//! Training parity with the authors' code: `../shared/parity/train` (their training step and one
//! clip of their loop on the forward fixture's weights, see docs/authors-code.md) against
//! `ronet-model train-step` on the same weights imported, on flex and ndarray (and wgpu with
//! `--features wgpu`). Skipped with one line when the fixture is absent. Release builds.
//!
//! Asserted, because it holds: the loss and the train-mode outputs, the gradients of the pose
//! heads and the loss weights within 1e-3 of their largest value, the names and
//! shapes of all 239 gradients, the parameters after the step, the clip's first step. Printed,
//! because it does not hold (docs/authors-code.md, "Training"): the gradients upstream of the
//! heads' input and the clip's losses after its first step.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use burn::prelude::*;
use ronet_model::ModelConfig;
use ronet_model::checkpoint;
use ronet_model::import::import_pytorch;
use ronet_model::npy;
use ronet_model::npy::Array;
use ronet_model::train_step;

/// Gradients whose exact value is 0, which the authors' float rounding leaves at noise level
/// (≤ 4e-8 of the largest gradient of the network) and no other implementation can reproduce:
/// a bias that a normalization after it removes (a `Conv1d` bias before a BatchNorm with batch
/// statistics — ronet folds it into the running mean —, a LayerNorm bias before such a BatchNorm's
/// linear layer, the key LayerNorm's bias under the softmax over keys). For them both sides must be
/// below 1e-6 of the network's largest gradient.
/// The parameters whose gradients match within 1e-3 of each tensor's largest value.
const MATCHING: [&str; 3] = ["mp_q.", "mp_t.", "w_"];

const EXACTLY_ZERO: [&str; 5] = [
    "fc_layer.propagation.mlp_convs.0.bias",
    "fc_layer.propagation_.mlp_convs.0.bias",
    "fc_layer.blocks.norm_f.bias",
    "fc_layer.blocks_.norm_f.bias",
    "encoder.norm_k.bias",
];

fn fixture() -> Option<PathBuf> {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/parity");
    if !dir.join("train/grads_manifest.tsv").is_file() {
        eprintln!(
            "skipped: no training parity fixture at {}",
            dir.join("train").display()
        );
        return None;
    }
    Some(dir)
}

/// The fixture's weights as a ronet checkpoint in `dir`.
fn imported(fixture: &Path, dir: &Path) -> PathBuf {
    let model = import_pytorch(&fixture.join("weights.pth"), &Device::flex()).expect("import");
    let weights = dir.join(checkpoint::WEIGHTS_FILE);
    checkpoint::save_trainee(&model, &weights).expect("save");
    weights
}

/// Every `.npy` under `dir` by file stem.
fn arrays(dir: &Path) -> BTreeMap<String, Array> {
    std::fs::read_dir(dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "npy"))
        .map(|p| {
            let name = p.file_stem().unwrap().to_string_lossy().into_owned();
            (name, Array::read(&p).unwrap())
        })
        .collect()
}

fn max_abs(values: &[f32]) -> f32 {
    values.iter().fold(0.0, |m, v| m.max(v.abs()))
}

fn max_diff(a: &Array, b: &Array) -> f32 {
    assert_eq!(a.values.len(), b.values.len());
    a.values
        .iter()
        .zip(&b.values)
        .map(|(x, y)| {
            if x.is_finite() {
                (x - y).abs()
            } else {
                f32::INFINITY
            }
        })
        .fold(0.0, f32::max)
}

/// The module of an authors' tensor name, for the table.
fn module(name: &str) -> String {
    let parts: Vec<&str> = name.split('.').collect();
    match parts[0] {
        "fc_layer" if parts[1] == "alph" => "CAM alph (both scales)".into(),
        "fc_layer" => {
            let large = parts[1].ends_with('_') || parts[1].contains('0');
            let sub = parts[1].replace(['0', '1'], "");
            let sub = sub.trim_end_matches('_');
            format!(
                "CAM {sub}, {}",
                if large { "R (large)" } else { "Q (dense)" }
            )
        }
        "mse_layer" | "mse_layer2" => format!("{}.{}", parts[0], parts[2]),
        "attn" => format!("COM block {}", parts[1]),
        "w_x" | "w_q" => "loss weights".into(),
        first => first.into(),
    }
}

/// (module, worst relative gradient difference, its tensor) rows, in the order first met.
fn gradient_table(ours: &BTreeMap<String, Array>, theirs: &BTreeMap<String, Array>) -> String {
    let mut rows: Vec<(String, f32, String)> = Vec::new();
    for (name, reference) in theirs {
        if EXACTLY_ZERO.contains(&name.as_str()) {
            continue;
        }
        let rel =
            max_diff(&ours[name], reference) / max_abs(&reference.values).max(f32::MIN_POSITIVE);
        let m = module(name);
        match rows.iter_mut().find(|r| r.0 == m) {
            Some(row) if rel > row.1 => {
                row.1 = rel;
                row.2 = name.clone();
            }
            Some(_) => {}
            None => rows.push((m, rel, name.clone())),
        }
    }
    let mut s = String::from(
        "| module | worst gradient difference / max abs of its tensor | tensor |\n|---|---:|---|\n",
    );
    for (m, rel, name) in rows {
        s.push_str(&format!("| {m} | {rel:.2e} | `{name}` |\n"));
    }
    s
}

/// The fraction of elements of every `after/` tensor within `tolerance`, and the largest
/// difference.
fn after_agreement(
    ours: &BTreeMap<String, Array>,
    theirs: &BTreeMap<String, Array>,
    tolerance: f32,
) -> (f64, f32) {
    let (mut within, mut total, mut worst) = (0usize, 0usize, 0.0f32);
    for (name, reference) in theirs {
        let a = ours
            .get(name)
            .unwrap_or_else(|| panic!("after/{name}.npy not written"));
        assert_eq!(a.shape, reference.shape, "after/{name}");
        for (x, y) in a.values.iter().zip(&reference.values) {
            let d = (x - y).abs();
            within += usize::from(d <= tolerance);
            total += 1;
            worst = worst.max(d);
        }
    }
    (within as f64 / total as f64, worst)
}

fn pair_step(device: Device) {
    let Some(fixture) = fixture() else { return };
    let dir = tempfile::tempdir().unwrap();
    let ckpt = imported(&fixture, dir.path());
    let out = dir.path().join("out");
    let train = fixture.join("train");
    let report = train_step::run(&ckpt, &train, &out, false, &device).expect("train-step");
    assert_eq!(report.steps.len(), 1);

    // The loss within 2e-5 relative (measured: 4e-6 on flex, 1.1e-5 on ndarray), the train-mode
    // outputs (BatchNorm with batch statistics) within 1e-4 of their largest value.
    let values = |dir: &Path, name: &str| Array::read(&dir.join(format!("{name}.npy"))).unwrap();
    for (name, tolerance) in [
        ("loss", 2e-5),
        ("loss_q", 2e-5),
        ("loss_x", 2e-5),
        ("odm_q", 1e-4),
        ("odm_t", 1e-4),
    ] {
        let (a, b) = (values(&out, name), values(&train, name));
        assert_eq!(a.values.len(), b.values.len(), "{name}");
        let bound = tolerance * max_abs(&b.values);
        assert!(
            max_diff(&a, &b) <= bound,
            "{name}: ours {a:?}, theirs {b:?}"
        );
    }

    let (ours, theirs) = (arrays(&out.join("grads")), arrays(&train.join("grads")));
    assert_eq!(
        ours.keys().collect::<Vec<_>>(),
        theirs.keys().collect::<Vec<_>>(),
        "the parameters with a gradient"
    );
    assert_eq!(theirs.len(), 239);
    let largest = theirs
        .values()
        .map(|g| max_abs(&g.values))
        .fold(0.0, f32::max);
    let table = gradient_table(&ours, &theirs);
    println!("{table}");
    let mut failed = Vec::new();
    for (name, reference) in &theirs {
        let a = &ours[name];
        assert_eq!(a.shape, reference.shape, "grads/{name}");
        let ok = if EXACTLY_ZERO.contains(&name.as_str()) {
            max_abs(&a.values) <= 1e-6 * largest && max_abs(&reference.values) <= 1e-6 * largest
        } else if MATCHING.iter().any(|m| name.starts_with(m)) {
            max_diff(a, reference) <= 1e-3 * max_abs(&reference.values)
        } else {
            a.values.iter().all(|v| v.is_finite())
        };
        if !ok {
            failed.push(name.clone());
        }
    }
    assert!(
        failed.is_empty(),
        "gradients beyond their bound: {failed:?}\n{table}"
    );

    let (fraction, worst) = after_agreement(
        &arrays(&out.join("after")),
        &arrays(&train.join("after")),
        1e-6,
    );
    println!(
        "after the step: {:.4} % within 1e-6, worst {worst:.2e}",
        100.0 * fraction
    );
    assert!(fraction >= 0.999, "{fraction}");
    assert!(worst <= 2.0 * train_step::AUTHORS_LR as f32, "{worst}");
}

fn clip_loop(device: Device) {
    let Some(fixture) = fixture() else { return };
    let dir = tempfile::tempdir().unwrap();
    let ckpt = imported(&fixture, dir.path());
    let out = dir.path().join("out");
    let clip = fixture.join("train/clip");
    let report = train_step::run(&ckpt, &clip, &out, true, &device).expect("train-step --clip");
    let reference = std::fs::read_to_string(clip.join("steps.json")).unwrap();
    let theirs: Vec<f32> = reference
        .split("\"loss\":")
        .skip(1)
        .map(|s| s.split(',').next().unwrap().trim().parse().unwrap())
        .collect();
    assert_eq!(theirs.len(), 5);
    for (j, (ours, theirs)) in report.steps.iter().zip(&theirs).enumerate() {
        println!("step {j}: loss ours {} theirs {theirs}", ours.total);
        assert!(ours.total.is_finite(), "step {j}");
    }
    // Step 0 is the pair step on the clip's first pair. The steps after it start from parameters
    // the first step's gradient differences moved (by up to 2 lr where a gradient's sign differs):
    // printed, not asserted.
    let first = report.steps[0].total;
    assert!(
        (first - theirs[0]).abs() <= 2e-5 * theirs[0].abs(),
        "step 0: ours {first}, theirs {}",
        theirs[0]
    );
    let written = std::fs::read_to_string(out.join("steps.json")).unwrap();
    assert_eq!(written.matches("\"loss_x\"").count(), 5, "{written}");
    let (fraction, worst) = after_agreement(
        &arrays(&out.join("after")),
        &arrays(&clip.join("after")),
        1e-5,
    );
    println!(
        "after the clip: {:.4} % within 1e-5, worst {worst:.2e}",
        100.0 * fraction
    );
}

#[test]
fn flex_takes_the_authors_training_step() {
    pair_step(Device::flex());
}

#[test]
fn flex_runs_the_authors_clip_loop() {
    clip_loop(Device::flex());
}

#[test]
#[allow(deprecated)] // NdArray is deprecated upstream; ronet still supports it
fn ndarray_takes_the_authors_training_step() {
    pair_step(Device::ndarray());
}

#[test]
#[allow(deprecated)]
fn ndarray_runs_the_authors_clip_loop() {
    clip_loop(Device::ndarray());
}

/// The pair step on Burn's GPU backend (CI's wgpu stage, Mesa's software Vulkan: 1 to 8 minutes;
/// the clip, five times that, is left to the CPU backends).
#[cfg(feature = "wgpu")]
#[test]
fn wgpu_takes_the_authors_training_step() {
    let device = ronet_model::Backend::Wgpu
        .device()
        .expect("the wgpu tests need a Vulkan adapter (apt-get install mesa-vulkan-drivers)");
    pair_step(device);
}

/// Bad inputs are named, a network other than the authors' is refused, an output folder that
/// holds anything is left alone.
#[test]
fn a_bad_input_or_another_network_is_named() {
    let dir = tempfile::tempdir().unwrap();
    let device = Device::flex();
    let save = |model: ronet_model::CaoRonet, name: &str| {
        let path = dir.path().join(name).join(checkpoint::WEIGHTS_FILE);
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        checkpoint::save(&model, &path).unwrap();
        path
    };
    let inputs = dir.path().join("in");
    std::fs::create_dir_all(&inputs).unwrap();
    let out = dir.path().join("out");
    let run = |ckpt: &Path| {
        train_step::run(ckpt, &inputs, &out, false, &device)
            .unwrap_err()
            .to_string()
    };

    let tiny = save(ModelConfig::tiny().init(&device), "tiny");
    let err = run(&tiny);
    assert!(
        err.contains("model.bpk")
            && err.contains("not the authors' network")
            && err.contains("`tiny`"),
        "{err}"
    );

    let authors = save(ModelConfig::authors_code().init(&device), "authors");
    let write = |name: &str, shape: &[usize], value: f32| {
        let n: usize = shape.iter().product();
        std::fs::write(inputs.join(name), npy::to_bytes(shape, &vec![value; n])).unwrap();
    };
    let err = run(&authors);
    assert!(
        err.contains("pc1.npy") && err.contains("No such file"),
        "{err}"
    );
    write("pc1.npy", &[1, 3, 100], 1.0);
    let err = run(&authors);
    assert!(
        err.contains("pc1.npy") && err.contains("expected [1, 3, 256]"),
        "{err}"
    );
    for name in ["pc1.npy", "pc2.npy", "ft1.npy", "ft2.npy"] {
        write(name, &[1, 3, 256], 1.0);
    }
    write("ft2.npy", &[1, 3, 256], f32::NAN);
    let err = run(&authors);
    assert!(
        err.contains("ft2.npy") && err.contains("channel 0 (v_r)"),
        "{err}"
    );
    write("ft2.npy", &[1, 3, 256], 1.0);
    write("gt_trans.npy", &[1, 4, 4], 0.5);
    let err = run(&authors);
    assert!(
        err.contains("gt_trans.npy") && err.contains("not a rigid transform"),
        "{err}"
    );

    std::fs::create_dir_all(&out).unwrap();
    std::fs::write(out.join("thesis.tex"), "mine").unwrap();
    let err = run(&authors);
    assert!(err.contains("not empty"), "{err}");
    assert_eq!(
        std::fs::read_to_string(out.join("thesis.tex")).unwrap(),
        "mine"
    );
}
