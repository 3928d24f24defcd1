//! The safety layer: a minimal-change filter between every planner and the quadrotors
//! (docs/MODEL.md §11.3).
//!
//! Each step the executed controls u (all quadrotors, 3n values) solve
//!
//! ```text
//! minimise  ‖u − u_nom‖²  over  −u_max ≤ u ≤ u_max
//! subject to, for every constraint c with slack h_c(x̂) on the estimate,
//!           h_c(x̂ + Δt·u) ≥ (1 − λ) h_c(x̂)         (a discrete control-barrier condition)
//! ```
//!
//! with u_nom the planner's first control and x̂ the filter's estimate. Every h_c is affine in
//! the next positions, so the problem is a small QP, solved with clarabel (an interior-point
//! solver for general linear constraints). When u_nom already satisfies every constraint it is
//! returned unchanged, bit for bit, and no QP is solved.
//!
//! **Separation.** For a pair (i, j) with estimated relative position Δ̂ = p̂_j − p̂_i, let c
//! and n be the nearest point of the overlap set O and its outward normal (see
//! [`SeparationShape`]; O is convex, so the half-space {Δ : nᵀ(Δ − c) ≥ 0} contains no
//! overlapping configuration). Then
//!
//! ```text
//! h = nᵀ(Δ − c) − m,   m = clearance + κ √(nᵀ(Σ_rel + 2σ_q² I)n),
//! Σ_rel = Σ_ii + Σ_jj − Σ_ij − Σ_ji,   σ_q = σ_v Δt.
//! ```
//!
//! h ≥ 0 on the estimate means the true bodies are at least `clearance` apart along n unless
//! the estimate's error plus one step of motion noise exceeds κ standard deviations (the
//! default κ = 4 leaves room for the filter's measured overconfidence, see
//! `SafetySettings::confidence`). A quadrotor may pass above another: O is only 2h thick.
//!
//! **Workspace.** For each quadrotor and each bound of `[workspace]` (floor, ceiling, x and y
//! ranges), h = distance of the estimated centre to the bound − clearance − κ σ_axis, with
//! σ_axis² the estimate's variance on that axis plus σ_q².
//!
//! **Feasibility.** Every constraint has a slack variable with a large penalty, so the QP is
//! always feasible; if a slack is needed (the constraints cannot all hold within the control
//! box, e.g. a workspace smaller than the margins), the step is reported as relaxed, never a
//! panic. If the solver fails, the quadrotors hover (u = 0) and the step is reported.
//!
//! **Loss of localization.** All of this acts on the estimate, so it protects a quadrotor only
//! while the estimate says where it is. A quadrotor whose position standard deviation (largest
//! eigenvalue of its covariance block) exceeds `safety.max_position_std` is flown back, whatever
//! its planner says, towards the point under the nearest fixed camera at the middle of its depth
//! range (where the camera sees it with a wide footprint), until its deviation falls below half
//! the bound; the separation and workspace constraints still apply. Measured before this
//! failsafe: in a 10⁵-step random-walk episode the team left the global camera's view, its
//! estimates drifted metres from the truth, and quadrotors flew below the ground.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettings, DefaultSolver, IPSolver, NonnegativeConeT, SecondOrderConeT, SolverStatus};
use nalgebra::{Matrix3, Vector2, Vector3};
use occtrack_core::Scenario;
use occtrack_core::estimation::Belief;
use occtrack_core::geometry::SeparationShape;
use occtrack_core::model::{Actuation, ActuatorState, StateLayout};
use serde::{Deserialize, Serialize};

/// What the filter did at one step.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SafetyStatus {
    /// The layer is switched off (`safety.enabled = false`).
    Off,
    /// The planner's control already satisfied every constraint.
    Unchanged,
    /// The control was changed minimally to satisfy every constraint.
    Filtered,
    /// Not every constraint could hold within the control box: the closest control was taken.
    Relaxed,
    /// The QP solver failed; the quadrotors hover (u = 0).
    SolverFailed,
    /// At least one quadrotor had lost its localization and was flown back to a fixed
    /// camera's view (then filtered as usual).
    Returning,
}

impl std::fmt::Display for SafetyStatus {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            SafetyStatus::Off => "off",
            SafetyStatus::Unchanged => "unchanged",
            SafetyStatus::Filtered => "filtered",
            SafetyStatus::Relaxed => "relaxed",
            SafetyStatus::SolverFailed => "solver-failed",
            SafetyStatus::Returning => "returning",
        })
    }
}

/// The outcome of one filter call.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SafetyReport {
    /// What happened.
    pub status: SafetyStatus,
    /// Largest change of a control component, m/s (0 when unchanged).
    pub correction: f64,
    /// Constraints considered (those the next step could violate).
    pub constraints: usize,
    /// Largest constraint violation left after filtering (slack), metres (≈ 0 unless relaxed).
    pub violation: f64,
}

