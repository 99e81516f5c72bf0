//! The multi-resolution DTM: ground points binned per cell, a Delaunay TIN (spade) of the cell
//! medians, resampled at the cell centres of nested grids whose cell grows with range from the
//! rover (the paper's multi-resolution DTM). A cell gets a height only from a TIN triangle whose
//! edges are all short (at most [`DtmConfig::max_edge_cells`] cells): behind rocks and hills,
//! where nothing was seen, the triangles are long and the cell stays no-data — never invented.
//! Derivation: `docs/notes/mapping.md` §4.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};
use spade::handles::FixedVertexHandle;
use spade::{DelaunayTriangulation, HasPosition, Point2, PositionInTriangulation, Triangulation};

use crate::error::{MappingError, Result};
use crate::writers::{GridSpec, Raster};

/// One level of the DTM: a cell size used out to a range.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LevelSpec {
    /// Cell size, metres.
    pub cell_m: f64,
    /// The level serves ranges below this (and above the previous level's), metres; its grid is
    /// the square of this half-size about the centre.
    pub outer_range_m: f64,
}

/// Options of [`build_dtm`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DtmConfig {
    /// Levels, finest (nearest) first.
    pub levels: Vec<LevelSpec>,
    /// Longest TIN edge that may carry a height into a cell, in cells of the level.
    pub max_edge_cells: f64,
    /// Points a bin needs to become a TIN vertex.
    pub min_points_per_bin: usize,
}

impl Default for DtmConfig {
    fn default() -> Self {
        Self {
            levels: vec![
                LevelSpec { cell_m: 0.02, outer_range_m: 5.0 },
                LevelSpec { cell_m: 0.05, outer_range_m: 15.0 },
                LevelSpec { cell_m: 0.2, outer_range_m: 40.0 },
                LevelSpec { cell_m: 0.5, outer_range_m: 100.0 },
            ],
            max_edge_cells: 4.0,
            min_points_per_bin: 1,
        }
    }
}

/// One level: its grid, heights (positive up, NaN = no data) and the ranges it serves.
#[derive(Debug, Clone, PartialEq)]
pub struct DtmLevel {
    /// Heights on the level's grid.
    pub raster: Raster,
    /// Ranges served: `[inner, outer)`, metres.
    pub inner_range_m: f64,
    /// See `inner_range_m`.
    pub outer_range_m: f64,
    /// TIN vertices of the level.
    pub vertices: usize,
}

/// A multi-resolution DTM about a centre (the rover's position).
#[derive(Debug, Clone, PartialEq)]
pub struct Dtm {
    /// Centre (north, east), metres.
    pub centre_ne_m: (f64, f64),
    /// Levels, finest first.
    pub levels: Vec<DtmLevel>,
}

impl Dtm {
    /// The level serving a horizontal range from the centre.
    pub fn level_for(&self, range_m: f64) -> Option<&DtmLevel> {
        self.levels.iter().find(|l| range_m >= l.inner_range_m && range_m < l.outer_range_m)
    }

    /// The height at (north, east) from the level that serves its range, if any.
    pub fn height_at(&self, north_m: f64, east_m: f64) -> Option<f64> {
        // Squared ranges (no square root in the mosaic's ray march, which calls this per step).
        let (dn, de) = (north_m - self.centre_ne_m.0, east_m - self.centre_ne_m.1);
        let r2 = dn * dn + de * de;
        let level = self
            .levels
            .iter()
            .find(|l| (l.inner_range_m <= 0.0 || r2 >= l.inner_range_m.powi(2)) && r2 < l.outer_range_m.powi(2))?;
        let (c, row) = level.raster.grid.cell_of(north_m, east_m)?;
        level.raster.get(c, row).map(f64::from)
    }
}

#[derive(Debug, Clone, Copy)]
struct Vertex {
    p: Point2<f64>,
    h: f64,
}

impl HasPosition for Vertex {
    type Scalar = f64;
    fn position(&self) -> Point2<f64> {
        self.p
    }
}

