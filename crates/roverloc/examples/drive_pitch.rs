//! Per drive, the onboard solution's pitch error against truth while driving (mean over the
//! drive's samples) and at its last sample, and the height error the drive added. A diagnostic,
//! not a test: it tells whether the height drift of the onboard (and VO) solutions comes from the
//! attitude carried by the gyros during drives, which the accelerometers re-level only at rest.
//!
//! `cargo run --release -p roverloc --example drive_pitch -- DATASET` (`RELEVEL=1`: on
//! `onboard_sapp::relevel`'s solution).
#![allow(clippy::print_stdout, missing_docs)]

use anyhow::{Context, Result};
use dataset::Dataset;
use onboard_sapp::attitude::tilt_of;

fn main() -> Result<()> {
    let dir = std::env::args().nth(1).context("usage: drive_pitch DATASET")?;
    let ds = Dataset::load(std::path::Path::new(&dir))?;
    let truth = ds.load_truth()?.context("the dataset has no truth")?;
    let mut onboard = roverloc::stages::onboard::run(&ds, Some(&truth))?.solution;
    if std::env::var_os("RELEVEL").is_some() {
        let times = ds.manifest.images.iter().map(|i| (i.id.clone(), i.tdb_s)).collect();
        onboard = onboard_sapp::relevel::relevel(&onboard, &times);
    }
    let tr = &truth.rover_poses;
    let true_at = |t: f64| {
        let k = tr.partition_point(|p| p.tdb_s < t).min(tr.len().saturating_sub(1));
        tr.get(k).map(|p| p.t_s_rover.to_isometry())
    };
    let mut drives: std::collections::BTreeMap<usize, Vec<&onboard_sapp::estimate::SampleEstimate>> =
        std::collections::BTreeMap::new();
    for s in &onboard.samples {
        drives.entry(s.drive_index).or_default().push(s);
    }
    let (mut sum_dz, mut sum_len) = (0.0, 0.0);
    for (d, ss) in &drives {
        let (Some(first), Some(last)) = (ss.first(), ss.last()) else { continue };
        let mut errs = Vec::new();
        for s in ss {
            let Some(t) = true_at(s.tdb_s) else { continue };
            let e = tilt_of(&s.pose.t_s_rover.iso.rotation).pitch_rad - tilt_of(&t.rotation).pitch_rad;
            errs.push(e.to_degrees());
        }
        if errs.is_empty() {
            continue;
        }
        let mean = errs.iter().sum::<f64>() / errs.len() as f64;
        let (Some(t0), Some(t1)) = (true_at(first.tdb_s), true_at(last.tdb_s)) else { continue };
        let est_dz = last.pose.t_s_rover.iso.translation.z - first.pose.t_s_rover.iso.translation.z;
        let true_dz = t1.translation.z - t0.translation.z;
        let len = last.pose.distance_m - first.pose.distance_m;
        sum_dz += est_dz - true_dz;
        sum_len += len;
        println!(
            "drive {d:2}: {len:6.1} m, pitch error mean {mean:+.3}° end {:+.3}°, height error added {:+.3} m ({:+.3}° over the path)",
            errs.last().copied().unwrap_or(f64::NAN),
            est_dz - true_dz,
            ((est_dz - true_dz) / len.max(1e-6)).atan().to_degrees()
        );
    }
    println!(
        "all drives: {sum_len:.1} m, height error {sum_dz:+.3} m ({:+.3}°)",
        (sum_dz / sum_len.max(1e-6)).atan().to_degrees()
    );
    // The stations against their predicted bounds: the error's vertical and horizontal parts
    // beside the 1-σ of each, and whether the 3-D error lies inside its 95 % ellipsoid.
    if let Some(score) = roverloc::stages::onboard::score_stations(&onboard, Some(&truth)) {
        for s in &score.stations {
            let (Some(c), Some(p), Some(t)) = (s.covariance_s_m2, s.position_s_m, s.truth_s_m) else { continue };
            let c = nalgebra::Matrix3::from(c);
            let e = nalgebra::Vector3::from(p) - nalgebra::Vector3::from(t);
            println!(
                "site {:2} at {:7.1} m: error up {:+6.2} m (σ {:5.2}), horizontal {:6.2} m (σ {:5.2}), inside 95 %: {:?}",
                s.site,
                s.distance_m,
                -e.z,
                c[(2, 2)].max(0.0).sqrt(),
                e.x.hypot(e.y),
                (c[(0, 0)] + c[(1, 1)]).max(0.0).sqrt(),
                s.inside_95pct
            );
            // The error along the covariance's principal axes, in σ of each.
            let eig = nalgebra::SymmetricEigen::new(c);
            let parts: Vec<String> = (0..3)
                .map(|k| {
                    let v = eig.eigenvectors.column(k);
                    format!(
                        "{:+.2}σ of {:.2} m",
                        v.dot(&e) / eig.eigenvalues[k].max(1e-18).sqrt(),
                        eig.eigenvalues[k].max(0.0).sqrt()
                    )
                })
                .collect();
            println!("          principal axes: {}", parts.join(", "));
        }
    }
    Ok(())
}
