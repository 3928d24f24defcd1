//! Fair comparison (paper IV-A.2, MODEL.md §7): the sampling baselines get as many samples as fit
//! in the optimizer's step time.
//!
//! The reference optimizer (the paper's planner for the paper's setting, `robust` beyond it)
//! runs a short calibration episode (figure eight, seed 0). A first guess
//! N₁ = (optimizer's mean step time) / (time of one horizon-cost evaluation on that episode's
//! beliefs) is then corrected in closed loop: each sampling planner runs the same episode with
//! N₁ samples, and N = N₁ · (optimizer step time) / (its own step time), because the cost of an
//! evaluation depends on the configurations the planner itself flies into.
//!
//! Wall time is not reproducible, so [`CalibrationMode::Work`] replaces it with work:
//! N = (optimizer's mean number of cost evaluations per step, each with a gradient) ×
//! [`GRADIENT_EVALUATION_COST`], which depends only on the seed.

use std::time::Instant;

use occtrack_core::Scenario;
use occtrack_core::estimation::Belief;
use occtrack_core::geometry::OcclusionMode;
use occtrack_core::settings::TrajectoryKind;
use occtrack_planning::{
    HorizonCost, Plan, PlanRequest, Planner, PlannerKind, SamplingKind, SamplingPlanner, build_planner,
};
use occtrack_sim::{EpisodeSpec, SimError, TargetPath, run_episode};
use rand::{RngExt, SeedableRng};
use serde::{Deserialize, Serialize};

/// Cost of a horizon-cost evaluation with gradient relative to one without, used by
/// [`CalibrationMode::Work`]: `gradient_evaluation_ms / value_evaluation_ms` of seven
/// wall-time calibrations on the development machine (3 quadrotors, h = 2) ranged 1.59–1.85,
/// median 1.8. `calibration.json` of a wall-time run reports the ratio it measures.
pub const GRADIENT_EVALUATION_COST: f64 = 1.8;

/// Steps of the calibration episode.
pub const CALIBRATION_STEPS: usize = 60;

/// How the sample count is derived.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum CalibrationMode {
    /// From measured wall time (the paper's criterion).
    WallTime,
    /// From counted work (reproducible).
    Work,
}

/// The outcome of a calibration, written into the study's outputs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Calibration {
    /// How N was derived.
    pub mode: CalibrationMode,
    /// The optimizer whose step the samplers were given.
    pub reference: PlannerKind,
    /// Team size calibrated for.
    pub quadrotors: usize,
    /// Horizon calibrated for.
    pub horizon: usize,
    /// Optimizer's mean step time in the calibration episode, ms (wall-time mode).
    pub optimizer_step_ms: Option<f64>,
    /// Optimizer's mean cost evaluations (with gradient) per step.
    pub optimizer_evaluations_per_step: f64,
    /// Mean time of one cost evaluation without gradient, ms (wall-time mode).
    pub value_evaluation_ms: Option<f64>,
    /// Mean time of one cost evaluation with gradient, ms (wall-time mode).
    pub gradient_evaluation_ms: Option<f64>,
    /// Samples per step given to random sampling.
    pub random_samples: usize,
    /// Samples per step given to lattice sampling.
    pub lattice_samples: usize,
}

impl Calibration {
    /// Gives `scenario` the calibrated sample counts where it leaves them at 0 (a count the
    /// scenario sets is kept).
    pub fn apply(&self, scenario: &mut occtrack_core::Scenario) {
        let b = &mut scenario.baselines;
        if b.random_samples == 0 {
            b.random_samples = self.random_samples;
        }
        if b.lattice_samples == 0 {
            b.lattice_samples = self.lattice_samples;
        }
    }
}

/// Runs a planner and records, per step, its wall time and cost evaluations (and, when
/// asked, the belief it was given).
struct Recorder<'a> {
    inner: &'a mut dyn Planner,
    beliefs: Option<Vec<Belief>>,
    times_ms: Vec<f64>,
    evaluations: Vec<f64>,
}

impl<'a> Recorder<'a> {
    fn new(inner: &'a mut dyn Planner, keep_beliefs: bool) -> Self {
        Self { inner, beliefs: keep_beliefs.then(Vec::new), times_ms: Vec::new(), evaluations: Vec::new() }
    }

    /// Mean step time, without the first [`WARM_UP_STEPS`] (caches, warm start).
    fn mean_step_ms(&self) -> f64 {
        mean(&self.times_ms[WARM_UP_STEPS.min(self.times_ms.len())..])
    }
}

