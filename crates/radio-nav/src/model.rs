//! The observation model the estimator assumes: tabulated ephemerides (cubic Hermite between
//! states), Earth stations turned by the Earth rotation angle (the dataset's convention), Mars
//! turned by the dataset's rotation model (perturbed by the consider parameters), light time iterated
//! on both legs, a troposphere of 2.4 m zenith with the Chao dry mapping (the world's differs: its
//! error is a consider parameter of the solution, mapped with Chao's wet mapping).

use dataset::radio::{C_M_S, LinkKind, RadioData, StateRecord, TrackingRecord};
use mars_frames::rotation::RotationModel;
use nalgebra::Vector3;

use crate::error::{RadioNavError, Result};

/// Zenith troposphere delay the estimator assumes, m.
pub const ZENITH_DELAY_M: f64 = 2.4;

/// A table of states, interpolated by cubic Hermite between neighbours at most `MAX_GAP_S` apart.
#[derive(Debug, Clone)]
pub struct Ephemeris {
    name: String,
    states: Vec<StateRecord>,
}

/// The largest spacing of two states that are interpolated between, s.
pub const MAX_GAP_S: f64 = 3_600.0;

impl Ephemeris {
    /// A table named `name` (for errors).
    pub fn new(name: &str, states: Vec<StateRecord>) -> Self {
        Self { name: name.into(), states }
    }

    /// Position and velocity at `t`.
    pub fn at(&self, t: f64) -> Result<(Vector3<f64>, Vector3<f64>)> {
        let outside = || RadioNavError::OutsideEphemeris {
            table: self.name.clone(),
            tdb_s: t,
            first_s: self.states.first().map_or(f64::NAN, |s| s.tdb_s),
            last_s: self.states.last().map_or(f64::NAN, |s| s.tdb_s),
        };
        let k = self.states.partition_point(|s| s.tdb_s <= t);
        if k == 0 || k >= self.states.len() || !t.is_finite() {
            return Err(outside());
        }
        let (a, b) = (&self.states[k - 1], &self.states[k]);
        let h = b.tdb_s - a.tdb_s;
        if h > MAX_GAP_S {
            return Err(outside());
        }
        let s = (t - a.tdb_s) / h;
        let (s2, s3) = (s * s, s * s * s);
        let v3 = |x: [f64; 3]| Vector3::from(x);
        let (p0, v0, p1, v1) = (v3(a.position_m), v3(a.velocity_m_s), v3(b.position_m), v3(b.velocity_m_s));
        let p = p0 * (2.0 * s3 - 3.0 * s2 + 1.0)
            + v0 * (h * (s3 - 2.0 * s2 + s))
            + p1 * (-2.0 * s3 + 3.0 * s2)
            + v1 * (h * (s3 - s2));
        let v = p0 * ((6.0 * s2 - 6.0 * s) / h)
            + v0 * (3.0 * s2 - 4.0 * s + 1.0)
            + p1 * ((-6.0 * s2 + 6.0 * s) / h)
            + v1 * (3.0 * s2 - 2.0 * s);
        Ok((p, v))
    }
}

/// The Earth rotation angle (IERS 2003) at `tdb_s` under the dataset's convention (UT1 = TDB −
/// 32.184 s − ΔAT + UT1−UTC, TDB − TT neglected), radians.
pub fn earth_rotation_angle(tdb_s: f64, dut1_s: f64) -> Result<f64> {
    let e = mars_frames::time::epoch_from_tdb_seconds(tdb_s)?;
    let leap = (tdb_s - (e.to_mjd_utc_days() - 51_544.5) * 86_400.0 - 32.184).round();
    let du = (tdb_s - 32.184 - leap + dut1_s) / 86_400.0;
    Ok(std::f64::consts::TAU * (0.779_057_273_264 + 0.002_737_811_911_354_48 * du + du.rem_euclid(1.0)).rem_euclid(1.0))
}

/// Consider parameters of one evaluation: the rotation-model offsets (pole RA, pole Dec, W0 in
/// degrees, rate in degrees/day), an orbiter position offset in RTN, a once-per-revolution
/// along-track orbiter error, and a zenith troposphere error, metres.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Perturbation {
    /// Rotation-model offsets.
    pub rotation: [f64; 4],
    /// Orbiter offset, radial / along-track / cross-track, m.
    pub orbiter_rtn_m: [f64; 3],
    /// Once-per-revolution along-track orbiter error: the amplitudes of `cos` and `sin` of
    /// `periodic.rate_rad_s · (t − periodic.epoch_tdb_s)`, m.
    pub orbiter_periodic_m: [f64; 2],
    /// The phase reference of `orbiter_periodic_m`.
    pub periodic: Periodic,
    /// Error of the zenith troposphere delay (the wet part, Chao's wet mapping), m.
    pub zenith_delay_m: f64,
}

