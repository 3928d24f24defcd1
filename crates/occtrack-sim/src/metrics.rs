//! What an episode records and how it is summarised: the per-step record, the lost-target
//! rule, the planner-time percentiles, the episode summary (MODEL.md §10), and the metrics of
//! the true bodies (separation, clearance, collisions, workspace).

use std::collections::BTreeMap;
use std::time::Duration;

use nalgebra::{Matrix2, Vector2, Vector3};
use occtrack_core::Scenario;
use occtrack_core::geometry::SeparationShape;
use occtrack_planning::ExitStatus;
use occtrack_planning::safety::SafetyStatus;
use serde::{Deserialize, Serialize};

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
    /// before the update (with cameras on their own clocks, MODEL.md §3.2: at the belief of the
    /// step's start, which the planner planned on).
    pub predicted_availability: f64,
    /// For an unlabelled detection (`sensor.labelled = false`): where it came from and what
    /// the filter made of it (`pair.observed` is then the associated target, or the source
    /// when none was); `None` for a labelled measurement.
    pub detection: Option<DetectionLog>,
    /// With cameras on their own clocks (MODEL.md §3.2): when it was captured and when it
    /// reached the filter, seconds; `None` on the paper's clock (captured at the step's end and
    /// fused at once).
    pub clock: Option<(f64, f64)>,
}

/// The truth and the association of one unlabelled detection (MODEL.md §5.1).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DetectionLog {
    /// The target it is a detection of, or `None` for clutter.
    pub source: Option<usize>,
    /// The target the filter associated it with, or `None` (treated as clutter).
    pub associated: Option<usize>,
    /// The association probability of `associated` (1 for nearest neighbour; 0 when none).
    pub weight: f64,
    /// Fused by the Schmidt update that leaves the quadrotors' estimates alone (its target's
    /// track being re-acquired, MODEL.md §5.1).
    pub targets_only: bool,
}

/// The unlabelled detections of one step.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct DetectionCounts {
    /// Detections reported (of targets and false).
    pub detections: usize,
    /// False detections among them.
    pub clutter: usize,
    /// Detections the filter associated with a target they are not from (clutter included).
    pub misassociated: usize,
    /// Tracks the filter found lost at this step and widened (MODEL.md §5.1, track quality).
    pub track_resets: usize,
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
    /// Executed controls (after the safety layer): the commands sent at this step.
    pub controls: Vec<Vector3<f64>>,
    /// The velocities the quadrotors flew during the step (MODEL.md §2.1): the commands
    /// themselves in the paper's model; with robots that lag, the response to the command sent
    /// `latency_steps` earlier. The filter predicts with these.
    pub flown: Vec<Vector3<f64>>,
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
    /// Whether the planner searched for a lost target ([`occtrack_planning::PlanReport::searching`]).
    pub plan_searching: bool,
    /// Whether the planner drew a quadrotor to a fixed camera
    /// ([`occtrack_planning::PlanReport::anchoring`]).
    pub plan_anchoring: bool,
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
    /// The posterior Cramér–Rao bound of the target position after this step's update: tr of
    /// its 2 × 2 block, m² (MODEL.md §11.8; `None` unless [`EpisodeSpec::pcrb`]).
    pub target_bound: Option<f64>,
    /// With several targets, each one's step (the fields above then aggregate them: `error`,
    /// `target_trace`, `nees` and `target_bound` are the means over the targets,
    /// `target_measurements` the sum, `lost` whether any is lost; `target`, `estimate` and
    /// `target_cov` are the first target's). Empty with one target.
    pub targets: Vec<TargetStep>,
    /// With unlabelled detections, their counts at this step; `None` when labelled.
    pub detections: Option<DetectionCounts>,
}

/// One target's part of a step of an episode with several targets.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TargetStep {
    /// True position.
    pub truth: Vector2<f64>,
    /// Estimated position.
    pub estimate: Vector2<f64>,
    /// ‖estimate − truth‖, metres.
    pub error: f64,
    /// Trace of its covariance block (the planner's block setting).
    pub trace: f64,
    /// 2×2 covariance of its position.
    pub cov: Matrix2<f64>,
    /// NEES of its position.
    pub nees: f64,
    /// Measurements of it received.
    pub measurements: usize,
    /// Whether it counts as lost.
    pub lost: bool,
    /// The posterior Cramér–Rao bound of its position, m² (as [`StepRecord::target_bound`]).
    pub bound: Option<f64>,
}

