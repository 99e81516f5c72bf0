//! Tests of the assembled world against its truth, and the ray-casting benchmark.

use super::*;
use crate::Ground;
use rand::Rng;
use std::sync::OnceLock;

fn default_world() -> &'static World {
    static W: OnceLock<World> = OnceLock::new();
    W.get_or_init(|| World::generate(&WorldConfig::default(), 2004).unwrap())
}

fn small_config() -> WorldConfig {
    let mut c = WorldConfig { extent_north_m: 400.0, extent_east_m: 400.0, ..WorldConfig::default() };
    c.rocks.outer_radius_m = 60.0;
    c
}

/// First `t` in `[0, t_max]` where a dense walk finds the ray at or below the bare terrain
/// (step 1 mm, and 0.05 mm over the last 5 mm before `t_max`), or a rock (brute force over
/// every rock) nearer than that.
fn brute_first_hit(w: &World, o: &Vector3<f64>, d: &Vector3<f64>, t_max: f64) -> f64 {
    let mut t_terrain = f64::INFINITY;
    let mut t = 0.0;
    while t <= t_max {
        let p = o + d * t;
        if -p.z <= w.terrain.height(p.x, p.y) {
            t_terrain = t;
            break;
        }
        t += if t < t_max - 5e-3 { 1e-3 } else { 5e-5 };
    }
    let mut t_rock = f64::INFINITY;
    for r in w.rocks() {
        let m = nalgebra::Matrix3::from_diagonal(&r.semi_axes_m.map(|x| 1.0 / x)) * r.r_world_rock.transpose();
        let q0 = m * (o - r.center);
        let qd = m * d;
        let (a, b, c) = (qd.norm_squared(), q0.dot(&qd), q0.norm_squared() - 1.0);
        let disc = b * b - a * c;
        if disc >= 0.0 {
            let (mut t1, mut t2) = ((-b - disc.sqrt()) / a, (-b + disc.sqrt()) / a);
            // Clipped by the facets' half-spaces n·q ≤ s.
            for f in &r.facets {
                let (rate, room) = (f.normal.dot(&qd), f.offset - f.normal.dot(&q0));
                if rate > 0.0 {
                    t2 = t2.min(room / rate);
                } else if rate < 0.0 {
                    t1 = t1.max(room / rate);
                } else if room < 0.0 {
                    t2 = f64::NEG_INFINITY;
                }
            }
            if t2 > 0.0 && t1 <= t2 {
                t_rock = t_rock.min(t1.max(0.0));
            }
        }
    }
    t_terrain.min(t_rock)
}

/// Checks a cast against the brute-force first hit; `true` when the target itself was the
/// first thing on the ray (and then the hit must be within 1 mm of it).
fn check_cast(w: &World, o: Vector3<f64>, p: Vector3<f64>, label: &str) -> (bool, f64, Hit) {
    let d = (p - o).normalize();
    let expect = (p - o).norm();
    let hit = w.cast_ray(o, p - o, 2.0 * expect + 10.0).unwrap();
    let brute = brute_first_hit(w, &o, &d, expect + 0.01);
    // Never later than the first crossing the dense walk finds (its step is 1 mm).
    assert!(
        hit.distance_m <= brute + 1e-3,
        "{label}: hit at {} after a crossing at {brute}; o {o:?} p {p:?}",
        hit.distance_m
    );
    // Always on the surface it claims.
    if !hit.is_rock {
        let gap = -hit.point.z - w.terrain_elevation_m(hit.point.x, hit.point.y);
        assert!(gap.abs() < 1e-5, "{label}: terrain hit {gap} m off the surface");
    }
    if brute < expect - 5e-5 {
        return (false, 0.0, hit);
    }
    let err = (hit.point - p).norm();
    assert!(err < 1e-3, "{label}: hit {err} m from the truth point (range {expect}, brute {brute}): {hit:?}");
    (true, err, hit)
}

