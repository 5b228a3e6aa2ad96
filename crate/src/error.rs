//! The core's error types. Each variant names its cause; the message says what to fix.

use thiserror::Error;

/// A trace line that could not be read.
#[derive(Debug, Clone, PartialEq, Error)]
#[error("trace line {line}: {}{message}", field_label(.field))]
pub struct TraceError {
    /// 1-based line number in the trace file.
    pub line: usize,
    /// The offending field (empty when the whole line is malformed).
    pub field: String,
    /// What is wrong with it.
    pub message: String,
}

/// "field `x`: ", or nothing for a line malformed as a whole.
fn field_label(field: &str) -> String {
    if field.is_empty() {
        String::new()
    } else {
        format!("field `{field}`: ")
    }
}

impl TraceError {
    /// Builds an error for `line` and `field`.
    pub fn new(line: usize, field: &str, message: &str) -> Self {
        Self {
            line,
            field: field.to_string(),
            message: message.to_string(),
        }
    }

    /// What is wrong, without the line: "field `x`: message" (the message alone for a line
    /// malformed as a whole), for a caller that names the place its own way.
    pub fn what(&self) -> String {
        format!("{}{}", field_label(&self.field), self.message)
    }
}

/// Errors of the core outside trace parsing.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum CoreError {
    /// The site file is not valid JSON or misses a required field.
    #[error("site file: {0}")]
    SiteJson(String),
    /// A site field has an impossible value.
    #[error("site file: field `{field}`: {message}")]
    SiteField {
        /// Dotted path of the field, e.g. `anchors[2].x`.
        field: String,
        /// What is wrong with it.
        message: String,
    },
    /// A trace could not be read.
    #[error(transparent)]
    Trace(#[from] TraceError),
    /// A replay or calibration option is out of range.
    #[error("option `{option}`: {message}")]
    BadOption {
        /// Option name as on the command line (`threshold_m`).
        option: String,
        /// What is wrong with it.
        message: String,
    },
    /// A TRACK.csv line that could not be read (a missing column, a value that is not a
    /// finite number, a row that goes back in time).
    #[error("track line {line}: {message}")]
    TrackLine {
        /// 1-based line number in the track file.
        line: usize,
        /// What is wrong with it.
        message: String,
    },
    /// Track rows out of time order: scoring takes the latest row at or before each truth
    /// position, so rows must be sorted by `t`.
    #[error("track row {row} (0-based) at t = {t_s} s goes back in time from {prev_t_s} s: sort the rows by time")]
    UnsortedTrack {
        /// Index of the row that goes back in time.
        row: usize,
        /// Its time, s.
        t_s: f64,
        /// Time of the row before it, s.
        prev_t_s: f64,
    },
    /// A track and a trace that give no error to score; the message says why.
    #[error("nothing to score: {0}")]
    NothingToScore(String),
    /// Not enough data to do what was asked (e.g. fit a gait profile from no steps).
    #[error("not enough data: {0}")]
    NotEnoughData(String),
    /// A measurement handed to the core has an impossible value (a latitude beyond ±90°,
    /// a non-finite time); it was not used.
    #[error("{field}: {message}")]
    BadMeasurement {
        /// The measurement and field, e.g. `gps.lat`.
        field: String,
        /// What is wrong with it.
        message: String,
    },
}
