//! `tofu`: replay, evaluate, import, calibrate, simulate, sweep, serve.

fn main() {
    println!("tofu {}", env!("CARGO_PKG_VERSION"));
}
