//! Property tests of every parser and reader: each starts from a valid input and
//! runs seeded mutations of it (numbers replaced by NaN, infinities, huge, negative or
//! fractional values; lines deleted, doubled, swapped; truncation; garbage inserted; bytes
//! flipped). For every case: no panic; an error names the file; a value that was accepted is a
//! valid one (finite points within range, rigid poses, configs that pass their own checks).
//! Deterministic (ChaCha seeds); the number of cases is printed.

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::Path;

use burn::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use ronet_data::geometry::{Pose, pose_from_ypr, rigid_violation};
use ronet_data::kitti_poses::{format_kitti_poses, parse_kitti_poses};
use ronet_data::synth::{Profile, ProfileName};
use ronet_data::{Calib, ClipTable, Field, FramePoses, PointCloud};
use ronet_eval::baselines::BaselineConfig;
use ronet_eval::{Preset, Protocol, Trajectory};
use ronet_model::ModelConfig;
use ronet_model::checkpoint;
use ronet_train::TrainConfig;

/// Cases per text parser (the checkpoint reader, which builds a network per case, runs fewer).
const CASES: usize = 1000;

const ODD_NUMBERS: [&str; 16] = [
    "nan",
    "inf",
    "-inf",
    "1e308",
    "-1e308",
    "1e20",
    "-1",
    "0",
    "-0",
    "0.5",
    "1.5",
    "4294967296",
    "18446744073709551616",
    "-3.2e-40",
    "\"x\"",
    "[]",
];

/// One seeded mutation of `text`.
fn mutate_text(rng: &mut ChaCha8Rng, text: &str) -> String {
    let mut out = text.to_owned();
    for _ in 0..rng.random_range(1..=3) {
        out = match rng.random_range(0..7) {
            0 | 1 => replace_number(rng, &out),
            2 => {
                let lines: Vec<&str> = out.lines().collect();
                if lines.is_empty() {
                    out
                } else {
                    let i = rng.random_range(0..lines.len());
                    let mut kept: Vec<&str> = lines.clone();
                    if rng.random::<bool>() {
                        kept.remove(i);
                    } else {
                        kept.insert(i, lines[i]);
                    }
                    kept.join("\n")
                }
            }
            3 => {
                let mut lines: Vec<&str> = out.lines().collect();
                if lines.len() > 1 {
                    let (i, j) = (
                        rng.random_range(0..lines.len()),
                        rng.random_range(0..lines.len()),
                    );
                    lines.swap(i, j);
                }
                lines.join("\n")
            }
            4 => {
                let cut = char_boundary(&out, rng.random_range(0..=out.len()));
                out[..cut].to_owned()
            }
            5 => {
                let at = char_boundary(&out, rng.random_range(0..=out.len()));
                let garbage = [
                    "\"", "]", "[", "=", "\n", "{", ",", " 1 2", "é", "\0", "#", "-",
                ];
                let g = garbage[rng.random_range(0..garbage.len())];
                format!("{}{g}{}", &out[..at], &out[at..])
            }
            _ => {
                let mut bytes = out.into_bytes();
                if !bytes.is_empty() {
                    let i = rng.random_range(0..bytes.len());
                    bytes[i] ^= 1 << rng.random_range(0..8);
                }
                String::from_utf8_lossy(&bytes).into_owned()
            }
        };
    }
    out
}

fn char_boundary(s: &str, mut i: usize) -> usize {
    while !s.is_char_boundary(i) {
        i -= 1;
    }
    i
}

/// `text` with one number (a run of digits, signs, dots and exponents) replaced by an odd one.
fn replace_number(rng: &mut ChaCha8Rng, text: &str) -> String {
    let bytes = text.as_bytes();
    let starts: Vec<usize> = (0..bytes.len())
        .filter(|&i| bytes[i].is_ascii_digit() && (i == 0 || !bytes[i - 1].is_ascii_alphanumeric()))
        .collect();
    if starts.is_empty() {
        return text.to_owned();
    }
    let start = starts[rng.random_range(0..starts.len())];
    let start = if start > 0 && bytes[start - 1] == b'-' {
        start - 1
    } else {
        start
    };
    let mut end = start + 1;
    while end < bytes.len() && matches!(bytes[end], b'0'..=b'9' | b'.' | b'e' | b'E' | b'-' | b'+')
    {
        end += 1;
    }
    let odd = ODD_NUMBERS[rng.random_range(0..ODD_NUMBERS.len())];
    format!("{}{odd}{}", &text[..start], &text[end..])
}

