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

#[test]
fn python_interop_checks() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    let venv = venv(&root);
    let out = Command::new(venv.join("bin/python"))
        .args([
            "-m",
            "pytest",
            "-q",
            // Two workers: the MCAP layout checks replay 224 rewritten
            // files, the two cores halve that.
            "-n",
            "2",
            "-p",
            "no:cacheprovider",
            "tests/interop",
        ])
        .current_dir(&root)
        .env("BALLRIG_BIN", env!("CARGO_BIN_EXE_ballrig"))
        .output()
        .expect("pytest runs");
    let text = String::from_utf8_lossy(&out.stdout);
    println!("{text}{}", String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success(), "interop checks failed:\n{text}");
}