#[test]
fn same_seed_gives_the_same_world_and_another_seed_another() {
    let c = small_config();
    let a = World::generate(&c, 7).unwrap();
    let b = World::generate(&c, 7).unwrap();
    let other = World::generate(&c, 8).unwrap();
    assert_eq!(a.rocks(), b.rocks());
    assert_eq!(a.craters(), b.craters());
    assert_eq!(a.landmarks(), b.landmarks());
    let mut differ = 0;
    for i in 0..200 {
        let (n, e) = (f64::from(i) * 1.37 - 130.0, f64::from(i % 17) * 7.1 - 60.0);
        assert_eq!(a.elevation_m(n, e).to_bits(), b.elevation_m(n, e).to_bits());
        assert_eq!(a.albedo(n, e).to_bits(), b.albedo(n, e).to_bits());
        assert_eq!(a.soil(n, e), b.soil(n, e));
        if (a.elevation_m(n, e) - other.elevation_m(n, e)).abs() > 1e-6 {
            differ += 1;
        }
    }
    assert!(differ > 190, "another seed must give another site ({differ}/200 differ)");
    assert_ne!(a.rocks(), other.rocks());
    // Streams are independent: changing the crater density does not move the rocks.
    let mut c2 = c.clone();
    c2.craters.density_per_km2_above_100m *= 2.0;
    let a2 = World::generate(&c2, 7).unwrap();
    assert_ne!(a2.craters().len(), a.craters().len());
    let xy = |w: &World| w.rocks().iter().map(|r| (r.center.x, r.center.y)).collect::<Vec<_>>();
    assert_eq!(xy(&a2), xy(&a));
}

#[test]
fn bad_config_is_an_error_naming_the_field() {
    let mut c = small_config();
    c.rocks.k_fraction = 0.9;
    let e = World::generate(&c, 1).unwrap_err();
    assert!(matches!(e, WorldError::OutOfRange { field: "rocks.k_fraction", .. }));
    let mut c = small_config();
    c.rocks.inner_min_diameter_m = 0.005;
    c.rocks.inner_radius_m = 2000.0;
    c.rocks.outer_radius_m = 2000.0;
    let e = World::generate(&c, 1).unwrap_err();
    assert!(matches!(e, WorldError::TooMany { field: "rocks.inner_min_diameter_m", .. }), "{e}");
    let mut c = small_config();
    c.sand.ripple_wavelength_m = f64::NAN;
    let e = World::generate(&c, 1).unwrap_err();
    assert!(e.to_string().contains("sand.ripple_wavelength_m"));
}

#[test]
fn elevation_is_finite_and_rms_slope_is_realistic() {
    let w = default_world();
    let cfg = w.config();
    // No NaN over a large grid (rocks included).
    let dem = w.sample_dem(-1000.0, -1000.0, 2000.0 / 299.0, 300, 300);
    assert!(dem.iter().all(|h| h.is_finite()));
    let (lo, hi) = dem.iter().fold((f32::MAX, f32::MIN), |(a, b), &h| (a.min(h), b.max(h)));
    assert!(hi - lo > 2.0 && hi - lo < 200.0, "relief {lo}..{hi}");
    // RMS slope over a 1 m baseline on the bare terrain.
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let mut s2 = 0.0;
    let n = 20_000;
    for _ in 0..n {
        let a = rng.random_range(-900.0..900.0);
        let b = rng.random_range(-900.0..900.0);
        let az: f64 = rng.random_range(0.0..std::f64::consts::TAU);
        let dh = w.terrain_elevation_m(a + az.cos(), b + az.sin()) - w.terrain_elevation_m(a, b);
        s2 += dh * dh;
    }
    let rms_deg = (s2 / f64::from(n)).sqrt().atan().to_degrees();
    let target = cfg.relief.rms_slope_1m_deg;
    // The relief is calibrated to the target; craters and ripples add to it, sand smooths some.
    // Mars landing sites: a few degrees at 1 m.
    eprintln!("RMS slope at 1 m: {rms_deg:.2}° (relief alone {target}°)");
    assert!(rms_deg > target && rms_deg < 2.2 * target && rms_deg < 8.0, "RMS slope {rms_deg}°");
    // Smaller baselines are rougher (H < 1): s(0.1 m) / s(1 m) ≈ 10^(1 − H).
    let mut s2f = 0.0;
    for _ in 0..n {
        let a = rng.random_range(-900.0..900.0);
        let b = rng.random_range(-900.0..900.0);
        let dh = w.terrain_elevation_m(a + 0.1, b) - w.terrain_elevation_m(a, b);
        s2f += (dh / 0.1).powi(2);
    }
    let ratio = (s2f / f64::from(n)).sqrt() / (s2 / f64::from(n)).sqrt();
    let expect = 10f64.powf(1.0 - cfg.relief.hurst);
    assert!(ratio > 0.7 * expect && ratio < 1.3 * expect, "{ratio} vs {expect}");
}

