//! Figures with plotters (PNG and SVG; the font is embedded, so no system font libraries).

use std::path::Path;
use std::sync::Once;

use nalgebra::{Matrix2, SymmetricEigen, Vector2};
use occtrack_core::Scenario;
use occtrack_core::geometry::Frustum;
use occtrack_sim::Episode;
use plotters::coord::Shift;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;

use crate::{FigureError, ReportError};

/// Teams up to this size get a legend line per quadrotor in a run's top view.
const LEGEND_QUADROTORS: usize = 10;

/// The font family name used by every figure.
pub const FONT: &str = "sans-serif";

/// Registers the embedded Noto Sans font with plotters (once per process).
pub fn ensure_font() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // The embedded font is a valid TrueType file; failure would be a packaging bug.
        let _ = plotters::style::register_font(FONT, FontStyle::Normal, ttf_noto_sans::REGULAR);
    });
}

/// The tab10 palette (matplotlib's default cycle).
pub const PALETTE: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];

/// Colour of quadrotor `i`: the palette without its blue and red, which mark the target.
pub fn quad_color(i: usize) -> RGBColor {
    const SKIP: [usize; 2] = [0, 3];
    let usable: Vec<RGBColor> = (0..PALETTE.len()).filter(|k| !SKIP.contains(k)).map(|k| PALETTE[k]).collect();
    usable[i % usable.len()]
}

/// An axis tick or a number in a title, in the one style of every figure: at most four
/// significant digits, no trailing zeros, no exponent between 10⁻³ and 10⁵ (`0.05`, `12.5`,
/// `40`), scientific notation outside (`2.5e-5`).
pub fn tick(v: f64) -> String {
    if v == 0.0 || !v.is_finite() {
        return if v.is_finite() { "0".into() } else { format!("{v}") };
    }
    let magnitude = v.abs().log10().floor() as i32;
    if !(-3..5).contains(&magnitude) {
        let s = format!("{v:.3e}");
        let (mantissa, exponent) = s.split_once('e').unwrap_or((&s, "0"));
        let mantissa = mantissa.trim_end_matches('0').trim_end_matches('.');
        return format!("{mantissa}e{exponent}");
    }
    let decimals = (3 - magnitude).clamp(0, 6) as usize;
    let s = format!("{v:.decimals$}");
    let s = if s.contains('.') { s.trim_end_matches('0').trim_end_matches('.').to_owned() } else { s };
    if s == "-0" { "0".into() } else { s }
}

/// Draws a chart's axes in the figures' one style: the descriptions (units in brackets), the
/// ticks of [`tick`], the labels at `font` pt, and the grid unless `grid` is false.
pub(crate) fn draw_axes<DB: DrawingBackend>(
    chart: &mut ChartContext<'_, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>,
    (x_desc, y_desc): (&str, &str),
    font: u32,
    grid: bool,
) -> Result<(), FigureError>
where
    DB::ErrorType: 'static,
{
    let mut mesh = chart.configure_mesh();
    if !grid {
        mesh.disable_mesh();
    }
    mesh.x_desc(x_desc)
        .y_desc(y_desc)
        .x_label_formatter(&|v| tick(*v))
        .y_label_formatter(&|v| tick(*v))
        .label_style((FONT, font))
        .draw()
        .map_err(plot_err)
}

pub(crate) fn plot_err<E: std::error::Error + Send + Sync>(e: DrawingAreaErrorKind<E>) -> FigureError {
    FigureError::Draw(e.to_string())
}

/// The largest font size up to `max` pt (and at least 12) at which `title` fits the width of
/// `area` with a 10-px margin on each side: a long title shrinks instead of running off the
/// figure's edges.
pub(crate) fn title_size<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, title: &str, max: u32) -> u32 {
    let width = area.dim_in_pixel().0.saturating_sub(20);
    (12..=max)
        .rev()
        .find(|&size| {
            area.estimate_text_size(title, &TextStyle::from((FONT, size).into_font())).is_ok_and(|(w, _)| w <= width)
        })
        .unwrap_or(12)
}

/// The legend of `chart` in every figure's style (a white box with a black border, labels of
/// `font_size` pt) at `position`.
pub(crate) fn draw_legend<'a, DB: DrawingBackend + 'a, CT: plotters::coord::CoordTranslate>(
    chart: &mut ChartContext<'a, DB, CT>,
    position: SeriesLabelPosition,
    font_size: u32,
) -> Result<(), FigureError> {
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .label_font((FONT, font_size))
        .position(position)
        .draw()
        .map_err(plot_err)
}

