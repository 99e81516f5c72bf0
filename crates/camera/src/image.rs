//! A grayscale image of `f32` samples, its subpixel sampling in the JPL pixel convention, and
//! 8/16-bit PNG input and output.
//!
//! Pixel `(i, j)` (sample `i`, line `j`) is stored at `data[j * width + i]` and its **centre** is
//! at the continuous coordinates `(x, y) = (i, j)`: the image covers `[−½, w − ½] × [−½, h − ½]`.
//! Interpolation is defined on the pixel centres' hull `[0, w − 1] × [0, h − 1]`; outside it the
//! samplers return `None`.

use std::path::{Path, PathBuf};

use image::{DynamicImage, ImageBuffer, ImageFormat, Luma};
use serde::{Deserialize, Serialize};

use crate::error::{CameraError, Result};

/// The Keys (1981) cubic-convolution parameter; `−0.5` is Catmull–Rom, which reproduces
/// quadratics exactly.
pub const KEYS_A: f64 = -0.5;

/// Subpixel interpolation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum Interpolation {
    /// The nearest pixel centre.
    Nearest,
    /// Bilinear on the four surrounding pixel centres.
    #[default]
    Bilinear,
    /// Keys cubic convolution (`a = −0.5`) on the 4×4 surrounding centres, edges replicated.
    Bicubic,
}

/// A grayscale image, row-major, `f32` samples (PNG I/O maps `[0, 1]` to the full integer range).
#[derive(Debug, Clone, PartialEq)]
pub struct GrayImage {
    width: usize,
    height: usize,
    data: Vec<f32>,
}

impl GrayImage {
    /// An image of zeros.
    pub fn new(width: usize, height: usize) -> Self {
        Self { width, height, data: vec![0.0; width * height] }
    }

    /// Wraps row-major samples; `data.len()` must be `width × height`.
    pub fn from_vec(width: usize, height: usize, data: Vec<f32>) -> Result<Self> {
        if data.len() != width * height {
            return Err(CameraError::SizeMismatch {
                what: "image data",
                expected_width: width,
                expected_height: height,
                width: data.len(),
                height: 1,
            });
        }
        Ok(Self { width, height, data })
    }

    /// An image whose pixel `(i, j)` is `f(i, j)`.
    pub fn from_fn(width: usize, height: usize, mut f: impl FnMut(usize, usize) -> f32) -> Self {
        let mut data = Vec::with_capacity(width * height);
        for j in 0..height {
            for i in 0..width {
                data.push(f(i, j));
            }
        }
        Self { width, height, data }
    }

    /// Width, pixels.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Height, pixels.
    pub fn height(&self) -> usize {
        self.height
    }

    /// The samples, row-major.
    pub fn data(&self) -> &[f32] {
        &self.data
    }

    /// The samples, mutable.
    pub fn data_mut(&mut self) -> &mut [f32] {
        &mut self.data
    }

    /// Pixel `(i, j)`, or `None` outside.
    pub fn get(&self, i: usize, j: usize) -> Option<f32> {
        if i < self.width && j < self.height { Some(self.data[j * self.width + i]) } else { None }
    }

    /// Sets pixel `(i, j)`; returns `false` (and does nothing) outside.
    pub fn set(&mut self, i: usize, j: usize, value: f32) -> bool {
        if i < self.width && j < self.height {
            self.data[j * self.width + i] = value;
            true
        } else {
            false
        }
    }

    fn at_clamped(&self, i: isize, j: isize) -> f64 {
        let i = i.clamp(0, self.width as isize - 1) as usize;
        let j = j.clamp(0, self.height as isize - 1) as usize;
        f64::from(self.data[j * self.width + i])
    }

    fn in_domain(&self, x: f64, y: f64) -> bool {
        self.width > 0
            && self.height > 0
            && x >= 0.0
            && y >= 0.0
            && x <= (self.width - 1) as f64
            && y <= (self.height - 1) as f64
    }

