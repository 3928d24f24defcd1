//! Outputs of a decentralized run (`occtrack run --decentralized`, docs/MODEL.md §15):
//! `team_steps.csv` (one row per step and agent), `summary.json` and `team.png` (each agent's
//! target error over time, with the true clearance).

use occtrack_experiments::format::shortest;
use std::path::Path;

use occtrack_team::{TeamEpisode, TeamSummary};
use plotters::prelude::*;
use serde::Serialize;

use crate::plot::{FONT, ensure_font, plot_err, quad_color};
use crate::{CsvFile, FigureError, ReportError};

/// `summary.json` of a decentralized run.
#[derive(Debug, Clone, Serialize)]
pub struct TeamRunSummary<'a> {
    /// Always "decentralized".
    pub mode: &'static str,
    /// The transport the agents used (`memory` or `zenoh`).
    pub transport: &'a str,
    /// The planner each agent runs.
    pub planner: &'a str,
    /// Trajectory name.
    pub trajectory: &'a str,
    /// Team size.
    pub quadrotors: usize,
    /// Steps.
    pub steps: usize,
    /// Seed.
    pub seed: u64,
    /// The communication settings.
    pub communication: &'a occtrack_core::settings::CommunicationSettings,
    /// The metrics, at the top level of the JSON as those of a centralized run's
    /// `summary.json` (the same names for the same metrics).
    #[serde(flatten)]
    pub metrics: &'a TeamSummary,
    /// Message latency p50 / p99 over the run, milliseconds (Zenoh only).
    pub latency_ms: Option<[f64; 2]>,
}

/// Writes `team_steps.csv`, `summary.json` and `team.png` into `dir`; returns warnings.
///
/// # Errors
/// A file that cannot be written.
pub fn write_team_run(
    dir: &Path,
    summary: &TeamRunSummary<'_>,
    episode: &TeamEpisode,
) -> Result<Vec<String>, ReportError> {
    let path = dir.join("team_steps.csv");
    let mut w = CsvFile::create(path.clone())?;
    w.record([
        "step",
        "agent",
        "alive",
        "target_x",
        "target_y",
        "estimate_x",
        "estimate_y",
        "error_m",
        "trace",
        "min_clearance_m",
        "collisions",
        "measurements",
    ])?;
    for r in &episode.records {
        for (i, rep) in r.reports.iter().enumerate() {
            let (ex, ey, err, tr) = match rep {
                Some(p) => {
                    let e = ((p.estimate[0] - r.target[0]).powi(2) + (p.estimate[1] - r.target[1]).powi(2)).sqrt();
                    (shortest(p.estimate[0]), shortest(p.estimate[1]), shortest(e), shortest(p.trace))
                }
                None => Default::default(),
            };
            w.record([
                r.step.to_string(),
                i.to_string(),
                rep.is_some().to_string(),
                shortest(r.target[0]),
                shortest(r.target[1]),
                ex,
                ey,
                err,
                tr,
                shortest(r.bodies.min_clearance),
                r.bodies.collisions.to_string(),
                r.measurements.to_string(),
            ])?;
        }
    }
    w.finish()?;
    let json = serde_json::to_string_pretty(summary)
        .map_err(|source| ReportError::Json { path: dir.join("summary.json"), source })?
        + "\n";
    std::fs::write(dir.join("summary.json"), json).map_err(|e| ReportError::io(dir.join("summary.json"), e))?;
    let mut warnings = Vec::new();
    if let Err(e) = plot(&dir.join("team.png"), episode).map_err(|e| e.at(&dir.join("team.png"))) {
        let _ = std::fs::remove_file(dir.join("team.png"));
        warnings.push(e.to_string());
    }
    Ok(warnings)
}

fn plot(path: &Path, ep: &TeamEpisode) -> Result<(), FigureError> {
    ensure_font();
    let root = crate::glyphs::Glyphs::new(BitMapBackend::new(path, (1200, 700))).into_drawing_area();
    root.fill(&WHITE).map_err(plot_err)?;
    let (top, bottom) = root.split_vertically(420);
    let n = ep.records.first().map_or(0, |r| r.reports.len());
    let errors: Vec<Vec<(f64, f64)>> = (0..n)
        .map(|i| {
            ep.records
                .iter()
                .filter_map(|r| {
                    r.reports[i].map(|p| {
                        let e = ((p.estimate[0] - r.target[0]).powi(2) + (p.estimate[1] - r.target[1]).powi(2)).sqrt();
                        (r.step as f64, e)
                    })
                })
                .collect()
        })
        .collect();
    let steps = ep.records.len().max(2) as f64;
    let emax = errors.iter().flatten().map(|p| p.1).fold(0.05f64, f64::max);
    let mut chart = ChartBuilder::on(&top)
        .caption("each agent's target error", (FONT, 20))
        .margin(12)
        .x_label_area_size(35)
        .y_label_area_size(60)
        .build_cartesian_2d(crate::plot::axis("step", 0.0, steps)?, crate::plot::axis("error", 0.0, emax * 1.1)?)
        .map_err(plot_err)?;
    chart.configure_mesh().y_desc("error [m]").label_style((FONT, 14)).draw().map_err(plot_err)?;
    for (i, e) in errors.into_iter().enumerate() {
        let col = quad_color(i);
        // One line per stretch of consecutive reports: an agent that was down leaves a gap.
        let mut pieces: Vec<Vec<(f64, f64)>> = Vec::new();
        for p in e {
            match pieces.last_mut() {
                Some(last) if last.last().is_some_and(|q| p.0 - q.0 <= 1.0) => last.push(p),
                _ => pieces.push(vec![p]),
            }
        }
        for (k, piece) in pieces.into_iter().enumerate() {
            let series = chart.draw_series(LineSeries::new(piece, col.stroke_width(1))).map_err(plot_err)?;
            if k == 0 {
                series
                    .label(format!("agent {i}"))
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], col.stroke_width(2)));
            }
        }
    }
    if n <= 12 {
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .label_font((FONT, 13))
            .draw()
            .map_err(plot_err)?;
    }
    let clear: Vec<(f64, f64)> = ep
        .records
        .iter()
        .filter(|r| r.bodies.min_clearance.is_finite())
        .map(|r| (r.step as f64, r.bodies.min_clearance))
        .collect();
    let cmax = clear.iter().map(|p| p.1).fold(0.1f64, f64::max);
    let mut chart = ChartBuilder::on(&bottom)
        .caption("smallest true clearance between two bodies", (FONT, 18))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(crate::plot::axis("step", 0.0, steps)?, crate::plot::axis("clearance", 0.0, cmax * 1.1)?)
        .map_err(plot_err)?;
    chart.configure_mesh().x_desc("step").y_desc("clearance [m]").label_style((FONT, 14)).draw().map_err(plot_err)?;
    chart.draw_series(LineSeries::new(clear, BLACK.stroke_width(1))).map_err(plot_err)?;
    root.present().map_err(|e| FigureError::Draw(e.to_string()))
}
