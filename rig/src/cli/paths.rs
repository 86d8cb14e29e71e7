//! Output paths checked before a command does any work: an output is a new
//! file or a regular one, never one of the command's inputs (also through a
//! symlink or a hard link: files are compared by device and inode), never
//! another output, and its folder exists. A bad path is refused naming the
//! option and the path (exit 2), before anything is read or written.

use anyhow::{bail, Result};
use std::os::unix::fs::{FileTypeExt, MetadataExt};
use std::path::Path;

/// What an output option writes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kind {
    File,
    /// A folder the command fills (made if new).
    Dir,
}

/// One command's inputs and outputs, by option name.
#[derive(Default)]
pub struct Paths<'a> {
    inputs: Vec<(&'a str, &'a Path)>,
    outputs: Vec<(&'a str, &'a Path, Kind)>,
}

fn what(m: &std::fs::Metadata) -> &'static str {
    let t = m.file_type();
    if t.is_dir() {
        "a directory"
    } else if t.is_char_device() {
        "a character device"
    } else if t.is_block_device() {
        "a block device"
    } else if t.is_fifo() {
        "a FIFO"
    } else if t.is_socket() {
        "a socket"
    } else {
        "not a regular file"
    }
}

impl<'a> Paths<'a> {
    pub fn new() -> Self {
        Self::default()
    }

    pub fn input(mut self, option: &'a str, path: &'a Path) -> Self {
        self.inputs.push((option, path));
        self
    }

    pub fn inputs(mut self, option: &'a str, paths: &'a [std::path::PathBuf]) -> Self {
        for p in paths {
            self.inputs.push((option, p));
        }
        self
    }

    pub fn output(mut self, option: &'a str, path: Option<&'a Path>) -> Self {
        if let Some(p) = path.filter(|p| p.as_os_str() != "-") {
            self.outputs.push((option, p, Kind::File));
        }
        self
    }

    pub fn output_dir(mut self, option: &'a str, path: Option<&'a Path>) -> Self {
        if let Some(p) = path {
            self.outputs.push((option, p, Kind::Dir));
        }
        self
    }

    /// Refuses the first bad output, naming it.
    pub fn check(&self) -> Result<()> {
        let id = |p: &Path| std::fs::metadata(p).ok().map(|m| (m.dev(), m.ino()));
        for (i, &(opt, out, kind)) in self.outputs.iter().enumerate() {
            let shown = out.display();
            match (std::fs::metadata(out), kind) {
                (Ok(m), Kind::File) if !m.is_file() => bail!(
                    "{opt} {shown}: {}; an output is a regular file or a new one",
                    what(&m)
                ),
                (Ok(m), Kind::Dir) if !m.is_dir() => {
                    bail!("{opt} {shown}: exists and is not a directory")
                }
                (Ok(_), _) => {}
                (Err(_), _) => {
                    let parent = out
                        .parent()
                        .filter(|p| !p.as_os_str().is_empty())
                        .unwrap_or(Path::new("."));
                    if !parent.is_dir() {
                        bail!(
                            "{opt} {shown}: the folder {} does not exist",
                            parent.display()
                        );
                    }
                    // A dangling symlink would be replaced, its target made:
                    // refuse what cannot be told apart from a mistake.
                    if std::fs::symlink_metadata(out).is_ok() {
                        bail!("{opt} {shown}: a symlink to nothing");
                    }
                }
            }
            let Some(out_id) = id(out) else { continue };
            for &(in_opt, input) in &self.inputs {
                if id(input) == Some(out_id) {
                    bail!(
                        "{opt} {shown} is the input {in_opt} {} (the same file): refusing to overwrite it",
                        input.display()
                    );
                }
            }
            for &(other, p, _) in &self.outputs[..i] {
                if id(p) == Some(out_id) {
                    bail!(
                        "{opt} {shown} and {other} {} are the same file",
                        p.display()
                    );
                }
            }
        }
        // One file given twice for one option (`fit-ball S ./S`, a hard
        // link, a symlink) would be counted twice: refused, named.
        for (i, &(opt, input)) in self.inputs.iter().enumerate() {
            let Some(in_id) = id(input) else { continue };
            for &(other, p) in &self.inputs[..i] {
                if other == opt && id(p) == Some(in_id) {
                    bail!(
                        "{opt} {} and {} are the same file: give each once",
                        p.display(),
                        input.display()
                    );
                }
            }
        }
        // New outputs have no inode yet: two options naming one new path.
        for (i, &(opt, out, _)) in self.outputs.iter().enumerate() {
            for &(other, p, _) in &self.outputs[..i] {
                if p == out {
                    bail!("{opt} and {other} both name {}", out.display());
                }
            }
        }
        Ok(())
    }
}

/// An input session must be a regular file: opening a FIFO would block
/// until a writer comes, a directory is no session.
pub fn regular_input(option: &str, path: &Path) -> Result<()> {
    match std::fs::metadata(path) {
        Ok(m) if !m.is_file() => bail!(
            "{option} {}: {}, not a session file",
            path.display(),
            what(&m)
        ),
        _ => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmp(name: &str) -> std::path::PathBuf {
        let d = std::env::temp_dir().join(format!("ballrig-paths-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        d.join(name)
    }

    #[test]
    fn an_output_that_is_the_input_by_any_name_is_refused() {
        let input = tmp("in.mcap");
        std::fs::write(&input, b"x").unwrap();
        let link = tmp("link.mcap");
        let hard = tmp("hard.mcap");
        let _ = std::fs::remove_file(&link);
        let _ = std::fs::remove_file(&hard);
        std::os::unix::fs::symlink(&input, &link).unwrap();
        std::fs::hard_link(&input, &hard).unwrap();
        let dotted = input.parent().unwrap().join(".").join("in.mcap");
        for out in [&input, &link, &hard, &dotted] {
            let e = Paths::new()
                .input("SESSION", &input)
                .output("--out", Some(out))
                .check()
                .unwrap_err()
                .to_string();
            assert!(e.contains("is the input SESSION"), "{e}");
        }
        let fresh = tmp("fresh.json");
        let _ = std::fs::remove_file(&fresh);
        Paths::new()
            .input("SESSION", &input)
            .output("--json", Some(&fresh))
            .check()
            .unwrap();
        let e = Paths::new()
            .output("--json", Some(&fresh))
            .output("--trace", Some(&fresh))
            .check()
            .unwrap_err()
            .to_string();
        assert!(e.contains("both name"), "{e}");
    }

    #[test]
    fn devices_fifos_directories_and_missing_folders_are_refused() {
        let dir = tmp("");
        let fifo = tmp("fifo");
        let _ = std::fs::remove_file(&fifo);
        let c = std::ffi::CString::new(fifo.to_str().unwrap()).unwrap();
        // SAFETY: a path we own, a valid C string.
        assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0);
        for (out, says) in [
            (Path::new("/dev/full"), "a character device"),
            (dir.as_path(), "a directory"),
            (fifo.as_path(), "a FIFO"),
            (Path::new("/nonexistent-dir/x.json"), "does not exist"),
        ] {
            let e = Paths::new()
                .output("--out", Some(out))
                .check()
                .unwrap_err()
                .to_string();
            assert!(e.contains(says), "{out:?}: {e}");
        }
        assert!(regular_input("SESSION", &fifo)
            .unwrap_err()
            .to_string()
            .contains("a FIFO"));
        let file = tmp("plain");
        std::fs::write(&file, b"x").unwrap();
        let e = Paths::new()
            .output_dir("--out", Some(&file))
            .check()
            .unwrap_err()
            .to_string();
        assert!(e.contains("not a directory"), "{e}");
    }
}
