//! The paper's horizon cost (Eq. 6, MODEL.md §6), its analytic gradient, and the additions of the
//! `robust` planner.
//!
//! The decision vector z = [v_0, …, v_{m−1}] holds m control blocks (each v_j = [u_1, …, u_n]
//! for all quadrotors). Block j is applied for b consecutive time steps (`block_steps`; b = 1
//! for the paper's planner), so the plan looks H = m·b steps ahead and u_k = v_⌊k/b⌋:
//!
//! ```text
//! J(z) = Σ_{k=0}^{H−1} [ α τ_k + β c_coll(x_k) + γ ‖u_k‖² ] + α τ_H + β c_coll(x_H) + α w_reach s_tr tr_ref R(x_H)
//! τ_k  = s_tr · tr(C Σ_k) + w_loc · s_tr · (1/n) Σ_i tr(Σ_{p_i}(k)) + w_cov · s_tr · tr_ref · P_miss(k)
//! c_coll(x) = Σ_{i<j} max(d_max − ‖p_j − p_i‖², 0)
//! ```
//!
//! where x_k, Σ_k come from [`BeliefPropagator`] (maximum-likelihood means, smooth-availability
//! updates) and C selects the target block. s_tr = 1 reproduces the paper (`trace_scaling =
//! "raw"`); the scale-free cost uses s_tr = τ_ref / tr_ref (see
//! [`occtrack_core::estimation::reference`]). The last two terms are the `robust` planner's
//! (w_loc = w_cov = 0 otherwise): the team's mean position variance, and the probability that no
//! observer sees the target, P_miss(k) = Π_o (1 − δ_o(k)) for k ≥ 1, priced at w_cov reference
//! traces. R is `robust`'s reach term ([`reach_cost`], w_reach = 0 otherwise): how far the
//! target's predicted position lies outside each quadrotor's footprint at the last step. With
//! `smooth_collision` (`robust`'s default) c_coll(x) = Σ_{i<j} max(d_max − ‖p_j − p_i‖², 0)²/d_max
//! ([`smooth_collision_cost`]).
//!
//! The means are p_i(k) = p_i(0) + Δt Σ_{l<k} u_i(l), so
//! ∂J/∂u_i(l) = 2γ u_i(l) + Δt Σ_{k>l} ∂J/∂p_i(k) and ∂J/∂v_i(j) is the sum of ∂J/∂u_i(l) over
//! the steps l of block j; the trace part of ∂J/∂p comes from the propagator's adjoint, the
//! collision and reach parts in closed form.
//!
//! **Uncertainty-aware availability** (`robust`): with the relative position of a pair
//! uncertain, the expected availability E[σ(−s·sd)] over sd ~ N(sd̄, σ²) is close to the
//! sigmoid at a flatter slope (the probit approximation, MacKay, "The evidence framework
//! applied to classification networks", Neural Computation 4(5), 1992, DOI
//! 10.1162/neco.1992.4.5.720): s_eff = s / √(1 + π s² σ²/8). σ²(k) is the largest eigenvalue of
//! the horizontal block of the pair's relative-position covariance predicted k steps ahead
//! without measurements (where the pair will be relative to each other, given what is known
//! now): the planning-time covariance plus the open-loop growth of the target block under its
//! constant-velocity model and k steps of motion noise per quadrotor of the pair (cross
//! covariances are kept at their planning-time value). sd is a distance, of unit gradient, and
//! depends on the horizontal offset from the footprint's edges. s_eff is a constant of one
//! planning step, so the gradient stays exact for the cost it defines.

use nalgebra::{DMatrix, Matrix2, Vector3};
use occtrack_core::Scenario;
use occtrack_core::error::EstimationError;
use occtrack_core::estimation::{
    Belief, BeliefPropagator, PropagationOptions, PropagationStats, reference_target_trace,
};
use occtrack_core::geometry::{OcclusionMode, Visibility};
use occtrack_core::model::{Actuation, ActuatorState, Entity, JointModel, Observer, Pair, StateLayout};
use occtrack_core::settings::{TargetObjective, TraceScaling};

use crate::DecisionLayout;

/// The pair freezing (MODEL.md §13.8) runs only when the screening keeps at least this many
/// pairs: below, the queries it saves cost less than the ranking.
pub const FREEZE_MIN_PAIRS: usize = 1000;

/// Weights of the cost terms.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CostWeights {
    /// α, on the target covariance trace.
    pub alpha: f64,
    /// β, on the collision cost.
    pub beta: f64,
    /// γ, on the control effort.
    pub gamma: f64,
    /// d_max, the squared distance below which the collision cost acts, m².
    pub d_max: f64,
    /// s_tr, the factor the traces are multiplied by before α (1: the paper's raw trace).
    pub trace_scale: f64,
    /// w_loc, the weight of the team's mean position variance relative to the target trace.
    pub localization: f64,
    /// w_cov, the price of P_miss = 1 (nobody sees the target) in reference traces.
    pub coverage: f64,
    /// w_reach, the price of the target's predicted position lying 1 m outside a quadrotor's
    /// footprint at the end of the look-ahead, in reference traces per m² (see [`reach_cost`]).
    pub reach: f64,
    /// tr_ref, the scenario's reference trace.
    pub reference: f64,
}

impl CostWeights {
    /// The weights of a scenario's `[planner]` section (no localization term).
    pub fn from_scenario(s: &Scenario) -> Self {
        let reference = reference_target_trace(s);
        let trace_scale = match s.planner.trace_scaling {
            TraceScaling::Raw => 1.0,
            TraceScaling::Reference => s.planner.reference_trace / reference,
        };
        Self {
            alpha: s.planner.alpha,
            beta: s.planner.beta,
            gamma: s.planner.gamma,
            d_max: s.planner.d_max,
            trace_scale,
            localization: 0.0,
            coverage: 0.0,
            reach: 0.0,
            reference,
        }
    }

    /// The weights of the `robust` planner: the paper's, with the effort scaled by
    /// `robust.effort_scale` and the localization, coverage and reach terms of `[robust]`.
    pub fn robust(s: &Scenario) -> Self {
        let r = &s.robust;
        let paper = Self::from_scenario(s);
        Self {
            gamma: paper.gamma * r.effort_scale,
            localization: r.localization_weight,
            coverage: r.coverage_weight,
            reach: r.reach_weight,
            ..paper
        }
    }
}

/// How the plan is parameterised beyond the paper's one control per step, and how
/// availability treats uncertainty.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CostOptions {
    /// Occlusion reasoning on or off.
    pub occlusion: OcclusionMode,
    /// b: each decision block is held for this many steps (1: the paper).
    pub block_steps: usize,
    /// Uncertainty-aware availability (per-pair probit slopes) on or off.
    pub uncertain_availability: bool,
    /// Footprint-aware availability at the first this many steps (0: off; see
    /// [`occtrack_core::geometry::footprint_log_ratio`]).
    pub footprint_steps: usize,
    /// The collision term as a squared hinge, max(d_max − ‖Δp‖², 0)²/d_max per pair
    /// ([`smooth_collision_cost`]), instead of the paper's hinge.
    pub smooth_collision: bool,
}

impl CostOptions {
    /// The paper's cost: one control per step, δ at the mean.
    pub fn paper(occlusion: OcclusionMode) -> Self {
        Self { occlusion, block_steps: 1, uncertain_availability: false, footprint_steps: 0, smooth_collision: false }
    }

