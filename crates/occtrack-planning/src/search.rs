//! Searching for a lost target (`robust`, MODEL.md §11.6 item 7).
//!
//! While the team tracks, the reach term ([`crate::cost::reach_cost`]) aims every quadrotor at
//! the target's predicted position. Once the target slips out of every footprint, that point is
//! a constant-velocity extrapolation that carries on where the target no longer is, and the
//! target's covariance outgrows every footprint; under the trace term's δ-weighted information
//! (§5) a wider footprint does not pay once the uncertainty exceeds it, so nothing makes the
//! team look where the target may be. [`SearchGrid`] decides when that is the case and where
//! each quadrotor should look instead.
//!
//! **Coverage.** The target's horizontal position belief N(m, P), confined to the workspace, is
//! discretised on a G × G grid over the box m ± 3σ (per axis, clipped to the workspace). The
//! coverage is the belief's mass on cells whose centre lies inside some camera's footprint on
//! the ground (depth within [near, far], |Δx| ≤ tan(fov_x/2)·depth, |Δy| likewise; occlusion
//! is ignored): an estimate of the probability that the next measurement finds the target. The
//! team searches once the coverage drops below `robust.search_coverage` while the belief is
//! wider than a footprint (2σ along its major axis above the smaller half-width of a footprint
//! at the far plane: a belief that one footprint can hold is the trace term's to track, its
//! gradient pulls a footprint over it), and tracks again once it
//! reaches `robust.resume_coverage` (a hysteresis, so a target at a footprint's edge does not
//! switch the team back and forth every step), or as soon as a search finds the target: once the
//! trace of P has dropped by more than `FOUND_DROP` since the previous planning step (a
//! prediction only adds to it, so the filter has fused a measurement of the target). A high
//! quadrotor's first detection is coarse (σ of decimetres at the far plane); the trace term,
//! off while searching, is what brings a quadrotor down to refine it.
//!
//! **Where not to look again.** The filter does not fuse missed detections (a footprint that
//! saw nothing says nothing to the EKF, §5), so its belief keeps its mass where the team has
//! just looked. While searching, the grid remembers it: on a fixed M × M grid over the
//! workspace, each cell holds the evidence L(c) ← λ·L(c) + κ·[c inside some footprint] of the
//! steps since the search began, and the search density is
//!
//! ```text
//! q(c) ∝ N(c; m, P) · exp(−L(c)),   κ = −ln(1 − p_D), p_D = 0.9,   λ = exp(−Δt/τ), τ = robust.search_memory_s,
//! ```
//!
//! the belief times the likelihood of not having seen the target there (each step inside a
//! footprint multiplies it by 1 − p_D), with evidence that fades over τ seconds because the
//! target keeps moving and may since have walked into a place already searched. p_D < 1 stands
//! for occlusions, which the footprint test ignores.
//!
//! **Where to look.** Up to n disjoint windows of q, each `WINDOW_FILL` times the footprint at
//! the far plane, are chosen one after another by the mass they hold (plus the mass of their
//! inner half, which breaks ties between windows that hold all of a narrow belief towards the
//! one holding it in its middle; a summed-area table over the grid), and assigned to the
//! quadrotors by the least total horizontal distance (Kuhn–Munkres, `pathfinding`). Quadrotor i
//! aims at its window: the reach term ([`crate::cost::reach_cost_to`]) lifts it until its
//! footprint spans the window (just below the far plane) and centres it there. A quadrotor left
//! without a window aims at the belief's mean, as while tracking. As the evidence grows under
//! a footprint, the mass moves to places not yet seen and the windows with it: the team sweeps
//! the workspace. (Aiming each quadrotor at the centroid of its Voronoi cell of the mass, one
//! step of Lloyd's coverage controller, was tried first and left the middle of the workspace
//! unseen for a belief wider than the workspace: MODEL.md §11.6.)
//!
//! Written here rather than taken from a crate (except the assignment): it is a few passes
//! over a small grid with the project's own footprint geometry, and no coverage-control crate
//! fits the camera model.
//!
//! The coverage is computed only when it can matter: while searching, or for a belief wide
//! enough to start a search. While the team tracks a target it sees, a planning step pays for
//! the width test alone.

use nalgebra::{Matrix2, Vector2, Vector3};
use occtrack_core::Scenario;
use occtrack_core::estimation::Belief;

use crate::cost::{Aim, Footprint, max_eigenvalue};

/// Cells per axis of the coverage grid (over the box m ± 3σ).
pub const GRID_CELLS: usize = 32;