/// The argument of a once-per-revolution term: `rate_rad_s · (t − epoch_tdb_s)`.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Periodic {
    /// Reference time, TDB s.
    pub epoch_tdb_s: f64,
    /// The orbit's angular rate, rad/s.
    pub rate_rad_s: f64,
}

impl Perturbation {
    /// The same perturbation with every offset negated (the phase reference kept).
    pub fn negated(&self) -> Self {
        Self {
            rotation: self.rotation.map(|v| -v),
            orbiter_rtn_m: self.orbiter_rtn_m.map(|v| -v),
            orbiter_periodic_m: self.orbiter_periodic_m.map(|v| -v),
            periodic: self.periodic,
            zenith_delay_m: -self.zenith_delay_m,
        }
    }
}

/// Chao's (1974) mapping of a zenith delay to elevation `el` (radians) with coefficients `a`, `b`:
/// dry (0.00143, 0.0445) and wet (0.00035, 0.017).
pub fn chao_mapping(el: f64, a: f64, b: f64) -> f64 {
    1.0 / (el.sin() + a / (el.tan() + b))
}

/// Everything needed to predict an observable.
#[derive(Debug, Clone)]
pub struct Geometry<'a> {
    data: &'a RadioData,
    model: RotationModel,
    earth: Ephemeris,
    mars: Ephemeris,
    orbiters: Vec<Ephemeris>,
}

fn perturbed(model: &RotationModel, d: &[f64; 4]) -> RotationModel {
    let mut m = model.clone();
    m.pole_ra_deg[0] += d[0];
    m.pole_dec_deg[0] += d[1];
    m.prime_meridian_deg[0] += d[2];
    m.prime_meridian_deg[1] += d[3];
    m
}

impl<'a> Geometry<'a> {
    /// The geometry of a dataset's radio data under the named rotation model.
    pub fn new(data: &'a RadioData, model: RotationModel) -> Self {
        let s = &data.section;
        Self {
            data,
            model,
            earth: Ephemeris::new(&s.earth_ephemeris, data.earth.clone()),
            mars: Ephemeris::new(&s.mars_ephemeris, data.mars.clone()),
            orbiters: s
                .orbiters
                .iter()
                .zip(&data.orbiters)
                .map(|(o, t)| Ephemeris::new(&o.ephemeris, t.clone()))
                .collect(),
        }
    }

    /// The data.
    pub fn data(&self) -> &RadioData {
        self.data
    }

    /// The rotation model.
    pub fn model(&self) -> &RotationModel {
        &self.model
    }

    /// The angular rate of orbiter `id`'s orbit at `t` (|r × v| / |r|²), rad/s.
    pub fn orbiter_rate_rad_s(&self, id: &str, t: f64) -> Result<f64> {
        let k = self
            .data
            .section
            .orbiters
            .iter()
            .position(|o| o.id == id)
            .ok_or_else(|| RadioNavError::Unknown { what: "orbiter", id: id.into() })?;
        let (r, v) = self.orbiters[k].at(t)?;
        let rate = r.cross(&v).norm() / r.norm_squared();
        if rate.is_finite() && rate > 0.0 { Ok(rate) } else { Err(RadioNavError::Singular { what: "orbiter rate" }) }
    }

    /// The model's ICRF → body-fixed matrix at `t` under a rotation perturbation.
    pub fn m_mbf_icrf(&self, t: f64, model: &RotationModel) -> Result<nalgebra::Matrix3<f64>> {
        Ok(model.m_mbf_icrf(mars_frames::time::epoch_from_tdb_seconds(t)?))
    }

