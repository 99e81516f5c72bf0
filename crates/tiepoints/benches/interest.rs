//! The Förstner operator on one 1024 × 1024 image (`cargo bench -p tiepoints --bench interest`).
#![allow(missing_docs, clippy::unwrap_used)]

use camera::GrayImage;
use tiepoints::{ForstnerConfig, GridConfig, forstner, select_grid};

fn main() {
    divan::main();
}

/// A textured 1024² image: a sum of seeded sinusoids at several scales (no file needed).
fn texture(size: usize) -> GrayImage {
    let waves: Vec<(f64, f64, f64, f64)> = (0..24)
        .map(|k| {
            let k = k as f64;
            let f = 0.02 * 1.25f64.powf(k);
            let a = (k * 2.399).rem_euclid(std::f64::consts::TAU);
            (f * a.cos(), f * a.sin(), (k * 1.7).sin(), 1.0 / (1.0 + 0.3 * k))
        })
        .collect();
    GrayImage::from_fn(size, size, |i, j| {
        let (x, y) = (i as f64, j as f64);
        let v: f64 = waves.iter().map(|(fx, fy, ph, amp)| amp * (fx * x + fy * y + ph).sin()).sum();
        (0.5 + 0.08 * v) as f32
    })
}

#[divan::bench]
fn forstner_1024(bencher: divan::Bencher) {
    let img = texture(1024);
    let config = ForstnerConfig::default();
    bencher.bench(|| forstner(divan::black_box(&img), &config).unwrap().len());
}

#[divan::bench]
fn forstner_and_grid_1024(bencher: divan::Bencher) {
    let img = texture(1024);
    let config = ForstnerConfig::default();
    let grid = GridConfig::default();
    bencher.bench(|| {
        let p = forstner(divan::black_box(&img), &config).unwrap();
        select_grid(&img, &p, &grid).unwrap().len()
    });
}
