//! The whole simulation: a scenario in, a dataset with its truth out.
//!
//! 1. Generate the world and place the lander (S frame) on Mars.
//! 2. Plan the mission: a Navcam panorama at every site, forward- and backward-looking Navcam pairs
//!    linking sites more than `link_min_distance_m` apart, the drives (with the rover simulator:
//!    slip, IMU, encoders, sun sightings) and front-Hazcam pairs along them.
//! 3. Render every image through its camera's true model and the true rover pose; the dataset
//!    receives the model as the rover would know it (mast pointing error included).
//! 4. Render the orbital image, pick the landmarks, write the truth and the manifest.
//!
//! Architecture invariant: nothing here knows of any estimator.

use std::collections::BTreeMap;
use std::path::Path;
use std::time::Instant;

use camera::mer::{Eye, MastHead, MerCamera, MerCameraSpec};
use camera::{CameraError, CameraModel, ImageSize};
use dataset::manifest::{
    CameraRecord, DriveRecord as DriveEntry, Eye as DsEye, FORMAT_VERSION, Georeference, ImagePurpose, ImageRecord,
    Instrument, LandingSite, Landmark as DsLandmark, LandmarkSighting, Manifest, OrbitalImage, RoverConstants,
    SiteRecord, TelemetryFiles, TruthFiles,
};
use dataset::telemetry::{self as tel, ImagePoseTruth, RoverPoseTruth};
use dataset::truth::{
    CameraModelTruth, Dem, HaltTruth, LandmarkTruth, RockTruth, SiteOrtho, SiteTruth, SlipStat, TruthSummary,
};
use dataset::{DatasetError, DatasetWriter, PoseRecord};
use mars_frames::Epoch;
use mars_frames::local::LocalFrame;
use mars_frames::solar::{MarsSolarTime, sun_at};
use nalgebra::{Isometry3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use thiserror::Error;

use crate::Soil;
use crate::orbital::{gaussian2, render_orthoimage, render_orthoimage_about};
use crate::render::{Exposure, Illumination, RenderSettings, expose, range_image, render};
use crate::rover::{DriveCommand, DrivePlan, RoverError, RoverSim, TruthSample};
use crate::scenario::{Scenario, ScenarioError, VoImagingConfig, derive_seed, seeds};
use crate::scene_cache::CachedScene;
use crate::world::{LandmarkKind, World, WorldError};

mod slopes;

/// Seconds in a mean Mars solar day (Allison & McEwen 2000).
pub const SOL_S: f64 = 88_775.244_147;
/// Dust optical depth of the simulated atmosphere (Gusev, early 2004: ~0.9 in visible; a clearer 0.6 here).
pub const DUST_OPTICAL_DEPTH: f64 = 0.6;

/// What can go wrong while simulating.
#[derive(Debug, Error)]
pub enum SimError {
    /// The scenario.
    #[error(transparent)]
    Scenario(#[from] ScenarioError),
    /// The world.
    #[error(transparent)]
    World(#[from] WorldError),
    /// The rover.
    #[error(transparent)]
    Rover(#[from] RoverError),
    /// A camera model.
    #[error(transparent)]
    Camera(#[from] CameraError),
    /// Writing the dataset.
    #[error(transparent)]
    Dataset(#[from] DatasetError),
    /// Time and frames.
    #[error(transparent)]
    Frames(#[from] mars_frames::FramesError),
}

/// Progress of a simulation, for a progress bar.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Progress {
    /// What is being done.
    pub stage: &'static str,
    /// Units done.
    pub done: usize,
    /// Units in all.
    pub total: usize,
}

/// What a simulation produced.
#[derive(Debug, Clone, PartialEq)]
pub struct SimSummary {
    /// Images rendered, per camera id.
    pub images_per_camera: BTreeMap<String, usize>,
    /// Sites (panoramas).
    pub sites: usize,
    /// Path length of the traverse, metres.
    pub traverse_length_m: f64,
    /// Slip by soil, from truth.
    pub slip: Vec<SlipStat>,
    /// Wall time per stage, seconds.
    pub timings_s: BTreeMap<String, f64>,
    /// Mean render time of one image, per camera id, seconds.
    pub render_s_per_image: BTreeMap<String, f64>,
    /// Largest wheel–ground gap of the solved suspension over the traverse, metres.
    pub wheel_contact_max_gap_m: f64,
    /// Fraction of samples with a wheel more than 1 cm from the ground.
    pub wheel_contact_gap_over_1cm_fraction: f64,
    /// Drives the rover's fault protection stopped before their plan was done.
    pub halted_drives: usize,
    /// Each halted drive: when, where and why.
    pub halts: Vec<HaltTruth>,
}

/// The cameras the simulator flies, with their dataset ids.
struct Cameras {
    navcam: MerCameraSpec,
    hazcam: MerCameraSpec,
    pancam: MerCameraSpec,
    mast: MastHead,
    /// The cameras as their calibration knows them (the recorded models).
    recorded: RecordedCameras,
}

/// One stereo camera as its calibration knows it: each eye's specification (focal length,
/// principal point and baseline in error) and the right eye's rotation error about its centre.
#[derive(Debug, Clone)]
struct CalibratedPair {
    eyes: [MerCameraSpec; 2],
    right_rotation: nalgebra::UnitQuaternion<f64>,
}

impl CalibratedPair {
    /// The pair with the calibration error `config` drawn from `rng`, from the full-size
    /// specification `full`, read out at `n × n` pixels.
    fn draw(
        full: &MerCameraSpec,
        n: usize,
        config: Option<&crate::scenario::CalibrationErrorConfig>,
        rng: &mut ChaCha8Rng,
    ) -> Result<Self, SimError> {
        let mut normal = || -> f64 { rng.sample(StandardNormal) };
        let Some(c) = config else {
            let spec = full.resized(n, n)?;
            return Ok(Self { eyes: [spec.clone(), spec], right_rotation: nalgebra::UnitQuaternion::identity() });
        };
        let baseline_error_m = normal() * c.baseline_sigma_mm * 1e-3;
        let mut eye = || -> Result<MerCameraSpec, SimError> {
            let mut e = full.clone();
            e.principal_distance_m *= 1.0 + normal() * c.focal_sigma_ppm * 1e-6;
            e.principal_point_px[0] += normal() * c.principal_point_sigma_px;
            e.principal_point_px[1] += normal() * c.principal_point_sigma_px;
            e.stereo_baseline_m += baseline_error_m;
            Ok(e.resized(n, n)?)
        };
        let eyes = [eye()?, eye()?];
        let s = c.stereo_rotation_sigma_mrad * 1e-3;
        let axis = Vector3::new(normal() * s, normal() * s, normal() * s);
        Ok(Self { eyes, right_rotation: nalgebra::UnitQuaternion::from_scaled_axis(axis) })
    }

    /// `model`, the model of `eye` built from this pair's specification, with the right eye's
    /// rotation error applied about its centre. The error is the camera bar's: it is drawn in the
    /// bar's axes, and `bar` turns them into the model's frame (the mast head's attitude for a
    /// mast camera, so that the error turns with the head as a real calibration's does; the
    /// identity for a body-fixed camera, whose bar is the rover's frame).
    fn finish(&self, eye: Eye, model: CameraModel, bar: &nalgebra::UnitQuaternion<f64>) -> CameraModel {
        if eye == Eye::Left {
            return model;
        }
        let c = model.centre();
        let error = bar * self.right_rotation * bar.inverse();
        let about_centre = Isometry3::from_parts(nalgebra::Translation3::from(c), error)
            * Isometry3::from_parts(nalgebra::Translation3::from(-c), nalgebra::UnitQuaternion::identity());
        model.transformed(&about_centre)
    }
}

/// Every camera as its calibration knows it.
#[derive(Debug, Clone)]
struct RecordedCameras {
    navcam: CalibratedPair,
    hazcam: CalibratedPair,
    pancam: CalibratedPair,
}

const NAVCAM_L: &str = "navcam_left";
const NAVCAM_R: &str = "navcam_right";
const HAZCAM_L: &str = "front_hazcam_left";
const HAZCAM_R: &str = "front_hazcam_right";
const PANCAM_L: &str = "pancam_left";
const PANCAM_R: &str = "pancam_right";

/// One image to render.
#[derive(Debug, Clone)]
struct ImageJob {
    id: String,
    camera: &'static str,
    true_model_rover: CameraModel,
    recorded_model_rover: CameraModel,
    t_s_rover: Isometry3<f64>,
    tdb_s: f64,
    sol: u32,
    site: u32,
    drive: u32,
    purpose: ImagePurpose,
    partner: String,
    mast_az_el_deg: Option<[f64; 2]>,
    /// Side of the (square) image, pixels.
    size_px: usize,
}

/// State while the mission is planned.
struct Mission<'a> {
    scenario: &'a Scenario,
    cameras: Cameras,
    jobs: Vec<ImageJob>,
    pointing_rng: ChaCha8Rng,
    size: usize,
    /// Side of the front-Hazcam images, pixels.
    hazcam_size: usize,
}

impl Mission<'_> {
    /// Adds a mast stereo pair at rover-relative azimuth/elevation.
    #[allow(clippy::too_many_arguments)]
    fn mast_pair(
        &mut self,
        pancam: bool,
        az_rad: f64,
        el_rad: f64,
        pose: &Isometry3<f64>,
        tdb_s: f64,
        sol: u32,
        site: u32,
        drive: u32,
        purpose: ImagePurpose,
    ) -> Result<(), SimError> {
        let sigma = self.scenario.noise.camera.pointing_sigma_mrad * 1e-3;
        let daz: f64 = self.pointing_rng.sample::<f64, _>(StandardNormal) * sigma;
        let del: f64 = self.pointing_rng.sample::<f64, _>(StandardNormal) * sigma;
        let (spec, calibrated, ids, prefix) = if pancam {
            (&self.cameras.pancam, &self.cameras.recorded.pancam, [PANCAM_L, PANCAM_R], "pan")
        } else {
            (&self.cameras.navcam, &self.cameras.recorded.navcam, [NAVCAM_L, NAVCAM_R], "nav")
        };
        let n = self.jobs.len();
        let base = format!("{prefix}_s{site:02}_{n:05}");
        let head = self.cameras.mast.t_rover_head(az_rad + daz, el_rad + del)?.rotation;
        for (k, eye) in [Eye::Left, Eye::Right].into_iter().enumerate() {
            let true_model = self.cameras.mast.model_for(spec, eye, az_rad, el_rad)?;
            let recorded = calibrated.finish(
                eye,
                self.cameras.mast.model_for(&calibrated.eyes[k], eye, az_rad + daz, el_rad + del)?,
                &head,
            );
            let side = if k == 0 { "l" } else { "r" };
            let other = if k == 0 { "r" } else { "l" };
            self.jobs.push(ImageJob {
                id: format!("{base}_{side}"),
                camera: ids[k],
                true_model_rover: true_model,
                recorded_model_rover: recorded,
                t_s_rover: *pose,
                tdb_s,
                sol,
                site,
                drive,
                purpose,
                partner: format!("{base}_{other}"),
                mast_az_el_deg: Some([(az_rad + daz).to_degrees(), (el_rad + del).to_degrees()]),
                size_px: self.size,
            });
        }
        Ok(())
    }

    /// Adds a front-Hazcam pair.
    fn hazcam_pair(
        &mut self,
        pose: &Isometry3<f64>,
        tdb_s: f64,
        sol: u32,
        site: u32,
        drive: u32,
    ) -> Result<(), SimError> {
        let n = self.jobs.len();
        let base = format!("fhaz_s{site:02}_{n:05}");
        for (k, eye) in [Eye::Left, Eye::Right].into_iter().enumerate() {
            let model = self.cameras.hazcam.body_model(eye)?;
            let calibrated = &self.cameras.recorded.hazcam;
            let recorded =
                calibrated.finish(eye, calibrated.eyes[k].body_model(eye)?, &nalgebra::UnitQuaternion::identity());
            let (side, other) = if k == 0 { ("l", "r") } else { ("r", "l") };
            self.jobs.push(ImageJob {
                id: format!("{base}_{side}"),
                camera: [HAZCAM_L, HAZCAM_R][k],
                true_model_rover: model,
                recorded_model_rover: recorded,
                t_s_rover: *pose,
                tdb_s,
                sol,
                site,
                drive,
                purpose: ImagePurpose::VisualOdometry,
                partner: format!("{base}_{other}"),
                mast_az_el_deg: None,
                size_px: self.hazcam_size,
            });
        }
        Ok(())
    }

    /// A full (or partial) panorama at the current pose; returns the time after it.
    fn panorama(&mut self, pose: &Isometry3<f64>, mut tdb_s: f64, sol: u32, site: u32) -> Result<f64, SimError> {
        let im = &self.scenario.scene.imaging;
        let mut navcam_plan = im.navcam_panorama.clone();
        if site == 0 {
            navcam_plan.elevations_deg.extend(im.landing_extra_tiers_deg.iter().copied());
        }
        let mut plans = vec![(false, navcam_plan, self.cameras.navcam.clone())];
        if let Some(p) = &im.pancam_panorama {
            plans.push((true, p.clone(), self.cameras.pancam.clone()));
        }
        let seconds_per_pair = im.seconds_per_pair;
        for (pancam, plan, spec) in plans {
            let size = ImageSize::new(spec.width, spec.height);
            let fov = spec.model_at(&Isometry3::identity())?.field_of_view(size)?.horizontal_rad;
            let step = fov * (1.0 - plan.overlap_fraction);
            let span = plan.azimuth_span_deg.to_radians();
            let count = ((span / step).ceil() as usize).max(1);
            let actual_step = if (plan.azimuth_span_deg - 360.0).abs() < 1e-9 { span / count as f64 } else { step };
            for el_deg in &plan.elevations_deg {
                for k in 0..count {
                    let az = k as f64 * actual_step;
                    self.mast_pair(pancam, az, el_deg.to_radians(), pose, tdb_s, sol, site, 0, ImagePurpose::Panorama)?;
                    tdb_s += seconds_per_pair;
                }
            }
        }
        Ok(tdb_s)
    }
}

fn epoch(tdb_s: f64) -> Epoch {
    Epoch::from_tdb_seconds(tdb_s)
}

fn heading_of(pose: &Isometry3<f64>) -> f64 {
    let x = pose.rotation * Vector3::x();
    x.y.atan2(x.x)
}

/// Rocks taller than this are hazards the rover is steered around (a MER wheel is 25 cm across and
/// is specified to cross obstacles of a wheel diameter), metres.
pub const HAZARD_ROCK_HEIGHT_M: f64 = 0.2;
/// Lateral clearance kept between the rover's centreline and a hazard's edge, metres (half the
/// wheel track, half a wheel width and a margin for slip).
pub const HAZARD_CLEARANCE_M: f64 = 0.8;

/// A hazard: a rock too tall to drive over (north, east, radius), metres.
#[derive(Debug, Clone, Copy)]
struct Hazard {
    north_m: f64,
    east_m: f64,
    radius_m: f64,
}

/// The world's rocks taller than [`HAZARD_ROCK_HEIGHT_M`], as hazards.
fn hazards_of(world: &World) -> Vec<Hazard> {
    world
        .rocks()
        .iter()
        .filter(|r| r.height_m > HAZARD_ROCK_HEIGHT_M)
        .map(|r| Hazard { north_m: r.center.x, east_m: r.center.y, radius_m: 0.5 * r.diameter_m })
        .collect()
}

/// How far the operators back the rover away from where its last drive was halted, metres.
const BACK_AWAY_M: f64 = 1.0;

/// Cell of the planning grid, metres.
const ROUTE_CELL_M: f64 = 0.25;
/// Margin of the planning grid around the segment, metres.
const ROUTE_MARGIN_M: f64 = 15.0;

/// The planning grid over a leg: cells within a hazard's radius plus the clearance are blocked.
struct RouteGrid {
    n0: f64,
    e0: f64,
    rows: usize,
    cols: usize,
    blocked: Vec<bool>,
}

impl RouteGrid {
    /// The grid over `from` and `to` with a margin; `None` when it would be too large.
    fn new(from: (f64, f64), to: (f64, f64), hazards: &[Hazard]) -> Option<Self> {
        let n0 = from.0.min(to.0) - ROUTE_MARGIN_M;
        let e0 = from.1.min(to.1) - ROUTE_MARGIN_M;
        let rows = ((from.0.max(to.0) + ROUTE_MARGIN_M - n0) / ROUTE_CELL_M).ceil() as usize + 1;
        let cols = ((from.1.max(to.1) + ROUTE_MARGIN_M - e0) / ROUTE_CELL_M).ceil() as usize + 1;
        if rows * cols > 4_000_000 {
            return None;
        }
        let mut grid = Self { n0, e0, rows, cols, blocked: vec![false; rows * cols] };
        for h in hazards {
            let reach = h.radius_m + HAZARD_CLEARANCE_M;
            if h.north_m < n0 - reach
                || h.east_m < e0 - reach
                || h.north_m > n0 + rows as f64 * ROUTE_CELL_M + reach
                || h.east_m > e0 + cols as f64 * ROUTE_CELL_M + reach
            {
                continue;
            }
            let (ci, cj) =
                (((h.north_m - n0) / ROUTE_CELL_M).round() as i64, ((h.east_m - e0) / ROUTE_CELL_M).round() as i64);
            let k = (reach / ROUTE_CELL_M).ceil() as i64;
            for i in (ci - k).max(0)..=(ci + k).min(rows as i64 - 1) {
                for j in (cj - k).max(0)..=(cj + k).min(cols as i64 - 1) {
                    let c = grid.centre((i as usize, j as usize));
                    if (c.0 - h.north_m).hypot(c.1 - h.east_m) < reach {
                        grid.blocked[i as usize * cols + j as usize] = true;
                    }
                }
            }
        }
        Some(grid)
    }

    fn centre(&self, (i, j): (usize, usize)) -> (f64, f64) {
        (self.n0 + i as f64 * ROUTE_CELL_M, self.e0 + j as f64 * ROUTE_CELL_M)
    }

    /// `to`, or where it lies on a hazard the nearest free cell, as an operator would pick the end
    /// of a drive beside the rock rather than on it.
    fn off_hazard(&self, to: (f64, f64)) -> (f64, f64) {
        let (rows, cols) = (self.rows, self.cols);
        let gi = (((to.0 - self.n0) / ROUTE_CELL_M).round() as usize).min(rows - 1);
        let gj = (((to.1 - self.e0) / ROUTE_CELL_M).round() as usize).min(cols - 1);
        if !self.blocked[gi * cols + gj] {
            return to;
        }
        let k = (ROUTE_MARGIN_M / ROUTE_CELL_M) as usize;
        let mut nearest: Option<(f64, (usize, usize))> = None;
        for i in gi.saturating_sub(k)..=(gi + k).min(rows - 1) {
            for j in gj.saturating_sub(k)..=(gj + k).min(cols - 1) {
                if !self.blocked[i * cols + j] {
                    let c = self.centre((i, j));
                    let d = (c.0 - to.0).hypot(c.1 - to.1);
                    if nearest.is_none_or(|(b, _)| d < b) {
                        nearest = Some((d, (i, j)));
                    }
                }
            }
        }
        nearest.map_or(to, |(_, cell)| self.centre(cell))
    }
}

/// The waypoints from `from` to `to` that keep the rover's corridor clear of hazards, as the
/// operators (or MER's onboard hazard avoidance) would route it: A* on a grid of the hazards
/// grown by the rover's half-width, then the path pulled taut (a waypoint only where the straight
/// line would touch a hazard). Without a way through, the straight line.
fn route(from: (f64, f64), to: (f64, f64), hazards: &[Hazard]) -> Vec<(f64, f64)> {
    let Some(grid) = RouteGrid::new(from, to, hazards) else { return vec![to] };
    let to = grid.off_hazard(to);
    let RouteGrid { n0, e0, rows, cols, mut blocked } = grid;
    let cell_of =
        |p: (f64, f64)| (((p.0 - n0) / ROUTE_CELL_M).round() as usize, ((p.1 - e0) / ROUTE_CELL_M).round() as usize);
    let centre_of = |(i, j): (usize, usize)| (n0 + i as f64 * ROUTE_CELL_M, e0 + j as f64 * ROUTE_CELL_M);
    // The rover stands where it stands, and a goal with no free cell near it is driven to as
    // told: free both ends.
    for p in [from, to] {
        let (ci, cj) = cell_of(p);
        for i in ci.saturating_sub(2)..=(ci + 2).min(rows - 1) {
            for j in cj.saturating_sub(2)..=(cj + 2).min(cols - 1) {
                blocked[i * cols + j] = false;
            }
        }
    }
    let free = |p: (f64, f64)| {
        let (i, j) = (((p.0 - n0) / ROUTE_CELL_M).round(), ((p.1 - e0) / ROUTE_CELL_M).round());
        i < 0.0 || j < 0.0 || i >= rows as f64 || j >= cols as f64 || !blocked[i as usize * cols + j as usize]
    };
    let clear_line = |a: (f64, f64), b: (f64, f64)| {
        let steps = ((a.0 - b.0).hypot(a.1 - b.1) / (0.4 * ROUTE_CELL_M)).ceil().max(1.0) as usize;
        (0..=steps).all(|k| {
            let f = k as f64 / steps as f64;
            free((a.0 + f * (b.0 - a.0), a.1 + f * (b.1 - a.1)))
        })
    };
    if clear_line(from, to) {
        return vec![to];
    }
    // A* (8-connected).
    let (start, goal) = (cell_of(from), cell_of(to));
    let index = |(i, j): (usize, usize)| i * cols + j;
    let step = |k: usize, nk: usize| {
        let (di, dj) = ((nk / cols) as i64 - (k / cols) as i64, (nk % cols) as i64 - (k % cols) as i64);
        (!blocked[nk]).then(|| ROUTE_CELL_M * ((di * di + dj * dj) as f64).sqrt())
    };
    let h = |k: usize| {
        let (i, j) = (k / cols, k % cols);
        ((i as f64 - goal.0 as f64).hypot(j as f64 - goal.1 as f64)) * ROUTE_CELL_M
    };
    let Some(cells) = grid_astar(rows, cols, index(start), index(goal), step, h) else { return vec![to] };
    let mut path: Vec<(f64, f64)> = cells.iter().map(|&k| centre_of((k / cols, k % cols))).collect();
    if let Some(last) = path.last_mut() {
        *last = to;
    }
    // Pull taut: from each waypoint, go to the farthest one in clear sight.
    let mut out = Vec::new();
    let mut at = from;
    let mut k = 0;
    while k < path.len() {
        let mut far = k;
        for m in (k..path.len()).rev() {
            if clear_line(at, path[m]) {
                far = m;
                break;
            }
        }
        at = path[far];
        out.push(at);
        k = far + 1;
    }
    out
}

/// The 8 neighbours of cell `k` of a `rows × cols` grid (row-major), in a fixed order.
fn grid_neighbours(rows: usize, cols: usize, k: usize) -> impl Iterator<Item = usize> {
    let (i, j) = ((k / cols) as i64, (k % cols) as i64);
    [(-1i64, -1i64), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1)].into_iter().filter_map(
        move |(di, dj)| {
            let (ni, nj) = (i + di, j + dj);
            (ni >= 0 && nj >= 0 && ni < rows as i64 && nj < cols as i64).then(|| ni as usize * cols + nj as usize)
        },
    )
}

/// A* from cell `start` to cell `goal` of a `rows × cols` grid, 8-connected: `step(k, nk)` is the
/// cost of the move from `k` to its neighbour `nk` (`None`: not allowed), `h` a consistent
/// heuristic to `goal`. The cells from `start` to `goal`, or `None` when `goal` cannot be reached.
fn grid_astar(
    rows: usize,
    cols: usize,
    start: usize,
    goal: usize,
    step: impl Fn(usize, usize) -> Option<f64>,
    h: impl Fn(usize) -> f64,
) -> Option<Vec<usize>> {
    let n = rows * cols;
    let mut cost = vec![f64::INFINITY; n];
    let mut parent = vec![usize::MAX; n];
    let mut open = std::collections::BinaryHeap::new();
    cost[start] = 0.0;
    open.push((std::cmp::Reverse(OrderedF64(h(start))), start));
    while let Some((std::cmp::Reverse(OrderedF64(f)), k)) = open.pop() {
        if k == goal {
            break;
        }
        if f > cost[k] + h(k) {
            continue;
        }
        for nk in grid_neighbours(rows, cols, k) {
            let Some(s) = step(k, nk) else { continue };
            let c = cost[k] + s;
            if c < cost[nk] {
                cost[nk] = c;
                parent[nk] = k;
                open.push((std::cmp::Reverse(OrderedF64(c + h(nk))), nk));
            }
        }
    }
    if !cost[goal].is_finite() {
        return None;
    }
    let mut cells = vec![goal];
    while let Some(&k) = cells.last() {
        if k == start || parent[k] == usize::MAX {
            break;
        }
        cells.push(parent[k]);
    }
    cells.reverse();
    Some(cells)
}

/// An f64 ordered for the planner's heap (costs are finite).
#[derive(Debug, Clone, Copy, PartialEq)]
struct OrderedF64(f64);
impl Eq for OrderedF64 {}
impl PartialOrd for OrderedF64 {
    fn partial_cmp(&self, other: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for OrderedF64 {
    fn cmp(&self, other: &Self) -> std::cmp::Ordering {
        self.0.total_cmp(&other.0)
    }
}

/// The terrain's elevation as the operators know it (the orbital DEM): north, east → metres up.
type Elevation<'a> = &'a (dyn Fn(f64, f64) -> f64 + Sync);

/// The leg's commands as the operators route them. Each `GoTo` and `AutoNav` goal is planned on
/// the slope map of the terrain ([`slopes::plan`]): a goal on steep ground is moved to the
/// nearest gentle ground the rover can reach, and the leg is broken where its route bends round
/// steep ground into intermediate goals of the same kind. Then every `GoTo` piece is routed around
/// hazards, and every `AutoNav` goal moved off a hazard (the rover finds its own way round rocks).
fn routed_commands(
    commands: &[DriveCommand],
    start: (f64, f64),
    heading_rad: f64,
    hazards: &[Hazard],
    elevation: Elevation<'_>,
) -> Vec<DriveCommand> {
    let mut out = Vec::with_capacity(commands.len());
    let mut at = start;
    let mut heading = heading_rad;
    // Where a drive to `to` leaves the rover, and its heading there.
    let drive_to = |at: &mut (f64, f64), heading: &mut f64, to: (f64, f64)| {
        *heading = (to.1 - at.1).atan2(to.0 - at.0);
        *at = to;
    };
    // An AutoNav goal moved off a hazard beside it (the rover finds its own way round rocks).
    let off_hazard =
        |at: (f64, f64), goal: (f64, f64)| RouteGrid::new(at, goal, hazards).map_or(goal, |g| g.off_hazard(goal));
    for c in commands {
        match *c {
            DriveCommand::Arc { radius_m, turn_deg } => {
                // A blind arc whose corridor meets a rock is driven to its end under AutoNav.
                let path = arc_points(at, heading, radius_m, turn_deg.to_radians());
                let end = path.last().copied().unwrap_or(at);
                let blocked = path.iter().any(|p| {
                    hazards.iter().any(|h| (p.0 - h.north_m).hypot(p.1 - h.east_m) < h.radius_m + HAZARD_CLEARANCE_M)
                });
                if blocked {
                    let (n, e) = off_hazard(at, end);
                    out.push(DriveCommand::AutoNav { north_m: n, east_m: e });
                    drive_to(&mut at, &mut heading, (n, e));
                } else {
                    out.push(*c);
                    heading += turn_deg.to_radians();
                    at = end;
                }
            }
            DriveCommand::TurnInPlace { turn_deg } => {
                out.push(*c);
                heading += turn_deg.to_radians();
            }
            DriveCommand::Straight { distance_m } => {
                out.push(*c);
                at = (at.0 + distance_m * heading.cos(), at.1 + distance_m * heading.sin());
            }
            DriveCommand::GoTo { north_m, east_m } => {
                let goal = (north_m, east_m);
                let pieces = slopes::plan(at, goal, elevation);
                for piece in pieces {
                    for (n, e) in route(at, piece, hazards) {
                        out.push(DriveCommand::GoTo { north_m: n, east_m: e });
                        drive_to(&mut at, &mut heading, (n, e));
                    }
                }
            }
            DriveCommand::AutoNav { north_m, east_m } => {
                let goal = (north_m, east_m);
                let pieces = slopes::plan(at, goal, elevation);
                for piece in pieces {
                    let (n, e) = off_hazard(at, piece);
                    out.push(DriveCommand::AutoNav { north_m: n, east_m: e });
                    drive_to(&mut at, &mut heading, (n, e));
                }
            }
            other => out.push(other),
        }
    }
    out
}

/// Points every [`ARC_CHECK_STEP_M`] along an arc from `at` with `heading` (from north toward
/// east), as the rover drives it (`DriveCommand::Arc`: positive turns right), its end last.
fn arc_points(at: (f64, f64), heading: f64, radius_m: f64, turn_rad: f64) -> Vec<(f64, f64)> {
    let length = radius_m * turn_rad.abs();
    if !(length.is_finite() && length > 0.0) {
        return vec![at];
    }
    let steps = ((length / ARC_CHECK_STEP_M).ceil() as usize).clamp(1, 10_000);
    let (s, c) = heading.sin_cos();
    (1..=steps)
        .map(|k| {
            let a = turn_rad * k as f64 / steps as f64;
            // Body frame: x forward, y right.
            let (x, y) = (radius_m * a.abs().sin(), radius_m * (1.0 - a.cos()) * a.signum());
            (at.0 + c * x - s * y, at.1 + s * x + c * y)
        })
        .collect()
}

/// Spacing of the points at which a blind arc is checked against the rocks, metres.
const ARC_CHECK_STEP_M: f64 = 0.25;

/// The last `GoTo` or `AutoNav` goal of a leg, if any.
fn leg_target(commands: &[DriveCommand]) -> Option<(f64, f64)> {
    commands.iter().rev().find_map(|c| match c {
        DriveCommand::GoTo { north_m, east_m } | DriveCommand::AutoNav { north_m, east_m } => Some((*north_m, *east_m)),
        _ => None,
    })
}

/// Whether the rover is where VO imaging is wanted: a VO leg, ground tilted past the threshold, or
/// a wheel on sand.
fn vo_wanted(s: &TruthSample, vo: &VoImagingConfig, leg_vo: bool) -> bool {
    let tilt_deg = (s.pitch_rad.cos() * s.roll_rad.cos()).clamp(-1.0, 1.0).acos().to_degrees();
    leg_vo || vo.min_tilt_deg.is_some_and(|t| tilt_deg > t) || (vo.in_sand && s.wheel_soil.contains(&Soil::Sand))
}

/// The truth samples at which a VO pair is taken: the first sample of each stretch where VO is
/// wanted, then every `spacing_m` of true path or `max_turn_deg` of heading change, whichever
/// comes first. A stretch lasts two spacings past the last sample that wanted VO, so that ground
/// hovering at a threshold does not break it into pieces.
fn vo_pairs(truth: &[TruthSample], vo: &VoImagingConfig, leg_vo: bool) -> Vec<bool> {
    let mut taken = vec![false; truth.len()];
    let mut until = f64::NEG_INFINITY;
    let mut next = f64::NEG_INFINITY;
    let max_turn = vo.max_turn_deg.map_or(f64::INFINITY, f64::to_radians);
    let mut heading_at_last = f64::NAN;
    for (k, s) in truth.iter().enumerate() {
        let active = s.distance_m <= until;
        if vo_wanted(s, vo, leg_vo) {
            until = s.distance_m + 2.0 * vo.spacing_m;
        }
        let turned = crate::rover::drive::wrap_pi(s.heading_rad - heading_at_last).abs() >= max_turn;
        if s.distance_m <= until && (!active || s.distance_m >= next || turned) {
            taken[k] = true;
            next = s.distance_m + vo.spacing_m;
            heading_at_last = s.heading_rad;
        }
    }
    taken
}

/// Whether each sample lies within a VO stretch (between its first and its last pair, plus one
/// spacing), where the sparse Hazcam pairs are not taken.
fn vo_stretches(truth: &[TruthSample], taken: &[bool], vo: Option<&VoImagingConfig>) -> Vec<bool> {
    let Some(vo) = vo else { return vec![false; truth.len()] };
    let mut active = vec![false; truth.len()];
    let mut last = f64::NEG_INFINITY;
    for (k, s) in truth.iter().enumerate() {
        if taken[k] {
            last = s.distance_m;
        }
        active[k] = s.distance_m <= last + vo.spacing_m;
    }
    active
}

fn soil_name(s: Soil) -> &'static str {
    match s {
        Soil::Bedrock => "bedrock",
        Soil::Hard => "hard",
        Soil::Loose => "loose",
        Soil::Sand => "sand",
    }
}

#[derive(Default, Clone, Copy)]
struct SlipAccumulator {
    distance_m: f64,
    weighted: f64,
    max: f64,
}

/// Simulates `scenario` into the dataset directory `out` (replaced when complete).
pub fn simulate(scenario: &Scenario, out: &Path, progress: &mut dyn FnMut(Progress)) -> Result<SimSummary, SimError> {
    let mut timings = BTreeMap::new();
    let t_all = Instant::now();
    let scene = &scenario.scene;

    // 1. World and lander.
    let t0 = Instant::now();
    progress(Progress { stage: "world", done: 0, total: 1 });
    let world = World::generate(&scene.world, derive_seed(scenario.seed, seeds::WORLD))?;
    timings.insert("world_s".to_string(), t0.elapsed().as_secs_f64());
    let mut rover_config = scene.rover;
    rover_config.site_origin_s_m = [0.0; 3];
    rover_config.initial_north_m = 0.0;
    rover_config.initial_east_m = 0.0;
    let mut rover = RoverSim::new(rover_config, scenario.noise.rover, derive_seed(scenario.seed, seeds::ROVER))?;
    let lander: LocalFrame = *rover.lander_frame();
    let rover_ground = crate::ground_cache::CachedGround::new(&world);
    let hazards = hazards_of(&world);

    // 2. The mission plan.
    let t1 = Instant::now();
    let size = scene.imaging.image_size_px;
    let hazcam_size = scene.imaging.visual_odometry.as_ref().and_then(|v| v.image_size_px).unwrap_or(size);
    let resize_to = |c: MerCamera, n: usize| -> Result<MerCameraSpec, SimError> { Ok(c.spec()?.resized(n, n)?) };
    let resize = |c: MerCamera| resize_to(c, size);
    // The calibration error of every camera, from its own stream of the camera seed (the
    // pointing draws keep theirs).
    let mut calibration_rng = ChaCha8Rng::seed_from_u64(derive_seed(scenario.seed, seeds::CAMERA));
    calibration_rng.set_stream(2);
    let calibration = scenario.noise.camera.calibration.as_ref();
    let mut calibrated =
        |c: MerCamera, n: usize| CalibratedPair::draw(&c.spec()?, n, calibration, &mut calibration_rng);
    let recorded = RecordedCameras {
        navcam: calibrated(MerCamera::Navcam, size)?,
        hazcam: calibrated(MerCamera::FrontHazcam, hazcam_size)?,
        pancam: calibrated(MerCamera::Pancam, size)?,
    };
    let cameras = Cameras {
        navcam: resize(MerCamera::Navcam)?,
        hazcam: resize_to(MerCamera::FrontHazcam, hazcam_size)?,
        pancam: resize(MerCamera::Pancam)?,
        mast: MastHead::mer()?,
        recorded,
    };
    let mut mission = Mission {
        scenario,
        cameras,
        jobs: Vec::new(),
        pointing_rng: {
            let mut r = ChaCha8Rng::seed_from_u64(derive_seed(scenario.seed, seeds::CAMERA));
            r.set_stream(1);
            r
        },
        size,
        hazcam_size,
    };
    let landing = mars_frames::time::parse_utc(&scene.site.landing_utc)?;
    let landing_s = landing.to_tdb_seconds();
    let ltst_at = |tdb_s: f64| MarsSolarTime::at(epoch(tdb_s)).ltst_hours(scene.site.lander_lon_east_deg);
    let landing_ltst = ltst_at(landing_s);

    let mut truth_samples: Vec<TruthSample> = Vec::new();
    let mut imu = Vec::new();
    let mut encoders = Vec::new();
    let mut sun = Vec::new();
    let mut drives = Vec::new();
    let mut halts: Vec<HaltTruth> = Vec::new();
    let mut sites = vec![SiteRecord { id: 0, sol: 1, parent: None, telemetry_pose: None }];
    let mut site_truth = Vec::new();
    let mut record_meta: Option<(u32, f64, f64)> = None; // (counts/rev, wheel radius, dt)

    // Site 0: where the rover stands after egress, half an hour after landing, on its wheels (the
    // suspension solved on the ground there: tilted as the ground tilts it).
    let mut pose = rover.standing_pose(&rover_ground)?.iso;
    site_truth.push(SiteTruth {
        id: 0,
        t_s_site: PoseRecord::from_isometry(&Isometry3::translation(0.0, 0.0, pose.translation.vector.z)),
        distance_m: 0.0,
    });
    let mut t = landing_s + 1800.0;
    t = mission.panorama(&pose, t, 1, 0)?;
    let mut site: u32 = 0;
    let mut distance_total = 0.0;
    let seconds_per_pair = scene.imaging.seconds_per_pair;
    for sol_plan in &scene.traverse {
        let sol_start =
            landing_s + (f64::from(sol_plan.sol - 1) + (sol_plan.start_ltst_hours - landing_ltst) / 24.0) * SOL_S;
        t = t.max(sol_start);
        for leg in &sol_plan.legs {
            let from = pose.translation.vector;
            let target = leg_target(&leg.commands);
            let link = target.is_some_and(|(n, e)| (n - from.x).hypot(e - from.y) > scene.imaging.link_min_distance_m);
            let link_el = scene.imaging.link_elevation_deg.to_radians();
            if let (true, Some((n, e))) = (link, target) {
                let az = (e - from.y).atan2(n - from.x) - heading_of(&pose);
                mission.mast_pair(false, az, link_el, &pose, t, sol_plan.sol, site, 0, ImagePurpose::SiteLink)?;
                t += seconds_per_pair;
            }
            let mut commands =
                routed_commands(&leg.commands, (from.x, from.y), heading_of(&pose), &hazards, &|n, e| {
                    world.terrain_elevation_m(n, e)
                });
            if halts.last().is_some_and(|h| h.site == site.wrapping_sub(1)) {
                // The last drive was halted against something: the operators back away from it
                // first.
                commands.insert(0, DriveCommand::Straight { distance_m: -BACK_AWAY_M });
            }
            let plan = DrivePlan::new(commands);
            tracing::debug!(?plan, "routed leg");
            let record = rover.drive(&rover_ground, &plan, epoch(t))?;
            if let Some(h) = &record.halted {
                tracing::warn!(sol = sol_plan.sol, site, reason = %h.reason, "drive halted by the rover's fault protection");
                let at = record.truth.last().map_or(from, |s| s.t_site_rover.translation());
                halts.push(HaltTruth {
                    sol: sol_plan.sol,
                    site,
                    tdb_s: h.tdb_s,
                    north_east_m: [at.x, at.y],
                    reason: h.reason.clone(),
                });
            }
            record_meta.get_or_insert((record.counts_per_wheel_rev, record.wheel_radius_m, record.dt_s));
            let Some(last) = record.truth.last().copied() else { continue };
            if let Some((n, e)) = target
                && last.distance_m < 0.05
                && (n - from.x).hypot(e - from.y) > 1.0
            {
                tracing::warn!(
                    sol = sol_plan.sol,
                    site,
                    "the leg toward ({n:.1}, {e:.1}) m found no safe route from ({:.1}, {:.1}) m (steep ground or rocks all round): the rover did not move",
                    from.x,
                    from.y
                );
            }
            // Visual-odometry pairs where the plan asks for them, then the sparse Hazcam pairs along
            // the rest of the drive, at every `spacing` metres of true path.
            let vo_taken = match &scene.imaging.visual_odometry {
                Some(vo) => vo_pairs(&record.truth, vo, leg.vo),
                None => vec![false; record.truth.len()],
            };
            let vo_active = vo_stretches(&record.truth, &vo_taken, scene.imaging.visual_odometry.as_ref());
            let mut next = scene.imaging.hazcam_spacing_m.unwrap_or(f64::INFINITY);
            for (k, s) in record.truth.iter().enumerate() {
                let sparse = s.distance_m >= next;
                if sparse {
                    next += scene.imaging.hazcam_spacing_m.unwrap_or(f64::INFINITY);
                }
                if vo_taken[k] || (sparse && !vo_active[k]) {
                    mission.hazcam_pair(&s.t_site_rover.iso, s.tdb_s, sol_plan.sol, site, 1)?;
                }
            }
            let leg_length = last.distance_m;
            drives.push(DriveEntry {
                id: 1,
                site,
                sol: sol_plan.sol,
                start_tdb_s: record.start_tdb_s,
                end_tdb_s: last.tdb_s.max(record.start_tdb_s + 1e-3),
                commanded_length_m: last.commanded_distance_m,
            });
            distance_total += leg_length;
            truth_samples.extend(record.truth.iter().copied());
            imu.extend(record.imu.iter().map(|s| tel::ImuSample {
                tdb_s: s.tdb_s,
                dt_s: s.dt_s,
                delta_angle_rad: s.delta_angle_rad.into(),
                delta_velocity_m_s: s.delta_velocity_m_s.into(),
            }));
            encoders.extend(record.encoders.iter().map(|s| tel::EncoderSample {
                tdb_s: s.tdb_s,
                wheel_counts: s.wheel_counts,
                steer_rad: s.steer_rad,
            }));
            sun.extend(record.sun.iter().map(|s| tel::SunObservation {
                tdb_s: s.tdb_s,
                direction_rover: s.sun_rover.into(),
                sigma_rad: scenario.noise.rover.sun.sigma_deg.to_radians(),
            }));
            pose = last.t_site_rover.iso;
            t = last.tdb_s + 10.0;
            site += 1;
            sites.push(SiteRecord { id: site, sol: sol_plan.sol, parent: Some(site - 1), telemetry_pose: None });
            let site_pose =
                Isometry3::translation(pose.translation.vector.x, pose.translation.vector.y, pose.translation.vector.z);
            site_truth.push(SiteTruth {
                id: site,
                t_s_site: PoseRecord::from_isometry(&site_pose),
                distance_m: distance_total,
            });
            if link {
                let to = pose.translation.vector;
                let az = (from.y - to.y).atan2(from.x - to.x) - heading_of(&pose);
                mission.mast_pair(false, az, link_el, &pose, t, sol_plan.sol, site, 0, ImagePurpose::SiteLink)?;
                t += seconds_per_pair;
            }
            t = mission.panorama(&pose, t, sol_plan.sol, site)?;
        }
    }
    timings.insert("plan_and_drive_s".to_string(), t1.elapsed().as_secs_f64());

    // 3. Render every image.
    let writer = DatasetWriter::create(out)?;
    let settings = RenderSettings {
        rays_per_pixel_side: scene.imaging.rays_per_pixel_side,
        max_range_m: scene.imaging.max_range_m,
        shadow_range_m: 200.0,
        adaptive_contrast: scene.imaging.adaptive_contrast,
        adaptive_edges: scene.imaging.adaptive_edges,
        prefilter: true,
    };
    let exposure = Exposure::mer(scenario.noise.camera.read_noise_dn, scenario.noise.camera.electrons_per_dn);
    let camera_seed = derive_seed(scenario.seed, seeds::CAMERA);
    let total = mission.jobs.len();
    let mut render_time: BTreeMap<String, (f64, usize)> = BTreeMap::new();
    let t2 = Instant::now();
    let mut cache: Option<((f64, f64), CachedScene<'_>)> = None;
    for (k, job) in mission.jobs.iter().enumerate() {
        progress(Progress { stage: "render", done: k, total });
        let ti = Instant::now();
        // One cache per camera position (all the images of a panorama share it).
        let at = (job.t_s_rover.translation.vector.x, job.t_s_rover.translation.vector.y);
        if cache.as_ref().is_none_or(|(c, _)| *c != at) {
            // The coarse grids of the last position serve this one too when it is near.
            let scene_here = match cache.take() {
                Some((_, last)) => last.moved_to(at.0, at.1),
                None => CachedScene::new(&world, at.0, at.1),
            };
            cache = Some((at, scene_here));
        }
        let Some((_, scene_view)) = cache.as_ref() else { continue };
        let solar = MarsSolarTime::at(epoch(job.tdb_s));
        let sun_dir = sun_at(&solar, &lander).direction_s;
        let light = Illumination::mars(sun_dir, solar.heliocentric_distance_au, DUST_OPTICAL_DEPTH);
        let model_s = job.true_model_rover.transformed(&job.t_s_rover);
        let job_size = ImageSize::new(job.size_px, job.size_px);
        let radiance = render(scene_view, &model_s, job_size, &light, &settings);
        if scene.imaging.truth_range_images {
            // The render's own centre rays where it cast them, else a pass of its own.
            let range = radiance
                .centre_range_image()
                .unwrap_or_else(|| range_image(scene_view, &model_s, job_size, settings.max_range_m));
            range.write(&writer.prepare(&format!("truth/range/{}.exr", job.id))?)?;
        }
        let mut rng = ChaCha8Rng::seed_from_u64(camera_seed);
        rng.set_stream(1000 + k as u64);
        let image = expose(&radiance, &exposure, &mut rng);
        image.write_png_u16(&writer.prepare(&format!("images/{}.png", job.id))?)?;
        let e = render_time.entry(job.camera.to_string()).or_insert((0.0, 0));
        e.0 += ti.elapsed().as_secs_f64();
        e.1 += 1;
    }
    progress(Progress { stage: "render", done: total, total });
    timings.insert("render_s".to_string(), t2.elapsed().as_secs_f64());

    // 4. Orbital image, landmarks.
    let t3 = Instant::now();
    progress(Progress { stage: "orbital", done: 0, total: 1 });
    let orbital_cfg = &scene.orbital;
    let orbital_t = landing_s + (orbital_cfg.ltst_hours - landing_ltst) / 24.0 * SOL_S;
    let solar = MarsSolarTime::at(epoch(orbital_t));
    let light =
        Illumination::mars(sun_at(&solar, &lander).direction_s, solar.heliocentric_distance_au, DUST_OPTICAL_DEPTH);
    let lander_view = CachedScene::new(&world, 0.0, 0.0);
    // The high-resolution image (HiRISE-like) and, when configured, a wide context image
    // (MOC/CTX-like) that reaches the hills on the horizon. Both carry the same tie error: they are
    // tied to MOLA together.
    let mut orthos =
        vec![("ortho", render_orthoimage(&world, &lander_view, orbital_cfg.extent_m, orbital_cfg.gsd_m, &light))];
    if let Some([gsd, extent]) = orbital_cfg.context_gsd_extent_m {
        orthos.push(("context", render_orthoimage(&world, &lander_view, extent, gsd, &light)));
    }
    let mut orbital_rng = ChaCha8Rng::seed_from_u64(derive_seed(scenario.seed, seeds::ORBITAL));
    let tie_error = gaussian2(&mut orbital_rng, scenario.noise.orbital.georeference_sigma_m);
    // Every orbital product is on the lander's tangent plane and carries the same tie error.
    let georeference = |true_east_first_m: f64, true_north_first_m: f64, gsd_m: f64| Georeference {
        map_origin_ocentric_deg_deg_m: lander_ocentric(&lander),
        easting_of_first_pixel_m: true_east_first_m + tie_error[0],
        northing_of_first_pixel_m: true_north_first_m + tie_error[1],
        gsd_m,
        sigma_m: scenario.noise.orbital.georeference_sigma_m,
    };
    let mut orbital_images = Vec::new();
    for (id, ortho) in &orthos {
        let file = format!("orbital/{id}.png");
        ortho.image.write_png_u8(&writer.prepare(&file)?)?;
        orbital_images.push(OrbitalImage {
            id: (*id).into(),
            file,
            width: ortho.image.width(),
            height: ortho.image.height(),
            georeference: georeference(ortho.true_east_first_m, ortho.true_north_first_m, ortho.gsd_m),
        });
    }
    // The stereo DTM of the high-resolution images (HiRISE-like), co-registered with them: the
    // same tie. Its errors come from their own seed, so asking for it changes no other draw.
    let mut orbital_dtms = Vec::new();
    let mut dtm_datum_offsets = BTreeMap::new();
    if let Some(dcfg) = orbital_cfg.dtm {
        let mut dtm_rng = ChaCha8Rng::seed_from_u64(derive_seed(scenario.seed, seeds::ORBITAL_DTM));
        let d = crate::orbital::orbital_dtm(
            &world,
            orbital_cfg.extent_m,
            dcfg.post_m,
            dcfg.footprint_m,
            &scenario.noise.orbital.dtm,
            &mut dtm_rng,
        );
        let file = "orbital/dtm.exr".to_string();
        dataset::orbital_dtm::OrbitalDtmGrid::write(&writer.prepare(&file)?, d.n, d.n, d.height_m.clone())?;
        orbital_dtms.push(dataset::manifest::OrbitalDtm {
            id: "dtm".into(),
            file,
            width: d.n,
            height: d.n,
            georeference: georeference(d.true_east_first_m, d.true_north_first_m, d.post_m),
            orthoimage: Some("ortho".into()),
            vertical_sigma_m: d.stated_sigma_m,
            datum_sigma_m: scenario.noise.orbital.dtm.datum_sigma_m,
            errors: Some(d.stated_errors),
        });
        dtm_datum_offsets.insert("dtm".to_string(), d.datum_offset_m);
    }
    let mut landmarks = Vec::new();
    let mut landmark_truth = Vec::new();
    for lm in world.landmarks() {
        // Measured in the finest image that holds it.
        let mut picked = None;
        for (k, (_, ortho)) in orthos.iter().enumerate() {
            let [s, l] = ortho.true_pixel(lm.position.x, lm.position.y);
            let n = ortho.image.width() as f64;
            if s >= 0.0 && l >= 0.0 && s <= n - 1.0 && l <= n - 1.0 {
                picked = Some((k, s, l));
                break;
            }
        }
        let Some((k, s, l)) = picked else { continue };
        let pick = gaussian2(&mut orbital_rng, scenario.noise.orbital.landmark_pick_sigma_px);
        let (s, l) = (s + pick[0], l + pick[1]);
        let georeference = &orbital_images[k].georeference;
        // Sightings in the first panorama (site 0), where the surface point is the first thing the
        // ray from the camera meets.
        let mut surface = Vec::new();
        for job in mission.jobs.iter().filter(|j| j.site == 0 && j.purpose == ImagePurpose::Panorama) {
            let model_s = job.true_model_rover.transformed(&job.t_s_rover);
            let Ok(px) = model_s.project(&lm.position) else { continue };
            if !ImageSize::new(mission.size, mission.size).contains(&px) {
                continue;
            }
            let centre = model_s.centre();
            let to = lm.position - centre;
            let range = to.norm();
            let visible = world
                .cast_ray(centre, to / range, range * 1.01)
                .is_none_or(|h| h.distance_m > range - 0.02 * range.max(50.0));
            if visible {
                let pick = gaussian2(&mut orbital_rng, scenario.noise.orbital.surface_pick_sigma_px);
                surface.push(LandmarkSighting { image: job.id.clone(), pixel: [px.x + pick[0], px.y + pick[1]] });
            }
        }
        let id = format!("lm{:03}", lm.id);
        landmarks.push(DsLandmark {
            id: id.clone(),
            kind: match lm.kind {
                LandmarkKind::CraterRim => "crater rim",
                LandmarkKind::HillTop => "hill top",
                LandmarkKind::LargeRock => "large rock",
            }
            .into(),
            orbital_image: orbital_images[k].id.clone(),
            orbital_pixel: [s, l],
            map_en_m: georeference.map_of_pixel(s, l),
            elevation_m: None,
            surface,
        });
        landmark_truth.push(LandmarkTruth { id, position_s_m: lm.position.into() });
    }
    timings.insert("orbital_s".to_string(), t3.elapsed().as_secs_f64());

    // 5. Truth, telemetry, manifest.
    let t4 = Instant::now();
    let mut slip: BTreeMap<&'static str, SlipAccumulator> = BTreeMap::new();
    for w in truth_samples.windows(2) {
        let dd = (w[1].distance_m - w[0].distance_m).max(0.0);
        if dd <= 0.0 {
            continue;
        }
        for k in 0..6 {
            let a = slip.entry(soil_name(w[1].wheel_soil[k])).or_default();
            a.distance_m += dd / 6.0;
            a.weighted += w[1].wheel_slip[k] * dd / 6.0;
            a.max = a.max.max(w[1].wheel_slip[k]);
        }
    }
    let slip: Vec<SlipStat> = slip
        .into_iter()
        .map(|(soil, a)| SlipStat {
            soil: soil.into(),
            distance_m: a.distance_m,
            mean_slip: a.weighted / a.distance_m.max(1e-12),
            max_slip: a.max,
        })
        .collect();
    let rover_poses: Vec<RoverPoseTruth> = {
        let mut v: Vec<RoverPoseTruth> = Vec::with_capacity(truth_samples.len());
        for s in &truth_samples {
            if v.last().is_some_and(|p| p.tdb_s >= s.tdb_s) {
                continue;
            }
            v.push(RoverPoseTruth { tdb_s: s.tdb_s, t_s_rover: PoseRecord::from_isometry(&s.t_site_rover.iso) });
        }
        v
    };
    writer.write_file("truth/rover_poses.csv", tel::rover_truth_to_csv(&rover_poses).as_bytes())?;
    let image_poses: Vec<ImagePoseTruth> = mission
        .jobs
        .iter()
        .map(|j| ImagePoseTruth { image: j.id.clone(), t_s_rover: PoseRecord::from_isometry(&j.t_s_rover) })
        .collect();
    writer.write_file("truth/image_poses.csv", tel::image_truth_to_csv(&image_poses).as_bytes())?;
    let camera_models: Vec<CameraModelTruth> = mission
        .jobs
        .iter()
        .map(|j| CameraModelTruth {
            image: j.id.clone(),
            model_rover: j.true_model_rover,
            model_s: j.true_model_rover.transformed(&j.t_s_rover),
        })
        .collect();
    let models_text = ron::ser::to_string_pretty(&camera_models, ron::ser::PrettyConfig::new())
        .map_err(|e| DatasetError::Ron { file: "truth/camera_models.ron".into(), message: e.to_string() })?;
    writer.write_file("truth/camera_models.ron", models_text.as_bytes())?;
    let dem = truth_dem(&world, &truth_samples);
    dem.write(&writer.prepare("truth/dem.f32")?)?;
    for site in &site_truth {
        let [n, e, _] = site.t_s_site.position_m;
        site_dem(&world, n, e)
            .write(&writer.prepare(&format!("truth/site_dem/{}", dataset::load::site_dem_file(site.id)))?)?;
        // The true orthoimage under the sun of the site's panorama (the middle image's time).
        let mut times: Vec<f64> = mission
            .jobs
            .iter()
            .filter(|j| j.site == site.id && j.purpose == ImagePurpose::Panorama)
            .map(|j| j.tdb_s)
            .collect();
        times.sort_by(f64::total_cmp);
        if let Some(&t_mid) = times.get(times.len() / 2) {
            site_ortho(&world, n, e, t_mid, &lander)
                .write(&writer.prepare(&format!("truth/site_ortho/{}", dataset::load::site_ortho_file(site.id)))?)?;
        }
    }
    let summary = TruthSummary {
        lander_mbf_m: lander.origin_mbf.into(),
        sites: site_truth,
        landmarks: landmark_truth,
        slip: slip.clone(),
        traverse_length_m: distance_total,
        orbital_georeference_error_en_m: tie_error,
        wheel_contact_max_gap_m: truth_samples.iter().map(|s| s.contact_residual_m).fold(0.0, f64::max),
        wheel_contact_gap_over_1cm_fraction: truth_samples.iter().filter(|s| s.contact_residual_m > 0.01).count()
            as f64
            / truth_samples.len().max(1) as f64,
        halted_drives: halts.len(),
        halts: halts.clone(),
        orbital_dtm_datum_offset_m: dtm_datum_offsets,
        imu: Some(rover.imu_errors().truth()),
    };
    let contact = (summary.wheel_contact_max_gap_m, summary.wheel_contact_gap_over_1cm_fraction);
    let summary_text = ron::ser::to_string_pretty(&summary, ron::ser::PrettyConfig::new())
        .map_err(|e| DatasetError::Ron { file: "truth/summary.ron".into(), message: e.to_string() })?;
    writer.write_file("truth/summary.ron", summary_text.as_bytes())?;
    writer.write_file("telemetry/imu.csv", tel::imu_to_csv(&imu).as_bytes())?;
    writer.write_file("telemetry/encoders.csv", tel::encoders_to_csv(&encoders).as_bytes())?;
    writer.write_file("telemetry/sun.csv", tel::sun_to_csv(&sun).as_bytes())?;
    let radio = radio_tracking(scenario, &lander, landing_s, &drives, &rover_poses)?;
    let radio_truth = radio.as_ref().map(|r| r.write(&writer)).transpose()?;

    // The a-priori lander position the estimators get: truth plus its stated error.
    let prior_error = gaussian2(&mut orbital_rng, scene.site.lander_prior_sigma_m);
    let prior_mbf = lander.s_to_mbf(&Vector3::new(prior_error[0], prior_error[1], 0.0));
    let prior = mars_frames::shape::Planetocentric::from_xyz(&prior_mbf)?;
    let cam = |id: &str, instrument, eye, n: usize| CameraRecord {
        id: id.into(),
        instrument,
        eye,
        width: n,
        height: n,
        bits: 12,
    };
    let mut camera_records = vec![
        cam(NAVCAM_L, Instrument::Navcam, DsEye::Left, size),
        cam(NAVCAM_R, Instrument::Navcam, DsEye::Right, size),
        cam(HAZCAM_L, Instrument::FrontHazcam, DsEye::Left, hazcam_size),
        cam(HAZCAM_R, Instrument::FrontHazcam, DsEye::Right, hazcam_size),
    ];
    if scene.imaging.pancam_panorama.is_some() {
        camera_records.push(cam(PANCAM_L, Instrument::Pancam, DsEye::Left, size));
        camera_records.push(cam(PANCAM_R, Instrument::Pancam, DsEye::Right, size));
    }
    let (counts_per_rev, wheel_radius_m, dt_s) = record_meta.unwrap_or((0, scene.rover.geometry.wheel_radius_m, 0.125));
    let g = &scene.rover.geometry;
    let wheels = crate::rover::geometry::wheel_ground_points(g);
    let mut wheel_positions = [[0.0; 3]; 6];
    for (k, w) in wheels.iter().enumerate() {
        wheel_positions[k] = [w.x, w.y, 0.0];
    }
    let manifest = Manifest {
        format_version: FORMAT_VERSION,
        name: scenario.name.clone(),
        mission: "synthetic".into(),
        scenario: Some(scenario.name.clone()),
        seed: Some(scenario.seed),
        landing_site: LandingSite {
            name: scene.site.name.clone(),
            lander_ocentric_deg_deg_m: [prior.lat_rad.to_degrees(), prior.lon_east_rad.to_degrees(), prior.radius_m],
            lander_sigma_m: scene.site.lander_prior_sigma_m,
            rotation_model: scene.site.rotation_model.clone(),
            landing_utc: scene.site.landing_utc.clone(),
        },
        cameras: camera_records,
        rover: Some(RoverConstants {
            wheel_radius_m,
            encoder_counts_per_rev: f64::from(counts_per_rev.max(1)),
            wheel_positions_rover_m: wheel_positions,
            imu_interval_s: dt_s,
        }),
        sites,
        drives,
        images: mission
            .jobs
            .iter()
            .map(|j| ImageRecord {
                id: j.id.clone(),
                file: format!("images/{}.png", j.id),
                camera: j.camera.into(),
                model_rover: j.recorded_model_rover,
                sol: j.sol,
                tdb_s: j.tdb_s,
                site: j.site,
                drive: j.drive,
                purpose: j.purpose,
                telemetry_pose: None,
                stereo_partner: Some(j.partner.clone()),
                mast_az_el_deg: j.mast_az_el_deg,
            })
            .collect(),
        telemetry: TelemetryFiles {
            imu: Some("telemetry/imu.csv".into()),
            encoders: Some("telemetry/encoders.csv".into()),
            sun: Some("telemetry/sun.csv".into()),
        },
        orbital_images,
        orbital_dtms,
        landmarks,
        truth: Some(TruthFiles {
            rover_poses: Some("truth/rover_poses.csv".into()),
            image_poses: Some("truth/image_poses.csv".into()),
            summary: Some("truth/summary.ron".into()),
            dem: Some("truth/dem.f32".into()),
            radio: radio_truth,
            camera_models: Some("truth/camera_models.ron".into()),
            range_images: scene.imaging.truth_range_images.then(|| "truth/range".into()),
            site_dems: Some("truth/site_dem".into()),
            site_orthos: Some("truth/site_ortho".into()),
        }),
        radio: radio.map(|r| r.section),
    };
    let sites_count = manifest.sites.len();
    let mut images_per_camera = BTreeMap::new();
    for img in &manifest.images {
        *images_per_camera.entry(img.camera.clone()).or_insert(0) += 1;
    }
    writer.finish(&manifest)?;
    timings.insert("write_s".to_string(), t4.elapsed().as_secs_f64());
    timings.insert("total_s".to_string(), t_all.elapsed().as_secs_f64());
    Ok(SimSummary {
        images_per_camera,
        sites: sites_count,
        traverse_length_m: distance_total,
        slip,
        timings_s: timings,
        render_s_per_image: render_time.into_iter().map(|(k, (s, n))| (k, s / n.max(1) as f64)).collect(),
        wheel_contact_max_gap_m: contact.0,
        wheel_contact_gap_over_1cm_fraction: contact.1,
        halted_drives: halts.len(),
        halts,
    })
}

/// The radio tracking of the scenario's plan: the rover's antenna at its truth position, silent
/// while it drives (and a minute either side).
fn radio_tracking(
    scenario: &Scenario,
    lander: &LocalFrame,
    landing_s: f64,
    drives: &[DriveEntry],
    rover_poses: &[RoverPoseTruth],
) -> Result<Option<crate::radio::RadioOutput>, SimError> {
    let Some(plan) = &scenario.radio else { return Ok(None) };
    let model = mars_frames::rotation::RotationModel::by_name(&scenario.scene.site.rotation_model)?;
    let antenna = |t: f64| -> Option<Vector3<f64>> {
        if drives.iter().any(|d| t >= d.start_tdb_s - 60.0 && t <= d.end_tdb_s + 60.0) {
            return None;
        }
        let k = rover_poses.partition_point(|p| p.tdb_s <= t).saturating_sub(1);
        let p_s = rover_poses.get(k).map_or([0.0; 3], |p| p.t_s_rover.position_m);
        Some(lander.s_to_mbf(&Vector3::from(p_s)))
    };
    let input = crate::radio::RadioInput {
        landing_tdb_s: landing_s,
        model: &model,
        antenna_mbf: &antenna,
        seed: derive_seed(scenario.seed, seeds::RADIO),
    };
    Ok(Some(crate::radio::simulate_radio(plan, &input)))
}

fn lander_ocentric(lander: &LocalFrame) -> [f64; 3] {
    match mars_frames::shape::Planetocentric::from_xyz(&lander.origin_mbf) {
        Ok(c) => [c.lat_rad.to_degrees(), c.lon_east_rad.to_degrees(), c.radius_m],
        Err(_) => [0.0, 0.0, 0.0],
    }
}

/// Spacing of the fine truth DEM about each site, metres: bilinear interpolation of the terrain
/// (relief down to 1 cm, rocks' flanks) on it is within 0.25 cm RMS of the exact surface within
/// 5 m of the rover, against 1.05 cm on the 0.1 m DEM of the whole traverse (measured on `quick`'s
/// world) — which was half the 2 cm a near-range DTM is held to.
pub const SITE_DEM_SPACING_M: f64 = 0.01;
/// Half-width of the fine truth DEM about each site, metres (the DTM's 0–5 m band and a margin).
pub const SITE_DEM_HALF_WIDTH_M: f64 = 5.5;

/// The fine truth DEM (terrain and rocks) about the site at (north, east).
fn site_dem(world: &World, north_m: f64, east_m: f64) -> Dem {
    let n = (2.0 * SITE_DEM_HALF_WIDTH_M / SITE_DEM_SPACING_M).round() as usize + 1;
    let (n0, e0) = (north_m - SITE_DEM_HALF_WIDTH_M, east_m - SITE_DEM_HALF_WIDTH_M);
    let elevation_m = southward(&world.sample_dem(n0, e0, SITE_DEM_SPACING_M, n, n), n, n);
    Dem {
        north_first_m: n0 + (n - 1) as f64 * SITE_DEM_SPACING_M,
        east_first_m: e0,
        spacing_m: SITE_DEM_SPACING_M,
        rows: n,
        cols: n,
        elevation_m,
    }
}

/// Pixel size of the true orthoimage about each site, metres: the orthophoto's finest cell.
pub const SITE_ORTHO_SPACING_M: f64 = 0.02;

/// The true orthoimage about the site at (north, east) under the sun at `tdb_s`, over the fine
/// DEM's square, with the rocks whose footprint centre it holds.
fn site_ortho(world: &World, north_m: f64, east_m: f64, tdb_s: f64, lander: &LocalFrame) -> SiteOrtho {
    let solar = MarsSolarTime::at(epoch(tdb_s));
    let light =
        Illumination::mars(sun_at(&solar, lander).direction_s, solar.heliocentric_distance_au, DUST_OPTICAL_DEPTH);
    let shadows = CachedScene::new(world, north_m, east_m);
    let extent = 2.0 * SITE_DEM_HALF_WIDTH_M;
    let o = render_orthoimage_about(world, &shadows, (north_m, east_m), extent, SITE_ORTHO_SPACING_M, &light);
    let rocks = world
        .rocks()
        .iter()
        .filter(|r| (r.center.x - north_m).abs() <= 0.5 * extent && (r.center.y - east_m).abs() <= 0.5 * extent)
        .map(|r| RockTruth { north_m: r.center.x, east_m: r.center.y, diameter_m: r.diameter_m })
        .collect();
    SiteOrtho {
        image: o.image,
        north_first_m: o.true_north_first_m,
        east_first_m: o.true_east_first_m,
        spacing_m: o.gsd_m,
        rocks,
    }
}

/// The rows of a grid sampled northward (`World::sample_dem`), in a DEM's order (going south).
fn southward(northward: &[f32], rows: usize, cols: usize) -> Vec<f32> {
    (0..rows).rev().flat_map(|r| northward[r * cols..(r + 1) * cols].iter().copied()).collect()
}

/// The true DEM around the traverse: its bounding box plus 30 m, at a spacing that keeps it
/// under ~4 M cells (≥ 0.1 m).
fn truth_dem(world: &World, truth: &[TruthSample]) -> Dem {
    let (mut n0, mut n1, mut e0, mut e1) = (-30.0f64, 30.0f64, -30.0f64, 30.0f64);
    for s in truth {
        let p = s.t_site_rover.translation();
        n0 = n0.min(p.x - 30.0);
        n1 = n1.max(p.x + 30.0);
        e0 = e0.min(p.y - 30.0);
        e1 = e1.max(p.y + 30.0);
    }
    let spacing = (((n1 - n0) * (e1 - e0) / 4.0e6).sqrt()).max(0.1);
    let rows = ((n1 - n0) / spacing).ceil() as usize + 1;
    let cols = ((e1 - e0) / spacing).ceil() as usize + 1;
    // Rows of the DEM go south (north_first is the northern edge); the world samples northward.
    let elevation_m =
        southward(&world.sample_dem(n1 - (rows - 1) as f64 * spacing, e0, spacing, rows, cols), rows, cols);
    Dem { north_first_m: n1, east_first_m: e0, spacing_m: spacing, rows, cols, elevation_m }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The right Navcam's rotation error is the camera bar's: the right eye's attitude relative
    /// to the left is the same whichever way the mast points (to 1e-12), and differs from the
    /// error-free rig by the error drawn (1.3 mrad). Drawn in the rover's axes, it would turn a
    /// pitch error into a roll error as the mast turns, which no rigid bar does.
    #[test]
    fn the_stereo_rotation_error_turns_with_the_mast_head() {
        let mast = MastHead::mer().unwrap();
        let spec = MerCamera::Navcam.spec().unwrap();
        let err = nalgebra::UnitQuaternion::from_scaled_axis(Vector3::new(1.0e-3, 0.5e-3, -0.7e-3));
        let pair = CalibratedPair { eyes: [spec.clone(), spec.clone()], right_rotation: err };
        let axes = |m: &CameraModel| {
            let c = m.linear_part().unwrap();
            let a = c.a.normalize();
            let h = (c.h - a * a.dot(&c.h)).normalize();
            nalgebra::Matrix3::from_columns(&[a, h, a.cross(&h)])
        };
        let relative = |az_deg: f64, el_deg: f64, with_error: bool| {
            let (az, el) = (az_deg.to_radians(), el_deg.to_radians());
            let head = mast.t_rover_head(az, el).unwrap().rotation;
            let model = |eye| mast.model_for(&spec, eye, az, el).unwrap();
            let right = if with_error { pair.finish(Eye::Right, model(Eye::Right), &head) } else { model(Eye::Right) };
            let left = pair.finish(Eye::Left, model(Eye::Left), &head);
            axes(&left).transpose() * axes(&right)
        };
        let a = relative(0.0, -22.0, true);
        for (az, el) in [(90.0, -22.0), (200.0, 3.0), (-45.0, -60.0)] {
            let b = relative(az, el, true);
            assert!((a - b).abs().max() < 1e-12, "at az {az}°, el {el}°: {b} against {a}");
        }
        let angle = nalgebra::Rotation3::from_matrix_unchecked(relative(0.0, -22.0, false).transpose() * a).angle();
        assert!((angle - err.angle()).abs() < 1e-9, "{angle} rad against the error's {}", err.angle());
    }

    /// A turn in place of 90° (no path), then 3 m straight: with the 18° rule, pairs at the start
    /// and every 18° of the turn, then every 0.75 m; without it, only the start and the path's.
    #[test]
    fn vo_pairs_follow_turns_in_place_as_well_as_the_path() {
        let sample = |heading_deg: f64, distance_m: f64| TruthSample {
            tdb_s: 0.0,
            t_site_rover: mars_frames::Pose::identity(),
            heading_rad: heading_deg.to_radians(),
            pitch_rad: 0.0,
            roll_rad: 0.0,
            velocity_site_m_s: Vector3::zeros(),
            rocker_rad: [0.0; 2],
            bogie_rad: [0.0; 2],
            wheel_slip: [0.0; 6],
            wheel_soil: [Soil::Hard; 6],
            distance_m,
            commanded_distance_m: distance_m,
            command_index: 0,
            contact_residual_m: 0.0,
        };
        // Headings 170° → 260° across the ±180° wrap, 1° a sample; then 0.05 m a sample.
        let mut truth: Vec<TruthSample> = (0..=90).map(|k| sample(170.0 + f64::from(k), 0.0)).collect();
        truth.extend((1..=60).map(|k| sample(260.0, 0.05 * f64::from(k))));
        let vo = |max_turn_deg| VoImagingConfig {
            spacing_m: 0.75,
            min_tilt_deg: None,
            in_sand: false,
            image_size_px: None,
            max_turn_deg,
        };
        let at = |taken: &[bool]| -> Vec<(f64, f64)> {
            truth
                .iter()
                .zip(taken)
                .filter(|(_, t)| **t)
                .map(|(s, _)| {
                    ((s.heading_rad.to_degrees() * 10.0).round() / 10.0, (s.distance_m * 100.0).round() / 100.0)
                })
                .collect()
        };
        let with = at(&vo_pairs(&truth, &vo(Some(18.0)), true));
        let turn: Vec<f64> = with.iter().filter(|p| p.1 == 0.0).map(|p| p.0).collect();
        assert_eq!(turn, vec![170.0, 188.0, 206.0, 224.0, 242.0, 260.0]);
        let path: Vec<f64> = with.iter().filter(|p| p.1 > 0.0).map(|p| p.1).collect();
        assert_eq!(path, vec![0.75, 1.5, 2.25, 3.0]);
        let without = at(&vo_pairs(&truth, &vo(None), true));
        assert_eq!(without.iter().filter(|p| p.1 == 0.0).count(), 1);
    }

    #[test]
    fn routes_go_round_hazards_and_stay_short() {
        // A wall of rocks across the line from (0, 0) to (20, 0), with a gap at east = 6 m.
        let mut hazards = Vec::new();
        for k in -20..=20 {
            let e = f64::from(k) * 0.5;
            if (e - 6.0).abs() > 1.5 {
                hazards.push(Hazard { north_m: 10.0, east_m: e, radius_m: 0.25 });
            }
        }
        let path = route((0.0, 0.0), (20.0, 0.0), &hazards);
        assert_eq!(*path.last().unwrap(), (20.0, 0.0));
        let mut at = (0.0, 0.0);
        let mut length = 0.0;
        for p in &path {
            // Every straight piece keeps its clearance from every hazard.
            for s in 0..=100 {
                let f = f64::from(s) / 100.0;
                let q = (at.0 + f * (p.0 - at.0), at.1 + f * (p.1 - at.1));
                for h in &hazards {
                    assert!(
                        (q.0 - h.north_m).hypot(q.1 - h.east_m) > h.radius_m + HAZARD_CLEARANCE_M - ROUTE_CELL_M,
                        "{q:?} too near {h:?}"
                    );
                }
            }
            length += (p.0 - at.0).hypot(p.1 - at.1);
            at = *p;
        }
        // Through the gap: 2 × sqrt(10² + 6²) ≈ 23.3 m, far less than round the wall's ends.
        assert!(length < 25.0, "{length} m via {path:?}");
        // A clear line stays a single waypoint.
        assert_eq!(route((0.0, 0.0), (5.0, 5.0), &hazards), vec![(5.0, 5.0)]);
    }

    /// A fresh bowl crater 40 m across centred at (50, 0) m on flat ground (the profile of
    /// `world::craters`: 8 m deep, a 1.6 m rim, walls to 39° at the rim, the ejecta 13.5° at most).
    fn crater_ground(n: f64, e: f64) -> f64 {
        let x = (n - 50.0).hypot(e) / 20.0;
        if x < 1.0 { 1.6 - 8.0 * (1.0 - x * x) } else { 1.6 * x.powi(-3) }
    }

    /// The slope of `crater_ground` at a point, degrees.
    fn crater_slope_deg(p: (f64, f64)) -> f64 {
        let d = 1e-3;
        let dn = (crater_ground(p.0 + d, p.1) - crater_ground(p.0 - d, p.1)) / (2.0 * d);
        let de = (crater_ground(p.0, p.1 + d) - crater_ground(p.0, p.1 - d)) / (2.0 * d);
        dn.hypot(de).atan().to_degrees()
    }

    /// The goals of the routed commands, each checked to be of the kind `autonav` says, and the
    /// largest slope along the straight lines from `start` through them.
    fn goals_and_worst_slope(commands: &[DriveCommand], start: (f64, f64), autonav: bool) -> (Vec<(f64, f64)>, f64) {
        let goals: Vec<(f64, f64)> = commands
            .iter()
            .map(|c| match (*c, autonav) {
                (DriveCommand::AutoNav { north_m, east_m }, true) | (DriveCommand::GoTo { north_m, east_m }, false) => {
                    (north_m, east_m)
                }
                other => panic!("unexpected command {other:?}"),
            })
            .collect();
        let mut worst = 0.0f64;
        let mut at = start;
        for &g in &goals {
            for s in 0..=1000 {
                let f = f64::from(s) / 1000.0;
                worst = worst.max(crater_slope_deg((at.0 + f * (g.0 - at.0), at.1 + f * (g.1 - at.1))));
            }
            at = g;
        }
        (goals, worst)
    }

    fn length(start: (f64, f64), goals: &[(f64, f64)]) -> f64 {
        let mut at = start;
        goals
            .iter()
            .map(|&g| {
                let d = (g.0 - at.0).hypot(g.1 - at.1);
                at = g;
                d
            })
            .sum()
    }

    #[test]
    fn a_blind_arc_into_a_rock_is_driven_under_autonav() {
        let flat = |_: f64, _: f64| 0.0;
        // Heading north, a 20 m arc turning right by 30°: its end is (10.0, 2.68) m.
        let arc = DriveCommand::Arc { radius_m: 20.0, turn_deg: 30.0 };
        let end = arc_points((0.0, 0.0), 0.0, 20.0, 30f64.to_radians());
        let last = end.last().copied().unwrap();
        assert!((last.0 - 10.0).abs() < 1e-9 && (last.1 - 20.0 * (1.0 - 30f64.to_radians().cos())).abs() < 1e-9);
        // A rock beside the arc's corridor leaves it as it is ...
        let aside = [Hazard { north_m: 5.0, east_m: -3.0, radius_m: 0.3 }];
        assert_eq!(routed_commands(&[arc], (0.0, 0.0), 0.0, &aside, &flat), vec![arc]);
        // ... a rock on it (the arc passes (5.04, 0.64) m) makes it an AutoNav drive to its end.
        let on = [Hazard { north_m: 5.0, east_m: 0.7, radius_m: 0.3 }];
        match routed_commands(&[arc], (0.0, 0.0), 0.0, &on, &flat).as_slice() {
            [DriveCommand::AutoNav { north_m, east_m }] => {
                assert!((north_m - last.0).abs() < 0.3 && (east_m - last.1).abs() < 0.3, "({north_m}, {east_m})");
            }
            other => panic!("{other:?}"),
        }
        // Facing east, the same arc ends to the south-east.
        let east = arc_points((0.0, 0.0), std::f64::consts::FRAC_PI_2, 20.0, 30f64.to_radians());
        let e = east.last().copied().unwrap();
        assert!((e.0 + last.1).abs() < 1e-9 && (e.1 - last.0).abs() < 1e-9, "{e:?}");
    }

    #[test]
    fn autonav_legs_are_routed_round_a_steep_crater() {
        let start = (0.0, 0.0);
        // The straight line crosses the crater's floor and both walls.
        assert!(crater_slope_deg((35.0, 0.0)) > 30.0);
        let commands = routed_commands(
            &[DriveCommand::SunSighting, DriveCommand::AutoNav { north_m: 100.0, east_m: 0.0 }],
            start,
            0.0,
            &[],
            &crater_ground,
        );
        assert!(matches!(commands[0], DriveCommand::SunSighting));
        let (goals, worst) = goals_and_worst_slope(&commands[1..], start, true);
        assert!(goals.len() >= 2, "{goals:?}");
        assert_eq!(goals.last().copied(), Some((100.0, 0.0)));
        assert!(worst <= slopes::SLOPE_LIMIT_DEG, "{worst}° via {goals:?}");
        // Round the rim, not far out: the straight 100 m plus a few.
        let l = length(start, &goals);
        assert!(l < 115.0, "{l} m via {goals:?}");
        // Waypoints only where the route bends: none closer together than a few metres.
        let mut at = start;
        for &g in &goals {
            assert!((g.0 - at.0).hypot(g.1 - at.1) > 3.0, "{goals:?}");
            at = g;
        }

        // The same leg driven blind is routed the same way.
        let blind =
            routed_commands(&[DriveCommand::GoTo { north_m: 100.0, east_m: 0.0 }], start, 0.0, &[], &crater_ground);
        let (blind_goals, worst) = goals_and_worst_slope(&blind, start, false);
        assert!(worst <= slopes::SLOPE_LIMIT_DEG, "{worst}° via {blind_goals:?}");
        assert_eq!(blind_goals, goals);
    }

    #[test]
    fn a_goal_inside_a_crater_is_moved_out_to_its_rim() {
        let start = (0.0, 0.0);
        // The floor at the centre is gentle but ringed by steep walls.
        assert!(crater_slope_deg((50.0, 1.0)) < 3.0);
        let commands =
            routed_commands(&[DriveCommand::AutoNav { north_m: 50.0, east_m: 1.0 }], start, 0.0, &[], &crater_ground);
        let (goals, worst) = goals_and_worst_slope(&commands, start, true);
        assert!(worst <= slopes::SLOPE_LIMIT_DEG, "{worst}° via {goals:?}");
        let Some(&goal) = goals.last() else { panic!("no goal") };
        let r = (goal.0 - 50.0).hypot(goal.1);
        // Just outside the rim (radius 20 m), on the near side.
        assert!(r > 20.0 && r < 24.0, "goal {goal:?} at {r} m from the centre");
        assert!(goal.0 < 50.0, "{goal:?}");
    }

    /// A ridge 2 m high with 45° sides in a ring 24 m across round the origin, cut through to the
    /// east by a flat gap 3 m wide: the geometry that stranded the rover of `gusev-1km`, seed 303,
    /// on the floor of a small crater whose one gentle way out the slope map closes (the gap's
    /// middle cells are gentle, but next to the steep ends of the ridge).
    fn ringed_ground(n: f64, e: f64) -> f64 {
        if n.abs() <= 1.5 && e > 0.0 {
            return 0.0;
        }
        (2.0 - (n.hypot(e) - 12.0).abs()).max(0.0)
    }

    #[test]
    fn a_rover_hemmed_in_by_steep_ground_is_taken_out_through_the_gentle_gap() {
        let start = (0.0, 0.0);
        let goal = (60.0, 60.0);
        let commands = routed_commands(
            &[DriveCommand::AutoNav { north_m: goal.0, east_m: goal.1 }],
            start,
            0.0,
            &[],
            &ringed_ground,
        );
        let goals: Vec<(f64, f64)> = commands
            .iter()
            .map(|c| match *c {
                DriveCommand::AutoNav { north_m, east_m } => (north_m, east_m),
                other => panic!("unexpected command {other:?}"),
            })
            .collect();
        // The leg keeps its goal (the old planner moved it to the pocket's edge, (5, 5) m, and
        // the rover never left) ...
        assert_eq!(goals.last().copied(), Some(goal), "{goals:?}");
        // ... and leaves through the gap: no straight piece over ground steeper than the limit.
        let slope_deg = |p: (f64, f64)| {
            let d = 1e-3;
            let dn = (ringed_ground(p.0 + d, p.1) - ringed_ground(p.0 - d, p.1)) / (2.0 * d);
            let de = (ringed_ground(p.0, p.1 + d) - ringed_ground(p.0, p.1 - d)) / (2.0 * d);
            dn.hypot(de).atan().to_degrees()
        };
        let mut at = start;
        for &g in &goals {
            for s in 0..=1000 {
                let f = f64::from(s) / 1000.0;
                let p = (at.0 + f * (g.0 - at.0), at.1 + f * (g.1 - at.1));
                assert!(slope_deg(p) <= slopes::SLOPE_LIMIT_DEG, "{p:?} via {goals:?}");
            }
            at = g;
        }
        // The detour through the gap: about 14 m east, then on (85 m straight).
        let l = length(start, &goals);
        assert!(l < 95.0, "{l} m via {goals:?}");
    }

    #[test]
    fn gentle_ground_leaves_a_leg_as_planned() {
        // A plane of 12° and gentle waves: one goal, where it was.
        let ground = |n: f64, e: f64| n * 12f64.to_radians().tan() + 0.3 * (0.2 * e).sin();
        for goal in [(80.0, 30.0), (-40.0, 5.0)] {
            let commands = routed_commands(
                &[DriveCommand::AutoNav { north_m: goal.0, east_m: goal.1 }],
                (0.0, 0.0),
                0.0,
                &[],
                &ground,
            );
            assert!(
                matches!(commands[..], [DriveCommand::AutoNav { north_m, east_m }] if (north_m, east_m) == goal),
                "{commands:?}"
            );
        }
    }

    /// Diagnostic (`cargo test -p sim --lib diagnose_gusev_303 -- --ignored --nocapture`): the
    /// operators' routing of the legs of `gusev-1km`, seed 303, from site 7 on, each from where the
    /// rover truly stood (the truth of a run of the old planner: sites 7, 8, 9 and the later ones at
    /// site 9's place), with what the slope map shows.
    #[test]
    #[ignore = "diagnostic: generates the gusev-1km world"]
    fn diagnose_gusev_303_routing() {
        let scenario = Scenario::load("gusev-1km").unwrap().with_seed(303);
        let world = World::generate(&scenario.scene.world, derive_seed(scenario.seed, seeds::WORLD)).unwrap();
        let hazards = hazards_of(&world);
        let elevation = |n: f64, e: f64| world.terrain_elevation_m(n, e);
        let site9 = ((268.822_644_757_485_25, 460.958_305_331_630_87), 6.78);
        let legs: [((f64, f64), f64, Vec<DriveCommand>); 5] = [
            (
                (265.549_034_216_830_6, 464.522_806_012_231_5),
                -61.28,
                vec![
                    DriveCommand::Arc { radius_m: 25.0, turn_deg: 25.0 },
                    DriveCommand::AutoNav { north_m: 300.0, east_m: 550.0 },
                ],
            ),
            (
                (268.042_527_480_537_7, 460.874_843_969_279_14),
                8.07,
                vec![DriveCommand::AutoNav { north_m: 350.0, east_m: 610.0 }],
            ),
            (site9.0, site9.1, vec![DriveCommand::AutoNav { north_m: 380.0, east_m: 690.0 }]),
            (site9.0, site9.1, vec![DriveCommand::AutoNav { north_m: 430.0, east_m: 750.0 }]),
            (site9.0, site9.1, vec![DriveCommand::AutoNav { north_m: 470.0, east_m: 840.0 }]),
        ];
        for (from, heading_deg, commands) in legs {
            println!("=== leg from ({:.2}, {:.2}), heading {heading_deg}°: {commands:?}", from.0, from.1);
            let mut at = from;
            let mut heading = heading_deg.to_radians();
            for c in &commands {
                match *c {
                    DriveCommand::Arc { radius_m, turn_deg } => {
                        let path = arc_points(at, heading, radius_m, turn_deg.to_radians());
                        at = path.last().copied().unwrap_or(at);
                        heading += turn_deg.to_radians();
                        println!("arc ends at ({:.2}, {:.2}), heading {:.1}°", at.0, at.1, heading.to_degrees());
                    }
                    DriveCommand::AutoNav { north_m, east_m } => {
                        for line in slopes::explain(at, (north_m, east_m), &elevation, 20) {
                            println!("{line}");
                        }
                    }
                    _ => {}
                }
            }
            let routed = routed_commands(&commands, from, heading_deg.to_radians(), &hazards, &elevation);
            let mut p = from;
            for c in &routed {
                if let DriveCommand::AutoNav { north_m, east_m } | DriveCommand::GoTo { north_m, east_m } = *c {
                    let (d, goal) = ((north_m - p.0).hypot(east_m - p.1), leg_target(&commands).unwrap());
                    // The largest slope along the piece (Horn's gradient on 1 m posts), degrees.
                    let horn = |n: f64, e: f64| {
                        let z = |a: f64, b: f64| elevation(n + a, e + b);
                        let dn = (z(1.0, -1.0) + 2.0 * z(1.0, 0.0) + z(1.0, 1.0))
                            - (z(-1.0, -1.0) + 2.0 * z(-1.0, 0.0) + z(-1.0, 1.0));
                        let de = (z(-1.0, 1.0) + 2.0 * z(0.0, 1.0) + z(1.0, 1.0))
                            - (z(-1.0, -1.0) + 2.0 * z(0.0, -1.0) + z(1.0, -1.0));
                        (dn / 8.0).hypot(de / 8.0).atan().to_degrees()
                    };
                    let steps = (d / 0.25).ceil().max(1.0) as usize;
                    let worst = (0..=steps)
                        .map(|k| {
                            let f = k as f64 / steps as f64;
                            horn(p.0 + f * (north_m - p.0), p.1 + f * (east_m - p.1))
                        })
                        .fold(0.0, f64::max);
                    println!(
                        "  {c:?}: {d:.1} m (slope to {worst:.1}°), then {:.1} m from the leg's goal",
                        (north_m - goal.0).hypot(east_m - goal.1)
                    );
                    p = (north_m, east_m);
                } else {
                    println!("  {c:?}");
                }
            }
        }
        // The legs chained as a new run would drive them if each ended at its last goal.
        let (mut at, mut heading) = ((265.549_034_216_830_6, 464.522_806_012_231_5), -61.28f64.to_radians());
        println!("=== chained from site 7");
        for leg in scenario.scene.traverse.iter().flat_map(|s| s.legs.iter()).skip(7) {
            let routed = routed_commands(&leg.commands, at, heading, &hazards, &elevation);
            let goal = leg_target(&leg.commands).unwrap();
            let mut length = 0.0;
            for c in &routed {
                if let DriveCommand::AutoNav { north_m, east_m } | DriveCommand::GoTo { north_m, east_m } = *c {
                    length += (north_m - at.0).hypot(east_m - at.1);
                    heading = (east_m - at.1).atan2(north_m - at.0);
                    at = (north_m, east_m);
                }
            }
            let pieces = routed.iter().filter(|c| matches!(c, DriveCommand::AutoNav { .. })).count();
            println!(
                "  to ({:.0}, {:.0}): {pieces} pieces, {length:.1} m, ends ({:.1}, {:.1}), {:.1} m from the goal",
                goal.0,
                goal.1,
                at.0,
                at.1,
                (at.0 - goal.0).hypot(at.1 - goal.1)
            );
        }
    }

    #[test]
    fn a_goal_deep_in_a_wide_crater_is_moved_to_the_rim_nearest_it() {
        // A degraded crater 200 m across (20 m deep, walls to 27° near the rim) centred at the
        // origin; the rover on the plain to the west, the goal on the floor 70 m short of the
        // northern rim. The rim nearest the goal is off the leg's first map (40 m round it), whose
        // nearest reachable place is 83 m from the goal, to the north-west.
        let ground = |n: f64, e: f64| {
            let x = n.hypot(e) / 100.0;
            if x < 1.0 { -20.0 * (1.0 - ((x - 0.2).max(0.0) / 0.8).powi(2)) } else { 0.0 }
        };
        let start = (0.0, -150.0);
        let goal = (30.0, 0.0);
        let commands =
            routed_commands(&[DriveCommand::AutoNav { north_m: goal.0, east_m: goal.1 }], start, 0.0, &[], &ground);
        let Some(DriveCommand::AutoNav { north_m, east_m }) = commands.last().copied() else { panic!("{commands:?}") };
        let r = north_m.hypot(east_m);
        let moved = (north_m - goal.0).hypot(east_m - goal.1);
        assert!(r > 100.0 && north_m > 90.0 && moved < 78.0, "goal moved to ({north_m}, {east_m}), {moved} m");
    }
}