/// Cells per axis of the memory grid (over the workspace).
pub const MEMORY_CELLS: usize = 64;

/// The search windows' size: this fraction of the footprint at the far plane, so that a
/// quadrotor covers its window from just below the far plane.
pub const WINDOW_FILL: f64 = 0.9;

/// A window holding less than this fraction of the search density is not searched.
pub const MIN_WINDOW_MASS: f64 = 1e-3;

/// A drop of the target's position trace by more than this fraction between two planning steps
/// counts as the search having found the target (module docs).
pub const FOUND_DROP: f64 = 0.1;

/// The detection probability p_D of a footprint's cell in the search's evidence (module docs).
pub const DETECTION_PROBABILITY: f64 = 0.9;

/// The target's horizontal position belief: mean and covariance, m and m².
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GroundBelief {
    /// Mean, m.
    pub mean: Vector2<f64>,
    /// Covariance, m².
    pub cov: Matrix2<f64>,
}

impl GroundBelief {
    /// The target block's position part of a joint belief.
    pub fn of(belief: &Belief, layout: &occtrack_core::model::StateLayout) -> Self {
        let t = layout.target(0);
        Self { mean: layout.target_position(&belief.mean, 0), cov: belief.cov.fixed_view::<2, 2>(t, t).into_owned() }
    }
}

/// The grid, the cameras' geometry, and the search's mode (module docs).
#[derive(Debug, Clone)]
pub struct SearchGrid {
    footprint: Footprint,
    near: f64,
    workspace: [[f64; 2]; 2],
    cameras: Vec<Vector3<f64>>,
    enter: f64,
    leave: f64,
    searching: bool,
    /// The evidence L of the memory grid (module docs), row-major over x then y.
    memory: Vec<f64>,
    /// λ = exp(−Δt/τ).
    decay: f64,
    /// tr P of the last [`Self::update`].
    last_trace: Option<f64>,
}

impl SearchGrid {
    /// The grid of a scenario (its `[sensor]`, `[workspace]`, `[[cameras]]` and the thresholds
    /// `robust.search_coverage` / `robust.resume_coverage`).
    pub fn from_scenario(s: &Scenario) -> Self {
        Self {
            footprint: Footprint::from_scenario(s),
            near: s.sensor.near,
            workspace: [s.workspace.x, s.workspace.y],
            cameras: s.cameras.iter().map(|c| Vector3::from(c.position)).collect(),
            enter: s.robust.search_coverage,
            leave: s.robust.resume_coverage.max(s.robust.search_coverage),
            searching: false,
            memory: vec![0.0; MEMORY_CELLS * MEMORY_CELLS],
            last_trace: None,
            decay: if s.robust.search_memory_s > 0.0 { (-s.world.dt / s.robust.search_memory_s).exp() } else { 0.0 },
        }
    }

    /// Whether the last [`Self::update`] left the team searching.
    pub fn searching(&self) -> bool {
        self.searching
    }

    /// Forgets the mode (back to tracking) and the search's evidence.
    pub fn reset(&mut self) {
        self.searching = false;
        self.memory.fill(0.0);
        self.last_trace = None;
    }

    /// The memory grid's spacing and the centre of cell (ix, iy).
    fn memory_cell(&self, ix: usize, iy: usize) -> (Vector2<f64>, Vector2<f64>) {
        let [x, y] = self.workspace;
        let spacing = Vector2::new((x[1] - x[0]) / MEMORY_CELLS as f64, (y[1] - y[0]) / MEMORY_CELLS as f64);
        (spacing, Vector2::new(x[0] + (ix as f64 + 0.5) * spacing.x, y[0] + (iy as f64 + 0.5) * spacing.y))
    }

    /// The search's evidence L per memory cell, row-major over x then y (module docs).
    pub fn evidence(&self) -> &[f64] {
        &self.memory
    }

    /// Whether some camera (a quadrotor at `quadrotors` or a fixed one) sees the ground point.
    fn covered(&self, quadrotors: &[Vector3<f64>], c: &Vector2<f64>) -> bool {
        quadrotors.iter().chain(self.cameras.iter()).any(|o| self.sees(o, c))
    }

    /// Whether an observer at `o` sees the ground point `g` (module docs: depth range and field
    /// of view, no occlusion).
    fn sees(&self, o: &Vector3<f64>, g: &Vector2<f64>) -> bool {
        let depth = o.z;
        depth >= self.near
            && depth <= self.footprint.far
            && (o.x - g.x).abs() <= self.footprint.tan_x * depth
            && (o.y - g.y).abs() <= self.footprint.tan_y * depth
    }

