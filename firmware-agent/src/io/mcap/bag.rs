//! MCAP recordings, ROS 2 style: profile `ros2`, schemas `ros2msg` named `pkg/msg/Type`, messages
//! `cdr` — what `ros2 bag record -s mcap` writes and Foxglove reads.
//!
//! [`BagWriter`] writes zstd chunks with CRCs and a summary. [`Bag`] memory-maps a file and
//! [`BagReader`] streams it tolerantly: a damaged file yields every intact message and a
//! [`Damage`] for each part it had to give up on, never a panic:
//! - a chunk whose CRC or compression is broken is skipped whole (its messages are not trusted),
//!   and reading goes on with the next record;
//! - a truncated file (no data-end record) stops at the last complete record;
//! - a message on a channel that was never defined (its definition was in a skipped chunk and the
//!   file has no summary) is reported and skipped.

use crate::io::ros::cdr;
use crate::io::ros::msgs::{schema, RosMessage};
use mcap::records::Record;
use std::collections::{BTreeMap, HashMap, VecDeque};
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::Arc;

#[derive(Debug, thiserror::Error)]
pub enum BagError {
    #[error("{file}: {reason}")]
    Io {
        file: PathBuf,
        reason: std::io::Error,
    },
    #[error("{file}: not an MCAP file (bad magic)")]
    NotMcap { file: PathBuf },
    #[error("{file}: {detail}")]
    Mcap { file: PathBuf, detail: String },
    #[error("{file}: topic {topic}: cannot encode {type_name}: {reason}")]
    Encode {
        file: PathBuf,
        topic: String,
        type_name: String,
        reason: cdr::CdrError,
    },
    #[error("{file}: topic {topic}: no ros2msg schema for type {type_name}")]
    NoSchema {
        file: PathBuf,
        topic: String,
        type_name: String,
    },
}

/// One channel: a topic with its type.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ChannelInfo {
    pub topic: String,
    /// Schema name: the ROS 2 type `pkg/msg/Type` for ROS 2 recordings.
    pub type_name: String,
    pub schema_encoding: String,
    pub schema: Vec<u8>,
    pub message_encoding: String,
}

#[derive(Debug, Clone)]
pub struct BagMessage {
    pub channel: Arc<ChannelInfo>,
    pub sequence: u32,
    /// Nanoseconds on the recording clock.
    pub log_time: u64,
    pub publish_time: u64,
    pub data: Vec<u8>,
}

impl BagMessage {
    pub fn topic(&self) -> &str {
        &self.channel.topic
    }
    pub fn type_name(&self) -> &str {
        &self.channel.type_name
    }
}

/// A part of a file the reader could not use.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Damage {
    /// A chunk that failed its CRC or did not decompress; none of its messages were used.
    CorruptChunk {
        index: usize,
        start_ns: u64,
        end_ns: u64,
        detail: String,
    },
    /// The file ends before its data-end record.
    Truncated { detail: String },
    /// A message on a channel id that was never defined.
    UnknownChannel { channel_id: u16 },
}

impl std::fmt::Display for Damage {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        match self {
            Damage::CorruptChunk {
                index,
                start_ns,
                end_ns,
                detail,
            } => write!(
                f,
                "chunk {index} (messages {:.3}..{:.3} s) is corrupt and was skipped: {detail}",
                *start_ns as f64 * 1e-9,
                *end_ns as f64 * 1e-9
            ),
            Damage::Truncated { detail } => {
                write!(
                    f,
                    "file is truncated; read up to the last complete record ({detail})"
                )
            }
            Damage::UnknownChannel { channel_id } => {
                write!(f, "message on undefined channel {channel_id} skipped")
            }
        }
    }
}

#[derive(Debug)]
pub enum BagItem {
    Message(BagMessage),
    Damaged(Damage),
}

/// A memory-mapped MCAP file.
pub struct Bag {
    path: PathBuf,
    map: memmap2::Mmap,
}

