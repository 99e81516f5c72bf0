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
//! waypoint kept only where the straight line would cost more than the path it replaces. Where the
//! rover is hemmed in — its gentle ground a pocket ringed by steep cells on the map, in which the
//! place nearest the goal is not half-way there — it is first taken out of the pocket the cheapest
//! way toward the goal (cells only next to steep ones cost [`NEAR_STEEP_COST`] a metre, steeper
//! ones [`STEEP_COST`]), and the route planned on from there.

use rayon::prelude::*;

use super::{OrderedF64, grid_astar, grid_neighbours};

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
/// Cost per metre of a cell that is steep only for being next to a steep one, on the way out of a
/// pocket of gentle ground the rover is hemmed in (see [`SlopeMap::escape`]).
const NEAR_STEEP_COST: f64 = 100.0;
/// Most pockets of gentle ground the rover is taken out of in turn on one leg.
const MAX_ESCAPES: usize = 8;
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
    /// Over the slope limit itself (the steep cells less those only next to one).
    over: Vec<bool>,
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
        let over = slope.iter().map(|&s| s > limit).collect();
        Some(Self { n0, e0, rows, cols, factor, steep, over })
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

    /// Where the goal `to` goes on ground `reach`ed from the rover at `from`: its own cell when
    /// reached, else the nearest reached cell (of those within a cell of as near, the one nearest
    /// the rover).
    fn place_goal(&self, from: (f64, f64), to: (f64, f64), reach: &[bool]) -> Option<usize> {
        match self.cell_of(to) {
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
        }
    }

    /// Whether the cells `reach`ed keep off the map's edge (steep ground rings them on the map).
    fn enclosed(&self, reach: &[bool]) -> bool {
        let (r, c) = (self.rows, self.cols);
        !((0..c).any(|j| reach[j] || reach[(r - 1) * c + j]) || (0..r).any(|i| reach[i * c] || reach[i * c + c - 1]))
    }

    /// The way out of the pocket `inside` from the rover's cell `start`, toward `to`: the cells to
    /// the gentle cell outside the pocket for which the way there plus the straight line on to `to`
    /// is the cheapest (A* to the first such cell; ties: the first popped), a cell next to steep
    /// ground costing [`NEAR_STEEP_COST`] a metre, one over the limit [`STEEP_COST`].
    fn escape(&self, start: usize, inside: &[bool], to: (f64, f64)) -> Option<Vec<usize>> {
        let per_m = |k: usize| match (self.over[k], self.steep[k]) {
            (true, _) => STEEP_COST,
            (false, true) => NEAR_STEEP_COST,
            (false, false) => self.factor[k],
        };
        // The straight line on: consistent (no cell costs less than 1 a metre), so the first
        // cell outside that is popped is the cheapest way out and on.
        let h = |k: usize| {
            let c = self.centre(k);
            (c.0 - to.0).hypot(c.1 - to.1)
        };
        let mut cost = vec![f64::INFINITY; inside.len()];
        let mut parent = vec![usize::MAX; inside.len()];
        let mut open = std::collections::BinaryHeap::new();
        cost[start] = 0.0;
        open.push(std::cmp::Reverse((OrderedF64(h(start)), start)));
        while let Some(std::cmp::Reverse((OrderedF64(f), k))) = open.pop() {
            let c = cost[k];
            if f > c + h(k) {
                continue;
            }
            if !inside[k] && !self.steep[k] {
                let mut cells = vec![k];
                while let Some(&m) = cells.last() {
                    if m == start {
                        break;
                    }
                    cells.push(parent[m]);
                }
                cells.reverse();
                return Some(cells);
            }
            let a = self.centre(k);
            for nk in self.neighbours(k) {
                let b = self.centre(nk);
                let nc = c + (b.0 - a.0).hypot(b.1 - a.1) * 0.5 * (per_m(k) + per_m(nk));
                if nc < cost[nk] {
                    cost[nk] = nc;
                    parent[nk] = k;
                    open.push(std::cmp::Reverse((OrderedF64(nc + h(nk)), nk)));
                }
            }
        }
        None
    }

    /// The 8 neighbours of cell `k` on the map.
    fn neighbours(&self, k: usize) -> impl Iterator<Item = usize> + '_ {
        grid_neighbours(self.rows, self.cols, k)
    }

    /// The route from `from` to `to`: the waypoints after `from`, the last being the goal as the
    /// operators place it (see the module docs). Without any gentle ground on the map, `[to]`.
    fn route(&self, from: (f64, f64), to: (f64, f64)) -> Vec<(f64, f64)> {
        self.route_escaping(from, to, MAX_ESCAPES, None)
    }

    /// [`Self::route`], taking the rover out of at most `escapes` pockets of gentle ground in turn,
    /// never back into those it has `left` (cells).
    fn route_escaping(
        &self,
        from: (f64, f64),
        to: (f64, f64),
        escapes: usize,
        left: Option<&[bool]>,
    ) -> Vec<(f64, f64)> {
        // Where the rover gets onto gentle ground, and what that ground leads to.
        let Some(start) = self.cell_of(from) else { return vec![to] };
        let seed = if self.steep[start] { self.nearest(from, |k| !self.steep[k]) } else { Some(start) };
        let Some(seed) = seed else { return vec![to] };
        let reach = self.reachable(seed);
        let goal_cell = self.place_goal(from, to, &reach);
        let Some(goal_cell) = goal_cell else { return vec![to] };
        // Hemmed in: the rover's gentle ground is a pocket ringed by steep ground on the map (the
        // floor of a small crater it drifted into), and the place nearest the goal in it is not
        // half-way there. The operators take it out of the pocket the cheapest way, over ground
        // that is only next to steep ground where there is any, and plan on from there.
        let to_go = |p: (f64, f64)| (p.0 - to.0).hypot(p.1 - to.1);
        let stranded = self.cell_of(to) != Some(goal_cell) && to_go(self.centre(goal_cell)) > 0.5 * to_go(from);
        if escapes > 0 && stranded && self.enclosed(&reach) {
            let mut inside = reach;
            if let Some(left) = left {
                inside.iter_mut().zip(left).for_each(|(a, &b)| *a |= b);
            }
            if let Some(cells) = self.escape(start, &inside, to) {
                let mut path: Vec<(f64, f64)> = cells.iter().map(|&k| self.centre(k)).collect();
                let exit = path[path.len() - 1];
                path[0] = from;
                let mut out = self.taut(&path);
                out.extend(self.route_escaping(exit, to, escapes - 1, Some(&inside)));
                return out;
            }
        }
        self.route_to(from, to, start, goal_cell)
    }

    /// The route from `from` (in cell `start`) to `to` placed in `goal_cell`: A*, pulled taut.
    fn route_to(&self, from: (f64, f64), to: (f64, f64), start: usize, goal_cell: usize) -> Vec<(f64, f64)> {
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
        self.taut(&path)
    }

    /// The waypoints after the first of `path` (at least two points), pulled taut: from each
    /// waypoint, to the farthest point of the path that a straight line reaches for little more
    /// than the path's cost.
    fn taut(&self, path: &[(f64, f64)]) -> Vec<(f64, f64)> {
        // Cost along the path, by the same measure as a straight line's.
        let mut along = vec![0.0; path.len()];
        for k in 1..path.len() {
            along[k] = along[k - 1] + self.line_cost(path[k - 1], path[k]);
        }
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

/// What the planner sees on each map of a leg, for diagnostics: per margin, the map's size, whether
/// the rover's cell is steep, the reachable area, where the goal went, and a picture of the ground
/// `half_m` round the rover (`#` over the limit, `+` next to such a cell, `.` reachable, `-` gentle
/// but unreachable, `R` the rover, `G` the goal's cell as the route places it).
#[cfg(test)]
pub(super) fn explain(
    from: (f64, f64),
    to: (f64, f64),
    elevation: &(dyn Fn(f64, f64) -> f64 + Sync),
    half_m: i64,
) -> Vec<String> {
    let mut out = Vec::new();
    for margin_m in SLOPE_MARGINS_M {
        let Some(map) = SlopeMap::new(from, to, margin_m, elevation) else { break };
        let Some(start) = map.cell_of(from) else { break };
        let seed = if map.steep[start] { map.nearest(from, |k| !map.steep[k]) } else { Some(start) };
        let reach = seed.map(|s| map.reachable(s));
        let n_reach = reach.as_ref().map_or(0, |r| r.iter().filter(|&&b| b).count());
        let n_steep = map.steep.iter().filter(|&&b| b).count();
        let route = map.route(from, to);
        let goal = route.last().copied().unwrap_or(to);
        let d = |a: (f64, f64), b: (f64, f64)| (a.0 - b.0).hypot(a.1 - b.1);
        out.push(format!(
            "margin {margin_m} m: {}x{} cells, {n_steep} steep; rover cell steep {}; seed {:?}; reachable {n_reach} cells; goal {} \
             reachable {}; the route's goal ({:.1}, {:.1}): {:.1} m from the goal, {:.1} m from the rover (the goal {:.1} m away); route {:?}",
            map.rows,
            map.cols,
            map.steep[start],
            seed.map(|s| map.centre(s)),
            if map.cell_of(to).is_some() { "on the map," } else { "off the map," },
            map.cell_of(to).zip(reach.as_ref()).is_some_and(|(k, r)| r[k]),
            goal.0,
            goal.1,
            d(goal, to),
            d(goal, from),
            d(from, to),
            route.iter().map(|p| ((p.0 * 10.0).round() / 10.0, (p.1 * 10.0).round() / 10.0)).collect::<Vec<_>>()
        ));
        if margin_m == SLOPE_MARGINS_M[0] {
            let (ri, rj) =
                (((from.0 - map.n0) / SLOPE_CELL_M).round() as i64, ((from.1 - map.e0) / SLOPE_CELL_M).round() as i64);
            let goal_cell = map.cell_of(goal);
            for di in (-half_m..=half_m).rev() {
                let mut line = format!("{:7.1} ", map.n0 + (ri + di) as f64 * SLOPE_CELL_M);
                for dj in -half_m..=half_m {
                    let (i, j) = (ri + di, rj + dj);
                    if i < 0 || j < 0 || i >= map.rows as i64 || j >= map.cols as i64 {
                        line.push(' ');
                        continue;
                    }
                    let k = i as usize * map.cols + j as usize;
                    line.push(if k == start {
                        'R'
                    } else if Some(k) == goal_cell {
                        'G'
                    } else if map.over[k] {
                        '#'
                    } else if map.steep[k] {
                        '+'
                    } else if reach.as_ref().is_some_and(|r| r[k]) {
                        '.'
                    } else {
                        '-'
                    });
                }
                out.push(line);
            }
            out.push(format!(
                "        east {:.1} .. {:.1}",
                map.e0 + (rj - half_m) as f64,
                map.e0 + (rj + half_m) as f64
            ));
        }
    }
    out
}
