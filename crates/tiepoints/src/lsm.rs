//! Least-squares matching (Grün 1985): the patch `g₁` round a point `p` of image 1 is fitted to
//! image 2 under an affine geometric and a linear radiometric model,
//!
//! `g₁(p + u) + v(u) = r₀ + r₁ · g₂(q + A u)`,   `u` on the `(2r + 1)²` template grid,
//!
//! by Gauss–Newton on the eight unknowns `[q_x, q_y, a₁₁, a₁₂, a₂₁, a₂₂, r₀, r₁]`. The match is `q`;
//! its covariance is `σ̂₀² (JᵀJ)⁻¹` restricted to `q`, with `σ̂₀² = vᵀv / (n − 8)` the a-posteriori
//! variance of unit weight. Derivation and caveats (the estimate ignores the correlation that
//! interpolation puts between residuals, so it is optimistic): `docs/notes/tiepoints.md`.

use camera::{GrayImage, Interpolation};
use nalgebra::{Matrix2, Point2, SMatrix, SVector, Vector2};
use serde::{Deserialize, Serialize};

/// Settings of least-squares matching.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LsmConfig {
    /// Half-size of the template, pixels.
    pub template_radius_px: usize,
    /// Gauss–Newton iterations at most.
    pub max_iterations: usize,
    /// Converged when the shift update is below this, pixels.
    pub convergence_px: f64,
    /// Rejected when `q` moves farther than this from its start, pixels.
    pub max_shift_px: f64,
    /// Rejected when the affine map's scale (`√|det A|`) leaves `[1/s, s]` of the start's.
    pub max_scale_change: f64,
    /// Rejected when the correlation of the fitted patches is below this.
    pub min_ncc: f64,
}

impl Default for LsmConfig {
    fn default() -> Self {
        Self {
            template_radius_px: 7,
            max_iterations: 30,
            convergence_px: 0.005,
            max_shift_px: 3.0,
            max_scale_change: 1.5,
            min_ncc: 0.7,
        }
    }
}

/// Why least-squares matching gave no match.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum LsmFailure {
    /// The template or the fitted window left an image.
    OutOfImage,
    /// The normal equations were singular (no texture).
    Singular,
    /// No convergence within the iterations allowed.
    NotConverged,
    /// The solution moved too far or the scale changed too much.
    Diverged,
    /// The radiometric gain came out non-positive, or the fitted correlation is too low.
    PoorFit,
}

/// A least-squares match.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LsmMatch {
    /// The match in image 2, `(sample, line)`.
    pub position: Point2<f64>,
    /// Covariance of `position`, px².
    pub covariance_px2: Matrix2<f64>,
    /// Semi-major axis of the 1-σ error ellipse, pixels.
    pub sigma_px: f64,
    /// A-posteriori σ̂₀ of the grey-value residuals, image units.
    pub sigma0: f64,
    /// The affine part `A` (template offsets in image 1 → offsets in image 2).
    pub affine: Matrix2<f64>,
    /// Radiometric offset `r₀` and gain `r₁`.
    pub radiometry: [f64; 2],
    /// Correlation of the template with the fitted window.
    pub ncc: f64,
    /// Iterations used.
    pub iterations: usize,
}