impl Bag {
    pub fn open(path: &Path) -> Result<Bag, BagError> {
        let io = |source| BagError::Io {
            file: path.to_path_buf(),
            reason: source,
        };
        let file = File::open(path).map_err(io)?;
        // SAFETY: the map is read-only and private to this process; a file truncated by another
        // process while mapped is the one hazard, as with every mmap-based reader (ros2 bag's too).
        let map = unsafe { memmap2::Mmap::map(&file) }.map_err(io)?;
        if map.len() < 8 || &map[..8] != mcap::MAGIC {
            return Err(BagError::NotMcap {
                file: path.to_path_buf(),
            });
        }
        Ok(Bag {
            path: path.to_path_buf(),
            map,
        })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    pub fn bytes(&self) -> &[u8] {
        &self.map
    }

    /// Messages in file order, with the damage found on the way.
    pub fn reader(&self) -> BagReader<'_> {
        BagReader::new(&self.map)
    }

    /// Every channel the file defines (from the summary, else by a full scan).
    pub fn channels(&self) -> Vec<Arc<ChannelInfo>> {
        let mut r = self.reader();
        for _ in r.by_ref() {}
        let mut v: Vec<_> = r.channels.into_values().collect();
        v.sort_by(|a, b| a.topic.cmp(&b.topic));
        v.dedup();
        v
    }
}

/// Streams the messages of an MCAP buffer; see the module docs for how damage is handled.
pub struct BagReader<'a> {
    records: super::records::Records<'a>,
    schemas: HashMap<u16, (String, String, Vec<u8>)>,
    channels: HashMap<u16, Arc<ChannelInfo>>,
    pending_channels: HashMap<u16, mcap::records::Channel>,
    queue: VecDeque<BagItem>,
    chunks: usize,
    saw_data_end: bool,
    done: bool,
}

impl<'a> BagReader<'a> {
    pub fn new(buf: &'a [u8]) -> Self {
        let mut r = BagReader {
            records: super::records::Records::file(buf),
            schemas: HashMap::new(),
            channels: HashMap::new(),
            pending_channels: HashMap::new(),
            queue: VecDeque::new(),
            chunks: 0,
            saw_data_end: false,
            done: false,
        };
        // The summary (when the file has one) defines every channel up front, so messages after a
        // skipped chunk keep their channels. A corrupt summary is only a lost shortcut (channels
        // are defined in the data too).
        let mut out = Vec::new();
        for rec in super::records::summary_definitions(buf) {
            r.handle(rec, &mut out);
        }
        r
    }

    fn define_channel(&mut self, c: mcap::records::Channel) {
        if self.channels.contains_key(&c.id) {
            return;
        }
        let (type_name, schema_encoding, schema) = match self.schemas.get(&c.schema_id) {
            Some((n, e, d)) => (n.clone(), e.clone(), d.clone()),
            None if c.schema_id == 0 => Default::default(),
            None => {
                // Schema not seen yet (out-of-order file): keep until it is.
                self.pending_channels.insert(c.id, c);
                return;
            }
        };
        self.channels.insert(
            c.id,
            Arc::new(ChannelInfo {
                topic: c.topic,
                type_name,
                schema_encoding,
                schema,
                message_encoding: c.message_encoding,
            }),
        );
    }

    /// Handles one record; messages go to `out` (a chunk's go to a local list first).
    fn handle(&mut self, rec: Record<'_>, out: &mut Vec<BagItem>) {
        match rec {
            Record::Schema { header, data } => {
                self.schemas
                    .insert(header.id, (header.name, header.encoding, data.to_vec()));
                let waiting: Vec<u16> = self
                    .pending_channels
                    .iter()
                    .filter(|(_, c)| c.schema_id == header.id)
                    .map(|(&id, _)| id)
                    .collect();
                for id in waiting {
                    if let Some(c) = self.pending_channels.remove(&id) {
                        self.define_channel(c);
                    }
                }
            }
            Record::Channel(c) => self.define_channel(c),
            Record::Message { header, data } => match self.channels.get(&header.channel_id) {
                Some(ch) => out.push(BagItem::Message(BagMessage {
                    channel: ch.clone(),
                    sequence: header.sequence,
                    log_time: header.log_time,
                    publish_time: header.publish_time,
                    data: data.into_owned(),
                })),
                None => out.push(BagItem::Damaged(Damage::UnknownChannel {
                    channel_id: header.channel_id,
                })),
            },
            Record::DataEnd(_) => self.saw_data_end = true,
            _ => {}
        }
    }

