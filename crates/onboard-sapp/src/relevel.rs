//! Ground processing of the onboard solution: each drive's tilt drift taken out with what the
//! accelerometers measured when the rover stopped.
//!
//! Onboard, the gyros carry the attitude through a drive from the levelling at its start, and the
//! odometry's steps are rotated into S with it; the accelerometers level the rover again only at
//! rest, at the next drive's start. A gyro bias therefore tilts every step of a drive by a
//! growing error, and the height the drive adds is off by that error integrated along the path.
//! On gusev-1km seed 101 the onboard pitch was 0.3–0.8° off at the drive ends, always the same way,
//! and the heights 3.2 m off over 1078 m (`examples/drive_pitch.rs` of `roverloc`).
//!
//! On the ground the next levelling is known. [`relevel`] takes the tilt correction at each drive's
//! end — the turn that carries the propagated attitude onto the next drive's levelled tilt, its
//! heading kept (the heading is the sun's business) — as growing linearly in time through the
//! drive (a constant bias). It rotates each odometry step and attitude of the drive by its share
//! of it, and moves everything after by what the drive's end moved. The covariances are left as
//! they are. The onboard solution itself is the rover's own, real-time estimate and stays as it
//! was.

use std::collections::BTreeMap;

use mars_frames::Pose;
use nalgebra::{UnitQuaternion, Vector3};

use crate::attitude::{attitude, heading_of};
use crate::estimate::{OnboardSolution, PoseWithCov};

/// A drive's correction: its time span and the tilt turn at its end (scaled axis, S frame).
#[derive(Debug, Clone, Copy)]
struct DriveCorrection {
    t0: f64,
    t1: f64,
    turn: Vector3<f64>,
}

/// The drives' tilt drifts taken out (module docs). `image_times` gives each image's time, for the
/// image poses; an image without one keeps its pose.
pub fn relevel(solution: &OnboardSolution, image_times: &BTreeMap<String, f64>) -> OnboardSolution {
    let mut out = solution.clone();
    // Samples by drive, in time order.
    let mut by_drive: BTreeMap<usize, Vec<usize>> = BTreeMap::new();
    for (k, s) in solution.samples.iter().enumerate() {
        by_drive.entry(s.drive_index).or_default().push(k);
    }
    let mut corrections: Vec<DriveCorrection> = Vec::new();
    let mut offset = Vector3::zeros();
    for (&d, idx) in &by_drive {
        let (Some(&first), Some(&last)) = (idx.first(), idx.last()) else { continue };
        let (t0, t1) = (solution.samples[first].tdb_s, solution.samples[last].tdb_s);
        // The next drive's levelling, where this drive left the rover.
        let q_end = solution.samples[last].pose.t_s_rover.rotation();
        let turn = solution
            .attitude_fixes
            .iter()
            .find(|f| f.drive_index == d + 1)
            .map(|f| {
                let levelled = attitude(heading_of(&q_end), f.tilt);
                (levelled * q_end.inverse()).scaled_axis()
            })
            .filter(|w| w.iter().all(|v| v.is_finite()))
            .unwrap_or_else(Vector3::zeros);
        let share = |t: f64| if t1 > t0 { ((t - t0) / (t1 - t0)).clamp(0.0, 1.0) } else { 1.0 };
        // Rebuild the drive's positions from its steps, each turned by its share of the correction.
        let mut prev_old = solution.samples[first].pose.t_s_rover.translation();
        let mut prev_new = prev_old + offset;
        for &k in idx {
            let s = &solution.samples[k];
            let r = UnitQuaternion::from_scaled_axis(turn * share(s.tdb_s));
            let p_old = s.pose.t_s_rover.translation();
            let p_new = prev_new + r * (p_old - prev_old);
            (prev_old, prev_new) = (p_old, p_new);
            out.samples[k].pose = moved(&s.pose, p_new, r * s.pose.t_s_rover.rotation());
        }
        offset = prev_new - prev_old;
        corrections.push(DriveCorrection { t0, t1, turn });
    }
    // How far each sample moved.
    let disp: Vec<Vector3<f64>> = out
        .samples
        .iter()
        .zip(&solution.samples)
        .map(|(n, o)| n.pose.t_s_rover.translation() - o.pose.t_s_rover.translation())
        .collect();
    // A pose at time t moves as the latest sample at or before it (inside a drive, the drive's
    // steps so far; between drives, the last drive's end; before any, not at all), and inside a
    // drive it turns by the drive's share of the correction.
    let shift = |t: f64, pose: &PoseWithCov| -> PoseWithCov {
        let k = solution.samples.partition_point(|s| s.tdb_s <= t);
        let by = k.checked_sub(1).map_or_else(Vector3::zeros, |k| disp[k]);
        let q = match corrections.iter().find(|c| c.t0 <= t && t <= c.t1) {
            Some(c) => {
                let f = if c.t1 > c.t0 { (t - c.t0) / (c.t1 - c.t0) } else { 1.0 };
                UnitQuaternion::from_scaled_axis(c.turn * f) * pose.t_s_rover.rotation()
            }
            None => pose.t_s_rover.rotation(),
        };
        moved(pose, pose.t_s_rover.translation() + by, q)
    };
    for (id, pose) in &solution.image_poses {
        if let Some(&t) = image_times.get(id)
            && let Some(p) = out.image_poses.get_mut(id)
        {
            *p = shift(t, pose);
        }
    }
    for (id, site) in &solution.sites {
        let p = site.t_s_site.translation();
        let probe = PoseWithCov {
            t_s_rover: Pose::from_parts(UnitQuaternion::identity(), p),
            t_site_rover: Pose::identity(),
            site: *id,
            position_cov_s_m2: site.position_cov_s_m2,
            heading_sigma_rad: 0.0,
            tilt_sigma_rad: 0.0,
            distance_m: site.distance_m,
        };
        let q = shift(site.tdb_s, &probe).t_s_rover.translation();
        if let Some(s) = out.sites.get_mut(id) {
            s.t_s_site = Pose::from_parts(UnitQuaternion::identity(), q);
        }
    }
    // The parent-relative site frames and every pose's site-frame pose follow.
    let t_s_sites: BTreeMap<u32, Pose<mars_frames::S, mars_frames::Site>> =
        out.sites.iter().map(|(k, v)| (*k, v.t_s_site)).collect();
    for s in out.sites.values_mut() {
        s.t_parent_site = match s.parent.and_then(|p| t_s_sites.get(&p)) {
            Some(tp) => (tp.inverse() * s.t_s_site).relabel(),
            None => s.t_s_site.relabel(),
        };
    }
    let rebase = |p: &mut PoseWithCov| {
        if let Some(ts) = t_s_sites.get(&p.site) {
            p.t_site_rover = ts.inverse() * p.t_s_rover;
        }
    };
    out.samples.iter_mut().for_each(|s| rebase(&mut s.pose));
    out.image_poses.values_mut().for_each(rebase);
    out
}

/// `pose` with the rover at `p` and attitude `q` (S frame).
fn moved(pose: &PoseWithCov, p: Vector3<f64>, q: UnitQuaternion<f64>) -> PoseWithCov {
    PoseWithCov { t_s_rover: Pose::from_parts(q, p), ..*pose }
}
