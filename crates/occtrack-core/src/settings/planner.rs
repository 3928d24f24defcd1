//! The planners' sections: `[planner]` (the paper's), `[baselines]`, `[robust]` and
//! `[safety]`.

use serde::{Deserialize, Serialize};

use super::validate::{check, nonnegative, positive};
use super::{MAX_BLOCK_STEPS, MAX_PLAN_STEPS};
use crate::error::SettingsError;

/// Which block of the target covariance the planner's cost takes the trace of.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum TargetBlock {
    /// The full 4×4 block (position and velocity), as in the paper.
    Full,
    /// The 2×2 position block only.
    Position,
}

/// How the target covariance trace enters the cost.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum TraceScaling {
    /// α · tr(C Σ), the paper's Eq. 6 as published. The weights then only keep their balance
    /// at the paper's noise level (traces ≈ 10⁻⁵).
    Raw,
    /// α · tr(C Σ) · τ / tr_ref: the trace relative to the scenario's reference trace tr_ref
    /// (the steady-state target trace of one ideal observer at `reference_distance`), expressed
    /// at the paper's scale τ = `reference_trace`, so that α : β : γ mean the same at any noise
    /// level (docs/MODEL.md §11.2).
    Reference,
}

/// How the targets' traces combine in the planners' cost when there are several (MODEL.md
/// §11.9).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum TargetObjective {
    /// The sum of the targets' (scale-free) traces.
    Sum,
    /// The worst target's: m times a smooth maximum (log-sum-exp with temperature
    /// `planner.worst_temperature`) of the targets' summed traces, so that with equal traces it
    /// is the sum.
    Worst,
}

/// `[planner]`: the paper's cost (Eq. 6) and the SQP solver (MODEL.md §6).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(default, deny_unknown_fields)]
pub struct PlannerSettings {
    /// Horizon h: decision steps (the paper's planners look h time steps ahead; `robust` holds
    /// each for `robust.block_steps` steps and looks h × block_steps steps ahead).
    pub horizon: usize,
    /// Weight α of the target covariance trace.
    pub alpha: f64,
    /// How the trace is scaled before α multiplies it (`raw` reproduces the paper).
    pub trace_scaling: TraceScaling,
    /// τ: the trace scale the paper's weights were chosen for (its errors were millimetres,
    /// Table I, so its traces were ≈ 10⁻⁵).
    pub reference_trace: f64,
    /// Distance of the ideal observer that defines tr_ref, metres.
    pub reference_distance: f64,
    /// Weight β of the collision cost.
    pub beta: f64,
    /// Weight γ of the control effort.
    pub gamma: f64,
    /// Collision threshold d_max on the squared distance, m².
    pub d_max: f64,
    /// Block of the target covariance in the cost.
    pub target_block: TargetBlock,
    /// With several targets, how their traces combine: "sum" (the default) or "worst" (a
    /// smooth maximum over the targets).
    pub target_objective: TargetObjective,
    /// The smooth maximum's temperature, in the cost of one reference trace held over the
    /// look-ahead's steps (smaller: closer to the maximum).
    pub worst_temperature: f64,
    /// Measurements whose smooth availability is provably below this are skipped in the
    /// planner's belief propagation (0 disables pruning).
    pub prune_delta: f64,
    /// Maximum number of SQP iterations per step.
    pub max_iterations: usize,
    /// Convergence when the projected gradient's ∞-norm is below this times max(1, |J|).
    pub gradient_tolerance: f64,
    /// Convergence when the quadratic model predicts a decrease below this times max(1, |J|).
    pub decrease_tolerance: f64,
    /// Convergence when the model's minimiser, an accepted step, or the trust radius after a
    /// rejection is within this of the plan (∞-norm, m/s; default 1% of σ_v).
    pub step_tolerance: f64,
    /// Initial trust-region radius (infinity norm, m/s).
    pub trust_radius: f64,
    /// Smallest trust-region radius before the solver stops.
    pub min_trust_radius: f64,
    /// A step is accepted when actual/predicted decrease exceeds this.
    pub accept_ratio: f64,
    /// Wall-time limit of one planner step in milliseconds (0: none).
    pub time_limit_ms: f64,
    /// Rounds of slope continuation (each multiplies the slope by `continuation_factor`) while
    /// the plan's smooth availability disagrees with exact visibility (0: off).
    pub continuation_rounds: usize,
    /// Slope multiplier per continuation round.
    pub continuation_factor: f64,
    /// Continuation stops once every |δ − exact availability| of the plan is below this.
    pub continuation_tolerance: f64,
    /// Screen the pairs once per plan (docs/MODEL.md §13.1): pairs that cannot come within
    /// the pruning distance for any controls in the box are not evaluated. Exact: the plan
    /// is the same with it off, only slower for large teams.
    pub screening: bool,
    /// Pair freezing ε (docs/MODEL.md §13.8; 0: off): once per plan, after the first
    /// evaluation, pairs that carry less than this share of the gradient (beside the target
    /// pairs, which always stay) are held at that evaluation's availability instead of being
    /// evaluated again. An approximation, for teams whose screening keeps at least 1,000 pairs
    /// (from about 32 quadrotors with `robust`, about 50 with `hausman2016`); in [0, 1).
    pub freeze_tolerance: f64,
    /// Threads computing the planner's signed distances (docs/MODEL.md §13.5; 0: one per
    /// core). The plan is the same for any value; only large teams use more than one.
    pub threads: usize,
}

