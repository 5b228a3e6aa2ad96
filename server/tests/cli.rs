//! The `tofu` binary on bad input: errors that name their cause, no partial outputs, no
//! perfect scores made of nothing. Sites and traces come from `tofu simulate` (seed 1, a
//! 30 s walk of the thesis testbed).

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// Runs `tofu` with `args` in `dir`.
fn tofu(dir: &Path, args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_tofu"))
        .args(args)
        .current_dir(dir)
        .env_clear()
        .output()
        .expect("the tofu binary runs")
}

/// Standard error of a run that must fail.
fn fails(dir: &Path, args: &[&str]) -> String {
    let out = tofu(dir, args);
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(!out.status.success(), "{args:?} succeeded: {err}");
    err
}

/// Standard output of a run that must succeed.
fn succeeds(dir: &Path, args: &[&str]) -> String {
    let out = tofu(dir, args);
    assert!(
        out.status.success(),
        "{args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// The names in `dir`, sorted.
fn names(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

/// A temporary directory with `s.json` and `t.jsonl` (seed 1, 30 s) and a regular file
/// `afile` (a parent that is not a directory).
fn fixture() -> (tempfile::TempDir, PathBuf) {
    let d = tempfile::tempdir().unwrap();
    let p = d.path().to_path_buf();
    succeeds(
        &p,
        &[
            "simulate",
            "--seed",
            "1",
            "--duration-s",
            "30",
            "--site-out",
            "s.json",
            "--out",
            "t.jsonl",
        ],
    );
    std::fs::write(p.join("afile"), "").unwrap();
    (d, p)
}

const REPLAY: [&str; 5] = ["replay", "--site", "s.json", "--trace", "t.jsonl"];

#[test]
fn a_failed_output_leaves_no_other_output() {
    let (_d, p) = fixture();
    let before = names(&p);
    let mut args = REPLAY.to_vec();
    args.extend(["--out", "part.csv", "--summary", "afile/x.json"]);
    let e = fails(&p, &args);
    assert!(e.contains("afile") && e.contains("not a directory"), "{e}");
    assert_eq!(names(&p), before);
    let e = fails(
        &p,
        &[
            "simulate",
            "--duration-s",
            "5",
            "--site-out",
            "s2.json",
            "--out",
            "afile/t2.jsonl",
        ],
    );
    assert!(e.contains("not a directory"), "{e}");
    assert_eq!(names(&p), before);
}

#[test]
fn a_directory_as_output_is_refused() {
    let (_d, p) = fixture();
    std::fs::create_dir(p.join("adir")).unwrap();
    let before = names(&p);
    let mut args = REPLAY.to_vec();
    args.extend(["--out", "adir", "--summary", "sum.json"]);
    let e = fails(&p, &args);
    assert!(e.contains("adir: it is a directory"), "{e}");
    assert_eq!(names(&p), before);
    assert!(names(&p.join("adir")).is_empty());
}
