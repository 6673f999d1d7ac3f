//! ROS bags as data sources: ROS 1 `.bag` and ROS 2 `.mcap`, radar scans as
//! `sensor_msgs/PointCloud2`, ground truth as `nav_msgs/Odometry`, `geometry_msgs/PoseStamped`,
//! `PoseWithCovarianceStamped` or TF.
//!
//! * [`inspect`]: the topics of a bag, their types, counts, rates and point fields;
//! * [`convert`]: one pass over a bag into a radar-sequence folder (frames written as they are
//!   read, so memory stays bounded by one chunk however large the bag), the scans in stamp order,
//!   each with the sensor's pose interpolated at its `header.stamp`.
//!
//! The sensor's pose is `world_from_body(stamp) · body_from_sensor`: the first from the
//! ground-truth topic (through `/tf` hops where the topic is TF), the second from `/tf_static`
//! between the body frame and the scan's `frame_id`, or given. Scans outside the ground truth's
//! time range are left out and counted, never extrapolated.

pub mod ground_truth;
pub mod pointcloud2;
pub mod reader;
pub mod wire;
pub mod write;

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use nalgebra::Vector3;

use crate::cloud::{Field, field_list};
use crate::error::{DataError, Result};
use crate::geometry::{Pose, inverse, pose_from_ypr};
use crate::kitti_poses::format_kitti_poses;
use crate::output::{OutputKind, StagedDir, write_atomic};
use crate::radar_sequence::{RadarSequenceDir, SequenceMeta};
use ground_truth::{FrameTree, LookupError};
pub use pointcloud2::FieldMap;
pub use reader::{BagFormat, BagMessage, Truncation, for_each_message};
use wire::{Encoding, PointCloud2Msg, PointFieldMsg, decode_poses, is_point_cloud2, is_pose_type};

/// Topics that carry TF.
pub const TF_TOPIC: &str = "/tf";
pub const TF_STATIC_TOPIC: &str = "/tf_static";

/// One topic of a bag.
#[derive(Debug, Clone, PartialEq)]
pub struct TopicSummary {
    pub topic: String,
    pub datatype: String,
    /// `ros1`, `cdr`, or the MCAP message encoding when it is neither.
    pub encoding: String,
    pub count: usize,
    pub first_ns: u64,
    pub last_ns: u64,
    /// The field table and frame id of the first message, for a `PointCloud2` topic.
    pub point_fields: Option<(Vec<PointFieldMsg>, String)>,
}

impl TopicSummary {
    /// Messages per second over the topic's span (0 for fewer than two).
    pub fn rate_hz(&self) -> f64 {
        let span = (self.last_ns.saturating_sub(self.first_ns)) as f64 * 1e-9;
        if self.count < 2 || span <= 0.0 {
            0.0
        } else {
            (self.count - 1) as f64 / span
        }
    }
}

/// What `ronet-data inspect BAG` prints.
#[derive(Debug, Clone, PartialEq)]
pub struct BagSummary {
    pub path: PathBuf,
    pub format: BagFormat,
    pub topics: Vec<TopicSummary>,
    pub truncation: Option<Truncation>,
}

/// Lists the topics of a bag in one pass.
pub fn inspect(path: &Path) -> Result<BagSummary> {
    let format = BagFormat::detect(path).ok_or_else(|| not_a_bag(path))?;
    let mut topics: BTreeMap<String, TopicSummary> = BTreeMap::new();
    let truncation = for_each_message(path, |m| {
        let entry = topics
            .entry(m.topic.to_owned())
            .or_insert_with(|| TopicSummary {
                topic: m.topic.to_owned(),
                datatype: m.datatype.to_owned(),
                encoding: match m.encoding {
                    Some(Encoding::Ros1) => "ros1".into(),
                    Some(Encoding::Cdr) => "cdr".into(),
                    None => "other".into(),
                },
                count: 0,
                first_ns: m.log_time_ns,
                last_ns: m.log_time_ns,
                point_fields: None,
            });
        entry.count += 1;
        entry.first_ns = entry.first_ns.min(m.log_time_ns);
        entry.last_ns = entry.last_ns.max(m.log_time_ns);
        if entry.point_fields.is_none()
            && is_point_cloud2(m.datatype)
            && let Some(encoding) = m.encoding
            && let Ok(cloud) = PointCloud2Msg::decode(m.data, encoding)
        {
            entry.point_fields = Some((cloud.fields, cloud.header.frame_id));
        }
        Ok(())
    })?;
    Ok(BagSummary {
        path: path.to_owned(),
        format,
        topics: topics.into_values().collect(),
        truncation,
    })
}

