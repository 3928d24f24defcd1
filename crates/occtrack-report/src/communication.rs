//! Outputs of the communication study (`occtrack comm`, docs/MODEL.md §15.5):
//! `communication.csv` (one row per run), `communication.md` (one row per cell) and
//! `communication.png` / `.svg` (the decentralized / centralized error ratio against the drop
//! probability, one line per delay, one panel per team size).

use occtrack_experiments::format::shortest;
use std::fmt::Write as _;
use std::path::Path;

use occtrack_experiments::{CommCell, CommRow, CommRun, comm_rows};
use plotters::coord::Shift;
use plotters::prelude::*;

use crate::plot::{FONT, PALETTE, ensure_font, plot_err};
use crate::{CsvFile, FigureError, ReportError};

/// Writes the study's outputs into `dir`; returns warnings (a figure that could not be drawn).
///
/// # Errors
/// A file that cannot be written.
pub fn write_communication(
    dir: &Path,
    cells: &[CommCell],
    runs: &[CommRun],
    timing: bool,
) -> Result<Vec<String>, ReportError> {
    ensure_font();
    let path = dir.join("communication.csv");
    let mut w = CsvFile::create(path.clone())?;
    w.record([
        "quadrotors",
        "drop",
        "delay_steps",
        "seed",
        "central_mean_error_m",
        "team_mean_error_m",
        "central_mean_target_trace",
        "team_mean_target_trace",
        "central_mean_target_nees",
        "team_mean_target_nees",
        "central_lost_target",
        "team_lost_target",
        "central_collisions",
        "team_collisions",
        "team_min_clearance_m",
        "central_clearance_step_m",
        "team_clearance_step_m",
        "central_control_step_mps",
        "team_control_step_mps",
        "dropped",
        "delayed",
        "too_late",
        "team_plan_time_p50_ms",
    ])?;
    for r in runs {
        w.record([
            r.cell.quadrotors.to_string(),
            shortest(r.cell.drop),
            r.cell.delay.to_string(),
            r.seed.to_string(),
            shortest(r.central_error_m),
            shortest(r.team_error_m),
            shortest(r.central_trace),
            shortest(r.team_trace),
            shortest(r.central_nees),
            shortest(r.team_nees),
            r.central_lost.to_string(),
            r.team_lost.to_string(),
            r.central_collisions.to_string(),
            r.team_collisions.to_string(),
            r.team_min_clearance_m.map_or(String::new(), shortest),
            r.central_clearance_step_m.map_or(String::new(), shortest),
            r.team_clearance_step_m.map_or(String::new(), shortest),
            r.central_control_step_mps.map_or(String::new(), shortest),
            r.team_control_step_mps.map_or(String::new(), shortest),
            r.dropped.to_string(),
            r.delayed.to_string(),
            r.too_late.to_string(),
            if timing { r.team_plan_p50_ms.map_or(String::new(), shortest) } else { String::new() },
        ])?;
    }
    w.finish()?;
    let rows = comm_rows(cells, runs);
    let md = markdown(&rows, runs);
    std::fs::write(dir.join("communication.md"), md).map_err(|e| ReportError::io(dir.join("communication.md"), e))?;
    Ok(crate::plot::figure_or_warning(dir, "communication", plot(dir, &rows))?.into_iter().collect())
}

fn markdown(rows: &[CommRow], runs: &[CommRun]) -> String {
    let seeds = runs.iter().map(|r| r.seed).max().map_or(0, |s| s + 1);
    let mut s = String::from("# Communication study\n\n");
    let _ = writeln!(
        s,
        "Decentralized tracking (every quadrotor its own agent: replay-window EKF, best-response `robust` \
         planner, its own safety layer) against the centralized `robust` planner on the same seeds: figure eight, \
         {seeds} seeds per cell, {} runs of each. Mean ± 95 % interval over seeds; the ratio is per seed. Lost: runs \
         in which the target was lost (decentralized: by any agent) / centralized. Smoothness: how much the smallest \
         clearance changes per step, decentralized ÷ centralized (per seed; 1 is as smooth). Control change: how \
         much the executed controls change per step, decentralized ÷ centralized (per seed; 1 is as steady). \
         docs/MODEL.md §15.\n",
        runs.len()
    );
    s.push_str("| n | delay | drop | error ratio | decentralized error (m) | centralized error (m) | NEES | lost (dec. / cen.) | collisions (dec. / cen.) | smoothness | control change |\n");
    s.push_str("|---|---|---|---|---|---|---|---|---|---|---|\n");
    for r in rows {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {} | {} | {} / {} | {} / {} | {} | {} |",
            r.cell.quadrotors,
            r.cell.delay,
            r.cell.drop,
            r.error_ratio.pm(2),
            r.team_error.pm(4),
            r.central_error.pm(4),
            r.team_nees.pm(2),
            r.lost.0,
            r.lost.1,
            r.collisions.0,
            r.collisions.1,
            r.smoothness_ratio.pm(2),
            r.control_ratio.pm(2)
        );
    }
    s
}

