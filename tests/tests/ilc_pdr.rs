//! PDR on the real ILC 2.0 walks (Microsoft Indoor Location Competition 2.0 sample data,
//! MIT): calibration (gait + site heading offset, leave-one-walk-out) must help, and the
//! pooled end-of-walk error must not regress past the figure measured when this test was
//! written (15.6 %, tolerance 20 %). `cargo run --release -p tofu-tests --example ilc_pdr`
//! prints the table.

#[test]
fn ilc_pdr_calibration_helps() {
    let r = tofu_tests::ilc_pdr::run(&tofu_tests::data_dir());
    eprint!("{}", tofu_tests::ilc_pdr::table(&r));
    assert_eq!(r.walks.len(), 6);
    assert!(
        r.pooled_end_pct_cal < r.pooled_end_pct_raw,
        "calibration must reduce the end error"
    );
    assert!(
        r.pooled_end_pct_cal <= 20.0,
        "pooled end error {:.1} %",
        r.pooled_end_pct_cal
    );
    assert!(
        r.pooled_end_pct_raw <= 40.0,
        "uncalibrated {:.1} %",
        r.pooled_end_pct_raw
    );
    // The ellipse is not inflated: coverage below 95 %.
    assert!(
        r.coverage_cal < 0.95,
        "2-sigma coverage {:.1} %",
        100.0 * r.coverage_cal
    );
}
