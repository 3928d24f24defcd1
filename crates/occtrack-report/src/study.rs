//! Outputs of the studies: `occtrack paper` (Table I in Markdown and CSV, one CSV and one figure
//! (PNG and SVG) per figure of the paper, the tables beyond the paper, every run in `runs.csv`,
//! the calibrations, and `report.md`) and `occtrack stress` (`stress.md`, `stress.csv`, `runs.csv`,
//! the calibrations).

use occtrack_experiments::format::scientific;
use std::fmt::Write as _;
use std::path::Path;

use occtrack_experiments::{
    Claim, Config, MeanCi, Metric, PAPER_STEP_TIME_S, SafetyRow, StressCase, StudyDef, StudyResults, Table1Row,
    Variant, beyond_targets, claims, safety_rows, table1,
};
use occtrack_planning::PlannerKind;
use occtrack_sim::TrajectoryName;
use plotters::coord::Shift;
use plotters::prelude::*;

use crate::plot::{FONT, PALETTE, ensure_font, plot_err};
use crate::{CsvFile, FigureError, ReportError};

fn write(dir: &Path, name: &str, text: &str) -> Result<(), ReportError> {
    std::fs::write(dir.join(name), text).map_err(|e| ReportError::io(dir.join(name), e))
}

fn csv_writer(dir: &Path, name: &str) -> Result<CsvFile, ReportError> {
    CsvFile::create(dir.join(name))
}

/// Writes every output of the study into `dir` (which must exist). With `timing = false` the
/// planner-time columns are left empty so that the files depend only on the seeds.
/// Returns the warnings (figures skipped because an axis range cannot be drawn).
pub fn write_study(dir: &Path, results: &StudyResults, timing: bool) -> Result<Vec<String>, ReportError> {
    let mut warnings = Vec::new();
    ensure_font();
    let rows = table1(results);
    write_table1_csv(dir, &rows, timing)?;
    write(dir, "table1.md", &table1_markdown(&rows, timing))?;
    write_runs_csv(dir, results, timing)?;
    write_calibrations(dir, results)?;
    for study in results.studies.iter().filter(|s| s.id.starts_with("fig")) {
        write_study_csv(dir, study, results)?;
        warnings.extend(crate::plot::figure_or_warning(dir, &study.id, plot_study(dir, study, results))?);
    }
    for id in ["beyond", "ablation"] {
        let rows = safety_rows(results, id);
        if !rows.is_empty() {
            write_safety_csv(dir, &format!("{id}.csv"), &rows, timing)?;
        }
    }
    warnings.extend(crate::regime::write_regime(dir, &occtrack_experiments::regime_rows(results))?);
    write(dir, "report.md", &report_markdown(results, &rows, &claims(results), timing))?;
    Ok(warnings)
}

/// Writes the stress set's outputs into `dir` (which must exist): `stress.md`, `stress.csv`,
/// `runs.csv` and `calibration.json`.
/// Returns the warnings (none: the stress set draws no figure).
pub fn write_stress(dir: &Path, results: &StudyResults, timing: bool) -> Result<Vec<String>, ReportError> {
    let rows = safety_rows(results, "stress");
    write_safety_csv(dir, "stress.csv", &rows, timing)?;
    write_runs_csv(dir, results, timing)?;
    write_calibrations(dir, results)?;
    write(dir, "stress.md", &stress_markdown(results, &rows, timing))?;
    Ok(Vec::new())
}

pub(crate) fn write_calibrations(dir: &Path, results: &StudyResults) -> Result<(), ReportError> {
    #[derive(serde::Serialize)]
    struct Entry<'a> {
        variant: String,
        #[serde(flatten)]
        calibration: &'a occtrack_experiments::Calibration,
    }
    let entries: Vec<Entry> =
        results.calibrations.iter().map(|(v, c)| Entry { variant: v.to_string(), calibration: c }).collect();
    let text = serde_json::to_string_pretty(&entries)
        .map_err(|source| ReportError::Json { path: dir.join("calibration.json"), source })?;
    write(dir, "calibration.json", &(text + "\n"))
}