impl SafetyReport {
    /// The report of a solved QP: returning, relaxed (a constraint left violated) or filtered.
    fn solved(returning: bool, correction: f64, constraints: usize, violation: f64) -> Self {
        let status = if returning {
            SafetyStatus::Returning
        } else if violation > RELAXED_ABOVE {
            SafetyStatus::Relaxed
        } else {
            SafetyStatus::Filtered
        };
        Self { status, correction, constraints, violation: violation.max(0.0) }
    }

    /// Whether the executed control differs from the planner's.
    pub fn changed(&self) -> bool {
        !matches!(self.status, SafetyStatus::Off | SafetyStatus::Unchanged)
    }
}

/// What one quadrotor of a decentralized team knows of another's motion, for
/// [`SafetyFilter::filter_for`]: where its true controls can lie, step by step, as per-axis
/// intervals (the control box, or tighter when its rate of change is bounded).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NeighbourKnowledge {
    /// Past steps (in the estimate) whose executed control of this quadrotor has not arrived:
    /// the estimate moved it with a predicted control instead.
    pub unknown_steps: usize,
    /// The sum of the controls predicted for those steps, m/s.
    pub predicted_sum: Vector3<f64>,
    /// The sum over those steps of the lower ends of each step's interval of the true control,
    /// per axis, m/s (−unknown_steps·u_max when nothing bounds it but the box).
    pub low_sum: Vector3<f64>,
    /// The sum of the upper ends (+unknown_steps·u_max for the box).
    pub high_sum: Vector3<f64>,
    /// The interval of its next control, per axis: (lower ends, upper ends), m/s.
    pub next: (Vector3<f64>, Vector3<f64>),
    /// The position variance per axis, m², the estimate added for those steps (the statistical
    /// allowance the hard bound replaces; see [`SafetyFilter::filter_for`]).
    pub added_variance: f64,
}

impl NeighbourKnowledge {
    /// Nothing is known but the control box [−u_max, u_max]³: `unknown_steps` past controls
    /// predicted to sum to `predicted_sum`, each adding `(u_max dt)²/3` to the position
    /// variance (a control spread uniformly over the box), and the next control.
    pub fn boxed(u_max: f64, dt: f64, unknown_steps: usize, predicted_sum: Vector3<f64>) -> Self {
        let k = unknown_steps as f64;
        let b = Vector3::repeat(u_max);
        Self {
            unknown_steps,
            predicted_sum,
            low_sum: -k * b,
            high_sum: k * b,
            next: (-b, b),
            added_variance: k * (u_max * dt).powi(2) / 3.0,
        }
    }

    /// How far the neighbour's true displacement can fall short of its predicted one along
    /// its coefficient `a` of a pair condition (a·Σ(u − u_pred) ≥ −lowered), metres·s⁻¹·dt.
    fn lowered(&self, a: &Vector3<f64>) -> f64 {
        (0..3)
            .map(|k| {
                (a[k] * (self.predicted_sum[k] - self.low_sum[k]))
                    .max(a[k] * (self.predicted_sum[k] - self.high_sum[k]))
            })
            .sum()
    }

    /// The smallest a·u over the next control's interval.
    fn next_min(&self, a: &Vector3<f64>) -> f64 {
        (0..3).map(|k| (a[k] * self.next.0[k]).min(a[k] * self.next.1[k])).sum()
    }
}

/// Where a control held to the rate bound `eps` (m/s per step and axis) can be `m` steps after
/// it was `u`: within m·eps of it per axis, inside the box [−u_max, u_max] (docs/MODEL.md
/// §15.3).
pub fn rate_interval(u: &Vector3<f64>, m: usize, eps: f64, u_max: f64) -> (Vector3<f64>, Vector3<f64>) {
    let (r, b) = (Vector3::repeat(eps * m as f64), Vector3::repeat(u_max));
    ((u - r).sup(&-b), (u + r).inf(&b))
}

/// [`rate_interval`] for an agent that may also brake towards a hover by any amount at any
/// step (or whose agent died, so that its body hovers): the hull of [u ± m·eps] and
/// [±(m − 1)·eps], inside the box. For m = 1 it is the rate interval widened to contain zero.
pub fn reachable_interval(u: &Vector3<f64>, m: usize, eps: f64, u_max: f64) -> (Vector3<f64>, Vector3<f64>) {
    let (lo, hi) = rate_interval(u, m, eps, u_max);
    let (zlo, zhi) = rate_interval(&Vector3::zeros(), m.saturating_sub(1), eps, u_max);
    (lo.inf(&zlo), hi.sup(&zhi))
}

/// One affine constraint a·u ≥ rhs on at most two quadrotors' controls.
#[derive(Debug, Clone, Copy)]
struct Constraint {
    terms: [(usize, Vector3<f64>); 2],
    count: usize,
    rhs: f64,
    /// The penalty on its slack: [`WORKSPACE_PENALTY`] or [`SLACK_PENALTY`].
    penalty: f64,
}

impl Constraint {
    fn value(&self, u: &[Vector3<f64>]) -> f64 {
        self.terms[..self.count].iter().map(|(i, a)| a.dot(&u[*i])).sum()
    }
}

