//! A textured ground plane `z = 0` seen through CAHV cameras: images rendered by supersampling the
//! texture along each pixel's rays, and each match scored against the exact projection of the
//! plane point seen by the first image.

use camera::cahv::Cahv;
use camera::{CameraModel, GrayImage};
use nalgebra::{Matrix3, Point2, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tiepoints::{
    DepthRange, ForstnerConfig, GridConfig, LsmConfig, MatchConfig, OrientationUncertainty, View, forstner,
    least_squares_match, match_epipolar, select_grid,
};

/// A smooth random albedo on the plane: Gaussian blobs of 3–12 cm, seeded.
pub struct Texture {
    /// Blobs bucketed on a 0.4 m grid over `[−extent, extent]²` (each blob in every bucket its
    /// 3-σ disc touches).
    buckets: Vec<Vec<(f64, f64, f64, f64)>>,
    extent_m: f64,
    cols: usize,
}

const BUCKET_M: f64 = 0.4;

impl Texture {
    pub fn new(seed: u64, extent_m: f64, count: usize, sigma_m: (f64, f64)) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let blobs = (0..count)
            .map(|_| {
                (
                    rng.random_range(-extent_m..extent_m),
                    rng.random_range(-extent_m..extent_m),
                    rng.random_range(sigma_m.0..sigma_m.1),
                    rng.random_range(-0.25..0.25),
                )
            })
            .collect::<Vec<(f64, f64, f64, f64)>>();
        let cols = (2.0 * extent_m / BUCKET_M).ceil() as usize + 1;
        let mut buckets = vec![Vec::new(); cols * cols];
        for b in blobs {
            let r = 3.0 * b.2;
            let c0 = (((b.0 - r + extent_m) / BUCKET_M).floor().max(0.0) as usize).min(cols - 1);
            let c1 = (((b.0 + r + extent_m) / BUCKET_M).floor().max(0.0) as usize).min(cols - 1);
            let r0 = (((b.1 - r + extent_m) / BUCKET_M).floor().max(0.0) as usize).min(cols - 1);
            let r1 = (((b.1 + r + extent_m) / BUCKET_M).floor().max(0.0) as usize).min(cols - 1);
            for row in r0..=r1 {
                for col in c0..=c1 {
                    buckets[row * cols + col].push(b);
                }
            }
        }
        Self { buckets, extent_m, cols }
    }

    /// Albedo at (x, y).
    pub fn at(&self, x: f64, y: f64) -> f64 {
        let mut v = 0.4;
        let (c, r) = ((x + self.extent_m) / BUCKET_M, (y + self.extent_m) / BUCKET_M);
        if c < 0.0 || r < 0.0 || c >= self.cols as f64 || r >= self.cols as f64 {
            return v;
        }
        for &(bx, by, s, a) in &self.buckets[r as usize * self.cols + c as usize] {
            let d2 = (x - bx).powi(2) + (y - by).powi(2);
            if d2 < 9.0 * s * s {
                v += a * (-0.5 * d2 / (s * s)).exp();
            }
        }
        v
    }
}

/// A camera at `c` looking along azimuth `az` (from +X toward +Y) and depression `dip` below the
/// horizon (Z down is "down", as in the rover and S frames).
pub fn camera_at(c: Vector3<f64>, az: f64, dip: f64, focal_px: f64, size: usize) -> CameraModel {
    let fwd = Vector3::new(dip.cos() * az.cos(), dip.cos() * az.sin(), dip.sin());
    let right = Vector3::new(-az.sin(), az.cos(), 0.0);
    let down = fwd.cross(&right);
    let r = Matrix3::from_columns(&[right, down, fwd]);
    let pp = Point2::new((size as f64 - 1.0) / 2.0, (size as f64 - 1.0) / 2.0);
    CameraModel::Cahv(Cahv::from_optical_frame(c, &r, focal_px, focal_px, pp).unwrap())
}

/// Where pixel `px` of `model` meets the plane z = 0 (`None` above the horizon).
pub fn ground_point(model: &CameraModel, px: &Point2<f64>) -> Option<Vector3<f64>> {
    let ray = model.unproject(px).ok()?;
    if ray.direction.z <= 1e-9 {
        return None;
    }
    let t = -ray.origin.z / ray.direction.z;
    (t > 0.0).then(|| ray.at(t))
}