    /// The `robust` planner's options from `[robust]` (occlusions on).
    pub fn robust(s: &Scenario) -> Self {
        let r = &s.robust;
        Self {
            occlusion: OcclusionMode::Occluding,
            block_steps: r.block_steps,
            uncertain_availability: r.uncertain_availability,
            footprint_steps: if r.footprint_availability { r.footprint_steps } else { 0 },
            smooth_collision: r.smooth_collision,
        }
    }
}

/// A cost evaluation failed (non-finite belief or controls, see
/// [`BeliefPropagator::forward`]).
pub type CostError = EstimationError;

/// Evaluates J and ∇J for one team size and horizon; holds the propagation workspace.
#[derive(Debug, Clone)]
pub struct HorizonCost {
    prop: BeliefPropagator,
    weights: CostWeights,
    options: CostOptions,
    n: usize,
    blocks: usize,
    dt: f64,
    controls: Vec<Vector3<f64>>,
    trace_weights: Vec<f64>,
    /// With several targets and `planner.target_objective = "worst"`: the smooth maximum's
    /// temperature T in cost units (else `None`: the sum), and the weights ∂J/∂tr_kj of the
    /// last evaluation that the adjoint takes in place of `trace_weights`.
    worst_temperature: Option<f64>,
    worst_weights: Vec<f64>,
    worst_scratch: Vec<f64>,
    quad_weights: Vec<f64>,
    miss_weights: Vec<f64>,
    /// w_reach·α·s_tr·tr_ref (0: off) and the footprint geometry it measures against.
    reach: f64,
    footprint: Footprint,
    /// Each quadrotor's rectangle while the team searches ([`HorizonCost::set_aims`]); empty:
    /// every quadrotor aims at the target's predicted position.
    aims: Vec<Aim>,
    /// The quadrotor drawn into a fixed camera's useful range and that range
    /// ([`HorizonCost::set_anchor`]), priced with the reach term's weight.
    anchor: Option<(usize, AnchorRegion)>,
    reach_value: f64,
    traces: Vec<f64>,
    quad_traces: Vec<f64>,
    miss: Vec<f64>,
    sigma_q2: f64,
    /// Number of targets m.
    targets: usize,
    /// Per target: its motion alone (no quadrotor), to predict its block's covariance; its
    /// block of V Q Vᵀ; and its block predicted over the look-ahead.
    target_motion: Vec<occtrack_core::model::Dynamics>,
    target_q: Vec<DMatrix<f64>>,
    target_p: Vec<DMatrix<f64>>,
    /// Per target, the largest eigenvalue of its position covariance's growth at each step of
    /// the look-ahead (the slopes' preparation).
    target_growth: Vec<f64>,
    target_p0: Vec<nalgebra::Matrix2<f64>>,
    positions: Vec<Vector3<f64>>,
    position_grad: Vec<Vector3<f64>>,
    suffix: Vec<Vector3<f64>>,
    slopes: Vec<f64>,
    base_variances: Vec<f64>,
    evaluations: usize,
    u_max: f64,
    screening: bool,
    screened: usize,
    /// ε of the pair freezing (MODEL.md §13.8; 0: off), whether the next evaluation with a
    /// gradient freezes, and the pairs it left live.
    freeze_tolerance: f64,
    freeze_pending: bool,
    live: usize,
    /// How the quadrotors' velocities follow the commands (MODEL.md §2.1), the team's actuator
    /// state at the start of the plan ([`HorizonCost::set_actuator`]), and the velocities the
    /// commands make them fly with their gradients (unused with immediate actuation).
    actuation: Actuation,
    actuator: ActuatorState,
    flown: Vec<Vector3<f64>>,
    flown_grad: Vec<Vector3<f64>>,
    command_grad: Vec<Vector3<f64>>,
}

/// The footprint of a down-looking camera on the ground, as [`reach_cost`] uses it: half-widths
/// `tan_x·z` and `tan_y·z` at altitude z, up to the far plane (higher, it sees nothing more).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Footprint {
    /// tan(fov_x/2).
    pub tan_x: f64,
    /// tan(fov_y/2).
    pub tan_y: f64,
    /// The far plane, m.
    pub far: f64,
}

impl Footprint {
    /// The footprint of a scenario's `[sensor]`.
    pub fn from_scenario(s: &Scenario) -> Self {
        let half = |deg: f64| (0.5 * deg.to_radians()).tan();
        Self { tan_x: half(s.sensor.fov_x_deg), tan_y: half(s.sensor.fov_y_deg), far: s.sensor.far }
    }
}

/// A rectangle of the ground that one quadrotor's footprint should cover: `centre ± half`
/// (half-widths ≥ 0). The reach term aims every quadrotor at the target's predicted position
/// (`half` = 0) while the team tracks, and each quadrotor at its share of the target's
/// uncertainty while the team searches ([`crate::search`], MODEL.md §11.6).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Aim {
    /// The rectangle's centre on the ground, m.
    pub centre: nalgebra::Vector2<f64>,
    /// Its half-widths along x and y, m.
    pub half: nalgebra::Vector2<f64>,
}

impl Aim {
    /// A point of the ground (half-widths 0).
    pub fn point(centre: nalgebra::Vector2<f64>) -> Self {
        Self { centre, half: nalgebra::Vector2::zeros() }
    }
}

/// The reach cost of quadrotor positions `positions` against a ground point `target` (the
/// target's predicted mean at the end of the look-ahead), and, if `grad` is given, its gradient
/// added into `grad` scaled by `scale`:
///
/// R = Σ_i e_x,i² + e_y,i²,  e_x = max(|x_i − x_t| − tan_x·ẑ_i, 0), e_y likewise,
/// ẑ = min(max(z, 0), far),
///
/// the squared horizontal distance by which the point lies outside quadrotor i's footprint
/// (whose growth stops at the far plane, beyond which a camera sees nothing). It is zero
/// wherever the point is under the footprint and is continuously differentiable except at
/// ẑ's two kinks (z = 0, z = far), where its z-derivative jumps. It stands for what the short
/// look-ahead cannot see: a quadrotor whose footprint is metres from the target has no availability gradient (every
/// sigmoid is flat there) and no reason to move; this one draws it towards the target and up
/// (a wider footprint), until the trace term takes over. It is [`reach_cost_to`] with every
/// quadrotor aimed at the point.
pub fn reach_cost(
    positions: &[Vector3<f64>],
    target: nalgebra::Vector2<f64>,
    fp: Footprint,
    grad: Option<(&mut [Vector3<f64>], f64)>,
) -> f64 {
    reach_terms(positions, |_| Aim::point(target), fp, grad)
}

/// The reach cost of quadrotor i against its own rectangle `aims[i]` (one per position), and,
/// if `grad` is given, its gradient added into `grad` scaled by `scale`:
///
/// R = Σ_i Σ_{c ∈ {x, y}} max(d_c + r_c − a_c, 0)² + max(−d_c + r_c − a_c, 0)²,
/// d_c = p_i,c − centre_c, a_c = tan_c·ẑ_i, r_c = half_c,
///
/// the squared distances by which each edge of the rectangle lies outside the footprint. With
/// r = 0 it is [`reach_cost`] (the two terms are that cost's two signs of d); with r > a both
/// terms are active and their sum, 2d² + 2(r − a)², stays continuously differentiable at d = 0,
/// where a single term in |d| would have a kink.
pub fn reach_cost_to(
    positions: &[Vector3<f64>],
    aims: &[Aim],
    fp: Footprint,
    grad: Option<(&mut [Vector3<f64>], f64)>,
) -> f64 {
    assert_eq!(aims.len(), positions.len(), "one aim per quadrotor");
    reach_terms(positions, |i| aims[i], fp, grad)
}

