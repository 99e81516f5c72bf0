//! Batch weighted least squares of the lander position: Gauss–Newton on the position, one Doppler
//! bias per pass and one range bias (the Earth–Mars ephemeris error, with its stated σ as prior),
//! with the consider covariance of the rotation model and of the orbiter ephemeris
//! (`docs/notes/radio-nav.md`).

use dataset::radio::{LinkKind, TrackingRecord};
use mars_frames::local::LocalFrame;
use mars_frames::shape::Planetocentric;
use nalgebra::{DMatrix, DVector, Matrix3, Vector3};

use crate::error::{RadioNavError, Result};
use crate::model::{Geometry, Perturbation};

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
}

impl Default for SolveConfig {
    fn default() -> Self {
        Self { prior_sigma_m: 1_000.0, doppler_sigma_scale: 1.2, doppler_bias_sigma_hz: 1.0, max_iterations: 12 }
    }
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
    let n = 3 + bias_col.len() + usize::from(has_range);
    let range_col = n - 1;
    // Consider parameters: rotation (4) and the orbiter RTN offset per (orbiter, sol) (3 each).
    let ru = section.rotation_uncertainty;
    let mut consider: Vec<(Perturbation, f64, Option<OrbitGroup>)> = Vec::new();
    for (k, s) in [ru.pole_ra_deg, ru.pole_dec_deg, ru.prime_meridian_deg, ru.rate_deg_per_day].into_iter().enumerate()
    {
        if s > 0.0 {
            let mut p = Perturbation::default();
            p.rotation[k] = s;
            consider.push((p, s, None));
        }
    }
    let mut orbit_groups: Vec<OrbitGroup> = Vec::new();
    for &p in &passes {
        if let Some(rec) = section.passes.iter().find(|r| r.id == p && r.band == "uhf")
            && !orbit_groups.contains(&(rec.station.clone(), rec.sol))
        {
            orbit_groups.push((rec.station.clone(), rec.sol));
        }
    }
    for g in &orbit_groups {
        let sigma = section.orbiters.iter().find(|o| o.id == g.0).map_or(0.0, |o| o.ephemeris_sigma_m) / 3f64.sqrt();
        for k in 0..3 {
            let mut p = Perturbation::default();
            p.orbiter_rtn_m[k] = sigma;
            consider.push((p, sigma, Some(g.clone())));
        }
    }
    let group_of = |o: &TrackingRecord| -> Option<OrbitGroup> {
        section.passes.iter().find(|r| r.id == o.pass && r.band == "uhf").map(|r| (r.station.clone(), r.sol))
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
                x[range_col]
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
    for (j, (pert, _, group)) in consider.iter().enumerate() {
        for (i, o) in obs.iter().enumerate() {
            if group.is_some() && group_of(o) != *group {
                continue;
            }
            let w = 1.0 / sigma_of(o);
            let mut minus = *pert;
            minus.rotation.iter_mut().for_each(|v| *v = -*v);
            minus.orbiter_rtn_m.iter_mut().for_each(|v| *v = -*v);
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
