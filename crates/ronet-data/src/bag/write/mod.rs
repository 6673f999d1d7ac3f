//! Writing bags: a sequence exported as a ROS 1 bag (format 2.0, chunks uncompressed, bz2 or lz4)
//! or an MCAP file (the `mcap` crate's writer; chunks uncompressed, lz4 or zstd), with its scans
//! as `PointCloud2`, its ground truth as `nav_msgs/Odometry` of a body frame and the radar's
//! mounting on `/tf_static` — the layout of a real recording, so a bag read back exercises the same
//! path as one.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use nalgebra::Vector3;

use super::pointcloud2::float32_layout;
use super::wire::{Encoding, Header, PointCloud2Msg, encode};
use super::{BagFormat, TF_STATIC_TOPIC};
use crate::error::{DataError, Result};
use crate::geometry::{Pose, inverse, pose_from_ypr};
use crate::sequence::Sequence;

mod ros1;
pub use ros1::Ros1Writer;

/// Chunk compression of a written bag.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum BagCompression {
    #[default]
    None,
    /// lz4 (both formats).
    Lz4,
    /// bz2 (ROS 1 only).
    Bz2,
    /// zstd (MCAP only).
    Zstd,
}

impl BagCompression {
    pub fn parse(text: &str) -> std::result::Result<BagCompression, String> {
        match text {
            "none" => Ok(BagCompression::None),
            "lz4" => Ok(BagCompression::Lz4),
            "bz2" => Ok(BagCompression::Bz2),
            "zstd" => Ok(BagCompression::Zstd),
            _ => Err(format!(
                "`{text}`: compression is none, lz4, bz2 (ROS 1) or zstd (MCAP)"
            )),
        }
    }

    /// Whether `format` has chunks of this compression.
    pub fn check(self, format: BagFormat) -> std::result::Result<(), String> {
        match (format, self) {
            (BagFormat::Ros1, BagCompression::Zstd) => {
                Err("ROS 1 bags have no zstd chunks (none, lz4, bz2)".into())
            }
            (BagFormat::Mcap, BagCompression::Bz2) => {
                Err("MCAP has no bz2 chunks (none, lz4, zstd)".into())
            }
            _ => Ok(()),
        }
    }
}

/// A bag of either format being written: channels by topic and ROS 1 type name (`pkg/Type`; an
/// MCAP schema gets the ROS 2 name `pkg/msg/Type`), then messages, then `finish`.
pub struct BagWriter {
    inner: AnyWriter,
    path: PathBuf,
    /// Per channel: its id in the file and the sequence number of its last message.
    channels: Vec<(u16, u32)>,
}

enum AnyWriter {
    Ros1(Ros1Writer<std::io::BufWriter<std::fs::File>>),
    Mcap(Box<mcap::Writer<std::io::BufWriter<std::fs::File>>>),
}

impl std::fmt::Debug for BagWriter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("BagWriter")
            .field("path", &self.path)
            .field("encoding", &self.encoding())
            .field("channels", &self.channels.len())
            .finish()
    }
}

impl BagWriter {
    /// Creates `path`; `chunk_bytes` replaces the default chunk size (768 KiB ROS 1, the `mcap`
    /// crate's for MCAP).
    pub fn create(
        path: &Path,
        format: BagFormat,
        compression: BagCompression,
        chunk_bytes: Option<usize>,
    ) -> Result<BagWriter> {
        let io = |e: std::io::Error| DataError::io(path, e);
        compression
            .check(format)
            .map_err(|message| DataError::InvalidArgument {
                path: path.to_owned(),
                message,
            })?;
        let file = std::io::BufWriter::new(std::fs::File::create(path).map_err(io)?);
        let inner = match format {
            BagFormat::Ros1 => {
                let w = Ros1Writer::new(file, compression).map_err(io)?;
                AnyWriter::Ros1(match chunk_bytes {
                    Some(bytes) => w.with_chunk_bytes(bytes),
                    None => w,
                })
            }
            BagFormat::Mcap => {
                let compression = match compression {
                    BagCompression::None => None,
                    BagCompression::Lz4 => Some(mcap::Compression::Lz4),
                    BagCompression::Zstd => Some(mcap::Compression::Zstd),
                    BagCompression::Bz2 => unreachable!("refused by check"),
                };
                let mut options = mcap::WriteOptions::new()
                    .compression(compression)
                    .profile("ros2");
                if let Some(bytes) = chunk_bytes {
                    options = options.chunk_size(Some(bytes as u64));
                }
                let w = options.create(file).map_err(|e| mcap_error(path, e))?;
                AnyWriter::Mcap(Box::new(w))
            }
        };
        Ok(BagWriter {
            inner,
            path: path.to_owned(),
            channels: Vec::new(),
        })
    }

