//! Prints range-level fusion accuracy on the shared canteen RTT walks (haiyaoyu data set,
//! MIT): `cargo run --release -p tofu-tests --example canteen [THRESHOLD_M]` (default 0.4 m,
//! the threshold of the README's figures), with leave-one-walk-out biases and with none.

fn main() {
    let t: f64 = tofu_tests::first_arg_or(0.4);
    println!("on-demand threshold {t} m; biases calibrated leave-one-walk-out");
    let r = tofu_tests::canteen::standard(&tofu_tests::data_dir(), t);
    print!("{}", tofu_tests::canteen::table(&r));
    println!("\nno biases calibrated (the site as imported): the EKF estimates them as states");
    let r = tofu_tests::canteen::uncalibrated(&tofu_tests::data_dir(), t);
    print!("{}", tofu_tests::canteen::table(&r));
}
