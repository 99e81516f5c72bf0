//! Registration of a rover's orthophoto against an orbital orthoimage: where, in the orbital
//! image, the ground the rover mapped lies — the rover's position on the orbital map, from pixels.
//!
//! The rover's orthophoto of a site (its panorama projected on its own DTM) is resampled onto the
//! orbital image's pixel grid about the rover's predicted map position (the [`OrbitalTemplate`]).
//! Both are high-passed ([`high_pass`]: the value minus its box mean, no-data aware): the two
//! views differ in exposure, in the sun's direction and in the far field's smear, and what they
//! share is the pattern of craters, rocks and albedo at metre scale, not the mean brightness.
//! The template is then searched in the orbital image by normalised cross-correlation over its
//! cells with data: wide searches first on both images block-averaged by
//! [`RegistrationConfig::coarse_factor`], the best coarse peaks refined at full resolution; the
//! whole-pixel peak is refined by a parabola in each axis. A match is kept only when it is
//! distinct: its correlation at least [`RegistrationConfig::min_ncc`] and
//! [`RegistrationConfig::min_peak_ratio`] times that of the best peak elsewhere
//! (beyond [`RegistrationConfig::exclusion_px`]) — a repetitive or featureless site gives no
//! fix rather than a wrong one. Derivation and figures: `docs/notes/mapping.md` §11.

use serde::{Deserialize, Serialize};

use crate::error::{MappingError, Result};

/// Options of [`register`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RegistrationConfig {
    /// Half-size of the high-pass box, orbital pixels.
    pub high_pass_radius_px: usize,
    /// Least share of the template's cells with data.
    pub min_support: f64,
    /// Least correlation of the peak.
    pub min_ncc: f64,
    /// Least ratio of the peak's correlation to the best elsewhere.
    pub min_peak_ratio: f64,
    /// Peaks closer than this to the best are the same peak, pixels.
    pub exclusion_px: usize,
    /// Searches wider than this (half-width, pixels) run first on block means.
    pub coarse_above_px: usize,
    /// Block size of the coarse search, pixels.
    pub coarse_factor: usize,
    /// Coarse peaks refined at full resolution.
    pub coarse_candidates: usize,
    /// How far the peak must stand above the largest correlation that chance gives over the
    /// search, in σ of the correlation at wrong shifts (module docs).
    pub min_z_margin: f64,
}

impl Default for RegistrationConfig {
    fn default() -> Self {
        Self {
            high_pass_radius_px: 4,
            min_support: 0.25,
            min_ncc: 0.1,
            min_peak_ratio: 1.4,
            exclusion_px: 6,
            coarse_above_px: 24,
            coarse_factor: 2,
            coarse_candidates: 32,
            min_z_margin: 1.0,
        }
    }
}

/// A raster on the orbital image's pixel grid: cell `(i, j)` is orbital pixel
/// `(sample0 + i, line0 + j)` at zero shift; NaN where there is no data.
#[derive(Debug, Clone, PartialEq)]
pub struct OrbitalTemplate {
    /// Orbital sample of the first column.
    pub sample0: i64,
    /// Orbital line of the first row.
    pub line0: i64,
    /// Columns.
    pub cols: usize,
    /// Rows.
    pub rows: usize,
    /// Values, row-major.
    pub data: Vec<f64>,
}

/// A raster of `f64` with NaN as no-data (the high-passed orbital image, or its coarse version).
#[derive(Debug, Clone, PartialEq)]
pub struct Plane {
    /// Columns.
    pub cols: usize,
    /// Rows.
    pub rows: usize,
    /// Values, row-major.
    pub data: Vec<f64>,
}

impl Plane {
    fn at(&self, x: i64, y: i64) -> Option<f64> {
        let (x, y) = (usize::try_from(x).ok()?, usize::try_from(y).ok()?);
        (x < self.cols && y < self.rows).then(|| self.data[y * self.cols + x]).filter(|v| v.is_finite())
    }

