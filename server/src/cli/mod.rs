//! Command-line interface: argument definitions (clap) and one module per command.
//! Every flag also reads an environment variable `TOFU_<FLAG>` (DESIGN.md).

/// `print!` that returns an error instead of panicking when standard output is gone (the
/// reader of `tofu sweep … | head -1` has exited); `main` then ends quietly.
macro_rules! out {
    ($($arg:tt)*) => {
        $crate::cli::write_stdout(format_args!($($arg)*))?
    };
}

/// `println!` that returns an error instead of panicking; see `out!`.
macro_rules! outln {
    ($($arg:tt)*) => {
        $crate::cli::write_stdout(format_args!("{}\n", format_args!($($arg)*)))?
    };
}

pub mod calibrate;
pub mod evaluate;
pub mod files;
pub mod import;
pub mod monte_carlo;
pub mod replay;
pub mod serve;
pub mod simulate;
pub mod sweep;

use clap::{Parser, Subcommand};

/// Tofu: indoor positioning by pedestrian dead reckoning fused with Wi-Fi time-of-flight.
#[derive(Debug, Parser)]
#[command(name = "tofu", version, about, long_about = None)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Replay a trace through the tracker and write the track (TRACK.csv) and a summary.
    Replay(replay::ReplayArgs),
    /// Score a track against the ground truth of its trace.
    Evaluate(evaluate::EvaluateArgs),
    /// Convert a public recording into a Tofu trace (and site).
    #[command(subcommand)]
    Import(import::ImportCommand),
    /// Accuracy against ranging traffic: sweep the on-demand threshold.
    Sweep(sweep::SweepArgs),
    /// Calibrate a site file from recordings with ground truth.
    #[command(subcommand)]
    Calibrate(calibrate::CalibrateCommand),
    /// Generate a seeded site and trace (walker, phone sensors, ToF/FTM, GPS) and print
    /// what was injected and the posterior Cramér–Rao bound.
    Simulate(simulate::SimulateArgs),
    /// Run the REST server (SQLite store, ranging cycles, fixes, web app; `--demo`: the
    /// virtual testbed).
    Serve(serve::ServeArgs),
}

/// Runs a parsed command line.
pub fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Replay(a) => replay::run(a),
        Command::Evaluate(a) => evaluate::run(a),
        Command::Import(c) => import::run(c),
        Command::Calibrate(c) => calibrate::run(c),
        Command::Sweep(a) => sweep::run(a),
        Command::Simulate(a) => simulate::run(a),
        Command::Serve(a) => serve::run(a),
    }
    .map_err(with_flag_names)
}

/// The core's options as this command line spells them (flag and environment variable).
const FLAGS: [(&str, &str); 4] = [
    ("threshold_m", "--threshold-m (TOFU_THRESHOLD_M)"),
    ("cycle_s", "--cycle-s (TOFU_CYCLE_S)"),
    (
        "network_delay_s",
        "--network-delay-s (TOFU_NETWORK_DELAY_S)",
    ),
    (
        "range_bias_std_m",
        "--range-bias-std-m (TOFU_RANGE_BIAS_STD_M)",
    ),
];

/// A core option error names the core's field (`option cycle_s`); on the command line it
/// names the flag to change.
fn with_flag_names(e: anyhow::Error) -> anyhow::Error {
    let Some(tofu_core::CoreError::BadOption { option, message }) =
        e.downcast_ref::<tofu_core::CoreError>()
    else {
        return e;
    };
    let named: Vec<&str> = option
        .split(" + ")
        .map(|o| FLAGS.iter().find(|f| f.0 == o).map_or(o, |f| f.1))
        .collect();
    anyhow::anyhow!("{}: {message}", named.join(" + "))
}

/// Writes to standard output and flushes.
pub fn write_stdout(args: std::fmt::Arguments) -> std::io::Result<()> {
    use std::io::Write;
    let mut o = std::io::stdout().lock();
    o.write_fmt(args)?;
    o.flush()
}

/// True when `e` comes from writing to a pipe whose reader has gone.
pub fn is_broken_pipe(e: &anyhow::Error) -> bool {
    e.chain().any(|c| {
        c.downcast_ref::<std::io::Error>()
            .is_some_and(|io| io.kind() == std::io::ErrorKind::BrokenPipe)
    })
}
