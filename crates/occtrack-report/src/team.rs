//! Outputs of a decentralized run (`occtrack run --decentralized`, docs/MODEL.md §15):
//! `team_steps.csv` (one row per step and agent), `summary.json` and `team.png` (each agent's
//! target error over time, with the true clearance).

use occtrack_experiments::format::shortest;
use std::path::Path;

use occtrack_team::{TeamEpisode, TeamSummary};
use plotters::prelude::*;
use serde::Serialize;

use crate::plot::{FONT, ensure_font, plot_err, quad_color, tick};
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
    /// Δt, seconds (for the time column and axis; `world.dt` is in `communication`'s
    /// scenario, not repeated in the JSON).
    #[serde(skip)]
    pub dt: f64,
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
        "time_s",
        "agent",
        "alive",
        "quadrotor_x_m",
        "quadrotor_y_m",
        "quadrotor_z_m",
        "target_x_m",
        "target_y_m",
        "estimate_x_m",
        "estimate_y_m",
        "error_m",
        "target_trace",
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
            let q = r.quadrotors.get(i).copied().unwrap_or_default();
            w.record([
                r.step.to_string(),
                shortest((r.step + 1) as f64 * summary.dt),
                i.to_string(),
                u8::from(rep.is_some()).to_string(),
                shortest(q.x),
                shortest(q.y),
                shortest(q.z),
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
    if let Err(e) = plot(&dir.join("team.png"), episode, summary).map_err(|e| e.at(&dir.join("team.png"))) {
        let _ = std::fs::remove_file(dir.join("team.png"));
        warnings.push(e.to_string());
    }
    Ok(warnings)
}

fn plot(path: &Path, ep: &TeamEpisode, summary: &TeamRunSummary<'_>) -> Result<(), FigureError> {
    ensure_font();
    let root = crate::glyphs::Glyphs::new(BitMapBackend::new(path, (1200, 720))).into_drawing_area();
    root.fill(&WHITE).map_err(plot_err)?;
    let c = summary.communication;
    let title = format!(
        "decentralized {} on {}: {} quadrotor agents, seed {}, drop {}, delay {} step{}",
        summary.planner,
        summary.trajectory,
        summary.quadrotors,
        summary.seed,
        tick(c.drop),
        c.delay_steps,
        if c.delay_steps == 1 { "" } else { "s" }
    );
    let root = root.titled(&title, (FONT, 22)).map_err(plot_err)?;
    // The legend has its own strip on the right, so it covers no data.
    let (plots, legend) = root.split_horizontally(1040);
    let (top, bottom) = plots.split_vertically(400);
    let n = ep.records.first().map_or(0, |r| r.reports.len());
    let dt = summary.dt;
    let time = |step: usize| (step + 1) as f64 * dt;
    let errors: Vec<Vec<(f64, f64)>> = (0..n)
        .map(|i| {
            ep.records
                .iter()
                .filter_map(|r| {
                    r.reports[i].map(|p| {
                        let e = ((p.estimate[0] - r.target[0]).powi(2) + (p.estimate[1] - r.target[1]).powi(2)).sqrt();
                        (time(r.step), e)
                    })
                })
                .collect()
        })
        .collect();
    let tmax = time(ep.records.len().max(2) - 1);
    let emax = errors.iter().flatten().map(|p| p.1).fold(0.05f64, f64::max);
    let mut chart = ChartBuilder::on(&top)
        .caption("each agent's target position error", (FONT, 20))
        .margin(12)
        .x_label_area_size(35)
        .y_label_area_size(60)
        .build_cartesian_2d(crate::plot::axis("time", 0.0, tmax)?, crate::plot::axis("error", 0.0, emax * 1.1)?)
        .map_err(plot_err)?;
    crate::plot::draw_axes(&mut chart, ("", "error [m]"), 14, true)?;
    for (i, e) in errors.into_iter().enumerate() {
        let col = quad_color(i);
        // One line per stretch of consecutive reports: an agent that was down leaves a gap.
        let mut pieces: Vec<Vec<(f64, f64)>> = Vec::new();
        for p in e {
            match pieces.last_mut() {
                Some(last) if last.last().is_some_and(|q| p.0 - q.0 <= 1.5 * dt) => last.push(p),
                _ => pieces.push(vec![p]),
            }
        }
        for piece in pieces {
            chart.draw_series(LineSeries::new(piece, col.stroke_width(1))).map_err(plot_err)?;
        }
    }
    // The legend strip: one line per agent (colours repeat after 8 agents: said once).
    let shown = n.min(16);
    for i in 0..shown {
        let y = 60 + 22 * i as i32;
        let col = quad_color(i);
        legend.draw(&PathElement::new(vec![(8, y), (36, y)], col.stroke_width(3))).map_err(plot_err)?;
        legend.draw(&Text::new(format!("agent {i}"), (44, y - 8), (FONT, 14))).map_err(plot_err)?;
    }
    if n > 8 {
        let y = 60 + 22 * shown as i32;
        let note = if n > shown { format!("… {n} agents; colours") } else { "colours repeat".to_owned() };
        legend.draw(&Text::new(note, (8, y), (FONT, 13))).map_err(plot_err)?;
        legend.draw(&Text::new("repeat every 8", (8, y + 16), (FONT, 13))).map_err(plot_err)?;
    }
    let clear: Vec<(f64, f64)> = ep
        .records
        .iter()
        .filter(|r| r.bodies.min_clearance.is_finite())
        .map(|r| (time(r.step), r.bodies.min_clearance))
        .collect();
    let cmax = clear.iter().map(|p| p.1).fold(0.1f64, f64::max);
    let mut chart = ChartBuilder::on(&bottom)
        .caption("smallest true clearance between two bodies", (FONT, 18))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(crate::plot::axis("time", 0.0, tmax)?, crate::plot::axis("clearance", 0.0, cmax * 1.1)?)
        .map_err(plot_err)?;
    crate::plot::draw_axes(&mut chart, ("time [s]", "clearance [m]"), 14, true)?;
    chart.draw_series(LineSeries::new(clear, BLACK.stroke_width(1))).map_err(plot_err)?;
    root.present().map_err(|e| FigureError::Draw(e.to_string()))
}
