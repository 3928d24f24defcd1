//! The studies (MODEL.md §10, paper IV-A and Table I, and beyond the paper): which configurations are
//! run, running them in parallel, and the per-configuration aggregates.
//!
//! Every configuration (method, trajectory, team size, horizon, scenario variant) needed by any
//! study is run once for seeds 0…R−1; studies share runs (e.g. "hausman2016, figure eight, 3
//! quadrotors, h = 2, as published" appears in Figs. 4–8 and Table I). All methods see the same
//! seeds, hence the same random-walk path and the same noise streams.
//!
//! The [`Variant`] of a configuration says which version of the scenario it runs: the paper as
//! published (no safety layer, the raw trace), the scenario as given (by default: the safety
//! layer and the scale-free trace), `robust` with one ingredient changed (the ablation), or one
//! case of the stress set.

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use occtrack_core::Scenario;
use occtrack_core::settings::{FixedCameraSettings, TraceScaling};
use occtrack_planning::PlannerKind;
use occtrack_sim::{EpisodeSummary, FlightOptions, SimError, TrajectoryName, fly};
use serde::{Deserialize, Serialize};

use crate::calibration::{Calibration, CalibrationMode, calibrate};
use crate::engine::{Engine, EngineError, EngineFailure, JsonLines, execute};
use crate::metrics::{Metric, mean_over};
use crate::regime::RegimeSetting;
use crate::stats::MeanCi;
use crate::targets::TargetsCase;

/// A change to `robust` for the ablation study.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Ablation {
    /// Availability at the mean, as the paper (`robust.uncertain_availability = false`).
    NoUncertainAvailability,
    /// The nearest-face availability of the paper instead of the footprint-aware one
    /// (`robust.footprint_availability = false`).
    NoFootprintAvailability,
    /// Without the reach term (`robust.reach_weight = 0`).
    NoReach,
    /// The paper's collision hinge instead of the squared one (`robust.smooth_collision = false`).
    HingeCollision,
    /// With the coverage term of the earlier `robust` (`robust.coverage_weight = 10`), tried and
    /// no longer kept.
    WithCoverage,
    /// The raw trace instead of the scale-free one (`planner.trace_scaling = "raw"`).
    RawTrace,
    /// One control per step, as the paper (`robust.block_steps = 1`).
    SingleSteps,
    /// With the paper's effort weight (`robust.effort_scale = 1`).
    PaperEffort,
}

impl Ablation {
    /// Every ablation, in display order.
    pub const ALL: [Ablation; 8] = [
        Ablation::NoUncertainAvailability,
        Ablation::NoFootprintAvailability,
        Ablation::NoReach,
        Ablation::HingeCollision,
        Ablation::WithCoverage,
        Ablation::PaperEffort,
        Ablation::RawTrace,
        Ablation::SingleSteps,
    ];

    /// Name in outputs.
    pub fn name(self) -> &'static str {
        match self {
            Ablation::NoUncertainAvailability => "no-uncertain-availability",
            Ablation::NoFootprintAvailability => "no-footprint-availability",
            Ablation::NoReach => "no-reach",
            Ablation::HingeCollision => "hinge-collision",
            Ablation::WithCoverage => "with-coverage",
            Ablation::RawTrace => "raw-trace",
            Ablation::SingleSteps => "single-steps",
            Ablation::PaperEffort => "paper-effort",
        }
    }

    /// Label for tables.
    pub fn label(self) -> &'static str {
        match self {
            Ablation::NoUncertainAvailability => "robust without uncertainty-aware availability",
            Ablation::NoFootprintAvailability => "robust without footprint-aware availability",
            Ablation::NoReach => "robust without the reach term",
            Ablation::HingeCollision => "robust with the paper's collision hinge",
            Ablation::WithCoverage => "robust with the coverage term",
            Ablation::RawTrace => "robust with the raw trace",
            Ablation::SingleSteps => "robust with one control per step",
            Ablation::PaperEffort => "robust with the paper's effort weight",
        }
    }

    fn apply(self, s: &mut Scenario) {
        match self {
            Ablation::NoUncertainAvailability => s.robust.uncertain_availability = false,
            Ablation::NoFootprintAvailability => s.robust.footprint_availability = false,
            Ablation::NoReach => s.robust.reach_weight = 0.0,
            Ablation::HingeCollision => s.robust.smooth_collision = false,
            Ablation::WithCoverage => s.robust.coverage_weight = 10.0,
            Ablation::RawTrace => s.planner.trace_scaling = TraceScaling::Raw,
            Ablation::SingleSteps => s.robust.block_steps = 1,
            Ablation::PaperEffort => s.robust.effort_scale = 1.0,
        }
    }
}

