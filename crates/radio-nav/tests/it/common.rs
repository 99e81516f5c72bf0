//! Simulated tracking from `sim::radio` alone (no rendering): a lander on Gusev's plains.
#![allow(dead_code)]

use dataset::radio::{LinkKind, RadioData, TrackingRecord};
use mars_frames::rotation::RotationModel;
use nalgebra::Vector3;
use radio_nav::{Fix, Geometry, SolveConfig, solve};
use sim::radio::{RadioInput, RadioNoise, RadioOutput, RadioPlan, RadioSol, simulate_radio};

pub const LANDING_UTC: &str = "2004-01-04T04:35:00Z";

pub fn lander_mbf() -> Vector3<f64> {
    mars_frames::shape::Planetocentric::from_degrees(-14.5692, 175.4729, 3_394_100.0).unwrap().to_xyz()
}

pub fn simulate(seed: u64, xband_passes: u32, uhf_passes: u32) -> RadioOutput {
    simulate_with(seed, xband_passes, uhf_passes, RadioNoise::default())
}

/// As [`simulate`] with an error model of one's own (the draws stay the same when a σ is zeroed).
pub fn simulate_with(seed: u64, xband_passes: u32, uhf_passes: u32, noise: RadioNoise) -> RadioOutput {
    let plan = RadioPlan { sols: vec![RadioSol { sol: 1, xband_passes, range: true, uhf_passes }], noise };
    simulate_plan(seed, &plan)
}

/// The tracking of any plan of the lander at rest.
pub fn simulate_plan(seed: u64, plan: &RadioPlan) -> RadioOutput {
    let model = RotationModel::li2004();
    let p = lander_mbf();
    let antenna = move |_t: f64| Some(p);
    let landing = mars_frames::time::parse_utc(LANDING_UTC).unwrap().to_tdb_seconds();
    simulate_radio(plan, &RadioInput { landing_tdb_s: landing, model: &model, antenna_mbf: &antenna, seed })
}

pub fn data(out: &RadioOutput) -> RadioData {
    RadioData {
        section: out.section.clone(),
        tracking: out.tracking.clone(),
        earth: out.earth.clone(),
        mars: out.mars.clone(),
        orbiters: vec![out.orbiter.clone()],
    }
}

/// The a-priori position: truth displaced by 300 m east and 200 m north-ish.
pub fn prior() -> Vector3<f64> {
    lander_mbf() + Vector3::new(150.0, -250.0, 200.0)
}

pub struct Fixes {
    pub xband_doppler: Fix,
    pub xband_doppler_range: Fix,
    pub uhf_doppler: Fix,
    /// Every pass in one solution.
    pub combined: Fix,
}

/// χ²₃ at 95 %.
pub const CHI2_3_95: f64 = 7.815;

/// The band of the share inside the 95 % ellipsoid that `n` independent fixes of a true 95 %
/// give at 3σ of the binomial: 0.95 ± 3·√(0.95·0.05/n), clipped to [0, 1].
pub fn share_band(n: usize) -> (f64, f64) {
    let s = 3.0 * (0.95 * 0.05 / n as f64).sqrt();
    ((0.95 - s).max(0.0), (0.95 + s).min(1.0))
}

pub fn select(d: &RadioData, pred: impl Fn(&TrackingRecord) -> bool) -> Vec<TrackingRecord> {
    d.tracking.iter().copied().filter(|t| pred(t)).collect()
}

pub fn fixes(d: &RadioData) -> Fixes {
    let geo = Geometry::new(d, RotationModel::li2004());
    let cfg = SolveConfig::default();
    let first_x = d.section.passes.iter().find(|p| p.band == "xband").unwrap().id;
    let uhf: Vec<u32> = d.section.passes.iter().filter(|p| p.band == "uhf").map(|p| p.id).take(2).collect();
    let one = select(d, |t| t.pass == first_x && t.kind == LinkKind::XbandDoppler);
    let with_range = select(d, |t| t.kind != LinkKind::UhfDoppler);
    let u = select(d, |t| uhf.contains(&t.pass));
    Fixes {
        xband_doppler: solve(&geo, &one, &prior(), &cfg).unwrap(),
        xband_doppler_range: solve(&geo, &with_range, &prior(), &cfg).unwrap(),
        uhf_doppler: solve(&geo, &u, &prior(), &cfg).unwrap(),
        combined: solve(&geo, &d.tracking, &prior(), &cfg).unwrap(),
    }
}

