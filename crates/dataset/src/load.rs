//! Loading a dataset with validation: every referenced file exists, ids are unique and resolve,
//! times increase, numbers are finite, each image matches its camera's size. Each error names the
//! file and the record.

use std::collections::{BTreeMap, HashMap, HashSet};
use std::path::{Path, PathBuf};

use crate::error::{DatasetError, Result};
use crate::manifest::{FORMAT_VERSION, MANIFEST_FILE, Manifest, PoseRecord};
use crate::png::png_header;
use crate::range::RangeImage;
use crate::telemetry::{
    EncoderSample, ImagePoseTruth, ImuSample, RoverPoseTruth, SunObservation, encoders_from_csv, image_truth_from_csv,
    imu_from_csv, read_text, rover_truth_from_csv, sun_from_csv,
};
use crate::truth::{CameraModelTruth, Dem, SiteOrtho, TruthSummary};

/// A loaded, validated dataset (everything but the pixels and the truth).
#[derive(Debug, Clone)]
pub struct Dataset {
    /// The dataset directory.
    pub root: PathBuf,
    /// The manifest.
    pub manifest: Manifest,
    /// IMU increments (empty when the dataset has none).
    pub imu: Vec<ImuSample>,
    /// Encoder samples.
    pub encoders: Vec<EncoderSample>,
    /// Sun observations.
    pub sun: Vec<SunObservation>,
    /// Radio tracking (observables and ephemerides), when the dataset has it.
    pub radio: Option<crate::radio::RadioData>,
}

/// The truth of a synthetic dataset, loaded only for scoring.
#[derive(Debug, Clone)]
pub struct Truth {
    /// `truth/summary.ron`.
    pub summary: Option<TruthSummary>,
    /// True rover poses at every sample.
    pub rover_poses: Vec<RoverPoseTruth>,
    /// True rover pose of each image.
    pub image_poses: Vec<ImagePoseTruth>,
    /// The terrain DEM.
    pub dem: Option<Dem>,
    /// The radio-tracking truth.
    pub radio: Option<crate::radio::RadioTruth>,
    /// The true camera model of each image (empty when the dataset has none).
    pub camera_models: Vec<CameraModelTruth>,
    /// The folder of the true range images, when the dataset has them.
    pub range_dir: Option<PathBuf>,
    /// The fine terrain DEM about each site, by site id (empty when the dataset has none).
    pub site_dems: BTreeMap<u32, Dem>,
    /// The true orthoimage about each site, by site id (empty when the dataset has none).
    pub site_orthos: BTreeMap<u32, SiteOrtho>,
}

impl Truth {
    /// The true camera model of `image`.
    pub fn camera_model(&self, image: &str) -> Option<&CameraModelTruth> {
        self.camera_models.iter().find(|m| m.image == image)
    }

    /// The true range image of `image` (`Ok(None)` when the dataset has no range images).
    pub fn range_image(&self, image: &str) -> Result<Option<RangeImage>> {
        let Some(dir) = &self.range_dir else { return Ok(None) };
        RangeImage::read(&dir.join(format!("{image}.exr"))).map(Some)
    }
}

struct Ctx<'a> {
    root: &'a Path,
    file: &'static str,
}