/// Penalty on a constraint's slack (per metre-equivalent), large against ‖u − u_nom‖² ≤ 12n.
const SLACK_PENALTY: f64 = 1e6;
/// The penalty on a workspace bound's slack in a decentralized quadrotor's layer. Where a
/// separation condition and a bound cannot both hold, the bound wins: the floor is certain,
/// while the pair's condition holds against the neighbour's worst case, which its own layer
/// also keeps away from. (The centralized layer weighs all slacks alike.)
const WORKSPACE_PENALTY: f64 = 1e3 * SLACK_PENALTY;
/// The QP asks for this much more than each constraint (metres), so that the interior-point
/// solution, accurate to ~10⁻⁸, satisfies the constraint itself.
const TIGHTENING: f64 = 1e-7;
/// A step counts as relaxed when a constraint is left violated by more than this, metres.
const RELAXED_ABOVE: f64 = 1e-6;

/// The report of a QP's outcome for the whole team: its controls written into `controls`, or
/// hover (0) when the solver failed; corrections measured against `planned`.
fn apply_solution(
    solved: Option<(Vec<Vector3<f64>>, f64)>,
    controls: &mut [Vector3<f64>],
    planned: &[Vector3<f64>],
    returning: bool,
    constraints: usize,
) -> SafetyReport {
    match solved {
        Some((u, violation)) => {
            controls.copy_from_slice(&u);
            let correction = u.iter().zip(planned).map(|(a, b)| (a - b).amax()).fold(0.0, f64::max);
            SafetyReport::solved(returning, correction, constraints, violation)
        }
        None => {
            controls.iter_mut().for_each(|u| *u = Vector3::zeros());
            let correction = planned.iter().map(|u| u.amax()).fold(0.0, f64::max);
            SafetyReport { status: SafetyStatus::SolverFailed, correction, constraints, violation: f64::NAN }
        }
    }
}

/// The safety filter for one team size; holds its constraint scratch space.
#[derive(Debug, Clone)]
pub struct SafetyFilter {
    enabled: bool,
    shape: SeparationShape,
    layout: StateLayout,
    kappa: f64,
    clearance: f64,
    rate: f64,
    u_max: f64,
    dt: f64,
    sigma_q2: f64,
    bounds: [(usize, f64, f64); 6],
    constraints: Vec<Constraint>,
    max_std: f64,
    /// Where a lost quadrotor is sent: under each fixed camera, mid-depth.
    havens: Vec<Vector3<f64>>,
    returning: Vec<bool>,
    /// How velocities follow commands (MODEL.md §2.1) and the state of actuators at rest.
    actuation: Actuation,
    rest: ActuatorState,
}

impl SafetyFilter {
    /// The filter of `scenario`'s `[safety]` and `[workspace]` for `n` quadrotors.
    pub fn new(scenario: &Scenario, n: usize) -> Self {
        let s = &scenario.safety;
        let w = &scenario.workspace;
        let sq = scenario.quadrotor.sigma_v * scenario.world.dt;
        Self {
            enabled: s.enabled,
            shape: SeparationShape::from_scenario(scenario),
            layout: StateLayout::new(n),
            kappa: s.confidence,
            clearance: s.clearance,
            rate: s.rate,
            u_max: scenario.quadrotor.u_max,
            dt: scenario.world.dt,
            sigma_q2: sq * sq,
            // (axis, sign, bound): sign·(x_axis − bound) ≥ 0 inside.
            bounds: [
                (2, 1.0, w.floor),
                (2, -1.0, scenario.ceiling()),
                (0, 1.0, w.x[0]),
                (0, -1.0, w.x[1]),
                (1, 1.0, w.y[0]),
                (1, -1.0, w.y[1]),
            ],
            constraints: Vec::new(),
            max_std: s.max_position_std,
            havens: scenario
                .cameras
                .iter()
                .map(|c| {
                    let depth = 0.5 * (scenario.sensor.near + scenario.sensor.far);
                    let z = (c.position[2] - depth).clamp(w.floor, scenario.ceiling());
                    Vector3::new(c.position[0], c.position[1], z)
                })
                .collect(),
            returning: vec![false; n],
            actuation: Actuation::from_scenario(scenario),
            rest: Actuation::from_scenario(scenario).at_rest(n),
        }
    }

    /// Forgets which quadrotors were returning (a new episode).
    pub fn reset(&mut self) {
        self.returning.fill(false);
    }

    /// Replaces the control of every quadrotor that has lost its localization by a full-speed
    /// return towards the nearest haven; returns whether any did.
    fn failsafe(&mut self, belief: &Belief, controls: &mut [Vector3<f64>]) -> bool {
        if self.havens.is_empty() {
            return false;
        }
        let mut any = false;
        for (i, u) in controls.iter_mut().enumerate() {
            let o = self.layout.quadrotor(i);
            let cov = belief.cov.fixed_view::<3, 3>(o, o).into_owned();
            let std = cov.symmetric_eigenvalues().max().max(0.0).sqrt();
            self.returning[i] = if self.returning[i] { std > 0.5 * self.max_std } else { std > self.max_std };
            if self.returning[i] {
                let p = self.layout.quad_position(&belief.mean, i);
                let goal = self
                    .havens
                    .iter()
                    .min_by(|a, b| (*a - p).norm_squared().total_cmp(&(*b - p).norm_squared()))
                    .expect("havens");
                *u = ((goal - p) / self.dt).map(|v| v.clamp(-self.u_max, self.u_max));
                any = true;
            }
        }
        any
    }

