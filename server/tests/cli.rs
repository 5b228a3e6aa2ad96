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

/// Standard error of a run that must succeed (its warnings).
fn warns(dir: &Path, args: &[&str]) -> String {
    let out = tofu(dir, args);
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(out.status.success(), "{args:?} failed: {err}");
    err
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

/// `calibrate tof` prints each rate's spread and refuses a ref0 moved by more than 100 m of
/// range (truth in tenths of metres wrote 27840.8 for 27908 without a word).
#[test]
fn calibrate_tof_prints_the_spread_and_refuses_a_shift_of_units() {
    let d = tempfile::tempdir().unwrap();
    let p = d.path();
    succeeds(
        p,
        &[
            "simulate",
            "--seed",
            "2",
            "--scenario",
            "thesis-testbed-miscal",
            "--duration-s",
            "40",
            "--site-out",
            "mis.json",
            "--out",
            "mis.jsonl",
        ],
    );
    let out = succeeds(
        p,
        &[
            "calibrate",
            "tof",
            "--site",
            "mis.json",
            "mis.jsonl",
            "--out",
            "cal.json",
        ],
    );
    assert!(
        out.starts_with("rate_mbps  ref0_before  ref0_after  spread  n\n"),
        "{out}"
    );
    let row1 = out.lines().find(|l| l.starts_with("1 ")).unwrap();
    let cols: Vec<f64> = row1
        .split_whitespace()
        .map(|c| c.parse().unwrap())
        .collect();
    assert!(
        (cols[2] - 27920.0).abs() < 2.0 && cols[3] > 0.5 && cols[3] < 10.0,
        "{row1}"
    );
    let text = std::fs::read_to_string(p.join("mis.jsonl")).unwrap();
    let x10: String = text
        .lines()
        .map(|l| {
            let mut v: serde_json::Value = serde_json::from_str(l).unwrap();
            if v["type"] == "truth" && v.get("x").is_some() {
                v["x"] = serde_json::json!(v["x"].as_f64().unwrap() * 10.0);
                v["y"] = serde_json::json!(v["y"].as_f64().unwrap() * 10.0);
            }
            v.to_string() + "\n"
        })
        .collect();
    std::fs::write(p.join("x10.jsonl"), x10).unwrap();
    let e = fails(
        p,
        &[
            "calibrate",
            "tof",
            "--site",
            "mis.json",
            "x10.jsonl",
            "--out",
            "cal2.json",
        ],
    );
    assert!(
        e.contains("more than ±100 m") && e.contains("cal2.json not written"),
        "{e}"
    );
    assert!(!p.join("cal2.json").exists());
}

/// A sweep needs truth to score and ranging to spend (it printed n/a or 0 % and exited 0),
/// and its plot shows a series of one point (drawn as a line alone, it showed nothing).
#[test]
fn sweep_refuses_a_trace_without_truth_or_ranging_and_plots_single_points() {
    let (_d, p) = fixture();
    let text = std::fs::read_to_string(p.join("t.jsonl")).unwrap();
    let keep = |f: &dyn Fn(&str) -> bool| {
        text.lines().filter(|l| f(l)).collect::<Vec<_>>().join("\n") + "\n"
    };
    std::fs::write(p.join("nt.jsonl"), keep(&|l| !l.contains("\"truth\""))).unwrap();
    std::fs::write(
        p.join("nr.jsonl"),
        keep(&|l| !l.contains("\"tof\"") && !l.contains("\"range\"")),
    )
    .unwrap();
    let sweep = |trace: &'static str, extra: &[&'static str]| {
        [&["sweep", "--site", "s.json", "--trace", trace][..], extra].concat()
    };
    let e = fails(&p, &sweep("nt.jsonl", &[]));
    assert!(
        e.contains("nt.jsonl: the trace has no truth positions"),
        "{e}"
    );
    let e = fails(&p, &sweep("nr.jsonl", &[]));
    assert!(e.contains("nr.jsonl: the trace has no ranging"), "{e}");
    succeeds(
        &p,
        &sweep(
            "t.jsonl",
            &["--thresholds", "1", "--every-kth", "1", "--png", "one.png"],
        ),
    );
    let (_, _, px) = read_png(&p.join("one.png"));
    use plotters::style::{Color as _, Palette as _};
    let c = plotters::style::Palette99::pick(0).to_rgba();
    let ondemand = px.iter().filter(|&&q| q == [c.0, c.1, c.2]).count();
    // The legend's line is ~20×2 px; a dot of radius 4 adds ~50 more.
    assert!(ondemand > 60, "{ondemand} px of the ondemand colour");
}

/// A track that ends before the truth begins is refused (it was scored, its last row against
/// every truth row), and a plot that cannot be written is refused before anything else is
/// written (it failed at the end, in the drawing backend's words, after `--ecdf-csv`).
#[test]
fn evaluate_refuses_a_track_before_the_truth_and_an_unwritable_plot_first() {
    let (_d, p) = fixture();
    let mut args = REPLAY.to_vec();
    args.extend(["--mode", "fused", "--out", "k.csv", "--summary", "k.json"]);
    succeeds(&p, &args);
    let text = std::fs::read_to_string(p.join("k.csv")).unwrap();
    let mut early = String::new();
    for (i, line) in text.lines().enumerate() {
        if i == 0 {
            early += line;
        } else {
            let (t, rest) = line.split_once(',').unwrap();
            early += &format!("{},{rest}", t.parse::<f64>().unwrap() - 1000.0);
        }
        early += "\n";
    }
    std::fs::write(p.join("early.csv"), early).unwrap();
    let e = fails(
        &p,
        &["evaluate", "--trace", "t.jsonl", "--track", "early.csv"],
    );
    assert!(
        e.contains("before the first truth position") && e.contains("do not overlap in time"),
        "{e}"
    );
    let e = fails(
        &p,
        &[
            "evaluate",
            "--trace",
            "t.jsonl",
            "--track",
            "k.csv",
            "--ecdf-csv",
            "e.csv",
            "--ecdf-png",
            "/proc/e.png",
        ],
    );
    assert!(e.contains("cannot write /proc/e.png"), "{e}");
    assert!(!p.join("e.csv").exists());
}

/// `TOFU_OUT` names replay's track, simulate's trace and calibrate's site alike: a file of
/// another kind is not replaced (a review saw a TRACK.csv overwritten by a site).
#[test]
fn an_output_of_another_kind_is_not_replaced() {
    let (_d, p) = fixture();
    let mut args = REPLAY.to_vec();
    args.extend(["--mode", "tof", "--out", "k.csv", "--summary", "k.json"]);
    succeeds(&p, &args);
    let track = std::fs::read_to_string(p.join("k.csv")).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_tofu"))
        .args([
            "simulate",
            "--seed",
            "2",
            "--duration-s",
            "5",
            "--site-out",
            "s2.json",
        ])
        .current_dir(&p)
        .env_clear()
        .env("TOFU_OUT", "k.csv")
        .output()
        .unwrap();
    let e = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        e.contains("--out (TOFU_OUT) k.csv holds a TRACK.csv, and this command would replace it with a trace"),
        "{e}"
    );
    assert_eq!(std::fs::read_to_string(p.join("k.csv")).unwrap(), track);
    assert!(!p.join("s2.json").exists());
    // The same kind is replaced as before: a replay over its own track.
    succeeds(&p, &args);
    let e = fails(
        &p,
        &[&REPLAY[..], &["--mode", "tof", "--out", "t.jsonl"]].concat(),
    );
    assert!(e.contains("it is the input t.jsonl"), "{e}");
}

