//! A corpus (`ballrig corpus`): sessions crossed with runs, each cell a
//! deterministic fast replay (or, for a run with a tracker under test, a
//! real-time replay to it) whose results file is named after it, so
//! shards run anywhere (`--shard i/n`, a CI matrix, a Ray cluster:
//! `clients/python/ray_corpus.py`) and `report merge` puts them together.
//!
//! A cell is done when its results file and its key file (`CELL.key`) are
//! both there and the key matches: a hash of the session's bytes, the
//! run's options (the ball file's bytes too) and the ballrig binary's own
//! bytes. A rerun skips done cells, so a shard killed part-way and run
//! again does only what was left; the key is written after the results, so
//! a cell killed while writing is never taken for done.

use crate::ball::{Ball, BounceKind, CourtKind};
use crate::drive::{EstimatorKind, SpinPriorMode};
use crate::replay::dut::DutOptions;
use crate::replay::realtime::RealtimeOptions;
use crate::replay::{run_fast, ReplayOptions};
use crate::results::TruthChoice;
use serde::Deserialize;
use std::hash::Hasher;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CorpusFile {
    #[serde(rename = "sessions")]
    pub sessions: Vec<SessionSpec>,
    #[serde(rename = "run")]
    pub runs: Vec<RunSpec>,
    /// The file it was read from (errors name it).
    #[serde(skip)]
    pub source: PathBuf,
    /// A hash of its text: cells of one corpus carry it in their keys, so
    /// a merge can tell another corpus's results.
    #[serde(skip)]
    pub key: String,
}

/// Sessions by path, relative to the corpus file; `*` and `?` may stand in
/// the file name (not in folder names).
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SessionSpec {
    pub path: String,
    /// What to score against (`replay --truth`).
    #[serde(default)]
    pub truth: TruthChoice,
    /// What the report groups them by (e.g. `simulated`, `field`).
    #[serde(default = "default_kind")]
    pub kind: String,
}

fn default_kind() -> String {
    "session".into()
}

#[derive(Clone, Debug, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct RunSpec {
    pub name: String,
    #[serde(default = "fg")]
    pub estimator: EstimatorKind,
    #[serde(default = "none")]
    pub spin_prior: SpinPriorMode,
    #[serde(default = "default_bounce")]
    pub bounce: BounceKind,
    #[serde(default = "default_court")]
    pub court: CourtKind,
    /// A ball file, relative to the corpus file; the session's own ball,
    /// else the built-in one, by default.
    #[serde(default)]
    pub ball: Option<PathBuf>,
    /// A tracker under test (docs/protocol.md) in place of the rig's own:
    /// the command that starts it (`sh -c`, in the corpus file's folder,
    /// `$BALLRIG` the binary). Its cells are real-time replays to it,
    /// scored from outside, so not deterministic; `{session}` in it is the
    /// cell's session (shell-quoted) and `{port}`, without `dut`, a free
    /// UDP port on 127.0.0.1 the cell picks, so shards side by side on one
    /// machine never share a tracker. Its key holds the command, not the
    /// tracker's own files: a changed tracker needs its cells' `.key` files
    /// removed.
    #[serde(default)]
    pub dut_cmd: Option<String>,
    /// The address it listens on, where it is not `{port}` on this machine.
    #[serde(default)]
    pub dut: Option<std::net::SocketAddr>,
}

fn fg() -> EstimatorKind {
    EstimatorKind::Fg
}
fn none() -> SpinPriorMode {
    SpinPriorMode::None
}
fn default_bounce() -> BounceKind {
    crate::ball::DEFAULT_BOUNCE
}
fn default_court() -> CourtKind {
    crate::ball::DEFAULT_COURT
}

/// One session replayed by one run.
#[derive(Clone, Debug)]
pub struct Cell {
    /// `SESSION-STEM.RUN`: its results file is `NAME.json`.
    pub name: String,
    pub session: PathBuf,
    pub truth: TruthChoice,
    pub kind: String,
    pub run: RunSpec,
    /// The corpus file's key.
    pub corpus: String,
    /// The corpus file's folder (a tracker under test starts there).
    pub base: PathBuf,
}

#[derive(Debug, thiserror::Error)]
pub enum CorpusError {
    #[error("{path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("{path}: {message}")]
    Invalid { path: String, message: String },
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> CorpusError + '_ {
    move |source| CorpusError::Io {
        path: path.display().to_string(),
        source,
    }
}