impl Default for PlannerSettings {
    fn default() -> Self {
        Self {
            horizon: 2,
            alpha: 1e6,
            trace_scaling: TraceScaling::Reference,
            reference_trace: 1e-5,
            reference_distance: 1.0,
            beta: 1e2,
            gamma: 1.0,
            d_max: 0.5,
            target_block: TargetBlock::Full,
            target_objective: TargetObjective::Sum,
            worst_temperature: 1.0,
            prune_delta: 1e-4,
            max_iterations: 20,
            gradient_tolerance: 1e-8,
            decrease_tolerance: 1e-6,
            step_tolerance: 1e-3,
            trust_radius: 0.5,
            min_trust_radius: 1e-6,
            accept_ratio: 0.1,
            time_limit_ms: 0.0,
            continuation_rounds: 0,
            continuation_factor: 3.0,
            continuation_tolerance: 0.1,
            screening: true,
            freeze_tolerance: 0.0,
            threads: 0,
        }
    }
}

/// `[baselines]`: parameters of the baselines of MODEL.md §7.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(default, deny_unknown_fields)]
pub struct BaselineSettings {
    /// Number of control sequences drawn by random sampling per step (0: calibrate to the
    /// optimizer's step time).
    pub random_samples: usize,
    /// Number of lattice samples per step (0: calibrate to the optimizer's step time).
    pub lattice_samples: usize,
    /// Number of directions of the lattice on the sphere of radius u_max.
    pub lattice_directions: usize,
    /// Altitude of the top level of the level-based method, metres.
    pub level_top_altitude: f64,
    /// Altitude difference between adjacent levels, metres.
    pub level_spacing: f64,
    /// Minimum number of time steps a topology switch takes.
    pub level_switch_steps: usize,
}

impl Default for BaselineSettings {
    fn default() -> Self {
        Self {
            random_samples: 0,
            lattice_samples: 0,
            lattice_directions: 26,
            level_top_altitude: 3.0,
            level_spacing: 1.0,
            level_switch_steps: 3,
        }
    }
}