/// An output that cannot be created is named as given, not by its temporary name, and the
/// other output is not written either. (/proc takes no new files, even from root.)
#[test]
fn an_unwritable_output_is_named_as_given() {
    let (_d, p) = fixture();
    let mut a = REPLAY.to_vec();
    a.extend([
        "--mode",
        "tof",
        "--out",
        "/proc/k.csv",
        "--summary",
        "k.json",
    ]);
    let e = fails(&p, &a);
    assert!(
        e.contains("cannot write /proc/k.csv (it is written to a new file in /proc and renamed)"),
        "{e}"
    );
    assert!(!e.contains("tmp~"), "{e}");
    assert!(!p.join("k.json").exists());
}

/// An option that the mode ignores is named in a warning (a `--threshold-m` sweep in fused
/// mode read the same figure at every threshold, silently); one the mode uses, or the
/// default of one it ignores, is not. The flag may come from the environment too.
#[test]
fn replay_warns_about_options_its_mode_ignores() {
    let (_d, p) = fixture();
    let stderr = |args: &[&str], env: &[(&str, &str)]| {
        let mut a = REPLAY.to_vec();
        a.extend(args);
        a.extend(["--out", "k.csv", "--summary", "k.json"]);
        let out = Command::new(env!("CARGO_BIN_EXE_tofu"))
            .args(&a)
            .current_dir(&p)
            .env_clear()
            .envs(env.iter().copied())
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr).into_owned();
        assert!(out.status.success(), "{a:?}: {err}");
        err
    };
    let e = stderr(&["--mode", "fused", "--threshold-m", "0.5"], &[]);
    assert!(
        e.contains("warning: --threshold-m (TOFU_THRESHOLD_M) has no effect in fused mode"),
        "{e}"
    );
    let e = stderr(
        &["--mode", "pdr", "--network-delay-s", "0.3"],
        &[("TOFU_FILTER", "thesis-kf")],
    );
    assert!(
        e.contains("--filter (TOFU_FILTER) has no effect in pdr mode: "),
        "{e}"
    );
    assert!(
        e.contains("--network-delay-s (TOFU_NETWORK_DELAY_S) has no effect in pdr mode"),
        "{e}"
    );
    let e = stderr(&["--mode", "pdr", "--range-bias-std-m", "1"], &[]);
    assert!(
        e.contains("--range-bias-std-m (TOFU_RANGE_BIAS_STD_M) has no effect in pdr mode"),
        "{e}"
    );
    // The fixes' solver weighs uncalibrated anchors' ranges by the bias prior: it is used
    // in tof mode and by the thesis KF too.
    for quiet in [
        &["--mode", "tof", "--range-bias-std-m", "0"][..],
        &[
            "--mode",
            "fused",
            "--filter",
            "thesis-kf",
            "--range-bias-std-m",
            "0",
        ][..],
        &[
            "--mode",
            "ondemand",
            "--threshold-m",
            "0.5",
            "--range-bias-std-m",
            "1",
        ][..],
        &["--mode", "tof", "--network-delay-s", "0.3"][..],
        &["--mode", "pdr"][..],
    ] {
        let e = stderr(quiet, &[]);
        assert!(!e.contains("has no effect"), "{quiet:?}: {e}");
    }
}

/// `--summary -` without `--out`: the track and then the whole summary on standard output,
/// each ending in a newline (the summary came first, glued to the track's header).
#[test]
fn the_summary_follows_the_track_on_standard_output() {
    let (_d, p) = fixture();
    let mut args = REPLAY.to_vec();
    args.extend(["--mode", "tof", "--summary", "-"]);
    let out = tofu(&p, &args);
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(text.starts_with("t,x,y,"), "{text}");
    let brace = text.find("\n{\n").expect("the summary after the track");
    let summary: serde_json::Value = serde_json::from_str(&text[brace..]).unwrap();
    assert!(summary["fixes_applied"].as_u64().unwrap() > 0, "{summary}");
    assert!(text.ends_with("}\n"));
    assert!(String::from_utf8_lossy(&out.stderr).trim().is_empty());
}

/// A file that is not UTF-8 is named with the line and byte where it stops being so.
#[test]
fn a_file_that_is_not_utf8_names_the_line() {
    let (_d, p) = fixture();
    let mut bytes = std::fs::read(p.join("t.jsonl")).unwrap();
    let second = bytes.iter().position(|&b| b == b'\n').unwrap() + 1;
    bytes.insert(second + 3, 0xe9); // Latin-1 é, inside line 2
    std::fs::write(p.join("latin1.jsonl"), bytes).unwrap();
    let e = fails(&p, &["replay", "--trace", "latin1.jsonl"]);
    assert!(
        e.contains("latin1.jsonl: line 2, byte 4 of the line is not UTF-8"),
        "{e}"
    );
}

/// A closed standard error loses the messages; it does not end the command with a panic.
#[test]
fn a_closed_standard_error_is_no_panic() {
    let (_d, p) = fixture();
    let mut args = REPLAY.to_vec();
    args.extend(["--mode", "tof", "--out", "k.csv"]);
    let mut child = Command::new(env!("CARGO_BIN_EXE_tofu"))
        .current_dir(&p)
        .env_clear()
        .args(&args)
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stderr.take());
    let status = child.wait().unwrap();
    assert_eq!(status.code(), Some(0), "{status:?}");
    assert!(p.join("k.csv").is_file());
}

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

#[test]
fn evaluate_refuses_a_track_that_scores_nothing() {
    let (_d, p) = fixture();
    let mut args = REPLAY.to_vec();
    args.extend([
        "--mode",
        "tof",
        "--out",
        "track.csv",
        "--summary",
        "sum.json",
    ]);
    succeeds(&p, &args);
    let track = std::fs::read_to_string(p.join("track.csv")).unwrap();
    let header = track.lines().next().unwrap();
    std::fs::write(p.join("empty.csv"), format!("{header}\n")).unwrap();
    // Every row 1000 s later: after the last truth position.
    let shifted: Vec<String> = track
        .lines()
        .skip(1)
        .map(|l| {
            let (t, rest) = l.split_once(',').unwrap();
            format!("{},{rest}", t.parse::<f64>().unwrap() + 1000.0)
        })
        .collect();
    std::fs::write(
        p.join("late.csv"),
        format!("{header}\n{}\n", shifted.join("\n")),
    )
    .unwrap();
    let eval = |track: &str| {
        fails(
            &p,
            &["evaluate", "--trace", "t.jsonl", "--track", track, "--json"],
        )
    };
    let e = eval("empty.csv");
    assert!(
        e.contains("nothing to score") && e.contains("no rows"),
        "{e}"
    );
    let e = eval("late.csv");
    assert!(e.contains("do not overlap in time"), "{e}");
    // The real track still scores.
    let ok = succeeds(
        &p,
        &["evaluate", "--trace", "t.jsonl", "--track", "track.csv"],
    );
    assert!(ok.starts_with("scored "), "{ok}");
}

