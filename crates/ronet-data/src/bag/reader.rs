//! One pass over the messages of a ROS 1 bag (the `rosbag` crate) or a ROS 2 MCAP file (the
//! `mcap` crate), in file order, each handed to a visitor and dropped: memory holds one chunk.

use std::cell::Cell;
use std::collections::HashMap;
use std::io::Read;
use std::path::Path;
use std::rc::Rc;

use super::wire::Encoding;
use crate::error::{DataError, Result};

const ROS1_MAGIC: &[u8] = b"#ROSBAG V2.0\n";
const MCAP_MAGIC: &[u8] = b"\x89MCAP0\r\n";

/// The two container formats.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BagFormat {
    /// ROS 1 `.bag` (format 2.0).
    Ros1,
    /// MCAP (ROS 2's default since Iron).
    Mcap,
}

impl BagFormat {
    /// The format of `path` from its first bytes, `None` for anything else (or a folder).
    pub fn detect(path: &Path) -> Option<BagFormat> {
        let mut head = [0u8; 13];
        let mut file = std::fs::File::open(path).ok()?;
        let n = file.read(&mut head).ok()?;
        if head[..n].starts_with(ROS1_MAGIC) {
            Some(BagFormat::Ros1)
        } else if head[..n].starts_with(MCAP_MAGIC) {
            Some(BagFormat::Mcap)
        } else {
            None
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            BagFormat::Ros1 => "ROS 1 bag",
            BagFormat::Mcap => "MCAP",
        }
    }
}

/// One message as stored.
#[derive(Debug, Clone, Copy)]
pub struct BagMessage<'a> {
    pub topic: &'a str,
    /// The message type (`sensor_msgs/PointCloud2`, `sensor_msgs/msg/PointCloud2`, …).
    pub datatype: &'a str,
    /// `None` for an MCAP channel that is not ROS-serialised (JSON, protobuf, …).
    pub encoding: Option<Encoding>,
    /// When the recorder received it, nanoseconds.
    pub log_time_ns: u64,
    pub data: &'a [u8],
}

/// How a pass ended when the file did not end cleanly: the messages before `offset` were all
/// visited.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Truncation {
    pub offset: u64,
    pub message: String,
}

