//! Outputs of the several-target study (`occtrack targets`, docs/MODEL.md §11.10):
//! `targets.csv` (one row per cell), `targets.md` (the tables per sensing and the paper's
//! margins), `targets.png` / `.svg` (GOSPA against the number of targets, a panel per sensing
//! and team size, a line per planner with 95 % intervals), `runs.csv` and `calibration.json`.

use std::fmt::Write as _;
use std::path::Path;

use occtrack_experiments::format::scientific;
use occtrack_experiments::{MeanCi, Sensing, StudyResults, TargetsRow, margin, targets_rows};
use occtrack_planning::PlannerKind;
use plotters::coord::Shift;
use plotters::prelude::*;

use crate::plot::{FONT, PALETTE, ensure_font, plot_err};
use crate::{CsvFile, FigureError, ReportError};

/// The samplers among the planners (the paper's "optimization against sampling" margin).
const SAMPLERS: [PlannerKind; 2] = [PlannerKind::Lattice, PlannerKind::Random];

/// Writes the study's outputs into `dir`; returns the warnings (a figure that cannot be
/// drawn).
pub fn write_targets(dir: &Path, results: &StudyResults, timing: bool) -> Result<Vec<String>, ReportError> {
    ensure_font();
    let rows = targets_rows(results);
    let path = dir.join("targets.csv");
    let mut w = CsvFile::create(path)?;
    w.record([
        "planner",
        "sensing",
        "targets",
        "quadrotors",
        "runs",
        "gospa_m_mean",
        "gospa_m_ci95",
        "mean_error_m_mean",
        "mean_error_m_ci95",
        "lost_targets",
        "target_runs",
        "collisions",
        "identity_swaps",
        "track_resets",
    ])?;
    for r in &rows {
        w.record([
            r.config.method.name().to_owned(),
            r.case.sensing.to_string(),
            r.case.targets.to_string(),
            r.config.quadrotors.to_string(),
            r.runs.to_string(),
            scientific(r.gospa.mean),
            scientific(r.gospa.ci),
            scientific(r.mean_error.mean),
            scientific(r.mean_error.ci),
            r.lost_targets.to_string(),
            r.target_runs.to_string(),
            r.collisions.to_string(),
            r.identity_swaps.to_string(),
            r.track_resets.to_string(),
        ])?;
    }
    w.finish()?;
    let cutoff = results.options.base.simulation.lost_error;
    crate::study::write_runs_csv_with(
        dir,
        results,
        timing,
        &["targets", "sensing", "gospa_m", "lost_targets", "identity_swaps", "track_resets"],
        |r| {
            let case = match r.config.variant {
                occtrack_experiments::Variant::Targets(c) => Some(c),
                _ => None,
            };
            let s = &r.summary;
            vec![
                case.map_or(String::new(), |c| c.targets.to_string()),
                case.map_or(String::new(), |c| c.sensing.to_string()),
                scientific(occtrack_experiments::targets::run_gospa(r, cutoff)),
                occtrack_experiments::targets::lost_targets(r).0.to_string(),
                s.identity_swaps.map_or(String::new(), |v| v.to_string()),
                s.detections.map_or(String::new(), |d| d.track_resets.to_string()),
            ]
        },
    )?;
    crate::study::write_calibrations(dir, results)?;
    let warnings: Vec<String> =
        crate::plot::figure_or_warning(dir, "targets", plot_targets(dir, &rows))?.into_iter().collect();
    let md = targets_markdown(results, &rows);
    std::fs::write(dir.join("targets.md"), md).map_err(|e| ReportError::io(dir.join("targets.md"), e))?;
    Ok(warnings)
}

/// The distinct values of `f` over `rows`, in first-seen order.
fn distinct<T: PartialEq + Copy>(rows: &[TargetsRow], f: impl Fn(&TargetsRow) -> T) -> Vec<T> {
    let mut v: Vec<T> = Vec::new();
    for r in rows {
        let x = f(r);
        if !v.contains(&x) {
            v.push(x);
        }
    }
    v
}

fn ratio(v: Option<f64>) -> String {
    v.filter(|x| x.is_finite()).map_or("–".to_owned(), |x| format!("{x:.2}"))
}

