//! One closed-loop episode: truth, sensing, the joint EKF and one planner call per step.
//!
//! Step k (t_k → t_{k+1} = t_k + Δt):
//! 1. the planner gets the filter's belief and returns controls (finite, in the box); the
//!    safety layer ([`SafetyFilter`], on unless `safety.enabled = false`) changes the first
//!    control as little as possible so that the next step keeps the bodies apart and inside
//!    the workspace on the estimate, with a margin for its uncertainty;
//! 2. the true quadrotors move: p ← p + u Δt + q, q ~ N(0, (σ_v Δt)² I₃); the target moves to
//!    its path's position at t_{k+1};
//! 3. the filter predicts with the executed controls;
//! 4. exact visibility on the **true** positions decides which pairs produce a measurement;
//!    each is drawn as h(x) + r, r ~ N(0, R(d)) at the true distance; the filter fuses them;
//! 5. the step's metrics are recorded: among them whether the target counts as lost (error
//!    above `simulation.lost_error`, or no quadrotor has measured it for
//!    `simulation.lost_unseen_s`), the true clearance between bodies (distance of the true
//!    relative position to the overlap set, negative when overlapping) and the quadrotors
//!    outside the workspace.
//!
//! Initial state (MODEL.md §8–9): the true team starts at the scenario's layout and the filter
//! starts at the true positions with the configured standard deviations; the target's initial
//! velocity estimate is its true initial velocity.
//!
//! Randomness: one ChaCha8 generator per purpose, all from the episode seed (streams 0 = motion
//! noise, 1 = measurement noise; trajectories and planners get their own streams), so the same
//! seed gives the same episode bit for bit (unless a planner time limit is set).

use std::time::Duration;

use std::collections::BTreeMap;

use nalgebra::{Matrix2, Vector2, Vector3};
use occtrack_core::Scenario;
use occtrack_core::error::EstimationError;
use occtrack_core::estimation::{Belief, JointEkf, Measurement};
use occtrack_core::geometry::{NO_OCCLUDER, OcclusionMode, Query, SeparationShape, Visibility, smooth_availability};
use occtrack_core::model::{Entity, JointModel, all_pairs};
use occtrack_planning::safety::SafetyStatus;
use occtrack_planning::{ExitStatus, PlanRequest, Planner, SafetyFilter};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

use crate::trajectory::TargetPath;

/// A failure during an episode.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SimError {
    /// The filter failed at a step.
    #[error("the filter failed at step {step}")]
    Filter {
        /// Step index.
        step: usize,
        /// The filter's error.
        source: EstimationError,
    },
    /// The target path is shorter than the episode.
    #[error("target path has {have} positions, the episode needs {need}")]
    PathTooShort {
        /// Positions available.
        have: usize,
        /// Positions needed (steps + 1).
        need: usize,
    },
    /// The number of quadrotors does not match the initial positions.
    #[error("{0}")]
    Setup(String),
    /// A recorded quantity is NaN or infinite: the episode stops rather than write it.
    #[error("step {step}: {what} is not a finite number")]
    NonFinite {
        /// Step index.
        step: usize,
        /// Which quantity, e.g. `quadrotor 1 true position`.
        what: String,
    },
}

/// Stream numbers of the episode's random generators.
pub mod streams {
    /// Quadrotor motion noise.
    pub const MOTION: u64 = 0;
    /// Measurement noise.
    pub const MEASUREMENT: u64 = 1;
    /// The target trajectory (random walk).
    pub const TRAJECTORY: u64 = 2;
    /// The planner (random sampling).
    pub const PLANNER: u64 = occtrack_planning::PLANNER_STREAM;
}

/// A generator for `stream` of `seed`.
pub fn rng_for(seed: u64, stream: u64) -> ChaCha8Rng {
    let mut r = ChaCha8Rng::seed_from_u64(seed);
    r.set_stream(stream);
    r
}

