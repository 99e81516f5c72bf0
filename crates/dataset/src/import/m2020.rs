//! The JSON metadata of the Mars 2020 public raw-image service, with its PNG beside it.

use std::path::{Path, PathBuf};

use camera::{Cahv, Cahvor, Cahvore, CameraModel, GrayImage, ImageSize};
use nalgebra::Vector3;
use serde_json::Value as Json;

use crate::import::pds3::{cahvore_type, unit, utc_to_tdb};
use crate::import::{ImportError, Product, Raster, classify_instrument};

/// A full-resolution model carried to a subframed, downsampled image: `first` = the 1-based
/// sensor pixel (sample, line) the subframe starts at, `s` = the downsampling factor. With
/// `k = first − 1 + (s − 1)/2`, `H' = (H − k_x·A)/s` and `V' = (V − k_y·A)/s` (module docs).
/// `None` for a model that is not of the CAHV family.
pub fn subframe_model(model: &CameraModel, first: [f64; 2], s: f64) -> Option<CameraModel> {
    let kx = first[0] - 1.0 + (s - 1.0) / 2.0;
    let ky = first[1] - 1.0 + (s - 1.0) / 2.0;
    let fix = |h: &mut Vector3<f64>, v: &mut Vector3<f64>, a: &Vector3<f64>| {
        *h = (*h - a * kx) / s;
        *v = (*v - a * ky) / s;
    };
    let mut m = *model;
    match &mut m {
        CameraModel::Cahv(c) => fix(&mut c.h, &mut c.v, &c.a.clone()),
        CameraModel::Cahvor(c) => fix(&mut c.h, &mut c.v, &c.a.clone()),
        CameraModel::Cahvore(c) => fix(&mut c.h, &mut c.v, &c.a.clone()),
        _ => return None,
    }
    Some(m)
}

/// How far `camera_vector` (the service's pointing of the image) may be from the ray through the
/// centre of the image under the carried model before a note says so, degrees. On the test
/// product the two agree to 0.01°; a wrong subframe or scale moves the ray by tens of degrees.
const CAMERA_VECTOR_TOLERANCE_DEG: f64 = 0.5;
/// The largest downsampling factor accepted (the cameras bin by 1, 2, 4 or 8).
const MAX_SCALE_FACTOR: f64 = 16.0;

/// The angle, degrees, between `camera_vector` and the ray of the carried model's linear part
/// through the image centre, when the metadata has a usable `camera_vector`.
fn camera_vector_offset_deg(j: &Json, model: &CameraModel, size: ImageSize) -> Option<f64> {
    let v: Vec<f64> = j.get("camera_vector")?.as_array()?.iter().filter_map(Json::as_f64).collect();
    let [x, y, z] = <[f64; 3]>::try_from(v).ok()?;
    let cv = Vector3::new(x, y, z).try_normalize(1e-9)?;
    // The service computes it from the model's linear part (CAHV): on the test product the two
    // agree to 0.01°, while the fisheye ray through the same pixel is 6.6° away.
    let d = CameraModel::Cahv(model.linear_part().ok()?).unproject(&size.centre()).ok()?.direction;
    Some(cv.cross(&d).norm().atan2(cv.dot(&d)).to_degrees())
}

fn field<'a>(j: &'a Json, key: &str, file: &str) -> Result<&'a Json, ImportError> {
    j.get(key).filter(|v| !v.is_null()).ok_or_else(|| ImportError::missing(file, key))
}

fn number(j: &Json, key: &str, file: &str) -> Result<f64, ImportError> {
    let v = field(j, key, file)?;
    v.as_f64()
        .or_else(|| v.as_str().and_then(|s| s.trim().parse().ok()))
        .filter(|x: &f64| x.is_finite())
        .ok_or_else(|| ImportError::bad(file, key, format!("{v} is not a number")))
}

fn numbers_in(text: &str) -> Option<Vec<f64>> {
    text.trim()
        .trim_start_matches('(')
        .trim_end_matches(')')
        .split(',')
        .map(|x| x.trim().parse::<f64>().ok().filter(|v| v.is_finite()))
        .collect()
}