/// The case (or variant) of a row, for tables.
fn case_of(v: Variant) -> String {
    match v {
        Variant::Stress(c) => c.name().to_owned(),
        other => other.to_string(),
    }
}

/// A CSV of safety rows: one per configuration, with the safety, loss and error statistics.
pub fn write_safety_csv(dir: &Path, name: &str, rows: &[SafetyRow], timing: bool) -> Result<(), ReportError> {
    let mut w = csv_writer(dir, name)?;
    w.record([
        "planner",
        "case",
        "trajectory",
        "quadrotors",
        "horizon",
        "runs",
        "lost_runs",
        "lost_time_s",
        "collisions",
        "min_separation_m",
        "min_clearance_m",
        "safety_share",
        "workspace_violations",
        "mean_error_m_mean",
        "mean_error_m_ci95",
        "max_error_m_mean",
        "max_error_m_ci95",
        "drift_ratio",
        "converged_share",
        "clairvoyant_ratio",
        "rmse_bound_ratio",
        "plan_time_mean_ms",
    ])?;
    for r in rows {
        let (c, s) = (&r.config, &r.stats);
        w.record([
            c.method.name().to_owned(),
            case_of(c.variant),
            c.trajectory.name().to_owned(),
            c.quadrotors.to_string(),
            c.horizon.to_string(),
            s.runs.to_string(),
            s.lost_runs.to_string(),
            scientific(s.lost_time_s.mean),
            s.total_collisions.to_string(),
            scientific(s.min_separation_m),
            scientific(s.min_clearance_m),
            scientific(s.safety_share),
            s.workspace_violations.to_string(),
            scientific(s.mean_error.mean),
            scientific(s.mean_error.ci),
            scientific(s.max_error.mean),
            scientific(s.max_error.ci),
            scientific(s.drift_ratio.mean),
            scientific(s.converged_share),
            scientific(r.clairvoyant_ratio),
            scientific(s.bound_ratio.mean),
            if timing { scientific(s.plan_time_ms.mean) } else { String::new() },
        ])?;
    }
    w.finish()?;
    Ok(())
}

/// A Markdown table of safety rows.
pub fn safety_markdown(rows: &[SafetyRow], timing: bool) -> String {
    let mut s = String::from(
        "| configuration | runs | lost runs | lost [s] | collisions | min separation [m] | min clearance [m] | safety changed | avg error [m] | avg max error [m] | ÷ clairvoyant | RMSE ÷ bound | drift | converged |",
    );
    s += if timing { " step [ms] |\n" } else { "\n" };
    s += "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|";
    s += if timing { "---|\n" } else { "\n" };
    let pct = |v: f64| if v.is_finite() { format!("{:.0}%", 100.0 * v) } else { "–".into() };
    let opt = |v: f64| if v.is_finite() { format!("{v:.3}") } else { "–".into() };
    let ratio = |v: f64| if v.is_finite() { format!("{v:.2}") } else { "–".into() };
    for r in rows {
        let st = &r.stats;
        let _ = write!(
            s,
            "| {} | {} | {} | {:.1} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
            r.label,
            st.runs,
            st.lost_runs,
            st.lost_time_s.mean,
            st.total_collisions,
            opt(st.min_separation_m),
            opt(st.min_clearance_m),
            pct(st.safety_share),
            pm(&st.mean_error),
            pm(&st.max_error),
            ratio(r.clairvoyant_ratio),
            ratio(st.bound_ratio.mean),
            opt(st.drift_ratio.mean),
            pct(st.converged_share),
        );
        if timing {
            let _ = write!(s, " {:.3} |", st.plan_time_ms.mean);
        }
        s.push('\n');
    }
    s
}