    /// Whether the layer is on.
    pub fn enabled(&self) -> bool {
        self.enabled
    }

    /// Builds the constraints the next step could violate, for the estimate of `belief`.
    fn build(&mut self, belief: &Belief) {
        self.build_pruned(belief, 0.0, &[]);
    }

    /// [`Self::build`], keeping also the constraints whose rate-scaled slack exceeds what one
    /// step can change by less than `extra` (metres), with `discount[j]` (m², missing: 0) taken
    /// off the relative variance of every pair with quadrotor j (never below 2σ_q²).
    fn build_pruned(&mut self, belief: &Belief, extra: f64, discount: &[f64]) {
        self.constraints.clear();
        let n = self.layout.quadrotors();
        let reach = 2.0 * 3f64.sqrt() * self.u_max * self.dt + extra;
        let p: Vec<Vector3<f64>> = (0..n).map(|i| self.layout.quad_position(&belief.mean, i)).collect();
        let block = |a: usize, b: usize| -> Matrix3<f64> {
            belief.cov.fixed_view::<3, 3>(self.layout.quadrotor(a), self.layout.quadrotor(b)).into_owned()
        };
        for i in 0..n {
            let cov = block(i, i);
            for &(axis, sign, bound) in &self.bounds {
                let margin = self.clearance + self.kappa * (cov[(axis, axis)] + self.sigma_q2).sqrt();
                let h = sign * (p[i][axis] - bound) - margin;
                if self.rate * h >= reach {
                    continue;
                }
                let mut a = Vector3::zeros();
                a[axis] = sign * self.dt;
                self.constraints.push(Constraint {
                    terms: [(i, a), (i, Vector3::zeros())],
                    count: 1,
                    rhs: -self.rate * h,
                    penalty: SLACK_PENALTY,
                });
            }
        }
        for i in 0..n {
            for j in i + 1..n {
                let q = self.shape.query(&(p[j] - p[i]));
                let rel = block(i, i) + block(j, j) - block(i, j) - block(j, i);
                let off = discount.get(i).copied().unwrap_or(0.0) + discount.get(j).copied().unwrap_or(0.0);
                let var = (q.normal.dot(&(rel * q.normal)) - off).max(0.0) + 2.0 * self.sigma_q2;
                let margin = self.clearance + self.kappa * var.max(0.0).sqrt();
                let h = q.distance - margin;
                if self.rate * h >= reach {
                    continue;
                }
                let a = q.normal * self.dt;
                self.constraints.push(Constraint {
                    terms: [(j, a), (i, -a)],
                    count: 2,
                    rhs: -self.rate * h,
                    penalty: SLACK_PENALTY,
                });
            }
        }
    }

    /// Filters `controls` (one per quadrotor, already finite and in the box) for the estimate
    /// of `belief`, in place, with the actuators at rest ([`Self::filter_actuated`]).
    pub fn filter(&mut self, belief: &Belief, controls: &mut [Vector3<f64>]) -> SafetyReport {
        let rest = std::mem::replace(&mut self.rest, ActuatorState { velocity: Vec::new(), queue: Default::default() });
        let report = self.filter_actuated(belief, &rest, controls);
        self.rest = rest;
        report
    }

    /// [`Self::filter`] for the team's actuators in `state` (MODEL.md §2.1): with the
    /// first-order model or a latency the conditions hold where the commands act, after the
    /// queued ones, and keep each quadrotor's braking segment clear (MODEL.md §11.3).
    pub fn filter_actuated(
        &mut self,
        belief: &Belief,
        state: &ActuatorState,
        controls: &mut [Vector3<f64>],
    ) -> SafetyReport {
        let none = |status| SafetyReport { status, correction: 0.0, constraints: 0, violation: 0.0 };
        if !self.enabled {
            return none(SafetyStatus::Off);
        }
        let n = self.layout.quadrotors();
        assert_eq!(controls.len(), n, "one control per quadrotor");
        if !belief.mean.iter().chain(belief.cov.iter()).all(|v| v.is_finite()) {
            controls.iter_mut().for_each(|u| *u = Vector3::zeros());
            return none(SafetyStatus::SolverFailed);
        }
        if !self.actuation.is_immediate() {
            return self.filter_lagging(belief, state, controls);
        }
        let planned = controls.to_vec();
        let returning = self.failsafe(belief, controls);
        self.build(belief);
        let m = self.constraints.len();
        let correction_from =
            |u: &[Vector3<f64>]| u.iter().zip(&planned).map(|(a, b)| (a - b).amax()).fold(0.0, f64::max);
        if self.constraints.iter().all(|c| c.value(controls) >= c.rhs) {
            return if returning {
                let correction = correction_from(controls);
                SafetyReport { status: SafetyStatus::Returning, correction, constraints: m, violation: 0.0 }
            } else {
                SafetyReport { constraints: m, ..none(SafetyStatus::Unchanged) }
            };
        }
        let nominal = controls.to_vec();
        let solved = self.solve(&nominal);
        apply_solution(solved, controls, &planned, returning, m)
    }

