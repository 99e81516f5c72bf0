//! The rover's onboard hazard avoidance, modelled on MER's AutoNav (GESTALT: Goldberg, Maimone
//! and Matthies 2002; Biesiadecki and Maimone 2006).
//!
//! Every cycle the rover looks ahead (the front Hazcams' wedge), grades the ground it sees on a
//! grid of cells registered in its *onboard* frame, and picks among a fan of arcs the one that
//! keeps its footprint off hazard cells and gets closest to the goal; it drives a short step of
//! it and looks again. Where no arc ahead is safe it turns in place toward the smallest turn that
//! opens one; where no turn does, it gives up.
//!
//! What the rover sees is the true ground around its *true* pose, placed in its map by its
//! *estimated* pose (IMU heading, wheel odometry): a hazard seen from one place and passed at
//! another is where the drift since then puts it, as on the real rover. Grading a cell: the
//! ground is sampled on a 4×4 grid in each cell; a plane is fitted to the lowest samples of the
//! 5×5 cells around it (the ground under any rock); the cell's step is how far its highest
//! (lowest) sample stands above (below) that plane, and a plane steeper than `slope_limit_deg`
//! makes the cell impassable. A cell under
//! a wheel track may not step more than `step_limit_m` (what a wheel climbs); one under the belly,
//! between the tracks, not more than `belly_clearance_m`.

use std::collections::HashMap;

use serde::{Deserialize, Serialize};

use super::RoverError;
use super::config::RoverGeometry;
use super::drive::{screw, wrap_pi};

/// Parameters of the onboard hazard avoidance.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AutoNavConfig {
    /// Side of a map cell, metres (GESTALT: 0.2 m).
    pub cell_m: f64,
    /// Nearest ground the Hazcams see ahead of the rover origin, metres.
    pub sense_min_range_m: f64,
    /// Farthest ground graded, metres.
    pub sense_range_m: f64,
    /// Half the horizontal field of the look-ahead wedge, degrees (MER Hazcam: ≈ 53°).
    pub sense_half_angle_deg: f64,
    /// Largest step a wheel track may cross: a sample standing farther than this from the patch's
    /// plane, metres.
    pub step_limit_m: f64,
    /// Largest step under the belly, between the wheel tracks, metres.
    pub belly_clearance_m: f64,
    /// A patch steeper than this is a hazard, degrees.
    pub slope_limit_deg: f64,
    /// Margin kept around the rover's footprint (wheels and body), metres.
    pub margin_m: f64,
    /// Length driven between looks, metres (MER: 0.35–0.5 m).
    pub cycle_m: f64,
    /// Length of each arc checked for hazards, metres.
    pub lookahead_m: f64,
    /// Tightest arc radius of the fan, metres.
    pub min_radius_m: f64,
    /// Arcs in the fan (odd: the straight one in the middle).
    pub arcs: usize,
    /// A goal off the heading by more than this is first turned to in place, degrees.
    pub max_goal_bearing_deg: f64,
    /// The goal is reached when the onboard estimate is this close to it, metres.
    pub goal_tolerance_m: f64,
    /// A goal the rover cannot stand on (a hazard under its footprint there) is reached this
    /// close, metres.
    pub blocked_goal_radius_m: f64,
    /// Times the rover may back away (`cycle_m` straight back) from a place where no arc and no
    /// turn is safe before it gives up.
    pub max_back_ups: usize,
    /// Cycles allowed per metre of the goal's initial distance before the rover gives up (plus 40).
    pub max_cycles_per_m: f64,
}

impl Default for AutoNavConfig {
    fn default() -> Self {
        Self {
            cell_m: 0.2,
            sense_min_range_m: 0.5,
            sense_range_m: 3.5,
            sense_half_angle_deg: 53.0,
            step_limit_m: 0.2,
            belly_clearance_m: 0.3,
            slope_limit_deg: 25.0,
            margin_m: 0.1,
            cycle_m: 0.5,
            lookahead_m: 3.0,
            min_radius_m: 1.5,
            arcs: 15,
            max_goal_bearing_deg: 40.0,
            goal_tolerance_m: 0.25,
            blocked_goal_radius_m: 2.0,
            max_back_ups: 3,
            max_cycles_per_m: 6.0,
        }
    }
}

