//! A tracker under test outside the rig (`ballrig replay --dut HOST:PORT`):
//! the real-time replay sends it the session's datagrams from one socket
//! and listens on that socket for its predictions (docs/protocol.md). The
//! rig scores it from outside, on its own clock: each detection is scored
//! with the prediction in force at its deadline (its send plus the budget),
//! the newest valid one the tracker had sent by then about a detection no
//! later than it of the same shot, so a slow tracker's stale predictions
//! cost it accuracy, as on court. The same scorer as the rig's own trackers
//! turns those into landing error by stage.

use super::realtime::{send_udp, Measured, RealtimeOptions, Setup};
use super::{results, Consumers, Prepared, ReplayOptions};
use crate::datagram::{DatagramError, Hello, Prediction, HELLO_MAGIC};
use crate::drive::{Answer, Consumer, Delivery, Event, Fate, Kind, Processed};
use crate::results::{DutBlock, Mode, Results};
use ballrig_estimator::tracker::{Estimate, Outcome};
use ballrig_timing::time::{secs, MonoTime};
use std::collections::{BTreeMap, HashMap, HashSet};
use std::net::{SocketAddr, UdpSocket};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::atomic::Ordering;
use std::sync::OnceLock;
use std::time::Duration;

/// The tracker under test and, optionally, how to start it.
#[derive(Clone, Debug)]
pub struct DutOptions {
    pub addr: SocketAddr,
    /// A shell command that starts the tracker (`sh -c`); the rig waits for
    /// a line on its standard output (or its hello) before the replay.
    pub cmd: Option<String>,
    /// The folder it starts in (default: the rig's). It finds the `ballrig`
    /// binary that runs it in `$BALLRIG`.
    pub cwd: Option<PathBuf>,
    /// Where its standard error is kept.
    pub stderr: Option<PathBuf>,
    /// How long to wait for it to say it is ready.
    pub ready_timeout: Duration,
    /// How long it has after SIGTERM before SIGKILL.
    pub grace: Duration,
    /// After the last send the rig listens until every detection sent has
    /// been answered, or nothing has arrived for `quiet`, or `linger` has
    /// passed: a tracker that fell behind on a loaded machine is heard out,
    /// a silent one costs `quiet`.
    pub quiet: Duration,
    pub linger: Duration,
    /// Over ROS 2 instead of the UDP contract (`addr` is then unused).
    pub ros2: Option<crate::ros2::Ros2Options>,
}

impl DutOptions {
    pub fn new(addr: SocketAddr) -> Self {
        Self {
            addr,
            cmd: None,
            cwd: None,
            stderr: None,
            ready_timeout: Duration::from_secs(30),
            grace: Duration::from_secs(2),
            quiet: Duration::from_millis(500),
            linger: Duration::from_secs(10),
            ros2: None,
        }
    }
}

/// The rig's receive buffer for answers, bytes (the kernel caps it at
/// net.core.rmem_max: 4 MiB here, some 5,000 answers).
const RECV_BUFFER: usize = 4 << 20;

/// What arrived on the rig's socket, when.
pub(super) enum Heard {
    Prediction(Prediction),
    Hello(Hello),
    /// What could not be read, by kind of damage.
    Malformed(String),
    /// An answer naming no detection the rig sent (over ROS 2, where the
    /// header, not a sequence number, names it).
    Unknown,
}

/// A started tracker. Dropped without `stop` (a run that failed after
/// starting it), it is stopped all the same: nothing the rig started
/// outlives the rig's run.
struct Started {
    child: Child,
    ready: bool,
    stopped: bool,
    /// The thread keeping its standard error: bytes kept, bytes dropped.
    stderr: Option<std::thread::JoinHandle<(u64, u64)>>,
}

/// What a tracker's standard error may take on disk: beyond it, the rest
/// is read, counted and dropped, so a tracker that floods it (3.3 GB in 5 s
/// was seen) cannot fill the disk.
pub const STDERR_CAP_BYTES: u64 = 16 << 20;

