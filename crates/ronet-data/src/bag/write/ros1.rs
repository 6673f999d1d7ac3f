//! The ROS 1 bag format 2.0 writer: records, chunks (uncompressed, bz2 or lz4) with their index
//! records, the connection and chunk-info index and the bag header rewritten in place at the end.

use std::collections::BTreeMap;
use std::io::{Seek, SeekFrom, Write};

use super::BagCompression;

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
        compression
            .check(super::BagFormat::Ros1)
            .map_err(std::io::Error::other)?;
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
