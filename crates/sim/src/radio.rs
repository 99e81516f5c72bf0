//! Radio tracking of the rover's radios as the world does it, and the tables a navigation team
//! would be given (`dataset::radio`).
//!
//! The truth: Earth (Earth–Moon barycentre from JPL's approximate Keplerian elements, Standish,
//! 1800–2050 table, plus the Earth's monthly wobble about it on a circular lunar orbit) and Mars
//! from the same table; the DSN 70-m antennas (DSS-14 Goldstone, DSS-43 Canberra, DSS-63 Madrid) at
//! their published Earth-fixed coordinates on an Earth that turns by the Earth rotation angle of UT1
//! (precession, nutation and polar motion neglected — the dataset's convention says so, so the
//! estimator shares it); Mars turning by the scenario's rotation model *plus a true error drawn from
//! the model's stated uncertainty*; an Odyssey-like orbiter integrated (RK4, 10 s) with Mars's
//! point mass and J2 about the true pole. Light time is iterated on both legs. Two-way X-band
//! Doppler (7.2 GHz up, 880/749) and range to the station that sees Mars longest in each planned
//! sol, with white noise, a per-pass solar-plasma bias and a correlated plasma walk, and a
//! troposphere (Chao dry and wet mapping, a drawn wet zenith delay) that the estimator only
//! approximates; UHF two-way Doppler (437.1 MHz forward, 147/160) to the orbiter.
//!
//! What goes into the dataset: the observables, the station coordinates, the Earth and Mars
//! ephemerides with an error drawn at `mars_ephemeris_sigma_m` (nearly constant over a few sols: a
//! constant vector plus a slow drift), and the orbiter's states with a per-sol RTN error of
//! `orbiter_ephemeris_sigma_m` plus a once-per-revolution term. Neglected everywhere: relativity
//! (Shapiro delay, the TDB–TT difference in the Earth rotation), the ionosphere, antenna offsets.

use dataset::radio::{
    C_M_S, LinkKind, LinkRecord, OrbiterRecord, PassRecord, RadioTracking, RadioTruth, RotationUncertainty,
    StateRecord, StationRecord, TrackingRecord,
};
use mars_frames::rotation::RotationModel;
use nalgebra::Vector3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

/// Astronomical unit, m.
const AU_M: f64 = 1.495_978_707e11;
/// Obliquity of the ecliptic at J2000, degrees.
const OBLIQUITY_DEG: f64 = 23.439_28;
/// Mars GM, m³/s².
pub const MARS_GM: f64 = 4.282_837e13;
/// Mars J2.
const MARS_J2: f64 = 1.960_45e-3;
/// Mars reference radius of J2, m.
const MARS_J2_RADIUS_M: f64 = 3_396_200.0;
/// A Mars solar day, s.
pub const SOL_S: f64 = 88_775.244;
/// X-band uplink, Hz.
pub const XBAND_UP_HZ: f64 = 7.2e9;
/// UHF forward (orbiter → rover), Hz.
pub const UHF_UP_HZ: f64 = 437.1e6;

/// The radio plan of a scenario: which passes on which sol, and the error model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RadioPlan {
    /// Sols with tracking.
    pub sols: Vec<RadioSol>,
    /// Error model.
    #[serde(default)]
    pub noise: RadioNoise,
}

/// The tracking of one sol.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RadioSol {
    /// Sol (landing is sol 1).
    pub sol: u32,
    /// Number of X-band Doppler passes (the longest views, one station each).
    #[serde(default)]
    pub xband_passes: u32,
    /// Range points in the X-band passes (every 10 min).
    #[serde(default)]
    pub range: bool,
    /// Number of UHF passes of the orbiter.
    #[serde(default)]
    pub uhf_passes: u32,
}