/// One case of the stress set (`occtrack stress`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum StressCase {
    /// The filter's target model is ten times too confident: `target.sigma_a = 0.1`.
    Mismatch,
    /// Horizon 10.
    LongHorizon,
    /// Five quadrotors on the spiral.
    FiveQuadrotors,
    /// The target twice as fast: `trajectory.speed = 0.6`.
    FastTarget,
    /// Episodes of 3,000 steps (7.5 × the study's length).
    LongEpisode,
    /// Two fixed cameras, at (±1, 0, 4).
    TwoCameras,
    /// Narrow cameras: 30° × 24°.
    NarrowFov,
    /// Robots that lag: first-order velocity response (τ = 0.3 s, a_max = 2 m/s²) and one
    /// step of command latency (MODEL.md §2.1).
    LaggingRobots,
}

impl StressCase {
    /// Every case, in display order.
    pub const ALL: [StressCase; 8] = [
        StressCase::Mismatch,
        StressCase::LongHorizon,
        StressCase::FiveQuadrotors,
        StressCase::FastTarget,
        StressCase::LongEpisode,
        StressCase::TwoCameras,
        StressCase::NarrowFov,
        StressCase::LaggingRobots,
    ];

    /// Name in outputs.
    pub fn name(self) -> &'static str {
        match self {
            StressCase::Mismatch => "model-mismatch",
            StressCase::LongHorizon => "horizon-10",
            StressCase::FiveQuadrotors => "five-quadrotors",
            StressCase::FastTarget => "fast-target",
            StressCase::LongEpisode => "long-episode",
            StressCase::TwoCameras => "two-cameras",
            StressCase::NarrowFov => "narrow-fov",
            StressCase::LaggingRobots => "lagging-robots",
        }
    }

    /// What the case changes, for reports.
    pub fn description(self) -> &'static str {
        match self {
            StressCase::Mismatch => "target.sigma_a = 0.1 (the filter's target model is too confident)",
            StressCase::LongHorizon => "planner.horizon = 10",
            StressCase::FiveQuadrotors => "5 quadrotors on the spiral",
            StressCase::FastTarget => "trajectory.speed = 0.6 m/s",
            StressCase::LongEpisode => "episodes 7.5 × as long (3,000 steps at the default 400)",
            StressCase::TwoCameras => "two fixed cameras at (±1, 0, 4)",
            StressCase::NarrowFov => "sensor.fov 30° × 24°",
            StressCase::LaggingRobots => {
                "quadrotor.dynamics = first-order, tau_s = 0.3 s, a_max = 2 m/s², latency_steps = 1"
            }
        }
    }

    /// (trajectory, team size, horizon) of the case's configurations.
    pub fn settings(self) -> Vec<(TrajectoryName, usize, usize)> {
        use TrajectoryName::*;
        match self {
            StressCase::LongHorizon => vec![(FigureEight, 3, 10)],
            StressCase::FiveQuadrotors => vec![(Spiral, 5, 2)],
            StressCase::NarrowFov => TrajectoryName::ALL.iter().map(|&t| (t, 3, 2)).collect(),
            _ => vec![(FigureEight, 3, 2)],
        }
    }

    fn apply(self, s: &mut Scenario) {
        match self {
            StressCase::Mismatch => s.target.sigma_a = 0.1,
            StressCase::FastTarget => s.trajectory.speed = 0.6,
            StressCase::TwoCameras => {
                s.cameras = vec![FixedCameraSettings::at([-1.0, 0.0, 4.0]), FixedCameraSettings::at([1.0, 0.0, 4.0])];
            }
            StressCase::NarrowFov => {
                s.sensor.fov_x_deg = 30.0;
                s.sensor.fov_y_deg = 24.0;
            }
            StressCase::LaggingRobots => {
                s.quadrotor.dynamics = occtrack_core::settings::QuadrotorDynamics::FirstOrder;
                s.quadrotor.tau_s = 0.3;
                s.quadrotor.a_max = 2.0;
                s.quadrotor.latency_steps = 1;
            }
            StressCase::LongHorizon | StressCase::FiveQuadrotors | StressCase::LongEpisode => {}
        }
    }
}

/// Which version of the scenario a configuration runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Variant {
    /// The paper as published ([`Scenario::as_published`]): no safety layer, the raw trace.
    Published,
    /// The scenario as given (with the defaults: safety layer, scale-free trace).
    Default,
    /// The scenario as given (with the narrow cameras of [`StressCase::NarrowFov`] when
    /// `narrow_fov`), with one change to `robust`.
    Ablation {
        /// The change.
        change: Ablation,
        /// Whether the cameras are narrow.
        narrow_fov: bool,
    },
    /// The scenario as given, changed as one stress case says.
    Stress(StressCase),
    /// The paper as published with one setting moved (the regime study, MODEL.md §17).
    Regime(RegimeSetting),
    /// The scenario as given with several targets and one sensing (the several-target study,
    /// [`crate::targets`]).
    Targets(TargetsCase),
}