/// The edges' excesses (e₊, e₋) = (max(d + r − a, 0), max(−d + r − a, 0)) of one axis.
fn edge_excess(d: f64, r: f64, a: f64) -> (f64, f64) {
    ((d + r - a).max(0.0), (-d + r - a).max(0.0))
}

fn reach_terms(
    positions: &[Vector3<f64>],
    aim: impl Fn(usize) -> Aim,
    fp: Footprint,
    mut grad: Option<(&mut [Vector3<f64>], f64)>,
) -> f64 {
    let mut c = 0.0;
    for (i, p) in positions.iter().enumerate() {
        let a = aim(i);
        let (dx, dy) = (p.x - a.centre.x, p.y - a.centre.y);
        let z = p.z.clamp(0.0, fp.far);
        let (xp, xm) = edge_excess(dx, a.half.x, fp.tan_x * z);
        let (yp, ym) = edge_excess(dy, a.half.y, fp.tan_y * z);
        c += xp * xp + xm * xm + yp * yp + ym * ym;
        if let Some((g, scale)) = grad.as_mut() {
            let dz = if p.z > 0.0 && p.z < fp.far { -fp.tan_x * (xp + xm) - fp.tan_y * (yp + ym) } else { 0.0 };
            g[i] += Vector3::new(xp - xm, yp - ym, dz) * (2.0 * *scale);
        }
    }
    c
}

/// Where a fixed camera measures a quadrotor well: inside its frustum, at depths (below the
/// camera) in [`depth_lo`, `depth_hi`], within `shrink` of the frustum's half-widths there.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AnchorRegion {
    /// The camera's position, m.
    pub camera: Vector3<f64>,
    /// The shallowest and deepest depth, m.
    pub depth_lo: f64,
    /// See `depth_lo`.
    pub depth_hi: f64,
    /// tan(fov_x/2)·shrink and tan(fov_y/2)·shrink: the half-widths per metre of depth.
    pub tan_x: f64,
    /// See `tan_x`.
    pub tan_y: f64,
}

impl AnchorRegion {
    /// The region of fixed camera `camera` for a scenario's `[sensor]`: depths from 0.1 m
    /// below its near plane to `robust.anchor_depth` (at least 0.1 m more), within 0.8 of the
    /// frustum's half-widths (so that the quadrotor is inside, not at the edge).
    pub fn from_scenario(s: &Scenario, camera: Vector3<f64>) -> Self {
        let fp = Footprint::from_scenario(s);
        let depth_lo = s.sensor.near + 0.1;
        Self {
            camera,
            depth_lo,
            depth_hi: s.robust.anchor_depth.max(depth_lo + 0.1),
            tan_x: 0.8 * fp.tan_x,
            tan_y: 0.8 * fp.tan_y,
        }
    }

    /// The active excesses at position `p` with their gradients in p: each is linear there, so
    /// A = Σ e² has the Gauss–Newton Hessian 2 Σ g gᵀ, exact where no excess changes sign.
    fn excesses(&self, p: &Vector3<f64>) -> impl Iterator<Item = (f64, Vector3<f64>)> {
        let c = self.camera;
        let depth = c.z - p.z;
        // Above the camera the frustum has no width (and the depth terms are large).
        let (wx, wy, slope) = if depth > 0.0 { (self.tan_x * depth, self.tan_y * depth, 1.0) } else { (0.0, 0.0, 0.0) };
        let (dx, dy) = (p.x - c.x, p.y - c.y);
        let (xp, xm) = edge_excess(dx, 0.0, wx);
        let (yp, ym) = edge_excess(dy, 0.0, wy);
        // ∂w/∂z = −tan·slope, so ∂(±d − w)/∂z = +tan·slope.
        [
            (xp, Vector3::new(1.0, 0.0, self.tan_x * slope)),
            (xm, Vector3::new(-1.0, 0.0, self.tan_x * slope)),
            (yp, Vector3::new(0.0, 1.0, self.tan_y * slope)),
            (ym, Vector3::new(0.0, -1.0, self.tan_y * slope)),
            ((self.depth_lo - depth).max(0.0), Vector3::new(0.0, 0.0, 1.0)),
            ((depth - self.depth_hi).max(0.0), Vector3::new(0.0, 0.0, -1.0)),
        ]
        .into_iter()
        .filter(|(e, _)| *e > 0.0)
    }
}

/// The anchor cost of a quadrotor at `p` against `region`, and, if `grad` is given, its gradient
/// added into `grad` scaled by `scale`:
///
/// A = Σ_c max(|p_c − c_c| − tan_c·d, 0)² + max(d_lo − d, 0)² + max(d − d_hi, 0)²,
/// d = c_z − p_z (the depth below the camera), c ∈ {x, y}, the |·| as two one-sided edges,
///
/// the squared distances by which the quadrotor lies outside the region: zero inside, and
/// continuously differentiable (each term is a squared hinge of a linear function). It stands
/// for what the short look-ahead cannot see: a team whose common translation no fixed camera
/// fixes drifts together, and the sigmoid availability of a camera metres away gives no gradient
/// towards it (docs/MODEL.md §11.6).
pub fn anchor_cost(p: &Vector3<f64>, region: &AnchorRegion, grad: Option<(&mut Vector3<f64>, f64)>) -> f64 {
    let mut c = 0.0;
    let mut g = Vector3::zeros();
    for (e, de) in region.excesses(p) {
        c += e * e;
        g += de * (2.0 * e);
    }
    if let Some((out, scale)) = grad {
        *out += g * scale;
    }
    c
}

/// The collision cost of one configuration and, if `grad` is given, its gradient added into
/// `grad` (one entry per quadrotor) scaled by `scale`.
pub fn collision_cost(positions: &[Vector3<f64>], d_max: f64, grad: Option<(&mut [Vector3<f64>], f64)>) -> f64 {
    pair_penalty(positions, d_max, grad, |e, scale| (e, 2.0 * scale))
}

/// The collision cost as a squared hinge, Σ_{i<j} max(d_max − ‖p_j − p_i‖², 0)²/d_max, and, if
/// `grad` is given, its gradient added into `grad` scaled by `scale` (`robust`, MODEL.md §11.6).
/// It equals the paper's hinge [`collision_cost`] at contact (d_max per pair) and has a
/// continuous gradient, zero at ‖Δp‖² = d_max, where the hinge's jumps.
pub fn smooth_collision_cost(positions: &[Vector3<f64>], d_max: f64, grad: Option<(&mut [Vector3<f64>], f64)>) -> f64 {
    if d_max <= 0.0 {
        return 0.0;
    }
    // ∂(e²/d_max)/∂p_j = −4e·Δ/d_max.
    pair_penalty(positions, d_max, grad, |e, scale| (e * e / d_max, 4.0 * e / d_max * scale))
}

