//! `convert`: one pass over a bag into a radar-sequence folder — the scans written as they are
//! read under provisional names, then put in stamp order, posed from the frame tree and named.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use super::ground_truth::{FrameTree, LookupError};
use super::pointcloud2;
use super::stamps::{self, Clock};
use super::wire::{PointCloud2Msg, decode_poses, is_point_cloud2, is_pose_type};
use super::{BagOptions, TF_STATIC_TOPIC, TF_TOPIC, Truncation, for_each_message, inspect};
use crate::cloud::{Field, field_list};
use crate::error::{DataError, Result};
use crate::geometry::{Pose, inverse};
use crate::interrupt::{RemoveOnInterrupt, remove_on_interrupt};
use crate::kitti_poses::format_kitti_poses;
use crate::output::{OutputKind, StagedDir, write_atomic};
use crate::radar_sequence::{RadarSequenceDir, SequenceMeta};

mod report;
pub use report::ConvertReport;

/// The folder `convert` writes (and may replace).
pub const BAG_SEQUENCE: OutputKind = OutputKind {
    name: "ronet-data convert sequence",
    unmarked_entries: &[],
};

/// One scan, written under a provisional name while the pass runs.
struct Scan {
    /// Its time on the chosen clock (the header stamp until [`choose_clock`]).
    stamp_ns: i64,
    /// The bag's record time.
    record_ns: i64,
    /// Index in read order (the provisional file name).
    read_index: usize,
}

/// What the one pass over a bag collected.
struct ReadPass {
    tree: FrameTree,
    scans: Vec<Scan>,
    /// The fields and frame id of the first scan (every scan must have the same).
    layout: Option<(Vec<Field>, String)>,
    dropped_non_finite: usize,
    /// Messages per type on the ground-truth topic.
    gt_types: BTreeMap<String, usize>,
    /// `(parent, child)` of the first ground-truth pose (not for a TF topic).
    gt_child: Option<(String, String)>,
    truncation: Option<Truncation>,
}

/// The scans that got a pose, in stamp order, and why the others did not.
struct PosedScans {
    kept: Vec<(Scan, Pose)>,
    duplicate_stamps: usize,
    outside: (usize, usize),
}

fn provisional_frame(frames_dir: &Path, read_index: usize) -> PathBuf {
    frames_dir.join(format!("read-{read_index:08}.bin"))
}

/// Converts the scans of `options.topic` in the bag at `path` into the radar-sequence folder
/// `out` (written whole or not at all).
pub fn convert(path: &Path, options: &BagOptions, out: &Path) -> Result<ConvertReport> {
    let topic = match &options.topic {
        Some(t) => t.clone(),
        None => only_point_cloud_topic(path)?,
    };
    let staged = StagedDir::new(out, BAG_SEQUENCE)?;
    let frames_dir = staged.path().join("frames");
    std::fs::create_dir_all(&frames_dir).map_err(|e| DataError::io(&frames_dir, e))?;
    let mut pass = read_pass(path, options, &topic, &frames_dir)?;
    let (clock, stamp_note) = choose_clock(path, options, &topic, &mut pass.scans)?;
    let Some((fields, frame_id)) = pass.layout.clone() else {
        return Err(DataError::InvalidArgument {
            path: path.to_owned(),
            message: format!(
                "no PointCloud2 scan on topic `{topic}`{}",
                cut_short(&pass.truncation)
            ),
        });
    };
    // Without a ground-truth topic the folder gets no poses.txt: odometry runs, nothing is scored.
    let posing = match &options.gt_topic {
        Some(gt_topic) => Some(ground_truth_frames(
            path, options, &pass, gt_topic, &frame_id,
        )?),
        None => None,
    };
    let scans = pass.scans.len();
    let posed = pose_scans(path, &pass.tree, posing.as_ref(), pass.scans)?;
    let source = match (&posing, &options.gt_topic) {
        (Some((world, body, _)), Some(gt_topic)) => format!(
            "ronet-data convert {} --topic {topic} --gt-topic {gt_topic} ({}; sensor pose = \
             {world} → {body} · {body} → {frame_id})",
            path.display(),
            pass.gt_types.keys().cloned().collect::<Vec<_>>().join(", ")
        ),
        _ => format!(
            "ronet-data convert {} --topic {topic} (no ground truth: no poses.txt)",
            path.display()
        ),
    };
    let name = path
        .file_stem()
        .map_or_else(|| "bag".into(), |s| s.to_string_lossy().into_owned());
    let meta = SequenceMeta {
        name,
        fields: fields.iter().map(|f| f.name().to_owned()).collect(),
        frames: posed.kept.len(),
        frame_rate_hz: 1.0,
        source,
        split: crate::clips::Split::Unassigned,
    };
    write_sequence(staged.path(), meta, &posed.kept, scans, posing.is_some())?;
    let out = staged.publish()?;
    Ok(ConvertReport {
        out,
        topic,
        frame_id,
        fields,
        scans,
        frames: posed.kept.len(),
        dropped_non_finite_points: pass.dropped_non_finite,
        outside_ground_truth: posed.outside,
        duplicate_stamps: posed.duplicate_stamps,
        truncation: pass.truncation,
        ground_truth: posing.is_some(),
        clock,
        stamp_note,
    })
}

