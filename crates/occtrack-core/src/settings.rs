//! Every setting of a scenario, with the defaults of `docs/MODEL.md`, loadable from TOML.
//!
//! A scenario file is a TOML document whose sections mirror the structs below. Every field is
//! optional (a missing field takes its default), unknown fields are rejected, and
//! [`Scenario::validate`] checks every value, naming the field of the first bad one:
//!
//! ```toml
//! [world]
//! dt = 0.1
//!
//! [[cameras]]
//! position = [0.0, 0.0, 4.0]
//!
//! [sensor]
//! fov_x_deg = 50.0
//! near = 0.3
//!
//! [team]
//! count = 5
//! ```
//!
//! `occtrack defaults` prints the complete file with every default.

use serde::{Deserialize, Serialize};

use crate::error::SettingsError;

/// The complete description of a scenario: world, sensors, team, target, planner, simulation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Scenario {
    /// Time discretisation.
    pub world: WorldSettings,
    /// Fixed (global) cameras; the paper has one, 4 m above the origin.
    pub cameras: Vec<FixedCameraSettings>,
    /// Properties shared by every camera (fixed and on board) and the measurement noise.
    pub sensor: SensorSettings,
    /// Quadrotor body, control bound and motion noise.
    pub quadrotor: QuadrotorSettings,
    /// Team size and initial configuration.
    pub team: TeamSettings,
    /// Target motion model used by the filter and the initial target uncertainty.
    pub target: TargetSettings,
    /// The smooth availability used by the planner.
    pub visibility: VisibilitySettings,
    /// The paper's planner (MODEL.md §6).
    pub planner: PlannerSettings,
    /// The sampling and level-based baselines (MODEL.md §7).
    pub baselines: BaselineSettings,
    /// The planner that goes beyond the paper (`robust`).
    pub robust: RobustSettings,
    /// The safety layer applied to every planner's control.
    pub safety: SafetySettings,
    /// Where the quadrotors may fly.
    pub workspace: WorkspaceSettings,
    /// The target's true trajectory (MODEL.md §8).
    pub trajectory: TrajectorySettings,
    /// Episode length and seed.
    pub simulation: SimulationSettings,
    /// The team's radio for decentralized tracking (`occtrack run --decentralized`): faults
    /// injected and the replay window.
    pub communication: CommunicationSettings,
}

impl Default for Scenario {
    fn default() -> Self {
        Self {
            world: WorldSettings::default(),
            cameras: vec![FixedCameraSettings::default()],
            sensor: SensorSettings::default(),
            quadrotor: QuadrotorSettings::default(),
            team: TeamSettings::default(),
            target: TargetSettings::default(),
            visibility: VisibilitySettings::default(),
            planner: PlannerSettings::default(),
            baselines: BaselineSettings::default(),
            robust: RobustSettings::default(),
            safety: SafetySettings::default(),
            workspace: WorkspaceSettings::default(),
            trajectory: TrajectorySettings::default(),
            simulation: SimulationSettings::default(),
            communication: CommunicationSettings::default(),
        }
    }
}

/// `[world]`: time discretisation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct WorldSettings {
    /// Length of one time step Δt in seconds (paper IV: 0.1 s).
    pub dt: f64,
}

impl Default for WorldSettings {
    fn default() -> Self {
        Self { dt: 0.1 }
    }
}

/// `[[cameras]]`: one fixed, down-looking camera.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FixedCameraSettings {
    /// Position of the camera centre in the world frame, metres (default: 4 m above the origin).
    #[serde(deserialize_with = "exact::array")]
    pub position: [f64; 3],
}

impl Default for FixedCameraSettings {
    fn default() -> Self {
        Self { position: [0.0, 0.0, 4.0] }
    }
}

/// `[sensor]`: the truncated-pyramid field of view shared by every camera and the noise model
/// R(d) = σ₀² (1 + k² d⁴) I₃.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SensorSettings {
    /// Full field-of-view angle along world x, degrees.
    pub fov_x_deg: f64,
    /// Full field-of-view angle along world y, degrees.
    pub fov_y_deg: f64,
    /// Near plane: minimum depth (camera altitude minus point altitude) that is seen, metres.
    pub near: f64,
    /// Far plane: maximum depth that is seen, metres ("3-metre high truncated pyramid").
    pub far: f64,
    /// Measurement standard deviation at zero distance σ₀, metres.
    pub sigma0: f64,
    /// Quartic growth factor k of the noise, m⁻².
    pub noise_k: f64,
}

impl Default for SensorSettings {
    fn default() -> Self {
        Self { fov_x_deg: 50.0, fov_y_deg: 40.0, near: 0.3, far: 3.0, sigma0: 0.02, noise_k: 5.0 }
    }
}

/// `[quadrotor]`: body, control bound and motion noise of every quadrotor.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct QuadrotorSettings {
    /// Vertices of the horizontal, convex body polygon relative to the quadrotor centre, metres.
    /// Any orientation is accepted; it is stored counter-clockwise. Default: a 0.3 m square.
    #[serde(deserialize_with = "exact::arrays")]
    pub body: Vec<[f64; 2]>,
    /// Thickness of the body, metres: two bodies collide when their polygons overlap and their
    /// altitudes differ by less than this (used for the collision count only).
    pub body_height: f64,
    /// Velocity bound u_max: every control component lies in [-u_max, u_max], m/s.
    pub u_max: f64,
    /// Motion noise standard deviation σ_v, m/s (truth and filter: q ~ N(0, (σ_v Δt)² I₃)).
    pub sigma_v: f64,
}

impl Default for QuadrotorSettings {
    fn default() -> Self {
        let h = 0.15;
        Self { body: vec![[-h, -h], [h, -h], [h, h], [-h, h]], body_height: 0.05, u_max: 1.0, sigma_v: 0.1 }
    }
}

/// `[team]`: team size and initial configuration (MODEL.md §9).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TeamSettings {
    /// Number of quadrotors n.
    pub count: usize,
    /// Altitude of quadrotor 0, metres.
    pub altitude_low: f64,
    /// Altitude of quadrotor n−1, metres (the others are spaced evenly in between).
    pub altitude_high: f64,
    /// Altitude of a single quadrotor (n = 1), metres.
    pub altitude_single: f64,
    /// Radius of the circle around the z axis on which the team starts, metres.
    pub radius: f64,
    /// Initial position uncertainty of every quadrotor, standard deviation per axis, metres.
    pub position_std: f64,
    /// Teams of this many quadrotors or more start in layers instead (MODEL.md §9): the
    /// spiral's vertical spacing 2 m/(n − 1) falls below the body height from n ≈ 40 and its
    /// 0.3 m circle overlaps the bodies horizontally from n = 7.
    pub layered_from: usize,
    /// Horizontal distance between neighbours on a layer's ring, metres.
    pub layer_spacing: f64,
    /// Explicit initial positions (overrides the layout above; length must equal `count`).
    #[serde(deserialize_with = "exact::optional_arrays")]
    pub positions: Option<Vec<[f64; 3]>>,
}

impl Default for TeamSettings {
    fn default() -> Self {
        Self {
            count: 3,
            altitude_low: 1.0,
            altitude_high: 3.0,
            altitude_single: 3.0,
            radius: 0.3,
            position_std: 0.01,
            layered_from: 10,
            layer_spacing: 0.7,
            positions: None,
        }
    }
}

impl TeamSettings {
    /// Initial positions of the team: the explicit list if given, else MODEL.md §9's layout
    /// (altitude `low + (high − low)·i/(n−1)`, angle 2πi/n on a circle of `radius`).
    pub fn initial_positions(&self) -> Vec<nalgebra::Vector3<f64>> {
        if let Some(p) = &self.positions {
            return p.iter().map(|v| nalgebra::Vector3::from(*v)).collect();
        }
        let n = self.count;
        if n >= self.layered_from.max(2) {
            return self.layered_positions();
        }
        (0..n)
            .map(|i| {
                let z = if n == 1 {
                    self.altitude_single
                } else {
                    self.altitude_low + (self.altitude_high - self.altitude_low) * i as f64 / (n - 1) as f64
                };
                let a = 2.0 * std::f64::consts::PI * i as f64 / n as f64;
                nalgebra::Vector3::new(self.radius * a.cos(), self.radius * a.sin(), z)
            })
            .collect()
    }