/// The radio error model.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RadioNoise {
    /// X-band Doppler white noise (60 s), mm/s of range rate.
    pub doppler_sigma_mm_s: f64,
    /// Range white noise, m.
    pub range_sigma_m: f64,
    /// UHF Doppler white noise (10 s), Hz.
    pub uhf_sigma_hz: f64,
    /// 1-σ of the Earth–Mars ephemeris error, m.
    pub mars_ephemeris_sigma_m: f64,
    /// 1-σ (3-D) of the orbiter ephemeris error, m.
    pub orbiter_ephemeris_sigma_m: f64,
    /// Solar plasma: per-pass range-rate bias, mm/s.
    pub plasma_bias_mm_s: f64,
    /// Solar plasma: correlated range-rate walk (5 min correlation), mm/s.
    pub plasma_walk_mm_s: f64,
    /// 1-σ of the wet zenith delay about its 0.12 m mean, m.
    pub wet_zenith_sigma_m: f64,
    /// The rotation model's stated uncertainty; the truth differs from the model by a draw from it.
    pub rotation_pole_deg: f64,
    /// Prime-meridian uncertainty at J2000, degrees.
    pub rotation_prime_meridian_deg: f64,
    /// Rotation-rate uncertainty, degrees per day.
    pub rotation_rate_deg_per_day: f64,
    /// Lowest elevation of a pass (station and rover), degrees.
    pub min_elevation_deg: f64,
}

impl Default for RadioNoise {
    fn default() -> Self {
        Self {
            doppler_sigma_mm_s: 0.1,
            range_sigma_m: 1.0,
            uhf_sigma_hz: 0.02,
            mars_ephemeris_sigma_m: 15.0,
            orbiter_ephemeris_sigma_m: 10.0,
            plasma_bias_mm_s: 0.03,
            plasma_walk_mm_s: 0.02,
            wet_zenith_sigma_m: 0.05,
            rotation_pole_deg: 2.0e-5,
            rotation_prime_meridian_deg: 2.0e-5,
            rotation_rate_deg_per_day: 1.0e-9,
            min_elevation_deg: 15.0,
        }
    }
}

/// Standish's elements (J2000 ecliptic) and their rates per century: a (AU), e, I, L, ϖ, Ω (deg).
type Elements = ([f64; 6], [f64; 6]);
const EMB: Elements = (
    [1.000_002_61, 0.016_711_23, -0.000_015_31, 100.464_571_66, 102.937_681_93, 0.0],
    [0.000_005_62, -0.000_043_92, -0.012_946_68, 35_999.372_449_81, 0.323_273_64, 0.0],
);
const MARS: Elements = (
    [1.523_710_34, 0.093_394_10, 1.849_691_42, -4.553_432_05, -23.943_629_59, 49.559_538_91],
    [0.000_018_47, 0.000_078_82, -0.008_131_31, 19_140.302_684_99, 0.444_410_88, -0.292_573_43],
);

fn kepler_equatorial(el: &Elements, tdb_s: f64) -> Vector3<f64> {
    let t = tdb_s / (36_525.0 * 86_400.0);
    let v: Vec<f64> = (0..6).map(|k| el.0[k] + el.1[k] * t).collect();
    let (a, e) = (v[0] * AU_M, v[1]);
    let (i, l, varpi, node) = (v[2].to_radians(), v[3].to_radians(), v[4].to_radians(), v[5].to_radians());
    let omega = varpi - node;
    let m = (l - varpi).rem_euclid(std::f64::consts::TAU);
    let mut big_e = m + e * m.sin();
    for _ in 0..8 {
        big_e -= (big_e - e * big_e.sin() - m) / (1.0 - e * big_e.cos());
    }
    let (xp, yp) = (a * (big_e.cos() - e), a * (1.0 - e * e).sqrt() * big_e.sin());
    let (so, co) = omega.sin_cos();
    let (sn, cn) = node.sin_cos();
    let (si, ci) = i.sin_cos();
    let x = (co * cn - so * sn * ci) * xp + (-so * cn - co * sn * ci) * yp;
    let y = (co * sn + so * cn * ci) * xp + (-so * sn + co * cn * ci) * yp;
    let z = (so * si) * xp + (co * si) * yp;
    let (se, ce) = OBLIQUITY_DEG.to_radians().sin_cos();
    Vector3::new(x, ce * y - se * z, se * y + ce * z)
}

/// True heliocentric ICRF position of Earth, m.
pub fn earth_position(tdb_s: f64) -> Vector3<f64> {
    let t = tdb_s / (36_525.0 * 86_400.0);
    let lambda = (218.316 + 481_267.881 * t).to_radians();
    let moon_ecl = Vector3::new(lambda.cos(), lambda.sin(), 0.0) * 3.844e8;
    let (se, ce) = OBLIQUITY_DEG.to_radians().sin_cos();
    let moon = Vector3::new(moon_ecl.x, ce * moon_ecl.y, se * moon_ecl.y);
    kepler_equatorial(&EMB, tdb_s) - moon * 0.012_150_585
}