impl std::fmt::Display for Variant {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Variant::Published => f.write_str("published"),
            Variant::Default => f.write_str("default"),
            Variant::Ablation { change, narrow_fov } => {
                write!(f, "ablation:{}{}", change.name(), if *narrow_fov { ",narrow-fov" } else { "" })
            }
            Variant::Stress(c) => write!(f, "stress:{}", c.name()),
            Variant::Regime(r) => write!(f, "regime:{r}"),
            Variant::Targets(c) => write!(f, "targets:{c}"),
        }
    }
}

impl Variant {
    /// The variant's scenario built from `base`.
    pub fn scenario(self, base: &Scenario) -> Scenario {
        match self {
            Variant::Published => base.clone().as_published(),
            Variant::Default => base.clone(),
            Variant::Ablation { change, narrow_fov } => {
                let mut s = base.clone();
                if narrow_fov {
                    StressCase::NarrowFov.apply(&mut s);
                }
                change.apply(&mut s);
                s
            }
            Variant::Stress(c) => {
                let mut s = base.clone();
                c.apply(&mut s);
                s
            }
            Variant::Regime(r) => {
                let mut s = base.clone().as_published();
                r.apply(&mut s);
                s
            }
            Variant::Targets(c) => c.apply(base),
        }
    }

    /// The optimizer whose step time the sampling baselines get: the paper's for the paper's
    /// setting, `robust` otherwise (it is the planner they are compared with).
    pub fn reference_planner(self) -> PlannerKind {
        match self {
            Variant::Published | Variant::Regime(_) => PlannerKind::Hausman2016,
            _ => PlannerKind::Robust,
        }
    }
}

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
    /// Scenario variant.
    pub variant: Variant,
}

impl Config {
    /// A configuration.
    pub fn new(
        method: PlannerKind,
        trajectory: TrajectoryName,
        quadrotors: usize,
        horizon: usize,
        variant: Variant,
    ) -> Self {
        Self { method, trajectory, quadrotors, horizon, variant }
    }

    /// The paper's setting (3 quadrotors, h = 2, as published) for `method` on `trajectory`.
    pub fn paper(method: PlannerKind, trajectory: TrajectoryName) -> Self {
        Self::new(method, trajectory, 3, 2, Variant::Published)
    }

