//! The several-target study (`occtrack targets`, docs/MODEL.md §11.10): m targets × n
//! quadrotors × sensing × planner, every cell over seeds 0 … R − 1, through the study engine
//! ([`crate::study::run_study`]: parallel, journaled, resumable, in shards).
//!
//! **Cells.** A cell is a [`Config`] whose variant is [`Variant::Targets`]: the scenario as
//! given, with m targets placed by the rule of `run --targets` ([`Scenario::with_target_count`]:
//! copies of the configuration's trajectory on a ring of 1 m around its offset) and one
//! [`Sensing`]: labelled position fixes (the paper's sensing), labelled pinhole cameras
//! (bearing only, or with depth: MODEL.md §3.1), or unlabelled detections (position fixes) with
//! p_D = [`UNLABELLED_DETECTION_PROBABILITY`] and 0, 1 or 5 false detections per camera per
//! step (the scenario's association, JPDA by default). The sampling baselines are calibrated per
//! cell against `robust` (their step time depends on the targets and the sensing).
//!
//! **Metrics** ([`TargetsRow`]): per run the mean over steps of the GOSPA distance between the
//! true and the estimated target positions (p = 2, c = `simulation.lost_error`, α = 2: the
//! summary's `gospa_m`; with one target GOSPA is min(error, c) at every step, computed here from
//! the run's errors, since a one-target summary has no `gospa_m`), the targets lost (a target
//! lost at some step of a run counts once), colliding pair-steps, identity swaps and track
//! resets. Rows give the across-seed means with 95 % intervals ([`MeanCi`]), and the
//! paper's margins per cell: `hausman2016` against `no-occlusion` (what occlusion reasoning
//! buys) and against the better sampler (what optimization buys).

use occtrack_core::Scenario;
use occtrack_core::settings::SensorKind;
use occtrack_planning::PlannerKind;
use serde::{Deserialize, Serialize};

use crate::stats::MeanCi;
use crate::study::{Config, RunResult, StudyDef, StudyResults, Variant};
use occtrack_sim::TrajectoryName;

/// p_D of the study's unlabelled cells (the and MODEL.md §5.1's measurements use it).
pub const UNLABELLED_DETECTION_PROBABILITY: f64 = 0.9;

/// Target counts of the study by default.
pub const TARGET_COUNTS: [usize; 4] = [1, 2, 3, 5];

/// Team sizes of the study by default.
pub const TARGET_TEAM_SIZES: [usize; 3] = [3, 5, 8];

/// Sensings of the study by default: position fixes labelled and unlabelled, and labelled
/// bearing-only pixel cameras (`pixel-depth` on request).
pub const TARGET_SENSINGS: [Sensing; 5] = [
    Sensing::LABELLED,
    Sensing::labelled(SensorKind::Pixel),
    Sensing::unlabelled(0),
    Sensing::unlabelled(1),
    Sensing::unlabelled(5),
];

/// Planners of the study by default: `robust`, the paper's, and the paper's baselines that take
/// several targets (`level-based` is written for one).
pub const TARGET_METHODS: [PlannerKind; 5] = [
    PlannerKind::Robust,
    PlannerKind::Hausman2016,
    PlannerKind::NoOcclusion,
    PlannerKind::Lattice,
    PlannerKind::Random,
];

/// How the targets are sensed in a cell of the study: the cameras (`sensor.model`: position
/// fixes, or pinhole cameras, MODEL.md §3.1) and whether the detections are labelled.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct Sensing {
    /// What the cameras measure.
    pub camera: SensorKind,
    /// `None`: every measurement names its target (the paper's sensing; p_D and clutter as the
    /// scenario sets them, by default 1 and 0). `Some(K)`: unlabelled detections
    /// (`sensor.labelled = false`) with p_D = [`UNLABELLED_DETECTION_PROBABILITY`] and K false
    /// detections per camera per step (`sensor.clutter_rate`).
    pub clutter: Option<u8>,
}

impl Sensing {
    /// Labelled position fixes (the paper's sensing).
    pub const LABELLED: Sensing = Sensing { camera: SensorKind::Position, clutter: None };

    /// Unlabelled position detections with `clutter` false detections per camera per step.
    pub const fn unlabelled(clutter: u8) -> Self {
        Sensing { camera: SensorKind::Position, clutter: Some(clutter) }
    }