/// Builds the DTM of `points` (common frame: X north, Y east, Z down) about `centre_ne_m`.
pub fn build_dtm(points: &[Vector3<f64>], centre_ne_m: (f64, f64), frame: &str, config: &DtmConfig) -> Result<Dtm> {
    if config.levels.is_empty() {
        return Err(MappingError::TooFew { what: "DTM levels", found: 0, needed: 1 });
    }
    let mut inner = 0.0;
    let mut levels = Vec::with_capacity(config.levels.len());
    for spec in &config.levels {
        if !(spec.cell_m > 0.0 && spec.outer_range_m > inner && spec.outer_range_m / spec.cell_m < 20_000.0) {
            return Err(MappingError::BadParameter {
                name: "DTM level cell size",
                value: spec.cell_m,
                range: "> 0 m, ranges increasing, at most 40 000 cells across",
            });
        }
        levels.push(build_level(points, centre_ne_m, frame, spec, inner, config)?);
        inner = spec.outer_range_m;
    }
    if levels.iter().all(|l| l.vertices < 3) {
        return Err(MappingError::TooFew { what: "DTM ground points", found: points.len(), needed: 3 });
    }
    Ok(Dtm { centre_ne_m, levels })
}

fn build_level(
    points: &[Vector3<f64>],
    (cn, ce): (f64, f64),
    frame: &str,
    spec: &LevelSpec,
    inner_range_m: f64,
    config: &DtmConfig,
) -> Result<DtmLevel> {
    let cell = spec.cell_m;
    let half_cells = (spec.outer_range_m / cell).ceil() as usize;
    let n = 2 * half_cells;
    let grid = GridSpec {
        east_min_m: ce - half_cells as f64 * cell,
        north_max_m: cn + half_cells as f64 * cell,
        cell_m: cell,
        cols: n,
        rows: n,
        frame: frame.to_string(),
    };
    // Bin the points of the level's square (and a margin of a few cells) by cell.
    let margin = config.max_edge_cells * cell;
    let mut binned: Vec<(usize, f64, f64, f64)> = points
        .iter()
        .filter(|p| p.iter().all(|v| v.is_finite()))
        .filter_map(|p| {
            let (north, east) = (p.x, p.y);
            let r = (north - cn).hypot(east - ce);
            if r + margin < inner_range_m - 2.0 * margin
                || (north - cn).abs().max((east - ce).abs()) > spec.outer_range_m + margin
            {
                return None;
            }
            let c = ((east - grid.east_min_m) / cell + config.max_edge_cells).floor();
            let rr = ((grid.north_max_m - north) / cell + config.max_edge_cells).floor();
            let m = config.max_edge_cells as usize;
            (c >= 0.0 && rr >= 0.0 && (c as usize) < n + 2 * m && (rr as usize) < n + 2 * m)
                .then(|| ((rr as usize) * (n + 2 * m) + c as usize, north, east, -p.z))
        })
        .collect();
    binned.sort_unstable_by_key(|b| b.0);
    let mut vertices = Vec::new();
    let mut order: Vec<usize> = Vec::new();
    let mut k = 0;
    while k < binned.len() {
        let key = binned[k].0;
        let mut e = k;
        while e < binned.len() && binned[e].0 == key {
            e += 1;
        }
        let run = &binned[k..e];
        if run.len() >= config.min_points_per_bin {
            // The vertex is the bin's median-height point itself: a measured point, robust to
            // stray matches, and exact on a plane.
            order.clear();
            order.extend(0..run.len());
            order.sort_unstable_by(|&a, &b| run[a].3.total_cmp(&run[b].3));
            let m = &run[order[order.len() / 2]];
            vertices.push(Vertex { p: Point2::new(m.2, m.1), h: m.3 });
        }
        k = e;
    }
    let count = vertices.len();
    let mut data = vec![f32::NAN; n * n];
    if count >= 3 {
        let tin: DelaunayTriangulation<Vertex> = DelaunayTriangulation::bulk_load(vertices)
            .map_err(|_| MappingError::TooFew { what: "distinct DTM vertices", found: count, needed: 3 })?;
        let max_edge2 = (config.max_edge_cells * cell).powi(2);
        let mut hint: Option<FixedVertexHandle> = None;
        for row in 0..n {
            for col in 0..n {
                let (north, east) = grid.cell_centre(col, row);
                let r = (north - cn).hypot(east - ce);
                if r < inner_range_m - 2.0 * cell || r >= spec.outer_range_m + 2.0 * cell {
                    continue;
                }
                let q = Point2::new(east, north);
                let pos = match hint {
                    Some(h) => tin.locate_with_hint(q, h),
                    None => tin.locate(q),
                };
                let value = match pos {
                    PositionInTriangulation::OnFace(f) => {
                        let face = tin.face(f);
                        let vs = face.vertices();
                        hint = Some(vs[0].fix());
                        let ps = vs.map(|v| v.data().p);
                        let long = (0..3).any(|a| {
                            let (p, q2) = (ps[a], ps[(a + 1) % 3]);
                            (p.x - q2.x).powi(2) + (p.y - q2.y).powi(2) > max_edge2
                        });
                        if long { None } else { barycentric(&ps, vs.map(|v| v.data().h), q) }
                    }
                    PositionInTriangulation::OnVertex(v) => {
                        hint = Some(v);
                        Some(tin.vertex(v).data().h)
                    }
                    PositionInTriangulation::OnEdge(e) => {
                        let edge = tin.directed_edge(e);
                        let (a, b) = (edge.from(), edge.to());
                        hint = Some(a.fix());
                        let (pa, pb) = (a.data().p, b.data().p);
                        let len2 = (pa.x - pb.x).powi(2) + (pa.y - pb.y).powi(2);
                        (len2 <= max_edge2).then(|| {
                            let t = (((q.x - pa.x) * (pb.x - pa.x) + (q.y - pa.y) * (pb.y - pa.y)) / len2.max(1e-300))
                                .clamp(0.0, 1.0);
                            a.data().h + t * (b.data().h - a.data().h)
                        })
                    }
                    _ => None,
                };
                if let Some(h) = value {
                    data[row * n + col] = h as f32;
                }
            }
        }
    }
    Ok(DtmLevel { raster: Raster { grid, data }, inner_range_m, outer_range_m: spec.outer_range_m, vertices: count })
}