const SAFETY_NOTES: &str = "\"lost runs\": runs in which the target counted as lost at some step (error above \
`simulation.lost_error` = 0.5 m, or no target measurement for `simulation.lost_unseen_s` = 1 s); \"lost\": mean \
time lost per run. \"collisions\": pair-steps with overlapping true bodies over all runs; \"min separation\": \
smallest true centre distance; \"min clearance\": smallest true distance between two bodies' overlap set \
(negative: overlap). \"safety changed\": share of steps at which the safety layer changed the planner's control. \
\"÷ clairvoyant\": mean error divided by the clairvoyant reference's (`robust` planned from the true positions \
and the target's true future) on the same setting and seeds. \"RMSE ÷ bound\": each run's root mean square error \
divided by its posterior Cramér–Rao bound (docs/MODEL.md §11.8), mean over runs. \"drift\": mean error over the \
last 10 s divided by over seconds 5–15 (mean over runs). \"converged\": share of optimizer steps that ended on a \
convergence test.\n";

/// `stress.md`: one table per stress case.
fn stress_markdown(results: &StudyResults, rows: &[SafetyRow], timing: bool) -> String {
    let o = &results.options;
    let mut s = String::new();
    let _ = writeln!(s, "# Stress set\n");
    let _ = writeln!(
        s,
        "{} seeds per configuration, {} steps per episode unless the case says otherwise; every planner with the \
         safety layer and the scenario's defaults otherwise. Mean ± 95% confidence half-width (Student t) over seeds.\n",
        o.runs, o.steps
    );
    if timing {
        let _ = writeln!(s, "Wall time: {:.1} s.\n", results.wall_time.as_secs_f64());
    }
    let lost: usize = rows.iter().filter(|r| r.config.method.name() == "robust").map(|r| r.stats.lost_runs).sum();
    let collisions: usize = rows.iter().map(|r| r.stats.total_collisions).sum();
    let _ = writeln!(
        s,
        "Over the whole set: {collisions} collisions in {} runs; `robust` lost the target in {lost} of {} runs.\n",
        rows.iter().map(|r| r.stats.runs).sum::<usize>(),
        rows.iter().filter(|r| r.config.method.name() == "robust").map(|r| r.stats.runs).sum::<usize>()
    );
    let verdicts = occtrack_experiments::row_verdicts(rows);
    let claim = occtrack_experiments::never_beaten_claim(&verdicts);
    let _ = writeln!(s, "**{}** — {}\n\n{}\n", claim.verdict, claim.statement, claim.evidence);
    for case in StressCase::ALL {
        let these: Vec<SafetyRow> =
            rows.iter().filter(|r| r.config.variant == Variant::Stress(case)).cloned().collect();
        if these.is_empty() {
            continue;
        }
        let _ = writeln!(s, "## {} — {}\n\n{}", case.name(), case.description(), safety_markdown(&these, timing));
    }
    s.push_str(SAFETY_NOTES);
    s
}

/// `table1.csv`: one row per (planner, trajectory).
pub fn write_table1_csv(dir: &Path, rows: &[Table1Row], timing: bool) -> Result<(), ReportError> {
    let mut w = csv_writer(dir, "table1.csv")?;
    w.record([
        "planner",
        "trajectory",
        "max_error_m_mean",
        "max_error_m_ci95",
        "mean_error_m_mean",
        "mean_error_m_ci95",
        "plan_time_mean_ms",
        "collisions",
        "min_separation_m",
        "lost_runs",
        "safety_share",
    ])?;
    for r in rows {
        w.record([
            r.method.name().to_owned(),
            r.trajectory.name().to_owned(),
            scientific(r.avg_max_error.mean),
            scientific(r.avg_max_error.ci),
            scientific(r.avg_error.mean),
            scientific(r.avg_error.ci),
            if timing { scientific(r.mean_plan_time_ms) } else { String::new() },
            r.collisions.to_string(),
            scientific(r.min_separation_m),
            r.lost_runs.to_string(),
            scientific(r.safety_share),
        ])?;
    }
    w.finish()?;
    Ok(())
}

fn short(t: TrajectoryName) -> &'static str {
    match t {
        TrajectoryName::FigureEight => "8",
        TrajectoryName::Spiral => "spiral",
        TrajectoryName::RandomWalk => "rw",
    }
}

