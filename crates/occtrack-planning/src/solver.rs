//! The trust-region SQP solver for box-constrained problems ([`TrustRegionSqp`]), independent of
//! what it minimises: the planners ([`crate::sqp::SqpPlanner`], [`crate::level_based`]) give it
//! their objective. Its own exit status ([`SolverExit`]) says how a solve ended; a planner
//! turns it into its [`ExitStatus`].
//!
//! **Solver.** Each iteration builds the quadratic model m(s) = f + ∇fᵀs + ½ sᵀBs, with B a
//! damped BFGS approximation of the Hessian (Powell's damping keeps it positive definite;
//! Nocedal & Wright, *Numerical Optimization*, 2nd ed., §18.3, DOI 10.1007/978-0-387-40065-5),
//! minimises it over the box intersected with the ∞-norm trust region (itself a box, so the
//! subproblem is the box QP of [`crate::boxqp`]), and accepts the step when the actual decrease
//! is at least `accept_ratio` times the predicted one. The trust radius grows after very good
//! steps that reach it and shrinks after poor ones.
//!
//! **Stopping** ([`SqpSettings`]), in the units of the problem. Converged when
//! * the model's minimiser over the box lies within `step_tolerance` of z (in the units of
//!   z, m/s for controls) while the trust region does not bind — z is stationary to the accuracy
//!   that matters (default 10⁻³ m/s, 1% of the motion noise σ_v);
//! * or the trust radius has shrunk below `step_tolerance` after rejected steps: no step that
//!   matters lowers f (at a kink of the piecewise-smooth cost the gradient need not vanish);
//! * or the projected gradient, or the model's predicted decrease, is below its tolerance
//!   relative to max(1, |f|);
//! * or (`progress_tolerance`, off unless set) the model's minimiser lies inside the trust
//!   region and the decrease it predicts is below that fraction of the decrease the call has
//!   already made: what is left is small against what was gained.
//!
//! Otherwise it stops at the iteration or time limit, or as stalled when the radius falls below
//! `min_trust_radius` (only reachable with `step_tolerance` below it). Each call starts at the
//! full trust radius.
//!
//! Why these tests (measured with the `sqp_trace` example): the cost is only piecewise smooth
//! (the signed distance changes its realising feature, a pair crosses the pruning threshold), so
//! near a solution the model's predictions fail, steps are rejected and the radius shrinks
//! towards zero. Relative tolerances on |J| alone then never fire: |J|'s largest part is the
//! trace at the current step, which no control changes. The step and radius tests end such a
//! solve where no step that matters is left, and each call starts at the full radius because a
//! radius collapsed at one MPC step would cost the next its first iterations doubling it back.
//!
//! **Failures are statuses.** A cost evaluation that fails at the start ends the solve with
//! [`SolverExit::EvaluationFailed`]; one that fails at a trial point rejects the step (the
//! radius shrinks) and is counted; a box QP whose Hessian model is not positive definite resets
//! the model to a scaled identity and is counted.

use std::time::{Duration, Instant};

use nalgebra::DVector;
use occtrack_core::settings::PlannerSettings;

use crate::boxqp::{BoxQp, BoxQpStatus};
use crate::cost::CostError;
use crate::hessian::{HessianForm, LowRank, QpHessian, QuasiNewton, Structured};
use crate::planner::ExitStatus;

/// How one solve of [`TrustRegionSqp`] ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum SolverExit {
    /// A first-order, step or decrease tolerance was met.
    Converged,
    /// The iteration limit was reached.
    IterationLimit,
    /// The wall-time limit was reached.
    TimeLimit,
    /// The trust region shrank below its minimum without meeting the tolerances.
    Stalled,
    /// The objective could not be evaluated at the start.
    EvaluationFailed,
}

impl From<SolverExit> for ExitStatus {
    fn from(e: SolverExit) -> Self {
        match e {
            SolverExit::Converged => ExitStatus::Converged,
            SolverExit::IterationLimit => ExitStatus::IterationLimit,
            SolverExit::TimeLimit => ExitStatus::TimeLimit,
            SolverExit::Stalled => ExitStatus::Stalled,
            SolverExit::EvaluationFailed => ExitStatus::EvaluationFailed,
        }
    }
}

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

