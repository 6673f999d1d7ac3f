//! Writing bags: a sequence exported as a ROS 1 bag (format 2.0, chunks uncompressed, bz2 or lz4)
//! or an MCAP file (the `mcap` crate's writer; chunks uncompressed, lz4 or zstd), with its scans
//! as `PointCloud2`, its ground truth as `nav_msgs/Odometry` of a body frame and the radar's
//! mounting on `/tf_static` — the layout of a real recording, so a bag read back exercises the same
//! path as one.

use std::collections::BTreeMap;
use std::io::{Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

use nalgebra::Vector3;

use super::pointcloud2::float32_layout;
use super::wire::{Encoding, Header, PointCloud2Msg, encode};
use super::{BagFormat, TF_STATIC_TOPIC};
use crate::error::{DataError, Result};
use crate::geometry::{Pose, inverse, pose_from_ypr};
use crate::sequence::Sequence;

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
}

/// The record header `op` codes of ROS 1 bag format 2.0.
const OP_MESSAGE_DATA: u8 = 0x02;
const OP_BAG_HEADER: u8 = 0x03;
const OP_INDEX_DATA: u8 = 0x04;
const OP_CHUNK: u8 = 0x05;
const OP_CHUNK_INFO: u8 = 0x06;
const OP_CONNECTION: u8 = 0x07;
/// The bag header record is padded to this size, so it can be rewritten in place at the end.
const BAG_HEADER_LEN: usize = 4096;

fn field(name: &str, value: &[u8]) -> Vec<u8> {
    let mut f = ((name.len() + 1 + value.len()) as u32)
        .to_le_bytes()
        .to_vec();
    f.extend(name.as_bytes());
    f.push(b'=');
    f.extend(value);
    f
}

fn record(header: &[Vec<u8>], data: &[u8]) -> Vec<u8> {
    let header: Vec<u8> = header.concat();
    let mut r = (header.len() as u32).to_le_bytes().to_vec();
    r.extend(&header);
    r.extend((data.len() as u32).to_le_bytes());
    r.extend(data);
    r
}

fn time_bytes(ns: u64) -> [u8; 8] {
    let mut b = [0u8; 8];
    b[..4].copy_from_slice(&((ns / 1_000_000_000) as u32).to_le_bytes());
    b[4..].copy_from_slice(&((ns % 1_000_000_000) as u32).to_le_bytes());
    b
}

/// The md5 sums ROS 1 records for the types ronet writes (checked by ROS tools, not by ronet).
fn md5sum(datatype: &str) -> &'static str {
    match datatype {
        "sensor_msgs/PointCloud2" => "1158d486dd51d683ce2f1be655c3c181",
        "nav_msgs/Odometry" => "cd5e73d190d741a2f92e81eda573aca7",
        "geometry_msgs/PoseStamped" => "d3812c3cbc69362b77dc0b19b345f8f5",
        "tf2_msgs/TFMessage" => "94810edda583a504dfda3829e70d7eec",
        _ => "00000000000000000000000000000000",
    }
}

#[derive(Debug)]
struct ChunkInfo {
    pos: u64,
    start_ns: u64,
    end_ns: u64,
    /// Messages per connection in the chunk.
    counts: Vec<(u32, u32)>,
}

/// A ROS 1 bag being written: messages go into chunks of about `chunk_bytes`, each followed by
/// its index records; `finish` writes the index section and the final bag header.
#[derive(Debug)]
pub struct Ros1Writer<W: Write + Seek> {
    out: W,
    compression: BagCompression,
    chunk_bytes: usize,
    connections: Vec<(String, String)>,
    written_in_chunk: Vec<bool>,
    chunk: Vec<u8>,
    chunk_index: BTreeMap<u32, Vec<(u64, u32)>>,
    chunk_time: Option<(u64, u64)>,
    infos: Vec<ChunkInfo>,
}

impl<W: Write + Seek> Ros1Writer<W> {
    pub fn new(mut out: W, compression: BagCompression) -> std::io::Result<Self> {
        if compression == BagCompression::Zstd {
            return Err(std::io::Error::other(
                "ROS 1 bags have no zstd chunks (none, lz4, bz2)",
            ));
        }
        out.write_all(b"#ROSBAG V2.0\n")?;
        out.write_all(&Self::bag_header(0, 0, 0))?;
        Ok(Ros1Writer {
            out,
            compression,
            chunk_bytes: 768 * 1024,
            connections: Vec::new(),
            written_in_chunk: Vec::new(),
            chunk: Vec::new(),
            chunk_index: BTreeMap::new(),
            chunk_time: None,
            infos: Vec::new(),
        })
    }

