//! Which pixels bias VO's steps: every converged step refined in pixel space
//! ([`vo_stereo::refine_in_pixels`]) with its measured pixels, and again with some of them
//! replaced by their true positions (the earlier left pixel's true ground point projected by the
//! true models), or only the pairs within 0.5 / 0.25 px of the truth kept, or every pixel weighted
//! alike. The mean error of the steps (forward, vertical, pitch) per variant says which
//! measurement carries the bias. A diagnostic, not a test.
//!
//! `cargo run --release -p roverloc --example vo_pixel_attrib -- DATASET`
#![allow(clippy::print_stdout, missing_docs)]

use anyhow::{Context, Result};
use dataset::Dataset;
use vo_stereo::{MotionEstimate, StepModels, VoConfig, refine_in_pixels};

fn main() -> Result<()> {
    let dir = std::env::args().nth(1).context("usage: vo_pixel_attrib DATASET")?;
    let ds = Dataset::load(std::path::Path::new(&dir))?;
    let truth = ds.load_truth()?.context("the dataset has no truth")?;
    let run = roverloc::stages::vo::run(&ds)?;
    let m = &ds.manifest;
    let rec = |id: &str| m.images.iter().find(|i| i.id == id);
    let pose = |id: &str| truth.image_poses.iter().find(|p| p.image == id).map(|p| p.t_s_rover.to_isometry());
    let names = [
        "measured",
        "all true",
        "later left true",
        "rights true",
        "true, recorded models",
        "measured, pairs within 0.5 px of truth",
        "measured, within 0.25 px",
        "measured, every pixel 0.25 px",
        "measured, every pixel 0.4 px",
    ];
    let mut sums = vec![(0usize, [0.0f64; 3]); names.len()];
    for (step, pairs) in run.steps.iter().zip(&run.step_pairs) {
        let Ok((motion, cov)) = &step.vo else { continue };
        let (Some(pl), Some(nl)) = (rec(&step.prev), rec(&step.next)) else { continue };
        let (Some(pr), Some(nr)) =
            (pl.stereo_partner.as_deref().and_then(rec), nl.stereo_partner.as_deref().and_then(rec))
        else {
            continue;
        };
        let (Some(a), Some(b)) = (pose(&step.prev), pose(&step.next)) else { continue };
        let true_step = a.inverse() * b;
        let Some(range) = truth.range_image(&step.prev)? else { continue };
        let ts = [pl, pr, nl, nr].map(|i| truth.camera_model(&i.id));
        let [Some(tpl), Some(tpr), Some(tnl), Some(tnr)] = ts else { continue };
        let recorded =
            StepModels { prev: [&pl.model_rover, &pr.model_rover], next: [&nl.model_rover, &nr.model_rover] };
        let true_models =
            StepModels { prev: [&tpl.model_rover, &tpr.model_rover], next: [&tnl.model_rover, &tnr.model_rover] };
        // The true pixels of every pair (None where the truth does not project).
        let true_px: Vec<_> = pairs
            .iter()
            .map(|p| {
                let px = p.pixels?;
                let r = range.bilinear(px.prev[0].x, px.prev[0].y, 0.05)?;
                let ray = tpl.model_s.unproject(&px.prev[0]).ok()?;
                let x = ray.origin + ray.direction.normalize() * r;
                Some([tpr.model_s.project(&x).ok()?, tnl.model_s.project(&x).ok()?, tnr.model_s.project(&x).ok()?])
            })
            .collect();
        let start = MotionEstimate { t_prev_next: *motion, covariance: *cov, inliers: 0, chi2_per_dof: 1.0 };
        let cfg = VoConfig::for_image_size(range.width).motion;
        for (v, sum) in sums.iter_mut().enumerate() {
            let variant: Vec<_> = pairs
                .iter()
                .zip(&true_px)
                .filter_map(|(p, t)| {
                    let t = (*t)?;
                    let mut q = *p;
                    let px = q.pixels.as_mut()?;
                    let worst =
                        (px.prev[1] - t[0]).norm().max((px.next[0] - t[1]).norm()).max((px.next[1] - t[2]).norm());
                    if (v == 5 && worst > 0.5) || (v == 6 && worst > 0.25) {
                        return None;
                    }
                    if v == 7 || v == 8 {
                        let c = nalgebra::Matrix2::identity() * if v == 7 { 0.0625 } else { 0.16 };
                        px.prev_cov = [c, c];
                        px.next_cov = [c, c];
                    }
                    match v {
                        1 | 4 => {
                            px.prev[1] = t[0];
                            px.next[0] = t[1];
                            px.next[1] = t[2];
                        }
                        2 => px.next[0] = t[1],
                        3 => {
                            px.prev[1] = t[0];
                            px.next[1] = t[2];
                        }
                        _ => {}
                    }
                    Some(q)
                })
                .collect();
            // Variants with true pixels go with the true models; the measured ones with the
            // recorded models, as the pipeline has them.
            let models = if matches!(v, 1..=3) { &true_models } else { &recorded };
            let Ok(e) = refine_in_pixels(&variant, models, &start, &cfg) else { continue };
            let d = e.t_prev_next.translation.vector - true_step.translation.vector;
            let rot = (e.t_prev_next.rotation * true_step.rotation.inverse()).scaled_axis();
            sum.0 += 1;
            sum.1[0] += d.x;
            sum.1[1] += d.z;
            sum.1[2] += rot.y;
        }
    }
    println!("variant | steps | mean forward error mm | mean vertical error mm | mean pitch error mrad");
    for (name, (n, s)) in names.iter().zip(&sums) {
        let nf = (*n).max(1) as f64;
        println!("{name} | {n} | {:+.3} | {:+.3} | {:+.4}", s[0] / nf * 1e3, s[1] / nf * 1e3, s[2] / nf * 1e3);
    }
    Ok(())
}
