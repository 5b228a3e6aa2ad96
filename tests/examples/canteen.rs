//! Prints range-level fusion accuracy on the shared canteen RTT walks (haiyaoyu data set,
//! MIT): `cargo run --release -p tofu-tests --example canteen [THRESHOLD_M]`.

fn main() {
    let t: f64 = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(1.0);
    println!("on-demand threshold {t} m; biases calibrated leave-one-walk-out");
    let r = tofu_tests::canteen::standard(&tofu_tests::data_dir(), t);
    print!("{}", tofu_tests::canteen::table(&r));
}