    /// Steps of this configuration's episodes when the study's episodes have `steps`.
    pub fn steps(&self, steps: usize) -> usize {
        match self.variant {
            Variant::Stress(StressCase::LongEpisode) => steps * 15 / 2,
            _ => steps,
        }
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

/// The studies of the paper's Section IV, with team size 3 and horizon 2 unless varied, in
/// the setting as published.
pub fn paper_studies() -> Vec<StudyDef> {
    use PlannerKind::*;
    use TrajectoryName::*;
    let c = |m, t, n, h| Config::new(m, t, n, h, Variant::Published);
    let study =
        |id: &str, title: &str, groups: Vec<(String, Config)>| StudyDef { id: id.into(), title: title.into(), groups };
    let mut fig7 = Vec::new();
    for t in TrajectoryName::ALL {
        fig7.push((format!("no-occlusion, {t}"), c(NoOcclusion, t, 3, 2)));
        fig7.push((format!("hausman2016, {t}"), c(Hausman2016, t, 3, 2)));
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
            "Fig. 4: horizon 2, 5, 10 (hausman2016, figure eight, 3 quadrotors)",
            [2, 5, 10].map(|h| (format!("h = {h}"), c(Hausman2016, FigureEight, 3, h))).to_vec(),
        ),
        study(
            "fig5_sampling",
            "Fig. 5: random sampling vs lattice sampling vs optimization (figure eight, 3 quadrotors)",
            [Random, Lattice, Hausman2016].map(|m| (m.name().to_owned(), c(m, FigureEight, 3, 2))).to_vec(),
        ),
        study(
            "fig6_team_size",
            "Fig. 6: 1, 3, 5 quadrotors (hausman2016, figure eight)",
            [1, 3, 5]
                .map(|n| (format!("{n} quadrotor{}", if n == 1 { "" } else { "s" }), c(Hausman2016, FigureEight, n, 2)))
                .to_vec(),
        ),
        study("fig7_occlusion", "Fig. 7: without vs with occlusion reasoning (3 quadrotors)", fig7),
        study(
            "fig8_level_based",
            "Fig. 8: level-based 2D optimization vs hausman2016 (figure eight, 3 quadrotors)",
            [LevelBased, Hausman2016].map(|m| (m.name().to_owned(), c(m, FigureEight, 3, 2))).to_vec(),
        ),
        study("table1", "Table I: five methods on three trajectories (3 quadrotors, h = 2)", table),
    ]
}

/// The methods of Table I, in the paper's column order.
pub const TABLE1_METHODS: [PlannerKind; 5] = [
    PlannerKind::LevelBased,
    PlannerKind::Lattice,
    PlannerKind::Random,
    PlannerKind::NoOcclusion,
    PlannerKind::Hausman2016,
];

/// The methods beyond the paper: `robust` and every other planner, all with the safety layer.
pub const BEYOND_METHODS: [PlannerKind; 6] = [
    PlannerKind::Robust,
    PlannerKind::Hausman2016,
    PlannerKind::NoOcclusion,
    PlannerKind::Random,
    PlannerKind::Lattice,
    PlannerKind::LevelBased,
];

/// The reference beside the planners beyond the paper: `clairvoyant` flies the same seeds, and
/// every planner's error is also stated as a ratio to its (MODEL.md §11.8). It is not a
/// competitor: verdicts compare `robust` with [`BEYOND_METHODS`] only.
pub const REFERENCE_METHOD: PlannerKind = PlannerKind::Clairvoyant;

/// Beyond the paper: every planner with the defaults (safety layer, scale-free trace) and the
/// clairvoyant reference on the three trajectories (`beyond`), and the ablation of `robust`'s
/// ingredients (`ablation`) on the three trajectories with the default and with narrow cameras.
pub fn beyond_studies() -> Vec<StudyDef> {
    let mut table = Vec::new();
    let mut ablation = Vec::new();
    for t in TrajectoryName::ALL {
        for m in BEYOND_METHODS.into_iter().chain([REFERENCE_METHOD]) {
            table.push((format!("{m}, {t}"), Config::new(m, t, 3, 2, Variant::Default)));
        }
    }
    for narrow_fov in [false, true] {
        let cameras = if narrow_fov { "narrow cameras" } else { "default cameras" };
        for t in TrajectoryName::ALL {
            let plain = if narrow_fov { Variant::Stress(StressCase::NarrowFov) } else { Variant::Default };
            ablation.push((format!("robust, {t}, {cameras}"), Config::new(PlannerKind::Robust, t, 3, 2, plain)));
            for change in Ablation::ALL {
                let v = Variant::Ablation { change, narrow_fov };
                ablation.push((
                    format!("{}, {t}, {cameras}", change.label()),
                    Config::new(PlannerKind::Robust, t, 3, 2, v),
                ));
            }
        }
    }
    vec![
        StudyDef {
            id: "beyond".into(),
            title:
                "Beyond the paper: every planner with the safety layer and the scale-free cost (3 quadrotors, h = 2)"
                    .into(),
            groups: table,
        },
        StudyDef {
            id: "ablation".into(),
            title: "Ablation of the robust planner (3 quadrotors, h = 2)".into(),
            groups: ablation,
        },
    ]
}

/// The stress set: every case of [`StressCase`] for every planner of [`BEYOND_METHODS`] with
/// the safety layer, and the clairvoyant reference.
pub fn stress_studies() -> Vec<StudyDef> {
    let groups = StressCase::ALL
        .iter()
        .flat_map(|&case| {
            case.settings().into_iter().flat_map(move |(t, n, h)| {
                BEYOND_METHODS.into_iter().chain([REFERENCE_METHOD]).map(move |m| {
                    (format!("{m}, {}, {t}", case.name()), Config::new(m, t, n, h, Variant::Stress(case)))
                })
            })
        })
        .collect();
    vec![StudyDef { id: "stress".into(), title: "Stress set: every planner with the safety layer".into(), groups }]
}

/// Team sizes of the team-size study (`occtrack scaling`).
pub const SCALING_SIZES: [usize; 8] = [1, 2, 3, 5, 10, 20, 30, 50];

/// The team-size study: `hausman2016` and `robust` with the safety layer on the figure eight,
/// horizon 2, for each team size in `sizes` (MODEL.md §13.3).
pub fn scaling_studies(sizes: &[usize]) -> Vec<StudyDef> {
    let groups = [PlannerKind::Hausman2016, PlannerKind::Robust]
        .iter()
        .flat_map(|&m| {
            sizes.iter().map(move |&n| {
                (format!("{m}, {n} quadrotors"), Config::new(m, TrajectoryName::FigureEight, n, 2, Variant::Default))
            })
        })
        .collect();
    vec![StudyDef { id: "scaling".into(), title: "Team size: step time, error and screened pairs".into(), groups }]
}

/// Least-squares fit of y = c·x^p on log–log axes: (p, c). `None` for fewer than two points
/// with distinct positive x (non-positive or non-finite values are left out).
pub fn fit_power_law(points: &[(f64, f64)]) -> Option<(f64, f64)> {
    let logs: Vec<(f64, f64)> = points
        .iter()
        .filter(|(x, y)| *x > 0.0 && *y > 0.0 && x.is_finite() && y.is_finite())
        .map(|(x, y)| (x.ln(), y.ln()))
        .collect();
    let k = logs.len() as f64;
    if logs.len() < 2 {
        return None;
    }
    let (mx, my) = (logs.iter().map(|p| p.0).sum::<f64>() / k, logs.iter().map(|p| p.1).sum::<f64>() / k);
    let sxx: f64 = logs.iter().map(|p| (p.0 - mx).powi(2)).sum();
    if sxx <= 0.0 {
        return None;
    }
    let sxy: f64 = logs.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    let slope = sxy / sxx;
    Some((slope, (my - slope * mx).exp()))
}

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
    /// Only this shard's runs (run r = configuration r / runs, seed r mod runs; the results
    /// then hold only those runs: merge the shards' journals for the whole study).
    pub shard: Option<crate::engine::Shard>,
}