/// True heliocentric ICRF position of Mars, m.
pub fn mars_position(tdb_s: f64) -> Vector3<f64> {
    kepler_equatorial(&MARS, tdb_s)
}

fn velocity(f: impl Fn(f64) -> Vector3<f64>, t: f64) -> Vector3<f64> {
    (f(t + 100.0) - f(t - 100.0)) / 200.0
}

/// The Earth rotation angle (IERS 2003) at `tdb_s`, with UT1 = TDB − 32.184 s − ΔAT + `dut1_s`
/// (TDB − TT neglected): the convention of `dataset::radio`.
pub fn earth_rotation_angle(tdb_s: f64, dut1_s: f64) -> f64 {
    let leap = mars_frames::time::epoch_from_tdb_seconds(tdb_s)
        .map(|e| (tdb_s - (e.to_mjd_utc_days() - 51_544.5) * 86_400.0 - 32.184).round())
        .unwrap_or(32.0);
    let du = (tdb_s - 32.184 - leap + dut1_s) / 86_400.0;
    std::f64::consts::TAU * (0.779_057_273_264 + 0.002_737_811_911_354_48 * du + du.rem_euclid(1.0)).rem_euclid(1.0)
}

/// The DSN stations: id and Earth-fixed position, m.
pub const DSN: [(&str, [f64; 3]); 3] = [
    ("DSS-14", [-2_353_621.420, -4_641_341.472, 3_677_052.318]),
    ("DSS-43", [-4_460_894.917, 2_682_361.507, -3_674_748.152]),
    ("DSS-63", [4_849_092.518, -360_180.348, 4_115_109.251]),
];

fn station_icrf(itrf: &[f64; 3], tdb_s: f64, dut1_s: f64) -> Vector3<f64> {
    let (s, c) = earth_rotation_angle(tdb_s, dut1_s).sin_cos();
    Vector3::new(c * itrf[0] - s * itrf[1], s * itrf[0] + c * itrf[1], itrf[2])
}

/// What the radio simulation needs of the rest of the simulation.
pub struct RadioInput<'a> {
    /// Landing, TDB seconds.
    pub landing_tdb_s: f64,
    /// The rotation model the dataset names.
    pub model: &'a RotationModel,
    /// The rover antenna's true body-fixed position at a time, `None` while it drives.
    pub antenna_mbf: &'a dyn Fn(f64) -> Option<Vector3<f64>>,
    /// The seed of the radio draws.
    pub seed: u64,
}

/// The simulated tracking: the dataset section (file names filled in), its tables and the truth.
#[derive(Debug, Clone, PartialEq)]
pub struct RadioOutput {
    /// The manifest section.
    pub section: RadioTracking,
    /// Observables.
    pub tracking: Vec<TrackingRecord>,
    /// Tabulated Earth.
    pub earth: Vec<StateRecord>,
    /// Tabulated Mars (with its error).
    pub mars: Vec<StateRecord>,
    /// Tabulated orbiter (with its error).
    pub orbiter: Vec<StateRecord>,
    /// Truth.
    pub truth: RadioTruth,
}

impl RadioOutput {
    /// Writes the files into a dataset being written; returns the truth file's name.
    pub fn write(&self, writer: &dataset::DatasetWriter) -> Result<String, dataset::DatasetError> {
        use dataset::radio::{ephemeris_to_csv, tracking_to_csv};
        writer.write_file(&self.section.tracking, tracking_to_csv(&self.tracking).as_bytes())?;
        writer.write_file(&self.section.earth_ephemeris, ephemeris_to_csv(&self.earth).as_bytes())?;
        writer.write_file(&self.section.mars_ephemeris, ephemeris_to_csv(&self.mars).as_bytes())?;
        if let Some(o) = self.section.orbiters.first() {
            writer.write_file(&o.ephemeris, ephemeris_to_csv(&self.orbiter).as_bytes())?;
        }
        let text = ron::ser::to_string_pretty(&self.truth, ron::ser::PrettyConfig::new())
            .map_err(|e| dataset::DatasetError::Ron { file: "truth/radio.ron".into(), message: e.to_string() })?;
        writer.write_file("truth/radio.ron", text.as_bytes())?;
        Ok("truth/radio.ron".into())
    }
}