/// `[robust]`: the ingredients of the `robust` planner, each of which can be switched off (the
/// ablation study of `occtrack paper` does so one at a time). `robust` is the SQP planner of
/// `[planner]` with these additions (docs/MODEL.md §11.6).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(default, deny_unknown_fields)]
pub struct RobustSettings {
    /// Availability that accounts for uncertainty: δ is the expected sigmoid over the
    /// relative position's distribution (probit approximation), not the sigmoid at the mean.
    pub uncertain_availability: bool,
    /// Footprint-aware availability: the footprint's part of δ is the smooth membership of
    /// every face of the footprint rectangle (and the depth range), not the sigmoid of the
    /// distance to its nearest face (docs/MODEL.md §11.6).
    pub footprint_availability: bool,
    /// … at the first this many steps of the look-ahead; later steps keep the nearest-face term.
    /// Their target position is an extrapolation of the constant-velocity model, and centring a
    /// footprint on it cost accuracy (measured at horizon 10, 10 seeds: every step 0.075 m,
    /// the first 4 steps 0.064 m, the first 2 0.066 m). The first 4 of the 6 steps of the
    /// default look-ahead.
    pub footprint_steps: usize,
    /// Weight of the team's own localization (sum of the quadrotors' position variances,
    /// relative to the reference trace) against the target term (0: off).
    pub localization_weight: f64,
    /// Each planned control is held for this many time steps, so the plan looks
    /// `planner.horizon × block_steps` steps ahead with the same number of decision variables
    /// (1: one control per step, as the paper). 3: at the default horizon the plan sees 0.6 s
    /// ahead, a turn of the target before it happens (docs/MODEL.md §11.6).
    pub block_steps: usize,
    /// Price of losing sight of the target: the probability that no observer sees it,
    /// Π(1 − δ), costs this many reference traces per step (0: off).
    pub coverage_weight: f64,
    /// Price, in reference traces per m², of the target's predicted position at the end of the
    /// look-ahead lying outside a quadrotor's footprint (the squared horizontal distance past the
    /// footprint's edge): what draws a quadrotor that sees nothing back towards the target
    /// (docs/MODEL.md §11.6; 0: off).
    pub reach_weight: f64,
    /// The collision term as a squared hinge, β·max(d_max − ‖Δp‖², 0)²/d_max per pair: the
    /// paper's value at contact with a continuous gradient. The paper's hinge, concave inside
    /// d_max and kinked at its edge, puts the optimum of a crowded team on its kinks, where the
    /// SQP's steps are rejected one after another (docs/MODEL.md §11.5; false: the paper's).
    pub smooth_collision: bool,
    /// `robust`'s effort weight is `planner.gamma` times this. With the paper's γ the team lags
    /// the target's turns (measured: lost at 0.6 m/s and under model mismatch); 1 keeps γ.
    pub effort_scale: f64,
    /// `robust`'s SQP iteration limit (in place of `planner.max_iterations`, which the paper's
    /// planner keeps): with 3-step blocks its solves need a median of about 18 iterations and up
    /// to about 76 to converge; with 40, 97–100 % of the steps of the 400-step studies and 97 %
    /// of the stress set's 3,000-step episodes converge, ≈ 85 % at n = 10 and 47 % at horizon 10
    /// (docs/MODEL.md §11.5).
    pub max_iterations: usize,
    /// `robust`'s SQP also stops, converged, when the model's minimiser lies inside the trust
    /// region and predicts a decrease below this fraction of the decrease the solve has already
    /// made (0: off, the default). The last third of a solve gains under 1% of its decrease:
    /// 3·10⁻⁴ cut the iterations per step from 19 to 14.5 with the same error; the target was
    /// lost in 2 of the studies' 90 stress runs instead of 0, and over 50 seeds of the
    /// narrow-camera spiral as often as without it (docs/MODEL.md §11.5).
    pub progress_tolerance: f64,
    /// The team searches for the target when the cameras' footprints hold less than this
    /// fraction of the target's position belief (confined to the workspace): each quadrotor's
    /// reach term then aims at its own share of the belief instead of the predicted position,
    /// which spreads the team over the uncertainty and lifts its footprints (docs/MODEL.md
    /// §11.6; 0: never search).
    pub search_coverage: f64,
    /// … and goes back to tracking once the footprints hold at least this fraction (≥
    /// `search_coverage`).
    pub resume_coverage: f64,
    /// While searching, a place a footprint has covered counts as searched for about this many
    /// seconds (the target moves, and may since have walked into it): the time constant τ of
    /// the search's fading evidence (docs/MODEL.md §11.6; 0: no memory).
    pub search_memory_s: f64,
    /// When the standard deviation of the team's common translation (the mean of the
    /// quadrotors' positions, along its most uncertain axis) exceeds this, metres, one
    /// quadrotor is drawn into a fixed camera's useful range, which fixes it: relative
    /// measurements cannot (docs/MODEL.md §11.6; 0: never). 0.06: a team of three holds
    /// 0.04–0.05 m with its top quadrotor in the default camera's range and 0.06–0.065 m once
    /// that quadrotor has sunk out of it, which the short look-ahead does not see.
    pub anchor_std: f64,
    /// The useful range: inside the fixed camera's frustum, deeper than its near plane by
    /// 0.1 m and at most this deep, metres (at 2 m a camera's σ is 0.4 m).
    pub anchor_depth: f64,
}

