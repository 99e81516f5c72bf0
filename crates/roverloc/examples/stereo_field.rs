//! The front Hazcam pair's calibration error as a pixel field: for left pixels over the lower
//! image and ranges 1–4 m, the true right pixel of the true left ray's point, triangulated through
//! the recorded models and reprojected into the recorded right model; the residual (right x, y)
//! per cell and the range error. A diagnostic, not a test.
#![allow(clippy::print_stdout, missing_docs)]
use anyhow::{Context, Result};
use dataset::Dataset;
use dataset::manifest::ImagePurpose;

fn main() -> Result<()> {
    let dir = std::env::args().nth(1).context("usage: stereo_field DATASET")?;
    let ds = Dataset::load(std::path::Path::new(&dir))?;
    let truth = ds.load_truth()?.context("no truth")?;
    let m = &ds.manifest;
    let left = m
        .images
        .iter()
        .find(|i| {
            i.purpose == ImagePurpose::VisualOdometry && i.camera == "front_hazcam_left" && i.stereo_partner.is_some()
        })
        .context("no VO pair")?;
    let right = m.images.iter().find(|x| left.stereo_partner.as_ref() == Some(&x.id)).context("no partner")?;
    let (lt, rt) = (
        &truth.camera_model(&left.id).context("t")?.model_rover,
        &truth.camera_model(&right.id).context("t")?.model_rover,
    );
    let image = camera::image::read_png(&ds.path(&left.file))?;
    let (w, h) = (image.width() as f64, image.height() as f64);
    let c = nalgebra::Matrix2::identity() * 0.04;
    println!("cells: left pixel (x, y) | for ranges 1, 2, 4 m: right-pixel residual x, y (px) and range error (mm)");
    for j in 0..5 {
        for i in 0..5 {
            let px = nalgebra::Point2::new(w * (0.1 + 0.2 * f64::from(i)), h * (0.45 + 0.12 * f64::from(j)));
            let Ok(ray) = lt.unproject(&px) else { continue };
            let mut line = format!("({:5.1}, {:5.1})", px.x, px.y);
            for range in [1.0, 2.0, 4.0] {
                let x = ray.origin + ray.direction.normalize() * range;
                let Ok(pr) = rt.project(&x) else { continue };
                let Some((x0, _, _)) = vo_stereo::stereo::triangulate(
                    &left.model_rover,
                    &right.model_rover,
                    &px,
                    &pr,
                    &c,
                    &c,
                    [0.1, 1000.0],
                ) else {
                    continue;
                };
                let Ok(back) = right.model_rover.project(&x0) else { continue };
                let Ok(rec) = left.model_rover.unproject(&px) else { continue };
                let dr = (x0 - rec.origin).norm() - range;
                line += &format!(" | {:+.3} {:+.3} {:+6.1}", pr.x - back.x, pr.y - back.y, dr * 1000.0);
            }
            println!("{line}");
        }
    }
    Ok(())
}
