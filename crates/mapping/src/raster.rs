//! Reading 8- and 16-bit images (PNG, TIFF, PGM/PPM) into a [`GrayImage`] of samples in `[0, 1]`.
//!
//! Colour images are reduced to luma with the Rec. 601 weights (0.299, 0.587, 0.114), the weights
//! OpenCV's `cvtColor` uses, so that a side-by-side comparison sees the same gray values.

use std::path::Path;

use camera::GrayImage;

use crate::error::{MappingError, Result};

/// Rec. 601 luma weights (R, G, B).
pub const LUMA_601: [f32; 3] = [0.299, 0.587, 0.114];

/// Reads a PNG, TIFF, PGM (P5) or PPM (P6) image of 8 or 16 bits per sample as gray in `[0, 1]`.
pub fn read_gray(path: &Path) -> Result<GrayImage> {
    let bytes = std::fs::read(path).map_err(|e| read_err(path, e.to_string()))?;
    if bytes.starts_with(b"P5") || bytes.starts_with(b"P6") {
        return decode_pnm(&bytes).map_err(|reason| read_err(path, reason));
    }
    let img = image::ImageReader::new(std::io::Cursor::new(&bytes))
        .with_guessed_format()
        .map_err(|e| read_err(path, e.to_string()))?
        .decode()
        .map_err(|e| read_err(path, e.to_string()))?;
    let (w, h) = (img.width() as usize, img.height() as usize);
    let data: Vec<f32> = if img.color().has_color() {
        img.to_rgb32f().pixels().map(|p| LUMA_601[0] * p[0] + LUMA_601[1] * p[1] + LUMA_601[2] * p[2]).collect()
    } else {
        img.to_luma32f().pixels().map(|p| p[0]).collect()
    };
    Ok(GrayImage::from_vec(w, h, data)?)
}

fn read_err(path: &Path, reason: String) -> MappingError {
    MappingError::Read { path: path.to_path_buf(), reason }
}

/// A decoded PGM/PPM: its integer samples (interleaved when `channels` is 3) and maxval.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PnmSamples {
    /// Width, pixels.
    pub width: usize,
    /// Height, pixels.
    pub height: usize,
    /// 1 (PGM) or 3 (PPM).
    pub channels: usize,
    /// The header's maxval.
    pub maxval: u16,
    /// Row-major samples.
    pub samples: Vec<u16>,
}

/// Parses a binary PGM (P5) or PPM (P6), maxval up to 65535 (two bytes big-endian above 255).
pub fn parse_pnm(bytes: &[u8]) -> std::result::Result<PnmSamples, String> {
    let channels = match bytes.get(..2) {
        Some(b"P5") => 1,
        Some(b"P6") => 3,
        _ => return Err("not a binary PGM/PPM (P5/P6)".into()),
    };
    let mut pos = 2;
    let mut fields = [0usize; 3];
    for field in &mut fields {
        // Skip white space and comments.
        loop {
            match bytes.get(pos) {
                Some(b) if b.is_ascii_whitespace() => pos += 1,
                Some(b'#') => {
                    while bytes.get(pos).is_some_and(|&b| b != b'\n') {
                        pos += 1;
                    }
                }
                Some(_) => break,
                None => return Err("truncated header".into()),
            }
        }
        let start = pos;
        while bytes.get(pos).is_some_and(u8::is_ascii_digit) {
            pos += 1;
        }
        *field = std::str::from_utf8(&bytes[start..pos])
            .ok()
            .and_then(|s| s.parse().ok())
            .ok_or_else(|| format!("bad header number at byte {start}"))?;
    }
    // Exactly one white-space byte ends the header.
    pos += 1;
    let [w, h, maxval] = fields;
    if w == 0 || h == 0 || maxval == 0 || maxval > 65535 {
        return Err(format!("bad header: width {w}, height {h}, maxval {maxval}"));
    }
    let bps = if maxval > 255 { 2 } else { 1 };
    let n = w.checked_mul(h).and_then(|n| n.checked_mul(channels)).ok_or("image too large")?;
    let body = bytes.get(pos..pos + n * bps).ok_or_else(|| format!("truncated data: {} bytes needed", n * bps))?;
    let samples = if bps == 2 {
        body.chunks_exact(2).map(|c| u16::from_be_bytes([c[0], c[1]])).collect()
    } else {
        body.iter().map(|&b| u16::from(b)).collect()
    };
    Ok(PnmSamples { width: w, height: h, channels, maxval: maxval as u16, samples })
}

/// Decodes a binary PGM (P5) or PPM (P6) to gray in `[0, 1]` (colour by the Rec. 601 weights).
pub fn decode_pnm(bytes: &[u8]) -> std::result::Result<GrayImage, String> {
    let p = parse_pnm(bytes)?;
    let scale = 1.0 / f32::from(p.maxval);
    let s = |k: usize| f32::from(p.samples[k]) * scale;
    let data = (0..p.width * p.height)
        .map(|k| {
            if p.channels == 1 {
                s(k)
            } else {
                LUMA_601[0] * s(3 * k) + LUMA_601[1] * s(3 * k + 1) + LUMA_601[2] * s(3 * k + 2)
            }
        })
        .collect();
    GrayImage::from_vec(p.width, p.height, data).map_err(|e| e.to_string())
}

/// The raw integer samples of a PGM/PPM file (for ground-truth maps such as Middlebury's).
pub fn read_pnm_raw(path: &Path) -> Result<PnmSamples> {
    let bytes = std::fs::read(path).map_err(|e| read_err(path, e.to_string()))?;
    parse_pnm(&bytes).map_err(|r| read_err(path, r))
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn pgm_16_bit_and_ppm_decode_to_unit_range() {
        let mut p5 = b"P5\n# c\n2 1\n65535\n".to_vec();
        p5.extend_from_slice(&[0xff, 0xff, 0x80, 0x00]);
        let g = decode_pnm(&p5).unwrap();
        assert_eq!((g.width(), g.height()), (2, 1));
        assert!((g.data()[0] - 1.0).abs() < 1e-6);
        assert!((g.data()[1] - 32768.0 / 65535.0).abs() < 1e-6);
        let p6 = b"P6 1 1 255\n\xff\x00\x00".to_vec();
        let c = decode_pnm(&p6).unwrap();
        assert!((c.data()[0] - 0.299).abs() < 1e-6);
        assert!(decode_pnm(b"P6 1 1 255\n\xff").is_err());
        assert!(decode_pnm(b"P5 0 1 255\n").is_err());
    }
}