/// Settings of the trust-region SQP solver, independent of what it minimises. Every field has
/// a documented default ([`SqpSettings::default`] equals the `[planner]` defaults).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SqpSettings {
    /// Most iterations per call.
    pub max_iterations: usize,
    /// Stationarity: projected gradient ∞-norm ≤ this × max(1, |f|).
    pub gradient_tolerance: f64,
    /// The model predicts a decrease ≤ this × max(1, |f|).
    pub decrease_tolerance: f64,
    /// Relative progress: the model's minimiser lies inside the trust region and it predicts a
    /// decrease ≤ this × the decrease this call has already made (0: off). Scale-free where
    /// `decrease_tolerance` is not: |f| is mostly the trace at the current step, which no
    /// control changes.
    pub progress_tolerance: f64,
    /// The model's minimiser is within this of z (∞-norm, units of z), or an accepted step is
    /// shorter than this.
    pub step_tolerance: f64,
    /// Largest (and initial) trust radius, ∞-norm.
    pub trust_radius: f64,
    /// The solve stops as stalled when the radius falls below this.
    pub min_trust_radius: f64,
    /// A step is accepted when actual / predicted decrease exceeds this.
    pub accept_ratio: f64,
    /// Diagonal of the first Hessian model (before the first curvature pair rescales it).
    pub initial_hessian: f64,
    /// Dense or compact quasi-Newton model ([`HessianForm::Auto`]: by problem size).
    pub hessian: HessianForm,
    /// How the first curvature pair rescales the initial model.
    pub scaling: HessianScaling,
}

/// How the first curvature pair (s, y) of a solve rescales the initial model B₀ = σI.
///
/// Both are the classical scalings of a quasi-Newton start (Nocedal & Wright, §6.1, and
/// Barzilai & Borwein, IMA J. Numer. Anal. 8, 1988): yᵀy/sᵀy is the largest curvature the pair
/// is consistent with (the Rayleigh quotient of the averaged Hessian's square), sᵀy/sᵀs the
/// averaged Hessian's Rayleigh quotient along s, never larger (Cauchy–Schwarz).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum HessianScaling {
    /// σ = yᵀy / sᵀy (the paper's planner, `hausman2016`).
    #[default]
    GradientChange,
    /// σ = sᵀy / sᵀs (`robust`): on the robust cost the first pair comes from a long, rejected
    /// step across strongly curved terms, and yᵀy/sᵀy made the model too stiff in every other
    /// direction: later steps reached about ⅔ of their predicted decrease's length and the
    /// solve crawled (measured with the `sqp_quality` example, robust at n = 3 over 400 steps:
    /// 83.0 % of the steps converged within 30 iterations with yᵀy/sᵀy, 91.5 % with sᵀy/sᵀs).
    Rayleigh,
}

impl SqpSettings {
    /// The solver settings of a scenario's `[planner]` section; `initial_hessian` is the
    /// caller's (the planner passes the effort term's exact curvature).
    pub fn from_planner(p: &PlannerSettings, initial_hessian: f64) -> Self {
        Self {
            max_iterations: p.max_iterations,
            gradient_tolerance: p.gradient_tolerance,
            decrease_tolerance: p.decrease_tolerance,
            progress_tolerance: 0.0,
            step_tolerance: p.step_tolerance,
            trust_radius: p.trust_radius,
            min_trust_radius: p.min_trust_radius,
            accept_ratio: p.accept_ratio,
            initial_hessian,
            hessian: HessianForm::Auto,
            scaling: HessianScaling::GradientChange,
        }
    }
}

impl Default for SqpSettings {
    fn default() -> Self {
        Self::from_planner(&PlannerSettings::default(), 2.0)
    }
}

/// How one solve went.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SolverStatus {
    /// Why it stopped.
    pub exit: SolverExit,
    /// Iterations taken.
    pub iterations: usize,
    /// Objective evaluations (each with a gradient).
    pub evaluations: usize,
    /// f at the returned point.
    pub cost: f64,
    /// f at the start.
    pub initial_cost: f64,
    /// ∞-norm of the projected gradient at the returned point (as last computed).
    pub projected_gradient: f64,
    /// Trial evaluations that failed (treated as rejected steps).
    pub failed_evaluations: usize,
    /// Box-QP solves whose Hessian model was not positive definite (the model was reset).
    pub qp_failures: usize,
}

impl SolverStatus {
    fn new(initial_cost: f64) -> Self {
        Self {
            exit: SolverExit::IterationLimit,
            iterations: 0,
            evaluations: 1,
            cost: initial_cost,
            initial_cost,
            projected_gradient: f64::NAN,
            failed_evaluations: 0,
            qp_failures: 0,
        }
    }
}