/// Times the scans on the clock of `options.stamps` ([`stamps::choose`]).
fn choose_clock(
    path: &Path,
    options: &BagOptions,
    topic: &str,
    scans: &mut [Scan],
) -> Result<(Clock, Option<String>)> {
    let header: Vec<i64> = scans.iter().map(|s| s.stamp_ns).collect();
    let record: Vec<i64> = scans.iter().map(|s| s.record_ns).collect();
    let (clock, note) =
        stamps::choose(options.stamps, topic, &header, &record).map_err(|message| {
            DataError::InvalidArgument {
                path: path.to_owned(),
                message,
            }
        })?;
    if clock == Clock::Receive {
        for scan in scans.iter_mut() {
            scan.stamp_ns = scan.record_ns;
        }
    }
    Ok((clock, note))
}

/// The one pass: every scan of `topic` decoded and written to `frames_dir` under its read index,
/// every transform of the ground-truth topic, /tf and /tf_static into the frame tree.
fn read_pass(
    path: &Path,
    options: &BagOptions,
    topic: &str,
    frames_dir: &Path,
) -> Result<ReadPass> {
    let gt_topic = options.gt_topic.as_deref();
    let mut pass = ReadPass {
        tree: FrameTree::default(),
        scans: Vec::new(),
        layout: None,
        dropped_non_finite: 0,
        gt_types: BTreeMap::new(),
        gt_child: None,
        truncation: None,
    };
    let in_message = |topic: &str, i: usize, why: String| DataError::MalformedBag {
        path: path.to_owned(),
        offset: None,
        message: format!("{topic} message {i}: {why}"),
    };
    let mut counts: BTreeMap<String, usize> = BTreeMap::new();
    pass.truncation = for_each_message(path, |m| {
        let count = counts.entry(m.topic.to_owned()).or_default();
        let i = *count;
        *count += 1;
        let Some(encoding) = m.encoding else {
            return Ok(());
        };
        let bad = |why: String| in_message(m.topic, i, why);
        if m.topic == topic {
            if !is_point_cloud2(m.datatype) {
                return Err(bad(format!(
                    "{} is not sensor_msgs/PointCloud2",
                    m.datatype
                )));
            }
            let msg = PointCloud2Msg::decode(m.data, encoding).map_err(bad)?;
            let resolved = options.fields.resolve(&msg.fields).map_err(bad)?;
            let decoded = pointcloud2::decode_cloud(&msg, &resolved).map_err(bad)?;
            let fields = decoded.cloud.fields().to_vec();
            match &pass.layout {
                None => pass.layout = Some((fields, msg.header.frame_id.clone())),
                Some((first, frame)) if *first != fields || *frame != msg.header.frame_id => {
                    return Err(bad(format!(
                        "fields [{}] in frame `{}`, where the first scan had [{}] in `{frame}`",
                        field_list(&fields),
                        msg.header.frame_id,
                        field_list(first)
                    )));
                }
                Some(_) => {}
            }
            pass.dropped_non_finite += decoded.dropped_non_finite;
            let file = provisional_frame(frames_dir, pass.scans.len());
            std::fs::write(&file, decoded.cloud.to_bin_bytes())
                .map_err(|e| DataError::io(&file, e))?;
            pass.scans.push(Scan {
                stamp_ns: msg.header.stamp_ns,
                record_ns: m.log_time_ns as i64,
                read_index: pass.scans.len(),
            });
            return Ok(());
        }
        let is_gt = Some(m.topic) == gt_topic;
        if gt_topic.is_none() || !(is_gt || m.topic == TF_TOPIC || m.topic == TF_STATIC_TOPIC) {
            return Ok(());
        }
        if !is_pose_type(m.datatype) {
            return match is_gt {
                true => Err(bad(format!("{} is not a ground-truth type", m.datatype))),
                false => Ok(()),
            };
        }
        let poses = decode_poses(m.datatype, m.data, encoding).map_err(bad)?;
        if is_gt {
            *pass.gt_types.entry(m.datatype.to_owned()).or_default() += 1;
        }
        for mut pose in poses {
            if is_gt && pose.child.is_empty() {
                // PoseStamped names no child: it is the body of --gt-frames, or the topic.
                pose.child = options
                    .gt_frames
                    .as_ref()
                    .map_or_else(|| m.topic.to_owned(), |(_, body)| body.clone());
            }
            if is_gt && pass.gt_child.is_none() && m.topic != TF_TOPIC {
                pass.gt_child = Some((pose.parent.clone(), pose.child.clone()));
            }
            pass.tree.add(pose, m.topic == TF_STATIC_TOPIC);
        }
        Ok(())
    })?;
    pass.tree.finish();
    Ok(pass)
}