/// Fits the patch of `image1` round `p` to `image2`, starting at `q0` with affine `a0`.
pub fn least_squares_match(
    image1: &GrayImage,
    p: &Point2<f64>,
    image2: &GrayImage,
    q0: &Point2<f64>,
    a0: &Matrix2<f64>,
    config: &LsmConfig,
) -> Result<LsmMatch, LsmFailure> {
    let r = config.template_radius_px as isize;
    let method = Interpolation::Bicubic;
    let mut grid = Vec::with_capacity((2 * r as usize + 1).pow(2));
    let mut g1 = Vec::with_capacity(grid.capacity());
    for v in -r..=r {
        for u in -r..=r {
            let (u, v) = (u as f64, v as f64);
            g1.push(image1.sample(p.x + u, p.y + v, method).ok_or(LsmFailure::OutOfImage)?);
            grid.push(Vector2::new(u, v));
        }
    }
    let n = grid.len();
    let scale0 = a0.determinant().abs().sqrt();
    if !(scale0.is_finite() && scale0 > 0.0 && q0.x.is_finite() && q0.y.is_finite()) {
        return Err(LsmFailure::Diverged);
    }
    // Radiometry starts from the means and standard deviations.
    let mut q = q0.coords;
    let mut a = *a0;
    let (m1, s1) = mean_std(&g1);
    let g2_0: Option<Vec<f64>> = grid
        .iter()
        .map(|u| {
            let x = q + a * u;
            image2.sample(x.x, x.y, method)
        })
        .collect();
    let g2_0 = g2_0.ok_or(LsmFailure::OutOfImage)?;
    let (m2, s2) = mean_std(&g2_0);
    if s1 <= 0.0 || s2 <= 0.0 {
        return Err(LsmFailure::Singular);
    }
    // g₁ ≈ r₀ + r₁ g₂.
    let mut r1 = s1 / s2;
    let mut r0 = m1 - r1 * m2;
    let mut iterations = 0;
    let mut converged = false;
    let mut jtj = SMatrix::<f64, 8, 8>::zeros();
    while iterations < config.max_iterations {
        iterations += 1;
        jtj = SMatrix::<f64, 8, 8>::zeros();
        let mut jtv = SVector::<f64, 8>::zeros();
        for (u, &g1u) in grid.iter().zip(&g1) {
            let x = q + a * u;
            let (Some(g), Some(gxm), Some(gxp), Some(gym), Some(gyp)) = (
                image2.sample(x.x, x.y, method),
                image2.sample(x.x - 0.5, x.y, method),
                image2.sample(x.x + 0.5, x.y, method),
                image2.sample(x.x, x.y - 0.5, method),
                image2.sample(x.x, x.y + 0.5, method),
            ) else {
                return Err(LsmFailure::OutOfImage);
            };
            let (gx, gy) = (gxp - gxm, gyp - gym);
            // Residual of the observation g₁ (model minus observation).
            let v = r0 + r1 * g - g1u;
            let jr = SVector::<f64, 8>::from([
                r1 * gx,
                r1 * gy,
                r1 * gx * u.x,
                r1 * gx * u.y,
                r1 * gy * u.x,
                r1 * gy * u.y,
                1.0,
                g,
            ]);
            jtj += jr * jr.transpose();
            jtv += jr * v;
        }
        let Some(chol) = jtj.cholesky() else { return Err(LsmFailure::Singular) };
        let dx = -chol.solve(&jtv);
        if dx.iter().any(|d| !d.is_finite()) {
            return Err(LsmFailure::Singular);
        }
        q += Vector2::new(dx[0], dx[1]);
        a += Matrix2::new(dx[2], dx[3], dx[4], dx[5]);
        r0 += dx[6];
        r1 += dx[7];
        let moved = (q - q0.coords).norm();
        let scale = a.determinant().abs().sqrt() / scale0;
        if moved > config.max_shift_px || !(scale < config.max_scale_change && scale > 1.0 / config.max_scale_change) {
            return Err(LsmFailure::Diverged);
        }
        if dx[0].hypot(dx[1]) < config.convergence_px {
            converged = true;
            break;
        }
    }
    if !converged {
        return Err(LsmFailure::NotConverged);
    }
    if r1 <= 0.0 {
        return Err(LsmFailure::PoorFit);
    }
    // Final residuals and correlation at the solution.
    let g2: Option<Vec<f64>> = grid
        .iter()
        .map(|u| {
            let x = q + a * u;
            image2.sample(x.x, x.y, method)
        })
        .collect();
    let g2 = g2.ok_or(LsmFailure::OutOfImage)?;
    let ncc = correlation(&g1, &g2);
    if ncc.is_nan() || ncc < config.min_ncc {
        return Err(LsmFailure::PoorFit);
    }
    let vtv = g1.iter().zip(&g2).map(|(a1, b)| (r0 + r1 * b - a1).powi(2)).sum::<f64>();
    let dof = (n as f64 - 8.0).max(1.0);
    let sigma0_sq = vtv / dof;
    let Some(inv) = jtj.try_inverse() else { return Err(LsmFailure::Singular) };
    let cov = Matrix2::new(inv[(0, 0)], inv[(0, 1)], inv[(1, 0)], inv[(1, 1)]) * sigma0_sq;
    let sigma_px = largest_sigma(&cov);
    if !sigma_px.is_finite() {
        return Err(LsmFailure::Singular);
    }
    Ok(LsmMatch {
        position: Point2::from(q),
        covariance_px2: cov,
        sigma_px,
        sigma0: sigma0_sq.sqrt(),
        affine: a,
        radiometry: [r0, r1],
        ncc,
        iterations,
    })
}