/// Renders the plane through `model` with 3 × 3 rays per pixel, plus Gaussian noise.
pub fn render(tex: &Texture, model: &CameraModel, size: usize, noise: f64, seed: u64) -> GrayImage {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    GrayImage::from_fn(size, size, |i, j| {
        let mut s = 0.0;
        for b in 0..3 {
            for a in 0..3 {
                let px = Point2::new(i as f64 - 1.0 / 3.0 + a as f64 / 3.0, j as f64 - 1.0 / 3.0 + b as f64 / 3.0);
                s += ground_point(model, &px).map_or(0.9, |p| tex.at(p.x, p.y));
            }
        }
        let n: f64 = rng.random_range(-1.0..1.0) + rng.random_range(-1.0..1.0) + rng.random_range(-1.0..1.0);
        (s / 9.0 + noise * n) as f32
    })
}

/// The true match in `b` of pixel `pa` of `a` on the plane.
pub fn truth(a: &CameraModel, b: &CameraModel, pa: &Point2<f64>) -> Option<Point2<f64>> {
    b.project(&ground_point(a, pa)?).ok()
}

fn percentile(v: &mut [f64], q: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q).round() as usize]
}

#[test]
fn a_stereo_pair_of_a_plane_matches_to_a_tenth_of_a_pixel() {
    // Navcam-like geometry at 192²: 20 cm baseline, 1.5 m above the plane, 40° down.
    let size = 192;
    let f = 230.0;
    let tex = Texture::new(7, 6.0, 6000, (0.015, 0.08));
    let left = camera_at(Vector3::new(0.0, -0.1, -1.5), 0.0, 40f64.to_radians(), f, size);
    let right = camera_at(Vector3::new(0.0, 0.1, -1.5), 0.0, 40f64.to_radians(), f, size);
    let img_l = render(&tex, &left, size, 0.002, 1);
    let img_r = render(&tex, &right, size, 0.002, 2);
    let points = forstner(&img_l, &ForstnerConfig::default()).unwrap();
    let picked = select_grid(&img_l, &points, &GridConfig { cells: 5, per_cell: 3, ..GridConfig::default() }).unwrap();
    assert!(picked.len() >= 40, "{} points picked", picked.len());
    let config = MatchConfig { depth: DepthRange { min_m: 0.5, max_m: 50.0 }, ..MatchConfig::default() };
    let pair = match_epipolar(
        &View { image: &img_l, model: &left },
        &View { image: &img_r, model: &right },
        &picked.iter().map(|p| p.position).collect::<Vec<_>>(),
        &config,
    );
    let mut errors: Vec<f64> =
        pair.matches.iter().map(|m| (truth(&left, &right, &m.pixel_a).unwrap() - m.pixel_b).norm()).collect();
    let n = errors.len();
    assert!(n as f64 >= 0.7 * picked.len() as f64, "{n} of {} matched: {:?}", picked.len(), pair.rejected);
    let outliers = errors.iter().filter(|e| **e > 2.0).count();
    let rms = (errors.iter().map(|e| e * e).sum::<f64>() / n as f64).sqrt();
    let p95 = percentile(&mut errors, 0.95);
    // Tolerances: no outlier; RMS 0.1 px and p95 0.2 px against the exact projection (the images
    // carry 0.002 noise on a 0.4 ± 0.25 texture, 3×3 supersampled).
    assert_eq!(outliers, 0, "errors {errors:?}");
    assert!(rms < 0.1 && p95 < 0.2, "rms {rms:.3} p95 {p95:.3}");
    // The precision estimate is of the same order as the true error (within a factor of 4 of the
    // RMS error either way).
    let sigma = pair.median_sigma_px().unwrap();
    assert!(sigma > rms / 4.0 && sigma < rms * 4.0, "sigma {sigma:.4} rms {rms:.4}");
}

