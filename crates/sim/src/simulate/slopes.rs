//! The operators' slope map of a leg and the route they plan on it, as MER's planners did with the
//! orbital DEM (HiRISE: about 1 m posting).
//!
//! The terrain's elevation is sampled on a 1 m grid over the leg with a margin (wider where the goal
//! had to be moved far, see [`plan`]); each cell's slope is Horn's 3×3 gradient. A cell steeper
//! than [`SLOPE_LIMIT_DEG`], or next to one, is *steep*; the others cost their length times
//! `1 + w (s / limit)⁴`, so that plains cost about their length and a route keeps off the lower
//! walls of craters too. The route: the goal, moved (when it lies on
//! steep ground or where gentle ground does not lead) to the nearest cell that the rover can reach
//! from where it stands over gentle ground; A* (8-connected) to it; the path pulled taut, a
//! waypoint kept only where the straight line would cost more than the path it replaces.

use rayon::prelude::*;

use super::{grid_astar, grid_neighbours};

/// Cell of the slope map (the DEM's posting), metres.
const SLOPE_CELL_M: f64 = 1.0;
/// Margins of the slope map round the leg's ends, metres, tried in turn: room for a detour round a
/// crater, and, where the goal had to be moved farther than half the margin (it lies in a crater
/// larger than the map), room to look farther afield for ground the rover can reach near it.
const SLOPE_MARGINS_M: [f64; 3] = [40.0, 80.0, 160.0];
/// Ground steeper than this is kept off, degrees (a little under AutoNav's 25°: the DEM smooths
/// the ground the rover grades at 1 m, and the rover drifts off the line).
pub(super) const SLOPE_LIMIT_DEG: f64 = 18.0;
/// Weight of the slope in a gentle cell's cost (`1 + w (s / limit)⁴` per metre).
const SLOPE_COST_WEIGHT: f64 = 4.0;
/// Cost per metre of a steep cell, crossed only where there is no way round (the rover stands on
/// steep ground, or the map holds no gentle way).
const STEEP_COST: f64 = 1000.0;
/// A straight line replaces the path between two waypoints when it costs at most this fraction
/// more than the path, plus [`TAUT_SLACK_M`].
const TAUT_TOLERANCE: f64 = 0.1;
/// Allowance of the taut-pulling test, metres of flat ground.
const TAUT_SLACK_M: f64 = 0.5;
/// Step at which a straight line's cost is sampled, metres.
const LINE_STEP_M: f64 = 0.25;
/// Largest map, cells (a 1 km leg); a larger leg is not planned.
const MAX_CELLS: usize = 1_000_000;

/// The operators' route from `from` to `to` on the terrain's `elevation` (north, east → metres
/// up): the waypoints after `from`, the last being the goal as they place it (see the module docs),
/// planned on the narrowest map of [`SLOPE_MARGINS_M`] where the goal did not have to be moved
/// farther than half the margin. `[to]` when even the first map would be too large.
pub(super) fn plan(from: (f64, f64), to: (f64, f64), elevation: &(dyn Fn(f64, f64) -> f64 + Sync)) -> Vec<(f64, f64)> {
    let mut best = vec![to];
    for margin_m in SLOPE_MARGINS_M {
        let Some(map) = SlopeMap::new(from, to, margin_m, elevation) else { break };
        best = map.route(from, to);
        let moved_m = best.last().map_or(0.0, |g| (g.0 - to.0).hypot(g.1 - to.1));
        if moved_m <= 0.5 * margin_m {
            break;
        }
    }
    best
}

/// The slope map over a leg: per cell the cost of a metre across it, and whether it is steep.
struct SlopeMap {
    n0: f64,
    e0: f64,
    rows: usize,
    cols: usize,
    factor: Vec<f64>,
    steep: Vec<bool>,
}

