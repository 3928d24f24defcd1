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
//! **Target coverage.** The pass also reports, per step, the probability that no observer sees
//! the target, P_miss(k) = Π_o (1 − δ_{o→target}(k)) over the target pairs not pruned (a pruned
//! pair has 1 − δ > 1 − `prune_delta`). `backward` takes a weight per step for it: with
//! J_miss = Σ_k c_k P_miss(k), ∂J/∂sd_o = −c_k Π_{o'≠o}(1 − δ_o') · dδ_o/dsd_o, carried to the
//! positions through sd's gradient like the information terms.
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
mod queries;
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
#[derive(Debug, Clone)]
pub struct BeliefPropagator {
    model: JointModel,
    visibility: Visibility,
    pairs: Vec<Pair>,
    /// Options in use (may be changed between calls, e.g. for slope continuation).
    pub options: PropagationOptions,
    means: Vec<DVector<f64>>,
    bodies: Vec<Vector3<f64>>,
    cov: DMatrix<f64>,
    traces: Vec<f64>,
    records: Vec<Record>,
    tape: DMatrix<f64>,
    g: DMatrix<f64>,
    p: DMatrix<f64>,
    lambda: DMatrix<f64>,
    /// The low-rank adjoint Λ = L diag(s) Lᵀ: L (dim × r), its image Σ'L in an information
    /// step, and s.
    low_l: DMatrix<f64>,
    low_q: DMatrix<f64>,
    low_s: Vec<f64>,
    /// Mᵀ L of one rank-3 update (3 × r).
    low_t: DMatrix<f64>,
    position_grad: Vec<Vector3<f64>>,
    max_gap: f64,
    stats: PropagationStats,
    mask: Option<Vec<bool>>,
    pair_slopes: Option<Vec<f64>>,
    quad_traces: Vec<f64>,
    miss: Vec<f64>,
    pending: Vec<Pending>,
    /// Per step k = 1…h: `None` (sequential, the records' M = Σ'Hᵀ are on `tape`) or the
    /// index into `info` of (Σ_pred⁻¹, Σ') of an information-form step.
    step_info: Vec<Option<usize>>,
    info: Vec<(DMatrix<f64>, DMatrix<f64>)>,
    info_used: usize,
    /// Column of each record's M on `tape` (sequential steps only).
    tape_cols: Vec<usize>,
    tape_used: usize,
    scratch: DMatrix<f64>,
    /// The pairs kept by the last [`BeliefPropagator::screen`] (ascending), `None`: all.
    active: Option<Vec<usize>>,
    candidates: Vec<usize>,
    /// The queries of the current forward pass, step-major.
    outcomes: Vec<Outcome>,
    /// Scratch evaluators of the other threads.
    workers: Vec<Visibility>,
    /// The first step's predicted covariance and its inverse, from the last information-form
    /// update of that step.
    first_prior: Option<(DMatrix<f64>, DMatrix<f64>)>,
    /// Target positions replacing the model's mean prediction at steps 1, 2, … (the
    /// clairvoyant reference's known future; `None`: the model's).
    target_path: Option<Vec<nalgebra::Vector2<f64>>>,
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
    pub fn new(model: JointModel, visibility: Visibility, options: PropagationOptions) -> Self {
        let dim = model.layout.dim();
        let pairs = all_pairs(model.measurement.cameras().len(), model.layout.quadrotors());
        Self {
            model,
            visibility,
            pairs,
            options,
            means: Vec::new(),
            bodies: Vec::new(),
            cov: DMatrix::zeros(dim, dim),
            traces: Vec::new(),
            records: Vec::new(),
            tape: DMatrix::zeros(dim, 0),
            g: DMatrix::zeros(dim, 3),
            p: DMatrix::zeros(dim, 3),
            lambda: DMatrix::zeros(dim, dim),
            low_l: DMatrix::zeros(dim, 0),
            low_q: DMatrix::zeros(dim, 0),
            low_s: Vec::new(),
            low_t: DMatrix::zeros(3, 0),
            position_grad: Vec::new(),
            max_gap: 0.0,
            stats: PropagationStats::default(),
            mask: None,
            pair_slopes: None,
            quad_traces: Vec::new(),
            miss: Vec::new(),
            pending: Vec::new(),
            step_info: Vec::new(),
            info: Vec::new(),
            info_used: 0,
            tape_cols: Vec::new(),
            tape_used: 0,
            scratch: DMatrix::zeros(dim, dim),
            active: None,
            candidates: Vec::new(),
            outcomes: Vec::new(),
            workers: Vec::new(),
            first_prior: None,
            target_path: None,
        }
    }