    /// The layer with the first-order model or a latency (MODEL.md §11.3, "Robots that lag").
    ///
    /// The commands chosen now act at step L, after the queued ones: the estimate is moved
    /// through the queue on its means (p_L, v_L), and the command u of quadrotor i makes it fly
    /// w_i = v_L + α(u − v_L) (first-order; u kept where the acceleration bound does not clip,
    /// so w is affine in u) or w_i = u (velocity). Every condition is written on w as
    /// a·w ≥ rhs: the pairs' and the bounds' conditions of [`Self::filter`] at step L + 1, on the
    /// ends of each quadrotor's braking segment [p, p + β_i w_i] (β_i the braking factor at the
    /// largest speed it can fly next, ‖v_L‖ + a_max Δt, an upper bound of its braking
    /// distance): a half-space holds a segment iff it holds both ends, so a pair needs the four
    /// combinations of ends and a bound the two. The planner's commands are kept, bit for bit,
    /// when the velocities they make the quadrotors fly (clipped or not) meet every condition.
    fn filter_lagging(
        &mut self,
        belief: &Belief,
        state: &ActuatorState,
        controls: &mut [Vector3<f64>],
    ) -> SafetyReport {
        let n = self.layout.quadrotors();
        let act = self.actuation;
        let planned = controls.to_vec();
        let returning = self.failsafe(belief, controls);
        // The means moved through the queue.
        let mut p: Vec<Vector3<f64>> = (0..n).map(|i| self.layout.quad_position(&belief.mean, i)).collect();
        let mut v: Vec<Vector3<f64>> = state.velocity.clone();
        v.resize(n, Vector3::zeros());
        for queued in &state.queue {
            for i in 0..n {
                let w = act.respond(&v[i], queued.get(i).unwrap_or(&Vector3::zeros()));
                p[i] += w * self.dt;
                v[i] = w;
            }
        }
        let first_order = act.dynamics == occtrack_core::settings::QuadrotorDynamics::FirstOrder;
        let gain = if first_order { act.alpha } else { 1.0 };
        let beta: Vec<f64> = v.iter().map(|vi| act.braking_factor(vi.norm() + act.reach)).collect();
        let steps = (state.queue.len() + 1) as f64;
        let block = |a: usize, b: usize| -> Matrix3<f64> {
            belief.cov.fixed_view::<3, 3>(self.layout.quadrotor(a), self.layout.quadrotor(b)).into_owned()
        };
        let rate = self.rate;
        let reach_pos = 2.0 * 3f64.sqrt() * self.u_max * self.dt;
        // Conditions on w (terms: coefficients on w_i), all with the slack penalty.
        let mut on_w: Vec<Constraint> = Vec::new();
        let mut push = |terms: [(usize, Vector3<f64>); 2], count: usize, rhs: f64| {
            on_w.push(Constraint { terms, count, rhs, penalty: SLACK_PENALTY });
        };
        for i in 0..n {
            let cov = block(i, i);
            for &(axis, sign, bound) in &self.bounds {
                let margin = self.clearance + self.kappa * (cov[(axis, axis)] + steps * self.sigma_q2).sqrt();
                let h = sign * (p[i][axis] - bound) - margin;
                // Never violated: along the axis the position moves by at most Δt u_max and the
                // stop point by (Δt + β) u_max, from a stop point at most β u_max ahead.
                if rate * h >= (self.dt + 2.0 * beta[i]) * self.u_max + reach_pos {
                    continue;
                }
                let mut a = Vector3::zeros();
                // Position at L + 1: sign·Δt·w ≥ −λ h.
                a[axis] = sign * self.dt;
                push([(i, a), (i, Vector3::zeros())], 1, -rate * h);
                if beta[i] > 0.0 {
                    // Stop point p_{L+1} + β w against the stop point now, p_L + β v_L.
                    let h_stop = h + sign * beta[i] * v[i][axis];
                    let mut a = Vector3::zeros();
                    a[axis] = sign * (self.dt + beta[i]);
                    push([(i, a), (i, Vector3::zeros())], 1, (1.0 - rate) * h_stop - h);
                }
            }
        }
        for i in 0..n {
            for j in i + 1..n {
                let q = self.shape.query(&(p[j] - p[i]));
                let rel = block(i, i) + block(j, j) - block(i, j) - block(j, i);
                let var = q.normal.dot(&(rel * q.normal)).max(0.0) + 2.0 * steps * self.sigma_q2;
                let margin = self.clearance + self.kappa * var.sqrt();
                let hb = q.distance - margin;
                let spread = (beta[i] + beta[j]) * 3f64.sqrt() * self.u_max;
                if rate * hb >= reach_pos + spread {
                    continue;
                }
                let nrm = q.normal;
                // The stop barrier now: hb + min(0, β_j nᵀv_j) + min(0, −β_i nᵀv_i).
                let h0 = hb + (beta[j] * nrm.dot(&v[j])).min(0.0) + (-beta[i] * nrm.dot(&v[i])).min(0.0);
                // hb(next) = hb + Δt nᵀ(w_j − w_i); each corner adds β_j nᵀw_j and/or −β_i nᵀw_i.
                for (with_j, with_i) in [(false, false), (true, false), (false, true), (true, true)] {
                    if (with_j && beta[j] == 0.0) || (with_i && beta[i] == 0.0) {
                        continue;
                    }
                    let aj = nrm * (self.dt + if with_j { beta[j] } else { 0.0 });
                    let ai = -nrm * (self.dt + if with_i { beta[i] } else { 0.0 });
                    push([(j, aj), (i, ai)], 2, (1.0 - rate) * h0 - hb);
                }
            }
        }
        // The velocities the commands would fly, clipped or not.
        let flown: Vec<Vector3<f64>> = (0..n).map(|i| act.respond(&v[i], &controls[i])).collect();
        let m = on_w.len();
        let correction_from =
            |u: &[Vector3<f64>]| u.iter().zip(&planned).map(|(a, b)| (a - b).amax()).fold(0.0, f64::max);
        if on_w.iter().all(|c| c.value(&flown) >= c.rhs) {
            return if returning {
                let correction = correction_from(controls);
                SafetyReport { status: SafetyStatus::Returning, correction, constraints: m, violation: 0.0 }
            } else {
                SafetyReport { status: SafetyStatus::Unchanged, correction: 0.0, constraints: m, violation: 0.0 }
            };
        }
        // Solved for the velocities w themselves: a command u = v_L + (w − v_L)/g in the box is
        // w ∈ (1 − g) v_L + g·[−u_max, u_max], and the first-order step is not clipped while
        // ‖w − v_L‖ ≤ a_max Δt (a ball, a second-order cone); ‖u − u_nom‖² is ‖w − w_nom‖²/g²
        // with w_nom = (1 − g) v_L + g u_nom (unclipped).
        self.constraints = on_w;
        let bounds: Vec<(Vector3<f64>, Vector3<f64>)> = v
            .iter()
            .map(|vi| {
                let centre = vi * (1.0 - gain);
                (centre - Vector3::repeat(gain * self.u_max), centre + Vector3::repeat(gain * self.u_max))
            })
            .collect();
        // (The radius a little inside, so that the solver's accuracy, ~1e-8, never clips.)
        let balls: Vec<(Vector3<f64>, f64)> = v.iter().map(|vi| (*vi, (act.reach - 1e-7).max(0.0))).collect();
        let nominal_w: Vec<Vector3<f64>> = (0..n).map(|i| v[i] * (1.0 - gain) + controls[i] * gain).collect();
        let solved = self.solve_within(&nominal_w, &bounds, first_order.then_some(&balls[..]));
        let commands = solved.map(|(w, violation)| {
            let u: Vec<Vector3<f64>> =
                (0..n).map(|i| (v[i] + (w[i] - v[i]) / gain).map(|x| x.clamp(-self.u_max, self.u_max))).collect();
            (u, violation)
        });
        apply_solution(commands, controls, &planned, returning, m)
    }

