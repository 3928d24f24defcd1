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
//! Randomness: one ChaCha8 generator per purpose, all from the episode seed
//! ([`occtrack_core::rng`]), so the same seed gives the same episode bit for bit (unless a
//! planner time limit is set). The truth ([`crate::truth`]), the sensing ([`crate::sensing`])
//! and the metrics ([`crate::metrics`]) are their own modules; this one is the loop.

use occtrack_core::Scenario;
use occtrack_core::error::EstimationError;
use occtrack_core::estimation::{Belief, JointEkf, Measurement, PosteriorCrb, Timed, Timeline};
use occtrack_core::geometry::SeparationShape;
use occtrack_core::model::{Actuation, Entity, JointModel, Pair, StateLayout};
use occtrack_planning::{PlanRequest, Planner, SafetyFilter, TruthPreview};

pub use occtrack_core::rng::{rng_for, streams};

use crate::clocks::{CameraClocks, between};
use crate::metrics::{
    BodyMetrics, DetectionCounts, EpisodeSummary, LostTarget, MeasurementLog, StepRecord, TargetStep,
};
use crate::sensing::Sensing;
use crate::trajectory::TargetPath;
use crate::truth::Truth;
use crate::unlabelled::UnlabelledFusion;
use nalgebra::Vector3;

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
    /// The scenario's target trajectory cannot be built.
    #[error(transparent)]
    Trajectory(#[from] crate::trajectory::TrajectoryError),
    /// The planner cannot be built.
    #[error(transparent)]
    Planner(#[from] occtrack_planning::BuildError),
    /// [`EpisodeSpec::cancel`] was set (Ctrl-C in a caller): the episode stopped before `step`.
    #[error("interrupted at step {step}")]
    Interrupted {
        /// The first step not run.
        step: usize,
    },
    /// A recorded quantity is NaN or infinite: the episode stops rather than write it.
    #[error("step {step}: {what} is not a finite number")]
    NonFinite {
        /// Step index.
        step: usize,
        /// Which quantity, e.g. `quadrotor 1 true position`.
        what: String,
    },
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
    /// The target's true path (at least `steps + 1` positions; the first target's, with
    /// several).
    pub path: &'a TargetPath,
    /// With several targets (`[[targets]]`), the true paths of targets 1, 2, … (as long as
    /// `path`); empty with one.
    pub other_paths: &'a [TargetPath],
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
    /// Checked before every step: when set, the episode stops with [`SimError::Interrupted`]
    /// (the Python bindings set it on Ctrl-C).
    pub cancel: Option<&'a std::sync::atomic::AtomicBool>,
    /// Advance the posterior Cramér–Rao bound along the true trajectory
    /// ([`StepRecord::target_bound`], [`EpisodeSummary::rmse_bound_m`]). It costs what the
    /// filter's updates cost; [`Self::from_scenario`] turns it on for teams of up to
    /// [`PCRB_MAX_QUADROTORS`].
    pub pcrb: bool,
}

/// Teams above this size skip the bound unless asked: its updates cost as much as the filter's
/// (4.7 ms a step at 20 quadrotors), and the team-size study measures planners, not bounds.
pub const PCRB_MAX_QUADROTORS: usize = 20;

impl<'a> EpisodeSpec<'a> {
    /// The episode a scenario describes: its team layout (MODEL.md §9 or `team.positions`), its
    /// `simulation.steps` and `simulation.seed`, on `path`.
    pub fn from_scenario(scenario: &'a Scenario, path: &'a TargetPath) -> Self {
        Self {
            scenario,
            initial_quadrotors: scenario.team.initial_positions(),
            path,
            other_paths: &[],
            steps: scenario.simulation.steps,
            seed: scenario.simulation.seed,
            timing: true,
            log_measurements: false,
            keep_replay: false,
            cancel: None,
            pcrb: scenario.team.count <= PCRB_MAX_QUADROTORS,
        }
    }
}

/// What [`fly`] sets on the episode of a scenario (the rest is [`EpisodeSpec::from_scenario`]).
#[derive(Debug, Clone, Copy)]
pub struct FlightOptions<'a> {
    /// [`EpisodeSpec::timing`] (default on).
    pub timing: bool,
    /// [`EpisodeSpec::log_measurements`] (default off).
    pub log_measurements: bool,
    /// [`EpisodeSpec::keep_replay`] (default off).
    pub keep_replay: bool,
    /// [`EpisodeSpec::cancel`] (default none).
    pub cancel: Option<&'a std::sync::atomic::AtomicBool>,
}

