//! Synthetic View-of-Delft (docs/architecture.md §2.6): a seeded street-scene radar simulator that
//! writes a complete VoD tree (velodyne, calib with the real VoD values, three-line pose files)
//! plus `clips.toml`.
//!
//! Each sequence gets its own world ([`world`]), ego drive ([`ego`]) and radar ([`sensor`]), all drawn
//! from a ChaCha8 stream derived from (seed, sequence), so the output is byte-identical for a seed and
//! independent of thread count. The tree is built in a hidden sibling folder and renamed into place at
//! the end, so an interrupted run never leaves a tree that looks complete.

pub mod ego;
pub mod profile;
pub mod route;
pub mod sensor;
pub mod shape;
pub mod world;

use std::path::{Path, PathBuf};
use std::time::Instant;

use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::clips::{ClipSpec, ClipTable, Split};
use crate::cloud::{Field, PointCloud};
use crate::error::{DataError, Result};
use crate::geometry::{Pose, inverse, pose_from_ypr};
use crate::output::{OutputKind, StagedDir, check_replaceable};
use crate::preprocess::PreprocessConfig;
use crate::stats::{self, RealismStats, StatsAccumulator};
use crate::vod::{Calib, FramePoses, VodRoot};
pub use profile::{Profile, ProfileName};
use sensor::{Detection, Scan};
use world::World;

/// VoD's radar runs at about 13 Hz.
pub const FRAME_RATE_HZ: f64 = crate::sequence::VOD_FRAME_RATE_HZ;

/// What to generate (also the `[synth]` table of an experiment config, which the quickstart
/// generates its data root from).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SynthOptions {
    pub profile: ProfileName,
    /// Replaces the preset's parameters when set (`--profile-file`); written as `[profile]` anyway.
    #[serde(skip)]
    pub custom: Option<Profile>,
    /// Drives laid out as `sequences` says: the last fifth of them is test.
    pub sequences: usize,
    /// Further training drives after those (`synth_{sequences}`, ...; `--extra-train`): the first
    /// `sequences` drives and their split are byte-identical to a tree without them, so a model can
    /// train on more drives and be scored on the same test split.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub extra_train: usize,
    pub frames: usize,
    pub seed: u64,
}

impl SynthOptions {
    /// `sequences` drives of `frames` frames with the `vod-like` preset.
    pub fn vod_like(sequences: usize, frames: usize, seed: u64) -> SynthOptions {
        SynthOptions {
            profile: ProfileName::VodLike,
            custom: None,
            sequences,
            extra_train: 0,
            frames,
            seed,
        }
    }

    /// Every drive of the tree: `sequences` plus `extra_train`.
    pub fn drives(&self) -> usize {
        self.sequences + self.extra_train
    }

    /// The parameters in use: the custom profile if given, the named preset otherwise.
    pub fn profile(&self) -> Profile {
        self.custom
            .clone()
            .unwrap_or_else(|| Profile::preset(self.profile))
    }
}

fn is_zero(n: &usize) -> bool {
    *n == 0
}

/// One simulated frame.
#[derive(Debug, Clone)]
pub struct SimFrame {
    pub detections: Vec<Detection>,
    pub odom_from_radar: Pose,
}

/// Simulates one sequence.
pub fn simulate_sequence(profile: &Profile, frames: usize, seed: u64, index: u64) -> Vec<SimFrame> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(index);
    let dt = 1.0 / FRAME_RATE_HZ;
    let duration = frames as f64 * dt;
    let world = World::generate(
        profile,
        duration * profile.cruise_speed_max_mps + 20.0,
        duration,
        &mut rng,
    );
    let drive = ego::drive(&world.route, profile, frames, dt, &mut rng);
    let degraded = degraded_frames(profile.degraded_fraction, frames, &mut rng);
    drive
        .iter()
        .zip(degraded)
        .map(|(e, degraded)| {
            let odom_from_radar = ego::odom_from_radar(&world.route, e, profile.radar_lever_arm_m);
            let radar_velocity = ego::radar_velocity(&world.route, e, profile.radar_lever_arm_m);
            let scan = Scan {
                profile,
                odom_from_radar,
                radar_velocity,
                degraded,
            };
            let detections = scan.run(&world, &world.at_time(e.time_s), &mut rng);
            SimFrame {
                detections,
                odom_from_radar,
            }
        })
        .collect()
}

