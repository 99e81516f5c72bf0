//! `mapping`: the maps of the landing site — dense stereo, a DTM, an orthophoto, mosaics, and the
//! writers that GIS tools read.
//!
//! - [`sgm`]: semi-global matching on a census cost with a left–right check; [`lsm`]: least-squares
//!   refinement of its subpixel part; [`disparity`]: the two together and the Middlebury score.
//! - [`stereo`]: a pair with its camera models in a common frame → rectified, matched, triangulated
//!   ground points; [`dtm`]: the multi-resolution DTM (TIN, then nested grids) and its score
//!   against truth by range band.
//! - [`writers`]: GeoTIFF (float32, georeferenced in the local frame; with its reader), EXR and
//!   16-bit PNG; [`raster`]: reading PNG, TIFF, PGM/PPM (8 and 16 bit) as gray.
//! - [`ortho`]: the orthophoto (best/blended image per DTM cell, DTM visibility); [`mosaic`]: the
//!   cylindrical mosaic about the mast and its seam shifts; [`products`]: gray-coded DTM and
//!   hillshade; [`site`]: a site's maps in memory, then one staged directory of products.
//! - [`report`]: the `mapping` section of `report.json`.
//!
//! Derivations: `docs/notes/mapping.md`.
//!
//! ```
//! use camera::GrayImage;
//! use mapping::disparity::{DenseConfig, dense_disparity};
//! // A textured left image and its copy shifted by 5 pixels.
//! let tex = |i: usize, j: usize| ((i * 7919 + j * 104729) % 251) as f32 / 251.0;
//! let left = GrayImage::from_fn(64, 32, |i, j| tex(i, j));
//! let right = GrayImage::from_fn(64, 32, |i, j| tex(i + 5, j));
//! let mut config = DenseConfig::default();
//! config.sgm.num_disparities = 16;
//! let (map, _) = dense_disparity(&left, &right, &config).unwrap();
//! assert!((map.get(40, 16).unwrap() - 5.0).abs() < 0.1);
//! ```
//!
//! # Conventions
//!
//! - Pixels: JPL `(sample, line)`, origin at the centre of the first pixel (as `camera`).
//! - Disparity of the left view: `d = x_left − x_right` on a rectified pair, pixels; NaN = no data.
//! - Grids are in a local frame (site or S frame) with the cell size in metres; heights positive up.

pub mod disparity;
pub mod dtm;
pub mod error;
pub mod lsm;
pub mod mosaic;
pub mod orbital;
pub mod ortho;
pub mod products;
pub mod raster;
pub mod report;
pub mod sgm;
pub mod site;
pub mod stereo;
pub mod writers;

pub use error::{MappingError, Result};