impl Ctx<'_> {
    /// A georeference's numbers: finite, with a positive ground sample distance.
    fn georeference(&self, record: &str, g: &crate::manifest::Georeference) -> Result<()> {
        for (k, v) in g.map_origin_ocentric_deg_deg_m.iter().enumerate() {
            self.finite(record, &format!("map_origin_ocentric_deg_deg_m[{k}]"), *v)?;
        }
        self.finite(record, "easting_of_first_pixel_m", g.easting_of_first_pixel_m)?;
        self.finite(record, "northing_of_first_pixel_m", g.northing_of_first_pixel_m)?;
        self.positive(record, "gsd_m", g.gsd_m)?;
        self.finite(record, "sigma_m", g.sigma_m)
    }

    fn finite(&self, record: &str, field: &str, value: f64) -> Result<()> {
        if value.is_finite() {
            Ok(())
        } else {
            Err(DatasetError::BadNumber {
                file: self.file.into(),
                record: record.into(),
                field: field.into(),
                value,
                expected: "a finite number",
            })
        }
    }

    fn positive(&self, record: &str, field: &str, value: f64) -> Result<()> {
        self.finite(record, field, value)?;
        if value > 0.0 {
            Ok(())
        } else {
            Err(DatasetError::BadNumber {
                file: self.file.into(),
                record: record.into(),
                field: field.into(),
                value,
                expected: "a positive number",
            })
        }
    }

    fn exists(&self, record: &str, relative: &str) -> Result<PathBuf> {
        let path = self.root.join(relative);
        if relative.is_empty() || !path.is_file() {
            return Err(DatasetError::MissingFile {
                file: self.file.into(),
                record: record.into(),
                missing: relative.into(),
            });
        }
        Ok(path)
    }

    fn pose(&self, record: &str, field: &str, pose: &PoseRecord) -> Result<()> {
        for v in pose.numbers() {
            self.finite(record, field, v)?;
        }
        let norm = pose.quaternion_wxyz.iter().map(|q| q * q).sum::<f64>().sqrt();
        if (norm - 1.0).abs() > 1e-6 {
            return Err(DatasetError::BadNumber {
                file: self.file.into(),
                record: record.into(),
                field: format!("{field}.quaternion_wxyz (norm)"),
                value: norm,
                expected: "a unit quaternion",
            });
        }
        Ok(())
    }

    fn unique(&self, kind: &'static str, ids: impl Iterator<Item = String>) -> Result<HashSet<String>> {
        let mut seen = HashSet::new();
        for id in ids {
            if !seen.insert(id.clone()) {
                return Err(DatasetError::DuplicateId { file: self.file.into(), kind, id });
            }
        }
        Ok(seen)
    }
}

impl Dataset {
    /// Loads and validates the dataset in `root`.
    pub fn load(root: &Path) -> Result<Self> {
        let manifest_path = root.join(MANIFEST_FILE);
        let text = read_text(&manifest_path)?;
        let manifest: Manifest = ron::from_str(&text)
            .map_err(|e| DatasetError::Ron { file: manifest_path.display().to_string(), message: e.to_string() })?;
        validate_manifest(root, &manifest)?;
        let read = |name: &Option<String>| -> Result<Option<(String, String)>> {
            match name {
                Some(rel) => Ok(Some((rel.clone(), read_text(&root.join(rel))?))),
                None => Ok(None),
            }
        };
        let imu = read(&manifest.telemetry.imu)?.map(|(f, t)| imu_from_csv(&t, &f)).transpose()?.unwrap_or_default();
        let encoders = read(&manifest.telemetry.encoders)?
            .map(|(f, t)| encoders_from_csv(&t, &f))
            .transpose()?
            .unwrap_or_default();
        let sun = read(&manifest.telemetry.sun)?.map(|(f, t)| sun_from_csv(&t, &f)).transpose()?.unwrap_or_default();
        let radio = manifest.radio.as_ref().map(|r| crate::radio::load_radio(root, r)).transpose()?;
        Ok(Self { root: root.to_path_buf(), manifest, imu, encoders, sun, radio })
    }