#[test]
fn lsm_recovers_an_affine_warp_and_a_radiometric_change() {
    // B sees the plane from a camera rolled by 20°, 15 % nearer, brighter and with more contrast:
    // the local map is affine to first order, which LSM must absorb from a start at the truth's
    // position rounded to the pixel and the identity affine rotated by the roll.
    let size = 128;
    let tex = Texture::new(11, 4.0, 12000, (0.006, 0.03));
    let a = camera_at(Vector3::new(0.0, 0.0, -2.0), 0.0, 80f64.to_radians(), 300.0, size);
    let (hb, roll) = (1.7f64, 20f64);
    let mut b = camera_at(Vector3::new(0.0, 0.0, -hb), 0.0, 80f64.to_radians(), 300.0, size);
    if let CameraModel::Cahv(c) = &mut b {
        // Roll about the optical axis: rotate H' and V' in the image plane.
        let (s, co) = (roll.to_radians().sin(), roll.to_radians().cos());
        let (h, v) = (c.h - c.a * c.a.dot(&c.h), c.v - c.a * c.a.dot(&c.v));
        let centre = 63.5;
        c.h = co * h - s * v + centre * c.a;
        c.v = s * h + co * v + centre * c.a;
    }
    let img_a = render(&tex, &a, size, 0.001, 3);
    let img_b_raw = render(&tex, &b, size, 0.001, 4);
    let img_b = GrayImage::from_fn(size, size, |i, j| 0.05 + 1.3 * img_b_raw.get(i, j).unwrap());
    let (s, co) = (roll.to_radians().sin(), roll.to_radians().cos());
    let scale = 2.0 / hb;
    let a0 = nalgebra::Matrix2::new(co, -s, s, co) * scale;
    // The five strongest Förstner points of the central part of A.
    let points: Vec<Point2<f64>> = forstner(&img_a, &ForstnerConfig::default())
        .unwrap()
        .into_iter()
        .map(|p| p.position)
        .filter(|p| (p.x - 64.0).abs() < 30.0 && (p.y - 64.0).abs() < 30.0)
        .take(5)
        .collect();
    let mut checked = 0;
    for p in points {
        let t = truth(&a, &b, &p).unwrap();
        let q0 = Point2::new(t.x.round(), t.y.round());
        let m = least_squares_match(&img_a, &p, &img_b, &q0, &a0, &LsmConfig::default()).unwrap();
        let err = (m.position - t).norm();
        // Tolerance 0.05 px; the gain within 5 % of 1/1.3 (g₁ = r₀ + r₁ g₂).
        assert!(err < 0.05, "at {p}: error {err:.4} px");
        assert!((m.radiometry[1] - 1.0 / 1.3).abs() < 0.05, "gain {}", m.radiometry[1]);
        assert!(m.sigma_px > 0.0 && m.sigma_px < 0.1);
        checked += 1;
    }
    assert_eq!(checked, 5);
}

#[test]
fn a_wrong_orientation_prediction_is_rejected_not_matched_wrongly() {
    // The right camera's model says it is 20 cm farther right than it is, and the uncertainty
    // claimed is tiny: the epipolar band misses the true match by far more than its width, and the
    // pair must come out with (almost) no matches rather than wrong ones.
    let size = 160;
    let tex = Texture::new(5, 6.0, 5000, (0.015, 0.08));
    let left = camera_at(Vector3::new(0.0, -0.1, -1.5), 0.0, 40f64.to_radians(), 200.0, size);
    let right_true = camera_at(Vector3::new(0.0, 0.1, -1.5), 0.0, 40f64.to_radians(), 200.0, size);
    let right_claimed = camera_at(Vector3::new(0.0, 0.1, -1.3), 0.0, 43f64.to_radians(), 200.0, size);
    let img_l = render(&tex, &left, size, 0.002, 1);
    let img_r = render(&tex, &right_true, size, 0.002, 2);
    let points = forstner(&img_l, &ForstnerConfig::default()).unwrap();
    let picked = select_grid(&img_l, &points, &GridConfig::default()).unwrap();
    let config = MatchConfig {
        uncertainty: OrientationUncertainty { position_sigma_m: 0.001, attitude_sigma_rad: 0.0002 },
        ..MatchConfig::default()
    };
    let pair = match_epipolar(
        &View { image: &img_l, model: &left },
        &View { image: &img_r, model: &right_claimed },
        &picked.iter().map(|p| p.position).collect::<Vec<_>>(),
        &config,
    );
    let wrong = pair
        .matches
        .iter()
        .filter(|m| (truth(&left, &right_true, &m.pixel_a).unwrap() - m.pixel_b).norm() > 2.0)
        .count();
    // Tolerance: at most 5 % of the candidates accepted wrongly.
    assert!(
        wrong * 20 <= pair.candidates,
        "{wrong} wrong of {} candidates ({} accepted)",
        pair.candidates,
        pair.matches.len()
    );
}