impl Default for FlightOptions<'_> {
    fn default() -> Self {
        Self { timing: true, log_measurements: false, keep_replay: false, cancel: None }
    }
}

/// A scenario flown by a planner of `kind`: its target path, its episode and a planner built
/// for its team and seed (`occtrack_planning::build_planner`). The one path from a scenario to
/// an episode for the studies, the command line and the Python bindings. Returns the episode,
/// the path and the planner (for its parameters).
///
/// # Errors
/// [`SimError::Trajectory`] or [`SimError::Planner`] for a trajectory or planner the scenario
/// cannot give; the episode's own errors.
pub fn fly(
    scenario: &Scenario,
    kind: occtrack_planning::PlannerKind,
    options: FlightOptions<'_>,
    on_step: impl FnMut(&StepRecord),
) -> Result<(Episode, TargetPath, Box<dyn Planner>), SimError> {
    let paths = TargetPath::all_for_scenario(scenario)?;
    let spec = EpisodeSpec {
        timing: options.timing,
        log_measurements: options.log_measurements,
        keep_replay: options.keep_replay,
        cancel: options.cancel,
        other_paths: &paths[1..],
        ..EpisodeSpec::from_scenario(scenario, &paths[0])
    };
    let mut planner = occtrack_planning::build_planner(kind, scenario, scenario.team.count, scenario.simulation.seed)?;
    let episode = run_episode(&spec, planner.as_mut(), on_step)?;
    let first = paths.into_iter().next().expect("a scenario has at least one target");
    Ok((episode, first, planner))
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
    let paths: Vec<&TargetPath> = std::iter::once(spec.path).chain(spec.other_paths).collect();
    let m = sc.target_count();
    if paths.len() != m {
        return Err(SimError::Setup(format!(
            "the scenario has {m} targets, the episode was given {} paths",
            paths.len()
        )));
    }
    if let Some(p) = paths.iter().find(|p| p.positions.len() < spec.steps + 1) {
        return Err(SimError::PathTooShort { have: p.positions.len(), need: spec.steps + 1 });
    }
    let model = JointModel::new(sc, n);
    let layout = model.layout.clone();
    let layout = &layout;
    let mut ekf = JointEkf::new(model);
    let owned: Vec<TargetPath> = paths.iter().map(|p| (*p).clone()).collect();
    let mut truth = Truth::with_paths(sc, &spec.initial_quadrotors, &owned, spec.seed);
    let mut sensing = Sensing::new(sc, n, spec.seed);
    let dt = sc.world.dt;

    let starts: Vec<_> = (0..m).map(|j| (truth.target_at(j), paths[j].initial_velocity())).collect();
    let mut belief = Belief::initial_targets(sc, &truth.quadrotors, &starts);
    let initial_belief = belief.clone();
    let mut variances = Vec::new();
    let mut safety = SafetyFilter::new(sc, n);
    let actuation = Actuation::from_scenario(sc);
    let mut actuator = actuation.at_rest(n);
    let shape = SeparationShape::from_scenario(sc);
    let mut lost = vec![LostTarget::from_scenario(sc); m];
    // The bound advances by whole steps: not with cameras on their own clocks.
    let mut crb = (spec.pcrb && !sc.asynchronous()).then(|| PosteriorCrb::new(JointModel::new(sc, n), &belief.cov));
    planner.reset();
    safety.reset();
    let mut records = Vec::with_capacity(spec.steps);
    let mut ms = Vec::new();
    let mut detections = Vec::new();
    let mut fates = Vec::new();
    let mut unlabelled = UnlabelledFusion::new(sc, layout);
    // Cameras on their own clocks (MODEL.md §3.2); `None` on the paper's clock.
    let mut clocks = sc.asynchronous().then(|| CameraClocks::new(sc));
    let mut timeline = clocks.as_ref().map(|c| Timeline::new(dt, c.window(dt)));
    let mut pending: Vec<Pending> = Vec::new();
    for step in 0..spec.steps {
        if spec.cancel.is_some_and(|c| c.load(std::sync::atomic::Ordering::Relaxed)) {
            return Err(SimError::Interrupted { step });
        }
        let truth_now = TruthPreview { quadrotors: &truth.quadrotors, target_path: &spec.path.positions[step..] };
        let plan = planner.plan(&PlanRequest {
            truth: Some(truth_now),
            actuator: Some(&actuator),
            ..PlanRequest::new(&belief, step)
        });
        let mut u = plan.first().to_vec();
        let guard = safety.filter_actuated(&belief, &actuator, &mut u);
        // The velocities flown (MODEL.md §2.1): the commands themselves in the paper's model.
        let flown = if actuation.is_immediate() { u.clone() } else { actuation.step(&mut actuator, &u) };
        let before = clocks.is_some().then(|| (truth.quadrotors.clone(), (0..m).map(|j| truth.target_at(j)).collect()));
        truth.step(&flown);
        let target = truth.target();
        let mut measurement_log = Vec::new();
        if let (Some(clocks), Some(timeline), Some(before)) = (clocks.as_mut(), timeline.as_mut(), before) {
            // Cameras on their own clocks (MODEL.md §3.2): capture in time order, deliver what
            // has arrived by the step's end, fuse it at its capture times.
            let true_state = truth.state(layout, &belief.mean);
            capture_step(clocks, &mut sensing, &truth, &before, &true_state, layout, step, dt, &mut pending);
            let arrived = deliver(&mut pending, (step + 1) as f64 * dt);
            if spec.log_measurements {
                for p in &arrived {
                    let pair = p.timed.measurement.pair;
                    measurement_log.push(MeasurementLog {
                        pair,
                        z: p.timed.measurement.z,
                        noise_variance: p.noise_variance,
                        filter_variance: 0.0,
                        predicted_availability: sensing.predicted_availability(&belief.mean, pair),
                        detection: None,
                        clock: Some((p.timed.time, p.arrival)),
                    });
                }
            }
            let timed: Vec<Timed> = arrived.iter().map(|p| p.timed).collect();
            let variances = timeline
                .step(&mut ekf, &mut belief, step, &flown, &timed)
                .map_err(|source| SimError::Filter { step, source })?;
            for (l, r) in measurement_log.iter_mut().zip(&variances) {
                l.filter_variance = *r;
            }
            // Those fused (a variance of 0: older than the window, dropped).
            ms.clear();
            ms.extend(timed.iter().zip(&variances).filter(|(_, r)| **r > 0.0).map(|(t, _)| t.measurement));
            detections.clear();
        } else {
            ekf.predict(&mut belief, &flown).map_err(|source| SimError::Filter { step, source })?;
            // Sensing on the true state.
            let true_state = truth.state(layout, &belief.mean);
            sensing.sense(&true_state, &truth.quadrotors, &mut ms, &mut detections);
            measurement_log = synchronous_log(spec, &mut sensing, &ms, &true_state, &belief);
            if let Some(crb) = crb.as_mut() {
                crb.predict();
                for m in &ms {
                    crb.update(&true_state, m.pair).map_err(|source| SimError::Filter { step, source })?;
                }
                // A detection's information at its true source (the bound knows the labels).
                for d in &detections {
                    if let Some(j) = d.source {
                        let pair = Pair { observer: d.observer, observed: Entity::Target(j) };
                        crb.update(&true_state, pair).map_err(|source| SimError::Filter { step, source })?;
                    }
                }
            }
        }
        fates.clear();
        let track_resets = if clocks.is_some() {
            0
        } else if detections.is_empty() && sc.sensor.labelled {
            if spec.log_measurements {
                ekf.update_all_logged(&mut belief, &ms, &mut variances)
                    .map_err(|source| SimError::Filter { step, source })?;
                for (l, r) in measurement_log.iter_mut().zip(&variances) {
                    l.filter_variance = *r;
                }
            } else {
                ekf.update_all(&mut belief, &ms).map_err(|source| SimError::Filter { step, source })?;
            }
            0
        } else {
            let log = spec.log_measurements.then_some(&mut measurement_log);
            let resets = unlabelled
                .fuse_step(&mut ekf, &mut belief, &mut sensing, &ms, &detections, &mut fates, log)
                .map_err(|source| SimError::Filter { step, source })?;
            ekf.constrain(&mut belief);
            belief.check("update").map_err(|source| SimError::Filter { step, source })?;
            resets
        };
        let associated = |j: usize| fates.iter().filter(|f| f.associated == Some(j)).count();
        let misassociated =
            detections.iter().zip(&fates).filter(|(d, f)| f.associated.is_some() && f.associated != d.source).count();

        let bodies = BodyMetrics::of(&truth.quadrotors, &shape, sc);
        let targets: Vec<TargetStep> = (0..m)
            .map(|j| {
                let (truth_j, estimate) = (truth.target_at(j), layout.target_position(&belief.mean, j));
                let error = (estimate - truth_j).norm();
                let measurements = ms.iter().filter(|x| x.pair.observed == Entity::Target(j)).count() + associated(j);
                TargetStep {
                    truth: truth_j,
                    estimate,
                    error,
                    trace: belief.target_trace(layout, j, sc.planner.target_block),
                    cov: belief.target_position_cov(layout, j),
                    nees: belief.target_nees(layout, j, truth_j),
                    measurements,
                    lost: lost[j].step(error, measurements),
                    bound: crb.as_ref().map(|c| c.target_position_bound(j)),
                }
            })
            .collect();
        // One target: its own values; several: the aggregates of `StepRecord::targets`.
        let mean = |f: &dyn Fn(&TargetStep) -> f64| {
            if m == 1 { f(&targets[0]) } else { targets.iter().map(f).sum::<f64>() / m as f64 }
        };
        let rec = StepRecord {
            step,
            time: (step + 1) as f64 * dt,
            target,
            estimate: targets[0].estimate,
            error: mean(&|t| t.error),
            target_trace: mean(&|t| t.trace),
            target_cov: belief.target_position_cov(layout, 0),
            nees: mean(&|t| t.nees),
            measurements: ms.len() + fates.iter().filter(|f| f.filter_variance > 0.0).count(),
            target_measurements: targets.iter().map(|t| t.measurements).sum(),
            detections: (!sc.sensor.labelled).then(|| DetectionCounts {
                detections: detections.len(),
                clutter: detections.iter().filter(|d| d.source.is_none()).count(),
                misassociated,
                track_resets,
            }),
            lost: targets.iter().any(|t| t.lost),
            quadrotors: truth.quadrotors.clone(),
            quadrotor_estimates: (0..n).map(|i| layout.quad_position(&belief.mean, i)).collect(),
            controls: u,
            flown,
            safety: guard.status,
            safety_correction: guard.correction,
            plan_status: plan.report.status,
            plan_iterations: plan.report.iterations,
            plan_cost: plan.report.cost,
            plan_time: plan.report.wall_time,
            plan_pairs: plan.report.pairs,
            plan_searching: plan.report.searching,
            plan_anchoring: plan.report.anchoring,
            min_separation: bodies.min_separation,
            min_clearance: bodies.min_clearance,
            collisions: bodies.collisions,
            outside_workspace: bodies.outside_workspace,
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
            target_bound: crb.as_ref().map(|_| mean(&|t| t.bound.unwrap_or(f64::NAN))),
            targets: if m == 1 { Vec::new() } else { targets },
        };
        if let Some(what) = rec.first_non_finite() {
            return Err(SimError::NonFinite { step, what });
        }
        on_step(&rec);
        records.push(rec);
    }
    let summary = EpisodeSummary::from_records_with(&records, dt, spec.timing, sc.simulation.lost_error);
    Ok(Episode { initial_quadrotors: spec.initial_quadrotors.clone(), initial_belief, records, summary })
}

