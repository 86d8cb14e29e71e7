//! Streams a session in log-time order, validating as it goes.
//!
//! With a summary, mcap's indexed reader yields messages in log-time order
//! across channels, holding only the chunks in play (so a session larger than
//! memory streams). Without one (a truncated file) it falls back to a linear
//! scan in file order and reports the truncation. Malformed messages are
//! counted in [`Problems`] and skipped; the rest of the session still reads.

use super::calibration::{camera_index, intrinsics_from, pose_from};
use super::msgdef;
use super::msgs::*;
use super::problems::{ProblemKind, Problems};
use super::writer::SESSION_METADATA;
use ballrig_estimator::camera::{Camera, Intrinsics};
use ballrig_estimator::physics::Vec3;
use mcap::records::{MessageHeader, Record as McapRecord};
use mcap::sans_io::indexed_reader::{IndexedReadEvent, IndexedReader};
use mcap::sans_io::linear_reader::{LinearReadEvent, LinearReader};
use mcap::sans_io::summary_reader::{SummaryReadEvent, SummaryReader};
use nalgebra::UnitQuaternion;
use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::{Read, Seek, SeekFrom};
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// The channel metadata key rosbag2 keeps a topic's QoS under.
const OFFERED_QOS: &str = "offered_qos_profiles";

/// What a topic carries.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Topic {
    Ball(u8),
    CameraInfo(u8),
    TfStatic,
    Pose,
    Shots,
    TruthBall,
    TruthBounce,
    TruthSpin,
    /// Not in the spec: ignored.
    Other,
}

impl Topic {
    pub fn parse(topic: &str) -> Topic {
        match topic {
            "/tf_static" => return Topic::TfStatic,
            "/pose/keypoints" => return Topic::Pose,
            "/shots" => return Topic::Shots,
            "/truth/ball" => return Topic::TruthBall,
            "/truth/bounce" => return Topic::TruthBounce,
            "/truth/spin" => return Topic::TruthSpin,
            _ => {}
        }
        let mut parts = topic.trim_start_matches('/').splitn(2, '/');
        match (parts.next().and_then(camera_index), parts.next()) {
            (Some(n), Some("ball")) => Topic::Ball(n),
            (Some(n), Some("camera_info")) => Topic::CameraInfo(n),
            _ => Topic::Other,
        }
    }

    /// The schema the spec gives this topic.
    pub fn schema(self) -> Option<&'static str> {
        Some(match self {
            Topic::Ball(_) => BallDetection::TYPE,
            Topic::CameraInfo(_) => CameraInfo::TYPE,
            Topic::TfStatic => TfMessage::TYPE,
            Topic::Pose => PoseKeypoints::TYPE,
            Topic::Shots => ShotEvent::TYPE,
            Topic::TruthBall => BallStateMsg::TYPE,
            Topic::TruthBounce => BallBounce::TYPE,
            Topic::TruthSpin => SpinLabel::TYPE,
            Topic::Other => return None,
        })
    }
}

/// A decoded message.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
#[serde(untagged)]
pub enum Payload {
    Detection { camera: u8, det: BallDetection },
    CameraInfo { camera: u8, info: Box<CameraInfo> },
    Tf(TfMessage),
    Pose(PoseKeypoints),
    Shot(ShotEvent),
    TruthBall(BallStateMsg),
    TruthBounce(BallBounce),
    TruthSpin(SpinLabel),
}

/// A message with its MCAP times (ns).
#[derive(Clone, Debug, PartialEq)]
pub struct Record {
    pub log_time: u64,
    pub publish_time: u64,
    pub payload: Payload,
}

impl Record {
    /// The topic this record was read from.
    pub fn topic(&self) -> String {
        match &self.payload {
            Payload::Detection { camera, .. } => format!("/camera_{camera}/ball"),
            Payload::CameraInfo { camera, .. } => format!("/camera_{camera}/camera_info"),
            Payload::Tf(_) => "/tf_static".into(),
            Payload::Pose(_) => "/pose/keypoints".into(),
            Payload::Shot(_) => "/shots".into(),
            Payload::TruthBall(_) => "/truth/ball".into(),
            Payload::TruthBounce(_) => "/truth/bounce".into(),
            Payload::TruthSpin(_) => "/truth/spin".into(),
        }
    }
}

/// Per-channel bookkeeping.
#[derive(Clone, Debug)]
pub struct ChannelStats {
    pub topic: String,
    pub schema: String,
    /// Messages read (good or bad).
    pub messages: u64,
    /// `None` when the channel's encoding or schema was refused.
    pub kind: Option<Topic>,
    /// Its `offered_qos_profiles` metadata, as rosbag2 writes it.
    pub offered_qos: Option<String>,
}

#[derive(Default, Clone, Copy)]
struct CameraSlot {
    intrinsics: Option<Intrinsics>,
    pose: Option<(UnitQuaternion<f64>, Vec3)>,
}

enum Source {
    Indexed(Box<IndexedReader>),
    Linear(Box<LinearScan>),
    Done,
}

/// How the reader goes through a file, chosen when it opens.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(tag = "path", rename_all = "snake_case")]
pub enum ReadPath {
    /// Through the summary's chunk indexes.
    Indexed,
    /// By a scan of the data section, record by record; `reason` says what
    /// the summary lacked for the indexed path.
    Linear { reason: String },
}

impl std::fmt::Display for ReadPath {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ReadPath::Indexed => write!(f, "indexed (the summary's chunk index)"),
            ReadPath::Linear { reason } => write!(f, "linear scan of the data section ({reason})"),
        }
    }
}