    /// MODEL.md §9's layers: L = ⌈n/10⌉ altitudes evenly from `altitude_low` to
    /// `altitude_high` (the middle for L = 1), ⌈n/L⌉ quadrotors per layer on a ring around
    /// the z axis whose neighbours are `layer_spacing` apart (radius at least `radius`), every
    /// other layer turned by half a spacing.
    pub fn layered_positions(&self) -> Vec<nalgebra::Vector3<f64>> {
        use std::f64::consts::PI;
        let n = self.count;
        let layers = n.div_ceil(10).max(1);
        let per = n.div_ceil(layers);
        (0..n)
            .map(|i| {
                let (layer, k) = (i / per, i % per);
                let on_layer = if layer + 1 == layers { n - layer * per } else { per };
                let z = if layers == 1 {
                    0.5 * (self.altitude_low + self.altitude_high)
                } else {
                    self.altitude_low + (self.altitude_high - self.altitude_low) * layer as f64 / (layers - 1) as f64
                };
                let ring = if on_layer < 2 { 0.0 } else { self.layer_spacing / (2.0 * (PI / on_layer as f64).sin()) };
                let r = ring.max(self.radius);
                let a = 2.0 * PI * (k as f64 + 0.5 * (layer % 2) as f64) / on_layer as f64;
                nalgebra::Vector3::new(r * a.cos(), r * a.sin(), z)
            })
            .collect()
    }
}

/// `[target]`: the filter's constant-velocity target model and the initial target belief.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TargetSettings {
    /// White-noise acceleration standard deviation σ_a of the constant-velocity model, m/s².
    pub sigma_a: f64,
    /// Initial position standard deviation, metres.
    pub position_std: f64,
    /// Initial velocity standard deviation, m/s.
    pub velocity_std: f64,
    /// The target moves on the ground inside the workspace's x and y ranges, and the filter
    /// knows it: a mean estimate that a prediction or an update carries outside is projected
    /// back onto the boundary (MODEL.md §5). Off in the paper's profile.
    pub within_workspace: bool,
}

impl Default for TargetSettings {
    fn default() -> Self {
        Self { sigma_a: 1.0, position_std: 0.05, velocity_std: 0.1, within_workspace: true }
    }
}

/// `[visibility]`: the smooth availability δ = 1/(1 + exp(s·sd)) used by the planner.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct VisibilitySettings {
    /// Sigmoid slope s, m⁻¹.
    pub slope: f64,
    /// The signed distance of a point level with or above the camera (depth d ≤ 0), where the
    /// footprint is not defined (MODEL.md §4).
    pub above_camera: AboveCamera,
}

impl Default for VisibilitySettings {
    fn default() -> Self {
        Self { slope: 20.0, above_camera: AboveCamera::Apex }
    }
}

/// The signed distance of a point level with or above a down-looking camera (depth d ≤ 0),
/// MODEL.md §4. Either way the point is never visible (sd ≥ near > 0); the choice only changes
/// the planner's smooth availability of such points.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum AboveCamera {
    /// sd = max(s_depth, ρ), ρ the horizontal distance from the camera: the limit of the
    /// footprint term as the footprint shrinks to the camera's apex at d → 0⁺, so sd is
    /// continuous across d = 0, and a quadrotor above another one far away is as unavailable as
    /// its distance says. The default.
    Apex,
    /// sd = s_depth = near − d, whatever the horizontal distance (the model as first specified,
    /// kept by [`Scenario::as_published`]): a point just above the camera 10 m away has
    /// δ ≈ σ(−s·near) ≈ 2.5·10⁻³, above the pruning threshold, and sd jumps at d = 0.
    Depth,
}

/// Which block of the target covariance the planner's cost takes the trace of.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TargetBlock {
    /// The full 4×4 block (position and velocity), as in the paper.
    Full,
    /// The 2×2 position block only.
    Position,
}

/// How the target covariance trace enters the cost.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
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

/// `[planner]`: the paper's cost (Eq. 6) and the SQP solver (MODEL.md §6).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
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
            threads: 0,
        }
    }
}

/// `[baselines]`: parameters of the baselines of MODEL.md §7.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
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
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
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
        }
    }
}

/// `[safety]`: the safety layer between every planner and the quadrotors. Each step it changes
/// the control as little as possible (least squares) so that, on the filter's estimate, no two
/// bodies come closer than `clearance` plus `confidence` standard deviations of their relative
/// position and of one step of motion noise, and every quadrotor stays inside `[workspace]`
/// by the same margin; a quadrotor that has lost its localization is flown back into a fixed
/// camera's view (docs/MODEL.md §11.3).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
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

/// `[workspace]`: the box the quadrotor centres must stay in (enforced by the safety layer,
/// counted on the truth by the simulator).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct WorkspaceSettings {
    /// Lowest allowed altitude, metres (default: the near plane, 0.3 m; lower, a quadrotor
    /// cannot see the ground target).
    pub floor: f64,
    /// Highest allowed altitude, metres (default, when absent: the highest fixed camera's).
    pub ceiling: Option<f64>,
    /// Allowed x range, metres.
    #[serde(deserialize_with = "exact::array")]
    pub x: [f64; 2],
    /// Allowed y range, metres.
    #[serde(deserialize_with = "exact::array")]
    pub y: [f64; 2],
}

impl Default for WorkspaceSettings {
    fn default() -> Self {
        Self { floor: 0.3, ceiling: None, x: [-3.0, 3.0], y: [-3.0, 3.0] }
    }
}

/// Which true target trajectory is followed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TrajectoryKind {
    /// Two circles joined by two crossing straights, looped.
    FigureEight,
    /// Archimedean spiral out and back in.
    Spiral,
    /// Fixed-length steps in uniformly random headings.
    RandomWalk,
    /// Read from `trajectory.csv` (columns t, x, y).
    Csv,
}

/// `[trajectory]`: the target's true motion (MODEL.md §8).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrajectorySettings {
    /// Which trajectory.
    pub kind: TrajectoryKind,
    /// Speed along the figure eight and the spiral, m/s.
    pub speed: f64,
    /// Radius of the figure eight's circles, metres.
    pub figure_eight_radius: f64,
    /// Number of turns of the spiral.
    pub spiral_turns: f64,
    /// Outer radius of the spiral, metres.
    pub spiral_radius: f64,
    /// Step length of the random walk, metres per time step.
    pub random_walk_step: f64,
    /// Half-width of the square arena (centred at the origin) in which the random walk is
    /// reflected, metres; absent: unbounded. A walk with no bound leaves any camera's reach
    /// in long episodes (its displacement grows as √steps).
    pub random_walk_bound: Option<f64>,
    /// CSV file with columns `t,x,y` (for `kind = "csv"`); relative to the scenario file.
    pub csv: Option<std::path::PathBuf>,
}

impl Default for TrajectorySettings {
    fn default() -> Self {
        Self {
            kind: TrajectoryKind::FigureEight,
            speed: 0.3,
            figure_eight_radius: 0.5,
            spiral_turns: 3.0,
            spiral_radius: 0.8,
            random_walk_step: 0.03,
            random_walk_bound: Some(1.5),
            csv: None,
        }
    }
}

/// `[simulation]`: episode length and seed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SimulationSettings {
    /// Number of time steps of an episode.
    pub steps: usize,
    /// Seed of every random draw of the episode.
    pub seed: u64,
    /// The target counts as lost at a step whose position error exceeds this, metres.
    pub lost_error: f64,
    /// The target also counts as lost once no quadrotor has measured it for this long, seconds.
    pub lost_unseen_s: f64,
}

impl Default for SimulationSettings {
    fn default() -> Self {
        Self { steps: 400, seed: 0, lost_error: 0.5, lost_unseen_s: 1.0 }
    }
}