/// Runs `cases` mutations of `valid` through `check`, which parses one case and judges an
/// accepted value; a panic or an error that does not name `file` fails the test.
fn run_text_cases(
    name: &str,
    seed: u64,
    valid: &str,
    file: &str,
    cases: usize,
    check: impl Fn(&str) -> Result<(), String>,
) -> usize {
    assert!(check(valid).is_ok(), "{name}: the valid input is refused");
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut refused = 0;
    for case in 0..cases {
        let text = mutate_text(&mut rng, valid);
        match catch_unwind(AssertUnwindSafe(|| check(&text))) {
            Err(_) => panic!("{name} case {case}: panicked on\n{text}"),
            Ok(Err(message)) => {
                assert!(
                    message.contains(file),
                    "{name} case {case}: the error does not name {file}: {message}\n{text}"
                );
                refused += 1;
            }
            Ok(Ok(())) => {}
        }
    }
    eprintln!(
        "{name}: {cases} cases, {refused} refused, {} accepted as valid",
        cases - refused
    );
    cases
}

fn rigid_all(poses: &[Pose]) -> Result<(), String> {
    match poses.iter().find_map(rigid_violation) {
        Some(why) => Err(format!("ACCEPTED a non-rigid pose: {why}")),
        None => Ok(()),
    }
}

fn some_poses() -> Vec<Pose> {
    (0..6)
        .map(|k| {
            pose_from_ypr(
                nalgebra::Vector3::new(0.4 * k as f64, 0.02 * k as f64, 0.0),
                0.01 * k as f64,
                0.001,
                -0.002,
            )
        })
        .collect()
}

