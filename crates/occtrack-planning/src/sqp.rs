//! The paper's planner (III-C, SPEC 6): trust-region SQP on the box-constrained horizon cost.
//!
//! Each iteration builds the quadratic model m(s) = J + ∇Jᵀs + ½ sᵀBs, with B a damped BFGS
//! approximation of the Hessian (Powell's damping keeps it positive definite; Nocedal & Wright,
//! *Numerical Optimization*, 2nd ed., §18.3, DOI 10.1007/978-0-387-40065-5), minimises it over
//! the box intersected with the ∞-norm trust region (itself a box, so the subproblem is the box
//! QP of [`crate::boxqp`]), and accepts the step when the actual decrease is at least
//! `accept_ratio` times the predicted one. The trust radius grows after very good steps that
//! reach it and shrinks after poor ones; the final radius of one MPC step is the first radius
//! of the next. It stops when the projected gradient or the predicted decrease is negligible
//! relative to |J|, after a negligible accepted step, or at the iteration or time limit.
//!
//! MPC: the plan is warm-started from the previous solution shifted by one step (its last step
//! repeated), and the first control is executed. Only steps that lower the cost are accepted,
//! so the returned plan never costs more than its warm start. Optional slope continuation
//! (SPEC 4) re-solves with a steeper sigmoid while the plan's smooth availabilities disagree
//! with exact visibility, and keeps whichever plan is cheapest under the original slope.

use std::time::{Duration, Instant};

use nalgebra::{DMatrix, DVector, Vector3};
use occtrack_core::Scenario;
use occtrack_core::estimation::Belief;
use occtrack_core::geometry::OcclusionMode;
use occtrack_core::settings::PlannerSettings;

use crate::boxqp::BoxQp;
use crate::cost::HorizonCost;
use crate::planner::{ExitStatus, Plan, PlanReport, PlanRequest, Planner, sanitize};

/// One SQP iteration, recorded when [`TrustRegionSqp::record_iterations`] is on.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IterationRecord {
    /// Cost at the start of the iteration.
    pub cost: f64,
    /// ∞-norm of the projected gradient.
    pub projected_gradient: f64,
    /// Decrease predicted by the quadratic model.
    pub predicted: f64,
    /// Actual decrease.
    pub actual: f64,
    /// Trust radius used.
    pub radius: f64,
    /// ‖s‖∞.
    pub step: f64,
    /// Whether the step was accepted.
    pub accepted: bool,
}

/// Result of one SQP solve from a given start.
#[derive(Debug, Clone, PartialEq)]
pub struct SqpSolution {
    /// The decision vector (controls over the horizon, step-major, 3 components each).
    pub z: Vec<f64>,
    /// Its cost.
    pub cost: f64,
    /// Cost of the start.
    pub initial_cost: f64,
    /// Exit status.
    pub status: ExitStatus,
    /// Iterations over all continuation rounds.
    pub iterations: usize,
}

/// The trust-region SQP solver for min f(z) over a box, independent of what f is.
///
/// `f` is given as a closure returning the value and writing the gradient. The solver keeps
/// its workspace (sized for one dimension) and the trust radius between calls.
#[derive(Debug, Clone)]
pub struct TrustRegionSqp {
    settings: PlannerSettings,
    qp: BoxQp,
    hess: DMatrix<f64>,
    g: Vec<f64>,
    g_trial: Vec<f64>,
    z_trial: Vec<f64>,
    s: DVector<f64>,
    y: DVector<f64>,
    bs: DVector<f64>,
    r: DVector<f64>,
    q: DVector<f64>,
    lo: DVector<f64>,
    hi: DVector<f64>,
    /// Trust radius carried from one call to the next.
    radius: f64,
    /// Record every iteration into [`Self::iterations_log`] (for diagnostics).
    pub record_iterations: bool,
    /// Iterations of the last call, when recording.
    pub iterations_log: Vec<IterationRecord>,
}