/// `[communication]`: the radio between the agents of a decentralized team (docs/MODEL.md §15).
/// Faults act on the `share` messages only (the team's radio), never on a quadrotor's own
/// camera and motors.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CommunicationSettings {
    /// Probability that a receiver loses a shared message, in [0, 1).
    pub drop: f64,
    /// Steps by which every shared message is delayed at its receiver.
    pub delay_steps: usize,
    /// Steps each agent keeps for replay (and each share repeats): data for a step older than
    /// this is too late. At least `delay_steps + 1`.
    pub window: usize,
    /// The largest change of a decentralized agent's own control from one step to the next,
    /// per axis, m/s per step (an acceleration bound of `max_control_change / dt`). Every agent
    /// holds its own control to it and assumes it of its neighbours, so a neighbour heard from
    /// k steps ago is within k·max_control_change of its last known control (or hovering, if
    /// its agent died): docs/MODEL.md §15.3. At least 2·quadrotor.u_max leaves controls
    /// unbounded in rate.
    pub max_control_change: f64,
    /// Quadrotor agents killed during the run: from that step on the agent is gone; its body
    /// stays in the world, hovering (its control is zero, its motion noise goes on).
    pub kill: Vec<KillSettings>,
}

impl Default for CommunicationSettings {
    fn default() -> Self {
        Self { drop: 0.0, delay_steps: 0, window: 8, max_control_change: 0.2, kill: Vec::new() }
    }
}

/// One killed quadrotor agent (`[[communication.kill]]`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct KillSettings {
    /// The quadrotor (0-based).
    pub quadrotor: usize,
    /// The first step at which its agent is gone.
    pub step: usize,
    /// The step at which a restarted agent, with no memory, rejoins from the others' messages
    /// (after `step`; none: gone for good).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub restart: Option<usize>,
}

/// Largest `communication.window` (each agent keeps this many beliefs).
pub const MAX_WINDOW: usize = 1000;

impl Scenario {
    /// The paper's setup exactly as published: the defaults with every addition beyond the
    /// paper switched off (no safety layer, the raw trace in the cost).
    pub fn paper() -> Self {
        Self::default().as_published()
    }

    /// This scenario with the additions beyond the paper switched off: the safety layer, the
    /// scale-free trace (the cost becomes the paper's α·tr) and the apex rule above the camera
    /// ([`AboveCamera::Depth`], as first specified). Everything else is kept.
    pub fn as_published(mut self) -> Self {
        self.safety.enabled = false;
        self.planner.trace_scaling = TraceScaling::Raw;
        self.visibility.above_camera = AboveCamera::Depth;
        self.target.within_workspace = false;
        self
    }

    /// The ceiling of the workspace: `workspace.ceiling`, or the highest fixed camera.
    pub fn ceiling(&self) -> f64 {
        self.workspace
            .ceiling
            .unwrap_or_else(|| self.cameras.iter().map(|c| c.position[2]).fold(f64::NEG_INFINITY, f64::max))
    }

    /// Parses a TOML scenario and validates it. `source_name` (a file name) is used in errors.
    pub fn from_toml_str(text: &str, source_name: Option<&str>) -> Result<Self, SettingsError> {
        // A byte-order mark (some Windows editors write one) is not part of the TOML.
        let text = text.strip_prefix('\u{feff}').unwrap_or(text);
        let scenario: Scenario = toml::from_str(text).map_err(|e| SettingsError::parse(source_name, &e.to_string()))?;
        scenario.validated()
    }

    /// Reads, parses and validates a TOML scenario file. A relative `trajectory.csv` path is
    /// taken relative to the scenario file's folder.
    pub fn from_file(path: &std::path::Path) -> Result<Self, SettingsError> {
        let text = crate::input::read_file(path, crate::input::MAX_SETTINGS_BYTES)
            .map_err(|e| SettingsError::parse(Some(&path.display().to_string()), &e.to_string()))?;
        let mut s = Self::from_toml_str(&text, Some(&path.display().to_string()))?;
        if let (Some(csv), Some(dir)) = (&s.trajectory.csv, path.parent())
            && csv.is_relative()
        {
            s.trajectory.csv = Some(dir.join(csv));
        }
        Ok(s)
    }

    /// The scenario as a TOML document (every value, defaults included).
    pub fn to_toml_string(&self) -> String {
        toml::to_string(self).expect("a scenario always serialises to TOML")
    }

    /// This scenario with one scalar setting changed, by its dotted key (e.g.
    /// `sensor.fov_x_deg`), then validated: the value is read as the setting's type (an
    /// integer, a number, a boolean or a string; a setting that is unset, such as
    /// `workspace.ceiling`, takes a number, a boolean or else a string).
    ///
    /// # Errors
    /// [`SettingsError`] naming the key: no such setting, not a scalar, a value of the wrong
    /// type, or a value the validation refuses.
    pub fn with_setting(&self, key: &str, value: &str) -> Result<Self, SettingsError> {
        let bad = |reason: &str| SettingsError::invalid(key, value, reason);
        let mut doc: toml::Table = toml::from_str(&self.to_toml_string()).expect("a scenario's TOML parses back");
        let parts: Vec<&str> = key.split('.').collect();
        if parts.iter().any(|p| p.is_empty()) {
            return Err(bad("expected a dotted key such as sensor.fov_x_deg"));
        }
        let (last, path) = parts.split_last().expect("split gives at least one part");
        let mut table = &mut doc;
        for p in path {
            table = match table.get_mut(*p) {
                Some(toml::Value::Table(t)) => t,
                Some(_) => return Err(bad(&format!("{p} is not a section"))),
                None => return Err(bad("no such setting")),
            };
        }
        let v = value.trim();
        let new = match table.get(*last) {
            Some(toml::Value::Integer(_)) => {
                toml::Value::Integer(v.parse().map_err(|_| bad("this setting takes an integer"))?)
            }
            Some(toml::Value::Float(_)) => {
                toml::Value::Float(v.parse().map_err(|_| bad("this setting takes a number"))?)
            }
            Some(toml::Value::Boolean(_)) => {
                toml::Value::Boolean(v.parse().map_err(|_| bad("this setting takes true or false"))?)
            }
            Some(toml::Value::String(_)) => toml::Value::String(v.to_owned()),
            Some(_) => return Err(bad("only scalar settings can be set this way")),
            None => {
                // An unset optional setting: its section's other keys are known, this one is not
                // serialised; serde refuses it below if it does not exist.
                if let Ok(x) = v.parse::<f64>() {
                    toml::Value::Float(x)
                } else if let Ok(b) = v.parse::<bool>() {
                    toml::Value::Boolean(b)
                } else {
                    toml::Value::String(v.to_owned())
                }
            }
        };
        table.insert((*last).to_owned(), new);
        let text = toml::to_string(&doc).expect("a TOML table serialises");
        let s: Scenario = toml::from_str(&text).map_err(|e| {
            let msg = e.to_string();
            if msg.contains("unknown field") { bad("no such setting") } else { bad(msg.trim()) }
        })?;
        s.validated()
    }

    /// Validates and normalises (body polygon stored counter-clockwise).
    pub fn validated(mut self) -> Result<Self, SettingsError> {
        self.validate()?;
        self.quadrotor.body = crate::geometry::ConvexPolygon::new(
            self.quadrotor.body.iter().map(|v| nalgebra::Vector2::new(v[0], v[1])).collect(),
        )
        .map_err(|reason| SettingsError::invalid("quadrotor.body", format!("{:?}", self.quadrotor.body), reason))?
        .vertices()
        .iter()
        .map(|v| [v.x, v.y])
        .collect();
        Ok(self)
    }