/// The target metrics of an episode (for one target of several: `summary.json`'s `targets`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TargetSummary {
    /// Mean position error, metres.
    pub mean_error_m: f64,
    /// Maximum position error, metres.
    pub max_error_m: f64,
    /// Root mean square position error, metres.
    pub rmse_m: f64,
    /// Its posterior Cramér–Rao bound, metres (absent when the bound was not computed).
    #[serde(default)]
    pub rmse_bound_m: Option<f64>,
    /// Mean trace of its covariance block.
    pub mean_target_trace: f64,
    /// Mean NEES of its position.
    pub mean_target_nees: f64,
    /// 99th percentile of the position error, metres.
    pub error_p99_m: f64,
    /// Mean error over the last 10 s divided by the mean error over seconds 5–15; absent for
    /// episodes shorter than 25 s.
    pub drift_ratio: Option<f64>,
    /// Whether it was lost at any step.
    pub lost_target: bool,
    /// Steps at which it counted as lost.
    pub lost_steps: usize,
    /// Time it counted as lost, seconds.
    pub lost_time_s: f64,
    /// Longest stretch of consecutive lost steps, seconds.
    pub longest_lost_s: f64,
}

/// One step of one target as [`TargetSummary::of`] reads it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TargetSample {
    /// Time of the step, seconds.
    pub time: f64,
    /// Position error, metres.
    pub error: f64,
    /// Trace of the covariance block.
    pub trace: f64,
    /// NEES of the position.
    pub nees: f64,
    /// The bound's tr, m².
    pub bound: Option<f64>,
    /// Lost at this step.
    pub lost: bool,
}

impl TargetSummary {
    /// The metrics of one target's steps (each `dt` long).
    pub fn of(samples: &[TargetSample], dt: f64) -> Self {
        let k = samples.len().max(1) as f64;
        let errors: Vec<f64> = samples.iter().map(|s| s.error).collect();
        let (mut longest, mut run) = (0usize, 0usize);
        for s in samples {
            run = if s.lost { run + 1 } else { 0 };
            longest = longest.max(run);
        }
        let lost_steps = samples.iter().filter(|s| s.lost).count();
        let mean_between = |from: f64, to: f64| {
            let e: Vec<f64> = samples.iter().filter(|s| s.time > from && s.time <= to).map(|s| s.error).collect();
            e.iter().sum::<f64>() / e.len().max(1) as f64
        };
        let duration = samples.last().map_or(0.0, |s| s.time);
        let drift_ratio = (duration >= 25.0).then(|| mean_between(duration - 10.0, duration) / mean_between(5.0, 15.0));
        let mut sorted = errors.clone();
        sorted.sort_by(f64::total_cmp);
        Self {
            mean_error_m: errors.iter().sum::<f64>() / k,
            max_error_m: errors.iter().cloned().fold(0.0, f64::max),
            rmse_m: (errors.iter().map(|e| e * e).sum::<f64>() / k).sqrt(),
            rmse_bound_m: samples
                .iter()
                .map(|s| s.bound)
                .sum::<Option<f64>>()
                .filter(|_| !samples.is_empty())
                .map(|b| (b / k).sqrt()),
            mean_target_trace: samples.iter().map(|s| s.trace).sum::<f64>() / k,
            mean_target_nees: samples.iter().map(|s| s.nees).sum::<f64>() / k,
            error_p99_m: percentile(&sorted, 0.99),
            drift_ratio: drift_ratio.filter(|d| d.is_finite()),
            lost_target: lost_steps > 0,
            lost_steps,
            lost_time_s: lost_steps as f64 * dt,
            longest_lost_s: longest as f64 * dt,
        }
    }
}

/// GOSPA (generalised optimal sub-pattern assignment; Rahmathullah, García-Fernández and
/// Svensson, FUSION 2017) between equally many true and estimated points with p = 2, cut-off
/// `c` and α = 2: √(min over assignments π of Σ_i min(‖x_i − y_π(i)‖, c)²) (with equal
/// cardinalities there is no miss or false-target term; a pair farther apart than c costs c²,
/// what a miss and a false target cost together). The assignment is Kuhn–Munkres
/// (`pathfinding`) on the distances in integer units of 10⁻¹² m²; the value is then computed
/// in floating point from the assignment found.
pub fn gospa(truth: &[Vector2<f64>], estimates: &[Vector2<f64>], c: f64) -> f64 {
    let cost = |i: usize, j: usize| (truth[i] - estimates[j]).norm().min(c).powi(2);
    gospa_assignment(truth, estimates, c).iter().enumerate().map(|(i, &j)| cost(i, j)).sum::<f64>().sqrt()
}