/// One measurement as the simulator drew it and the filter fused it (`measurements.csv`,
/// docs/MODEL.md §10): with the episode's initial belief and the executed controls, everything
/// an independent filter needs to re-run the estimate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MeasurementLog {
    /// Who observed what.
    pub pair: occtrack_core::model::Pair,
    /// The measured vector (absolute position or relative position), metres.
    pub z: Vector3<f64>,
    /// Per-axis variance the simulator drew the noise with: R(d) at the true distance, m².
    pub noise_variance: f64,
    /// Per-axis variance the filter used: R(d̂) at the distance in its estimate when it fused
    /// this measurement (after the ones before it in this step), m².
    pub filter_variance: f64,
    /// The planner's model of this measurement's availability: the smooth δ of MODEL.md §4
    /// (slope `visibility.slope`, occlusions on) at the filter's predicted means of this step,
    /// before the update.
    pub predicted_availability: f64,
}

/// What happened at one step (at time t_{k+1}, after the update).
#[derive(Debug, Clone, PartialEq)]
pub struct StepRecord {
    /// Step index k.
    pub step: usize,
    /// Time t_{k+1}, seconds.
    pub time: f64,
    /// True target position.
    pub target: Vector2<f64>,
    /// Estimated target position.
    pub estimate: Vector2<f64>,
    /// ‖estimate − target‖, metres.
    pub error: f64,
    /// Trace of the target covariance block (planner's block setting).
    pub target_trace: f64,
    /// 2×2 covariance of the target position.
    pub target_cov: Matrix2<f64>,
    /// NEES of the target position.
    pub nees: f64,
    /// Measurements received.
    pub measurements: usize,
    /// Measurements of the target received.
    pub target_measurements: usize,
    /// Whether the target counts as lost at this step.
    pub lost: bool,
    /// True quadrotor positions.
    pub quadrotors: Vec<Vector3<f64>>,
    /// Estimated quadrotor positions.
    pub quadrotor_estimates: Vec<Vector3<f64>>,
    /// Executed controls (after the safety layer).
    pub controls: Vec<Vector3<f64>>,
    /// What the safety layer did.
    pub safety: SafetyStatus,
    /// Largest change the safety layer made to a control component, m/s.
    pub safety_correction: f64,
    /// Planner exit status.
    pub plan_status: ExitStatus,
    /// Planner iterations.
    pub plan_iterations: usize,
    /// Planner's cost of the chosen plan.
    pub plan_cost: f64,
    /// Planner wall time.
    pub plan_time: Duration,
    /// Pairs the plan considered after screening ([`occtrack_planning::PlanReport::pairs`]).
    pub plan_pairs: usize,
    /// Smallest distance between two quadrotor centres, metres (∞ for one quadrotor).
    pub min_separation: f64,
    /// Smallest true clearance between two bodies (distance of the relative position to the
    /// overlap set; negative when they overlap), metres (∞ for one quadrotor).
    pub min_clearance: f64,
    /// Pairs of bodies overlapping (polygons intersect, altitude difference < body height).
    pub collisions: usize,
    /// Quadrotors whose true centre is outside the workspace.
    pub outside_workspace: usize,
    /// The measurements of this step in the order the filter fused them (empty unless
    /// [`EpisodeSpec::log_measurements`]).
    pub measurement_log: Vec<MeasurementLog>,
    /// Covariance of each quadrotor's estimated position (empty unless
    /// [`EpisodeSpec::keep_replay`]).
    pub quadrotor_covariances: Vec<nalgebra::Matrix3<f64>>,
    /// The planner's whole plan of this step, step-major (h·n controls, before the safety
    /// layer; empty unless [`EpisodeSpec::keep_replay`]).
    pub plan_sequence: Vec<Vector3<f64>>,
}