/// `targets.md`: per sensing a table of GOSPA and lost targets per planner, then the paper's
/// margins per cell, then collisions, identity swaps and track resets.
pub fn targets_markdown(results: &StudyResults, rows: &[TargetsRow]) -> String {
    let o = &results.options;
    let planners = distinct(rows, |r| r.config.method);
    let sensings = distinct(rows, |r| r.case.sensing);
    let cells = distinct(rows, |r| (r.case.targets, r.config.quadrotors));
    let mut s = String::new();
    let _ = writeln!(
        s,
        "# Several targets\n\nm targets on the figure eight (copies on a ring of 1 m, the rule of `run --targets`), n \
         quadrotors with the safety layer, horizon 2, {} seed{} of {} steps. Labelled: every measurement names its target; \
         clutterK: unlabelled detections, p_D = {}, K false detections per camera per step, the scenario's association \
         (`sensor.association`); position fixes, or pinhole cameras where the sensing starts with `pixel` (the image \
         point) or `pixel-depth` (and the depth), docs/MODEL.md §3.1. GOSPA: the mean over steps of the GOSPA distance between true and estimated target \
         positions (p = 2, c = {} m, α = 2), mean ± 95 % interval over seeds; lost: targets lost at some step \
         (error above c) of the targets flown (m × seeds). docs/MODEL.md §11.10.\n",
        o.runs,
        if o.runs == 1 { "" } else { "s" },
        o.steps,
        occtrack_experiments::targets::UNLABELLED_DETECTION_PROBABILITY,
        o.base.simulation.lost_error,
    );
    for &sensing in &sensings {
        let _ = writeln!(s, "## {sensing}\n");
        let _ = writeln!(
            s,
            "| m | n | {} |\n|---|---|{}",
            planners.iter().map(|p| format!("{p}: GOSPA [m] (lost)")).collect::<Vec<_>>().join(" | "),
            "---|".repeat(planners.len())
        );
        for &(m, n) in &cells {
            let cell: Vec<String> = planners
                .iter()
                .map(|&p| {
                    rows.iter()
                        .find(|r| {
                            r.case.sensing == sensing
                                && r.case.targets == m
                                && r.config.quadrotors == n
                                && r.config.method == p
                        })
                        .map_or("–".to_owned(), |r| {
                            format!("{} ({} of {})", r.gospa.pm(3), r.lost_targets, r.target_runs)
                        })
                })
                .collect();
            let _ = writeln!(s, "| {m} | {n} | {} |", cell.join(" | "));
        }
        s.push('\n');
    }
    let _ = writeln!(
        s,
        "## The paper's margins with several targets\n\nRatios of mean GOSPA in each cell (below 1: the first is \
         better). Occlusion: `hausman2016` ÷ `no-occlusion` (what occlusion reasoning buys); optimization: \
         `hausman2016` ÷ the better sampler (`lattice`, `random`); robust: `robust` ÷ the best other planner.\n"
    );
    let _ = writeln!(
        s,
        "| sensing | m | n | occlusion | optimization | robust ÷ best other | collisions (all planners) | identity swaps \
         (robust) | track resets (robust) |\n|---|---|---|---|---|---|---|---|---|"
    );
    for &sensing in &sensings {
        for &(m, n) in &cells {
            let Some(first) =
                rows.iter().find(|r| r.case.sensing == sensing && r.case.targets == m && r.config.quadrotors == n)
            else {
                continue;
            };
            let others: Vec<PlannerKind> = planners.iter().copied().filter(|&p| p != PlannerKind::Robust).collect();
            let same = |p: PlannerKind| occtrack_experiments::targets::row_of(rows, first, p);
            let collisions: usize = planners.iter().filter_map(|&p| same(p)).map(|r| r.collisions).sum();
            let _ = writeln!(
                s,
                "| {sensing} | {m} | {n} | {} | {} | {} | {collisions} | {} | {} |",
                ratio(margin(rows, first, PlannerKind::Hausman2016, &[PlannerKind::NoOcclusion])),
                ratio(margin(rows, first, PlannerKind::Hausman2016, &SAMPLERS)),
                ratio(margin(rows, first, PlannerKind::Robust, &others)),
                same(PlannerKind::Robust).map_or("–".to_owned(), |r| r.identity_swaps.to_string()),
                same(PlannerKind::Robust).map_or("–".to_owned(), |r| r.track_resets.to_string()),
            );
        }
    }
    let total_collisions: usize = rows.iter().map(|r| r.collisions).sum();
    let robust: Vec<&TargetsRow> = rows.iter().filter(|r| r.config.method == PlannerKind::Robust).collect();
    if !robust.is_empty() {
        let lost: usize = robust.iter().map(|r| r.lost_targets).sum();
        let flown: usize = robust.iter().map(|r| r.target_runs).sum();
        let _ = writeln!(
            s,
            "\n`robust` lost {lost} of {flown} targets over every cell; colliding pair-steps over every planner and cell: \
             {total_collisions}."
        );
    } else {
        let _ = writeln!(s, "\nColliding pair-steps over every planner and cell: {total_collisions}.");
    }
    s
}