/// One finished episode of the study (a line of the study's journal).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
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
    /// The sampling baselines' calibrations, per variant (each records its team size and
    /// horizon).
    pub calibrations: Vec<(Variant, Calibration)>,
    /// Runs per configuration, in seed order.
    pub runs: BTreeMap<Config, Vec<RunResult>>,
    /// Wall time of the whole study.
    pub wall_time: Duration,
}

/// A failure of the study.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum StudyError {
    /// An episode failed.
    #[error("episode {config:?}, seed {seed}")]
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
    /// The options are unusable.
    #[error("{0}")]
    Options(String),
    /// The engine failed: the journal (or the calibrations beside it), the threads, a cancel.
    #[error(transparent)]
    Engine(#[from] EngineFailure),
}

/// The journal of a study in its folder: one JSON line per finished run.
pub const STUDY_JOURNAL: &str = "journal.jsonl";

/// The calibrations of a journaled study, beside its journal: a study continued after an
/// interruption runs with the calibrations its first runs had (wall-time calibrations differ
/// from one measurement to the next).
pub const STUDY_CALIBRATIONS: &str = "journal-calibrations.json";

/// The key of one calibration: variant, team size, horizon.
type CalibrationKey = (Variant, usize, usize);

#[derive(Serialize, Deserialize)]
struct SavedCalibrations {
    header: String,
    calibrations: Vec<(CalibrationKey, Calibration)>,
}

/// The journal header of a study: everything its results depend on (the options, the base
/// scenario, the configurations), so that a journal is only ever continued by the same study.
fn journal_header(configs: &[Config], options: &StudyOptions) -> String {
    #[derive(Serialize)]
    struct Header<'a> {
        journal: &'a str,
        version: u32,
        runs: usize,
        steps: usize,
        calibration: CalibrationMode,
        scenario: String,
        configurations: &'a [Config],
    }
    let h = Header {
        journal: "occtrack study",
        version: 1,
        runs: options.runs,
        steps: options.steps,
        calibration: options.calibration,
        scenario: options.base.to_toml_string(),
        configurations: configs,
    };
    serde_json::to_string(&h).expect("a study header serialises")
}

/// The scenario of one configuration and seed: the variant's scenario with the
/// configuration's team, horizon, trajectory, steps and seed, and the sampling baselines'
/// calibrated counts (unless the scenario sets them).
pub fn scenario_for(base: &Scenario, config: &Config, steps: usize, seed: u64, cal: Option<&Calibration>) -> Scenario {
    // The trajectory first: a several-target variant copies it into every target. (No other
    // variant reads or sets the trajectory's kind.)
    let mut with_path = base.clone();
    with_path.trajectory.kind = config.trajectory.kind();
    let mut s = config.variant.scenario(&with_path);
    s.team.count = config.quadrotors;
    s.team.positions = None;
    s.planner.horizon = config.horizon;
    s.simulation.steps = config.steps(steps);
    s.simulation.seed = seed;
    if let Some(cal) = cal {
        cal.apply(&mut s);
    }
    s
}