    /// Labelled detections by cameras that measure as `camera` does.
    pub const fn labelled(camera: SensorKind) -> Self {
        Sensing { camera, clutter: None }
    }

    /// Parses the word of [`Sensing`]'s `Display`: `labelled` or `clutterK` (position fixes,
    /// labelled or unlabelled with K false detections per camera per step, 0 ≤ K ≤ 100), and the
    /// same with pinhole cameras: `pixel`, `pixel-clutterK`, `pixel-depth`,
    /// `pixel-depth-clutterK`.
    ///
    /// # Errors
    /// The argument, when it is none of these.
    pub fn parse(arg: &str) -> Result<Self, String> {
        let a = arg.trim();
        let (camera, rest) = if let Some(r) = a.strip_prefix("pixel-depth") {
            (SensorKind::PixelDepth, r)
        } else if let Some(r) = a.strip_prefix("pixel") {
            (SensorKind::Pixel, r)
        } else {
            (SensorKind::Position, a)
        };
        let labelling = match (camera, rest) {
            (SensorKind::Position, "labelled") => Some(None),
            (SensorKind::Position, r) => r.strip_prefix("clutter").map(Some),
            (_, "") => Some(None),
            (_, r) => r.strip_prefix("-clutter").map(Some),
        };
        let clutter = match labelling {
            Some(None) => Some(None),
            Some(Some(k)) => k.parse::<u8>().ok().filter(|&k| k <= 100).map(Some),
            None => None,
        };
        clutter.map(|clutter| Sensing { camera, clutter }).ok_or_else(|| {
            format!(
                "{arg:?}: expected `labelled` or `clutterK` (unlabelled, K = 0 … 100 false detections per camera per \
                 step), for pinhole cameras prefixed `pixel` or `pixel-depth` (`pixel`, `pixel-clutter1`, …)"
            )
        })
    }

    fn apply(self, s: &mut Scenario) {
        s.sensor.set_model(self.camera);
        if let Some(clutter) = self.clutter {
            s.sensor.labelled = false;
            s.sensor.detection_probability = UNLABELLED_DETECTION_PROBABILITY;
            s.sensor.clutter_rate = f64::from(clutter);
        }
    }
}

impl std::fmt::Display for Sensing {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match (self.camera, self.clutter) {
            (SensorKind::Position, None) => f.write_str("labelled"),
            (SensorKind::Position, Some(k)) => write!(f, "clutter{k}"),
            (camera, None) => f.write_str(camera.name()),
            (camera, Some(k)) => write!(f, "{}-clutter{k}", camera.name()),
        }
    }
}

/// A cell's targets and sensing ([`Variant::Targets`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct TargetsCase {
    /// Number of targets m.
    pub targets: usize,
    /// How they are sensed.
    pub sensing: Sensing,
}

impl TargetsCase {
    /// `base` with this case's sensing and m targets on the ring rule of `run --targets`, each
    /// a copy of `base.trajectory` (so the trajectory must be set before).
    pub fn apply(self, base: &Scenario) -> Scenario {
        let mut s = base.clone();
        self.sensing.apply(&mut s);
        s.targets.clear();
        s.with_target_count(self.targets)
    }
}

impl std::fmt::Display for TargetsCase {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "m={}/{}", self.targets, self.sensing)
    }
}

/// The study's cells: every target count × team size × sensing × planner, on the figure
/// eight, horizon 2, in that order (the planner fastest).
pub fn targets_studies(
    targets: &[usize],
    sizes: &[usize],
    sensings: &[Sensing],
    planners: &[PlannerKind],
) -> Vec<StudyDef> {
    let mut groups = Vec::new();
    for &sensing in sensings {
        for &m in targets {
            for &n in sizes {
                for &p in planners {
                    let case = TargetsCase { targets: m, sensing };
                    let config = Config::new(p, TrajectoryName::FigureEight, n, 2, Variant::Targets(case));
                    groups.push((format!("{p}, {m} targets, {n} quadrotors, {sensing}"), config));
                }
            }
        }
    }
    vec![StudyDef {
        id: "targets".into(),
        title: "Several targets: target count × team size × sensing × planner (figure eight ring, h = 2)".into(),
        groups,
    }]
}