    /// Samples at `(x, y)` (JPL convention) with `method`; `None` outside `[0, w − 1] × [0, h − 1]`
    /// or for a non-finite coordinate.
    pub fn sample(&self, x: f64, y: f64, method: Interpolation) -> Option<f64> {
        match method {
            Interpolation::Nearest => self.sample_nearest(x, y),
            Interpolation::Bilinear => self.sample_bilinear(x, y),
            Interpolation::Bicubic => self.sample_bicubic(x, y),
        }
    }

    /// The nearest pixel centre's value.
    pub fn sample_nearest(&self, x: f64, y: f64) -> Option<f64> {
        if !self.in_domain(x, y) {
            return None;
        }
        Some(self.at_clamped(x.round() as isize, y.round() as isize))
    }

    /// Bilinear interpolation: exact for `a + b x + c y + d x y`.
    pub fn sample_bilinear(&self, x: f64, y: f64) -> Option<f64> {
        if !self.in_domain(x, y) {
            return None;
        }
        let (x0, y0) = (x.floor(), y.floor());
        let (fx, fy) = (x - x0, y - y0);
        let (i, j) = (x0 as isize, y0 as isize);
        if i + 1 < self.width as isize && j + 1 < self.height as isize {
            // Inside (i, j ≥ 0 from the domain check): the four pixels directly, the same sums.
            let (i, j) = (i as usize, j as usize);
            let top_row = &self.data[j * self.width + i..][..2];
            let bottom_row = &self.data[(j + 1) * self.width + i..][..2];
            let top = (1.0 - fx) * f64::from(top_row[0]) + fx * f64::from(top_row[1]);
            let bottom = (1.0 - fx) * f64::from(bottom_row[0]) + fx * f64::from(bottom_row[1]);
            return Some((1.0 - fy) * top + fy * bottom);
        }
        let top = (1.0 - fx) * self.at_clamped(i, j) + fx * self.at_clamped(i + 1, j);
        let bottom = (1.0 - fx) * self.at_clamped(i, j + 1) + fx * self.at_clamped(i + 1, j + 1);
        Some((1.0 - fy) * top + fy * bottom)
    }

    /// Keys bicubic convolution (`a = −0.5`): exact for polynomials of degree ≤ 2 in `x` and `y`
    /// (products included) wherever the 4×4 support lies inside the image; edges are replicated.
    pub fn sample_bicubic(&self, x: f64, y: f64) -> Option<f64> {
        if !self.in_domain(x, y) {
            return None;
        }
        let (x0, y0) = (x.floor(), y.floor());
        let wx = keys_weights(x - x0);
        let wy = keys_weights(y - y0);
        let (i, j) = (x0 as isize, y0 as isize);
        let mut sum = 0.0;
        if i >= 1 && j >= 1 && i + 2 < self.width as isize && j + 2 < self.height as isize {
            // The 4×4 support inside the image: rows read directly, the same sums in the same order.
            let (i, j) = (i as usize - 1, j as usize - 1);
            for (dj, wyj) in wy.iter().enumerate() {
                let px = &self.data[(j + dj) * self.width + i..][..4];
                let mut row = 0.0;
                for (wxi, v) in wx.iter().zip(px) {
                    row += wxi * f64::from(*v);
                }
                sum += wyj * row;
            }
            return Some(sum);
        }
        for (dj, wyj) in wy.iter().enumerate() {
            let mut row = 0.0;
            for (di, wxi) in wx.iter().enumerate() {
                row += wxi * self.at_clamped(i + di as isize - 1, j + dj as isize - 1);
            }
            sum += wyj * row;
        }
        Some(sum)
    }