impl BagSummary {
    /// The table `inspect` prints.
    pub fn to_text(&self) -> String {
        let mut out = format!("{} ({})\n", self.path.display(), self.format.name());
        let _ = writeln!(
            out,
            "| topic | type | encoding | messages | rate Hz | point fields (frame) |"
        );
        let _ = writeln!(out, "|---|---|---|---:|---:|---|");
        for t in &self.topics {
            let fields = t.point_fields.as_ref().map_or(String::new(), |(f, frame)| {
                let names: Vec<String> = f
                    .iter()
                    .map(|f| format!("{}:{}", f.name, datatype_name(f.datatype)))
                    .collect();
                format!("{} ({frame})", names.join(" "))
            });
            let _ = writeln!(
                out,
                "| {} | {} | {} | {} | {:.2} | {} |",
                t.topic,
                t.datatype,
                t.encoding,
                t.count,
                t.rate_hz(),
                fields
            );
        }
        if let Some(t) = &self.truncation {
            let _ = writeln!(out, "truncated at byte {}: {}", t.offset, t.message);
        }
        out
    }
}

fn datatype_name(datatype: u8) -> &'static str {
    use pointcloud2::*;
    match datatype {
        INT8 => "i8",
        UINT8 => "u8",
        INT16 => "i16",
        UINT16 => "u16",
        INT32 => "i32",
        UINT32 => "u32",
        FLOAT32 => "f32",
        FLOAT64 => "f64",
        _ => "?",
    }
}

fn not_a_bag(path: &Path) -> DataError {
    DataError::InvalidArgument {
        path: path.to_owned(),
        message: "not a ROS 1 bag (#ROSBAG V2.0) nor an MCAP file (\\x89MCAP0)".into(),
    }
}

/// Which messages of a bag make a radar sequence.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct BagOptions {
    /// The `PointCloud2` topic; may be left out when the bag has exactly one.
    pub topic: Option<String>,
    /// The ground-truth topic (Odometry, PoseStamped, PoseWithCovarianceStamped or TF).
    pub gt_topic: Option<String>,
    /// `(world, body)` frames: needed for a TF ground-truth topic, and for `PoseStamped`, whose
    /// message names no child frame (its body is then `body`).
    pub gt_frames: Option<(String, String)>,
    /// The sensor's pose in the body frame, when `/tf_static` does not hold it.
    pub extrinsic: Option<Pose>,
    pub fields: FieldMap,
}

/// `x y z roll pitch yaw` (metres, degrees) → the pose (ZYX Euler angles, as ROS's
/// `static_transform_publisher`).
pub fn parse_extrinsic(text: &str) -> std::result::Result<Pose, String> {
    let v: Vec<f64> = text
        .split([' ', ','])
        .filter(|s| !s.is_empty())
        .map(|s| s.parse::<f64>().ok().filter(|v| v.is_finite()))
        .collect::<Option<_>>()
        .ok_or_else(|| format!("`{text}`: expected six numbers: x y z roll pitch yaw"))?;
    let [x, y, z, roll, pitch, yaw] = v[..] else {
        return Err(format!(
            "`{text}`: expected six numbers (x y z in metres, roll pitch yaw in degrees), got {}",
            v.len()
        ));
    };
    Ok(pose_from_ypr(
        Vector3::new(x, y, z),
        yaw.to_radians(),
        pitch.to_radians(),
        roll.to_radians(),
    ))
}