/// The measurement log of a step on the paper's clock: each measurement with the variance it
/// was drawn with and the planner's availability model at the predicted means (before the
/// update); the filter's variances are filled in by the update. Empty without logging.
fn synchronous_log(
    spec: &EpisodeSpec<'_>,
    sensing: &mut Sensing,
    ms: &[Measurement],
    true_state: &nalgebra::DVector<f64>,
    belief: &Belief,
) -> Vec<MeasurementLog> {
    if !spec.log_measurements {
        return Vec::new();
    }
    ms.iter()
        .map(|m| MeasurementLog {
            pair: m.pair,
            z: m.z,
            noise_variance: sensing.noise_variance(true_state, m.pair),
            filter_variance: 0.0,
            predicted_availability: sensing.predicted_availability(&belief.mean, m.pair),
            detection: None,
            clock: None,
        })
        .collect()
}

/// A measurement on its way to the filter (MODEL.md §3.2).
#[derive(Debug, Clone, Copy)]
struct Pending {
    timed: Timed,
    /// When it reaches the filter, s.
    arrival: f64,
    noise_variance: f64,
}

/// The captures of step `k`: at each instant, the capturing cameras measure the truth there
/// (between the ticks, on the straight line from `before` to the truth now), and each
/// measurement is queued with its arrival time.
#[allow(clippy::too_many_arguments)]
fn capture_step(
    clocks: &mut CameraClocks,
    sensing: &mut Sensing,
    truth: &Truth,
    before: &(Vec<Vector3<f64>>, Vec<nalgebra::Vector2<f64>>),
    true_state: &nalgebra::DVector<f64>,
    layout: &StateLayout,
    k: usize,
    dt: f64,
    pending: &mut Vec<Pending>,
) {
    let (start, end) = (k as f64 * dt, (k + 1) as f64 * dt);
    let mut ms = Vec::new();
    let mut detections = Vec::new();
    for capture in clocks.captures(k, dt) {
        let (quads, state) = if capture.time == end {
            (truth.quadrotors.clone(), true_state.clone())
        } else {
            let s = (capture.time - start) / dt;
            let quads: Vec<Vector3<f64>> =
                before.0.iter().zip(&truth.quadrotors).map(|(a, b)| between(a, b, s)).collect();
            let mut x = true_state.clone();
            for (i, p) in quads.iter().enumerate() {
                x.fixed_rows_mut::<3>(layout.quadrotor(i)).copy_from(p);
            }
            for (j, a) in before.1.iter().enumerate() {
                let b = truth.target_at(j);
                x.fixed_rows_mut::<2>(layout.target(j)).copy_from(&(a + (b - a) * s));
            }
            (quads, x)
        };
        sensing.sense_by(&state, &quads, &|o| capture.includes(o), &mut ms, &mut detections);
        for m in &ms {
            pending.push(Pending {
                timed: Timed { time: capture.time, measurement: *m },
                arrival: capture.time + clocks.latency(m.pair.observer),
                noise_variance: sensing.noise_variance(&state, m.pair),
            });
        }
    }
}

/// The measurements of `pending` that have arrived by `now` (within 1 ns), in the order they
/// arrived (captures of one instant in their order); the others stay.
fn deliver(pending: &mut Vec<Pending>, now: f64) -> Vec<Pending> {
    let limit = now + occtrack_core::estimation::timeline::SAME_INSTANT_S;
    let mut arrived: Vec<Pending> = pending.iter().filter(|p| p.arrival <= limit).copied().collect();
    pending.retain(|p| p.arrival > limit);
    arrived.sort_by(|a, b| a.arrival.total_cmp(&b.arrival));
    arrived
}