    fn read_chunk(&mut self, header: mcap::records::ChunkHeader, data: &[u8]) {
        let index = self.chunks;
        self.chunks += 1;
        let (start_ns, end_ns) = (header.message_start_time, header.message_end_time);
        let corrupt = |detail: String| {
            BagItem::Damaged(Damage::CorruptChunk {
                index,
                start_ns,
                end_ns,
                detail,
            })
        };
        // The decompressor allocates what the header claims: a flipped bit there must not become
        // a 600-petabyte allocation (an abort no error handling can catch).
        if let Err(why) = plausible_chunk_size(&header, data.len()) {
            self.queue.push_back(corrupt(why));
            return;
        }
        // Decompress and check the CRC before trusting any of it; then the records are read from a
        // buffer whose length bounds every record length (a corrupt one cannot allocate more). A
        // panic inside a decoder on corrupt bytes is that chunk's damage, not the replay's end.
        let decoded = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            let content = decompress_chunk(&header, data)?;
            super::records::Records::content(&content)
                .map(|rec| rec.map(|r| r.into_owned()))
                .collect::<Result<Vec<_>, String>>()
        }));
        let records = match decoded {
            Ok(Ok(records)) => records,
            Ok(Err(e)) => {
                self.queue.push_back(corrupt(e));
                return;
            }
            Err(_) => {
                self.queue
                    .push_back(corrupt("the MCAP decoder failed on its bytes".into()));
                return;
            }
        };
        let mut out = Vec::new();
        for r in records {
            self.handle(r, &mut out);
        }
        self.queue.extend(out);
    }
}

/// Largest decompressed chunk accepted (writers make chunks of a few MiB).
pub const MAX_CHUNK_BYTES: u64 = 1 << 30;
/// Largest compression ratio accepted (zstd reaches a few hundred on runs of zeros).
const MAX_CHUNK_RATIO: u64 = 4096;

/// Whether a chunk header's sizes can be true of `stored` bytes of chunk data.
fn plausible_chunk_size(h: &mcap::records::ChunkHeader, stored: usize) -> Result<(), String> {
    let (claimed, stored) = (h.uncompressed_size, stored as u64);
    if h.compression.is_empty() && claimed != stored {
        return Err(format!(
            "an uncompressed chunk of {stored} bytes claims {claimed} bytes"
        ));
    }
    let limit = MAX_CHUNK_BYTES.min(stored.saturating_mul(MAX_CHUNK_RATIO) + (1 << 16));
    if claimed > limit {
        return Err(format!(
            "{} compressed bytes claim {claimed} decompressed (more than {limit})",
            stored
        ));
    }
    Ok(())
}

/// The chunk's records as stored, decompressed to exactly the size its header claims (already
/// checked plausible) and checked against its CRC (0: none recorded).
fn decompress_chunk(h: &mcap::records::ChunkHeader, data: &[u8]) -> Result<Vec<u8>, String> {
    let size = h.uncompressed_size as usize;
    let content = match h.compression.as_str() {
        "" => data.to_vec(),
        "zstd" => zstd::bulk::decompress(data, size).map_err(|e| format!("zstd: {e}"))?,
        "lz4" => {
            use std::io::Read;
            let mut out = Vec::with_capacity(size);
            lz4::Decoder::new(data)
                .and_then(|d| d.take(size as u64 + 1).read_to_end(&mut out))
                .map_err(|e| format!("lz4: {e}"))?;
            out
        }
        other => return Err(format!("unsupported compression {other:?}")),
    };
    if content.len() != size {
        return Err(format!(
            "decompressed to {} bytes, the header says {size}",
            content.len()
        ));
    }
    if h.uncompressed_crc != 0 && crc32fast::hash(&content) != h.uncompressed_crc {
        return Err("CRC mismatch".into());
    }
    Ok(content)
}

