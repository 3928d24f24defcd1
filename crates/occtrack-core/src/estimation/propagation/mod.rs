//! Belief propagation over the planning horizon and its adjoint (the planner's hot path).
//!
//! Under the maximum-likelihood observation assumption (paper III-A) the mean follows f with
//! no noise, and only Σ changes through the updates. At step k+1 every pair m gets the smooth
//! availability δ_m = 1/(1 + exp(s·sd_m)) at the predicted means, and the update with noise
//! R(d_m)/δ_m² becomes an update with information weight
//!
//! ```text
//! w_m = δ_m² / r(d_m),   r(d) = σ₀² (1 + k² d⁴),
//! Σ' = (Σ⁻¹ + w Hᵀ H)⁻¹ = Σ − K Gᵀ,   G = Σ Hᵀ,   K = w G (I₃ + w H G)⁻¹ = w Σ' Hᵀ.
//! ```
//!
//! (This form stays well conditioned as δ → 0.) Measurements whose δ is provably below
//! `prune_delta` are skipped.
//!
//! **Adjoint.** For a cost J = Σ_k c_k tr(C Σ_k), the gradient with respect to every w and then
//! to every position follows from dΣ' = (I − KH) dΣ (I − KH)ᵀ − Σ'HᵀHΣ' dw:
//! the adjoint Λ = ∂J/∂Σ goes back through an update as Λ ← (I − KH)ᵀ Λ (I − KH), gives
//! ∂J/∂w = −tr(Mᵀ Λ M) with M = Σ'Hᵀ, and goes back through a prediction as Λ ← Aᵀ Λ A.
//! Positions enter through d_m and sd_m (see [`crate::geometry::Feature`]). The cost of one
//! forward + backward pass is O(h · pairs · dim²), with no heap allocation once the
//! workspace has grown to the problem's size.
//!
//! **Team localization.** The pass also reports Σ_i tr(Σ_{p_i}) per step (the quadrotors' own
//! position variances); [`BeliefPropagator::backward`] takes a weight per step for it too, which
//! seeds Λ on those diagonal entries exactly as the target weights seed the target block.
//!
//! **Per-pair slopes.** [`BeliefPropagator::set_pair_slopes`] gives every pair (and, if asked,
//! every pair at every step) its own sigmoid slope (the `robust` planner's uncertainty-aware
//! availability); the slope is a constant of the pass, so the derivative of δ is the sigmoid's
//! at that slope.
//!
//! **Target coverage.** The pass also reports, per step and target j, the probability that no
//! observer sees it, P_miss,j(k) = Π_o (1 − δ_{o→j}(k)) over its pairs not pruned (a pruned
//! pair has 1 − δ > 1 − `prune_delta`). `backward` takes a weight per step and target for it:
//! with J_miss = Σ_k Σ_j c_kj P_miss,j(k), ∂J/∂sd_o = −c_kj Π_{o'≠o}(1 − δ_o'→j) · dδ_o/dsd_o,
//! carried to the positions through sd's gradient like the information terms.
//!
//! **Several targets.** With m target blocks every per-step quantity of a target (its trace,
//! its weight, its miss probability and the miss weight) is indexed k·m + j; with one target
//! that is the step k. The target path of [`BeliefPropagator::set_target_path`] is target 0's.
//!
//! **Failures.** A non-finite start, or an innovation matrix I + wHG that cannot be inverted
//! (only possible with non-finite values), is an [`EstimationError`], never a silent fallback.

use nalgebra::{DMatrix, DVector, Matrix3, Vector3};

use super::ekf::{symmetrize, target_trace};
use crate::error::EstimationError;
use crate::geometry::{
    NO_OCCLUDER, OcclusionMode, Query, SdGradient, SdPath, Visibility, footprint_log_ratio,
    signed_distance_for_availability, smooth_availability, smooth_availability_derivative,
};
use crate::model::{Entity, JointModel, Observer, Pair, all_pairs};
use crate::settings::{AboveCamera, Scenario, TargetBlock};

mod adjoint;
mod axes;
mod freezing;
mod queries;
mod screening;
mod tape;
mod update;

use queries::{Outcome, Pending, Record};