/// Σ_{i<j} φ(e) over the pairs with e = d_max − ‖p_j − p_i‖² > 0, where `phi(e, scale)` gives
/// φ(e) and k = 2·scale·φ′(e) (∂e/∂p_i = 2Δ: the gradient adds k·Δ to p_i and −k·Δ to p_j).
fn pair_penalty(
    positions: &[Vector3<f64>],
    d_max: f64,
    mut grad: Option<(&mut [Vector3<f64>], f64)>,
    phi: impl Fn(f64, f64) -> (f64, f64),
) -> f64 {
    let scale = grad.as_ref().map_or(0.0, |g| g.1);
    let mut c = 0.0;
    for i in 0..positions.len() {
        for j in i + 1..positions.len() {
            let diff = positions[j] - positions[i];
            let e = d_max - diff.norm_squared();
            if e > 0.0 {
                let (value, k) = phi(e, scale);
                c += value;
                if let Some((g, _)) = grad.as_mut() {
                    let d = diff * k;
                    g[i] += d;
                    g[j] -= d;
                }
            }
        }
    }
    c
}

/// The flatter slope s/√(1 + π s² σ²/8) whose sigmoid approximates the expected sigmoid of slope
/// `slope` when the signed distance has standard deviation √`variance`.
pub fn probit_slope(slope: f64, variance: f64) -> f64 {
    slope / (1.0 + std::f64::consts::PI * slope * slope * variance.max(0.0) / 8.0).sqrt()
}

/// Covariance of the horizontal relative position (observed − observer) of `pair` under
/// `cov`. A fixed camera is known exactly; the target's point is (x, y, 0).
pub fn relative_horizontal_covariance(cov: &DMatrix<f64>, layout: &StateLayout, pair: Pair) -> Matrix2<f64> {
    let observed = match pair.observed {
        Entity::Quadrotor(j) => layout.quadrotor(j),
        Entity::Target(j) => layout.target(j),
    };
    let block = |a: usize, b: usize| cov.fixed_view::<2, 2>(a, b).into_owned();
    match pair.observer {
        Observer::Camera(_) => block(observed, observed),
        Observer::Quadrotor(i) => {
            let o = layout.quadrotor(i);
            block(observed, observed) + block(o, o) - block(observed, o) - block(o, observed)
        }
    }
}

/// Largest eigenvalue of a symmetric 2×2 matrix.
pub(crate) fn max_eigenvalue(m: &Matrix2<f64>) -> f64 {
    let (a, b, d) = (m[(0, 0)], 0.5 * (m[(0, 1)] + m[(1, 0)]), m[(1, 1)]);
    0.5 * (a + d) + (0.25 * (a - d) * (a - d) + b * b).sqrt()
}

impl HorizonCost {
    /// The paper's cost for `n` quadrotors over `horizon` steps, with or without occlusion
    /// reasoning, with the weights of `scenario.planner`.
    pub fn new(scenario: &Scenario, n: usize, horizon: usize, occlusion: OcclusionMode) -> Self {
        Self::with_options(scenario, n, horizon, CostWeights::from_scenario(scenario), CostOptions::paper(occlusion))
    }

    /// A cost with explicit weights and options; `blocks` decision blocks of
    /// `options.block_steps` steps each.
    pub fn with_options(
        scenario: &Scenario,
        n: usize,
        blocks: usize,
        weights: CostWeights,
        options: CostOptions,
    ) -> Self {
        Self::with_model(scenario, JointModel::new(scenario, n), blocks, weights, options)
    }

    /// [`Self::with_options`] for a joint model of the caller's (its team size n, and one or
    /// several targets; the rest of the scenario as `with_options` reads it). With m targets,
    /// J sums their traces, each with the trace weight (every target's trace is scale-free
    /// against the same reference), and their miss probabilities, each with the coverage
    /// weight; the reach term aims every quadrotor at the target nearest to it (MODEL.md §11.9).
    pub fn with_model(
        scenario: &Scenario,
        model: JointModel,
        blocks: usize,
        weights: CostWeights,
        options: CostOptions,
    ) -> Self {
        let (n, m) = (model.layout.quadrotors(), model.layout.targets());
        let prop_options = PropagationOptions {
            footprint_steps: options.footprint_steps,
            ..PropagationOptions::from_scenario(scenario, options.occlusion)
        };
        let steps = blocks * options.block_steps.max(1);
        let trace = weights.alpha * weights.trace_scale;
        let quad = if weights.localization > 0.0 { trace * weights.localization / n.max(1) as f64 } else { 0.0 };
        let miss = trace * weights.reference * weights.coverage;
        let reach = trace * weights.reference * weights.reach;
        let process_noise = model.dynamics.process_noise();
        let blocks_of = |j: usize| (model.layout.target(j), model.layout.target_dim(j));
        let target_q: Vec<DMatrix<f64>> = (0..m)
            .map(|j| {
                let (t, d) = blocks_of(j);
                process_noise.view((t, t), (d, d)).into_owned()
            })
            .collect();
        let target_motion = (0..m)
            .map(|j| occtrack_core::model::Dynamics::new(0, scenario.world.dt, 0.0, &[model.dynamics.target_motion(j)]))
            .collect();
        let target_p = (0..m).map(|j| DMatrix::zeros(blocks_of(j).1, blocks_of(j).1)).collect();
        let sq = scenario.quadrotor.sigma_v * scenario.world.dt;
        let prop = BeliefPropagator::new(model, Visibility::from_scenario(scenario), prop_options);
        let pairs = prop.pairs().len();
        Self {
            prop,
            weights,
            options: CostOptions { block_steps: options.block_steps.max(1), ..options },
            n,
            blocks,
            dt: scenario.world.dt,
            controls: vec![Vector3::zeros(); n * steps],
            trace_weights: vec![trace; (steps + 1) * m],
            // One reference trace held over the look-ahead's steps costs
            // trace·tr_ref·(steps + 1) (with `raw` scaling tr_ref is still the scenario's).
            worst_temperature: (m > 1 && scenario.planner.target_objective == TargetObjective::Worst)
                .then(|| scenario.planner.worst_temperature * trace * weights.reference * (steps + 1) as f64),
            worst_weights: vec![trace; (steps + 1) * m],
            worst_scratch: Vec::with_capacity(m),
            quad_weights: if quad > 0.0 { vec![quad; steps + 1] } else { Vec::new() },
            // Step 0 is not planned.
            miss_weights: if miss > 0.0 {
                (0..(steps + 1) * m).map(|e| if e < m { 0.0 } else { miss }).collect()
            } else {
                Vec::new()
            },
            reach,
            footprint: Footprint::from_scenario(scenario),
            aims: Vec::new(),
            anchor: None,
            reach_value: 0.0,
            traces: Vec::with_capacity((steps + 1) * m),
            quad_traces: Vec::with_capacity(steps + 1),
            miss: Vec::with_capacity((steps + 1) * m),
            sigma_q2: sq * sq,
            targets: m,
            target_q,
            target_motion,
            target_p,
            target_growth: vec![0.0; m],
            target_p0: vec![nalgebra::Matrix2::zeros(); m],
            positions: Vec::with_capacity(n * (steps + 1)),
            position_grad: Vec::with_capacity(n * (steps + 1)),
            suffix: Vec::with_capacity(n),
            slopes: vec![scenario.visibility.slope; pairs * steps],
            base_variances: Vec::with_capacity(pairs),
            evaluations: 0,
            u_max: scenario.quadrotor.u_max,
            screening: scenario.planner.screening,
            screened: pairs,
            freeze_tolerance: scenario.planner.freeze_tolerance,
            freeze_pending: false,
            live: pairs,
            actuation: Actuation::from_scenario(scenario),
            actuator: Actuation::from_scenario(scenario).at_rest(n),
            flown: Vec::with_capacity(n * steps),
            flown_grad: Vec::with_capacity(n * steps),
            command_grad: Vec::with_capacity(n * steps),
        }
    }

