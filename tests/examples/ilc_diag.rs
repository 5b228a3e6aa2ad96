//! Diagnostics of PDR on the ILC walks (Microsoft ILC 2.0 sample data, MIT): per walk and
//! per waypoint segment, steps, cadence, walked vs truth distance and bearings.
//! `AMP=0.5 TAU=0.1 cargo run --release -p tofu-tests --example ilc_diag` overrides the step
//! detector's minimum amplitude (m/s²) and low-pass time constant (s).
use tofu_core::calibrate::gait::{circular_mean, heading_offsets_from_truth, steps_of};
use tofu_core::tracker::TrackerConfig;
use tofu_core::Site;

fn main() {
    let walks = tofu_tests::ilc::load_walks();
    let site = Site::default();
    let amp: f64 = std::env::var("AMP")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(0.8);
    let tau: f64 = std::env::var("TAU")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(0.10);
    let mut cfg = TrackerConfig::default();
    cfg.pdr.step.min_amplitude_m_s2 = amp;
    cfg.pdr.step.lowpass_tau_s = tau;
    for (name, ev) in &walks {
        let steps = steps_of(ev, &site, &cfg);
        let truth = tofu_core::evaluate::truth_positions(ev);
        let d = tofu_core::evaluate::path_length_m(&truth);
        let walked: f64 = steps.iter().map(|s| s.stride_m).sum();
        let f: f64 = steps.iter().map(|s| s.freq_hz).sum::<f64>() / steps.len().max(1) as f64;
        let off = circular_mean(heading_offsets_from_truth(ev, &steps))
            .unwrap_or(f64::NAN)
            .to_degrees();
        let dur = ev.last().unwrap().t;
        println!("{name}: dur {dur:.1}s truth {:.1}..{:.1}s steps {} mean f {f:.2} walked {walked:.1} m truth {d:.1} m (ratio {:.2}) heading off {off:+.1}° waypoints {}",
            truth[0].0, truth.last().unwrap().0, steps.len(), walked / d, truth.len());
        for w in truth.windows(2) {
            let (dx, dy) = (w[1].1 - w[0].1, w[1].2 - w[0].2);
            let seg: Vec<_> = steps
                .iter()
                .filter(|s| s.t > w[0].0 && s.t <= w[1].0)
                .collect();
            let tb = dx.atan2(dy).to_degrees();
            let mb: Vec<f64> = seg
                .iter()
                .filter_map(|s| s.bearing_rad)
                .map(|b| b.to_degrees())
                .collect();
            let fs: Vec<String> = seg.iter().map(|s| format!("{:.2}", s.freq_hz)).collect();
            println!("   seg {:.1}-{:.1}s d {:.2} m steps {} stride {:.2} truth brg {tb:.0} meas {:?} f {:?}",
                w[0].0, w[1].0, (dx*dx+dy*dy).sqrt(), seg.len(), seg.iter().map(|s| s.stride_m).sum::<f64>(),
                mb.iter().map(|b| b.round() as i64).collect::<Vec<_>>(), fs);
        }
    }
}