#[test]
fn evaluate_names_the_file_and_line_of_a_bad_track() {
    let (_d, p) = fixture();
    let header = "t,x,y,cov_xx,cov_xy,cov_yy,source,steps";
    std::fs::write(
        p.join("back.csv"),
        format!("{header}\n1,0,0,1,0,1,step,0\n3,0,0,1,0,1,step,0\n2,0,0,1,0,1,step,0\n"),
    )
    .unwrap();
    std::fs::write(
        p.join("inf.csv"),
        format!("{header}\n1,0,0,1,0,1,step,0\ninf,0,0,1,0,1,step,0\n"),
    )
    .unwrap();
    let eval = |track: &str| fails(&p, &["evaluate", "--trace", "t.jsonl", "--track", track]);
    let e = eval("back.csv");
    assert!(e.contains("back.csv line 4: `t` goes back in time"), "{e}");
    let e = eval("inf.csv");
    assert!(e.contains("inf.csv line 3: `t` is not finite"), "{e}");
    assert!(!e.contains("option"), "{e}");
}

#[test]
fn aggregate_tables_show_n_a_for_nothing_scored() {
    let (_d, p) = fixture();
    // The walk without its ranging: tof mode scores nothing.
    let text = std::fs::read_to_string(p.join("t.jsonl")).unwrap();
    let quiet: String = text
        .lines()
        .filter(|l| !l.contains(r#""type":"tof""#))
        .map(|l| format!("{l}\n"))
        .collect();
    std::fs::write(p.join("quiet.jsonl"), quiet).unwrap();
    // A sweep of it is refused: it has no cycles to spend (it printed n/a everywhere).
    let e = fails(
        &p,
        &[
            "sweep",
            "--site",
            "s.json",
            "--trace",
            "quiet.jsonl",
            "--thresholds",
            "1",
            "--every-kth",
            "1",
        ],
    );
    assert!(
        e.contains(
            "the trace has no ranging (`tof` or `range` events): there are no cycles to sweep over"
        ),
        "{e}"
    );
    let out = succeeds(
        &p,
        &["simulate", "--runs", "1", "--duration-s", "0.5", "--json"],
    );
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    for m in v["modes"].as_array().unwrap() {
        if m["scored"] == 0 {
            assert!(m["mean_m"].is_null() && m["rmse_m"].is_null(), "{m}");
        }
    }
    let text = succeeds(&p, &["simulate", "--runs", "1", "--duration-s", "0.5"]);
    assert!(!text.contains("NaN") && text.contains("n/a"), "{text}");
    // A truth that never moves: no share of a path ("NaN %" before), a distance of 0, not −0.
    std::fs::write(
        p.join("still.jsonl"),
        "{\"t\":0,\"type\":\"truth\",\"x\":1,\"y\":2}\n{\"t\":1,\"type\":\"truth\",\"x\":1,\"y\":2}\n",
    )
    .unwrap();
    std::fs::write(
        p.join("still.csv"),
        "t,x,y,cov_xx,cov_xy,cov_yy,source,steps\n0,1.5,2,1,0,1,init,0\n",
    )
    .unwrap();
    let args = ["evaluate", "--trace", "still.jsonl", "--track", "still.csv"];
    let text = succeeds(&p, &args);
    assert!(
        text.contains("= n/a (no path)") && !text.contains("NaN"),
        "{text}"
    );
    let mut json = args.to_vec();
    json.push("--json");
    let text = succeeds(&p, &json);
    assert!(text.contains("\"distance_m\": 0.0"), "{text}");
}

#[test]
fn bad_numbers_are_refused_with_the_flag() {
    let (_d, p) = fixture();
    for cal in ["tof", "range-bias"] {
        for h in ["NaN", "inf", "-1", "120"] {
            let e = fails(
                &p,
                &[
                    "calibrate",
                    cal,
                    "--site",
                    "s.json",
                    "t.jsonl",
                    "--out",
                    "cal.json",
                    &format!("--device-height-m={h}"),
                ],
            );
            assert!(e.contains("--device-height-m"), "{cal} {h}: {e}");
            assert!(!p.join("cal.json").exists());
        }
    }
    let mut args = REPLAY.to_vec();
    args.extend(["--mode", "tof", "--cycle-s", "1e-300"]);
    let e = fails(&p, &args);
    assert!(
        e.contains("--cycle-s (TOFU_CYCLE_S): must be") && e.contains("0.01"),
        "{e}"
    );
    // A threshold above a kilometre never asks for a fix: refused alike by replay (it took
    // 1e300 and used the first position's fix only), simulate and sweep.
    let mut args = REPLAY.to_vec();
    args.extend(["--mode", "ondemand", "--threshold-m", "1e300"]);
    let e = fails(&p, &args);
    assert!(
        e.contains(
            "--threshold-m (TOFU_THRESHOLD_M): must be a positive number of metres, at most 1000"
        ),
        "{e}"
    );
    let e = fails(&p, &["simulate", "--runs", "2", "--threshold-m", "0"]);
    assert!(
        e.contains("--threshold-m must be a positive number of metres, at most 1000"),
        "{e}"
    );
    let e = fails(
        &p,
        &[
            "sweep",
            "--site",
            "s.json",
            "--trace",
            "t.jsonl",
            "--thresholds",
            "1,1e300",
        ],
    );
    assert!(
        e.contains("--thresholds: 1e300 is no threshold: each must be"),
        "{e}"
    );
    // A tiny threshold is one, printed with its exponent (it was 300 zeros wide).
    let out = succeeds(
        &p,
        &[
            "sweep",
            "--site",
            "s.json",
            "--trace",
            "t.jsonl",
            "--thresholds",
            "1e-300,0.85",
            "--every-kth",
            "1",
        ],
    );
    assert!(
        out.contains("ondemand    1e-300 m") && out.contains("ondemand    0.85  m"),
        "{out}"
    );
    assert!(out.lines().all(|l| l.len() < 80), "{out}");
    let mut args = REPLAY.to_vec();
    args.extend(["--mode", "ondemand", "--network-delay-s", "1e20"]);
    let e = fails(&p, &args);
    assert!(
        e.contains("--network-delay-s (TOFU_NETWORK_DELAY_S)") && e.contains("history"),
        "{e}"
    );
    let e = fails(
        &p,
        &["simulate", "--seed", "18446744073709551615", "--runs", "2"],
    );
    assert!(e.contains("--seed") && e.contains("--runs"), "{e}");
    // A Monte Carlo writes no files, so a path given with it is refused, not ignored.
    let e = fails(&p, &["simulate", "--runs", "2", "--out", "never.jsonl"]);
    assert!(e.contains("--runs writes no trace"), "{e}");
    assert!(!p.join("never.jsonl").exists());
    // One simulation draws no ECDF: the path is refused, not ignored.
    let e = fails(
        &p,
        &[
            "simulate",
            "--duration-s",
            "5",
            "--out",
            "o.jsonl",
            "--site-out",
            "o.json",
            "--ecdf-png",
            "o.png",
        ],
    );
    assert!(e.contains("--ecdf-png plots a Monte Carlo's errors"), "{e}");
    assert!(!p.join("o.jsonl").exists() && !p.join("o.png").exists());
    let e = fails(
        &p,
        &[
            "sweep",
            "--site",
            "s.json",
            "--trace",
            "t.jsonl",
            "--every-kth",
            "0,2",
        ],
    );
    assert!(e.contains("--every-kth"), "{e}");
    let e = fails(
        &p,
        &[
            "simulate",
            "--laps",
            "4294967295",
            "--site-out",
            "x.json",
            "--out",
            "x.jsonl",
        ],
    );
    assert!(e.contains("--laps must be within 1..=1000"), "{e}");
}

#[test]
fn serve_refuses_impossible_limits_before_it_listens() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("x.db");
    let db = db.to_str().unwrap();
    for (args, want) in [
        (&["--rate-limit=-1"][..], "--rate-limit must be ≥ 0"),
        (
            &["--registration-rate", "NaN"][..],
            "--registration-rate must be ≥ 0",
        ),
        (
            &["--registration-burst", "0"][..],
            "--registration-burst must be ≥ 1",
        ),
    ] {
        let mut a = vec!["serve", "--addr", "127.0.0.1:0", "--db", db];
        a.extend_from_slice(args);
        let err = fails(dir.path(), &a);
        assert!(err.contains(want), "{args:?}: {err}");
    }
}

/// Decodes a PNG: (width, height, RGB pixels).
fn read_png(path: &Path) -> (u32, u32, Vec<[u8; 3]>) {
    let decoder = png::Decoder::new(std::fs::File::open(path).unwrap());
    let mut reader = decoder.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf).unwrap();
    assert_eq!(info.color_type, png::ColorType::Rgb, "{}", path.display());
    let px = buf[..info.buffer_size()]
        .chunks_exact(3)
        .map(|c| [c[0], c[1], c[2]])
        .collect();
    (info.width, info.height, px)
}