impl TrustRegionSqp {
    /// A solver for problems of dimension `dim` with the tolerances and limits of `settings`.
    pub fn new(settings: &PlannerSettings, dim: usize) -> Self {
        Self {
            settings: settings.clone(),
            qp: BoxQp::new(dim),
            hess: DMatrix::identity(dim, dim),
            g: vec![0.0; dim],
            g_trial: vec![0.0; dim],
            z_trial: vec![0.0; dim],
            s: DVector::zeros(dim),
            y: DVector::zeros(dim),
            bs: DVector::zeros(dim),
            r: DVector::zeros(dim),
            q: DVector::zeros(dim),
            lo: DVector::zeros(dim),
            hi: DVector::zeros(dim),
            radius: settings.trust_radius,
            record_iterations: false,
            iterations_log: Vec::new(),
        }
    }

    /// Forgets the trust radius carried between calls.
    pub fn reset(&mut self) {
        self.radius = self.settings.trust_radius;
    }

    /// Minimises `f` over [lo, hi] from `z` (which must be inside), updating `z`. `f` returns
    /// f(z) and writes ∇f(z). Returns (status, iterations, f at the final z, f at the start).
    /// Only decreasing steps are accepted, so the final value never exceeds the start.
    pub fn minimize(
        &mut self,
        f: &mut dyn FnMut(&[f64], &mut [f64]) -> f64,
        z: &mut [f64],
        lo: &[f64],
        hi: &[f64],
        deadline: Option<Instant>,
    ) -> (ExitStatus, usize, f64, f64) {
        self.iterations_log.clear();
        let f0 = f(z, &mut self.g);
        let (status, it, fz) = self.run(f, z, f0, lo, hi, deadline);
        (status, it, fz, f0)
    }

    fn run(
        &mut self,
        f: &mut dyn FnMut(&[f64], &mut [f64]) -> f64,
        z: &mut [f64],
        mut fz: f64,
        lo_box: &[f64],
        hi_box: &[f64],
        deadline: Option<Instant>,
    ) -> (ExitStatus, usize, f64) {
        let dim = z.len();
        let st = self.settings.clone();
        // A fresh Hessian approximation every call: one carried over from the previous MPC
        // step can be badly scaled for the new problem, and then its tiny steps look like
        // convergence (measured: it lost the target in 3 of 8 figure-eight episodes).
        self.hess.fill_with_identity();
        self.hess *= 2.0 * st.gamma.max(1e-6);
        let mut scaled = false;
        let max_width = (0..dim).map(|i| hi_box[i] - lo_box[i]).fold(0.0, f64::max);
        let mut radius = self.radius.clamp(st.min_trust_radius, st.trust_radius);
        for it in 0..st.max_iterations {
            // First-order stationarity on the box: the gradient without the components that
            // push against an active bound.
            let pg = (0..dim)
                .map(|i| {
                    let gi = self.g[i];
                    if (z[i] <= lo_box[i] && gi > 0.0) || (z[i] >= hi_box[i] && gi < 0.0) { 0.0 } else { gi.abs() }
                })
                .fold(0.0, f64::max);
            let scale = fz.abs().max(1.0);
            if pg <= st.gradient_tolerance * scale {
                self.radius = radius;
                return (ExitStatus::Converged, it, fz);
            }
            if deadline.is_some_and(|d| Instant::now() >= d) {
                self.radius = radius;
                return (ExitStatus::TimeLimit, it, fz);
            }
            for i in 0..dim {
                self.q[i] = self.g[i];
                self.lo[i] = (lo_box[i] - z[i]).max(-radius);
                self.hi[i] = (hi_box[i] - z[i]).min(radius);
            }
            self.s.fill(0.0);
            self.qp.solve(&self.hess, &self.q, &self.lo, &self.hi, &mut self.s);
            self.bs.gemv(1.0, &self.hess, &self.s, 0.0);
            let predicted = -(self.q.dot(&self.s) + 0.5 * self.s.dot(&self.bs));
            if predicted <= st.decrease_tolerance * scale {
                self.radius = radius;
                return (ExitStatus::Converged, it, fz);
            }
            for i in 0..dim {
                self.z_trial[i] = (z[i] + self.s[i]).clamp(lo_box[i], hi_box[i]);
            }
            let f_trial = f(&self.z_trial, &mut self.g_trial);
            let rho = if f_trial.is_finite() { (fz - f_trial) / predicted } else { f64::NEG_INFINITY };
            // Curvature pair from the trial point (also after a rejection: it is still
            // information about the Hessian along s).
            if f_trial.is_finite() {
                for i in 0..dim {
                    self.y[i] = self.g_trial[i] - self.g[i];
                }
                if !scaled {
                    let sy = self.s.dot(&self.y);
                    if sy > 0.0 {
                        self.hess.fill_with_identity();
                        self.hess *= self.y.norm_squared() / sy;
                        self.bs.gemv(1.0, &self.hess, &self.s, 0.0);
                        scaled = true;
                    }
                }
                damped_bfgs_update(&mut self.hess, &self.s, &self.y, &self.bs, &mut self.r);
            }
            let step_norm = self.s.amax();
            let accepted = rho > st.accept_ratio && f_trial < fz;
            if self.record_iterations {
                self.iterations_log.push(IterationRecord {
                    cost: fz,
                    projected_gradient: pg,
                    predicted,
                    actual: fz - f_trial,
                    radius,
                    step: step_norm,
                    accepted,
                });
            }
            if accepted {
                z.copy_from_slice(&self.z_trial);
                fz = f_trial;
                std::mem::swap(&mut self.g, &mut self.g_trial);
                if step_norm <= st.step_tolerance {
                    self.radius = radius;
                    return (ExitStatus::Converged, it + 1, fz);
                }
                if rho > 0.75 && step_norm >= 0.99 * radius {
                    radius = (2.0 * radius).min(max_width);
                }
            } else {
                radius = 0.25 * step_norm.min(radius);
                if radius < st.min_trust_radius {
                    self.radius = st.trust_radius;
                    return (ExitStatus::Stalled, it + 1, fz);
                }
            }
        }
        self.radius = radius;
        (ExitStatus::IterationLimit, st.max_iterations, fz)
    }
}

