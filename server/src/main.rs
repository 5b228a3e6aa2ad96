//! `tofu`: replay, evaluate, import, calibrate (more to come: simulate, sweep, serve).

use clap::Parser;

fn main() -> std::process::ExitCode {
    let cli = tofu::cli::Cli::parse();
    match tofu::cli::run(cli) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