    /// Checks every value; the error names the first offending field.
    pub fn validate(&self) -> Result<(), SettingsError> {
        let pos = |field: &str, v: f64| check(field, v, v > 0.0, "must be a finite number > 0");
        let nonneg = |field: &str, v: f64| check(field, v, v >= 0.0, "must be a finite number >= 0");

        pos("world.dt", self.world.dt)?;
        self.validate_bounds()?;
        for (i, c) in self.cameras.iter().enumerate() {
            for (a, v) in c.position.iter().enumerate() {
                check(&format!("cameras[{i}].position[{a}]"), *v, true, "must be finite")?;
            }
        }
        let s = &self.sensor;
        check("sensor.fov_x_deg", s.fov_x_deg, s.fov_x_deg > 0.0 && s.fov_x_deg < 180.0, "must lie in (0, 180)")?;
        check("sensor.fov_y_deg", s.fov_y_deg, s.fov_y_deg > 0.0 && s.fov_y_deg < 180.0, "must lie in (0, 180)")?;
        check(
            "sensor.near",
            s.near,
            (0.0..=MAX_COORDINATE).contains(&s.near),
            &format!("must be a finite number in [0, {MAX_COORDINATE:e}] m"),
        )?;
        check(
            "sensor.far",
            s.far,
            s.far > s.near,
            &format!("must be finite and greater than sensor.near = {:?}", s.near),
        )?;
        pos("sensor.sigma0", s.sigma0)?;
        nonneg("sensor.noise_k", s.noise_k)?;

        let q = &self.quadrotor;
        if q.body.len() > MAX_BODY_VERTICES {
            return Err(SettingsError::invalid(
                "quadrotor.body",
                format!("{} vertices", q.body.len()),
                format!("must have at most {MAX_BODY_VERTICES} vertices"),
            ));
        }
        for (i, v) in q.body.iter().enumerate() {
            for (a, x) in v.iter().enumerate() {
                check(
                    &format!("quadrotor.body[{i}][{a}]"),
                    *x,
                    x.abs() <= MAX_BODY_EXTENT,
                    &format!("must be finite and within ±{MAX_BODY_EXTENT} m of the centre"),
                )?;
            }
        }
        crate::geometry::ConvexPolygon::new(q.body.iter().map(|v| nalgebra::Vector2::new(v[0], v[1])).collect())
            .map_err(|reason| SettingsError::invalid("quadrotor.body", format!("{:?}", q.body), reason))?;
        nonneg("quadrotor.body_height", q.body_height)?;
        pos("quadrotor.u_max", q.u_max)?;
        nonneg("quadrotor.sigma_v", q.sigma_v)?;

        let t = &self.team;
        if t.count == 0 {
            return Err(SettingsError::invalid("team.count", 0, "must be at least 1"));
        }
        if t.count > MAX_QUADROTORS {
            return Err(SettingsError::invalid("team.count", t.count, format!("must be at most {MAX_QUADROTORS}")));
        }
        for (f, v) in [
            ("team.altitude_low", t.altitude_low),
            ("team.altitude_high", t.altitude_high),
            ("team.altitude_single", t.altitude_single),
        ] {
            check(f, v, true, "must be finite")?;
        }
        nonneg("team.radius", t.radius)?;
        check(
            "team.layer_spacing",
            t.layer_spacing,
            t.layer_spacing > 0.0 && t.layer_spacing <= MAX_COORDINATE,
            "must be a finite number > 0",
        )?;
        pos("team.position_std", t.position_std)?;
        if let Some(p) = &t.positions {
            if p.len() != t.count {
                return Err(SettingsError::invalid(
                    "team.positions",
                    format!("{} entries", p.len()),
                    format!("must have team.count = {} entries", t.count),
                ));
            }
            for (i, v) in p.iter().enumerate() {
                for (a, x) in v.iter().enumerate() {
                    check(&format!("team.positions[{i}][{a}]"), *x, true, "must be finite")?;
                }
            }
        }

        nonneg("target.sigma_a", self.target.sigma_a)?;
        pos("target.position_std", self.target.position_std)?;
        pos("target.velocity_std", self.target.velocity_std)?;
        pos("visibility.slope", self.visibility.slope)?;

        let p = &self.planner;
        if p.horizon == 0 {
            return Err(SettingsError::invalid("planner.horizon", 0, "must be at least 1"));
        }
        if p.horizon.saturating_mul(t.count) > MAX_PLAN_STEPS {
            return Err(SettingsError::invalid(
                "planner.horizon",
                p.horizon,
                format!(
                    "horizon × team.count must be at most {MAX_PLAN_STEPS} (the SQP's dense Hessian has (3·h·n)² entries)"
                ),
            ));
        }
        nonneg("planner.alpha", p.alpha)?;
        nonneg("planner.beta", p.beta)?;
        nonneg("planner.gamma", p.gamma)?;
        nonneg("planner.d_max", p.d_max)?;
        check("planner.prune_delta", p.prune_delta, (0.0..0.5).contains(&p.prune_delta), "must lie in [0, 0.5)")?;
        if p.max_iterations == 0 {
            return Err(SettingsError::invalid("planner.max_iterations", 0, "must be at least 1"));
        }
        nonneg("planner.gradient_tolerance", p.gradient_tolerance)?;
        nonneg("planner.decrease_tolerance", p.decrease_tolerance)?;
        nonneg("planner.step_tolerance", p.step_tolerance)?;
        pos("planner.trust_radius", p.trust_radius)?;
        check(
            "planner.min_trust_radius",
            p.min_trust_radius,
            p.min_trust_radius > 0.0 && p.min_trust_radius <= p.trust_radius,
            "must be > 0 and <= planner.trust_radius",
        )?;
        check("planner.accept_ratio", p.accept_ratio, (0.0..1.0).contains(&p.accept_ratio), "must lie in [0, 1)")?;
        nonneg("planner.time_limit_ms", p.time_limit_ms)?;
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

        let b = &self.baselines;
        if b.lattice_directions < 2 {
            return Err(SettingsError::invalid(
                "baselines.lattice_directions",
                b.lattice_directions,
                "must be at least 2",
            ));
        }
        pos("baselines.level_spacing", b.level_spacing)?;
        check(
            "baselines.level_top_altitude",
            b.level_top_altitude,
            b.level_top_altitude > self.sensor.near
                && (b.level_top_altitude - self.sensor.near) / b.level_spacing <= 1000.0,
            "must be above sensor.near, with at most 1000 levels of baselines.level_spacing down to it",
        )?;
        if b.level_switch_steps == 0 {
            return Err(SettingsError::invalid("baselines.level_switch_steps", 0, "must be at least 1"));
        }

        pos("planner.reference_trace", p.reference_trace)?;
        nonneg("planner.reference_distance", p.reference_distance)?;

        let r = &self.robust;
        nonneg("robust.localization_weight", r.localization_weight)?;
        nonneg("robust.coverage_weight", r.coverage_weight)?;
        nonneg("robust.reach_weight", r.reach_weight)?;
        nonneg("robust.effort_scale", r.effort_scale)?;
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

        let sf = &self.safety;
        nonneg("safety.confidence", sf.confidence)?;
        nonneg("safety.clearance", sf.clearance)?;
        check("safety.rate", sf.rate, sf.rate > 0.0 && sf.rate <= 1.0, "must lie in (0, 1]")?;
        pos("safety.max_position_std", sf.max_position_std)?;
        let w = &self.workspace;
        check("workspace.floor", w.floor, true, "must be finite")?;
        if let Some(c) = w.ceiling {
            check("workspace.ceiling", c, true, "must be finite")?;
        }
        let ceiling = self.ceiling();
        if w.ceiling.is_none() && ceiling.is_finite() && ceiling - w.floor <= 2.0 * sf.clearance {
            let top = self.cameras.iter().position(|c| c.position[2] == ceiling).unwrap_or(0);
            return Err(SettingsError::invalid(
                format!("cameras[{top}].position[2]"),
                format!("{ceiling:?}"),
                format!(
                    "the workspace ceiling defaults to the highest camera, which must exceed workspace.floor = {:?} by \
                     more than 2 × safety.clearance (or set workspace.ceiling)",
                    w.floor
                ),
            ));
        }
        if !ceiling.is_finite() {
            return Err(SettingsError::invalid(
                "workspace.ceiling",
                "absent",
                "must be given when there is no fixed camera (it defaults to the highest camera)",
            ));
        }
        let room = 2.0 * sf.clearance;
        if ceiling - w.floor <= room {
            return Err(SettingsError::invalid(
                "workspace.ceiling",
                format!("{ceiling:?}"),
                format!("must exceed workspace.floor = {:?} by more than 2 × safety.clearance", w.floor),
            ));
        }
        for (field, range) in [("workspace.x", w.x), ("workspace.y", w.y)] {
            if !(range[0].is_finite() && range[1].is_finite() && range[1] - range[0] > room) {
                return Err(SettingsError::invalid(
                    field,
                    format!("{range:?}"),
                    "must be [min, max], finite, with max − min > 2 × safety.clearance",
                ));
            }
        }
        for (i, q) in self.team.initial_positions().iter().enumerate() {
            let inside = q.z >= w.floor
                && q.z <= ceiling
                && (w.x[0]..=w.x[1]).contains(&q.x)
                && (w.y[0]..=w.y[1]).contains(&q.y);
            if !inside {
                let field = if self.team.positions.is_some() {
                    format!("team.positions[{i}]")
                } else {
                    "team (altitude_low, altitude_high, altitude_single, radius)".to_owned()
                };
                return Err(SettingsError::invalid(
                    field,
                    format!("quadrotor {i} at [{:?}, {:?}, {:?}]", q.x, q.y, q.z),
                    format!(
                        "every quadrotor must start inside the workspace: workspace.x {:?}, workspace.y {:?}, z from \
                         workspace.floor = {:?} to the ceiling {ceiling:?} (workspace.ceiling, by default the highest of \
                         the cameras)",
                        w.x, w.y, w.floor
                    ),
                ));
            }
        }

        let sim = &self.simulation;
        pos("simulation.lost_error", sim.lost_error)?;
        pos("simulation.lost_unseen_s", sim.lost_unseen_s)?;
        let c = &self.communication;
        check("communication.drop", c.drop, (0.0..1.0).contains(&c.drop), "must lie in [0, 1)")?;
        pos("communication.max_control_change", c.max_control_change)?;
        if c.window <= c.delay_steps || c.window > MAX_WINDOW {
            return Err(SettingsError::invalid(
                "communication.window",
                c.window,
                format!("must be greater than communication.delay_steps = {} and at most {MAX_WINDOW}", c.delay_steps),
            ));
        }
        for (i, k) in c.kill.iter().enumerate() {
            if k.quadrotor >= self.team.count {
                return Err(SettingsError::invalid(
                    format!("communication.kill[{i}].quadrotor"),
                    k.quadrotor,
                    format!("must be below team.count = {}", self.team.count),
                ));
            }
            if c.kill[..i].iter().any(|o| o.quadrotor == k.quadrotor) {
                return Err(SettingsError::invalid(
                    format!("communication.kill[{i}].quadrotor"),
                    k.quadrotor,
                    "is killed by an earlier entry already (one kill, with an optional restart, per quadrotor)",
                ));
            }
            if let Some(r) = k.restart
                && r <= k.step
            {
                return Err(SettingsError::invalid(
                    format!("communication.kill[{i}].restart"),
                    r,
                    format!("must come after the kill, communication.kill[{i}].step = {}", k.step),
                ));
            }
        }

        let tr = &self.trajectory;
        pos("trajectory.speed", tr.speed)?;
        pos("trajectory.figure_eight_radius", tr.figure_eight_radius)?;
        pos("trajectory.spiral_turns", tr.spiral_turns)?;
        pos("trajectory.spiral_radius", tr.spiral_radius)?;
        pos("trajectory.random_walk_step", tr.random_walk_step)?;
        if let Some(b) = tr.random_walk_bound {
            pos("trajectory.random_walk_bound", b)?;
        }
        if tr.kind == TrajectoryKind::Csv && tr.csv.is_none() {
            return Err(SettingsError::invalid(
                "trajectory.csv",
                "none",
                "must name a file when trajectory.kind = \"csv\"",
            ));
        }
        if self.simulation.steps == 0 || self.simulation.steps > MAX_STEPS {
            return Err(SettingsError::invalid(
                "simulation.steps",
                self.simulation.steps,
                format!("must lie in 1..={MAX_STEPS}"),
            ));
        }
        if self.simulation.steps.saturating_mul(self.team.count) > MAX_QUADROTOR_STEPS {
            return Err(SettingsError::invalid(
                "simulation.steps",
                self.simulation.steps,
                format!(
                    "simulation.steps × team.count must be at most {MAX_QUADROTOR_STEPS:e} (every step of every \
                     quadrotor is recorded and written to steps.csv)"
                ),
            ));
        }
        self.validate_derived()
    }