impl AutoNavConfig {
    /// Checks every field; the error names the first at fault.
    pub fn validate(&self) -> Result<(), RoverError> {
        let bad = |field, value, reason| Err(RoverError::InvalidConfig { field, value, reason });
        for (field, v) in [
            ("autonav.cell_m", self.cell_m),
            ("autonav.sense_range_m", self.sense_range_m),
            ("autonav.sense_half_angle_deg", self.sense_half_angle_deg),
            ("autonav.step_limit_m", self.step_limit_m),
            ("autonav.belly_clearance_m", self.belly_clearance_m),
            ("autonav.slope_limit_deg", self.slope_limit_deg),
            ("autonav.cycle_m", self.cycle_m),
            ("autonav.lookahead_m", self.lookahead_m),
            ("autonav.min_radius_m", self.min_radius_m),
            ("autonav.max_goal_bearing_deg", self.max_goal_bearing_deg),
            ("autonav.goal_tolerance_m", self.goal_tolerance_m),
            ("autonav.blocked_goal_radius_m", self.blocked_goal_radius_m),
            ("autonav.max_cycles_per_m", self.max_cycles_per_m),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return bad(field, v, "must be finite and positive");
            }
        }
        for (field, v) in [("autonav.sense_min_range_m", self.sense_min_range_m), ("autonav.margin_m", self.margin_m)] {
            if !(v.is_finite() && v >= 0.0) {
                return bad(field, v, "must be finite and not negative");
            }
        }
        if self.cell_m > 1.0 || self.cell_m < 0.02 {
            return bad("autonav.cell_m", self.cell_m, "must be within [0.02, 1] m");
        }
        if self.sense_range_m > 20.0 || self.sense_range_m <= self.sense_min_range_m {
            return bad(
                "autonav.sense_range_m",
                self.sense_range_m,
                "must exceed sense_min_range_m and be at most 20 m",
            );
        }
        if self.sense_half_angle_deg >= 90.0 {
            return bad("autonav.sense_half_angle_deg", self.sense_half_angle_deg, "must be below 90°");
        }
        if self.max_goal_bearing_deg > 180.0 {
            return bad("autonav.max_goal_bearing_deg", self.max_goal_bearing_deg, "must be at most 180°");
        }
        if self.arcs.is_multiple_of(2) || self.arcs > 101 {
            return bad("autonav.arcs", self.arcs as f64, "must be odd and at most 101");
        }
        if self.lookahead_m > 20.0 {
            return bad("autonav.lookahead_m", self.lookahead_m, "must be at most 20 m");
        }
        Ok(())
    }
}

/// A planar pose: north, east, heading (radians from north toward east).
pub type Pose2 = (f64, f64, f64);

/// The rover's hazard map: graded cells in its onboard frame, each with its step, metres
/// (infinite: too steep, or off the ground).
#[derive(Debug, Clone, Default)]
pub struct HazardMap {
    cell_m: f64,
    cells: HashMap<(i64, i64), f64>,
}

/// Samples per cell side when grading.
const SAMPLES: usize = 4;

impl HazardMap {
    /// An empty map with cells of `cell_m`.
    pub fn new(cell_m: f64) -> Self {
        Self { cell_m, cells: HashMap::new() }
    }

    fn key(&self, north: f64, east: f64) -> (i64, i64) {
        ((north / self.cell_m).floor() as i64, (east / self.cell_m).floor() as i64)
    }

    /// The step of the cell holding (north, east), metres (0 where not seen).
    pub fn step_m(&self, north: f64, east: f64) -> f64 {
        self.cells.get(&self.key(north, east)).copied().unwrap_or(0.0)
    }

    /// Cells graded so far, and of them those stepping more than `limit_m`.
    pub fn counts(&self, limit_m: f64) -> (usize, usize) {
        (self.cells.len(), self.cells.values().filter(|h| **h > limit_m).count())
    }