fn plot(dir: &Path, rows: &[CommRow]) -> Result<(), ReportError> {
    let png = dir.join("communication.png");
    {
        let root = crate::glyphs::Glyphs::new(BitMapBackend::new(&png, (1200, 520))).into_drawing_area();
        draw(&root, rows).map_err(|e| e.at(&png))?;
        root.present().map_err(|e| FigureError::Draw(e.to_string()).at(&png))?;
    }
    let svg = dir.join("communication.svg");
    let root = SVGBackend::new(&svg, (1200, 520)).into_drawing_area();
    draw(&root, rows).map_err(|e| e.at(&svg))?;
    root.present().map_err(|e| FigureError::Draw(e.to_string()).at(&svg))
}

fn draw<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, rows: &[CommRow]) -> Result<(), FigureError>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE).map_err(plot_err)?;
    let mut sizes: Vec<usize> = rows.iter().map(|r| r.cell.quadrotors).collect();
    sizes.dedup();
    let panels = root.split_evenly((1, sizes.len().max(1)));
    let ymax = rows.iter().map(|r| r.error_ratio.hi()).filter(|v| v.is_finite()).fold(1.6f64, f64::max);
    let ymin = rows.iter().map(|r| r.error_ratio.lo()).filter(|v| v.is_finite()).fold(0.6f64, f64::min);
    let xmax = rows.iter().map(|r| r.cell.drop).fold(0.0f64, f64::max).max(0.1);
    for (panel, &n) in panels.iter().zip(&sizes) {
        let x = crate::plot::axis("drop probability", -0.02, xmax + 0.05)?;
        let y = crate::plot::axis("error ratio", ymin * 0.95, ymax * 1.05)?;
        let mut chart = ChartBuilder::on(panel)
            .caption(format!("{n} quadrotors: decentralized / centralized error"), (FONT, 20))
            .margin(12)
            .x_label_area_size(45)
            .y_label_area_size(60)
            .build_cartesian_2d(x, y)
            .map_err(plot_err)?;
        chart
            .configure_mesh()
            .x_desc("message drop probability")
            .y_desc("mean error ratio, decentralized / centralized")
            .x_label_formatter(&|v| crate::plot::tick(*v))
            .y_label_formatter(&|v| crate::plot::tick(*v))
            .label_style((FONT, 14))
            .draw()
            .map_err(plot_err)?;
        chart
            .draw_series(DashedLineSeries::new([(-0.02, 1.0), (xmax + 0.05, 1.0)], 8, 5, BLACK.stroke_width(2)))
            .map_err(plot_err)?
            .label("1: as accurate as centralized")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK.stroke_width(2)));
        let mut delays: Vec<usize> = rows.iter().filter(|r| r.cell.quadrotors == n).map(|r| r.cell.delay).collect();
        delays.sort_unstable();
        delays.dedup();
        for (k, d) in delays.iter().enumerate() {
            let col = PALETTE[k % PALETTE.len()];
            let pts: Vec<&CommRow> = rows.iter().filter(|r| r.cell.quadrotors == n && r.cell.delay == *d).collect();
            let points: Vec<(f64, occtrack_experiments::MeanCi)> =
                pts.iter().map(|r| (r.cell.drop, r.error_ratio)).collect();
            crate::plot::draw_mean_ci(
                &mut chart,
                &points,
                col,
                format!("delay {}", occtrack_experiments::format::count(*d, "step")),
            )?;
        }
        crate::plot::draw_legend(&mut chart, SeriesLabelPosition::UpperLeft, 13)?;
    }
    Ok(())
}