    /// The safety layer of one quadrotor of a decentralized team (docs/MODEL.md §15.3): only
    /// `own`'s control may change, it stays inside `own_bounds` (per-axis lower and upper
    /// ends: the box, or the interval its rate bound leaves), and only `own`'s constraints are
    /// enforced, whatever the others do. No pair's condition is shared: each neighbour j is
    /// assumed to do its worst within what it can reach, so no drop or delay of messages can
    /// break the condition.
    ///
    /// * Its next control is anywhere in its interval (`neighbours[j].next`): the pair's
    ///   condition a_own·u_own + a_j·u_j ≥ rhs becomes a_own·u_own ≥ rhs − min a_j·u_j over the
    ///   interval (u_max‖a_j‖₁ added for the box).
    /// * Its past controls that have not arrived (`neighbours[j]`: k steps, predicted sum S,
    ///   interval sums L and H) entered the estimate as predicted; the true position differs by
    ///   dt·Σ(u − u_pred), so along the pair's normal the slack h is smaller by at most
    ///   Σ_axes max(a(S − L), a(S − H)) (a = ±n·dt is j's coefficient; k·u_max‖a_j‖₁ + a_j·S
    ///   for the box): h is lowered by that before the condition is formed.
    /// * Below j (its estimated altitude above `own`'s by more than the bodies' half height),
    ///   `own` meets the condition with its vertical control and by braking its horizontal
    ///   approach only: of its horizontal coefficient it keeps the part along its nominal
    ///   horizontal control when that control approaches j, none otherwise (the rest enters the
    ///   right-hand side at the nominal control), so a neighbour above never pushes it sideways.
    ///
    /// `neighbours[own]` is ignored; the others' entries of `controls` are left as given.
    pub fn filter_for(
        &mut self,
        belief: &Belief,
        controls: &mut [Vector3<f64>],
        own: usize,
        own_bounds: &(Vector3<f64>, Vector3<f64>),
        neighbours: &[NeighbourKnowledge],
    ) -> SafetyReport {
        let none = |status| SafetyReport { status, correction: 0.0, constraints: 0, violation: 0.0 };
        if !self.enabled {
            return none(SafetyStatus::Off);
        }
        let n = self.layout.quadrotors();
        assert!(controls.len() == n && own < n && neighbours.len() == n, "one control and entry per quadrotor");
        let lo = own_bounds.0.map(|v| v.clamp(-self.u_max, self.u_max));
        let hi = own_bounds.1.map(|v| v.clamp(-self.u_max, self.u_max)).sup(&lo);
        let clamp_own = |u: &Vector3<f64>| u.zip_zip_map(&lo, &hi, |v, l, h| v.clamp(l, h));
        if !belief.mean.iter().chain(belief.cov.iter()).all(|v| v.is_finite()) {
            controls[own] = clamp_own(&Vector3::zeros());
            return none(SafetyStatus::SolverFailed);
        }
        let planned = controls[own];
        let others: Vec<Vector3<f64>> = controls.to_vec();
        let returning = self.failsafe(belief, controls);
        // The failsafe acts for this quadrotor only.
        for (i, u) in controls.iter_mut().enumerate() {
            if i != own {
                *u = others[i];
            }
        }
        let returning = returning && self.returning[own];
        controls[own] = clamp_own(&controls[own]);
        // Pairs are pruned when no controls can violate them; the unknown past steps can lower a
        // slack by up to 2 u_max √3 dt each, so the pruning keeps room for the most of them.
        let unknown = neighbours.iter().enumerate().filter(|(j, _)| *j != own).map(|(_, k)| k.unknown_steps);
        let extra = 2.0 * 3f64.sqrt() * self.u_max * self.dt * unknown.max().unwrap_or(0) as f64;
        // The estimate already widened each unknown past control's neighbour by a statistical
        // allowance (`added_variance`); the hard bound below replaces it, so it is taken off the
        // pair's variance (counting both would hold the pair twice as far apart for the same
        // risk).
        let discount: Vec<f64> =
            neighbours.iter().enumerate().map(|(j, k)| if j == own { 0.0 } else { k.added_variance }).collect();
        self.build_pruned(belief, self.rate * extra, &discount);
        let rate = self.rate;
        let altitude: Vec<f64> = (0..n).map(|i| self.layout.quad_position(&belief.mean, i).z).collect();
        let apart = self.shape.half_height();
        let nominal = controls[own];
        self.constraints.retain_mut(|c| {
            let Some(k) = c.terms[..c.count].iter().position(|(i, _)| *i == own) else { return false };
            // `build` makes every pair condition two-term: the one-term ones are the bounds.
            if c.count == 1 {
                c.penalty = WORKSPACE_PENALTY;
            } else {
                let (j, a_j) = c.terms[1 - k];
                let past = &neighbours[j];
                c.rhs += rate * past.lowered(&a_j) - past.next_min(&a_j);
                let mut a = c.terms[k].1;
                // Below a neighbour (the bodies apart in altitude), it holds the pair by its
                // vertical control and by braking its horizontal approach, along the line of
                // its nominal horizontal control only: a neighbour above never pushes it
                // sideways off its work (docs/MODEL.md §15.3).
                if altitude[j] - altitude[own] > apart {
                    let along = nominal.xy().try_normalize(1e-12).unwrap_or_default();
                    let approach = a.xy().dot(&along);
                    let kept = if approach < 0.0 { along * approach } else { Vector2::zeros() };
                    c.rhs -= (a.xy() - kept).dot(&nominal.xy());
                    a.x = kept.x;
                    a.y = kept.y;
                }
                c.terms = [(own, a), (own, Vector3::zeros())];
                c.count = 1;
            }
            true
        });
        let m = self.constraints.len();
        if self.constraints.iter().all(|c| c.value(controls) >= c.rhs) {
            let correction = (controls[own] - planned).amax();
            let status = if returning {
                SafetyStatus::Returning
            } else if correction > 0.0 {
                SafetyStatus::Filtered
            } else {
                SafetyStatus::Unchanged
            };
            return SafetyReport { status, correction, constraints: m, violation: 0.0 };
        }
        let nominal = controls.to_vec();
        let mut bounds = vec![(Vector3::repeat(-self.u_max), Vector3::repeat(self.u_max)); n];
        bounds[own] = (lo, hi);
        match self.solve_within(&nominal, &bounds, None) {
            Some((u, violation)) => {
                controls[own] = clamp_own(&u[own]);
                let correction = (controls[own] - planned).amax();
                SafetyReport::solved(returning, correction, m, violation)
            }
            None => {
                controls[own] = clamp_own(&Vector3::zeros());
                SafetyReport {
                    status: SafetyStatus::SolverFailed,
                    correction: (controls[own] - planned).amax(),
                    constraints: m,
                    violation: f64::NAN,
                }
            }
        }
    }