    /// The team's actuator state at the start of the plan (velocities and queued commands,
    /// MODEL.md §2.1); `None`: at rest with hover commands queued. Only the first-order model
    /// and a latency use it.
    pub fn set_actuator(&mut self, state: Option<&ActuatorState>) {
        match state {
            Some(s) if s.velocity.len() == self.n && s.queue.len() == self.actuation.latency => {
                self.actuator.clone_from(s);
            }
            _ => self.actuator = self.actuation.at_rest(self.n),
        }
    }

    /// Number of decision variables 3·n·m (m blocks).
    pub fn dim(&self) -> usize {
        self.decision().dim()
    }

    /// The layout of its decision vector.
    pub fn decision(&self) -> DecisionLayout {
        DecisionLayout::new(self.n, self.blocks, self.options.block_steps)
    }

    /// Number of decision blocks m (the paper's horizon h when `block_steps` = 1).
    pub fn horizon(&self) -> usize {
        self.blocks
    }

    /// Steps each block is held (b).
    pub fn block_steps(&self) -> usize {
        self.options.block_steps
    }

    /// Steps looked ahead, H = m·b.
    pub fn lookahead(&self) -> usize {
        self.blocks * self.options.block_steps
    }

    /// The joint state's layout.
    pub fn layout(&self) -> &occtrack_core::model::StateLayout {
        &self.prop.model().layout
    }

    /// Number of quadrotors n.
    pub fn quadrotors(&self) -> usize {
        self.n
    }

    /// The weights in use.
    pub fn weights(&self) -> CostWeights {
        self.weights
    }

    /// The sigmoid slope in use.
    pub fn slope(&self) -> f64 {
        self.prop.options.slope
    }

    /// Changes the sigmoid slope (slope continuation).
    pub fn set_slope(&mut self, slope: f64) {
        // Frozen outcomes hold δ at the old slope.
        self.prop.thaw();
        self.prop.options.slope = slope;
    }

    /// Changes the pruning threshold on δ (0 disables pruning).
    pub fn set_prune_delta(&mut self, prune_delta: f64) {
        // Frozen outcomes were pruned at the old threshold.
        self.prop.thaw();
        self.prop.options.prune_delta = prune_delta;
    }

    /// Splits the belief propagation's covariance by axis where it can, and for teams too large
    /// for that takes the information form's inverses axis by axis (MODEL.md §13.7; on by
    /// default), or keeps it joint: the same cost and gradient to round-off (for comparisons).
    pub fn set_axis_split(&mut self, on: bool) {
        self.prop.options.axis_split = on;
    }

    /// Whether the last evaluation propagated the covariance split by axis.
    pub fn split_by_axis(&self) -> bool {
        self.prop.split_by_axis()
    }

    /// Whether the last evaluation, not split, took its information-form inverses axis by axis.
    pub fn inverses_by_axis(&self) -> bool {
        self.prop.inverses_by_axis()
    }

    /// Every (observer, observed) pair, in the order a pair mask refers to.
    pub fn pairs(&self) -> &[Pair] {
        self.prop.pairs()
    }

    /// Restricts the cost to the pairs whose mask entry is true (`None`: all pairs).
    pub fn set_pair_mask(&mut self, mask: Option<&[bool]>) {
        self.prop.set_pair_mask(mask);
    }

    /// Prepares the cost for planning from `belief`: with uncertainty-aware availability, the
    /// slope of every pair at every step becomes the probit slope of its predicted
    /// relative-position uncertainty.
    pub fn prepare(&mut self, belief: &Belief) {
        self.prepare_slopes(belief);
        // Screening needs the plan's slopes; with `planner.screening = false` every pair is
        // evaluated (the same cost, MODEL.md §13.1).
        self.screened = if self.screening {
            self.prop.screen(&belief.mean, self.lookahead(), self.u_max)
        } else {
            self.prop.pairs().len()
        };
        self.prop.thaw();
        self.live = self.screened;
        self.freeze_pending = self.freeze_tolerance > 0.0 && self.screened >= FREEZE_MIN_PAIRS;
        self.prop.rank_pairs(self.freeze_pending);
    }

    /// Replaces the target's predicted positions at steps 1, 2, … by `path` (see
    /// [`BeliefPropagator::set_target_path`]; screening must be off).
    pub fn set_target_path(&mut self, path: Option<&[nalgebra::Vector2<f64>]>) {
        self.prop.set_target_path(path);
    }

    /// Sets the pair freezing's ε (`planner.freeze_tolerance`, MODEL.md §13.8; 0: off) from the
    /// next [`Self::prepare`] on.
    pub fn set_freeze_tolerance(&mut self, tolerance: f64) {
        self.freeze_tolerance = tolerance;
    }

    /// Pairs the plan's evaluations query: those the screening kept, fewer once the pair
    /// freezing of MODEL.md §13.8 has run.
    pub fn live_pairs(&self) -> usize {
        self.live
    }

    /// Pairs kept by the last [`Self::prepare`]'s screening (all pairs without screening).
    pub fn screened_pairs(&self) -> usize {
        self.screened
    }

    /// Switches screening on or off for the next [`Self::prepare`] (off also clears it now).
    pub fn set_screening(&mut self, on: bool) {
        self.screening = on;
        if !on {
            self.prop.clear_screening();
            self.screened = self.prop.pairs().len();
        }
    }

    fn prepare_slopes(&mut self, belief: &Belief) {
        if !self.options.uncertain_availability {
            return;
        }
        let layout = &self.prop.model().layout;
        let base = self.prop.options.slope;
        let npairs = self.prop.pairs().len();
        for (j, p) in self.target_p.iter_mut().enumerate() {
            let (t, d) = (layout.target(j), layout.target_dim(j));
            p.copy_from(&belief.cov.view((t, t), (d, d)));
            self.target_p0[j] = p.fixed_view::<2, 2>(0, 0).into_owned();
        }
        // Each pair's planning-time variance once; the steps below add the growth.
        self.base_variances.clear();
        self.base_variances.extend(
            self.prop
                .pairs()
                .iter()
                .map(|&pair| max_eigenvalue(&relative_horizontal_covariance(&belief.cov, layout, pair))),
        );
        for k in 1..=self.lookahead() {
            // P ← F P Fᵀ + Q for each target block alone.
            for j in 0..self.targets {
                self.target_motion[j].transition_covariance_in_place(&mut self.target_p[j]);
                self.target_p[j] += &self.target_q[j];
                let growth = self.target_p[j].fixed_view::<2, 2>(0, 0) - self.target_p0[j];
                self.target_growth[j] = max_eigenvalue(&growth.into_owned()).max(0.0);
            }
            for (pi, &pair) in self.prop.pairs().iter().enumerate() {
                let quads = usize::from(matches!(pair.observer, Observer::Quadrotor(_)))
                    + usize::from(matches!(pair.observed, Entity::Quadrotor(_)));
                let grown = if let Entity::Target(j) = pair.observed { self.target_growth[j] } else { 0.0 };
                let var = self.base_variances[pi] + grown + quads as f64 * k as f64 * self.sigma_q2;
                self.slopes[(k - 1) * npairs + pi] = if var.is_finite() { probit_slope(base, var) } else { base };
            }
        }
        self.prop.set_pair_slopes(Some(&self.slopes));
    }

