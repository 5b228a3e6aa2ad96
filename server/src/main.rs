//! `tofu`: the command line (`tofu --help`).

fn main() -> std::process::ExitCode {
    let cli = tofu::cli::parse();
    match tofu::cli::run(cli) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        // The reader of a pipe has gone (`tofu sweep … | head -1`): what it wanted it got.
        Err(e) if tofu::cli::is_broken_pipe(&e) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            // Never a panic, even with standard error closed.
            use std::io::Write as _;
            let _ = writeln!(std::io::stderr(), "error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