#[test]
fn evaluate_draws_a_map_of_the_track_over_the_truth() {
    let (_d, p) = fixture();
    let mut args = REPLAY.to_vec();
    args.extend(["--mode", "fused", "--out", "k.csv", "--summary", "k.json"]);
    succeeds(&p, &args);
    let eval = ["evaluate", "--trace", "t.jsonl", "--track", "k.csv"];
    let with = |extra: &[&'static str]| [&eval[..], extra].concat();

    succeeds(&p, &with(&["--map-png", "map.png", "--site", "s.json"]));
    let (w, h, px) = read_png(&p.join("map.png"));
    // The testbed's anchors span x −1…11 m and y −36…−4 m: at one scale on both axes the
    // map is taller than wide.
    assert!(h > w && w >= 300, "{w}×{h}");
    let count = |rgb: [u8; 3]| px.iter().filter(|&&c| c == rgb).count();
    let (truth, track, fix, anchor) = (
        count([0, 0, 0]),
        count([30, 90, 200]),
        count([210, 40, 40]),
        count([20, 130, 60]),
    );
    assert!(
        truth > 200 && track > 200 && fix > 20 && anchor > 8 * 20,
        "{truth} {track} {fix} {anchor}"
    );

    // No site: no anchors drawn.
    succeeds(
        &p,
        &with(&["--map-png", "bare.png", "--ellipse-every-s", "0"]),
    );
    let (_, _, px) = read_png(&p.join("bare.png"));
    assert_eq!(px.iter().filter(|&&c| c == [20, 130, 60]).count(), 0);

    // Bad flags and a bad site are refused before anything is written.
    // --site alone is not read (evaluate reads a site only for its map), so that a
    // TOFU_SITE set for replay does no harm: a site that is no file does not matter.
    succeeds(&p, &with(&["--site", "no-such-site.json"]));
    for bad in [
        "--ellipse-every-s=-1",
        "--ellipse-every-s=NaN",
        "--ellipse-every-s=inf",
    ] {
        let e = fails(&p, &with(&["--map-png", "x.png", bad]));
        assert!(e.contains("--ellipse-every-s must be"), "{bad}: {e}");
    }
    std::fs::write(p.join("bad.json"), "{\"name\": 1}").unwrap();
    let e = fails(
        &p,
        &with(&[
            "--map-png",
            "x.png",
            "--site",
            "bad.json",
            "--ecdf-csv",
            "e.csv",
        ]),
    );
    assert!(e.contains("bad.json"), "{e}");
    assert!(!p.join("x.png").exists() && !p.join("e.csv").exists());
}

/// A reader that leaves early (`tofu replay … | head -1`) ends the command quietly, with no
/// panic, whether the output goes to standard output or to `--out /dev/stdout`.
#[test]
fn a_closed_standard_output_ends_the_command_quietly() {
    let (_d, p) = fixture();
    for extra in [
        &["--summary", "s1.json"][..],
        &["--summary", "s2.json", "--out", "/dev/stdout"],
    ] {
        let mut child = Command::new(env!("CARGO_BIN_EXE_tofu"))
            .args(REPLAY)
            .args(["--mode", "fused"])
            .args(extra)
            .current_dir(&p)
            .env_clear()
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        drop(child.stdout.take());
        let out = child.wait_with_output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            out.status.success() && !err.contains("panicked"),
            "{extra:?}: {:?} {err}",
            out.status
        );
    }
}

/// `--summary /dev/stdout` appends to the file standard output was redirected to (`>>
/// run.log` keeps the log), and two outputs to it follow each other.
#[test]
fn an_open_file_as_output_is_appended_to() {
    let (_d, p) = fixture();
    let log = p.join("run.log");
    std::fs::write(&log, "earlier line\n").unwrap();
    let f = std::fs::OpenOptions::new().append(true).open(&log).unwrap();
    let mut args = REPLAY.to_vec();
    args.extend([
        "--mode",
        "fused",
        "--out",
        "/dev/stdout",
        "--summary",
        "/dev/stdout",
    ]);
    let out = Command::new(env!("CARGO_BIN_EXE_tofu"))
        .args(&args)
        .current_dir(&p)
        .env_clear()
        .stdout(f)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = std::fs::read_to_string(&log).unwrap();
    assert!(
        text.starts_with("earlier line\nt,x,y,cov_xx"),
        "{}",
        &text[..80.min(text.len())]
    );
    assert!(text.contains(",fix,") && text.contains("\"fixes_applied\""));
}