/// `*` any run of characters, `?` one.
fn matches(pattern: &[char], name: &[char]) -> bool {
    match (pattern.first(), name.first()) {
        (None, None) => true,
        (Some('*'), _) => {
            matches(&pattern[1..], name) || (!name.is_empty() && matches(pattern, &name[1..]))
        }
        (Some('?'), Some(_)) => matches(&pattern[1..], &name[1..]),
        (Some(p), Some(n)) if p == n => matches(&pattern[1..], &name[1..]),
        _ => false,
    }
}

fn expand(base: &Path, pattern: &str) -> Result<Vec<PathBuf>, CorpusError> {
    let full = base.join(pattern);
    let name = full
        .file_name()
        .map(|n| n.to_string_lossy().to_string())
        .unwrap_or_default();
    if !name.contains(['*', '?']) {
        return Ok(vec![full]);
    }
    let dir = full.parent().unwrap_or(Path::new("."));
    let pat: Vec<char> = name.chars().collect();
    let mut out = Vec::new();
    for e in std::fs::read_dir(dir).map_err(io(dir))? {
        let p = e.map_err(io(dir))?.path();
        let n: Vec<char> = p
            .file_name()
            .map(|n| n.to_string_lossy().chars().collect())
            .unwrap_or_default();
        if p.is_file() && matches(&pat, &n) {
            out.push(p);
        }
    }
    out.sort();
    Ok(out)
}

impl CorpusFile {
    pub fn read(path: &Path) -> Result<Self, CorpusError> {
        let text = std::fs::read_to_string(path).map_err(io(path))?;
        let mut f: CorpusFile = toml::from_str(&text).map_err(|e| CorpusError::Invalid {
            path: path.display().to_string(),
            message: e.to_string(),
        })?;
        let invalid = |message: String| CorpusError::Invalid {
            path: path.display().to_string(),
            message,
        };
        let mut names = std::collections::BTreeSet::new();
        for r in &f.runs {
            if r.name.is_empty()
                || !r
                    .name
                    .chars()
                    .all(|c| c.is_alphanumeric() || "-_".contains(c))
            {
                return Err(invalid(format!(
                    "run name {:?}: letters, digits, - and _ only",
                    r.name
                )));
            }
            if !names.insert(&r.name) {
                return Err(invalid(format!("run name {:?} is given twice", r.name)));
            }
            match (&r.dut_cmd, r.dut) {
                (None, Some(_)) => {
                    return Err(invalid(format!(
                        "run {:?}: dut needs dut_cmd, the command that starts the tracker",
                        r.name
                    )))
                }
                (Some(c), None) if !c.contains("{port}") => {
                    return Err(invalid(format!(
                        "run {:?}: dut_cmd names no `{{port}}` and no dut address is given: \
                         where would the tracker listen?",
                        r.name
                    )))
                }
                _ => {}
            }
        }
        f.source = path.to_path_buf();
        let mut h = std::hash::DefaultHasher::new();
        h.write(text.as_bytes());
        f.key = format!("{:016x}", h.finish());
        Ok(f)
    }

    /// Every cell, sessions (sorted, each once) by runs, in a fixed order.
    pub fn cells(&self, base: &Path) -> Result<Vec<Cell>, CorpusError> {
        let mut cells = Vec::new();
        let mut seen = std::collections::BTreeMap::new();
        for s in &self.sessions {
            let found = expand(base, &s.path)?;
            if let [one] = &found[..] {
                if !one.is_file() {
                    return Err(CorpusError::Invalid {
                        path: self.source.display().to_string(),
                        message: format!(
                            "sessions path {:?}: no such session ({})",
                            s.path,
                            one.display()
                        ),
                    });
                }
            }
            if found.is_empty() {
                return Err(CorpusError::Invalid {
                    path: self.source.display().to_string(),
                    message: format!(
                        "sessions path {:?}: no session matches ({})",
                        s.path,
                        base.join(&s.path).display()
                    ),
                });
            }
            for session in found {
                let stem = session
                    .file_stem()
                    .map(|n| n.to_string_lossy().to_string())
                    .unwrap_or_default();
                if let Some(prev) = seen.insert(stem.clone(), session.clone()) {
                    if prev != session {
                        return Err(CorpusError::Invalid {
                            path: session.display().to_string(),
                            message: format!(
                                "two sessions named {stem} ({}): cells are named by the file's stem",
                                prev.display()
                            ),
                        });
                    }
                    continue;
                }
                for r in &self.runs {
                    let mut run = r.clone();
                    run.ball = r.ball.as_ref().map(|b| base.join(b));
                    cells.push(Cell {
                        name: format!("{stem}.{}", r.name),
                        session: session.clone(),
                        truth: s.truth,
                        kind: s.kind.clone(),
                        run,
                        corpus: self.key.clone(),
                        base: base.to_path_buf(),
                    });
                }
            }
        }
        Ok(cells)
    }
}