/// Copies `from` into `to` up to `cap` bytes, then counts the rest; at the
/// end says in the file how much was dropped. (kept, dropped).
fn keep_capped(mut from: impl std::io::Read, mut to: std::fs::File, cap: u64) -> (u64, u64) {
    use std::io::Write;
    let (mut kept, mut dropped) = (0u64, 0u64);
    let mut buf = [0u8; 64 * 1024];
    while let Ok(n) = from.read(&mut buf) {
        if n == 0 {
            break;
        }
        let room = cap.saturating_sub(kept).min(n as u64) as usize;
        if room > 0 && to.write_all(&buf[..room]).is_ok() {
            kept += room as u64;
        }
        dropped += (n - room) as u64;
    }
    if dropped > 0 {
        let _ = writeln!(
            to,
            "\n[ballrig: standard error capped at {cap} bytes; {dropped} more bytes were dropped]"
        );
    }
    (kept, dropped)
}

impl Drop for Started {
    fn drop(&mut self) {
        if !self.stopped {
            stop(self, Duration::from_millis(500));
        }
    }
}

/// Starts the command, its standard error into `stderr`, and waits for its
/// first line of standard output (the rest is drained and dropped).
fn start(dut: &DutOptions, cmd: &str) -> anyhow::Result<Started> {
    let (stderr, timeout) = (dut.stderr.as_ref(), dut.ready_timeout);
    let log = match stderr {
        Some(p) => {
            Some(std::fs::File::create(p).map_err(|e| anyhow::anyhow!("{}: {e}", p.display()))?)
        }
        None => None,
    };
    let err = if log.is_some() {
        Stdio::piped()
    } else {
        Stdio::null()
    };
    use std::os::unix::process::CommandExt;
    // Its own process group: the stop reaches whatever the shell started.
    let mut command = Command::new("sh");
    if let Some(dir) = &dut.cwd {
        command.current_dir(dir);
    }
    if let Ok(exe) = std::env::current_exe() {
        command.env("BALLRIG", exe);
    }
    let mut child = command
        .args(["-c", cmd])
        .process_group(0)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(err)
        .spawn()
        .map_err(|e| anyhow::anyhow!("--dut-cmd {cmd:?}: {e}"))?;
    let kept = match (log, child.stderr.take()) {
        (Some(file), Some(pipe)) => Some(std::thread::spawn(move || {
            keep_capped(pipe, file, STDERR_CAP_BYTES)
        })),
        _ => None,
    };
    let out = child.stdout.take().expect("piped");
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        use std::io::BufRead;
        let mut lines = std::io::BufReader::new(out).lines();
        if lines.next().is_some_and(|l| l.is_ok()) {
            tx.send(()).ok();
        }
        // Keep reading so the tracker never blocks on a full pipe.
        for _ in lines {}
    });
    // Ready when it says so; a tracker that exits first is a failed start
    // (its process group stopped, the flag named), not a run against no
    // one; one that says nothing in `timeout` runs, noted as not ready.
    let until = std::time::Instant::now() + timeout;
    let ready = loop {
        match rx.recv_timeout(Duration::from_millis(20)) {
            Ok(()) => break true,
            Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => {
                std::thread::sleep(Duration::from_millis(20))
            }
            Err(std::sync::mpsc::RecvTimeoutError::Timeout) => {}
        }
        if let Ok(Some(status)) = child.try_wait() {
            // SAFETY: kill(2) on the group the child led: what its shell
            // started goes with it.
            unsafe { libc::kill(-(child.id() as i32), libc::SIGKILL) };
            if let Some(k) = kept {
                let _ = k.join();
            }
            let log = stderr
                .map(|p| format!("; its standard error is in {}", p.display()))
                .unwrap_or_default();
            anyhow::bail!(
                "--dut-cmd {cmd:?}: the tracker exited before it said it was ready ({status}){log}"
            );
        }
        if std::time::Instant::now() >= until {
            break false;
        }
    };
    Ok(Started {
        child,
        ready,
        stopped: false,
        stderr: kept,
    })
}