    /// How this bag's messages are serialised.
    pub fn encoding(&self) -> Encoding {
        match self.inner {
            AnyWriter::Ros1(_) => Encoding::Ros1,
            AnyWriter::Mcap(_) => Encoding::Cdr,
        }
    }

    /// A channel for `topic` of the ROS 1 type name `datatype`; returns its index for `write`.
    pub fn channel(&mut self, topic: &str, datatype: &str) -> Result<usize> {
        let id = match &mut self.inner {
            AnyWriter::Ros1(w) => w.connection(topic, datatype) as u16,
            AnyWriter::Mcap(w) => {
                let ros2 = datatype.replacen('/', "/msg/", 1);
                let schema = w
                    .add_schema(&ros2, "ros2msg", b"")
                    .map_err(|e| mcap_error(&self.path, e))?;
                w.add_channel(schema, topic, "cdr", &BTreeMap::new())
                    .map_err(|e| mcap_error(&self.path, e))?
            }
        };
        self.channels.push((id, 0));
        Ok(self.channels.len() - 1)
    }

    pub fn write(&mut self, channel: usize, time_ns: u64, data: &[u8]) -> Result<()> {
        let (id, sequence) = &mut self.channels[channel];
        *sequence += 1;
        match &mut self.inner {
            AnyWriter::Ros1(w) => w
                .write(u32::from(*id), time_ns, data)
                .map_err(|e| DataError::io(&self.path, e)),
            AnyWriter::Mcap(w) => w
                .write_to_known_channel(
                    &mcap::records::MessageHeader {
                        channel_id: *id,
                        sequence: *sequence,
                        log_time: time_ns,
                        publish_time: time_ns,
                    },
                    data,
                )
                .map_err(|e| mcap_error(&self.path, e)),
        }
    }

    /// Writes the index / summary; the file is complete after it.
    pub fn finish(self) -> Result<()> {
        match self.inner {
            AnyWriter::Ros1(w) => w
                .finish()
                .map(drop)
                .map_err(|e| DataError::io(&self.path, e)),
            AnyWriter::Mcap(mut w) => w.finish().map(drop).map_err(|e| mcap_error(&self.path, e)),
        }
    }
}

fn mcap_error(path: &Path, e: mcap::McapError) -> DataError {
    DataError::io(path, std::io::Error::other(e))
}

/// How [`export`] lays out the bag.
#[derive(Debug, Clone, PartialEq)]
pub struct ExportOptions {
    pub format: BagFormat,
    pub compression: BagCompression,
    pub topic: String,
    pub gt_topic: String,
    pub world_frame: String,
    pub body_frame: String,
    pub radar_frame: String,
    /// The radar's pose in the body frame, published on `/tf_static`.
    pub body_from_radar: Pose,
    /// Write the drive this many times end to end, each lap starting one step after the last
    /// (a long bag for throughput and memory measurements).
    pub repeat: usize,
    /// What the scans' `header.stamp` holds (their record time is always the frame's time).
    pub scan_stamps: ScanStamps,
    /// Point fields written under other names (`v_r` → `velocity`, `rcs` → `intensity` is what
    /// the TI mmWave ROS driver publishes).
    pub field_names: Vec<(String, String)>,
}

/// The header stamps [`export`] gives the scans: the frame times, or what drivers that leave them
/// unusable write.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ScanStamps {
    #[default]
    FrameTime,
    /// Every stamp 0.
    Zero,
    /// Every stamp this one (ns).
    Constant(i64),
    /// The frame times rounded down to whole multiples of this many frames' spacing, so that
    /// consecutive scans share a stamp.
    Repeated(usize),
    /// The frame times minus this many nanoseconds (a driver that stamps at the end of its
    /// processing, or a clock that lags): usable.
    Lagging(i64),
}

impl ScanStamps {
    /// The stamp of frame `k` of `times` (ns) in the lap that starts `lap_ns` after the first.
    fn stamp(self, times: &[i64], k: usize, lap_ns: i64) -> i64 {
        match self {
            ScanStamps::FrameTime => times[k] + lap_ns,
            ScanStamps::Zero => 0,
            ScanStamps::Constant(stamp) => stamp,
            ScanStamps::Repeated(n) => times[k - k % n.max(1)] + lap_ns,
            ScanStamps::Lagging(lag) => times[k] - lag + lap_ns,
        }
    }
}