/// Options of the planner's belief propagation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PropagationOptions {
    /// Sigmoid slope s of the smooth availability, m⁻¹.
    pub slope: f64,
    /// Skip a measurement when its δ is provably below this (0: never).
    pub prune_delta: f64,
    /// Occlusion reasoning on or off.
    pub occlusion: OcclusionMode,
    /// Replace the footprint's nearest-face term of δ by the smooth box membership of every face
    /// ([`footprint_log_ratio`]; the `robust` planner's footprint-aware availability) at the
    /// first this many steps of the horizon (0: never).
    pub footprint_steps: usize,
    /// The covariance block whose trace is reported.
    pub target_block: TargetBlock,
    /// How the measurements of one step are applied (the same Σ' either way, to round-off).
    pub update_form: UpdateForm,
    /// How the adjoint Λ is carried back (the same gradient either way, to round-off).
    pub adjoint: AdjointForm,
    /// Threads for the signed distances of one forward pass (0: rayon's pool size). The
    /// result does not depend on it: each query is computed alone and they are applied in
    /// pair order.
    pub threads: usize,
    /// p_D, the probability that a camera that sees a target detects it
    /// (`sensor.detection_probability`): a target pair's availability is p_D·δ (its
    /// information weight (p_D·δ)²/r, its factor of the miss probability 1 − p_D·δ).
    pub detection_probability: f64,
    /// Split the covariance by axis (MODEL.md §13.7) when the model and the start covariance
    /// allow it and the axis blocks are small enough ([`AXIS_SPLIT_MAX_BLOCK`]); the update
    /// and adjoint forms then do not apply. The same Σ_k, traces and gradients either way, to
    /// round-off.
    pub axis_split: bool,
}

/// How the measurements of one horizon step update Σ. Both give the same Σ' (the updates of
/// one step share the predicted means, and sequential rank-3 updates of a linear Gaussian
/// model are exact); they differ in cost.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum UpdateForm {
    /// Per step, whichever is cheaper: information form when the state has at least
    /// [`INFORMATION_FORM_MIN_DIM`] entries and the step at least
    /// [`INFORMATION_FORM_UPDATES_PER_DIM`] × dim measurements (a large team), else
    /// sequential.
    #[default]
    Auto,
    /// One rank-3 update per measurement: O(dim²) each.
    Sequential,
    /// All measurements of the step at once: Σ' = (Σ⁻¹ + Σ_m w_m H_mᵀ H_m)⁻¹, two Cholesky
    /// factorisations (faer) of dim × dim, O(dim³) whatever the number of measurements.
    Information,
}

/// How [`BeliefPropagator::backward`] represents the adjoint Λ = ∂J/∂Σ. Both give the same
/// gradient (to round-off); they differ in cost.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum AdjointForm {
    /// Low rank when the state has at least [`LOW_RANK_MIN_DIM`] entries and the rank bound
    /// is at most dim / [`LOW_RANK_DIM_PER_COLUMN`], else dense.
    #[default]
    Auto,
    /// Λ as a dense dim × dim matrix: an information-form step costs four dim³ products.
    Dense,
    /// Λ = L diag(s) Lᵀ with one column of L per weighted diagonal entry of the cost (the
    /// target block per step, plus 3n per step with a team-localization weight): an
    /// information-form step costs two dim² × r products, a rank-3 update O(dim · r).
    LowRank,
}

/// [`AdjointForm::Auto`] keeps Λ in low-rank form only from this state dimension on (7
/// quadrotors, as the information form): below, the dense form is as fast, and small teams
/// keep exactly the numbers of the dense form.
pub const LOW_RANK_MIN_DIM: usize = 25;

/// … and only while the rank bound r satisfies r · this ≤ dim. Each step of the low-rank
/// form costs about 4·dim²·r flops against 8·dim³ for the dense products, so the bound is far
/// on the safe side; it excludes the team-localization weight (3n columns per step).
pub const LOW_RANK_DIM_PER_COLUMN: usize = 4;

/// [`BeliefPropagator::screen`] screens only problems with at least this many pairs (8
/// quadrotors and one camera have 81); below, it costs more than it saves.
pub const SCREENING_MIN_PAIRS: usize = 64;

