//! The request side of the on-demand policy, shared by every fusion filter: never two
//! requests at once, a minimum interval between requests, and a timeout after which a
//! pending request counts as lost (dead reckoning goes on and the tracker may ask again).
//! Whether the uncertainty calls for a fix is the filter's own question.

/// Largest on-demand threshold on the 1-sigma semi-major axis, m: above a kilometre a
/// threshold never asks for a fix in any building (only the first position is asked for).
pub const MAX_THRESHOLD_M: f64 = 1000.0;

/// True for a usable on-demand threshold, m: a number in (0, [`MAX_THRESHOLD_M`]].
pub fn is_threshold_m(threshold_m: f64) -> bool {
    threshold_m > 0.0 && threshold_m <= MAX_THRESHOLD_M
}

/// What a threshold must be, for error messages.
pub const THRESHOLD_M_RULE: &str = "must be a positive number of metres, at most 1000";

/// Bookkeeping of fix requests.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct FixRequests {
    pending_since: Option<f64>,
    last_request_t: Option<f64>,
    requested: u64,
}

impl FixRequests {
    /// True when a request may be sent at `t` (s): none pending (a pending one older than
    /// `timeout_s` is dropped) and none sent in the last `min_interval_s`.
    pub fn may_request(&mut self, t: f64, min_interval_s: f64, timeout_s: f64) -> bool {
        if let Some(p) = self.pending_since {
            if t - p < timeout_s {
                return false;
            }
            self.pending_since = None; // timed out: dead reckoning goes on, ask again
        }
        !self.last_request_t.is_some_and(|l| t - l < min_interval_s)
    }

    /// Records a request sent at `t`.
    pub fn requested(&mut self, t: f64) {
        self.pending_since = Some(t);
        self.last_request_t = Some(t);
        self.requested += 1;
    }

    /// The pending request was answered or failed.
    pub fn settled(&mut self) {
        self.pending_since = None;
    }

    /// Seconds since the last request at `t` (infinite before the first).
    pub fn since_last_s(&self, t: f64) -> f64 {
        self.last_request_t.map_or(f64::INFINITY, |l| t - l)
    }

    /// Requests sent so far.
    pub fn count(&self) -> u64 {
        self.requested
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_at_a_time_with_interval_and_timeout() {
        let mut r = FixRequests::default();
        assert!(r.may_request(0.0, 1.0, 5.0));
        r.requested(0.0);
        assert!(!r.may_request(3.0, 1.0, 5.0), "pending");
        assert!(r.may_request(5.0, 1.0, 5.0), "timed out");
        r.requested(5.0);
        r.settled();
        assert!(!r.may_request(5.5, 1.0, 5.0), "minimum interval");
        assert!(r.may_request(6.0, 1.0, 5.0));
        assert_eq!(r.count(), 2);
    }
}