    /// One look: grades the wedge ahead of the rover. `height(n, e)` is the true ground (metres,
    /// up), `truth` the true pose, `est` the onboard estimate the map is kept in.
    pub fn sense(&mut self, c: &AutoNavConfig, est: Pose2, truth: Pose2, height: &dyn Fn(f64, f64) -> f64) {
        let cell = self.cell_m;
        let (se, ce) = est.2.sin_cos();
        let (st, ct) = truth.2.sin_cos();
        // Body coordinates of an onboard-map point, and the true site point they are.
        let to_body = |n: f64, e: f64| {
            let (dn, de) = (n - est.0, e - est.1);
            (ce * dn + se * de, -se * dn + ce * de)
        };
        let to_true = |x: f64, y: f64| (truth.0 + ct * x - st * y, truth.1 + st * x + ct * y);
        let half = c.sense_half_angle_deg.to_radians();
        let in_wedge = |x: f64, y: f64| {
            let r = x.hypot(y);
            r >= c.sense_min_range_m && r <= c.sense_range_m && y.atan2(x).abs() <= half
        };
        // Cells of the onboard grid in the wedge, with a border of one for the patches.
        let r = c.sense_range_m + 2.0 * cell;
        let (k0, l0) = self.key(est.0 - r, est.1 - r);
        let (k1, l1) = self.key(est.0 + r, est.1 + r);
        let mut stats: HashMap<(i64, i64), (f64, f64, f64)> = HashMap::new(); // (mean, max, min)
        let centre = |k: i64| (k as f64 + 0.5) * cell;
        let mut wedge = Vec::new();
        for k in k0..=k1 {
            for l in l0..=l1 {
                let (x, y) = to_body(centre(k), centre(l));
                if in_wedge(x, y) {
                    wedge.push((k, l));
                }
            }
        }
        let mut stat = |k: i64, l: i64| -> (f64, f64, f64) {
            *stats.entry((k, l)).or_insert_with(|| {
                let (mut sum, mut hi, mut lo) = (0.0, f64::NEG_INFINITY, f64::INFINITY);
                for a in 0..SAMPLES {
                    for b in 0..SAMPLES {
                        let n = (k as f64 + (a as f64 + 0.5) / SAMPLES as f64) * cell;
                        let e = (l as f64 + (b as f64 + 0.5) / SAMPLES as f64) * cell;
                        let (x, y) = to_body(n, e);
                        let (tn, te) = to_true(x, y);
                        let h = height(tn, te);
                        // Off the ground (NaN): a hazard, not a free cell.
                        let h = if h.is_finite() { h } else { f64::INFINITY };
                        sum += h;
                        hi = hi.max(h);
                        lo = lo.min(h);
                    }
                }
                (sum / (SAMPLES * SAMPLES) as f64, hi, lo)
            })
        };
        let slope_limit = c.slope_limit_deg.to_radians().tan();
        for &(k, l) in &wedge {
            // Least-squares plane z = z0 + a·dn + b·de through the lowest samples of the 5×5
            // cells around (the ground under any rock), and the centre cell's step from it.
            let mut patch = [(0.0, 0.0, 0.0); 25];
            for (i, p) in patch.iter_mut().enumerate() {
                *p = stat(k + i as i64 / 5 - 2, l + i as i64 % 5 - 2);
            }
            let step = if patch.iter().any(|p| !p.2.is_finite()) {
                f64::INFINITY
            } else {
                let z0 = patch.iter().map(|p| p.2).sum::<f64>() / 25.0;
                let (mut a, mut b) = (0.0, 0.0);
                for (i, p) in patch.iter().enumerate() {
                    a += ((i / 5) as f64 - 2.0) * p.2;
                    b += ((i % 5) as f64 - 2.0) * p.2;
                }
                // Σ u² over the patch is 50 cells²; a, b per metre.
                let (a, b) = (a / (50.0 * cell), b / (50.0 * cell));
                let centre = patch[12];
                if a.hypot(b) > slope_limit { f64::INFINITY } else { (centre.1 - z0).max(z0 - centre.2) }
            };
            self.cells.insert((k, l), step);
        }
    }
}

/// The rover's footprint in its own axes (x forward, y right), grown by `margin`: the box over the
/// wheels (front, rear, half width), and the wheel tracks' inner and outer |y|.
#[derive(Debug, Clone, Copy)]
struct Footprint {
    front: f64,
    rear: f64,
    half_width: f64,
    track_inner: f64,
    step_limit: f64,
    belly_limit: f64,
}

fn footprint(g: &RoverGeometry, c: &AutoNavConfig) -> Footprint {
    let wheel_half_width = 0.6 * g.wheel_radius_m;
    Footprint {
        front: g.front_x_m + g.wheel_radius_m + c.margin_m,
        rear: g.rear_x_m - g.wheel_radius_m - c.margin_m,
        half_width: g.half_track_m + wheel_half_width + c.margin_m,
        track_inner: g.half_track_m - wheel_half_width - c.margin_m,
        step_limit: c.step_limit_m,
        belly_limit: c.belly_clearance_m,
    }
}

