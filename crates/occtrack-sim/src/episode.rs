//! One closed-loop episode: truth, sensing, the joint EKF and one planner call per step.
//!
//! Step k (t_k → t_{k+1} = t_k + Δt):
//! 1. the planner gets the filter's belief and returns controls (finite, in the box);
//! 2. the true quadrotors move: p ← p + u Δt + q, q ~ N(0, (σ_v Δt)² I₃); the target moves to
//!    its path's position at t_{k+1};
//! 3. the filter predicts with the executed controls;
//! 4. exact visibility on the **true** positions decides which pairs produce a measurement;
//!    each is drawn as h(x) + r, r ~ N(0, R(d)) at the true distance; the filter fuses them;
//! 5. the step's metrics are recorded.
//!
//! Initial state (SPEC 8–9): the true team starts at the scenario's layout and the filter
//! starts at the true positions with the configured standard deviations; the target's initial
//! velocity estimate is its true initial velocity.
//!
//! Randomness: one ChaCha8 generator per purpose, all from the episode seed (streams 0 = motion
//! noise, 1 = measurement noise; trajectories and planners get their own streams), so the same
//! seed gives the same episode bit for bit (unless a planner time limit is set).

use std::time::Duration;

use geo::{Intersects, LineString, Polygon};
use nalgebra::{Matrix2, Vector2, Vector3};
use occtrack_core::Scenario;
use occtrack_core::error::EstimationError;
use occtrack_core::estimation::{Belief, JointEkf, Measurement};
use occtrack_core::geometry::{NO_OCCLUDER, OcclusionMode, Query, Visibility};
use occtrack_core::model::{JointModel, all_pairs};
use occtrack_planning::{ExitStatus, PlanRequest, Planner};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

use crate::trajectory::TargetPath;

/// A failure during an episode.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SimError {
    /// The filter failed at a step.
    #[error("step {step}: {source}")]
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
    /// True quadrotor positions.
    pub quadrotors: Vec<Vector3<f64>>,
    /// Estimated quadrotor positions.
    pub quadrotor_estimates: Vec<Vector3<f64>>,
    /// Executed controls.
    pub controls: Vec<Vector3<f64>>,
    /// Planner exit status.
    pub plan_status: ExitStatus,
    /// Planner iterations.
    pub plan_iterations: usize,
    /// Planner's cost of the chosen plan.
    pub plan_cost: f64,
    /// Planner wall time.
    pub plan_time: Duration,
    /// Smallest distance between two quadrotor centres, metres (∞ for one quadrotor).
    pub min_separation: f64,
    /// Pairs of bodies overlapping (polygons intersect, altitude difference < body height).
    pub collisions: usize,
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

/// Per-episode metrics (SPEC 10).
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
    /// Body-overlap count summed over steps (pair-steps).
    pub collisions: usize,
    /// Smallest quadrotor separation over the episode, metres (∞ → null for one quadrotor).
    pub min_separation_m: Option<f64>,
    /// Mean number of measurements per step.
    pub mean_measurements: f64,
    /// Planner wall time statistics, milliseconds.
    pub plan_time_ms: TimeStats,
    /// Steps per planner exit status.
    pub plan_status_counts: std::collections::BTreeMap<String, usize>,
}