fn barycentric(p: &[Point2<f64>; 3], h: [f64; 3], q: Point2<f64>) -> Option<f64> {
    let det = (p[1].y - p[2].y) * (p[0].x - p[2].x) + (p[2].x - p[1].x) * (p[0].y - p[2].y);
    if det.abs() < 1e-300 {
        return None;
    }
    let l0 = ((p[1].y - p[2].y) * (q.x - p[2].x) + (p[2].x - p[1].x) * (q.y - p[2].y)) / det;
    let l1 = ((p[2].y - p[0].y) * (q.x - p[2].x) + (p[0].x - p[2].x) * (q.y - p[2].y)) / det;
    Some(l0 * h[0] + l1 * h[1] + (1.0 - l0 - l1) * h[2])
}

/// RMSE of a DTM against a truth height function, by range band from the centre.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DtmScore {
    /// RMSE over every cell with data, metres.
    pub rmse_m: f64,
    /// `(lower, upper, rmse_m, cells)` per band (upper = ∞ for the last).
    pub bands: Vec<RangeBand>,
    /// Share of the area within the DTM's reach (cells nearer than the minimum range left out)
    /// that has data.
    pub coverage: f64,
    /// The area within the DTM's reach that was scored, m² (the denominator of `coverage`).
    pub area_total_m2: f64,
    /// Of it, the area with data, m².
    pub area_data_m2: f64,
}

/// The error in one range band.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RangeBand {
    /// Lower range, metres.
    pub from_m: f64,
    /// Upper range, metres (infinite for the last band).
    pub to_m: f64,
    /// RMSE of the cells with data, metres (NaN when none).
    pub rmse_m: f64,
    /// Mean error (DTM − truth) of the cells with data, metres (NaN when none): the bias part of
    /// the RMSE.
    #[serde(default)]
    pub mean_m: f64,
    /// Cells with data.
    pub cells: usize,
    /// Cells in the band within the DTM's reach.
    pub cells_total: usize,
}

