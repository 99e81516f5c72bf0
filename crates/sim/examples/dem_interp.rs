//! How well a truth DEM of a given spacing stands for the true surface (terrain and rocks) near
//! the rover: the RMS of bilinear interpolation on grids of 0.1, 0.05, 0.02 and 0.01 m against the
//! exact elevation at 20 000 quasi-random points within 5 m of `quick`'s landing point. It sets
//! the spacing of the fine site DEMs the DTM is scored against (`truth/site_dem`).
//!
//! `cargo run --release -p sim --example dem_interp`
#![allow(clippy::unwrap_used, clippy::print_stdout)]
use sim::Ground;
use sim::scenario::{Scenario, derive_seed, seeds};
use sim::world::World;
fn main() {
    let s = Scenario::load("quick").unwrap();
    let world = World::generate(&s.scene.world, derive_seed(s.seed, seeds::WORLD)).unwrap();
    for spacing in [0.1f64, 0.05, 0.02, 0.01] {
        let (mut sq, mut n) = (0.0, 0usize);
        let mut k = 0u64;
        while n < 20000 {
            k += 1;
            // Quasi-random points within 5 m.
            let a = (k as f64 * 0.618_033_988_75).fract() * std::f64::consts::TAU;
            let r = 5.0 * ((k as f64 * 0.754_877_666).fract()).sqrt();
            let (pn, pe) = (r * a.cos() + 0.013, r * a.sin() - 0.007);
            let (i, j) = ((pn / spacing).floor(), (pe / spacing).floor());
            let (fi, fj) = (pn / spacing - i, pe / spacing - j);
            let h = |di: f64, dj: f64| world.elevation_m((i + di) * spacing, (j + dj) * spacing);
            let bil = (1.0 - fi) * ((1.0 - fj) * h(0.0, 0.0) + fj * h(0.0, 1.0))
                + fi * ((1.0 - fj) * h(1.0, 0.0) + fj * h(1.0, 1.0));
            let d = bil - world.elevation_m(pn, pe);
            sq += d * d;
            n += 1;
        }
        println!(
            "truth grid {spacing} m: bilinear interpolation RMS error within 5 m = {:.2} cm",
            100.0 * (sq / n as f64).sqrt()
        );
    }
}