/// A parse error names the file; an accepted value that is invalid yields a message without it,
/// which fails the case ("ACCEPTED ..." says why).
#[test]
fn text_parsers_survive_mutated_inputs() {
    let dir = tempfile::tempdir().unwrap();
    let file = |name: &str, text: &str| {
        let path = dir.path().join(name);
        std::fs::write(&path, text).unwrap();
        path
    };
    let mut total = 0;
    let p = Path::new("calib.txt");
    total += run_text_cases(
        "calib",
        1,
        &Calib::vod().to_kitti_text(),
        "calib.txt",
        CASES,
        |t| {
            let calib = Calib::parse(p, t).map_err(|e| e.to_string())?;
            if !calib.p2.iter().all(|v| v.is_finite()) {
                return Err("ACCEPTED a non-finite P2".into());
            }
            rigid_all(&[calib.camera_from_radar])
        },
    );
    let poses = FramePoses {
        odom_from_camera: some_poses()[3],
        map_from_camera: Some(some_poses()[2]),
        utm_from_camera: None,
    };
    let p = Path::new("00042.json");
    total += run_text_cases(
        "pose json",
        2,
        &poses.to_vod_text(),
        "00042.json",
        CASES,
        |t| {
            let parsed = FramePoses::parse(p, t).map_err(|e| e.to_string())?;
            rigid_all(&[parsed.odom_from_camera])
        },
    );
    let p = Path::new("poses.txt");
    let kitti = format_kitti_poses(&some_poses());
    total += run_text_cases("kitti poses", 3, &kitti, "poses.txt", CASES, |t| {
        let parsed = parse_kitti_poses(p, t).map_err(|e| e.to_string())?;
        rigid_all(&parsed)
    });
    let p = Path::new("clips.toml");
    total += run_text_cases(
        "clips",
        4,
        &ClipTable::vod().to_toml(),
        "clips.toml",
        CASES,
        |t| {
            ClipTable::parse(p, t)
                .map(|_| ())
                .map_err(|e| e.to_string())
        },
    );
    for (k, (name, text)) in [
        ("est.txt", Trajectory::from_poses(some_poses()).to_kitti()),
        ("est.tum", Trajectory::from_poses(some_poses()).to_tum(10.0)),
    ]
    .into_iter()
    .enumerate()
    {
        total += run_text_cases("trajectory", 5 + k as u64, &text, name, CASES, |t| {
            let path = file(name, t);
            let traj = Trajectory::read(&path, None).map_err(|e| e.to_string())?;
            rigid_all(&traj.poses)?;
            match &traj.timestamps {
                Some(ts) if ts.windows(2).any(|w| w[0] >= w[1] || w[1].is_nan()) => {
                    Err("ACCEPTED times that do not increase".into())
                }
                _ => Ok(()),
            }
        });
    }
    let protocol = Protocol::preset(Preset::Vod).to_toml();
    total += run_text_cases("protocol", 7, &protocol, "protocol.toml", CASES, |t| {
        let path = file("protocol.toml", t);
        Protocol::read(&path).map(|_| ()).map_err(|e| e.to_string())
    });
    let baselines = BaselineConfig::default().to_toml();
    total += run_text_cases("baselines", 8, &baselines, "baselines.toml", CASES, |t| {
        let path = file("baselines.toml", t);
        let config = BaselineConfig::read(&path).map_err(|e| e.to_string())?;
        config.check_ranges().map_err(|e| format!("ACCEPTED {e}"))
    });
    let profile = toml::to_string(&Profile::preset(ProfileName::VodLike)).unwrap();
    total += run_text_cases("synth profile", 9, &profile, "profile.toml", CASES, |t| {
        let path = file("profile.toml", t);
        Profile::read(&path).map(|_| ()).map_err(|e| e.to_string())
    });
    let experiment = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/tiny.toml"),
    )
    .unwrap();
    let p = Path::new("experiment.toml");
    total += run_text_cases(
        "experiment",
        10,
        &experiment,
        "experiment.toml",
        CASES,
        |t| {
            TrainConfig::parse(t, p)
                .map(|_| ())
                .map_err(|e| e.to_string())
        },
    );
    let model = ModelConfig::tiny().to_toml();
    total += run_text_cases("model config", 11, &model, "model.toml", CASES, |t| {
        ModelConfig::from_toml(t, "model.toml")
            .map(|_| ())
            .map_err(|e| e.to_string())
    });
    let sequence = "name = \"s\"\nfields = [\"x\", \"y\", \"z\", \"v_r\"]\nframes = 6\nframe_rate_hz = 13.0\nsource = \"test\"\nsplit = \"train\"\n";
    let folder = dir.path().join("folder");
    std::fs::create_dir_all(folder.join("frames")).unwrap();
    std::fs::write(folder.join("poses.txt"), &kitti).unwrap();
    // Errors name sequence.toml or, for a count that does not match, poses.txt: both in `folder/`.
    total += run_text_cases("sequence.toml", 12, sequence, "folder/", CASES, |t| {
        std::fs::write(folder.join("sequence.toml"), t).unwrap();
        let seq = ronet_data::radar_sequence::RadarSequenceDir::open(&folder)
            .map_err(|e| e.to_string())?;
        let poses = seq.read_poses().map_err(|e| e.to_string())?;
        rigid_all(&poses)
    });
    eprintln!("{total} mutated text inputs: no panic, every error names its file");
}

/// Radar `.bin` frames: flipped bytes, truncation, odd float values at random places.
#[test]
fn radar_frames_survive_mutated_bytes() {
    let mut rng = ChaCha8Rng::seed_from_u64(20);
    let valid: Vec<f32> = (0..7 * 50)
        .map(|i| ((i * 37) % 101) as f32 * 0.3 - 15.0)
        .collect();
    let odd = [
        f32::NAN,
        f32::INFINITY,
        -f32::INFINITY,
        1e20,
        -1e19,
        1.0e4 + 1.0,
        -0.0,
        f32::MIN_POSITIVE / 4.0,
        f32::MAX,
    ];
    let path = Path::new("00017.bin");
    let cases = 3000;
    for case in 0..cases {
        let mut values = valid.clone();
        for _ in 0..rng.random_range(0..3) {
            let i = rng.random_range(0..values.len());
            values[i] = odd[rng.random_range(0..odd.len())];
        }
        let mut bytes: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
        match rng.random_range(0..4) {
            0 => bytes.truncate(rng.random_range(0..bytes.len())),
            1 => {
                let i = rng.random_range(0..bytes.len());
                bytes[i] ^= 1 << rng.random_range(0..8);
            }
            2 => bytes.extend(std::iter::repeat_n(0xff, rng.random_range(1..9))),
            _ => {}
        }
        let result = catch_unwind(AssertUnwindSafe(|| {
            PointCloud::from_bin_bytes(path, &bytes, &Field::VOD)
        }));
        match result {
            Err(_) => panic!("case {case}: panicked"),
            Ok(Err(e)) => assert!(e.to_string().contains("00017.bin"), "case {case}: {e}"),
            Ok(Ok(cloud)) => {
                for (i, v) in cloud.values().iter().enumerate() {
                    let field = Field::VOD[i % 7];
                    assert!(
                        v.is_finite() && v.abs() <= field.max_abs(),
                        "case {case}: accepted {field} = {v}"
                    );
                }
            }
        }
    }
    eprintln!("{cases} mutated radar frames: no panic, every error names its file");
}