/// An objective: writes ∇f(z) into the second argument and returns f(z), or fails.
pub type Objective<'a> = dyn FnMut(&[f64], &mut [f64]) -> Result<f64, CostError> + 'a;

/// An objective that knows part of its Hessian exactly (see
/// [`TrustRegionSqp::minimize_structured`]).
pub trait StructuredObjective {
    /// Writes ∇f(z) into `grad` and returns f(z), or fails.
    ///
    /// # Errors
    /// When f cannot be evaluated at z.
    fn evaluate(&mut self, z: &[f64], grad: &mut [f64]) -> Result<f64, CostError>;
    /// Appends to `known` the columns of V with K(z) = V Vᵀ the exactly known, positive
    /// semidefinite part of ∇²f(z). Called after [`Self::evaluate`] at the same z.
    fn known_curvature(&mut self, z: &[f64], known: &mut LowRank);
}

/// A plain objective: nothing known about its Hessian.
struct Plain<'f, 'a>(&'f mut Objective<'a>);

impl StructuredObjective for Plain<'_, '_> {
    fn evaluate(&mut self, z: &[f64], grad: &mut [f64]) -> Result<f64, CostError> {
        (self.0)(z, grad)
    }
    fn known_curvature(&mut self, _: &[f64], _: &mut LowRank) {}
}

/// Preallocated vectors and matrices of one problem dimension, reused by every call.
#[derive(Debug, Clone)]
struct Workspace {
    qp: BoxQp,
    hess: QuasiNewton,
    /// K at the current iterate and at the trial point.
    known: LowRank,
    known_trial: LowRank,
    /// A s (the learned part alone), for its update.
    as_: DVector<f64>,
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
}

impl Workspace {
    fn new(dim: usize, form: HessianForm) -> Self {
        Self {
            qp: BoxQp::new(dim),
            hess: QuasiNewton::new(dim, form, 1.0),
            known: LowRank::new(dim),
            known_trial: LowRank::new(dim),
            as_: DVector::zeros(dim),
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
        }
    }
}

/// The trust-region SQP solver for min f(z) over a box, independent of what f is.
///
/// It keeps its workspace (sized for one dimension) between calls.
#[derive(Debug, Clone)]
pub struct TrustRegionSqp {
    /// Its settings (the robust planner sets its own iteration limit and scaling).
    pub(crate) settings: SqpSettings,
    ws: Workspace,
    /// Trust radius at the end of the last call (for diagnostics).
    radius: f64,
    /// Record every iteration into [`Self::iterations_log`] (for diagnostics).
    pub record_iterations: bool,
    /// Iterations of the last call, when recording.
    pub iterations_log: Vec<IterationRecord>,
}

impl TrustRegionSqp {
    /// A solver for problems of dimension `dim`.
    pub fn new(settings: SqpSettings, dim: usize) -> Self {
        Self {
            settings,
            ws: Workspace::new(dim, settings.hessian),
            radius: settings.trust_radius,
            record_iterations: false,
            iterations_log: Vec::new(),
        }
    }

    /// The settings in use.
    pub fn settings(&self) -> &SqpSettings {
        &self.settings
    }

    /// Changes the iteration limit (e.g. for a study of what the limit costs).
    pub fn set_max_iterations(&mut self, max_iterations: usize) {
        self.settings.max_iterations = max_iterations.max(1);
    }

    /// Changes the relative-progress test (0: off), e.g. for a reference solve that must run
    /// to a tight optimum.
    pub fn set_progress_tolerance(&mut self, tolerance: f64) {
        self.settings.progress_tolerance = tolerance.max(0.0);
    }

    /// Trust radius at the end of the last call.
    pub fn last_radius(&self) -> f64 {
        self.radius
    }

    /// Forgets the state of the last call.
    pub fn reset(&mut self) {
        self.radius = self.settings.trust_radius;
    }

    fn reset_hessian(&mut self) {
        self.ws.hess.reset(self.settings.initial_hessian.max(1e-12));
    }

    /// Whether the quasi-Newton model is in compact form (see [`crate::hessian`]).
    pub fn compact_hessian(&self) -> bool {
        self.ws.hess.is_compact()
    }

    /// Minimises `f` over [lo, hi] from `z` (projected onto the box first), updating `z`. Only
    /// decreasing steps are accepted, so the final value never exceeds the start.
    pub fn minimize(
        &mut self,
        f: &mut Objective<'_>,
        z: &mut [f64],
        lo: &[f64],
        hi: &[f64],
        deadline: Option<Instant>,
    ) -> SolverStatus {
        self.minimize_structured(&mut Plain(f), z, lo, hi, deadline)
    }