/// The methods of [`try_fixes`].
pub const METHODS: [&str; 4] = ["xband_doppler", "xband_doppler_range", "uhf_doppler", "combined"];

/// The four fixes of [`METHODS`], each as the solver returns it (a refusal is a legitimate answer of
/// a weak geometry, e.g. two UHF passes that leave the cross-track component open).
pub fn try_fixes(d: &RadioData) -> Vec<radio_nav::Result<Fix>> {
    let geo = Geometry::new(d, RotationModel::li2004());
    let cfg = SolveConfig::default();
    let first_x = d.section.passes.iter().find(|p| p.band == "xband").map(|p| p.id);
    let uhf: Vec<u32> = d.section.passes.iter().filter(|p| p.band == "uhf").map(|p| p.id).take(2).collect();
    let sets = [
        select(d, |t| Some(t.pass) == first_x && t.kind == LinkKind::XbandDoppler),
        select(d, |t| t.kind != LinkKind::UhfDoppler),
        select(d, |t| uhf.contains(&t.pass)),
        d.tracking.clone(),
    ];
    sets.iter().map(|obs| solve(&geo, obs, &prior(), &cfg)).collect()
}

/// Squared Mahalanobis distance of a fix from the truth.
pub fn mahalanobis2(f: &Fix, truth: &Vector3<f64>) -> f64 {
    let d = f.position_mbf_m - truth;
    (d.transpose() * f.covariance_mbf_m2.try_inverse().unwrap() * d)[(0, 0)]
}

/// The truth in the model's frame at the fix's mid time (what the data fix without the rotation
/// error): M_model · M_trueᵀ · p.
pub fn truth_in_model_frame(out: &RadioOutput, t: f64) -> Vector3<f64> {
    let model = RotationModel::li2004();
    let mut truth = model.clone();
    let e = out.truth.rotation_error;
    truth.pole_ra_deg[0] += e[0];
    truth.pole_dec_deg[0] += e[1];
    truth.prime_meridian_deg[0] += e[2];
    truth.prime_meridian_deg[1] += e[3];
    let ep = mars_frames::time::epoch_from_tdb_seconds(t).unwrap();
    model.m_mbf_icrf(ep) * truth.m_mbf_icrf(ep).transpose() * lander_mbf()
}

/// Replaces the orbiter table's error by one of the test's own (run on a simulation with a zero
/// orbiter σ, i.e. true tables): a constant RTN offset of σ/√3 per axis and a once-per-revolution
/// along-track term `a·sin(n·(t − t₀))` with `a` of σ `periodic_m`; the stated σ becomes `sigma_m`.
pub fn own_orbiter_error(d: &mut RadioData, seed: u64, sigma_m: f64, periodic_m: f64) {
    use rand::SeedableRng;
    use rand_distr::{Distribution, StandardNormal};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed ^ 0x0b17);
    let mut g = || -> f64 { StandardNormal.sample(&mut rng) };
    let c = [0; 3].map(|_| g() * sigma_m / 3f64.sqrt());
    let rev = periodic_m * g();
    d.section.orbiters[0].ephemeris_sigma_m = sigma_m;
    let t0 = d.orbiters[0].first().map_or(0.0, |s| s.tdb_s);
    for s in &mut d.orbiters[0] {
        let r = Vector3::from(s.position_m);
        let v = Vector3::from(s.velocity_m_s);
        let rh = r.normalize();
        let nh = r.cross(&v).normalize();
        let th = nh.cross(&rh);
        let n = (sim::radio::MARS_GM / r.norm().powi(3)).sqrt();
        let dd = rh * c[0] + th * (c[1] + rev * (n * (s.tdb_s - t0)).sin()) + nh * c[2];
        s.position_m = (r + dd).into();
    }
}