/// A ratio as the paper prints it: two significant digits.
fn sig(v: f64) -> String {
    if !v.is_finite() {
        "–".into()
    } else if v >= 10.0 {
        format!("{v:.0}")
    } else {
        format!("{v:.2}")
    }
}

fn pm(m: &MeanCi) -> String {
    m.pm(4)
}

/// The paper's Table I layout in Markdown.
pub fn table1_markdown(rows: &[Table1Row], timing: bool) -> String {
    let methods = occtrack_experiments::study::TABLE1_METHODS;
    let mut s = String::new();
    s.push_str("| | ");
    s.push_str(&methods.iter().map(|m| m.name()).collect::<Vec<_>>().join(" | "));
    s.push_str(" |\n|---|");
    s.push_str(&"---|".repeat(methods.len()));
    s.push('\n');
    for t in TrajectoryName::ALL {
        let of = |m: PlannerKind| rows.iter().find(|r| r.method == m && r.trajectory == t).expect("row");
        let line = |label: String, f: &dyn Fn(&Table1Row) -> String| {
            format!("| {label} | {} |\n", methods.iter().map(|&m| f(of(m))).collect::<Vec<_>>().join(" | "))
        };
        s += &line(format!("avg. max tracking error ({}) [m]", short(t)), &|r| pm(&r.avg_max_error));
        s += &line(format!("avg. max tracking error rel. ({})", short(t)), &|r| {
            format!("{}x", sig(r.avg_max_error_rel))
        });
        s += &line(format!("avg. tracking error ({}) [m]", short(t)), &|r| pm(&r.avg_error));
        s += &line(format!("avg. tracking error rel. ({})", short(t)), &|r| format!("{}x", sig(r.avg_error_rel)));
        if timing {
            s += &line(format!("mean planner step ({}) [ms]", short(t)), &|r| format!("{:.3}", r.mean_plan_time_ms));
        }
        s += &line(format!("collisions / min separation [m] / lost runs ({})", short(t)), &|r| {
            format!("{} / {:.3} / {}", r.collisions, r.min_separation_m, r.lost_runs)
        });
    }
    s.push_str(
        "\nMean ± 95% confidence half-width (Student t) over seeds. \"rel.\": the worst method's value divided by \
         this method's (1x = worst), as in the paper. Collisions: pair-steps with overlapping true bodies over all \
         runs (as published, without the safety layer); min separation: the smallest true centre distance; lost \
         runs: runs in which the target counted as lost.\n",
    );
    s
}

pub(crate) fn write_runs_csv(dir: &Path, results: &StudyResults, timing: bool) -> Result<(), ReportError> {
    write_runs_csv_with(dir, results, timing, &[], |_| Vec::new())
}