/// Outputs that name an input, or each other, are refused before anything is written.
#[test]
fn outputs_never_overwrite_inputs_or_each_other() {
    let (_d, p) = fixture();
    let trace = std::fs::read(p.join("t.jsonl")).unwrap();
    let mut args = REPLAY.to_vec();
    args.extend(["--out", "t.jsonl", "--summary", "s2.json"]);
    let e = fails(&p, &args);
    assert!(
        e.contains("cannot write t.jsonl: it is the input t.jsonl"),
        "{e}"
    );
    assert_eq!(std::fs::read(p.join("t.jsonl")).unwrap(), trace);
    let mut args = REPLAY.to_vec();
    args.extend(["--out", "both", "--summary", "./both"]);
    let e = fails(&p, &args);
    assert!(e.contains("name the same file"), "{e}");
    let e = fails(
        &p,
        &[
            "simulate",
            "--seed",
            "2",
            "--duration-s",
            "5",
            "--site-out",
            "same",
            "--out",
            "same",
        ],
    );
    assert!(e.contains("name the same file"), "{e}");
    assert!(!p.join("both").exists() && !p.join("same").exists() && !p.join("s2.json").exists());
    // A calibration may rewrite its site in place, not its trace.
    let e = fails(
        &p,
        &[
            "calibrate",
            "tof",
            "--site",
            "s.json",
            "t.jsonl",
            "--out",
            "t.jsonl",
        ],
    );
    assert!(e.contains("it is the input"), "{e}");
    assert_eq!(std::fs::read(p.join("t.jsonl")).unwrap(), trace);
    // Plots are PNG, checked before the work.
    let mut args = REPLAY.to_vec();
    args.extend(["--mode", "fused", "--out", "k.csv", "--summary", "k.json"]);
    succeeds(&p, &args);
    let e = fails(
        &p,
        &[
            "evaluate",
            "--trace",
            "t.jsonl",
            "--track",
            "k.csv",
            "--ecdf-csv",
            "e.csv",
            "--ecdf-png",
            "out.txt",
        ],
    );
    assert!(e.contains("must end in .png"), "{e}");
    assert!(!p.join("e.csv").exists());
    succeeds(
        &p,
        &[
            "evaluate",
            "--trace",
            "t.jsonl",
            "--track",
            "k.csv",
            "--ecdf-png",
            "plots/new/e.png",
        ],
    );
    assert!(p.join("plots/new/e.png").is_file());
}

/// A calibration whose estimate the site format refuses (ranges in the wrong unit) writes
/// nothing, so the site file every other command reads stays valid.
#[test]
fn a_calibration_in_place_keeps_the_fields_tofu_does_not_know() {
    // DESIGN.md's formats are extended compatibly: another tool's fields in a site file
    // survive `tofu calibrate … --out` the same file (a review found them deleted).
    let (_d, p) = fixture();
    let mut site: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(p.join("s.json")).unwrap()).unwrap();
    site["vendor_note"] = serde_json::json!({"by": "other tool"});
    site["frame"]["survey"] = serde_json::json!("2026-12");
    site["anchors"][0]["mac"] = serde_json::json!("aa:bb:cc:dd:ee:ff");
    // Numbers of 17 significant digits, which serde_json without its float_roundtrip
    // feature read one ulp off (…172, …876): a calibration in place changed their last
    // digits.
    site["anchors"][1]["x"] = serde_json::json!(11.106267817063173_f64);
    site["anchors"][1]["y"] = serde_json::json!(-10.180312581038875_f64);
    std::fs::write(p.join("s.json"), format!("\u{feff}{site}")).unwrap();
    for cal in ["tof", "gait"] {
        succeeds(
            &p,
            &[
                "calibrate",
                cal,
                "--site",
                "s.json",
                "t.jsonl",
                "--out",
                "s.json",
            ],
        );
        let out: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(p.join("s.json")).unwrap()).unwrap();
        assert_eq!(out["vendor_note"]["by"], "other tool", "{cal}: {out}");
        assert_eq!(out["frame"]["survey"], "2026-12", "{cal}");
        assert_eq!(out["anchors"][0]["mac"], "aa:bb:cc:dd:ee:ff", "{cal}");
        assert!(out["anchors"][1].get("mac").is_none(), "{cal}");
        let text = std::fs::read_to_string(p.join("s.json")).unwrap();
        for digits in ["11.106267817063173", "-10.180312581038875"] {
            assert!(text.contains(digits), "{cal}: {digits} lost in {text}");
        }
    }
}

/// A calibrated site written to another directory names its floor plan from there.
#[test]
fn a_calibrated_site_elsewhere_still_finds_its_floor_plan() {
    let (_d, p) = fixture();
    let mut site: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(p.join("s.json")).unwrap()).unwrap();
    site["floorplan"] = serde_json::json!({
        "image": "plans/floor.png", "origin_x_m": 0.0, "origin_y_m": 0.0, "width_m": 10.0,
        "height_m": 10.0
    });
    std::fs::write(p.join("s.json"), site.to_string()).unwrap();
    let image_of = |path: &str| {
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(p.join(path)).unwrap()).unwrap();
        v["floorplan"]["image"].as_str().unwrap().to_string()
    };
    let calibrate = |out: &str| {
        succeeds(
            &p,
            &[
                "calibrate",
                "tof",
                "--site",
                "s.json",
                "t.jsonl",
                "--out",
                out,
            ],
        )
    };
    calibrate("cal/deep/s.json");
    assert_eq!(image_of("cal/deep/s.json"), "../../plans/floor.png");
    calibrate("s2.json");
    assert_eq!(image_of("s2.json"), "plans/floor.png");
}

#[test]
fn an_implausible_calibration_keeps_the_old_site() {
    let (_d, p) = fixture();
    let text = std::fs::read_to_string(p.join("t.jsonl")).unwrap();
    // Every echo at 0 cycles, the walker metres from the anchors: ref0 would be negative.
    let shifted: String = text
        .lines()
        .map(|l| {
            let mut v: serde_json::Value = serde_json::from_str(l).unwrap();
            if v["type"] == "tof" {
                v["cycles"] = serde_json::json!(0);
            }
            format!("{v}\n")
        })
        .collect();
    std::fs::write(p.join("shifted.jsonl"), shifted).unwrap();
    let site = std::fs::read(p.join("s.json")).unwrap();
    let e = fails(
        &p,
        &[
            "calibrate",
            "tof",
            "--site",
            "s.json",
            "shifted.jsonl",
            "--out",
            "s.json",
        ],
    );
    // Refused as a ref0 moved by thousands of metres of range, before the site's own check
    // of a negative ref0.
    assert!(
        e.contains("ref0 would move from 27908.0") && e.contains("s.json not written"),
        "{e}"
    );
    assert_eq!(std::fs::read(p.join("s.json")).unwrap(), site);
}

/// An import writes its trace and site both or neither.
#[test]
fn an_import_writes_its_trace_and_site_together() {
    let (_d, p) = fixture();
    std::fs::create_dir_all(p.join("floor/path_data_files")).unwrap();
    std::fs::write(
        p.join("floor/floor_info.json"),
        r#"{"map_info":{"height":17.5,"width":23.25}}"#,
    )
    .unwrap();
    std::fs::write(
        p.join("floor/path_data_files/w.txt"),
        "1000\tTYPE_WAYPOINT\t1.0\t2.0\n1002\tTYPE_ACCELEROMETER\t0\t0\t9.8\t2\n1900\tTYPE_WAYPOINT\t1.5\t2.0\n",
    )
    .unwrap();
    std::fs::write(p.join("keep.jsonl"), "PRECIOUS").unwrap();
    std::fs::create_dir(p.join("adir")).unwrap();
    let import = |site_out| {
        let w = "floor/path_data_files/w.txt";
        tofu(
            &p,
            &[
                "import",
                "ilc",
                w,
                "--out",
                "keep.jsonl",
                "--site-out",
                site_out,
            ],
        )
    };
    let out = import("adir");
    let e = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && e.contains("adir"), "{e}");
    assert_eq!(
        std::fs::read_to_string(p.join("keep.jsonl")).unwrap(),
        "PRECIOUS"
    );
    assert!(import("site.json").status.success());
    assert!(std::fs::read_to_string(p.join("keep.jsonl"))
        .unwrap()
        .contains("truth"));
    assert!(p.join("site.json").is_file());
    // The floor plan is named relative to the site file, wherever that is written.
    assert!(import("sites/deep/site.json").status.success());
    let site: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(p.join("sites/deep/site.json")).unwrap())
            .unwrap();
    let image = site["floorplan"]["image"].as_str().unwrap();
    assert_eq!(image, "../../floor/floor_image.png");
}