impl StepRecord {
    /// The first quantity of the record that must be finite and is not. `min_separation`,
    /// `min_clearance` (∞ for one quadrotor) and `plan_cost` (not a number for planners
    /// without a cost) are exempt: they are written as empty cells.
    pub fn first_non_finite(&self) -> Option<String> {
        let scalars = [
            ("time", self.time),
            ("target position", self.target.x + self.target.y),
            ("target estimate", self.estimate.x + self.estimate.y),
            ("target error", self.error),
            ("target trace", self.target_trace),
            ("target NEES", self.nees),
            ("safety correction", self.safety_correction),
        ];
        if let Some((what, _)) = scalars.iter().find(|(_, v)| !v.is_finite()) {
            return Some((*what).to_owned());
        }
        for (i, ((q, e), u)) in self.quadrotors.iter().zip(&self.quadrotor_estimates).zip(&self.controls).enumerate() {
            for (what, v) in [("true position", q), ("estimated position", e), ("control", u)] {
                if !v.iter().all(|x| x.is_finite()) {
                    return Some(format!("quadrotor {i} {what}"));
                }
            }
        }
        None
    }
}

/// Decides, step by step, whether the target counts as lost (MODEL.md §11): its position error is
/// above `lost_error`, or no quadrotor has measured it for `lost_unseen_s`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LostTarget {
    lost_error: f64,
    unseen_limit: usize,
    unseen: usize,
}

impl LostTarget {
    /// The rule for steps of `dt` seconds: lost above `lost_error` metres, or after `unseen_s`
    /// seconds (rounded up to whole steps, at least one) without a target measurement.
    pub fn new(lost_error: f64, unseen_s: f64, dt: f64) -> Self {
        let unseen_limit = (unseen_s / dt - 1e-9).ceil().max(1.0) as usize;
        Self { lost_error, unseen_limit, unseen: 0 }
    }

    /// The rule of a scenario's `[simulation]` section.
    pub fn from_scenario(s: &Scenario) -> Self {
        Self::new(s.simulation.lost_error, s.simulation.lost_unseen_s, s.world.dt)
    }

    /// Records one step with position error `error` and `target_measurements` measurements of
    /// the target; returns whether the target counts as lost at this step.
    pub fn step(&mut self, error: f64, target_measurements: usize) -> bool {
        self.unseen = if target_measurements > 0 { 0 } else { self.unseen + 1 };
        // A NaN error counts as lost.
        error.is_nan() || error > self.lost_error || self.unseen >= self.unseen_limit
    }
}

/// Percentiles of the planner's wall time, milliseconds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TimeStats {
    /// Mean.
    pub mean: f64,
    /// Median.
    pub p50: f64,
    /// 95th percentile.
    pub p95: f64,
    /// Maximum.
    pub max: f64,
}

impl TimeStats {
    /// Statistics of `samples` (ms); nearest-rank percentiles.
    pub fn of(samples: &[f64]) -> Self {
        if samples.is_empty() {
            return Self { mean: 0.0, p50: 0.0, p95: 0.0, max: 0.0 };
        }
        let mut s = samples.to_vec();
        s.sort_by(f64::total_cmp);
        let rank = |p: f64| s[((p * s.len() as f64).ceil() as usize).clamp(1, s.len()) - 1];
        Self { mean: s.iter().sum::<f64>() / s.len() as f64, p50: rank(0.5), p95: rank(0.95), max: s[s.len() - 1] }
    }
}

