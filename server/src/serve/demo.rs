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

/// All demo walkers.
pub struct Demo {
    seed: u64,
    scenario: Scenario,
    walkers: Mutex<HashMap<String, Arc<DemoWalker>>>,
    next_stream: Mutex<u64>,
}

/// RNG streams of the virtual anchors: far from the simulator's own (1–13), one pair per
/// walker started, so two devices' echoes are independent.
const VIRTUAL_STREAM_BASE: u64 = 1 << 32;

impl Demo {
    /// Walkers of (seed, scenario).
    pub fn new(seed: u64, scenario: Scenario) -> Self {
        Self {
            seed,
            scenario,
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
        self.walkers
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .insert(device.to_string(), w.clone());
        w
    }

    /// `device`'s walker, started now if it has none.
    pub fn walker(&self, device: &str, now_unix: f64) -> Arc<DemoWalker> {
        let have = self
            .walkers
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .get(device)
            .cloned();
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
