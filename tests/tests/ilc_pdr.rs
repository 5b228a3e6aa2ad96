//! PDR on the real ILC 2.0 walks (Microsoft Indoor Location Competition 2.0 sample data,
//! MIT): calibration (gait, site heading offset and the spread of both, leave-one-walk-out)
//! must help, the 2-sigma ellipse must hold the truth 80–95 % of the time, and the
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
    // Issue 2's 80–95 %: the ellipse is neither inflated nor too small. The priors of the
    // stride-scale and heading-bias states come from the training walks' spread
    // (site.dead_reckoning), never from the scored walk; the position walk while walking
    // stands for the step in progress. Measured 89.7 % (87 of 97 step rows; 80.4 % without
    // that walk); the replay is deterministic, so this cannot flicker.
    assert!(
        (0.80..=0.95).contains(&r.coverage_cal),
        "2-sigma coverage {:.1} %",
        100.0 * r.coverage_cal
    );
    for w in &r.walks {
        let d = w
            .site
            .dead_reckoning
            .expect("five training walks measure the spread");
        assert_eq!(d.walks, 5, "{}", w.name);
    }
}