/// Parses `camera_model_component_list` (`"(C);(A);(H);(V)[;(O);(R)[;(E);type;parameter]]"`).
pub fn parse_component_list(kind: &str, list: &str, file: &str) -> Result<CameraModel, ImportError> {
    const KEY: &str = "camera_model_component_list";
    let parts: Vec<&str> = list.split(';').map(str::trim).collect();
    let vec3 = |k: usize| -> Result<Vector3<f64>, ImportError> {
        let p = parts.get(k).ok_or_else(|| ImportError::bad(file, KEY, format!("component {} is missing", k + 1)))?;
        match numbers_in(p).as_deref() {
            Some([x, y, z]) if k == 1 || k == 4 => unit(Vector3::new(*x, *y, *z), file, KEY),
            Some([x, y, z]) => Ok(Vector3::new(*x, *y, *z)),
            _ => Err(ImportError::bad(file, KEY, format!("component {} {p:?} is not three numbers", k + 1))),
        }
    };
    let scalar = |k: usize| -> Result<f64, ImportError> {
        parts
            .get(k)
            .and_then(|p| p.trim_matches(|c| c == '(' || c == ')').trim().parse::<f64>().ok())
            .filter(|x| x.is_finite())
            .ok_or_else(|| ImportError::bad(file, KEY, format!("component {} is not a number", k + 1)))
    };
    let camera_err =
        |source| ImportError::Camera { file: file.to_owned(), keyword: KEY.to_owned(), source: Box::new(source) };
    let expected = match kind {
        "CAHV" => 4,
        "CAHVOR" => 6,
        "CAHVORE" => 9,
        other => {
            return Err(ImportError::bad(
                file,
                "camera_model_type",
                format!("{other:?} is not a supported model type (CAHV, CAHVOR, CAHVORE)"),
            ));
        }
    };
    if parts.len() != expected {
        return Err(ImportError::bad(file, KEY, format!("{} components for {kind}, expected {expected}", parts.len())));
    }
    Ok(match kind {
        "CAHV" => CameraModel::Cahv(Cahv::new(vec3(0)?, vec3(1)?, vec3(2)?, vec3(3)?).map_err(camera_err)?),
        "CAHVOR" => CameraModel::Cahvor(
            Cahvor::new(vec3(0)?, vec3(1)?, vec3(2)?, vec3(3)?, vec3(4)?, vec3(5)?).map_err(camera_err)?,
        ),
        _ => {
            let t = scalar(7)?;
            let kind = cahvore_type(t, || scalar(8)).map_err(|m| ImportError::bad(file, KEY, m))??;
            CameraModel::Cahvore(
                Cahvore::new(vec3(0)?, vec3(1)?, vec3(2)?, vec3(3)?, vec3(4)?, vec3(5)?, vec3(6)?, kind)
                    .map_err(camera_err)?,
            )
        }
    })
}

/// The PNG a metadata JSON describes: the `link`'s file name, else the JSON's name without
/// `-metadata.json` (or `.json`) with `.png` or `.PNG`, beside it (JPEG images are not read).
fn image_path(j: &Json, path: &Path) -> Option<PathBuf> {
    let dir = path.parent().unwrap_or_else(|| Path::new("."));
    if let Some(name) = j.get("link").and_then(Json::as_str).and_then(|l| l.rsplit('/').next())
        && name.to_ascii_lowercase().ends_with(".png")
    {
        let p = dir.join(name);
        if p.is_file() {
            return Some(p);
        }
    }
    let name = path.file_name()?.to_string_lossy().into_owned();
    let stem = name.strip_suffix("-metadata.json").or_else(|| name.strip_suffix(".json"))?;
    ["png", "PNG"].iter().map(|e| dir.join(format!("{stem}.{e}"))).find(|p| p.is_file())
}