/// With `axis_split` a pass runs with the covariance split by axis (MODEL.md §13.7) when the
/// model allows it and its largest axis block has at most this many entries (n + 2 for n
/// quadrotors and one constant-velocity target). Measured (`robust_cost_and_gradient_h2`, one
/// run, 2026-12-25): the split evaluates the robust cost 1.46 / 1.69 / 1.09 times as fast at
/// n = 3 / 5 / 10 (blocks of 5, 7, 12), 0.88 times at n = 20 (22) and 0.40 times at n = 50,
/// where the joint pass's information form and low-rank adjoint win over one rank-1 update
/// per measurement and axis.
pub const AXIS_SPLIT_MAX_BLOCK: usize = 16;

/// [`UpdateForm::Auto`] uses the information form from this many measurements per state
/// dimension on. Chosen from the operation counts (sequential ≈ 10·M·dim², information
/// ≈ 11·dim³ at the higher rate of blocked kernels), not tuned; `examples/team_scaling.rs`
/// measured the gain at n = 10 (9.2 → 6.8 ms a step) and n = 50 (1,069 → 226 ms).
pub const INFORMATION_FORM_UPDATES_PER_DIM: f64 = 0.5;

/// A forward pass with fewer signed-distance queries than this (pairs × steps) computes them
/// on the calling thread: below, handing them to other threads costs more than it saves.
pub const PARALLEL_MIN_QUERIES: usize = 256;

/// … and only from this state dimension on (7 quadrotors): below, the sequential form is as
/// fast and allocates nothing once warm.
pub const INFORMATION_FORM_MIN_DIM: usize = 25;

impl PropagationOptions {
    /// The options of a scenario's `[visibility]` and `[planner]` sections.
    pub fn from_scenario(s: &Scenario, occlusion: OcclusionMode) -> Self {
        Self {
            slope: s.visibility.slope,
            prune_delta: s.planner.prune_delta,
            occlusion,
            footprint_steps: 0,
            target_block: s.planner.target_block,
            update_form: UpdateForm::Auto,
            adjoint: AdjointForm::Auto,
            threads: s.planner.threads,
            detection_probability: s.sensor.detection_probability,
            axis_split: true,
        }
    }
}

/// Counters of one forward pass.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct PropagationStats {
    /// Pair evaluations (pairs × steps).
    pub pairs: usize,
    /// Updates applied (not pruned).
    pub updates: usize,
    /// Signed distances that needed the polygon boolean operation.
    pub polygon_ops: usize,
    /// Updates with a fractional availability, 0.01 < δ < 0.99 (where the slope matters).
    pub fractional: usize,
}

/// Reusable workspace for propagating a belief over a horizon of controls.
///
/// Its parts, one job each: which pairs are queried and with which slopes
/// ([`screening::PairSelection`]), the signed-distance queries of a pass
/// ([`queries::QueryPool`]), what the pass produces per step ([`Rollout`]), what the adjoint
/// reads back ([`tape::Tape`]), the adjoint's own workspace ([`adjoint::AdjointWork`]) and, when
/// the model allows it, the covariance split by axis with its own tape ([`axes::AxisSplit`]).
#[derive(Debug, Clone)]
pub struct BeliefPropagator {
    model: JointModel,
    visibility: Visibility,
    /// Options in use (may be changed between calls, e.g. for slope continuation).
    pub options: PropagationOptions,
    selection: screening::PairSelection,
    queries: queries::QueryPool,
    rollout: Rollout,
    tape: tape::Tape,
    adjoint: adjoint::AdjointWork,
    /// The covariance split by axis, when the model allows it ([`axes`], MODEL.md §13.7).
    axes: Option<axes::AxisSplit>,
    /// Pairs held at their outcome of one pass ([`freezing`], MODEL.md §13.8); `None`: none.
    frozen: Option<freezing::Frozen>,
    /// G = Σ Hᵀ and P (K = w G S⁻¹ in an update, Λ M in the adjoint): dim × 3 workspaces.
    g: DMatrix<f64>,
    p: DMatrix<f64>,
}