/// Per-episode metrics (MODEL.md §10).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeSummary {
    /// Mean target position error, metres.
    pub mean_error_m: f64,
    /// Maximum target position error, metres.
    pub max_error_m: f64,
    /// Root mean square target position error, metres.
    pub rmse_m: f64,
    /// Mean trace of the target covariance block.
    pub mean_target_trace: f64,
    /// Mean NEES of the target position.
    pub mean_target_nees: f64,
    /// 99th percentile of the target position error, metres.
    pub error_p99_m: f64,
    /// Mean error over the last 10 s divided by the mean error over seconds 5–15 (above 1:
    /// the error grows); absent for episodes shorter than 25 s.
    pub drift_ratio: Option<f64>,
    /// Whether the target was lost at any step.
    pub lost_target: bool,
    /// Steps at which the target counted as lost.
    pub lost_steps: usize,
    /// Time the target counted as lost, seconds.
    pub lost_time_s: f64,
    /// Longest stretch of consecutive lost steps, seconds.
    pub longest_lost_s: f64,
    /// Body-overlap count summed over steps (pair-steps).
    pub collisions: usize,
    /// Smallest quadrotor centre distance over the episode, metres (null for one quadrotor).
    pub min_separation_m: Option<f64>,
    /// Smallest true clearance between two bodies over the episode, metres (negative when
    /// they overlapped; null for one quadrotor).
    pub min_clearance_m: Option<f64>,
    /// Quadrotor-steps with a true centre outside the workspace.
    pub workspace_violations: usize,
    /// Lowest and highest true altitude of any quadrotor, metres.
    pub altitude_range_m: [f64; 2],
    /// Steps at which the safety layer changed the planner's control.
    pub safety_interventions: usize,
    /// Largest change the safety layer made to a control component, m/s.
    pub safety_max_correction_mps: f64,
    /// Steps per safety-layer outcome.
    pub safety_status_counts: BTreeMap<String, usize>,
    /// Mean number of measurements per step.
    pub mean_measurements: f64,
    /// Planner wall time statistics, milliseconds (absent when timing is not recorded).
    pub plan_time_ms: Option<TimeStats>,
    /// Steps per planner exit status.
    pub plan_status_counts: BTreeMap<String, usize>,
    /// Mean number of pairs the planner considered per step after screening (MODEL.md
    /// §13.1; 0 for planners without a horizon cost).
    pub mean_plan_pairs: f64,
}

impl EpisodeSummary {
    /// Summarises step records of steps `dt` long. With `timing = false` the planner times are
    /// left out (they are the only quantity that is not reproducible from the seed).
    pub fn from_records(records: &[StepRecord], dt: f64, timing: bool) -> Self {
        let k = records.len().max(1) as f64;
        let errors: Vec<f64> = records.iter().map(|r| r.error).collect();
        let times: Vec<f64> = records.iter().map(|r| r.plan_time.as_secs_f64() * 1e3).collect();
        let min_sep = records.iter().map(|r| r.min_separation).fold(f64::INFINITY, f64::min);
        let min_clear = records.iter().map(|r| r.min_clearance).fold(f64::INFINITY, f64::min);
        let mut plan_counts = BTreeMap::new();
        let mut safety_counts = BTreeMap::new();
        for r in records {
            *plan_counts.entry(r.plan_status.to_string()).or_insert(0) += 1;
            *safety_counts.entry(r.safety.to_string()).or_insert(0) += 1;
        }
        let (mut longest, mut run) = (0usize, 0usize);
        for r in records {
            run = if r.lost { run + 1 } else { 0 };
            longest = longest.max(run);
        }
        let lost_steps = records.iter().filter(|r| r.lost).count();
        let mean_between = |from: f64, to: f64| {
            let e: Vec<f64> = records.iter().filter(|r| r.time > from && r.time <= to).map(|r| r.error).collect();
            e.iter().sum::<f64>() / e.len().max(1) as f64
        };
        let duration = records.last().map_or(0.0, |r| r.time);
        let drift_ratio = (duration >= 25.0).then(|| mean_between(duration - 10.0, duration) / mean_between(5.0, 15.0));
        let mut sorted = errors.clone();
        sorted.sort_by(f64::total_cmp);
        let altitudes = records.iter().flat_map(|r| r.quadrotors.iter().map(|q| q.z));
        let (zmin, zmax) = altitudes.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), z| (a.min(z), b.max(z)));
        Self {
            mean_error_m: errors.iter().sum::<f64>() / k,
            max_error_m: errors.iter().cloned().fold(0.0, f64::max),
            rmse_m: (errors.iter().map(|e| e * e).sum::<f64>() / k).sqrt(),
            mean_target_trace: records.iter().map(|r| r.target_trace).sum::<f64>() / k,
            mean_target_nees: records.iter().map(|r| r.nees).sum::<f64>() / k,
            error_p99_m: percentile(&sorted, 0.99),
            drift_ratio: drift_ratio.filter(|d| d.is_finite()),
            lost_target: lost_steps > 0,
            lost_steps,
            lost_time_s: lost_steps as f64 * dt,
            longest_lost_s: longest as f64 * dt,
            collisions: records.iter().map(|r| r.collisions).sum(),
            min_separation_m: min_sep.is_finite().then_some(min_sep),
            min_clearance_m: min_clear.is_finite().then_some(min_clear),
            workspace_violations: records.iter().map(|r| r.outside_workspace).sum(),
            altitude_range_m: if zmin.is_finite() { [zmin, zmax] } else { [f64::NAN; 2] },
            safety_interventions: records
                .iter()
                .filter(|r| !matches!(r.safety, SafetyStatus::Off | SafetyStatus::Unchanged))
                .count(),
            safety_max_correction_mps: records.iter().map(|r| r.safety_correction).fold(0.0, f64::max),
            safety_status_counts: safety_counts,
            mean_measurements: records.iter().map(|r| r.measurements as f64).sum::<f64>() / k,
            plan_time_ms: timing.then(|| TimeStats::of(&times)),
            plan_status_counts: plan_counts,
            mean_plan_pairs: records.iter().map(|r| r.plan_pairs as f64).sum::<f64>() / k,
        }
    }
}