/// SIGTERM, then SIGKILL after `grace`; how it ended.
fn stop(s: &mut Started, grace: Duration) -> String {
    s.stopped = true;
    if let Ok(Some(st)) = s.child.try_wait() {
        // SAFETY: as below; what the shell left running goes with it.
        unsafe { libc::kill(-(s.child.id() as i32), libc::SIGKILL) };
        return format!("had exited before the end of the run: {st}");
    }
    let group = -(s.child.id() as i32);
    // SAFETY: kill(2) on the child's process group, which still exists (the
    // child, its leader, is not reaped).
    unsafe { libc::kill(group, libc::SIGTERM) };
    let until = std::time::Instant::now() + grace;
    while std::time::Instant::now() < until {
        if let Ok(Some(st)) = s.child.try_wait() {
            return format!("stopped by SIGTERM: {st}");
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    // SAFETY: as above.
    unsafe { libc::kill(group, libc::SIGKILL) };
    match s.child.wait() {
        Ok(st) => format!("killed (SIGKILL) after {} s: {st}", grace.as_secs_f64()),
        Err(e) => format!("could not be reaped: {e}"),
    }
}

/// Refuses an address that names no one tracker and, where the run starts
/// the tracker (`starts`), a port it could not own.
pub fn check_addr(addr: SocketAddr, starts: bool) -> anyhow::Result<()> {
    if let Some(why) = crate::udp::not_a_peer(addr) {
        anyhow::bail!("--dut {addr}: {why}");
    }
    if starts {
        own_the_port(addr)?;
    }
    Ok(())
}

/// Refuses a run whose tracker could not own its port: where `addr` is
/// this machine's and another process already holds it (another replay's
/// tracker, say), the tracker this run starts could not listen there, and
/// the run would score the other one.
fn own_the_port(addr: SocketAddr) -> anyhow::Result<()> {
    match UdpSocket::bind(addr) {
        Err(e) if e.kind() == std::io::ErrorKind::AddrInUse => anyhow::bail!(
            "--dut {addr}: the port is already held by another process; the tracker \
             --dut-cmd starts could not listen there and this run would score that \
             process instead"
        ),
        // Free (the probe closes as it drops), or not this machine's
        // address: the tracker is elsewhere.
        _ => Ok(()),
    }
}

/// When the listener has heard enough, keyed by what an answer names (a
/// sequence number over UDP, a header over ROS 2): until sending ends it
/// keeps the latest arrival naming each detection; then it listens until
/// every detection sent has been answered, the tracker fell quiet, or the
/// linger ran out.
pub(super) struct Hearing<K> {
    answered: HashMap<K, MonoTime>,
    unanswered: Option<HashSet<K>>,
    last: MonoTime,
}

impl<K: std::hash::Hash + Eq + Clone> Hearing<K> {
    pub fn new(now: MonoTime) -> Self {
        Self {
            answered: HashMap::new(),
            unanswered: None,
            last: now,
        }
    }

    /// Something arrived at `at`; an answer names `k`.
    pub fn heard(&mut self, k: Option<K>, at: MonoTime) {
        self.last = at;
        let Some(k) = k else { return };
        match self.unanswered.as_mut() {
            Some(left) => {
                left.remove(&k);
            }
            None => {
                self.answered.insert(k, at);
            }
        }
    }

    /// Whether to stop listening, given what was sent (once sending ended).
    pub fn done(
        &mut self,
        due: Option<&(HashMap<K, MonoTime>, MonoTime)>,
        now: MonoTime,
        dut: &DutOptions,
        stopped: bool,
    ) -> bool {
        let Some((sent, end)) = due else {
            return false;
        };
        // An answer that came before its detection was sent answers nothing.
        let answered = &self.answered;
        let left = self.unanswered.get_or_insert_with(|| {
            sent.iter()
                .filter(|(k, wire)| answered.get(*k).is_none_or(|a| a < *wire))
                .map(|(k, _)| k.clone())
                .collect()
        });
        let quiet = now - self.last.max(*end) >= dut.quiet.as_nanos() as i64;
        left.is_empty()
            || quiet
            || now - *end >= dut.linger.as_nanos() as i64
            || (stopped && now - *end >= dut.quiet.as_nanos() as i64)
    }
}

/// What one transport's exchange with the tracker gave.
pub(super) struct Exchange {
    pub sent: super::realtime::Replayed,
    pub heard: Vec<(MonoTime, Heard)>,
    pub kernel_drops: Option<u64>,
    /// When the last send went.
    pub ended_sending: MonoTime,
    pub ros2: Option<crate::results::Ros2Block>,
}

/// Replays `p` in real time to the tracker under test and scores it.
pub fn run(
    p: &Prepared,
    opts: &ReplayOptions,
    rt: &RealtimeOptions,
    dut: &DutOptions,
) -> anyhow::Result<(Results, Measured)> {
    if dut.ros2.is_none() {
        check_addr(dut.addr, dut.cmd.is_some())?;
    }
    let started = match &dut.cmd {
        Some(c) => Some(start(dut, c)?),
        None => None,
    };
    let ready = started.as_ref().map(|s| s.ready);
    let steal0 = ballrig_timing::pinning::steal_ms();
    let began = rt.clock.now();
    // Whatever fails from here on, `started` is stopped as it drops.
    let ex = match &dut.ros2 {
        None => exchange_udp(p, opts, rt, dut)?,
        Some(r) => super::ros2::exchange(p, opts, rt, dut, r)?,
    };
    let (sent, heard, kernel_drops) = (ex.sent, ex.heard, ex.kernel_drops);
    let listened_s = secs(rt.clock.now() - ex.ended_sending);
    let mut stderr_dropped = None;
    let ended = started.map(|mut s| {
        let how = stop(&mut s, dut.grace);
        // The group is gone: the pipe ends, and so does the copy.
        // (A process that left the group may hold it open: then the copy is
        // left to end with the rig, and what it dropped is not known.)
        if let Some(t) = s.stderr.take() {
            let until = std::time::Instant::now() + Duration::from_secs(1);
            while !t.is_finished() && std::time::Instant::now() < until {
                std::thread::sleep(Duration::from_millis(5));
            }
            if t.is_finished() {
                stderr_dropped = t.join().ok().map(|(_, dropped)| dropped);
            }
        }
        how
    });
    let mut block = DutBlock {
        addr: match &dut.ros2 {
            None => dut.addr.to_string(),
            Some(r) => format!("ros2 domain {}", r.domain),
        },
        ros2: ex.ros2,
        command: dut.cmd.clone(),
        ready,
        ended,
        stderr: dut
            .stderr
            .as_ref()
            .filter(|_| dut.cmd.is_some())
            .map(|p| p.display().to_string()),
        kernel_drops,
        listened_s: Some(listened_s),
        stderr_dropped_bytes: stderr_dropped,
        ..Default::default()
    };
    let events = score(p, &sent.sent, &heard, rt.budget, rt.rate, &mut block);
    let mut run = Consumers::new(p, rt.budget);
    // Its answer counts from each detection's deadline, as it is scored.
    run.scorer.in_force =
        crate::scoring::InForce::AfterSend((rt.budget.ns() as f64 * rt.rate) as i64);
    for e in &events {
        run.on_event(e);
    }
    let mut r = results(opts, &run, Mode::Realtime, &sent.schedule, p);
    r.detections.received = block.detections_sent;
    r.detections.used = block.detections_sent - block.never_answered;
    // Its compute is its own: only the answers' times are the rig's.
    let end_to_end = &run.timing.end_to_end;
    r.latency_us.end_to_end = end_to_end.percentiles().map(Into::into);
    r.latency_us.pacing_error = sent.pacing.percentiles().map(Into::into);
    for (name, h) in [("end_to_end", end_to_end), ("pacing_error", &sent.pacing)] {
        if let Some(c) = crate::results::cdf(h) {
            r.latency_cdf_us.insert(name.into(), c);
        }
    }
    r.deadline_misses = run.timing.deadline_misses;
    r.steal_ms = steal0
        .zip(ballrig_timing::pinning::steal_ms())
        .map(|(a, b)| b - a);
    r.complete = !rt.stop.load(Ordering::Relaxed);
    r.speed_x = rt.rate;
    r.wall_s = secs(rt.clock.now() - began);
    // The tracker's own residuals are not the rig's to see.
    r.camera_residuals_px.clear();
    r.suspect_cameras.clear();
    r.dut = Some(block);
    // Its model is its own.
    r.ball = None;
    let m = Measured {
        pacing: sent.pacing,
        cores_given: (sent.core, None),
        interrupted: rt.stop.load(Ordering::Relaxed),
        fifo: sent.fifo,
        ..Measured::default()
    };
    Ok((r, m))
}

/// The UDP contract: datagrams from one socket, predictions back to it.
fn exchange_udp(
    p: &Prepared,
    opts: &ReplayOptions,
    rt: &RealtimeOptions,
    dut: &DutOptions,
) -> anyhow::Result<Exchange> {
    let named = |e: std::io::Error| anyhow::anyhow!("--dut {}: {e}", dut.addr);
    let socket = UdpSocket::bind(crate::udp::local_for(dut.addr)).map_err(named)?;
    socket
        .set_read_timeout(Some(Duration::from_millis(2)))
        .map_err(named)?;
    // What queues while the listener is descheduled (a flooding tracker
    // sends twenty answers a detection) is kept, and what still overflows
    // is read back from the kernel.
    crate::udp::set_recv_buffer(&socket, RECV_BUFFER);
    let schedule = super::schedule::Schedule::new(p.file.reader()?, p.truth.epoch_ns, opts.network);
    let setup = Setup::new(schedule, rt);
    let (timeline, cores) = (setup.timeline, setup.cores);
    // The detections sent and when the last went: set once sending ends,
    // from then on the listener decides when it has heard enough.
    let due: OnceLock<(HashMap<u64, MonoTime>, MonoTime)> = OnceLock::new();
    let (sent, heard) = std::thread::scope(|s| -> anyhow::Result<_> {
        let listener = s.spawn(|| {
            let mut heard = Vec::with_capacity(1 << 16);
            let mut buf = [0u8; 2048];
            let mut hearing = Hearing::new(rt.clock.now());
            loop {
                let stopped = rt.stop.load(Ordering::Relaxed);
                if hearing.done(due.get(), rt.clock.now(), dut, stopped) {
                    break;
                }
                let Ok(n) = socket.recv(&mut buf) else {
                    continue;
                };
                let at = rt.clock.now();
                let b = &buf[..n];
                let h = if b.get(..4) == Some(HELLO_MAGIC) {
                    Hello::decode(b).map(Heard::Hello)
                } else {
                    Prediction::decode(b).map(Heard::Prediction)
                };
                let seq = match &h {
                    Ok(Heard::Prediction(p)) => Some(p.seq),
                    _ => None,
                };
                hearing.heard(seq, at);
                heard.push((
                    at,
                    h.unwrap_or_else(|e: DatagramError| Heard::Malformed(e.name().into())),
                ));
            }
            heard
        });
        let r = send_udp(
            setup.reader,
            dut.addr,
            timeline,
            cores.0,
            rt,
            &setup.done_sending,
            Some(&socket),
        );
        let mut seqs = HashMap::new();
        if let Ok(r) = &r {
            for (d, wire) in &r.sent {
                seqs.entry(d.seq).or_insert(*wire);
            }
        }
        due.set((seqs, rt.clock.now())).ok();
        let heard = listener.join().expect("listener thread");
        Ok((r.map_err(named)?, heard))
    })?;
    Ok(Exchange {
        sent,
        heard,
        kernel_drops: crate::udp::kernel_drops(&socket),
        ended_sending: due.get().map_or(rt.clock.now(), |d| d.1),
        ros2: None,
    })
}

/// Counts what the tracker sent and finds, for each detection, the
/// prediction in force at its deadline: a detection event per detection
/// sent, with that estimate and when it was answered, then the end.
fn score(
    p: &Prepared,
    sent: &[(Delivery, MonoTime)],
    heard: &[(MonoTime, Heard)],
    budget: ballrig_timing::time::Budget,
    rate: f64,
    block: &mut DutBlock,
) -> Vec<Event> {
    // When a detection's datagram left the rig: its wire time plus the
    // injected delay, which the sender applies before sending.
    let left_rig =
        |(d, wire): &(Delivery, MonoTime)| *wire + ((d.arrival - d.send) as f64 / rate) as i64;
    // Each detection once, at its first copy sent.
    let mut index: HashMap<u64, usize> = HashMap::with_capacity(sent.len());
    let mut first: Vec<(Delivery, MonoTime)> = Vec::with_capacity(sent.len());
    for &(d, at) in sent {
        index.entry(d.seq).or_insert_with(|| {
            first.push((d, at));
            first.len() - 1
        });
    }
    block.detections_sent = first.len() as u64;
    let shot_of = |d: &Delivery| match d.kind {
        Kind::Detection { stamp, .. } => p.truth.shot_at(stamp).map(|s| s.id),
        _ => None,
    };
    // The predictions in force, in arrival order: each names a later
    // detection than the one before (a stale one does not replace it).
    let mut in_force: Vec<(MonoTime, usize, Option<Estimate>)> = Vec::new();
    let mut answered: Vec<Option<MonoTime>> = vec![None; first.len()];
    let mut malformed: BTreeMap<String, u64> = BTreeMap::new();
    for (at, h) in heard {
        match h {
            Heard::Hello(hello) => {
                block.name = Some(hello.name.clone());
                block.version = Some(hello.version.clone());
            }
            Heard::Malformed(kind) => *malformed.entry(kind.clone()).or_default() += 1,
            Heard::Unknown => block.unknown_seq += 1,
            Heard::Prediction(pr) => {
                let Some(&i) = index.get(&pr.seq) else {
                    block.unknown_seq += 1;
                    continue;
                };
                // An answer to a question not yet asked: counted, never
                // scored or timed.
                if *at < left_rig(&first[i]) {
                    block.acausal += 1;
                    continue;
                }
                block.predictions += 1;
                if block.first_prediction_s.is_none() {
                    let t0 = first.first().map_or(*at, |f| f.1);
                    block.first_prediction_s = Some(secs(*at - t0));
                }
                answered[i].get_or_insert(*at);
                if in_force.last().is_some_and(|l| l.1 >= i) {
                    block.stale += 1;
                    continue;
                }
                in_force.push((*at, i, pr.estimate()));
            }
        }
    }
    block.malformed = malformed;
    let mut events = Vec::with_capacity(first.len() + 1);
    for (i, (d, at)) in first.iter().enumerate() {
        // Timed from its send, like every statement (`drive::timing`).
        let answer = match answered[i] {
            Some(a) => Answer::After(a - *at),
            None => {
                block.never_answered += 1;
                Answer::Never
            }
        };
        let deadline = budget.deadline(*at);
        // Both arrival and the detection named grow along `in_force`: the
        // predictions that qualify are the shorter of two prefixes.
        let by_time = in_force.partition_point(|f| f.0 <= deadline);
        let by_index = in_force.partition_point(|f| f.1 <= i);
        let estimate = match by_time.min(by_index).checked_sub(1) {
            Some(k) if shot_of(&first[in_force[k].1].0) == shot_of(d) => in_force[k].2,
            _ => None,
        };
        events.push(Event::Detection(Processed {
            delivery: *d,
            fate: Fate::Fed(Outcome::Used),
            estimate,
            compute_ns: 0,
            answer,
        }));
    }
    events.push(Event::Finished {
        camera_residuals: Vec::new(),
        court: None,
    });
    events
}