/// What a forward pass produces, per horizon step k = 0…h.
#[derive(Debug, Clone)]
struct Rollout {
    /// The means (they follow f without noise, MODEL.md §5).
    means: Vec<DVector<f64>>,
    /// Quadrotor positions of steps 1…h, n per step.
    bodies: Vec<Vector3<f64>>,
    /// The running covariance: Σ_h after a joint pass (a pass split by axis keeps Σ_h in its
    /// axis blocks and leaves the start here).
    cov: DMatrix<f64>,
    /// tr(C_j Σ_k) at entry k·m + j (m targets).
    traces: Vec<f64>,
    /// Σ_i tr(Σ_{p_i}(k)).
    quad_traces: Vec<f64>,
    /// P_miss,j(k) at entry k·m + j.
    miss: Vec<f64>,
    stats: PropagationStats,
    /// Largest |δ − exact availability| of the pass.
    max_gap: f64,
    /// Target positions replacing the model's mean prediction at steps 1, 2, … (the
    /// clairvoyant reference's known future; `None`: the model's).
    target_path: Option<Vec<nalgebra::Vector2<f64>>>,
}

impl Rollout {
    fn new(dim: usize) -> Self {
        Self {
            means: Vec::new(),
            bodies: Vec::new(),
            cov: DMatrix::zeros(dim, dim),
            traces: Vec::new(),
            quad_traces: Vec::new(),
            miss: Vec::new(),
            stats: PropagationStats::default(),
            max_gap: 0.0,
            target_path: None,
        }
    }
}

/// The inverse of the symmetric positive definite `a` into `out`, by faer's blocked Cholesky
/// (3–5× faster than nalgebra's from dimension ≈ 30 on: 276 µs against 1,282 µs at 154,
/// docs/MODEL.md §13). `None` if `a` is not positive definite.
fn spd_inverse(a: &DMatrix<f64>, out: &mut DMatrix<f64>) -> Option<()> {
    use faer::linalg::solvers::DenseSolveCore;
    let d = a.nrows();
    let llt = faer::MatRef::from_column_major_slice(a.as_slice(), d, d).llt(faer::Side::Lower).ok()?;
    let inv = llt.inverse();
    for j in 0..d {
        out.column_mut(j).copy_from_slice(inv.col_as_slice(j));
    }
    Some(())
}

/// `out ← a·b` with faer's matrix product (about twice nalgebra's at the
/// dimensions of large teams; single-threaded, as every planner call is).
fn matmul(out: &mut DMatrix<f64>, a: &DMatrix<f64>, b: &DMatrix<f64>) {
    fn view(m: &DMatrix<f64>) -> faer::MatRef<'_, f64> {
        faer::MatRef::from_column_major_slice(m.as_slice(), m.nrows(), m.ncols())
    }
    let (r, c) = (out.nrows(), out.ncols());
    let dst = faer::MatMut::from_column_major_slice_mut(out.as_mut_slice(), r, c);
    faer::linalg::matmul::matmul(dst, faer::Accum::Replace, view(a), view(b), 1.0, faer::Par::Seq);
}

impl BeliefPropagator {
    /// A propagator for `model`, with cameras of `visibility` and `options`.
    ///
    pub fn new(model: JointModel, visibility: Visibility, options: PropagationOptions) -> Self {
        let dim = model.layout.dim();
        let pairs = all_pairs(model.measurement.cameras().len(), model.layout.quadrotors(), model.layout.targets());
        let axes = axes::AxisSplit::new(&model);
        Self {
            model,
            visibility,
            options,
            selection: screening::PairSelection::new(pairs),
            queries: queries::QueryPool::default(),
            rollout: Rollout::new(dim),
            tape: tape::Tape::new(dim),
            adjoint: adjoint::AdjointWork::new(dim),
            axes,
            frozen: None,
            g: DMatrix::zeros(dim, 3),
            p: DMatrix::zeros(dim, 3),
        }
    }

    /// Replaces target 0's predicted mean position at steps 1, 2, … of every forward pass by
    /// `path[0]`, `path[1]`, … (steps beyond `path` keep the model's prediction); `None` restores
    /// the model. The means do not depend on the controls either way, so the adjoint is
    /// unchanged; screening assumes the model's prediction and must be off.
    pub fn set_target_path(&mut self, path: Option<&[nalgebra::Vector2<f64>]>) {
        match (path, &mut self.rollout.target_path) {
            (None, p) => *p = None,
            (Some(src), Some(dst)) => {
                dst.clear();
                dst.extend_from_slice(src);
            }
            (Some(src), p) => *p = Some(src.to_vec()),
        }
    }