/// The assignment of [`gospa`]: for each of the first min(|truth|, |estimates|) true targets,
/// its estimate.
pub fn gospa_assignment(truth: &[Vector2<f64>], estimates: &[Vector2<f64>], c: f64) -> Vec<usize> {
    let m = truth.len().min(estimates.len());
    if m == 0 {
        return Vec::new();
    }
    let cost = |i: usize, j: usize| (truth[i] - estimates[j]).norm().min(c).powi(2);
    let weights: Vec<i64> =
        (0..m).flat_map(|i| (0..m).map(move |j| (i, j))).map(|(i, j)| -(cost(i, j) * 1e12).round() as i64).collect();
    pathfinding::matrix::Matrix::from_vec(m, m, weights)
        .map(|w| pathfinding::kuhn_munkres::kuhn_munkres(&w).1)
        .unwrap_or_else(|_| (0..m).collect())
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
            ("target position bound", self.target_bound.unwrap_or(0.0)),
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
        for (i, w) in self.flown.iter().enumerate() {
            if !w.iter().all(|x| x.is_finite()) {
                return Some(format!("quadrotor {i} flown velocity"));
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
    /// The posterior Cramér–Rao bound of that root mean square error, √(mean over steps of the
    /// bound's tr), metres (MODEL.md §11.8; absent when the bound was not computed).
    #[serde(default)]
    pub rmse_bound_m: Option<f64>,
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
    /// Steps at which the planner searched for a lost target (`robust`, MODEL.md §11.6).
    #[serde(default)]
    pub search_steps: usize,
    /// Steps at which the planner drew a quadrotor to a fixed camera (`robust`'s anchor,
    /// MODEL.md §11.6).
    #[serde(default)]
    pub anchor_steps: usize,
    /// With several targets, each one's metrics (the target metrics above are then those of
    /// the per-step aggregates of [`StepRecord::targets`]); absent with one target.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub targets: Vec<TargetSummary>,
    /// With several targets, the mean over steps of the GOSPA distance between the true and
    /// the estimated target positions ([`gospa`], c = `simulation.lost_error`), metres; absent
    /// with one target.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gospa_m: Option<f64>,
    /// With several targets, the identity swaps: the estimate-steps at which an estimate's
    /// true target (by the GOSPA assignment, pairs within the cut-off) differs from the one
    /// it had at the step before; absent with one target.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub identity_swaps: Option<usize>,
    /// With unlabelled detections: detections reported, false ones among them, and those the
    /// filter associated with a target they are not from, summed over the steps; absent when
    /// labelled.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub detections: Option<DetectionTotals>,
}

/// The unlabelled detections of an episode ([`EpisodeSummary::detections`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct DetectionTotals {
    /// Detections reported (of targets and false).
    pub detections: usize,
    /// False detections among them.
    pub clutter: usize,
    /// Detections associated with a target they are not from (clutter included).
    pub misassociated: usize,
    /// Times a track was found lost and widened (MODEL.md §5.1, track quality).
    #[serde(default)]
    pub track_resets: usize,
}

impl EpisodeSummary {
    /// Summarises step records of steps `dt` long. With `timing = false` the planner times are
    /// left out (they are the only quantity that is not reproducible from the seed).
    pub fn from_records(records: &[StepRecord], dt: f64, timing: bool) -> Self {
        Self::from_records_with(records, dt, timing, 0.0)
    }

    /// [`Self::from_records`], with the GOSPA cut-off `gospa_cutoff` (m) for an episode of
    /// several targets.
    pub fn from_records_with(records: &[StepRecord], dt: f64, timing: bool, gospa_cutoff: f64) -> Self {
        let k = records.len().max(1) as f64;
        let times: Vec<f64> = records.iter().map(|r| r.plan_time.as_secs_f64() * 1e3).collect();
        let min_sep = records.iter().map(|r| r.min_separation).fold(f64::INFINITY, f64::min);
        let min_clear = records.iter().map(|r| r.min_clearance).fold(f64::INFINITY, f64::min);
        let mut plan_counts = BTreeMap::new();
        let mut safety_counts = BTreeMap::new();
        for r in records {
            *plan_counts.entry(r.plan_status.to_string()).or_insert(0) += 1;
            *safety_counts.entry(r.safety.to_string()).or_insert(0) += 1;
        }
        let top: Vec<TargetSample> = records
            .iter()
            .map(|r| TargetSample {
                time: r.time,
                error: r.error,
                trace: r.target_trace,
                nees: r.nees,
                bound: r.target_bound,
                lost: r.lost,
            })
            .collect();
        let t = TargetSummary::of(&top, dt);
        let altitudes = records.iter().flat_map(|r| r.quadrotors.iter().map(|q| q.z));
        let (zmin, zmax) = altitudes.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), z| (a.min(z), b.max(z)));
        Self {
            mean_error_m: t.mean_error_m,
            max_error_m: t.max_error_m,
            rmse_m: t.rmse_m,
            rmse_bound_m: t.rmse_bound_m,
            mean_target_trace: t.mean_target_trace,
            mean_target_nees: t.mean_target_nees,
            error_p99_m: t.error_p99_m,
            drift_ratio: t.drift_ratio,
            lost_target: t.lost_target,
            lost_steps: t.lost_steps,
            lost_time_s: t.lost_time_s,
            longest_lost_s: t.longest_lost_s,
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
            search_steps: records.iter().filter(|r| r.plan_searching).count(),
            anchor_steps: records.iter().filter(|r| r.plan_anchoring).count(),
            targets: (0..records.first().map_or(0, |r| r.targets.len()))
                .map(|j| {
                    let samples: Vec<TargetSample> = records
                        .iter()
                        .map(|r| {
                            let t = &r.targets[j];
                            TargetSample {
                                time: r.time,
                                error: t.error,
                                trace: t.trace,
                                nees: t.nees,
                                bound: t.bound,
                                lost: t.lost,
                            }
                        })
                        .collect();
                    TargetSummary::of(&samples, dt)
                })
                .collect(),
            gospa_m: records.first().filter(|r| !r.targets.is_empty()).map(|_| {
                records
                    .iter()
                    .map(|r| {
                        let truth: Vec<_> = r.targets.iter().map(|t| t.truth).collect();
                        let est: Vec<_> = r.targets.iter().map(|t| t.estimate).collect();
                        gospa(&truth, &est, gospa_cutoff)
                    })
                    .sum::<f64>()
                    / k
            }),
            identity_swaps: records.first().filter(|r| !r.targets.is_empty()).map(|_| {
                let steps = records.iter().map(|r| {
                    (r.targets.iter().map(|t| t.truth).collect(), r.targets.iter().map(|t| t.estimate).collect())
                });
                identity_swaps(steps, gospa_cutoff)
            }),
            detections: records.first().and_then(|r| r.detections).map(|_| {
                let mut t = DetectionTotals::default();
                for c in records.iter().filter_map(|r| r.detections) {
                    t.detections += c.detections;
                    t.clutter += c.clutter;
                    t.misassociated += c.misassociated;
                    t.track_resets += c.track_resets;
                }
                t
            }),
        }
    }
}

