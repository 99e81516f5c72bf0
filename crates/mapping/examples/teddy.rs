//! Scores the dense matcher on a Middlebury pair (default: Teddy in `../shared/data/stereo/teddy`)
//! with `mapping::disparity::score`, with and without least-squares refinement.
//!
//! `cargo run --release -p mapping --example teddy -- [DIR] [P1 P2 UNIQUENESS]`
#![allow(clippy::print_stdout, clippy::unwrap_used)]

use std::path::PathBuf;

use mapping::disparity::{DenseConfig, dense_disparity, score};
use mapping::lsm::LsmConfig;
use mapping::raster::{read_gray, read_pnm_raw};

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let dir = args.get(1).map_or_else(
        || PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/stereo/teddy"),
        PathBuf::from,
    );
    let left = read_gray(&dir.join("im2.ppm"))?;
    let right = read_gray(&dir.join("im6.ppm"))?;
    let gt = read_pnm_raw(&dir.join("disp2.pgm"))?;
    let truth: Vec<f32> = gt.samples.iter().map(|&v| f32::from(v) / 4.0).collect();
    let mut config = DenseConfig::default();
    config.sgm.num_disparities = 64;
    if let (Some(p1), Some(p2), Some(u)) = (args.get(2), args.get(3), args.get(4)) {
        config.sgm.p1 = p1.parse()?;
        config.sgm.p2 = p2.parse()?;
        config.sgm.uniqueness = u.parse()?;
    }
    let mut lc = LsmConfig::default();
    if let (Some(r), Some(it), Some(aff)) = (args.get(5), args.get(6), args.get(7)) {
        lc.half_window_px = r.parse()?;
        lc.max_iterations = it.parse()?;
        lc.affine = aff == "1";
        lc.weight_sigma_px = args.get(8).map_or(Ok(lc.weight_sigma_px), |s| s.parse())?;
        lc.final_tolerance_px = args.get(9).map_or(Ok(lc.final_tolerance_px), |s| s.parse())?;
    }
    for lsm in [None, Some(lc)] {
        let mut best = f64::MAX;
        let mut out = None;
        for _ in 0..5 {
            let (map, stats) = dense_disparity(&left, &right, &DenseConfig { lsm, ..config })?;
            best = best.min(stats.sgm_s + stats.lsm_s);
            out = Some((map, stats));
        }
        let (map, stats) = out.unwrap();
        let s = score(&map.data, &truth, 1.0);
        println!(
            "{}: density {:.1} %, bad 1.0 {:.1} %, MAE {:.3} px, MAE good {:.3} px, best time {:.3} s (sgm {:.3}, lsm {:.3}, refined {})",
            if lsm.is_some() { "SGM+LSM" } else { "SGM    " },
            100.0 * s.density,
            100.0 * s.bad_fraction,
            s.mae_px,
            s.mae_good_px,
            best,
            stats.sgm_s,
            stats.lsm_s,
            stats.lsm_refined_px
        );
    }
    Ok(())
}