/// Across-seed means at `points` (x, statistic) as a line with a dot per point and each
/// point's 95 % interval as a vertical bar, in `color`, named `label` in the legend. A point
/// whose mean is not finite is left out, and an interval that is not finite is not drawn.
pub(crate) fn draw_mean_ci<'a, DB: DrawingBackend + 'a>(
    chart: &mut ChartContext<
        'a,
        DB,
        Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>,
    >,
    points: &[(f64, occtrack_experiments::MeanCi)],
    color: RGBColor,
    label: String,
) -> Result<(), FigureError> {
    let line: Vec<(f64, f64)> = points.iter().filter(|(_, s)| s.mean.is_finite()).map(|(x, s)| (*x, s.mean)).collect();
    chart
        .draw_series(LineSeries::new(line.clone(), color.stroke_width(2)))
        .map_err(plot_err)?
        .label(label)
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2)));
    for (x, s) in points {
        let (lo, hi) = (s.lo(), s.hi());
        if lo.is_finite() && hi.is_finite() {
            chart.draw_series(std::iter::once(PathElement::new(vec![(*x, lo), (*x, hi)], color))).map_err(plot_err)?;
        }
    }
    chart.draw_series(line.iter().map(|&p| Circle::new(p, 4, color.filled()))).map_err(plot_err)?;
    Ok(())
}

/// The outcome of drawing the figure `stem` (`stem.png` and `stem.svg` in `dir`): drawn, or a
/// warning when its axes cannot be drawn (its files are then removed, so no half-drawn figure
/// is left), or the error of any other failure.
pub(crate) fn figure_or_warning(
    dir: &std::path::Path,
    stem: &str,
    drawn: Result<(), ReportError>,
) -> Result<Option<String>, ReportError> {
    match drawn {
        Ok(()) => Ok(None),
        Err(e @ ReportError::Unplottable { .. }) => {
            for ext in ["png", "svg"] {
                let _ = std::fs::remove_file(dir.join(format!("{stem}.{ext}")));
            }
            Ok(Some(e.to_string()))
        }
        Err(e) => Err(e),
    }
}

/// Largest magnitude of an axis end a figure is drawn with; beyond it (or for a non-finite
/// or empty range) the figure is skipped with a warning. plotters' tick search does not end
/// on ranges near the limits of double precision.
pub const MAX_AXIS: f64 = 1e12;

/// `lo..hi` if a figure can be drawn over it, else why not (a [`ReportError::Unplottable`] once
/// the figure's file is attached).
pub(crate) fn axis(what: &str, lo: f64, hi: f64) -> Result<std::ops::Range<f64>, FigureError> {
    let size = lo.abs().max(hi.abs());
    if lo.is_finite() && hi.is_finite() && hi > lo && size <= MAX_AXIS && hi - lo >= 1e-9 * size {
        Ok(lo..hi)
    } else {
        Err(FigureError::Unplottable(format!("the {what} axis would span [{lo:e}, {hi:e}]")))
    }
}

/// The tick label of a categorical axis drawn at x = 0, 1, …: `labels[x]` at an integer x,
/// nothing between them.
pub(crate) fn category_label(labels: &[String], v: f64) -> String {
    let i = v.round();
    if (v - i).abs() < 1e-6 && i >= 0.0 { labels.get(i as usize).cloned().unwrap_or_default() } else { String::new() }
}

/// Points of the 2σ ellipse of a 2×2 covariance around `c`.
pub fn covariance_ellipse(c: Vector2<f64>, cov: &Matrix2<f64>, sigmas: f64) -> Vec<(f64, f64)> {
    let eig = SymmetricEigen::new(*cov);
    let (l, v) = (eig.eigenvalues.map(|x| x.max(0.0).sqrt() * sigmas), eig.eigenvectors);
    (0..=48)
        .map(|k| {
            let t = k as f64 / 48.0 * std::f64::consts::TAU;
            let p = c + v.column(0) * (l[0] * t.cos()) + v.column(1) * (l[1] * t.sin());
            (p.x, p.y)
        })
        .collect()
}

