//! Registers every site's panorama orthophoto against the orbital orthoimage (the `orbital`
//! stage) on the onboard poses (`PRIOR=vo`: VO's solution) and prints each fix against truth:
//! its error in the stated map frame, and the prior's error it corrected. A diagnostic, not a test.
//!
//! `cargo run --release -p roverloc --example orbital_reg -- DATASET` (`OUT=DIR`: the quick-looks
//! in `DIR/orbital/`).
#![allow(clippy::print_stdout, missing_docs)]

use anyhow::{Context, Result};
use dataset::Dataset;

fn main() -> Result<()> {
    let dir = std::env::args().nth(1).context("usage: orbital_reg DATASET")?;
    let ds = Dataset::load(std::path::Path::new(&dir))?;
    let truth = ds.load_truth()?.context("the dataset has no truth")?;
    let mut prior = roverloc::stages::onboard::run(&ds, Some(&truth))?.solution;
    if std::env::var("PRIOR").is_ok_and(|v| v == "vo" || v == "vo-true-rotation") {
        let run = roverloc::stages::vo::run(&ds)?;
        prior = roverloc::stages::vo::solution(&ds, &prior, &run.steps);
    }
    // Diagnostics: `PRIOR=truth` puts every image at its true pose; `PRIOR=true-rotation` keeps
    // the prior's positions with the true rotations.
    let mode = std::env::var("PRIOR").unwrap_or_default();
    if mode == "truth" || mode.ends_with("true-rotation") {
        for tp in &truth.image_poses {
            if let Some(p) = prior.image_poses.get_mut(&tp.image) {
                let t = tp.t_s_rover.to_isometry();
                let iso = if mode == "truth" {
                    t
                } else {
                    nalgebra::Isometry3::from_parts(p.t_s_rover.iso.translation, t.rotation)
                };
                p.t_s_rover = mars_frames::pose::Pose::from_isometry(iso);
            }
        }
    }
    let r = roverloc::stages::orbital::run(
        &ds,
        &prior,
        Some(&truth),
        std::env::var_os("OUT").as_deref().map(std::path::Path::new),
    )?;
    for f in &r.fixes {
        println!(
            "site {:2} {}: correction E {:+7.2} N {:+7.2} m (search ±{:.0} m) ncc {:.3} next {:.3} z {:.1} (chance {:.1}) support {} peak σ {:.3} m σ {:.3} m error {:.2} m",
            f.site,
            f.image,
            f.correction_m[0],
            f.correction_m[1],
            f.search_m,
            f.ncc,
            f.second_ncc,
            f.z,
            f.z_chance,
            f.support,
            f.peak_sigma_m.unwrap_or(f64::NAN),
            f.sigma_m,
            f.error_m.unwrap_or(f64::NAN)
        );
    }
    // Each fix's error vector (east, north) in the stated map frame, and their mean.
    let errs: Vec<[f64; 2]> = r.fixes.iter().filter_map(|f| f.error_en_m).collect();
    for (f, e) in r.fixes.iter().zip(&errs) {
        println!("site {:2}: error E {:+.3} N {:+.3} m", f.site, e[0], e[1]);
    }
    if !errs.is_empty() {
        let n = errs.len() as f64;
        let mean = [errs.iter().map(|e| e[0]).sum::<f64>() / n, errs.iter().map(|e| e[1]).sum::<f64>() / n];
        let sd = |a: usize| (errs.iter().map(|e| (e[a] - mean[a]).powi(2)).sum::<f64>() / (n - 1.0).max(1.0)).sqrt();
        println!("mean error E {:+.3} N {:+.3} m; scatter about it E {:.3} N {:.3} m", mean[0], mean[1], sd(0), sd(1));
    }
    for e in &r.failures {
        println!("no fix: {e}");
    }
    println!(
        "{} of {} sites fixed, error RMS {:.3} m, inside 95 %: {:?}, {:.1} s",
        r.fixes.len(),
        r.sites_tried,
        r.error_m_rms.unwrap_or(f64::NAN),
        r.inside_95pct,
        r.seconds
    );
    println!("common error {:?} m, inside 95 % about it: {:?}", r.error_mean_en_m, r.inside_95pct_about_mean);
    Ok(())
}
