//! The `tofu` command line and server, as a library so that `tofu-tests` can call the
//! importers and commands directly.

/// `eprintln!` that never panics: a closed standard error (`tofu sweep … 2>&1 | head -1`,
/// whose reader has gone) loses the message instead of ending the command with a panic
/// (exit code 101).
macro_rules! errln {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        let _ = writeln!(std::io::stderr(), $($arg)*);
    }};
}

/// `eprint!` that never panics; see `errln!`.
macro_rules! errprint {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        let _ = write!(std::io::stderr(), $($arg)*);
    }};
}

pub mod cli;
pub mod import;
pub mod plot;
pub mod serve;
pub mod site_fields;