fn plot_targets(dir: &Path, rows: &[TargetsRow]) -> Result<(), ReportError> {
    let sensings = distinct(rows, |r| r.case.sensing);
    let sizes = distinct(rows, |r| r.config.quadrotors);
    let size = ((380 * sizes.len().max(1)) as u32, (60 + 330 * sensings.len().max(1)) as u32);
    let png = dir.join("targets.png");
    {
        let root = crate::glyphs::Glyphs::new(BitMapBackend::new(&png, size)).into_drawing_area();
        draw_targets(&root, rows, &sensings, &sizes).map_err(|e| e.at(&png))?;
        root.present().map_err(|e| FigureError::Draw(e.to_string()).at(&png))?;
    }
    let svg = dir.join("targets.svg");
    let root = SVGBackend::new(&svg, size).into_drawing_area();
    draw_targets(&root, rows, &sensings, &sizes).map_err(|e| e.at(&svg))?;
    root.present().map_err(|e| FigureError::Draw(e.to_string()).at(&svg))
}

fn draw_targets<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    rows: &[TargetsRow],
    sensings: &[Sensing],
    sizes: &[usize],
) -> Result<(), FigureError>
where
    DB::ErrorType: 'static,
{
    if rows.is_empty() || sensings.is_empty() || sizes.is_empty() {
        return Err(FigureError::Unplottable("the study has no cell to draw".into()));
    }
    root.fill(&WHITE).map_err(plot_err)?;
    let title = "GOSPA against the number of targets (mean and 95 % interval over seeds)";
    let (top, body) = root.split_vertically(50);
    top.titled(title, (FONT, crate::plot::title_size(&top, title, 22))).map_err(plot_err)?;
    let planners = distinct(rows, |r| r.config.method);
    let mmax = rows.iter().map(|r| r.case.targets).max().unwrap_or(1) as f64;
    // Per sensing (a row of panels, so that the team sizes compare on one scale): the top of
    // every interval, or the mean where there is none (a single seed). Pixel cameras' GOSPA is
    // a hundredth of position fixes'.
    let ymax = |sensing: Sensing| {
        rows.iter()
            .filter(|r| r.case.sensing == sensing)
            .flat_map(|r| [r.gospa.mean, r.gospa.hi()])
            .filter(|v| v.is_finite())
            .fold(0.0f64, f64::max)
    };
    let panels = body.split_evenly((sensings.len(), sizes.len()));
    for (k, panel) in panels.iter().enumerate() {
        let (sensing, n) = (sensings[k / sizes.len()], sizes[k % sizes.len()]);
        let ymax = ymax(sensing);
        let x = crate::plot::axis("targets", 0.5, mmax + 0.5)?;
        let y = crate::plot::axis("GOSPA", 0.0, ymax * 1.1)?;
        let mut chart = ChartBuilder::on(panel)
            .caption(format!("{sensing}, {n} quadrotors"), (FONT, 16))
            .margin(8)
            .x_label_area_size(35)
            .y_label_area_size(50)
            .build_cartesian_2d(x, y)
            .map_err(plot_err)?;
        chart
            .configure_mesh()
            .x_desc("targets m")
            .y_desc("GOSPA [m]")
            .x_labels((mmax as usize).max(1) + 1)
            .x_label_formatter(&|v| if (v - v.round()).abs() < 1e-6 { format!("{v:.0}") } else { String::new() })
            .y_label_formatter(&|v| crate::plot::tick(*v))
            .label_style((FONT, 12))
            .draw()
            .map_err(plot_err)?;
        for (c, &p) in planners.iter().enumerate() {
            let points: Vec<(f64, MeanCi)> = rows
                .iter()
                .filter(|r| r.case.sensing == sensing && r.config.quadrotors == n && r.config.method == p)
                .map(|r| (r.case.targets as f64, r.gospa))
                .collect();
            crate::plot::draw_mean_ci(&mut chart, &points, PALETTE[c % PALETTE.len()], p.to_string())?;
        }
        if k == 0 {
            crate::plot::draw_legend(&mut chart, SeriesLabelPosition::UpperLeft, 12)?;
        }
    }
    Ok(())
}
