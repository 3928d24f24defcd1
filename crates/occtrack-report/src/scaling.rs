//! Outputs of the team-size study (`occtrack scaling`, docs/MODEL.md §13.3): `scaling.csv`,
//! `scaling.md`, `scaling.png` / `.svg` (planner step time against team size on log–log axes,
//! with the fitted exponent), `runs.csv`.

use occtrack_experiments::format::scientific;
use std::fmt::Write as _;
use std::path::Path;

use occtrack_experiments::{Config, MeanCi, StudyResults, fit_power_law};
use occtrack_planning::PlannerKind;
use plotters::coord::Shift;
use plotters::prelude::*;

use crate::plot::{FONT, PALETTE, ensure_font, plot_err};
use crate::{CsvFile, FigureError, ReportError};

/// One row of the study: a planner at a team size, over its seeds.
#[derive(Debug, Clone, PartialEq)]
pub struct ScalingRow {
    /// The configuration.
    pub config: Config,
    /// Seeds run.
    pub runs: usize,
    /// Mean error over seeds.
    pub mean_error: MeanCi,
    /// Mean covariance trace over seeds.
    pub mean_trace: MeanCi,
    /// Median over seeds of each run's median step time, ms (None without timing).
    pub step_p50_ms: Option<f64>,
    /// Median over seeds of each run's 95th-percentile step time, ms.
    pub step_p95_ms: Option<f64>,
    /// Mean pairs considered per plan after screening.
    pub pairs: f64,
    /// Every (observer, observed) pair of the team.
    pub all_pairs: usize,
    /// Runs that lost the target.
    pub lost_runs: usize,
    /// Colliding pair-steps over all seeds.
    pub collisions: usize,
}

/// The rows of the `scaling` study of `results`, in its order.
pub fn scaling_rows(results: &StudyResults) -> Vec<ScalingRow> {
    let cams = results.options.base.cameras.len();
    results
        .studies
        .iter()
        .filter(|s| s.id == "scaling")
        .flat_map(|s| s.groups.iter())
        .map(|(_, c)| {
            let runs = results.runs_of(c);
            let st = results.stats(c);
            let times = |f: fn(&occtrack_sim::TimeStats) -> f64| {
                occtrack_experiments::stats::median(
                    &runs.iter().filter_map(|r| r.summary.plan_time_ms.as_ref().map(f)).collect::<Vec<f64>>(),
                )
            };
            let n = c.quadrotors;
            ScalingRow {
                config: *c,
                runs: runs.len(),
                mean_error: st.mean_error,
                mean_trace: st.mean_trace,
                step_p50_ms: times(|t| t.p50),
                step_p95_ms: times(|t| t.p95),
                pairs: runs.iter().map(|r| r.summary.mean_plan_pairs).sum::<f64>() / runs.len().max(1) as f64,
                all_pairs: cams * (n + 1) + n * n,
                lost_runs: st.lost_runs,
                collisions: st.total_collisions,
            }
        })
        .collect()
}

/// The fitted exponent p of step time ∝ n^p for `planner`, over the team sizes ≥ 3 (below,
/// fixed costs dominate).
pub fn fitted_exponent(rows: &[ScalingRow], planner: PlannerKind) -> Option<(f64, f64)> {
    let pts: Vec<(f64, f64)> = rows
        .iter()
        .filter(|r| r.config.method == planner && r.config.quadrotors >= 3)
        .filter_map(|r| r.step_p50_ms.map(|t| (r.config.quadrotors as f64, t)))
        .collect();
    fit_power_law(&pts)
}

/// Writes the study's outputs into `dir`; returns the warnings (a figure that cannot be
/// drawn, e.g. without timing).
pub fn write_scaling(dir: &Path, results: &StudyResults, timing: bool) -> Result<Vec<String>, ReportError> {
    ensure_font();
    let rows = scaling_rows(results);
    let path = dir.join("scaling.csv");
    let mut w = CsvFile::create(path.clone())?;
    w.record([
        "planner",
        "quadrotors",
        "runs",
        "mean_error_m_mean",
        "mean_error_m_ci95",
        "mean_target_trace_mean",
        "mean_target_trace_ci95",
        "step_p50_ms",
        "step_p95_ms",
        "pairs_considered",
        "all_pairs",
        "lost_runs",
        "collisions",
    ])?;
    for r in &rows {
        let t = |v: Option<f64>| if timing { v.map_or(String::new(), scientific) } else { String::new() };
        w.record([
            r.config.method.name().to_owned(),
            r.config.quadrotors.to_string(),
            r.runs.to_string(),
            scientific(r.mean_error.mean),
            scientific(r.mean_error.ci),
            scientific(r.mean_trace.mean),
            scientific(r.mean_trace.ci),
            t(r.step_p50_ms),
            t(r.step_p95_ms),
            scientific(r.pairs),
            r.all_pairs.to_string(),
            r.lost_runs.to_string(),
            r.collisions.to_string(),
        ])?;
    }
    w.finish()?;
    crate::study::write_runs_csv(dir, results, timing)?;
    let mut warnings = Vec::new();
    if timing {
        warnings.extend(crate::plot::figure_or_warning(dir, "scaling", plot_scaling(dir, &rows))?);
    } else {
        warnings.push("no step times with --no-timing: scaling.png and the fitted exponents are left out".into());
    }
    let md = scaling_markdown(results, &rows, timing);
    std::fs::write(dir.join("scaling.md"), md).map_err(|e| ReportError::io(dir.join("scaling.md"), e))?;
    Ok(warnings)
}

