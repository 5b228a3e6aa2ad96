//! Prints PDR accuracy on the shared ILC walks (Microsoft Indoor Location Competition 2.0
//! sample data, MIT): `cargo run --release -p tofu-tests --example ilc_pdr`.

fn main() {
    let r = tofu_tests::ilc_pdr::run(&tofu_tests::data_dir());
    print!("{}", tofu_tests::ilc_pdr::table(&r));
}