/// Checkpoints: a mutated model.toml or flipped, truncated or extended weights never load as a
/// silently different network.
#[test]
fn checkpoints_survive_mutated_files() {
    let dir = tempfile::tempdir().unwrap();
    let device = Device::flex();
    device.seed(1);
    let path = dir.path().join("model.bpk");
    checkpoint::save(&ModelConfig::tiny().init(&device), &path).unwrap();
    let toml_path = checkpoint::config_path(&path);
    let (good_toml, good_bpk) = (
        std::fs::read_to_string(&toml_path).unwrap(),
        std::fs::read(&path).unwrap(),
    );
    let mut rng = ChaCha8Rng::seed_from_u64(30);
    let cases = 300;
    for case in 0..cases {
        let (toml_text, bytes) = if case % 2 == 0 {
            (mutate_text(&mut rng, &good_toml), good_bpk.clone())
        } else {
            let mut bytes = good_bpk.clone();
            match rng.random_range(0..3) {
                0 => bytes.truncate(rng.random_range(0..bytes.len())),
                1 => {
                    let i = rng.random_range(0..bytes.len());
                    bytes[i] ^= 1 << rng.random_range(0..8);
                }
                _ => bytes.extend(std::iter::repeat_n(0u8, rng.random_range(1..64))),
            }
            (good_toml.clone(), bytes)
        };
        std::fs::write(&toml_path, &toml_text).unwrap();
        std::fs::write(&path, &bytes).unwrap();
        let result = catch_unwind(AssertUnwindSafe(|| checkpoint::load(&path, &device)));
        match result {
            Err(_) => panic!("case {case}: panicked on\n{toml_text}"),
            Ok(Err(e)) => {
                let msg = e.to_string();
                assert!(
                    msg.contains("model.toml") || msg.contains("model.bpk"),
                    "case {case}: {msg}"
                );
            }
            Ok(Ok(model)) => {
                // Accepted: then it is the saved network (the weights verified by their
                // checksum, the config by its own) — or the mutation did not change a value.
                assert_eq!(bytes, good_bpk, "case {case}: changed weights loaded");
                let saved = ModelConfig::from_toml(
                    good_toml.split("\n[checksum]").next().unwrap(),
                    "saved",
                )
                .unwrap();
                assert_eq!(
                    model.config(),
                    &saved,
                    "case {case}: a changed config loaded"
                );
            }
        }
    }
    eprintln!("{cases} mutated checkpoints: no panic, never a changed network loaded");
}

/// One seeded byte mutation: a flipped bit, a stretch stomped with 0xff (a length field that
/// claims gigabytes), garbage inserted, or the end cut off.
fn mutate_bytes(rng: &mut ChaCha8Rng, bytes: &mut Vec<u8>) {
    for _ in 0..rng.random_range(1..4) {
        let i = rng.random_range(0..bytes.len());
        match rng.random_range(0..4) {
            0 => bytes[i] ^= 1 << rng.random_range(0..8),
            1 => {
                let end = (i + rng.random_range(1..9)).min(bytes.len());
                bytes[i..end].fill(0xff);
            }
            2 => {
                let garbage: Vec<u8> = (0..rng.random_range(1..17)).map(|_| rng.random()).collect();
                bytes.splice(i..i, garbage);
            }
            _ => bytes.truncate(i.max(1)),
        }
    }
}

