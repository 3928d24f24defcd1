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
    /// With footprint-aware availability: ∂δ/∂(observed − camera) and ∂w/∂(observed − camera)
    /// through the footprint factor (besides the paths through sd and d).
    ddelta_rel: Vector3<f64>,
    dw_drel: Vector3<f64>,
}

/// One measurement of the current step, waiting for the step's update.
#[derive(Debug, Clone, Copy)]
struct Pending {
    pair: Pair,
    w: f64,
    /// Index of its [`Record`] (when recording).
    record: usize,
}

/// What the signed-distance query of one (step, pair) found.
// Kept inline in one reused buffer (boxing the large variant would allocate per query).
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, Copy)]
enum Outcome {
    /// The pair is masked out (not counted).
    Masked,
    /// Pruned: its δ is below the pruning threshold.
    Pruned { polygon: bool },
    /// A measurement with availability `rec.delta` and weight `rec.w` (applied if w > 0).
    Measured { polygon: bool, visible: bool, rec: Record },
}

/// Everything one signed-distance query of a forward pass reads, shared by the threads.
struct QueryContext<'a> {
    layout: crate::model::StateLayout,
    cameras: &'a [Vector3<f64>],
    pairs: &'a [Pair],
    active: Option<&'a [usize]>,
    mask: Option<&'a [bool]>,
    pair_slopes: Option<&'a [f64]>,
    options: &'a PropagationOptions,
    noise: crate::model::NoiseModel,
    means: &'a [DVector<f64>],
    /// Quadrotor positions of steps 1…h, n per step.
    bodies: &'a [Vector3<f64>],
    considered: usize,
    prune_logit: f64,
    record: bool,
}

