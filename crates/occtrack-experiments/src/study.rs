//! The paper's study (SPEC 10, paper IV-A and Table I): which configurations are run, running
//! them in parallel, and the per-study aggregates.
//!
//! Every configuration (method, trajectory, team size, horizon) needed by any study is run once
//! for seeds 0…R−1; studies share runs (e.g. "ours, figure eight, 3 quadrotors, h = 2" appears
//! in Figs. 4–8 and Table I). All methods see the same seeds, hence the same random-walk path
//! and the same noise streams.

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use occtrack_core::Scenario;
use occtrack_planning::{PlannerKind, build_planner};
use occtrack_sim::{EpisodeSpec, EpisodeSummary, SimError, TargetPath, TrajectoryName, run_episode};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::calibration::{Calibration, CalibrationMode, calibrate};
use crate::stats::MeanCi;

/// One configuration of the study.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct Config {
    /// Planner.
    pub method: PlannerKind,
    /// Target trajectory.
    pub trajectory: TrajectoryName,
    /// Team size.
    pub quadrotors: usize,
    /// Planner horizon.
    pub horizon: usize,
}

impl Config {
    fn new(method: PlannerKind, trajectory: TrajectoryName, quadrotors: usize, horizon: usize) -> Self {
        Self { method, trajectory, quadrotors, horizon }
    }
}

/// One study: a figure or the table, as labelled groups of configurations.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StudyDef {
    /// File stem of the study's outputs, e.g. `fig4_horizon`.
    pub id: String,
    /// What it compares.
    pub title: String,
    /// (label, configuration) in display order.
    pub groups: Vec<(String, Config)>,
}

/// The studies of the paper's Section IV, with team size 3 and horizon 2 unless varied.
pub fn paper_studies() -> Vec<StudyDef> {
    use PlannerKind::*;
    use TrajectoryName::*;
    let c = Config::new;
    let study =
        |id: &str, title: &str, groups: Vec<(String, Config)>| StudyDef { id: id.into(), title: title.into(), groups };
    let mut fig7 = Vec::new();
    for t in TrajectoryName::ALL {
        fig7.push((format!("no-occlusion, {t}"), c(NoOcclusion, t, 3, 2)));
        fig7.push((format!("ours, {t}"), c(Ours, t, 3, 2)));
    }
    let mut table = Vec::new();
    for t in TrajectoryName::ALL {
        for m in TABLE1_METHODS {
            table.push((format!("{m}, {t}"), c(m, t, 3, 2)));
        }
    }
    vec![
        study(
            "fig4_horizon",
            "Fig. 4: horizon 2, 5, 10 (ours, figure eight, 3 quadrotors)",
            [2, 5, 10].map(|h| (format!("h = {h}"), c(Ours, FigureEight, 3, h))).to_vec(),
        ),
        study(
            "fig5_sampling",
            "Fig. 5: random sampling vs lattice sampling vs optimization (figure eight, 3 quadrotors)",
            [Random, Lattice, Ours].map(|m| (m.name().to_owned(), c(m, FigureEight, 3, 2))).to_vec(),
        ),
        study(
            "fig6_team_size",
            "Fig. 6: 1, 3, 5 quadrotors (ours, figure eight)",
            [1, 3, 5]
                .map(|n| (format!("{n} quadrotor{}", if n == 1 { "" } else { "s" }), c(Ours, FigureEight, n, 2)))
                .to_vec(),
        ),
        study("fig7_occlusion", "Fig. 7: without vs with occlusion reasoning (3 quadrotors)", fig7),
        study(
            "fig8_level_based",
            "Fig. 8: level-based 2D optimization vs ours (figure eight, 3 quadrotors)",
            [LevelBased, Ours].map(|m| (m.name().to_owned(), c(m, FigureEight, 3, 2))).to_vec(),
        ),
        study("table1", "Table I: five methods on three trajectories (3 quadrotors, h = 2)", table),
    ]
}

/// The methods of Table I, in the paper's column order.
pub const TABLE1_METHODS: [PlannerKind; 5] =
    [PlannerKind::LevelBased, PlannerKind::Lattice, PlannerKind::Random, PlannerKind::NoOcclusion, PlannerKind::Ours];

