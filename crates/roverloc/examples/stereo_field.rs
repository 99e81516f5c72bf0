//! The front Hazcam pair's calibration error as a pixel field: for left pixels over the lower
//! image and ranges 1–4 m, the true right pixel of the true left ray's point, triangulated through
//! the recorded models and reprojected into the recorded right model; the residual (right x, y)
//! per cell and the range error. A diagnostic, not a test.
//!
//! `cargo run --release -p roverloc --example stereo_field -- DATASET`
#![allow(clippy::print_stdout, missing_docs)]
use anyhow::{Context, Result};
use dataset::Dataset;
use roverloc::stages::vo::{first_vo_pair, through_recorded};

fn main() -> Result<()> {
    let dir = std::env::args().nth(1).context("usage: stereo_field DATASET")?;
    let ds = Dataset::load(std::path::Path::new(&dir))?;
    let truth = ds.load_truth()?.context("the dataset has no truth")?;
    let (left, right) = first_vo_pair(&ds).context("the dataset has no front-Hazcam VO pair")?;
    let true_model = |id: &str| truth.camera_model(id).map(|m| m.model_rover).context("no true model");
    let (lt, rt) = (true_model(&left.id)?, true_model(&right.id)?);
    let image = camera::image::read_png(&ds.path(&left.file))?;
    let (w, h) = (image.width() as f64, image.height() as f64);
    println!("cells: left pixel (x, y) | for ranges 1, 2, 4 m: right-pixel residual x, y (px) and range error (mm)");
    for j in 0..5 {
        for i in 0..5 {
            let px = nalgebra::Point2::new(w * (0.1 + 0.2 * f64::from(i)), h * (0.45 + 0.12 * f64::from(j)));
            let Ok(rec) = left.model_rover.unproject(&px) else { continue };
            let mut line = format!("({:5.1}, {:5.1})", px.x, px.y);
            for range in [1.0, 2.0, 4.0] {
                let Some(view) = through_recorded((left, right), (&lt, &rt), &px, range) else { continue };
                let Ok(back) = right.model_rover.project(&view.triangulated) else { continue };
                let dr = (view.triangulated - rec.origin).norm() - range;
                let (dx, dy) = (view.right_px.x - back.x, view.right_px.y - back.y);
                line += &format!(" | {dx:+.3} {dy:+.3} {:+6.1}", dr * 1000.0);
            }
            println!("{line}");
        }
    }
    Ok(())
}
