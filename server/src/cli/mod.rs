//! Command-line interface: argument definitions (clap) and one module per command.
//! Every flag also reads an environment variable `TOFU_<FLAG>` (DESIGN.md).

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