/// Visits every message of the bag at `path` in file order. A file that ends in the middle of a
/// record (a recording cut off) visits everything before it and returns the [`Truncation`]; any
/// other damage, or an error of the visitor, is an error.
pub fn for_each_message(
    path: &Path,
    visit: impl FnMut(BagMessage<'_>) -> Result<()>,
) -> Result<Option<Truncation>> {
    match BagFormat::detect(path) {
        Some(BagFormat::Ros1) => ros1_messages(path, visit),
        Some(BagFormat::Mcap) => mcap_messages(path, visit),
        None => Err(DataError::InvalidArgument {
            path: path.to_owned(),
            message: "not a ROS 1 bag (#ROSBAG V2.0) nor an MCAP file (\\x89MCAP0)".into(),
        }),
    }
}

fn bag_error(path: &Path, offset: Option<u64>, message: impl Into<String>) -> DataError {
    DataError::MalformedBag {
        path: path.to_owned(),
        offset,
        message: message.into(),
    }
}

/// `index_pos` from the bag header record (`#ROSBAG V2.0\n`, then a record whose header holds
/// `name=value` fields): the `rosbag` crate takes it on trust and slices the file with it.
fn ros1_index_pos(path: &Path) -> Result<(u64, u64)> {
    let mut file = std::fs::File::open(path).map_err(|e| DataError::io(path, e))?;
    let len = file.metadata().map_err(|e| DataError::io(path, e))?.len();
    let mut head = vec![0u8; 4096];
    let n = file.read(&mut head).map_err(|e| DataError::io(path, e))?;
    let head = &head[..n];
    let u32_at = |i: usize| -> Option<usize> {
        Some(u32::from_le_bytes(head.get(i..i + 4)?.try_into().ok()?) as usize)
    };
    let start = ROS1_MAGIC.len();
    let header_len =
        u32_at(start).ok_or_else(|| bag_error(path, Some(start as u64), "no bag header"))?;
    let mut i = start + 4;
    let end = (i + header_len).min(head.len());
    while i + 4 <= end {
        let field_len = u32_at(i).unwrap_or(0);
        let field = head.get(i + 4..i + 4 + field_len).unwrap_or(&[]);
        if let Some(value) = field.strip_prefix(b"index_pos=")
            && let Ok(bytes) = <[u8; 8]>::try_from(value)
        {
            return Ok((u64::from_le_bytes(bytes), len));
        }
        i += 4 + field_len.max(1);
    }
    Err(bag_error(
        path,
        Some(start as u64),
        "the bag header has no index_pos",
    ))
}

fn ros1_messages(
    path: &Path,
    mut visit: impl FnMut(BagMessage<'_>) -> Result<()>,
) -> Result<Option<Truncation>> {
    let (index_pos, len) = ros1_index_pos(path)?;
    if index_pos == 0 || index_pos > len {
        // Written until the recorder stopped, never closed: the chunk section's end is unknown
        // to the `rosbag` crate.
        return Err(bag_error(
            path,
            Some(len),
            format!(
                "the bag was not closed (its index should start at byte {index_pos}, the file \
                 ends at {len}): a recording cut off; `rosbag reindex` (ROS 1) repairs it"
            ),
        ));
    }
    let bag = rosbag::RosBag::new(path).map_err(|e| DataError::io(path, e))?;
    let mut connections: HashMap<u32, (String, String)> = HashMap::new();
    for (chunk_index, record) in bag.chunk_records().enumerate() {
        let at = |e: rosbag::Error| {
            bag_error(
                path,
                None,
                format!(
                    "chunk {chunk_index}: {}",
                    e.to_string().trim_start_matches("rosbag::Error: ")
                ),
            )
        };
        let rosbag::ChunkRecord::Chunk(chunk) = record.map_err(at)? else {
            continue;
        };
        for message in chunk.messages() {
            match message.map_err(at)? {
                rosbag::MessageRecord::Connection(c) => {
                    connections.insert(c.id, (c.topic.to_owned(), c.tp.to_owned()));
                }
                rosbag::MessageRecord::MessageData(m) => {
                    let Some((topic, datatype)) = connections.get(&m.conn_id) else {
                        return Err(bag_error(
                            path,
                            None,
                            format!(
                                "chunk {chunk_index}: a message of connection {} before its \
                                 connection record",
                                m.conn_id
                            ),
                        ));
                    };
                    visit(BagMessage {
                        topic,
                        datatype,
                        encoding: Some(Encoding::Ros1),
                        log_time_ns: m.time,
                        data: m.data,
                    })?;
                }
            }
        }
    }
    Ok(None)
}

/// Counts the bytes the MCAP reader has taken, for error offsets.
struct Counted<R> {
    inner: R,
    taken: Rc<Cell<u64>>,
}

impl<R: Read> Read for Counted<R> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = self.inner.read(buf)?;
        self.taken.set(self.taken.get() + n as u64);
        Ok(n)
    }
}

fn mcap_messages(
    path: &Path,
    mut visit: impl FnMut(BagMessage<'_>) -> Result<()>,
) -> Result<Option<Truncation>> {
    let file = std::fs::File::open(path).map_err(|e| DataError::io(path, e))?;
    let taken = Rc::new(Cell::new(0));
    let source = Counted {
        inner: std::io::BufReader::with_capacity(1 << 20, file),
        taken: taken.clone(),
    };
    for message in mcap::io::MessageReader::new(source) {
        let message = match message {
            Ok(m) => m,
            Err(mcap::McapError::UnexpectedEof) => {
                return Ok(Some(Truncation {
                    offset: taken.get(),
                    message: "the file ends in the middle of a record (a recording cut off)".into(),
                }));
            }
            Err(e) => return Err(bag_error(path, Some(taken.get()), e.to_string())),
        };
        let channel = &message.channel;
        let encoding = match channel.message_encoding.as_str() {
            "cdr" => Some(Encoding::Cdr),
            "ros1" => Some(Encoding::Ros1),
            _ => None,
        };
        let datatype = channel.schema.as_ref().map_or("", |s| s.name.as_str());
        visit(BagMessage {
            topic: &channel.topic,
            datatype,
            encoding,
            log_time_ns: message.log_time,
            data: &message.data,
        })?;
    }
    Ok(None)
}