/// The second pass of the linear path: the data section again, messages
/// delivered in log-time order (ties in file order, as the indexed reader
/// orders them). The first pass, at open, took the channels, schemas and
/// metadata and each message's log time, so the order is known before the
/// first message is delivered; out-of-order messages wait in `pending`,
/// which stays empty for a file written in log-time order.
struct LinearScan {
    reader: LinearReader,
    feed: Feed,
    /// Each message's place in log-time order, by its place in file order;
    /// `None` when the two orders are the same.
    rank: Option<Vec<u32>>,
    /// Messages the first pass found; the second delivers no more.
    messages: usize,
    /// Messages taken from the file so far (file order).
    taken: usize,
    /// The next place in log-time order to deliver.
    next_out: u32,
    pending: BTreeMap<u32, (MessageHeader, Vec<u8>)>,
}

/// A session file, opened once: every pass over it (the truth, the
/// schedule, a hindsight replay) reads it through its own [`SessionReader`]
/// without opening it again.
#[derive(Clone)]
pub struct SessionFile {
    path: PathBuf,
    file: Arc<File>,
}

impl SessionFile {
    pub fn open(path: &Path) -> Result<Self, OpenError> {
        let file = File::open(path).map_err(|source| OpenError::Io {
            path: path.display().to_string(),
            source,
        })?;
        Ok(Self {
            path: path.to_path_buf(),
            file: Arc::new(file),
        })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// A reader from the start of the file.
    pub fn reader(&self) -> Result<SessionReader, OpenError> {
        SessionReader::from_file(&self.path, &self.file)
    }
}

/// The shared file with a position of its own (positional reads), so
/// readers of one open file never move each other.
struct SharedFile {
    file: Arc<File>,
    pos: u64,
}

impl SharedFile {
    fn len(&self) -> std::io::Result<u64> {
        Ok(self.file.metadata()?.len())
    }
}

impl Read for SharedFile {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        use std::os::unix::fs::FileExt;
        let n = self.file.read_at(buf, self.pos)?;
        self.pos += n as u64;
        Ok(n)
    }
}

impl Seek for SharedFile {
    fn seek(&mut self, to: SeekFrom) -> std::io::Result<u64> {
        let at = match to {
            SeekFrom::Start(n) => Some(n),
            SeekFrom::End(d) => self.len()?.checked_add_signed(d),
            SeekFrom::Current(d) => self.pos.checked_add_signed(d),
        };
        self.pos = at.ok_or_else(|| {
            std::io::Error::new(std::io::ErrorKind::InvalidInput, "seek before the start")
        })?;
        Ok(self.pos)
    }
}

/// Opens and streams one session.
pub struct SessionReader {
    path: PathBuf,
    file: SharedFile,
    source: Source,
    pub profile: String,
    pub library: String,
    pub metadata: BTreeMap<String, String>,
    pub channels: BTreeMap<u16, ChannelStats>,
    cameras: BTreeMap<u8, CameraSlot>,
    pub problems: Problems,
    chunk_buf: Vec<u8>,
    msg_buf: Vec<u8>,
    /// The file's length when opened: no read may go past it.
    file_len: u64,
    read_path: ReadPath,
    /// Messages taken from the file (good or bad, on any channel).
    raw_messages: u64,
    /// The message count the summary's statistics give, if it has them.
    stated_messages: Option<u64>,
    /// Log time of the last message delivered.
    last_log_time: Option<u64>,
}

/// The largest gap in log time between consecutive messages that is not a
/// problem: an hour (a session's pauses are seconds to minutes; a clock
/// that jumped to another year is not a pause).
pub const MAX_GAP_NS: u64 = 3_600_000_000_000;

/// Why a file could not be opened as a session at all.
#[derive(Debug, thiserror::Error)]
pub enum OpenError {
    #[error("{path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("{path}: not an MCAP file ({detail})")]
    NotMcap { path: String, detail: String },
}

const MAGIC: &[u8] = b"\x89MCAP0\r\n";

/// Whether every length-prefixed string, map and array inside a record fits
/// in the record (MCAP's record layouts). The mcap crate allocates
/// a string's claimed length before reading it, so a damaged length made
/// it allocate 3.8 GB (found by fuzzing); such records are refused here.
pub fn record_fits(opcode: u8, data: &[u8]) -> bool {
    struct Cur<'a>(&'a [u8]);
    impl Cur<'_> {
        fn skip(&mut self, n: usize) -> Option<()> {
            self.0 = self.0.get(n..)?;
            Some(())
        }
        fn u32(&mut self) -> Option<usize> {
            let v = u32::from_le_bytes(self.0.get(..4)?.try_into().ok()?);
            self.0 = &self.0[4..];
            Some(v as usize)
        }
        /// u32-prefixed bytes (a string, or an array given in bytes).
        fn string(&mut self) -> Option<()> {
            let n = self.u32()?;
            self.skip(n)
        }
        /// u64-prefixed bytes.
        fn u64_bytes(&mut self) -> Option<()> {
            let n = u64::from_le_bytes(self.0.get(..8)?.try_into().ok()?);
            self.0 = &self.0[8..];
            self.skip(usize::try_from(n).ok()?)
        }
        fn map(&mut self) -> Option<()> {
            let n = self.u32()?;
            let mut inner = Cur(self.0.get(..n)?);
            while !inner.0.is_empty() {
                inner.string()?;
                inner.string()?;
            }
            self.skip(n)
        }
    }
    let mut c = Cur(data);
    let ok = match opcode {
        // Header: profile, library.
        0x01 => c.string().and_then(|_| c.string()),
        // Schema: id, name, encoding, data (u32-prefixed bytes).
        0x03 => c
            .skip(2)
            .and_then(|_| c.string())
            .and_then(|_| c.string())
            .and_then(|_| c.string()),
        // Channel: id, schema id, topic, encoding, metadata.
        0x04 => c
            .skip(4)
            .and_then(|_| c.string())
            .and_then(|_| c.string())
            .and_then(|_| c.map()),
        // Chunk: times, uncompressed size, crc, compression, records (u64).
        0x06 => c
            .skip(28)
            .and_then(|_| c.string())
            .and_then(|_| c.u64_bytes()),
        // MessageIndex: channel, records (u32-prefixed array).
        0x07 => c.skip(2).and_then(|_| c.string()),
        // ChunkIndex: times, offset, length, message index offsets (u32-
        // prefixed), message index length, compression, sizes.
        0x08 => c
            .skip(32)
            .and_then(|_| c.string())
            .and_then(|_| c.skip(8))
            .and_then(|_| c.string())
            .and_then(|_| c.skip(16)),
        // Attachment: times, name, media type, data (u64), crc.
        0x09 => c
            .skip(16)
            .and_then(|_| c.string())
            .and_then(|_| c.string())
            .and_then(|_| c.u64_bytes()),
        // AttachmentIndex: offset, length, times, size, name, media type.
        0x0A => c.skip(40).and_then(|_| c.string()).and_then(|_| c.string()),
        // Statistics: counts and times, channel message counts (u32-prefixed).
        0x0B => c.skip(42).and_then(|_| c.string()),
        // Metadata: name, metadata.
        0x0C => c.string().and_then(|_| c.map()),
        // MetadataIndex: offset, length, name.
        0x0D => c.skip(16).and_then(|_| c.string()),
        _ => Some(()),
    };
    ok.is_some()
}

