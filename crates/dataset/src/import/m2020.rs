//! The JSON metadata of the Mars 2020 public raw-image service, with its PNG beside it.

use std::path::{Path, PathBuf};

use camera::{Cahv, Cahvor, Cahvore, CameraModel, GrayImage, ImageSize};
use nalgebra::Vector3;
use serde_json::Value as Json;

use crate::import::pds3::{axis, cahvore_type, utc_to_tdb};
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

/// Which pixel grid a raw-image service model is in, decided from the model's own numbers.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ModelGrid {
    /// Full-resolution sensor pixels: carried to the image by `subframe_rect` and `scale_factor`.
    Sensor,
    /// The delivered image's pixels already: taken as given.
    Delivered,
    /// A full frame at scale 1 (first pixel (1, 1), `scale_factor` 1): the two grids coincide.
    Same,
}

/// The evidence for a [`ModelGrid`]: the model's numbers and what they were held against.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct GridDecision {
    /// The grid the model is in.
    pub grid: ModelGrid,
    /// The model's scales `|A × H|`, `|A × V|` as given, pixels.
    pub scale_px: [f64; 2],
    /// The model's principal point `A·H`, `A·V` as given, pixels.
    pub principal_point_px: [f64; 2],
    /// The sensor (full-resolution) size of the camera, pixels, when it is a known camera.
    pub sensor_px: Option<[f64; 2]>,
    /// The camera's known full-resolution focal length, pixels, when it is a known camera.
    pub full_focal_px: Option<f64>,
    /// The principal point in sensor pixels under `grid`.
    pub principal_point_sensor_px: [f64; 2],
    /// The scales in full-resolution pixels under `grid`.
    pub scale_sensor_px: [f64; 2],
}

impl GridDecision {
    /// One line for `camera info`.
    pub fn describe(&self) -> String {
        let what = match self.grid {
            ModelGrid::Sensor => "full-resolution sensor grid (carried by subframe_rect and scale_factor)",
            ModelGrid::Delivered => "the delivered image's grid (taken as given)",
            ModelGrid::Same => "full frame at scale 1 (sensor and delivered grids coincide)",
        };
        let [hs, vs] = self.scale_px;
        let [hc, vc] = self.principal_point_px;
        let [sx, sy] = self.principal_point_sensor_px;
        let against = match (self.full_focal_px, self.sensor_px) {
            (Some(f), Some([w, h])) => format!(
                "; against the camera's full-resolution focal length {f:.0} px and sensor centre ({:.1}, {:.1})",
                (w - 1.0) / 2.0,
                (h - 1.0) / 2.0
            ),
            _ => "; not a camera with known sensor figures".to_owned(),
        };
        format!(
            "model in {what}: scales {hs:.1}, {vs:.1} px, principal point ({hc:.1}, {vc:.1}) px = sensor ({sx:.1}, {sy:.1}){against}"
        )
    }
}

/// A Mars 2020 camera's full-resolution figures: sensor size (pixels) and focal length (pixels).
#[derive(Debug, Clone, Copy, PartialEq)]
struct SensorFigures {
    width_px: f64,
    height_px: f64,
    focal_px: f64,
}

/// The engineering cameras' CMV-20000 sensor, 5120 × 3840 pixels of 6.4 µm, behind the Navcams'
/// 19.1 mm and the Hazcams' 14.0 mm lenses (Maki et al. 2020, Space Sci. Rev. 216:137): 2984 px and
/// 2188 px. The sol-670 Navcam model's `|A × H|` is 2958.5 px, 0.9 % from the nominal figure.
fn sensor_figures(instrument: &str) -> Option<SensorFigures> {
    let u = instrument.to_ascii_uppercase();
    let focal_mm = if u.starts_with("NAVCAM") {
        19.1
    } else if u.starts_with("FRONT_HAZCAM") || u.starts_with("REAR_HAZCAM") {
        14.0
    } else {
        return None;
    };
    Some(SensorFigures { width_px: 5120.0, height_px: 3840.0, focal_px: focal_mm / 0.0064 })
}

/// How far a model's full-resolution scale may be from the camera's focal length, relative: the
/// two readings differ by the scale factor (≥ 2), calibrations by ~1 %.
const FOCAL_TOLERANCE: f64 = 0.1;
/// How far a model's principal point may be from the sensor's centre, as a fraction of the
/// sensor's width and height (the real model: 0.7 % and 0.6 %; tiles lie 25 % apart).
const CENTRE_TOLERANCE: f64 = 0.1;

