//! The linear path, for a file without a usable summary: a first pass
//! for channels, schemas and log times, then messages in log-time order.

use super::guard::{record_fits, record_limit};
use super::problems::ProblemKind;
use super::reader::{ReadPath, SessionReader, SharedFile, Source, OFFERED_QOS};
use super::writer::SESSION_METADATA;
use mcap::records::{MessageHeader, Record as McapRecord};
use mcap::sans_io::linear_reader::{LinearReadEvent, LinearReader};
use std::collections::{BTreeMap, HashMap};
use std::io::{Read, Seek, SeekFrom};
use std::ops::ControlFlow;

/// The second pass of the linear path: the data section again, messages
/// delivered in log-time order (ties in file order, as the indexed reader
/// orders them). The first pass, at open, took the channels, schemas and
/// metadata and each message's log time, so the order is known before the
/// first message is delivered; out-of-order messages wait in `pending`,
/// which stays empty for a file written in log-time order.
pub(super) struct LinearScan {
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

impl SessionReader {
    /// The linear path's first pass: every record of the data section in
    /// file order, taking schemas, channels and metadata, and each
    /// message's log time; then the second pass is set up from the start.
    pub(super) fn start_linear(&mut self, reason: String) -> std::io::Result<()> {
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

    /// The linear path's second pass: the next message in log-time order.
    pub(super) fn next_linear(&mut self) -> Option<MessageHeader> {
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
}

/// Each message's place in log-time order (ties in file order), by its
/// place in file order; `None` when the file is already in that order.
pub(super) fn log_time_ranks(log_times: &[u64]) -> Option<Vec<u32>> {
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

pub(super) fn linear_reader(file_len: u64) -> LinearReader {
    LinearReader::new_with_options(
        mcap::sans_io::linear_reader::LinearReaderOptions::default()
            .with_record_length_limit(record_limit(file_len)),
    )
}

/// The file from its start, buffered (an unchunked file is one small read
/// per record otherwise), with the position kept here.
pub(super) struct Feed {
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
pub(super) fn pump(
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

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Arc;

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
