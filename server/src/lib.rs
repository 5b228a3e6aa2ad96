//! The `tofu` command line and server, as a library so that `tofu-tests` can call the
//! importers and commands directly.

pub mod cli;
pub mod import;
pub mod plot;
pub mod serve;
pub mod site_fields;