    /// [`Self::minimize`] with a structured model B = A + K(z) (MODEL.md §13.4): `f` gives
    /// the exactly known, positive semidefinite part K of its Hessian at each iterate, and the
    /// quasi-Newton model A learns only the rest, from the pairs (s, y − K(z + s) s) (the
    /// structured secant condition of Dennis, Martínez and Tapia, "Convergence theory for the
    /// structured BFGS secant method", J. Optim. Theory Appl. 61, 1989,
    /// DOI 10.1007/BF00962797). With K = 0 it is [`Self::minimize`], in the same arithmetic.
    ///
    /// Only the dense model uses K; the compact one (from [`crate::hessian::COMPACT_FROM`]
    /// variables) ignores it: its Woodbury system grows by one row per column of V, one per
    /// active pair and step, and at n = 50 (rank ≈ 190 of 300) a closed-loop step took 10 times
    /// as long.
    pub fn minimize_structured(
        &mut self,
        f: &mut dyn StructuredObjective,
        z: &mut [f64],
        lo: &[f64],
        hi: &[f64],
        deadline: Option<Instant>,
    ) -> SolverStatus {
        let dim = z.len();
        assert!(lo.len() == dim && hi.len() == dim && self.ws.g.len() == dim, "problem dimension");
        self.iterations_log.clear();
        for i in 0..dim {
            z[i] = if z[i].is_finite() { z[i].clamp(lo[i], hi[i]) } else { 0.0f64.clamp(lo[i], hi[i]) };
        }
        let f0 = match f.evaluate(z, &mut self.ws.g) {
            Ok(v) => v,
            Err(_) => {
                let mut st = SolverStatus::new(f64::NAN);
                st.exit = SolverExit::EvaluationFailed;
                return st;
            }
        };
        let mut status = SolverStatus::new(f0);
        self.ws.known.clear();
        if !self.ws.hess.is_compact() {
            f.known_curvature(z, &mut self.ws.known);
        }
        self.run(f, z, lo, hi, deadline, &mut status);
        status
    }