    /// Loads what can be used of the dataset at `root`: like [`Dataset::load`], but a file that
    /// is missing or cannot be read — an image (absent, not a PNG, the wrong size, or one that
    /// does not decode), a telemetry table, the radio files — is left out and named in the
    /// returned problems instead of failing the whole load: an image is dropped with the
    /// references to it (its partner becomes a single image, landmark sightings in it go), a
    /// telemetry table is empty, the radio section absent. The manifest itself must parse and
    /// hold together (ids, times, numbers); its errors still fail the load.
    pub fn load_salvaging(root: &Path) -> Result<(Self, Vec<LoadProblem>)> {
        let manifest_path = root.join(MANIFEST_FILE);
        let text = read_text(&manifest_path)?;
        let mut manifest: Manifest = ron::from_str(&text)
            .map_err(|e| DatasetError::Ron { file: manifest_path.display().to_string(), message: e.to_string() })?;
        let mut problems = Vec::new();
        drop_unreadable_images(root, &mut manifest, &mut problems);
        let cx = Ctx { root, file: MANIFEST_FILE };
        let telemetry = &mut manifest.telemetry;
        for (what, file) in
            [("imu", &mut telemetry.imu), ("encoders", &mut telemetry.encoders), ("sun", &mut telemetry.sun)]
        {
            if let Some(rel) = file.as_ref()
                && let Err(e) = cx.exists(&format!("telemetry.{what}"), rel)
            {
                problems.push(LoadProblem {
                    file: rel.clone(),
                    what: format!("telemetry.{what}"),
                    message: e.to_string(),
                });
                *file = None;
            }
        }
        if let Some(radio) = &manifest.radio {
            let files = [&radio.tracking, &radio.earth_ephemeris, &radio.mars_ephemeris];
            let missing = files
                .into_iter()
                .chain(radio.orbiters.iter().map(|o| &o.ephemeris))
                .find_map(|rel| cx.exists("radio", rel).err().map(|e| (rel.clone(), e)));
            if let Some((rel, e)) = missing {
                problems.push(LoadProblem { file: rel, what: "radio".into(), message: e.to_string() });
                manifest.radio = None;
            }
        }
        validate_manifest(root, &manifest)?;
        let table =
            |what: &str, file: &mut Option<String>, problems: &mut Vec<LoadProblem>| -> Option<(String, String)> {
                let rel = file.clone()?;
                match read_text(&root.join(&rel)) {
                    Ok(text) => Some((rel, text)),
                    Err(e) => {
                        problems.push(LoadProblem { file: rel, what: what.into(), message: e.to_string() });
                        *file = None;
                        None
                    }
                }
            };
        let parsed = |what: &str, r: Result<()>, file: &mut Option<String>, problems: &mut Vec<LoadProblem>| {
            if let Err(e) = r {
                problems.push(LoadProblem {
                    file: file.clone().unwrap_or_default(),
                    what: what.into(),
                    message: e.to_string(),
                });
                *file = None;
            }
        };
        let t = &mut manifest.telemetry;
        let (mut imu, mut encoders, mut sun) = (Vec::new(), Vec::new(), Vec::new());
        if let Some((f, text)) = table("telemetry.imu", &mut t.imu, &mut problems) {
            let r = imu_from_csv(&text, &f).map(|v| imu = v);
            parsed("telemetry.imu", r, &mut t.imu, &mut problems);
        }
        if let Some((f, text)) = table("telemetry.encoders", &mut t.encoders, &mut problems) {
            let r = encoders_from_csv(&text, &f).map(|v| encoders = v);
            parsed("telemetry.encoders", r, &mut t.encoders, &mut problems);
        }
        if let Some((f, text)) = table("telemetry.sun", &mut t.sun, &mut problems) {
            let r = sun_from_csv(&text, &f).map(|v| sun = v);
            parsed("telemetry.sun", r, &mut t.sun, &mut problems);
        }
        let radio = match manifest.radio.as_ref().map(|r| crate::radio::load_radio(root, r)).transpose() {
            Ok(radio) => radio,
            Err(e) => {
                let file = manifest.radio.as_ref().map(|r| r.tracking.clone()).unwrap_or_default();
                problems.push(LoadProblem { file, what: "radio".into(), message: e.to_string() });
                manifest.radio = None;
                None
            }
        };
        Ok((Self { root: root.to_path_buf(), manifest, imu, encoders, sun, radio }, problems))
    }

    /// Whether the dataset carries truth.
    pub fn has_truth(&self) -> bool {
        self.manifest.truth.is_some()
    }

    /// Loads the truth (for scoring only). `Ok(None)` when the dataset has none.
    pub fn load_truth(&self) -> Result<Option<Truth>> {
        let Some(files) = &self.manifest.truth else { return Ok(None) };
        let root = &self.root;
        let summary = match &files.summary {
            Some(rel) => {
                let text = read_text(&root.join(rel))?;
                Some(
                    ron::from_str::<TruthSummary>(&text)
                        .map_err(|e| DatasetError::Ron { file: rel.clone(), message: e.to_string() })?,
                )
            }
            None => None,
        };
        let rover_poses = match &files.rover_poses {
            Some(rel) => rover_truth_from_csv(&read_text(&root.join(rel))?, rel)?,
            None => Vec::new(),
        };
        let image_poses = match &files.image_poses {
            Some(rel) => image_truth_from_csv(&read_text(&root.join(rel))?, rel)?,
            None => Vec::new(),
        };
        let dem = files.dem.as_ref().map(|rel| Dem::read(&root.join(rel))).transpose()?;
        let radio = match &files.radio {
            Some(rel) => Some(
                ron::from_str::<crate::radio::RadioTruth>(&read_text(&root.join(rel))?)
                    .map_err(|e| DatasetError::Ron { file: rel.clone(), message: e.to_string() })?,
            ),
            None => None,
        };
        let camera_models = match &files.camera_models {
            Some(rel) => ron::from_str::<Vec<CameraModelTruth>>(&read_text(&root.join(rel))?)
                .map_err(|e| DatasetError::Ron { file: rel.clone(), message: e.to_string() })?,
            None => Vec::new(),
        };
        let range_dir = files.range_images.as_ref().map(|rel| root.join(rel));
        let site_dems = match &files.site_dems {
            Some(rel) => read_per_site(&root.join(rel), "f32", "site DEM", Dem::read)?,
            None => BTreeMap::new(),
        };
        let site_orthos = match &files.site_orthos {
            Some(rel) => read_per_site(&root.join(rel), "png", "site ortho", SiteOrtho::read)?,
            None => BTreeMap::new(),
        };
        Ok(Some(Truth {
            summary,
            rover_poses,
            image_poses,
            dem,
            radio,
            camera_models,
            range_dir,
            site_dems,
            site_orthos,
        }))
    }