impl Default for ExportOptions {
    fn default() -> Self {
        ExportOptions {
            format: BagFormat::Mcap,
            compression: BagCompression::None,
            topic: "/radar/points".into(),
            gt_topic: "/odom".into(),
            world_frame: "odom".into(),
            body_frame: "base_link".into(),
            radar_frame: "radar".into(),
            // VoD's radar sits ahead of the rear axle, slightly up and yawed.
            body_from_radar: pose_from_ypr(Vector3::new(3.0, 0.0, 0.7), 0.01, 0.0, 0.0),
            repeat: 1,
            scan_stamps: ScanStamps::FrameTime,
            field_names: Vec::new(),
        }
    }
}

/// Writes `seq` as a bag at `path`: every scan as a float32 `PointCloud2` stamped with the frame's
/// time, the ground truth as `nav_msgs/Odometry` of the body at the same stamps, the mounting on
/// `/tf_static`. Written to a temporary name and renamed, so `path` is whole or absent.
pub fn export(seq: &Sequence, path: &Path, options: &ExportOptions) -> Result<()> {
    let invalid = |message: String| DataError::InvalidArgument {
        path: path.to_owned(),
        message,
    };
    options.compression.check(options.format).map_err(invalid)?;
    if options.repeat == 0 {
        return Err(invalid(
            "--repeat 0: a bag holds the drive at least once".into(),
        ));
    }
    let n = seq.len();
    if n < 2 {
        return Err(invalid(format!(
            "sequence {} has {n} frames; a bag needs at least 2",
            seq.name
        )));
    }
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = path.with_file_name(format!(".{name}.tmp-{}", std::process::id()));
    let written = write_drive(seq, &tmp, options);
    if written.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    written?;
    std::fs::rename(&tmp, path).map_err(|e| DataError::io(path, e))
}

/// The bag of [`export`], written to `path`.
fn write_drive(seq: &Sequence, path: &Path, options: &ExportOptions) -> Result<()> {
    let mut writer = BagWriter::create(path, options.format, options.compression, None)?;
    let encoding = writer.encoding();
    let mut channel = |topic: &str, datatype: &str| writer.channel(topic, datatype);
    let radar = channel(&options.topic, "sensor_msgs/PointCloud2")?;
    let gt = channel(&options.gt_topic, "nav_msgs/Odometry")?;
    let tf = channel(TF_STATIC_TOPIC, "tf2_msgs/TFMessage")?;
    let n = seq.len();
    let time_ns = |k: usize| (seq.frames[k].time_s * 1e9).round() as i64;
    let lap_times: Vec<i64> = (0..n).map(time_ns).collect();
    // Lap r: stamps shifted by r laps of (last − first + one frame spacing), poses by L^r with
    // L = P_{n−1} · (last step), so a lap starts one ordinary step after the previous one ends.
    let lap_ns = time_ns(n - 1) - time_ns(0) + (time_ns(n - 1) - time_ns(n - 2));
    let last_step = inverse(&seq.poses[n - 2]) * seq.poses[n - 1];
    let lap_pose = seq.poses[n - 1] * last_step;
    let tf_static = encode::tf_message(
        encoding,
        &[(
            time_ns(0),
            &options.body_frame,
            &options.radar_frame,
            options.body_from_radar,
        )],
    );
    writer.write(tf, time_ns(0).max(0) as u64, &tf_static)?;
    let radar_from_body = inverse(&options.body_from_radar);
    let mut lap_start = Pose::identity();
    for lap in 0..options.repeat {
        for k in 0..n {
            let cloud = seq.read_frame(k)?;
            let (mut fields, bytes) = float32_layout(&cloud);
            for field in &mut fields {
                if let Some((_, name)) = options.field_names.iter().find(|(f, _)| *f == field.name)
                {
                    field.name = name.clone();
                }
            }
            let step = 4 * cloud.stride() as u32;
            let points = cloud.len() as u32;
            let t = time_ns(k) + lap as i64 * lap_ns;
            let stamp = options
                .scan_stamps
                .stamp(&lap_times, k, lap as i64 * lap_ns);
            let msg = encode::point_cloud2(
                encoding,
                &PointCloud2Msg {
                    header: Header {
                        stamp_ns: stamp,
                        frame_id: options.radar_frame.clone(),
                    },
                    height: 1,
                    width: points,
                    fields,
                    is_bigendian: false,
                    point_step: step,
                    row_step: step * points,
                    data: &bytes,
                    is_dense: true,
                },
            );
            writer.write(radar, t.max(0) as u64, &msg)?;
            let world_from_body = lap_start * seq.poses[k] * radar_from_body;
            let msg = encode::odometry(
                encoding,
                t,
                &options.world_frame,
                &options.body_frame,
                &world_from_body,
            );
            writer.write(gt, t.max(0) as u64, &msg)?;
        }
        lap_start *= lap_pose;
    }
    writer.finish()
}