/// Stretches of 30–80 frames marked degraded until `fraction` of the frames are covered.
fn degraded_frames(fraction: f64, frames: usize, rng: &mut ChaCha8Rng) -> Vec<bool> {
    let mut mask = vec![false; frames];
    let target = (fraction * frames as f64) as usize;
    let mut covered = 0;
    while covered < target {
        let len = rng.random_range(30..=80).min(frames);
        let start = rng.random_range(0..=frames - len);
        covered += mask[start..start + len].iter().filter(|m| !**m).count();
        mask[start..start + len].iter_mut().for_each(|m| *m = true);
    }
    mask
}

/// Sequence names `synth_00`, ...; the last fifth of the first `sequences` (at least one, when there
/// are two or more) is test, and the `extra_train` drives after them are training drives.
pub fn clip_table(options: &SynthOptions) -> ClipTable {
    let s = options.sequences;
    let tests = if s >= 2 {
        (s as f64 / 5.0).round().max(1.0) as usize
    } else {
        0
    };
    let clips = (0..options.drives())
        .map(|i| ClipSpec {
            name: format!("synth_{i:02}"),
            first_frame: (i * options.frames) as u32,
            last_frame: ((i + 1) * options.frames - 1) as u32,
            split: if (s - tests..s).contains(&i) {
                Split::Test
            } else {
                Split::Train
            },
        })
        .collect();
    ClipTable {
        source: format!(
            "ronet-data synth --profile {}{} --sequences {}{} --frames {} --seed {}",
            options.profile.name(),
            if options.custom.is_some() {
                " (custom --profile-file)"
            } else {
                ""
            },
            options.sequences,
            if options.extra_train > 0 {
                format!(" --extra-train {}", options.extra_train)
            } else {
                String::new()
            },
            options.frames,
            options.seed
        ),
        clips,
    }
}

/// What `generate` did.
#[derive(Debug, Clone)]
pub struct SynthReport {
    pub out: PathBuf,
    pub frames: usize,
    pub seconds: f64,
    pub stats: RealismStats,
}

impl SynthReport {
    pub fn frames_per_second(&self) -> f64 {
        self.frames as f64 / self.seconds.max(1e-9)
    }
}

/// What `--out` holds after a synth run; `--force` replaces only this (or an empty folder).
pub const SYNTH_TREE: OutputKind = OutputKind {
    name: "ronet-data synth tree",
    unmarked_entries: &["clips.toml", "radar", "synth.toml"],
};

/// Simulates and writes a complete VoD tree to `out` (which must not exist, or be an empty folder,
/// unless `replace` is set).
pub fn generate(out: &Path, options: &SynthOptions, replace: bool) -> Result<SynthReport> {
    let invalid = |message: String| DataError::InvalidArgument {
        path: out.to_owned(),
        message,
    };
    if options.sequences == 0 || options.frames < 2 {
        return Err(invalid(
            "need at least 1 sequence of at least 2 frames".into(),
        ));
    }
    if options.drives() * options.frames > 100_000 {
        return Err(invalid(
            "VoD frame ids have 5 digits: (sequences + extra-train) × frames must be at most 100000".into(),
        ));
    }
    let occupied = out.exists()
        && std::fs::read_dir(out)
            .map(|mut d| d.next().is_some())
            .unwrap_or(true);
    if occupied && !replace {
        return Err(invalid(
            "already exists and is not empty (pass --force to replace it)".into(),
        ));
    }
    check_replaceable(out, SYNTH_TREE)?;
    let started = Instant::now();
    let profile = options.profile();
    let table = clip_table(options);
    let sequences: Vec<Vec<SimFrame>> = (0..options.drives() as u64)
        .into_par_iter()
        .map(|i| simulate_sequence(&profile, options.frames, options.seed, i))
        .collect();
    let staged = StagedDir::new(out, SYNTH_TREE)?;
    let mut stats = write_tree(staged.path(), &table, &sequences, options)?;
    if profile.planar {
        stats.target = stats::RealTarget::Automotive2d;
    }
    staged.publish()?;
    Ok(SynthReport {
        out: out.to_owned(),
        frames: options.drives() * options.frames,
        seconds: started.elapsed().as_secs_f64(),
        stats,
    })
}

fn write_file(path: &Path, bytes: &[u8]) -> Result<()> {
    std::fs::write(path, bytes).map_err(|e| DataError::io(path, e))
}