    /// Bicubic (Keys, a = −½) at `(x, y)` in pixels; `None` where one of the 4 × 4 taps has no data.
    fn bicubic(&self, x: f64, y: f64) -> Option<f64> {
        let (x0, y0) = (x.floor(), y.floor());
        let (fx, fy) = (x - x0, y - y0);
        let w = |t: f64| {
            let (t1, t2) = (1.0 + t, 1.0 - t);
            [
                ((-0.5 * t1 + 2.5) * t1 - 4.0) * t1 + 2.0,
                (1.5 * t - 2.5) * t * t + 1.0,
                (1.5 * t2 - 2.5) * t2 * t2 + 1.0,
                ((-0.5 * (2.0 - t) + 2.5) * (2.0 - t) - 4.0) * (2.0 - t) + 2.0,
            ]
        };
        let (wx, wy) = (w(fx), w(fy));
        let (xi, yi) = (x0 as i64, y0 as i64);
        let mut v = 0.0;
        for (b, wyb) in wy.iter().enumerate() {
            let mut row = 0.0;
            for (a, wxa) in wx.iter().enumerate() {
                row += wxa * self.at(xi + a as i64 - 1, yi + b as i64 - 1)?;
            }
            v += wyb * row;
        }
        Some(v)
    }
}

/// The orbital image prepared once for many registrations: high-passed, and its coarse version.
#[derive(Debug, Clone, PartialEq)]
pub struct PreparedOrbital {
    /// High-passed at full resolution.
    pub fine: Plane,
    /// Block means of `fine` (`coarse_factor`).
    pub coarse: Plane,
    /// The options it was prepared with.
    pub config: RegistrationConfig,
}

impl PreparedOrbital {
    /// Prepares `values` (`cols × rows`, row-major; NaN = no data).
    ///
    /// # Errors
    /// When the sizes disagree or the image is smaller than a coarse block.
    pub fn new(cols: usize, rows: usize, values: &[f64], config: &RegistrationConfig) -> Result<Self> {
        if cols * rows != values.len() || cols < config.coarse_factor.max(1) || rows < config.coarse_factor.max(1) {
            return Err(MappingError::TooSmall {
                what: "orbital image",
                width: cols,
                height: values.len().checked_div(cols).unwrap_or(0),
                min_width: config.coarse_factor.max(1),
                min_height: config.coarse_factor.max(1),
            });
        }
        let fine = Plane { cols, rows, data: high_pass(values, cols, rows, config.high_pass_radius_px) };
        let coarse = block_mean(&fine, config.coarse_factor.max(1));
        Ok(Self { fine, coarse, config: *config })
    }
}

/// `v − mean(v)` over the `(2r+1)²` box about each cell, over the cells with data (NaN stays NaN).
pub fn high_pass(v: &[f64], cols: usize, rows: usize, r: usize) -> Vec<f64> {
    // Summed-area tables of the values and of the count of cells with data.
    let w = cols + 1;
    let mut sum = vec![0.0; w * (rows + 1)];
    let mut cnt = vec![0u32; w * (rows + 1)];
    for y in 0..rows {
        let (mut rs, mut rc) = (0.0, 0u32);
        for x in 0..cols {
            let c = v[y * cols + x];
            if c.is_finite() {
                rs += c;
                rc += 1;
            }
            sum[(y + 1) * w + x + 1] = sum[y * w + x + 1] + rs;
            cnt[(y + 1) * w + x + 1] = cnt[y * w + x + 1] + rc;
        }
    }
    let mut out = vec![f64::NAN; v.len()];
    for y in 0..rows {
        let (y0, y1) = (y.saturating_sub(r), (y + r + 1).min(rows));
        for x in 0..cols {
            let c = v[y * cols + x];
            if !c.is_finite() {
                continue;
            }
            let (x0, x1) = (x.saturating_sub(r), (x + r + 1).min(cols));
            let s = sum[y1 * w + x1] - sum[y0 * w + x1] - sum[y1 * w + x0] + sum[y0 * w + x0];
            let n = cnt[y1 * w + x1] + cnt[y0 * w + x0] - cnt[y0 * w + x1] - cnt[y1 * w + x0];
            out[y * cols + x] = c - s / f64::from(n.max(1));
        }
    }
    out
}