/// Options of a study run.
#[derive(Debug, Clone, PartialEq)]
pub struct StudyOptions {
    /// Seeds per configuration.
    pub runs: usize,
    /// Steps per episode.
    pub steps: usize,
    /// Worker threads (0: one per core).
    pub jobs: usize,
    /// How the sampling baselines are calibrated.
    pub calibration: CalibrationMode,
    /// The scenario every configuration starts from.
    pub base: Scenario,
}

/// One finished episode of the study.
#[derive(Debug, Clone, PartialEq)]
pub struct RunResult {
    /// Its configuration.
    pub config: Config,
    /// Its seed.
    pub seed: u64,
    /// Episode metrics.
    pub summary: EpisodeSummary,
    /// Target position error per step, metres.
    pub errors: Vec<f64>,
    /// Target covariance trace per step.
    pub traces: Vec<f64>,
    /// Planner parameters (sample counts, …).
    pub parameters: Vec<(String, f64)>,
}

/// Everything the study produced.
#[derive(Debug, Clone)]
pub struct StudyResults {
    /// The options it ran with.
    pub options: StudyOptions,
    /// The studies.
    pub studies: Vec<StudyDef>,
    /// The sampling baselines' calibration.
    pub calibration: Calibration,
    /// Runs per configuration, in seed order.
    pub runs: BTreeMap<Config, Vec<RunResult>>,
    /// Wall time of the whole study.
    pub wall_time: Duration,
}

/// A failure of the study.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum StudyError {
    /// An episode failed.
    #[error("{config:?}, seed {seed}: {source}")]
    Episode {
        /// Which configuration.
        config: Config,
        /// Which seed.
        seed: u64,
        /// The cause.
        source: SimError,
    },
    /// The calibration episode failed.
    #[error("calibration: {0}")]
    Calibration(SimError),
    /// The thread pool could not be created.
    #[error("thread pool: {0}")]
    Threads(String),
    /// The options are unusable.
    #[error("{0}")]
    Options(String),
}

/// The scenario of one configuration and seed.
pub fn scenario_for(base: &Scenario, config: &Config, steps: usize, seed: u64, cal: &Calibration) -> Scenario {
    let mut s = base.clone();
    s.team.count = config.quadrotors;
    s.team.positions = None;
    s.planner.horizon = config.horizon;
    s.trajectory.kind = config.trajectory.kind();
    s.simulation.steps = steps;
    s.simulation.seed = seed;
    if s.baselines.random_samples == 0 {
        s.baselines.random_samples = cal.random_samples;
    }
    if s.baselines.lattice_samples == 0 {
        s.baselines.lattice_samples = cal.lattice_samples;
    }
    s
}

/// Runs one episode of `config` with `seed`.
pub fn run_one(scenario: &Scenario, config: Config, on_step: &(dyn Fn() + Sync)) -> Result<RunResult, SimError> {
    let seed = scenario.simulation.seed;
    let path = TargetPath::for_scenario(scenario).map_err(|e| SimError::Setup(e.to_string()))?;
    let spec = EpisodeSpec::from_scenario(scenario, &path);
    let mut planner =
        build_planner(config.method, scenario, config.quadrotors, seed).map_err(|e| SimError::Setup(e.to_string()))?;
    let ep = run_episode(&spec, planner.as_mut(), |_| on_step())?;
    Ok(RunResult {
        config,
        seed,
        errors: ep.records.iter().map(|r| r.error).collect(),
        traces: ep.records.iter().map(|r| r.target_trace).collect(),
        summary: ep.summary,
        parameters: planner.parameters(),
    })
}

/// Every distinct configuration of `studies`.
pub fn configurations(studies: &[StudyDef]) -> Vec<Config> {
    let mut v: Vec<Config> = studies.iter().flat_map(|s| s.groups.iter().map(|g| g.1)).collect();
    v.sort();
    v.dedup();
    v
}