/// The targets of a run: (lost at some step, flown).
pub fn lost_targets(r: &RunResult) -> (usize, usize) {
    let s = &r.summary;
    if s.targets.is_empty() {
        (usize::from(s.lost_target), 1)
    } else {
        (s.targets.iter().filter(|t| t.lost_target).count(), s.targets.len())
    }
}

/// A run's mean GOSPA (p = 2, α = 2, cut-off `cutoff`): the summary's, or with one target the
/// mean of min(error, c) over steps (GOSPA of one truth and one estimate).
pub fn run_gospa(r: &RunResult, cutoff: f64) -> f64 {
    mean_gospa(r.summary.gospa_m, &r.errors, cutoff)
}

/// `gospa`, or when absent (one target) the mean over `errors` of min(error, `cutoff`).
fn mean_gospa(gospa: Option<f64>, errors: &[f64], cutoff: f64) -> f64 {
    gospa.unwrap_or_else(|| errors.iter().map(|e| e.min(cutoff)).sum::<f64>() / errors.len().max(1) as f64)
}

/// One cell of the study over its seeds.
#[derive(Debug, Clone, PartialEq)]
pub struct TargetsRow {
    /// The configuration.
    pub config: Config,
    /// Its targets and sensing.
    pub case: TargetsCase,
    /// Seeds run.
    pub runs: usize,
    /// Mean GOSPA over steps, across seeds, metres.
    pub gospa: MeanCi,
    /// Mean target error over targets and steps, across seeds, metres.
    pub mean_error: MeanCi,
    /// Targets lost at some step, over all seeds.
    pub lost_targets: usize,
    /// Targets flown, over all seeds (m × runs).
    pub target_runs: usize,
    /// Colliding pair-steps over all seeds.
    pub collisions: usize,
    /// Identity swaps over all seeds (several targets).
    pub identity_swaps: usize,
    /// Track resets over all seeds (unlabelled).
    pub track_resets: usize,
}

/// The rows of the `targets` study of `results`, in its order.
pub fn targets_rows(results: &StudyResults) -> Vec<TargetsRow> {
    let cutoff = results.options.base.simulation.lost_error;
    results
        .studies
        .iter()
        .filter(|s| s.id == "targets")
        .flat_map(|s| s.groups.iter())
        .filter_map(|(_, c)| match c.variant {
            Variant::Targets(case) => Some((*c, case)),
            _ => None,
        })
        .map(|(config, case)| {
            let runs = results.runs_of(&config);
            let lost = runs.iter().map(lost_targets).fold((0, 0), |a, b| (a.0 + b.0, a.1 + b.1));
            TargetsRow {
                config,
                case,
                runs: runs.len(),
                gospa: MeanCi::of(&runs.iter().map(|r| run_gospa(r, cutoff)).collect::<Vec<_>>()),
                mean_error: MeanCi::of(&runs.iter().map(|r| r.summary.mean_error_m).collect::<Vec<_>>()),
                lost_targets: lost.0,
                target_runs: lost.1,
                collisions: runs.iter().map(|r| r.summary.collisions).sum(),
                identity_swaps: runs.iter().filter_map(|r| r.summary.identity_swaps).sum(),
                track_resets: runs.iter().filter_map(|r| r.summary.detections.map(|d| d.track_resets)).sum(),
            }
        })
        .collect()
}

/// The row of `planner` in the cell of `row` (same targets, sensing and team), if it ran.
pub fn row_of<'a>(rows: &'a [TargetsRow], row: &TargetsRow, planner: PlannerKind) -> Option<&'a TargetsRow> {
    rows.iter()
        .find(|r| r.case == row.case && r.config.quadrotors == row.config.quadrotors && r.config.method == planner)
}