    /// The absolute path of a file named in the manifest.
    pub fn path(&self, relative: &str) -> PathBuf {
        self.root.join(relative)
    }
}

/// A file of the dataset that [`Dataset::load_salvaging`] left out, and why.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct LoadProblem {
    /// The file, relative to the dataset root.
    pub file: String,
    /// What it was (`image "nav_s00_00001_l"`, `telemetry.sun`, `radio`).
    pub what: String,
    /// Why it could not be used.
    pub message: String,
}

/// Drops from `m` every image whose file is missing, not the size of its camera, or does not
/// decode, with the references to it; each is named in `problems`.
fn drop_unreadable_images(root: &Path, m: &mut Manifest, problems: &mut Vec<LoadProblem>) {
    let cx = Ctx { root, file: MANIFEST_FILE };
    let sizes: HashMap<String, [usize; 2]> = m.cameras.iter().map(|c| (c.id.clone(), [c.width, c.height])).collect();
    let mut dropped = HashSet::new();
    for img in &m.images {
        let record = format!("image {:?}", img.id);
        let check = || -> std::result::Result<(), String> {
            let path = cx.exists(&record, &img.file).map_err(|e| e.to_string())?;
            let h = png_header(&path).map_err(|e| e.to_string())?;
            if let Some(&[w, hgt]) = sizes.get(&img.camera)
                && (h.width != w || h.height != hgt)
            {
                return Err(format!("{}×{} pixels, its camera {:?} has {w}×{hgt}", h.width, h.height, img.camera));
            }
            camera::image::read_png(&path).map(|_| ()).map_err(|e| format!("does not decode: {e}"))
        };
        if let Err(message) = check() {
            problems.push(LoadProblem { file: img.file.clone(), what: record, message });
            dropped.insert(img.id.clone());
        }
    }
    if dropped.is_empty() {
        return;
    }
    m.images.retain(|i| !dropped.contains(&i.id));
    for img in &mut m.images {
        if img.stereo_partner.as_ref().is_some_and(|p| dropped.contains(p)) {
            img.stereo_partner = None;
        }
    }
    for l in &mut m.landmarks {
        l.surface.retain(|s| !dropped.contains(&s.image));
    }
}

