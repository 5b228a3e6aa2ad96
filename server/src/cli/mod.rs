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