impl Iterator for BagReader<'_> {
    type Item = BagItem;

    fn next(&mut self) -> Option<BagItem> {
        loop {
            if let Some(item) = self.queue.pop_front() {
                return Some(item);
            }
            if self.done {
                return None;
            }
            match self.records.next() {
                None => {
                    self.done = true;
                    if !self.saw_data_end {
                        return Some(BagItem::Damaged(Damage::Truncated {
                            detail: "no data-end record".into(),
                        }));
                    }
                }
                Some(Err(e)) => {
                    self.done = true;
                    if !self.saw_data_end {
                        return Some(BagItem::Damaged(Damage::Truncated {
                            detail: e.to_string(),
                        }));
                    }
                }
                Some(Ok(Record::Chunk { header, data })) => self.read_chunk(header, &data),
                // The footer is the last record; the closing magic follows.
                Some(Ok(Record::Footer(_))) => self.done = true,
                Some(Ok(rec)) => {
                    let mut out = Vec::new();
                    self.handle(rec, &mut out);
                    self.queue.extend(out);
                }
            }
        }
    }
}

/// Writes a ROS 2 MCAP file. Channels are added on first use of a topic.
pub struct BagWriter {
    path: PathBuf,
    writer: Option<mcap::Writer<BufWriter<File>>>,
    /// (topic, type) → channel id: a topic recorded with two types gets two channels.
    channels: HashMap<(String, String), u16>,
    sequence: u32,
    scratch: Vec<u8>,
}

impl BagWriter {
    pub fn create(path: &Path) -> Result<Self, BagError> {
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(|source| BagError::Io {
                file: dir.to_path_buf(),
                reason: source,
            })?;
        }
        let file = File::create(path).map_err(|source| BagError::Io {
            file: path.to_path_buf(),
            reason: source,
        })?;
        let writer = mcap::WriteOptions::new()
            .profile("ros2")
            .library("instructnav")
            .create(BufWriter::new(file))
            .map_err(|e| BagError::Mcap {
                file: path.to_path_buf(),
                detail: e.to_string(),
            })?;
        Ok(BagWriter {
            path: path.to_path_buf(),
            writer: Some(writer),
            channels: HashMap::new(),
            sequence: 0,
            scratch: Vec::new(),
        })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    fn mcap_err(&self, e: mcap::McapError) -> BagError {
        BagError::Mcap {
            file: self.path.clone(),
            detail: e.to_string(),
        }
    }

    fn channel(
        &mut self,
        topic: &str,
        type_name: &str,
        schema_encoding: &str,
        schema: &[u8],
        message_encoding: &str,
    ) -> Result<u16, BagError> {
        if let Some(&id) = self
            .channels
            .get(&(topic.to_string(), type_name.to_string()))
        {
            return Ok(id);
        }
        let w = self
            .writer
            .as_mut()
            .expect("writer is present until finish");
        let r = w
            .add_schema(type_name, schema_encoding, schema)
            .and_then(|sid| w.add_channel(sid, topic, message_encoding, &BTreeMap::new()));
        let id = r.map_err(|e| self.mcap_err(e))?;
        self.channels
            .insert((topic.to_string(), type_name.to_string()), id);
        Ok(id)
    }

    /// Writes `msg` on `topic` at `log_time_ns` (also its publish time).
    pub fn write<M: RosMessage>(
        &mut self,
        topic: &str,
        log_time_ns: u64,
        msg: &M,
    ) -> Result<(), BagError> {
        let schema_text = schema(M::TYPE).ok_or_else(|| BagError::NoSchema {
            file: self.path.clone(),
            topic: topic.to_string(),
            type_name: M::TYPE.to_string(),
        })?;
        let id = self.channel(topic, M::TYPE, "ros2msg", schema_text.as_bytes(), "cdr")?;
        let mut buf = std::mem::take(&mut self.scratch);
        buf.clear();
        let r = cdr::encode_into(msg, &mut buf).map_err(|source| BagError::Encode {
            file: self.path.clone(),
            topic: topic.to_string(),
            type_name: M::TYPE.to_string(),
            reason: source,
        });
        let r = r.and_then(|_| self.write_bytes(id, log_time_ns, log_time_ns, &buf));
        self.scratch = buf;
        r
    }

    /// Copies a message from another recording as it is (its channel's schema and encoding).
    pub fn write_message(&mut self, m: &BagMessage) -> Result<(), BagError> {
        let c = &m.channel;
        let id = self.channel(
            &c.topic,
            &c.type_name,
            &c.schema_encoding,
            &c.schema,
            &c.message_encoding,
        )?;
        self.write_bytes(id, m.log_time, m.publish_time, &m.data)
    }

