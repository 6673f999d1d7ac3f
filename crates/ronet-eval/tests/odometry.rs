//! The one odometer interface: the network and a classical method evaluated side by side through
//! `ronet_eval::evaluate`, and each method's batched `run` equal to pushing the scans one by one.

use burn::prelude::*;
use ronet_data::synth::{SynthOptions, generate};
use ronet_data::{CropConfig, DataConfig, SplitSelection};
use ronet_eval::baselines::{BaselineConfig, Method, odometer};
use ronet_eval::learned::Learned;
use ronet_eval::odometry::read_scans;
use ronet_eval::{Odometer, Preset, Protocol, evaluate};
use ronet_model::ModelConfig;

fn pushed(odometer: &mut dyn Odometer, scans: &[ronet_eval::Scan]) -> Vec<ronet_data::Pose> {
    odometer.reset();
    scans
        .iter()
        .filter_map(|s| odometer.push(s).unwrap())
        .map(|step| step.target_from_source)
        .collect()
}

#[test]
fn the_network_and_a_classical_method_run_through_the_same_interface() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("synth");
    generate(&root, &SynthOptions::vod_like(1, 40, 3), false).unwrap();
    let crop = CropConfig::default();
    let (_, sequences) = DataConfig::of_root(&root)
        .load(&crop, SplitSelection::All)
        .unwrap();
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