impl SlopeMap {
    /// The map over `from` and `to` with `margin_m` round them, from the terrain's `elevation`
    /// (north, east → metres up); `None` when it would be too large.
    fn new(
        from: (f64, f64),
        to: (f64, f64),
        margin_m: f64,
        elevation: &(dyn Fn(f64, f64) -> f64 + Sync),
    ) -> Option<Self> {
        let n0 = (from.0.min(to.0) - margin_m).floor();
        let e0 = (from.1.min(to.1) - margin_m).floor();
        let span = |a: f64, b: f64| (a.max(b) - a.min(b) + 2.0 * margin_m) / SLOPE_CELL_M;
        let (rows_f, cols_f) = (span(from.0, to.0).ceil() + 1.0, span(from.1, to.1).ceil() + 1.0);
        if !(rows_f.is_finite() && cols_f.is_finite()) || rows_f * cols_f > MAX_CELLS as f64 {
            return None;
        }
        let (rows, cols) = (rows_f as usize, cols_f as usize);
        // Elevations with a border of one sample, for the gradient.
        let (pr, pc) = (rows + 2, cols + 2);
        let z: Vec<f64> = (0..pr)
            .into_par_iter()
            .flat_map_iter(|r| {
                let n = n0 + (r as f64 - 1.0) * SLOPE_CELL_M;
                (0..pc).map(move |c| elevation(n, e0 + (c as f64 - 1.0) * SLOPE_CELL_M))
            })
            .collect();
        let limit = SLOPE_LIMIT_DEG.to_radians();
        let mut slope = vec![0.0; rows * cols];
        for i in 0..rows {
            for j in 0..cols {
                let at = |di: usize, dj: usize| z[(i + di) * pc + j + dj];
                // Horn (1981): (i, j) of the map is (i + 1, j + 1) of the padded samples.
                let dn = ((at(2, 0) + 2.0 * at(2, 1) + at(2, 2)) - (at(0, 0) + 2.0 * at(0, 1) + at(0, 2)))
                    / (8.0 * SLOPE_CELL_M);
                let de = ((at(0, 2) + 2.0 * at(1, 2) + at(2, 2)) - (at(0, 0) + 2.0 * at(1, 0) + at(2, 0)))
                    / (8.0 * SLOPE_CELL_M);
                // A sample that is not a number (off the world) counts as steep.
                let s = dn.hypot(de).atan();
                slope[i * cols + j] = if s.is_finite() { s } else { f64::INFINITY };
            }
        }
        // Steep: over the limit, or next to a cell that is (the rover's half-width and a margin).
        let mut steep = vec![false; rows * cols];
        for i in 0..rows {
            for j in 0..cols {
                if slope[i * cols + j] > limit {
                    for a in i.saturating_sub(1)..=(i + 1).min(rows - 1) {
                        for b in j.saturating_sub(1)..=(j + 1).min(cols - 1) {
                            steep[a * cols + b] = true;
                        }
                    }
                }
            }
        }
        let factor = slope
            .iter()
            .zip(&steep)
            .map(|(&s, &st)| if st { STEEP_COST } else { 1.0 + SLOPE_COST_WEIGHT * (s / limit).powi(4) })
            .collect();
        Some(Self { n0, e0, rows, cols, factor, steep })
    }

    /// The cell holding `p`, if it is on the map.
    fn cell_of(&self, p: (f64, f64)) -> Option<usize> {
        let (i, j) = (((p.0 - self.n0) / SLOPE_CELL_M).round(), ((p.1 - self.e0) / SLOPE_CELL_M).round());
        (i >= 0.0 && j >= 0.0 && i < self.rows as f64 && j < self.cols as f64)
            .then(|| i as usize * self.cols + j as usize)
    }

    fn centre(&self, k: usize) -> (f64, f64) {
        (self.n0 + (k / self.cols) as f64 * SLOPE_CELL_M, self.e0 + (k % self.cols) as f64 * SLOPE_CELL_M)
    }

    /// The cost of the straight line from `a` to `b`, metres of flat ground.
    fn line_cost(&self, a: (f64, f64), b: (f64, f64)) -> f64 {
        let length = (b.0 - a.0).hypot(b.1 - a.1);
        let steps = (length / LINE_STEP_M).ceil().max(1.0) as usize;
        let step = length / steps as f64;
        // Midpoints of the steps.
        (0..steps)
            .map(|k| {
                let f = (k as f64 + 0.5) / steps as f64;
                let p = (a.0 + f * (b.0 - a.0), a.1 + f * (b.1 - a.1));
                step * self.cell_of(p).map_or(STEEP_COST, |c| self.factor[c])
            })
            .sum()
    }