impl EpisodeSummary {
    /// Summarises step records.
    pub fn from_records(records: &[StepRecord]) -> Self {
        let k = records.len().max(1) as f64;
        let errors: Vec<f64> = records.iter().map(|r| r.error).collect();
        let times: Vec<f64> = records.iter().map(|r| r.plan_time.as_secs_f64() * 1e3).collect();
        let min_sep = records.iter().map(|r| r.min_separation).fold(f64::INFINITY, f64::min);
        let mut counts = std::collections::BTreeMap::new();
        for r in records {
            *counts.entry(r.plan_status.to_string()).or_insert(0) += 1;
        }
        Self {
            mean_error_m: errors.iter().sum::<f64>() / k,
            max_error_m: errors.iter().cloned().fold(0.0, f64::max),
            rmse_m: (errors.iter().map(|e| e * e).sum::<f64>() / k).sqrt(),
            mean_target_trace: records.iter().map(|r| r.target_trace).sum::<f64>() / k,
            mean_target_nees: records.iter().map(|r| r.nees).sum::<f64>() / k,
            collisions: records.iter().map(|r| r.collisions).sum(),
            min_separation_m: min_sep.is_finite().then_some(min_sep),
            mean_measurements: records.iter().map(|r| r.measurements as f64).sum::<f64>() / k,
            plan_time_ms: TimeStats::of(&times),
            plan_status_counts: counts,
        }
    }
}

/// A finished episode.
#[derive(Debug, Clone, PartialEq)]
pub struct Episode {
    /// Initial true quadrotor positions.
    pub initial_quadrotors: Vec<Vector3<f64>>,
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
}

impl<'a> EpisodeSpec<'a> {
    /// The episode a scenario describes: its team layout (SPEC 9 or `team.positions`), its
    /// `simulation.steps` and `simulation.seed`, on `path`.
    pub fn from_scenario(scenario: &'a Scenario, path: &'a TargetPath) -> Self {
        Self {
            scenario,
            initial_quadrotors: scenario.team.initial_positions(),
            path,
            steps: scenario.simulation.steps,
            seed: scenario.simulation.seed,
        }
    }
}

fn normal3(rng: &mut ChaCha8Rng) -> Vector3<f64> {
    Vector3::new(StandardNormal.sample(rng), StandardNormal.sample(rng), StandardNormal.sample(rng))
}

fn body_polygon(body: &[[f64; 2]], c: &Vector3<f64>) -> Polygon<f64> {
    Polygon::new(LineString::from(body.iter().map(|v| (v[0] + c.x, v[1] + c.y)).collect::<Vec<_>>()), vec![])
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
    planner.reset();
    let mut records = Vec::with_capacity(spec.steps);
    let mut ms = Vec::with_capacity(pairs.len());
    for step in 0..spec.steps {
        let plan = planner.plan(&PlanRequest { belief: &belief, step });
        let u = plan.first().to_vec();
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
        ekf.update_all(&mut belief, &ms).map_err(|source| SimError::Filter { step, source })?;

        let estimate = layout.target_position(&belief.mean);
        let mut min_sep = f64::INFINITY;
        let mut collisions = 0;
        for i in 0..n {
            for j in i + 1..n {
                min_sep = min_sep.min((quads[j] - quads[i]).norm());
                if (quads[j].z - quads[i].z).abs() < sc.quadrotor.body_height
                    && body_polygon(&sc.quadrotor.body, &quads[i])
                        .intersects(&body_polygon(&sc.quadrotor.body, &quads[j]))
                {
                    collisions += 1;
                }
            }
        }
        let rec = StepRecord {
            step,
            time: (step + 1) as f64 * dt,
            target,
            estimate,
            error: (estimate - target).norm(),
            target_trace: belief.target_trace(layout, sc.planner.target_block),
            target_cov: belief.target_position_cov(layout),
            nees: belief.target_nees(layout, target),
            measurements: ms.len(),
            quadrotors: quads.clone(),
            quadrotor_estimates: (0..n).map(|i| layout.quad_position(&belief.mean, i)).collect(),
            controls: u,
            plan_status: plan.report.status,
            plan_iterations: plan.report.iterations,
            plan_cost: plan.report.cost,
            plan_time: plan.report.wall_time,
            min_separation: min_sep,
            collisions,
        };
        on_step(&rec);
        records.push(rec);
    }
    let summary = EpisodeSummary::from_records(&records);
    Ok(Episode { initial_quadrotors: spec.initial_quadrotors.clone(), records, summary })
}