    /// Reads an 8- or 16-bit PNG (grayscale; colour is converted to luma) into `[0, 1]`.
    pub fn read_png(path: &Path) -> Result<Self> {
        let png = |source| CameraError::Png { path: path.to_path_buf(), source: Box::new(source) };
        let reader =
            image::ImageReader::open(path).map_err(|source| CameraError::Io { path: path.to_path_buf(), source })?;
        let decoded =
            reader.with_guessed_format().map_err(|source| CameraError::Io { path: path.to_path_buf(), source })?;
        let img = decoded.decode().map_err(png)?;
        let (w, h) = (img.width() as usize, img.height() as usize);
        let data: Vec<f32> = match img {
            DynamicImage::ImageLuma8(b) => b.as_raw().iter().map(|&v| f32::from(v) / 255.0).collect(),
            DynamicImage::ImageLuma16(b) => b.as_raw().iter().map(|&v| f32::from(v) / 65535.0).collect(),
            other => other.to_luma16().as_raw().iter().map(|&v| f32::from(v) / 65535.0).collect(),
        };
        Self::from_vec(w, h, data)
    }

    /// Writes an 8-bit grayscale PNG (`[0, 1]` → 0..255, clamped, rounded); written to a temporary
    /// name beside `path` and renamed when complete.
    pub fn write_png_u8(&self, path: &Path) -> Result<()> {
        let raw: Vec<u8> = self.data.iter().map(|&v| (v.clamp(0.0, 1.0) * 255.0).round() as u8).collect();
        let (w, h) = self.dims_u32()?;
        let buf = ImageBuffer::<Luma<u8>, Vec<u8>>::from_raw(w, h, raw).ok_or_else(|| self.mismatch())?;
        write_atomically(path, |tmp| buf.save_with_format(tmp, ImageFormat::Png))
    }

    /// Writes a 16-bit grayscale PNG (`[0, 1]` → 0..65535, clamped, rounded), atomically as
    /// [`Self::write_png_u8`].
    pub fn write_png_u16(&self, path: &Path) -> Result<()> {
        let raw: Vec<u16> = self.data.iter().map(|&v| (v.clamp(0.0, 1.0) * 65535.0).round() as u16).collect();
        let (w, h) = self.dims_u32()?;
        let buf = ImageBuffer::<Luma<u16>, Vec<u16>>::from_raw(w, h, raw).ok_or_else(|| self.mismatch())?;
        write_atomically(path, |tmp| buf.save_with_format(tmp, ImageFormat::Png))
    }

    fn dims_u32(&self) -> Result<(u32, u32)> {
        match (u32::try_from(self.width), u32::try_from(self.height)) {
            (Ok(w), Ok(h)) if w > 0 && h > 0 => Ok((w, h)),
            _ => Err(CameraError::InvalidParameter {
                name: "image size",
                value: self.width.max(self.height) as f64,
                expected: "1 ≤ width, height ≤ u32::MAX",
            }),
        }
    }

    fn mismatch(&self) -> CameraError {
        CameraError::SizeMismatch {
            what: "PNG buffer",
            expected_width: self.width,
            expected_height: self.height,
            width: self.data.len(),
            height: 1,
        }
    }
}

/// Reads an 8- or 16-bit PNG into `[0, 1]` (see [`GrayImage::read_png`]).
pub fn read_png(path: &Path) -> Result<GrayImage> {
    GrayImage::read_png(path)
}

/// Writes an 8-bit PNG atomically (see [`GrayImage::write_png_u8`]).
pub fn write_png_u8(image: &GrayImage, path: &Path) -> Result<()> {
    image.write_png_u8(path)
}

/// Writes a 16-bit PNG atomically (see [`GrayImage::write_png_u16`]).
pub fn write_png_u16(image: &GrayImage, path: &Path) -> Result<()> {
    image.write_png_u16(path)
}

/// The four Keys weights for offsets `−1, 0, 1, 2` at fraction `t ∈ [0, 1)`.
#[inline]
fn keys_weights(t: f64) -> [f64; 4] {
    // For t ∈ [0, 1): 1 + t and 2 − t lie in [1, 2], t and 1 − t in [0, 1] (the kernel's outer
    // piece is 0 at 2, as the branch there would give).
    let a = KEYS_A;
    let inner = |d: f64| ((a + 2.0) * d - (a + 3.0)) * d * d + 1.0;
    let outer = |d: f64| ((a * d - 5.0 * a) * d + 8.0 * a) * d - 4.0 * a;
    if (0.0..1.0).contains(&t) {
        return [outer(1.0 + t), inner(t), inner(1.0 - t), outer(2.0 - t)];
    }
    let w = |d: f64| -> f64 {
        let d = d.abs();
        if d <= 1.0 {
            inner(d)
        } else if d < 2.0 {
            outer(d)
        } else {
            0.0
        }
    };
    [w(1.0 + t), w(t), w(1.0 - t), w(2.0 - t)]
}