impl QueryContext<'_> {
    /// Query `item` = (k, i) ↦ k · considered + i: pair i of the considered ones at step k + 1.
    fn run(&self, vis: &mut Visibility, item: usize) -> Outcome {
        let (k, ai) = (item / self.considered, item % self.considered);
        let pi = self.active.map_or(ai, |a| a[ai]);
        if self.mask.is_some_and(|m| !m[pi]) {
            return Outcome::Masked;
        }
        let n = self.layout.quadrotors();
        let bodies = &self.bodies[k * n..(k + 1) * n];
        let pair = self.pairs[pi];
        let cam = match pair.observer {
            Observer::Camera(c) => self.cameras[c],
            Observer::Quadrotor(i) => bodies[i],
        };
        let obs = self.layout.entity_point(&self.means[k + 1], pair.observed);
        let q = Query {
            camera: cam,
            observed: obs,
            bodies,
            skip: [pair.observer_quadrotor().unwrap_or(NO_OCCLUDER), pair.observed_quadrotor().unwrap_or(NO_OCCLUDER)],
        };
        let npairs = self.pairs.len();
        let slope = match self.pair_slopes {
            None => self.options.slope,
            Some(s) if s.len() == npairs => s[pi],
            Some(s) => s[(k % (s.len() / npairs)) * npairs + pi],
        };
        let prune_sd = self.prune_logit / slope;
        let sd = vis.signed_distance(&q, self.options.occlusion, prune_sd);
        let polygon = sd.path == SdPath::Polygon || sd.path == SdPath::FullyShadowed;
        if sd.path == SdPath::Pruned || sd.value > prune_sd {
            return Outcome::Pruned { polygon };
        }
        let rel = obs - cam;
        let mut delta = smooth_availability(sd.value, slope);
        // δ = σ(−s·sd)·ρ with the footprint factor ρ (MODEL.md §11.6), or ρ = 1.
        let footprint = if k < self.options.footprint_steps {
            footprint_log_ratio(vis.frustum(), rel, slope, self.options.slope)
        } else {
            None
        };
        let ratio = footprint.map_or(1.0, |(ln_ratio, _)| ln_ratio.exp());
        delta *= ratio;
        let d = rel.norm();
        let r = self.noise.variance(d);
        let w = delta * delta / r;
        let mut rec = Record {
            step: k + 1,
            pair,
            w,
            dw_dd: 0.0,
            dw_dsd: 0.0,
            dd_dobs: Vector3::zeros(),
            sd_grad: SdGradient {
                camera: Vector3::zeros(),
                observed: Vector3::zeros(),
                occluders: [(NO_OCCLUDER, Vector3::zeros()); 2],
            },
            delta,
            ddelta: 0.0,
            ddelta_rel: Vector3::zeros(),
            dw_drel: Vector3::zeros(),
        };
        if self.record && w > 0.0 {
            let ddelta = ratio * smooth_availability_derivative(sd.value, slope);
            rec.sd_grad = vis.gradient(&sd, &q);
            rec.dw_dd = -delta * delta * self.noise.variance_derivative(d) / (r * r);
            rec.dw_dsd = 2.0 * delta * ddelta / r;
            rec.dd_dobs = if d > 0.0 { rel / d } else { Vector3::zeros() };
            rec.ddelta = ddelta;
            if let Some((_, g)) = footprint {
                rec.ddelta_rel = g * delta;
                rec.dw_drel = rec.ddelta_rel * (2.0 * delta / r);
            }
        }
        Outcome::Measured { polygon, visible: sd.visible(), rec }
    }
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

    /// Screens the pairs once for the plans from `mean0` over `steps` steps with every control
    /// component in [−`u_max`, `u_max`] (MODEL.md §13.1): keeps a pair only if the lower bound
    /// of its signed distance over everything those controls can reach comes below its pruning
    /// distance at some step. Until the next call (or [`Self::clear_screening`]) the forward
    /// pass considers only the kept pairs; for controls in the box its results are exactly
    /// those of the full pass. Needs the slopes of the plan ([`Self::set_pair_slopes`]) to be
    /// set first. Returns the number of pairs kept. Cost O(n log n + candidates · steps).
    pub fn screen(&mut self, mean0: &DVector<f64>, steps: usize, u_max: f64) -> usize {
        use crate::geometry::screening::{QuadrotorIndex, candidate_radius, signed_distance_lower_bound};
        let layout = self.model.layout;
        let n = layout.quadrotors();
        let cams = self.model.measurement.cameras().to_vec();
        let npairs = self.pairs.len();
        let frustum = *self.visibility.frustum();
        let above = self.visibility.above_camera();
        let prune_logit = signed_distance_for_availability(self.options.prune_delta, 1.0);
        if !(prune_logit.is_finite() && steps > 0) || npairs < SCREENING_MIN_PAIRS {
            // No pruning (prune_delta = 0): every pair can matter. A small team: screening
            // would cost more than the pairs it saves (it changes no result either way).
            self.active = None;
            return npairs;
        }
        let slope = |pi: usize, k: usize| match &self.pair_slopes {
            None => self.options.slope,
            Some(s) if s.len() == npairs => s[pi],
            Some(s) => s[((k - 1) % (s.len() / npairs)) * npairs + pi],
        };
        let min_slope = match &self.pair_slopes {
            None => self.options.slope,
            Some(s) => s.iter().copied().fold(f64::INFINITY, f64::min),
        };
        // The target's predicted points (they do not depend on the controls); the quadrotors
        // stay where they are under zero controls.
        let quads: Vec<Vector3<f64>> = (0..n).map(|i| layout.quad_position(mean0, i)).collect();
        let mut m = mean0.clone();
        let zero = vec![Vector3::zeros(); n];
        let mut target = Vec::with_capacity(steps + 1);
        target.push(layout.entity_point(&m, Entity::Target));
        for _ in 0..steps {
            self.model.dynamics.predict_mean_in_place(&mut m, &zero);
            target.push(layout.entity_point(&m, Entity::Target));
        }
        let rho = |k: usize| k as f64 * self.model.dynamics.dt * u_max * 3f64.sqrt();
        let keeps = |pi: usize, rel: &dyn Fn(usize) -> Vector3<f64>, movers: f64| {
            (1..=steps).any(|k| {
                signed_distance_lower_bound(&frustum, above, rel(k), movers * rho(k)) <= prune_logit / slope(pi, k)
            })
        };
        let mut active = Vec::new();
        for (c, cam) in cams.iter().enumerate() {
            let base = c * (n + 1);
            for (j, q) in quads.iter().enumerate() {
                if keeps(base + j, &|_| q - cam, 1.0) {
                    active.push(base + j);
                }
            }
            if keeps(base + n, &|k| target[k] - cam, 0.0) {
                active.push(base + n);
            }
        }
        let index = QuadrotorIndex::new(&quads);
        let (prune_max, reach) = (prune_logit / min_slope, 2.0 * rho(steps));
        let radius = candidate_radius(&frustum, prune_max, reach);
        // Under the depth rule a point that may be at or above the observer's altitude has only
        // the depth term, whatever its horizontal distance: the altitude band of that case, by
        // binary search. Under the apex rule the radius covers it.
        let band = above == AboveCamera::Depth;
        let mut by_altitude: Vec<(f64, usize)> = quads.iter().enumerate().map(|(j, q)| (q.z, j)).collect();
        by_altitude.sort_by(|a, b| a.0.total_cmp(&b.0));
        let mut candidates = std::mem::take(&mut self.candidates);
        for (i, qi) in quads.iter().enumerate() {
            let base = cams.len() * (n + 1) + i * n;
            index.within(*qi, radius, &mut candidates);
            let (lo, hi) = (qi.z - reach, qi.z + prune_max + reach - frustum.near);
            if band && lo <= hi {
                let start = by_altitude.partition_point(|a| a.0 < lo);
                let end = by_altitude.partition_point(|a| a.0 <= hi);
                candidates.extend(by_altitude[start..end].iter().map(|a| a.1));
                candidates.sort_unstable();
                candidates.dedup();
            }
            for &j in candidates.iter().filter(|&&j| j != i) {
                let pi = base + if j < i { j } else { j - 1 };
                if keeps(pi, &|_| quads[j] - qi, 2.0) {
                    active.push(pi);
                }
            }
            if keeps(base + n - 1, &|k| target[k] - qi, 1.0) {
                active.push(base + n - 1);
            }
        }
        self.candidates = candidates;
        let kept = active.len();
        debug_assert!(active.windows(2).all(|w| w[0] < w[1]), "ascending pair order");
        self.active = Some(active);
        kept
    }

    /// Considers every pair again (undoes [`Self::screen`]).
    pub fn clear_screening(&mut self) {
        self.active = None;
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

    /// Fills `outcomes` with the signed-distance queries of steps 1…h (step-major), on
    /// `options.threads` threads when there are at least [`PARALLEL_MIN_QUERIES`].
    fn run_queries(&mut self, h: usize, considered: usize, prune_logit: f64, record: bool) {
        let items = h * considered;
        self.outcomes.clear();
        self.outcomes.resize(items, Outcome::Masked);
        let ctx = QueryContext {
            layout: self.model.layout,
            cameras: self.model.measurement.cameras(),
            pairs: &self.pairs,
            active: self.active.as_deref(),
            mask: self.mask.as_deref(),
            pair_slopes: self.pair_slopes.as_deref(),
            options: &self.options,
            noise: self.model.measurement.noise,
            means: &self.means,
            bodies: &self.bodies,
            considered,
            prune_logit,
            record,
        };
        // (Asking rayon for its pool size starts the pool: only for large problems.)
        let threads = match self.options.threads {
            _ if items < PARALLEL_MIN_QUERIES => 1,
            0 => rayon::current_num_threads(),
            t => t,
        };
        if threads <= 1 {
            for (item, o) in self.outcomes.iter_mut().enumerate() {
                *o = ctx.run(&mut self.visibility, item);
            }
            return;
        }
        use rayon::prelude::*;
        while self.workers.len() < threads {
            self.workers.push(self.visibility.clone());
        }
        let chunk = items.div_ceil(threads);
        self.outcomes.par_chunks_mut(chunk).zip(self.workers.par_iter_mut()).enumerate().for_each(|(c, (out, vis))| {
            for (j, o) in out.iter_mut().enumerate() {
                *o = ctx.run(vis, c * chunk + j);
            }
        });
    }

    /// Applies the pending measurements of horizon step `k + 1` one rank-3 update at a time;
    /// with `record`, puts each M = Σ'Hᵀ on the tape.
    fn sequential_updates(&mut self, k: usize, record: bool) -> Result<(), EstimationError> {
        let dim = self.model.layout.dim();
        let n = self.model.layout.quadrotors();
        for idx in 0..self.pending.len() {
            let Pending { pair, w, record: ri } = self.pending[idx];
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
                let col = self.tape_used;
                if self.tape.ncols() < col + 3 {
                    // Grow geometrically from room for ~8 updates per quadrotor and step
                    // (most pairs are pruned; reserving every pair would be n² columns).
                    let h = self.means.len().saturating_sub(1).max(1);
                    let cols = (col + 3).max(2 * self.tape.ncols()).max(3 * 8 * n.max(1) * h);
                    self.tape.resize_mut(dim, cols, 0.0);
                }
                // M = Σ' Hᵀ = K / w.
                self.tape.view_mut((0, col), (dim, 3)).copy_from(&self.p);
                self.tape.view_mut((0, col), (dim, 3)).scale_mut(1.0 / w);
                self.tape_cols[ri] = col;
                self.tape_used += 3;
            }
        }
        self.step_info.push(None);
        Ok(())
    }

    /// Applies every pending measurement of horizon step `k + 1` at once in information form,
    /// Σ' = (Σ⁻¹ + Σ_m w_m H_mᵀ H_m)⁻¹, keeping Σ⁻¹ and Σ' for the adjoint.
    fn information_update(&mut self, k: usize) -> Result<(), EstimationError> {
        let dim = self.model.layout.dim();
        if self.info.len() <= self.info_used {
            self.info.push((DMatrix::zeros(dim, dim), DMatrix::zeros(dim, dim)));
        }
        let slot = self.info_used;
        let (mut prior_inv, mut post) = std::mem::take(&mut self.info[slot]);
        if prior_inv.nrows() != dim {
            prior_inv = DMatrix::zeros(dim, dim);
            post = DMatrix::zeros(dim, dim);
        }
        let not_pd = |what: &str| EstimationError::NotPositiveDefinite {
            stage: format!("the planner's {what} at horizon step {} (information form)", k + 1),
        };
        // The first step's prediction does not depend on the controls (only the means do): every
        // evaluation of one plan inverts the same matrix, so its inverse is kept.
        match &mut self.first_prior {
            Some((cov, inv)) if k == 0 && *cov == self.cov => prior_inv.copy_from(inv),
            cache => {
                spd_inverse(&self.cov, &mut prior_inv).ok_or_else(|| not_pd("prediction"))?;
                if k == 0 {
                    *cache = Some((self.cov.clone(), prior_inv.clone()));
                }
            }
        }
        // The information matrix Σ⁻¹ + Σ_m w_m H_mᵀ H_m, built in `post`.
        post.copy_from(&prior_inv);
        for m in &self.pending {
            let hj = self.model.measurement.jacobian(m.pair);
            for a in 0..3 {
                for (c1, s1) in hj.row_entries(a) {
                    for (c2, s2) in hj.row_entries(a) {
                        post[(c1, c2)] += m.w * s1 * s2;
                    }
                }
            }
        }
        spd_inverse(&post, &mut self.cov).ok_or_else(|| not_pd("update"))?;
        symmetrize(&mut self.cov);
        post.copy_from(&self.cov);
        self.info[slot] = (prior_inv, post);
        self.step_info.push(Some(slot));
        self.info_used += 1;
        Ok(())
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
        let block = match self.options.target_block {
            TargetBlock::Full => 4,
            TargetBlock::Position => 2,
        };
        self.position_grad.clear();
        self.position_grad.resize((h + 1) * n, Vector3::zeros());
        let weighted = |w: &[f64], k: usize| w.get(k).is_some_and(|&v| v != 0.0);
        let rank: usize = (1..=h)
            .map(|k| if weighted(weights, k) { block } else { 0 } + if weighted(quad_weights, k) { 3 * n } else { 0 })
            .sum();
        let dim = layout.dim();
        let low_rank = match self.options.adjoint {
            AdjointForm::Dense => false,
            AdjointForm::LowRank => true,
            AdjointForm::Auto => dim >= LOW_RANK_MIN_DIM && rank * LOW_RANK_DIM_PER_COLUMN <= dim,
        };
        if low_rank {
            self.backward_low_rank(weights, quad_weights, block, rank);
        } else {
            self.backward_dense(weights, quad_weights, block);
        }
        if !miss_weights.is_empty() {
            self.coverage_gradient(miss_weights);
        }
        &self.position_grad
    }

    /// The adjoint pass with Λ dense ([`AdjointForm::Dense`]).
    fn backward_dense(&mut self, weights: &[f64], quad_weights: &[f64], block: usize) {
        let layout = self.model.layout;
        let (n, t, h) = (layout.quadrotors(), layout.target(), self.means.len() - 1);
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
            if let Some(slot) = self.step_info[k - 1] {
                // Information-form step: with B = Σ' Λ Σ', ∂J/∂w_m = −tr(H_m B H_mᵀ) and
                // Λ ← Σ⁻¹ B Σ⁻¹ (from dΣ' = Σ'Σ⁻¹ dΣ Σ⁻¹Σ' − Σ' dY Σ', Y = Σ_m w_m H_mᵀH_m).
                matmul(&mut self.scratch, &self.lambda, &self.info[slot].1);
                matmul(&mut self.lambda, &self.info[slot].1, &self.scratch);
                while r > 0 && self.records[r - 1].step == k {
                    r -= 1;
                    let rec = self.records[r];
                    let hj = self.model.measurement.jacobian(rec.pair);
                    let mut hbh = 0.0;
                    for a in 0..3 {
                        for (c1, s1) in hj.row_entries(a) {
                            for (c2, s2) in hj.row_entries(a) {
                                hbh += s1 * s2 * self.lambda[(c1, c2)];
                            }
                        }
                    }
                    self.accumulate(k, &rec, -hbh);
                }
                matmul(&mut self.scratch, &self.lambda, &self.info[slot].0);
                matmul(&mut self.lambda, &self.info[slot].0, &self.scratch);
                symmetrize(&mut self.lambda);
            }
            while r > 0 && self.records[r - 1].step == k {
                r -= 1;
                let rec = self.records[r];
                let m = self.tape.view((0, self.tape_cols[r]), (dim, 3));
                // P = Λ M, ∂J/∂w = −tr(Mᵀ Λ M).
                self.p.gemm(1.0, &self.lambda, &m, 0.0);
                let tm = Matrix3::from_fn(|a, b| m.column(a).dot(&self.p.column(b)));
                let dj_dw = -tm.trace();
                // Λ ← (I − wMH)ᵀ Λ (I − wMH) = Λ − w HᵀPᵀ − w P H + w² Hᵀ (MᵀP) H.
                let hj = self.model.measurement.jacobian(rec.pair);
                let w = rec.w;
                debug_assert_eq!(self.p.nrows(), dim);
                for a in 0..3 {
                    for (c, s) in hj.row_entries(a) {
                        let pa = self.p.column(a);
                        let mut col = self.lambda.column_mut(c);
                        col.axpy(-w * s, &pa, 1.0);
                        // Row c, strided in the column-major storage (Λ[(c, i)] for every i).
                        let ws = w * s;
                        let row = self.lambda.as_mut_slice()[c..].iter_mut().step_by(dim);
                        for (x, &pv) in row.zip(&self.p.as_slice()[a * dim..(a + 1) * dim]) {
                            *x -= ws * pv;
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
    }

    /// The adjoint pass with Λ = L diag(s) Lᵀ ([`AdjointForm::LowRank`], MODEL.md §13.6).
    ///
    /// Every operation of the pass maps Λ to Mᵀ Λ M for some M (an update, a prediction) or
    /// adds weighted diagonal entries (the cost's weights at a step). So L ← Mᵀ L and s never
    /// changes; a weight at step k fills one more column of L with a unit vector. Columns not
    /// yet filled are zero and stay zero. `rank` is the number of columns all steps need.
    fn backward_low_rank(&mut self, weights: &[f64], quad_weights: &[f64], block: usize, rank: usize) {
        let layout = self.model.layout;
        let (n, t, h, dim) = (layout.quadrotors(), layout.target(), self.means.len() - 1, layout.dim());
        if self.low_l.ncols() != rank || self.low_l.nrows() != dim {
            self.low_l = DMatrix::zeros(dim, rank);
            self.low_q = DMatrix::zeros(dim, rank);
        } else {
            self.low_l.fill(0.0);
        }
        if self.low_t.ncols() != rank {
            self.low_t = DMatrix::zeros(3, rank);
        }
        let mut s = std::mem::take(&mut self.low_s);
        s.clear();
        let mut r = self.records.len();
        for k in (1..=h).rev() {
            let mut add = |entry: usize, weight: f64, l: &mut DMatrix<f64>| {
                l[(entry, s.len())] = 1.0;
                s.push(weight);
            };
            if weights[k] != 0.0 {
                for a in 0..block {
                    add(t + a, weights[k], &mut self.low_l);
                }
            }
            if let Some(&wq) = quad_weights.get(k).filter(|w| **w != 0.0) {
                for a in 0..3 * n {
                    add(a, wq, &mut self.low_l);
                }
            }
            if let Some(slot) = self.step_info[k - 1] {
                // Q = Σ' L: B = Σ'ΛΣ' = Q diag(s) Qᵀ, ∂J/∂w_m = −Σ_j s_j ‖H_m q_j‖², L ← Σ⁻¹ Q.
                matmul(&mut self.low_q, &self.info[slot].1, &self.low_l);
                while r > 0 && self.records[r - 1].step == k {
                    r -= 1;
                    let rec = self.records[r];
                    let hj = self.model.measurement.jacobian(rec.pair);
                    let mut hbh = 0.0;
                    for a in 0..3 {
                        for (j, &sj) in s.iter().enumerate() {
                            let hq: f64 = hj.row_entries(a).map(|(c, sc)| sc * self.low_q[(c, j)]).sum();
                            hbh += sj * hq * hq;
                        }
                    }
                    self.accumulate(k, &rec, -hbh);
                }
                matmul(&mut self.low_l, &self.info[slot].0, &self.low_q);
            }
            while r > 0 && self.records[r - 1].step == k {
                r -= 1;
                let rec = self.records[r];
                let m = self.tape.view((0, self.tape_cols[r]), (dim, 3));
                // T = Mᵀ L (3 × r): ∂J/∂w = −tr(Mᵀ Λ M) = −Σ_j s_j ‖T_j‖², L ← L − w Hᵀ T.
                self.low_t.gemm_tr(1.0, &m, &self.low_l, 0.0);
                let dj_dw = -s.iter().enumerate().map(|(j, sj)| sj * self.low_t.column(j).norm_squared()).sum::<f64>();
                let hj = self.model.measurement.jacobian(rec.pair);
                let w = rec.w;
                for a in 0..3 {
                    for (c, sc) in hj.row_entries(a) {
                        for j in 0..rank {
                            self.low_l[(c, j)] -= w * sc * self.low_t[(a, j)];
                        }
                    }
                }
                self.accumulate(k, &rec, dj_dw);
            }
            self.model.dynamics.adjoint_columns_in_place(&mut self.low_l);
        }
        self.low_s = s;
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
                self.accumulate_rel(k, &rec, rec.ddelta_rel * (-c * others));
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

    /// Adds `grad` = ∂J/∂(observed − camera) of record `rec` at step `k` (the footprint factor's
    /// path).
    fn accumulate_rel(&mut self, k: usize, rec: &Record, grad: Vector3<f64>) {
        let n = self.model.layout.quadrotors();
        let g = &mut self.position_grad[k * n..(k + 1) * n];
        if let Observer::Quadrotor(i) = rec.pair.observer {
            g[i] -= grad;
        }
        if let Entity::Quadrotor(j) = rec.pair.observed {
            g[j] += grad;
        }
    }

    fn accumulate(&mut self, k: usize, rec: &Record, dj_dw: f64) {
        if rec.dw_drel != Vector3::zeros() {
            self.accumulate_rel(k, rec, rec.dw_drel * dj_dw);
        }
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