/// The pose reached along an arc of curvature `kappa` (1/m, positive turning right) after `s`
/// metres from `p`.
pub fn along_arc(p: Pose2, kappa: f64, s: f64) -> Pose2 {
    let d = screw(1.0, 0.0, kappa, s);
    let (sh, ch) = p.2.sin_cos();
    (p.0 + ch * d.x - sh * d.y, p.1 + sh * d.x + ch * d.y, p.2 + kappa * s)
}

/// Hazard cells under the footprint at pose `p` (a step beyond a wheel's under a track, beyond the
/// belly's between them), not counting those in `ignore` (the cells under the rover where it
/// starts, which it is already on).
fn footprint_hazards(
    map: &HazardMap,
    fp: &Footprint,
    p: Pose2,
    ignore: &[(i64, i64)],
    out: &mut Vec<(i64, i64)>,
) -> bool {
    let (sh, ch) = p.2.sin_cos();
    let cell = map.cell_m;
    let reach = fp.front.abs().max(fp.rear.abs()).hypot(fp.half_width) + cell;
    let (k0, l0) = map.key(p.0 - reach, p.1 - reach);
    let (k1, l1) = map.key(p.0 + reach, p.1 + reach);
    let mut any = false;
    let m = 0.5 * cell;
    for k in k0..=k1 {
        for l in l0..=l1 {
            let step = map.cells.get(&(k, l)).copied().unwrap_or(0.0);
            if step <= fp.step_limit.min(fp.belly_limit) || ignore.contains(&(k, l)) {
                continue;
            }
            // The cell touches the box when its centre is within half a cell of it.
            let (dn, de) = ((k as f64 + 0.5) * cell - p.0, (l as f64 + 0.5) * cell - p.1);
            let (x, y) = (ch * dn + sh * de, -sh * dn + ch * de);
            if x > fp.front + m || x < fp.rear - m || y.abs() > fp.half_width + m {
                continue;
            }
            let limit = if y.abs() >= fp.track_inner - m { fp.step_limit } else { fp.belly_limit };
            if step > limit {
                out.push((k, l));
                any = true;
            }
        }
    }
    any
}

/// What the rover does next.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Decision {
    /// The goal is reached.
    Arrived,
    /// Drive `length_m` along an arc of curvature `kappa` (1/m, positive right).
    Arc {
        /// Curvature, 1/m.
        kappa: f64,
        /// Length, metres.
        length_m: f64,
    },
    /// Turn in place by this angle, radians (positive right).
    Turn(f64),
    /// No safe way toward the goal.
    Stuck,
}

/// Distance along the arc to its first hazard (`f64::INFINITY` when clear over `length`).
fn clear_length(map: &HazardMap, fp: &Footprint, p: Pose2, kappa: f64, length: f64, ignore: &[(i64, i64)]) -> f64 {
    let ds = 0.5 * map.cell_m;
    let n = (length / ds).ceil().max(1.0) as usize;
    let mut scratch = Vec::new();
    for i in 1..=n {
        let s = (i as f64 * ds).min(length);
        if footprint_hazards(map, fp, along_arc(p, kappa, s), ignore, &mut scratch) {
            return s;
        }
    }
    f64::INFINITY
}

/// The cost of the way to the goal over a window of the hazard map: Dijkstra from the goal on a
/// grid of `2 × cell_m`, through cells where the rover (a disc of its half-width) would touch a
/// hazard only at twenty times the cost — the global view MER's AutoNav later gained (Field D*),
/// so that the arcs are chosen toward the way round an obstacle, not into the pocket in front
/// of it.
#[derive(Debug, Clone)]
pub struct GoalField {
    n0: f64,
    e0: f64,
    cell: f64,
    rows: usize,
    cols: usize,
    cost: Vec<f64>,
}

/// Cost factor of a planning cell near a hazard.
const BLOCKED_FACTOR: f64 = 20.0;
/// Margin of the planning window around the rover and the goal, metres.
const FIELD_MARGIN_M: f64 = 12.0;
/// Largest planning window, cells.
const FIELD_MAX_CELLS: usize = 250_000;