/// A paper's margin in the cell of `row`: GOSPA of `planner` ÷ the best GOSPA of `others` in
/// the same cell (below 1: `planner` is better), `None` when a planner of the ratio did not run.
pub fn margin(rows: &[TargetsRow], row: &TargetsRow, planner: PlannerKind, others: &[PlannerKind]) -> Option<f64> {
    let own = row_of(rows, row, planner)?.gospa.mean;
    let best = others
        .iter()
        .filter_map(|&p| row_of(rows, row, p).map(|r| r.gospa.mean))
        .fold(None, |a: Option<f64>, g| Some(a.map_or(g, |a| a.min(g))))?;
    Some(own / best)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sensing_parses_its_names_and_refuses_others() {
        assert_eq!(Sensing::parse("labelled"), Ok(Sensing::LABELLED));
        assert_eq!(Sensing::parse("clutter5"), Ok(Sensing::unlabelled(5)));
        assert_eq!(Sensing::parse("pixel"), Ok(Sensing::labelled(SensorKind::Pixel)));
        assert_eq!(
            Sensing::parse("pixel-depth-clutter1"),
            Ok(Sensing { camera: SensorKind::PixelDepth, clutter: Some(1) })
        );
        for s in [
            Sensing::LABELLED,
            Sensing::unlabelled(0),
            Sensing::unlabelled(17),
            Sensing::labelled(SensorKind::Pixel),
            Sensing::labelled(SensorKind::PixelDepth),
            Sensing { camera: SensorKind::Pixel, clutter: Some(5) },
            Sensing { camera: SensorKind::PixelDepth, clutter: Some(0) },
        ] {
            assert_eq!(Sensing::parse(&s.to_string()), Ok(s));
        }
        for bad in [
            "",
            "clutter",
            "clutter-1",
            "clutter101",
            "unlabelled",
            "Labelled",
            "pixel-labelled",
            "pixelclutter1",
            "pixel-clutter",
            "pixel-depth-",
            "position",
        ] {
            assert!(Sensing::parse(bad).is_err(), "{bad:?} was accepted");
        }
    }

    #[test]
    fn a_case_places_m_targets_on_the_configurations_trajectory_with_its_sensing() {
        let mut base = Scenario::default();
        base.trajectory.kind = occtrack_core::settings::TrajectoryKind::Spiral;
        let s = TargetsCase { targets: 3, sensing: Sensing::unlabelled(1) }.apply(&base);
        assert_eq!(s.target_count(), 3);
        assert!(
            s.targets
                .iter()
                .all(|t| t.trajectory.as_ref().map(|tr| tr.kind)
                    == Some(occtrack_core::settings::TrajectoryKind::Spiral))
        );
        assert!(!s.sensor.labelled);
        assert_eq!(s.sensor.detection_probability, UNLABELLED_DETECTION_PROBABILITY);
        assert_eq!(s.sensor.clutter_rate, 1.0);
        s.clone().validated().expect("the case's scenario is valid");
        // Pinhole cameras: the model set and its field of view with it.
        let px =
            TargetsCase { targets: 2, sensing: Sensing { camera: SensorKind::Pixel, clutter: Some(1) } }.apply(&base);
        assert_eq!(px.sensor.model, SensorKind::Pixel);
        assert_eq!([px.sensor.fov_x_deg, px.sensor.fov_y_deg], px.sensor.pinhole_fov_deg());
        assert!(!px.sensor.labelled);
        px.validated().expect("a pixel case's scenario is valid");
        // One labelled target is the scenario as given, byte for byte.
        let one = TargetsCase { targets: 1, sensing: Sensing::LABELLED }.apply(&base);
        assert_eq!(one.to_toml_string(), base.to_toml_string());
        // Applied twice (as scenario_for does after setting the trajectory), still m targets.
        let again = TargetsCase { targets: 3, sensing: Sensing::LABELLED }.apply(&s);
        assert_eq!(again.target_count(), 3);
    }

    #[test]
    fn one_targets_gospa_is_its_error_cut_at_c() {
        // One truth, one estimate: GOSPA (p = 2, α = 2) is min(d, c) (assigned below c; above,
        // both unassigned cost 2 · c²/2 = c²). Errors 0.1, 0.3, 0.9 with c = 0.5: (0.1 + 0.3 +
        // 0.5) / 3 = 0.3.
        assert!((mean_gospa(None, &[0.1, 0.3, 0.9], 0.5) - 0.3).abs() < 1e-15);
        // The same from the simulator's GOSPA of one truth and one estimate at those distances.
        let v = nalgebra::Vector2::new;
        let by_gospa: f64 = [0.1, 0.3, 0.9]
            .iter()
            .map(|&d| occtrack_sim::metrics::gospa(&[v(1.0, 2.0)], &[v(1.0, 2.0 + d)], 0.5))
            .sum();
        assert!((by_gospa / 3.0 - 0.3).abs() < 1e-15, "{by_gospa}");
        // With the GOSPA of several targets in the summary, that one.
        assert_eq!(mean_gospa(Some(0.25), &[0.1, 0.3, 0.9], 0.5), 0.25);
    }
}
