//! The report of a sweep (`occtrack sweep`): `sweep.md`, and one figure per metric in
//! `figures/` (PNG and SVG): the cell means with their 95 % intervals against the first axis,
//! one line per planner and combination of the other axes.

use std::fmt::Write as _;
use std::path::Path;

use occtrack_experiments::{CellStats, Metric, SWEEP_METRICS, SweepSpec};
use plotters::coord::Shift;
use plotters::prelude::*;

use crate::plot::{FONT, PALETTE};
use crate::{FigureError, ReportError};

fn plot_err<E: std::fmt::Display>(e: E) -> FigureError {
    FigureError::Draw(e.to_string())
}

/// Writes `sweep.md` and `figures/{metric}.png|svg` into `dir`. Returns warnings for figures
/// that could not be drawn (a metric with no finite value); the other outputs are written.
///
/// # Errors
/// [`ReportError`] when a file cannot be written.
pub fn write_sweep(dir: &Path, spec: &SweepSpec, cells: &[CellStats]) -> Result<Vec<String>, ReportError> {
    crate::plot::ensure_font();
    let figures = dir.join("figures");
    std::fs::create_dir_all(&figures).map_err(|e| ReportError::io(figures.clone(), e))?;
    let mut warnings = Vec::new();
    let mut drawn = Vec::new();
    for (m, name) in SWEEP_METRICS.iter().map(|m| m.name()).enumerate() {
        if !cells.iter().any(|c| c.metrics[m].mean.is_finite()) {
            // Planner times are absent by request without timing; anything else is news.
            if spec.timing || name != Metric::PlanTimeP50.name() {
                warnings.push(format!("figure {name} skipped: no run has it"));
            }
            continue;
        }
        for ext in ["png", "svg"] {
            let path = figures.join(format!("{name}.{ext}"));
            let result = if ext == "png" {
                let root = crate::glyphs::Glyphs::new(BitMapBackend::new(&path, (900, 520))).into_drawing_area();
                draw(&root, spec, cells, m).and_then(|()| root.present().map_err(plot_err))
            } else {
                let root = SVGBackend::new(&path, (900, 520)).into_drawing_area();
                draw(&root, spec, cells, m).and_then(|()| root.present().map_err(plot_err))
            };
            result.map_err(|e| e.at(&path))?;
        }
        drawn.push(name);
    }
    let md = dir.join("sweep.md");
    std::fs::write(&md, markdown(spec, cells, &drawn)).map_err(|e| ReportError::io(md.clone(), e))?;
    Ok(warnings)
}

/// The lines of a figure: one per planner and combination of the axes after the first.
fn series<'a>(spec: &SweepSpec, cells: &'a [CellStats]) -> Vec<(String, Vec<&'a CellStats>)> {
    let mut out: Vec<(String, Vec<&CellStats>)> = Vec::new();
    for c in cells {
        let mut label = c.planner.to_string();
        for (a, v) in spec.axes.iter().zip(&c.values).skip(1) {
            label.push_str(&format!(", {}={v}", a.key));
        }
        match out.iter_mut().find(|(l, _)| *l == label) {
            Some((_, v)) => v.push(c),
            None => out.push((label, vec![c])),
        }
    }
    out
}

