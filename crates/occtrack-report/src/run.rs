//! Outputs of one episode (`occtrack run`): `steps.csv`, `summary.json` and `run.png`.

use occtrack_experiments::format::exact;
use std::collections::BTreeMap;
use std::path::Path;

use occtrack_core::Scenario;
use occtrack_core::settings::SensorKind;
use occtrack_sim::{Episode, EpisodeSummary};
use serde::{Deserialize, Serialize};

use crate::{CsvFile, ReportError};

/// `summary.json`: what was run and how it went.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunSummary {
    /// Planner name.
    pub planner: String,
    /// Trajectory name.
    pub trajectory: String,
    /// Number of quadrotors.
    pub quadrotors: usize,
    /// Planner horizon h.
    pub horizon: usize,
    /// Number of steps.
    pub steps: usize,
    /// Seed.
    pub seed: u64,
    /// The episode's metrics (MODEL.md §10), flattened into the top level of the JSON.
    #[serde(flatten)]
    pub metrics: EpisodeSummary,
    /// Planner parameters worth recording (e.g. calibrated sample counts).
    pub planner_parameters: BTreeMap<String, f64>,
    /// Every setting used (team size, horizon, steps and seed as run).
    pub settings: Scenario,
    /// The filter's initial belief: the joint state's mean (docs/MODEL.md §2 layout) and
    /// covariance, row by row.
    pub initial_belief: InitialBelief,
}

/// A belief as written to `summary.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct InitialBelief {
    /// Mean, 3n + 4 numbers.
    pub mean: Vec<f64>,
    /// Covariance, 3n + 4 rows.
    pub covariance: Vec<Vec<f64>>,
}

impl RunSummary {
    /// The summary of `episode`, run with `settings` (already holding the team size, horizon,
    /// steps and seed that were used).
    pub fn new(
        planner: &str,
        trajectory: &str,
        settings: &Scenario,
        episode: &Episode,
        planner_parameters: Vec<(String, f64)>,
    ) -> Self {
        Self {
            planner: planner.to_owned(),
            trajectory: trajectory.to_owned(),
            quadrotors: episode.initial_quadrotors.len(),
            horizon: settings.planner.horizon,
            steps: episode.records.len(),
            seed: settings.simulation.seed,
            metrics: episode.summary.clone(),
            planner_parameters: planner_parameters.into_iter().collect(),
            settings: settings.clone(),
            initial_belief: {
                let b = &episode.initial_belief;
                let d = b.cov.nrows();
                InitialBelief {
                    mean: b.mean.iter().copied().collect(),
                    covariance: (0..d).map(|r| (0..d).map(|c| b.cov[(r, c)]).collect()).collect(),
                }
            },
        }
    }
}

/// Writes `run.gif` (the animation of `occtrack run --animate`, [`crate::plot::plot_animation`])
/// into `dir`. Returns a warning instead of an error when the figure cannot be drawn.
pub fn write_animation(
    dir: &Path,
    summary: &RunSummary,
    episode: &Episode,
    scenario: &Scenario,
) -> Result<Vec<String>, ReportError> {
    let title = figure_title(summary, scenario);
    skippable(crate::plot::plot_animation(&dir.join("run.gif"), episode, scenario, &title))
}