/// Total number of simulated steps of a study (for progress bars).
pub fn total_steps(studies: &[StudyDef], options: &StudyOptions) -> usize {
    configurations(studies).len() * options.runs * options.steps
}

/// Calibrates the sampling baselines (3 quadrotors, h = 2, as in Fig. 5 and Table I), then
/// runs every configuration of `studies` for seeds 0…runs−1 on `options.jobs` threads.
/// `on_step` is called after every simulated step of every episode.
pub fn run_study(
    studies: Vec<StudyDef>,
    options: StudyOptions,
    on_step: &(dyn Fn() + Sync),
) -> Result<StudyResults, StudyError> {
    if options.runs == 0 || options.steps == 0 {
        return Err(StudyError::Options("runs and steps must be at least 1".into()));
    }
    let start = Instant::now();
    let mut cal_scenario = options.base.clone();
    cal_scenario.planner.horizon = 2;
    let calibration = calibrate(&cal_scenario, 3, options.calibration).map_err(StudyError::Calibration)?;
    let jobs: Vec<(Config, u64)> =
        configurations(&studies).into_iter().flat_map(|c| (0..options.runs as u64).map(move |s| (c, s))).collect();
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(options.jobs)
        .build()
        .map_err(|e| StudyError::Threads(e.to_string()))?;
    let done = AtomicUsize::new(0);
    let results: Vec<Result<RunResult, StudyError>> = pool.install(|| {
        jobs.par_iter()
            .map(|&(config, seed)| {
                let sc = scenario_for(&options.base, &config, options.steps, seed, &calibration);
                run_one(&sc, config, &|| {
                    done.fetch_add(1, Ordering::Relaxed);
                    on_step()
                })
                .map_err(|source| StudyError::Episode { config, seed, source })
            })
            .collect()
    });
    let mut runs: BTreeMap<Config, Vec<RunResult>> = BTreeMap::new();
    for r in results {
        let r = r?;
        runs.entry(r.config).or_default().push(r);
    }
    Ok(StudyResults { options, studies, calibration, runs, wall_time: start.elapsed() })
}

/// Across-seed statistics of one configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ConfigStats {
    /// Mean over seeds of the per-run maximum error.
    pub max_error: MeanCi,
    /// Mean over seeds of the per-run mean error.
    pub mean_error: MeanCi,
    /// Mean over seeds of the per-run mean covariance trace.
    pub mean_trace: MeanCi,
    /// Mean over seeds of the per-run mean planner time, ms.
    pub plan_time_ms: MeanCi,
    /// Mean over seeds of the collision count.
    pub collisions: MeanCi,
}

impl StudyResults {
    /// The runs of `config`.
    pub fn runs_of(&self, config: &Config) -> &[RunResult] {
        self.runs.get(config).map_or(&[], Vec::as_slice)
    }

    /// Across-seed statistics of `config`.
    pub fn stats(&self, config: &Config) -> ConfigStats {
        let r = self.runs_of(config);
        let of = |f: &dyn Fn(&RunResult) -> f64| MeanCi::of(&r.iter().map(f).collect::<Vec<_>>());
        ConfigStats {
            max_error: of(&|x| x.summary.max_error_m),
            mean_error: of(&|x| x.summary.mean_error_m),
            mean_trace: of(&|x| x.summary.mean_target_trace),
            plan_time_ms: of(&|x| x.summary.plan_time_ms.map_or(f64::NAN, |t| t.mean)),
            collisions: of(&|x| x.summary.collisions as f64),
        }
    }

    /// Per-step mean and CI over seeds of the error and the trace of `config`.
    pub fn per_step(&self, config: &Config) -> Vec<(MeanCi, MeanCi)> {
        let r = self.runs_of(config);
        let steps = r.iter().map(|x| x.errors.len()).min().unwrap_or(0);
        (0..steps)
            .map(|k| {
                let e: Vec<f64> = r.iter().map(|x| x.errors[k]).collect();
                let t: Vec<f64> = r.iter().map(|x| x.traces[k]).collect();
                (MeanCi::of(&e), MeanCi::of(&t))
            })
            .collect()
    }
}
