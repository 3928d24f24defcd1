//! Outputs of one episode (`occtrack run`): `steps.csv`, `summary.json` and `run.png`.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::Path;

use occtrack_core::Scenario;
use occtrack_sim::{Episode, TimeStats};
use serde::{Deserialize, Serialize};

use crate::ReportError;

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
    /// Mean target position error, metres.
    pub mean_error_m: f64,
    /// Maximum target position error, metres.
    pub max_error_m: f64,
    /// RMS target position error, metres.
    pub rmse_m: f64,
    /// Mean trace of the target covariance block.
    pub mean_target_trace: f64,
    /// Mean NEES of the target position (2 for a consistent filter).
    pub mean_target_nees: f64,
    /// Body overlaps summed over steps (pair-steps).
    pub collisions: usize,
    /// Smallest distance between quadrotor centres over the run, metres (null for one).
    pub min_separation_m: Option<f64>,
    /// Mean measurements received per step.
    pub mean_measurements: f64,
    /// Planner wall time per step, milliseconds.
    pub plan_time_ms: TimeStats,
    /// Number of steps per planner exit status.
    pub plan_status_counts: BTreeMap<String, usize>,
    /// Planner parameters worth recording (e.g. calibrated sample counts).
    pub planner_parameters: BTreeMap<String, f64>,
    /// Every setting used (team size, horizon, steps and seed as run).
    pub settings: Scenario,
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
        let s = &episode.summary;
        Self {
            planner: planner.to_owned(),
            trajectory: trajectory.to_owned(),
            quadrotors: episode.initial_quadrotors.len(),
            horizon: settings.planner.horizon,
            steps: episode.records.len(),
            seed: settings.simulation.seed,
            mean_error_m: s.mean_error_m,
            max_error_m: s.max_error_m,
            rmse_m: s.rmse_m,
            mean_target_trace: s.mean_target_trace,
            mean_target_nees: s.mean_target_nees,
            collisions: s.collisions,
            min_separation_m: s.min_separation_m,
            mean_measurements: s.mean_measurements,
            plan_time_ms: s.plan_time_ms,
            plan_status_counts: s.plan_status_counts.iter().cloned().collect(),
            planner_parameters: planner_parameters.into_iter().collect(),
            settings: settings.clone(),
        }
    }
}

/// Writes one row per step. With `timing = false` the `plan_time_ms` column is left empty,
/// so that the file is byte-for-byte reproducible from the seed (wall time is the only
/// quantity that is not).
pub fn write_steps_csv(out: impl Write, episode: &Episode, timing: bool) -> Result<(), ReportError> {
    let mut w = csv::Writer::from_writer(out);
    let n = episode.initial_quadrotors.len();
    let mut header: Vec<String> = [
        "step",
        "time_s",
        "target_x_m",
        "target_y_m",
        "estimate_x_m",
        "estimate_y_m",
        "error_m",
        "target_trace",
        "target_nees",
        "measurements",
        "plan_status",
        "plan_iterations",
        "plan_cost",
        "plan_time_ms",
        "min_separation_m",
        "collisions",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    for i in 0..n {
        for what in ["true", "est"] {
            for a in ["x", "y", "z"] {
                header.push(format!("q{i}_{what}_{a}_m"));
            }
        }
        for a in ["x", "y", "z"] {
            header.push(format!("q{i}_u_{a}_mps"));
        }
    }
    w.write_record(&header)?;
    for r in &episode.records {
        let mut row: Vec<String> = vec![
            r.step.to_string(),
            format!("{:.1}", r.time),
            r.target.x.to_string(),
            r.target.y.to_string(),
            r.estimate.x.to_string(),
            r.estimate.y.to_string(),
            r.error.to_string(),
            r.target_trace.to_string(),
            r.nees.to_string(),
            r.measurements.to_string(),
            r.plan_status.to_string(),
            r.plan_iterations.to_string(),
            if r.plan_cost.is_finite() { r.plan_cost.to_string() } else { String::new() },
            if timing { format!("{:.4}", r.plan_time.as_secs_f64() * 1e3) } else { String::new() },
            if r.min_separation.is_finite() { r.min_separation.to_string() } else { String::new() },
            r.collisions.to_string(),
        ];
        for i in 0..n {
            for p in [&r.quadrotors[i], &r.quadrotor_estimates[i], &r.controls[i]] {
                row.extend(p.iter().map(|v| v.to_string()));
            }
        }
        w.write_record(&row)?;
    }
    w.flush()?;
    Ok(())
}

/// Writes `steps.csv`, `summary.json` and `run.png` into `dir` (which must exist).
pub fn write_run(
    dir: &Path,
    summary: &RunSummary,
    episode: &Episode,
    scenario: &Scenario,
    timing: bool,
) -> Result<(), ReportError> {
    let file = std::fs::File::create(dir.join("steps.csv")).map_err(|e| ReportError::io(dir.join("steps.csv"), e))?;
    write_steps_csv(std::io::BufWriter::new(file), episode, timing)?;
    let json = serde_json::to_string_pretty(summary).expect("a summary always serialises");
    std::fs::write(dir.join("summary.json"), json + "\n").map_err(|e| ReportError::io(dir.join("summary.json"), e))?;
    crate::plot::plot_run(
        &dir.join("run.png"),
        episode,
        scenario,
        &format!("{} on {}", summary.planner, summary.trajectory),
    )
}