/// Writes `measurements.csv`: one row per measurement the filter fused, in the order it fused
/// them (docs/MODEL.md §10): step, observer and observed (`camera:0`, `quadrotor:2`,
/// `target`), the measured vector, the noise variance the simulator drew it with, the variance
/// the filter used, and the availability the planner's model predicted for it. The measured
/// vector's columns follow `sensor` (docs/MODEL.md §3.1): `z_x_m, z_y_m, z_z_m` for position
/// fixes; `u_px, v_px` (and `depth_m`) for pixel cameras, whose variance columns are the image
/// coordinates' σ_px² (pixel, px²) or the depth's (pixel-depth, m²). With unlabelled
/// detections (docs/MODEL.md §5.1) there is one row per detection, fused or not: `observed` is
/// the target the filter associated it with (`none`: taken for clutter), and two more columns
/// say where it came from (`source`: `target:j` or `clutter`) and the association's weight.
/// With cameras on their own clocks (docs/MODEL.md §3.2) every row also has `capture_time_s`
/// and `arrival_time_s`, and the rows of a step are the measurements that reached the filter
/// in it, in the order they arrived.
pub fn write_measurements_csv(path: &Path, episode: &Episode, sensor: SensorKind) -> Result<(), ReportError> {
    let mut w = CsvFile::create(path.to_path_buf())?;
    let unlabelled = episode.records.iter().any(|r| r.detections.is_some());
    let (vector, frame_of, variance): (&[&str], _, [&str; 2]) = match sensor {
        SensorKind::Position => (&["z_x_m", "z_y_m", "z_z_m"], None, ["noise_variance_m2", "filter_variance_m2"]),
        SensorKind::Pixel => (&["u_px", "v_px"], Some("image"), ["noise_variance_px2", "filter_variance_px2"]),
        SensorKind::PixelDepth => {
            (&["u_px", "v_px", "depth_m"], Some("image"), ["noise_variance_m2", "filter_variance_m2"])
        }
    };
    let clocked = episode.records.iter().any(|r| r.measurement_log.iter().any(|m| m.clock.is_some()));
    let mut header = vec!["step", "observer", "observed"];
    header.extend(vector);
    header.extend(["z_frame", variance[0], variance[1], "predicted_availability"]);
    if unlabelled {
        header.extend(["source", "association_weight", "update"]);
    }
    if clocked {
        header.extend(["capture_time_s", "arrival_time_s"]);
    }
    w.record(header)?;
    let targets = episode.records.first().map_or(1, |r| r.targets.len().max(1));
    let name = |e| occtrack_core::model::entity_name(e, targets);
    let target_name = |j: Option<usize>, none: &str| {
        j.map_or_else(|| none.to_owned(), |j| name(occtrack_core::model::Entity::Target(j)))
    };
    for r in &episode.records {
        for m in &r.measurement_log {
            let observed = match m.detection {
                Some(d) => target_name(d.associated, "none"),
                None => name(m.pair.observed),
            };
            let mut row = vec![r.step.to_string(), m.pair.observer.to_string(), observed];
            row.extend(m.z.iter().take(vector.len()).map(|v| exact(*v)));
            row.extend([
                // A fixed camera measures the observed position in the world frame; a quadrotor
                // measures it relative to its own position (MODEL.md §3); a pixel camera, the
                // image point of either.
                match (frame_of, m.pair.observer) {
                    (Some(frame), _) => frame.to_owned(),
                    (None, occtrack_core::model::Observer::Camera(_)) => "world".to_owned(),
                    (None, occtrack_core::model::Observer::Quadrotor(_)) => "relative".to_owned(),
                },
                exact(m.noise_variance),
                exact(m.filter_variance),
                exact(m.predicted_availability),
            ]);
            if unlabelled {
                match m.detection {
                    Some(d) => row.extend([
                        target_name(d.source, "clutter"),
                        exact(d.weight),
                        (if d.targets_only { "targets" } else { "joint" }).to_owned(),
                    ]),
                    None => row.extend([name(m.pair.observed), exact(1.0), "joint".to_owned()]),
                }
            }
            if clocked {
                // Captured at the step's end and fused at once on the paper's clock.
                let end = r.time;
                let (captured, arrived) = m.clock.unwrap_or((end, end));
                row.extend([exact(captured), exact(arrived)]);
            }
            w.record(row)?;
        }
    }
    w.finish()?;
    Ok(())
}

