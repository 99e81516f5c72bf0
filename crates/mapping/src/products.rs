//! Pictures of a DTM: the gray-coded height map and the hillshade of the paper's Figure 7.

use crate::writers::Raster;

/// Gray-coded heights, 8 bit: the 1st percentile of the heights with data → 1, the 99th → 255
/// (a few stray heights do not flatten the picture), no data → 0.
pub fn gray_coded(r: &Raster) -> Vec<u8> {
    let mut sorted: Vec<f32> = r.data.iter().copied().filter(|v| v.is_finite()).collect();
    sorted.sort_by(f32::total_cmp);
    let pick = |q: f64| sorted.get((sorted.len().saturating_sub(1) as f64 * q) as usize).copied().unwrap_or(0.0);
    let (lo, hi) = (pick(0.01), pick(0.99));
    let span = if hi > lo { hi - lo } else { 1.0 };
    r.data
        .iter()
        .map(|&v| if v.is_finite() { (1.0 + 254.0 * ((v - lo) / span).clamp(0.0, 1.0)).round() as u8 } else { 0 })
        .collect()
}

/// Hillshade, 8 bit: Lambert shading of the DTM's normal under a sun at `azimuth_deg` (clockwise
/// from north) and `elevation_deg`; slopes from central differences (one-sided at an edge or
/// beside no data); no data → 0, shading mapped to 1…255.
pub fn hillshade(r: &Raster, azimuth_deg: f64, elevation_deg: f64) -> Vec<u8> {
    let (w, h) = (r.grid.cols, r.grid.rows);
    let cell = r.grid.cell_m;
    let (az, el) = (azimuth_deg.to_radians(), elevation_deg.to_radians());
    // Sun direction in (east, north, up).
    let sun = [el.cos() * az.sin(), el.cos() * az.cos(), el.sin()];
    let at = |c: isize, row: isize| -> Option<f64> {
        (c >= 0 && row >= 0).then(|| r.get(c as usize, row as usize)).flatten().map(f64::from)
    };
    let mut out = vec![0u8; w * h];
    for row in 0..h {
        for c in 0..w {
            let (ci, ri) = (c as isize, row as isize);
            let Some(z) = at(ci, ri) else { continue };
            let diff = |a: Option<f64>, b: Option<f64>| match (a, b) {
                (Some(a), Some(b)) => Some((b - a) / (2.0 * cell)),
                (None, Some(b)) => Some((b - z) / cell),
                (Some(a), None) => Some((z - a) / cell),
                (None, None) => None,
            };
            // Columns run east, rows run south.
            let (Some(dz_de), Some(dz_ds)) =
                (diff(at(ci - 1, ri), at(ci + 1, ri)), diff(at(ci, ri - 1), at(ci, ri + 1)))
            else {
                continue;
            };
            let dz_dn = -dz_ds;
            let n = [-dz_de, -dz_dn, 1.0];
            let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
            let shade = ((n[0] * sun[0] + n[1] * sun[1] + n[2] * sun[2]) / len).max(0.0);
            out[row * w + c] = (1.0 + 254.0 * shade).round() as u8;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use crate::writers::GridSpec;

    #[test]
    fn a_slope_facing_the_sun_is_brightest() {
        // Height rises to the west: the surface faces east; the sun in the east at 45°.
        let grid = GridSpec { east_min_m: 0.0, north_max_m: 0.0, cell_m: 1.0, cols: 4, rows: 3, frame: "t".into() };
        let data: Vec<f32> = (0..12).map(|k| -((k % 4) as f32)).collect();
        let r = Raster { grid, data };
        let east = hillshade(&r, 90.0, 45.0);
        let west = hillshade(&r, 270.0, 45.0);
        // Normal (1, 0, 1)/√2, sun (1, 0, 1)/√2 → shade 1; from the west → 0.
        assert_eq!(east[5], 255);
        assert_eq!(west[5], 1);
        let g = gray_coded(&r);
        assert_eq!((g[0], g[3]), (255, 1));
    }
}