/// The report's range bands, metres.
pub const RANGE_BANDS_M: [(f64, f64); 4] = [(0.0, 5.0), (5.0, 15.0), (15.0, 40.0), (40.0, f64::INFINITY)];

/// Scores each level's cells in the ranges it serves against `truth(north, east)` (metres, up).
/// Cells nearer than `min_range_m` (under the rover, never seen by its cameras) and cells where
/// `truth` is not finite (outside the truth's grid) are left out of every figure.
pub fn score_dtm(dtm: &Dtm, min_range_m: f64, truth: impl Fn(f64, f64) -> f64 + Sync) -> DtmScore {
    let mut acc = [(0.0f64, 0usize, 0usize); 4];
    let mut sum = [0.0f64; 4];
    let (mut all, mut all_n) = (0.0, 0usize);
    // Coverage by area (levels have different cells).
    let (mut area_data, mut area_total) = (0.0f64, 0.0f64);
    for level in &dtm.levels {
        let g = &level.raster.grid;
        let cell_area = g.cell_m * g.cell_m;
        for row in 0..g.rows {
            for col in 0..g.cols {
                let (n, e) = g.cell_centre(col, row);
                let r = (n - dtm.centre_ne_m.0).hypot(e - dtm.centre_ne_m.1);
                if r < level.inner_range_m.max(min_range_m) || r >= level.outer_range_m {
                    continue;
                }
                // Where the truth has no height the cell is not scored at all (neither a miss
                // nor a hit), so that a truth smaller than the DTM does not lower the coverage.
                let t = truth(n, e);
                if !t.is_finite() {
                    continue;
                }
                let band = RANGE_BANDS_M.iter().position(|&(a, b)| r >= a && r < b).unwrap_or(3);
                acc[band].2 += 1;
                area_total += cell_area;
                if let Some(h) = level.raster.get(col, row) {
                    let err = f64::from(h) - t;
                    acc[band].0 += err * err;
                    sum[band] += err;
                    acc[band].1 += 1;
                    all += err * err;
                    all_n += 1;
                    area_data += cell_area;
                }
            }
        }
    }
    let rmse = |s: f64, n: usize| if n > 0 { (s / n as f64).sqrt() } else { f64::NAN };
    DtmScore {
        rmse_m: rmse(all, all_n),
        bands: RANGE_BANDS_M
            .iter()
            .zip(acc)
            .zip(sum)
            .map(|((&(a, b), (s, n, t)), m)| RangeBand {
                from_m: a,
                to_m: b,
                rmse_m: rmse(s, n),
                mean_m: if n > 0 { m / n as f64 } else { f64::NAN },
                cells: n,
                cells_total: t,
            })
            .collect(),
        coverage: if area_total > 0.0 { area_data / area_total } else { 0.0 },
        area_total_m2: area_total,
        area_data_m2: area_data,
    }
}