    /// Gives every pair its own sigmoid slope (each > 0): one entry per [`Self::pairs`] for all
    /// steps, or `pairs × H` entries, entry `(k − 1)·pairs + p` for pair p at step k = 1…H of a
    /// horizon of H steps; `None` uses `options.slope` for all.
    pub fn set_pair_slopes(&mut self, slopes: Option<&[f64]>) {
        assert!(
            slopes.is_none_or(|m| !m.is_empty() && m.len() % self.selection.pairs.len().max(1) == 0),
            "slopes for every pair (at every step)"
        );
        self.frozen = None;
        match (slopes, &mut self.selection.pair_slopes) {
            (Some(m), Some(own)) => own.copy_from_slice(m),
            (Some(m), own) => *own = Some(m.to_vec()),
            (None, own) => *own = None,
        }
    }

    /// Σ_i tr(Σ_{p_i}) (the quadrotors' position variances) of the last forward pass, k = 0…h.
    pub fn quad_traces(&self) -> &[f64] {
        &self.rollout.quad_traces
    }

    /// P_miss,j(k), the probability that no observer sees target j, of the last forward pass,
    /// at entry k·m + j for k = 0…h and the m targets (1 at k = 0: the current step is not
    /// planned).
    pub fn miss_probabilities(&self) -> &[f64] {
        &self.rollout.miss
    }

    /// Every (observer, observed) pair considered, in the order of [`all_pairs`].
    pub fn pairs(&self) -> &[Pair] {
        &self.selection.pairs
    }

    /// Restricts the propagation to the pairs whose entry in `mask` (one per [`Self::pairs`])
    /// is true, e.g. a level-based sensing topology; `None` considers every pair.
    pub fn set_pair_mask(&mut self, mask: Option<&[bool]>) {
        assert!(mask.is_none_or(|m| m.len() == self.selection.pairs.len()), "one mask entry per pair");
        self.frozen = None;
        match (mask, &mut self.selection.mask) {
            (Some(m), Some(own)) => own.copy_from_slice(m),
            (Some(m), own) => *own = Some(m.to_vec()),
            (None, own) => *own = None,
        }
    }

    /// The joint model.
    pub fn model(&self) -> &JointModel {
        &self.model
    }

