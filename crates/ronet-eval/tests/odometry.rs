//! The one odometer interface: the network and a classical method evaluated side by side through
//! `ronet_eval::evaluate`, each method's batched `run` equal to pushing the scans one by one, and a
//! randomized method run with several seeds.

use burn::prelude::*;
use ronet_data::synth::{SynthOptions, generate};
use ronet_data::{CropConfig, DataConfig, SplitSelection};
use ronet_eval::baselines::{BaselineConfig, Method, odometer};
use ronet_eval::learned::Learned;
use ronet_eval::odometry::read_scans;
use ronet_eval::{Odometer, Preset, Protocol, evaluate, evaluate_seeded};
use ronet_model::ModelConfig;

fn pushed(odometer: &mut dyn Odometer, scans: &[ronet_eval::Scan]) -> Vec<ronet_data::Pose> {
    odometer.reset();
    scans
        .iter()
        .filter_map(|s| odometer.push(s).unwrap())
        .map(|step| step.target_from_source)
        .collect()
}

/// A synthetic tree generated under `dir`, every sequence loaded with the default crop.
fn synth_sequences(dir: &std::path::Path, options: &SynthOptions) -> Vec<ronet_data::Sequence> {
    let root = dir.join("synth");
    generate(&root, options, false).unwrap();
    let (_, sequences) = DataConfig::of_root(&root)
        .load(&CropConfig::default(), SplitSelection::All)
        .unwrap();
    sequences
}

#[test]
fn the_network_and_a_classical_method_run_through_the_same_interface() {
    let dir = tempfile::tempdir().unwrap();
    let sequences = synth_sequences(dir.path(), &SynthOptions::vod_like(1, 40, 3));
    let crop = CropConfig::default();
    let device = Device::flex();
    device.seed(0);
    let model = ModelConfig::tiny().init(&device);
    let preprocess = model.config().preprocess(&crop);
    let config = BaselineConfig::default();
    let mut odometers: Vec<Box<dyn Odometer>> = vec![
        Box::new(Learned::new(model, &device, preprocess, 7)),
        Box::new(odometer(Method::Kiss, &config).unwrap()),
    ];

    let scans = read_scans(&sequences[0], &crop).unwrap();
    for odometer in odometers.iter_mut() {
        let batched: Vec<_> = odometer
            .run(&scans)
            .unwrap()
            .into_iter()
            .map(|s| s.target_from_source)
            .collect();
        let one_by_one = pushed(odometer.as_mut(), &scans);
        assert_eq!(batched.len(), scans.len() - 1, "{}", odometer.name());
        let worst = batched
            .iter()
            .zip(&one_by_one)
            .map(|(a, b)| (a - b).abs().max())
            .fold(0.0, f64::max);
        assert!(
            worst < 1e-5,
            "{}: run and push differ by {worst}",
            odometer.name()
        );
    }

    let protocol = Protocol::preset(Preset::Vod);
    let (rows, tracks) = evaluate(&mut odometers, &sequences, &crop, &protocol).unwrap();
    let names: Vec<&str> = rows.iter().map(|r| r.method.as_str()).collect();
    assert_eq!(names, ["ronet", "kiss"]);
    assert!(rows.iter().all(|r| r.ms_per_frame.is_some()));
    assert_eq!(tracks.len(), sequences.len());
    for track in &tracks {
        assert_eq!(track.estimates.len(), 2);
        assert!(
            track
                .estimates
                .iter()
                .all(|(_, poses)| poses.len() == track.gt.len())
        );
    }

    // A method that needs a field the data lacks is refused before anything runs, naming both.
    let mut without_vr = sequences.clone();
    without_vr[0].fields.retain(|f| *f != ronet_data::Field::Vr);
    let mut doppler: Vec<Box<dyn Odometer>> =
        vec![Box::new(odometer(Method::Doppler, &config).unwrap())];
    let err = evaluate(&mut doppler, &without_vr, &crop, &protocol)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("doppler") && err.contains("v_r") && err.contains(&without_vr[0].name),
        "{err}"
    );
}