/// A recording's value that the trace checks refuse stops the import, naming the file and
/// the event's time; it used to give a trace that `replay` then refused.
#[test]
fn an_import_refuses_values_no_trace_may_hold() {
    let (_d, p) = fixture();
    std::fs::create_dir_all(p.join("floor/path_data_files")).unwrap();
    std::fs::write(
        p.join("floor/path_data_files/w.txt"),
        "1000\tTYPE_WAYPOINT\t1.0\t2.0\n1002\tTYPE_ACCELEROMETER\t0\t0\t9.8\t2\n1900\tTYPE_WAYPOINT\t1e39\t2.0\n",
    )
    .unwrap();
    std::fs::write(p.join("keep.jsonl"), "PRECIOUS").unwrap();
    let w = "floor/path_data_files/w.txt";
    let e = fails(&p, &["import", "ilc", w, "--out", "keep.jsonl"]);
    assert!(
        e.contains("w.txt") && e.contains("at t = 0.900 s") && e.contains("nothing written"),
        "{e}"
    );
    assert_eq!(
        std::fs::read_to_string(p.join("keep.jsonl")).unwrap(),
        "PRECIOUS"
    );
}

#[test]
fn a_step_count_trace_replays_without_a_site() {
    let (_d, p) = fixture();
    let out = succeeds(&p, &["replay", "--trace", "t.jsonl"]);
    assert!(out.starts_with("t,x,y,"), "{out}");
    let e = fails(&p, &["replay", "--trace", "t.jsonl", "--mode", "fused"]);
    assert!(e.contains("--site is required"), "{e}");
    // A sample in another unit names its largest component.
    std::fs::write(
        p.join("mg.jsonl"),
        "{\"t\":0,\"type\":\"accel\",\"x\":0.1,\"y\":0.2,\"z\":9810}\n",
    )
    .unwrap();
    let e = fails(&p, &["replay", "--trace", "mg.jsonl"]);
    assert!(e.contains("field `z`"), "{e}");
}

/// Ranging data the site cannot use, and a track that stops long before its truth, are
/// named on standard error instead of passing silently.
#[test]
fn unusable_ranging_and_a_cut_track_are_warned_about() {
    let (_d, p) = fixture();
    let text = std::fs::read_to_string(p.join("t.jsonl")).unwrap();
    std::fs::write(
        p.join("renamed.jsonl"),
        text.replace("\"anchor\":\"A3\"", "\"anchor\":\"0Q\""),
    )
    .unwrap();
    let mut site: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(p.join("s.json")).unwrap()).unwrap();
    site["tof"]["ref0_cycles"]
        .as_object_mut()
        .unwrap()
        .remove("2");
    site["anchors"].as_array_mut().unwrap().truncate(2);
    std::fs::write(p.join("small.json"), site.to_string()).unwrap();
    let err = warns(
        &p,
        &[
            "replay",
            "--site",
            "small.json",
            "--trace",
            "renamed.jsonl",
            "--mode",
            "tof",
            "--out",
            "k.csv",
            "--summary",
            "k.json",
        ],
    );
    assert!(
        err.contains("ranging events name anchor `0Q`, which small.json does not list"),
        "{err}"
    );
    assert!(err.contains("anchor `A4`"), "{err}");
    assert!(
        err.contains("echoes at 2 Mb/s have no tof.ref0_cycles entry"),
        "{err}"
    );
    assert!(
        err.contains("small.json lists 2 anchors; a position fix needs at least 3"),
        "{err}"
    );
    // The full trace's replay says nothing of the kind.
    let mut args = REPLAY.to_vec();
    args.extend(["--mode", "fused", "--out", "f.csv", "--summary", "f.json"]);
    let out = tofu(&p, &args);
    assert!(!String::from_utf8_lossy(&out.stderr).contains("warning"));
    // Times in milliseconds.
    let ms: String = text
        .lines()
        .map(|l| {
            let mut v: serde_json::Value = serde_json::from_str(l).unwrap();
            v["t"] = serde_json::json!(v["t"].as_f64().unwrap() * 1000.0);
            format!("{v}\n")
        })
        .collect();
    std::fs::write(p.join("ms.jsonl"), ms).unwrap();
    let out = tofu(
        &p,
        &[
            "replay",
            "--site",
            "s.json",
            "--trace",
            "ms.jsonl",
            "--out",
            "m.csv",
            "--summary",
            "m.json",
        ],
    );
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("are its times in seconds?"), "{err}");
    // A track of the first 10 s scored against the 30 s walk.
    let track = std::fs::read_to_string(p.join("f.csv")).unwrap();
    let cut: String = track
        .lines()
        .enumerate()
        .filter(|(i, l)| *i == 0 || l.split(',').next().unwrap().parse::<f64>().unwrap() < 10.0)
        .map(|(_, l)| format!("{l}\n"))
        .collect();
    std::fs::write(p.join("cut.csv"), cut).unwrap();
    let out = tofu(
        &p,
        &["evaluate", "--trace", "t.jsonl", "--track", "cut.csv"],
    );
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success() && err.contains("warning: the track ends at"),
        "{err}"
    );
    let out = tofu(&p, &["evaluate", "--trace", "t.jsonl", "--track", "f.csv"]);
    assert!(!String::from_utf8_lossy(&out.stderr).contains("warning"));
    // Every line written twice: each repeat would be used again.
    let twice: String = text.lines().map(|l| format!("{l}\n{l}\n")).collect();
    std::fs::write(p.join("twice.jsonl"), twice).unwrap();
    let err = warns(
        &p,
        &[
            "replay",
            "--site",
            "s.json",
            "--trace",
            "twice.jsonl",
            "--out",
            "w.csv",
            "--summary",
            "w.json",
        ],
    );
    let n = text.lines().filter(|l| !l.trim().is_empty()).count();
    assert!(
        err.contains(&format!(
            "warning: {n} events of twice.jsonl repeat the event before them"
        )),
        "{err}"
    );
    // A walker who stands still for 40 s after the track's end (a pdr track ends at its
    // last step) is no cut track.
    let last = text
        .lines()
        .rfind(|l| l.contains("\"truth\""))
        .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap())
        .unwrap();
    let t_end = last["t"].as_f64().unwrap();
    let mut standing = text.clone();
    for k in 1..=400 {
        let mut row = last.clone();
        row["t"] = serde_json::json!(t_end + 0.1 * k as f64);
        row["x"] = serde_json::json!(last["x"].as_f64().unwrap() + 0.001 * k as f64);
        standing.push_str(&format!("{row}\n"));
    }
    std::fs::write(p.join("standing.jsonl"), standing).unwrap();
    let out = tofu(
        &p,
        &["evaluate", "--trace", "standing.jsonl", "--track", "f.csv"],
    );
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success() && !err.contains("warning"), "{err}");
}