#[test]
fn relief_alone_has_the_configured_roughness_and_is_continuous() {
    for (slope_deg, seed) in [(3.0, 1u64), (1.0, 2)] {
        let mut c = small_config();
        c.relief.rms_slope_1m_deg = slope_deg;
        c.craters.density_per_km2_above_100m = 0.0;
        c.sand.area_fraction = 0.0;
        c.hills.count = 0;
        let w = World::generate(&c, seed).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(seed + 10);
        let n = 20_000;
        let mut s2 = 0.0;
        let mut jump: f64 = 0.0;
        for _ in 0..n {
            let a = rng.random_range(-190.0..190.0);
            let b = rng.random_range(-190.0..190.0);
            let az: f64 = rng.random_range(0.0..std::f64::consts::TAU);
            let h0 = w.terrain_elevation_m(a, b);
            s2 += (w.terrain_elevation_m(a + az.cos(), b + az.sin()) - h0).powi(2);
            jump = jump.max((w.terrain_elevation_m(a + 1e-6, b) - h0).abs());
        }
        let rms_deg = (s2 / f64::from(n)).sqrt().atan().to_degrees();
        // Calibration on 4096 samples (≈ 1.5 % RMS error) and this estimate (≈ 1 %): 6 %.
        assert!((rms_deg / slope_deg - 1.0).abs() < 0.06, "{rms_deg}° vs {slope_deg}°");
        // Continuity: a micrometre step moves the surface by far less than a millimetre.
        assert!(jump < 1e-5, "jump {jump}");
    }
}

#[test]
fn meridiani_preset_is_a_dark_sand_plain() {
    let mut c = WorldConfig::meridiani();
    c.extent_north_m = 300.0;
    c.extent_east_m = 300.0;
    c.rocks.outer_radius_m = 50.0;
    let w = World::generate(&c, 5).unwrap();
    let (mut sand, mut albedo) = (0, 0.0);
    for i in 0..400 {
        let (n, e) = (f64::from(i % 20) * 7.3 - 70.0, f64::from(i / 20) * 6.9 - 70.0);
        sand += usize::from(w.soil(n, e) == Soil::Sand);
        albedo += w.albedo(n, e);
    }
    assert!(sand > 330, "{sand}/400 sand");
    assert!(albedo / 400.0 < 0.2, "mean albedo {}", albedo / 400.0);
    assert!(w.hills().is_empty());
}