/// [`EpisodeSummary::identity_swaps`] of the steps' (true, estimated) target positions with
/// the cut-off `c`: per step, the true target each estimate is assigned to by GOSPA (if within
/// `c`); a swap is an estimate whose true target is another than at the step before (an
/// estimate without one at either step is not counted).
pub fn identity_swaps(steps: impl IntoIterator<Item = (Vec<Vector2<f64>>, Vec<Vector2<f64>>)>, c: f64) -> usize {
    let mut previous: Vec<Option<usize>> = Vec::new();
    let mut swaps = 0;
    for (truth, est) in steps {
        // owner[e]: the truth assigned to estimate e, if within the cut-off.
        let mut owner = vec![None; est.len()];
        for (i, e) in gospa_assignment(&truth, &est, c).into_iter().enumerate() {
            if (truth[i] - est[e]).norm() < c {
                owner[e] = Some(i);
            }
        }
        if !previous.is_empty() {
            swaps += owner.iter().zip(&previous).filter(|(a, b)| a.is_some() && b.is_some() && a != b).count();
        }
        previous = owner;
    }
    swaps
}

/// Nearest-rank percentile of sorted values (0 for none).
fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return 0.0;
    }
    sorted[((p * sorted.len() as f64).ceil() as usize).clamp(1, sorted.len()) - 1]
}