    /// Solves the QP; returns the controls (clamped into the box) and the largest violation of
    /// a constraint a·u ≥ rhs (in the units of a·u, m).
    fn solve(&self, nominal: &[Vector3<f64>]) -> Option<(Vec<Vector3<f64>>, f64)> {
        let b = (Vector3::repeat(-self.u_max), Vector3::repeat(self.u_max));
        self.solve_within(nominal, &vec![b; nominal.len()], None)
    }

    /// [`Self::solve`] with each quadrotor's control inside its own per-axis `bounds` (lower
    /// and upper ends, inside the box) and, with `balls`, inside the ball ‖u_i − c_i‖ ≤ r_i too.
    #[allow(non_snake_case)]
    fn solve_within(
        &self,
        nominal: &[Vector3<f64>],
        bounds: &[(Vector3<f64>, Vector3<f64>)],
        balls: Option<&[(Vector3<f64>, f64)]>,
    ) -> Option<(Vec<Vector3<f64>>, f64)> {
        let n = nominal.len();
        let nu = 3 * n;
        let m = self.constraints.len();
        let nx = nu + m;
        // Objective ½xᵀPx + qᵀx: ‖u − u_nom‖² + Σ (ρ s + ρ s²).
        let p_diag: Vec<f64> =
            (0..nx).map(|k| if k < nu { 2.0 } else { 2.0 * self.constraints[k - nu].penalty }).collect();
        let P = CscMatrix::new(nx, nx, (0..=nx).collect(), (0..nx).collect(), p_diag);
        let mut q: Vec<f64> = nominal.iter().flat_map(|u| u.iter().map(|v| -2.0 * v)).collect();
        q.extend(self.constraints.iter().map(|c| c.penalty));
        // Rows (all "≤ b" in the nonnegative cone): −a·u − s_c ≤ −rhs; −s_c ≤ 0; u ≤ hi;
        // −u ≤ −lo. Built column by column.
        let rows = 2 * m + 2 * nu;
        let mut cols: Vec<Vec<(usize, f64)>> = vec![Vec::new(); nx];
        for (c, con) in self.constraints.iter().enumerate() {
            for (i, a) in &con.terms[..con.count] {
                for axis in 0..3 {
                    if a[axis] != 0.0 {
                        cols[3 * i + axis].push((c, -a[axis]));
                    }
                }
            }
            cols[nu + c].push((c, -1.0));
            cols[nu + c].push((m + c, -1.0));
        }
        for k in 0..nu {
            cols[k].push((2 * m + k, 1.0));
            cols[k].push((2 * m + nu + k, -1.0));
        }
        // A ball as a second-order cone: (r_i, u_i − c_i) = b − A x with rows [0; −I].
        if balls.is_some() {
            for (k, col) in cols.iter_mut().enumerate().take(nu) {
                let (i, axis) = (k / 3, k % 3);
                col.push((rows + 4 * i + 1 + axis, -1.0));
            }
        }
        let (mut colptr, mut rowval, mut nzval) = (vec![0], Vec::new(), Vec::new());
        for col in &mut cols {
            // Several entries of one constraint on one column (a pair with i = j cannot occur).
            col.sort_by_key(|e| e.0);
            for &(r, v) in col.iter() {
                rowval.push(r);
                nzval.push(v);
            }
            colptr.push(rowval.len());
        }
        let cone_rows = if balls.is_some() { 4 * n } else { 0 };
        let A = CscMatrix::new(rows + cone_rows, nx, colptr, rowval, nzval);
        let mut b: Vec<f64> = self.constraints.iter().map(|c| -c.rhs - TIGHTENING).collect();
        b.extend(std::iter::repeat_n(0.0, m));
        b.extend(bounds.iter().flat_map(|(_, hi)| hi.iter().copied()));
        b.extend(bounds.iter().flat_map(|(lo, _)| lo.iter().map(|v| -v)));
        let mut cones = vec![NonnegativeConeT(rows)];
        for &(c, r) in balls.unwrap_or(&[]) {
            b.push(r);
            b.extend(c.iter().map(|v| -v));
            cones.push(SecondOrderConeT(4));
        }
        let settings = DefaultSettings { verbose: false, ..DefaultSettings::default() };
        let mut solver = DefaultSolver::new(&P, &q, &A, &b, &cones, settings).ok()?;
        solver.solve();
        if !matches!(solver.solution.status, SolverStatus::Solved | SolverStatus::AlmostSolved) {
            return None;
        }
        let x = &solver.solution.x;
        if !x.iter().all(|v| v.is_finite()) {
            return None;
        }
        let u: Vec<Vector3<f64>> =
            (0..n).map(|i| Vector3::from_fn(|a, _| x[3 * i + a].clamp(bounds[i].0[a], bounds[i].1[a]))).collect();
        let violation = self.constraints.iter().map(|c| c.rhs - c.value(&u)).fold(0.0, f64::max);
        Some((u, violation))
    }
}