impl GoalField {
    /// The field toward `goal` over the window holding `from` and the goal; `None` when the window
    /// would pass 250 000 cells (a goal some 180 m away both north and east).
    pub fn new(
        c: &AutoNavConfig,
        g: &RoverGeometry,
        map: &HazardMap,
        from: (f64, f64),
        goal: (f64, f64),
    ) -> Option<Self> {
        use std::cmp::Reverse;
        use std::collections::BinaryHeap;
        let cell = 2.0 * map.cell_m;
        let n0 = from.0.min(goal.0) - FIELD_MARGIN_M;
        let e0 = from.1.min(goal.1) - FIELD_MARGIN_M;
        let rows = ((from.0.max(goal.0) + FIELD_MARGIN_M - n0) / cell).ceil() as usize + 1;
        let cols = ((from.1.max(goal.1) + FIELD_MARGIN_M - e0) / cell).ceil() as usize + 1;
        if rows.saturating_mul(cols) > FIELD_MAX_CELLS {
            return None;
        }
        let fp = footprint(g, c);
        let reach = fp.half_width + 0.5 * map.cell_m;
        let mut blocked = vec![false; rows * cols];
        for (&(k, l), &step) in &map.cells {
            if step <= c.step_limit_m {
                continue;
            }
            let (hn, he) = ((k as f64 + 0.5) * map.cell_m, (l as f64 + 0.5) * map.cell_m);
            let i0 = ((hn - reach - n0) / cell).floor().max(0.0) as usize;
            let j0 = ((he - reach - e0) / cell).floor().max(0.0) as usize;
            let i1 = (((hn + reach - n0) / cell).ceil().max(0.0) as usize).min(rows - 1);
            let j1 = (((he + reach - e0) / cell).ceil().max(0.0) as usize).min(cols - 1);
            for i in i0..=i1 {
                for j in j0..=j1 {
                    let (cn, ce) = (n0 + i as f64 * cell, e0 + j as f64 * cell);
                    if (cn - hn).hypot(ce - he) <= reach {
                        blocked[i * cols + j] = true;
                    }
                }
            }
        }
        let mut cost = vec![f64::INFINITY; rows * cols];
        let gi = (((goal.0 - n0) / cell).round() as usize).min(rows - 1);
        let gj = (((goal.1 - e0) / cell).round() as usize).min(cols - 1);
        cost[gi * cols + gj] = 0.0;
        // Costs are kept as integer micrometres in the heap so that they order totally.
        let mut heap = BinaryHeap::new();
        heap.push(Reverse((0u64, gi * cols + gj)));
        const NEIGHBOURS: [(isize, isize, f64); 8] = [
            (-1, 0, 1.0),
            (1, 0, 1.0),
            (0, -1, 1.0),
            (0, 1, 1.0),
            (-1, -1, std::f64::consts::SQRT_2),
            (-1, 1, std::f64::consts::SQRT_2),
            (1, -1, std::f64::consts::SQRT_2),
            (1, 1, std::f64::consts::SQRT_2),
        ];
        while let Some(Reverse((_, at))) = heap.pop() {
            let here = cost[at];
            let (i, j) = (at / cols, at % cols);
            for (di, dj, d) in NEIGHBOURS {
                let (Some(ni), Some(nj)) = (i.checked_add_signed(di), j.checked_add_signed(dj)) else { continue };
                if ni >= rows || nj >= cols {
                    continue;
                }
                let to = ni * cols + nj;
                let factor = if blocked[to] || blocked[at] { BLOCKED_FACTOR } else { 1.0 };
                let c_new = here + d * cell * factor;
                if c_new < cost[to] {
                    cost[to] = c_new;
                    heap.push(Reverse(((c_new * 1e6) as u64, to)));
                }
            }
        }
        Some(Self { n0, e0, cell, rows, cols, cost })
    }

    /// The cost from (north, east) to the goal, metres of free ground (bilinear; infinite outside
    /// the window).
    pub fn at(&self, north: f64, east: f64) -> f64 {
        let (x, y) = ((north - self.n0) / self.cell, (east - self.e0) / self.cell);
        if !(x >= 0.0 && y >= 0.0) {
            return f64::INFINITY;
        }
        let (i, j) = (x.floor() as usize, y.floor() as usize);
        if i + 1 >= self.rows || j + 1 >= self.cols {
            return f64::INFINITY;
        }
        let (fx, fy) = (x - i as f64, y - j as f64);
        let v = |a: usize, b: usize| self.cost[a * self.cols + b];
        (1.0 - fx) * ((1.0 - fy) * v(i, j) + fy * v(i, j + 1)) + fx * ((1.0 - fy) * v(i + 1, j) + fy * v(i + 1, j + 1))
    }
}