/// The DTM's error against a truth height function, one raster per level on the level's grid:
/// `DTM − truth` where both have a height, NaN elsewhere (no data, no truth, or outside the
/// level's ring). A validation product: where the error lies (rock flanks, shadows, far smear).
pub fn error_rasters(dtm: &Dtm, truth: impl Fn(f64, f64) -> f64 + Sync) -> Vec<Raster> {
    dtm.levels
        .iter()
        .map(|level| {
            let g = &level.raster.grid;
            let mut data = vec![f32::NAN; g.cols * g.rows];
            for row in 0..g.rows {
                for col in 0..g.cols {
                    let (n, e) = g.cell_centre(col, row);
                    let r = (n - dtm.centre_ne_m.0).hypot(e - dtm.centre_ne_m.1);
                    if r < level.inner_range_m || r >= level.outer_range_m {
                        continue;
                    }
                    if let Some(h) = level.raster.get(col, row) {
                        let t = truth(n, e);
                        if t.is_finite() {
                            data[row * g.cols + col] = (f64::from(h) - t) as f32;
                        }
                    }
                }
            }
            Raster { grid: g.clone(), data }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    fn plane(n: f64, e: f64) -> f64 {
        0.1 * n - 0.05 * e + 1.0
    }

    #[test]
    fn a_plane_is_reproduced_and_a_gap_stays_no_data() {
        // Points every 1 cm on a tilted plane within 3 m, except a 1 m hole (as behind a rock).
        let mut pts = Vec::new();
        for a in -300..300 {
            for b in -300..300 {
                let (n, e) = (f64::from(a) * 0.01 + 0.003, f64::from(b) * 0.01 - 0.002);
                if n.hypot(e) > 3.0 || (n > 1.0 && n < 2.0 && e.abs() < 0.5) {
                    continue;
                }
                pts.push(Vector3::new(n, e, -plane(n, e)));
            }
        }
        let config = DtmConfig {
            levels: vec![LevelSpec { cell_m: 0.02, outer_range_m: 2.0 }, LevelSpec { cell_m: 0.1, outer_range_m: 4.0 }],
            ..DtmConfig::default()
        };
        let dtm = build_dtm(&pts, (0.0, 0.0), "site 1", &config).unwrap();
        // Linear interpolation of exact plane points is exact, up to the f32 storage of the
        // heights (half an ulp of ~1.5 m is 6e-8 m).
        let s = score_dtm(&dtm, 0.0, plane);
        assert!(s.rmse_m < 1e-6, "rmse {}", s.rmse_m);
        assert!(dtm.height_at(1.5, 0.0).is_none(), "the hole must stay no-data");
        assert!(dtm.height_at(3.6, 0.0).is_none(), "beyond the points: no data");
        // A cell holds the height at its centre.
        let g = &dtm.levels[0].raster.grid;
        let (c, r) = g.cell_of(0.5, 0.5).unwrap();
        let (n, e) = g.cell_centre(c, r);
        assert!((dtm.height_at(0.5, 0.5).unwrap() - plane(n, e)).abs() < 1e-6);
        // Coverage: the disc of radius 3 m minus the 1 m² hole, of the disc of 4 m.
        let expected = (std::f64::consts::PI * 9.0 - 1.0) / (std::f64::consts::PI * 16.0);
        assert!((s.coverage - expected).abs() < 0.02, "coverage {} vs {expected}", s.coverage);

        // Against a truth 3 cm lower, every band's mean is +3 cm and so is its RMSE; the error
        // rasters hold +3 cm wherever the DTM has data and the truth a height, NaN in the hole.
        let lower = |n: f64, e: f64| plane(n, e) - 0.03;
        let s = score_dtm(&dtm, 0.0, lower);
        for b in s.bands.iter().filter(|b| b.cells > 0) {
            assert!((b.mean_m - 0.03).abs() < 1e-6 && (b.rmse_m - 0.03).abs() < 1e-6, "{b:?}");
        }
        let errors = error_rasters(&dtm, lower);
        assert_eq!(errors.len(), 2);
        let r0 = &errors[0];
        assert_eq!(r0.grid, dtm.levels[0].raster.grid);
        let (c, r) = r0.grid.cell_of(0.5, 0.5).unwrap();
        assert!((r0.get(c, r).unwrap() - 0.03).abs() < 1e-6);
        let (c, r) = r0.grid.cell_of(1.5, 0.0).unwrap();
        assert!(r0.get(c, r).is_none(), "no error where the DTM has no data");
        // Level 1 holds no error inside level 0's reach, where it does not apply.
        let r1 = &errors[1];
        let (c, r) = r1.grid.cell_of(0.5, 0.5).unwrap();
        assert!(r1.get(c, r).is_none());
        let (c, r) = r1.grid.cell_of(2.6, 0.0).unwrap();
        assert!((r1.get(c, r).unwrap() - 0.03).abs() < 1e-6);
        // No truth, no error.
        assert!(error_rasters(&dtm, |_, _| f64::NAN).iter().all(|r| r.data.iter().all(|v| v.is_nan())));
    }

    #[test]
    fn no_points_is_an_error() {
        assert!(build_dtm(&[], (0.0, 0.0), "s", &DtmConfig::default()).is_err());
        let bad = DtmConfig { levels: vec![LevelSpec { cell_m: 0.0, outer_range_m: 1.0 }], ..DtmConfig::default() };
        assert!(build_dtm(&[Vector3::zeros()], (0.0, 0.0), "s", &bad).is_err());
    }
}