    /// Upper bounds of every count and magnitude, so that no value runs for ever, exhausts
    /// memory or overflows; each bound is far beyond any physically meaningful scenario.
    fn validate_bounds(&self) -> Result<(), SettingsError> {
        let counts = [
            ("baselines.random_samples", self.baselines.random_samples, MAX_SAMPLES),
            ("baselines.lattice_samples", self.baselines.lattice_samples, MAX_SAMPLES),
            ("baselines.lattice_directions", self.baselines.lattice_directions, MAX_LATTICE_DIRECTIONS),
            ("baselines.level_switch_steps", self.baselines.level_switch_steps, MAX_STEPS),
            ("planner.max_iterations", self.planner.max_iterations, MAX_ITERATIONS),
            ("robust.max_iterations", self.robust.max_iterations, MAX_ITERATIONS),
            ("planner.continuation_rounds", self.planner.continuation_rounds, MAX_CONTINUATION_ROUNDS),
            ("planner.threads", self.planner.threads, MAX_THREADS),
        ];
        for (field, v, max) in counts {
            if v > max {
                return Err(SettingsError::invalid(field, v, format!("must be at most {max}")));
            }
        }
        let at_most = |field: &str, v: f64, max: f64, what: &str| {
            check(field, v, v.abs() <= max, &format!("must be finite and at most {max:e} {what}"))
        };
        for (i, c) in self.cameras.iter().enumerate() {
            for (a, v) in c.position.iter().enumerate() {
                at_most(&format!("cameras[{i}].position[{a}]"), *v, MAX_COORDINATE, "m in magnitude")?;
            }
        }
        let t = &self.team;
        for (f, v) in [
            ("team.altitude_low", t.altitude_low),
            ("team.altitude_high", t.altitude_high),
            ("team.altitude_single", t.altitude_single),
            ("team.radius", t.radius),
            ("workspace.floor", self.workspace.floor),
            ("workspace.ceiling", self.workspace.ceiling.unwrap_or(0.0)),
            ("workspace.x[0]", self.workspace.x[0]),
            ("workspace.x[1]", self.workspace.x[1]),
            ("workspace.y[0]", self.workspace.y[0]),
            ("workspace.y[1]", self.workspace.y[1]),
            ("sensor.near", self.sensor.near),
            ("sensor.far", self.sensor.far),
            ("quadrotor.body_height", self.quadrotor.body_height),
            ("planner.reference_distance", self.planner.reference_distance),
            ("safety.clearance", self.safety.clearance),
            ("simulation.lost_error", self.simulation.lost_error),
            ("trajectory.figure_eight_radius", self.trajectory.figure_eight_radius),
            ("trajectory.spiral_radius", self.trajectory.spiral_radius),
            ("trajectory.random_walk_step", self.trajectory.random_walk_step),
            ("trajectory.random_walk_bound", self.trajectory.random_walk_bound.unwrap_or(0.0)),
        ] {
            at_most(f, v, MAX_COORDINATE, "m in magnitude")?;
        }
        if let Some(p) = &t.positions {
            for (i, v) in p.iter().enumerate() {
                for (a, x) in v.iter().enumerate() {
                    at_most(&format!("team.positions[{i}][{a}]"), *x, MAX_COORDINATE, "m in magnitude")?;
                }
            }
        }
        for (f, v) in [
            ("quadrotor.u_max", self.quadrotor.u_max),
            ("trajectory.speed", self.trajectory.speed),
            ("quadrotor.sigma_v", self.quadrotor.sigma_v),
            ("target.velocity_std", self.target.velocity_std),
        ] {
            at_most(f, v, MAX_SPEED, "m/s")?;
        }
        at_most("world.dt", self.world.dt, MAX_DT, "s")?;
        at_most("simulation.lost_unseen_s", self.simulation.lost_unseen_s, MAX_DT * MAX_STEPS as f64, "s")?;
        at_most("trajectory.spiral_turns", self.trajectory.spiral_turns, 1e6, "turns")?;
        at_most("visibility.slope", self.visibility.slope, MAX_SLOPE, "per metre")?;
        let top_slope = self.visibility.slope
            * self.planner.continuation_factor.powi(self.planner.continuation_rounds.min(i32::MAX as usize) as i32);
        if !(0.0..=MAX_SLOPE).contains(&top_slope) {
            return Err(SettingsError::invalid(
                "planner.continuation_factor",
                format!("{:?}", self.planner.continuation_factor),
                format!(
                    "visibility.slope × continuation_factor^continuation_rounds = {top_slope:e} must be at most \
                     {MAX_SLOPE:e} per metre"
                ),
            ));
        }
        at_most("planner.time_limit_ms", self.planner.time_limit_ms, MAX_TIME_LIMIT_MS, "ms (a day)")?;
        at_most("safety.confidence", self.safety.confidence, 100.0, "standard deviations")?;
        Ok(())
    }