    fn run(
        &mut self,
        f: &mut dyn StructuredObjective,
        z: &mut [f64],
        lo_box: &[f64],
        hi_box: &[f64],
        deadline: Option<Instant>,
        status: &mut SolverStatus,
    ) {
        let dim = z.len();
        let st = self.settings;
        // A fresh Hessian model every call: one carried over from the previous MPC step can be
        // badly scaled for the new problem, and then its tiny steps look like convergence
        // (measured: it lost the target in 3 of 8 figure-eight episodes).
        self.reset_hessian();
        let mut scaled = false;
        let max_width = (0..dim).map(|i| hi_box[i] - lo_box[i]).fold(0.0, f64::max);
        let mut radius = st.trust_radius;
        let mut fz = status.cost;
        let finish = |this: &mut Self, status: &mut SolverStatus, exit, it, fz, radius| {
            this.radius = radius;
            status.exit = exit;
            status.iterations = it;
            status.cost = fz;
        };
        for it in 0..st.max_iterations {
            let ws = &mut self.ws;
            // First-order stationarity on the box: the gradient without the components that
            // push against an active bound.
            let pg = (0..dim)
                .map(|i| {
                    let gi = ws.g[i];
                    if (z[i] <= lo_box[i] && gi > 0.0) || (z[i] >= hi_box[i] && gi < 0.0) { 0.0 } else { gi.abs() }
                })
                .fold(0.0, f64::max);
            status.projected_gradient = pg;
            let scale = fz.abs().max(1.0);
            if pg <= st.gradient_tolerance * scale {
                return finish(self, status, SolverExit::Converged, it, fz, radius);
            }
            if deadline.is_some_and(|d| Instant::now() >= d) {
                return finish(self, status, SolverExit::TimeLimit, it, fz, radius);
            }
            for i in 0..dim {
                ws.q[i] = ws.g[i];
                ws.lo[i] = (lo_box[i] - z[i]).max(-radius);
                ws.hi[i] = (hi_box[i] - z[i]).min(radius);
            }
            ws.s.fill(0.0);
            let model = Structured { learned: &ws.hess, known: &ws.known };
            let (qp_status, _) = ws.qp.solve(&model, &ws.q, &ws.lo, &ws.hi, &mut ws.s);
            if qp_status == BoxQpStatus::NotPositiveDefinite {
                // Damped BFGS keeps B positive definite in exact arithmetic; if round-off broke
                // that, restart the model.
                status.qp_failures += 1;
                self.reset_hessian();
                scaled = false;
                continue;
            }
            let ws = &mut self.ws;
            Structured { learned: &ws.hess, known: &ws.known }.mul(&ws.s, &mut ws.bs);
            let predicted = -(ws.q.dot(&ws.s) + 0.5 * ws.s.dot(&ws.bs));
            let step_norm = ws.s.amax();
            let interior = step_norm < 0.99 * radius;
            let made = status.initial_cost - fz;
            if predicted <= st.decrease_tolerance * scale
                || (step_norm <= st.step_tolerance && interior)
                || (interior && made > 0.0 && predicted <= st.progress_tolerance * made)
            {
                return finish(self, status, SolverExit::Converged, it, fz, radius);
            }
            for i in 0..dim {
                ws.z_trial[i] = (z[i] + ws.s[i]).clamp(lo_box[i], hi_box[i]);
            }
            status.evaluations += 1;
            let trial = f.evaluate(&ws.z_trial, &mut ws.g_trial);
            if trial.is_err() {
                status.failed_evaluations += 1;
            }
            let f_trial = trial.unwrap_or(f64::NAN);
            let rho = if f_trial.is_finite() { (fz - f_trial) / predicted } else { f64::NEG_INFINITY };
            // Curvature pair from the trial point (also after a rejection: it is still
            // information about the Hessian along s).
            if f_trial.is_finite() {
                for i in 0..dim {
                    ws.y[i] = ws.g_trial[i] - ws.g[i];
                }
                ws.known_trial.clear();
                if !ws.hess.is_compact() {
                    f.known_curvature(&ws.z_trial, &mut ws.known_trial);
                }
                let structured = ws.known_trial.rank() > 0 || ws.known.rank() > 0;
                if structured {
                    // y − K(z + s) s: the gradient change the learned part must explain.
                    ws.s.neg_mut();
                    ws.known_trial.mul_add(ws.s.as_slice(), ws.y.as_mut_slice());
                    ws.s.neg_mut();
                }
                if !scaled {
                    let sy = ws.s.dot(&ws.y);
                    if sy > 0.0 {
                        let sc = match st.scaling {
                            HessianScaling::GradientChange => ws.y.norm_squared() / sy,
                            HessianScaling::Rayleigh => sy / ws.s.norm_squared(),
                        };
                        ws.hess.reset(sc);
                        ws.hess.mul(&ws.s, &mut ws.bs);
                        scaled = true;
                    }
                }
                if structured {
                    ws.hess.mul(&ws.s, &mut ws.as_);
                    ws.hess.damped_update(&ws.s, &ws.y, &ws.as_, &mut ws.r);
                } else {
                    ws.hess.damped_update(&ws.s, &ws.y, &ws.bs, &mut ws.r);
                }
            }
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
            let ws = &mut self.ws;
            if accepted {
                z.copy_from_slice(&ws.z_trial);
                fz = f_trial;
                std::mem::swap(&mut ws.g, &mut ws.g_trial);
                std::mem::swap(&mut ws.known, &mut ws.known_trial);
                if step_norm <= st.step_tolerance {
                    return finish(self, status, SolverExit::Converged, it + 1, fz, radius);
                }
                if rho > 0.75 && step_norm >= 0.99 * radius {
                    radius = (2.0 * radius).min(max_width);
                }
            } else {
                radius = 0.25 * step_norm.min(radius);
                if radius < st.step_tolerance {
                    return finish(self, status, SolverExit::Converged, it + 1, fz, radius);
                }
                if radius < st.min_trust_radius {
                    return finish(self, status, SolverExit::Stalled, it + 1, fz, radius);
                }
            }
        }
        finish(self, status, SolverExit::IterationLimit, st.max_iterations, fz, radius);
    }
}

/// The instant `limit_ms` after `start`, or `None` when there is no limit (0) or it does not
/// fit a [`Duration`] (any limit beyond ~10¹¹ years means none).
pub fn deadline_after(start: Instant, limit_ms: f64) -> Option<Instant> {
    if limit_ms <= 0.0 {
        return None;
    }
    Duration::try_from_secs_f64(limit_ms / 1000.0).ok().and_then(|d| start.checked_add(d))
}