/// Trust-region SQP planner with occlusion-aware (or, for the baseline, occlusion-blind)
/// smooth availability.
#[derive(Debug, Clone)]
pub struct SqpPlanner {
    name: &'static str,
    cost: HorizonCost,
    settings: PlannerSettings,
    u_max: f64,
    previous: Option<Vec<f64>>,
    /// The solver (public for diagnostics: iteration records).
    pub solver: TrustRegionSqp,
    lo: Vec<f64>,
    hi: Vec<f64>,
}

impl SqpPlanner {
    /// The paper's planner (`occlusion = Occluding`, name `ours`) or the baseline without
    /// occlusion reasoning (`IgnoreOcclusions`, name `no-occlusion`), for `n` quadrotors with
    /// the horizon and solver settings of `scenario.planner`.
    pub fn new(scenario: &Scenario, n: usize, occlusion: OcclusionMode) -> Self {
        let h = scenario.planner.horizon;
        let cost = HorizonCost::new(scenario, n, h, occlusion);
        let dim = cost.dim();
        let u = scenario.quadrotor.u_max;
        Self {
            name: match occlusion {
                OcclusionMode::Occluding => "ours",
                OcclusionMode::IgnoreOcclusions => "no-occlusion",
            },
            cost,
            settings: scenario.planner.clone(),
            u_max: u,
            previous: None,
            solver: TrustRegionSqp::new(&scenario.planner, dim),
            lo: vec![-u; dim],
            hi: vec![u; dim],
        }
    }

    /// The horizon cost (for inspection and tests).
    pub fn cost_mut(&mut self) -> &mut HorizonCost {
        &mut self.cost
    }

    /// The warm start for the next step: the previous solution shifted by one step with its
    /// last step repeated, or zeros.
    pub fn warm_start(&self) -> Vec<f64> {
        match &self.previous {
            Some(p) => shift_one_step(p, 3 * self.cost.quadrotors()),
            None => vec![0.0; self.cost.dim()],
        }
    }

