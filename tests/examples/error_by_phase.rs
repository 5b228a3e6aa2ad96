//! Where along the walk the fused filter's error lies (simulated thesis testbed, 20 seeds, the
//! scenario as `tofu simulate` makes it): every truth row (10 Hz) is scored against the latest
//! estimate, as `tofu evaluate` does, and split by what the walker was doing then:
//! - the first 20 s (convergence from the first fix);
//! - standing (a planned stop, before the first step or after the last), further split by
//!   the time into the stop;
//! - turning (the body heading changes by more than 15° across ±1.5 s);
//! - walking straight, further split by the phase within the step (0 at a heel strike).
//!
//! Errors are decomposed along and across the body heading (along > 0: the estimate ahead).
//!
//! `cargo run --release -p tofu-tests --example error_by_phase [RUNS]`
use std::f64::consts::PI;

use tofu_core::evaluate::{evaluate, truth_positions};
use tofu_core::replay::{replay, Mode, ReplayOptions};
use tofu_core::sim::{simulate, Scenario, SimOptions};

/// Sums of one group's errors.
#[derive(Default, Clone, Copy)]
struct Acc {
    n: f64,
    sq: f64,
    along: f64,
    along_sq: f64,
    across_sq: f64,
}

impl Acc {
    fn add(&mut self, along: f64, across: f64) {
        self.n += 1.0;
        self.sq += along * along + across * across;
        self.along += along;
        self.along_sq += along * along;
        self.across_sq += across * across;
    }
    fn line(&self) -> String {
        let n = self.n.max(1.0);
        format!(
            "RMSE {:.3} m, along {:.3} (mean {:+.3}), across {:.3}, {} rows",
            (self.sq / n).sqrt(),
            (self.along_sq / n).sqrt(),
            self.along / n,
            (self.across_sq / n).sqrt(),
            self.n
        )
    }
}

fn main() {
    let runs: u64 = tofu_tests::first_arg_or(20);
    let opts = ReplayOptions {
        mode: Mode::Fused,
        ..ReplayOptions::default()
    };
    let names = ["first 20 s", "standing", "turning", "straight"];
    let mut groups = [Acc::default(); 4];
    let mut by_stop_s = [Acc::default(); 6];
    let mut by_phase = [Acc::default(); 5];
    let (mut inside, mut cov_rows) = (0.0, 0.0);
    for seed in 1..=runs {
        let sim = simulate(seed, Scenario::ThesisTestbed, &SimOptions::default());
        let out = replay(&sim.events, &sim.site, &opts).expect("replay of a simulated run");
        let ev = evaluate(&sim.events, &out.rows);
        inside += ev.coverage_2sigma.unwrap_or(0.0) * ev.coverage_rows as f64;
        cov_rows += ev.coverage_rows as f64;
        let plan = &sim.truth.plan;
        let rows = &out.rows;
        let mut j = 0;
        for (t, x, y) in truth_positions(&sim.events) {
            while j < rows.len() && rows[j].t <= t {
                j += 1;
            }
            let Some(r) = j.checked_sub(1).map(|i| &rows[i]) else {
                continue;
            };
            let (ex, ey) = (r.x - x, r.y - y);
            let (psi, _) = plan.heading_at(t);
            let along = ex * psi.sin() + ey * psi.cos();
            let across = -ex * psi.cos() + ey * psi.sin();
            let stop = plan
                .stops
                .iter()
                .find(|s| t >= s.t_start_s && t <= s.t_end_s);
            let standing = stop.is_some()
                || plan.steps.first().is_none_or(|s| t < s.t_start_s)
                || plan.steps.last().is_none_or(|s| t > s.t_s);
            let turn = (plan.heading_at(t + 1.5).0 - plan.heading_at(t - 1.5).0 + PI)
                .rem_euclid(2.0 * PI)
                - PI;
            let g = if t < 20.0 {
                0
            } else if standing {
                1
            } else if turn.abs() > 15f64.to_radians() {
                2
            } else {
                3
            };
            groups[g].add(along, across);
            if let (1, Some(s)) = (g, stop) {
                by_stop_s[((t - s.t_start_s) as usize).min(5)].add(along, across);
            }
            let k = plan.steps.partition_point(|s| s.t_s <= t);
            if g == 3 && k > 0 && k < plan.steps.len() {
                let (a, b) = (plan.steps[k - 1].t_s, plan.steps[k].t_s);
                by_phase[(((t - a) / (b - a)) * 5.0).clamp(0.0, 4.0) as usize].add(along, across);
            }
        }
    }
    let all: f64 = groups.iter().map(|g| g.sq).sum();
    let n_all: f64 = groups.iter().map(|g| g.n).sum();
    println!(
        "fused, thesis testbed, {runs} seeds: RMSE {:.3} m over {n_all} truth rows, 2-sigma coverage {:.1} %",
        (all / n_all).sqrt(),
        100.0 * inside / cov_rows
    );
    for (name, g) in names.iter().zip(&groups) {
        println!(
            "{name:11} {:5.1} % of rows, {:5.1} % of the squared error: {}",
            100.0 * g.n / n_all,
            100.0 * g.sq / all,
            g.line()
        );
    }
    for (i, g) in by_stop_s.iter().enumerate() {
        let to = if i == 5 {
            "+".to_string()
        } else {
            format!("-{}", i + 1)
        };
        println!("  standing, {i}{to} s into a stop: {}", g.line());
    }
    for (i, g) in by_phase.iter().enumerate() {
        println!(
            "  straight, step phase {:.1}-{:.1}: {}",
            0.2 * i as f64,
            0.2 * (i + 1) as f64,
            g.line()
        );
    }
}