/// What [`convert`] did.
#[derive(Debug, Clone, PartialEq)]
pub struct ConvertReport {
    pub out: PathBuf,
    pub topic: String,
    pub frame_id: String,
    pub fields: Vec<Field>,
    /// Scans read from the topic.
    pub scans: usize,
    /// Scans in the folder.
    pub frames: usize,
    pub dropped_non_finite_points: usize,
    /// Scans left out because the ground truth does not cover their stamp: before, after.
    pub outside_ground_truth: (usize, usize),
    /// Scans left out because an earlier scan has the same stamp.
    pub duplicate_stamps: usize,
    pub truncation: Option<Truncation>,
    /// Whether the folder has poses (a ground-truth topic was given).
    pub ground_truth: bool,
}

impl ConvertReport {
    pub fn to_text(&self) -> String {
        let mut out = format!(
            "{}: {} frames from {} scans of {} (frame `{}`, fields [{}])",
            self.out.display(),
            self.frames,
            self.scans,
            self.topic,
            self.frame_id,
            field_list(&self.fields)
        );
        let (before, after) = self.outside_ground_truth;
        if before + after > 0 {
            let _ = write!(
                out,
                "; {before} scans before and {after} after the ground truth's time range left out"
            );
        }
        if self.duplicate_stamps > 0 {
            let _ = write!(
                out,
                "; {} scans with a repeated stamp left out",
                self.duplicate_stamps
            );
        }
        if self.dropped_non_finite_points > 0 {
            let _ = write!(
                out,
                "; {} points with non-finite coordinates dropped",
                self.dropped_non_finite_points
            );
        }
        if !self.ground_truth {
            out.push_str("; no ground truth (no --gt-topic): no poses.txt, nothing to score");
        }
        if let Some(t) = &self.truncation {
            let _ = write!(
                out,
                "; the bag is truncated at byte {} ({}): the scans before it are kept",
                t.offset, t.message
            );
        }
        out
    }
}

/// The folder `convert` writes (and may replace).
pub const BAG_SEQUENCE: OutputKind = OutputKind {
    name: "ronet-data convert sequence",
    unmarked_entries: &[],
};

/// One scan, written under a provisional name while the pass runs.
struct Scan {
    stamp_ns: i64,
    /// Index in read order (the provisional file name).
    read_index: usize,
}

