//! Writes a seeded synthetic BAL problem (Snavely cameras along a winding street, points on the
//! facades, Gaussian pixel noise, perturbed initial values), for benchmarking on a problem the
//! solver was not tuned on.
//!
//! `cargo run --release -p bundle --example synth_bal -- OUT.txt [SEED] [CAMERAS] [POINTS]`
#![allow(clippy::print_stdout, clippy::print_stderr)]

use std::f64::consts::PI;

use bundle::bal::write_bal;
use bundle::{CameraBlock, Observation, Problem, bal::Snavely};
use nalgebra::{Rotation3, SVector, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

/// Half the image width, pixels: observations beyond are not made.
const HALF_IMAGE_PX: f64 = 600.0;
/// Pixel noise σ.
const NOISE_PX: f64 = 0.7;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let out = args.get(1).ok_or("usage: synth_bal OUT.txt [SEED] [CAMERAS] [POINTS]")?;
    let seed: u64 = args.get(2).map_or(Ok(1), |s| s.parse())?;
    let nc: usize = args.get(3).map_or(Ok(400), |s| s.parse())?;
    let np: usize = args.get(4).map_or(Ok(40_000), |s| s.parse())?;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let n01 = Normal::new(0.0, 1.0)?;
    // A winding street: arc length s, centre-line (x(s), y(s)), facades at ±8 m, heights 0–12 m.
    let length = 2.0 * nc as f64; // 2 m between cameras
    let centre = |s: f64| Vector3::new(s, 30.0 * (s / 150.0).sin(), 0.0);
    let heading = |s: f64| {
        let d = centre(s + 0.5) - centre(s - 0.5);
        d.y.atan2(d.x)
    };
    let mut points = Vec::with_capacity(np);
    for _ in 0..np {
        let s = rng.random_range(0.0..length);
        let side = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
        let h = heading(s);
        let normal = Vector3::new(-h.sin(), h.cos(), 0.0);
        let off = side * (8.0 + rng.random_range(0.0..2.0));
        points.push(centre(s) + normal * off + Vector3::new(0.0, 0.0, rng.random_range(0.0..12.0)));
    }
    // Cameras: along the street, looking alternately left-forward and right-forward (so each facade
    // point is seen from several cameras); BAL cameras look down their −Z.
    let mut truth = Vec::with_capacity(nc);
    for i in 0..nc {
        let s = 2.0 * i as f64 + 1.0;
        let side = if i % 2 == 0 { 1.0 } else { -1.0 };
        let yaw = heading(s) + side * (PI / 2.0 - 0.5);
        let pos = centre(s) + Vector3::new(0.0, 0.0, 1.6);
        // Camera frame: −Z along the view direction, +Y up.
        let view = Vector3::new(yaw.cos(), yaw.sin(), 0.0);
        let up = Vector3::z();
        let z = -view;
        let x = up.cross(&z).normalize();
        let y = z.cross(&x);
        let r_cam_world = Rotation3::from_matrix_unchecked(nalgebra::Matrix3::from_rows(&[
            x.transpose(),
            y.transpose(),
            z.transpose(),
        ]));
        let w = r_cam_world.scaled_axis();
        let t = -(r_cam_world * pos);
        let f = 500.0 + 100.0 * rng.random::<f64>();
        let k1 = -0.05 + 0.02 * n01.sample(&mut rng);
        let k2 = 0.01 * n01.sample(&mut rng);
        truth.push(SVector::<f64, 9>::from_column_slice(&[w.x, w.y, w.z, t.x, t.y, t.z, f, k1, k2]));
    }
    let mut observations = Vec::new();
    for (j, x) in points.iter().enumerate() {
        let s_est = x.x; // cameras near the point along the street
        let lo = ((s_est - 40.0) / 2.0).max(0.0) as usize;
        let hi = (((s_est + 40.0) / 2.0).max(0.0) as usize).min(nc);
        for (c, cam) in truth.iter().enumerate().take(hi).skip(lo) {
            let r = Rotation3::new(Vector3::new(cam[0], cam[1], cam[2]));
            let p = r * x + Vector3::new(cam[3], cam[4], cam[5]);
            if p.z > -1.0 || p.z < -30.0 {
                continue;
            }
            let Some(px) = Snavely.predict(&Snavely.prepare(cam), 0, x) else { continue };
            if px.x.abs() > HALF_IMAGE_PX || px.y.abs() > HALF_IMAGE_PX {
                continue;
            }
            let px = px + NOISE_PX * nalgebra::Vector2::new(n01.sample(&mut rng), n01.sample(&mut rng));
            observations.push(Observation { camera: c, point: j, sensor: 0, pixel: [px.x, px.y], sigma_px: 1.0 });
        }
    }
    // Keep points seen at least twice; renumber.
    let mut count = vec![0usize; np];
    for o in &observations {
        count[o.point] += 1;
    }
    let mut map = vec![usize::MAX; np];
    let mut kept = Vec::new();
    for j in 0..np {
        if count[j] >= 2 {
            map[j] = kept.len();
            kept.push(points[j]);
        }
    }
    let observations: Vec<Observation> = observations
        .into_iter()
        .filter(|o| map[o.point] != usize::MAX)
        .map(|o| Observation { point: map[o.point], ..o })
        .collect();
    // Perturbed initial values.
    let cams: Vec<SVector<f64, 9>> = truth
        .iter()
        .map(|c| {
            let mut c = *c;
            for a in 0..3 {
                c[a] += 0.002 * n01.sample(&mut rng);
                c[3 + a] += 0.05 * n01.sample(&mut rng);
            }
            c[6] *= 1.0 + 0.01 * n01.sample(&mut rng);
            c
        })
        .collect();
    let pts: Vec<Vector3<f64>> = kept
        .iter()
        .map(|x| x + 0.1 * Vector3::new(n01.sample(&mut rng), n01.sample(&mut rng), n01.sample(&mut rng)))
        .collect();
    let problem = Problem::new(Snavely, cams, pts, observations)?;
    let tmp = format!("{out}.tmp");
    std::fs::write(&tmp, write_bal(&problem))?;
    std::fs::rename(&tmp, out)?;
    eprintln!(
        "synth_bal: seed {seed}: {} cameras, {} points, {} observations -> {out}",
        problem.cameras.len(),
        problem.points.len(),
        problem.observations.len()
    );
    Ok(())
}