/// Cells `i` of `n` (1-based): every n-th from the (i-1)-th.
pub fn shard(cells: Vec<Cell>, shard: Option<(usize, usize)>) -> Vec<Cell> {
    match shard {
        None => cells,
        Some((i, n)) => cells
            .into_iter()
            .enumerate()
            .filter(|(k, _)| k % n == i - 1)
            .map(|(_, c)| c)
            .collect(),
    }
}

fn hash_file(h: &mut impl Hasher, path: &Path) -> Result<(), CorpusError> {
    use std::io::Read;
    let mut f = std::fs::File::open(path).map_err(io(path))?;
    let mut buf = vec![0u8; 1 << 20];
    loop {
        let n = f.read(&mut buf).map_err(io(path))?;
        if n == 0 {
            return Ok(());
        }
        h.write(&buf[..n]);
    }
}

/// The ballrig binary's bytes, hashed once per process.
fn binary_key() -> u64 {
    static KEY: std::sync::OnceLock<u64> = std::sync::OnceLock::new();
    *KEY.get_or_init(|| {
        let mut h = std::hash::DefaultHasher::new();
        match std::env::current_exe() {
            Ok(p) if hash_file(&mut h, &p).is_ok() => {}
            // No binary to read: no cell is ever taken for done.
            _ => h.write_u128(
                std::time::SystemTime::now()
                    .duration_since(std::time::UNIX_EPOCH)
                    .map_or(0, |d| d.as_nanos()),
            ),
        }
        h.finish()
    })
}

impl Cell {
    /// What the cell's results depend on: the session's bytes, the run,
    /// the truth, the ball file and the binary.
    pub fn key(&self) -> Result<String, CorpusError> {
        let mut h = std::hash::DefaultHasher::new();
        hash_file(&mut h, &self.session)?;
        h.write(
            serde_json::to_string(&(&self.run, self.truth))
                .unwrap_or_default()
                .as_bytes(),
        );
        if let Some(b) = &self.run.ball {
            hash_file(&mut h, b)?;
        }
        h.write_u64(binary_key());
        Ok(format!("{:016x}", h.finish()))
    }

    fn options(&self) -> anyhow::Result<ReplayOptions> {
        let metadata = crate::session::SessionReader::open(&self.session)?.metadata;
        let ball = match &self.run.ball {
            Some(p) => Ball::read(p)?,
            None => Ball::of_session(&self.session, &metadata)?.unwrap_or_else(Ball::built_in),
        };
        let mut opts = ReplayOptions {
            estimator: self.run.estimator,
            spin_prior: self.run.spin_prior,
            truth: self.truth,
            ..ReplayOptions::with_ball(&self.session, self.run.bounce, self.run.court)
        };
        opts.fg.model = ball.model(self.run.bounce, self.run.court, opts.fg.model);
        Ok(opts)
    }
}

impl Cell {
    /// A deterministic fast replay, or a real-time one to the run's tracker
    /// under test (its standard error in `dir/CELL.dut-stderr.log`).
    fn replay(
        &self,
        opts: &ReplayOptions,
        dir: &Path,
        stop: &Arc<AtomicBool>,
    ) -> anyhow::Result<crate::results::Results> {
        let Some(cmd) = &self.run.dut_cmd else {
            return run_fast(opts, |_| {});
        };
        let addr = match self.run.dut {
            Some(a) => a,
            None => free_port()?,
        };
        let cmd = cmd
            .replace("{port}", &addr.port().to_string())
            .replace("{session}", &shell_quoted(&self.session));
        let rt = RealtimeOptions {
            cores: Some((0, 1)),
            ..RealtimeOptions::new(stop.clone())
        };
        let dut = DutOptions {
            cmd: Some(cmd),
            cwd: (!self.base.as_os_str().is_empty()).then(|| self.base.clone()),
            stderr: Some(dir.join(format!("{}.dut-stderr.log", self.name))),
            ..DutOptions::new(addr)
        };
        let p = crate::replay::Prepared::new(opts, &rt.clock)?;
        Ok(crate::replay::dut::run(&p, opts, &rt, &dut)?.0)
    }
}

/// A UDP port on 127.0.0.1 free when asked (the kernel's pick; the tracker
/// binds it a moment later, and `dut::run` refuses to start if another
/// process took it first).
fn free_port() -> anyhow::Result<std::net::SocketAddr> {
    let probe = std::net::UdpSocket::bind(("127.0.0.1", 0))?;
    Ok(probe.local_addr()?)
}