/// Converts the scans of `options.topic` in the bag at `path` into the radar-sequence folder
/// `out` (written whole or not at all).
pub fn convert(path: &Path, options: &BagOptions, out: &Path) -> Result<ConvertReport> {
    let topic = match &options.topic {
        Some(t) => t.clone(),
        None => only_point_cloud_topic(path)?,
    };
    // Without a ground-truth topic the folder gets no poses.txt: odometry runs, nothing is scored.
    let gt_topic = options.gt_topic.clone().unwrap_or_default();
    let has_gt = options.gt_topic.is_some();
    let staged = StagedDir::new(out, BAG_SEQUENCE)?;
    let frames_dir = staged.path().join("frames");
    std::fs::create_dir_all(&frames_dir).map_err(|e| DataError::io(&frames_dir, e))?;
    let provisional = |i: usize| frames_dir.join(format!("read-{i:08}.bin"));

    let mut tree = FrameTree::default();
    let mut scans: Vec<Scan> = Vec::new();
    let mut layout: Option<(Vec<Field>, String)> = None;
    let mut dropped = 0;
    let mut gt_types: BTreeMap<String, usize> = BTreeMap::new();
    let mut gt_child: Option<(String, String)> = None;
    let in_message = |topic: &str, i: usize, why: String| DataError::MalformedBag {
        path: path.to_owned(),
        offset: None,
        message: format!("{topic} message {i}: {why}"),
    };
    let mut counts: BTreeMap<String, usize> = BTreeMap::new();
    let truncation = for_each_message(path, |m| {
        let i = {
            let c = counts.entry(m.topic.to_owned()).or_default();
            *c += 1;
            *c - 1
        };
        let Some(encoding) = m.encoding else {
            return Ok(());
        };
        if m.topic == topic {
            if !is_point_cloud2(m.datatype) {
                return Err(in_message(
                    m.topic,
                    i,
                    format!("{} is not sensor_msgs/PointCloud2", m.datatype),
                ));
            }
            let msg =
                PointCloud2Msg::decode(m.data, encoding).map_err(|e| in_message(m.topic, i, e))?;
            let resolved = options
                .fields
                .resolve(&msg.fields)
                .map_err(|e| in_message(m.topic, i, e))?;
            let decoded = pointcloud2::decode_cloud(&msg, &resolved)
                .map_err(|e| in_message(m.topic, i, e))?;
            let fields = decoded.cloud.fields().to_vec();
            match &layout {
                None => layout = Some((fields, msg.header.frame_id.clone())),
                Some((first, frame)) => {
                    if *first != fields || *frame != msg.header.frame_id {
                        return Err(in_message(
                            m.topic,
                            i,
                            format!(
                                "fields [{}] in frame `{}`, where the first scan had [{}] in `{frame}`",
                                field_list(&fields),
                                msg.header.frame_id,
                                field_list(first)
                            ),
                        ));
                    }
                }
            }
            dropped += decoded.dropped_non_finite;
            let file = provisional(scans.len());
            std::fs::write(&file, decoded.cloud.to_bin_bytes())
                .map_err(|e| DataError::io(&file, e))?;
            scans.push(Scan {
                stamp_ns: msg.header.stamp_ns,
                read_index: scans.len(),
            });
        } else if has_gt
            && (m.topic == gt_topic || m.topic == TF_TOPIC || m.topic == TF_STATIC_TOPIC)
        {
            if !is_pose_type(m.datatype) {
                if m.topic == gt_topic {
                    return Err(in_message(
                        m.topic,
                        i,
                        format!("{} is not a ground-truth type", m.datatype),
                    ));
                }
                return Ok(());
            }
            let poses = decode_poses(m.datatype, m.data, encoding)
                .map_err(|e| in_message(m.topic, i, e))?;
            if m.topic == gt_topic {
                *gt_types.entry(m.datatype.to_owned()).or_default() += 1;
            }
            for mut pose in poses {
                if m.topic == gt_topic && pose.child.is_empty() {
                    // PoseStamped names no child: it is the body of --gt-frames, or the topic.
                    pose.child = options
                        .gt_frames
                        .as_ref()
                        .map_or_else(|| gt_topic.clone(), |(_, body)| body.clone());
                }
                if m.topic == gt_topic && gt_child.is_none() && m.topic != TF_TOPIC {
                    gt_child = Some((pose.parent.clone(), pose.child.clone()));
                }
                tree.add(pose, m.topic == TF_STATIC_TOPIC);
            }
        }
        Ok(())
    })?;
    tree.finish();

    let Some((fields, frame_id)) = layout else {
        return Err(DataError::InvalidArgument {
            path: path.to_owned(),
            message: format!("no PointCloud2 scan on topic `{topic}`"),
        });
    };
    let posing = if has_gt {
        Some(ground_truth_frames(
            path, options, &tree, &gt_topic, &gt_types, gt_child, &frame_id,
        )?)
    } else {
        None
    };
    // Stamp order (bags may hold scans out of order), then one pose per scan.
    let total = scans.len();
    scans.sort_by_key(|s| (s.stamp_ns, s.read_index));
    let before = scans.len();
    scans.dedup_by_key(|s| s.stamp_ns);
    let duplicate_stamps = before - scans.len();
    let (mut outside_before, mut outside_after) = (0, 0);
    let mut kept: Vec<(Scan, Pose)> = Vec::new();
    let gt_range = posing
        .as_ref()
        .and_then(|(world, body, _)| tree.range(world, body));
    for scan in scans {
        let Some((world, body, body_from_sensor)) = &posing else {
            kept.push((scan, Pose::identity()));
            continue;
        };
        match tree.lookup(world, body, scan.stamp_ns) {
            Ok(world_from_body) => kept.push((scan, world_from_body * body_from_sensor)),
            Err(LookupError::OutOfRange { first_ns, .. }) => {
                if scan.stamp_ns < first_ns {
                    outside_before += 1;
                } else {
                    outside_after += 1;
                }
            }
            Err(LookupError::NotConnected) => {
                return Err(DataError::InvalidArgument {
                    path: path.to_owned(),
                    message: format!(
                        "no chain of transforms from `{world}` to `{body}` (edges: {})",
                        edge_list(&tree)
                    ),
                });
            }
        }
    }
    if kept.len() < 2 {
        let range = gt_range.map_or("no samples".into(), |(a, b)| {
            format!("{:.3} s to {:.3} s", a as f64 * 1e-9, b as f64 * 1e-9)
        });
        return Err(DataError::InvalidArgument {
            path: path.to_owned(),
            message: format!(
                "{} of {total} scans lie inside the ground truth's time range ({range}); a \
                 sequence needs at least 2",
                kept.len()
            ),
        });
    }

    // Final names in stamp order; scans left out are deleted from the staging folder.
    let dir = RadarSequenceDir {
        dir: staged.path().to_owned(),
        meta: SequenceMeta {
            name: String::new(),
            fields: vec![],
            frames: 0,
            frame_rate_hz: 1.0,
            source: String::new(),
            split: crate::clips::Split::Unassigned,
        },
        fields: fields.clone(),
    };
    let mut keep = vec![false; total];
    for (k, (scan, _)) in kept.iter().enumerate() {
        keep[scan.read_index] = true;
        let (from, to) = (provisional(scan.read_index), dir.frame_path(k));
        std::fs::rename(&from, &to).map_err(|e| DataError::io(&to, e))?;
    }
    for (i, keep) in keep.iter().enumerate() {
        if !keep {
            let file = provisional(i);
            std::fs::remove_file(&file).map_err(|e| DataError::io(&file, e))?;
        }
    }
    if posing.is_some() {
        let first_inv = inverse(&kept[0].1);
        let poses: Vec<Pose> = kept.iter().map(|(_, p)| first_inv * p).collect();
        write_atomic(&dir.poses_path(), format_kitti_poses(&poses).as_bytes())?;
    }
    let times: String = kept
        .iter()
        .map(|(s, _)| format!("{}\n", format_stamp(s.stamp_ns)))
        .collect();
    write_atomic(&dir.timestamps_path(), times.as_bytes())?;
    let mut gaps: Vec<i64> = kept
        .windows(2)
        .map(|w| w[1].0.stamp_ns - w[0].0.stamp_ns)
        .collect();
    gaps.sort_unstable();
    let median_s = gaps[gaps.len() / 2] as f64 * 1e-9;
    let name = path
        .file_stem()
        .map_or_else(|| "bag".into(), |s| s.to_string_lossy().into_owned());
    let meta = SequenceMeta {
        name,
        fields: fields.iter().map(|f| f.name().to_owned()).collect(),
        frames: kept.len(),
        frame_rate_hz: 1.0 / median_s,
        source: match &posing {
            Some((world, body, _)) => format!(
                "ronet-data convert {} --topic {topic} --gt-topic {gt_topic} ({}; sensor pose = \
                 {world} → {body} · {body} → {frame_id})",
                path.display(),
                gt_types.keys().cloned().collect::<Vec<_>>().join(", ")
            ),
            None => format!(
                "ronet-data convert {} --topic {topic} (no ground truth: no poses.txt)",
                path.display()
            ),
        },
        split: crate::clips::Split::Unassigned,
    };
    let toml = toml::to_string(&meta).map_err(|e| DataError::InvalidArgument {
        path: out.to_owned(),
        message: e.to_string(),
    })?;
    write_atomic(&staged.path().join("sequence.toml"), toml.as_bytes())?;
    let frames = kept.len();
    let out = staged.publish()?;
    Ok(ConvertReport {
        out,
        topic,
        frame_id,
        fields,
        scans: total,
        frames,
        dropped_non_finite_points: dropped,
        outside_ground_truth: (outside_before, outside_after),
        duplicate_stamps,
        truncation,
        ground_truth: posing.is_some(),
    })
}