#[test]
fn a_site_in_the_wrong_unit_is_warned_about() {
    let (_d, p) = fixture();
    let site: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(p.join("s.json")).unwrap()).unwrap();
    // Millimetres without heights (heights in mm are refused as implausible), centimetres.
    for (name, scale, keep_z) in [("mm.json", 1000.0, false), ("cm.json", 100.0, true)] {
        let mut s = site.clone();
        for a in s["anchors"].as_array_mut().unwrap() {
            for k in ["x", "y", "z"] {
                let v = a[k].as_f64().unwrap();
                a[k] = serde_json::json!(v * scale);
            }
            if !keep_z {
                a.as_object_mut().unwrap().remove("z");
            }
        }
        std::fs::write(p.join(name), s.to_string()).unwrap();
        for mode in ["tof", "fused"] {
            let err = warns(
                &p,
                &[
                    "replay",
                    "--site",
                    name,
                    "--trace",
                    "t.jsonl",
                    "--mode",
                    mode,
                    "--out",
                    "u.csv",
                    "--summary",
                    "u.json",
                ],
            );
            assert!(
                err.contains("fixes that arrived were not applied"),
                "{name} {mode}: {err}"
            );
            assert!(
                err.contains(&format!("do not fit the anchor positions of {name}"))
                    && err.contains("in metres"),
                "{name} {mode}: {err}"
            );
            let summary: serde_json::Value =
                serde_json::from_str(&std::fs::read_to_string(p.join("u.json")).unwrap()).unwrap();
            let f = &summary["fix_failures"];
            let solver = f["not_converged"].as_u64().unwrap() + f["inconsistent"].as_u64().unwrap();
            assert!(solver > 0 && summary["fixes_applied"] == 0, "{summary}");
        }
    }
    // The site in metres: every fix applied, no failures, no warning.
    let mut args = REPLAY.to_vec();
    args.extend(["--mode", "tof", "--out", "u.csv", "--summary", "u.json"]);
    let out = tofu(&p, &args);
    assert!(!String::from_utf8_lossy(&out.stderr).contains("warning"));
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(p.join("u.json")).unwrap()).unwrap();
    let failures: u64 = summary["fix_failures"]
        .as_object()
        .unwrap()
        .values()
        .map(|v| v.as_u64().unwrap())
        .sum();
    assert!(failures <= 1, "{summary}");
    assert!(summary["fixes_applied"].as_u64().unwrap() > 30, "{summary}");
}

/// The lines of `t.jsonl` that `keep` keeps, mapped by `map`, written to `name`.
fn rewrite(
    p: &Path,
    name: &str,
    keep: impl Fn(&serde_json::Value) -> bool,
    map: impl Fn(&mut serde_json::Value),
) {
    rewrite_from(p, "t.jsonl", name, keep, map);
}

/// The same from the trace `src`.
fn rewrite_from(
    p: &Path,
    src: &str,
    name: &str,
    keep: impl Fn(&serde_json::Value) -> bool,
    map: impl Fn(&mut serde_json::Value),
) {
    let text = std::fs::read_to_string(p.join(src)).unwrap();
    let out: String = text
        .lines()
        .filter_map(|l| {
            let mut v: serde_json::Value = serde_json::from_str(l).unwrap();
            keep(&v).then(|| {
                map(&mut v);
                format!("{v}\n")
            })
        })
        .collect();
    std::fs::write(p.join(name), out).unwrap();
}

#[test]
fn a_gait_fit_from_a_few_steps_or_a_repeated_trace_is_refused() {
    let (_d, p) = fixture();
    let gait = |trace: &str, more: &[&str]| {
        let mut a = vec!["calibrate", "gait", "--site", "s.json", trace];
        a.extend(more);
        a.extend(["--out", "g.json"]);
        a.into_iter().map(String::from).collect::<Vec<_>>()
    };
    let run = |args: Vec<String>, ok: bool| {
        let a: Vec<&str> = args.iter().map(String::as_str).collect();
        if ok {
            warns(&p, &a)
        } else {
            fails(&p, &a)
        }
    };
    // The whole 30 s walk calibrates.
    run(gait("t.jsonl", &[]), true);
    std::fs::remove_file(p.join("g.json")).unwrap();
    // Its first 5 s hold a handful of steps: too few for a fit, and nothing is written.
    rewrite(
        &p,
        "short.jsonl",
        |v| v["t"].as_f64().unwrap() < 5.0,
        |_| {},
    );
    let err = run(gait("short.jsonl", &[]), false);
    assert!(
        err.contains("gait calibration refused, g.json not written")
            && err.contains("at least 10 steps"),
        "{err}"
    );
    // Truth in millimetres: a stride of hundreds of metres is no stride.
    rewrite(
        &p,
        "mm.jsonl",
        |_| true,
        |v| {
            if v["type"] == "truth" && v.get("x").is_some() {
                v["x"] = serde_json::json!(v["x"].as_f64().unwrap() * 1000.0);
                v["y"] = serde_json::json!(v["y"].as_f64().unwrap() * 1000.0);
            }
        },
    );
    let err = run(gait("mm.jsonl", &[]), false);
    assert!(err.contains("outside the plausible 0.3–1.2 m"), "{err}");
    // One walk named twice would count twice.
    let err = run(gait("t.jsonl", &["./t.jsonl"]), false);
    assert!(err.contains("are the same recording"), "{err}");
    // And so would a copy of it.
    std::fs::copy(p.join("t.jsonl"), p.join("copy.jsonl")).unwrap();
    let err = run(gait("t.jsonl", &["copy.jsonl"]), false);
    assert!(
        err.contains("t.jsonl and copy.jsonl hold the same bytes (a copy of one recording)"),
        "{err}"
    );
    assert!(!p.join("g.json").exists());
}

