//! The virtual testbed (`tofu serve --demo`): one simulated walker per device, exactly the
//! walk of `tofu simulate --seed N --scenario NAME`, and virtual anchors that answer a
//! ranging cycle with echoes drawn by the simulator's own noise model
//! (`tofu_core::sim::echoes::tof_cycle`) for the walker's true position at each echo's time.

use std::collections::HashMap;
use std::sync::{Arc, Mutex};

use tofu_core::sim::echoes::{distance_3d, ftm_range, tof_cycle, InjectedCounts};
use tofu_core::sim::rng::SimRng;
use tofu_core::sim::{RangingTruth, Scenario, SimOptions, Walker};
use tofu_core::trace::{EventKind, RangeMeasurement, TofEcho};

/// One device's walker.
pub struct DemoWalker {
    /// Unix time the walk started (walk t = now − start).
    pub start_unix: f64,
    /// The walker before any event was drawn (cloned for streams; its plan is the truth).
    pub walker: Walker,
    rng: Mutex<(SimRng, SimRng)>,
}

/// What virtual anchors measured in one cycle (Unix times).
#[derive(Debug, Default, Clone)]
pub struct VirtualCycle {
    /// Raw echoes.
    pub echoes: Vec<(f64, TofEcho)>,
    /// Converted ranges (FTM scenarios).
    pub ranges: Vec<(f64, RangeMeasurement)>,
}

/// Most walkers kept in memory (≈ 50–100 KB each). Past it, starting a walker drops the
/// one used least recently; that device's walk starts again if it comes back.
pub const MAX_WALKERS: usize = 2000;

/// All demo walkers.
pub struct Demo {
    seed: u64,
    scenario: Scenario,
    max_walkers: usize,
    /// Each device's walker and when it was last used, Unix s.
    walkers: Mutex<HashMap<String, (Arc<DemoWalker>, f64)>>,
    next_stream: Mutex<u64>,
}

/// RNG streams of the virtual anchors: far from the simulator's own (1–13), one pair per
/// walker started, so two devices' echoes are independent.
const VIRTUAL_STREAM_BASE: u64 = 1 << 32;

impl Demo {
    /// Walkers of (seed, scenario), at most [`MAX_WALKERS`] kept.
    pub fn new(seed: u64, scenario: Scenario) -> Self {
        Self::with_max_walkers(seed, scenario, MAX_WALKERS)
    }

    /// Walkers of (seed, scenario), at most `max_walkers` (≥ 1) kept.
    pub fn with_max_walkers(seed: u64, scenario: Scenario, max_walkers: usize) -> Self {
        Self {
            seed,
            scenario,
            max_walkers: max_walkers.max(1),
            walkers: Mutex::new(HashMap::new()),
            next_stream: Mutex::new(0),
        }
    }

    /// Starts (or restarts) `device`'s walker at `now_unix`.
    pub fn start(&self, device: &str, now_unix: f64) -> Arc<DemoWalker> {
        let k = {
            let mut n = self.next_stream.lock().unwrap_or_else(|e| e.into_inner());
            *n += 1;
            *n
        };
        let base = VIRTUAL_STREAM_BASE + 2 * k;
        let w = Arc::new(DemoWalker {
            start_unix: now_unix,
            walker: Walker::new(self.seed, self.scenario, &SimOptions::default()),
            rng: Mutex::new((
                SimRng::new(self.seed, base),
                SimRng::new(self.seed, base + 1),
            )),
        });
        let mut walkers = self.walkers.lock().unwrap_or_else(|e| e.into_inner());
        walkers.insert(device.to_string(), (w.clone(), now_unix));
        // One walker was added, so at most one is over the cap.
        if walkers.len() > self.max_walkers {
            let oldest = walkers
                .iter()
                .filter(|(d, _)| d.as_str() != device)
                .min_by(|a, b| a.1 .1.total_cmp(&b.1 .1))
                .map(|(d, _)| d.clone());
            if let Some(d) = oldest {
                walkers.remove(&d);
            }
        }
        w
    }

    /// Drops `device`'s walker (the device was forgotten).
    pub fn forget(&self, device: &str) {
        self.walkers
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .remove(device);
    }

    /// True while `walk` is still `device`'s walker (no later `start` replaced it, nor was
    /// it dropped), and marks it used at `now_unix`. A walk stream ends once this is false:
    /// the fixes then range another walk, so its lines would no longer match them.
    pub fn is_current(&self, device: &str, walk: &Arc<DemoWalker>, now_unix: f64) -> bool {
        let mut walkers = self.walkers.lock().unwrap_or_else(|e| e.into_inner());
        match walkers.get_mut(device) {
            Some((w, used)) if Arc::ptr_eq(w, walk) => {
                *used = used.max(now_unix);
                true
            }
            _ => false,
        }
    }

    /// `device`'s walker, started now if it has none.
    pub fn walker(&self, device: &str, now_unix: f64) -> Arc<DemoWalker> {
        let have = self
            .walkers
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .get_mut(device)
            .map(|(w, used)| {
                *used = used.max(now_unix);
                w.clone()
            });
        have.unwrap_or_else(|| self.start(device, now_unix))
    }