    /// Checks of what the values imply together, before any step is run: the filter's first
    /// update and the planner's cost must be computable in double precision (docs/MODEL.md
    /// §12). Each error names the settings of the offending quantity.
    fn validate_derived(&self) -> Result<(), SettingsError> {
        let s = &self.sensor;
        let dt = self.world.dt;
        // One step of motion must fit inside the workspace, or the discrete-time model cannot
        // keep a quadrotor in it whatever the control.
        let w = &self.workspace;
        let extent = (w.x[1] - w.x[0]).min(w.y[1] - w.y[0]).min(self.ceiling() - w.floor);
        let step = self.quadrotor.u_max * dt;
        if step > extent {
            return Err(SettingsError::invalid(
                "world.dt",
                format!("{dt:?}"),
                format!(
                    "one step at quadrotor.u_max moves {step:.3e} m, more than the workspace's smallest extent \
                     {extent:.3e} m; lower world.dt or quadrotor.u_max"
                ),
            ));
        }
        // Measurement variances: σ₀² at distance 0, σ₀²(1 + k² r⁴) at the longest range r of
        // the field of view (the far plane's corner).
        let half = |deg: f64| (deg.to_radians() / 2.0).tan();
        let range = s.far * (1.0 + half(s.fov_x_deg).powi(2) + half(s.fov_y_deg).powi(2)).sqrt();
        let r_min = s.sigma0 * s.sigma0;
        let r_max = r_min * (1.0 + s.noise_k * s.noise_k * range.powi(4));
        if !r_min.is_finite() {
            return Err(SettingsError::invalid(
                "sensor.sigma0",
                format!("{:?}", s.sigma0),
                "its square, the measurement variance, overflows double precision",
            ));
        }
        if r_min < f64::MIN_POSITIVE {
            return Err(SettingsError::invalid(
                "sensor.sigma0",
                format!("{:?}", s.sigma0),
                "its square, the smallest measurement variance, underflows to 0 in double precision",
            ));
        }
        if !r_max.is_finite() {
            return Err(SettingsError::invalid(
                "sensor.noise_k",
                format!("{:?}", s.noise_k),
                format!(
                    "the measurement variance σ₀²(1 + k² r⁴) at the far corner of the view (r = {range:.3e} m) \
                     overflows; lower sensor.noise_k or sensor.sigma0"
                ),
            ));
        }
        // The filter's update subtracts quantities of the size of the prior variance to get
        // ones of the size of the measurement variance; beyond a ratio of 1e16 double precision
        // keeps no correct digit and the covariance loses positive definiteness at step 0.
        let t = &self.target;
        let priors = [
            ("team.position_std", self.team.position_std, "team.position_std²", self.team.position_std.powi(2)),
            ("target.position_std", t.position_std, "target.position_std²", t.position_std.powi(2)),
            ("target.velocity_std", t.velocity_std, "target.velocity_std²", t.velocity_std.powi(2)),
            (
                "quadrotor.sigma_v",
                self.quadrotor.sigma_v,
                "(quadrotor.sigma_v · world.dt)²",
                (self.quadrotor.sigma_v * dt).powi(2),
            ),
            ("target.sigma_a", t.sigma_a, "(target.sigma_a · world.dt)²", (t.sigma_a * dt).powi(2)),
            ("target.sigma_a", t.sigma_a, "(target.sigma_a · world.dt² / 2)²", (t.sigma_a * dt * dt / 2.0).powi(2)),
        ];
        for (field, value, what, v) in priors {
            let ratio = v / r_min;
            if !(0.0..=MAX_VARIANCE_RATIO).contains(&ratio) {
                return Err(SettingsError::invalid(
                    field,
                    format!("{value:?}"),
                    format!(
                        "{what} = {v:.3e} is {ratio:.1e} times the smallest measurement variance sensor.sigma0² = \
                         {r_min:.3e}; above {MAX_VARIANCE_RATIO:e} the filter's update keeps no correct digit in \
                         double precision"
                    ),
                ));
            }
        }
        // The cost's terms must stay far from overflow: the optimizer's quadratic model
        // squares gradients of their size.
        let reference = crate::estimation::reference::reference_target_trace(self);
        let p = &self.planner;
        let (trace_unit, unit_name) = match p.trace_scaling {
            TraceScaling::Reference => (p.reference_trace, "planner.reference_trace"),
            TraceScaling::Raw => (
                reference.max(2.0 * (t.position_std.powi(2) + t.velocity_std.powi(2))),
                "the raw target trace (from target.position_std, target.velocity_std)",
            ),
        };
        let r = &self.robust;
        let u2 = self.quadrotor.u_max.powi(2);
        for (field, value, v, what) in [
            ("planner.alpha", p.alpha, p.alpha * trace_unit, format!("planner.alpha × {unit_name}")),
            ("planner.beta", p.beta, p.beta * p.d_max.max(1.0).powi(2), "planner.beta × max(1, planner.d_max)²".into()),
            ("planner.gamma", p.gamma, p.gamma * u2, "planner.gamma × quadrotor.u_max²".into()),
            (
                "robust.coverage_weight",
                r.coverage_weight,
                r.coverage_weight * p.alpha * p.reference_trace,
                "robust.coverage_weight × planner.alpha × planner.reference_trace".into(),
            ),
            (
                "robust.reach_weight",
                r.reach_weight,
                r.reach_weight
                    * p.alpha
                    * p.reference_trace
                    * ((self.workspace.x[1] - self.workspace.x[0]).powi(2)
                        + (self.workspace.y[1] - self.workspace.y[0]).powi(2)),
                "robust.reach_weight × planner.alpha × planner.reference_trace × the workspace diagonal²".into(),
            ),
            (
                "robust.localization_weight",
                r.localization_weight,
                r.localization_weight * p.alpha * trace_unit,
                format!("robust.localization_weight × planner.alpha × {unit_name}"),
            ),
            (
                "robust.effort_scale",
                r.effort_scale,
                r.effort_scale * p.gamma * u2,
                "robust.effort_scale × planner.gamma × quadrotor.u_max²".into(),
            ),
        ] {
            if !(0.0..=MAX_COST_TERM).contains(&v) {
                return Err(SettingsError::invalid(
                    field,
                    format!("{value:?}"),
                    format!(
                        "the cost term's scale {what} = {v:.3e} exceeds {MAX_COST_TERM:e}; the optimizer's \
                         quadratic model squares gradients of that size and overflows"
                    ),
                ));
            }
        }
        if !(reference.is_finite() && reference > 0.0) {
            return Err(SettingsError::invalid(
                "planner.reference_distance",
                format!("{:?}", p.reference_distance),
                format!("the reference trace tr_ref it implies is {reference:e}, not a positive finite number"),
            ));
        }
        Ok(())
    }
}