impl Planner for Recorder<'_> {
    fn name(&self) -> &'static str {
        "recorder"
    }
    fn plan(&mut self, r: &PlanRequest<'_>) -> Plan {
        if let Some(b) = &mut self.beliefs {
            b.push(r.belief.clone());
        }
        let p = self.inner.plan(r);
        self.times_ms.push(p.report.wall_time.as_secs_f64() * 1e3);
        self.evaluations.push(p.report.evaluations as f64);
        p
    }
}

/// Steps at the start of the calibration episode left out of the timing.
const WARM_UP_STEPS: usize = 5;

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len().max(1) as f64
}

/// Calibrates the sampling baselines for `n` quadrotors and the scenario's horizon against the
/// step of the `reference` optimizer.
pub fn calibrate(
    scenario: &Scenario,
    n: usize,
    reference: PlannerKind,
    mode: CalibrationMode,
) -> Result<Calibration, SimError> {
    let mut sc = scenario.clone();
    sc.team.count = n;
    sc.team.positions = None;
    sc.trajectory.kind = TrajectoryKind::FigureEight;
    for t in &mut sc.targets {
        if let Some(tr) = &mut t.trajectory {
            tr.kind = TrajectoryKind::FigureEight;
        }
    }
    sc.simulation.steps = CALIBRATION_STEPS;
    sc.simulation.seed = 0;
    // Every target's path (several targets: each on its own place of the figure eight).
    let paths = TargetPath::all_for_scenario(&sc)?;
    let spec = EpisodeSpec { other_paths: &paths[1..], ..EpisodeSpec::from_scenario(&sc, &paths[0]) };
    let mut optimizer = build_planner(reference, &sc, n, 0)?;
    let mut cap = Recorder::new(optimizer.as_mut(), mode == CalibrationMode::WallTime);
    run_episode(&spec, &mut cap, |_| {})?;
    let evals = mean(&cap.evaluations);
    let horizon = sc.planner.horizon;
    let (step_ms, value_ms, grad_ms, samples) = match mode {
        CalibrationMode::Work => (None, None, None, (evals * GRADIENT_EVALUATION_COST).round().max(1.0) as usize),
        CalibrationMode::WallTime => {
            let step_ms = cap.mean_step_ms();
            let beliefs = cap.beliefs.take().unwrap_or_default();
            let mut cost = HorizonCost::new(&sc, n, horizon, OcclusionMode::Occluding);
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
            let u = sc.quadrotor.u_max;
            let zs: Vec<Vec<f64>> =
                (0..8).map(|_| (0..cost.dim()).map(|_| rng.random_range(-u..=u)).collect()).collect();
            let mut grad = vec![0.0; cost.dim()];
            // Mean time of `eval` over every recorded belief and every sampled plan, ms.
            let mut time_ms = |eval: &mut dyn FnMut(&mut HorizonCost, &Belief, &[f64]) -> f64| {
                let start = Instant::now();
                let mut sink = 0.0;
                for b in &beliefs {
                    for z in &zs {
                        sink += eval(&mut cost, b, z);
                    }
                }
                std::hint::black_box(sink);
                start.elapsed().as_secs_f64() * 1e3 / (beliefs.len() * zs.len()).max(1) as f64
            };
            let value_ms = time_ms(&mut |c, b, z| c.evaluate(b, z).unwrap_or(0.0));
            let grad_ms = time_ms(&mut |c, b, z| c.evaluate_with_gradient(b, z, &mut grad).unwrap_or(0.0));
            (Some(step_ms), Some(value_ms), Some(grad_ms), (step_ms / value_ms).round().max(1.0) as usize)
        }
    };
    let (random, lattice) = match (mode, step_ms) {
        (CalibrationMode::WallTime, Some(t_opt)) => {
            let refine = |kind: SamplingKind| -> Result<usize, SimError> {
                let mut p = SamplingPlanner::new(&sc, n, kind, samples, rand_chacha::ChaCha8Rng::seed_from_u64(2));
                let mut rec = Recorder::new(&mut p, false);
                run_episode(&spec, &mut rec, |_| {})?;
                Ok(((samples as f64) * t_opt / rec.mean_step_ms()).round().max(1.0) as usize)
            };
            (refine(SamplingKind::Random)?, refine(SamplingKind::Lattice)?)
        }
        _ => (samples, samples),
    };
    Ok(Calibration {
        mode,
        reference,
        quadrotors: n,
        horizon,
        optimizer_step_ms: step_ms,
        optimizer_evaluations_per_step: evals,
        value_evaluation_ms: value_ms,
        gradient_evaluation_ms: grad_ms,
        random_samples: random,
        lattice_samples: lattice,
    })
}
