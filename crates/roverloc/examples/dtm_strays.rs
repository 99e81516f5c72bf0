//! Which stereo pairs of a site put points far above the ground near the rover: every Navcam
//! pair of the site triangulated on the true image poses (the mapping stage's triangulation),
//! and, per pair, the points more than `MIN_UP` metres above the true site origin within
//! `MAX_R` metres of it, with the left pixels they came from. A diagnostic, not a test.
//!
//! With a third argument, a left image id, it also prints that pair's rectified disparities and
//! the correlation along the row (`window_ncc`) at the strays' pixels.
//!
//! `cargo run --release -p roverloc --example dtm_strays -- DATASET SITE [LEFT_IMAGE]`
#![allow(clippy::print_stdout, clippy::unwrap_used, clippy::expect_used, missing_docs)]

use std::collections::BTreeMap;
use std::path::PathBuf;

use dataset::Dataset;
use dataset::manifest::ImagePurpose;
use mapping::stereo::{StereoPair, TriangulateConfig, triangulate_pair};
use nalgebra::Isometry3;

const MIN_UP: f64 = 1.0;
const MAX_R: f64 = 6.0;

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let ds = Dataset::load(&PathBuf::from(args.get(1).expect("DATASET")))?;
    let site: u32 = args.get(2).map_or(0, |s| s.parse().expect("SITE"));
    let truth = ds.load_truth()?.expect("a dataset with truth");
    let summary = truth.summary.as_ref().expect("truth summary");
    let origin = summary.sites.iter().find(|s| s.id == site).expect("site").t_s_site.to_isometry().translation.vector;
    let pose: BTreeMap<&str, Isometry3<f64>> =
        truth.image_poses.iter().map(|p| (p.image.as_str(), p.t_s_rover.to_isometry())).collect();
    let by_id: BTreeMap<&str, &dataset::manifest::ImageRecord> =
        ds.manifest.images.iter().map(|i| (i.id.as_str(), i)).collect();
    let cfg = TriangulateConfig::default();
    for l in ds.manifest.images.iter().filter(|i| i.site == site && i.purpose == ImagePurpose::Panorama) {
        let Some(r) = l.stereo_partner.as_deref().and_then(|id| by_id.get(id)) else { continue };
        if !l.id.ends_with("_l") && !l.id.contains("_l_") {
            continue;
        }
        let (Some(tl), Some(tr)) = (pose.get(l.id.as_str()), pose.get(r.id.as_str())) else { continue };
        let pair = StereoPair {
            name: l.id.clone(),
            left: Some(mapping::raster::read_gray(&ds.path(&l.file))?),
            right: Some(mapping::raster::read_gray(&ds.path(&r.file))?),
            left_model: l.model_rover.transformed(tl),
            right_model: r.model_rover.transformed(tr),
            rectified: false,
        };
        let Ok(tri) = triangulate_pair(&pair, &cfg) else { continue };
        let strays: Vec<_> = tri
            .points
            .iter()
            .filter(|g| {
                let d = g.p - origin;
                -d.z > MIN_UP && d.x.hypot(d.y) < MAX_R
            })
            .collect();
        if !strays.is_empty() {
            let (mut n, mut e, mut up, mut rng) = (0.0, 0.0, 0.0, 0.0);
            for g in &strays {
                let d = g.p - origin;
                n += d.x;
                e += d.y;
                up += -d.z;
                rng += g.range_m;
            }
            let k = strays.len() as f64;
            let px: Vec<_> = strays.iter().filter_map(|g| pair.left_model.project(&g.p).ok()).collect();
            let (mut i0, mut i1, mut j0, mut j1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
            for q in &px {
                (i0, i1, j0, j1) = (i0.min(q.x), i1.max(q.x), j0.min(q.y), j1.max(q.y));
            }
            println!("  left pixels: samples {i0:.0}–{i1:.0}, lines {j0:.0}–{j1:.0}");
            if args.get(3).is_some_and(|id| id == &l.id) {
                probe(&pair, &tri, (i0, i1, j0, j1))?;
            }
            println!(
                "{}: {} of {} points above {MIN_UP} m within {MAX_R} m; mean north {:+.2} east {:+.2} up {:+.2} m, range {:.2} m",
                l.id,
                strays.len(),
                tri.points.len(),
                n / k,
                e / k,
                up / k,
                rng / k
            );
        }
    }
    Ok(())
}

/// The rectified disparities over the strays' box and, at every fourth pixel of it, the
/// correlation of the 7 × 7 windows at disparities 0 to the search's end.
fn probe(pair: &StereoPair, tri: &mapping::stereo::TriangulatedPair, bbox: (f64, f64, f64, f64)) -> anyhow::Result<()> {
    use camera::Interpolation;
    use camera::stereo::{RectifyConfig, StereoRig};
    let left = pair.left.as_ref().expect("left");
    let right = pair.right.as_ref().expect("right");
    let rig = StereoRig::new(pair.left_model, pair.right_model, left.width(), left.height())?;
    let rect = rig.rectify(&RectifyConfig::default())?;
    let li = rect.left_map.resample(left, Interpolation::Bicubic, 0.0);
    let ri = rect.right_map.resample(right, Interpolation::Bicubic, 0.0);
    let (i0, i1, j0, j1) = (bbox.0 as usize, bbox.1 as usize, bbox.2 as usize, bbox.3 as usize);
    for j in (j0..=j1).step_by(2) {
        let row: Vec<String> =
            (i0..=i1).map(|i| tri.disparity.get(i, j).map_or("  . ".into(), |d| format!("{d:4.1}"))).collect();
        println!("  d row {j:3}: {}", row.join(" "));
    }
    for j in (j0..=j1).step_by(4) {
        for i in (i0..=i1).step_by(4) {
            let d = tri.disparity.get(i, j);
            let prof: Vec<String> = (0..tri.num_disparities)
                .map(|k| {
                    mapping::stereo::window_ncc(&li, &ri, i, j, k as f64).map_or(" -- ".into(), |c| format!("{c:+.2}"))
                })
                .collect();
            println!(
                "  ({i},{j}) d {d:?} L {:.0} R {:.0}: {}",
                li.get(i, j).unwrap_or(0.0),
                ri.get(i, j).unwrap_or(0.0),
                prof.join(" ")
            );
        }
    }
    Ok(())
}