    /// Replaces the target's predicted mean position at steps 1, 2, … of every forward pass by
    /// `path[0]`, `path[1]`, … (steps beyond `path` keep the model's prediction); `None` restores
    /// the model. The means do not depend on the controls either way, so the adjoint is
    /// unchanged; screening assumes the model's prediction and must be off.
    pub fn set_target_path(&mut self, path: Option<&[nalgebra::Vector2<f64>]>) {
        match (path, &mut self.target_path) {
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
            slopes.is_none_or(|m| !m.is_empty() && m.len() % self.pairs.len().max(1) == 0),
            "slopes for every pair (at every step)"
        );
        match (slopes, &mut self.pair_slopes) {
            (Some(m), Some(own)) => own.copy_from_slice(m),
            (Some(m), own) => *own = Some(m.to_vec()),
            (None, own) => *own = None,
        }
    }

    /// Σ_i tr(Σ_{p_i}) (the quadrotors' position variances) of the last forward pass, k = 0…h.
    pub fn quad_traces(&self) -> &[f64] {
        &self.quad_traces
    }

    /// P_miss(k), the probability that no observer sees the target, of the last forward pass,
    /// k = 0…h (1 at k = 0: the current step is not planned).
    pub fn miss_probabilities(&self) -> &[f64] {
        &self.miss
    }

    /// Every (observer, observed) pair considered, in the order of [`all_pairs`].
    pub fn pairs(&self) -> &[Pair] {
        &self.pairs
    }

