//! Batch weighted least squares of the lander position: Gauss–Newton on the position, one Doppler
//! bias per pass and one range bias (the Earth–Mars ephemeris error, with its stated σ as prior),
//! with the consider covariance of the rotation model and of the orbiter ephemeris
//! (`docs/notes/radio-nav.md`).

use dataset::radio::{LinkKind, TrackingRecord};
use mars_frames::local::LocalFrame;
use mars_frames::shape::Planetocentric;
use nalgebra::{DMatrix, DVector, Matrix3, Vector3};

use crate::error::{RadioNavError, Result};
use crate::model::{Geometry, Periodic, Perturbation};

/// The shortest X-band Doppler pass that carries the diurnal signature, s.
pub const MIN_XBAND_PASS_S: f64 = 3_600.0;
/// The shortest UHF pass, s.
pub const MIN_UHF_PASS_S: f64 = 240.0;
/// The fewest Doppler points of a pass.
pub const MIN_PASS_POINTS: usize = 20;
/// A component whose posterior σ exceeds this fraction of its prior σ is not determined.
pub const UNOBSERVED_FRACTION: f64 = 0.1;

/// An orbiter and a sol: the orbiter ephemeris error is one RTN offset per group.
type OrbitGroup = (String, u32);

/// Convergence: the Mahalanobis length² of the last step.
pub const CONVERGED_STEP_SIGMA2: f64 = 0.1;

/// Convergence also when the cost no longer changes by this fraction (the rounding of the
/// light-time differences puts a floor of a few % of σ under the steps).
pub const CONVERGED_COST_FRACTION: f64 = 1e-3;

/// Step of the central differences in position, m: the observables are linear in position to far
/// below their noise over it, and a short step would let the rounding of the light-time
/// differences (~2e-4 Hz) pose as information on the spin-axis component.
pub const JACOBIAN_STEP_M: f64 = 100.0;

/// Knobs of the solution.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SolveConfig {
    /// 1-σ of the a-priori position on each axis, m.
    pub prior_sigma_m: f64,
    /// Factor on the stated Doppler σ (covers the correlated part of the solar plasma).
    pub doppler_sigma_scale: f64,
    /// Prior σ of a per-pass Doppler bias, Hz.
    pub doppler_bias_sigma_hz: f64,
    /// Gauss–Newton iterations at most.
    pub max_iterations: usize,
    /// 1-σ of the zenith troposphere delay the model misses (a seasonal model's wet-delay error),
    /// one consider parameter per station, m.
    pub zenith_delay_sigma_m: f64,
    /// RMS of the orbiter's once-per-revolution along-track error as a fraction of the stated
    /// ephemeris σ (each of its cos and sin amplitudes, one pair per orbiter and sol).
    pub orbiter_periodic_fraction: f64,
    /// Prior σ of the drift of the range bias (the Earth–Mars ephemeris error is "nearly"
    /// constant), m per sol.
    pub range_drift_sigma_m_per_sol: f64,
}

impl Default for SolveConfig {
    fn default() -> Self {
        Self {
            prior_sigma_m: 1_000.0,
            doppler_sigma_scale: 1.2,
            doppler_bias_sigma_hz: 1.0,
            max_iterations: 12,
            zenith_delay_sigma_m: ZENITH_DELAY_SIGMA_M,
            orbiter_periodic_fraction: ORBITER_PERIODIC_FRACTION,
            range_drift_sigma_m_per_sol: RANGE_DRIFT_SIGMA_M_PER_SOL,
        }
    }
}

/// Default of [`SolveConfig::zenith_delay_sigma_m`], m.
pub const ZENITH_DELAY_SIGMA_M: f64 = 0.06;
/// Default of [`SolveConfig::orbiter_periodic_fraction`].
pub const ORBITER_PERIODIC_FRACTION: f64 = 0.2;

/// Default of [`SolveConfig::range_drift_sigma_m_per_sol`], m/sol.
pub const RANGE_DRIFT_SIGMA_M_PER_SOL: f64 = 1.0;
/// A Mars solar day, s.
pub const SOL_S: f64 = 88_775.244;