/// Draws `run.png`: top view, side view, tracking error and target covariance over time.
/// Fails with [`ReportError::Unplottable`] (and writes no file) when an axis range cannot be
/// drawn.
pub fn plot_run(path: &Path, episode: &Episode, scenario: &Scenario, title: &str) -> Result<(), ReportError> {
    ensure_font();
    let drawn = {
        let root = crate::glyphs::Glyphs::new(BitMapBackend::new(path, (1400, 1400))).into_drawing_area();
        draw_run(&root, episode, scenario, title)
            .and_then(|()| root.present().map_err(|e| FigureError::Draw(e.to_string())))
            .map_err(|e| e.at(path))
    };
    if drawn.is_err() {
        let _ = std::fs::remove_file(path);
    }
    drawn
}

fn draw_run<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    ep: &Episode,
    sc: &Scenario,
    title: &str,
) -> Result<(), FigureError>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE).map_err(plot_err)?;
    let root = root.titled(title, (FONT, 28)).map_err(plot_err)?;
    let panels = root.split_evenly((2, 2));
    let n = ep.initial_quadrotors.len();
    let frustum = Frustum::from_settings(&sc.sensor);
    let cams: Vec<[f64; 3]> = sc.cameras.iter().map(|c| c.position).collect();

    // ---- Top view (x–y), equal spans.
    let mut xs: Vec<f64> = Vec::new();
    let mut ys: Vec<f64> = Vec::new();
    for r in &ep.records {
        xs.extend([r.target.x, r.estimate.x]);
        ys.extend([r.target.y, r.estimate.y]);
        for t in &r.targets {
            xs.extend([t.truth.x, t.estimate.x]);
            ys.extend([t.truth.y, t.estimate.y]);
        }
        for q in &r.quadrotors {
            xs.push(q.x);
            ys.push(q.y);
        }
    }
    let far_half = frustum.half_widths(sc.sensor.far);
    for c in &cams {
        xs.extend([c[0] - far_half.x, c[0] + far_half.x]);
        ys.extend([c[1] - far_half.y, c[1] + far_half.y]);
    }
    let (xmin, xmax) = xs.iter().fold((f64::MAX, f64::MIN), |a, &v| (a.0.min(v), a.1.max(v)));
    let (ymin, ymax) = ys.iter().fold((f64::MAX, f64::MIN), |a, &v| (a.0.min(v), a.1.max(v)));
    // Room above the data for the legend (a quarter of the panel), so that it covers none.
    let data_span = (xmax - xmin).max(ymax - ymin) * 1.1 + 0.1;
    let span = data_span * 1.35;
    let (cx, cy) = ((xmin + xmax) / 2.0, (ymin + ymax) / 2.0 + (span - data_span) / 2.0);
    let mut top = ChartBuilder::on(&panels[0])
        .caption("top view", (FONT, 22))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(55)
        .build_cartesian_2d(
            axis("top view's x", cx - span / 2.0, cx + span / 2.0)?,
            axis("top view's y", cy - span / 2.0, cy + span / 2.0)?,
        )
        .map_err(plot_err)?;
    draw_axes(&mut top, ("x [m]", "y [m]"), 15, true)?;
    for (k, c) in cams.iter().enumerate() {
        let (hx, hy) = (far_half.x, far_half.y);
        let rect = vec![
            (c[0] - hx, c[1] - hy),
            (c[0] + hx, c[1] - hy),
            (c[0] + hx, c[1] + hy),
            (c[0] - hx, c[1] + hy),
            (c[0] - hx, c[1] - hy),
        ];
        let s = top.draw_series(LineSeries::new(rect, BLACK.mix(0.5).stroke_width(2))).map_err(plot_err)?;
        if k == 0 {
            s.label(format!("camera footprint at depth {} m", sc.sensor.far))
                .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK.mix(0.5)));
        }
    }
    for i in 0..n {
        let col = quad_color(i);
        let s = top
            .draw_series(LineSeries::new(
                ep.records.iter().map(|r| (r.quadrotors[i].x, r.quadrotors[i].y)),
                col.mix(0.7),
            ))
            .map_err(plot_err)?;
        // A legend line per quadrotor for small teams; one for the team beyond (a hundred
        // lines would run off the panel over the others).
        if n <= LEGEND_QUADROTORS {
            s.label(format!("quadrotor {i}")).legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], col));
        } else if i == 0 {
            s.label(format!("quadrotors 0–{} (colours repeat)", n - 1))
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], col));
        }
        let p0 = ep.initial_quadrotors[i];
        top.draw_series(std::iter::once(Circle::new((p0.x, p0.y), 5, col.filled()))).map_err(plot_err)?;
    }
    top.draw_series(LineSeries::new(ep.records.iter().map(|r| (r.target.x, r.target.y)), BLUE.stroke_width(2)))
        .map_err(plot_err)?
        .label("target (true)")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLUE.stroke_width(2)));
    top.draw_series(LineSeries::new(ep.records.iter().map(|r| (r.estimate.x, r.estimate.y)), RED))
        .map_err(plot_err)?
        .label("target (estimate)")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], RED));
    // Several targets: the others' paths and estimates in the same colours (target 0's are
    // the ones above).
    for j in 1..ep.records.first().map_or(0, |r| r.targets.len()) {
        top.draw_series(LineSeries::new(
            ep.records.iter().map(|r| (r.targets[j].truth.x, r.targets[j].truth.y)),
            BLUE.stroke_width(2),
        ))
        .map_err(plot_err)?;
        top.draw_series(LineSeries::new(
            ep.records.iter().map(|r| (r.targets[j].estimate.x, r.targets[j].estimate.y)),
            RED,
        ))
        .map_err(plot_err)?;
    }
    let every = (ep.records.len() / 8).max(1);
    for (k, r) in ep.records.iter().enumerate().filter(|(k, _)| k % every == every - 1) {
        let s = top
            .draw_series(LineSeries::new(covariance_ellipse(r.estimate, &r.target_cov, 2.0), MAGENTA.mix(0.8)))
            .map_err(plot_err)?;
        if k == every - 1 {
            s.label("2σ target ellipse").legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], MAGENTA));
        }
    }
    let w = &sc.workspace;
    let inside = |x: f64, lo: f64, hi: f64| (lo..=hi).contains(&x);
    let (vx, vy) = ((cx - span / 2.0, cx + span / 2.0), (cy - span / 2.0, cy + span / 2.0));
    // The workspace's walls, where they fall in the view (the default 6 m square is wider than
    // a figure-eight's view: its walls are then outside and not listed).
    let walls = [
        ((w.x[0], w.y[0]), (w.x[1], w.y[0])),
        ((w.x[1], w.y[0]), (w.x[1], w.y[1])),
        ((w.x[1], w.y[1]), (w.x[0], w.y[1])),
        ((w.x[0], w.y[1]), (w.x[0], w.y[0])),
    ];
    let visible: Vec<_> = walls
        .into_iter()
        .filter(|((x0, y0), (x1, y1))| {
            let on_line = if x0 == x1 { inside(*x0, vx.0, vx.1) } else { inside(*y0, vy.0, vy.1) };
            on_line && !(x0.max(*x1) < vx.0 || x0.min(*x1) > vx.1 || y0.max(*y1) < vy.0 || y0.min(*y1) > vy.1)
        })
        .collect();
    for (k, (a, b)) in visible.iter().enumerate() {
        let s = top.draw_series(DashedLineSeries::new(vec![*a, *b], 8, 5, BLACK.stroke_width(2))).map_err(plot_err)?;
        if k == 0 {
            s.label("workspace").legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK.stroke_width(2)));
        }
    }
    draw_legend(&mut top, SeriesLabelPosition::UpperRight, 14)?;

    // ---- Side view (x–z) with the cameras' frusta.
    let zmax = cams
        .iter()
        .map(|c| c[2])
        .fold(ep.records.iter().flat_map(|r| r.quadrotors.iter().map(|q| q.z)).fold(1.0, f64::max), f64::max)
        + 0.3;
    let mut side = ChartBuilder::on(&panels[1])
        .caption("side view", (FONT, 22))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(55)
        .build_cartesian_2d(
            axis("side view's x", cx - span / 2.0, cx + span / 2.0)?,
            axis("side view's z", -0.6, zmax)?,
        )
        .map_err(plot_err)?;
    draw_axes(&mut side, ("x [m]", "z [m]"), 15, true)?;
    for c in &cams {
        let (near, far) = (sc.sensor.near, sc.sensor.far);
        let t = frustum.tan_half_x;
        let poly = vec![
            (c[0] - near * t, c[2] - near),
            (c[0] + near * t, c[2] - near),
            (c[0] + far * t, c[2] - far),
            (c[0] - far * t, c[2] - far),
            (c[0] - near * t, c[2] - near),
        ];
        side.draw_series(LineSeries::new(poly, BLACK.mix(0.5).stroke_width(2))).map_err(plot_err)?;
        side.draw_series(std::iter::once(Rectangle::new(
            [(c[0] - 0.08, c[2] - 0.04), (c[0] + 0.08, c[2] + 0.04)],
            BLACK.filled(),
        )))
        .map_err(plot_err)?;
    }
    for i in 0..n {
        let col = quad_color(i);
        side.draw_series(LineSeries::new(ep.records.iter().map(|r| (r.quadrotors[i].x, r.quadrotors[i].z)), col))
            .map_err(plot_err)?;
    }
    side.draw_series(LineSeries::new(ep.records.iter().map(|r| (r.target.x, 0.0)), BLUE.stroke_width(3)))
        .map_err(plot_err)?;
    let (x0, x1) = (cx - span / 2.0, cx + span / 2.0);
    for (k, z) in [w.floor, sc.ceiling()].into_iter().enumerate() {
        if z <= zmax {
            let s = side
                .draw_series(DashedLineSeries::new(vec![(x0, z), (x1, z)], 8, 5, BLACK.stroke_width(2)))
                .map_err(plot_err)?;
            if k == 0 {
                s.label("workspace floor and ceiling")
                    .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK.stroke_width(2)));
            }
        }
    }
    side.draw_series(std::iter::once(PathElement::new(vec![(x0, -1.0), (x0, -1.0)], BLACK.mix(0.5).stroke_width(2))))
        .map_err(plot_err)?
        .label("camera frustum")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK.mix(0.5).stroke_width(2)));
    // The colours are the top view's; this legend has the rest, below the ground (no data).
    draw_legend(&mut side, SeriesLabelPosition::LowerRight, 14)?;

    // ---- Error and covariance over time.
    let tmax = ep.records.last().map_or(1.0, |r| r.time);
    let emax = ep.records.iter().map(|r| r.error.max(2.0 * r.target_cov.trace().sqrt())).fold(1e-3, f64::max) * 1.1;
    let mut err = ChartBuilder::on(&panels[2])
        .caption("target position error", (FONT, 22))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(65)
        .build_cartesian_2d(axis("time", 0.0, tmax)?, axis("error", 0.0, emax)?)
        .map_err(plot_err)?;
    draw_axes(&mut err, ("time [s]", "target position error [m]"), 15, true)?;
    // The stretches where the target counted as lost (MODEL.md §11.4), where the planner
    // searched for it and where it drew a quadrotor to a fixed camera (§11.6), shaded behind
    // the lines, each step from its start to its time.
    let dt = sc.world.dt;
    for (flag, colour, label) in [
        (
            &(|r: &occtrack_sim::StepRecord| r.lost) as &dyn Fn(&occtrack_sim::StepRecord) -> bool,
            RED.mix(0.15),
            "target lost",
        ),
        (&|r: &occtrack_sim::StepRecord| r.plan_searching, GREEN.mix(0.2), "planner searching"),
        (&|r: &occtrack_sim::StepRecord| r.plan_anchoring, BLUE.mix(0.12), "a quadrotor drawn to a fixed camera"),
    ] {
        let spans = stretches(ep.records.iter().map(|r| (r.time, flag(r))), dt);
        if spans.is_empty() {
            continue;
        }
        err.draw_series(spans.iter().map(|&(t0, t1)| Rectangle::new([(t0, 0.0), (t1, emax)], colour.filled())))
            .map_err(plot_err)?
            .label(label)
            .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 20, y + 5)], colour.filled()));
    }
    err.draw_series(LineSeries::new(ep.records.iter().map(|r| (r.time, r.error)), RED))
        .map_err(plot_err)?
        .label("error: |estimate − truth|")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], RED));
    err.draw_series(LineSeries::new(ep.records.iter().map(|r| (r.time, 2.0 * r.target_cov.trace().sqrt())), MAGENTA))
        .map_err(plot_err)?
        .label("2σ: 2·√(tr Σ_pos)")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], MAGENTA));
    draw_legend(&mut err, SeriesLabelPosition::UpperLeft, 14)?;

    // The position block's trace (m²; the planner's trace may include the velocity block,
    // whose units differ).
    let pos_trace = |r: &occtrack_sim::StepRecord| r.target_cov.trace();
    let thi = ep.records.iter().map(pos_trace).filter(|v| v.is_finite()).fold(1e-12, f64::max) * 1.05;
    let mut tr = ChartBuilder::on(&panels[3])
        .caption("target position uncertainty", (FONT, 22))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(75)
        .build_cartesian_2d(axis("time", 0.0, tmax)?, axis("trace", 0.0, thi)?)
        .map_err(plot_err)?;
    draw_axes(&mut tr, ("time [s]", "trace of the position covariance tr Σ_pos [m²]"), 15, true)?;
    tr.draw_series(LineSeries::new(ep.records.iter().map(|r| (r.time, pos_trace(r).min(thi))), BLACK))
        .map_err(plot_err)?;
    Ok(())
}