    /// Restricts the propagation to the pairs whose entry in `mask` (one per [`Self::pairs`])
    /// is true, e.g. a level-based sensing topology; `None` considers every pair.
    pub fn set_pair_mask(&mut self, mask: Option<&[bool]>) {
        assert!(mask.is_none_or(|m| m.len() == self.pairs.len()), "one mask entry per pair");
        match (mask, &mut self.mask) {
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
    /// quadrotor i at step k is `controls[k * n + i]`). Returns tr(C Σ_k) for k = 0…h. With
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
        let layout = self.model.layout;
        let n = layout.quadrotors();
        let dim = layout.dim();
        assert_eq!(controls.len() % n.max(1), 0, "controls must be h·n vectors");
        let h = controls.len() / n.max(1);
        if self.means.len() != h + 1 {
            self.means.resize(h + 1, DVector::zeros(dim));
        }
        self.means[0].copy_from(mean0);
        self.cov.copy_from(cov0);
        self.traces.clear();
        self.traces.push(target_trace(&self.cov, layout, self.options.target_block));
        self.quad_traces.clear();
        self.quad_traces.push(quad_trace(&self.cov, n));
        self.miss.clear();
        self.miss.push(1.0);
        self.records.clear();
        self.tape_cols.clear();
        self.tape_used = 0;
        self.step_info.clear();
        self.info_used = 0;
        self.pending.clear();
        self.stats = PropagationStats::default();
        self.max_gap = 0.0;
        // sd at which δ = prune_delta is logit/slope.
        let prune_logit = signed_distance_for_availability(self.options.prune_delta, 1.0);
        // The means follow f without noise (MODEL.md §5): every step's points are known before
        // any covariance, so all signed distances are computed first (on several threads for
        // large teams) and applied in pair order afterwards.
        self.bodies.clear();
        for k in 0..h {
            let (before, after) = self.means.split_at_mut(k + 1);
            after[0].copy_from(&before[k]);
            self.model.dynamics.predict_mean_in_place(&mut after[0], &controls[k * n..(k + 1) * n]);
            if let Some(p) = self.target_path.as_ref().and_then(|p| p.get(k)) {
                after[0].fixed_rows_mut::<2>(layout.target()).copy_from(p);
            }
            self.bodies.extend((0..n).map(|i| layout.quad_position(&self.means[k + 1], i)));
        }
        let considered = self.active.as_ref().map_or(self.pairs.len(), Vec::len);
        self.run_queries(h, considered, prune_logit, record);
        for k in 0..h {
            self.model.dynamics.predict_covariance_in_place(&mut self.cov);
            let mut miss = 1.0;
            for item in k * considered..(k + 1) * considered {
                let (polygon, visible, rec) = match self.outcomes[item] {
                    Outcome::Masked => continue,
                    Outcome::Pruned { polygon } => (polygon, false, None),
                    Outcome::Measured { polygon, visible, rec } => (polygon, visible, Some(rec)),
                };
                self.stats.pairs += 1;
                if polygon {
                    self.stats.polygon_ops += 1;
                }
                let Some(rec) = rec else { continue };
                let delta = rec.delta;
                if rec.pair.observed == Entity::Target {
                    miss *= 1.0 - delta;
                }
                let exact = if visible { 1.0 } else { 0.0 };
                self.max_gap = self.max_gap.max((delta - exact).abs());
                if rec.w <= 0.0 {
                    continue;
                }
                self.stats.updates += 1;
                if (0.01..0.99).contains(&delta) {
                    self.stats.fractional += 1;
                }
                let index = self.records.len();
                if record {
                    self.records.push(rec);
                    self.tape_cols.push(usize::MAX);
                }
                self.pending.push(Pending { pair: rec.pair, w: rec.w, record: index });
            }
            let information = match self.options.update_form {
                UpdateForm::Sequential => false,
                UpdateForm::Information => !self.pending.is_empty(),
                UpdateForm::Auto => {
                    dim >= INFORMATION_FORM_MIN_DIM
                        && self.pending.len() as f64 >= INFORMATION_FORM_UPDATES_PER_DIM * dim as f64
                }
            };
            if information {
                self.information_update(k)?;
            } else {
                self.sequential_updates(k, record)?;
            }
            self.pending.clear();
            // The rank-3 updates are symmetric up to round-off; restore exact symmetry once per
            // step.
            symmetrize(&mut self.cov);
            self.traces.push(target_trace(&self.cov, layout, self.options.target_block));
            self.quad_traces.push(quad_trace(&self.cov, n));
            self.miss.push(miss);
        }
        if !self.cov.iter().all(|v| v.is_finite()) {
            return Err(EstimationError::NotFinite { what: "the planner's predicted covariance".into() });
        }
        Ok(&self.traces)
    }

    /// Means of the last forward pass, k = 0…h.
    pub fn means(&self) -> &[DVector<f64>] {
        &self.means
    }

    /// Counters of the last forward pass.
    pub fn stats(&self) -> PropagationStats {
        self.stats
    }

    /// Largest |δ − exact availability| over the measurements of the last forward pass that
    /// were not pruned (pruned ones differ by less than `prune_delta`).
    pub fn max_availability_gap(&self) -> f64 {
        self.max_gap
    }
}

/// Σ_i tr(Σ_{p_i}): the sum of the first 3n diagonal entries.
fn quad_trace(cov: &DMatrix<f64>, n: usize) -> f64 {
    (0..3 * n).map(|a| cov[(a, a)]).sum()
}
