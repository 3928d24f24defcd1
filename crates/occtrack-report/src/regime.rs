//! The regime study's outputs (MODEL.md §17): `regime.csv` (one row per point), the section of
//! `report.md`, and `regime.png`/`.svg`: one panel per axis, the margin of `hausman2016` over the best
//! baseline at each point with its bootstrap interval, on a log scale, and the points where
//! `hausman2016` lost the target marked.

use std::fmt::Write as _;
use std::path::Path;

use occtrack_experiments::{REGIME_BASELINES, RegimeRow, RegimeVerdict};
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use crate::plot::{FONT, PALETTE, plot_err};
use crate::{CsvFile, FigureError, ReportError};

/// Writes `regime.csv` and the figure into `dir`; nothing without rows. Returns the warnings
/// (the figure skipped because its axis cannot be drawn).
pub fn write_regime(dir: &Path, rows: &[RegimeRow]) -> Result<Vec<String>, ReportError> {
    if rows.is_empty() {
        return Ok(Vec::new());
    }
    crate::plot::ensure_font();
    let path = dir.join("regime.csv");
    let mut w = CsvFile::create(path.clone())?;
    for r in rows {
        w.serialize(r)?;
    }
    w.finish()?;
    Ok(crate::plot::figure_or_warning(dir, "regime", plot(dir, rows))?.into_iter().collect())
}

fn plot(dir: &Path, rows: &[RegimeRow]) -> Result<(), ReportError> {
    let size = (1800, 900);
    let png = dir.join("regime.png");
    {
        let root = crate::glyphs::Glyphs::new(BitMapBackend::new(&png, size)).into_drawing_area();
        draw(&root, rows).map_err(|e| e.at(&png))?;
        root.present().map_err(|e| FigureError::Draw(e.to_string()).at(&png))?;
    }
    let svg = dir.join("regime.svg");
    let root = SVGBackend::new(&svg, size).into_drawing_area();
    draw(&root, rows).map_err(|e| e.at(&svg))?;
    root.present().map_err(|e| FigureError::Draw(e.to_string()).at(&svg))
}

/// The axes in the order of the rows.
fn axes(rows: &[RegimeRow]) -> Vec<&str> {
    let mut v: Vec<&str> = Vec::new();
    for r in rows {
        if !v.contains(&r.axis.as_str()) {
            v.push(&r.axis);
        }
    }
    v
}

