//! ROS bags as data sources: ROS 1 `.bag` and ROS 2 `.mcap`, radar scans as
//! `sensor_msgs/PointCloud2`, ground truth as `nav_msgs/Odometry`, `geometry_msgs/PoseStamped`,
//! `PoseWithCovarianceStamped` or TF.
//!
//! * [`inspect`]: the topics of a bag, their types, counts, rates and point fields;
//! * [`convert`]: one pass over a bag into a radar-sequence folder (frames written as they are
//!   read, so memory stays bounded by one chunk however large the bag), the scans in time order,
//!   each with the sensor's pose interpolated at its time: its `header.stamp`, or the bag's record
//!   time where the driver left the header stamps unusable ([`stamps`]).
//!
//! The sensor's pose is `world_from_body(stamp) · body_from_sensor`: the first from the
//! ground-truth topic (through `/tf` hops where the topic is TF), the second from `/tf_static`
//! between the body frame and the scan's `frame_id`, or given. Scans outside the ground truth's
//! time range are left out and counted, never extrapolated.

mod convert;
pub mod ground_truth;
pub mod pointcloud2;
pub mod reader;
pub mod stamps;
pub mod wire;
pub mod write;

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use nalgebra::Vector3;

use crate::error::Result;
use crate::geometry::{Pose, pose_from_ypr};
pub use convert::{BAG_SEQUENCE, ConvertReport, ConvertedBag, convert, convert_to_temp};
pub use pointcloud2::FieldMap;
pub use reader::{BagFormat, BagMessage, Truncation, for_each_message};
pub use stamps::{Clock, StampSource};
use wire::{Encoding, PointCloud2Msg, PointFieldMsg, is_point_cloud2};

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
    /// A `PointCloud2` topic's two clocks per message in read order: the record times and the
    /// header stamps (empty for other topics).
    pub record_ns: Vec<i64>,
    pub header_ns: Vec<i64>,
}

/// Rate (Hz) and jitter (the standard deviation of the intervals, ms) of times in any order.
fn rate_and_jitter(times: &[i64]) -> (f64, f64) {
    let mut sorted = times.to_vec();
    sorted.sort_unstable();
    let gaps: Vec<f64> = sorted
        .windows(2)
        .map(|w| (w[1] - w[0]) as f64 * 1e-9)
        .collect();
    let span: f64 = gaps.iter().sum();
    if gaps.is_empty() || span <= 0.0 {
        return (0.0, 0.0);
    }
    let mean = span / gaps.len() as f64;
    let var = gaps.iter().map(|g| (g - mean).powi(2)).sum::<f64>() / gaps.len() as f64;
    (1.0 / mean, var.sqrt() * 1e3)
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
    let format = BagFormat::of(path)?;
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
                record_ns: Vec::new(),
                header_ns: Vec::new(),
            });
        entry.count += 1;
        entry.first_ns = entry.first_ns.min(m.log_time_ns);
        entry.last_ns = entry.last_ns.max(m.log_time_ns);
        if is_point_cloud2(m.datatype)
            && let Some(encoding) = m.encoding
            && let Ok(cloud) = PointCloud2Msg::decode(m.data, encoding)
        {
            entry.record_ns.push(m.log_time_ns as i64);
            entry.header_ns.push(cloud.header.stamp_ns);
            if entry.point_fields.is_none() {
                entry.point_fields = Some((cloud.fields, cloud.header.frame_id));
            }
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
                    .map(|f| format!("{}:{}", f.name, pointcloud2::datatype_name(f.datatype)))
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
        let clouds: Vec<&TopicSummary> = self
            .topics
            .iter()
            .filter(|t| !t.record_ns.is_empty())
            .collect();
        if !clouds.is_empty() {
            let _ = writeln!(
                out,
                "\n| PointCloud2 topic | record rate Hz | record jitter ms | header rate Hz | header jitter ms | header stamps | --stamps auto uses |"
            );
            let _ = writeln!(out, "|---|---:|---:|---:|---:|---|---|");
        }
        for t in clouds {
            let (record_hz, record_jitter) = rate_and_jitter(&t.record_ns);
            let (header_hz, header_jitter) = rate_and_jitter(&t.header_ns);
            let problem = stamps::header_problem(&t.header_ns, &t.record_ns);
            let clock = if problem.is_some() {
                Clock::Receive
            } else {
                Clock::Header
            };
            let _ = writeln!(
                out,
                "| {} | {record_hz:.2} | {record_jitter:.1} | {header_hz:.2} | {header_jitter:.1} | {} | {clock} |",
                t.topic,
                problem.as_deref().unwrap_or("usable"),
            );
        }
        if let Some(t) = &self.truncation {
            let _ = writeln!(out, "truncated at byte {}: {}", t.offset, t.message);
        }
        out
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
    /// The clock of the scan times.
    pub stamps: StampSource,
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
    /// The clock that times the scans: their header stamps, the bag's record (receive) times, or
    /// auto: the header stamps unless they repeat, stay constant or stray from the record times
    /// (then the record times, with a note).
    #[arg(long, value_enum, default_value_t)]
    pub stamps: StampSource,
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
            stamps: self.stamps,
        })
    }
}