/// The largest record (or decompressed chunk) the reader accepts from a
/// file of `file_len` bytes: a damaged length field must not make it
/// allocate what it claims (found by fuzzing: 3.8 GB), and a valid file
/// must not be refused for a large chunk or attachment. A record is never
/// longer than its file, and a chunk decompresses to at most 16 times the
/// file (sessions compress 2-5x); below 64 MiB every claim is allowed.
pub fn record_limit(file_len: u64) -> usize {
    const FLOOR: u64 = 64 << 20;
    usize::try_from(file_len.saturating_mul(16).max(FLOOR)).unwrap_or(usize::MAX)
}

impl SessionReader {
    pub fn open(path: &Path) -> Result<Self, OpenError> {
        SessionFile::open(path)?.reader()
    }

    fn from_file(path: &Path, file: &Arc<File>) -> Result<Self, OpenError> {
        let name = path.display().to_string();
        let io = |source| OpenError::Io {
            path: name.clone(),
            source,
        };
        let mut file = SharedFile {
            file: file.clone(),
            pos: 0,
        };
        let (profile, library) = read_header(&mut file).map_err(|detail| OpenError::NotMcap {
            path: name.clone(),
            detail,
        })?;
        let mut problems = Problems::new(&name);
        if profile != "ros2" {
            problems.add(
                ProblemKind::Profile,
                None,
                None,
                format!("header profile `{profile}`, expected `ros2`"),
            );
        }
        let file_len = file.len().unwrap_or(0);
        let mut me = Self {
            path: path.to_path_buf(),
            file,
            file_len,
            source: Source::Done,
            profile,
            library,
            metadata: BTreeMap::new(),
            channels: BTreeMap::new(),
            cameras: BTreeMap::new(),
            problems,
            chunk_buf: Vec::new(),
            msg_buf: Vec::new(),
            read_path: ReadPath::Indexed,
            raw_messages: 0,
            stated_messages: None,
            last_log_time: None,
        };
        // A summary whose records do not hold together is not trusted: the
        // file is then read record by record.
        let footer = me.footer_summary_start();
        let linear_because = match footer {
            None => {
                let len = me.file_len;
                me.problems.add(
                    ProblemKind::Truncated,
                    None,
                    None,
                    format!("no footer and end magic in {len} bytes: the file is truncated or was not closed; reading what is there record by record"),
                );
                Some("no footer: the file is truncated or was not closed".to_string())
            }
            Some(0) => Some("the file has no summary section".to_string()),
            Some(_) if !me.summary_fits() => {
                me.problems.add(
                    ProblemKind::Truncated,
                    None,
                    None,
                    "a record in the summary section runs past it: summary not trusted, reading the file record by record",
                );
                Some("the summary does not hold together".to_string())
            }
            Some(_) => match me.read_summary() {
                Ok(Some(summary)) => {
                    me.stated_messages = summary.stats.as_ref().map(|s| s.message_count);
                    match indexed_lacks(&summary) {
                        Some(reason) => Some(reason),
                        None => me.start_indexed(summary).err(),
                    }
                }
                Ok(None) => Some("the file has no summary section".to_string()),
                Err(e) => Some(format!("the summary does not read: {e}")),
            },
        };
        if let Some(reason) = linear_because {
            me.start_linear(reason).map_err(io)?;
        }
        Ok(me)
    }