#[test]
fn rays_hit_points_on_rocks_known_from_truth() {
    let w = default_world();
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let (mut verified, mut tried) = (0, 0);
    let mut worst: f64 = 0.0;
    for (k, r) in w.rocks().iter().enumerate().filter(|(_, r)| r.diameter_m > 0.15).take(120) {
        // A point on the upper half of the rock, and its outward normal.
        let u = loop {
            let v = Vector3::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(0.3..1.0));
            if v.norm() <= 1.0 {
                break v.normalize();
            }
        };
        // Along u from the centre (unit-sphere coordinates), the surface is where the sphere or
        // the first facet plane is reached; its normal is that of the sphere or the facet.
        let (mut lambda, mut g) = (1.0, u);
        for f in &r.facets {
            let rate = f.normal.dot(&u);
            if rate > 0.0 && f.offset / rate < lambda {
                lambda = f.offset / rate;
                g = f.normal;
            }
        }
        let p = r.center + r.r_world_rock * r.semi_axes_m.component_mul(&(u * lambda));
        if -p.z < w.terrain_elevation_m(p.x, p.y) + 1e-3 {
            continue;
        }
        let normal = (r.r_world_rock * g.component_div(&r.semi_axes_m)).normalize();
        let o = p + (normal + Vector3::new(0.0, 0.0, -0.5)).normalize() * 1.5;
        if -o.z < w.terrain_elevation_m(o.x, o.y) + 0.05 {
            continue; // an undercut facet faces the ground: no camera could stand there
        }
        tried += 1;
        let (ok, err, hit) = check_cast(w, o, p, &format!("rock {k}"));
        if ok {
            verified += 1;
            worst = worst.max(err);
            assert!(hit.is_rock && hit.rock_index == Some(k));
            assert!((hit.normal - normal).norm() < 1e-6);
        }
    }
    assert!(verified >= 8 * tried / 10, "{verified}/{tried} verified");
    // The top of a rock, straight from above.
    for r in w.rocks().iter().take(50) {
        let hit = w.cast_ray(r.top + Vector3::new(0.0, 0.0, -2.0), Vector3::new(0.0, 0.0, 1.0), 5.0).unwrap();
        assert!((hit.point - r.top).norm() < 1e-3 || hit.distance_m < 2.0 - 1e-3);
    }
    eprintln!("rock points: {verified}/{tried} verified, worst error {worst:.2e} m");
}

#[test]
fn rays_hit_terrain_points() {
    let w = default_world();
    let mut rng = ChaCha8Rng::seed_from_u64(12);
    let (mut verified, mut tried) = (0, 0);
    let mut worst: f64 = 0.0;
    // Steep rays anywhere on the site, and Navcam-like grazing rays from 1.5 m near the lander.
    for i in 0..240 {
        let (p, o) = if i % 2 == 0 {
            let (n, e) = (rng.random_range(-800.0..800.0), rng.random_range(-800.0..800.0));
            let p = Vector3::new(n, e, -w.terrain_elevation_m(n, e));
            let el: f64 = rng.random_range(20f64..80.0).to_radians();
            let az: f64 = rng.random_range(0.0..std::f64::consts::TAU);
            let back = Vector3::new(-el.cos() * az.cos(), -el.cos() * az.sin(), -el.sin());
            (p, p + back * 3.0)
        } else {
            let az: f64 = rng.random_range(0.0..std::f64::consts::TAU);
            let range = rng.random_range(3.0..10.0);
            let (n, e) = (range * az.cos(), range * az.sin());
            let o = Vector3::new(0.0, 0.0, -(w.terrain_elevation_m(0.0, 0.0) + 1.5));
            (Vector3::new(n, e, -w.terrain_elevation_m(n, e)), o)
        };
        if w.rock_above(p.x, p.y).is_some() {
            continue;
        }
        tried += 1;
        let (ok, err, hit) = check_cast(w, o, p, &format!("ray {i}"));
        if ok {
            verified += 1;
            worst = worst.max(err);
            assert!(!hit.is_rock && hit.normal.z < 0.0);
            assert!((hit.albedo - w.albedo(p.x, p.y)).abs() < 1e-2);
        }
    }
    assert!(verified >= 7 * tried / 10, "{verified}/{tried} verified");
    eprintln!("terrain points: {verified}/{tried} verified, worst error {worst:.2e} m");
}

