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
fn the_covariance_holds_the_errors_per_method_over_40_seeds() {
    // Per method, the share of fixes inside their 95 % ellipsoid (χ²₃ = 7.815) over seeds 100–139.
    // n independent fixes of a true 95 % give 0.95 ± √(0.95·0.05/n) (binomial); we accept the band
    // at 3σ: for n = 40, 0.847–1.0 (34/40 at least). Before the troposphere and the orbiter's
    // once-per-revolution error were considered, UHF held 0.83 and X-band Doppler 0.90 on fresh
    // seeds (`docs/notes/radio-nav.md`). A fix the solver refuses (a weak UHF geometry) is not a
    // fix; at most two per method may be refused.
    let mut inside = [0usize; 4];
    let mut made = [0usize; 4];
    for seed in 100..140 {
        let out = simulate(seed, 1, 2);
        for (k, fix) in try_fixes(&data(&out)).into_iter().enumerate() {
            match fix {
                Ok(f) => {
                    made[k] += 1;
                    inside[k] += usize::from(mahalanobis2(&f, &lander_mbf()) < CHI2_3_95);
                }
                Err(RadioNavError::Unobservable { .. }) => {}
                Err(e) => panic!("seed {seed} {}: {e}", METHODS[k]),
            }
        }
    }
    for k in 0..4 {
        let share = inside[k] as f64 / made[k] as f64;
        let (lo, hi) = share_band(made[k]);
        println!(
            "{}: inside the 95 % ellipsoid {}/{} = {share:.3} (band {lo:.3}–{hi:.3})",
            METHODS[k], inside[k], made[k]
        );
        assert!(made[k] >= 38, "{}: {} of 40 fixes made", METHODS[k], made[k]);
        assert!((lo..=hi).contains(&share), "{}: {share} outside {lo}..{hi}", METHODS[k]);
    }
}

#[test]
fn the_uhf_covariance_holds_a_once_per_revolution_orbiter_error() {
    // Two UHF passes with white noise far below the orbiter's error (1e-4 Hz), so that the fix's
    // error is the orbiter's: a constant RTN offset (10 m 3-D) and a once-per-revolution
    // along-track term of 2 m σ, drawn by the test on true tables. The share inside the 95 %
    // ellipsoid over 60 seeds must lie in 0.95 ± 3·√(0.95·0.05/60) = 0.866–1.0; with the constant
    // offset alone in the consider covariance it is 51/60 = 0.85 on these seeds.
    let noise = sim::radio::RadioNoise { uhf_sigma_hz: 1e-4, orbiter_ephemeris_sigma_m: 0.0, ..Default::default() };
    let (mut inside, mut made) = (0usize, 0usize);
    for seed in 100..160 {
        let out = simulate_with(seed, 0, 2, noise);
        let mut d = data(&out);
        own_orbiter_error(&mut d, seed, 10.0, 2.0);
        let geo = Geometry::new(&d, RotationModel::li2004());
        let uhf = select(&d, |t| t.kind == LinkKind::UhfDoppler);
        match solve(&geo, &uhf, &prior(), &SolveConfig::default()) {
            Ok(f) => {
                made += 1;
                inside += usize::from(mahalanobis2(&f, &lander_mbf()) < CHI2_3_95);
            }
            Err(RadioNavError::Unobservable { .. }) => {}
            Err(e) => panic!("seed {seed}: {e}"),
        }
    }
    let share = inside as f64 / made as f64;
    let (lo, hi) = share_band(made);
    println!("uhf_doppler, orbiter error only: inside {inside}/{made} = {share:.3} (band {lo:.3}–{hi:.3})");
    assert!(made >= 57, "{made} of 60 fixes made");
    assert!((lo..=hi).contains(&share), "{share} outside {lo}..{hi}");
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