    /// Predicts `obs` for a lander at `p_mbf` (no biases).
    pub fn predict(&self, obs: &TrackingRecord, p_mbf: &Vector3<f64>, pert: &Perturbation) -> Result<f64> {
        let model = if pert.rotation == [0.0; 4] { self.model.clone() } else { perturbed(&self.model, &pert.rotation) };
        let pass = self
            .data
            .section
            .passes
            .iter()
            .find(|p| p.id == obs.pass)
            .ok_or_else(|| RadioNavError::Unknown { what: "pass", id: obs.pass.to_string() })?;
        let band = if obs.kind == LinkKind::UhfDoppler { "uhf" } else { "xband" };
        let link = self
            .data
            .section
            .links
            .iter()
            .find(|l| l.band == band)
            .ok_or_else(|| RadioNavError::Unknown { what: "link", id: band.into() })?;
        let tau = |t: f64| -> Result<f64> {
            if obs.kind == LinkKind::UhfDoppler {
                let k = self
                    .data
                    .section
                    .orbiters
                    .iter()
                    .position(|o| o.id == pass.station)
                    .ok_or_else(|| RadioNavError::Unknown { what: "orbiter", id: pass.station.clone() })?;
                self.uhf_round_trip(t, &self.orbiters[k], p_mbf, &model, pert)
            } else {
                let st = self
                    .data
                    .section
                    .stations
                    .iter()
                    .find(|s| s.id == pass.station)
                    .ok_or_else(|| RadioNavError::Unknown { what: "station", id: pass.station.clone() })?;
                self.xband_round_trip(t, &st.position_m, p_mbf, &model, pert.zenith_delay_m)
            }
        };
        Ok(match obs.kind {
            LinkKind::XbandRange => C_M_S * tau(obs.tdb_s)? / 2.0,
            _ => link.downlink_hz() * (tau(obs.tdb_s)? - tau(obs.tdb_s - obs.count_s)?) / obs.count_s,
        })
    }

    fn station_icrf(&self, itrf: &[f64; 3], t: f64) -> Result<Vector3<f64>> {
        let (s, c) = earth_rotation_angle(t, self.data.section.ut1_minus_utc_s)?.sin_cos();
        Ok(Vector3::new(c * itrf[0] - s * itrf[1], s * itrf[0] + c * itrf[1], itrf[2]))
    }

    fn xband_round_trip(
        &self,
        t: f64,
        station: &[f64; 3],
        p_mbf: &Vector3<f64>,
        model: &RotationModel,
        zenith_error_m: f64,
    ) -> Result<f64> {
        let sta = |t: f64| -> Result<Vector3<f64>> { Ok(self.earth.at(t)?.0 + self.station_icrf(station, t)?) };
        let lander = |t: f64| -> Result<Vector3<f64>> {
            Ok(self.mars.at(t)?.0 + self.m_mbf_icrf(t, model)?.transpose() * p_mbf)
        };
        let r_rx = sta(t)?;
        let mut tb = t - (r_rx - lander(t)?).norm() / C_M_S;
        for _ in 0..4 {
            tb = t - (r_rx - lander(tb)?).norm() / C_M_S;
        }
        let r_b = lander(tb)?;
        let down = (r_rx - r_b).norm();
        let mut tt = tb - down / C_M_S;
        for _ in 0..4 {
            tt = tb - (r_b - sta(tt)?).norm() / C_M_S;
        }
        let up = (r_b - sta(tt)?).norm();
        let el = ((r_b - r_rx).normalize().dot(&self.station_icrf(station, t)?.normalize())).asin().max(0.05);
        let tropo = ZENITH_DELAY_M * chao_mapping(el, 0.00143, 0.0445)
            + if zenith_error_m == 0.0 { 0.0 } else { zenith_error_m * chao_mapping(el, 0.00035, 0.017) };
        Ok((up + down + 2.0 * tropo) / C_M_S)
    }

    fn uhf_round_trip(
        &self,
        t: f64,
        orbiter: &Ephemeris,
        p_mbf: &Vector3<f64>,
        model: &RotationModel,
        pert: &Perturbation,
    ) -> Result<f64> {
        let rtn = &pert.orbiter_rtn_m;
        let [ac, as_] = pert.orbiter_periodic_m;
        let orb = |t: f64| -> Result<Vector3<f64>> {
            let (r, v) = orbiter.at(t)?;
            let rh = r.normalize();
            let nh = r.cross(&v).normalize();
            let th = nh.cross(&rh);
            let along = if ac == 0.0 && as_ == 0.0 {
                0.0
            } else {
                let (sn, cs) = (pert.periodic.rate_rad_s * (t - pert.periodic.epoch_tdb_s)).sin_cos();
                ac * cs + as_ * sn
            };
            Ok(r + rh * rtn[0] + th * (rtn[1] + along) + nh * rtn[2])
        };
        let lander = |t: f64| -> Result<Vector3<f64>> { Ok(self.m_mbf_icrf(t, model)?.transpose() * p_mbf) };
        let r_rx = orb(t)?;
        let mut tb = t;
        for _ in 0..4 {
            tb = t - (r_rx - lander(tb)?).norm() / C_M_S;
        }
        let r_b = lander(tb)?;
        let down = (r_rx - r_b).norm();
        let mut tt = tb;
        for _ in 0..4 {
            tt = tb - (r_b - orb(tt)?).norm() / C_M_S;
        }
        let up = (r_b - orb(tt)?).norm();
        Ok((up + down) / C_M_S)
    }
}