    /// The slopes of the last [`Self::prepare`]: entry `(k − 1)·pairs + p` for pair p at step
    /// k (the base slope when availability ignores uncertainty).
    pub fn pair_slopes(&self) -> &[f64] {
        &self.slopes
    }

    /// P_miss,j(k) of the last evaluation, entry k·m + j for k = 0…H and the m targets (one
    /// per step with one target).
    pub fn miss_probabilities(&self) -> &[f64] {
        &self.miss
    }

    /// The reach and anchor terms' part of the last evaluation's J (0 when off, when every
    /// footprint covers the target's predicted position and no quadrotor is drawn to an anchor
    /// it is outside of).
    pub fn reach_value(&self) -> f64 {
        self.reach_value
    }

    /// Number of evaluations since construction.
    pub fn evaluations(&self) -> usize {
        self.evaluations
    }

    /// Propagation counters of the last evaluation.
    pub fn stats(&self) -> PropagationStats {
        self.prop.stats()
    }

    /// Largest |δ − exact availability| of the last evaluation.
    pub fn max_availability_gap(&self) -> f64 {
        self.prop.max_availability_gap()
    }

    /// Target traces tr(C_j Σ_k) of the last evaluation, entry k·m + j for k = 0…H and the m
    /// targets (one per step with one target).
    pub fn traces(&self) -> &[f64] {
        &self.traces
    }

    /// Copies the means of the last propagation into `positions` and returns the cost value.
    fn value_from_propagation(&mut self) -> f64 {
        let w = self.weights;
        let n = self.n;
        let steps = self.lookahead();
        let layout = &self.prop.model().layout;
        self.positions.clear();
        for m in self.prop.means() {
            self.positions.extend((0..n).map(|i| layout.quad_position(m, i)));
        }
        let m = self.targets;
        let mut j = 0.0;
        if let Some(t) = self.worst_temperature {
            j += self.worst_trace_term(t, steps);
        }
        for k in 0..=steps {
            let trace: f64 = if self.worst_temperature.is_some() {
                0.0
            } else {
                (k * m..(k + 1) * m).map(|e| self.trace_weights[e] * self.traces[e]).sum()
            };
            j += trace + w.beta * self.collision(k);
            if let Some(q) = self.quad_weights.get(k) {
                j += q * self.quad_traces[k];
            }
            if !self.miss_weights.is_empty() {
                for e in k * m..(k + 1) * m {
                    j += self.miss_weights[e] * self.miss[e];
                }
            }
            if k < steps {
                // The effort of the velocities flown (the commands themselves in the paper's
                // model; with robots that lag, MODEL.md §2.1, what the quadrotors do).
                let flown = if self.actuation.is_immediate() { &self.controls } else { &self.flown };
                j += w.gamma * flown[k * n..(k + 1) * n].iter().map(|u| u.norm_squared()).sum::<f64>();
            }
        }
        self.reach_value =
            if self.reach > 0.0 { self.reach * self.reach_at_end(None) + self.anchor_at_end(None) } else { 0.0 };
        j + self.reach_value
    }

    /// The trace term with `target_objective = "worst"` (MODEL.md §11.9): with S_j = Σ_k w_kj
    /// tr_kj target j's weighted traces over the look-ahead, J_tr = m·T·ln((1/m) Σ_j
    /// exp(S_j/T)) (between m·mean S and m·max S, the sum when every S_j is equal), evaluated
    /// shifted by max S for range; and the adjoint's weights ∂J_tr/∂tr_kj = m·p_j·w_kj with the
    /// softmax p_j = exp(S_j/T)/Σ exp(S_l/T), into `worst_weights`.
    fn worst_trace_term(&mut self, t: f64, steps: usize) -> f64 {
        let m = self.targets;
        // S_j, then exp((S_j − max S)/T), in a buffer kept between evaluations.
        let mut e = std::mem::take(&mut self.worst_scratch);
        e.clear();
        e.extend(
            (0..m).map(|j| (0..=steps).map(|k| self.trace_weights[k * m + j] * self.traces[k * m + j]).sum::<f64>()),
        );
        let top = e.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        for v in e.iter_mut() {
            *v = ((*v - top) / t).exp();
        }
        let total: f64 = e.iter().sum();
        for k in 0..=steps {
            for (j, ej) in e.iter().enumerate() {
                self.worst_weights[k * m + j] = m as f64 * ej / total * self.trace_weights[k * m + j];
            }
        }
        self.worst_scratch = e;
        m as f64 * (top + t * (total / m as f64).ln())
    }

    /// The reach term's Hessian at the controls of the last evaluation, as the columns of V with
    /// ∇²(w·R) = V Vᵀ appended to `out` (none when the term is off or every footprint covers
    /// the target, or its rectangles). Each active edge excess e = max(±d_c + r_c − tan_c·ẑ_i, 0)
    /// (d_c = p_c,i(H) − the aim's centre, r_c its half-width: 0 for the predicted position) is
    /// linear in quadrotor i's position p_i(H) = p_i(0) + Δt Σ_l u_i(l), with gradient
    /// g = (±1, 0, −tan_c·𝟙(0 < z < far)) there, so w·e² has the exact Hessian 2w·g gᵀ in p
    /// and 2w·(bΔt)²·g gᵀ between any two control blocks of that quadrotor (b steps each):
    /// V gets the column √(2w)·bΔt·g in every block of quadrotor i. Positions and the target's
    /// predicted mean are the last propagation's.
    pub fn reach_curvature(&self, out: &mut crate::hessian::LowRank) {
        if self.reach <= 0.0 || self.prop.means().is_empty() {
            return;
        }
        let (n, b, steps) = (self.n, self.options.block_steps, self.lookahead());
        let fp = self.footprint;
        let scale = (2.0 * self.reach).sqrt() * b as f64 * self.dt;
        for (i, p) in self.positions[steps * n..].iter().enumerate() {
            let aim = self.aims.get(i).copied().unwrap_or_else(|| Aim::point(self.final_target(i)));
            let zc = p.z.clamp(0.0, fp.far);
            let inside = p.z > 0.0 && p.z < fp.far;
            for (axis, d, r, tan) in
                [(0, p.x - aim.centre.x, aim.half.x, fp.tan_x), (1, p.y - aim.centre.y, aim.half.y, fp.tan_y)]
            {
                // One column per active edge: ∂e₊/∂p_c = 1, ∂e₋/∂p_c = −1, both −tan in z.
                let (ep, em) = edge_excess(d, r, tan * zc);
                for (e, sign) in [(ep, 1.0), (em, -1.0)] {
                    if e <= 0.0 {
                        continue;
                    }
                    let mut g = [0.0, 0.0, if inside { -tan } else { 0.0 }];
                    g[axis] = sign;
                    let col = out.push_column();
                    if !self.actuation.is_immediate() {
                        let g = Vector3::from(g) * (2.0 * self.reach).sqrt();
                        self.push_lagging_directions(col, &[(i, steps, g)]);
                        continue;
                    }
                    let d = self.decision();
                    for block in 0..self.blocks {
                        for a in 0..3 {
                            col[d.index(block, i, a)] = scale * g[a];
                        }
                    }
                }
            }
        }
    }

