//! radio-nav against `sim::radio`: the paper's figures, the covariance consistency over seeds, and
//! the degenerate inputs.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic, clippy::print_stdout)]

mod common;

use common::*;
use dataset::radio::LinkKind;
use mars_frames::rotation::RotationModel;
use radio_nav::solve::cylindrical;
use radio_nav::{Geometry, RadioNavError, SolveConfig, solve};

#[test]
fn one_seed_meets_the_papers_figures() {
    let out = simulate(11, 1, 2);
    let d = data(&out);
    let f = fixes(&d);
    let truth = lander_mbf();
    // One X-band Doppler pass: spin-axis distance and longitude to ≈ 1 m (the paper), in the
    // model's frame (inertial accuracy); we accept 3 m on each (3σ of the ~0.5 m σ we predict).
    let tm = truth_in_model_frame(&out, f.xband_doppler.mid_tdb_s);
    let cyl = cylindrical(&truth) * (f.xband_doppler.position_mbf_m - tm);
    println!("xband_doppler: cylindrical error {cyl:?}, σ {:?}", f.xband_doppler.noise_sigma_cylindrical_m);
    assert!(cyl[0].abs() < 3.0 && cyl[1].abs() < 3.0, "{cyl:?}");
    assert!(f.xband_doppler.noise_sigma_cylindrical_m[0] < 1.5 && f.xband_doppler.noise_sigma_cylindrical_m[1] < 1.5);
    // With range: the third component to ≈ 40 m (15 m Earth–Mars error / sin of Earth's declination).
    let e = (f.xband_doppler_range.position_mbf_m - truth).norm();
    println!("xband_doppler_range: error {e:.1} m, σ {:.1} m", f.xband_doppler_range.sigma_m());
    assert!(e < 120.0 && f.xband_doppler_range.sigma_m() < 80.0, "{e} {}", f.xband_doppler_range.sigma_m());
    // Two UHF passes: ≈ 50 m (the paper: "within an accuracy of" tens of metres).
    let e = (f.uhf_doppler.position_mbf_m - truth).norm();
    println!("uhf_doppler: error {e:.1} m, σ {:.1} m", f.uhf_doppler.sigma_m());
    assert!(e < 150.0 && f.uhf_doppler.sigma_m() < 100.0, "{e} {}", f.uhf_doppler.sigma_m());
}

#[test]
fn the_covariance_holds_the_errors_over_20_seeds() {
    // Share of fixes inside their 95 % ellipsoid (χ²₃ = 7.815); 60 fixes, so a true 95 % gives
    // 0.95 ± 0.03 (1σ binomial): accept 0.85–1.0.
    let mut inside = 0;
    let mut total = 0;
    for seed in 100..120 {
        let out = simulate(seed, 1, 2);
        let f = fixes(&data(&out));
        for fix in [&f.xband_doppler, &f.xband_doppler_range, &f.uhf_doppler] {
            total += 1;
            if mahalanobis2(fix, &lander_mbf()) < 7.815 {
                inside += 1;
            }
        }
    }
    let share = f64::from(inside) / f64::from(total);
    println!("inside the 95 % ellipsoid: {inside}/{total} = {share:.3}");
    assert!((0.85..=1.0).contains(&share), "{share}");
}

#[test]
fn degenerate_tracking_gives_errors_that_say_what_is_missing() {
    let out = simulate(5, 1, 1);
    let d = data(&out);
    let geo = Geometry::new(&d, RotationModel::li2004());
    let cfg = SolveConfig::default();
    // One short X-band pass: its first 20 minutes.
    let t0 = d.tracking.iter().find(|t| t.kind == LinkKind::XbandDoppler).unwrap().tdb_s;
    let short = select(&d, |t| t.kind == LinkKind::XbandDoppler && t.tdb_s < t0 + 1200.0);
    match solve(&geo, &short, &prior(), &cfg) {
        Err(RadioNavError::PassTooShort { duration_s, needed_s, .. }) => assert!(duration_s < needed_s),
        other => panic!("{other:?}"),
    }
    // Range alone: the spin-axis distance and longitude are not determined.
    let range = select(&d, |t| t.kind == LinkKind::XbandRange);
    assert!(range.len() >= 3);
    match solve(&geo, &range[..2], &prior(), &cfg) {
        Err(RadioNavError::Unobservable { .. }) => {}
        other => panic!("{other:?}"),
    }
    // Nothing at all.
    assert!(matches!(solve(&geo, &[], &prior(), &cfg), Err(RadioNavError::NoTracking { .. })));
}