/// Reads a Mars 2020 raw-image metadata JSON and its image into a [`Product`]: the model is
/// carried from full-resolution sensor pixels to the image's (see [`subframe_model`]) and the
/// image's size is checked against `subframe_rect` / `scale_factor`. The service gives the
/// model in the rover frame and no rover attitude, so the product has no telemetry pose.
pub fn read_m2020_json(path: &Path) -> Result<Product, ImportError> {
    let file = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|source| ImportError::Io { path: path.to_path_buf(), source })?;
    let j: Json = serde_json::from_str(&text).map_err(|e| ImportError::Syntax {
        file: file.clone(),
        line: e.line(),
        message: e.to_string(),
    })?;
    let str_field = |k: &str| -> Result<String, ImportError> {
        let v = field(&j, k, &file)?;
        v.as_str().map(str::to_owned).ok_or_else(|| ImportError::bad(&file, k, format!("{v} is not a string")))
    };
    let kind = str_field("camera_model_type")?.trim().to_ascii_uppercase();
    let full = parse_component_list(&kind, &str_field("camera_model_component_list")?, &file)?;
    let rect: Vec<f64> = match field(&j, "subframe_rect", &file)?.as_array() {
        Some(a) => a.iter().filter_map(Json::as_f64).collect(),
        None => Vec::new(),
    };
    let [x0, y0, w, h] = <[f64; 4]>::try_from(rect.clone())
        .ok()
        .filter(|r| r.iter().all(|v| v.is_finite()) && r[0] >= 1.0 && r[1] >= 1.0 && r[2] >= 1.0 && r[3] >= 1.0)
        .ok_or_else(|| {
            ImportError::bad(
                &file,
                "subframe_rect",
                format!("{rect:?} is not [first sample, first line, width, height] (1-based)"),
            )
        })?;
    let s = number(&j, "scale_factor", &file)?;
    if !(1.0..=MAX_SCALE_FACTOR).contains(&s) || s.fract() != 0.0 {
        return Err(ImportError::bad(&file, "scale_factor", format!("{s} is not a whole factor from 1 to 16")));
    }
    if x0.fract() != 0.0 || y0.fract() != 0.0 || w.fract() != 0.0 || h.fract() != 0.0 {
        return Err(ImportError::bad(&file, "subframe_rect", format!("{rect:?} is not in whole sensor pixels")));
    }
    let image = image_path(&j, path)
        .ok_or_else(|| ImportError::bad(&file, "link", "the PNG image is not beside the metadata"))?;
    let header = crate::png::png_header(&image)
        .map_err(|e| ImportError::bad(&file, "link", format!("{}: {e}", image.display())))?;
    let (iw, ih) = (header.width, header.height);
    // The image is the rectangle binned s × s: floor(w/s) × floor(h/s) pixels.
    let (ew, eh) = ((w / s).floor(), (h / s).floor());
    if (iw as f64, ih as f64) != (ew, eh) {
        return Err(ImportError::bad(
            &file,
            "subframe_rect",
            format!("{w}×{h} sensor pixels at scale_factor {s} give {ew}×{eh}, but {} is {iw}×{ih}", image.display()),
        ));
    }
    // `dimension` ("(1288,968)"), when it reads as two numbers, must be the PNG's size (a browse
    // image reduced after the metadata were written would carry the wrong model).
    if let Some(dim) = j.get("dimension").and_then(Json::as_str)
        && let Some([dw, dh]) = numbers_in(dim).as_deref()
        && (*dw, *dh) != (iw as f64, ih as f64)
    {
        return Err(ImportError::bad(
            &file,
            "dimension",
            format!("{dim:?} is not the size of {} ({iw}×{ih})", image.display()),
        ));
    }
    let gray = GrayImage::read_png(&image).map_err(|source| ImportError::Camera {
        file: image.display().to_string(),
        keyword: "link".into(),
        source: Box::new(source),
    })?;
    let model_rover = subframe_model(&full, [x0, y0], s)
        .ok_or_else(|| ImportError::bad(&file, "camera_model_type", "not a CAHV-family model"))?;
    let mut notes = Vec::new();
    if let Some(off) = camera_vector_offset_deg(&j, &model_rover, ImageSize::new(iw, ih))
        && off > CAMERA_VECTOR_TOLERANCE_DEG
    {
        notes.push(format!(
            "camera_vector is {off:.2}° from the ray through the image centre of the model carried by subframe_rect and scale_factor"
        ));
    }
    let raster = if header.bit_depth > 8 {
        Raster {
            width: iw,
            height: ih,
            bits: 16,
            float: false,
            data: gray.data().iter().map(|v| (v * 65535.0).round()).collect(),
        }
    } else {
        Raster::from_gray_8bit(&gray)
    };
    let instrument_id = str_field("instrument")?;
    let (instrument, eye) = classify_instrument(&instrument_id, None);
    let start_utc = str_field("date_taken_utc")?;
    let tdb_s = utc_to_tdb(&start_utc).map_err(|m| ImportError::bad(&file, "date_taken_utc", m))?;
    let count = |k: &str| -> Result<u32, ImportError> {
        let x = number(&j, k, &file)?;
        (x >= 0.0 && x.fract() == 0.0 && x <= f64::from(u32::MAX))
            .then_some(x as u32)
            .ok_or_else(|| ImportError::bad(&file, k, format!("{x} is not a count")))
    };
    let mast = match (number(&j, "mast_az", &file), number(&j, "mast_el", &file)) {
        (Ok(az), Ok(el)) => Some([az, el]),
        _ => None,
    };
    let id = str_field("imageid")?;
    Ok(Product {
        id,
        source: file.clone(),
        mission: "M2020".into(),
        instrument_id,
        instrument,
        eye,
        model_rover,
        model_frame: "ROVER_NAV_FRAME".into(),
        sol: count("sol")?,
        start_utc,
        tdb_s,
        sclk: j.get("sclk").and_then(Json::as_f64).map(|v| v.to_string()),
        site: count("site")?,
        drive: count("drive")?,
        telemetry_pose: None,
        site_pose: None,
        mast_az_el_deg: mast,
        raster,
        notes,
    })
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::panic)]
    use super::*;

    #[test]
    fn component_lists() {
        let base = "(0,0,0);(1,0,0);(0,1000,0);(0,0,1000)";
        assert!(matches!(parse_component_list("CAHV", base, "t").unwrap(), CameraModel::Cahv(_)));
        let general = format!("{base};(1,0,0);(0,0.1,0);(0,0,0);3;0.5");
        match parse_component_list("CAHVORE", &general, "t").unwrap() {
            CameraModel::Cahvore(m) => assert_eq!(m.kind, camera::CahvoreType::General { p: 0.5 }),
            other => panic!("{other:?}"),
        }
        let bad_type = format!("{base};(1,0,0);(0,0.1,0);(0,0,0);7;0.5");
        assert!(
            parse_component_list("CAHVORE", &bad_type, "t")
                .unwrap_err()
                .to_string()
                .contains("camera_model_component_list")
        );
        assert!(parse_component_list("CAHVOR", base, "t").is_err());
    }
}