#[test]
fn sensor_units_byte_order_marks_and_flag_variables() {
    let (_d, p) = fixture();
    // An accelerometer in g: warned about.
    rewrite(
        &p,
        "g.jsonl",
        |_| true,
        |v| {
            if v["type"] == "accel" {
                for k in ["x", "y", "z"] {
                    v[k] = serde_json::json!(v[k].as_f64().unwrap() / 9.81);
                }
            }
        },
    );
    let err = warns(
        &p,
        &[
            "replay", "--trace", "g.jsonl", "--mode", "pdr", "--out", "g.csv",
        ],
    );
    assert!(err.contains("is it in g"), "{err}");
    // A negative echo is refused, naming the line and field.
    rewrite(
        &p,
        "neg.jsonl",
        |_| true,
        |v| {
            if v["type"] == "tof" {
                v["cycles"] = serde_json::json!(-5);
            }
        },
    );
    let mut args = vec!["replay", "--site", "s.json", "--trace", "neg.jsonl"];
    args.extend(["--out", "n.csv"]);
    let err = fails(&p, &args);
    assert!(err.contains("field `cycles`: negative"), "{err}");
    // A byte-order mark before the first line is not part of it.
    let text = std::fs::read_to_string(p.join("t.jsonl")).unwrap();
    std::fs::write(p.join("bom.jsonl"), format!("\u{feff}{text}")).unwrap();
    succeeds(
        &p,
        &[
            "replay",
            "--trace",
            "bom.jsonl",
            "--mode",
            "pdr",
            "--out",
            "b.csv",
        ],
    );
    // A line that is not JSON has no field to name.
    std::fs::write(p.join("bad.jsonl"), "{\"t\": \"soon\"}\n").unwrap();
    let err = fails(
        &p,
        &[
            "replay",
            "--trace",
            "bad.jsonl",
            "--mode",
            "pdr",
            "--out",
            "x.csv",
        ],
    );
    assert!(
        err.contains("trace line 1: malformed JSON") && !err.contains("field ``"),
        "{err}"
    );
    // Flags from the environment: 1/0/yes/no, and TOFU_SITE (set for replay) does not
    // trouble evaluate, which reads a site only for its map.
    let run_env = |vars: &[(&str, &str)], args: &[&str]| {
        Command::new(env!("CARGO_BIN_EXE_tofu"))
            .args(args)
            .current_dir(&p)
            .env_clear()
            .envs(vars.iter().copied())
            .output()
            .unwrap()
    };
    let eval = ["evaluate", "--trace", "t.jsonl", "--track", "b.csv"];
    let out = run_env(&[("TOFU_JSON", "1"), ("TOFU_SITE", "s.json")], &eval);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(text.trim_start().starts_with('{'), "{text}");
    let out = run_env(&[("TOFU_JSON", "no")], &eval);
    assert!(out.status.success() && String::from_utf8_lossy(&out.stdout).contains("scored"));
    let out = run_env(&[("TOFU_JSON", "maybe")], &eval);
    assert!(!out.status.success());
    // --laps and --duration-s say two different things.
    let err = fails(
        &p,
        &[
            "simulate",
            "--laps",
            "2",
            "--duration-s",
            "10",
            "--out",
            "l.jsonl",
        ],
    );
    assert!(err.contains("cannot be used with"), "{err}");
}

#[test]
fn each_sweep_run_warns_of_its_failed_fixes() {
    let (_d, p) = fixture();
    // No echo after 10 s: the ondemand requests after it measure nothing.
    rewrite(
        &p,
        "gap.jsonl",
        |v| v["type"] != "tof" || v["t"].as_f64().unwrap() < 10.0,
        |_| {},
    );
    let err = warns(
        &p,
        &[
            "sweep",
            "--site",
            "s.json",
            "--trace",
            "gap.jsonl",
            "--thresholds",
            "0.5",
            "--every-kth",
            "1",
        ],
    );
    assert!(
        err.contains("warning: ondemand at 0.5 m: ") && err.contains("no_measurements"),
        "{err}"
    );
}

/// A temporary directory with `f.json` and `f.jsonl`: a random floor with FTM ranges (seed
/// 2, `secs` long).
fn ftm_fixture(secs: u32) -> (tempfile::TempDir, PathBuf) {
    let d = tempfile::tempdir().unwrap();
    let p = d.path().to_path_buf();
    let secs = secs.to_string();
    succeeds(
        &p,
        &[
            "simulate",
            "--seed",
            "2",
            "--scenario",
            "random-floor-ftm",
            "--duration-s",
            &secs,
            "--site-out",
            "f.json",
            "--out",
            "f.jsonl",
        ],
    );
    (d, p)
}

#[test]
fn ranges_in_centimetres_are_warned_about() {
    let (d, _) = ftm_fixture(20);
    let p = d.path();
    rewrite_from(
        p,
        "f.jsonl",
        "cm.jsonl",
        |_| true,
        |v| {
            if v["type"] == "range" {
                v["distance_m"] = serde_json::json!(v["distance_m"].as_f64().unwrap() * 100.0);
            }
        },
    );
    let replay = |trace: &str| {
        warns(
            p,
            &[
                "replay", "--site", "f.json", "--trace", trace, "--mode", "fused", "--out", "x.csv",
            ],
        )
    };
    let err = replay("cm.jsonl");
    assert!(err.contains("are they in centimetres?"), "{err}");
    assert!(!replay("f.jsonl").contains("centimetres"));
}

#[test]
fn per_device_biases_for_no_device_of_the_trace_are_warned_about() {
    let (d, _) = ftm_fixture(10);
    let p = d.path();
    rewrite_from(
        p,
        "f.jsonl",
        "m2.jsonl",
        |_| true,
        |v| {
            if v["type"] == "range" {
                v["device"] = serde_json::json!("M2");
            }
        },
    );
    let mut site: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(p.join("f.json")).unwrap()).unwrap();
    site["anchors"][0]["bias_by_device_m"] = serde_json::json!({"m2": 1.5});
    std::fs::write(p.join("m.json"), site.to_string()).unwrap();
    let args = [
        "replay", "--site", "m.json", "--trace", "m2.jsonl", "--mode", "fused", "--out", "x.csv",
    ];
    let err = warns(p, &args);
    assert!(
        err.contains("device `m2` in bias_by_device_m, the trace `M2`"),
        "{err}"
    );
    assert!(err.contains("none applies"), "{err}");
    // Named as the trace names it: nothing to say.
    site["anchors"][0]["bias_by_device_m"] = serde_json::json!({"M2": 1.5, "M1": 0.5});
    std::fs::write(p.join("m.json"), site.to_string()).unwrap();
    assert!(!warns(p, &args).contains("bias_by_device_m"));
}

#[test]
fn sweep_takes_the_range_bias_prior_as_replay_does() {
    let d = tempfile::tempdir().unwrap();
    let p = d.path();
    // FTM anchors whose biases are not in the site file: the EKF's bias states matter.
    succeeds(
        p,
        &[
            "simulate",
            "--seed",
            "3",
            "--scenario",
            "random-floor-ftm",
            "--duration-s",
            "60",
            "--site-out",
            "s.json",
            "--out",
            "t.jsonl",
        ],
    );
    let fused_mean = |bias: &str| -> f64 {
        let out = succeeds(
            p,
            &[
                "sweep",
                "--site",
                "s.json",
                "--trace",
                "t.jsonl",
                "--thresholds",
                "1",
                "--every-kth",
                "1",
                "--json",
                &format!("--range-bias-std-m={bias}"),
            ],
        );
        let v: serde_json::Value = serde_json::from_str(&out).unwrap();
        v["fused_every_kth"][0]["mean_m"].as_f64().unwrap()
    };
    let (off, on) = (fused_mean("0"), fused_mean("1.5"));
    assert!(on < 0.5 * off, "bias states on {on} m, off {off} m");
    let e = fails(
        p,
        &[
            "sweep",
            "--site",
            "s.json",
            "--trace",
            "t.jsonl",
            "--range-bias-std-m=-1",
        ],
    );
    assert!(e.contains("--range-bias-std-m must be"), "{e}");
}

#[test]
fn a_dash_names_standard_output() {
    let (_d, p) = fixture();
    let mut args = REPLAY.to_vec();
    args.extend(["--mode", "fused", "--out", "-", "--summary", "sum.json"]);
    let out = succeeds(&p, &args);
    assert!(
        out.starts_with("t,x,y,cov_xx,cov_xy,cov_yy,source,steps"),
        "{out}"
    );
    assert!(!p.join("-").exists(), "no file named -");
    let mut args = REPLAY.to_vec();
    args.extend(["--mode", "fused", "--out", "t.csv", "--summary", "-"]);
    let out = succeeds(&p, &args);
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert!(v["fixes_applied"].as_u64().unwrap() > 0, "{v}");
    assert!(!p.join("-").exists());
}