#[test]
fn sky_rays_miss_and_long_rays_reach_the_hills() {
    let w = default_world();
    let o = Vector3::new(0.0, 0.0, -(w.terrain_elevation_m(0.0, 0.0) + 1.5));
    for az in 0..36 {
        let a = f64::from(az) * 10f64.to_radians();
        for el_deg in [5.0f64, 20.0, 60.0, 90.0] {
            let el = el_deg.to_radians();
            let d = Vector3::new(el.cos() * a.cos(), el.cos() * a.sin(), -el.sin());
            let h = w.cast_ray(o, d, 1.0e5);
            // Low rays may meet a hill on the horizon, nothing else.
            let on_hill = h.is_some_and(|h| {
                w.hills().iter().any(|k| (h.point.x - k.north_m).hypot(h.point.y - k.east_m) < k.radius_major_m)
            });
            assert!(h.is_none() || (el_deg < 10.0 && on_hill), "az {az}0° el {el_deg}°: {h:?}");
        }
    }
    // Toward each hill summit: a hit at the hill (2–3 km), not in the sky.
    for h in w.hills() {
        let summit = Vector3::new(h.north_m, h.east_m, -w.terrain_elevation_m(h.north_m, h.east_m));
        let aim = summit + Vector3::new(0.0, 0.0, 0.5 * h.height_m);
        let hit = w.cast_ray(o, aim - o, 1.0e4).unwrap();
        let dist = (hit.point.x - h.north_m).hypot(hit.point.y - h.east_m);
        assert!(dist < h.radius_major_m, "{dist}");
        assert!((-hit.point.z - w.elevation_m(hit.point.x, hit.point.y)).abs() < 1e-3);
    }
    assert!(w.cast_ray(o, Vector3::zeros(), 10.0).is_none());
    assert!(w.cast_ray(o, Vector3::new(f64::NAN, 0.0, 1.0), 10.0).is_none());
}

#[test]
fn points_behind_rocks_are_in_shadow() {
    let w = default_world();
    let mut shadowed_lit = 0;
    let landmarks: Vec<&Rock> = w.rocks().iter().filter(|r| r.is_landmark).collect();
    assert!(!landmarks.is_empty());
    for (i, r) in landmarks.iter().enumerate() {
        let az = 0.7 + i as f64;
        let el = 10f64.to_radians();
        let sun = Vector3::new(el.cos() * az.cos(), el.cos() * az.sin(), -el.sin());
        let off = 1.02 * r.semi_axes_m.x;
        let (n, e) = (r.center.x - off * az.cos(), r.center.y - off * az.sin());
        let p = Vector3::new(n, e, -w.elevation_m(n, e));
        assert!(w.occluded(p, sun, 100.0), "rock {i}: the sun is behind the rock");
        // The same point with the sun high on the other side.
        let el2 = 70f64.to_radians();
        let away = Vector3::new(-el2.cos() * az.cos(), -el2.cos() * az.sin(), -el2.sin());
        if !w.occluded(p, away, 100.0) {
            shadowed_lit += 1;
        }
    }
    assert!(shadowed_lit * 3 >= landmarks.len() * 2, "{shadowed_lit}/{}", landmarks.len());
    // Zenith sun on open ground: lit.
    let mut lit = 0;
    for i in 0..50 {
        let (n, e) = (f64::from(i) * 13.7 - 300.0, 250.0 - f64::from(i) * 9.1);
        let p = Vector3::new(n, e, -w.elevation_m(n, e));
        lit += usize::from(!w.occluded(p, Vector3::new(0.0, 0.0, -1.0), 1000.0));
    }
    assert!(lit >= 48, "{lit}/50");
}

