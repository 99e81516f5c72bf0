//! The orthophoto from a DTM and the images that see it, and the registration that measures its
//! offset against a reference orthoimage.
//!
//! Each DTM cell with a height is the ground point `P = (north, east, −h)`. Every image whose
//! model (in the common frame) projects `P` inside the frame and whose ray from `P` to the camera
//! clears the DTM is a candidate; its score is `range / cos(off-nadir)` (nearer and more
//! nadir-looking is better), and the cell is the blend of the candidates within
//! [`OrthoConfig::blend_ratio`] of the best score, weighted by `1/score²` — so the best image
//! dominates and seams are feathered. Derivation: `docs/notes/mapping.md` §5.

use camera::{CameraModel, GrayImage};
use nalgebra::Vector3;
use rayon::prelude::*;

use crate::error::{MappingError, Result};
use crate::writers::Raster;

/// An image with its camera model in the common frame.
#[derive(Debug, Clone, Copy)]
pub struct View<'a> {
    /// The image.
    pub image: &'a GrayImage,
    /// Its model in the common frame.
    pub model: &'a CameraModel,
}

/// Options of [`orthophoto`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OrthoConfig {
    /// Candidates within this factor of the best score are blended.
    pub blend_ratio: f64,
    /// A DTM height above the ray by more than this hides the point, metres.
    pub occlusion_tolerance_m: f64,
    /// Pixels from the image edge that are not used.
    pub border_px: f64,
}

impl Default for OrthoConfig {
    fn default() -> Self {
        Self { blend_ratio: 1.3, occlusion_tolerance_m: 0.03, border_px: 2.0 }
    }
}

/// Whether the segment from ground point `p` to camera `c` clears the DTM (sampled every cell).
fn visible(dtm: &Raster, p: &Vector3<f64>, c: &Vector3<f64>, tol_m: f64) -> bool {
    let g = &dtm.grid;
    let d = c - p;
    let horiz = d.x.hypot(d.y);
    let steps = (horiz / g.cell_m).ceil() as usize;
    for k in 2..steps {
        let t = k as f64 / steps as f64;
        let q = p + t * d;
        let Some((col, row)) = g.cell_of(q.x, q.y) else { return true };
        if let Some(h) = dtm.get(col, row)
            && f64::from(h) > -q.z + tol_m
        {
            return false;
        }
    }
    true
}