/// `ronet-eval --seeds`: a randomized method's runs with several seeds become one row whose every
/// number is the mean of the runs; the first run is the method run once with its configured seed,
/// and only its trajectories stay in the tracks.
#[test]
fn runs_with_several_seeds_report_their_mean() {
    let dir = tempfile::tempdir().unwrap();
    let sequences = synth_sequences(dir.path(), &SynthOptions::vod_like(2, 150, 5));
    let crop = CropConfig::default();
    let protocol = Protocol::preset(Preset::Vod);
    let base = BaselineConfig::default();
    let seeded: Vec<BaselineConfig> = (0..3).map(|k| base.with_seed_offset(k)).collect();
    let first_seed = base.kiss_doppler.velocity.seed;
    assert_eq!(base.seed_of(Method::KissDoppler), Some(first_seed));
    assert_eq!(base.seed_of(Method::Kiss), None, "kiss has no seed");
    assert_eq!(seeded[2].kiss_doppler.velocity.seed, first_seed + 2);
    assert_eq!(
        seeded[2].doppler.velocity.seed,
        base.doppler.velocity.seed + 2
    );

    let mut odometers: Vec<Box<dyn Odometer>> =
        vec![Box::new(odometer(Method::Kiss, &base).unwrap())];
    let mut seeds = vec![None];
    for (k, config) in seeded.iter().enumerate() {
        odometers.push(Box::new(odometer(Method::KissDoppler, config).unwrap()));
        seeds.push(Some(first_seed + k as u64));
    }
    let (rows, tracks) =
        evaluate_seeded(&mut odometers, &seeds, &sequences, &crop, &protocol).unwrap();
    let names: Vec<&str> = rows.iter().map(|r| r.method.as_str()).collect();
    assert_eq!(names, ["kiss", "kiss-doppler"]);
    assert!(rows[0].runs.is_empty());
    let merged = &rows[1];
    let run_seeds: Vec<u64> = merged.runs.iter().map(|r| r.seed).collect();
    assert_eq!(run_seeds, [first_seed, first_seed + 1, first_seed + 2]);
    for (i, s) in merged.report.sequences.iter().enumerate() {
        let runs: Vec<f64> = merged.runs.iter().map(|r| r.t_rel[i].unwrap()).collect();
        let mean = runs.iter().sum::<f64>() / 3.0;
        assert!(
            (s.t_rel.unwrap() - mean).abs() < 1e-12,
            "{}: {runs:?}",
            s.name
        );
        let r_mean = merged.runs.iter().map(|r| r.r_rel[i].unwrap()).sum::<f64>() / 3.0;
        assert!((s.r_rel.unwrap() - r_mean).abs() < 1e-12);
    }
    let means = merged
        .runs
        .iter()
        .map(|r| r.mean_t_rel.unwrap())
        .sum::<f64>()
        / 3.0;
    assert!((merged.report.mean.t_rel.unwrap() - means).abs() < 1e-12);
    assert!(
        merged.report.notes[0].starts_with("mean of 3 runs"),
        "{:?}",
        merged.report.notes
    );
    let table = ronet_eval::report::markdown_table(&rows);
    assert!(
        table.contains("| kiss-doppler (mean of 3 seeds) |"),
        "{table}"
    );
    assert!(table.contains("| kiss |"), "{table}");
    let csv = ronet_eval::report::csv(&rows);
    assert!(
        csv.lines().next().unwrap().ends_with(",ms_per_frame,seeds"),
        "{csv}"
    );
    for line in csv.lines().skip(1) {
        let seeds = if line.starts_with("kiss-doppler,") {
            "3"
        } else {
            "1"
        };
        assert!(line.ends_with(&format!(",{seeds}")), "{line}");
    }

    // The first run is the method run once, with its configured seed; the tracks hold its
    // trajectories and kiss's, no others.
    let mut once: Vec<Box<dyn Odometer>> =
        vec![Box::new(odometer(Method::KissDoppler, &base).unwrap())];
    let (single, single_tracks) = evaluate(&mut once, &sequences, &crop, &protocol).unwrap();
    for (i, s) in single[0].report.sequences.iter().enumerate() {
        assert_eq!(s.t_rel, merged.runs[0].t_rel[i]);
    }
    for (track, alone) in tracks.iter().zip(&single_tracks) {
        let names: Vec<&str> = track.estimates.iter().map(|(n, _)| n.as_str()).collect();
        assert_eq!(names, ["kiss", "kiss-doppler"]);
        assert_eq!(track.estimates[1].1, alone.estimates[0].1);
    }
}