/// Metrics of the true bodies at one step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BodyMetrics {
    /// Smallest distance between two quadrotor centres, metres (∞ for one quadrotor).
    pub min_separation: f64,
    /// Smallest true clearance between two bodies, metres (∞ for one quadrotor).
    pub min_clearance: f64,
    /// Pairs of bodies overlapping.
    pub collisions: usize,
    /// Quadrotors whose centre is outside the workspace.
    pub outside_workspace: usize,
}

impl BodyMetrics {
    /// The metrics of the true positions `quads` under `scenario`'s bodies and workspace.
    pub fn of(quads: &[Vector3<f64>], shape: &SeparationShape, scenario: &Scenario) -> Self {
        let n = quads.len();
        let (mut min_separation, mut min_clearance, mut collisions) = (f64::INFINITY, f64::INFINITY, 0);
        for i in 0..n {
            for j in i + 1..n {
                let delta = quads[j] - quads[i];
                min_separation = min_separation.min(delta.norm());
                min_clearance = min_clearance.min(shape.query(&delta).distance);
                if shape.overlaps(&delta) {
                    collisions += 1;
                }
            }
        }
        let ws = &scenario.workspace;
        let ceiling = scenario.ceiling();
        let outside_workspace = quads
            .iter()
            .filter(|q| {
                !(q.z >= ws.floor
                    && q.z <= ceiling
                    && (ws.x[0]..=ws.x[1]).contains(&q.x)
                    && (ws.y[0]..=ws.y[1]).contains(&q.y))
            })
            .count();
        Self { min_separation, min_clearance, collisions, outside_workspace }
    }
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

/// The mean absolute change between consecutive values, skipping pairs with a non-finite value
/// (`None` without a finite pair): with the smallest clearance of each step, how much the team's
/// closest pair moves per step (a chattering team moves it a lot while standing still).
pub fn mean_step_change(values: impl IntoIterator<Item = f64>) -> Option<f64> {
    let (mut sum, mut count, mut last) = (0.0, 0usize, None::<f64>);
    for v in values {
        if let Some(l) = last
            && l.is_finite()
            && v.is_finite()
        {
            sum += (v - l).abs();
            count += 1;
        }
        last = Some(v);
    }
    (count > 0).then(|| sum / count as f64)
}

#[cfg(test)]
mod step_change_tests {
    use super::mean_step_change;

    #[test]
    fn mean_step_change_averages_finite_consecutive_differences() {
        // |2 − 1| and |0.5 − 2| are counted; the pairs with ∞ are skipped: (1 + 1.5) / 2.
        assert_eq!(mean_step_change([1.0, 2.0, 0.5, f64::INFINITY, 3.0]), Some(1.25));
        assert_eq!(mean_step_change([f64::INFINITY, f64::INFINITY]), None);
        assert_eq!(mean_step_change([]), None);
    }

    #[test]
    fn mean_control_change_averages_over_steps_and_quadrotors() {
        use super::mean_control_change;
        use nalgebra::Vector3;
        // Two quadrotors over three steps: ‖(0.3, 0.4, 0)‖ = 0.5 and 0 at the first change,
        // 0 and ‖(0, 0, 0.2)‖ = 0.2 at the second: (0.5 + 0 + 0 + 0.2) / 4.
        let z = Vector3::zeros();
        let steps = [
            vec![z, Vector3::new(0.1, 0.0, 0.0)],
            vec![Vector3::new(0.3, 0.4, 0.0), Vector3::new(0.1, 0.0, 0.0)],
            vec![Vector3::new(0.3, 0.4, 0.0), Vector3::new(0.1, 0.0, 0.2)],
        ];
        let v = mean_control_change(steps.iter().map(|u| u.as_slice())).unwrap();
        assert!((v - 0.175).abs() < 1e-15, "{v}");
        assert_eq!(mean_control_change(steps[..1].iter().map(|u| u.as_slice())), None);
    }
}

/// The mean change per step of the executed controls, ‖u_i(k) − u_i(k−1)‖ over every step
/// k ≥ 1 and quadrotor i, m/s (`None` without a second step of at least one quadrotor): how
/// much the team's commands jump from one step to the next (a chattering team's commands jump,
/// whatever its closest pair does). Every step is expected to hold the same quadrotors (a
/// longer step's extra entries are not compared); a dead agent's body hovers and is recorded
/// with a zero control, so its death counts as one change. Controls are finite (the planners'
/// and the safety layer's contract); a non-finite one would make the mean non-finite.
pub fn mean_control_change<'a>(controls: impl IntoIterator<Item = &'a [Vector3<f64>]>) -> Option<f64> {
    let (mut sum, mut count, mut last) = (0.0, 0usize, None::<&[Vector3<f64>]>);
    for u in controls {
        if let Some(l) = last {
            for (a, b) in l.iter().zip(u) {
                sum += (b - a).norm();
                count += 1;
            }
        }
        last = Some(u);
    }
    (count > 0).then(|| sum / count as f64)
}