/// Writes the VoD tree and measures the realism statistics of exactly what was written.
fn write_tree(
    root: &Path,
    table: &ClipTable,
    sequences: &[Vec<SimFrame>],
    options: &SynthOptions,
) -> Result<RealismStats> {
    let calib = Calib::vod();
    let camera_from_radar = calib.camera_from_radar;
    let radar_from_camera = inverse(&camera_from_radar);
    let calib_text = calib.to_kitti_text();
    let vod = VodRoot {
        root: root.to_owned(),
        velodyne_dir: root.join("radar/training/velodyne"),
        calib_dir: root.join("radar/training/calib"),
        pose_dir: root.join("radar/training/pose"),
    };
    for dir in [&vod.velodyne_dir, &vod.calib_dir, &vod.pose_dir] {
        std::fs::create_dir_all(dir).map_err(|e| DataError::io(dir, e))?;
    }
    let crop = PreprocessConfig::default();
    // The real 2-D sequences have no camera, so their statistics have no FoV crop: neither here.
    let fov = (!options.profile().planar).then_some(&calib);
    let mut acc = StatsAccumulator::default();
    for (clip, frames) in table.clips.iter().zip(sequences) {
        // Fixed, arbitrary map and UTM anchors per sequence, like VoD's.
        let map_from_odom = pose_from_ypr(
            Vector3::new(-750.0, 1020.0, 0.0),
            0.002 * clip.first_frame as f64,
            0.0,
            0.0,
        );
        let utm_from_map = pose_from_ypr(Vector3::new(594620.0, 5761500.0, 0.0), 0.03, 0.0, 0.0);
        for (k, frame) in frames.iter().enumerate() {
            let id = clip.first_frame + k as u32;
            let cloud = to_cloud(&frame.detections);
            write_file(&vod.radar_path(id), &cloud.to_bin_bytes())?;
            write_file(&vod.calib_path(id), calib_text.as_bytes())?;
            let odom_from_camera = frame.odom_from_radar * radar_from_camera;
            let poses = FramePoses {
                odom_from_camera,
                map_from_camera: Some(map_from_odom * odom_from_camera),
                utm_from_camera: Some(utm_from_map * map_from_odom * odom_from_camera),
            };
            write_file(&vod.pose_path(id), poses.to_vod_text().as_bytes())?;
            let mask: Vec<bool> = frame.detections.iter().map(|d| d.is_static).collect();
            acc.add_frame(&cloud, &crop.crop(&cloud, fov), Some(&mask));
        }
        for w in frames.windows(2) {
            acc.add_step(&w[0].odom_from_radar, &w[1].odom_from_radar);
        }
    }
    write_file(
        &root.join(crate::clips::CLIPS_FILE),
        table.to_toml().as_bytes(),
    )?;
    write_file(&root.join(META_FILE), SynthMeta::of(options).as_bytes())?;
    Ok(acc.finish())
}

/// The simulator's behaviour version, written into every tree's `synth.toml`: bump it whenever the
/// same options would produce different data (2: measurement biases fixed per speckle cell; 3: the
/// radar ahead of the rear axle, `radar_lever_arm_m`).
pub const SIMULATOR_VERSION: u32 = 3;

/// The file in a tree's root that records how it was generated.
pub const META_FILE: &str = "synth.toml";

/// `synth.toml`: the exact settings a tree was generated with.
#[derive(Debug, Serialize)]
struct SynthMeta {
    simulator: u32,
    options: SynthOptions,
    profile: Profile,
}

impl SynthMeta {
    fn of(options: &SynthOptions) -> String {
        toml::to_string(&SynthMeta {
            simulator: SIMULATOR_VERSION,
            options: options.clone(),
            profile: options.profile(),
        })
        .expect("synth settings serialise")
    }
}

/// Whether the tree at `root` is what `generate(root, options, ..)` would write now: false when it
/// has no `synth.toml`, or one from other options, another profile or an older simulator.
pub fn is_current(root: &Path, options: &SynthOptions) -> bool {
    std::fs::read_to_string(root.join(META_FILE)).is_ok_and(|text| text == SynthMeta::of(options))
}

fn to_cloud(detections: &[Detection]) -> PointCloud {
    let values = detections
        .iter()
        .flat_map(|d| {
            [
                d.xyz[0],
                d.xyz[1],
                d.xyz[2],
                d.rcs_dbsm,
                d.v_r,
                d.v_r_compensated,
                0.0,
            ]
        })
        .collect();
    PointCloud::new(Field::VOD.to_vec(), values)
}
