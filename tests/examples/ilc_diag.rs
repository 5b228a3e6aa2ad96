//! Diagnostics of PDR on the ILC walks: per walk, steps, cadence, walked vs truth distance.
use tofu_core::calibrate::gait::{steps_of, heading_offsets_from_truth, circular_mean};
use tofu_core::tracker::TrackerConfig;
use tofu_core::Site;

fn main() {
    let walks = tofu_tests::ilc_pdr::load_walks(&tofu_tests::data_dir());
    let site = Site::from_json("{}").unwrap();
    for (name, ev) in &walks {
        let steps = steps_of(ev, &site, &TrackerConfig::default());
        let truth = tofu_core::evaluate::truth_positions(ev);
        let d: f64 = truth.windows(2).map(|w| ((w[1].1 - w[0].1).powi(2) + (w[1].2 - w[0].2).powi(2)).sqrt()).sum();
        let walked: f64 = steps.iter().map(|s| s.stride_m).sum();
        let f: f64 = steps.iter().map(|s| s.freq_hz).sum::<f64>() / steps.len().max(1) as f64;
        let off = circular_mean(&heading_offsets_from_truth(ev, &steps)).unwrap_or(f64::NAN).to_degrees();
        let dur = ev.last().unwrap().t;
        println!("{name}: dur {dur:.1}s truth {:.1}..{:.1}s steps {} mean f {f:.2} walked {walked:.1} m truth {d:.1} m (ratio {:.2}) heading off {off:+.1}° waypoints {}",
            truth[0].0, truth.last().unwrap().0, steps.len(), walked / d, truth.len());
    }
}
