//! Scores VO's stereo matches against the true range images: for the stereo points of every
//! `STRIDE`-th front-Hazcam VO pair, the true right pixel of the left pixel (the left image's true
//! range along its true ray, projected by the true right model) against the matched one, binned
//! by image row — a matching error that varies with the row is a range-dependent disparity
//! error. Also the range of the point triangulated through the recorded models against the true
//! range. A diagnostic, not a test.
//!
//! `cargo run --release -p roverloc --example vo_stereo_truth -- DATASET [STRIDE]`
#![allow(clippy::print_stdout, missing_docs)]

use anyhow::{Context, Result};
use dataset::Dataset;
use dataset::manifest::ImagePurpose;
use vo_stereo::{StereoPair, VoConfig, stereo_points};

fn main() -> Result<()> {
    let dir = std::env::args().nth(1).context("usage: vo_stereo_truth DATASET [STRIDE]")?;
    let stride: usize = std::env::args().nth(2).map_or(Ok(10), |s| s.parse()).context("STRIDE")?;
    let ds = Dataset::load(std::path::Path::new(&dir))?;
    let truth = ds.load_truth()?.context("the dataset has no truth")?;
    let m = &ds.manifest;
    let lefts: Vec<_> = m
        .images
        .iter()
        .filter(|i| i.purpose == ImagePurpose::VisualOdometry && i.camera == "front_hazcam_left")
        .collect();
    // Per row bin (tenths of the height): n, Σ dx, Σ dx², Σ relative range error.
    let mut bins = [(0usize, 0.0f64, 0.0f64, 0.0f64); 10];
    for left in lefts.iter().step_by(stride.max(1)) {
        let Some(right) = left.stereo_partner.as_ref().and_then(|p| m.images.iter().find(|x| &x.id == p)) else {
            continue;
        };
        let Some(range) = truth.range_image(&left.id)? else { continue };
        let (Some(lt), Some(rt)) = (truth.camera_model(&left.id), truth.camera_model(&right.id)) else { continue };
        let li = camera::image::read_png(&ds.path(&left.file))?;
        let ri = camera::image::read_png(&ds.path(&right.file))?;
        let cfg = VoConfig::for_image_size(li.width());
        let pair = StereoPair { left: &li, right: &ri, left_model: &left.model_rover, right_model: &right.model_rover };
        let (_, points) = stereo_points(&pair, &cfg)?;
        for p in points {
            let Some(r) = range.bilinear(p.left_px.x, p.left_px.y, 0.05) else { continue };
            let Ok(ray) = lt.model_s.unproject(&p.left_px) else { continue };
            let x = ray.origin + ray.direction.normalize() * r;
            let Ok(pr) = rt.model_s.project(&x) else { continue };
            let dx = p.right_px.x - pr.x;
            let Ok(rec) = left.model_rover.unproject(&p.left_px) else { continue };
            let rel = ((p.position - rec.origin).norm() - r) / r;
            let b = ((p.left_px.y / li.height() as f64) * 10.0).floor().clamp(0.0, 9.0) as usize;
            bins[b].0 += 1;
            bins[b].1 += dx;
            bins[b].2 += dx * dx;
            bins[b].3 += rel;
        }
    }
    println!("row bin | points | right x − true (mean, sd) px | range error (recorded models) %");
    for (k, (n, s, s2, rel)) in bins.iter().enumerate() {
        if *n == 0 {
            continue;
        }
        let nf = *n as f64;
        let mean = s / nf;
        println!(
            "{:.1}–{:.1} | {n} | {mean:+.4} ({:.3}) | {:+.3}",
            k as f64 / 10.0,
            (k + 1) as f64 / 10.0,
            (s2 / nf - mean * mean).max(0.0).sqrt(),
            rel / nf * 100.0
        );
    }
    Ok(())
}