    /// The fraction of `target`'s mass (confined to the workspace) inside some footprint of the
    /// quadrotors at `quadrotors` or of the fixed cameras (module docs). A covariance that is
    /// not positive definite gives coverage 1 (nothing to search).
    pub fn coverage(&self, target: &GroundBelief, quadrotors: &[Vector3<f64>]) -> f64 {
        let Some(info) =
            target.cov.try_inverse().filter(|_| target.cov[(0, 0)] > 0.0 && target.cov.determinant() > 0.0)
        else {
            return 1.0;
        };
        let sd = Vector2::new(target.cov[(0, 0)].sqrt(), target.cov[(1, 1)].sqrt());
        let mut lo = Vector2::zeros();
        let mut hi = Vector2::zeros();
        for a in 0..2 {
            let (l, h) = (target.mean[a] - 3.0 * sd[a], target.mean[a] + 3.0 * sd[a]);
            let (wl, wh) = (self.workspace[a][0], self.workspace[a][1]);
            // A box outside the workspace (an unconfined target): the box itself.
            (lo[a], hi[a]) = if l.max(wl) < h.min(wh) { (l.max(wl), h.min(wh)) } else { (l, h) };
        }
        if !(lo.iter().chain(hi.iter()).all(|v| v.is_finite())) {
            return 1.0;
        }
        let g = GRID_CELLS as f64;
        let spacing = (hi - lo) / g;
        let mut total = 0.0;
        let mut covered = 0.0;
        for ix in 0..GRID_CELLS {
            for iy in 0..GRID_CELLS {
                let c = lo + Vector2::new((ix as f64 + 0.5) * spacing.x, (iy as f64 + 0.5) * spacing.y);
                let d = c - target.mean;
                let w = (-0.5 * d.dot(&(info * d))).exp();
                total += w;
                if self.covered(quadrotors, &c) {
                    covered += w;
                }
            }
        }
        if total <= 0.0 || !total.is_finite() {
            return 1.0;
        }
        covered / total
    }

    /// Updates the mode from the coverage of `target` by the footprints at `quadrotors`
    /// (search below `robust.search_coverage` with a belief wider than a footprint, track from
    /// `robust.resume_coverage` or once the target's trace drops by `FOUND_DROP`; a threshold of
    /// 0 never searches), adds this step's evidence while searching, and returns the coverage
    /// when it was needed (`None` while tracking a belief too narrow to start a search).
    pub fn update(&mut self, target: &GroundBelief, quadrotors: &[Vector3<f64>]) -> Option<f64> {
        if self.enter <= 0.0 {
            self.searching = false;
            return None;
        }
        let trace = target.cov.trace();
        let found = self.last_trace.is_some_and(|t| trace < (1.0 - FOUND_DROP) * t);
        self.last_trace = Some(trace);
        // The belief's 2σ along its major axis against the smaller half-width of a footprint at
        // the far plane: a belief one footprint can hold is the trace term's to track.
        let wide = 2.0 * max_eigenvalue(&target.cov).max(0.0).sqrt()
            > self.footprint.tan_x.min(self.footprint.tan_y) * self.footprint.far;
        let was = self.searching;
        if !was && !wide {
            return None;
        }
        let c = self.coverage(target, quadrotors);
        self.searching = if was { c < self.leave && !found } else { c < self.enter && wide };
        if self.searching && !was {
            self.memory.fill(0.0);
        }
        if self.searching {
            let kappa = -(1.0 - DETECTION_PROBABILITY).ln();
            for ix in 0..MEMORY_CELLS {
                for iy in 0..MEMORY_CELLS {
                    let (_, cell) = self.memory_cell(ix, iy);
                    let seen = if self.covered(quadrotors, &cell) { kappa } else { 0.0 };
                    let l = &mut self.memory[ix * MEMORY_CELLS + iy];
                    *l = self.decay * *l + seen;
                }
            }
        }
        Some(c)
    }