/// The orbiter's true trajectory: RK4 states every `STEP_S`, Hermite between them.
struct Orbit {
    t0: f64,
    states: Vec<(Vector3<f64>, Vector3<f64>)>,
}

const STEP_S: f64 = 10.0;

impl Orbit {
    fn integrate(t0: f64, t1: f64, r0: Vector3<f64>, v0: Vector3<f64>, pole: Vector3<f64>) -> Self {
        let acc = |r: &Vector3<f64>| -> Vector3<f64> {
            let rn = r.norm();
            let z = r.dot(&pole);
            let k = 1.5 * MARS_J2 * MARS_GM * MARS_J2_RADIUS_M.powi(2) / rn.powi(5);
            -r * (MARS_GM / rn.powi(3)) + (r * (5.0 * z * z / (rn * rn) - 1.0) - pole * (2.0 * z)) * k
        };
        let n = ((t1 - t0) / STEP_S).ceil() as usize + 2;
        let mut states = Vec::with_capacity(n);
        let (mut r, mut v) = (r0, v0);
        for _ in 0..n {
            states.push((r, v));
            let h = STEP_S;
            let (k1r, k1v) = (v, acc(&r));
            let (k2r, k2v) = (v + k1v * (h / 2.0), acc(&(r + k1r * (h / 2.0))));
            let (k3r, k3v) = (v + k2v * (h / 2.0), acc(&(r + k2r * (h / 2.0))));
            let (k4r, k4v) = (v + k3v * h, acc(&(r + k3r * h)));
            r += (k1r + k2r * 2.0 + k3r * 2.0 + k4r) * (h / 6.0);
            v += (k1v + k2v * 2.0 + k3v * 2.0 + k4v) * (h / 6.0);
        }
        Self { t0, states }
    }

    fn at(&self, t: f64) -> (Vector3<f64>, Vector3<f64>) {
        let x = ((t - self.t0) / STEP_S).clamp(0.0, (self.states.len() - 2) as f64);
        let k = (x.floor() as usize).min(self.states.len() - 2);
        hermite(&self.states[k], &self.states[k + 1], x - k as f64, STEP_S)
    }
}

/// Cubic Hermite between two states `h` seconds apart, at fraction `s`: position and velocity.
pub fn hermite(
    a: &(Vector3<f64>, Vector3<f64>),
    b: &(Vector3<f64>, Vector3<f64>),
    s: f64,
    h: f64,
) -> (Vector3<f64>, Vector3<f64>) {
    let (s2, s3) = (s * s, s * s * s);
    let p = a.0 * (2.0 * s3 - 3.0 * s2 + 1.0)
        + a.1 * (h * (s3 - 2.0 * s2 + s))
        + b.0 * (-2.0 * s3 + 3.0 * s2)
        + b.1 * (h * (s3 - s2));
    let v = a.0 * ((6.0 * s2 - 6.0 * s) / h)
        + a.1 * (3.0 * s2 - 4.0 * s + 1.0)
        + b.0 * ((-6.0 * s2 + 6.0 * s) / h)
        + b.1 * (3.0 * s2 - 2.0 * s);
    (p, v)
}

fn chao(e: f64, a: f64, b: f64) -> f64 {
    1.0 / (e.sin() + a / (e.tan() + b))
}

fn gauss(rng: &mut ChaCha8Rng) -> f64 {
    StandardNormal.sample(rng)
}

fn rotation_axes(pole: &Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
    let x = Vector3::z().cross(pole).normalize();
    (x, pole.cross(&x))
}

struct World {
    truth_rotation: RotationModel,
    orbit: Orbit,
    wet_zenith_m: f64,
}

impl World {
    fn lander_icrf(&self, t: f64, p_mbf: &Vector3<f64>) -> Vector3<f64> {
        let e = mars_frames::time::epoch_from_tdb_seconds(t).unwrap_or_else(|_| mars_frames::time::j2000_tdb());
        self.truth_rotation.m_mbf_icrf(e).transpose() * p_mbf
    }

