//! Correlation and least-squares template matching (the paper's Eq. 1–2).
//!
//! A template `T(u)` of `(2h+1)²` pixels is taken from the reference image around a point. In the
//! other image the match is the affine map `x = p + A u` and radiometric gain and offset with
//! `T(u) ≈ r₁ · I(p + A u) + r₀` (Eq. 1: the affine geometry, Eq. 2: the radiometry), solved by
//! Gauss–Newton for `[p, A, r₀, r₁]` from a start given by normalised cross-correlation.

use camera::GrayImage;
use nalgebra::{Matrix2, Point2, SMatrix, SVector, Vector2};

/// A square template: samples at the offsets `u ∈ [−h, h]²`, row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct Template {
    /// Half side `h`, pixels.
    pub half: usize,
    /// Values, row-major, `(2h+1)²`.
    pub values: Vec<f64>,
}

impl Template {
    /// Samples `image` at `centre + A·u` (bilinear); `None` when any sample falls off the image.
    pub fn sample(image: &GrayImage, centre: &Point2<f64>, a: &Matrix2<f64>, half: usize) -> Option<Self> {
        let n = 2 * half + 1;
        let mut values = Vec::with_capacity(n * n);
        let h = half as f64;
        for j in 0..n {
            for i in 0..n {
                let u = Vector2::new(i as f64 - h, j as f64 - h);
                let x = centre + a * u;
                values.push(image.sample_bilinear(x.x, x.y)?);
            }
        }
        Some(Self { half, values })
    }

    /// Mean and standard deviation of the values.
    pub fn stats(&self) -> (f64, f64) {
        let n = self.values.len().max(1) as f64;
        let mean = self.values.iter().sum::<f64>() / n;
        let var = self.values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n;
        (mean, var.sqrt())
    }
}

/// Normalised cross-correlation of two templates of the same size (−1..1; 0 for a flat one).
pub fn ncc(a: &Template, b: &Template) -> f64 {
    let (ma, sa) = a.stats();
    let (mb, sb) = b.stats();
    if sa <= 0.0 || sb <= 0.0 || a.values.len() != b.values.len() {
        return 0.0;
    }
    let n = a.values.len() as f64;
    a.values.iter().zip(&b.values).map(|(x, y)| (x - ma) * (y - mb)).sum::<f64>() / (n * sa * sb)
}

/// The result of least-squares matching.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LsmMatch {
    /// Matched position of the template centre, pixels.
    pub pixel: Point2<f64>,
    /// The affine part `A`.
    pub affine: Matrix2<f64>,
    /// Covariance of `pixel` from the residuals (`σ̂₀² (JᵀJ)⁻¹`), pixels².
    pub covariance_px2: Matrix2<f64>,
    /// Correlation of the template with the resampled match.
    pub ncc: f64,
    /// Gauss–Newton iterations used.
    pub iterations: usize,
}