/// `runs.csv` with a study's own columns after the common ones: `names` and, per run, their
/// `values` (as many).
pub(crate) fn write_runs_csv_with(
    dir: &Path,
    results: &StudyResults,
    timing: bool,
    names: &[&str],
    values: impl Fn(&occtrack_experiments::RunResult) -> Vec<String>,
) -> Result<(), ReportError> {
    let mut w = csv_writer(dir, "runs.csv")?;
    let common = [
        "planner",
        "variant",
        "trajectory",
        "quadrotors",
        "horizon",
        "seed",
        Metric::MeanError.name(),
        Metric::MaxError.name(),
        Metric::Rmse.name(),
        "rmse_bound_m",
        Metric::MeanTargetTrace.name(),
        Metric::MeanTargetNees.name(),
        Metric::Collisions.name(),
        Metric::MinSeparation.name(),
        Metric::MinClearance.name(),
        Metric::LostTarget.name(),
        Metric::LostTime.name(),
        "longest_lost_s",
        Metric::DriftRatio.name(),
        Metric::WorkspaceViolations.name(),
        Metric::SafetyInterventions.name(),
        "converged_steps",
        "search_steps",
        "anchor_steps",
        "steps",
        "mean_measurements",
        Metric::PlanTimeMean.name(),
        "plan_time_p95_ms",
        "samples",
    ];
    w.record(common.iter().chain(names))?;
    for runs in results.runs.values() {
        for r in runs {
            let s = &r.summary;
            // A metric in the study tables' format, empty where the run does not have it.
            let m = |x: Metric| x.of(s, timing).map_or(String::new(), scientific);
            let samples =
                r.parameters.iter().find(|(k, _)| k == "samples").map_or(String::new(), |(_, v)| v.to_string());
            let row = [
                r.config.method.name().to_owned(),
                r.config.variant.to_string(),
                r.config.trajectory.name().to_owned(),
                r.config.quadrotors.to_string(),
                r.config.horizon.to_string(),
                r.seed.to_string(),
                m(Metric::MeanError),
                m(Metric::MaxError),
                m(Metric::Rmse),
                s.rmse_bound_m.map_or(String::new(), scientific),
                m(Metric::MeanTargetTrace),
                m(Metric::MeanTargetNees),
                s.collisions.to_string(),
                m(Metric::MinSeparation),
                m(Metric::MinClearance),
                u8::from(s.lost_target).to_string(),
                m(Metric::LostTime),
                scientific(s.longest_lost_s),
                m(Metric::DriftRatio),
                s.workspace_violations.to_string(),
                s.safety_interventions.to_string(),
                s.plan_status_counts.get("converged").copied().unwrap_or(0).to_string(),
                s.search_steps.to_string(),
                s.anchor_steps.to_string(),
                r.errors.len().to_string(),
                scientific(s.mean_measurements),
                m(Metric::PlanTimeMean),
                s.plan_time_ms.filter(|_| timing).map_or(String::new(), |t| scientific(t.p95)),
                samples,
            ];
            w.record(row.into_iter().chain(values(r)))?;
        }
    }
    w.finish()?;
    Ok(())
}

/// `<study>.csv`: per-step mean and 95% CI over seeds of error and trace, per group.
fn write_study_csv(dir: &Path, study: &StudyDef, results: &StudyResults) -> Result<(), ReportError> {
    let mut w = csv_writer(dir, &format!("{}.csv", study.id))?;
    w.record([
        "label",
        "planner",
        "trajectory",
        "quadrotors",
        "horizon",
        "step",
        "time_s",
        "error_m_mean",
        "error_m_ci95",
        "target_trace_mean",
        "target_trace_ci95",
        "runs",
    ])?;
    let dt = results.options.base.world.dt;
    for (label, c) in &study.groups {
        for (k, (e, t)) in results.per_step(c).iter().enumerate() {
            w.record([
                label.clone(),
                c.method.name().to_owned(),
                c.trajectory.name().to_owned(),
                c.quadrotors.to_string(),
                c.horizon.to_string(),
                k.to_string(),
                format!("{:.1}", (k + 1) as f64 * dt),
                scientific(e.mean),
                scientific(e.ci),
                scientific(t.mean),
                scientific(t.ci),
                e.n.to_string(),
            ])?;
        }
    }
    w.finish()?;
    Ok(())
}