/// The time intervals [t − dt, t] of consecutive steps (time t) whose flag is set, joined.
fn stretches(steps: impl Iterator<Item = (f64, bool)>, dt: f64) -> Vec<(f64, f64)> {
    let mut spans: Vec<(f64, f64)> = Vec::new();
    for t in steps.filter(|s| s.1).map(|s| s.0) {
        match spans.last_mut() {
            Some(last) if (t - dt - last.1).abs() < 0.5 * dt => last.1 = t,
            _ => spans.push((t - dt, t)),
        }
    }
    spans
}

/// Frames of `run.gif` at most (a 400-step run gets one about every 4 steps).
pub const ANIMATION_FRAMES: usize = 100;

/// Draws `run.gif` (`occtrack run --animate`): per frame, the top view (each quadrotor's body
/// and its camera footprint on the ground, the fixed cameras' footprints, the target and its
/// estimate with the last second of their paths) and the side view (bodies, the frusta of the
/// quadrotor cameras and the fixed cameras, the target), titled with the step, time and
/// error. At most [`ANIMATION_FRAMES`] frames, 0.1 s each, 720 × 360 pixels. Fails with
/// [`ReportError::Unplottable`] (and writes no file) when an axis range cannot be drawn.
pub fn plot_animation(path: &Path, episode: &Episode, scenario: &Scenario, title: &str) -> Result<(), ReportError> {
    ensure_font();
    let drawn = draw_animation(path, episode, scenario, title).map_err(|e| e.at(path));
    if drawn.is_err() {
        let _ = std::fs::remove_file(path);
    }
    drawn
}

