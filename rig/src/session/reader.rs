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
use std::path::{Path, PathBuf};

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
}

#[derive(Default, Clone, Copy)]
struct CameraSlot {
    intrinsics: Option<Intrinsics>,
    pose: Option<(UnitQuaternion<f64>, Vec3)>,
}

enum Source {
    Indexed {
        reader: Box<IndexedReader>,
        summary: Box<mcap::Summary>,
    },
    Linear {
        reader: Box<LinearReader>,
        schemas: HashMap<u16, (String, String, Vec<u8>)>,
    },
    Done,
}

/// Opens and streams one session.
pub struct SessionReader {
    path: PathBuf,
    file: File,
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
}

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

/// The largest record (or decompressed chunk) the reader accepts: a
/// damaged length field must not make it allocate what it claims (found
/// by fuzzing). ballrig writes 512 KiB chunks; other writers' are a few MiB.
const RECORD_LIMIT: usize = 64 << 20;

impl SessionReader {
    pub fn open(path: &Path) -> Result<Self, OpenError> {
        let name = path.display().to_string();
        let io = |source| OpenError::Io {
            path: name.clone(),
            source,
        };
        let mut file = File::open(path).map_err(io)?;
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
        let file_len = file.metadata().map(|m| m.len()).unwrap_or(0);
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
        };
        // A summary whose records do not hold together is not trusted: the
        // file is then read in file order, record by record.
        let summary = if me.summary_fits() {
            me.read_summary()
        } else {
            Ok(None)
        };
        match summary {
            Ok(Some(summary)) => me.start_indexed(summary),
            Ok(None) | Err(_) => {
                let len = me.file_len;
                me.problems.add(
                    ProblemKind::Truncated,
                    None,
                    None,
                    format!("no readable summary or footer in {len} bytes: the file is truncated or was not closed; reading what is there in file order"),
                );
                me.file.seek(SeekFrom::Start(0)).map_err(io)?;
                me.source = Source::Linear {
                    reader: Box::new(LinearReader::new_with_options(
                        mcap::sans_io::linear_reader::LinearReaderOptions::default()
                            .with_record_length_limit(RECORD_LIMIT),
                    )),
                    schemas: HashMap::new(),
                };
            }
        }
        Ok(me)
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Walks the summary section (from the footer's summary_start) and
    /// checks that each record lies inside it and passes [`record_fits`].
    fn summary_fits(&mut self) -> bool {
        let walk = |file: &mut File| -> std::io::Result<bool> {
            let len = file.metadata()?.len();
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
                .with_record_length_limit(RECORD_LIMIT),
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

    fn start_indexed(&mut self, summary: mcap::Summary) {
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
        }
        let options = mcap::sans_io::indexed_reader::IndexedReaderOptions {
            record_length_limit: Some(RECORD_LIMIT),
            ..Default::default()
        };
        match IndexedReader::new_with_options(&summary, options) {
            Ok(reader) => {
                self.source = Source::Indexed {
                    reader: Box::new(reader),
                    summary: Box::new(summary),
                }
            }
            Err(e) => {
                self.problems.add(
                    ProblemKind::Truncated,
                    None,
                    None,
                    format!("chunk index unusable: {e}"),
                );
                self.source = Source::Done;
            }
        }
    }

    fn read_metadata(
        &mut self,
        offset: u64,
        length: u64,
    ) -> Result<BTreeMap<String, String>, String> {
        let mut buf = vec![0u8; length.min(1 << 24) as usize];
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
                return Some(r);
            }
        }
    }

    /// Reads the next raw message into `msg_buf`.
    fn next_raw(&mut self) -> Option<MessageHeader> {
        loop {
            match &mut self.source {
                Source::Done => return None,
                Source::Indexed { reader, .. } => match reader.next_event() {
                    None => {
                        self.source = Source::Done;
                        return None;
                    }
                    Some(Ok(IndexedReadEvent::Message { header, data })) => {
                        self.msg_buf.clear();
                        self.msg_buf.extend_from_slice(data);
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
                Source::Linear { .. } => return self.next_linear(),
            }
        }
    }

    fn next_linear(&mut self) -> Option<MessageHeader> {
        loop {
            let Source::Linear { reader, schemas } = &mut self.source else {
                return None;
            };
            let event = match reader.next_event() {
                None => {
                    self.source = Source::Done;
                    return None;
                }
                Some(Err(e)) => {
                    let pos = self.file.stream_position().unwrap_or(0);
                    self.problems.add(
                        ProblemKind::Truncated,
                        None,
                        None,
                        format!("file order scan stopped near byte {pos}: {e}"),
                    );
                    self.source = Source::Done;
                    return None;
                }
                Some(Ok(ev)) => ev,
            };
            match event {
                LinearReadEvent::ReadRequest(n) => {
                    // A damaged record can claim any length: never ask for
                    // more than the file has left (found by fuzzing: a
                    // 5.8e18-byte request). Reading 0 ends the scan.
                    let pos = self.file.stream_position().unwrap_or(0);
                    let left = self.file_len.saturating_sub(pos).min(n as u64) as usize;
                    let got = self.file.read(reader.insert(left)).unwrap_or_default();
                    reader.notify_read(got);
                }
                LinearReadEvent::Record { data, opcode } => {
                    let parsed = if record_fits(opcode, data) {
                        mcap::parse_record(opcode, data).map_err(|e| e.to_string())
                    } else {
                        Err("a length inside it runs past the record".into())
                    };
                    let rec = match parsed {
                        Ok(r) => r,
                        Err(e) => {
                            self.problems.add(
                                ProblemKind::Truncated,
                                None,
                                None,
                                format!("record opcode {opcode:#x}: {e}"),
                            );
                            continue;
                        }
                    };
                    match rec {
                        McapRecord::Schema { header, data } => {
                            schemas
                                .insert(header.id, (header.name, header.encoding, data.to_vec()));
                        }
                        McapRecord::Channel(ch) => {
                            let (name, enc, text) =
                                schemas.get(&ch.schema_id).cloned().unwrap_or_default();
                            if !self.channels.contains_key(&ch.id) {
                                self.add_channel(
                                    ch.id,
                                    &ch.topic,
                                    &ch.message_encoding,
                                    &name,
                                    &enc,
                                    &text,
                                );
                            }
                        }
                        McapRecord::Metadata(m) if m.name == SESSION_METADATA => {
                            self.metadata = m.metadata
                        }
                        McapRecord::Message { header, data } => {
                            self.msg_buf.clear();
                            self.msg_buf.extend_from_slice(&data);
                            return Some(header);
                        }
                        _ => {}
                    }
                }
            }
        }
    }

    fn handle(&mut self, h: &MessageHeader, data: &[u8]) -> Option<Record> {
        let stats = self.channels.get_mut(&h.channel_id)?;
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
        Some(Record {
            log_time: h.log_time,
            publish_time: h.publish_time,
            payload,
        })
    }

    /// Message count from the file's statistics, when it has a summary.
    pub fn message_count(&self) -> Option<u64> {
        match &self.source {
            Source::Indexed { summary, .. } => summary.stats.as_ref().map(|s| s.message_count),
            _ => None,
        }
    }
}

fn read_header(file: &mut File) -> Result<(String, String), String> {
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
