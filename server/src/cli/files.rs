//! Reading and writing the stable file formats, with errors that name the file.

use std::path::Path;

use anyhow::{Context, Result};
use tofu_core::{Event, Site};

/// Reads a text file.
pub fn read_text(path: &Path) -> Result<String> {
    std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))
}

/// Reads and validates a site file.
pub fn read_site(path: &Path) -> Result<Site> {
    Site::from_json(&read_text(path)?).with_context(|| format!("in {}", path.display()))
}

/// Reads a trace file (JSON Lines).
pub fn read_trace(path: &Path) -> Result<Vec<Event>> {
    tofu_core::trace::parse_trace(&read_text(path)?)
        .with_context(|| format!("in {}", path.display()))
}

/// Writes a file, creating its parent directory; the file is written whole to a temporary
/// sibling first and renamed, so a failure never leaves half a file.
pub fn write_text(path: &Path, text: &str) -> Result<()> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    }
    let tmp = path.with_extension("tmp~");
    std::fs::write(&tmp, text).with_context(|| format!("cannot write {}", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("cannot write {}", path.display()))
}