    fn mars_up_at_lander(&self, t: f64, p_mbf: &Vector3<f64>, target_icrf: &Vector3<f64>) -> f64 {
        let up = self.lander_icrf(t, p_mbf).normalize();
        (target_icrf.normalize().dot(&up)).asin()
    }

    /// Round-trip light time (s) of a signal received at a station at `t`, and the elevations.
    fn xband_round_trip(&self, t: f64, station: &[f64; 3], p_mbf: &Vector3<f64>) -> (f64, f64, f64) {
        let sta = |t: f64| earth_position(t) + station_icrf(station, t, 0.0);
        let lander = |t: f64| mars_position(t) + self.lander_icrf(t, p_mbf);
        let r_rx = sta(t);
        let mut tb = t - (r_rx - lander(t)).norm() / C_M_S;
        for _ in 0..4 {
            tb = t - (r_rx - lander(tb)).norm() / C_M_S;
        }
        let r_b = lander(tb);
        let down = (r_rx - r_b).norm();
        let mut tt = tb - down / C_M_S;
        for _ in 0..4 {
            tt = tb - (r_b - sta(tt)).norm() / C_M_S;
        }
        let up = (r_b - sta(tt)).norm();
        let el_station = ((r_b - r_rx).normalize().dot(&station_icrf(station, t, 0.0).normalize())).asin();
        let el_rover = self.mars_up_at_lander(tb, p_mbf, &(r_rx - r_b));
        let tropo =
            |e: f64| 2.30 * chao(e.max(0.05), 0.00143, 0.0445) + self.wet_zenith_m * chao(e.max(0.05), 0.00035, 0.017);
        let delay = 2.0 * tropo(el_station);
        ((up + down + delay) / C_M_S, el_station, el_rover)
    }

    fn uhf_round_trip(&self, t: f64, p_mbf: &Vector3<f64>) -> (f64, f64) {
        let lander = |t: f64| self.lander_icrf(t, p_mbf);
        let orb = |t: f64| self.orbit.at(t).0;
        let r_rx = orb(t);
        let mut tb = t;
        for _ in 0..4 {
            tb = t - (r_rx - lander(tb)).norm() / C_M_S;
        }
        let r_b = lander(tb);
        let down = (r_rx - r_b).norm();
        let mut tt = tb;
        for _ in 0..4 {
            tt = tb - (r_b - orb(tt)).norm() / C_M_S;
        }
        let up = (r_b - orb(tt)).norm();
        ((up + down) / C_M_S, self.mars_up_at_lander(tb, p_mbf, &(r_rx - r_b)))
    }
}