/// Decides from the model's own numbers whether a raw-image service model is in the sensor grid
/// or already in the delivered image's (subframe starting at 1-based sensor pixel `first`,
/// downsampled by `s`): under each reading, the scales in full-resolution pixels must be the
/// camera's focal length and the principal point in sensor pixels near the sensor's centre.
pub fn decide_model_grid(
    model: &CameraModel,
    instrument: &str,
    first: [f64; 2],
    s: f64,
    file: &str,
) -> Result<GridDecision, ImportError> {
    let info = model.cahv_info().map_err(|source| ImportError::Camera {
        file: file.to_owned(),
        keyword: "camera_model_component_list".into(),
        source: Box::new(source),
    })?;
    let k = [first[0] - 1.0 + (s - 1.0) / 2.0, first[1] - 1.0 + (s - 1.0) / 2.0];
    let same = s == 1.0 && k == [0.0, 0.0];
    let scale = [info.hs, info.vs];
    let pp = [info.hc, info.vc];
    let sensor = sensor_figures(instrument);
    let reading = |grid: ModelGrid| -> ([f64; 2], [f64; 2]) {
        match grid {
            ModelGrid::Delivered => ([s * pp[0] + k[0], s * pp[1] + k[1]], [s * scale[0], s * scale[1]]),
            _ => (pp, scale),
        }
    };
    let decision = |grid: ModelGrid| {
        let (pps, fs) = reading(grid);
        GridDecision {
            grid,
            scale_px: scale,
            principal_point_px: pp,
            sensor_px: sensor.map(|f| [f.width_px, f.height_px]),
            full_focal_px: sensor.map(|f| f.focal_px),
            principal_point_sensor_px: pps,
            scale_sensor_px: fs,
        }
    };
    let Some(fig) = sensor else {
        if same {
            return Ok(decision(ModelGrid::Same));
        }
        return Err(ImportError::ModelGridUnknown {
            file: file.to_owned(),
            reason: format!(
                "{instrument:?} is not a camera whose sensor size and focal length are known, so whether the model \
                 is in sensor or delivered pixels cannot be decided for subframe_rect starting at ({}, {}) with \
                 scale_factor {s}",
                first[0], first[1]
            ),
        });
    };
    let centre = [(fig.width_px - 1.0) / 2.0, (fig.height_px - 1.0) / 2.0];
    let fits = |grid: ModelGrid| {
        let (pps, fs) = reading(grid);
        (pps[0] - centre[0]).abs() <= CENTRE_TOLERANCE * fig.width_px
            && (pps[1] - centre[1]).abs() <= CENTRE_TOLERANCE * fig.height_px
            && fs.iter().all(|f| (f / fig.focal_px - 1.0).abs() <= FOCAL_TOLERANCE)
    };
    let numbers = || {
        format!(
            "scales {:.1}, {:.1} px and principal point ({:.1}, {:.1}) px, against {instrument}'s full-resolution focal \
             length {:.0} px and sensor centre ({:.1}, {:.1}), subframe_rect starting at ({}, {}), scale_factor {s}",
            scale[0], scale[1], pp[0], pp[1], fig.focal_px, centre[0], centre[1], first[0], first[1]
        )
    };
    if same {
        return if fits(ModelGrid::Same) {
            Ok(decision(ModelGrid::Same))
        } else {
            Err(ImportError::ModelGridUnknown {
                file: file.to_owned(),
                reason: format!("the model fits neither the sensor nor the delivered grid: {}", numbers()),
            })
        };
    }
    match (fits(ModelGrid::Sensor), fits(ModelGrid::Delivered)) {
        (true, false) => Ok(decision(ModelGrid::Sensor)),
        (false, true) => Ok(decision(ModelGrid::Delivered)),
        (true, true) => Err(ImportError::ModelGridUnknown {
            file: file.to_owned(),
            reason: format!(
                "the model fits both the sensor and the delivered grid (the subframe is too close to the sensor's origin to tell): {}",
                numbers()
            ),
        }),
        (false, false) => Err(ImportError::ModelGridUnknown {
            file: file.to_owned(),
            reason: format!("the model fits neither the sensor nor the delivered grid: {}", numbers()),
        }),
    }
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
            Some([x, y, z]) if k == 1 => axis(Vector3::new(*x, *y, *z), file, KEY),
            Some([x, y, z]) if k == 4 => axis(Vector3::new(*x, *y, *z), file, KEY),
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

/// Reads a Mars 2020 raw-image metadata JSON and its image into a [`Product`]: the image's size is
/// checked against `subframe_rect` / `scale_factor`; the model's own numbers decide whether it is
/// in full-resolution sensor pixels, and then carried to the image's (see [`subframe_model`]), or
/// already in the image's ([`decide_model_grid`]); numbers that fit neither are an error. The service gives the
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
    let instrument_id = str_field("instrument")?;
    let grid = decide_model_grid(&full, &instrument_id, [x0, y0], s, &file)?;
    let model_rover = match grid.grid {
        ModelGrid::Sensor | ModelGrid::Same => subframe_model(&full, [x0, y0], s)
            .ok_or_else(|| ImportError::bad(&file, "camera_model_type", "not a CAHV-family model"))?,
        ModelGrid::Delivered => full,
    };
    let mut notes = Vec::new();
    if let Some(off) = camera_vector_offset_deg(&j, &model_rover, ImageSize::new(iw, ih))
        && off > CAMERA_VECTOR_TOLERANCE_DEG
    {
        notes.push(format!(
            "camera_vector is {off:.2}° from the ray through the image centre of the model ({:?} grid)",
            grid.grid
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
        model_grid: Some(grid),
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