/// Checks everything in the manifest against itself and the files on disk.
pub fn validate_manifest(root: &Path, m: &Manifest) -> Result<()> {
    let cx = Ctx { root, file: MANIFEST_FILE };
    if m.format_version != FORMAT_VERSION {
        return Err(DatasetError::Version {
            file: MANIFEST_FILE.into(),
            found: m.format_version,
            supported: FORMAT_VERSION,
        });
    }
    let ls = &m.landing_site;
    for (k, v) in ls.lander_ocentric_deg_deg_m.iter().enumerate() {
        cx.finite("landing_site", &format!("lander_ocentric_deg_deg_m[{k}]"), *v)?;
    }
    mars_frames::shape::Planetocentric::from_degrees(
        ls.lander_ocentric_deg_deg_m[0],
        ls.lander_ocentric_deg_deg_m[1],
        ls.lander_ocentric_deg_deg_m[2],
    )
    .map_err(|e| DatasetError::Invalid {
        file: MANIFEST_FILE.into(),
        record: "landing_site".into(),
        message: e.to_string(),
    })?;
    mars_frames::rotation::RotationModel::by_name(&ls.rotation_model).map_err(|e| DatasetError::Invalid {
        file: MANIFEST_FILE.into(),
        record: "landing_site".into(),
        message: e.to_string(),
    })?;

    // Cameras.
    cx.unique("camera", m.cameras.iter().map(|c| c.id.clone()))?;
    let cameras: HashMap<&str, &crate::manifest::CameraRecord> = m.cameras.iter().map(|c| (c.id.as_str(), c)).collect();
    for c in &m.cameras {
        let record = format!("camera {:?}", c.id);
        if c.width == 0 || c.height == 0 || c.bits == 0 || c.bits > 16 {
            return Err(DatasetError::Invalid {
                file: MANIFEST_FILE.into(),
                record,
                message: format!("size {}×{} and bits {} must be positive (bits ≤ 16)", c.width, c.height, c.bits),
            });
        }
    }

    // Sites: unique, parents defined, no loops.
    let site_ids = cx.unique("site", m.sites.iter().map(|s| s.id.to_string()))?;
    for s in &m.sites {
        let record = format!("site {}", s.id);
        if let Some(p) = s.parent
            && !site_ids.contains(&p.to_string())
        {
            return Err(DatasetError::UnknownId {
                file: MANIFEST_FILE.into(),
                record,
                kind: "site",
                id: p.to_string(),
            });
        }
        if let Some(pose) = &s.telemetry_pose {
            cx.pose(&record, "telemetry_pose", pose)?;
        }
    }
    let parents: HashMap<u32, Option<u32>> = m.sites.iter().map(|s| (s.id, s.parent)).collect();
    for s in &m.sites {
        let mut current = s.parent;
        for _ in 0..=m.sites.len() {
            match current {
                Some(p) => current = parents.get(&p).copied().flatten(),
                None => break,
            }
        }
        if current.is_some() {
            return Err(DatasetError::Invalid {
                file: MANIFEST_FILE.into(),
                record: format!("site {}", s.id),
                message: "its chain of parents loops".into(),
            });
        }
    }

    // Drives.
    let mut previous_end: Option<f64> = None;
    let mut drive_keys = HashSet::new();
    for d in &m.drives {
        let record = format!("drive {} of site {}", d.id, d.site);
        if !drive_keys.insert((d.site, d.id)) {
            return Err(DatasetError::DuplicateId { file: MANIFEST_FILE.into(), kind: "drive", id: record });
        }
        if !site_ids.contains(&d.site.to_string()) {
            return Err(DatasetError::UnknownId {
                file: MANIFEST_FILE.into(),
                record,
                kind: "site",
                id: d.site.to_string(),
            });
        }
        cx.finite(&record, "start_tdb_s", d.start_tdb_s)?;
        cx.finite(&record, "end_tdb_s", d.end_tdb_s)?;
        cx.finite(&record, "commanded_length_m", d.commanded_length_m)?;
        if d.end_tdb_s <= d.start_tdb_s {
            return Err(DatasetError::TimeNotIncreasing {
                file: MANIFEST_FILE.into(),
                record: format!("{record} (end)"),
                time_s: d.end_tdb_s,
                previous_s: d.start_tdb_s,
            });
        }
        if let Some(p) = previous_end
            && d.start_tdb_s < p
        {
            return Err(DatasetError::TimeNotIncreasing {
                file: MANIFEST_FILE.into(),
                record,
                time_s: d.start_tdb_s,
                previous_s: p,
            });
        }
        previous_end = Some(d.end_tdb_s);
    }

    // Images.
    let image_ids = cx.unique("image", m.images.iter().map(|i| i.id.clone()))?;
    let images: HashMap<&str, &crate::manifest::ImageRecord> = m.images.iter().map(|i| (i.id.as_str(), i)).collect();
    let mut previous_time: Option<f64> = None;
    for img in &m.images {
        let record = format!("image {:?}", img.id);
        let Some(cam) = cameras.get(img.camera.as_str()) else {
            return Err(DatasetError::UnknownId {
                file: MANIFEST_FILE.into(),
                record,
                kind: "camera",
                id: img.camera.clone(),
            });
        };
        cx.finite(&record, "tdb_s", img.tdb_s)?;
        if let Some(p) = previous_time
            && img.tdb_s < p
        {
            return Err(DatasetError::TimeNotIncreasing {
                file: MANIFEST_FILE.into(),
                record,
                time_s: img.tdb_s,
                previous_s: p,
            });
        }
        previous_time = Some(img.tdb_s);
        if !site_ids.contains(&img.site.to_string()) {
            return Err(DatasetError::UnknownId {
                file: MANIFEST_FILE.into(),
                record,
                kind: "site",
                id: img.site.to_string(),
            });
        }
        img.model_rover.validate().map_err(|source| DatasetError::Camera {
            file: MANIFEST_FILE.into(),
            record: record.clone(),
            source,
        })?;
        if let Some(pose) = &img.telemetry_pose {
            cx.pose(&record, "telemetry_pose", pose)?;
        }
        if let Some([az, el]) = img.mast_az_el_deg {
            cx.finite(&record, "mast_az_el_deg[0]", az)?;
            cx.finite(&record, "mast_az_el_deg[1]", el)?;
        }
        if let Some(partner) = &img.stereo_partner {
            let Some(other) = images.get(partner.as_str()) else {
                return Err(DatasetError::UnknownId {
                    file: MANIFEST_FILE.into(),
                    record,
                    kind: "image",
                    id: partner.clone(),
                });
            };
            if other.stereo_partner.as_deref() != Some(img.id.as_str()) || other.tdb_s != img.tdb_s {
                return Err(DatasetError::Invalid {
                    file: MANIFEST_FILE.into(),
                    record,
                    message: format!("stereo partner {partner:?} does not name it back at the same time"),
                });
            }
        }
        let path = cx.exists(&record, &img.file)?;
        let h = png_header(&path)?;
        if h.width != cam.width || h.height != cam.height {
            return Err(DatasetError::SizeMismatch {
                file: MANIFEST_FILE.into(),
                image: format!("image {:?} ({})", img.id, img.file),
                camera: cam.id.clone(),
                expected: [cam.width, cam.height],
                found: [h.width, h.height],
            });
        }
    }

    // Telemetry files.
    for (name, file) in [("imu", &m.telemetry.imu), ("encoders", &m.telemetry.encoders), ("sun", &m.telemetry.sun)] {
        if let Some(rel) = file {
            cx.exists(&format!("telemetry.{name}"), rel)?;
        }
    }
    if let Some(radio) = &m.radio {
        crate::radio::validate_section(MANIFEST_FILE, radio)?;
        let files = [&radio.tracking, &radio.earth_ephemeris, &radio.mars_ephemeris];
        for rel in files.into_iter().chain(radio.orbiters.iter().map(|o| &o.ephemeris)) {
            cx.exists("radio", rel)?;
        }
    }
    if let Some(r) = &m.rover {
        cx.positive("rover", "wheel_radius_m", r.wheel_radius_m)?;
        cx.positive("rover", "encoder_counts_per_rev", r.encoder_counts_per_rev)?;
        cx.positive("rover", "imu_interval_s", r.imu_interval_s)?;
        for (k, w) in r.wheel_positions_rover_m.iter().enumerate() {
            for v in w {
                cx.finite("rover", &format!("wheel_positions_rover_m[{k}]"), *v)?;
            }
        }
    }

    // Orbital images and landmarks.
    let orbital_ids = cx.unique("orbital image", m.orbital_images.iter().map(|o| o.id.clone()))?;
    for o in &m.orbital_images {
        let record = format!("orbital image {:?}", o.id);
        cx.georeference(&record, &o.georeference)?;
        let path = cx.exists(&record, &o.file)?;
        let h = png_header(&path)?;
        if h.width != o.width || h.height != o.height {
            return Err(DatasetError::SizeMismatch {
                file: MANIFEST_FILE.into(),
                image: format!("orbital image {:?} ({})", o.id, o.file),
                camera: "orbital".into(),
                expected: [o.width, o.height],
                found: [h.width, h.height],
            });
        }
    }
    cx.unique("orbital DTM", m.orbital_dtms.iter().map(|o| o.id.clone()))?;
    for o in &m.orbital_dtms {
        let record = format!("orbital DTM {:?}", o.id);
        cx.georeference(&record, &o.georeference)?;
        cx.positive(&record, "vertical_sigma_m", o.vertical_sigma_m)?;
        cx.positive(&record, "datum_sigma_m", o.datum_sigma_m)?;
        if let Some(e) = &o.errors {
            cx.finite(&record, "errors.ripple_sigma_m", e.ripple_sigma_m)?;
            cx.positive(&record, "errors.ripple_wavelength_m", e.ripple_wavelength_m)?;
            cx.finite(&record, "errors.track_azimuth_deg", e.track_azimuth_deg)?;
            cx.finite(&record, "errors.tilt_sigma_mrad", e.tilt_sigma_mrad)?;
            for (field, v) in
                [("errors.ripple_sigma_m", e.ripple_sigma_m), ("errors.tilt_sigma_mrad", e.tilt_sigma_mrad)]
            {
                if v < 0.0 {
                    return Err(DatasetError::BadNumber {
                        file: MANIFEST_FILE.into(),
                        record,
                        field: field.into(),
                        value: v,
                        expected: "a σ of zero or more",
                    });
                }
            }
        }
        if let Some(ortho) = &o.orthoimage
            && !orbital_ids.contains(ortho)
        {
            return Err(DatasetError::UnknownId {
                file: MANIFEST_FILE.into(),
                record,
                kind: "orbital image",
                id: ortho.clone(),
            });
        }
        cx.exists(&record, &o.file)?;
    }
    cx.unique("landmark", m.landmarks.iter().map(|l| l.id.clone()))?;
    for l in &m.landmarks {
        let record = format!("landmark {:?}", l.id);
        if !orbital_ids.contains(&l.orbital_image) {
            return Err(DatasetError::UnknownId {
                file: MANIFEST_FILE.into(),
                record,
                kind: "orbital image",
                id: l.orbital_image.clone(),
            });
        }
        for v in l.orbital_pixel.iter().chain(&l.map_en_m).chain(l.elevation_m.iter()) {
            cx.finite(&record, "coordinates", *v)?;
        }
        for s in &l.surface {
            if !image_ids.contains(&s.image) {
                return Err(DatasetError::UnknownId {
                    file: MANIFEST_FILE.into(),
                    record,
                    kind: "image",
                    id: s.image.clone(),
                });
            }
            cx.finite(&record, "surface pixel", s.pixel[0])?;
            cx.finite(&record, "surface pixel", s.pixel[1])?;
        }
    }

    // Truth files.
    if let Some(t) = &m.truth {
        for (name, file) in [
            ("rover_poses", &t.rover_poses),
            ("image_poses", &t.image_poses),
            ("summary", &t.summary),
            ("dem", &t.dem),
            ("camera_models", &t.camera_models),
        ] {
            if let Some(rel) = file {
                cx.exists(&format!("truth.{name}"), rel)?;
            }
        }
        for (name, dir) in
            [("range_images", &t.range_images), ("site_dems", &t.site_dems), ("site_orthos", &t.site_orthos)]
        {
            if let Some(rel) = dir
                && !cx.root.join(rel).is_dir()
            {
                return Err(DatasetError::MissingFile {
                    file: cx.file.into(),
                    record: format!("truth.{name}"),
                    missing: rel.clone(),
                });
            }
        }
    }
    Ok(())
}