/// The temporary name used while writing `path`.
fn temporary_name(path: &Path) -> PathBuf {
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    path.with_file_name(format!(".{name}.tmp-{}", std::process::id()))
}

/// Writes through `write` to a temporary name, then renames to `path`; removes the temporary on
/// failure.
fn write_atomically(path: &Path, write: impl FnOnce(&Path) -> image::ImageResult<()>) -> Result<()> {
    let tmp = temporary_name(path);
    if let Err(source) = write(&tmp) {
        let _ = std::fs::remove_file(&tmp);
        return Err(CameraError::Png { path: path.to_path_buf(), source: Box::new(source) });
    }
    std::fs::rename(&tmp, path).map_err(|source| {
        let _ = std::fs::remove_file(&tmp);
        CameraError::Io { path: path.to_path_buf(), source }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bilinear_exact_on_bilinear_functions() {
        let f = |x: f64, y: f64| 0.1 + 0.02 * x - 0.03 * y + 0.004 * x * y;
        let img = GrayImage::from_fn(9, 7, |i, j| f(i as f64, j as f64) as f32);
        for &(x, y) in &[(0.0, 0.0), (8.0, 6.0), (3.3, 2.7), (7.99, 0.01), (8.0, 3.5)] {
            let s = img.sample_bilinear(x, y).unwrap();
            assert!((s - f(x, y)).abs() < 1e-6, "{x} {y}: {s} vs {}", f(x, y));
        }
        assert!(img.sample_bilinear(-0.01, 1.0).is_none());
        assert!(img.sample_bilinear(8.01, 1.0).is_none());
        assert!(img.sample_bilinear(f64::NAN, 1.0).is_none());
    }

    #[test]
    fn bicubic_exact_on_quadratics_inside() {
        let f = |x: f64, y: f64| 0.2 + 0.01 * x + 0.02 * y - 0.003 * x * x + 0.001 * x * y + 0.002 * y * y;
        let img = GrayImage::from_fn(12, 10, |i, j| f(i as f64, j as f64) as f32);
        for &(x, y) in &[(1.0, 1.0), (5.25, 4.75), (9.9, 7.1), (2.5, 3.5)] {
            let s = img.sample_bicubic(x, y).unwrap();
            assert!((s - f(x, y)).abs() < 1e-6, "{x} {y}: {s} vs {}", f(x, y));
        }
        // At the pixel centres the interpolant passes through the samples, edges included.
        assert!((img.sample_bicubic(0.0, 0.0).unwrap() - f(0.0, 0.0)).abs() < 1e-6);
        assert!((img.sample_bicubic(11.0, 9.0).unwrap() - f(11.0, 9.0)).abs() < 1e-6);
        assert!(img.sample_bicubic(11.5, 0.0).is_none());
        // A cubic is not reproduced: the test above could fail.
        let g = |x: f64| 0.001 * x * x * x;
        let cubic = GrayImage::from_fn(12, 3, |i, _| g(i as f64) as f32);
        assert!((cubic.sample_bicubic(5.25, 1.0).unwrap() - g(5.25)).abs() > 1e-5);
    }

    #[test]
    fn keys_weights_partition_unity() {
        for t in [0.0, 0.25, 0.5, 0.9] {
            let s: f64 = keys_weights(t).iter().sum();
            assert!((s - 1.0).abs() < 1e-12);
        }
    }

    #[test]
    fn size_checks() {
        assert!(GrayImage::from_vec(3, 3, vec![0.0; 8]).is_err());
        let empty = GrayImage::new(0, 0);
        assert!(empty.sample_bilinear(0.0, 0.0).is_none());
        assert!(empty.write_png_u8(Path::new("/nonexistent/x.png")).is_err());
    }
}