    /// Minimises the horizon cost for `belief` from `z0` (projected onto the box).
    pub fn solve(&mut self, belief: &Belief, z0: &[f64], deadline: Option<Instant>) -> SqpSolution {
        let u = self.u_max;
        let mut z: Vec<f64> = z0.iter().map(|v| if v.is_finite() { v.clamp(-u, u) } else { 0.0 }).collect();
        let base_slope = self.cost.slope();
        let cost = &mut self.cost;
        let (mut status, mut iterations, f, f0) = self.solver.minimize(
            &mut |z, g| cost.evaluate_with_gradient(belief, z, g),
            &mut z,
            &self.lo,
            &self.hi,
            deadline,
        );
        let mut best = (z.clone(), f);
        let s = &self.settings;
        let (rounds, factor, tol) = (s.continuation_rounds, s.continuation_factor, s.continuation_tolerance);
        let mut slope = base_slope;
        for _ in 0..rounds {
            if status == ExitStatus::TimeLimit {
                break;
            }
            // Agreement of δ with exact visibility is judged at the slope just used.
            self.cost.set_slope(slope);
            self.cost.evaluate(belief, &z);
            if self.cost.max_availability_gap() <= tol {
                break;
            }
            slope *= factor;
            self.cost.set_slope(slope);
            let cost = &mut self.cost;
            let (st, it, _, _) = self.solver.minimize(
                &mut |z, g| cost.evaluate_with_gradient(belief, z, g),
                &mut z,
                &self.lo,
                &self.hi,
                deadline,
            );
            status = st;
            iterations += it;
            self.cost.set_slope(base_slope);
            let f = self.cost.evaluate(belief, &z);
            if f < best.1 {
                best = (z.clone(), f);
            }
        }
        self.cost.set_slope(base_slope);
        SqpSolution { z: best.0, cost: best.1, initial_cost: f0, status, iterations }
    }
}

/// The plan `p` (blocks of `block` values per time step) shifted one step earlier, its last
/// step repeated.
pub fn shift_one_step(p: &[f64], block: usize) -> Vec<f64> {
    let dim = p.len();
    let block = block.min(dim);
    let mut z = Vec::with_capacity(dim);
    z.extend_from_slice(&p[block..]);
    z.extend_from_slice(&p[dim - block..]);
    z
}

/// Damped BFGS update of B with step s, gradient change y and bs = B s (Powell's damping:
/// y is blended towards B s so that sᵀr ≥ 0.2 sᵀBs, which keeps B positive definite).
fn damped_bfgs_update(
    b: &mut DMatrix<f64>,
    s: &DVector<f64>,
    y: &DVector<f64>,
    bs: &DVector<f64>,
    r: &mut DVector<f64>,
) {
    let sbs = s.dot(bs);
    if sbs <= 0.0 || !sbs.is_finite() {
        return;
    }
    let sy = s.dot(y);
    let theta = if sy >= 0.2 * sbs { 1.0 } else { 0.8 * sbs / (sbs - sy) };
    // r = θ y + (1 − θ) B s.
    r.copy_from(y);
    r.axpy(1.0 - theta, bs, theta);
    let sr = s.dot(r);
    if sr <= 0.0 || !sr.is_finite() {
        return;
    }
    b.ger(-1.0 / sbs, bs, bs, 1.0);
    b.ger(1.0 / sr, r, r, 1.0);
}

impl Planner for SqpPlanner {
    fn name(&self) -> &'static str {
        self.name
    }

    fn plan(&mut self, request: &PlanRequest<'_>) -> Plan {
        let start = Instant::now();
        let evals0 = self.cost.evaluations();
        let deadline = (self.settings.time_limit_ms > 0.0)
            .then(|| start + Duration::from_secs_f64(self.settings.time_limit_ms / 1000.0));
        let z0 = self.warm_start();
        let sol = self.solve(request.belief, &z0, deadline);
        let n = self.cost.quadrotors();
        let mut sequence: Vec<Vector3<f64>> = sol.z.chunks_exact(3).map(|c| Vector3::new(c[0], c[1], c[2])).collect();
        let finite = sanitize(&mut sequence, self.u_max);
        self.previous = finite.then(|| sol.z.clone());
        Plan {
            sequence,
            quadrotors: n,
            report: PlanReport {
                status: if finite { sol.status } else { ExitStatus::Fallback },
                iterations: sol.iterations,
                evaluations: self.cost.evaluations() - evals0,
                cost: sol.cost,
                initial_cost: sol.initial_cost,
                wall_time: start.elapsed(),
            },
        }
    }

    fn reset(&mut self) {
        self.previous = None;
        self.solver.reset();
    }
}