/// Means of `k × k` blocks over their cells with data (no data where fewer than half have it).
pub fn block_mean(p: &Plane, k: usize) -> Plane {
    let (cols, rows) = (p.cols / k, p.rows / k);
    let mut data = vec![f64::NAN; cols * rows];
    for j in 0..rows {
        for i in 0..cols {
            let (mut s, mut n) = (0.0, 0usize);
            for v in 0..k {
                for u in 0..k {
                    let x = p.data[(j * k + v) * p.cols + i * k + u];
                    if x.is_finite() {
                        s += x;
                        n += 1;
                    }
                }
            }
            if 2 * n >= k * k {
                data[j * cols + i] = s / n as f64;
            }
        }
    }
    Plane { cols, rows, data }
}

/// A registration: the shift that carries the template's cells onto the orbital image.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct OrbitalMatch {
    /// Template cell `(i, j)` lies at orbital pixel `(sample0 + i + shift[0], line0 + j + shift[1])`.
    pub shift_px: [f64; 2],
    /// Correlation of the peak.
    pub ncc: f64,
    /// Correlation of the best peak beyond the exclusion radius.
    pub second_ncc: f64,
    /// Template cells with data.
    pub support: usize,
    /// σ of the correlation at wrong shifts (sampled over the search away from the peak).
    pub noise_ncc: f64,
    /// The peak's correlation over `noise_ncc`.
    pub z: f64,
    /// What chance reaches over the search: `√(2 ln N)` for `N` shifts searched, in σ.
    pub z_chance: f64,
    /// Covariance of `shift_px` from the correlation noise alone, pixels²: `noise_ncc² / ncc ·
    /// K⁻¹`, `K` the negative Hessian of the correlation at the peak (per pixel², from its 3 × 3
    /// neighbourhood). The measured correlation is `ncc · A(δ) + n(δ)`, `A` the signal's
    /// autocorrelation and `n` the noise, of variance `noise_ncc²`; the peak moves by
    /// `K⁻¹ ∇n`, and `∇n` has the covariance `noise_ncc² · K / ncc`. `None` where the peak is not
    /// a maximum in every direction. The noise at wrong shifts carries the images' own spatial
    /// correlation, so no count of independent pixels is assumed; errors the template and the
    /// orbital image share (illumination, the template's geometry) are not in it.
    pub shift_cov_px2: Option<[[f64; 2]; 2]>,
}

/// The template's high-passed cells with data: `(i, j, value − mean)` and Σ(value − mean)².
fn cells(t: &[f64], cols: usize) -> (Vec<(i64, i64, f64)>, f64) {
    let c: Vec<(i64, i64, f64)> = t
        .iter()
        .enumerate()
        .filter(|(_, v)| v.is_finite())
        .map(|(k, &v)| ((k % cols) as i64, (k / cols) as i64, v))
        .collect();
    if c.is_empty() {
        return (c, 0.0);
    }
    let m = c.iter().map(|x| x.2).sum::<f64>() / c.len() as f64;
    let c: Vec<_> = c.into_iter().map(|(i, j, v)| (i, j, v - m)).collect();
    let vb = c.iter().map(|x| x.2 * x.2).sum();
    (c, vb)
}

/// NCC of the template cells against the image values `at(i, j)` under cell `(i, j)`; `None`
/// where a cell falls on no data.
#[inline]
fn ncc_of(cells: &[(i64, i64, f64)], vb: f64, at: impl Fn(i64, i64) -> Option<f64>) -> Option<f64> {
    let (mut sa, mut saa, mut sab) = (0.0, 0.0, 0.0);
    for &(i, j, b) in cells {
        let a = at(i, j)?;
        sa += a;
        saa += a * a;
        sab += a * b;
    }
    let n = cells.len() as f64;
    let va = saa - sa * sa / n;
    (va > 1e-12 && vb > 1e-12).then(|| sab / (va * vb).sqrt())
}

