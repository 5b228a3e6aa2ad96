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

/// Parses the process's command line (exiting with clap's message on a bad one), and
/// notes which of `replay`'s options were given, for its warnings about ignored ones.
pub fn parse() -> Cli {
    use clap::{CommandFactory, FromArgMatches};
    let matches = Cli::command().get_matches();
    let mut cli = Cli::from_arg_matches(&matches).unwrap_or_else(|e| e.exit());
    if let (Command::Replay(a), Some(("replay", m))) = (&mut cli.command, matches.subcommand()) {
        a.given = m
            .ids()
            .filter(|id| {
                matches!(
                    m.value_source(id.as_str()),
                    Some(clap::parser::ValueSource::CommandLine)
                        | Some(clap::parser::ValueSource::EnvVariable)
                )
            })
            .map(|id| id.to_string())
            .collect();
    }
    cli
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
const FLAGS: [(&str, &str); 5] = [
    ("threshold_m", "--threshold-m (TOFU_THRESHOLD_M)"),
    ("filter", "--filter (TOFU_FILTER)"),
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
    let named: Vec<&str> = option.split(" + ").map(flag_name).collect();
    anyhow::anyhow!("{}: {message}", named.join(" + "))
}

/// The flag and environment variable of a core option's field name (the name itself when
/// this command line has no such flag).
pub fn flag_name(field: &str) -> &str {
    FLAGS.iter().find(|f| f.0 == field).map_or(field, |f| f.1)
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