/// The orthophoto on the DTM's grid (NaN where the DTM has no height or no image sees the cell).
pub fn orthophoto(dtm: &Raster, views: &[View<'_>], config: &OrthoConfig) -> Result<Raster> {
    if views.is_empty() {
        return Err(MappingError::TooFew { what: "images for the orthophoto", found: 0, needed: 1 });
    }
    let g = &dtm.grid;
    let centres: Vec<Vector3<f64>> = views.iter().map(|v| v.model.centre()).collect();
    let data: Vec<f32> = (0..g.rows * g.cols)
        .into_par_iter()
        .map(|k| {
            let (col, row) = (k % g.cols, k / g.cols);
            let Some(h) = dtm.get(col, row) else { return f32::NAN };
            let (n, e) = g.cell_centre(col, row);
            let p = Vector3::new(n, e, -f64::from(h));
            let mut cands: Vec<(f64, f64)> = Vec::new();
            for (v, c) in views.iter().zip(&centres) {
                let Ok(px) = v.model.project(&p) else { continue };
                let (w, hh) = (v.image.width() as f64, v.image.height() as f64);
                let b = config.border_px;
                if !(px.x >= b && px.y >= b && px.x <= w - 1.0 - b && px.y <= hh - 1.0 - b) {
                    continue;
                }
                let to_cam = c - p;
                let range = to_cam.norm();
                // Only the side facing the camera (the model's forward direction) is seen.
                if v.model.project(&(p + 0.01 * to_cam / range)).is_err() {
                    continue;
                }
                let cos_nadir = (-to_cam.z / range).max(0.05);
                if !visible(dtm, &p, c, config.occlusion_tolerance_m) {
                    continue;
                }
                if let Some(value) = v.image.sample_bilinear(px.x, px.y) {
                    cands.push((range / cos_nadir, value));
                }
            }
            let Some(best) = cands.iter().map(|c| c.0).min_by(f64::total_cmp) else { return f32::NAN };
            let (mut sw, mut sv) = (0.0, 0.0);
            for &(score, value) in cands.iter().filter(|c| c.0 <= best * config.blend_ratio) {
                let w = 1.0 / (score * score);
                sw += w;
                sv += w * value;
            }
            (sv / sw) as f32
        })
        .collect();
    Ok(Raster { grid: g.clone(), data })
}

/// Least share of a registration patch that must have data in `moving`.
pub const REGISTER_MIN_SUPPORT: f64 = 0.5;

/// The shift `(d_col, d_row)`, pixels, that best aligns `moving` to `fixed` around `(col, row)` in a
/// `(2r+1)²` window, both on the same grid (`moving(i + d) ≈ fixed(i)`), with its correlation:
/// the cells of `moving`'s window that have data (at least [`REGISTER_MIN_SUPPORT`] of it: an
/// orthophoto has no-data behind rocks) are the template, searched in `fixed` over `± search`
/// pixels by normalised cross-correlation, then a parabolic subpixel peak. `None` when the
/// window has too little data or texture, `fixed` lacks data in the search area, or the peak
/// lies on the search's edge.
pub fn register_patch(
    fixed: &GrayImage,
    moving: &Raster,
    col: usize,
    row: usize,
    r: usize,
    search: usize,
) -> Option<(f64, f64, f64)> {
    let (w, h) = (moving.grid.cols, moving.grid.rows);
    if fixed.width() != w
        || fixed.height() != h
        || col < r + search
        || row < r + search
        || col + r + search >= w
        || row + r + search >= h
    {
        return None;
    }
    let ri = r as isize;
    let template: Vec<(isize, isize, f64)> = (-ri..=ri)
        .flat_map(|v| (-ri..=ri).map(move |u| (u, v)))
        .filter_map(|(u, v)| {
            let b = moving.get((col as isize + u) as usize, (row as isize + v) as usize)?;
            Some((u, v, f64::from(b)))
        })
        .collect();
    let n = template.len() as f64;
    if n < REGISTER_MIN_SUPPORT * ((2 * r + 1) * (2 * r + 1)) as f64 {
        return None;
    }
    let mb = template.iter().map(|t| t.2).sum::<f64>() / n;
    let vb = template.iter().map(|t| (t.2 - mb) * (t.2 - mb)).sum::<f64>();
    // NCC of the template against `fixed` (bilinear) at `moving`'s cells − (dx, dy).
    let ncc = |dx: f64, dy: f64| -> Option<f64> {
        let (mut sa, mut saa, mut sab) = (0.0, 0.0, 0.0);
        for &(u, v, b) in &template {
            let a = fixed.sample_bilinear(col as f64 + u as f64 - dx, row as f64 + v as f64 - dy)?;
            if !a.is_finite() {
                return None;
            }
            sa += a;
            saa += a * a;
            sab += a * (b - mb);
        }
        let va = saa - sa * sa / n;
        (va > 1e-12 && vb > 1e-12).then(|| sab / (va * vb).sqrt())
    };
    // Whole cells over the search area, then tenths of a cell about the best, then a parabola
    // through the finest grid's peak (a parabola through whole cells alone is biased toward them
    // by up to a quarter of a cell).
    let s = search as isize;
    let mut best = (f64::MIN, 0.0, 0.0);
    for dy in -s..=s {
        for dx in -s..=s {
            let c = ncc(dx as f64, dy as f64)?;
            if c > best.0 {
                best = (c, dx as f64, dy as f64);
            }
        }
    }
    if best.1.abs() == search as f64 || best.2.abs() == search as f64 {
        return None;
    }
    const STEP: f64 = 0.1;
    let (cx, cy) = (best.1, best.2);
    for ky in -5..=5 {
        for kx in -5..=5 {
            let (dx, dy) = (cx + f64::from(kx) * STEP, cy + f64::from(ky) * STEP);
            if let Some(c) = ncc(dx, dy)
                && c > best.0
            {
                best = (c, dx, dy);
            }
        }
    }
    let (c0, bx, by) = best;
    let sub = |m: Option<f64>, p: Option<f64>| match (m, p) {
        (Some(m), Some(p)) if m - 2.0 * c0 + p < 0.0 => 0.5 * (m - p) / (m - 2.0 * c0 + p) * STEP,
        _ => 0.0,
    };
    Some((bx + sub(ncc(bx - STEP, by), ncc(bx + STEP, by)), by + sub(ncc(bx, by - STEP), ncc(bx, by + STEP)), c0))
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use crate::writers::GridSpec;

    /// A smooth random-looking texture (sum of incommensurate sinusoids), so that a shift has a
    /// unique, smooth correlation peak.
    fn texture(x: f64, y: f64) -> f64 {
        0.5 + 0.12 * (0.71 * x + 0.23 * y).sin()
            + 0.1 * (0.37 * x - 0.61 * y + 1.0).sin()
            + 0.08 * (1.13 * x + 0.9 * y + 2.0).cos()
            + 0.06 * (0.2 * x * 0.53 + 1.7 * y).sin()
    }

    #[test]
    fn a_shift_is_recovered_to_a_twentieth_of_a_cell_through_no_data() {
        let (w, h) = (80, 80);
        let (dx, dy) = (2.3, -1.6);
        let fixed = GrayImage::from_fn(w, h, |i, j| texture(i as f64, j as f64) as f32);
        let grid = GridSpec { east_min_m: 0.0, north_max_m: 0.0, cell_m: 0.02, cols: w, rows: h, frame: "t".into() };
        // moving(i + d) = fixed(i), with a third of the window (a rock's hidden side) no-data.
        let data = (0..h)
            .flat_map(|j| (0..w).map(move |i| (i, j)))
            .map(|(i, j)| if i > 40 && j < 40 { f32::NAN } else { texture(i as f64 - dx, j as f64 - dy) as f32 })
            .collect();
        let moving = Raster { grid, data };
        let (sx, sy, ncc) = register_patch(&fixed, &moving, 40, 40, 12, 5).unwrap();
        assert!((sx - dx).abs() < 0.05 && (sy - dy).abs() < 0.05, "shift ({sx:.3}, {sy:.3}) for ({dx}, {dy})");
        assert!(ncc > 0.95, "ncc {ncc}");
        // Beyond the search radius the peak is on the edge: no answer rather than a wrong one.
        assert!(register_patch(&fixed, &moving, 40, 40, 12, 2).is_none());
        // Too little data: the window almost all no-data.
        let empty = Raster { grid: moving.grid.clone(), data: vec![f32::NAN; w * h] };
        assert!(register_patch(&fixed, &empty, 40, 40, 12, 5).is_none());
    }
}