/// Draws a study: for each trajectory in it, tracking error (top) and covariance trace
/// (bottom) over time, one line per group with its 95% band.
fn draw_study<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    study: &StudyDef,
    results: &StudyResults,
) -> Result<(), FigureError>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE).map_err(plot_err)?;
    let root = root.titled(&study.title, (FONT, crate::plot::title_size(root, &study.title, 24))).map_err(plot_err)?;
    let mut trajectories: Vec<TrajectoryName> = study.groups.iter().map(|g| g.1.trajectory).collect();
    trajectories.dedup();
    let cols = trajectories.len();
    let cells = root.split_evenly((2, cols));
    // The trace is that of the planner's block of the target's covariance (§6).
    let trace = match results.options.base.planner.target_block {
        occtrack_core::settings::TargetBlock::Full => "target covariance trace [m² + m²/s²]",
        occtrack_core::settings::TargetBlock::Position => "target position covariance trace [m²]",
    };
    let dt = results.options.base.world.dt;
    for (ci, t) in trajectories.iter().enumerate() {
        let groups: Vec<&(String, Config)> = study.groups.iter().filter(|g| g.1.trajectory == *t).collect();
        let series: Vec<Vec<(MeanCi, MeanCi)>> = groups.iter().map(|g| results.per_step(&g.1)).collect();
        let tmax = series.iter().map(|s| s.len()).max().unwrap_or(1) as f64 * dt;
        for (row, what) in ["tracking error [m]", trace].iter().enumerate() {
            let pick = |p: &(MeanCi, MeanCi)| if row == 0 { p.0 } else { p.1 };
            let ymax = series
                .iter()
                .flat_map(|s| s.iter().map(|p| pick(p).mean + if pick(p).ci.is_finite() { pick(p).ci } else { 0.0 }))
                .fold(1e-9, f64::max)
                // Room above the bands for the legend in the upper right (it covers no data).
                * 1.3;
            let mut chart = ChartBuilder::on(&cells[row * cols + ci])
                .caption(format!("{t}: {what}"), (FONT, 18))
                .margin(10)
                .x_label_area_size(35)
                .y_label_area_size(70)
                .build_cartesian_2d(crate::plot::axis("time", 0.0, tmax)?, crate::plot::axis(what, 0.0, ymax)?)
                .map_err(plot_err)?;
            chart
                .configure_mesh()
                .x_desc("time [s]")
                .x_label_formatter(&|v| crate::plot::tick(*v))
                .y_label_formatter(&|v| crate::plot::tick(*v))
                .label_style((FONT, 13))
                .light_line_style(WHITE)
                .draw()
                .map_err(plot_err)?;
            for (gi, (g, s)) in groups.iter().zip(&series).enumerate() {
                let col = PALETTE[gi % PALETTE.len()];
                let time = |k: usize| (k + 1) as f64 * dt;
                if s.iter().all(|p| pick(p).ci.is_finite()) {
                    let mut band: Vec<(f64, f64)> =
                        s.iter().enumerate().map(|(k, p)| (time(k), pick(p).hi())).collect();
                    band.extend(s.iter().enumerate().rev().map(|(k, p)| (time(k), pick(p).lo().max(0.0))));
                    chart.draw_series(std::iter::once(Polygon::new(band, col.mix(0.18).filled()))).map_err(plot_err)?;
                }
                let label = g.0.split(", ").next().unwrap_or(&g.0).to_owned();
                chart
                    .draw_series(LineSeries::new(
                        s.iter().enumerate().map(|(k, p)| (time(k), pick(p).mean)),
                        col.stroke_width(2),
                    ))
                    .map_err(plot_err)?
                    .label(label)
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], col.stroke_width(2)));
            }
            crate::plot::draw_legend(&mut chart, SeriesLabelPosition::UpperRight, 13)?;
        }
    }
    Ok(())
}

fn plot_study(dir: &Path, study: &StudyDef, results: &StudyResults) -> Result<(), ReportError> {
    let mut cols = study.groups.iter().map(|g| g.1.trajectory).collect::<Vec<_>>();
    cols.dedup();
    let size = (560 * cols.len() as u32 + 80, 900);
    let png = dir.join(format!("{}.png", study.id));
    {
        let root = crate::glyphs::Glyphs::new(BitMapBackend::new(&png, size)).into_drawing_area();
        draw_study(&root, study, results).map_err(|e| e.at(&png))?;
        root.present().map_err(|e| FigureError::Draw(e.to_string()).at(&png))?;
    }
    let svg = dir.join(format!("{}.svg", study.id));
    let root = SVGBackend::new(&svg, size).into_drawing_area();
    draw_study(&root, study, results).map_err(|e| e.at(&svg))?;
    root.present().map_err(|e| FigureError::Draw(e.to_string()).at(&svg))
}