/// The ground truth's world and body frames and the radar's mounting in the body.
fn ground_truth_frames(
    path: &Path,
    options: &BagOptions,
    tree: &FrameTree,
    gt_topic: &str,
    gt_types: &BTreeMap<String, usize>,
    gt_child: Option<(String, String)>,
    frame_id: &str,
) -> Result<(String, String, Pose)> {
    if gt_types.is_empty() {
        return Err(DataError::InvalidArgument {
            path: path.to_owned(),
            message: format!("no ground-truth message on topic `{gt_topic}`"),
        });
    }
    let (world, body) = match (&options.gt_frames, gt_child) {
        (Some(frames), _) => frames.clone(),
        (None, Some(frames)) => frames,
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
            message: "the bag has no sensor_msgs/PointCloud2 topic".into(),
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

/// The command-line flags that pick a bag's scans and ground truth (shared by `ronet-data convert`
/// and `ronet-eval --data BAG`).
#[derive(Debug, Clone, Default, clap::Args)]
pub struct BagArgs {
    /// The bag's sensor_msgs/PointCloud2 topic (may be left out when the bag has just one).
    #[arg(long)]
    pub topic: Option<String>,
    /// The ground-truth topic: nav_msgs/Odometry, geometry_msgs/PoseStamped or
    /// PoseWithCovarianceStamped, or TF (`/tf`, with --gt-frames).
    #[arg(long)]
    pub gt_topic: Option<String>,
    /// WORLD:BODY, the frames of the ground truth: needed for a TF topic (any chain of /tf
    /// transforms between them) and naming the body of a PoseStamped topic.
    #[arg(long)]
    pub gt_frames: Option<String>,
    /// The radar's pose in the body frame, "x y z roll pitch yaw" (metres, degrees), when
    /// /tf_static does not hold it.
    #[arg(long, allow_hyphen_values = true)]
    pub extrinsic: Option<String>,
    /// FIELD=NAME: read a point field under another name (e.g. v_r=doppler, rcs=snr); repeatable.
    /// By default v_r is v_r, vr, doppler, velocity, radial_velocity or vel, and rcs is rcs,
    /// intensity, snr, power or amplitude.
    #[arg(long = "field")]
    pub fields: Vec<String>,
}

impl BagArgs {
    pub fn options(&self) -> std::result::Result<BagOptions, String> {
        let gt_frames = match &self.gt_frames {
            None => None,
            Some(text) => match text.split_once(':') {
                Some((w, b)) if !w.is_empty() && !b.is_empty() => {
                    Some((w.to_owned(), b.to_owned()))
                }
                _ => return Err(format!("--gt-frames `{text}`: expected WORLD:BODY")),
            },
        };
        let extrinsic = self
            .extrinsic
            .as_deref()
            .map(parse_extrinsic)
            .transpose()
            .map_err(|e| format!("--extrinsic {e}"))?;
        let overrides = self
            .fields
            .iter()
            .map(|f| FieldMap::parse_override(f).map_err(|e| format!("--field {e}")))
            .collect::<std::result::Result<_, _>>()?;
        Ok(BagOptions {
            topic: self.topic.clone(),
            gt_topic: self.gt_topic.clone(),
            gt_frames,
            extrinsic,
            fields: FieldMap { overrides },
        })
    }
}

/// A bag converted into a temporary radar-sequence folder (deleted when dropped), for commands
/// that take a data root.
#[derive(Debug)]
pub struct ConvertedBag {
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
    let name = path
        .file_stem()
        .map_or_else(|| "bag".into(), |s| s.to_string_lossy().into_owned());
    let root = dir.path().join(name);
    let report = convert(path, options, &root)?;
    Ok(ConvertedBag {
        _dir: dir,
        root,
        report,
    })
}
