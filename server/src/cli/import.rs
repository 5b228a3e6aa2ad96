//! `tofu import ...`: public recordings into the trace format.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use clap::Subcommand;

use super::files::{check_outputs, read_text, write_all, write_text};

/// Importers.
#[derive(Debug, Subcommand)]
pub enum ImportCommand {
    /// Microsoft Indoor Location Competition 2.0 path file (TYPE_* lines, tab-separated).
    Ilc {
        /// Path file (`<floor>/path_data_files/*.txt`).
        path: PathBuf,
        /// Output trace (JSON Lines).
        #[arg(long, env = "TOFU_OUT")]
        out: PathBuf,
        /// Also write the floor's site file (floor size from `floor_info.json`).
        #[arg(long, env = "TOFU_SITE_OUT")]
        site_out: Option<PathBuf>,
    },
    /// Oxford step-counter validation file (CSV without header, 100 Hz accelerometer).
    Oxford {
        /// CSV file.
        file: PathBuf,
        /// Output trace (JSON Lines).
        #[arg(long, env = "TOFU_OUT")]
        out: PathBuf,
    },
    /// Wi-Fi RTT walk of the haiyaoyu indoor data set (cleaned `N13.csv` / `N24.csv` rows).
    RttHaiyaoyu {
        /// Cleaned walk file.
        walk: PathBuf,
        /// AP coordinates (`AP_idx_*.csv`).
        #[arg(long, env = "TOFU_APS")]
        aps: PathBuf,
        /// Output trace (JSON Lines).
        #[arg(long, env = "TOFU_OUT")]
        out: PathBuf,
        /// Also write the site file (anchors from the AP file).
        #[arg(long, env = "TOFU_SITE_OUT")]
        site_out: Option<PathBuf>,
    },
}

/// Runs an importer.
pub fn run(c: ImportCommand) -> Result<()> {
    match c {
        ImportCommand::Ilc {
            path,
            out,
            site_out,
        } => {
            check_outputs(&[&path], &outputs(&out, site_out.as_deref()))?;
            let events = crate::import::ilc::import(&read_text(&path)?)
                .with_context(|| format!("importing {}", path.display()))?;
            // The site first: a missing floor_info.json must fail before anything is written.
            let mut site = site_out
                .as_ref()
                .map(|_| crate::import::ilc::site_for(&path))
                .transpose()?;
            // The floor plan as a path relative to the site file, as DESIGN.md writes it,
            // so that the data and the site can move together.
            if let (Some(site), Some(dest)) = (site.as_mut(), site_out.as_deref()) {
                if let Some(fp) = site.floorplan.as_mut() {
                    fp.image = super::files::relative_to_file(Path::new(&fp.image), dest)
                        .to_string_lossy()
                        .into_owned();
                }
            }
            write_trace_and_site(
                &out,
                &replayable_trace(&events, &path)?,
                site_out.as_deref().zip(site.as_ref()),
            )?;
            errln!("wrote {} events to {}", events.len(), out.display());
        }
        ImportCommand::Oxford { file, out } => {
            check_outputs(&[&file], &[&out])?;
            let events = crate::import::oxford::import(&read_text(&file)?)
                .with_context(|| format!("importing {}", file.display()))?;
            write_text(&out, &replayable_trace(&events, &file)?)?;
            errln!("wrote {} events to {}", events.len(), out.display());
        }
        ImportCommand::RttHaiyaoyu {
            walk,
            aps,
            out,
            site_out,
        } => {
            check_outputs(&[&walk, &aps], &outputs(&out, site_out.as_deref()))?;
            let aps_text = read_text(&aps)?;
            let site = crate::import::rtt_haiyaoyu::site_from_aps(&aps_text, "rtt-haiyaoyu")
                .with_context(|| format!("reading {}", aps.display()))?;
            let (events, device) = crate::import::rtt_haiyaoyu::import(&read_text(&walk)?)
                .with_context(|| format!("importing {}", walk.display()))?;
            for e in &events {
                if let tofu_core::EventKind::Range(r) = &e.kind {
                    if site.anchor(&r.anchor).is_none() {
                        anyhow::bail!(
                            "{}: AP `{}` is not in {}",
                            walk.display(),
                            r.anchor,
                            aps.display()
                        );
                    }
                }
            }
            write_trace_and_site(
                &out,
                &replayable_trace(&events, &walk)?,
                site_out.as_deref().map(|s| (s, &site)),
            )?;
            errln!(
                "wrote {} events of phone {device} to {}",
                events.len(),
                out.display()
            );
        }
    }
    Ok(())
}

/// The imported events as trace text, read back as `tofu replay` reads it: an importer
/// parses columns its own way, and a value the trace checks refuse (a distance of 1e39 m, a
/// coordinate beyond 1e7 m) must stop the import, naming the recording and the event's
/// time, rather than give a trace that no command reads.
fn replayable_trace(events: &[tofu_core::Event], source: &Path) -> Result<String> {
    let trace = tofu_core::trace::to_jsonl(events);
    if let Err(e) = tofu_core::trace::parse_trace(&trace) {
        let at = e
            .line
            .checked_sub(1)
            .and_then(|i| events.get(i))
            .map(|ev| format!(" at t = {:.3} s", ev.t))
            .unwrap_or_default();
        anyhow::bail!(
            "{}: the recording has a value no trace may hold{at} (nothing written): {}",
            source.display(),
            e.what()
        );
    }
    Ok(trace)
}

/// Writes the trace and, when asked, the site: both or neither.
fn write_trace_and_site(
    out: &Path,
    trace: &str,
    site: Option<(&Path, &tofu_core::Site)>,
) -> Result<()> {
    match site {
        Some((path, site)) => {
            write_all(&[(out, trace), (path, &site.to_json())])?;
            errln!("wrote site {}", path.display());
            Ok(())
        }
        None => write_text(out, trace),
    }
}

/// The trace and, when asked, the site output.
fn outputs<'a>(out: &'a Path, site_out: Option<&'a Path>) -> Vec<&'a Path> {
    std::iter::once(out).chain(site_out).collect()
}