fn draw_animation(path: &Path, ep: &Episode, sc: &Scenario, title: &str) -> Result<(), FigureError> {
    let n = ep.initial_quadrotors.len();
    let frustum = Frustum::from_settings(&sc.sensor);
    let cams: Vec<[f64; 3]> = sc.cameras.iter().map(|c| c.position).collect();
    let (xs, ys): (Vec<f64>, Vec<f64>) = ep
        .records
        .iter()
        .flat_map(|r| {
            r.quadrotors.iter().map(|q| (q.x, q.y)).chain([(r.target.x, r.target.y), (r.estimate.x, r.estimate.y)])
        })
        .unzip();
    let lo = |v: &[f64]| v.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = |v: &[f64]| v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    // Equal spans in x and y (the top view is square), 1 m beyond everything drawn.
    let span = (hi(&xs) - lo(&xs)).max(hi(&ys) - lo(&ys)) + 2.0;
    let (cx, cy) = ((lo(&xs) + hi(&xs)) / 2.0, (lo(&ys) + hi(&ys)) / 2.0);
    let (x0, x1, y0, y1) = (cx - span / 2.0, cx + span / 2.0, cy - span / 2.0, cy + span / 2.0);
    let zmax = cams
        .iter()
        .map(|c| c[2])
        .fold(ep.records.iter().flat_map(|r| r.quadrotors.iter().map(|q| q.z)).fold(1.0, f64::max), f64::max)
        + 0.3;
    let (xr, yr, zr) =
        (axis("animation's x", x0, x1)?, axis("animation's y", y0, y1)?, axis("animation's z", -0.1, zmax)?);
    // Evenly spaced frames from the first step to the last.
    let len = ep.records.len();
    let count = len.min(ANIMATION_FRAMES);
    let frames = (0..count).map(|j| if count == 1 { 0 } else { j * (len - 1) / (count - 1) });
    let trail = (1.0 / sc.world.dt).round().max(1.0) as usize;
    let half = |p: &[f64; 2]| (p[0].abs(), p[1].abs());
    let body_half = sc.quadrotor.body.iter().map(half).fold((0.0f64, 0.0f64), |a, b| (a.0.max(b.0), a.1.max(b.1)));
    let root = crate::glyphs::Glyphs::new(
        BitMapBackend::gif(path, (720, 360), 10).map_err(|e| FigureError::Draw(e.to_string()))?,
    )
    .into_drawing_area();
    for k in frames {
        let r = &ep.records[k];
        root.fill(&WHITE).map_err(plot_err)?;
        let caption = format!("{title} · step {} · t = {:.1} s · error {:.3} m", r.step, r.time, r.error);
        let area = root.titled(&caption, (FONT, 16)).map_err(plot_err)?;
        let (left, right) = area.split_horizontally(360);
        let mut top = ChartBuilder::on(&left)
            .caption("top view", (FONT, 12))
            .margin(6)
            .x_label_area_size(30)
            .y_label_area_size(40)
            .build_cartesian_2d(xr.clone(), yr.clone())
            .map_err(plot_err)?;
        draw_axes(&mut top, ("x [m]", "y [m]"), 11, false)?;
        let rect = |c: (f64, f64), h: (f64, f64)| {
            vec![
                (c.0 - h.0, c.1 - h.1),
                (c.0 + h.0, c.1 - h.1),
                (c.0 + h.0, c.1 + h.1),
                (c.0 - h.0, c.1 + h.1),
                (c.0 - h.0, c.1 - h.1),
            ]
        };
        for c in &cams {
            let f = frustum.half_widths(c[2].min(sc.sensor.far));
            top.draw_series(LineSeries::new(rect((c[0], c[1]), (f.x, f.y)), BLACK.mix(0.4))).map_err(plot_err)?;
        }
        let from = k.saturating_sub(trail);
        top.draw_series(LineSeries::new(ep.records[from..=k].iter().map(|q| (q.target.x, q.target.y)), BLUE))
            .map_err(plot_err)?;
        top.draw_series(LineSeries::new(ep.records[from..=k].iter().map(|q| (q.estimate.x, q.estimate.y)), RED))
            .map_err(plot_err)?;
        for (i, q) in r.quadrotors.iter().enumerate().take(n) {
            let col = quad_color(i);
            // The quadrotor camera's footprint on the ground (depth z), where the target is.
            let f = frustum.half_widths(q.z.clamp(0.0, sc.sensor.far));
            top.draw_series(LineSeries::new(rect((q.x, q.y), (f.x, f.y)), col.mix(0.5))).map_err(plot_err)?;
            top.draw_series(std::iter::once(Rectangle::new(
                [(q.x - body_half.0, q.y - body_half.1), (q.x + body_half.0, q.y + body_half.1)],
                col.filled(),
            )))
            .map_err(plot_err)?;
        }
        top.draw_series(std::iter::once(Circle::new((r.target.x, r.target.y), 4, BLUE.filled())))
            .map_err(plot_err)?
            .label("target and its last second")
            .legend(|(x, y)| Circle::new((x + 10, y), 4, BLUE.filled()));
        top.draw_series(std::iter::once(Cross::new((r.estimate.x, r.estimate.y), 5, RED.stroke_width(2))))
            .map_err(plot_err)?
            .label("estimate")
            .legend(|(x, y)| Cross::new((x + 10, y), 5, RED.stroke_width(2)));
        top.draw_series(std::iter::empty::<PathElement<(f64, f64)>>())
            .map_err(plot_err)?
            .label("camera footprints on the ground")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK.mix(0.4)));
        draw_legend(&mut top, SeriesLabelPosition::UpperLeft, 10)?;

        let mut side = ChartBuilder::on(&right)
            .caption("side view", (FONT, 12))
            .margin(6)
            .x_label_area_size(30)
            .y_label_area_size(40)
            .build_cartesian_2d(xr.clone(), zr.clone())
            .map_err(plot_err)?;
        draw_axes(&mut side, ("x [m]", "z [m]"), 11, false)?;
        let t = frustum.tan_half_x;
        let frustum_side = |c: [f64; 3]| {
            let (near, far) = (sc.sensor.near, sc.sensor.far.min(c[2].max(sc.sensor.near)));
            vec![
                (c[0] - near * t, c[2] - near),
                (c[0] + near * t, c[2] - near),
                (c[0] + far * t, c[2] - far),
                (c[0] - far * t, c[2] - far),
                (c[0] - near * t, c[2] - near),
            ]
        };
        for c in &cams {
            side.draw_series(LineSeries::new(frustum_side(*c), BLACK.mix(0.4))).map_err(plot_err)?;
            side.draw_series(std::iter::once(Rectangle::new(
                [(c[0] - 0.08, c[2] - 0.04), (c[0] + 0.08, c[2] + 0.04)],
                BLACK.filled(),
            )))
            .map_err(plot_err)?;
        }
        for (i, q) in r.quadrotors.iter().enumerate().take(n) {
            let col = quad_color(i);
            side.draw_series(LineSeries::new(frustum_side([q.x, q.y, q.z]), col.mix(0.4))).map_err(plot_err)?;
            side.draw_series(std::iter::once(Rectangle::new(
                [(q.x - body_half.0, q.z - 0.03), (q.x + body_half.0, q.z + 0.03)],
                col.filled(),
            )))
            .map_err(plot_err)?;
        }
        side.draw_series(std::iter::once(Circle::new((r.target.x, 0.0), 4, BLUE.filled()))).map_err(plot_err)?;
        root.present().map_err(|e| FigureError::Draw(e.to_string()))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    #[test]
    fn flagged_steps_join_into_stretches_from_each_steps_start() {
        // Steps at t = 0.1, 0.2, … (the end of each 0.1-s step): 2–4 and 7 flagged.
        let flags = [false, true, true, true, false, false, true, false];
        let steps = flags.iter().enumerate().map(|(k, &f)| ((k + 1) as f64 * 0.1, f));
        let spans = super::stretches(steps, 0.1);
        assert_eq!(spans.len(), 2, "{spans:?}");
        for ((t0, t1), (a, b)) in spans.iter().zip([(0.1, 0.4), (0.6, 0.7)]) {
            assert!((t0 - a).abs() < 1e-12 && (t1 - b).abs() < 1e-12, "{spans:?}");
        }
        assert!(super::stretches([(0.1, false)].into_iter(), 0.1).is_empty());
    }

    #[test]
    fn ticks_have_one_style() {
        for (v, t) in [
            (0.0, "0"),
            (0.05, "0.05"),
            (0.15000000000000002, "0.15"),
            (12.5, "12.5"),
            (40.0, "40"),
            (-1.5, "-1.5"),
            (0.07, "0.07"),
            (1234.0, "1234"),
            (2.5e-5, "2.5e-5"),
            (3e6, "3e6"),
            (-0.00001, "-1e-5"),
        ] {
            assert_eq!(tick(v), t, "{v}");
        }
    }

    use super::*;
    use occtrack_planning::{PlannerKind, build_planner};
    use occtrack_sim::{EpisodeSpec, TargetPath, run_episode};

    #[test]
    fn axis_ranges_that_cannot_be_drawn_are_refused() {
        assert!(axis("x", -1.0, 1.0).is_ok());
        assert!(axis("x", 0.0, 1e9).is_ok());
        for (lo, hi) in
            [(0.0, f64::NAN), (f64::NEG_INFINITY, 0.0), (1.0, 1.0), (2.0, 1.0), (-1e300, 1e300), (1e15, 1e15 + 1.0)]
        {
            assert!(matches!(axis("x", lo, hi), Err(FigureError::Unplottable(_))), "[{lo}, {hi}]");
        }
    }

    /// The bad-input issue: drawing `run.png` looped for ever when a range overflowed. An
    /// episode moved to 1e300 m is now refused before plotters sees it, and no file is left.
    #[test]
    fn run_figure_with_astronomical_coordinates_is_skipped() {
        let mut s = Scenario::default();
        s.simulation.steps = 2;
        let path = TargetPath::for_scenario(&s).unwrap();
        let mut planner = build_planner(PlannerKind::Hold, &s, s.team.count, 0).unwrap();
        let mut ep = run_episode(&EpisodeSpec::from_scenario(&s, &path), planner.as_mut(), |_| {}).unwrap();
        let dir = std::env::temp_dir().join(format!("occtrack-plot-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let png = dir.join("run.png");
        plot_run(&png, &ep, &s, "normal").unwrap();
        assert!(png.is_file());
        std::fs::remove_file(&png).unwrap();
        ep.records[1].quadrotors[0].x = 1e300;
        match plot_run(&png, &ep, &s, "huge") {
            Err(e @ ReportError::Unplottable { .. }) => {
                assert!(e.to_string().contains(&png.display().to_string()), "the warning names the figure: {e}");
            }
            other => panic!("expected the figure skipped, got {other:?}"),
        }
        assert!(!png.exists());
    }
}