/// `scaling.md`: the table and the fitted exponents.
pub fn scaling_markdown(results: &StudyResults, rows: &[ScalingRow], timing: bool) -> String {
    let o = &results.options;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "# Team size\n\n`hausman2016` and `robust` with the safety layer, figure eight, horizon 2, {} seeds of {} steps; teams of 10 \
         or more start in layers (docs/MODEL.md §9). Step time: the median over seeds of each run's median (p50) and 95th \
         percentile (p95) planner step, closed loop, on this machine with the episodes in parallel. Pairs: those the planner \
         considered per plan after screening, of all (observer, observed) pairs.\n",
        o.runs, o.steps
    );
    let _ = writeln!(
        s,
        "| planner | n | mean error [m] | mean trace | step p50 [ms] | step p95 [ms] | pairs considered | lost runs | \
         collisions |\n|---|---|---|---|---|---|---|---|---|"
    );
    for r in rows {
        let t = |v: Option<f64>| if timing { v.map_or("n/a".to_owned(), |x| format!("{x:.3}")) } else { "-".into() };
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {} | {:.0} of {} | {} of {} | {} |",
            r.config.method,
            r.config.quadrotors,
            r.mean_error.pm(4),
            r.mean_trace.pm_with(|v| format!("{v:.3e}")),
            t(r.step_p50_ms),
            t(r.step_p95_ms),
            r.pairs,
            r.all_pairs,
            r.lost_runs,
            r.runs,
            r.collisions
        );
    }
    if timing {
        let _ = writeln!(s, "\nFitted step time ∝ n^p over n ≥ 3 (least squares on log–log axes, `scaling.png`):\n");
        for m in [PlannerKind::Hausman2016, PlannerKind::Robust] {
            match fitted_exponent(rows, m) {
                Some((p, c)) => {
                    let _ = writeln!(s, "- {m}: p = {p:.2} ({c:.3e} ms · n^{p:.2})");
                }
                None => {
                    let _ = writeln!(s, "- {m}: not available (fewer than two team sizes ≥ 3 with times)");
                }
            }
        }
    }
    s
}

fn plot_scaling(dir: &Path, rows: &[ScalingRow]) -> Result<(), ReportError> {
    let png = dir.join("scaling.png");
    {
        let root = crate::glyphs::Glyphs::new(BitMapBackend::new(&png, (900, 650))).into_drawing_area();
        draw_scaling(&root, rows).map_err(|e| e.at(&png))?;
        root.present().map_err(|e| FigureError::Draw(e.to_string()).at(&png))?;
    }
    let svg = dir.join("scaling.svg");
    let root = SVGBackend::new(&svg, (900, 650)).into_drawing_area();
    draw_scaling(&root, rows).map_err(|e| e.at(&svg))?;
    root.present().map_err(|e| FigureError::Draw(e.to_string()).at(&svg))
}

fn draw_scaling<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, rows: &[ScalingRow]) -> Result<(), FigureError>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE).map_err(plot_err)?;
    let pts: Vec<(f64, f64)> =
        rows.iter().filter_map(|r| r.step_p50_ms.map(|t| (r.config.quadrotors as f64, t))).collect();
    let (xmax, tmin, tmax) =
        pts.iter().fold((1.0f64, f64::INFINITY, 0.0f64), |a, p| (a.0.max(p.0), a.1.min(p.1), a.2.max(p.1)));
    let x = crate::plot::axis("team size", 0.8, xmax * 1.25)?;
    let y = crate::plot::axis("step time", tmin.max(1e-6) / 2.0, tmax * 2.0)?;
    let mut chart = ChartBuilder::on(root)
        .caption("planner step time (p50, closed loop) against team size", (FONT, 22))
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(70)
        .build_cartesian_2d(x.log_scale(), y.log_scale())
        .map_err(plot_err)?;
    chart
        .configure_mesh()
        .x_desc("quadrotors n")
        .y_desc("step time [ms]")
        .x_label_formatter(&|v| crate::plot::tick(*v))
        .y_label_formatter(&|v| crate::plot::tick(*v))
        .label_style((FONT, 15))
        .draw()
        .map_err(plot_err)?;
    for (k, m) in [PlannerKind::Hausman2016, PlannerKind::Robust].into_iter().enumerate() {
        let col = PALETTE[k % PALETTE.len()];
        let series: Vec<(f64, f64)> = rows
            .iter()
            .filter(|r| r.config.method == m)
            .filter_map(|r| r.step_p50_ms.map(|t| (r.config.quadrotors as f64, t)))
            .collect();
        let label = match fitted_exponent(rows, m) {
            Some((p, _)) => format!("{m} (fit over n ≥ 3: ~ n^{p:.2})"),
            None => m.to_string(),
        };
        chart
            .draw_series(LineSeries::new(series.clone(), col.stroke_width(2)))
            .map_err(plot_err)?
            .label(label)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], col.stroke_width(2)));
        chart.draw_series(series.iter().map(|&p| Circle::new(p, 4, col.filled()))).map_err(plot_err)?;
        if let Some((p, c)) = fitted_exponent(rows, m) {
            // Over the sizes it was fitted to: drawn from n = 3 for a study of large teams, the
            // line ran below the time axis, where the chart clamps its start.
            let fitted = series.iter().map(|q| q.0).filter(|&n| n >= 3.0);
            let (lo, hi) = fitted.fold((f64::INFINITY, 0.0f64), |a, n| (a.0.min(n), a.1.max(n)));
            let fit: Vec<(f64, f64)> =
                [lo, hi].iter().map(|&n| (n, c * n.powf(p))).filter(|(_, t)| t.is_finite()).collect();
            chart.draw_series(LineSeries::new(fit, col.mix(0.5).stroke_width(1))).map_err(plot_err)?;
        }
    }
    crate::plot::draw_legend(&mut chart, SeriesLabelPosition::UpperLeft, 15)?;
    Ok(())
}