/// The name of site `id`'s fine DEM in [`crate::manifest::TruthFiles::site_dems`].
pub fn site_dem_file(id: u32) -> String {
    format!("site_{id}.f32")
}

/// The name of site `id`'s true orthoimage in [`crate::manifest::TruthFiles::site_orthos`].
pub fn site_ortho_file(id: u32) -> String {
    format!("site_{id}.png")
}

/// Every `site_ID.EXT` in `dir`, read by `read`, by id.
fn read_per_site<T>(dir: &Path, ext: &str, what: &str, read: impl Fn(&Path) -> Result<T>) -> Result<BTreeMap<u32, T>> {
    let entries = std::fs::read_dir(dir).map_err(|source| DatasetError::Io { path: dir.to_path_buf(), source })?;
    let mut out = BTreeMap::new();
    let suffix = format!(".{ext}");
    for entry in entries {
        let path = entry.map_err(|source| DatasetError::Io { path: dir.to_path_buf(), source })?.path();
        let Some(name) = path.file_name().and_then(|n| n.to_str()) else { continue };
        let Some(id) = name.strip_prefix("site_").and_then(|n| n.strip_suffix(suffix.as_str())) else { continue };
        let id: u32 = id.parse().map_err(|_| DatasetError::Invalid {
            file: path.display().to_string(),
            record: what.into(),
            message: format!("{name:?} is not site_ID{suffix} with a numeric site id"),
        })?;
        out.insert(id, read(&path)?);
    }
    Ok(out)
}