/// Simulates the tracking of `plan`.
pub fn simulate_radio(plan: &RadioPlan, input: &RadioInput<'_>) -> RadioOutput {
    let noise = plan.noise;
    let mut rng = ChaCha8Rng::seed_from_u64(input.seed);
    let mut truth_rotation = input.model.clone();
    let rot_err = [
        noise.rotation_pole_deg * gauss(&mut rng),
        noise.rotation_pole_deg * gauss(&mut rng),
        noise.rotation_prime_meridian_deg * gauss(&mut rng),
        noise.rotation_rate_deg_per_day * gauss(&mut rng),
    ];
    truth_rotation.pole_ra_deg[0] += rot_err[0];
    truth_rotation.pole_dec_deg[0] += rot_err[1];
    truth_rotation.prime_meridian_deg[0] += rot_err[2];
    truth_rotation.prime_meridian_deg[1] += rot_err[3];
    let last_sol = plan.sols.iter().map(|s| s.sol).max().unwrap_or(1);
    let t_start = input.landing_tdb_s;
    let t_end = input.landing_tdb_s + f64::from(last_sol) * SOL_S + 3600.0;
    let epoch0 = mars_frames::time::epoch_from_tdb_seconds(t_start).unwrap_or_else(|_| mars_frames::time::j2000_tdb());
    let o = truth_rotation.orientation(epoch0);
    let pole = Vector3::new(
        o.pole_dec_rad.cos() * o.pole_ra_rad.cos(),
        o.pole_dec_rad.cos() * o.pole_ra_rad.sin(),
        o.pole_dec_rad.sin(),
    );
    // Odyssey-like: 400 km circular, inclination 93°, random node and phase.
    let (ex, ey) = rotation_axes(&pole);
    let node = std::f64::consts::TAU * (0.5 + 0.5 * gauss(&mut rng).tanh());
    let phase = std::f64::consts::TAU * (0.5 + 0.5 * gauss(&mut rng).tanh());
    let a = 3_396_200.0 + 400_000.0;
    let inc = 93.0_f64.to_radians();
    let n_hat = ex * node.cos() + ey * node.sin();
    let m_hat = (pole.cross(&n_hat)) * inc.cos() + pole * inc.sin();
    let r0 = (n_hat * phase.cos() + m_hat * phase.sin()) * a;
    let v0 = (-n_hat * phase.sin() + m_hat * phase.cos()) * (MARS_GM / a).sqrt();
    let orbit = Orbit::integrate(t_start - 600.0, t_end, r0, v0, pole);
    let world = World { truth_rotation, orbit, wet_zenith_m: 0.12 + noise.wet_zenith_sigma_m * gauss(&mut rng) };
    let min_el = noise.min_elevation_deg.to_radians();
    let xlink = LinkRecord { band: "xband".into(), uplink_hz: XBAND_UP_HZ, turnaround: [880.0, 749.0] };
    let ulink = LinkRecord { band: "uhf".into(), uplink_hz: UHF_UP_HZ, turnaround: [147.0, 160.0] };
    let (xf, uf) = (xlink.downlink_hz(), ulink.downlink_hz());
    let mut tracking = Vec::new();
    let mut passes: Vec<PassRecord> = Vec::new();
    let mut antenna = Vec::new();
    for sol_plan in &plan.sols {
        let s0 = input.landing_tdb_s + f64::from(sol_plan.sol.saturating_sub(1)) * SOL_S;
        let s1 = s0 + SOL_S;
        // X-band: the windows when a station sees Mars and the rover sees Earth, at rest.
        let mut windows: Vec<(f64, f64, usize, Vector3<f64>)> = Vec::new();
        for (k, (_, pos)) in DSN.iter().enumerate() {
            let mut open: Option<(f64, Vector3<f64>)> = None;
            let mut t = s0.max(input.landing_tdb_s + 60.0);
            while t < s1 {
                let at = (input.antenna_mbf)(t);
                let ok = at.is_some_and(|p| {
                    let (_, es, er) = world.xband_round_trip(t, pos, &p);
                    es > min_el && er > min_el
                }) && open.is_none_or(|(_, p0)| at.is_some_and(|p| (p - p0).norm() < 1e-6));
                match (ok, open) {
                    (true, None) => open = at.map(|p| (t, p)),
                    (false, Some((t0, p))) => {
                        windows.push((t0, t - 60.0, k, p));
                        open = None;
                    }
                    _ => {}
                }
                t += 60.0;
            }
            if let Some((t0, p)) = open {
                windows.push((t0, t - 60.0, k, p));
            }
        }
        windows.sort_by(|a, b| (b.1 - b.0).total_cmp(&(a.1 - a.0)));
        for &(w0, w1, k, p) in windows.iter().take(sol_plan.xband_passes as usize) {
            let id = passes.len() as u32;
            passes.push(PassRecord {
                id,
                sol: sol_plan.sol,
                band: "xband".into(),
                station: DSN[k].0.into(),
                start_tdb_s: w0 + 60.0,
                end_tdb_s: w1,
            });
            antenna.push((id, [p.x, p.y, p.z]));
            let bias = noise.plasma_bias_mm_s * 1e-3 * gauss(&mut rng);
            let mut walk = 0.0;
            let phi = (-60.0_f64 / 300.0).exp();
            let mut t = w0 + 60.0;
            let mut n = 0;
            while t <= w1 + 1e-6 {
                walk = phi * walk + (1.0 - phi * phi).sqrt() * noise.plasma_walk_mm_s * 1e-3 * gauss(&mut rng);
                let (tau1, _, _) = world.xband_round_trip(t, &DSN[k].1, &p);
                let (tau0, _, _) = world.xband_round_trip(t - 60.0, &DSN[k].1, &p);
                let err = bias + walk + noise.doppler_sigma_mm_s * 1e-3 * gauss(&mut rng);
                let sigma_hz = xf * 2.0 * noise.doppler_sigma_mm_s * 1e-3 / C_M_S;
                let value = xf * (tau1 - tau0) / 60.0 + xf * 2.0 * err / C_M_S;
                tracking.push(TrackingRecord {
                    tdb_s: t,
                    pass: id,
                    kind: LinkKind::XbandDoppler,
                    count_s: 60.0,
                    value,
                    sigma: sigma_hz,
                });
                if sol_plan.range && n % 10 == 5 {
                    let range = C_M_S * tau1 / 2.0 + noise.range_sigma_m * gauss(&mut rng);
                    tracking.push(TrackingRecord {
                        tdb_s: t,
                        pass: id,
                        kind: LinkKind::XbandRange,
                        count_s: 0.0,
                        value: range,
                        sigma: noise.range_sigma_m,
                    });
                }
                n += 1;
                t += 60.0;
            }
        }
        // UHF: the first views of the orbiter above the mask, at rest, at least 5 min long.
        let mut made = 0;
        let mut t = s0.max(input.landing_tdb_s + 60.0);
        let mut open: Option<(f64, Vector3<f64>)> = None;
        while t < s1 && made < sol_plan.uhf_passes {
            let at = (input.antenna_mbf)(t);
            let ok = at.is_some_and(|p| world.uhf_round_trip(t, &p).1 > min_el)
                && open.is_none_or(|(_, p0)| at.is_some_and(|p| (p - p0).norm() < 1e-6));
            if ok && open.is_none() {
                open = at.map(|p| (t, p));
            } else if !ok && let Some((w0, p)) = open {
                open = None;
                if t - w0 >= 300.0 {
                    let id = passes.len() as u32;
                    passes.push(PassRecord {
                        id,
                        sol: sol_plan.sol,
                        band: "uhf".into(),
                        station: "odyssey".into(),
                        start_tdb_s: w0 + 10.0,
                        end_tdb_s: t - 10.0,
                    });
                    antenna.push((id, [p.x, p.y, p.z]));
                    made += 1;
                    let bias = 0.005 * gauss(&mut rng);
                    let mut tr = w0 + 10.0;
                    while tr <= t - 10.0 + 1e-6 {
                        let (tau1, _) = world.uhf_round_trip(tr, &p);
                        let (tau0, _) = world.uhf_round_trip(tr - 10.0, &p);
                        let value = uf * (tau1 - tau0) / 10.0 + bias + noise.uhf_sigma_hz * gauss(&mut rng);
                        tracking.push(TrackingRecord {
                            tdb_s: tr,
                            pass: id,
                            kind: LinkKind::UhfDoppler,
                            count_s: 10.0,
                            value,
                            sigma: noise.uhf_sigma_hz,
                        });
                        tr += 10.0;
                    }
                }
            }
            t += 10.0;
        }
    }
    tracking.sort_by(|a, b| a.tdb_s.total_cmp(&b.tdb_s));
    // Tables: Earth exact, Mars with a nearly constant error, every 1800 s.
    let u0 = (mars_position(t_start) - earth_position(t_start)).normalize();
    let (p1, p2) = rotation_axes(&u0);
    let mars_err0 = (u0 * gauss(&mut rng) + p1 * gauss(&mut rng) + p2 * gauss(&mut rng)) * noise.mars_ephemeris_sigma_m;
    let mars_drift = u0 * (0.5 * gauss(&mut rng) / SOL_S);
    let mut earth = Vec::new();
    let mut mars = Vec::new();
    let mut t = (t_start / 1800.0).floor() * 1800.0 - 3600.0;
    while t <= t_end + 3600.0 {
        let (pe, ve) = (earth_position(t), velocity(earth_position, t));
        let (pm, vm) =
            (mars_position(t) + mars_err0 + mars_drift * (t - t_start), velocity(mars_position, t) + mars_drift);
        earth.push(StateRecord { tdb_s: t, position_m: pe.into(), velocity_m_s: ve.into() });
        mars.push(StateRecord { tdb_s: t, position_m: pm.into(), velocity_m_s: vm.into() });
        t += 1800.0;
    }
    // The orbiter, every 20 s around the UHF passes, with a per-sol RTN error and a once-per-rev term.
    let mut orbiter = Vec::new();
    let sol_err: Vec<(u32, [f64; 3])> = plan
        .sols
        .iter()
        .map(|s| (s.sol, [0; 3].map(|_| noise.orbiter_ephemeris_sigma_m / 3f64.sqrt() * gauss(&mut rng))))
        .collect();
    let rev_amp = 0.2 * noise.orbiter_ephemeris_sigma_m * gauss(&mut rng);
    for p in passes.iter().filter(|p| p.band == "uhf") {
        let err = sol_err.iter().find(|(s, _)| *s == p.sol).map_or([0.0; 3], |e| e.1);
        let mut t = ((p.start_tdb_s - 600.0) / 20.0).floor() * 20.0;
        while t <= p.end_tdb_s + 600.0 {
            if orbiter.last().is_none_or(|s: &StateRecord| s.tdb_s < t) {
                let (r, v) = world.orbit.at(t);
                let rh = r.normalize();
                let nh = r.cross(&v).normalize();
                let th = nh.cross(&rh);
                let rev = rev_amp * ((t - t_start) * (MARS_GM / a.powi(3)).sqrt()).sin();
                let d = rh * err[0] + th * (err[1] + rev) + nh * err[2];
                orbiter.push(StateRecord { tdb_s: t, position_m: (r + d).into(), velocity_m_s: v.into() });
            }
            t += 20.0;
        }
    }
    let section = RadioTracking {
        tracking: "radio/tracking.csv".into(),
        earth_ephemeris: "radio/earth.csv".into(),
        mars_ephemeris: "radio/mars.csv".into(),
        ephemeris_range_sigma_m: noise.mars_ephemeris_sigma_m,
        ut1_minus_utc_s: 0.0,
        stations: DSN
            .iter()
            .map(|(id, p)| StationRecord {
                id: (*id).into(),
                position_m: *p,
                min_elevation_deg: noise.min_elevation_deg,
            })
            .collect(),
        orbiters: vec![OrbiterRecord {
            id: "odyssey".into(),
            ephemeris: "radio/odyssey.csv".into(),
            ephemeris_sigma_m: noise.orbiter_ephemeris_sigma_m,
        }],
        links: vec![xlink, ulink],
        rotation_uncertainty: RotationUncertainty {
            pole_ra_deg: noise.rotation_pole_deg,
            pole_dec_deg: noise.rotation_pole_deg,
            prime_meridian_deg: noise.rotation_prime_meridian_deg,
            rate_deg_per_day: noise.rotation_rate_deg_per_day,
        },
        passes,
    };
    RadioOutput {
        section,
        tracking,
        earth,
        mars,
        orbiter,
        truth: RadioTruth { antenna_mbf_m: antenna, rotation_error: rot_err, mars_ephemeris_error_m: mars_err0.into() },
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn earth_mars_distance_and_orbit_period_are_physical() {
        // 2004-01-04: Mars was about 1.0–1.1 AU from Earth (opposition was August 2003 at 0.37 AU).
        let t = 126_462_964.0;
        let d = (mars_position(t) - earth_position(t)).norm() / AU_M;
        assert!((0.9..1.2).contains(&d), "Earth–Mars {d} AU");
        let r_earth = earth_position(t).norm() / AU_M;
        assert!((0.98..1.0).contains(&r_earth), "Earth at {r_earth} AU in January (perihelion)");
        // A 400 km circular orbit returns to its start within one period of ~1.97 h.
        let pole = Vector3::z();
        let a = 3_796_200.0;
        let period = std::f64::consts::TAU * (a * a * a / MARS_GM).sqrt();
        assert!((period / 3600.0 - 1.97).abs() < 0.02, "{period}");
        let o = Orbit::integrate(
            0.0,
            period,
            Vector3::new(a, 0.0, 0.0),
            Vector3::new(0.0, 0.0, (MARS_GM / a).sqrt()),
            pole,
        );
        let (r, _) = o.at(period);
        // J2 moves a polar orbit's return point by kilometres at most, not hundreds.
        assert!((r - Vector3::new(a, 0.0, 0.0)).norm() < 30_000.0, "{}", (r - Vector3::new(a, 0.0, 0.0)).norm());
        assert!((r.norm() - a).abs() < 20_000.0);
    }
}