/// Nearest-rank percentile of sorted values (0 for none).
fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return 0.0;
    }
    sorted[((p * sorted.len() as f64).ceil() as usize).clamp(1, sorted.len()) - 1]
}

/// A finished episode.
#[derive(Debug, Clone, PartialEq)]
pub struct Episode {
    /// Initial true quadrotor positions.
    pub initial_quadrotors: Vec<Vector3<f64>>,
    /// The filter's initial belief (MODEL.md §8–9).
    pub initial_belief: Belief,
    /// One record per step.
    pub records: Vec<StepRecord>,
    /// Metrics over the episode.
    pub summary: EpisodeSummary,
}

/// Everything an episode needs besides the planner.
#[derive(Debug, Clone)]
pub struct EpisodeSpec<'a> {
    /// The scenario (team size taken from `initial_quadrotors`).
    pub scenario: &'a Scenario,
    /// True initial quadrotor positions.
    pub initial_quadrotors: Vec<Vector3<f64>>,
    /// The target's true path (at least `steps + 1` positions).
    pub path: &'a TargetPath,
    /// Number of steps.
    pub steps: usize,
    /// Seed of the motion and measurement noise.
    pub seed: u64,
    /// Record planner wall times in the summary (off: the summary depends only on the seed).
    pub timing: bool,
    /// Keep every measurement in [`StepRecord::measurement_log`] (off by default: studies do
    /// not need it and it grows with the team).
    pub log_measurements: bool,
    /// Keep every plan ([`StepRecord::plan_sequence`]) and the quadrotors' position covariances
    /// ([`StepRecord::quadrotor_covariances`]) for a 3D replay (off by default; memory grows as
    /// steps × n·(h + 3)).
    pub keep_replay: bool,
}

impl<'a> EpisodeSpec<'a> {
    /// The episode a scenario describes: its team layout (MODEL.md §9 or `team.positions`), its
    /// `simulation.steps` and `simulation.seed`, on `path`.
    pub fn from_scenario(scenario: &'a Scenario, path: &'a TargetPath) -> Self {
        Self {
            scenario,
            initial_quadrotors: scenario.team.initial_positions(),
            path,
            steps: scenario.simulation.steps,
            seed: scenario.simulation.seed,
            timing: true,
            log_measurements: false,
            keep_replay: false,
        }
    }
}

fn normal3(rng: &mut ChaCha8Rng) -> Vector3<f64> {
    Vector3::new(StandardNormal.sample(rng), StandardNormal.sample(rng), StandardNormal.sample(rng))
}