/// Bags of both formats: `inspect` and `convert` of mutated files never panic, every error names
/// the bag, and a conversion that succeeds holds only finite points within a radar's range.
#[test]
fn bags_survive_mutated_bytes() {
    use ronet_data::bag::write::{ExportOptions, export};
    use ronet_data::bag::{BagFormat, BagOptions, convert, inspect};
    use ronet_data::synth::{SynthOptions, generate};

    let tmp = tempfile::tempdir().unwrap();
    let tree = tmp.path().join("synth");
    generate(&tree, &SynthOptions::vod_like(1, 6, 9), false).unwrap();
    let drive = &ronet_data::load_sequences(&tree).unwrap().sequences[0];
    let options = BagOptions {
        gt_topic: Some("/odom".into()),
        ..Default::default()
    };
    let mut rng = ChaCha8Rng::seed_from_u64(37);
    let (cases, mut converted) = (300, 0);
    for format in [BagFormat::Ros1, BagFormat::Mcap] {
        let good = tmp.path().join(format!("good-{format:?}"));
        let export_options = ExportOptions {
            format,
            ..Default::default()
        };
        export(drive, &good, &export_options).unwrap();
        let good = std::fs::read(&good).unwrap();
        for case in 0..cases {
            let mut bytes = good.clone();
            mutate_bytes(&mut rng, &mut bytes);
            let path = tmp.path().join(format!("case-{format:?}-{case}.bag"));
            std::fs::write(&path, &bytes).unwrap();
            let out = tmp.path().join(format!("out-{format:?}-{case}"));
            let result = catch_unwind(AssertUnwindSafe(|| {
                (inspect(&path).map(|_| ()), convert(&path, &options, &out))
            }));
            let Ok((inspected, conversion)) = result else {
                panic!("{format:?} case {case}: panicked");
            };
            let name = path.file_name().unwrap().to_string_lossy().into_owned();
            let errors = [
                inspected.err().map(|e| e.to_string()),
                conversion.as_ref().err().map(|e| e.to_string()),
            ];
            for e in errors.into_iter().flatten() {
                assert!(e.contains(&name), "{format:?} case {case}: {e}");
            }
            if conversion.is_ok() {
                converted += 1;
                let seq = &ronet_data::load_sequences(&out).unwrap().sequences[0];
                for k in 0..seq.len() {
                    let cloud = seq.read_frame(k).unwrap();
                    let stride = cloud.stride();
                    for (i, v) in cloud.values().iter().enumerate() {
                        let field = cloud.fields()[i % stride];
                        assert!(
                            v.is_finite() && v.abs() <= field.max_abs(),
                            "{format:?} case {case}: frame {k} has {field} = {v}"
                        );
                    }
                }
            }
        }
    }
    eprintln!(
        "{} mutated bags: no panic, every error names its bag, {converted} converted with valid points",
        2 * cases
    );
}

/// `.npy` arrays (the parity fixture's and `ronet-model forward` / `train-step` inputs): a mutated
/// file never panics the reader, an error names it, and an accepted array has exactly the values
/// its shape says.
#[test]
fn npy_arrays_survive_mutated_bytes() {
    use ronet_model::npy::{Array, to_bytes};

    let values: Vec<f32> = (0..3 * 64)
        .map(|i| (i as f32 * 0.37).sin() * 20.0)
        .collect();
    let good = to_bytes(&[1, 3, 64], &values);
    let tmp = tempfile::tempdir().unwrap();
    let path = tmp.path().join("pc1.npy");
    let mut rng = ChaCha8Rng::seed_from_u64(41);
    let (cases, mut accepted) = (2000, 0);
    for case in 0..cases {
        let mut bytes = good.clone();
        mutate_bytes(&mut rng, &mut bytes);
        std::fs::write(&path, &bytes).unwrap();
        match catch_unwind(AssertUnwindSafe(|| Array::read(&path))) {
            Err(_) => panic!("case {case}: panicked"),
            Ok(Err(e)) => assert!(e.to_string().contains("pc1.npy"), "case {case}: {e}"),
            Ok(Ok(array)) => {
                accepted += 1;
                let len: usize = array.shape.iter().product();
                assert_eq!(array.values.len(), len, "case {case}: {:?}", array.shape);
            }
        }
    }
    eprintln!(
        "{cases} mutated .npy files: no panic, {accepted} read with as many values as their shape"
    );
}
