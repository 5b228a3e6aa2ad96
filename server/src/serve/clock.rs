//! The server's clock (Unix seconds): the system clock, or a manual one for tests, so a
//! virtual-testbed walk can be driven faster than real time.

use std::future::Future;
use std::pin::Pin;
use std::sync::Mutex;
use std::time::{SystemTime, UNIX_EPOCH};

/// A future that completes at a clock time.
pub type Sleep = Pin<Box<dyn Future<Output = ()> + Send>>;

/// Unix time and waiting.
pub trait Clock: Send + Sync {
    /// Now, Unix s.
    fn now(&self) -> f64;
    /// Completes when `now() ≥ t_unix`.
    fn sleep_until(&self, t_unix: f64) -> Sleep;
}

/// The system clock with tokio timers.
#[derive(Debug, Default)]
pub struct SystemClock;

impl Clock for SystemClock {
    fn now(&self) -> f64 {
        SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map_or(0.0, |d| d.as_secs_f64())
    }
    fn sleep_until(&self, t_unix: f64) -> Sleep {
        let dt = (t_unix - self.now()).clamp(0.0, 3600.0);
        Box::pin(tokio::time::sleep(std::time::Duration::from_secs_f64(dt)))
    }
}

/// A clock that moves only when told to, or when something sleeps on it (then it jumps to
/// the wake-up time at once). Times never go backwards.
#[derive(Debug)]
pub struct ManualClock(Mutex<f64>);

impl ManualClock {
    /// Starts at `t_unix`.
    pub fn new(t_unix: f64) -> Self {
        Self(Mutex::new(t_unix))
    }
    /// Moves to `t_unix` if that is later than now.
    pub fn advance_to(&self, t_unix: f64) {
        let mut g = self.0.lock().unwrap_or_else(|e| e.into_inner());
        if t_unix > *g {
            *g = t_unix;
        }
    }
}

impl Clock for ManualClock {
    fn now(&self) -> f64 {
        *self.0.lock().unwrap_or_else(|e| e.into_inner())
    }
    fn sleep_until(&self, t_unix: f64) -> Sleep {
        self.advance_to(t_unix);
        Box::pin(std::future::ready(()))
    }
}