#[cfg(test)]
mod gospa_tests {
    use super::*;
    use rand::{RngExt, SeedableRng};

    /// GOSPA by brute force over every assignment (an independent reference).
    fn brute_force(x: &[Vector2<f64>], y: &[Vector2<f64>], c: f64) -> f64 {
        fn permutations(k: usize) -> Vec<Vec<usize>> {
            if k == 0 {
                return vec![Vec::new()];
            }
            permutations(k - 1)
                .into_iter()
                .flat_map(|p| {
                    (0..k).map(move |at| {
                        let mut q = p.clone();
                        q.insert(at, k - 1);
                        q
                    })
                })
                .collect()
        }
        permutations(x.len())
            .iter()
            .map(|p| p.iter().enumerate().map(|(i, &j)| (x[i] - y[j]).norm().min(c).powi(2)).sum::<f64>())
            .fold(f64::INFINITY, f64::min)
            .sqrt()
    }

    #[test]
    fn identity_swaps_count_estimates_that_change_their_true_target() {
        let truth = vec![Vector2::new(0.0, 0.0), Vector2::new(2.0, 0.0)];
        let near = |a: &Vector2<f64>| a + Vector2::new(0.05, 0.0);
        let tracked = (truth.clone(), vec![near(&truth[0]), near(&truth[1])]);
        let swapped = (truth.clone(), vec![near(&truth[1]), near(&truth[0])]);
        // Estimate 1 drifts beyond the cut-off: it has no true target, which is no swap.
        let far = (truth.clone(), vec![near(&truth[0]), Vector2::new(9.0, 9.0)]);
        let steps = vec![tracked.clone(), tracked.clone(), swapped.clone(), swapped, tracked.clone(), far, tracked];
        // Two at the swap, two at the swap back, none around the lost step.
        assert_eq!(identity_swaps(steps, 0.5), 4);
        assert_eq!(identity_swaps(Vec::new(), 0.5), 0);
    }

    #[test]
    fn gospa_is_the_best_assignment_with_the_cut_off() {
        // Hand values: matched in the swapped order; a pair beyond c costs c².
        let x = [Vector2::new(0.0, 0.0), Vector2::new(1.0, 0.0)];
        let y = [Vector2::new(1.1, 0.0), Vector2::new(0.0, 0.2)];
        assert!((gospa(&x, &y, 0.5) - (0.01f64 + 0.04).sqrt()).abs() < 1e-12);
        let far = [Vector2::new(5.0, 0.0), Vector2::new(0.0, 0.2)];
        assert!((gospa(&x, &far, 0.5) - (0.25f64 + 0.04).sqrt()).abs() < 1e-12);
        assert_eq!(gospa(&[], &[], 0.5), 0.0);
        // Random sets of 1–6 points against brute force.
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        for case in 0..200 {
            let m = 1 + case % 6;
            let pts = |rng: &mut rand_chacha::ChaCha8Rng| -> Vec<Vector2<f64>> {
                (0..m).map(|_| Vector2::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0))).collect()
            };
            let (x, y) = (pts(&mut rng), pts(&mut rng));
            let (a, b) = (gospa(&x, &y, 0.5), brute_force(&x, &y, 0.5));
            assert!((a - b).abs() <= 1e-9, "case {case}: {a} vs brute force {b}");
        }
    }
}
