//! Runs the Python interop checks (tests/interop/*.py) against the real
//! Python packages: rosbags, mcap, and later gtsam and onnxruntime.
//!
//! The virtualenv is made once under target/interop-venv from
//! tests/interop/requirements.txt, the lock (every package pinned, with
//! its hashes) made from requirements.in, and remade when the lock
//! changes, so `cargo test` alone installs what the tests need, the same
//! every time.

use std::path::{Path, PathBuf};
use std::process::Command;

fn target_dir() -> PathBuf {
    // .../target/release/ballrig -> .../target
    let exe = PathBuf::from(env!("CARGO_BIN_EXE_ballrig"));
    exe.parent()
        .and_then(Path::parent)
        .expect("target dir")
        .to_path_buf()
}

fn venv(root: &Path) -> PathBuf {
    let reqs = root.join("tests/interop/requirements.txt");
    let wanted = std::fs::read_to_string(&reqs).expect("requirements.txt");
    let venv = target_dir().join("interop-venv");
    let stamp = venv.join("requirements.installed");
    if std::fs::read_to_string(&stamp).ok().as_deref() == Some(wanted.as_str()) {
        return venv;
    }
    let python = std::env::var("PYTHON").unwrap_or_else(|_| "python3".into());
    let ok = Command::new(&python)
        .args(["-m", "venv", "--clear"])
        .arg(&venv)
        .status()
        .map(|s| s.success())
        .unwrap_or(false);
    assert!(
        ok,
        "could not create a venv with {python} at {}",
        venv.display()
    );
    let pip = venv.join("bin/pip");
    let ok = Command::new(&pip)
        .args([
            "install",
            "--quiet",
            "--disable-pip-version-check",
            "--require-hashes",
            "-r",
        ])
        .arg(&reqs)
        .status()
        .map(|s| s.success())
        .unwrap_or(false);
    assert!(ok, "pip install -r {} failed", reqs.display());
    std::fs::write(&stamp, wanted).expect("stamp");
    venv
}

/// Runs pytest on tests/interop with `-m MARKS`; fails on any failure and
/// on any skip (a skipped check is not a pass: what it needs is either
/// here, or the check is an ignored test .ci/run lists as not run).
fn pytest(marks: &str) {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    let venv = venv(&root);
    let out = Command::new(venv.join("bin/python"))
        .args([
            "-m",
            "pytest",
            "-q",
            "-rs",
            // The slowest checks, in the log of every run.
            "--durations=10",
            // Two workers: the MCAP layout checks replay 224 rewritten
            // files, the two cores halve that.
            "-n",
            "2",
            "-p",
            "no:cacheprovider",
            "-m",
            marks,
            "tests/interop",
        ])
        .current_dir(&root)
        .env("BALLRIG_BIN", env!("CARGO_BIN_EXE_ballrig"))
        .output()
        .expect("pytest runs");
    let text = String::from_utf8_lossy(&out.stdout);
    println!("{text}{}", String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success(), "interop checks failed:\n{text}");
    let summary = Summary::of(&text).expect("pytest printed its summary line");
    assert!(summary.passed > 0, "no interop check ran: {summary:?}");
    assert_eq!(
        (summary.skipped, summary.failed, summary.errors),
        (0, 0, 0),
        "a skipped check is not a pass:\n{text}"
    );
}

/// pytest's closing counts ("12 passed, 1 skipped, 3 deselected in 4.5s").
#[derive(Debug, Default, PartialEq)]
struct Summary {
    passed: u64,
    failed: u64,
    skipped: u64,
    errors: u64,
}

impl Summary {
    fn of(text: &str) -> Option<Summary> {
        let line = text
            .lines()
            .rev()
            .map(|l| l.trim().trim_matches('=').trim())
            .find(|l| l.contains(" in ") && (l.contains("passed") || l.contains("failed")))?;
        let mut s = Summary::default();
        let counts = line.rsplit_once(" in ")?.0;
        for part in counts.split(", ") {
            let (n, what) = part.trim().split_once(' ')?;
            let n: u64 = n.parse().ok()?;
            match what {
                "passed" => s.passed += n,
                "failed" => s.failed += n,
                "skipped" | "xfailed" | "xpassed" => s.skipped += n,
                "error" | "errors" => s.errors += n,
                _ => {}
            }
        }
        Some(s)
    }
}

#[test]
fn python_interop_checks() {
    pytest("not shared");
}

#[test]
#[ignore = "needs ../shared/data (the real recordings) beside this clone; .ci/run runs it where present"]
fn python_interop_checks_on_the_shared_recordings() {
    pytest("shared");
}

#[test]
fn pytests_summary_is_read_skips_and_all() {
    let s = Summary::of("..s.\n1 skipped\n3 passed, 1 skipped, 2 deselected in 4.51s\n").unwrap();
    assert_eq!(
        s,
        Summary {
            passed: 3,
            skipped: 1,
            ..Default::default()
        }
    );
    let s = Summary::of("=== 1 failed, 2 passed, 1 error in 0.1s ===").unwrap();
    assert_eq!((s.failed, s.passed, s.errors), (1, 2, 1));
    assert_eq!(Summary::of("no tests ran in 0.01s"), None);
}