    /// With robots that lag (MODEL.md §2.1), adds to `col` the decision-space image of
    /// position-space directions: for each (i, k, g), ∇_z(gᵀ p_i(k)), with p_i(k) moved by
    /// Δt Σ_{l<k} w_i(l) and the actuator's chain rule from the flown velocities to the commands
    /// at the last evaluation.
    fn push_lagging_directions(&self, col: &mut [f64], dirs: &[(usize, usize, Vector3<f64>)]) {
        let (n, steps, d) = (self.n, self.lookahead(), self.decision());
        let mut flown_grad = vec![Vector3::zeros(); steps * n];
        for &(i, k, g) in dirs {
            for l in 0..k.min(steps) {
                flown_grad[l * n + i] += g * self.dt;
            }
        }
        let mut command_grad = vec![Vector3::zeros(); steps * n];
        self.actuation.chain(&self.actuator, &self.controls, &self.flown, &flown_grad, &mut command_grad);
        for l in 0..steps {
            let blk = d.block_of_step(l);
            for i in 0..n {
                for a in 0..3 {
                    col[d.index(blk, i, a)] += command_grad[l * n + i][a];
                }
            }
        }
    }

    /// The collision term's value at step k of the last propagation (without β).
    fn collision(&self, k: usize) -> f64 {
        let positions = &self.positions[k * self.n..(k + 1) * self.n];
        if self.options.smooth_collision {
            smooth_collision_cost(positions, self.weights.d_max, None)
        } else {
            collision_cost(positions, self.weights.d_max, None)
        }
    }

    /// The exactly known part of ∇²J at the controls of the last evaluation ([`Self::evaluate`]
    /// or [`Self::evaluate_with_gradient`]), as columns of V with K = V Vᵀ appended to `out`:
    /// the reach and anchor terms' Hessians ([`Self::reach_curvature`],
    /// [`Self::anchor_curvature`]) and, with the smooth collision
    /// term, its Gauss–Newton part ([`Self::collision_curvature`]). It reads the positions the
    /// propagation already holds, p_i(k) = p_i(0) + Δt Σ_{l<k} u_i(l) (with robots that lag,
    /// the flown velocities w_i(l), mapped to the commands by the actuator's chain rule: the
    /// Gauss–Newton part of the first-order response, its clipping's curvature left out).
    pub fn known_curvature(&self, out: &mut crate::hessian::LowRank) {
        self.reach_curvature(out);
        self.anchor_curvature(out);
        self.collision_curvature(out);
    }

    /// The Gauss–Newton part of the smooth collision term's Hessian at z: with
    /// e = d_max − ‖Δ‖², Δ = p_j(k) − p_i(k), β e²/d_max has the Hessian
    /// (2β/d_max)(∇e ∇eᵀ + e ∇²e); the first part is positive semidefinite and kept, the
    /// second (−2e·I per pair, concave) is left to the quasi-Newton model. ∇e is −2Δ·bΔt in
    /// each block of quadrotor j before step k and +2Δ·bΔt in quadrotor i's, scaled by the
    /// number of the block's steps before k. Nothing with the paper's hinge (whose Hessian is
    /// −2β·I inside the threshold).
    pub fn collision_curvature(&self, out: &mut crate::hessian::LowRank) {
        let w = self.weights;
        if !self.options.smooth_collision || w.beta <= 0.0 || w.d_max <= 0.0 {
            return;
        }
        let (n, d, steps) = (self.n, self.decision(), self.lookahead());
        let root = (2.0 * w.beta / w.d_max).sqrt();
        for k in 1..=steps {
            let at = &self.positions[k * n..(k + 1) * n];
            for i in 0..n {
                for j in i + 1..n {
                    let diff = at[j] - at[i];
                    if w.d_max - diff.norm_squared() <= 0.0 {
                        continue;
                    }
                    let col = out.push_column();
                    if !self.actuation.is_immediate() {
                        let g = diff * (root * 2.0);
                        self.push_lagging_directions(col, &[(j, k, -g), (i, k, g)]);
                        continue;
                    }
                    for l in 0..k {
                        let blk = d.block_of_step(l);
                        for a in 0..3 {
                            let v = root * 2.0 * diff[a] * self.dt;
                            col[d.index(blk, j, a)] -= v;
                            col[d.index(blk, i, a)] += v;
                        }
                    }
                }
            }
        }
    }

    /// The reach term R at the last step of the last propagation (without its weight), its
    /// gradient added into `grad` if given: against [`Self::set_aims`]'s rectangles, or the
    /// target's predicted position.
    fn reach_at_end(&self, grad: Option<(&mut [Vector3<f64>], f64)>) -> f64 {
        let last = &self.positions[self.lookahead() * self.n..];
        if self.aims.len() == self.n {
            reach_cost_to(last, &self.aims, self.footprint, grad)
        } else if self.targets == 1 {
            reach_cost(last, self.final_target(0), self.footprint, grad)
        } else {
            let aims: Vec<Aim> = (0..self.n).map(|i| Aim::point(self.final_target(i))).collect();
            reach_cost_to(last, &aims, self.footprint, grad)
        }
    }

    /// The anchor term w_reach·A of [`anchor_cost`] at the last step of the last propagation
    /// (0 without an anchor or with the reach term off), its gradient added into `grad` (the
    /// last step's positions) if given.
    fn anchor_at_end(&self, grad: Option<&mut [Vector3<f64>]>) -> f64 {
        let Some((i, region)) = self.anchor.filter(|_| self.reach > 0.0) else { return 0.0 };
        let p = self.positions[self.lookahead() * self.n + i];
        self.reach * anchor_cost(&p, &region, grad.map(|g| (&mut g[i], self.reach)))
    }

    /// The anchor term's Hessian at the controls of the last evaluation, as columns of V with
    /// ∇²(w·A) = V Vᵀ appended to `out`: each active excess e of [`anchor_cost`] is linear in
    /// p_i(H) with gradient g, so w·e² has the Hessian 2w·g gᵀ in p and 2w(bΔt)²·g gᵀ between
    /// any two control blocks of quadrotor i: V gets the column √(2w)·bΔt·g in every block.
    pub fn anchor_curvature(&self, out: &mut crate::hessian::LowRank) {
        let Some((i, region)) = self.anchor.filter(|_| self.reach > 0.0) else { return };
        if self.prop.means().is_empty() {
            return;
        }
        let scale = (2.0 * self.reach).sqrt() * self.options.block_steps as f64 * self.dt;
        let p = self.positions[self.lookahead() * self.n + i];
        let d = self.decision();
        for (_, g) in region.excesses(&p) {
            let col = out.push_column();
            if !self.actuation.is_immediate() {
                let g = g * (2.0 * self.reach).sqrt();
                self.push_lagging_directions(col, &[(i, self.lookahead(), g)]);
                continue;
            }
            for block in 0..self.blocks {
                for a in 0..3 {
                    col[d.index(block, i, a)] = scale * g[a];
                }
            }
        }
    }

    /// Draws quadrotor `i` into `region` (`robust`'s anchor, MODEL.md §11.6), priced with the
    /// reach term's weight; `None` (or an index out of range) removes it. Holds for every
    /// evaluation until changed.
    pub fn set_anchor(&mut self, anchor: Option<(usize, AnchorRegion)>) {
        self.anchor = anchor.filter(|(i, _)| *i < self.n);
    }