    /// Each quadrotor's rectangle (module docs): up to n disjoint windows of the search
    /// density, each the size of `WINDOW_FILL` times the footprint at the far plane, chosen one
    /// after another by the mass they hold, assigned to the quadrotors by the least total
    /// horizontal distance (Kuhn–Munkres); a quadrotor left without a window aims at the
    /// belief's mean. The search density is `target` times the evidence of [`Self::update`].
    pub fn aims(&self, target: &GroundBelief, quadrotors: &[Vector3<f64>]) -> Vec<Aim> {
        let n = quadrotors.len();
        let mut aims = vec![Aim::point(target.mean); n];
        let windows = self.windows(target, n);
        if windows.is_empty() {
            return aims;
        }
        // Rows: windows, columns: quadrotors (rows ≤ columns); weights: −distance in mm.
        let weights: Vec<i64> = windows
            .iter()
            .flat_map(|w| quadrotors.iter().map(move |q| -((q.xy() - w).norm() * 1000.0).round().min(1e12) as i64))
            .collect();
        let Ok(matrix) = pathfinding::matrix::Matrix::from_vec(windows.len(), n, weights) else { return aims };
        let (_, columns) = pathfinding::kuhn_munkres::kuhn_munkres(&matrix);
        let half = Vector2::new(self.footprint.tan_x, self.footprint.tan_y) * (self.footprint.far * WINDOW_FILL);
        for (w, &i) in windows.iter().zip(&columns) {
            aims[i] = Aim { centre: *w, half };
        }
        aims
    }

    /// The centres of up to `k` disjoint windows of the search density, best first: each the
    /// window of most mass (plus the mass of its inner half, which breaks ties towards the
    /// window holding the mass in its middle) among those that overlap no window already chosen.
    fn windows(&self, b: &GroundBelief, k: usize) -> Vec<Vector2<f64>> {
        let m = MEMORY_CELLS;
        let info = b.cov.try_inverse().unwrap_or_else(Matrix2::zeros);
        let (spacing, _) = self.memory_cell(0, 0);
        let mut q: Vec<f64> = (0..m * m)
            .map(|idx| {
                let (_, c) = self.memory_cell(idx / m, idx % m);
                let d = c - b.mean;
                let w = (-0.5 * d.dot(&(info * d)) - self.memory[idx]).exp();
                if w.is_finite() { w } else { 0.0 }
            })
            .collect();
        let total: f64 = q.iter().sum();
        if total.is_nan() || total <= 0.0 {
            return Vec::new();
        }
        // Window half-sizes in cells.
        let hx = (self.footprint.tan_x * self.footprint.far * WINDOW_FILL / spacing.x).round() as usize;
        let hy = (self.footprint.tan_y * self.footprint.far * WINDOW_FILL / spacing.y).round() as usize;
        let mut centres = Vec::with_capacity(k);
        let mut sat = vec![0.0; (m + 1) * (m + 1)];
        // Centres whose window would overlap a chosen one.
        let mut blocked = vec![false; m * m];
        for _ in 0..k {
            // Summed-area table: sat[(x+1)(m+1) + y+1] = Σ q over cells ≤ (x, y).
            for x in 0..m {
                for y in 0..m {
                    sat[(x + 1) * (m + 1) + y + 1] =
                        q[x * m + y] + sat[x * (m + 1) + y + 1] + sat[(x + 1) * (m + 1) + y] - sat[x * (m + 1) + y];
                }
            }
            let mass = |x: usize, y: usize, hx: usize, hy: usize| {
                let (x0, x1) = (x.saturating_sub(hx), (x + hx + 1).min(m));
                let (y0, y1) = (y.saturating_sub(hy), (y + hy + 1).min(m));
                sat[x1 * (m + 1) + y1] - sat[x0 * (m + 1) + y1] - sat[x1 * (m + 1) + y0] + sat[x0 * (m + 1) + y0]
            };
            // Score: the window's mass plus that of its inner half. Windows that hold the same
            // mass of a belief narrower than a window tie on the first; the second prefers the
            // one with the mass in its middle over one that holds it at its edge.
            let mut best = (0, 0, 0.0, 0.0);
            for x in 0..m {
                for y in 0..m {
                    let v = mass(x, y, hx, hy);
                    let score = v + mass(x, y, hx / 2, hy / 2);
                    if score > best.3 && !blocked[x * m + y] {
                        best = (x, y, v, score);
                    }
                }
            }
            if best.2 <= MIN_WINDOW_MASS * total {
                break;
            }
            let (bx, by, _, _) = best;
            centres.push(self.memory_cell(bx, by).1);
            for x in bx.saturating_sub(hx)..(bx + hx + 1).min(m) {
                for y in by.saturating_sub(hy)..(by + hy + 1).min(m) {
                    q[x * m + y] = 0.0;
                }
            }
            for x in bx.saturating_sub(2 * hx)..(bx + 2 * hx + 1).min(m) {
                for y in by.saturating_sub(2 * hy)..(by + 2 * hy + 1).min(m) {
                    blocked[x * m + y] = true;
                }
            }
        }
        centres
    }
}