/// Largest body-vertex offset from the quadrotor centre, metres.
pub const MAX_BODY_EXTENT: f64 = 100.0;
/// Largest number of vertices of the body polygon.
pub const MAX_BODY_VERTICES: usize = 1000;
/// Largest team a scenario may ask for (memory grows with n², time with n³).
pub const MAX_QUADROTORS: usize = 200;
/// Largest horizon × team size (the planner's dense Hessian has (3·h·n)² entries).
pub const MAX_PLAN_STEPS: usize = 600;
/// Largest episode length (every step is recorded).
pub const MAX_STEPS: usize = 1_000_000;
/// Largest episode length × team size (a record of 1e7 quadrotor-steps takes about 1 GB of
/// memory and 2 GB of `steps.csv`).
pub const MAX_QUADROTOR_STEPS: usize = 10_000_000;
/// Largest `robust.block_steps` (the look-ahead is horizon × block_steps steps).
pub const MAX_BLOCK_STEPS: usize = 50;
/// Largest sample count of the sampling baselines per step (each sample is one cost
/// evaluation, tens of microseconds for three quadrotors).
pub const MAX_SAMPLES: usize = 100_000;
/// Largest number of lattice directions (the lattice is held in memory).
pub const MAX_LATTICE_DIRECTIONS: usize = 10_000;
/// Largest SQP iteration count per step.
pub const MAX_ITERATIONS: usize = 10_000;
/// Most planner threads (each holds its own scratch space).
pub const MAX_THREADS: usize = 256;
/// Largest number of slope-continuation rounds.
pub const MAX_CONTINUATION_ROUNDS: usize = 20;
/// Largest magnitude of any position or length, metres (10 km: far beyond a camera's range,
/// small enough that the geometry keeps sub-micrometre precision).
pub const MAX_COORDINATE: f64 = 1e4;
/// Largest speed or speed standard deviation, m/s.
pub const MAX_SPEED: f64 = 1e3;
/// Largest time step, seconds.
pub const MAX_DT: f64 = 1e3;
/// Largest sigmoid slope of the availability (after continuation), per metre.
pub const MAX_SLOPE: f64 = 1e6;
/// Largest planner time limit, milliseconds (one day).
pub const MAX_TIME_LIMIT_MS: f64 = 86_400_000.0;
/// Largest ratio of a prior or one-step process variance to the smallest measurement
/// variance (double precision has 16 significant digits).
pub const MAX_VARIANCE_RATIO: f64 = 1e16;
/// Largest scale of one weighted cost term.
pub const MAX_COST_TERM: f64 = 1e100;

fn check(field: &str, v: f64, ok: bool, reason: &str) -> Result<(), SettingsError> {
    // `{:?}` prints 1e200 as "1e200", not as 201 digits.
    if v.is_finite() && ok { Ok(()) } else { Err(SettingsError::invalid(field, format!("{v:?}"), reason)) }
}

/// Fixed-length arrays that reject a wrong length. serde's own `[f64; N]` stops reading after
/// N elements, so the TOML deserializer silently dropped the rest (`position = [0, 0, 4, 1]`
/// was taken as `[0, 0, 4]`, 3-D body vertices as 2-D).
pub(crate) mod exact {
    use serde::de::{Deserialize, Deserializer, Error};

    fn fixed<E: Error, const N: usize>(v: Vec<f64>) -> Result<[f64; N], E> {
        let len = v.len();
        v.try_into().map_err(|_| E::invalid_length(len, &format!("an array of exactly {N} numbers").as_str()))
    }

    /// `[f64; N]` from an array of exactly N numbers.
    pub fn array<'de, D: Deserializer<'de>, const N: usize>(d: D) -> Result<[f64; N], D::Error> {
        fixed(Vec::<f64>::deserialize(d)?)
    }

    /// A list of `[f64; N]`, each of exactly N numbers.
    pub fn arrays<'de, D: Deserializer<'de>, const N: usize>(d: D) -> Result<Vec<[f64; N]>, D::Error> {
        Vec::<Vec<f64>>::deserialize(d)?.into_iter().map(fixed).collect()
    }