/// Square root of the larger eigenvalue of a symmetric 2 × 2 covariance.
pub fn largest_sigma(cov: &Matrix2<f64>) -> f64 {
    let (a, b, d) = (cov[(0, 0)], 0.5 * (cov[(0, 1)] + cov[(1, 0)]), cov[(1, 1)]);
    let mean = 0.5 * (a + d);
    let dev = (0.25 * (a - d) * (a - d) + b * b).sqrt();
    (mean + dev).max(0.0).sqrt()
}

fn mean_std(v: &[f64]) -> (f64, f64) {
    let n = v.len().max(1) as f64;
    let m = v.iter().sum::<f64>() / n;
    let var = v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / n;
    (m, var.sqrt())
}

/// Pearson correlation of two equally long sample vectors (0 for a flat one).
pub fn correlation(a: &[f64], b: &[f64]) -> f64 {
    let (ma, _) = mean_std(a);
    let (mb, _) = mean_std(b);
    let (mut sab, mut saa, mut sbb) = (0.0, 0.0, 0.0);
    for (x, y) in a.iter().zip(b) {
        let (x, y) = (x - ma, y - mb);
        sab += x * y;
        saa += x * x;
        sbb += y * y;
    }
    if saa > 0.0 && sbb > 0.0 { sab / (saa * sbb).sqrt() } else { 0.0 }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    /// A smooth texture in pixel coordinates: sinusoids at several scales and directions.
    fn texture(x: f64, y: f64) -> f64 {
        let mut v = 0.5;
        for k in 0..12 {
            let k = f64::from(k);
            let f = 0.15 + 0.07 * k;
            let a = k * 2.399;
            v += 0.04 * (f * (a.cos() * x + a.sin() * y) + 1.3 * k).sin();
        }
        v
    }

    #[test]
    fn recovers_a_known_shift_affine_and_radiometry() {
        // B(x) = 0.1 + 1.2 A(M⁻¹ (x − t)) exactly: the point p of A is at t + M p in B.
        let m = Matrix2::new(1.1, 0.15, -0.1, 0.95);
        let t = Vector2::new(3.3, -2.7);
        let minv = m.try_inverse().unwrap();
        let a = GrayImage::from_fn(80, 80, |i, j| texture(i as f64, j as f64) as f32);
        let b = GrayImage::from_fn(80, 80, |i, j| {
            let x = minv * (Vector2::new(i as f64, j as f64) - t);
            (0.1 + 1.2 * texture(x.x, x.y)) as f32
        });
        let p = Point2::new(40.0, 38.0);
        let truth = t + m * p.coords;
        let q0 = Point2::new(truth.x.round(), truth.y.round());
        let r = least_squares_match(&a, &p, &b, &q0, &Matrix2::identity(), &LsmConfig::default()).unwrap();
        // Tolerances: 0.02 px (bicubic interpolation of a smooth texture), affine to 0.02, gain 1/1.2
        // to 1 %.
        assert!((r.position.coords - truth).norm() < 0.02, "{} vs {truth}", r.position);
        assert!((r.affine - m).abs().max() < 0.02, "{} vs {m}", r.affine);
        assert!((r.radiometry[1] - 1.0 / 1.2).abs() < 0.01 / 1.2, "{:?}", r.radiometry);
    }
}