/// NCC of the template cells at origin `(x0, y0)` of `img`; `None` where a cell falls on no data.
fn ncc(img: &Plane, cells: &[(i64, i64, f64)], vb: f64, x0: i64, y0: i64) -> Option<f64> {
    ncc_of(cells, vb, |i, j| img.at(x0 + i, y0 + j))
}

/// [`ncc`] with the template's origin at the subpixel position `(x0, y0)` (the image sampled
/// bicubically).
fn ncc_sub(img: &Plane, cells: &[(i64, i64, f64)], vb: f64, x0: f64, y0: f64) -> Option<f64> {
    ncc_of(cells, vb, |i, j| img.bicubic(x0 + i as f64, y0 + j as f64))
}

/// The vertex of the parabola through `(−1, m)`, `(0, c)`, `(+1, p)`, within ±½; 0 where a
/// neighbour is missing or the three are not a maximum.
fn parabola_offset(m: Option<f64>, c: f64, p: Option<f64>) -> f64 {
    match (m, p) {
        (Some(m), Some(p)) if m - 2.0 * c + p < 0.0 => (0.5 * (m - p) / (m - 2.0 * c + p)).clamp(-0.5, 0.5),
        _ => 0.0,
    }
}

/// Step of the subpixel refinement's grid, pixels.
const SUBPIXEL_STEP_PX: f64 = 0.1;

/// The subpixel peak about the whole-pixel peak `(x0, y0)` (an origin): the correlation on a
/// [`SUBPIXEL_STEP_PX`] grid within ±0.6 px, its maximum, then a parabola through that maximum
/// and its grid neighbours in each axis. A parabola through whole-pixel samples pulls the peak
/// toward the nearest pixel by up to a tenth of a pixel on a peak a pixel or two wide (the
/// "pixel locking" of correlation peaks); on the finer grid the pull is a hundredth of that.
/// `None` where the orbital image has no data under part of the template.
fn subpixel_peak(img: &Plane, cells: &[(i64, i64, f64)], vb: f64, x0: i64, y0: i64) -> Option<[f64; 2]> {
    let k = (0.6 / SUBPIXEL_STEP_PX).round() as i64;
    let w = (2 * k + 1) as usize;
    let at = |a: i64, b: i64| {
        ncc_sub(img, cells, vb, x0 as f64 + a as f64 * SUBPIXEL_STEP_PX, y0 as f64 + b as f64 * SUBPIXEL_STEP_PX)
    };
    let grid: Vec<Option<f64>> = (0..w * w).map(|q| at((q % w) as i64 - k, (q / w) as i64 - k)).collect();
    let (mut best, mut bi) = (f64::NEG_INFINITY, None);
    for (q, c) in grid.iter().enumerate() {
        if let Some(c) = *c
            && c > best
        {
            (best, bi) = (c, Some(q));
        }
    }
    let q = bi?;
    let (ia, ib) = ((q % w) as i64, (q / w) as i64);
    let get = |a: i64, b: i64| -> Option<f64> {
        if a < 0 || b < 0 || a >= w as i64 || b >= w as i64 { None } else { grid[b as usize * w + a as usize] }
    };
    let sx = parabola_offset(get(ia - 1, ib), best, get(ia + 1, ib));
    let sy = parabola_offset(get(ia, ib - 1), best, get(ia, ib + 1));
    Some([((ia - k) as f64 + sx) * SUBPIXEL_STEP_PX, ((ib - k) as f64 + sy) * SUBPIXEL_STEP_PX])
}

/// The peaks of a score grid (local maxima over 3 × 3), best first.
fn peaks(scores: &[Option<f64>], w: usize, h: usize) -> Vec<(f64, usize, usize)> {
    let mut out = Vec::new();
    for y in 0..h {
        for x in 0..w {
            let Some(c) = scores[y * w + x] else { continue };
            let mut is_max = true;
            for dy in -1i64..=1 {
                for dx in -1i64..=1 {
                    let (xx, yy) = (x as i64 + dx, y as i64 + dy);
                    if (dx, dy) == (0, 0) || xx < 0 || yy < 0 || xx >= w as i64 || yy >= h as i64 {
                        continue;
                    }
                    if scores[yy as usize * w + xx as usize].is_some_and(|o| o > c) {
                        is_max = false;
                    }
                }
            }
            if is_max {
                out.push((c, x, y));
            }
        }
    }
    out.sort_by(|a, b| b.0.total_cmp(&a.0));
    out
}

