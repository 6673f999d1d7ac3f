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
    /// The format of `path` from its first bytes, `None` for anything else (a folder, a file that
    /// cannot be read).
    pub fn detect(path: &Path) -> Option<BagFormat> {
        BagFormat::of(path).ok()
    }

    /// The format of the file at `path`; a file that cannot be read is named with the reason (no
    /// such file, a folder, …), any other file as not a bag.
    pub fn of(path: &Path) -> Result<BagFormat> {
        let mut file = std::fs::File::open(path).map_err(|e| DataError::io(path, e))?;
        if file.metadata().is_ok_and(|m| m.is_dir()) {
            return Err(not_a_bag(path));
        }
        let mut head = [0u8; 13];
        let n = file.read(&mut head).map_err(|e| DataError::io(path, e))?;
        if head[..n].starts_with(ROS1_MAGIC) {
            Ok(BagFormat::Ros1)
        } else if head[..n].starts_with(MCAP_MAGIC) {
            Ok(BagFormat::Mcap)
        } else {
            Err(not_a_bag(path))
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
    match BagFormat::of(path)? {
        BagFormat::Ros1 => ros1_messages(path, MAP_BYTES, visit),
        BagFormat::Mcap => mcap_messages(path, visit),
    }
}

pub(crate) fn not_a_bag(path: &Path) -> DataError {
    DataError::InvalidArgument {
        path: path.to_owned(),
        message: "not a ROS 1 bag (#ROSBAG V2.0) nor an MCAP file (\\x89MCAP0)".into(),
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
    let file = std::fs::File::open(path).map_err(|e| DataError::io(path, e))?;
    let len = file.metadata().map_err(|e| DataError::io(path, e))?.len();
    let mut reader = std::io::BufReader::new(file);
    let mut magic = vec![0u8; ROS1_MAGIC.len()];
    reader
        .read_exact(&mut magic)
        .map_err(|e| DataError::io(path, e))?;
    let at = Some(ROS1_MAGIC.len() as u64);
    let header = ros1_next(&mut reader, len)
        .map_err(|why| bag_error(path, at, format!("the bag header: {why}")))?
        .ok_or_else(|| bag_error(path, at, "no bag header"))?;
    let index_pos = header
        .field("index_pos")
        .and_then(|v| <[u8; 8]>::try_from(v).ok())
        .ok_or_else(|| bag_error(path, at, "the bag header has no index_pos"))?;
    Ok((u64::from_le_bytes(index_pos), len))
}

/// The `rosbag` crate maps the whole file, and every page read stays in the process's resident
/// memory while the map lives: the file is mapped anew for each stretch of about this many bytes,
/// so a pass over a bag of many GB holds one stretch, not the file.
const MAP_BYTES: u64 = 64 << 20;

fn ros1_messages(
    path: &Path,
    map_bytes: u64,
    mut visit: impl FnMut(BagMessage<'_>) -> Result<()>,
) -> Result<Option<Truncation>> {
    let (index_pos, len) = ros1_index_pos(path)?;
    if index_pos == 0 || index_pos > len {
        // Written until the recorder stopped, never closed: the `rosbag` crate takes the chunk
        // section's end from the missing index, so the chunks are walked here instead.
        return ros1_unindexed(path, index_pos, len, visit);
    }
    let open = || rosbag::RosBag::new(path).map_err(|e| DataError::io(path, e));
    let strip = |e: rosbag::Error| e.to_string().replace("rosbag::Error: ", "");
    // The index section (at the end, small): every connection and where every chunk starts.
    let mut connections: HashMap<u32, (String, String)> = HashMap::new();
    let mut chunks: Vec<u64> = Vec::new();
    for record in open()?.index_records() {
        let record = record.map_err(|e| bag_error(path, Some(index_pos), strip(e)))?;
        match record {
            rosbag::IndexRecord::Connection(c) => {
                connections.insert(c.id, (c.topic.to_owned(), c.tp.to_owned()));
            }
            rosbag::IndexRecord::ChunkInfo(info) => chunks.push(info.chunk_pos),
            rosbag::IndexRecord::IndexData(_) => {}
        }
    }
    chunks.sort_unstable();
    let mut first = 0;
    while first < chunks.len() {
        let mut last = first + 1;
        while last < chunks.len() && chunks[last] - chunks[first] < map_bytes {
            last += 1;
        }
        let bag = open()?;
        let mut records = bag.chunk_records();
        records
            .seek(chunks[first])
            .map_err(|e| bag_error(path, Some(chunks[first]), strip(e)))?;
        let mut seen = 0;
        for record in records {
            let at = chunks[first + seen.min(last - first - 1)];
            let at = |e: rosbag::Error| bag_error(path, Some(at), strip(e));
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
                            return Err(at(rosbag::Error::InvalidRecord));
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
            seen += 1;
            if seen == last - first {
                break;
            }
        }
        first = last;
    }
    Ok(None)
}

/// One ROS 1 record: its header fields and its data.
struct Ros1Record {
    fields: Vec<(String, Vec<u8>)>,
    data: Vec<u8>,
}

impl Ros1Record {
    fn field(&self, name: &str) -> Option<&[u8]> {
        self.fields
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, v)| v.as_slice())
    }

    fn u32(&self, name: &str) -> Option<u32> {
        Some(u32::from_le_bytes(self.field(name)?.try_into().ok()?))
    }
}

/// `name=value` fields of a record header (or of a connection record's data).
fn ros1_fields(mut bytes: &[u8]) -> Option<Vec<(String, Vec<u8>)>> {
    let mut out = Vec::new();
    while !bytes.is_empty() {
        let len = u32::from_le_bytes(bytes.get(..4)?.try_into().ok()?) as usize;
        let field = bytes.get(4..4 + len)?;
        let eq = field.iter().position(|&b| b == b'=')?;
        out.push((
            String::from_utf8_lossy(&field[..eq]).into_owned(),
            field[eq + 1..].to_vec(),
        ));
        bytes = &bytes[4 + len..];
    }
    Some(out)
}

/// Reads one record at the reader's position; `Ok(None)` at a clean end of file, `Err(offset)`
/// when the file ends inside the record.
fn ros1_next(
    reader: &mut impl Read,
    limit: u64,
) -> std::result::Result<Option<Ros1Record>, String> {
    let mut len = [0u8; 4];
    match reader.read(&mut len[..1]) {
        Ok(0) => return Ok(None),
        Ok(_) => {}
        Err(e) => return Err(e.to_string()),
    }
    let mut read = |buf: &mut [u8]| {
        reader
            .read_exact(buf)
            .map_err(|_| "ends inside a record".to_string())
    };
    read(&mut len[1..])?;
    let header_len = u32::from_le_bytes(len) as u64;
    if header_len > limit {
        return Err(format!("a record header of {header_len} bytes"));
    }
    let mut header = vec![0u8; header_len as usize];
    read(&mut header)?;
    read(&mut len)?;
    let data_len = u32::from_le_bytes(len) as u64;
    if data_len > limit {
        return Err(format!("a record of {data_len} bytes"));
    }
    let mut data = vec![0u8; data_len as usize];
    read(&mut data)?;
    let fields = ros1_fields(&header).ok_or("a malformed record header")?;
    Ok(Some(Ros1Record { fields, data }))
}

/// A bag whose index was never written (the recorder was stopped): its chunks in file order up to
/// the first incomplete record, which is reported as the truncation.
fn ros1_unindexed(
    path: &Path,
    index_pos: u64,
    len: u64,
    mut visit: impl FnMut(BagMessage<'_>) -> Result<()>,
) -> Result<Option<Truncation>> {
    let file = std::fs::File::open(path).map_err(|e| DataError::io(path, e))?;
    let taken = Rc::new(Cell::new(0));
    let mut reader = Counted {
        inner: std::io::BufReader::new(file),
        taken: taken.clone(),
    };
    let mut magic = vec![0u8; ROS1_MAGIC.len()];
    reader
        .read_exact(&mut magic)
        .map_err(|e| DataError::io(path, e))?;
    let not_closed = format!(
        "the bag was not closed (its index should start at byte {index_pos}, the file ends at \
         {len}): a recording cut off"
    );
    let mut connections: HashMap<u32, (String, String)> = HashMap::new();
    loop {
        let start = taken.get();
        let record = match ros1_next(&mut reader, len) {
            Ok(Some(r)) => r,
            Ok(None) => {
                return Ok(Some(Truncation {
                    offset: start,
                    message: not_closed,
                }));
            }
            Err(why) => {
                return Ok(Some(Truncation {
                    offset: start,
                    message: format!("{not_closed}; the file {why} at byte {start}"),
                }));
            }
        };
        match record.field("op") {
            Some([0x05]) => {}
            _ => continue, // the bag header, index data, …
        }
        let chunk = match record.field("compression") {
            Some(b"none") => record.data,
            Some(b"lz4") => {
                let mut out = Vec::new();
                lz4::Decoder::new(record.data.as_slice())
                    .and_then(|mut d| std::io::copy(&mut d, &mut out))
                    .map_err(|e| bag_error(path, Some(start), format!("lz4 chunk: {e}")))?;
                out
            }
            Some(b"bz2") => {
                let mut out = Vec::new();
                bzip2::read::BzDecoder::new(record.data.as_slice())
                    .read_to_end(&mut out)
                    .map_err(|e| bag_error(path, Some(start), format!("bz2 chunk: {e}")))?;
                out
            }
            other => {
                return Err(bag_error(
                    path,
                    Some(start),
                    format!(
                        "a chunk with compression {:?}",
                        other.map(String::from_utf8_lossy)
                    ),
                ));
            }
        };
        let mut inner = chunk.as_slice();
        while !inner.is_empty() {
            let record = match ros1_next(&mut inner, chunk.len() as u64) {
                Ok(Some(r)) => r,
                Ok(None) => break,
                Err(why) => return Err(bag_error(path, Some(start), format!("chunk: {why}"))),
            };
            let bad = || bag_error(path, Some(start), "a malformed record in a chunk");
            match record.field("op") {
                Some([0x07]) => {
                    let id = record.u32("conn").ok_or_else(bad)?;
                    let data = ros1_fields(&record.data).ok_or_else(bad)?;
                    let get = |name: &str| {
                        data.iter()
                            .find(|(n, _)| n == name)
                            .map(|(_, v)| String::from_utf8_lossy(v).into_owned())
                    };
                    let topic = get("topic").ok_or_else(bad)?;
                    connections.insert(id, (topic, get("type").unwrap_or_default()));
                }
                Some([0x02]) => {
                    let conn = record.u32("conn").ok_or_else(bad)?;
                    let time = record
                        .field("time")
                        .filter(|t| t.len() == 8)
                        .ok_or_else(bad)?;
                    let sec = u32::from_le_bytes(time[..4].try_into().expect("4 bytes"));
                    let nsec = u32::from_le_bytes(time[4..].try_into().expect("4 bytes"));
                    let (topic, datatype) = connections.get(&conn).ok_or_else(bad)?;
                    visit(BagMessage {
                        topic,
                        datatype,
                        encoding: Some(Encoding::Ros1),
                        log_time_ns: u64::from(sec) * 1_000_000_000 + u64::from(nsec),
                        data: &record.data,
                    })?;
                }
                _ => {}
            }
        }
    }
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

/// The largest record or decompressed chunk an MCAP file may hold: the file's size (no stored record
/// is larger), at least [`MCAP_MIN_RECORD_LIMIT`] so that a small file with one well-compressed
/// chunk is read. A length field beyond it is damage, refused before anything is allocated.
const MCAP_MIN_RECORD_LIMIT: u64 = 64 << 20;

/// Every CRC the file carries is checked (a chunk's before any of its messages is visited, the data
/// and summary sections' at their ends; a stored CRC of 0 means none was written), and every length
/// is bounded by [`mcap_record_limit`].
fn mcap_options(file_len: u64) -> mcap::sans_io::LinearReaderOptions {
    mcap::sans_io::LinearReaderOptions::default()
        .with_prevalidate_chunk_crcs(true)
        .with_validate_data_section_crc(true)
        .with_validate_summary_section_crc(true)
        .with_record_length_limit(mcap_record_limit(file_len))
}

fn mcap_record_limit(file_len: u64) -> usize {
    usize::try_from(file_len.max(MCAP_MIN_RECORD_LIMIT)).unwrap_or(usize::MAX)
}

fn mcap_messages(
    path: &Path,
    mut visit: impl FnMut(BagMessage<'_>) -> Result<()>,
) -> Result<Option<Truncation>> {
    let file = std::fs::File::open(path).map_err(|e| DataError::io(path, e))?;
    let len = file.metadata().map_err(|e| DataError::io(path, e))?.len();
    let taken = Rc::new(Cell::new(0));
    let source = Counted {
        inner: std::io::BufReader::with_capacity(1 << 20, file),
        taken: taken.clone(),
    };
    for message in mcap::io::MessageReader::new_with_options(source, mcap_options(len)) {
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bag::write::{BagCompression, Ros1Writer};

    /// Mapping the file stretch by stretch visits the same messages as mapping it once.
    #[test]
    fn ros1_stretches_visit_every_message_once_in_order() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("many-chunks.bag");
        let file = std::io::BufWriter::new(std::fs::File::create(&path).unwrap());
        let mut w = Ros1Writer::new(file, BagCompression::Lz4)
            .unwrap()
            .with_chunk_bytes(300);
        let (a, b) = (
            w.connection("/a", "std_msgs/String"),
            w.connection("/b", "x/Y"),
        );
        for i in 0..60u64 {
            let data = vec![i as u8; 40 + i as usize];
            w.write(if i % 3 == 0 { b } else { a }, i * 1000, &data)
                .unwrap();
        }
        w.finish().unwrap();
        let collect = |map_bytes| {
            let mut seen = Vec::new();
            ros1_messages(&path, map_bytes, |m| {
                seen.push((m.topic.to_owned(), m.log_time_ns, m.data.to_vec()));
                Ok(())
            })
            .unwrap();
            seen
        };
        let once = collect(u64::MAX);
        assert_eq!(once.len(), 60);
        assert!(
            once.iter()
                .enumerate()
                .all(|(i, (_, t, d))| *t == i as u64 * 1000 && d.len() == 40 + i)
        );
        assert_eq!(collect(1000), once);
        assert_eq!(collect(1), once);
    }
}