    /// An optional list of `[f64; N]`.
    pub fn optional_arrays<'de, D: Deserializer<'de>, const N: usize>(d: D) -> Result<Option<Vec<[f64; N]>>, D::Error> {
        arrays(d).map(Some)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_setting_is_changed_by_its_dotted_key() {
        let s = Scenario::default();
        let t = s.with_setting("sensor.fov_x_deg", "30").unwrap();
        assert_eq!(t.sensor.fov_x_deg, 30.0);
        // Everything else is unchanged.
        assert_eq!(Scenario { sensor: s.sensor.clone(), ..t.clone() }, s);
        assert_eq!(s.with_setting("team.count", "5").unwrap().team.count, 5);
        assert!(!s.with_setting("safety.enabled", "false").unwrap().safety.enabled);
        // An unset optional setting takes a value.
        assert_eq!(s.with_setting("workspace.ceiling", "3.5").unwrap().workspace.ceiling, Some(3.5));
        for (key, value, needle) in [
            ("sensor.nope", "1", "no such setting"),
            ("nope.fov", "1", "no such setting"),
            ("team.count", "2.5", "integer"),
            ("sensor.fov_x_deg", "wide", "number"),
            ("team.count", "0", "team.count"),
            ("quadrotor.body", "1", "scalar"),
            ("sensor..x", "1", "dotted"),
        ] {
            let e = s.with_setting(key, value).unwrap_err().to_string();
            assert!(e.contains(needle), "{key}={value}: {e}");
        }
    }

    #[test]
    fn defaults_are_valid_and_round_trip_through_toml() {
        let s = Scenario::default();
        s.validate().unwrap();
        let text = s.to_toml_string();
        let back = Scenario::from_toml_str(&text, None).unwrap();
        assert_eq!(s, back);
    }

    #[test]
    fn spec_defaults() {
        let s = Scenario::default();
        assert_eq!(s.world.dt, 0.1);
        assert_eq!(s.cameras[0].position, [0.0, 0.0, 4.0]);
        assert_eq!((s.sensor.near, s.sensor.far), (0.3, 3.0));
        assert_eq!((s.planner.alpha, s.planner.beta, s.planner.gamma), (1e6, 1e2, 1.0));
        assert_eq!(s.visibility.slope, 20.0);
    }

    #[test]
    fn partial_file_keeps_other_defaults() {
        let s = Scenario::from_toml_str("[team]\ncount = 5\n[sensor]\nfar = 2.5\n", None).unwrap();
        assert_eq!(s.team.count, 5);
        assert_eq!(s.sensor.far, 2.5);
        assert_eq!(s.sensor.near, 0.3);
    }

    #[test]
    fn bad_values_name_the_field() {
        let cases = [
            ("[sensor]\nfov_x_deg = -3.0\n", "sensor.fov_x_deg"),
            ("[sensor]\nfar = 0.1\n", "sensor.far"),
            ("[world]\ndt = nan\n", "world.dt"),
            ("[team]\ncount = 0\n", "team.count"),
            ("[quadrotor]\nbody = [[0.0, 0.0], [1.0, 0.0]]\n", "quadrotor.body"),
            ("[quadrotor]\nbody = [[0,0],[2,0],[1,0.1],[2,2],[0,2]]\n", "quadrotor.body"),
            (
                "[quadrotor]\nbody = [[-1e200,-1e200],[1e200,-1e200],[1e200,1e200],[-1e200,1e200]]\n",
                "quadrotor.body[0][0]",
            ),
            ("[team]\ncount = 2\npositions = [[0.0, 0.0, 1.0]]\n", "team.positions"),
            ("[planner]\nhorizon = 0\n", "planner.horizon"),
            ("[planner]\nhorizon = 300\n", "planner.horizon"),
            ("[team]\ncount = 100000\n", "team.count"),
            ("[simulation]\nsteps = 100000000\n", "simulation.steps"),
        ];
        for (text, field) in cases {
            let err = Scenario::from_toml_str(text, None).unwrap_err();
            assert!(matches!(&err, SettingsError::Invalid { field: f, .. } if f == field), "{text}: {err}");
        }
    }

    /// The cases of the bad-input issue (found by trying ~950 inputs through the CLI), each
    /// rejected up front naming the setting that causes it.
    #[test]
    fn extreme_values_are_rejected_naming_the_setting() {
        let cases = [
            ("[planner]\ntime_limit_ms = 1e23\n", "planner.time_limit_ms"),
            ("[baselines]\nlattice_directions = 18446744073709551615\n", "baselines.lattice_directions"),
            ("[baselines]\nlattice_directions = 1000000000\n", "baselines.lattice_directions"),
            ("[baselines]\nrandom_samples = 1000000000\n", "baselines.random_samples"),
            ("[baselines]\nlattice_samples = 1000000000\n", "baselines.lattice_samples"),
            ("[planner]\nmax_iterations = 1000000000\n", "planner.max_iterations"),
            ("[planner]\nhorizon = 18446744073709551615\n", "planner.horizon"),
            ("[planner]\ncontinuation_rounds = 20\ncontinuation_factor = 1e300\n", "planner.continuation_factor"),
            ("[world]\ndt = 1e12\n", "world.dt"),
            // One step at u_max crosses the 6 m workspace.
            ("[world]\ndt = 100.0\n", "world.dt"),
            ("[sensor]\nsigma0 = 1e308\n", "sensor.sigma0"),
            ("[sensor]\nsigma0 = 1e-300\n", "sensor.sigma0"),
            ("[sensor]\nnoise_k = 1e200\n", "sensor.noise_k"),
            ("[target]\nsigma_a = 1e12\n", "target.sigma_a"),
            ("[target]\nvelocity_std = 1e8\n", "target.velocity_std"),
            ("[team]\nposition_std = 1e7\n", "team.position_std"),
            ("[sensor]\nnear = 1e308\n", "sensor.near"),
            ("[planner]\nalpha = 1e308\n", "planner.alpha"),
            ("[robust]\ncoverage_weight = 1e308\n", "robust.coverage_weight"),
            ("[team]\nradius = 1e308\n", "team.radius"),
            (
                "[[cameras]]\nposition = [1e308, 0, 4]\n[[cameras]]\nposition = [-1e308, 0, 4]\n",
                "cameras[0].position[0]",
            ),
            ("[trajectory]\nrandom_walk_step = 1e300\n", "trajectory.random_walk_step"),
            ("[trajectory]\nspeed = 1e308\n", "trajectory.speed"),
            ("[visibility]\nslope = 1e300\n", "visibility.slope"),
        ];
        for (text, field) in cases {
            let err = Scenario::from_toml_str(text, None).unwrap_err();
            assert!(matches!(&err, SettingsError::Invalid { field: f, .. } if f == field), "{text}: {err}");
        }
        // Each bound leaves room: values far beyond the defaults, yet below the bounds, pass.
        for text in [
            "[target]\nvelocity_std = 1e3\nposition_std = 1e5\n",
            "[sensor]\nsigma0 = 1e-6\n",
            "[planner]\nalpha = 1e50\n",
            "[baselines]\nrandom_samples = 100000\n",
            "[world]\ndt = 1.0\n",
        ] {
            Scenario::from_toml_str(text, None).unwrap_or_else(|e| panic!("{text}: {e}"));
        }
    }

    #[test]
    fn arrays_of_the_wrong_length_are_errors() {
        for text in [
            "[[cameras]]\nposition = [0, 0, 4, 1]\n",
            "[[cameras]]\nposition = [0, 4]\n",
            "[quadrotor]\nbody = [[0,0,0],[1,0,0],[0,1,0]]\n",
            "[workspace]\nx = [-3, 0, 3]\n",
            "[team]\ncount = 1\npositions = [[0, 0]]\n",
        ] {
            let err = Scenario::from_toml_str(text, None).unwrap_err();
            assert!(err.to_string().contains("expected an array of exactly"), "{text}: {err}");
        }
    }

    #[test]
    fn echoed_values_are_short() {
        let body: Vec<String> = (0..5000).map(|k| format!("[{}, 0.0]", k as f64 * 1e-3)).collect();
        let text = format!("[quadrotor]\nbody = [{}]\n", body.join(", "));
        let err = Scenario::from_toml_str(&text, None).unwrap_err().to_string();
        assert!(err.contains("quadrotor.body") && err.len() < 400, "{} characters: {err:.300}", err.len());
        // A parse error echoes the offending line: shortened too.
        let line = format!("[sensor]\nfov_x_deg = [{}]\n", vec!["1.0"; 100_000].join(","));
        let err = Scenario::from_toml_str(&line, None).unwrap_err().to_string();
        assert!(err.contains("fov_x_deg") && err.len() < 2000, "{} characters", err.len());
        // A byte-order mark is skipped.
        Scenario::from_toml_str("\u{feff}[team]\ncount = 2\n", None).unwrap();
    }

    #[test]
    fn unknown_and_mistyped_fields_are_parse_errors() {
        for text in ["[sensor]\nfov = 3.0\n", "[bogus]\n", "[team]\ncount = \"three\"\n", "not toml ["] {
            let err = Scenario::from_toml_str(text, Some("x.toml")).unwrap_err();
            assert!(matches!(err, SettingsError::Parse { .. }), "{text}: {err}");
            assert!(err.to_string().contains("x.toml"));
        }
    }

    #[test]
    fn clockwise_body_is_stored_counter_clockwise() {
        let s = Scenario::from_toml_str("[quadrotor]\nbody = [[0,0],[0,1],[1,1],[1,0]]\n", None).unwrap();
        let b = &s.quadrotor.body;
        let area2: f64 = (0..b.len())
            .map(|i| {
                let (p, q) = (b[i], b[(i + 1) % b.len()]);
                p[0] * q[1] - q[0] * p[1]
            })
            .sum();
        assert!(area2 > 0.0);
    }

    #[test]
    fn relative_trajectory_csv_is_resolved_against_the_scenario_file() {
        let dir = std::env::temp_dir().join(format!("occtrack-settings-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let f = dir.join("s.toml");
        std::fs::write(&f, "[trajectory]\nkind = \"csv\"\ncsv = \"path.csv\"\n").unwrap();
        let s = Scenario::from_file(&f).unwrap();
        assert_eq!(s.trajectory.csv.unwrap(), dir.join("path.csv"));
        let e = Scenario::from_file(&dir.join("missing.toml")).unwrap_err();
        assert!(e.to_string().contains("missing.toml"));
    }

    #[test]
    fn large_teams_start_in_layers_apart_and_inside() {
        // Up to the largest team: every pair is at least the layer spacing apart horizontally
        // or a layer apart vertically, and every quadrotor is inside the workspace.
        for n in [10, 11, 20, 37, 50, 100, 200] {
            let mut s = Scenario::default();
            s.team.count = n;
            let s = s.validated().unwrap_or_else(|e| panic!("n = {n}: {e}"));
            let p = s.team.initial_positions();
            assert_eq!(p.len(), n);
            let layers = n.div_ceil(10);
            let dz = if layers > 1 { 2.0 / (layers - 1) as f64 } else { f64::INFINITY };
            for i in 0..n {
                for j in i + 1..n {
                    let (h, v) = ((p[i].xy() - p[j].xy()).norm(), (p[i].z - p[j].z).abs());
                    assert!(h >= 0.7 - 1e-9 || v >= dz - 1e-9, "n = {n}: {i} and {j} at {h} m, {v} m");
                    assert!(v >= s.quadrotor.body_height || h >= 0.7 - 1e-9);
                }
            }
        }
        // Below `layered_from`, the paper's spiral.
        assert_eq!(Scenario::default().team.initial_positions()[0], nalgebra::Vector3::new(0.3, 0.0, 1.0));
    }

    #[test]
    fn spec9_initial_layout() {
        let t = TeamSettings::default();
        let p = t.initial_positions();
        assert_eq!(p.len(), 3);
        assert!((p[0][2] - 1.0).abs() < 1e-12 && (p[1][2] - 2.0).abs() < 1e-12 && (p[2][2] - 3.0).abs() < 1e-12);
        assert!((p[0][0] - 0.3).abs() < 1e-12 && p[0][1].abs() < 1e-12);
        let one = TeamSettings { count: 1, ..TeamSettings::default() }.initial_positions();
        assert_eq!(one[0][2], 3.0);
    }
}