/// Runs one episode with `planner`, calling `on_step` after every step (for progress bars).
pub fn run_episode(
    spec: &EpisodeSpec<'_>,
    planner: &mut dyn Planner,
    mut on_step: impl FnMut(&StepRecord),
) -> Result<Episode, SimError> {
    let sc = spec.scenario;
    let n = spec.initial_quadrotors.len();
    if n == 0 {
        return Err(SimError::Setup("an episode needs at least one quadrotor".into()));
    }
    if spec.path.positions.len() < spec.steps + 1 {
        return Err(SimError::PathTooShort { have: spec.path.positions.len(), need: spec.steps + 1 });
    }
    let model = JointModel::new(sc, n);
    let layout = model.layout;
    let pairs = all_pairs(sc.cameras.len(), n);
    let mut vis = Visibility::from_scenario(sc);
    let mut ekf = JointEkf::new(model.clone());
    let mut motion_rng = rng_for(spec.seed, streams::MOTION);
    let mut meas_rng = rng_for(spec.seed, streams::MEASUREMENT);
    let dt = sc.world.dt;
    let sigma_q = sc.quadrotor.sigma_v * dt;

    let mut quads = spec.initial_quadrotors.clone();
    let mut belief = Belief::initial(sc, &quads, spec.path.positions[0], spec.path.initial_velocity());
    let initial_belief = belief.clone();
    let mut variances = Vec::new();
    let mut safety = SafetyFilter::new(sc, n);
    let shape = SeparationShape::from_scenario(sc);
    let ws = &sc.workspace;
    let ceiling = sc.ceiling();
    let mut lost = LostTarget::from_scenario(sc);
    planner.reset();
    safety.reset();
    let mut records = Vec::with_capacity(spec.steps);
    let mut ms = Vec::with_capacity(pairs.len());
    for step in 0..spec.steps {
        let plan = planner.plan(&PlanRequest { belief: &belief, step });
        let mut u = plan.first().to_vec();
        let guard = safety.filter(&belief, &mut u);
        for (p, ui) in quads.iter_mut().zip(&u) {
            *p += ui * dt + normal3(&mut motion_rng) * sigma_q;
        }
        let target = spec.path.positions[step + 1];
        ekf.predict(&mut belief, &u).map_err(|source| SimError::Filter { step, source })?;

        // Sensing on the true state.
        let mut truth = belief.mean.clone();
        for (i, p) in quads.iter().enumerate() {
            truth.fixed_rows_mut::<3>(layout.quadrotor(i)).copy_from(p);
        }
        truth.fixed_rows_mut::<2>(layout.target()).copy_from(&target);
        ms.clear();
        for &pair in &pairs {
            let q = Query {
                camera: model.measurement.observer_position(&truth, pair.observer),
                observed: layout.entity_point(&truth, pair.observed),
                bodies: &quads,
                skip: [
                    pair.observer_quadrotor().unwrap_or(NO_OCCLUDER),
                    pair.observed_quadrotor().unwrap_or(NO_OCCLUDER),
                ],
            };
            if vis.signed_distance(&q, OcclusionMode::Occluding, f64::INFINITY).visible() {
                let sd = model.measurement.noise.variance(model.measurement.distance(&truth, pair)).sqrt();
                ms.push(Measurement { pair, z: model.measurement.predict(&truth, pair) + normal3(&mut meas_rng) * sd });
            }
        }
        let mut measurement_log = Vec::new();
        if spec.log_measurements {
            // The planner's availability model at the predicted means (before the update).
            let predicted: Vec<Vector3<f64>> = (0..n).map(|i| layout.quad_position(&belief.mean, i)).collect();
            for m in &ms {
                let q = Query {
                    camera: model.measurement.observer_position(&belief.mean, m.pair.observer),
                    observed: layout.entity_point(&belief.mean, m.pair.observed),
                    bodies: &predicted,
                    skip: [
                        m.pair.observer_quadrotor().unwrap_or(NO_OCCLUDER),
                        m.pair.observed_quadrotor().unwrap_or(NO_OCCLUDER),
                    ],
                };
                let sd = vis.signed_distance(&q, OcclusionMode::Occluding, f64::INFINITY).value;
                measurement_log.push(MeasurementLog {
                    pair: m.pair,
                    z: m.z,
                    noise_variance: model.measurement.noise.variance(model.measurement.distance(&truth, m.pair)),
                    filter_variance: 0.0,
                    predicted_availability: smooth_availability(sd, sc.visibility.slope),
                });
            }
            ekf.update_all_logged(&mut belief, &ms, &mut variances)
                .map_err(|source| SimError::Filter { step, source })?;
            for (l, r) in measurement_log.iter_mut().zip(&variances) {
                l.filter_variance = *r;
            }
        } else {
            ekf.update_all(&mut belief, &ms).map_err(|source| SimError::Filter { step, source })?;
        }

        let estimate = layout.target_position(&belief.mean);
        let mut min_sep = f64::INFINITY;
        let mut min_clear = f64::INFINITY;
        let mut collisions = 0;
        for i in 0..n {
            for j in i + 1..n {
                let delta = quads[j] - quads[i];
                min_sep = min_sep.min(delta.norm());
                min_clear = min_clear.min(shape.query(&delta).distance);
                if shape.overlaps(&delta) {
                    collisions += 1;
                }
            }
        }
        let outside = quads
            .iter()
            .filter(|q| {
                !(q.z >= ws.floor
                    && q.z <= ceiling
                    && (ws.x[0]..=ws.x[1]).contains(&q.x)
                    && (ws.y[0]..=ws.y[1]).contains(&q.y))
            })
            .count();
        let target_ms = ms.iter().filter(|m| m.pair.observed == Entity::Target).count();
        let error = (estimate - target).norm();
        let rec = StepRecord {
            step,
            time: (step + 1) as f64 * dt,
            target,
            estimate,
            error,
            target_trace: belief.target_trace(layout, sc.planner.target_block),
            target_cov: belief.target_position_cov(layout),
            nees: belief.target_nees(layout, target),
            measurements: ms.len(),
            target_measurements: target_ms,
            lost: lost.step(error, target_ms),
            quadrotors: quads.clone(),
            quadrotor_estimates: (0..n).map(|i| layout.quad_position(&belief.mean, i)).collect(),
            controls: u,
            safety: guard.status,
            safety_correction: guard.correction,
            plan_status: plan.report.status,
            plan_iterations: plan.report.iterations,
            plan_cost: plan.report.cost,
            plan_time: plan.report.wall_time,
            plan_pairs: plan.report.pairs,
            min_separation: min_sep,
            min_clearance: min_clear,
            collisions,
            outside_workspace: outside,
            measurement_log,
            plan_sequence: if spec.keep_replay { plan.sequence.clone() } else { Vec::new() },
            quadrotor_covariances: if spec.keep_replay {
                (0..n)
                    .map(|i| {
                        let o = layout.quadrotor(i);
                        belief.cov.fixed_view::<3, 3>(o, o).into_owned()
                    })
                    .collect()
            } else {
                Vec::new()
            },
        };
        if let Some(what) = rec.first_non_finite() {
            return Err(SimError::NonFinite { step, what });
        }
        on_step(&rec);
        records.push(rec);
    }
    let summary = EpisodeSummary::from_records(&records, dt, spec.timing);
    Ok(Episode { initial_quadrotors: spec.initial_quadrotors.clone(), initial_belief, records, summary })
}