    /// Propagates (`mean0`, `cov0`) through `controls` (h·n vectors, step-major: control of
    /// quadrotor i at step k is `controls[k * n + i]`). Returns tr(C_j Σ_k), the trace of target
    /// j's block, at entry k·m + j for k = 0…h and the m targets (one per step with one target). With
    /// `record`, keeps what [`Self::backward`] needs.
    ///
    /// # Errors
    /// [`EstimationError::NotFinite`] if the start or the controls hold a non-finite value, or
    /// an update cannot be computed.
    pub fn forward(
        &mut self,
        mean0: &DVector<f64>,
        cov0: &DMatrix<f64>,
        controls: &[Vector3<f64>],
        record: bool,
    ) -> Result<&[f64], EstimationError> {
        if !mean0.iter().chain(cov0.iter()).all(|v| v.is_finite()) {
            return Err(EstimationError::NotFinite { what: "the belief the planner propagates".into() });
        }
        if !controls.iter().all(|u| u.iter().all(|v| v.is_finite())) {
            return Err(EstimationError::NotFinite { what: "the controls the planner propagates".into() });
        }
        let (n, dim, t, m) = (
            self.model.layout.quadrotors(),
            self.model.layout.dim(),
            self.model.layout.target(0),
            self.model.layout.targets(),
        );
        assert_eq!(controls.len() % n.max(1), 0, "controls must be h·n vectors");
        let h = controls.len() / n.max(1);
        if self.rollout.means.len() != h + 1 {
            self.rollout.means.resize(h + 1, DVector::zeros(dim));
        }
        self.rollout.means[0].copy_from(mean0);
        self.rollout.cov.copy_from(cov0);
        let split = self.load_split(cov0);
        self.rollout.traces.clear();
        self.push_traces();
        self.rollout.quad_traces.clear();
        self.rollout.quad_traces.push(quad_trace(&self.rollout.cov, n));
        self.rollout.miss.clear();
        self.rollout.miss.resize(m, 1.0);
        self.tape.clear();
        self.queries.pending.clear();
        self.rollout.stats = PropagationStats::default();
        self.rollout.max_gap = 0.0;
        // sd at which δ = prune_delta is logit/slope.
        let prune_logit = signed_distance_for_availability(self.options.prune_delta, 1.0);
        // The means follow f without noise (MODEL.md §5): every step's points are known before
        // any covariance, so all signed distances are computed first (on several threads for
        // large teams) and applied in pair order afterwards.
        self.rollout.bodies.clear();
        for k in 0..h {
            let (before, after) = self.rollout.means.split_at_mut(k + 1);
            after[0].copy_from(&before[k]);
            self.model.dynamics.predict_mean_in_place(&mut after[0], &controls[k * n..(k + 1) * n]);
            if let Some(p) = self.rollout.target_path.as_ref().and_then(|p| p.get(k)) {
                after[0].fixed_rows_mut::<2>(t).copy_from(p);
            }
            let means = &self.rollout.means[k + 1];
            self.rollout.bodies.extend((0..n).map(|i| self.model.layout.quad_position(means, i)));
        }
        let considered = self.selection.active.as_ref().map_or(self.selection.pairs.len(), Vec::len);
        self.run_queries(h, considered, prune_logit, record);
        for k in 0..h {
            match self.axes.as_mut().filter(|_| split) {
                Some(axes) => axes.predict(),
                None => self.model.dynamics.predict_covariance_in_place(&mut self.rollout.cov),
            }
            let miss = self.rollout.miss.len();
            self.rollout.miss.resize(miss + m, 1.0);
            for item in k * considered..(k + 1) * considered {
                let (polygon, visible, rec) = match self.queries.outcomes[item] {
                    Outcome::Masked => continue,
                    Outcome::Pruned { polygon } => (polygon, false, None),
                    Outcome::Measured { polygon, visible, rec } => (polygon, visible, Some(rec)),
                };
                self.rollout.stats.pairs += 1;
                if polygon {
                    self.rollout.stats.polygon_ops += 1;
                }
                let Some(rec) = rec else { continue };
                let delta = rec.delta;
                if let Entity::Target(j) = rec.pair.observed {
                    self.rollout.miss[miss + j] *= 1.0 - delta;
                }
                let exact = if visible { 1.0 } else { 0.0 };
                self.rollout.max_gap = self.rollout.max_gap.max((delta - exact).abs());
                if rec.w <= 0.0 {
                    continue;
                }
                self.rollout.stats.updates += 1;
                if (0.01..0.99).contains(&delta) {
                    self.rollout.stats.fractional += 1;
                }
                let index = self.tape.records.len();
                if record {
                    self.tape.push_record(rec);
                }
                self.queries.pending.push(Pending { pair: rec.pair, w: rec.w, record: index });
            }
            let information = match self.options.update_form {
                UpdateForm::Sequential => false,
                UpdateForm::Information => !self.queries.pending.is_empty(),
                UpdateForm::Auto => {
                    dim >= INFORMATION_FORM_MIN_DIM
                        && self.queries.pending.len() as f64 >= INFORMATION_FORM_UPDATES_PER_DIM * dim as f64
                }
            };
            if split {
                self.axis_updates(k, record)?;
            } else if information {
                self.information_update(k)?;
            } else {
                self.sequential_updates(k, record)?;
            }
            self.queries.pending.clear();
            // The rank-3 updates are symmetric up to round-off; restore exact symmetry once per
            // step.
            match self.axes.as_mut().filter(|_| split) {
                Some(axes) => {
                    axes.symmetrize();
                    let quad = axes.quad_trace();
                    self.push_traces_split();
                    self.rollout.quad_traces.push(quad);
                }
                None => {
                    symmetrize(&mut self.rollout.cov);
                    self.push_traces();
                    self.rollout.quad_traces.push(quad_trace(&self.rollout.cov, n));
                }
            }
        }
        let finite = match self.axes.as_ref().filter(|_| split) {
            Some(axes) => axes.finite(),
            None => self.rollout.cov.iter().all(|v| v.is_finite()),
        };
        if !finite {
            return Err(EstimationError::NotFinite { what: "the planner's predicted covariance".into() });
        }
        Ok(&self.rollout.traces)
    }