/// Registers `template` (raw values; high-passed here) in the prepared orbital image, searching
/// shifts within `±search_px` of `centre_px` (a shift, pixels) in both axes.
///
/// # Errors
/// Too little support; no shift with the whole template on the image; a peak too weak or not
/// distinct; the peak on the search's edge.
pub fn register(
    template: &OrbitalTemplate,
    orbital: &PreparedOrbital,
    centre_px: [i64; 2],
    search_px: usize,
) -> Result<OrbitalMatch> {
    let cfg = &orbital.config;
    let (cols, rows) = (template.cols, template.rows);
    if cols * rows != template.data.len() || cols == 0 || rows == 0 {
        return Err(MappingError::TooSmall {
            what: "orbital template",
            width: cols,
            height: template.data.len().checked_div(cols).unwrap_or(0),
            min_width: 1,
            min_height: 1,
        });
    }
    let hp = high_pass(&template.data, cols, rows, cfg.high_pass_radius_px);
    let (fine_cells, vb) = cells(&hp, cols);
    let need = (cfg.min_support * (cols * rows) as f64).ceil() as usize;
    if fine_cells.len() < need.max(16) {
        return Err(MappingError::TooFew {
            what: "template cells with data",
            found: fine_cells.len(),
            needed: need.max(16),
        });
    }
    // Shifts that would put the template wholly off the image are not searched (and a huge
    // request does not allocate a huge score grid).
    let reach = centre_px[0].abs().max(centre_px[1].abs()) as usize + orbital.fine.cols.max(orbital.fine.rows);
    let s = search_px.min(reach) as i64;
    let search_px = s as usize;
    let origin = |dx: i64, dy: i64| (template.sample0 + centre_px[0] + dx, template.line0 + centre_px[1] + dy);
    let fine_at = |dx: i64, dy: i64| {
        let (x0, y0) = origin(dx, dy);
        ncc(&orbital.fine, &fine_cells, vb, x0, y0)
    };
    // Candidate shifts (relative to the centre) with their full-resolution correlation.
    let mut cands: Vec<(f64, i64, i64)> = Vec::new();
    if search_px > cfg.coarse_above_px && cfg.coarse_factor > 1 {
        let k = cfg.coarse_factor as i64;
        let tp = Plane { cols, rows, data: hp.clone() };
        let ct = block_mean(&tp, cfg.coarse_factor);
        let (cc, cvb) = cells(&ct.data, ct.cols);
        if cc.len() < 8 {
            return Err(MappingError::TooFew { what: "coarse template cells with data", found: cc.len(), needed: 8 });
        }
        // The coarse grid holds fine pixel k·X at block X: a fine origin o maps to o / k.
        let (ox, oy) = origin(0, 0);
        let cs = s / k + 1;
        let w = (2 * cs + 1) as usize;
        let scores: Vec<Option<f64>> = (0..w * w)
            .map(|q| {
                let (dx, dy) = ((q % w) as i64 - cs, (q / w) as i64 - cs);
                ncc(&orbital.coarse, &cc, cvb, ox.div_euclid(k) + dx, oy.div_euclid(k) + dy)
            })
            .collect();
        for (_, x, y) in peaks(&scores, w, w).into_iter().take(cfg.coarse_candidates) {
            let (cx, cy) = ((x as i64 - cs) * k - ox.rem_euclid(k), (y as i64 - cs) * k - oy.rem_euclid(k));
            // The best fine shift in the coarse block's neighbourhood.
            let mut best: Option<(f64, i64, i64)> = None;
            for dy in (cy - k)..=(cy + k) {
                for dx in (cx - k)..=(cx + k) {
                    if dx.abs() > s || dy.abs() > s {
                        continue;
                    }
                    if let Some(c) = fine_at(dx, dy)
                        && best.is_none_or(|b| c > b.0)
                    {
                        best = Some((c, dx, dy));
                    }
                }
            }
            cands.extend(best);
        }
    } else {
        let w = (2 * s + 1) as usize;
        let scores: Vec<Option<f64>> = (0..w * w).map(|q| fine_at((q % w) as i64 - s, (q / w) as i64 - s)).collect();
        cands.extend(peaks(&scores, w, w).into_iter().map(|(c, x, y)| (c, x as i64 - s, y as i64 - s)));
    }
    cands.sort_by(|a, b| b.0.total_cmp(&a.0));
    let Some(&(c0, bx, by)) = cands.first() else {
        return Err(MappingError::NoMatch {
            what: "orbital registration: no shift keeps the template on the image".into(),
        });
    };
    let ex = cfg.exclusion_px as i64;
    let second = cands.iter().find(|c| (c.1 - bx).abs() > ex || (c.2 - by).abs() > ex).map_or(0.0, |c| c.0.max(0.0));
    if c0 < cfg.min_ncc {
        return Err(MappingError::NoMatch {
            what: format!("orbital registration: peak correlation {c0:.3} below {}", cfg.min_ncc),
        });
    }
    if second > 0.0 && c0 < cfg.min_peak_ratio * second {
        return Err(MappingError::NoMatch {
            what: format!(
                "orbital registration: peak not distinct (correlation {c0:.3}, next peak {second:.3}, ratio below {})",
                cfg.min_peak_ratio
            ),
        });
    }
    // The correlation at wrong shifts: a lattice over the search, away from the peak.
    let step = ((2 * s) / 20).max(1);
    let mut wrong = Vec::new();
    for dy in (-s..=s).step_by(step as usize) {
        for dx in (-s..=s).step_by(step as usize) {
            if (dx - bx).abs() <= ex && (dy - by).abs() <= ex {
                continue;
            }
            wrong.extend(fine_at(dx, dy));
        }
    }
    if wrong.len() < 8 {
        return Err(MappingError::NoMatch {
            what: format!("orbital registration: {} shifts away from the peak to measure chance by", wrong.len()),
        });
    }
    let noise = (wrong.iter().map(|c| c * c).sum::<f64>() / wrong.len() as f64).sqrt();
    let z = c0 / noise.max(1e-12);
    let z_chance = (2.0 * (((2 * s + 1) * (2 * s + 1)) as f64).ln()).sqrt();
    if z < z_chance + cfg.min_z_margin {
        return Err(MappingError::NoMatch {
            what: format!(
                "orbital registration: peak correlation {c0:.3} is {z:.1} σ of chance ({noise:.3}), below the {:.1} σ \
                 that {} shifts need",
                z_chance + cfg.min_z_margin,
                (2 * s + 1) * (2 * s + 1)
            ),
        });
    }
    if bx.abs() >= s || by.abs() >= s {
        return Err(MappingError::NoMatch { what: "orbital registration: peak on the search's edge".into() });
    }
    let (xm, xp, ym, yp) = (fine_at(bx - 1, by), fine_at(bx + 1, by), fine_at(bx, by - 1), fine_at(bx, by + 1));
    // Subpixel: on a finer grid of the bicubically sampled image, else a parabola through the
    // whole-pixel peak and its neighbours in each axis.
    let (ox, oy) = origin(bx, by);
    let [sx, sy] = subpixel_peak(&orbital.fine, &fine_cells, vb, ox, oy)
        .unwrap_or_else(|| [parabola_offset(xm, c0, xp), parabola_offset(ym, c0, yp)]);
    let shift_cov_px2 = peak_covariance(
        c0,
        noise,
        [xm, xp, ym, yp],
        [fine_at(bx - 1, by - 1), fine_at(bx + 1, by - 1), fine_at(bx - 1, by + 1), fine_at(bx + 1, by + 1)],
    );
    Ok(OrbitalMatch {
        shift_px: [(centre_px[0] + bx) as f64 + sx, (centre_px[1] + by) as f64 + sy],
        ncc: c0,
        second_ncc: second,
        support: fine_cells.len(),
        noise_ncc: noise,
        z,
        z_chance,
        shift_cov_px2,
    })
}