/// The scans in stamp order (bags may hold them out of order; of a repeated stamp the first read
/// is kept), each with the sensor's pose at its stamp when there is ground truth.
fn pose_scans(
    path: &Path,
    tree: &FrameTree,
    posing: Option<&(String, String, Pose)>,
    mut scans: Vec<Scan>,
) -> Result<PosedScans> {
    let total = scans.len();
    scans.sort_by_key(|s| (s.stamp_ns, s.read_index));
    scans.dedup_by_key(|s| s.stamp_ns);
    let duplicate_stamps = total - scans.len();
    let (mut before, mut after) = (0, 0);
    let mut kept: Vec<(Scan, Pose)> = Vec::new();
    for scan in scans {
        let Some((world, body, body_from_sensor)) = posing else {
            kept.push((scan, Pose::identity()));
            continue;
        };
        match tree.lookup(world, body, scan.stamp_ns) {
            Ok(world_from_body) => kept.push((scan, world_from_body * body_from_sensor)),
            Err(LookupError::OutOfRange { first_ns, .. }) if scan.stamp_ns < first_ns => {
                before += 1
            }
            Err(LookupError::OutOfRange { .. }) => after += 1,
            Err(LookupError::NotConnected) => {
                return Err(DataError::InvalidArgument {
                    path: path.to_owned(),
                    message: format!(
                        "no chain of transforms from `{world}` to `{body}` (edges: {})",
                        edge_list(tree)
                    ),
                });
            }
        }
    }
    if kept.len() < 2 {
        let message = match posing {
            Some((world, body, _)) => {
                let range = tree
                    .range(world, body)
                    .map_or("no samples".into(), |(a, b)| {
                        format!("{:.3} s to {:.3} s", a as f64 * 1e-9, b as f64 * 1e-9)
                    });
                format!(
                    "{} of {total} scans lie inside the ground truth's time range ({range}); a \
                     sequence needs at least 2",
                    kept.len()
                )
            }
            None => format!(
                "{} scans with distinct stamps; a sequence needs at least 2",
                kept.len()
            ),
        };
        return Err(DataError::InvalidArgument {
            path: path.to_owned(),
            message,
        });
    }
    Ok(PosedScans {
        kept,
        duplicate_stamps,
        outside: (before, after),
    })
}

/// Renames the kept scans to their final names in stamp order (deleting the others) and writes
/// `poses.txt` (with ground truth), `timestamps.txt` and `sequence.toml` into `dir`.
fn write_sequence(
    dir: &Path,
    mut meta: SequenceMeta,
    kept: &[(Scan, Pose)],
    scans: usize,
    with_poses: bool,
) -> Result<()> {
    let frames_dir = dir.join("frames");
    let mut keep = vec![false; scans];
    for (k, (scan, _)) in kept.iter().enumerate() {
        keep[scan.read_index] = true;
        let from = provisional_frame(&frames_dir, scan.read_index);
        let to = frames_dir.join(format!("{}.bin", RadarSequenceDir::frame_name(k)));
        std::fs::rename(&from, &to).map_err(|e| DataError::io(&to, e))?;
    }
    for (i, _) in keep.iter().enumerate().filter(|(_, keep)| !**keep) {
        let file = provisional_frame(&frames_dir, i);
        std::fs::remove_file(&file).map_err(|e| DataError::io(&file, e))?;
    }
    if with_poses {
        let first_inv = inverse(&kept[0].1);
        let poses: Vec<Pose> = kept.iter().map(|(_, p)| first_inv * p).collect();
        write_atomic(
            &dir.join("poses.txt"),
            format_kitti_poses(&poses).as_bytes(),
        )?;
    }
    let times: String = kept
        .iter()
        .map(|(s, _)| format!("{}\n", format_stamp(s.stamp_ns)))
        .collect();
    write_atomic(&dir.join("timestamps.txt"), times.as_bytes())?;
    let mut gaps: Vec<i64> = kept
        .windows(2)
        .map(|w| w[1].0.stamp_ns - w[0].0.stamp_ns)
        .collect();
    gaps.sort_unstable();
    meta.frame_rate_hz = 1e9 / gaps[gaps.len() / 2] as f64;
    let path = dir.join("sequence.toml");
    let toml = toml::to_string(&meta).map_err(|e| DataError::InvalidArgument {
        path: path.clone(),
        message: e.to_string(),
    })?;
    write_atomic(&path, toml.as_bytes())
}