fn draw<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    spec: &SweepSpec,
    cells: &[CellStats],
    m: usize,
) -> Result<(), FigureError>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE).map_err(plot_err)?;
    // The first axis's values, as positions 0, 1, … (values may be text).
    let xs: Vec<String> = match spec.axes.first() {
        Some(a) => a.values.clone(),
        None => vec!["(one cell)".into()],
    };
    let xi = |c: &CellStats| c.values.first().and_then(|v| xs.iter().position(|x| x == v)).unwrap_or(0) as f64;
    let finite: Vec<f64> = cells
        .iter()
        .flat_map(|c| {
            let s = c.metrics[m];
            [s.mean, s.lo(), s.hi()]
        })
        .filter(|v| v.is_finite())
        .collect();
    let (lo, hi) = finite.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| (a.min(*v), b.max(*v)));
    let pad = ((hi - lo) * 0.08).max(1e-9 * hi.abs().max(1.0));
    let x = crate::plot::axis("axis", -0.3, xs.len() as f64 - 0.7)?;
    let y = crate::plot::axis(SWEEP_METRICS[m].name(), lo - pad, hi + pad)?;
    let xlabel = spec.axes.first().map_or("".to_owned(), |a| a.key.clone());
    let mut chart = ChartBuilder::on(root)
        .caption(
            format!(
                "{} (mean, 95 % interval over {})",
                SWEEP_METRICS[m].name(),
                occtrack_experiments::format::count(spec.runs, "seed")
            ),
            (FONT, 20),
        )
        .margin(12)
        .x_label_area_size(45)
        .y_label_area_size(70)
        .build_cartesian_2d(x, y)
        .map_err(plot_err)?;
    let labels = xs.clone();
    chart
        .configure_mesh()
        .x_desc(xlabel)
        .y_desc(SWEEP_METRICS[m].name())
        .x_labels(xs.len().max(2))
        .x_label_formatter(&|v| crate::plot::category_label(&labels, *v))
        .y_label_formatter(&|v| crate::plot::tick(*v))
        .label_style((FONT, 14))
        .draw()
        .map_err(plot_err)?;
    let lines = series(spec, cells);
    let width = 0.3 / lines.len().max(1) as f64;
    for (k, (label, pts)) in lines.iter().enumerate() {
        let col = PALETTE[k % PALETTE.len()];
        // A small offset per line, so that intervals at the same x do not hide each other.
        let dx = (k as f64 - (lines.len() as f64 - 1.0) / 2.0) * width;
        let points: Vec<(f64, occtrack_experiments::MeanCi)> = pts.iter().map(|c| (xi(c) + dx, c.metrics[m])).collect();
        crate::plot::draw_mean_ci(&mut chart, &points, col, label.clone())?;
    }
    crate::plot::draw_legend(&mut chart, SeriesLabelPosition::UpperRight, 13)?;
    Ok(())
}

fn markdown(spec: &SweepSpec, cells: &[CellStats], drawn: &[&str]) -> String {
    let mut s = String::from("# Sweep\n\n");
    let axes: Vec<String> = spec.axes.iter().map(|a| format!("`{}` ∈ {{{}}}", a.key, a.values.join(", "))).collect();
    let _ = writeln!(
        s,
        "{} cells: {}{}planners {{{}}}; {} seeds each (0 … {}), {} steps per episode. `sweep.csv` has one row per run, `cells.csv` every metric's mean and 95 % interval (Student's t).\n",
        cells.len(),
        axes.join(" × "),
        if axes.is_empty() { "" } else { " × " },
        spec.planners.iter().map(ToString::to_string).collect::<Vec<_>>().join(", "),
        spec.runs,
        spec.runs.saturating_sub(1),
        spec.base.simulation.steps
    );
    let shown =
        [Metric::MeanError, Metric::MeanTargetNees, Metric::LostTarget, Metric::Collisions, Metric::MinClearance];
    let idx: Vec<usize> =
        shown.iter().map(|n| SWEEP_METRICS.iter().position(|m| m == n).expect("a sweep metric")).collect();
    let mut head = String::from("| cell |");
    for a in &spec.axes {
        let _ = write!(head, " `{}` |", a.key);
    }
    head.push_str(" planner | runs |");
    for n in shown {
        let _ = write!(head, " {} |", n.name());
    }
    let _ = writeln!(s, "{head}");
    let _ = writeln!(s, "|{}", "---|".repeat(3 + spec.axes.len() + shown.len()));
    for c in cells {
        let mut row = format!("| {} |", c.index);
        for v in &c.values {
            let _ = write!(row, " {v} |");
        }
        let _ = write!(row, " {} | {} |", c.planner, c.runs);
        for &i in &idx {
            let _ = write!(row, " {} |", c.metrics[i].pm(3));
        }
        let _ = writeln!(s, "{row}");
    }
    s.push_str("\n`lost_target` is the share of runs that lost the target (MODEL.md §11.4), `collisions` the mean count of overlapping body pairs.\n\n");
    for name in drawn {
        let _ = writeln!(s, "![{name}](figures/{name}.png)\n");
    }
    s
}