    /// Whether this pass runs with the covariance split by axis (MODEL.md §13.7), loading the
    /// axis blocks from `cov0` if so: with `options.axis_split`, a model that allows it, axis
    /// blocks of at most [`AXIS_SPLIT_MAX_BLOCK`] entries and a `cov0` with no entry between
    /// axes.
    fn load_split(&mut self, cov0: &DMatrix<f64>) -> bool {
        let split = match self.axes.as_mut() {
            Some(axes) if self.options.axis_split && axes.block_size() <= AXIS_SPLIT_MAX_BLOCK => axes.load(cov0),
            _ => false,
        };
        if let Some(axes) = self.axes.as_mut() {
            axes.active = split;
            // Predictions and updates with position fixes keep the entries between axes exact
            // zeros (MODEL.md §13.7), so a start without them lets every inverse of the pass
            // go axis by axis.
            axes.inverse_by_axis = !split && self.options.axis_split && axes.block_diagonal(cov0);
        }
        split
    }

    /// The inverse of the symmetric positive definite `a` into `out`: axis by axis when the
    /// pass allows it ([`axes::AxisSplit::spd_inverse_by_axis`]), else joint. `None` if `a` is
    /// not positive definite.
    fn pass_inverse(axes: &mut Option<axes::AxisSplit>, a: &DMatrix<f64>, out: &mut DMatrix<f64>) -> Option<()> {
        match axes.as_mut().filter(|x| x.inverse_by_axis) {
            Some(x) => x.spd_inverse_by_axis(a, out),
            None => spd_inverse(a, out),
        }
    }

    /// The pending measurements of horizon step `k + 1` on the axis blocks.
    fn axis_updates(&mut self, k: usize, record: bool) -> Result<(), EstimationError> {
        let axes = self.axes.as_mut().expect("a split pass has its axis blocks");
        for p in &self.queries.pending {
            let hj = self.model.measurement.jacobian(p.pair);
            if !axes.update(&hj, p.w, p.record, record) {
                return Err(EstimationError::NotFinite {
                    what: format!("the planner's update {} at horizon step {}", p.pair, k + 1),
                });
            }
        }
        self.tape.step_info.push(None);
        Ok(())
    }

    /// [`Self::push_traces`] from the axis blocks.
    fn push_traces_split(&mut self) {
        let axes = self.axes.as_ref().expect("a split pass has its axis blocks");
        for j in 0..self.model.layout.targets() {
            let (t, block) = self.target_rows(j);
            self.rollout.traces.push(axes.diagonal_sum(t, block));
        }
    }

    /// Appends every target's tr(C Σ_j) of the running covariance to the traces.
    fn push_traces(&mut self) {
        let layout = &self.model.layout;
        for j in 0..layout.targets() {
            self.rollout.traces.push(target_trace(&self.rollout.cov, layout, j, self.options.target_block));
        }
    }

    /// Means of the last forward pass, k = 0…h.
    pub fn means(&self) -> &[DVector<f64>] {
        &self.rollout.means
    }

    /// Whether the last forward pass ran with the covariance split by axis (MODEL.md §13.7).
    pub fn split_by_axis(&self) -> bool {
        self.axes.as_ref().is_some_and(|a| a.active)
    }

    /// Whether the last forward pass, not split, took its information-form inverses axis by
    /// axis (a start covariance with no entry between axes, MODEL.md §13.7).
    pub fn inverses_by_axis(&self) -> bool {
        self.axes.as_ref().is_some_and(|a| a.inverse_by_axis)
    }

    /// Counters of the last forward pass.
    pub fn stats(&self) -> PropagationStats {
        self.rollout.stats
    }

    /// Largest |δ − exact availability| over the measurements of the last forward pass that
    /// were not pruned (pruned ones differ by less than `prune_delta`).
    pub fn max_availability_gap(&self) -> f64 {
        self.rollout.max_gap
    }
}

/// Σ_i tr(Σ_{p_i}): the sum of the first 3n diagonal entries.
fn quad_trace(cov: &DMatrix<f64>, n: usize) -> f64 {
    (0..3 * n).map(|a| cov[(a, a)]).sum()
}