    /// The anchor set by [`Self::set_anchor`].
    pub fn anchor(&self) -> Option<(usize, AnchorRegion)> {
        self.anchor
    }

    /// Aims the reach term at one rectangle per quadrotor (`robust`'s search, MODEL.md §11.6)
    /// instead of the target's predicted position; `None`, or a slice of the wrong length, goes
    /// back to the predicted position. Holds for every evaluation until changed.
    pub fn set_aims(&mut self, aims: Option<&[Aim]>) {
        self.aims.clear();
        if let Some(a) = aims
            && a.len() == self.n
        {
            self.aims.extend_from_slice(a);
        }
    }

    /// Scales the trace term's weight α·s_tr by `factor` (1: the cost as built). `robust`
    /// searches with the trace term off (0): with the target lost, its prediction of the
    /// information gained at the estimate's mean, which a search has reason to doubt, pulls
    /// every quadrotor back there (MODEL.md §11.6).
    pub fn set_trace_factor(&mut self, factor: f64) {
        // Every target's trace weight.
        let w = self.weights.alpha * self.weights.trace_scale * factor;
        self.trace_weights.fill(w);
    }

    /// The rectangles set by [`Self::set_aims`] (empty: the target's predicted position).
    pub fn aims(&self) -> &[Aim] {
        &self.aims
    }

    /// The predicted horizontal mean at the end of the look-ahead (last propagation) of the
    /// target quadrotor `i` aims at: with one target, that target; with several, the one
    /// nearest to the quadrotor's position at the start (horizontally), so that the aim does
    /// not change with the plan being evaluated.
    fn final_target(&self, i: usize) -> nalgebra::Vector2<f64> {
        let layout = &self.prop.model().layout;
        let means = self.prop.means();
        let last = means.last().expect("the propagation has H + 1 means");
        if self.targets == 1 {
            return layout.target_position(last, 0);
        }
        let p = layout.quad_position(&means[0], i).xy();
        let nearest = (0..self.targets)
            .min_by(|&a, &b| {
                let d = |j: usize| (layout.target_position(&means[0], j) - p).norm_squared();
                d(a).total_cmp(&d(b))
            })
            .unwrap_or(0);
        layout.target_position(last, nearest)
    }

    fn propagate(&mut self, start: &Belief, z: &[f64], record: bool) -> Result<f64, CostError> {
        assert_eq!(z.len(), self.dim(), "decision vector has the wrong length");
        let (n, d) = (self.n, self.decision());
        for k in 0..self.lookahead() {
            let block = d.block(z, d.block_of_step(k));
            for (u, c) in self.controls[k * n..(k + 1) * n].iter_mut().zip(block.chunks_exact(3)) {
                *u = Vector3::new(c[0], c[1], c[2]);
            }
        }
        self.evaluations += 1;
        let flown = if self.actuation.is_immediate() {
            &self.controls
        } else {
            self.actuation.rollout(&self.actuator, &self.controls, &mut self.flown);
            &self.flown
        };
        let traces = self.prop.forward(&start.mean, &start.cov, flown, record)?;
        self.traces.clear();
        self.traces.extend_from_slice(traces);
        self.quad_traces.clear();
        self.quad_traces.extend_from_slice(self.prop.quad_traces());
        self.miss.clear();
        self.miss.extend_from_slice(self.prop.miss_probabilities());
        let value = self.value_from_propagation();
        if value.is_finite() { Ok(value) } else { Err(EstimationError::NotFinite { what: "the horizon cost".into() }) }
    }

    /// J(z) for the belief `start`.
    ///
    /// # Errors
    /// A non-finite belief, plan or cost (see [`BeliefPropagator::forward`]).
    pub fn evaluate(&mut self, start: &Belief, z: &[f64]) -> Result<f64, CostError> {
        self.propagate(start, z, false)
    }

    /// J(z) and ∇J(z) (written into `grad`, length [`Self::dim`]).
    ///
    /// # Errors
    /// As [`Self::evaluate`]; `grad` is then unspecified.
    pub fn evaluate_with_gradient(&mut self, start: &Belief, z: &[f64], grad: &mut [f64]) -> Result<f64, CostError> {
        let value = self.propagate(start, z, true)?;
        let n = self.n;
        let steps = self.lookahead();
        let w = self.weights;
        let trace_weights = if self.worst_temperature.is_some() { &self.worst_weights } else { &self.trace_weights };
        let gp = self.prop.backward(trace_weights, &self.quad_weights, &self.miss_weights);
        self.position_grad.clear();
        self.position_grad.extend_from_slice(gp);
        if std::mem::take(&mut self.freeze_pending) {
            self.live = self.prop.freeze(self.freeze_tolerance);
            self.prop.rank_pairs(false);
        }
        for k in 0..=steps {
            let positions = &self.positions[k * n..(k + 1) * n];
            let grad = Some((&mut self.position_grad[k * n..(k + 1) * n], w.beta));
            if self.options.smooth_collision {
                smooth_collision_cost(positions, w.d_max, grad);
            } else {
                collision_cost(positions, w.d_max, grad);
            }
        }
        if self.reach > 0.0 {
            let last = steps * n..(steps + 1) * n;
            let mut g = std::mem::take(&mut self.position_grad);
            self.reach_at_end(Some((&mut g[last], self.reach)));
            self.anchor_at_end(Some(&mut g[steps * n..]));
            self.position_grad = g;
        }
        // ∂J/∂u_i(l) = 2γ u_i(l) + Δt Σ_{k>l} ∂J/∂p_i(k): accumulate the suffix sums backwards,
        // and sum the steps of each block.
        grad.fill(0.0);
        self.suffix.clear();
        self.suffix.resize(n, Vector3::zeros());
        let d = self.decision();
        if self.actuation.is_immediate() {
            for l in (0..steps).rev() {
                let block = d.block_of_step(l);
                for i in 0..n {
                    self.suffix[i] += self.position_grad[(l + 1) * n + i];
                    let g = self.suffix[i] * self.dt + self.controls[l * n + i] * (2.0 * w.gamma);
                    let o = d.offset(block, i);
                    for a in 0..3 {
                        grad[o + a] += g[a];
                    }
                }
            }
        } else {
            // ∂J/∂w_i(l) = Δt Σ_{k>l} ∂J/∂p_i(k) + 2γ w_i(l) for the flown velocities, then the
            // actuator's chain rule to the commands (MODEL.md §2.1).
            self.flown_grad.clear();
            self.flown_grad.resize(steps * n, Vector3::zeros());
            for l in (0..steps).rev() {
                for i in 0..n {
                    self.suffix[i] += self.position_grad[(l + 1) * n + i];
                    self.flown_grad[l * n + i] = self.suffix[i] * self.dt + self.flown[l * n + i] * (2.0 * w.gamma);
                }
            }
            self.command_grad.resize(steps * n, Vector3::zeros());
            self.actuation.chain(&self.actuator, &self.controls, &self.flown, &self.flown_grad, &mut self.command_grad);
            for l in 0..steps {
                let block = d.block_of_step(l);
                for i in 0..n {
                    let g = self.command_grad[l * n + i];
                    let o = d.offset(block, i);
                    for a in 0..3 {
                        grad[o + a] += g[a];
                    }
                }
            }
        }
        if grad.iter().all(|g| g.is_finite()) {
            Ok(value)
        } else {
            Err(EstimationError::NotFinite { what: "the horizon cost's gradient".into() })
        }
    }
}