    /// The virtual anchors' answers to a cycle [t0, t0 + cycle_s) (Unix s) for `device`.
    pub fn cycle(&self, device: &str, t0_unix: f64, cycle_s: f64) -> VirtualCycle {
        let dw = self.walker(device, t0_unix);
        let truth = dw.walker.truth();
        let anchors = &dw.walker.site().anchors;
        let t0 = (t0_unix - dw.start_unix).max(0.0);
        let mut g = dw.rng.lock().unwrap_or_else(|e| e.into_inner());
        let (dropout, echo) = &mut *g;
        // Same dropout model as the simulator: an anchor misses a whole cycle.
        let answering: Vec<bool> = anchors
            .iter()
            .map(|_| !dropout.chance(truth.dropout_prob))
            .collect();
        let mut out = VirtualCycle::default();
        match &truth.ranging {
            RangingTruth::Tof(noise) => {
                let mut evs = Vec::new();
                let mut counts = InjectedCounts::default();
                tof_cycle(
                    echo,
                    noise,
                    anchors,
                    &answering,
                    &truth.plan,
                    t0,
                    cycle_s,
                    f64::INFINITY,
                    &mut counts,
                    &mut evs,
                );
                out.echoes = evs
                    .into_iter()
                    .filter_map(|(t, k)| match k {
                        EventKind::Tof(e) => Some((dw.start_unix + t, e)),
                        _ => None,
                    })
                    .collect();
            }
            RangingTruth::Ftm(noise) => {
                // One range per anchor per FTM period, at random times in the cycle.
                let n = ((cycle_s / noise.period_s.max(0.01)).round() as usize).max(1);
                for (i, a) in anchors.iter().enumerate() {
                    if !answering[i] {
                        continue;
                    }
                    for _ in 0..n {
                        let t = t0 + cycle_s * echo.uniform();
                        let d = distance_3d(truth.plan.position_at(t), a);
                        let (dist, std, _, _) = ftm_range(echo, noise, &a.id, d);
                        out.ranges.push((
                            dw.start_unix + t,
                            RangeMeasurement {
                                anchor: a.id.clone(),
                                distance_m: dist,
                                std_m: std,
                                device: None,
                            },
                        ));
                    }
                }
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tofu_core::sim::echoes::distance_3d;

    #[test]
    fn past_the_cap_the_least_recently_used_walker_is_dropped() {
        let demo = Demo::with_max_walkers(3, Scenario::ThesisTestbed, 2);
        let a = demo.start("a", 100.0);
        let b = demo.start("b", 101.0);
        // "a" is used after "b", so "b" is the least recently used when "c" starts.
        assert!(Arc::ptr_eq(&demo.walker("a", 102.0), &a));
        demo.start("c", 103.0);
        assert!(Arc::ptr_eq(&demo.walker("a", 104.0), &a), "a was dropped");
        // "b" comes back to a new walk (which drops "c", now the least recently used).
        let b2 = demo.walker("b", 105.0);
        assert!(!Arc::ptr_eq(&b2, &b));
        assert_eq!(b2.start_unix, 105.0);
        assert_eq!(demo.walkers.lock().unwrap().len(), 2);
        assert!(demo.walkers.lock().unwrap().contains_key("a"));
    }

    #[test]
    fn virtual_echoes_follow_the_walker_in_the_cycle_window() {
        let demo = Demo::new(3, Scenario::ThesisTestbed);
        let t_start = 1.7e9;
        let dw = demo.start("d", t_start);
        let site = dw.walker.site().clone();
        let mpc = site.tof.metres_per_cycle();
        let t0 = t_start + 30.0;
        let vc = demo.cycle("d", t0, 0.8);
        assert!(vc.ranges.is_empty());
        assert!(
            vc.echoes.len() >= 5 * 40 && vc.echoes.len() <= 8 * 40,
            "{}",
            vc.echoes.len()
        );
        assert!(vc
            .echoes
            .iter()
            .all(|(t, _)| (t0..t0 + 0.8 + 1e-9).contains(t)));
        // Per anchor, the median echo at 11 Mb/s sits near the true 3D distance.
        let truth = dw.walker.truth();
        for a in &site.anchors {
            let mut c: Vec<f64> = vc
                .echoes
                .iter()
                .filter(|(_, e)| e.anchor == a.id && e.rate_mbps == 11.0)
                .map(|(_, e)| e.cycles)
                .collect();
            if c.is_empty() {
                continue; // dropout
            }
            c.sort_by(f64::total_cmp);
            let d_true = distance_3d(truth.position_at(30.4), a);
            let ref0 = site.tof.ref0_for(11.0).unwrap();
            let d = (c[c.len() / 2] - ref0) * mpc;
            assert!((d - d_true).abs() < 4.0, "{}: {d:.2} vs {d_true:.2}", a.id);
        }
        // A second device has its own walker and echo stream.
        let other = demo.cycle("e", t0, 0.8);
        assert_ne!(other.echoes, vc.echoes);
    }
}
