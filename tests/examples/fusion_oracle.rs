//! Is the posterior CRB of the simulated testbed attainable, and what keeps the tracker from
//! it? Method: `tests/src/fusion_oracle.rs`.
//!
//! `cargo run --release -p tofu-tests --example fusion_oracle [RUNS]` (default 20 seeds).

use tofu_tests::fusion_oracle::{
    bearing_rms_rad, prepare, prepare_with, stage, stage_gait_unknown, stage_tuned, Bearing,
    InStep, Stride, Tuning, ALL_PHONE_ERRORS_OFF,
};

fn main() {
    let runs: u64 = tofu_tests::first_arg_or(20);
    let data: Vec<_> = (1..=runs).map(prepare).collect();
    let bound = data.iter().map(|r| r.bound_m).sum::<f64>() / runs as f64;
    let (at, mid) = bearing_rms_rad(&data);
    println!(
        "thesis-testbed, seeds 1..={runs}, phone errors off, true heel strikes; PCRB {bound:.3} m\n\
         front-end bearing vs the body heading during the step, RMS: at the strike {:.1}°, \
         half a period before it {:.1}°\n",
        at.to_degrees(),
        mid.to_degrees()
    );
    println!(
        "{:<10} {:<10} {:<10} {:>8} {:>10}",
        "bearing", "stride", "in-step", "rmse_m", "rmse/pcrb"
    );
    use Bearing as B;
    use InStep as I;
    use Stride as S;
    for (b, s, i) in [
        (B::Truth, S::Truth, I::None),
        (B::Truth, S::Truth, I::Exact),
        (B::Truth, S::Truth, I::LookAhead),
        (B::Truth, S::Truth, I::Causal),
        (B::Strike, S::Truth, I::Exact),
        (B::MidStep, S::Truth, I::Exact),
        (B::Truth, S::FrontEnd, I::Exact),
        (B::Strike, S::FrontEnd, I::None),
        (B::MidStep, S::FrontEnd, I::None),
        (B::Strike, S::FrontEnd, I::LookAhead),
        (B::MidStep, S::FrontEnd, I::LookAhead),
        (B::Strike, S::FrontEnd, I::Causal),
        (B::MidStep, S::FrontEnd, I::Causal),
        (B::Truth, S::LastInterval, I::Exact),
        (B::Strike, S::LastInterval, I::None),
        (B::MidStep, S::LastInterval, I::Causal),
        (B::Truth, S::Truth, I::CausalNow),
        (B::Strike, S::FrontEnd, I::CausalNow),
        (B::MidStep, S::FrontEnd, I::CausalNow),
        (B::MidStep, S::LastInterval, I::CausalNow),
    ] {
        let (rmse, ratio) = stage(&data, b, s, i);
        let bearing = match b {
            B::Truth => "truth",
            B::Strike => "strike",
            B::MidStep => "mid-step",
        };
        let stride = match s {
            S::Truth => "truth",
            S::FrontEnd => "front end",
            S::LastInterval => "last step",
        };
        let in_step = match i {
            I::None => "none",
            I::Exact => "exact",
            I::LookAhead => "look-ahead",
            I::Causal => "causal",
            I::CausalNow => "causal-now",
        };
        println!("{bearing:<10} {stride:<10} {in_step:<10} {rmse:>8.3} {ratio:>10.2}");
    }
    let (rmse, ratio) = stage_gait_unknown(&data);
    let bound_u = data.iter().map(|r| r.bound_gait_unknown_m).sum::<f64>() / runs as f64;
    println!(
        "\nwith a heading offset and a stride scale drawn per run as the simulator draws them \
         (uniform), the EKF estimating both from the priors of the bound with the gait unknown \
         ({bound_u:.3} m; truth otherwise, exact in-step): {rmse:.3} m, {ratio:.2}× that bound"
    );
    phone_errors_back(runs);
}

/// The tracker's inputs and the best causal stage again, with the phone's errors switched
/// back on, one at a time and together, the filter tuned as the tracker is.
fn phone_errors_back(runs: u64) {
    let off = ALL_PHONE_ERRORS_OFF;
    let sets = [
        ("none", off),
        (
            "compass bends",
            tofu_core::sim::Ablation {
                mag_disturbance: false,
                ..off
            },
        ),
        (
            "gyro bias",
            tofu_core::sim::Ablation {
                gyro_bias: false,
                ..off
            },
        ),
        (
            "hand offset",
            tofu_core::sim::Ablation {
                hand_offset: false,
                ..off
            },
        ),
        (
            "accel offset",
            tofu_core::sim::Ablation {
                accel_offset: false,
                ..off
            },
        ),
        (
            "pitch wander",
            tofu_core::sim::Ablation {
                pitch_wander: false,
                ..off
            },
        ),
        (
            "all but compass",
            tofu_core::sim::Ablation {
                mag_disturbance: true,
                ..Default::default()
            },
        ),
        ("all", Default::default()),
    ];
    let tracker = Tuning::tracker();
    let tunings = [
        tracker,
        Tuning::Tracker {
            pos_walk_m_per_sqrt_s: 0.05,
            bias_walk_scale: 0.25,
        },
        Tuning::Tracker {
            pos_walk_m_per_sqrt_s: 0.05,
            bias_walk_scale: 0.5,
        },
        Tuning::Tracker {
            pos_walk_m_per_sqrt_s: 0.05,
            bias_walk_scale: 1.0,
        },
    ];
    let Tuning::Tracker {
        pos_walk_m_per_sqrt_s: pw,
        ..
    } = tracker
    else {
        unreachable!("Tuning::tracker is a tracker tuning")
    };
    println!(
        "\nwith the phone's errors back on (true heel strikes and Gaussian ranges still), the \
         filter tuned as the tracker is: its noise, gate and priors, position walk while \
         walking P m/√s, heading-bias walks ×B (the tracker: P = {pw}, B = 1); fused RMSE ÷ PCRB"
    );
    let head = "P .30 ×1  P .05 ×¼  P .05 ×½  P .05 ×1";
    println!(
        "{:<16} | {:<40} | mid-step, last step, causal-now",
        "phone errors on", "strike, front end, none (the tracker's)",
    );
    println!("{:<16} | {head:<40} | {head}", "");
    let configs = [
        (Bearing::Strike, Stride::FrontEnd, InStep::None),
        (Bearing::MidStep, Stride::LastInterval, InStep::CausalNow),
    ];
    for (name, ablate) in sets {
        let data: Vec<_> = (1..=runs).map(|seed| prepare_with(seed, ablate)).collect();
        let cols: Vec<String> = configs
            .iter()
            .map(|&(b, s, i)| {
                tunings
                    .iter()
                    .map(|&t| format!("{:>8.2}", stage_tuned(&data, b, s, i, t).1))
                    .collect::<Vec<_>>()
                    .join("  ")
            })
            .collect();
        println!("{name:<16} | {:<40} | {}", cols[0], cols[1]);
    }
}