#[test]
fn landmarks_soil_and_dem() {
    let w = default_world();
    let lm = w.landmarks();
    let count = |k| lm.iter().filter(|l| l.kind == k).count();
    assert_eq!(count(LandmarkKind::HillTop), w.config().hills.count as usize);
    assert_eq!(count(LandmarkKind::LargeRock), w.config().rocks.landmark_count as usize);
    assert!(count(LandmarkKind::CraterRim) > 0);
    for (i, l) in lm.iter().enumerate() {
        assert_eq!(l.id as usize, i);
        if l.kind == LandmarkKind::HillTop {
            let d = l.position.x.hypot(l.position.y);
            assert!((2000.0..=3000.0).contains(&d));
        }
        if l.kind == LandmarkKind::LargeRock {
            assert!((w.elevation_m(l.position.x, l.position.y) + l.position.z).abs() < 1e-6);
        }
    }
    // DEM = elevation_m on its grid.
    let dem = w.sample_dem(-5.0, 3.0, 0.25, 8, 6);
    for r in 0..8 {
        for c in 0..6 {
            let h = w.elevation_m(-5.0 + 0.25 * r as f64, 3.0 + 0.25 * c as f64) as f32;
            assert_eq!(dem[r * 6 + c].to_bits(), h.to_bits());
        }
    }
    // Soil: rocks are bedrock; a sandy world is sand; every class appears on the default site.
    let r = &w.rocks()[0];
    assert_eq!(w.soil(r.top.x, r.top.y), Soil::Bedrock);
    let mut seen = std::collections::HashSet::new();
    for i in 0..4000 {
        let (n, e) = (f64::from(i % 63) * 29.3 - 900.0, f64::from(i / 63) * 28.1 - 900.0);
        seen.insert(w.soil(n, e));
    }
    assert_eq!(seen.len(), 4, "{seen:?}");
    let mut c = small_config();
    c.sand.area_fraction = 1.0;
    let sandy = World::generate(&c, 3).unwrap();
    let sand = (0..100).filter(|&i| sandy.soil(f64::from(i) * 3.1, 17.0) == Soil::Sand).count();
    assert!(sand > 90);
}

/// A Navcam-like render: 1024 × 1024, 45° field of view, 1.5 m above the ground, 30° down.
/// `cargo test -p sim --release world::tests::bench -- --ignored --nocapture`
#[test]
#[ignore = "benchmark: run in release with --nocapture"]
fn bench_navcam_render() {
    use rayon::prelude::*;
    let t0 = std::time::Instant::now();
    let w = World::generate(&WorldConfig::default(), 2004).unwrap();
    let gen_s = t0.elapsed().as_secs_f64();
    let size = 1024usize;
    let f = 0.5 * size as f64 / (22.5f64.to_radians()).tan();
    let pitch = 30f64.to_radians();
    let fwd = Vector3::new(pitch.cos(), 0.0, pitch.sin());
    let right = Vector3::new(0.0, 1.0, 0.0);
    let down = fwd.cross(&right);
    let o = Vector3::new(0.0, 0.0, -(w.elevation_m(0.0, 0.0) + 1.5));
    let el = 40f64.to_radians();
    let az = 120f64.to_radians();
    let sun = Vector3::new(el.cos() * az.cos(), el.cos() * az.sin(), -el.sin());
    let ray = |i: usize| {
        let (row, col) = (i / size, i % size);
        let x = (col as f64 - 0.5 * (size as f64 - 1.0)) / f;
        let y = (row as f64 - 0.5 * (size as f64 - 1.0)) / f;
        fwd + right * x + down * y
    };
    let t1 = std::time::Instant::now();
    let hits: Vec<Option<Hit>> = (0..size * size).into_par_iter().map(|i| w.cast_ray(o, ray(i), 500.0)).collect();
    let primary_s = t1.elapsed().as_secs_f64();
    let t2 = std::time::Instant::now();
    let img: Vec<u8> = hits
        .par_iter()
        .map(|h| match h {
            None => 0,
            Some(h) => {
                let lit = !w.occluded(h.point, sun, 200.0);
                let shade = if lit { h.normal.dot(&sun).max(0.0) } else { 0.0 } + 0.15;
                (h.albedo * shade * 3.0 * 255.0).clamp(0.0, 255.0) as u8
            }
        })
        .collect();
    let shadow_s = t2.elapsed().as_secs_f64();
    let rays = (size * size) as f64;
    let rock_px = hits.iter().filter(|h| h.is_some_and(|h| h.is_rock)).count();
    println!(
        "world generation {gen_s:.2} s ({} craters, {} rocks); primary rays {:.0}/s ({primary_s:.2} s); \
         shadow rays + shading {:.0}/s ({shadow_s:.2} s); rock pixels {rock_px}; threads {}",
        w.craters().len(),
        w.rocks().len(),
        rays / primary_s,
        rays / shadow_s,
        rayon::current_num_threads()
    );
    std::fs::write("/tmp/sim-world-navcam.pgm", [format!("P5 {size} {size} 255\n").into_bytes(), img].concat())
        .unwrap();
}
