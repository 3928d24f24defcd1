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
    NO_OCCLUDER, OcclusionMode, Query, SdGradient, SdPath, Visibility, signed_distance_for_availability,
    smooth_availability, smooth_availability_derivative,
};
use crate::model::{Entity, JointModel, Observer, Pair, all_pairs};
use crate::settings::{Scenario, TargetBlock};

/// Options of the planner's belief propagation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PropagationOptions {
    /// Sigmoid slope s of the smooth availability, m⁻¹.
    pub slope: f64,
    /// Skip a measurement when its δ is provably below this (0: never).
    pub prune_delta: f64,
    /// Occlusion reasoning on or off.
    pub occlusion: OcclusionMode,
    /// The covariance block whose trace is reported.
    pub target_block: TargetBlock,
}

impl PropagationOptions {
    /// The options of a scenario's `[visibility]` and `[planner]` sections.
    pub fn from_scenario(s: &Scenario, occlusion: OcclusionMode) -> Self {
        Self {
            slope: s.visibility.slope,
            prune_delta: s.planner.prune_delta,
            occlusion,
            target_block: s.planner.target_block,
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

#[derive(Debug, Clone, Copy)]
struct Record {
    step: usize,
    pair: Pair,
    w: f64,
    dw_dd: f64,
    dw_dsd: f64,
    /// ∂d/∂(observed point); ∂d/∂(camera) is its negative.
    dd_dobs: Vector3<f64>,
    sd_grad: SdGradient,
    /// δ and dδ/dsd (for the coverage term of target pairs).
    delta: f64,
    ddelta: f64,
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
    position_grad: Vec<Vector3<f64>>,
    max_gap: f64,
    stats: PropagationStats,
    mask: Option<Vec<bool>>,
    pair_slopes: Option<Vec<f64>>,
    quad_traces: Vec<f64>,
    miss: Vec<f64>,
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
            position_grad: Vec::new(),
            max_gap: 0.0,
            stats: PropagationStats::default(),
            mask: None,
            pair_slopes: None,
            quad_traces: Vec::new(),
            miss: Vec::new(),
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
        self.stats = PropagationStats::default();
        self.max_gap = 0.0;
        // sd at which δ = prune_delta is logit/slope.
        let prune_logit = signed_distance_for_availability(self.options.prune_delta, 1.0);
        let noise = self.model.measurement.noise;
        for k in 0..h {
            let (before, after) = self.means.split_at_mut(k + 1);
            after[0].copy_from(&before[k]);
            self.model.dynamics.predict_mean_in_place(&mut after[0], &controls[k * n..(k + 1) * n]);
            self.model.dynamics.predict_covariance_in_place(&mut self.cov);
            let mean = &self.means[k + 1];
            self.bodies.clear();
            self.bodies.extend((0..n).map(|i| layout.quad_position(mean, i)));
            let mut miss = 1.0;
            let npairs = self.pairs.len();
            for pi in 0..npairs {
                if self.mask.as_ref().is_some_and(|m| !m[pi]) {
                    continue;
                }
                let pair = self.pairs[pi];
                let cam = match pair.observer {
                    Observer::Camera(c) => self.model.measurement.cameras()[c],
                    Observer::Quadrotor(i) => self.bodies[i],
                };
                let obs = layout.entity_point(&self.means[k + 1], pair.observed);
                let q = Query {
                    camera: cam,
                    observed: obs,
                    bodies: &self.bodies,
                    skip: [
                        pair.observer_quadrotor().unwrap_or(NO_OCCLUDER),
                        pair.observed_quadrotor().unwrap_or(NO_OCCLUDER),
                    ],
                };
                self.stats.pairs += 1;
                let slope = match &self.pair_slopes {
                    None => self.options.slope,
                    Some(s) if s.len() == npairs => s[pi],
                    Some(s) => s[(k % (s.len() / npairs)) * npairs + pi],
                };
                let prune_sd = prune_logit / slope;
                let sd = self.visibility.signed_distance(&q, self.options.occlusion, prune_sd);
                if sd.path == SdPath::Polygon || sd.path == SdPath::FullyShadowed {
                    self.stats.polygon_ops += 1;
                }
                if sd.path == SdPath::Pruned || sd.value > prune_sd {
                    continue;
                }
                let delta = smooth_availability(sd.value, slope);
                if pair.observed == Entity::Target {
                    miss *= 1.0 - delta;
                }
                let exact = if sd.visible() { 1.0 } else { 0.0 };
                self.max_gap = self.max_gap.max((delta - exact).abs());
                let rel = obs - cam;
                let d = rel.norm();
                let r = noise.variance(d);
                let w = delta * delta / r;
                if w <= 0.0 {
                    continue;
                }
                self.stats.updates += 1;
                if (0.01..0.99).contains(&delta) {
                    self.stats.fractional += 1;
                }
                let col = 3 * self.records.len();
                let hj = self.model.measurement.jacobian(pair);
                hj.cov_times_transpose(&self.cov, &mut self.g.view_mut((0, 0), (dim, 3)));
                // I + w H G and K = w G (I + w H G)⁻¹.
                let mut s = Matrix3::identity();
                for a in 0..3 {
                    for (c, sg) in hj.row_entries(a) {
                        for b in 0..3 {
                            s[(a, b)] += w * sg * self.g[(c, b)];
                        }
                    }
                }
                let Some(s_inv) = s.try_inverse() else {
                    return Err(EstimationError::NotFinite {
                        what: format!("the planner's update {} at horizon step {}", pair, k + 1),
                    });
                };
                // p ← K = w G S⁻¹; Σ ← Σ − K Gᵀ.
                self.p.gemm(w, &self.g, &s_inv, 0.0);
                // Three rank-1 updates (measured as fast as one matrixmultiply rank-3 product).
                for a in 0..3 {
                    self.cov.ger(-1.0, &self.p.column(a), &self.g.column(a), 1.0);
                }
                if record {
                    if self.tape.ncols() < col + 3 {
                        // Grow geometrically from room for ~8 updates per quadrotor and step
                        // (most pairs are pruned; reserving every pair would be n² columns).
                        let cols = (col + 3).max(2 * self.tape.ncols()).max(3 * 8 * n.max(1) * h);
                        self.tape.resize_mut(dim, cols, 0.0);
                    }
                    // M = Σ' Hᵀ = K / w.
                    self.tape.view_mut((0, col), (dim, 3)).copy_from(&self.p);
                    self.tape.view_mut((0, col), (dim, 3)).scale_mut(1.0 / w);
                    let ddelta = smooth_availability_derivative(sd.value, slope);
                    let sd_grad = self.visibility.gradient(&sd, &q);
                    self.records.push(Record {
                        step: k + 1,
                        pair,
                        w,
                        dw_dd: -delta * delta * noise.variance_derivative(d) / (r * r),
                        dw_dsd: 2.0 * delta * ddelta / r,
                        dd_dobs: if d > 0.0 { rel / d } else { Vector3::zeros() },
                        sd_grad,
                        delta,
                        ddelta,
                    });
                }
            }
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

    /// Gradient of J = Σ_k `weights[k]` · tr(C Σ_k) + `quad_weights[k]` · Σ_i tr(Σ_{p_i}(k)) +
    /// `miss_weights[k]` · P_miss(k) with respect to every quadrotor position of the last
    /// recorded forward pass: entry `k * n + i` is ∂J/∂p_i(k), k = 0…h. `quad_weights` and
    /// `miss_weights` may be empty (no such term).
    pub fn backward(&mut self, weights: &[f64], quad_weights: &[f64], miss_weights: &[f64]) -> &[Vector3<f64>] {
        let layout = self.model.layout;
        let n = layout.quadrotors();
        let h = self.means.len() - 1;
        assert_eq!(weights.len(), h + 1, "one weight per step 0…h");
        assert!(quad_weights.is_empty() || quad_weights.len() == h + 1, "one quadrotor weight per step 0…h");
        assert!(miss_weights.is_empty() || miss_weights.len() == h + 1, "one coverage weight per step 0…h");
        let t = layout.target();
        let block = match self.options.target_block {
            TargetBlock::Full => 4,
            TargetBlock::Position => 2,
        };
        self.position_grad.clear();
        self.position_grad.resize((h + 1) * n, Vector3::zeros());
        self.lambda.fill(0.0);
        let dim = layout.dim();
        let mut r = self.records.len();
        for k in (1..=h).rev() {
            for a in 0..block {
                self.lambda[(t + a, t + a)] += weights[k];
            }
            if let Some(&wq) = quad_weights.get(k) {
                for a in 0..3 * n {
                    self.lambda[(a, a)] += wq;
                }
            }
            while r > 0 && self.records[r - 1].step == k {
                r -= 1;
                let rec = self.records[r];
                let m = self.tape.view((0, 3 * r), (dim, 3));
                // P = Λ M, ∂J/∂w = −tr(Mᵀ Λ M).
                self.p.gemm(1.0, &self.lambda, &m, 0.0);
                let tm = Matrix3::from_fn(|a, b| m.column(a).dot(&self.p.column(b)));
                let dj_dw = -tm.trace();
                // Λ ← (I − wMH)ᵀ Λ (I − wMH) = Λ − w HᵀPᵀ − w P H + w² Hᵀ (MᵀP) H.
                let hj = self.model.measurement.jacobian(rec.pair);
                let w = rec.w;
                for a in 0..3 {
                    for (c, s) in hj.row_entries(a) {
                        let pa = self.p.column(a);
                        let mut col = self.lambda.column_mut(c);
                        col.axpy(-w * s, &pa, 1.0);
                        for i in 0..dim {
                            self.lambda[(c, i)] -= w * s * self.p[(i, a)];
                        }
                    }
                }
                for a in 0..3 {
                    for (c1, s1) in hj.row_entries(a) {
                        for b in 0..3 {
                            for (c2, s2) in hj.row_entries(b) {
                                self.lambda[(c1, c2)] += w * w * s1 * s2 * tm[(a, b)];
                            }
                        }
                    }
                }
                self.accumulate(k, &rec, dj_dw);
            }
            self.model.dynamics.adjoint_covariance_in_place(&mut self.lambda);
        }
        if !miss_weights.is_empty() {
            self.coverage_gradient(miss_weights);
        }
        &self.position_grad
    }

    /// Adds ∂(Σ_k c_k P_miss(k))/∂positions into the position gradient.
    fn coverage_gradient(&mut self, miss_weights: &[f64]) {
        let mut start = 0;
        while start < self.records.len() {
            let k = self.records[start].step;
            let end = start + self.records[start..].iter().take_while(|r| r.step == k).count();
            let c = miss_weights[k];
            for r in start..end {
                let rec = self.records[r];
                if rec.pair.observed != Entity::Target || c == 0.0 {
                    continue;
                }
                let others: f64 = self.records[start..end]
                    .iter()
                    .enumerate()
                    .filter(|(o, x)| start + o != r && x.pair.observed == Entity::Target)
                    .map(|(_, x)| 1.0 - x.delta)
                    .product();
                self.accumulate_sd(k, &rec, -c * others * rec.ddelta);
            }
            start = end;
        }
    }

    /// Adds `dj_dsd` · ∂sd/∂positions of record `rec` at step `k`.
    fn accumulate_sd(&mut self, k: usize, rec: &Record, dj_dsd: f64) {
        let n = self.model.layout.quadrotors();
        let g = &mut self.position_grad[k * n..(k + 1) * n];
        if let Observer::Quadrotor(i) = rec.pair.observer {
            g[i] += rec.sd_grad.camera * dj_dsd;
        }
        if let Entity::Quadrotor(j) = rec.pair.observed {
            g[j] += rec.sd_grad.observed * dj_dsd;
        }
        for (o, grad) in rec.sd_grad.occluders {
            if o != NO_OCCLUDER {
                g[o] += grad * dj_dsd;
            }
        }
    }

    fn accumulate(&mut self, k: usize, rec: &Record, dj_dw: f64) {
        let n = self.model.layout.quadrotors();
        let dj_dd = dj_dw * rec.dw_dd;
        let dj_dsd = dj_dw * rec.dw_dsd;
        let g = &mut self.position_grad[k * n..(k + 1) * n];
        if let Observer::Quadrotor(i) = rec.pair.observer {
            g[i] += rec.sd_grad.camera * dj_dsd - rec.dd_dobs * dj_dd;
        }
        if let Entity::Quadrotor(j) = rec.pair.observed {
            g[j] += rec.sd_grad.observed * dj_dsd + rec.dd_dobs * dj_dd;
        }
        for (o, grad) in rec.sd_grad.occluders {
            if o != NO_OCCLUDER {
                g[o] += grad * dj_dsd;
            }
        }
    }
}

/// Σ_i tr(Σ_{p_i}): the sum of the first 3n diagonal entries.
fn quad_trace(cov: &DMatrix<f64>, n: usize) -> f64 {
    (0..3 * n).map(|a| cov[(a, a)]).sum()
}