/// The next move from the onboard pose `est` toward `goal` (north, east) on `map`, steering by
/// `field` (the cost to the goal) where there is one, else by the straight line.
pub fn decide(
    c: &AutoNavConfig,
    g: &RoverGeometry,
    map: &HazardMap,
    field: Option<&GoalField>,
    est: Pose2,
    goal: (f64, f64),
) -> Decision {
    let (dn, de) = (goal.0 - est.0, goal.1 - est.1);
    let distance = dn.hypot(de);
    if distance <= c.goal_tolerance_m {
        return Decision::Arrived;
    }
    // The way to go: down the field (its lowest point 1.5 m round the rover), or at the goal.
    let ring = 1.5;
    let way = match field {
        Some(f) if distance > ring => {
            let mut best = (f64::INFINITY, de.atan2(dn));
            for i in 0..72 {
                let a = f64::from(i) * 5f64.to_radians();
                let v = f.at(est.0 + ring * a.cos(), est.1 + ring * a.sin());
                if v < best.0 {
                    best = (v, a);
                }
            }
            best.1
        }
        _ => de.atan2(dn),
    };
    let bearing = wrap_pi(way - est.2);
    let fp = footprint(g, c);
    let mut ignore = Vec::new();
    footprint_hazards(map, &fp, est, &[], &mut ignore);
    // A goal the rover cannot stand on (its footprint there, facing the way it would come in,
    // covers a hazard) is reached as near as it can get: within `blocked_goal_radius_m`.
    if distance <= c.blocked_goal_radius_m {
        let at_goal = (goal.0, goal.1, de.atan2(dn));
        if footprint_hazards(map, &fp, at_goal, &ignore, &mut Vec::new()) {
            return Decision::Arrived;
        }
    }
    let kmax = 1.0 / c.min_radius_m;
    // The arc through the goal, and the fan.
    let goal_bearing = wrap_pi(de.atan2(dn) - est.2);
    let to_goal = (2.0 * goal_bearing.sin() / distance).clamp(-kmax, kmax);
    let half = (c.arcs / 2) as f64;
    let mut fan: Vec<f64> = (0..c.arcs).map(|i| kmax * (i as f64 - half) / half.max(1.0)).collect();
    fan.push(to_goal);
    // The best safe arc from pose `p`: the one ending nearest the goal.
    let best_from = |p: Pose2| -> Option<(f64, f64)> {
        let length = c.lookahead_m.min(distance + c.margin_m);
        let mut best: Option<(f64, f64)> = None;
        for &kappa in &fan {
            if clear_length(map, &fp, p, kappa, length, &ignore).is_finite() {
                continue;
            }
            let end = along_arc(p, kappa, c.lookahead_m.min(distance));
            let straight = (end.0 - goal.0).hypot(end.1 - goal.1);
            let miss = match field.map(|f| f.at(end.0, end.1)) {
                Some(v) if v.is_finite() && distance > ring => v,
                _ => straight,
            };
            if best.is_none_or(|(_, m)| miss < m - 1e-9) {
                best = Some((kappa, miss));
            }
        }
        best
    };
    // Far off the goal's bearing: turn to it in place when that opens a way.
    let off = bearing.abs() > c.max_goal_bearing_deg.to_radians();
    if off && best_from((est.0, est.1, est.2 + bearing)).is_some() {
        return Decision::Turn(bearing);
    }
    if let Some((kappa, _)) = best_from(est) {
        let length = if !off && (kappa - to_goal).abs() < 1e-12 {
            // On the arc through the goal: its length to the goal, or a cycle.
            let arc_to_goal = if kappa.abs() < 1e-9 { distance } else { 2.0 * goal_bearing / kappa };
            arc_to_goal.abs().min(c.cycle_m)
        } else {
            c.cycle_m.min(distance)
        };
        return Decision::Arc { kappa, length_m: length };
    }
    // No arc ahead is safe: the smallest turn in place (20° steps, toward the goal first) that
    // opens one.
    let step = 20f64.to_radians();
    let toward = if bearing >= 0.0 { 1.0 } else { -1.0 };
    for i in 1..=9 {
        for a in [toward * step * f64::from(i), -toward * step * f64::from(i)] {
            if best_from((est.0, est.1, est.2 + a)).is_some() {
                return Decision::Turn(wrap_pi(a));
            }
        }
    }
    Decision::Stuck
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rock_field(rocks: &[(f64, f64, f64)]) -> impl Fn(f64, f64) -> f64 + '_ {
        move |n, e| {
            rocks
                .iter()
                .map(|&(rn, re, r)| {
                    let d = (n - rn).hypot(e - re);
                    if d < r { 0.3 * (1.0 - (d / r).powi(2)).sqrt() } else { 0.0 }
                })
                .fold(0.0, f64::max)
        }
    }

    #[test]
    fn flat_ground_has_no_hazards_and_a_rock_is_one() {
        let c = AutoNavConfig::default();
        let mut map = HazardMap::new(c.cell_m);
        let flat = |_: f64, _: f64| 0.0;
        map.sense(&c, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), &flat);
        let (cells, hazards) = map.counts(c.step_limit_m);
        assert!(cells > 200, "{cells} cells graded");
        assert_eq!(hazards, 0);
        // A tilted plane of 15° is not a hazard, one of 30° is.
        for (deg, want) in [(15.0f64, 0), (30.0, cells)] {
            let mut m = HazardMap::new(c.cell_m);
            let t = deg.to_radians().tan();
            m.sense(&c, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), &move |n, _| t * n);
            assert_eq!(m.counts(c.step_limit_m).1, want, "slope {deg}°");
        }
        let rocks = [(2.0, 0.3, 0.25)];
        let ground = rock_field(&rocks);
        let mut m = HazardMap::new(c.cell_m);
        m.sense(&c, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), &ground);
        // The rock (0.3 m high) is a hazard, its neighbours are not (the plane of their patches
        // is raised a little by it), and ground away from it is flat.
        assert!(m.step_m(2.0, 0.3) > 0.25);
        assert!(m.step_m(2.0, 0.7) < c.step_limit_m);
        assert!(m.step_m(2.0, -1.0) < 1e-12);
        assert!(m.step_m(3.0, 1.5) < 1e-12);
    }

    #[test]
    fn the_map_places_what_is_seen_by_the_onboard_pose() {
        // The rover believes it is 1 m east of where it stands: the rock appears 1 m east too.
        let c = AutoNavConfig::default();
        let rocks = [(2.0, 0.0, 0.25)];
        let ground = rock_field(&rocks);
        let mut m = HazardMap::new(c.cell_m);
        m.sense(&c, (0.0, 1.0, 0.0), (0.0, 0.0, 0.0), &ground);
        assert!(m.step_m(2.0, 1.0) > 0.25);
        assert!(m.step_m(2.0, 0.0) < 1e-12);
    }

    #[test]
    fn the_rover_steers_round_a_rock_toward_its_goal() {
        let c = AutoNavConfig::default();
        let g = RoverGeometry::default();
        let rocks = [(2.5, 0.0, 0.3)];
        let ground = rock_field(&rocks);
        let mut map = HazardMap::new(c.cell_m);
        let mut p: Pose2 = (0.0, 0.0, 0.0);
        let goal = (8.0, 0.0);
        let mut closest = f64::INFINITY;
        for _ in 0..200 {
            map.sense(&c, p, p, &ground);
            match decide(&c, &g, &map, GoalField::new(&c, &g, &map, (p.0, p.1), goal).as_ref(), p, goal) {
                Decision::Arrived => break,
                Decision::Arc { kappa, length_m } => {
                    for i in 1..=10 {
                        let q = along_arc(p, kappa, length_m * f64::from(i) / 10.0);
                        closest = closest.min((q.0 - 2.5).hypot(q.1));
                    }
                    p = along_arc(p, kappa, length_m);
                }
                Decision::Turn(a) => p.2 += a,
                Decision::Stuck => panic!("stuck at {p:?}"),
            }
        }
        assert!((p.0 - goal.0).hypot(p.1 - goal.1) <= c.goal_tolerance_m, "ended at {p:?}");
        // The rover's centre passed the rock by more than its half-width plus the rock's radius.
        let fp = footprint(&g, &AutoNavConfig { margin_m: 0.0, ..c });
        assert!(closest > fp.half_width + 0.3 - 0.5 * c.cell_m, "closest approach {closest} m");
    }

    /// Drives the decisions on `ground` from the origin toward `goal` (onboard = true pose) for at
    /// most `cycles`; returns the last decision and the pose, and checks that the footprint never
    /// covers ground higher than 0.5 m.
    fn drive_on(ground: &dyn Fn(f64, f64) -> f64, goal: (f64, f64), cycles: usize) -> (Option<Decision>, Pose2) {
        let c = AutoNavConfig::default();
        let g = RoverGeometry::default();
        let fp = footprint(&g, &AutoNavConfig { margin_m: 0.0, ..c });
        let mut map = HazardMap::new(c.cell_m);
        let mut p: Pose2 = (0.0, 0.0, 0.0);
        for _ in 0..cycles {
            map.sense(&c, p, p, ground);
            let d = decide(&c, &g, &map, GoalField::new(&c, &g, &map, (p.0, p.1), goal).as_ref(), p, goal);
            match d {
                Decision::Arc { kappa, length_m } => p = along_arc(p, kappa, length_m),
                Decision::Turn(a) => p.2 += a,
                _ => return (Some(d), p),
            }
            let (sh, ch) = p.2.sin_cos();
            for x in [fp.rear, 0.0, fp.front] {
                for y in [-fp.half_width, 0.0, fp.half_width] {
                    let h = ground(p.0 + ch * x - sh * y, p.1 + sh * x + ch * y);
                    assert!(h < 0.5, "footprint on the obstacle at {p:?}");
                }
            }
        }
        (None, p)
    }

    #[test]
    fn a_ring_of_rock_leaves_the_rover_stuck_and_a_wall_is_driven_round() {
        let ring = |n: f64, e: f64| if (2.4..2.8).contains(&n.hypot(e)) { 1.0 } else { 0.0 };
        let (d, p) = drive_on(&ring, (10.0, 0.0), 100);
        assert_eq!(d, Some(Decision::Stuck), "at {p:?}");
        // A wall 3 m ahead from 4 m left to 4 m right: round its end to the goal behind it.
        let wall = |n: f64, e: f64| if (3.0..3.4).contains(&n) && e.abs() < 4.0 { 1.0 } else { 0.0 };
        let (d, p) = drive_on(&wall, (8.0, 0.0), 300);
        assert_eq!(d, Some(Decision::Arrived), "at {p:?}");
    }

    #[test]
    fn the_goal_field_goes_round_a_wall_it_has_seen() {
        let c = AutoNavConfig::default();
        let g = RoverGeometry::default();
        let wall = |n: f64, e: f64| if (3.0..3.4).contains(&n) && e.abs() < 3.0 { 1.0 } else { 0.0 };
        let mut map = HazardMap::new(c.cell_m);
        map.sense(&c, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), &wall);
        let goal = (8.0, 0.0);
        let field = GoalField::new(&c, &g, &map, (0.0, 0.0), goal).unwrap();
        assert!(field.at(goal.0, goal.1) < 0.5);
        // Round the wall's end (3 m to the side, plus the rover's half-width): at least the two legs
        // of that detour, and far less than crossing the wall at twenty times the cost.
        let round = 3.0f64.hypot(3.8) + 5.0f64.hypot(3.8);
        let v = field.at(0.0, 0.0);
        assert!(v > round - 0.5 && v < round + 3.0, "field {v} m, detour {round} m");
        // Ground not seen is free: a point beside the wall costs its straight distance.
        let beside = field.at(8.0, 6.0);
        assert!((beside - 6.0).abs() < 1.0, "{beside}");
        // Too far a goal has no field.
        assert!(GoalField::new(&c, &g, &map, (0.0, 0.0), (400.0, 400.0)).is_none());
    }

    #[test]
    fn bad_configurations_are_named() {
        let c = AutoNavConfig { arcs: 4, ..AutoNavConfig::default() };
        assert!(matches!(c.validate(), Err(RoverError::InvalidConfig { field: "autonav.arcs", .. })));
        let c = AutoNavConfig { cell_m: f64::NAN, ..AutoNavConfig::default() };
        assert!(matches!(c.validate(), Err(RoverError::InvalidConfig { field: "autonav.cell_m", .. })));
        assert!(AutoNavConfig::default().validate().is_ok());
    }
}
