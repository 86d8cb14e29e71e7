//! `--json PATH` on every subcommand: the JSON goes to PATH, or to standard
//! output for `-`, and then it is the only thing there (the human summary
//! is left out, so the output parses).

use std::io::Write;
use std::path::Path;

/// Whether `--json` names standard output.
pub fn is_stdout(path: Option<&Path>) -> bool {
    path.is_some_and(|p| p.as_os_str() == "-")
}

/// Writes `v`, pretty-printed and newline-terminated, to `path` (`-`:
/// standard output); an error names the file.
pub fn write(path: &Path, v: &impl serde::Serialize) -> anyhow::Result<()> {
    let text = serde_json::to_string_pretty(v)? + "\n";
    if is_stdout(Some(path)) {
        let mut out = std::io::stdout().lock();
        out.write_all(text.as_bytes())?;
        return Ok(out.flush()?);
    }
    std::fs::write(path, text).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))
}