/// `report.md`: the setup, the numbers of every study, the step time beside the paper's, and
/// which claims hold.
pub fn report_markdown(results: &StudyResults, rows: &[Table1Row], claims: &[Claim], timing: bool) -> String {
    let o = &results.options;
    let mut s = String::new();
    let _ = writeln!(s, "# Reproduction of Hausman et al., IROS 2016 — study report\n");
    let _ = writeln!(
        s,
        "{} seeds per configuration, {} steps (Δt = {} s) per episode; every other setting is the scenario's \
         (the defaults of docs/MODEL.md unless a `--config` file changed them; see `calibration.json` and `runs.csv`). \
         Mean ± 95% confidence half-width (Student t, n − 1 dof) over seeds.\n\n\
         Part 1 reproduces the paper as published: no safety layer and the raw trace α·tr in the cost \
         (`Scenario::as_published`), and asks where its margin over the baselines holds (the regime study). Part 2 goes beyond it: every planner with the safety layer and the scale-free \
         cost, the `robust` planner, and its ablation.\n",
        o.runs, o.steps, o.base.world.dt
    );
    let _ = writeln!(s, "# Part 1: the paper as published\n");
    if timing {
        let _ = writeln!(s, "Wall time of the whole study: {:.1} s.\n", results.wall_time.as_secs_f64());
    }
    let _ = writeln!(s, "## Claims of the paper\n");
    let _ = writeln!(s, "| source | claim | verdict | evidence |\n|---|---|---|---|");
    for c in claims {
        let _ = writeln!(s, "| {} | {} | **{}** | {} |", c.source, c.statement, c.verdict, c.evidence);
    }
    let ours3 = results.stats(&Config::paper(PlannerKind::Hausman2016, TrajectoryName::FigureEight));
    let _ = writeln!(s, "\n## Optimizer step time (3 quadrotors, h = 2)\n");
    if timing {
        let ms = ours3.plan_time_ms.mean;
        let _ = writeln!(
            s,
            "Mean planner step: {} ms (figure eight, mean over seeds of each run's mean); the paper reports \
             {:.0} ± 2 ms (FORCES QP solver, 2016 hardware): {:.0}× faster here. The study ran its episodes in \
             parallel on {}, so these times include contention for the cores.\n",
            ours3.plan_time_ms.pm(3),
            PAPER_STEP_TIME_S * 1e3,
            PAPER_STEP_TIME_S * 1e3 / ms,
            occtrack_experiments::format::count(if o.jobs == 0 { rayon_threads() } else { o.jobs }, "thread")
        );
    } else {
        let _ = writeln!(s, "Not measured (`--no-timing`).\n");
    }
    let _ = writeln!(s, "## Table I\n\n{}", table1_markdown(rows, timing));
    let methods = occtrack_experiments::study::TABLE1_METHODS;
    let _ = writeln!(
        s,
        "Runs with max error > {LOST_M} m (the target was lost for a while):\n\n| | {} |\n|---|{}",
        methods.map(|m| m.name()).join(" | "),
        "---|".repeat(methods.len())
    );
    for t in TrajectoryName::ALL {
        let cells: Vec<String> = methods
            .iter()
            .map(|&m| {
                let runs = results.runs_of(&Config::paper(m, t));
                format!("{} of {}", runs.iter().filter(|r| r.summary.max_error_m > LOST_M).count(), runs.len())
            })
            .collect();
        let _ = writeln!(s, "| {t} | {} |", cells.join(" | "));
    }
    s.push('\n');
    let b = &o.base.baselines;
    if results.calibrations.is_empty() && b.random_samples > 0 && b.lattice_samples > 0 {
        let _ = writeln!(
            s,
            "Sampling baselines: {} samples (random), {} samples (lattice) per step, as the scenario sets them \
             (not calibrated).\n",
            b.random_samples, b.lattice_samples
        );
    }
    for (variant, cal) in &results.calibrations {
        if !matches!(variant, Variant::Published | Variant::Default) {
            continue;
        }
        let _ = writeln!(
            s,
            "Sampling baselines ({variant}): {} samples (random), {} samples (lattice) per step, calibrated by {} against \
             `{}` for {} quadrotor{}, h = {}{}.\n",
            cal.random_samples,
            cal.lattice_samples,
            match cal.mode {
                occtrack_experiments::CalibrationMode::WallTime => "wall time",
                occtrack_experiments::CalibrationMode::Work => "counted work (reproducible mode)",
            },
            cal.reference,
            cal.quadrotors,
            if cal.quadrotors == 1 { "" } else { "s" },
            cal.horizon,
            match (cal.optimizer_step_ms, cal.value_evaluation_ms) {
                (Some(a), Some(b)) => format!(" (optimizer step {a:.3} ms, one cost evaluation {b:.4} ms)"),
                _ => format!(" ({:.1} cost evaluations per optimizer step)", cal.optimizer_evaluations_per_step),
            }
        );
    }
    for study in results.studies.iter().filter(|s| s.id.starts_with("fig")) {
        let _ = writeln!(s, "## {}\n", study.title);
        let _ = writeln!(
            s,
            "Figure: `{id}.png` / `{id}.svg`; per-step data: `{id}.csv`.\n\n| group | mean error [m] | max error [m] | mean trace | collisions | runs with max error > {LOST_M} m{th} |\n|---|---|---|---|---|---|{ts}",
            id = study.id,
            th = if timing { " | step [ms]" } else { "" },
            ts = if timing { "---|" } else { "" }
        );
        for (label, c) in &study.groups {
            let st = results.stats(c);
            let runs = results.runs_of(c);
            let lost = runs.iter().filter(|r| r.summary.max_error_m > LOST_M).count();
            let _ = write!(
                s,
                "| {label} | {} | {} | {} | {:.1} | {lost} of {} |",
                pm(&st.mean_error),
                pm(&st.max_error),
                st.mean_trace.pm_with(|v| format!("{v:.3e}")),
                st.collisions.mean,
                runs.len()
            );
            if timing {
                let _ = write!(s, " {:.3} |", st.plan_time_ms.mean);
            }
            s.push('\n');
        }
        s.push('\n');
    }
    let _ = writeln!(
        s,
        "## Notes\n\n\
         * The measurement noise R(d) = σ₀²(1 + k²d⁴) with k = 5 m⁻² (MODEL.md §3) gives σ ≈ 0.1 m at 1 m and ≈ 0.9 m at \
         3 m, so errors of centimetres, not the paper's millimetres, are what this model allows.\n\
         * \"runs with max error > {LOST_M} m\" counts episodes in which the target was lost for a while: the \
         planner's horizon (0.2 s at h = 2) cannot see the risk of flying low, where the noise is small but the \
         footprint too.\n\
         * Collisions count pair-steps with overlapping bodies (polygons intersecting, altitude difference below \
         `quadrotor.body_height`); the paper's collision weight β = 100 is small next to α·trace at these noise levels.\n"
    );
    s.push_str(&crate::regime::regime_markdown(&occtrack_experiments::regime_rows(results), &o.base));
    let beyond = safety_rows(results, "beyond");
    if !beyond.is_empty() {
        let _ = writeln!(s, "# Part 2: beyond the paper\n");
        let _ = writeln!(s, "## Targets\n\n| source | target | verdict | evidence |\n|---|---|---|---|");
        for c in beyond_targets(results) {
            let _ = writeln!(s, "| {} | {} | **{}** | {} |", c.source, c.statement, c.verdict, c.evidence);
        }
        let _ = writeln!(
            s,
            "\n## Every planner with the safety layer (`beyond.csv`)\n\n{}",
            safety_markdown(&beyond, timing)
        );
        let ablation = safety_rows(results, "ablation");
        if !ablation.is_empty() {
            let _ = writeln!(
                s,
                "## Ablation of `robust` (`ablation.csv`)\n\nEach row changes one ingredient of `robust`; the rows \
                 \"robust, …\" are the planner itself.\n\n{}",
                safety_markdown(&ablation, timing)
            );
        }
        s.push_str(SAFETY_NOTES);
    }
    s
}

/// A run whose maximum error exceeds this has, for a while, lost the target (metres).
const LOST_M: f64 = 0.5;

fn rayon_threads() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}