/// Which observables a consider parameter acts on.
#[derive(Debug, Clone, PartialEq)]
enum Scope {
    /// Every one (the rotation model).
    All,
    /// The UHF passes of one orbiter on one sol.
    Orbit(OrbitGroup),
    /// The X-band passes of one station.
    Station(String),
}

/// A position fix with its covariance.
#[derive(Debug, Clone, PartialEq)]
pub struct Fix {
    /// Body-fixed position (of the dataset's rotation model), m.
    pub position_mbf_m: Vector3<f64>,
    /// Covariance with the consider parameters, m².
    pub covariance_mbf_m2: Matrix3<f64>,
    /// Covariance from the measurement noise alone (the "inertial" accuracy), m².
    pub noise_covariance_mbf_m2: Matrix3<f64>,
    /// Planetocentric latitude, deg.
    pub lat_deg: f64,
    /// East longitude, deg.
    pub lon_east_deg: f64,
    /// Radius, m.
    pub radius_m: f64,
    /// Covariance in north, east, up at the fix, m².
    pub covariance_neu_m2: Matrix3<f64>,
    /// 1-σ of the distance from the spin axis, the along-longitude (east) component and the
    /// distance from the equatorial plane, from the noise alone, m.
    pub noise_sigma_cylindrical_m: [f64; 3],
    /// Passes used.
    pub passes: Vec<u32>,
    /// RMS of the normalised residuals.
    pub rms_normalised: f64,
    /// Mid time of the data, TDB s.
    pub mid_tdb_s: f64,
}

impl Fix {
    /// √trace of the covariance, m.
    pub fn sigma_m(&self) -> f64 {
        self.covariance_mbf_m2.trace().max(0.0).sqrt()
    }

    /// A fix from a position and covariance (for fusion and the landmark solution).
    pub fn from_position(
        p: Vector3<f64>,
        cov: Matrix3<f64>,
        noise: Matrix3<f64>,
        passes: Vec<u32>,
        mid_tdb_s: f64,
    ) -> Result<Self> {
        let c = Planetocentric::from_xyz(&p)?;
        let r_neu = neu_rotation(&p)?;
        let cyl = cylindrical(&p);
        let nc = cyl * noise * cyl.transpose();
        Ok(Self {
            position_mbf_m: p,
            covariance_mbf_m2: cov,
            noise_covariance_mbf_m2: noise,
            lat_deg: c.lat_rad.to_degrees(),
            lon_east_deg: c.lon_east_rad.to_degrees(),
            radius_m: c.radius_m,
            covariance_neu_m2: r_neu * cov * r_neu.transpose(),
            noise_sigma_cylindrical_m: [nc[(0, 0)].sqrt(), nc[(1, 1)].sqrt(), nc[(2, 2)].sqrt()],
            passes,
            rms_normalised: f64::NAN,
            mid_tdb_s,
        })
    }

    /// An error vector (estimate − truth, body-fixed) in north, east, up at the fix.
    pub fn neu_of(&self, d_mbf: &Vector3<f64>) -> Result<Vector3<f64>> {
        Ok(neu_rotation(&self.position_mbf_m)? * d_mbf)
    }
}

/// Rows: north, east, up at `p` (ellipsoid normal), as a rotation of body-fixed vectors.
pub fn neu_rotation(p: &Vector3<f64>) -> Result<Matrix3<f64>> {
    let r_mbf_s = LocalFrame::at(*p)?.r_mbf_s();
    let (n, e, d) = (r_mbf_s.column(0), r_mbf_s.column(1), r_mbf_s.column(2));
    Ok(Matrix3::from_rows(&[n.transpose(), e.transpose(), -d.transpose()]))
}

/// Rows: away from the spin axis, east, along the spin axis.
pub fn cylindrical(p: &Vector3<f64>) -> Matrix3<f64> {
    let rho = Vector3::new(p.x, p.y, 0.0).normalize();
    let east = Vector3::z().cross(&rho);
    Matrix3::from_rows(&[rho.transpose(), east.transpose(), Vector3::z().transpose()])
}

