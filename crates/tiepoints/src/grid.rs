//! Grid selection: the image is cut into `cells × cells` equal cells and the strongest candidates
//! of each cell are kept (optionally only distinct ones), so that tie points spread over the whole
//! image instead of clustering on the most textured part.

use camera::GrayImage;
use serde::{Deserialize, Serialize};

use crate::error::{Result, TiepointError};
use crate::interest::{DistinctnessConfig, InterestPoint, is_distinct};

/// Settings of grid selection.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GridConfig {
    /// Cells along each axis (the paper's 3 × 3 or 5 × 5).
    pub cells: usize,
    /// Points kept per cell, strongest first.
    pub per_cell: usize,
    /// Keep only points that pass the distinctness test; `None` keeps the strongest regardless.
    pub distinctness: Option<DistinctnessConfig>,
}

impl Default for GridConfig {
    fn default() -> Self {
        Self { cells: 5, per_cell: 4, distinctness: Some(DistinctnessConfig::default()) }
    }
}

/// The selected points, cell by cell (row-major cells), strongest first within a cell.
pub fn select_grid(image: &GrayImage, points: &[InterestPoint], config: &GridConfig) -> Result<Vec<InterestPoint>> {
    if config.cells == 0 {
        return Err(TiepointError::InvalidConfig { name: "cells", value: 0.0, expected: "≥ 1" });
    }
    let (w, h) = (image.width() as f64, image.height() as f64);
    let n = config.cells;
    let mut cells: Vec<Vec<InterestPoint>> = vec![Vec::new(); n * n];
    for p in points {
        let (x, y) = (p.position.x, p.position.y);
        if !(x.is_finite() && y.is_finite() && p.weight.is_finite()) {
            continue;
        }
        let cx = (((x + 0.5) / w) * n as f64).floor();
        let cy = (((y + 0.5) / h) * n as f64).floor();
        if cx < 0.0 || cy < 0.0 || cx >= n as f64 || cy >= n as f64 {
            continue;
        }
        cells[cy as usize * n + cx as usize].push(*p);
    }
    let mut out = Vec::new();
    for mut cell in cells {
        cell.sort_by(|a, b| b.weight.total_cmp(&a.weight));
        let mut kept = 0;
        for p in cell {
            if kept == config.per_cell {
                break;
            }
            if config.distinctness.as_ref().is_none_or(|d| is_distinct(image, &p.position, d)) {
                out.push(p);
                kept += 1;
            }
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use nalgebra::Point2;

    #[test]
    fn keeps_the_strongest_per_cell() {
        let img = GrayImage::new(90, 90);
        // Ten points per cell of a 3 × 3 grid, weights rising with the index.
        let mut points = Vec::new();
        for c in 0..9 {
            for k in 0..10 {
                let (x, y) = ((c % 3) as f64 * 30.0 + 5.0 + k as f64, (c / 3) as f64 * 30.0 + 10.0);
                points.push(InterestPoint { position: Point2::new(x, y), weight: k as f64, roundness: 0.8 });
            }
        }
        let cfg = GridConfig { cells: 3, per_cell: 2, distinctness: None };
        let picked = select_grid(&img, &points, &cfg).unwrap();
        assert_eq!(picked.len(), 18);
        assert!(picked.iter().all(|p| p.weight >= 8.0));
        assert!(select_grid(&img, &points, &GridConfig { cells: 0, ..cfg }).is_err());
    }
}