/// Least-squares matching of `template` into `image` from the start `(p0, A0)`. `None` when it
/// leaves the image, diverges (moves more than `max_shift_px` from `p0`, or `A` degenerates), or
/// the normal matrix is singular.
pub fn lsm(
    template: &Template,
    image: &GrayImage,
    p0: &Point2<f64>,
    a0: &Matrix2<f64>,
    max_shift_px: f64,
) -> Option<LsmMatch> {
    let half = template.half;
    let n = 2 * half + 1;
    let h = half as f64;
    // Parameters: [px, py, a11, a12, a21, a22, r0, r1].
    let mut p = *p0;
    let mut a = *a0;
    let (mt, st) = template.stats();
    if st <= 0.0 {
        return None;
    }
    let mut r0 = 0.0;
    let mut r1 = 1.0;
    // Start the radiometry from the moments.
    if let Some(t) = Template::sample(image, &p, &a, half) {
        let (mi, si) = t.stats();
        if si > 0.0 {
            r1 = st / si;
            r0 = mt - r1 * mi;
        }
    }
    let mut iterations = 0;
    let mut last_cov = Matrix2::zeros();
    for it in 0..15 {
        iterations = it + 1;
        let mut jtj = SMatrix::<f64, 8, 8>::zeros();
        let mut jtr = SVector::<f64, 8>::zeros();
        let mut ss = 0.0;
        for j in 0..n {
            for i in 0..n {
                let u = Vector2::new(i as f64 - h, j as f64 - h);
                let x = p + a * u;
                let v = image.sample_bilinear(x.x, x.y)?;
                let gx = 0.5 * (image.sample_bilinear(x.x + 1.0, x.y)? - image.sample_bilinear(x.x - 1.0, x.y)?);
                let gy = 0.5 * (image.sample_bilinear(x.x, x.y + 1.0)? - image.sample_bilinear(x.x, x.y - 1.0)?);
                let r = template.values[j * n + i] - (r1 * v + r0);
                let (gx, gy) = (r1 * gx, r1 * gy);
                let jrow =
                    SVector::<f64, 8>::from_column_slice(&[gx, gy, gx * u.x, gx * u.y, gy * u.x, gy * u.y, 1.0, v]);
                jtj += jrow * jrow.transpose();
                jtr += jrow * r;
                ss += r * r;
            }
        }
        let inv = jtj.try_inverse()?;
        let d = inv * jtr;
        if !d.iter().all(|v| v.is_finite()) {
            return None;
        }
        p += Vector2::new(d[0], d[1]);
        a += Matrix2::new(d[2], d[3], d[4], d[5]);
        r0 += d[6];
        r1 += d[7];
        let dof = (n * n) as f64 - 8.0;
        let s0 = ss / dof.max(1.0);
        last_cov = Matrix2::new(inv[(0, 0)], inv[(0, 1)], inv[(1, 0)], inv[(1, 1)]) * s0;
        if (p - p0).norm() > max_shift_px || a.determinant().abs() < 0.2 || a.determinant().abs() > 5.0 || r1 <= 0.0 {
            return None;
        }
        if d[0].hypot(d[1]) < 0.005 && d.fixed_rows::<4>(2).norm() < 1e-4 {
            break;
        }
    }
    let matched = Template::sample(image, &p, &a, half)?;
    Some(LsmMatch { pixel: p, affine: a, covariance_px2: last_cov, ncc: ncc(template, &matched), iterations })
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    /// A smooth random-looking texture (a sum of sines) warped by a known affine map and a
    /// radiometric change: LSM recovers the shift to 0.02 px and the affine part to 0.005.
    #[test]
    fn lsm_recovers_a_known_affine_warp_and_radiometry() {
        let tex = |x: f64, y: f64| {
            100.0
                + 30.0 * (0.31 * x + 0.17 * y).sin()
                + 25.0 * (0.23 * x - 0.41 * y + 1.0).sin()
                + 20.0 * (0.53 * x + 0.07 * y + 2.0).cos()
        };
        let reference = GrayImage::from_fn(80, 80, |i, j| tex(i as f64, j as f64) as f32);
        // The other image: I'(x) = 0.8·tex(B (x − c) + c0) + 5, so the template at c0 is found
        // at x = c + B⁻¹ u, i.e. A = B⁻¹.
        let b = Matrix2::new(1.05, 0.08, -0.06, 0.97);
        let (c0, c) = (Vector2::new(40.0, 40.0), Vector2::new(43.3, 37.6));
        let other = GrayImage::from_fn(80, 80, |i, j| {
            let q = b * (Vector2::new(i as f64, j as f64) - c) + c0;
            (0.8 * tex(q.x, q.y) + 5.0) as f32
        });
        let t = Template::sample(&reference, &Point2::from(c0), &Matrix2::identity(), 7).unwrap();
        let m = lsm(&t, &other, &Point2::new(42.0, 38.5), &Matrix2::identity(), 5.0).unwrap();
        assert!((m.pixel - Point2::from(c)).norm() < 0.02, "{m:?}");
        let a_true = b.try_inverse().unwrap();
        assert!((m.affine - a_true).abs().max() < 5e-3, "{m:?}");
        assert!(m.ncc > 0.999);
    }

    #[test]
    fn ncc_of_a_flat_template_is_zero() {
        let a = Template { half: 1, values: vec![1.0; 9] };
        let b = Template { half: 1, values: (0..9).map(f64::from).collect() };
        assert_eq!(ncc(&a, &b), 0.0);
        assert!((ncc(&b, &b) - 1.0).abs() < 1e-12);
    }
}