/// The ground truth's world and body frames and the radar's mounting in the body.
fn ground_truth_frames(
    path: &Path,
    options: &BagOptions,
    pass: &ReadPass,
    gt_topic: &str,
    frame_id: &str,
) -> Result<(String, String, Pose)> {
    let tree = &pass.tree;
    if pass.gt_types.is_empty() {
        return Err(DataError::InvalidArgument {
            path: path.to_owned(),
            message: format!("no ground-truth message on topic `{gt_topic}`"),
        });
    }
    let (world, body) = match (&options.gt_frames, &pass.gt_child) {
        (Some(frames), _) | (None, Some(frames)) => frames.clone(),
        (None, None) => {
            return Err(DataError::InvalidArgument {
                path: path.to_owned(),
                message: format!(
                    "`{gt_topic}` is TF: name the two frames of the ground truth with \
                     --gt-frames WORLD:BODY (edges: {})",
                    edge_list(tree)
                ),
            });
        }
    };
    let body_from_sensor = match options.extrinsic {
        Some(pose) => pose,
        None => tree.lookup(&body, frame_id, 0).map_err(|_| DataError::InvalidArgument {
            path: path.to_owned(),
            message: format!(
                "no static transform between the body frame `{body}` and the radar frame \
                 `{frame_id}` in {TF_STATIC_TOPIC}: give it with --extrinsic \"x y z roll pitch yaw\""
            ),
        })?,
    };

    Ok((world, body, body_from_sensor))
}

/// A stamp in seconds with nanosecond digits (`timestamps.txt`).
fn format_stamp(stamp_ns: i64) -> String {
    let sign = if stamp_ns < 0 { "-" } else { "" };
    let a = stamp_ns.unsigned_abs();
    format!("{sign}{}.{:09}", a / 1_000_000_000, a % 1_000_000_000)
}

fn edge_list(tree: &FrameTree) -> String {
    let edges: Vec<String> = tree
        .edges()
        .iter()
        .map(|(p, c, n)| {
            if *n == 0 {
                format!("{p} → {c} (static)")
            } else {
                format!("{p} → {c} ({n})")
            }
        })
        .collect();
    if edges.is_empty() {
        "none".into()
    } else {
        edges.join(", ")
    }
}

/// The one `PointCloud2` topic of a bag, or an error listing them.
fn only_point_cloud_topic(path: &Path) -> Result<String> {
    let summary = inspect(path)?;
    let clouds: Vec<&str> = summary
        .topics
        .iter()
        .filter(|t| is_point_cloud2(&t.datatype))
        .map(|t| t.topic.as_str())
        .collect();
    match clouds[..] {
        [one] => Ok(one.to_owned()),
        [] => Err(DataError::InvalidArgument {
            path: path.to_owned(),
            message: format!(
                "the bag has no sensor_msgs/PointCloud2 topic{}",
                cut_short(&summary.truncation)
            ),
        }),
        _ => Err(DataError::InvalidArgument {
            path: path.to_owned(),
            message: format!(
                "the bag has {} PointCloud2 topics ({}): choose one with --topic",
                clouds.len(),
                clouds.join(", ")
            ),
        }),
    }
}

/// Why a bag may lack what was asked for: "; the bag is truncated at byte N (…)", or nothing.
fn cut_short(truncation: &Option<Truncation>) -> String {
    truncation.as_ref().map_or_else(String::new, |t| {
        format!(
            "; the bag is truncated at byte {} ({}), and nothing before it holds one",
            t.offset, t.message
        )
    })
}

/// A bag converted into a temporary radar-sequence folder (deleted when dropped), for commands
/// that take a data root.
#[derive(Debug)]
pub struct ConvertedBag {
    _interrupt: RemoveOnInterrupt,
    _dir: tempfile::TempDir,
    /// The radar-sequence folder.
    pub root: PathBuf,
    pub report: ConvertReport,
}

/// Converts the bag at `path` into a temporary folder (in the system's temp dir): one pass,
/// frames written as they are read.
pub fn convert_to_temp(path: &Path, options: &BagOptions) -> Result<ConvertedBag> {
    let dir = tempfile::Builder::new()
        .prefix("ronet-bag-")
        .tempdir()
        .map_err(|e| DataError::io(std::env::temp_dir(), e))?;
    let interrupt = remove_on_interrupt(dir.path(), None);
    let name = path
        .file_stem()
        .map_or_else(|| "bag".into(), |s| s.to_string_lossy().into_owned());
    let root = dir.path().join(name);
    let report = convert(path, options, &root)?;
    Ok(ConvertedBag {
        _interrupt: interrupt,
        _dir: dir,
        root,
        report,
    })
}
