//! `tofu import ...`: public recordings into the trace format.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Subcommand;

use super::files::{read_text, write_text};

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
            let events = crate::import::ilc::import(&read_text(&path)?)
                .with_context(|| format!("importing {}", path.display()))?;
            // The site first: a missing floor_info.json must fail before anything is written.
            let site = site_out
                .as_ref()
                .map(|_| crate::import::ilc::site_for(&path))
                .transpose()?;
            write_text(&out, &tofu_core::trace::to_jsonl(&events))?;
            eprintln!("wrote {} events to {}", events.len(), out.display());
            if let (Some(s), Some(site)) = (site_out, site) {
                write_text(&s, &site.to_json())?;
                eprintln!("wrote site {}", s.display());
            }
        }
        ImportCommand::Oxford { file, out } => {
            let events = crate::import::oxford::import(&read_text(&file)?)
                .with_context(|| format!("importing {}", file.display()))?;
            write_text(&out, &tofu_core::trace::to_jsonl(&events))?;
            eprintln!("wrote {} events to {}", events.len(), out.display());
        }
        ImportCommand::RttHaiyaoyu {
            walk,
            aps,
            out,
            site_out,
        } => {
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
            write_text(&out, &tofu_core::trace::to_jsonl(&events))?;
            eprintln!(
                "wrote {} events of phone {device} to {}",
                events.len(),
                out.display()
            );
            if let Some(s) = site_out {
                write_text(&s, &site.to_json())?;
                eprintln!("wrote site {}", s.display());
            }
        }
    }
    Ok(())
}