/// `p` as one word for `sh -c`.
fn shell_quoted(p: &Path) -> String {
    format!("'{}'", p.display().to_string().replace('\'', "'\\''"))
}

/// A done cell's key file (`CELL.key`): the cell's own key, the binary's
/// and the corpus file's.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct CellKey {
    pub cell: String,
    pub binary: String,
    pub corpus: String,
    /// The session's kind and the run's name, for the report's grouping.
    pub kind: String,
    pub run: String,
}

impl CellKey {
    pub fn render(&self) -> String {
        format!(
            "cell {}\nbinary {}\ncorpus {}\nkind {}\nrun {}\n",
            self.cell, self.binary, self.corpus, self.kind, self.run
        )
    }

    pub fn parse(path: &Path, text: &str) -> Result<Self, CorpusError> {
        let field = |name: &str| {
            text.lines()
                .find_map(|l| l.strip_prefix(name)?.strip_prefix(' '))
                .map(|v| v.trim().to_string())
                .ok_or_else(|| CorpusError::Invalid {
                    path: path.display().to_string(),
                    message: format!("not a cell key: no `{name}` line"),
                })
        };
        Ok(Self {
            cell: field("cell")?,
            binary: field("binary")?,
            corpus: field("corpus")?,
            kind: field("kind")?,
            run: field("run")?,
        })
    }
}

/// The ballrig binary's key, as cell keys carry it.
pub fn binary() -> String {
    format!("{:016x}", binary_key())
}

/// What a corpus run did with each cell.
#[derive(Debug, PartialEq, Eq)]
pub enum Outcome {
    Replayed,
    /// Its results and key were there and the key matched.
    AlreadyDone,
    Failed(String),
}

/// Runs `cells` into `dir`, skipping the done ones; `on_cell` hears each.
pub fn run(
    cells: &[Cell],
    dir: &Path,
    stop: &Arc<AtomicBool>,
    mut on_cell: impl FnMut(&Cell, &Outcome),
) -> Result<Vec<Outcome>, CorpusError> {
    std::fs::create_dir_all(dir).map_err(io(dir))?;
    let mut out = Vec::with_capacity(cells.len());
    for c in cells {
        if stop.load(Ordering::Relaxed) {
            break;
        }
        let results = dir.join(format!("{}.json", c.name));
        let key_path = dir.join(format!("{}.key", c.name));
        let outcome = match c.key() {
            Err(e) => Outcome::Failed(e.to_string()),
            Ok(key) => {
                let want = CellKey {
                    cell: key,
                    binary: binary(),
                    corpus: c.corpus.clone(),
                    kind: c.kind.replace(['\n', '\r'], " "),
                    run: c.run.name.clone(),
                };
                let had = std::fs::read_to_string(&key_path)
                    .ok()
                    .and_then(|t| CellKey::parse(&key_path, &t).ok());
                let done = results.is_file() && had.as_ref().is_some_and(|k| k.cell == want.cell);
                if done {
                    // The same inputs and binary: only the corpus file
                    // around it changed (a run added), so it is this one's.
                    if had.as_ref() != Some(&want) {
                        std::fs::write(&key_path, want.render()).map_err(io(&key_path))?;
                    }
                    Outcome::AlreadyDone
                } else {
                    let _ = std::fs::remove_file(&key_path);
                    let r = c
                        .options()
                        .and_then(|o| c.replay(&o, dir, stop))
                        .and_then(|r| Ok(r.write(&results).map(|()| r)?))
                        .and_then(|r| match r.complete {
                            true => Ok(()),
                            // Written for what it holds, never taken for done.
                            false => anyhow::bail!(
                                "the run did not finish ({})",
                                r.incomplete.as_deref().unwrap_or("stopped")
                            ),
                        });
                    match r {
                        Ok(()) => {
                            std::fs::write(&key_path, want.render()).map_err(io(&key_path))?;
                            Outcome::Replayed
                        }
                        Err(e) => Outcome::Failed(format!("{e:#}")),
                    }
                }
            }
        };
        on_cell(c, &outcome);
        out.push(outcome);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::matches;

    fn m(p: &str, n: &str) -> bool {
        matches(
            &p.chars().collect::<Vec<_>>(),
            &n.chars().collect::<Vec<_>>(),
        )
    }

    #[test]
    fn a_pattern_matches_names_as_a_shell_would() {
        assert!(m("*.mcap", "s1.mcap"));
        assert!(m("s?.mcap", "s1.mcap"));
        assert!(!m("s?.mcap", "s10.mcap"));
        assert!(m("s*", "s"));
        assert!(!m("*.mcap", "s1.mcap.partial"));
        assert!(m("a*b*c", "aXbYc"));
    }
}