    fn bag_header(index_pos: u64, conn_count: u32, chunk_count: u32) -> Vec<u8> {
        let header = [
            field("op", &[OP_BAG_HEADER]),
            field("index_pos", &index_pos.to_le_bytes()),
            field("conn_count", &conn_count.to_le_bytes()),
            field("chunk_count", &chunk_count.to_le_bytes()),
        ];
        let used = 4 + header.iter().map(Vec::len).sum::<usize>() + 4;
        record(&header, &vec![b' '; BAG_HEADER_LEN - used])
    }

    /// Chunks of about `bytes` (uncompressed) instead of 768 KiB.
    pub fn with_chunk_bytes(mut self, bytes: usize) -> Self {
        self.chunk_bytes = bytes.max(1);
        self
    }

    /// Registers a topic; the id goes with every message of it.
    pub fn connection(&mut self, topic: &str, datatype: &str) -> u32 {
        self.connections
            .push((topic.to_owned(), datatype.to_owned()));
        self.written_in_chunk.push(false);
        (self.connections.len() - 1) as u32
    }

    fn connection_record(&self, id: u32) -> Vec<u8> {
        let (topic, datatype) = &self.connections[id as usize];
        let data = [
            field("topic", topic.as_bytes()),
            field("type", datatype.as_bytes()),
            field("md5sum", md5sum(datatype).as_bytes()),
            field("message_definition", b""),
        ]
        .concat();
        record(
            &[
                field("op", &[OP_CONNECTION]),
                field("conn", &id.to_le_bytes()),
                field("topic", topic.as_bytes()),
            ],
            &data,
        )
    }

    pub fn write(&mut self, conn: u32, time_ns: u64, data: &[u8]) -> std::io::Result<()> {
        if !self.written_in_chunk[conn as usize] {
            let r = self.connection_record(conn);
            self.chunk.extend(r);
            self.written_in_chunk[conn as usize] = true;
        }
        let offset = self.chunk.len() as u32;
        self.chunk.extend(record(
            &[
                field("op", &[OP_MESSAGE_DATA]),
                field("conn", &conn.to_le_bytes()),
                field("time", &time_bytes(time_ns)),
            ],
            data,
        ));
        self.chunk_index
            .entry(conn)
            .or_default()
            .push((time_ns, offset));
        let (a, b) = self.chunk_time.unwrap_or((time_ns, time_ns));
        self.chunk_time = Some((a.min(time_ns), b.max(time_ns)));
        if self.chunk.len() >= self.chunk_bytes {
            self.flush_chunk()?;
        }
        Ok(())
    }

    fn flush_chunk(&mut self) -> std::io::Result<()> {
        if self.chunk.is_empty() {
            return Ok(());
        }
        let pos = self.out.stream_position()?;
        let (name, data): (&str, Vec<u8>) = match self.compression {
            BagCompression::None => ("none", std::mem::take(&mut self.chunk)),
            BagCompression::Bz2 => {
                let mut e = bzip2::write::BzEncoder::new(Vec::new(), bzip2::Compression::default());
                e.write_all(&self.chunk)?;
                ("bz2", e.finish()?)
            }
            BagCompression::Lz4 => {
                let mut e = lz4::EncoderBuilder::new().build(Vec::new())?;
                e.write_all(&self.chunk)?;
                let (bytes, result) = e.finish();
                result?;
                ("lz4", bytes)
            }
            BagCompression::Zstd => unreachable!("refused in new"),
        };
        let size = if self.compression == BagCompression::None {
            data.len()
        } else {
            self.chunk.len()
        } as u32;
        self.out.write_all(&record(
            &[
                field("op", &[OP_CHUNK]),
                field("compression", name.as_bytes()),
                field("size", &size.to_le_bytes()),
            ],
            &data,
        ))?;
        let mut counts = Vec::new();
        for (conn, entries) in std::mem::take(&mut self.chunk_index) {
            let mut data = Vec::with_capacity(entries.len() * 12);
            for (t, offset) in &entries {
                data.extend(time_bytes(*t));
                data.extend(offset.to_le_bytes());
            }
            self.out.write_all(&record(
                &[
                    field("op", &[OP_INDEX_DATA]),
                    field("ver", &1u32.to_le_bytes()),
                    field("conn", &conn.to_le_bytes()),
                    field("count", &(entries.len() as u32).to_le_bytes()),
                ],
                &data,
            ))?;
            counts.push((conn, entries.len() as u32));
        }
        let (start_ns, end_ns) = self.chunk_time.take().unwrap_or((0, 0));
        self.infos.push(ChunkInfo {
            pos,
            start_ns,
            end_ns,
            counts,
        });
        self.chunk.clear();
        self.written_in_chunk.iter_mut().for_each(|w| *w = false);
        Ok(())
    }

