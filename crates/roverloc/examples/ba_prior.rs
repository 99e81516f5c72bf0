//! Runs the bundle-adjustment stage on a dataset with each prior (onboard; VO's with its motion
//! model at two scale σ) and prints every station's error against truth, split into the
//! component along the direction from the lander, across it and down, each with its predicted σ
//! and the Mahalanobis distance d² (inside the 95 % ellipsoid below 7.81). Before that: every
//! landmark sighting against the true landmark through the recorded model at the true pose, and
//! per VO chain the summed rotation error of VO's steps and of the odometry prior's (the raw
//! gyro, Mars' spin not removed). A diagnostic, not a test.
//!
//! `cargo run --release -p roverloc --example ba_prior -- DATASET`
//! (`PER_STEP=1`: every VO step's errors; `ONLY_ROT=1`: stop after the rotation sums;
//! `FIRST_SITE_SIGHTINGS=1`: keep only the first site's landmark sightings.)
#![allow(clippy::print_stdout, missing_docs)]

use anyhow::{Context, Result};
use dataset::Dataset;
use roverloc::stages::ba::{self, MotionNoise, Station, VoMotionNoise};

fn print(name: &str, stations: &[Station], truth: &dataset::Truth) {
    println!("== {name}");
    for s in stations {
        let Some(t) = truth.summary.as_ref().and_then(|m| m.sites.iter().find(|t| t.id == s.site)) else { continue };
        let tp = nalgebra::Vector3::from(t.t_s_site.position_m);
        let e = s.position_s_m - tp;
        let r = tp.xy().norm().max(1e-6);
        let u = tp.xy() / r;
        let (along, cross) = (e.x * u.x + e.y * u.y, -e.x * u.y + e.y * u.x);
        let d2 = s.covariance_m2.try_inverse().map_or(f64::NAN, |ci| (e.transpose() * ci * e)[(0, 0)]);
        let ca = (u.x * u.x * s.covariance_m2[(0, 0)]
            + 2.0 * u.x * u.y * s.covariance_m2[(0, 1)]
            + u.y * u.y * s.covariance_m2[(1, 1)])
            .sqrt();
        let cc = (u.y * u.y * s.covariance_m2[(0, 0)] - 2.0 * u.x * u.y * s.covariance_m2[(0, 1)]
            + u.x * u.x * s.covariance_m2[(1, 1)])
            .sqrt();
        println!(
            "  site {} err {:.2} m: along {:+.2} (σ {:.2}) cross {:+.2} (σ {:.2}) down {:+.2} (σ {:.2}) d² {:.1}",
            s.site,
            e.norm(),
            along,
            ca,
            cross,
            cc,
            e.z,
            s.covariance_m2[(2, 2)].sqrt(),
            d2
        );
    }
}