    /// How this file is read: through its index or by a scan.
    pub fn read_path(&self) -> &ReadPath {
        &self.read_path
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The footer's summary_start (0: no summary section), or `None` when
    /// the file does not end in a footer and the magic.
    fn footer_summary_start(&mut self) -> Option<u64> {
        // Footer: opcode, length (20), summary_start, summary_offset_start,
        // summary_crc, then the magic.
        let len = self.file_len;
        let mut tail = [0u8; 29 + 8];
        let ok = len >= (MAGIC.len() + tail.len()) as u64
            && self
                .file
                .seek(SeekFrom::Start(len - tail.len() as u64))
                .is_ok()
            && self.file.read_exact(&mut tail).is_ok();
        let _ = self.file.seek(SeekFrom::Start(0));
        if !ok || tail[0] != 0x02 || tail[1..9] != 20u64.to_le_bytes() || &tail[29..] != MAGIC {
            return None;
        }
        Some(u64::from_le_bytes(tail[9..17].try_into().unwrap()))
    }

    /// Walks the summary section (from the footer's summary_start) and
    /// checks that each record lies inside it and passes [`record_fits`].
    fn summary_fits(&mut self) -> bool {
        let walk = |file: &mut SharedFile| -> std::io::Result<bool> {
            let len = file.len()?;
            // Footer: opcode, length, summary_start, summary_offset_start,
            // summary_crc (29 bytes), then the magic.
            if len < 8 + 29 {
                return Ok(true); // too short for a footer: the reader says so
            }
            let mut foot = [0u8; 29];
            file.seek(SeekFrom::Start(len - 8 - 29))?;
            file.read_exact(&mut foot)?;
            if foot[0] != 0x02 {
                return Ok(true);
            }
            let start = u64::from_le_bytes(foot[9..17].try_into().unwrap());
            let end = len - 8 - 29;
            if start == 0 {
                return Ok(true);
            }
            if start > end || end - start > 256 << 20 {
                return Ok(false);
            }
            let mut buf = vec![0u8; (end - start) as usize];
            file.seek(SeekFrom::Start(start))?;
            file.read_exact(&mut buf)?;
            let mut at = 0usize;
            while at < buf.len() {
                let Some(head) = buf.get(at..at + 9) else {
                    return Ok(false);
                };
                let n = u64::from_le_bytes(head[1..9].try_into().unwrap());
                let Some(body) = usize::try_from(n)
                    .ok()
                    .and_then(|n| buf.get(at + 9..(at + 9).checked_add(n)?))
                else {
                    return Ok(false);
                };
                if !record_fits(head[0], body) {
                    return Ok(false);
                }
                at += 9 + body.len();
            }
            Ok(true)
        };
        let ok = walk(&mut self.file).unwrap_or(false);
        let _ = self.file.seek(SeekFrom::Start(0));
        ok
    }

    fn read_summary(&mut self) -> mcap::McapResult<Option<mcap::Summary>> {
        let mut reader = SummaryReader::new_with_options(
            mcap::sans_io::summary_reader::SummaryReaderOptions::default()
                .with_record_length_limit(record_limit(self.file_len)),
        );
        while let Some(event) = reader.next_event() {
            match event? {
                SummaryReadEvent::ReadRequest(n) => {
                    let got = self.file.read(reader.insert(n))?;
                    reader.notify_read(got);
                }
                SummaryReadEvent::SeekRequest(to) => {
                    let pos = self.file.seek(to)?;
                    reader.notify_seeked(pos);
                }
            }
        }
        Ok(reader.finish())
    }

    /// Starts the indexed path, or says why the summary's chunk index
    /// cannot be used (the linear path then reads the file).
    fn start_indexed(&mut self, summary: mcap::Summary) -> Result<(), String> {
        let options = mcap::sans_io::indexed_reader::IndexedReaderOptions {
            record_length_limit: Some(record_limit(self.file_len)),
            ..Default::default()
        };
        let reader = IndexedReader::new_with_options(&summary, options)
            .map_err(|e| format!("chunk index unusable: {e}"))?;
        for idx in &summary.metadata_indexes {
            if idx.name != SESSION_METADATA {
                continue;
            }
            match self.read_metadata(idx.offset, idx.length) {
                Ok(m) => self.metadata = m,
                Err(e) => self.problems.add(ProblemKind::Metadata, None, None, e),
            }
        }
        for ch in summary.channels.values() {
            let (schema, enc, data) = match &ch.schema {
                Some(s) => (s.name.clone(), s.encoding.clone(), s.data.to_vec()),
                None => (String::new(), String::new(), Vec::new()),
            };
            self.add_channel(ch.id, &ch.topic, &ch.message_encoding, &schema, &enc, &data);
            if let Some(stats) = self.channels.get_mut(&ch.id) {
                stats.offered_qos = ch.metadata.get(OFFERED_QOS).cloned();
            }
        }
        self.read_path = ReadPath::Indexed;
        self.source = Source::Indexed(Box::new(reader));
        Ok(())
    }

    /// The linear path's first pass: every record of the data section in
    /// file order, taking schemas, channels and metadata, and each
    /// message's log time; then the second pass is set up from the start.
    fn start_linear(&mut self, reason: String) -> std::io::Result<()> {
        self.file.seek(SeekFrom::Start(0))?;
        let mut reader = linear_reader(self.file_len);
        let mut schemas: HashMap<u16, (String, String, Vec<u8>)> = HashMap::new();
        let mut channels = Vec::new();
        let mut metadata = None;
        let mut bad = Vec::new();
        // Each message's log time, in file order.
        let mut log_times = Vec::new();
        let mut feed = Feed::new(&self.file, self.file_len)?;
        let stopped = pump(&mut reader, &mut feed, |opcode, data| {
            let parsed = if record_fits(opcode, data) {
                mcap::parse_record(opcode, data).map_err(|e| e.to_string())
            } else {
                Err("a length inside it runs past the record".into())
            };
            match parsed {
                Err(e) => bad.push(format!("record opcode {opcode:#x}: {e}")),
                Ok(McapRecord::Schema { header, data }) => {
                    schemas.insert(header.id, (header.name, header.encoding, data.to_vec()));
                }
                Ok(McapRecord::Channel(ch)) => {
                    let schema = schemas.get(&ch.schema_id).cloned().unwrap_or_default();
                    let qos = ch.metadata.get(OFFERED_QOS).cloned();
                    channels.push((ch.id, ch.topic, ch.message_encoding, schema, qos));
                }
                Ok(McapRecord::Metadata(m)) if m.name == SESSION_METADATA => {
                    metadata = Some(m.metadata)
                }
                Ok(McapRecord::Message { header, .. }) => log_times.push(header.log_time),
                Ok(_) => {}
            }
            ControlFlow::Continue(())
        });
        for detail in bad {
            self.problems
                .add(ProblemKind::Truncated, None, None, detail);
        }
        if let Err(e) = stopped {
            self.problems.add(ProblemKind::Truncated, None, None, e);
        }
        for (id, topic, enc, (schema, schema_enc, text), qos) in channels {
            if !self.channels.contains_key(&id) {
                self.add_channel(id, &topic, &enc, &schema, &schema_enc, &text);
                if let Some(stats) = self.channels.get_mut(&id) {
                    stats.offered_qos = qos;
                }
            }
        }
        if let Some(m) = metadata {
            self.metadata = m;
        }
        let found = log_times.len();
        if let Some(stated) = self.stated_messages.filter(|&n| n != found as u64) {
            self.problems.add(
                ProblemKind::Incomplete,
                None,
                None,
                format!("the statistics count {stated} messages, the data section holds {found}"),
            );
        }
        let rank = log_time_ranks(&log_times);
        self.file.seek(SeekFrom::Start(0))?;
        self.read_path = ReadPath::Linear { reason };
        self.source = Source::Linear(Box::new(LinearScan {
            reader: linear_reader(self.file_len),
            feed: Feed::new(&self.file, self.file_len)?,
            rank,
            messages: found,
            taken: 0,
            next_out: 0,
            pending: BTreeMap::new(),
        }));
        Ok(())
    }

    fn read_metadata(
        &mut self,
        offset: u64,
        length: u64,
    ) -> Result<BTreeMap<String, String>, String> {
        let mut buf = vec![0u8; length.min(self.file_len) as usize];
        self.file
            .seek(SeekFrom::Start(offset))
            .and_then(|_| self.file.read_exact(&mut buf))
            .map_err(|e| format!("metadata at offset {offset}: {e}"))?;
        if buf.len() < 9 {
            return Err(format!("metadata record at offset {offset} is too short"));
        }
        if !record_fits(buf[0], &buf[9..]) {
            return Err(format!(
                "metadata at offset {offset}: a length inside it runs past the record"
            ));
        }
        match mcap::parse_record(buf[0], &buf[9..]) {
            Ok(McapRecord::Metadata(m)) => Ok(m.metadata),
            Ok(_) => Err(format!("record at offset {offset} is not metadata")),
            Err(e) => Err(format!("metadata at offset {offset}: {e}")),
        }
    }

    fn add_channel(
        &mut self,
        id: u16,
        topic: &str,
        msg_enc: &str,
        schema: &str,
        schema_enc: &str,
        data: &[u8],
    ) {
        let kind = Topic::parse(topic);
        let mut stats = ChannelStats {
            topic: topic.to_string(),
            schema: schema.to_string(),
            messages: 0,
            kind: Some(kind),
            offered_qos: None,
        };
        if let Some(expected) = kind.schema() {
            let refuse = |problems: &mut Problems, k, d: String| {
                problems.add(k, Some(topic), None, d);
            };
            if msg_enc != "cdr" || schema_enc != "ros2msg" {
                refuse(
                    &mut self.problems,
                    ProblemKind::Encoding,
                    format!("message encoding `{msg_enc}`, schema encoding `{schema_enc}`: expected `cdr` and `ros2msg`; channel skipped"),
                );
                stats.kind = None;
            } else if msgdef::normalize(schema, "") != msgdef::normalize(expected, "") {
                refuse(
                    &mut self.problems,
                    ProblemKind::Schema,
                    format!("schema `{schema}`, expected `{expected}`; channel skipped"),
                );
                stats.kind = None;
            } else {
                let text = String::from_utf8_lossy(data);
                if let Err(e) = msgdef::check_compatible(schema, &text) {
                    refuse(
                        &mut self.problems,
                        ProblemKind::Schema,
                        format!(
                            "schema `{schema}` does not parse as expected: {e}; channel skipped"
                        ),
                    );
                    stats.kind = None;
                }
            }
        }
        self.channels.insert(id, stats);
    }

    /// The cameras whose calibration (camera_info and /tf_static) has been
    /// read so far.
    pub fn cameras(&self) -> BTreeMap<u8, Camera> {
        self.cameras
            .iter()
            .filter_map(|(&id, s)| {
                Some((
                    id,
                    Camera {
                        id,
                        intrinsics: s.intrinsics?,
                        rotation: s.pose?.0,
                        center: s.pose?.1,
                    },
                ))
            })
            .collect()
    }

    /// The next good message in log-time order, or `None` at the end.
    #[allow(clippy::should_implement_trait)]
    pub fn next(&mut self) -> Option<Record> {
        loop {
            let header = self.next_raw()?;
            let buf = std::mem::take(&mut self.msg_buf);
            let out = self.handle(&header, &buf);
            self.msg_buf = buf;
            if let Some(r) = out {
                self.check_gap(&r);
                return Some(r);
            }
        }
    }

    fn check_gap(&mut self, r: &Record) {
        if let Some(last) = self.last_log_time {
            let gap = r.log_time.saturating_sub(last);
            if gap > MAX_GAP_NS {
                let topic = r.topic();
                self.problems.add(
                    ProblemKind::TimeGap,
                    Some(&topic),
                    Some(r.log_time),
                    format!(
                        "{:.1} s after the message before it (more than an hour: a clock that jumped); a replay closes the gap",
                        ballrig_timing::time::secs(gap as i64)
                    ),
                );
            }
        }
        self.last_log_time = Some(r.log_time);
    }

    /// Reads the next raw message into `msg_buf`.
    fn next_raw(&mut self) -> Option<MessageHeader> {
        loop {
            match &mut self.source {
                Source::Done => return None,
                Source::Indexed(reader) => match reader.next_event() {
                    None => {
                        self.source = Source::Done;
                        let read = self.raw_messages;
                        if let Some(stated) = self.stated_messages.filter(|&n| n != read) {
                            self.problems.add(
                                ProblemKind::Incomplete,
                                None,
                                None,
                                format!("the statistics count {stated} messages, the chunks the summary indexes hold {read}"),
                            );
                        }
                        return None;
                    }
                    Some(Ok(IndexedReadEvent::Message { header, data })) => {
                        self.msg_buf.clear();
                        self.msg_buf.extend_from_slice(data);
                        self.raw_messages += 1;
                        return Some(header);
                    }
                    Some(Ok(IndexedReadEvent::ReadChunkRequest { offset, length })) => {
                        // A damaged index can claim any length: no chunk is
                        // longer than the file (found by fuzzing).
                        let file_len = self.file_len;
                        let res = if offset.saturating_add(length as u64) > file_len {
                            Err(format!("it would end past the file's {file_len} bytes"))
                        } else {
                            self.chunk_buf.resize(length, 0);
                            self.file
                                .seek(SeekFrom::Start(offset))
                                .and_then(|_| self.file.read_exact(&mut self.chunk_buf))
                                .map_err(|e| e.to_string())
                        };
                        let res = res.and_then(|_| {
                            reader
                                .insert_chunk_record_data(offset, &self.chunk_buf)
                                .map_err(|e| e.to_string())
                        });
                        if let Err(e) = res {
                            self.problems.add(
                                ProblemKind::Truncated,
                                None,
                                None,
                                format!("chunk at offset {offset} ({length} bytes) unreadable: {e}; rest of the file skipped"),
                            );
                            self.source = Source::Done;
                        }
                    }
                    Some(Err(e)) => {
                        self.problems.add(
                            ProblemKind::Truncated,
                            None,
                            None,
                            format!("reading chunks: {e}; rest of the file skipped"),
                        );
                        self.source = Source::Done;
                    }
                },
                Source::Linear(_) => return self.next_linear(),
            }
        }
    }

    /// The linear path's second pass: the next message in log-time order.
    fn next_linear(&mut self) -> Option<MessageHeader> {
        let Source::Linear(scan) = &mut self.source else {
            return None;
        };
        loop {
            if let Some(entry) = scan.pending.first_entry() {
                if *entry.key() == scan.next_out {
                    let (header, data) = entry.remove();
                    scan.next_out += 1;
                    self.msg_buf = data;
                    self.raw_messages += 1;
                    return Some(header);
                }
            }
            if scan.taken >= scan.messages {
                // Only if the file changed under the reader: what waits
                // goes out in order.
                match scan.pending.first_key_value() {
                    Some((&k, _)) => {
                        scan.next_out = k;
                        continue;
                    }
                    None => {
                        self.source = Source::Done;
                        return None;
                    }
                }
            }
            let mut got = None;
            let msg_buf = &mut self.msg_buf;
            // An error that stops this pass was reported by the first.
            pump(&mut scan.reader, &mut scan.feed, |opcode, data| {
                if opcode != 0x05 || !record_fits(opcode, data) {
                    return ControlFlow::Continue(());
                }
                let Ok(McapRecord::Message { header, data }) = mcap::parse_record(opcode, data)
                else {
                    return ControlFlow::Continue(());
                };
                msg_buf.clear();
                msg_buf.extend_from_slice(&data);
                got = Some(header);
                ControlFlow::Break(())
            })
            .ok();
            let Some(header) = got else {
                // The file ended (the first pass said why): deliver what waits.
                scan.messages = scan.taken;
                continue;
            };
            let i = scan.taken;
            scan.taken += 1;
            match &scan.rank {
                Some(rank) if rank[i] != scan.next_out => {
                    let data = std::mem::take(&mut self.msg_buf);
                    scan.pending.insert(rank[i], (header, data));
                }
                _ => {
                    scan.next_out += 1;
                    self.raw_messages += 1;
                    return Some(header);
                }
            }
        }
    }

    fn handle(&mut self, h: &MessageHeader, data: &[u8]) -> Option<Record> {
        let Some(stats) = self.channels.get_mut(&h.channel_id) else {
            self.problems.add(
                ProblemKind::Incomplete,
                None,
                Some(h.log_time),
                format!(
                    "message on channel id {}, which the file does not define where this reader looks (the summary, or the data section before it): skipped",
                    h.channel_id
                ),
            );
            return None;
        };
        stats.messages += 1;
        let kind = stats.kind?;
        let topic = stats.topic.clone();
        let t = h.log_time;
        let decode_err = |problems: &mut Problems, e: super::cdr::CdrError| {
            problems.add(
                ProblemKind::Decode,
                Some(&topic),
                Some(t),
                format!("message does not decode: {e}"),
            );
            None
        };
        let payload = match kind {
            Topic::Other => return None,
            Topic::Ball(camera) => {
                let det = match BallDetection::from_cdr(data) {
                    Ok(d) => d,
                    Err(e) => return decode_err(&mut self.problems, e),
                };
                if !(det.u.is_finite() && det.v.is_finite()) {
                    self.problems.add(
                        ProblemKind::NonFinite,
                        Some(&topic),
                        Some(t),
                        format!(
                            "detection frame {} has pixel ({}, {})",
                            det.frame, det.u, det.v
                        ),
                    );
                    return None;
                }
                let calibrated = self
                    .cameras
                    .get(&camera)
                    .is_some_and(|c| c.intrinsics.is_some() && c.pose.is_some());
                if !calibrated {
                    self.problems.add(
                        ProblemKind::NoCalibration,
                        Some(&topic),
                        Some(t),
                        format!("camera_{camera} has no calibration (camera_info and /tf_static) before this detection"),
                    );
                    return None;
                }
                Payload::Detection { camera, det }
            }
            Topic::CameraInfo(camera) => {
                let info = match CameraInfo::from_cdr(data) {
                    Ok(d) => d,
                    Err(e) => return decode_err(&mut self.problems, e),
                };
                match intrinsics_from(&info) {
                    Ok(k) => self.cameras.entry(camera).or_default().intrinsics = Some(k),
                    Err(e) => {
                        self.problems
                            .add(ProblemKind::BadCalibration, Some(&topic), Some(t), e);
                        return None;
                    }
                }
                Payload::CameraInfo {
                    camera,
                    info: Box::new(info),
                }
            }
            Topic::TfStatic => {
                let tf = match TfMessage::from_cdr(data) {
                    Ok(d) => d,
                    Err(e) => return decode_err(&mut self.problems, e),
                };
                for tr in &tf.transforms {
                    let Some(cam) = camera_index(&tr.child_frame_id) else {
                        continue;
                    };
                    if tr.header.frame_id != "world" {
                        self.problems.add(
                            ProblemKind::BadCalibration,
                            Some(&topic),
                            Some(t),
                            format!(
                                "transform to {} is from `{}`, expected `world`",
                                tr.child_frame_id, tr.header.frame_id
                            ),
                        );
                        continue;
                    }
                    match pose_from(tr) {
                        Ok(p) => self.cameras.entry(cam).or_default().pose = Some(p),
                        Err(e) => self.problems.add(
                            ProblemKind::BadCalibration,
                            Some(&topic),
                            Some(t),
                            format!("{}: {e}", tr.child_frame_id),
                        ),
                    }
                }
                Payload::Tf(tf)
            }
            Topic::Pose => match PoseKeypoints::from_cdr(data) {
                Ok(p) => Payload::Pose(p),
                Err(e) => return decode_err(&mut self.problems, e),
            },
            Topic::Shots => match ShotEvent::from_cdr(data) {
                Ok(p) => Payload::Shot(p),
                Err(e) => return decode_err(&mut self.problems, e),
            },
            Topic::TruthBall => match BallStateMsg::from_cdr(data) {
                Ok(p) => Payload::TruthBall(p),
                Err(e) => return decode_err(&mut self.problems, e),
            },
            Topic::TruthBounce => match BallBounce::from_cdr(data) {
                Ok(p) => Payload::TruthBounce(p),
                Err(e) => return decode_err(&mut self.problems, e),
            },
            Topic::TruthSpin => match SpinLabel::from_cdr(data) {
                Ok(p) => Payload::TruthSpin(p),
                Err(e) => return decode_err(&mut self.problems, e),
            },
        };
        let stamp = match &payload {
            Payload::Detection { det, .. } => Some(det.header.stamp_ns),
            Payload::Pose(p) => Some(p.header.stamp_ns),
            Payload::Shot(s) => Some(s.header.stamp_ns),
            _ => None,
        };
        if let Some(stamp) = stamp {
            let off = i128::from(stamp) - i128::from(t);
            if off.unsigned_abs() > u128::from(MAX_GAP_NS) {
                self.problems.add(
                    ProblemKind::BadStamp,
                    Some(&topic),
                    Some(t),
                    format!("stamp {stamp} ns is more than an hour from the log time; skipped"),
                );
                return None;
            }
        }
        Some(Record {
            log_time: h.log_time,
            publish_time: h.publish_time,
            payload,
        })
    }
}

/// Why the summary is not enough for the indexed path, or `None` when it
/// is: the chunk index must list the chunks, the channels must be repeated
/// with their schemas, and where there are statistics they must agree with
/// what the summary lists (a summary that leaves out chunks, channels or
/// metadata would read as less than the file holds).
fn indexed_lacks(summary: &mcap::Summary) -> Option<String> {
    if summary.chunk_indexes.is_empty() {
        return Some("the summary has no chunk index".into());
    }
    if summary.channels.is_empty() {
        return Some("the summary repeats no channels".into());
    }
    let session_indexed = summary
        .metadata_indexes
        .iter()
        .any(|m| m.name == SESSION_METADATA);
    match &summary.stats {
        None if !session_indexed => {
            Some("no statistics, and no metadata index for `ballrig.session`".into())
        }
        None => None,
        Some(st) => {
            let listed = [
                (
                    "chunks",
                    st.chunk_count as usize,
                    summary.chunk_indexes.len(),
                ),
                (
                    "channels",
                    st.channel_count as usize,
                    summary.channels.len(),
                ),
                (
                    "metadata records",
                    st.metadata_count as usize,
                    summary.metadata_indexes.len(),
                ),
            ];
            listed
                .iter()
                .find(|(_, stated, indexed)| stated != indexed)
                .map(|(what, stated, indexed)| {
                    format!("the statistics count {stated} {what}, the summary lists {indexed}")
                })
        }
    }
}

/// Each message's place in log-time order (ties in file order), by its
/// place in file order; `None` when the file is already in that order.
fn log_time_ranks(log_times: &[u64]) -> Option<Vec<u32>> {
    if log_times.windows(2).all(|w| w[0] <= w[1]) {
        return None;
    }
    let mut order: Vec<u32> = (0..log_times.len() as u32).collect();
    order.sort_by_key(|&i| (log_times[i as usize], i));
    let mut rank = vec![0u32; log_times.len()];
    for (r, &i) in order.iter().enumerate() {
        rank[i as usize] = r as u32;
    }
    Some(rank)
}

fn linear_reader(file_len: u64) -> LinearReader {
    LinearReader::new_with_options(
        mcap::sans_io::linear_reader::LinearReaderOptions::default()
            .with_record_length_limit(record_limit(file_len)),
    )
}

/// The file from its start, buffered (an unchunked file is one small read
/// per record otherwise), with the position kept here.
struct Feed {
    file: std::io::BufReader<SharedFile>,
    pos: u64,
    len: u64,
}

impl Feed {
    fn new(file: &SharedFile, len: u64) -> std::io::Result<Feed> {
        let file = SharedFile {
            file: file.file.clone(),
            pos: 0,
        };
        Ok(Feed {
            file: std::io::BufReader::with_capacity(1 << 16, file),
            pos: 0,
            len,
        })
    }
}

/// Feeds `reader` from `feed` and hands each record to `f` until `f`
/// breaks or the records end. The error that stopped the scan, if any,
/// names the byte it stopped near.
fn pump(
    reader: &mut LinearReader,
    feed: &mut Feed,
    mut f: impl FnMut(u8, &[u8]) -> ControlFlow<()>,
) -> Result<(), String> {
    while let Some(event) = reader.next_event() {
        match event {
            Err(e) => {
                let pos = feed.pos;
                return Err(format!(
                    "record-by-record scan stopped near byte {pos}: {e}"
                ));
            }
            Ok(LinearReadEvent::ReadRequest(n)) => {
                // A damaged record can claim any length: never ask for
                // more than the file has left (found by fuzzing: a
                // 5.8e18-byte request). Reading 0 ends the scan; a read
                // that fails stops it with where (not as if at the end).
                let left = feed.len.saturating_sub(feed.pos).min(n as u64) as usize;
                let got = loop {
                    match feed.file.read(reader.insert(left)) {
                        Ok(got) => break got,
                        Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                        Err(e) => {
                            return Err(format!("a read failed at byte {}: {e}", feed.pos));
                        }
                    }
                };
                feed.pos += got as u64;
                reader.notify_read(got);
            }
            Ok(LinearReadEvent::Record { data, opcode }) => {
                if f(opcode, data).is_break() {
                    return Ok(());
                }
            }
        }
    }
    Ok(())
}

fn read_header(file: &mut impl Read) -> Result<(String, String), String> {
    let mut head = [0u8; 17];
    file.read_exact(&mut head)
        .map_err(|e| format!("cannot read the magic and header: {e}"))?;
    if &head[..8] != MAGIC {
        return Err("bad magic".into());
    }
    if head[8] != 0x01 {
        return Err(format!(
            "first record has opcode {:#x}, expected the header (0x01)",
            head[8]
        ));
    }
    let len = u64::from_le_bytes(head[9..17].try_into().unwrap());
    if len > 1 << 20 {
        return Err(format!("header record of {len} bytes"));
    }
    let mut body = vec![0u8; len as usize];
    file.read_exact(&mut body)
        .map_err(|e| format!("header record cut short: {e}"))?;
    if !record_fits(0x01, &body) {
        return Err("header record: a length inside it runs past the record".into());
    }
    match mcap::parse_record(0x01, &body) {
        Ok(McapRecord::Header(h)) => Ok((h.profile, h.library)),
        Ok(_) => Err("first record is not a header".into()),
        Err(e) => Err(format!("header record: {e}")),
    }
}

#[cfg(test)]
mod fits_tests {
    use super::record_fits;

