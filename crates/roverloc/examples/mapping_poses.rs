//! Where a site DTM's error comes from: the mapping stage on the onboard poses, on the true poses,
//! and on mixtures (true attitude with onboard positions, onboard attitude with true positions),
//! scored against the truth DEM; plus the onboard attitude's spread over each site's panorama and
//! its error against truth.
//!
//! `cargo run --release -p roverloc --example mapping_poses -- DATASET [OUT] [attitude|true]`
//! (`attitude`: only the attitude figures; `true`: only the true poses, with the stage's default
//! configuration). Environment: `MIN_NCC=x` sets the dense matches' correlation floor,
//! `MAX_SITES=n` the number of sites mapped, `MAX_PAIRS=n` the pairs per site (lowest first),
//! `PARALLAX=off|estimate|correct` what is done with the vertical parallax (the stage's default
//! otherwise); each pair's parallax estimate is printed, with what was taken out.
#![allow(clippy::print_stdout, clippy::unwrap_used, clippy::expect_used)]

use std::collections::BTreeMap;
use std::path::PathBuf;

use dataset::Dataset;
use nalgebra::{Isometry3, UnitQuaternion, Vector3};
use roverloc::stages::mapping::{ImagePose, MappingConfig, MappingPoses, run};

/// Tilt (angle between the two rovers' down axes) and heading difference, degrees.
fn tilt_heading_deg(a: &UnitQuaternion<f64>, b: &UnitQuaternion<f64>) -> (f64, f64) {
    let z = Vector3::z();
    let tilt = (a * z).angle(&(b * z)).to_degrees();
    let x = Vector3::x();
    let (xa, xb) = (a * x, b * x);
    let mut dh = (xa.y.atan2(xa.x) - xb.y.atan2(xb.x)).to_degrees();
    dh = (dh + 540.0).rem_euclid(360.0) - 180.0;
    (tilt, dh)
}

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let dir = PathBuf::from(args.get(1).expect("DATASET"));
    let out = PathBuf::from(args.get(2).map_or("target/mapping_poses", String::as_str));
    let ds = Dataset::load(&dir)?;
    let truth = ds.load_truth()?.expect("a dataset with truth");
    let summary = truth.summary.as_ref().expect("truth summary");
    let onboard = roverloc::stages::onboard::run(&ds, Some(&truth))?.solution;
    let est = MappingPoses::from_onboard(&onboard);
    let true_pose: BTreeMap<&str, Isometry3<f64>> =
        truth.image_poses.iter().map(|p| (p.image.as_str(), p.t_s_rover.to_isometry())).collect();
    let true_sites: BTreeMap<u32, Vector3<f64>> =
        summary.sites.iter().map(|s| (s.id, s.t_s_site.to_isometry().translation.vector)).collect();

    // The onboard attitude at each site: spread over the site's panorama, error against truth.
    let pano: std::collections::BTreeSet<&str> = ds
        .manifest
        .images
        .iter()
        .filter(|i| i.purpose == dataset::manifest::ImagePurpose::Panorama)
        .map(|i| i.id.as_str())
        .collect();
    let mut by_site: BTreeMap<u32, Vec<(&String, &ImagePose)>> = BTreeMap::new();
    for (id, p) in est.images.iter().filter(|(id, _)| pano.contains(id.as_str())) {
        by_site.entry(p.site).or_default().push((id, p));
    }
    for (site, imgs) in &by_site {
        let first = imgs[0].1.t_s_rover.rotation;
        let (mut spread, mut tilt, mut head) = (0.0f64, Vec::new(), Vec::new());
        for (id, p) in imgs {
            spread = spread.max(p.t_s_rover.rotation.angle_to(&first).to_degrees());
            if let Some(t) = true_pose.get(id.as_str()) {
                let (ti, h) = tilt_heading_deg(&p.t_s_rover.rotation, &t.rotation);
                tilt.push(ti);
                head.push(h);
            }
        }
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
        println!(
            "site {site}: {} panorama images, onboard attitude spread {spread:.4} deg; error vs truth: tilt {:.3} deg, heading {:+.3} deg (means)",
            imgs.len(),
            mean(&tilt),
            mean(&head)
        );
    }

    if args.get(3).map(String::as_str) == Some("attitude") {
        return Ok(());
    }
    let mix = |label: &str, f: &dyn Fn(&str, &ImagePose) -> Isometry3<f64>, sites: &BTreeMap<u32, Vector3<f64>>| {
        let images = est
            .images
            .iter()
            .filter(|(id, _)| true_pose.contains_key(id.as_str()))
            .map(|(id, p)| (id.clone(), ImagePose { site: p.site, t_s_rover: f(id, p) }))
            .collect();
        MappingPoses::new(label, images, sites.clone())
    };
    let t = |id: &str| true_pose[id];
    let variants = [
        mix("onboard", &|_, p| p.t_s_rover, &est.site_origins_s_m),
        mix("true", &|id, _| t(id), &true_sites),
        mix(
            "onboard position, true attitude",
            &|id, p| Isometry3::from_parts(p.t_s_rover.translation, t(id).rotation),
            &est.site_origins_s_m,
        ),
        mix(
            "true position, onboard attitude",
            &|id, p| Isometry3::from_parts(t(id).translation, p.t_s_rover.rotation),
            &true_sites,
        ),
    ];
    let mut config = MappingConfig::default();
    // Experiments: `MIN_NCC=x` (the dense matches' correlation floor), `MAX_SITES=n`.
    if let Some(v) = std::env::var("MIN_NCC").ok().and_then(|v| v.parse().ok()) {
        config.site.triangulate.min_ncc = Some(v);
    }
    if let Some(v) = std::env::var("MAX_SITES").ok().and_then(|v| v.parse().ok()) {
        config.max_sites = Some(v);
    }
    if let Some(v) = std::env::var("MAX_PAIRS").ok().and_then(|v| v.parse().ok()) {
        config.max_pairs_per_site = Some(v);
    }
    if let Ok(v) = std::env::var("PARALLAX") {
        use mapping::stereo::ParallaxMode;
        config.site.triangulate.vertical_parallax = match v.as_str() {
            "off" => ParallaxMode::Off,
            "estimate" => ParallaxMode::Estimate,
            _ => ParallaxMode::Correct,
        };
    }
    let mut no_lsm = config.clone();
    no_lsm.site.triangulate.dense.lsm = None;
    let mut with_lsm = config.clone();
    with_lsm.site.triangulate.dense.lsm = Some(mapping::lsm::LsmConfig::default());
    println!("| poses | LSM | site | RMSE 0-5 m | 5-15 m | coverage |");
    println!("|---|---|---|---|---|---|");
    let only_true = args.get(3).map(String::as_str) == Some("true");
    let runs: Vec<_> = if only_true {
        vec![(&variants[1], &config)]
    } else {
        variants.iter().flat_map(|v| [(v, &with_lsm), (v, &no_lsm)]).collect()
    };
    for (k, (poses, config)) in runs.into_iter().enumerate() {
        let r = run(&ds, poses, Some(&truth), &out.join(format!("v{k}")), config);
        let lsm = if config.site.triangulate.dense.lsm.is_some() { "yes" } else { "no" };
        for s in &r.per_site {
            let band =
                |from: f64| s.report.dtm_rmse_by_range.iter().find(|b| b.from_m == from).map_or(f64::NAN, |b| b.rmse_m);
            println!(
                "| {} | {lsm} | {} | {:.4} m | {:.4} m | {:.3} |",
                poses.source,
                s.site,
                band(0.0),
                band(5.0),
                s.report.dtm_coverage.unwrap_or(f64::NAN)
            );
        }
        for s in &r.per_site {
            for p in s.vertical_parallax.iter() {
                if let Some(v) = &p.parallax {
                    println!(
                        "  site {} {}: parallax {:+.3} {:+.3}u {:+.3}v px ({} samples, rms {:.3} px){}",
                        s.site,
                        p.pair,
                        v.offset_px,
                        v.slope_x_px,
                        v.slope_y_px,
                        v.samples,
                        v.residual_rms_px,
                        p.applied.map_or(String::new(), |a| format!(
                            "; taken out: {:+.3} {:+.3}u {:+.3}v px",
                            a.offset_px, a.slope_x_px, a.slope_y_px
                        ))
                    );
                }
            }
        }
        for w in &r.warnings {
            println!("  warning: {w}");
        }
    }
    Ok(())
}