/// Fuses independent fixes of one point (information-weighted).
pub fn fuse(fixes: &[&Fix]) -> Result<Fix> {
    let mut info = Matrix3::zeros();
    let mut noise_info = Matrix3::zeros();
    let mut rhs = Vector3::zeros();
    for f in fixes {
        let i = f.covariance_mbf_m2.try_inverse().ok_or(RadioNavError::Singular { what: "fusion" })?;
        info += i;
        noise_info += f.noise_covariance_mbf_m2.try_inverse().ok_or(RadioNavError::Singular { what: "fusion" })?;
        rhs += i * f.position_mbf_m;
    }
    let cov = info.try_inverse().ok_or(RadioNavError::Singular { what: "fusion" })?;
    let noise = noise_info.try_inverse().ok_or(RadioNavError::Singular { what: "fusion" })?;
    let passes = fixes.iter().flat_map(|f| f.passes.iter().copied()).collect();
    let mid = fixes.iter().map(|f| f.mid_tdb_s).sum::<f64>() / fixes.len().max(1) as f64;
    Fix::from_position(cov * rhs, cov, noise, passes, mid)
}

/// The lander position from the observables `obs` (all of one resting place), starting from
/// `prior_mbf`.
pub fn solve(
    geo: &Geometry<'_>,
    obs: &[TrackingRecord],
    prior_mbf: &Vector3<f64>,
    config: &SolveConfig,
) -> Result<Fix> {
    if obs.is_empty() {
        return Err(RadioNavError::NoTracking { what: "this fix".into() });
    }
    let section = &geo.data().section;
    // Passes, their checks and their bias columns.
    let mut passes: Vec<u32> = obs.iter().map(|o| o.pass).collect();
    passes.sort_unstable();
    passes.dedup();
    let mut bias_col = Vec::new(); // (pass, column) of Doppler biases
    for &p in &passes {
        let rec = section
            .passes
            .iter()
            .find(|r| r.id == p)
            .ok_or(RadioNavError::Unknown { what: "pass", id: p.to_string() })?;
        let dopp: Vec<&TrackingRecord> = obs.iter().filter(|o| o.pass == p && o.kind != LinkKind::XbandRange).collect();
        if dopp.is_empty() {
            continue;
        }
        let duration = dopp.last().map_or(0.0, |l| l.tdb_s) - dopp.first().map_or(0.0, |f| f.tdb_s);
        let needed = if rec.band == "uhf" { MIN_UHF_PASS_S } else { MIN_XBAND_PASS_S };
        if duration < needed || dopp.len() < MIN_PASS_POINTS {
            return Err(RadioNavError::PassTooShort {
                pass: p,
                kind: rec.band.clone(),
                duration_s: duration,
                points: dopp.len(),
                needed_s: needed,
                needed_points: MIN_PASS_POINTS,
            });
        }
        bias_col.push((p, 3 + bias_col.len()));
    }
    let has_range = obs.iter().any(|o| o.kind == LinkKind::XbandRange);
    // The range bias and its drift (per sol, from the mid time of the range points).
    let n = 3 + bias_col.len() + 2 * usize::from(has_range);
    let (range_col, drift_col) = (n.saturating_sub(2), n.saturating_sub(1));
    let range_times: Vec<f64> = obs.iter().filter(|o| o.kind == LinkKind::XbandRange).map(|o| o.tdb_s).collect();
    let range_mid_s = range_times.first().zip(range_times.last()).map_or(0.0, |(a, b)| 0.5 * (a + b));
    let drift_sols = |t: f64| (t - range_mid_s) / SOL_S;
    // Consider parameters: rotation (4), per (orbiter, sol) an RTN offset (3) and a
    // once-per-revolution along-track pair (2), per station a zenith delay (1).
    let ru = section.rotation_uncertainty;
    let mut consider: Vec<(Perturbation, Scope)> = Vec::new();
    for (k, s) in [ru.pole_ra_deg, ru.pole_dec_deg, ru.prime_meridian_deg, ru.rate_deg_per_day].into_iter().enumerate()
    {
        if s > 0.0 {
            let mut p = Perturbation::default();
            p.rotation[k] = s;
            consider.push((p, Scope::All));
        }
    }
    let pass_of = |id: u32| section.passes.iter().find(|r| r.id == id);
    let group_of = |o: &TrackingRecord| -> Option<OrbitGroup> {
        pass_of(o.pass).filter(|r| r.band == "uhf").map(|r| (r.station.clone(), r.sol))
    };
    let mut orbit_groups: Vec<OrbitGroup> = Vec::new();
    let mut stations: Vec<String> = Vec::new();
    for rec in passes.iter().filter_map(|&p| pass_of(p)) {
        let group = (rec.station.clone(), rec.sol);
        if rec.band == "uhf" && !orbit_groups.contains(&group) {
            orbit_groups.push(group);
        } else if rec.band != "uhf" && !stations.contains(&rec.station) {
            stations.push(rec.station.clone());
        }
    }
    for g in &orbit_groups {
        let stated = section.orbiters.iter().find(|o| o.id == g.0).map_or(0.0, |o| o.ephemeris_sigma_m);
        let sigma = stated / 3f64.sqrt();
        for k in 0..3 {
            let mut p = Perturbation::default();
            p.orbiter_rtn_m[k] = sigma;
            consider.push((p, Scope::Orbit(g.clone())));
        }
        let in_group: Vec<f64> = obs.iter().filter(|o| group_of(o).as_ref() == Some(g)).map(|o| o.tdb_s).collect();
        let periodic_sigma = config.orbiter_periodic_fraction * stated;
        if let (Some(&t0), Some(&t1)) = (in_group.first(), in_group.last())
            && periodic_sigma > 0.0
        {
            let epoch = 0.5 * (t0 + t1);
            let periodic = Periodic { epoch_tdb_s: epoch, rate_rad_s: geo.orbiter_rate_rad_s(&g.0, t0)? };
            for k in 0..2 {
                let mut p = Perturbation { periodic, ..Perturbation::default() };
                p.orbiter_periodic_m[k] = periodic_sigma;
                consider.push((p, Scope::Orbit(g.clone())));
            }
        }
    }
    if config.zenith_delay_sigma_m > 0.0 {
        for st in &stations {
            let p = Perturbation { zenith_delay_m: config.zenith_delay_sigma_m, ..Perturbation::default() };
            consider.push((p, Scope::Station(st.clone())));
        }
    }
    let in_scope = |o: &TrackingRecord, scope: &Scope| match scope {
        Scope::All => true,
        Scope::Orbit(g) => group_of(o).as_ref() == Some(g),
        Scope::Station(st) => pass_of(o.pass).is_some_and(|r| r.band != "uhf" && &r.station == st),
    };
    let sigma_of = |o: &TrackingRecord| {
        if o.kind == LinkKind::XbandRange { o.sigma } else { o.sigma * config.doppler_sigma_scale }
    };
    // Priors.
    let mut x = DVector::zeros(n);
    x.fixed_rows_mut::<3>(0).copy_from(prior_mbf);
    let mut prior_info = DVector::zeros(n);
    for k in 0..3 {
        prior_info[k] = config.prior_sigma_m.powi(-2);
    }
    for &(_, c) in &bias_col {
        prior_info[c] = config.doppler_bias_sigma_hz.powi(-2);
    }
    if has_range {
        prior_info[range_col] = section.ephemeris_range_sigma_m.powi(-2);
        prior_info[drift_col] = config.range_drift_sigma_m_per_sol.powi(-2);
    }
    let x_prior = x.clone();
    let m = obs.len();
    let zero = Perturbation::default();
    let mut iterations = 0;
    let mut step = f64::INFINITY;
    let mut converged = false;
    let mut prev_cost = f64::INFINITY;
    let (mut h, mut r) = (DMatrix::zeros(m, n), DVector::zeros(m));
    let mut normal = DMatrix::zeros(n, n);
    while iterations < config.max_iterations {
        iterations += 1;
        let p: Vector3<f64> = x.fixed_rows::<3>(0).into();
        for (i, o) in obs.iter().enumerate() {
            let w = 1.0 / sigma_of(o);
            let pred = geo.predict(o, &p, &zero)?;
            let bias = if o.kind == LinkKind::XbandRange {
                x[range_col] + x[drift_col] * drift_sols(o.tdb_s)
            } else {
                bias_col.iter().find(|(pp, _)| *pp == o.pass).map_or(0.0, |&(_, c)| x[c])
            };
            r[i] = (o.value - pred - bias) * w;
            for k in 0..3 {
                let mut dp = p;
                dp[k] += JACOBIAN_STEP_M;
                let mut dm = p;
                dm[k] -= JACOBIAN_STEP_M;
                h[(i, k)] = (geo.predict(o, &dp, &zero)? - geo.predict(o, &dm, &zero)?) / (2.0 * JACOBIAN_STEP_M) * w;
            }
            if o.kind == LinkKind::XbandRange {
                h[(i, range_col)] = w;
                h[(i, drift_col)] = w * drift_sols(o.tdb_s);
            } else if let Some(&(_, c)) = bias_col.iter().find(|(pp, _)| *pp == o.pass) {
                h[(i, c)] = w;
            }
        }
        normal = h.transpose() * &h + DMatrix::from_diagonal(&prior_info);
        let rhs = h.transpose() * &r + DVector::from_iterator(n, (0..n).map(|k| prior_info[k] * (x_prior[k] - x[k])));
        let chol = normal.clone().cholesky().ok_or(RadioNavError::Singular { what: "radio fix" })?;
        let dx = chol.solve(&rhs);
        if !dx.iter().all(|v| v.is_finite()) {
            return Err(RadioNavError::Singular { what: "radio fix" });
        }
        x += &dx;
        // Converged when the step is far below its own σ (a step of 30 % of σ): the weakly
        // determined directions wander by rounding otherwise.
        step = dx.fixed_rows::<3>(0).norm();
        let cost = r.norm_squared();
        let flat = (prev_cost - cost).abs() <= CONVERGED_COST_FRACTION * cost;
        prev_cost = cost;
        converged = (dx.transpose() * &normal * &dx)[(0, 0)] < CONVERGED_STEP_SIGMA2 || (iterations >= 3 && flat);
        if converged {
            break;
        }
    }
    if !converged {
        return Err(RadioNavError::NotConverged { what: "radio fix", iterations, step_m: step });
    }
    let p: Vector3<f64> = x.fixed_rows::<3>(0).into();
    let cov_x = normal.clone().cholesky().ok_or(RadioNavError::Singular { what: "radio fix" })?.inverse();
    // Consider: S = P Hᵀ W B, P_c = P + S C Sᵀ (B columns scaled by σ, so C = I).
    let mut b = DMatrix::zeros(m, consider.len());
    for (j, (pert, scope)) in consider.iter().enumerate() {
        let minus = pert.negated();
        for (i, o) in obs.iter().enumerate() {
            if !in_scope(o, scope) {
                continue;
            }
            let w = 1.0 / sigma_of(o);
            b[(i, j)] = (geo.predict(o, &p, pert)? - geo.predict(o, &p, &minus)?) / 2.0 * w;
        }
    }
    let s = &cov_x * h.transpose() * b;
    let cov_total = &cov_x + &s * s.transpose();
    let take = |c: &DMatrix<f64>| Matrix3::from_fn(|i, j| c[(i, j)]);
    let (noise, total) = (take(&cov_x), take(&cov_total));
    let mut fix = Fix::from_position(p, total, noise, passes, 0.5 * (obs[0].tdb_s + obs[m - 1].tdb_s))?;
    fix.rms_normalised = (r.norm_squared() / m as f64).sqrt();
    // Degenerate: the diurnal signature must fix the spin-axis distance and the longitude.
    let prior_c = config.prior_sigma_m;
    for (k, name) in [(0, "distance from the spin axis"), (1, "longitude (east) component")] {
        if fix.noise_sigma_cylindrical_m[k] > UNOBSERVED_FRACTION * prior_c {
            return Err(RadioNavError::Unobservable {
                component: name,
                sigma_m: fix.noise_sigma_cylindrical_m[k],
                prior_m: prior_c,
            });
        }
    }
    Ok(fix)
}