    /// The cell nearest `p` among those `wanted` (ties: the first in row order).
    fn nearest(&self, p: (f64, f64), wanted: impl Fn(usize) -> bool) -> Option<usize> {
        let mut best: Option<(f64, usize)> = None;
        for k in 0..self.rows * self.cols {
            if wanted(k) {
                let c = self.centre(k);
                let d = (c.0 - p.0).hypot(c.1 - p.1);
                if best.is_none_or(|(b, _)| d < b) {
                    best = Some((d, k));
                }
            }
        }
        best.map(|(_, k)| k)
    }

    /// The gentle cells reachable over gentle cells (8-connected) from `seed`.
    fn reachable(&self, seed: usize) -> Vec<bool> {
        let mut seen = vec![false; self.rows * self.cols];
        let mut stack = vec![seed];
        seen[seed] = true;
        while let Some(k) = stack.pop() {
            for nk in self.neighbours(k) {
                if !self.steep[nk] && !seen[nk] {
                    seen[nk] = true;
                    stack.push(nk);
                }
            }
        }
        seen
    }

    /// The 8 neighbours of cell `k` on the map.
    fn neighbours(&self, k: usize) -> impl Iterator<Item = usize> + '_ {
        grid_neighbours(self.rows, self.cols, k)
    }

    /// The route from `from` to `to`: the waypoints after `from`, the last being the goal as the
    /// operators place it (see the module docs). Without any gentle ground on the map, `[to]`.
    fn route(&self, from: (f64, f64), to: (f64, f64)) -> Vec<(f64, f64)> {
        // Where the rover gets onto gentle ground, and what that ground leads to.
        let Some(start) = self.cell_of(from) else { return vec![to] };
        let seed = if self.steep[start] { self.nearest(from, |k| !self.steep[k]) } else { Some(start) };
        let Some(seed) = seed else { return vec![to] };
        let reach = self.reachable(seed);
        let goal_cell = match self.cell_of(to) {
            Some(k) if reach[k] => Some(k),
            _ => self.nearest(to, |k| reach[k]).and_then(|k| {
                // Of the places about as near the goal, the one nearest the rover.
                let c = self.centre(k);
                let d = (c.0 - to.0).hypot(c.1 - to.1) + SLOPE_CELL_M;
                self.nearest(from, |m| {
                    let c = self.centre(m);
                    reach[m] && (c.0 - to.0).hypot(c.1 - to.1) <= d
                })
            }),
        };
        let Some(goal_cell) = goal_cell else { return vec![to] };
        let goal = if self.cell_of(to) == Some(goal_cell) { to } else { self.centre(goal_cell) };
        // A* from the rover's cell (the smallest cost per metre is 1: the heuristic is admissible).
        let h = |k: usize| {
            let c = self.centre(k);
            (c.0 - goal.0).hypot(c.1 - goal.1)
        };
        let step = |k: usize, nk: usize| {
            let (a, b) = (self.centre(k), self.centre(nk));
            Some((b.0 - a.0).hypot(b.1 - a.1) * 0.5 * (self.factor[k] + self.factor[nk]))
        };
        let Some(cells) = grid_astar(self.rows, self.cols, start, goal_cell, step, h) else { return vec![goal] };
        let mut path: Vec<(f64, f64)> = cells.iter().map(|&k| self.centre(k)).collect();
        path[0] = from;
        if let Some(last) = path.last_mut() {
            *last = goal;
        }
        if path.len() < 2 {
            return vec![goal];
        }
        // Cost along the path, by the same measure as a straight line's.
        let mut along = vec![0.0; path.len()];
        for k in 1..path.len() {
            along[k] = along[k - 1] + self.line_cost(path[k - 1], path[k]);
        }
        // Pull taut: from each waypoint, to the farthest point of the path that a straight line
        // reaches for little more than the path's cost.
        let mut out = Vec::new();
        let mut k = 0;
        while k + 1 < path.len() {
            let mut far = k + 1;
            for m in (k + 2..path.len()).rev() {
                let budget = (along[m] - along[k]) * (1.0 + TAUT_TOLERANCE) + TAUT_SLACK_M;
                if self.line_cost(path[k], path[m]) <= budget {
                    far = m;
                    break;
                }
            }
            out.push(path[far]);
            k = far;
        }
        out
    }
}
