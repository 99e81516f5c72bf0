//! Scores the pixels of VO's point pairs against truth: for every converged step, the earlier left
//! pixel's true ground point (the true range image along the true ray) projected by the true
//! models into the earlier right, the later left and the later right images, against the pixels
//! the stereo matching and the tracking found — binned by the earlier left pixel's row. A bias of
//! the tracking (later left) that changes with the row is a range-dependent error of the steps.
//! A diagnostic, not a test.
//!
//! `cargo run --release -p roverloc --example vo_track_truth -- DATASET`
#![allow(clippy::print_stdout, missing_docs)]

use anyhow::{Context, Result};
use dataset::Dataset;

fn main() -> Result<()> {
    let dir = std::env::args().nth(1).context("usage: vo_track_truth DATASET")?;
    let ds = Dataset::load(std::path::Path::new(&dir))?;
    let truth = ds.load_truth()?.context("the dataset has no truth")?;
    let run = roverloc::stages::vo::run(&ds)?;
    let m = &ds.manifest;
    let partner = |id: &str| m.images.iter().find(|i| i.id == id).and_then(|i| i.stereo_partner.clone());
    // Per row bin: n, then Σ and Σ² of (dx, dy) for prev-right, next-left, next-right.
    let mut bins = vec![(0usize, [[0.0f64; 2]; 3], [[0.0f64; 2]; 3]); 10];
    let mut height = 256.0;
    let mut gross = [0usize; 10];
    // VO_TRACK_CSV=path writes every pair's errors.
    let mut csv = std::env::var("VO_TRACK_CSV").ok().map(std::fs::File::create).transpose()?;
    for (step, pairs) in run.steps.iter().zip(&run.step_pairs) {
        if pairs.is_empty() {
            continue;
        }
        let (Some(pr_id), Some(nr_id)) = (partner(&step.prev), partner(&step.next)) else { continue };
        let Some(range) = truth.range_image(&step.prev)? else { continue };
        let Some(range_next) = truth.range_image(&step.next)? else { continue };
        height = range.height as f64;
        let models = [&step.prev, &pr_id, &step.next, &nr_id].map(|id| truth.camera_model(id).map(|c| &c.model_s));
        let [Some(pl), Some(pr), Some(nl), Some(nr)] = models else { continue };
        for p in pairs {
            let Some(px) = p.pixels else { continue };
            let Some(r) = range.bilinear(px.prev[0].x, px.prev[0].y, 0.05) else { continue };
            let Ok(ray) = pl.unproject(&px.prev[0]) else { continue };
            let x = ray.origin + ray.direction.normalize() * r;
            let (Ok(a), Ok(b), Ok(c)) = (pr.project(&x), nl.project(&x), nr.project(&x)) else { continue };
            let k = ((px.prev[0].y / height) * 10.0).floor().clamp(0.0, 9.0) as usize;
            if let Some(f) = csv.as_mut() {
                use std::io::Write;
                let (d0, d1, d2) = (px.prev[1] - a, px.next[0] - b, px.next[1] - c);
                // The tracking's error seen from the later image: the true point at the tracked
                // pixel projected back into the earlier left image.
                let back = range_next
                    .bilinear(px.next[0].x, px.next[0].y, 0.05)
                    .and_then(|rn| {
                        let ray = nl.unproject(&px.next[0]).ok()?;
                        pl.project(&(ray.origin + ray.direction.normalize() * rn)).ok()
                    })
                    .map_or([f64::NAN; 2], |q| [px.prev[0].x - q.x, px.prev[0].y - q.y]);
                writeln!(
                    f,
                    "{},{:.3},{:.3},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4}",
                    step.prev,
                    px.prev[0].x,
                    px.prev[0].y,
                    r,
                    d0.x,
                    d0.y,
                    d1.x,
                    d1.y,
                    d2.x,
                    d2.y,
                    px.next_cov[0][(1, 1)].sqrt(),
                    px.next[0].y,
                    back[0],
                    back[1]
                )?;
            }
            // Gross errors (the motion's outliers) apart.
            if (px.next[0] - b).norm() > 1.0 || (px.next[1] - c).norm() > 1.0 || (px.prev[1] - a).norm() > 1.0 {
                gross[k] += 1;
                continue;
            }
            bins[k].0 += 1;
            for (j, (meas, tru)) in [(px.prev[1], a), (px.next[0], b), (px.next[1], c)].iter().enumerate() {
                let d = meas - tru;
                for q in 0..2 {
                    bins[k].1[j][q] += d[q];
                    bins[k].2[j][q] += d[q] * d[q];
                }
            }
        }
    }
    println!(
        "earlier left row | pairs (> 1 px apart) | measured − true, mean (sd) px: earlier right x | later left x, y | later right x, y | later disparity error"
    );
    for (k, (n, s, s2)) in bins.iter().enumerate() {
        if *n == 0 {
            continue;
        }
        let nf = *n as f64;
        let f = |j: usize, q: usize| {
            let mu = s[j][q] / nf;
            format!("{mu:+.3} ({:.2})", (s2[j][q] / nf - mu * mu).max(0.0).sqrt())
        };
        let disp = (s[1][0] - s[2][0]) / nf;
        println!(
            "{:.1}–{:.1} | {n} ({}) | {} | {} {} | {} {} | {disp:+.3}",
            k as f64 / 10.0,
            (k + 1) as f64 / 10.0,
            gross[k],
            f(0, 0),
            f(1, 0),
            f(1, 1),
            f(2, 0),
            f(2, 1)
        );
    }
    let _ = height;
    Ok(())
}