fn draw<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, rows: &[RegimeRow]) -> Result<(), FigureError>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE).map_err(plot_err)?;
    let runs = rows.iter().map(|r| r.runs).min().unwrap_or(0);
    let root = root
        .titled(
            &format!(
                "Margin of hausman2016 over the best baseline (best baseline's mean error / hausman2016's; > 1: hausman2016 better), \
                 95 % bootstrap interval over {runs} seeds"
            ),
            (FONT, 22),
        )
        .map_err(plot_err)?;
    // One y range for every panel, so that margins compare across axes.
    let finite = |v: f64| v.is_finite() && v > 0.0;
    let vals: Vec<f64> = rows
        .iter()
        .flat_map(|r| [Some(r.margin), r.margin_lo, r.margin_hi])
        .flatten()
        .filter(|v| finite(*v))
        .chain([1.0])
        .collect();
    let lo = vals.iter().copied().fold(f64::INFINITY, f64::min) / 1.4;
    let hi = vals.iter().copied().fold(0.0, f64::max) * 1.4;
    let y = crate::plot::axis("margin", lo, hi)?;
    let names = axes(rows);
    let cells = root.split_evenly((2, 4));
    for (panel, name) in names.iter().enumerate() {
        let pts: Vec<&RegimeRow> = rows.iter().filter(|r| r.axis == *name).collect();
        let labels: Vec<String> = pts.iter().map(|r| r.label.clone()).collect();
        let n = pts.len();
        let mut chart = ChartBuilder::on(&cells[panel])
            .caption(*name, (FONT, 18))
            .margin(12)
            .x_label_area_size(35)
            .y_label_area_size(55)
            .build_cartesian_2d(-0.5..n as f64 - 0.5, y.clone().log_scale())
            .map_err(plot_err)?;
        chart
            .configure_mesh()
            .x_labels(n.max(2))
            .x_label_formatter(&|v| crate::plot::category_label(&labels, *v))
            .y_label_formatter(&|v| crate::plot::tick(*v))
            .label_style((FONT, 13))
            .light_line_style(WHITE)
            .draw()
            .map_err(plot_err)?;
        chart
            .draw_series(LineSeries::new([(-0.5, 1.0), (n as f64 - 0.5, 1.0)], BLACK.mix(0.5).stroke_width(1)))
            .map_err(plot_err)?;
        for (i, r) in pts.iter().enumerate() {
            let x = i as f64;
            let lost = r.hausman2016_lost > 0;
            let col = if lost { PALETTE[3] } else { PALETTE[0] };
            if let (Some(lo), Some(hi)) = (r.margin_lo, r.margin_hi) {
                chart
                    .draw_series([
                        PathElement::new(vec![(x, lo), (x, hi)], col.stroke_width(2)),
                        PathElement::new(vec![(x - 0.08, lo), (x + 0.08, lo)], col.stroke_width(2)),
                        PathElement::new(vec![(x - 0.08, hi), (x + 0.08, hi)], col.stroke_width(2)),
                    ])
                    .map_err(plot_err)?;
            }
            if !finite(r.margin) {
                continue;
            }
            if r.base {
                chart.draw_series([Circle::new((x, r.margin), 10, BLACK.stroke_width(2))]).map_err(plot_err)?;
            }
            if lost {
                chart.draw_series([TriangleMarker::new((x, r.margin), 7, col.filled())]).map_err(plot_err)?;
            } else {
                chart.draw_series([Circle::new((x, r.margin), 5, col.filled())]).map_err(plot_err)?;
            }
            // Who lost the target here: hausman2016 in red, the baselines (all four) in grey below.
            let mut notes = Vec::new();
            if lost {
                notes.push((format!("hausman2016 lost {}/{}", r.hausman2016_lost, r.runs), col));
            }
            if r.baselines_lost > 0 {
                let all = r.runs * REGIME_BASELINES.len();
                notes.push((format!("baselines {}/{all}", r.baselines_lost), RGBColor(90, 90, 90)));
            }
            // Right of the point, or left of the last one, so that the text stays in its panel.
            let last = i + 1 == n;
            for (k, (text, c)) in notes.into_iter().enumerate() {
                let style = (FONT, 13).into_font().color(&c);
                let (dx, style) = if last {
                    (-14, style.pos(Pos::new(HPos::Right, VPos::Top)))
                } else {
                    (14, style.pos(Pos::new(HPos::Left, VPos::Top)))
                };
                chart
                    .draw_series([EmptyElement::at((x, r.margin)) + Text::new(text, (dx, -6 + 15 * k as i32), style)])
                    .map_err(plot_err)?;
            }
        }
    }
    // The last panel: the key.
    if let Some(key) = cells.get(names.len()) {
        let lines = [
            "● hausman2016 never lost the target at this point".to_owned(),
            "▲ hausman2016 lost the target in some runs (count beside)".to_owned(),
            "grey: runs of the four baselines that lost the target".to_owned(),
            "○ ring: the paper's setting (every axis passes through it)".to_owned(),
            "— line: margin 1 (hausman2016 as good as the best baseline)".to_owned(),
            format!("baselines: {}", REGIME_BASELINES.map(|m| m.name()).join(", ")),
            "as published: no safety layer, raw trace".to_owned(),
            "one setting moved at a time".to_owned(),
        ];
        for (i, l) in lines.iter().enumerate() {
            key.draw(&Text::new(l.clone(), (20, 40 + 28 * i as i32), (FONT, 16).into_font())).map_err(plot_err)?;
        }
    }
    Ok(())
}

/// The distinct points (the paper's point lies on every axis): the first row of each.
fn distinct(rows: &[RegimeRow]) -> Vec<&RegimeRow> {
    let mut seen: Vec<(&str, occtrack_sim::TrajectoryName, usize)> = Vec::new();
    let mut out = Vec::new();
    for r in rows {
        let key = (r.variant.as_str(), r.trajectory, r.quadrotors);
        if !seen.contains(&key) {
            seen.push(key);
            out.push(r);
        }
    }
    out
}