#[cfg(test)]
mod lost_tests {
    use super::LostTarget;

    #[test]
    fn lost_by_error_or_by_a_second_without_a_target_measurement() {
        // Δt = 0.1 s: ten steps without a target measurement make one second.
        let mut rule = LostTarget::new(0.5, 1.0, 0.1);
        // Seen, small error: not lost.
        assert!(!rule.step(0.1, 1));
        // A large error is lost at once, even when measured.
        assert!(rule.step(0.6, 2));
        assert!(!rule.step(0.5, 1), "exactly at the threshold is not lost");
        // Nine unseen steps with a small error are not lost; the tenth is.
        for k in 1..10 {
            assert!(!rule.step(0.1, 0), "unseen step {k}");
        }
        assert!(rule.step(0.1, 0));
        assert!(rule.step(0.1, 0));
        // One measurement resets the count.
        assert!(!rule.step(0.1, 1));
        assert!(!rule.step(0.1, 0));
        // A NaN error counts as lost.
        assert!(rule.step(f64::NAN, 1));
        // 0.25 s at Δt = 0.1 rounds up to 3 steps.
        let mut short = LostTarget::new(0.5, 0.25, 0.1);
        assert!(!short.step(0.0, 0) && !short.step(0.0, 0) && short.step(0.0, 0));
    }
}
