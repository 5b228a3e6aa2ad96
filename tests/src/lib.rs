//! Shared helpers for the cross-component tests: where the shared real recordings live,
//! and the evaluations that tests assert and examples print.

use std::path::PathBuf;

pub mod canteen;
pub mod fusion_oracle;
pub mod heading_eval;
pub mod ilc;
pub mod ilc_pdr;
pub mod steps_lopo;

/// The examples' first command-line argument as a number (a seed count, a threshold), or
/// `default` when it is absent or not a number.
pub fn first_arg_or<T: std::str::FromStr>(default: T) -> T {
    std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(default)
}

/// `../shared/data` relative to the repository root, or `$TOFU_DATA_DIR` when set.
/// Panics with a clear message when the data is missing: tests that need it fail, never skip.
pub fn data_dir() -> PathBuf {
    let dir = std::env::var_os("TOFU_DATA_DIR")
        .filter(|v| !v.is_empty())
        .map(PathBuf::from)
        .unwrap_or_else(|| {
            PathBuf::from(env!("CARGO_MANIFEST_DIR"))
                .join("..")
                .join("..")
                .join("shared")
                .join("data")
        });
    assert!(
        dir.join("README.md").exists(),
        "shared real data not found at {} (set TOFU_DATA_DIR): these tests need it",
        dir.display()
    );
    dir
}
