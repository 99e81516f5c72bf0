//! Diagnosis of the covariance consistency: per method and seed the squared Mahalanobis distance
//! of the error, its NEU components over σ, and the same with one simulated error source off.
//! `cargo run -p radio-nav --example radio_diag -- FIRST COUNT [SOURCE]`
#![allow(clippy::unwrap_used, clippy::print_stdout, clippy::panic, missing_docs)]

#[path = "../tests/it/common.rs"]
mod common;

use common::*;
use dataset::radio::LinkKind;
use mars_frames::rotation::RotationModel;
use radio_nav::{Geometry, SolveConfig, solve};
use sim::radio::RadioNoise;

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let first: u64 = args.first().map_or(3000, |a| a.parse().unwrap());
    let count: u64 = args.get(1).map_or(20, |a| a.parse().unwrap());
    let off = args.get(2).cloned().unwrap_or_default();
    let mut noise = RadioNoise::default();
    for o in off.split(',') {
        match o {
            "tropo" => noise.wet_zenith_sigma_m = 0.0,
            "walk" => noise.plasma_walk_mm_s = 0.0,
            "bias" => noise.plasma_bias_mm_s = 0.0,
            "eph" => noise.mars_ephemeris_sigma_m = 0.0,
            "orb" => noise.orbiter_ephemeris_sigma_m = 0.0,
            "rot" => {
                noise.rotation_pole_deg = 0.0;
                noise.rotation_prime_meridian_deg = 0.0;
                noise.rotation_rate_deg_per_day = 0.0;
            }
            "white" => {
                noise.doppler_sigma_mm_s = 0.0;
                noise.range_sigma_m = 0.0;
                noise.uhf_sigma_hz = 0.0;
            }
            kv if kv.contains('=') => {
                let (k, v) = kv.split_once('=').unwrap();
                let v: f64 = v.parse().unwrap();
                match k {
                    "uhfw" => noise.uhf_sigma_hz = v,
                    "dopw" => noise.doppler_sigma_mm_s = v,
                    "rangew" => noise.range_sigma_m = v,
                    "orbs" => noise.orbiter_ephemeris_sigma_m = v,
                    "wet" => noise.wet_zenith_sigma_m = v,
                    "walks" => noise.plasma_walk_mm_s = v,
                    "ephs" => noise.mars_ephemeris_sigma_m = v,
                    _ => panic!("{k}"),
                }
            }
            _ => {}
        }
    }
    let names = ["xband_doppler", "xband_doppler_range", "uhf_doppler", "combined"];
    let mut inside = [0usize; 4];
    let mut sum_m2 = [0.0f64; 4];
    let mut zz = [[0.0f64; 3]; 4];
    for seed in first..first + count {
        let sols: u32 = std::env::var("SOLS").map_or(1, |v| v.parse().unwrap());
        let xpasses: u32 = std::env::var("XPASSES").map_or(1, |v| v.parse().unwrap());
        let plan = sim::radio::RadioPlan {
            sols: (1..=sols)
                .map(|sol| sim::radio::RadioSol { sol, xband_passes: xpasses, range: true, uhf_passes: 2 })
                .collect(),
            noise,
        };
        let out = simulate_plan(seed, &plan);
        let mut d = data(&out);
        if let Ok(mode) = std::env::var("MYORB") {
            // Own orbiter error on true tables (run with orbs=0).
            own_orbiter_error(&mut d, seed, 10.0, if mode == "rev" { 2.0 } else { 0.0 });
        }
        let geo = Geometry::new(&d, RotationModel::li2004());
        let mut cfg = SolveConfig::default();
        if let Ok(f) = std::env::var("PERIODIC") {
            cfg.orbiter_periodic_fraction = f.parse().unwrap();
        }
        if let Ok(f) = std::env::var("DRIFT") {
            cfg.range_drift_sigma_m_per_sol = f.parse().unwrap();
        }
        if let Ok(f) = std::env::var("ZENITH") {
            cfg.zenith_delay_sigma_m = f.parse().unwrap();
        }
        let first_x = d.section.passes.iter().find(|p| p.band == "xband").unwrap().id;
        let uhf: Vec<u32> = d.section.passes.iter().filter(|p| p.band == "uhf").map(|p| p.id).take(2).collect();
        let sets = [
            select(&d, |t| t.pass == first_x && t.kind == LinkKind::XbandDoppler),
            select(&d, |t| t.kind != LinkKind::UhfDoppler),
            select(&d, |t| uhf.contains(&t.pass)),
            select(&d, |_| true),
        ];
        let mut line = format!("{seed}");
        for (k, obs) in sets.iter().enumerate() {
            match solve(&geo, obs, &prior(), &cfg) {
                Ok(f) => {
                    let m2 = mahalanobis2(&f, &lander_mbf());
                    if m2 < 7.815 {
                        inside[k] += 1;
                    }
                    sum_m2[k] += m2;
                    let e = f.neu_of(&(f.position_mbf_m - lander_mbf())).unwrap();
                    let c = f.covariance_neu_m2;
                    let z = [e[0] / c[(0, 0)].sqrt(), e[1] / c[(1, 1)].sqrt(), e[2] / c[(2, 2)].sqrt()];
                    for j in 0..3 {
                        zz[k][j] += z[j] * z[j];
                    }
                    line += &format!(
                        " | {}{:6.1} e=({:6.1},{:6.1},{:6.1}) z=({:4.1},{:4.1},{:4.1})",
                        if m2 < 7.815 { ' ' } else { '*' },
                        m2,
                        e[0],
                        e[1],
                        e[2],
                        z[0],
                        z[1],
                        z[2]
                    );
                }
                Err(e) => line += &format!(" | {} failed: {e}", names[k]),
            }
        }
        if std::env::var("QUIET").is_err() {
            println!("{line}");
        }
    }
    for k in 0..4 {
        let n = count as f64;
        println!(
            "{:<20} inside 95 %: {:2}/{count}  mean m2 {:5.2}  rms z NEU ({:.2}, {:.2}, {:.2})",
            names[k],
            inside[k],
            sum_m2[k] / n,
            (zz[k][0] / n).sqrt(),
            (zz[k][1] / n).sqrt(),
            (zz[k][2] / n).sqrt()
        );
    }
}