impl Default for RobustSettings {
    fn default() -> Self {
        Self {
            uncertain_availability: true,
            footprint_availability: true,
            footprint_steps: 4,
            localization_weight: 0.0,
            block_steps: 3,
            coverage_weight: 0.0,
            reach_weight: 1.0,
            smooth_collision: true,
            effort_scale: 0.1,
            max_iterations: 40,
            progress_tolerance: 0.0,
            search_coverage: 0.7,
            resume_coverage: 0.9,
            search_memory_s: 3.0,
            anchor_std: 0.06,
            anchor_depth: 2.0,
        }
    }
}

/// `[safety]`: the safety layer between every planner and the quadrotors. Each step it changes
/// the control as little as possible (least squares) so that, on the filter's estimate, no two
/// bodies come closer than `clearance` plus `confidence` standard deviations of their relative
/// position and of one step of motion noise, and every quadrotor stays inside `[workspace]`
/// by the same margin; a quadrotor that has lost its localization is flown back into a fixed
/// camera's view (docs/MODEL.md §11.3).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(default, deny_unknown_fields)]
pub struct SafetySettings {
    /// On by default; off reproduces the paper as published.
    pub enabled: bool,
    /// κ: margin in standard deviations of the estimated relative position plus one step of
    /// motion noise. 4, not 3: the filter's quadrotor estimates are somewhat overconfident
    /// (measured position NEES up to 1.6× its expected value, i.e. standard deviations up to
    /// 1.3× too small), and with κ = 3 a planner that keeps pushing against the constraints
    /// (the raw trace) collided in 2 of 10 episodes; with 4, none did.
    pub confidence: f64,
    /// Distance kept between the bodies (and to the workspace bounds) beyond touching, metres.
    pub clearance: f64,
    /// Discrete control-barrier rate λ ∈ (0, 1]: a constraint's slack h may shrink to
    /// (1 − λ)·h in one step (1: the next step must only be safe).
    pub rate: f64,
    /// Loss-of-localization failsafe: a quadrotor whose position standard deviation (largest
    /// axis of its covariance) exceeds this is flown back into the nearest fixed camera's view,
    /// whatever the planner says, until it is below half of it, metres. 0.2 m: above the
    /// largest deviation `robust` reaches in the 400-step studies (measured over 10 seeds:
    /// 0.12–0.17 m with the default cameras, up to 0.196 m with narrow ones, so it never
    /// triggers there), and small against that camera's footprint at mid-depth (±0.77 m ×
    /// ±0.60 m at 1.65 m), so a returning quadrotor is seen. It triggered on 0.17–0.18% of the
    /// steps of two 10⁵-step random walks.
    pub max_position_std: f64,
}

impl Default for SafetySettings {
    fn default() -> Self {
        Self { enabled: true, confidence: 4.0, clearance: 0.05, rate: 0.5, max_position_std: 0.2 }
    }
}

impl PlannerSettings {
    /// Checks the paper's planner's values; the horizon against `team_count` (the dense Hessian).
    pub(super) fn validate(&self, team_count: usize) -> Result<(), SettingsError> {
        let p = self;
        if p.horizon == 0 {
            return Err(SettingsError::invalid("planner.horizon", 0, "must be at least 1"));
        }
        if p.horizon.saturating_mul(team_count) > MAX_PLAN_STEPS {
            return Err(SettingsError::invalid(
                "planner.horizon",
                p.horizon,
                format!(
                    "horizon × team.count must be at most {MAX_PLAN_STEPS} (the SQP's dense Hessian has (3·h·n)² entries)"
                ),
            ));
        }
        nonnegative("planner.alpha", p.alpha)?;
        nonnegative("planner.beta", p.beta)?;
        nonnegative("planner.gamma", p.gamma)?;
        nonnegative("planner.d_max", p.d_max)?;
        check("planner.prune_delta", p.prune_delta, (0.0..0.5).contains(&p.prune_delta), "must lie in [0, 0.5)")?;
        check(
            "planner.freeze_tolerance",
            p.freeze_tolerance,
            (0.0..1.0).contains(&p.freeze_tolerance),
            "must lie in [0, 1)",
        )?;
        if p.max_iterations == 0 {
            return Err(SettingsError::invalid("planner.max_iterations", 0, "must be at least 1"));
        }
        nonnegative("planner.gradient_tolerance", p.gradient_tolerance)?;
        nonnegative("planner.decrease_tolerance", p.decrease_tolerance)?;
        nonnegative("planner.step_tolerance", p.step_tolerance)?;
        positive("planner.trust_radius", p.trust_radius)?;
        check(
            "planner.min_trust_radius",
            p.min_trust_radius,
            p.min_trust_radius > 0.0 && p.min_trust_radius <= p.trust_radius,
            "must be > 0 and <= planner.trust_radius",
        )?;
        check("planner.accept_ratio", p.accept_ratio, (0.0..1.0).contains(&p.accept_ratio), "must lie in [0, 1)")?;
        nonnegative("planner.time_limit_ms", p.time_limit_ms)?;
        check(
            "planner.continuation_factor",
            p.continuation_factor,
            p.continuation_factor > 1.0,
            "must be finite and > 1",
        )?;
        check(
            "planner.continuation_tolerance",
            p.continuation_tolerance,
            p.continuation_tolerance > 0.0 && p.continuation_tolerance < 1.0,
            "must lie in (0, 1)",
        )?;

        positive("planner.worst_temperature", p.worst_temperature)?;
        positive("planner.reference_trace", p.reference_trace)?;
        nonnegative("planner.reference_distance", p.reference_distance)?;
        Ok(())
    }
}