fn main() -> Result<()> {
    let dir = std::env::args().nth(1).context("usage: ba_prior DATASET")?;
    let mut ds = Dataset::load(std::path::Path::new(&dir))?;
    if std::env::var_os("FIRST_SITE_SIGHTINGS").is_some() {
        let first: std::collections::BTreeSet<String> =
            ds.manifest.images.iter().filter(|i| i.site == 0).map(|i| i.id.clone()).collect();
        for l in &mut ds.manifest.landmarks {
            l.surface.retain(|s| first.contains(&s.image));
        }
    }
    let truth = ds.load_truth()?.context("the dataset has no truth")?;
    // Each landmark sighting against the true landmark through the recorded model at the true pose.
    if let Some(summary) = truth.summary.as_ref() {
        for l in &ds.manifest.landmarks {
            let Some(lt) = summary.landmarks.iter().find(|t| t.id == l.id) else { continue };
            let p = nalgebra::Vector3::from(lt.position_s_m);
            for sg in &l.surface {
                let Some(img) = ds.manifest.images.iter().find(|i| i.id == sg.image) else { continue };
                let Some(tp) = truth.image_poses.iter().find(|q| q.image == sg.image) else { continue };
                let model = img.model_rover.transformed(&tp.t_s_rover.to_isometry());
                let range = (p - model.centre()).norm();
                match model.project(&p) {
                    Ok(px) => println!(
                        "landmark {} {} range {:.0} m: sighting ({:.1}, {:.1}) truth ({:.1}, {:.1}) residual {:+.2} {:+.2} px",
                        l.id,
                        sg.image,
                        range,
                        sg.pixel[0],
                        sg.pixel[1],
                        px.x,
                        px.y,
                        sg.pixel[0] - px.x,
                        sg.pixel[1] - px.y
                    ),
                    Err(e) => println!("landmark {} {}: {e}", l.id, sg.image),
                }
            }
        }
    }
    let onboard = roverloc::stages::onboard::run(&ds, Some(&truth))?.solution;
    let run = roverloc::stages::vo::run(&ds)?;
    let steps = &run.steps;
    let vo = roverloc::stages::vo::solution(&ds, &onboard, steps);
    let spans = roverloc::stages::vo::converged_spans(&ds, steps);
    // Cumulative rotation error of VO and of the gyro (the odometry prior's rotation) per chain.
    let pose = |id: &str| truth.image_poses.iter().find(|p| p.image == id).map(|p| p.t_s_rover.to_isometry());
    // Per chain: steps, VO's summed rotation error, the raw gyro's.
    type Sums = (usize, nalgebra::Vector3<f64>, nalgebra::Vector3<f64>);
    let mut sums: std::collections::BTreeMap<usize, Sums> = std::collections::BTreeMap::new();
    for s in steps {
        let (Some(a), Some(b)) = (pose(&s.prev), pose(&s.next)) else { continue };
        let t = a.inverse() * b;
        let e = sums.entry(s.chain).or_insert((0, nalgebra::Vector3::zeros(), nalgebra::Vector3::zeros()));
        if let Ok((m, c)) = &s.vo {
            let r = (m.rotation * t.rotation.inverse()).scaled_axis();
            e.1 += r;
            if std::env::var_os("PER_STEP").is_some() {
                let te = m.translation.vector - t.translation.vector;
                println!(
                    "  step {} yaw {:+.3}° err {:+.4}° (σ {:.4}) pitch err {:+.4}° roll err {:+.4}° | dx {:+.2} dy {:+.2} dz {:+.2} cm | tracked {}",
                    s.next,
                    t.rotation.scaled_axis().z.to_degrees(),
                    r.z.to_degrees(),
                    c[(2, 2)].sqrt().to_degrees(),
                    r.y.to_degrees(),
                    r.x.to_degrees(),
                    te.x * 100.0,
                    te.y * 100.0,
                    te.z * 100.0,
                    s.tracked
                );
            }
        }
        e.2 += (s.prior.rotation * t.rotation.inverse()).scaled_axis();
        e.0 += 1;
    }
    for (chain, (n, cv, cg)) in &sums {
        let (v, g) = (cv.map(f64::to_degrees), cg.map(f64::to_degrees));
        println!(
            "chain {chain}: {n} steps, cumulative rotation error (deg, x y z): VO {:+.3} {:+.3} {:+.3}  gyro {:+.3} {:+.3} {:+.3}",
            v.x, v.y, v.z, g.x, g.y, g.z
        );
    }
    if std::env::var_os("ONLY_ROT").is_some() {
        return Ok(());
    }
    let as_stations = |sol: &onboard_sapp::OnboardSolution| -> Vec<Station> {
        sol.sites
            .iter()
            .map(|(&site, s)| Station {
                site,
                position_s_m: s.t_s_site.translation(),
                covariance_m2: s.position_cov_s_m2,
            })
            .collect()
    };
    // `FIXES=REPORT.json`: the orbital fixes of an earlier run's report enter the adjustment.
    let fixes: Vec<roverloc::stages::orbital::OrbitalFix> = match std::env::var_os("FIXES") {
        Some(path) => {
            let v: serde_json::Value = serde_json::from_slice(&std::fs::read(path)?)?;
            serde_json::from_value(v["orbital"]["fixes"].clone())?
        }
        None => Vec::new(),
    };
    println!("{} orbital fixes", fixes.len());
    print("onboard solution", &as_stations(&onboard), &truth);
    print("VO solution", &as_stations(&vo), &truth);
    if std::env::var_os("ONLY_VO").is_none() {
        let base = ba::run(&ds, &onboard, Some(&truth))?;
        print("onboard prior: integrated", &base.integrated_stations, &truth);
    }
    for scale in [0.02, ba::VO_SCALE_SIGMA] {
        let noise = MotionNoise {
            visual_odometry: Some(VoMotionNoise {
                spans_tdb_s: spans.clone(),
                scale_sigma: scale,
                random_walk_m2_per_m: ba::VO_RANDOM_WALK_M2_PER_M,
            }),
            ..MotionNoise::default()
        };
        let r = ba::run_with_fixes(&ds, &vo, &noise, Some(&truth), &fixes)?;
        print(&format!("VO prior (scale σ {scale}): integrated"), &r.integrated_stations, &truth);
        print(&format!("VO prior (scale σ {scale}): incremental"), &r.incremental_stations, &truth);
        println!("  heading correction {:.2}°", r.bundle.first_heading_correction_deg);
    }
    Ok(())
}