/// Writes one row per step. With `timing = false` the `plan_time_ms` column is left empty,
/// so that the file is byte-for-byte reproducible from the seed (wall time is the only
/// quantity that is not).
pub fn write_steps_csv(path: &Path, episode: &Episode, timing: bool) -> Result<(), ReportError> {
    let mut w = CsvFile::create(path.to_path_buf())?;
    let n = episode.initial_quadrotors.len();
    // Several targets: each one's columns in place of the one target's position columns.
    let m = episode.records.first().map_or(0, |r| r.targets.len());
    let position_columns: Vec<String> = if m == 0 {
        ["target_x_m", "target_y_m", "estimate_x_m", "estimate_y_m"].iter().map(|s| s.to_string()).collect()
    } else {
        (0..m)
            .flat_map(|j| {
                ["x_m", "y_m", "est_x_m", "est_y_m", "error_m", "trace"]
                    .into_iter()
                    .map(move |c| format!("target{j}_{c}"))
            })
            .collect()
    };
    // Unlabelled detections: the tracks found lost at each step (MODEL.md §5.1), after
    // `target_lost`.
    let unlabelled = episode.records.first().is_some_and(|r| r.detections.is_some());
    // Robots that lag (MODEL.md §2.1): the velocities flown, where they are not the commands.
    let lagging = episode.records.iter().any(|r| r.flown != r.controls);
    let mut header: Vec<String> = ["step", "time_s"].iter().map(|s| s.to_string()).collect();
    header.extend(position_columns);
    header.extend(
        [
            "error_m",
            "target_trace",
            "target_nees",
            "target_bound_m2",
            "measurements",
            "target_measurements",
            "target_lost",
            "plan_status",
            "plan_iterations",
            "plan_cost",
            "plan_time_ms",
            "plan_pairs",
            "plan_searching",
            "plan_anchoring",
            "min_separation_m",
            "min_clearance_m",
            "collisions",
            "outside_workspace",
            "safety",
            "safety_correction_mps",
        ]
        .iter()
        .map(|s| s.to_string()),
    );
    if unlabelled {
        let at = header.iter().position(|c| c == "target_lost").map_or(header.len(), |p| p + 1);
        header.insert(at, "track_resets".into());
    }
    for i in 0..n {
        for what in ["true", "est"] {
            for a in ["x", "y", "z"] {
                header.push(format!("q{i}_{what}_{a}_m"));
            }
        }
        for a in ["x", "y", "z"] {
            header.push(format!("q{i}_u_{a}_mps"));
        }
        if lagging {
            for a in ["x", "y", "z"] {
                header.push(format!("q{i}_flown_{a}_mps"));
            }
        }
    }
    w.record(&header)?;
    for r in &episode.records {
        let mut row: Vec<String> = vec![r.step.to_string(), exact(r.time)];
        if m == 0 {
            row.extend([exact(r.target.x), exact(r.target.y), exact(r.estimate.x), exact(r.estimate.y)]);
        }
        for t in &r.targets {
            row.extend([
                exact(t.truth.x),
                exact(t.truth.y),
                exact(t.estimate.x),
                exact(t.estimate.y),
                exact(t.error),
                exact(t.trace),
            ]);
        }
        row.extend([
            exact(r.error),
            exact(r.target_trace),
            exact(r.nees),
            r.target_bound.map(exact).unwrap_or_default(),
            r.measurements.to_string(),
            r.target_measurements.to_string(),
            u8::from(r.lost).to_string(),
        ]);
        if let Some(d) = r.detections.filter(|_| unlabelled) {
            row.push(d.track_resets.to_string());
        }
        row.extend([
            r.plan_status.to_string(),
            r.plan_iterations.to_string(),
            if r.plan_cost.is_finite() { exact(r.plan_cost) } else { String::new() },
            if timing { format!("{:.4}", r.plan_time.as_secs_f64() * 1e3) } else { String::new() },
            r.plan_pairs.to_string(),
            u8::from(r.plan_searching).to_string(),
            u8::from(r.plan_anchoring).to_string(),
            if r.min_separation.is_finite() { exact(r.min_separation) } else { String::new() },
            if r.min_clearance.is_finite() { exact(r.min_clearance) } else { String::new() },
            r.collisions.to_string(),
            r.outside_workspace.to_string(),
            r.safety.to_string(),
            exact(r.safety_correction),
        ]);
        for i in 0..n {
            for p in [&r.quadrotors[i], &r.quadrotor_estimates[i], &r.controls[i]] {
                row.extend(p.iter().map(|v| exact(*v)));
            }
            if lagging {
                row.extend(r.flown[i].iter().map(|v| exact(*v)));
            }
        }
        w.record(&row)?;
    }
    w.finish()?;
    Ok(())
}

/// Writes `steps.csv`, `summary.json` and `run.png` into `dir` (which must exist). Returns
/// the warnings: a figure that cannot be drawn is skipped (see [`ReportError::Unplottable`]).
pub fn write_run(
    dir: &Path,
    summary: &RunSummary,
    episode: &Episode,
    scenario: &Scenario,
    timing: bool,
) -> Result<Vec<String>, ReportError> {
    write_steps_csv(&dir.join("steps.csv"), episode, timing)?;
    if episode.records.iter().any(|r| !r.measurement_log.is_empty()) {
        let path = dir.join("measurements.csv");
        write_measurements_csv(&path, episode, scenario.sensor.model)?;
    }
    let path = dir.join("summary.json");
    let json =
        serde_json::to_string_pretty(summary).map_err(|source| ReportError::Json { path: path.clone(), source })?;
    std::fs::write(&path, json + "\n").map_err(|e| ReportError::io(path, e))?;
    let title = figure_title(summary, scenario);
    skippable(crate::plot::plot_run(&dir.join("run.png"), episode, scenario, &title))
}

/// The title of a run's figures: planner, trajectory, team size, seed and duration.
fn figure_title(summary: &RunSummary, scenario: &Scenario) -> String {
    let n = scenario.team.count;
    format!(
        "{} on {}: {n} quadrotor{}, seed {}, {} s",
        summary.planner,
        summary.trajectory,
        if n == 1 { "" } else { "s" },
        scenario.simulation.seed,
        crate::plot::tick(scenario.simulation.steps as f64 * scenario.world.dt)
    )
}

/// A figure's outcome as the warnings of a run: one that cannot be drawn
/// ([`ReportError::Unplottable`]) is skipped with a warning, any other failure is an error.
fn skippable(drawn: Result<(), ReportError>) -> Result<Vec<String>, ReportError> {
    match drawn {
        Ok(()) => Ok(Vec::new()),
        Err(e @ ReportError::Unplottable { .. }) => Ok(vec![e.to_string()]),
        Err(e) => Err(e),
    }
}