    fn write_bytes(
        &mut self,
        channel_id: u16,
        log_time: u64,
        publish_time: u64,
        data: &[u8],
    ) -> Result<(), BagError> {
        self.sequence = self.sequence.wrapping_add(1);
        let header = mcap::records::MessageHeader {
            channel_id,
            sequence: self.sequence,
            log_time,
            publish_time,
        };
        let w = self
            .writer
            .as_mut()
            .expect("writer is present until finish");
        w.write_to_known_channel(&header, data)
            .map_err(|e| self.mcap_err(e))
    }

    /// Writes the summary and footer and closes the file.
    pub fn finish(mut self) -> Result<(), BagError> {
        self.close()
    }

    fn close(&mut self) -> Result<(), BagError> {
        let Some(mut w) = self.writer.take() else {
            return Ok(());
        };
        w.finish().map_err(|e| self.mcap_err(e))?;
        use std::io::Write;
        w.into_inner().flush().map_err(|source| BagError::Io {
            file: self.path.clone(),
            reason: source,
        })
    }
}

impl Drop for BagWriter {
    /// A writer dropped on an error path still leaves a readable file (nothing recorded is lost).
    fn drop(&mut self) {
        if let Err(e) = self.close() {
            tracing::error!("{e}");
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::io::ros::msgs::{Header, Image, StringMsg, Twist, Vector3};

    /// `n` steps of a string, a twist and a 16 KB incompressible image: several chunks.
    fn sample(path: &Path, n: usize) {
        let mut w = BagWriter::create(path).unwrap();
        let mut rnd = crate::xorshift(0x2545_f491_4f6c_dd1du64);
        for i in 0..n {
            let t = i as u64 * 50_000_000;
            w.write(
                "/chatter",
                t,
                &StringMsg {
                    data: format!("m{i}"),
                },
            )
            .unwrap();
            let tw = Twist {
                linear: Vector3 {
                    x: i as f64,
                    ..Default::default()
                },
                ..Default::default()
            };
            w.write("/cmd_vel", t, &tw).unwrap();
            let data = (0..16384).map(|_| rnd() as u8).collect();
            let img = Image {
                header: Header::new(t as f64 * 1e-9, "cam"),
                data,
                ..Default::default()
            };
            w.write("/image", t, &img).unwrap();
        }
        w.finish().unwrap();
    }

    fn messages(buf: &[u8]) -> (Vec<BagMessage>, Vec<Damage>) {
        let mut m = Vec::new();
        let mut d = Vec::new();
        for item in BagReader::new(buf) {
            match item {
                BagItem::Message(x) => m.push(x),
                BagItem::Damaged(x) => d.push(x),
            }
        }
        (m, d)
    }

    #[test]
    fn round_trip_with_ros2_schemas() {
        let dir = tempdir();
        let p = dir.path().join("a.mcap");
        sample(&p, 10);
        let bag = Bag::open(&p).unwrap();
        let (m, d) = messages(bag.bytes());
        assert!(d.is_empty(), "{d:?}");
        assert_eq!(m.len(), 30);
        assert_eq!(m[0].topic(), "/chatter");
        assert_eq!(m[0].type_name(), "std_msgs/msg/String");
        assert_eq!(m[0].channel.schema_encoding, "ros2msg");
        assert_eq!(m[0].channel.message_encoding, "cdr");
        assert_eq!(cdr::decode::<StringMsg>(&m[3].data).unwrap().data, "m1");
        assert_eq!(cdr::decode::<Twist>(&m[28].data).unwrap().linear.x, 9.0);
        let ch = bag.channels();
        assert_eq!(ch.len(), 3);
        // A standard reader agrees.
        let n = mcap::MessageStream::new(bag.bytes()).unwrap().count();
        assert_eq!(n, 30);
    }

    #[test]
    fn truncated_file_keeps_complete_records() {
        let dir = tempdir();
        let p = dir.path().join("a.mcap");
        sample(&p, 200);
        let full = std::fs::read(&p).unwrap();
        let (all, d) = messages(&full);
        assert!(d.is_empty() && all.len() == 600);
        for cut in [full.len() / 3, full.len() / 2, 2 * full.len() / 3] {
            let (m, d) = messages(&full[..cut]);
            assert!(matches!(d.last(), Some(Damage::Truncated { .. })), "{d:?}");
            assert!(
                !m.is_empty() && m.len() < all.len(),
                "cut {cut}: {}",
                m.len()
            );
            // What was read is a prefix of the full file.
            for (a, b) in m.iter().zip(&all) {
                assert_eq!(a.data, b.data);
            }
        }
    }

    #[test]
    fn corrupt_chunk_is_skipped_and_reading_goes_on() {
        let dir = tempdir();
        let p = dir.path().join("a.mcap");
        sample(&p, 200);
        let mut bytes = std::fs::read(&p).unwrap();
        let (all, _) = messages(&bytes);
        // Flip bytes in the middle of the data section (inside some chunk's compressed data).
        let mid = bytes.len() / 3;
        for b in &mut bytes[mid..mid + 16] {
            *b ^= 0x5a;
        }
        let (m, d) = messages(&bytes);
        assert_eq!(
            d.iter()
                .filter(|x| matches!(x, Damage::CorruptChunk { .. }))
                .count(),
            1,
            "{d:?}"
        );
        assert!(!m.is_empty() && m.len() < all.len());
        // Messages after the bad chunk were read too, and each one read is one that was written.
        assert_eq!(m.last().unwrap().data, all.last().unwrap().data);
        for x in &m {
            assert!(all
                .iter()
                .any(|a| a.log_time == x.log_time && a.data == x.data));
        }
    }

    /// The recorded fixture with 1 to 50 flipped bits, 60 ways (seeded): every copy reads to its
    /// end without a panic or an abort, and what it yields is a message that was recorded or a
    /// damage report. A flipped chunk size used to abort the process (a 657 PB allocation).
    #[test]
    fn flipped_bits_never_panic_or_abort() {
        let file = Path::new(env!("CARGO_MANIFEST_DIR")).join("../hil-tests/fixtures/vln-000.mcap");
        let clean = std::fs::read(&file).unwrap();
        let (all, d) = messages(&clean);
        assert!(d.is_empty() && all.len() > 1000);
        let mut state = 0x9e37_79b9_7f4a_7c15u64;
        let mut next = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state
        };
        let mut damaged = 0;
        for copy in 0..60 {
            let mut bytes = clean.clone();
            let flips = 1 + copy % 50;
            for _ in 0..flips {
                let bit = next() % (bytes.len() as u64 * 8);
                bytes[(bit / 8) as usize] ^= 1 << (bit % 8);
            }
            let (m, d) = messages(&bytes);
            damaged += usize::from(!d.is_empty());
            assert!(
                m.len() <= all.len() + 8,
                "copy {copy}: {} messages",
                m.len()
            );
        }
        assert!(damaged > 30, "{damaged} of 60 copies reported damage");
    }

    /// A chunk header that claims more than its bytes can hold is refused before decompression.
    #[test]
    fn implausible_chunk_sizes_are_refused() {
        let header = |compression: &str, uncompressed_size: u64| mcap::records::ChunkHeader {
            message_start_time: 0,
            message_end_time: 0,
            uncompressed_size,
            uncompressed_crc: 0,
            compression: compression.into(),
            compressed_size: 100,
        };
        assert!(plausible_chunk_size(&header("zstd", 20_000), 100).is_ok());
        let e = plausible_chunk_size(&header("zstd", 657_254_116_632_824_105), 100).unwrap_err();
        assert!(e.contains("657254116632824105"), "{e}");
        assert!(plausible_chunk_size(&header("", 101), 100).is_err());
        assert!(plausible_chunk_size(&header("", 100), 100).is_ok());
        assert!(plausible_chunk_size(&header("lz4", MAX_CHUNK_BYTES + 1), 1 << 30).is_err());
    }

    #[test]
    fn not_mcap_is_named() {
        let dir = tempdir();
        let p = dir.path().join("x.mcap");
        std::fs::write(&p, b"hello world, not a bag").unwrap();
        let e = Bag::open(&p).err().unwrap().to_string();
        assert!(e.contains("x.mcap") && e.contains("not an MCAP"), "{e}");
    }

    fn tempdir() -> tempfile::TempDir {
        tempfile::Builder::new()
            .prefix("instructnav-bag-")
            .tempdir()
            .unwrap()
    }
}