/// Runs one episode of `config` with `seed`; with `timing = false` the summary holds no wall
/// times.
pub fn run_one(
    scenario: &Scenario,
    config: Config,
    timing: bool,
    on_step: &(dyn Fn() + Sync),
) -> Result<RunResult, SimError> {
    let seed = scenario.simulation.seed;
    debug_assert_eq!(scenario.team.count, config.quadrotors);
    let (ep, _, planner) =
        fly(scenario, config.method, FlightOptions { timing, ..FlightOptions::default() }, |_| on_step())?;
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

/// The work of one simulated step of `config` for progress: n² · h^2.5 (× 10, so that h = 1
/// counts), the team's pairs times the cost of the planner's horizon, so that the time left a
/// progress bar estimates follows the cost of large teams (a step of 50 quadrotors costs
/// hundreds of times one of 3) and of long horizons. The horizon's exponent is measured: in the
/// stress set of 2026-12-21 a step of horizon 10 took 43 ms against 0.75–0.97 ms at horizon 2
/// (45–58 times: 5^2.5 ≈ 56; with n² · h, 5 times, the bar's estimate of the time left doubled
/// while the horizon-10 runs, which come last, ran).
///
/// Planners that take `robust`'s time count [`ROBUST_STEP_WEIGHT`] times as much: `robust`
/// itself, the clairvoyant reference (its optimizer), and the sampling baselines wherever they
/// are calibrated to `robust`'s step time ([`Variant::reference_planner`]); with one control per
/// step (the `SingleSteps` ablation) the weight is a third of that (its step took 2.3–2.9 times
/// less in the closed-loop table of docs/RESULTS.md, 2026-12-21).
pub fn step_work(config: &Config) -> usize {
    let h = config.horizon.max(1) as f64;
    let robust_time = match config.method {
        PlannerKind::Robust | PlannerKind::Clairvoyant => true,
        m => needs_samples(m) && config.variant.reference_planner() == PlannerKind::Robust,
    };
    let single = matches!(config.variant, Variant::Ablation { change: Ablation::SingleSteps, .. });
    let weight = match (robust_time, single) {
        (false, _) => 1,
        (true, false) => ROBUST_STEP_WEIGHT,
        (true, true) => ROBUST_STEP_WEIGHT / 3,
    };
    let work = config.quadrotors.max(1).pow(2) * (10.0 * h.powf(2.5)).round() as usize * weight;
    match config.variant {
        // Each target adds about a third of a one-target step (the n = 5 bench of docs/RESULTS.md:
        // 5.23 ms with one target, 8.31 ms with three).
        Variant::Targets(c) => work * (c.targets + 2) / 3,
        _ => work,
    }
}

/// How much longer a step of `robust` (3-step blocks) takes than one of `hausman2016`, for
/// [`step_work`]: the team-size study of 2026-12-23 measured 5.3 / 7.1 / 16.8 / 11.4 / 10.9 /
/// 8.2 times at n = 3 / 5 / 10 / 20 / 30 / 50 (p50 of the closed-loop step; 9 is about their
/// median). With weight 1 the study's bar promised 6 min left at 8 min of its 32, and the last
/// `robust` teams took the rest.
pub const ROBUST_STEP_WEIGHT: usize = 9;

/// Total work of a study (for progress bars): Σ steps × [`step_work`] over its runs.
pub fn total_work(studies: &[StudyDef], options: &StudyOptions) -> usize {
    let configs = configurations(studies);
    (0..configs.len() * options.runs)
        .filter(|r| options.shard.is_none_or(|s| s.holds(*r)))
        .map(|r| configs[r / options.runs].steps(options.steps) * step_work(&configs[r / options.runs]))
        .sum()
}

fn needs_samples(m: PlannerKind) -> bool {
    matches!(m, PlannerKind::Random | PlannerKind::Lattice)
}

/// Calibrates the sampling baselines for every (variant, team size, horizon) that has one,
/// against the variant's reference optimizer (not when the base scenario sets both sample
/// counts: they are used as given), then runs every configuration of `studies` for
/// seeds 0…runs−1 on `options.jobs` threads (the engine, [`crate::engine`]). `on_work(k)` is
/// called as simulated steps finish, with their work ([`step_work`] each; the runs read back
/// from the journal at once).
///
/// With a `journal` folder, every finished run is appended to [`STUDY_JOURNAL`] there and the
/// calibrations are kept in [`STUDY_CALIBRATIONS`]; called again with the same folder and the
/// same studies and options, the study runs only what is missing and returns the same results
/// as an uninterrupted run, bit for bit.
///
/// # Errors
/// [`StudyError`]: bad options, a failed calibration or episode, a journal of another study.
pub fn run_study(
    studies: Vec<StudyDef>,
    options: StudyOptions,
    journal: Option<&std::path::Path>,
    on_work: &(dyn Fn(usize) + Sync),
) -> Result<StudyResults, StudyError> {
    if options.runs == 0 || options.steps == 0 {
        return Err(StudyError::Options("runs and steps must be at least 1".into()));
    }
    let start = Instant::now();
    let configs = configurations(&studies);
    let header = journal_header(&configs, &options);
    let format = JsonLines::<RunResult>::new(header.clone());
    let journal_path = journal.map(|d| d.join(STUDY_JOURNAL));
    if let Some(path) = &journal_path {
        // Refuse another study's journal before calibrating anything; count the steps of the
        // runs it holds for the progress bar.
        let (rows, _) = crate::engine::read_journal::<RunResult>(path, &format)?;
        let mut seen = std::collections::BTreeSet::new();
        let steps: usize = rows
            .iter()
            .filter(|(r, _)| options.shard.is_none_or(|s| s.holds(*r)) && seen.insert(*r))
            .map(|(r, res)| res.errors.len() * configs.get(r / options.runs).map_or(1, step_work))
            .sum();
        if steps > 0 {
            on_work(steps);
        }
    }
    let calibrations = match journal.map(|d| d.join(STUDY_CALIBRATIONS)) {
        Some(path) => {
            let saved = match std::fs::read_to_string(&path) {
                Ok(text) => serde_json::from_str::<SavedCalibrations>(&text).ok().filter(|s| s.header == header),
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => None,
                Err(e) => return Err(EngineFailure::Io { path, reason: e.to_string() }.into()),
            };
            match saved {
                Some(saved) => saved.calibrations,
                None => {
                    let cals = calibrate_all(&configs, &options)?;
                    save_calibrations(&path, header.clone(), &cals)?;
                    cals
                }
            }
        }
        None => calibrate_all(&configs, &options)?,
    };
    let base = &options.base;
    let cal_of =
        |c: &Config| calibrations.iter().find(|(k, _)| *k == (c.variant, c.quadrotors, c.horizon)).map(|(_, cal)| cal);
    let jobs: Vec<(Config, u64)> =
        configs.iter().flat_map(|&c| (0..options.runs as u64).map(move |s| (c, s))).collect();
    let timing = options.calibration == CalibrationMode::WallTime;
    let engine = Engine {
        journal: journal_path.as_deref().map(|p| (p, &format as &dyn crate::engine::JournalFormat<RunResult>)),
        shard: options.shard,
        ..Engine::new(options.jobs)
    };
    let batch = execute(&engine, jobs.len(), |r| {
        let (config, seed) = jobs[r];
        let sc = scenario_for(base, &config, options.steps, seed, cal_of(&config));
        run_one(&sc, config, timing, &|| on_work(step_work(&config))).map_err(|source| StudyError::Episode {
            config,
            seed,
            source,
        })
    })
    .map_err(EngineError::flatten)?;
    for (r, res) in &batch.results {
        if res.config != jobs[*r].0 || res.seed != jobs[*r].1 {
            return Err(EngineFailure::Journal {
                path: journal_path.clone().unwrap_or_default(),
                reason: format!("run {r} holds another configuration or seed"),
            }
            .into());
        }
    }
    let mut runs: BTreeMap<Config, Vec<RunResult>> = BTreeMap::new();
    for r in batch.results.into_values() {
        runs.entry(r.config).or_default().push(r);
    }
    let calibrations = calibrations.into_iter().map(|((v, _, _), c)| (v, c)).collect();
    Ok(StudyResults { options, studies, calibrations, runs, wall_time: start.elapsed() })
}

/// The calibrations a study needs, one after the other (each measures wall time, which
/// parallel runs would disturb).
fn calibrate_all(configs: &[Config], options: &StudyOptions) -> Result<Vec<(CalibrationKey, Calibration)>, StudyError> {
    // A scenario that sets both sample counts needs no calibration (`Calibration::apply` keeps
    // counts that are set).
    let b = &options.base.baselines;
    let counts_set = b.random_samples > 0 && b.lattice_samples > 0;
    let mut keys: Vec<CalibrationKey> = configs
        .iter()
        .filter(|c| needs_samples(c.method) && !counts_set)
        .map(|c| (c.variant, c.quadrotors, c.horizon))
        .collect();
    keys.sort();
    keys.dedup();
    let mut calibrations = Vec::with_capacity(keys.len());
    for &(variant, n, h) in &keys {
        let mut sc = variant.scenario(&options.base);
        sc.planner.horizon = h;
        let cal =
            calibrate(&sc, n, variant.reference_planner(), options.calibration).map_err(StudyError::Calibration)?;
        calibrations.push(((variant, n, h), cal));
    }
    Ok(calibrations)
}

fn save_calibrations(
    path: &std::path::Path,
    header: String,
    calibrations: &[(CalibrationKey, Calibration)],
) -> Result<(), StudyError> {
    let saved = SavedCalibrations { header, calibrations: calibrations.to_vec() };
    let text = serde_json::to_string(&saved).expect("calibrations serialise") + "\n";
    std::fs::write(path, text).map_err(|e| EngineFailure::Io { path: path.to_owned(), reason: e.to_string() }.into())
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
    /// Total collisions over all seeds.
    pub total_collisions: usize,
    /// Runs in which the target counted as lost at some step.
    pub lost_runs: usize,
    /// Mean over seeds of the time the target counted as lost, seconds.
    pub lost_time_s: MeanCi,
    /// Smallest true centre distance over all runs, metres (NaN for one quadrotor).
    pub min_separation_m: f64,
    /// Smallest true body clearance over all runs, metres (NaN for one quadrotor).
    pub min_clearance_m: f64,
    /// Share of steps at which the safety layer changed the control, over all runs.
    pub safety_share: f64,
    /// Quadrotor-steps outside the workspace, over all runs.
    pub workspace_violations: usize,
    /// Share of planner steps that ended on a convergence test, over all runs (NaN for
    /// non-iterative planners).
    pub converged_share: f64,
    /// Mean over seeds of the drift ratio (mean error of the last 10 s over seconds 5–15).
    pub drift_ratio: MeanCi,
    /// Mean over seeds of each run's RMSE divided by its posterior Cramér–Rao bound (MODEL.md
    /// §11.8; NaN where the bound was not computed).
    pub bound_ratio: MeanCi,
    /// Number of runs.
    pub runs: usize,
}

impl StudyResults {
    /// The runs of `config`.
    pub fn runs_of(&self, config: &Config) -> &[RunResult] {
        self.runs.get(config).map_or(&[], Vec::as_slice)
    }

    /// Across-seed statistics of `config`.
    pub fn stats(&self, config: &Config) -> ConfigStats {
        let r = self.runs_of(config);
        let summaries = || r.iter().map(|x| &x.summary);
        // Planner times are read whenever the runs recorded them (a study without timing
        // has none, and its statistic is not available).
        let of = |m: Metric| mean_over(m, summaries(), true);
        let total = |m: Metric| summaries().filter_map(|s| m.of(s, true)).sum::<f64>() as usize;
        let least = |m: Metric| summaries().filter_map(|s| m.of(s, true)).fold(f64::NAN, f64::min);
        ConfigStats {
            max_error: of(Metric::MaxError),
            mean_error: of(Metric::MeanError),
            mean_trace: of(Metric::MeanTargetTrace),
            plan_time_ms: of(Metric::PlanTimeMean),
            collisions: of(Metric::Collisions),
            total_collisions: total(Metric::Collisions),
            lost_runs: total(Metric::LostTarget),
            lost_time_s: of(Metric::LostTime),
            min_separation_m: least(Metric::MinSeparation),
            min_clearance_m: least(Metric::MinClearance),
            safety_share: share(r, |s| s.safety_interventions),
            workspace_violations: total(Metric::WorkspaceViolations),
            converged_share: {
                let total: usize = r.iter().flat_map(|x| x.summary.plan_status_counts.values()).sum();
                let iterative: usize = r
                    .iter()
                    .flat_map(|x| x.summary.plan_status_counts.iter())
                    .filter(|(k, _)| k.as_str() != "selected")
                    .map(|(_, v)| v)
                    .sum();
                let converged: usize = r.iter().filter_map(|x| x.summary.plan_status_counts.get("converged")).sum();
                if total > 0 && iterative == total { converged as f64 / total as f64 } else { f64::NAN }
            },
            drift_ratio: of(Metric::DriftRatio),
            bound_ratio: of(Metric::BoundRatio),
            runs: r.len(),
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

/// Σ f(summary) over runs divided by the steps of all runs.
fn share(runs: &[RunResult], f: impl Fn(&EpisodeSummary) -> usize) -> f64 {
    let steps: usize = runs.iter().map(|x| x.errors.len()).sum();
    if steps == 0 { f64::NAN } else { runs.iter().map(|x| f(&x.summary)).sum::<usize>() as f64 / steps as f64 }
}

#[cfg(test)]
mod scaling_tests {
    use super::*;

    #[test]
    fn power_law_fit_recovers_an_exact_law() {
        // y = 0.02·x^2.6 exactly: the fit returns the exponent and prefactor (analytic).
        let pts: Vec<(f64, f64)> = [1.0, 3.0, 10.0, 50.0].iter().map(|&x| (x, 0.02 * f64::powf(x, 2.6))).collect();
        let (p, c) = fit_power_law(&pts).unwrap();
        assert!((p - 2.6).abs() < 1e-12 && (c - 0.02).abs() < 1e-14, "{p} {c}");
        assert!(fit_power_law(&[(2.0, 1.0)]).is_none());
        assert!(fit_power_law(&[(2.0, 1.0), (2.0, 3.0)]).is_none());
    }
}