/// The section of `report.md`: what was run, the verdict counts, and one row per point.
/// `base` is the study's scenario (its cameras are the base point's).
pub fn regime_markdown(rows: &[RegimeRow], base: &occtrack_core::Scenario) -> String {
    let mut s = String::new();
    if rows.is_empty() {
        return s;
    }
    let runs = rows.iter().map(|r| r.runs).min().unwrap_or(0);
    let points = distinct(rows);
    let count = |v| points.iter().filter(|r| r.verdict == v).count();
    let (holds, fails, open) =
        (count(RegimeVerdict::Holds), count(RegimeVerdict::Fails), count(RegimeVerdict::NotResolved));
    let _ = writeln!(s, "## Where the paper's margin holds (regime study)\n");
    let _ = writeln!(
        s,
        "The paper's setting as published (3 quadrotors, h = 2, figure eight, {}° × {}° cameras), with one \
         setting moved at a time along {} axes (docs/MODEL.md §17). At each point, `hausman2016` and the baselines \
         ({}) fly the same {runs} seeds; the margin is the best baseline's mean error over that of `hausman2016` \
         (> 1: `hausman2016` tracks better), with a paired bootstrap 95 % interval that re-chooses the best baseline in \
         every resample. The claim **holds** where the interval lies above 1 and **fails** where it lies below.\n\n\
         Over {} distinct points (the paper's own lies on every axis): holds at {holds}, fails at {fails}, not \
         resolved at {open}.{} This is an exploratory study: at 95 % per point, about {:.1} of the {} points \
         are expected to give a verdict by chance, and the sampling baselines' counts (calibrated by wall time \
         unless `--no-timing`) move the baselines' rows between runs. Figure: `regime.png` / `regime.svg`; \
         table: `regime.csv`.\n",
        base.sensor.fov_x_deg,
        base.sensor.fov_y_deg,
        axes(rows).len(),
        REGIME_BASELINES.map(|m| m.name()).join(", "),
        points.len(),
        if runs < occtrack_experiments::MIN_VERDICT_RUNS {
            format!(" With fewer than {} seeds no point is resolved.", occtrack_experiments::MIN_VERDICT_RUNS)
        } else {
            String::new()
        },
        0.05 * points.len() as f64,
        points.len(),
    );
    let _ = writeln!(
        s,
        "With one quadrotor nothing can occlude a measurement (the fixed camera's view ends above the ground, so \
         it never measures the target), so `no-occlusion` flies exactly as `hausman2016` there and the margin is at most \
         1.\n"
    );
    let lost: Vec<String> = points
        .iter()
        .filter(|r| r.hausman2016_lost > 0)
        .map(|r| format!("{} = {} ({} of {})", r.axis, r.label, r.hausman2016_lost, r.runs))
        .collect();
    if lost.is_empty() {
        let _ = writeln!(s, "`hausman2016` kept the target in every run at every point.\n");
    } else {
        let _ = writeln!(s, "`hausman2016` lost the target (MODEL.md §11.4) at: {}.\n", lost.join("; "));
    }
    let _ = writeln!(
        s,
        "| axis | value | hausman2016: mean error [m] | best baseline | its mean error [m] | margin [95 % interval] | \
         median margin | lost: hausman2016 / best / all baselines | verdict |\n|---|---|---|---|---|---|---|---|---|"
    );
    for r in rows {
        let _ = writeln!(
            s,
            "| {} | {}{} | {:.4} | {} | {:.4} | {:.2} {} | {:.2} | {}/{n} · {}/{n} · {}/{} | {} |",
            r.axis,
            r.label,
            if r.base { " (paper)" } else { "" },
            r.hausman2016_error_m,
            r.best,
            r.best_error_m,
            r.margin,
            match (r.margin_lo, r.margin_hi) {
                (Some(lo), Some(hi)) => format!("[{lo:.2}, {hi:.2}]"),
                _ => "[n/a]".to_owned(),
            },
            r.median_margin,
            r.hausman2016_lost,
            r.best_lost,
            r.baselines_lost,
            REGIME_BASELINES.len() * r.runs,
            r.verdict,
            n = r.runs
        );
    }
    s.push('\n');
    s
}
