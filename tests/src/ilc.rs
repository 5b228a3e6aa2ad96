//! The shared Microsoft Indoor Location Competition 2.0 walks (`../shared/data/ilc20-site1-F1`,
//! MIT): six path files of site 1, floor F1, imported with `tofu import ilc`'s importer.

use std::path::{Path, PathBuf};

use tofu_core::Event;

/// Imports the six ILC walks from the shared data (sorted by file name).
pub fn load_walks() -> Vec<(String, Vec<Event>)> {
    load_walks_from(&crate::data_dir())
}

/// The six ILC path files under the data directory `data`, sorted by file name.
pub fn walk_paths(data: &Path) -> Vec<PathBuf> {
    let dir = data.join("ilc20-site1-F1").join("path_data_files");
    let mut paths: Vec<_> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "txt"))
        .collect();
    paths.sort();
    assert_eq!(
        paths.len(),
        6,
        "six ILC walks expected in {}",
        dir.display()
    );
    paths
}

/// Imports the six ILC walks under the data directory `data` (sorted by file name).
pub fn load_walks_from(data: &Path) -> Vec<(String, Vec<Event>)> {
    walk_paths(data)
        .iter()
        .map(|p| {
            let text =
                std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
            let evs =
                tofu::import::ilc::import(&text).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
            (
                p.file_stem()
                    .unwrap_or_default()
                    .to_string_lossy()
                    .into_owned(),
                evs,
            )
        })
        .collect()
}