/// The covariance of a correlation peak's position (see [`OrbitalMatch::shift_cov_px2`]) from
/// the peak `c0`, the noise, the four edge neighbours `[x−1, x+1, y−1, y+1]` and the four corners
/// `[(−1,−1), (+1,−1), (−1,+1), (+1,+1)]`.
fn peak_covariance(c0: f64, noise: f64, edges: [Option<f64>; 4], corners: [Option<f64>; 4]) -> Option<[[f64; 2]; 2]> {
    let [xm, xp, ym, yp] = edges.map(|v| v.unwrap_or(f64::NAN));
    let [mm, pm, mp, pp] = corners.map(|v| v.unwrap_or(f64::NAN));
    // K = −Hessian.
    let kxx = 2.0 * c0 - xm - xp;
    let kyy = 2.0 * c0 - ym - yp;
    let kxy = -(pp - pm - mp + mm) / 4.0;
    let det = kxx * kyy - kxy * kxy;
    if !(det.is_finite() && det > 0.0 && kxx > 0.0 && c0 > 0.0 && noise.is_finite()) {
        return None;
    }
    let f = noise * noise / c0 / det;
    Some([[f * kyy, -f * kxy], [-f * kxy, f * kxx]])
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A deterministic texture: blobs of several sizes on a gentle ramp.
    fn texture(cols: usize, rows: usize, seed: u64) -> Vec<f64> {
        let mut state = seed;
        let mut next = || {
            state = state.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1_442_695_040_888_963_407);
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        let blobs: Vec<(f64, f64, f64, f64)> = (0..(cols * rows) / 40)
            .map(|_| (next() * cols as f64, next() * rows as f64, 0.6 + 2.5 * next(), next() - 0.5))
            .collect();
        (0..cols * rows)
            .map(|k| {
                let (x, y) = ((k % cols) as f64, (k / cols) as f64);
                let mut v = 0.5 + 0.001 * x;
                for &(bx, by, r, a) in &blobs {
                    let d2 = ((x - bx).powi(2) + (y - by).powi(2)) / (r * r);
                    if d2 < 9.0 {
                        v += a * (-d2).exp();
                    }
                }
                v
            })
            .collect()
    }

    /// The template: `img` resampled (bilinear) at `(sample0 + i + true_shift)`, brightness scaled,
    /// a quarter of it no-data.
    fn template_of(img: &[f64], cols: usize, s0: i64, l0: i64, n: usize, shift: [f64; 2]) -> OrbitalTemplate {
        let get = |x: usize, y: usize| img[y * cols + x];
        let data = (0..n * n)
            .map(|k| {
                let (i, j) = (k % n, k / n);
                if i < n / 2 && j < n / 2 {
                    return f64::NAN;
                }
                let (x, y) = (s0 as f64 + i as f64 + shift[0], l0 as f64 + j as f64 + shift[1]);
                let (x0, y0) = (x.floor() as usize, y.floor() as usize);
                let (fx, fy) = (x - x0 as f64, y - y0 as f64);
                let v = get(x0, y0) * (1.0 - fx) * (1.0 - fy)
                    + get(x0 + 1, y0) * fx * (1.0 - fy)
                    + get(x0, y0 + 1) * (1.0 - fx) * fy
                    + get(x0 + 1, y0 + 1) * fx * fy;
                0.3 + 1.7 * v
            })
            .collect();
        OrbitalTemplate { sample0: s0, line0: l0, cols: n, rows: n, data }
    }

    /// A square textured image of side `n`, the default options and the image prepared.
    fn prepared(n: usize, seed: u64) -> (usize, Vec<f64>, RegistrationConfig, PreparedOrbital) {
        let img = texture(n, n, seed);
        let cfg = RegistrationConfig::default();
        let prep = PreparedOrbital::new(n, n, &img, &cfg).expect("prepared");
        (n, img, cfg, prep)
    }

    #[test]
    fn a_shifted_partial_template_is_found_to_a_thirtieth_of_a_pixel_by_wide_and_narrow_searches() {
        let (cols, img, cfg, prep) = prepared(400, 7);
        let truth = [37.3, -52.6];
        let t = template_of(&img, cols, 150, 180, 60, truth);
        // Wide (coarse then fine) from zero, and narrow about a prediction 3 px off.
        for (centre, search) in [([0, 0], 90), ([34, -50], 10)] {
            let m = register(&t, &prep, centre, search).expect("registered");
            // A parabola through the whole-pixel correlations errs by 0.05 px here; the subpixel
            // grid by 0.01 px.
            assert!((m.shift_px[0] - truth[0]).abs() < 0.03, "{:?} vs {truth:?}", m.shift_px);
            assert!((m.shift_px[1] - truth[1]).abs() < 0.03, "{:?} vs {truth:?}", m.shift_px);
            assert!(m.ncc > 0.9 && m.ncc > cfg.min_peak_ratio * m.second_ncc, "{m:?}");
        }
    }

    #[test]
    fn the_peaks_stated_covariance_is_the_scatter_of_noisy_registrations() {
        let (cols, img, _, prep) = prepared(300, 11);
        // Whole-pixel true shifts, so that the parabola's interpolation error is not measured.
        let truth = [20.0, -15.0];
        let clean = template_of(&img, cols, 120, 130, 60, truth);
        let mut state = 99u64;
        let mut uniform = || {
            state = state.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1_442_695_040_888_963_407);
            ((state >> 11) as f64 + 0.5) / (1u64 << 53) as f64
        };
        let (mut err2, mut pred2, mut ncc) = ([0.0; 2], [0.0; 2], 0.0);
        let trials = 60;
        for _ in 0..trials {
            let mut t = clean.clone();
            for v in t.data.iter_mut().filter(|v| v.is_finite()) {
                let g = (-2.0 * uniform().ln()).sqrt() * (std::f64::consts::TAU * uniform()).cos();
                *v += 0.8 * g;
            }
            let m = register(&t, &prep, [18, -13], 6).expect("registered");
            let c = m.shift_cov_px2.expect("a peak with a covariance");
            for a in 0..2 {
                err2[a] += (m.shift_px[a] - truth[a]).powi(2) / trials as f64;
                pred2[a] += c[a][a] / trials as f64;
            }
            ncc += m.ncc / trials as f64;
        }
        // The noise makes a weak peak, as an orbital fix's is (correlation 0.15–0.4).
        assert!(ncc > 0.1 && ncc < 0.6, "mean peak correlation {ncc}");
        for a in 0..2 {
            let ratio = (err2[a] / pred2[a]).sqrt();
            assert!(
                ratio > 0.6 && ratio < 1.6,
                "axis {a}: RMS error {} px against σ {} px",
                err2[a].sqrt(),
                pred2[a].sqrt()
            );
        }
    }

    #[test]
    fn a_featureless_or_out_of_range_template_gives_an_error_not_a_fix() {
        let (cols, img, cfg, prep) = prepared(200, 3);
        // A flat template has no texture to correlate.
        let flat = OrbitalTemplate { sample0: 50, line0: 50, cols: 40, rows: 40, data: vec![0.4; 1600] };
        assert!(register(&flat, &prep, [0, 0], 10).is_err());
        // The true place outside the search: the peak is on the edge or not distinct.
        let t = template_of(&img, cols, 60, 60, 40, [30.0, 0.0]);
        let r = register(&t, &prep, [0, 0], 8);
        assert!(r.is_err(), "{r:?}");
        // Too little data.
        let empty = OrbitalTemplate { sample0: 50, line0: 50, cols: 40, rows: 40, data: vec![f64::NAN; 1600] };
        assert!(register(&empty, &prep, [0, 0], 10).is_err());
        // Sizes that disagree.
        assert!(PreparedOrbital::new(10, 10, &[0.0; 99], &cfg).is_err());
    }
}