    fn string(s: &[u8]) -> Vec<u8> {
        let mut v = (s.len() as u32).to_le_bytes().to_vec();
        v.extend_from_slice(s);
        v
    }

    #[test]
    fn a_string_longer_than_its_record_is_refused() {
        let mut meta = string(b"ballrig.session");
        let mut map = string(b"k");
        map.extend(string(b"v"));
        meta.extend((map.len() as u32).to_le_bytes());
        meta.extend(&map);
        assert!(record_fits(0x0C, &meta));
        let mut bad = meta.clone();
        bad[0..4].copy_from_slice(&0xE220_0000u32.to_le_bytes());
        assert!(!record_fits(0x0C, &bad));
        let mut cut = meta.clone();
        cut.truncate(meta.len() - 1);
        assert!(!record_fits(0x0C, &cut));
        // Opcodes without strings are not looked into.
        assert!(record_fits(0x05, &[1, 2, 3]));
    }
}

#[cfg(test)]
mod fits_index_tests {
    use super::record_fits;

    #[test]
    fn chunk_index_and_statistics_are_checked_too() {
        // ChunkIndex: 4 x u64, empty offsets map, u64, "zstd", 2 x u64.
        let mut ci = vec![0u8; 32];
        ci.extend(0u32.to_le_bytes());
        ci.extend([0u8; 8]);
        ci.extend(4u32.to_le_bytes());
        ci.extend(b"zstd");
        ci.extend([0u8; 16]);
        assert!(record_fits(0x08, &ci));
        let mut bad = ci.clone();
        bad[44..48].copy_from_slice(&0x8E8A_0000u32.to_le_bytes());
        assert!(!record_fits(0x08, &bad));
        // Statistics: 42 bytes of counts and times, an empty map.
        let mut st = vec![0u8; 42];
        st.extend(0u32.to_le_bytes());
        assert!(record_fits(0x0B, &st));
        st[42] = 9;
        assert!(!record_fits(0x0B, &st));
    }
}

#[cfg(test)]
mod scan_tests {
    use super::*;

    /// A read that fails (here: a directory, whose read() is EISDIR) stops
    /// the record-by-record scan with the offset and the error, not as if
    /// the file had ended there.
    #[test]
    fn a_failed_read_in_the_scan_is_an_error_naming_the_offset() {
        let dir = std::fs::File::open(std::env::temp_dir()).unwrap();
        let shared = SharedFile {
            file: Arc::new(dir),
            pos: 0,
        };
        let mut feed = Feed::new(&shared, 1 << 20).unwrap();
        let mut reader = linear_reader(1 << 20);
        let got = pump(&mut reader, &mut feed, |_, _| ControlFlow::Continue(()));
        let e = got.unwrap_err();
        assert!(e.starts_with("a read failed at byte 0: "), "{e}");
        assert!(e.contains("directory"), "{e}");
    }
}