    /// Writes the last chunk, the index section and the final header; returns the sink.
    pub fn finish(mut self) -> std::io::Result<W> {
        self.flush_chunk()?;
        let index_pos = self.out.stream_position()?;
        for id in 0..self.connections.len() as u32 {
            let r = self.connection_record(id);
            self.out.write_all(&r)?;
        }
        for info in &self.infos {
            let data: Vec<u8> = info
                .counts
                .iter()
                .flat_map(|(c, n)| [c.to_le_bytes(), n.to_le_bytes()].concat())
                .collect();
            self.out.write_all(&record(
                &[
                    field("op", &[OP_CHUNK_INFO]),
                    field("ver", &1u32.to_le_bytes()),
                    field("chunk_pos", &info.pos.to_le_bytes()),
                    field("start_time", &time_bytes(info.start_ns)),
                    field("end_time", &time_bytes(info.end_ns)),
                    field("count", &(info.counts.len() as u32).to_le_bytes()),
                ],
                &data,
            ))?;
        }
        self.out.seek(SeekFrom::Start(13))?;
        let header = Self::bag_header(
            index_pos,
            self.connections.len() as u32,
            self.infos.len() as u32,
        );
        self.out.write_all(&header)?;
        self.out.flush()?;
        Ok(self.out)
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
                    BagCompression::Bz2 => {
                        return Err(DataError::InvalidArgument {
                            path: path.to_owned(),
                            message: "MCAP has no bz2 chunks (none, lz4, zstd)".into(),
                        });
                    }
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
        }
    }
}

/// Writes `seq` as a bag at `path`: every scan as a float32 `PointCloud2` stamped with the frame's
/// time, the ground truth as `nav_msgs/Odometry` of the body at the same stamps, the mounting on
/// `/tf_static`. Written to a temporary name and renamed, so `path` is whole or absent.
pub fn export(seq: &Sequence, path: &Path, options: &ExportOptions) -> Result<()> {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = path.with_file_name(format!(".{name}.tmp-{}", std::process::id()));
    let mut writer = BagWriter::create(&tmp, options.format, options.compression, None)?;
    let encoding = writer.encoding();
    let mut channel = |topic: &str, datatype: &str| writer.channel(topic, datatype);
    let radar = channel(&options.topic, "sensor_msgs/PointCloud2")?;
    let gt = channel(&options.gt_topic, "nav_msgs/Odometry")?;
    let tf = channel(TF_STATIC_TOPIC, "tf2_msgs/TFMessage")?;
    let n = seq.len();
    if n < 2 {
        return Err(DataError::InvalidArgument {
            path: path.to_owned(),
            message: format!(
                "sequence {} has {n} frames; a bag needs at least 2",
                seq.name
            ),
        });
    }
    let time_ns = |k: usize| (seq.frames[k].time_s * 1e9).round() as i64;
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
    for lap in 0..options.repeat.max(1) {
        for k in 0..n {
            let cloud = seq.read_frame(k)?;
            let (fields, bytes) = float32_layout(&cloud);
            let step = 4 * cloud.stride() as u32;
            let points = cloud.len() as u32;
            let t = time_ns(k) + lap as i64 * lap_ns;
            let msg = encode::point_cloud2(
                encoding,
                &PointCloud2Msg {
                    header: Header {
                        stamp_ns: t,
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
    writer.finish()?;
    std::fs::rename(&tmp, path).map_err(|e| DataError::io(path, e))
}