impl BaselineSettings {
    /// Checks the baselines' values; the levels must lie above `sensor_near`.
    pub(super) fn validate(&self, sensor_near: f64) -> Result<(), SettingsError> {
        let b = self;
        if b.lattice_directions < 2 {
            return Err(SettingsError::invalid(
                "baselines.lattice_directions",
                b.lattice_directions,
                "must be at least 2",
            ));
        }
        positive("baselines.level_spacing", b.level_spacing)?;
        check(
            "baselines.level_top_altitude",
            b.level_top_altitude,
            b.level_top_altitude > sensor_near && (b.level_top_altitude - sensor_near) / b.level_spacing <= 1000.0,
            "must be above sensor.near, with at most 1000 levels of baselines.level_spacing down to it",
        )?;
        if b.level_switch_steps == 0 {
            return Err(SettingsError::invalid("baselines.level_switch_steps", 0, "must be at least 1"));
        }
        Ok(())
    }
}

impl RobustSettings {
    /// Checks the robust planner's values.
    pub(super) fn validate(&self) -> Result<(), SettingsError> {
        let r = self;
        nonnegative("robust.localization_weight", r.localization_weight)?;
        nonnegative("robust.coverage_weight", r.coverage_weight)?;
        nonnegative("robust.reach_weight", r.reach_weight)?;
        nonnegative("robust.effort_scale", r.effort_scale)?;
        nonnegative("robust.progress_tolerance", r.progress_tolerance)?;
        check(
            "robust.search_coverage",
            r.search_coverage,
            (0.0..=1.0).contains(&r.search_coverage),
            "must lie in [0, 1]",
        )?;
        check(
            "robust.resume_coverage",
            r.resume_coverage,
            (r.search_coverage..=1.0).contains(&r.resume_coverage),
            "must lie in [robust.search_coverage, 1]",
        )?;
        nonnegative("robust.search_memory_s", r.search_memory_s)?;
        nonnegative("robust.anchor_std", r.anchor_std)?;
        nonnegative("robust.anchor_depth", r.anchor_depth)?;
        if r.max_iterations == 0 {
            return Err(SettingsError::invalid("robust.max_iterations", 0, "must be at least 1"));
        }
        if r.block_steps == 0 || r.block_steps > MAX_BLOCK_STEPS {
            return Err(SettingsError::invalid(
                "robust.block_steps",
                r.block_steps,
                format!("must lie in 1..={MAX_BLOCK_STEPS}"),
            ));
        }
        Ok(())
    }
}

impl SafetySettings {
    /// Checks the safety layer's values.
    pub(super) fn validate(&self) -> Result<(), SettingsError> {
        let sf = self;
        nonnegative("safety.confidence", sf.confidence)?;
        nonnegative("safety.clearance", sf.clearance)?;
        check("safety.rate", sf.rate, sf.rate > 0.0 && sf.rate <= 1.0, "must lie in (0, 1]")?;
        positive("safety.max_position_std", sf.max_position_std)?;
        Ok(())
    }
}
