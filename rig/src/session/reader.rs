//! Streams a session in log-time order, validating as it goes.
//!
//! With a summary, mcap's indexed reader yields messages in log-time order
//! across channels, holding only the chunks in play (so a session larger than
//! memory streams). Without one (a truncated file) it falls back to a linear
//! scan in file order and reports the truncation. Malformed messages are
//! counted in [`Problems`] and skipped; the rest of the session still reads.

pub use super::guard::{record_fits, record_limit};
use super::msgdef;
use super::msgs::*;
use super::problems::{ProblemKind, Problems};
use super::recalibration::Recalibration;
use super::scan::LinearScan;
pub use super::topic::Topic;
use super::writer::SESSION_METADATA;
use ballrig_estimator::camera::{Camera, Intrinsics};
use ballrig_estimator::physics::Vec3;
use mcap::records::{MessageHeader, Record as McapRecord};
use mcap::sans_io::indexed_reader::{IndexedReadEvent, IndexedReader};
use mcap::sans_io::summary_reader::{SummaryReadEvent, SummaryReader};
use nalgebra::UnitQuaternion;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::{Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// The channel metadata key rosbag2 keeps a topic's QoS under.
pub(super) const OFFERED_QOS: &str = "offered_qos_profiles";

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
pub(super) struct CameraSlot {
    pub(super) intrinsics: Option<Intrinsics>,
    pub(super) pose: Option<(UnitQuaternion<f64>, Vec3)>,
}

pub(super) enum Source {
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

/// A session file, opened once: every pass over it (the truth, the
/// schedule, a hindsight replay) reads it through its own [`SessionReader`]
/// without opening it again.
#[derive(Clone)]
pub struct SessionFile {
    path: PathBuf,
    file: Arc<File>,
    /// Read as if recalibrated (`calibrate`'s rounds), if set.
    recalibration: Option<Arc<Recalibration>>,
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
            recalibration: None,
        })
    }

    /// Every reader of this file reads it through `r`: its metadata, its
    /// cameras and every record as the file `r` would write reads.
    pub fn recalibrated(mut self, r: Option<Arc<Recalibration>>) -> Self {
        self.recalibration = r;
        self
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// A reader from the start of the file.
    pub fn reader(&self) -> Result<SessionReader, OpenError> {
        let mut r = SessionReader::from_file(&self.path, &self.file)?;
        if let Some(re) = &self.recalibration {
            re.apply_metadata(&mut r.metadata);
            r.recalibration = Some(re.clone());
        }
        Ok(r)
    }
}

/// The shared file with a position of its own (positional reads), so
/// readers of one open file never move each other.
pub(super) struct SharedFile {
    pub(super) file: Arc<File>,
    pub(super) pos: u64,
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
    pub(super) path: PathBuf,
    pub(super) file: SharedFile,
    pub(super) source: Source,
    pub profile: String,
    pub library: String,
    pub metadata: BTreeMap<String, String>,
    pub channels: BTreeMap<u16, ChannelStats>,
    pub(super) cameras: BTreeMap<u8, CameraSlot>,
    pub problems: Problems,
    pub(super) chunk_buf: Vec<u8>,
    pub(super) msg_buf: Vec<u8>,
    /// The file's length when opened: no read may go past it.
    pub(super) file_len: u64,
    pub(super) read_path: ReadPath,
    /// Messages taken from the file (good or bad, on any channel).
    pub(super) raw_messages: u64,
    /// The message count the summary's statistics give, if it has them.
    pub(super) stated_messages: Option<u64>,
    /// Log time of the last message delivered.
    pub(super) last_log_time: Option<u64>,
    /// Applied to every record as decoded, before its cameras are taken.
    pub(super) recalibration: Option<Arc<Recalibration>>,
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
    #[error("{path}: no camera has a calibration (camera_info and /tf_static): nothing to replay")]
    NoCalibration { path: String },
}

pub(super) const MAGIC: &[u8] = b"\x89MCAP0\r\n";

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
            recalibration: None,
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

    pub(super) fn add_channel(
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
