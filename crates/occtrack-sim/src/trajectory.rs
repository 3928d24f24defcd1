//! True target trajectories (MODEL.md §8): figure eight, spiral, seeded random walk, and a
//! trajectory read from a CSV file.
//!
//! A trajectory is sampled once per episode into a [`TargetPath`]: the target's planar
//! position at every time step t_k = k Δt, k = 0…steps. The robots never see it; the filter
//! predicts the target with its constant-velocity model.

use std::f64::consts::{FRAC_1_SQRT_2, PI, SQRT_2};
use std::fmt;
use std::path::{Path, PathBuf};
use std::str::FromStr;

use nalgebra::Vector2;
use occtrack_core::settings::{TrajectoryKind, TrajectorySettings};
use rand::{Rng, RngExt};

/// A failure to build a trajectory.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TrajectoryError {
    /// The CSV file could not be read.
    #[error("cannot read trajectory file '{}' (trajectory.csv or --trajectory-csv): {message}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The system's message.
        message: String,
    },
    /// A line of the CSV file is not `t,x,y` with finite numbers and increasing t, or puts the
    /// target outside the workspace.
    #[error("trajectory file '{}', line {line}: {message}", path.display())]
    Csv {
        /// The file.
        path: PathBuf,
        /// 1-based line number.
        line: u64,
        /// What is wrong.
        message: String,
    },
    /// A trajectory file that does not cover the episode (without `trajectory.hold_last`).
    #[error(
        "trajectory file '{}' covers t = {first} … {last} s, but the episode runs from 0 to {end} s ({steps} \
         steps of {dt} s): give rows from t = 0 to {end} s, run fewer steps, or set trajectory.hold_last = true \
         (run --hold-last) to hold its first and last points",
        path.display()
    )]
    Coverage {
        /// The file.
        path: PathBuf,
        /// Its first time, seconds.
        first: f64,
        /// Its last time, seconds.
        last: f64,
        /// The episode's end, seconds.
        end: f64,
        /// The episode's steps.
        steps: usize,
        /// Δt, seconds.
        dt: f64,
    },
    /// An unknown trajectory name.
    #[error("unknown trajectory '{0}' (known: figure-eight, spiral, random-walk; or give a CSV file)")]
    UnknownName(String),
}

/// The built-in trajectories by command-line name.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TrajectoryName {
    /// `figure-eight`.
    FigureEight,
    /// `spiral`.
    Spiral,
    /// `random-walk`.
    RandomWalk,
}

impl TrajectoryName {
    /// The three built-in trajectories, in the paper's order.
    pub const ALL: [TrajectoryName; 3] =
        [TrajectoryName::FigureEight, TrajectoryName::Spiral, TrajectoryName::RandomWalk];

    /// Command-line name.
    pub fn name(self) -> &'static str {
        match self {
            TrajectoryName::FigureEight => "figure-eight",
            TrajectoryName::Spiral => "spiral",
            TrajectoryName::RandomWalk => "random-walk",
        }
    }

    /// The settings kind.
    pub fn kind(self) -> TrajectoryKind {
        match self {
            TrajectoryName::FigureEight => TrajectoryKind::FigureEight,
            TrajectoryName::Spiral => TrajectoryKind::Spiral,
            TrajectoryName::RandomWalk => TrajectoryKind::RandomWalk,
        }
    }
}

impl fmt::Display for TrajectoryName {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for TrajectoryName {
    type Err = TrajectoryError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::ALL.into_iter().find(|t| t.name() == s).ok_or_else(|| TrajectoryError::UnknownName(s.to_owned()))
    }
}

/// The target's sampled true path.
#[derive(Debug, Clone, PartialEq)]
pub struct TargetPath {
    /// Name for outputs (`figure-eight`, …, or `csv:<file>`).
    pub name: String,
    /// Position at t_k = k Δt for k = 0…steps.
    pub positions: Vec<Vector2<f64>>,
    /// Δt, seconds.
    pub dt: f64,
}

impl TargetPath {
    /// Samples the trajectory of `settings` over `steps` time steps. The random walk draws its
    /// headings from `rng`.
    pub fn sample(
        settings: &TrajectorySettings,
        steps: usize,
        dt: f64,
        rng: &mut impl Rng,
    ) -> Result<Self, TrajectoryError> {
        let times = (0..=steps).map(|k| k as f64 * dt);
        let (name, positions) = match settings.kind {
            TrajectoryKind::FigureEight => {
                let r = settings.figure_eight_radius;
                ("figure-eight".to_owned(), times.map(|t| figure_eight(r, settings.speed * t)).collect())
            }
            TrajectoryKind::Spiral => {
                let s = Spiral::new(settings.spiral_radius, settings.spiral_turns);
                ("spiral".to_owned(), times.map(|t| s.position(settings.speed * t)).collect())
            }
            TrajectoryKind::RandomWalk => {
                let mut p = Vector2::zeros();
                let mut out = Vec::with_capacity(steps + 1);
                out.push(p);
                for _ in 0..steps {
                    let a: f64 = rng.random_range(0.0..2.0 * PI);
                    p += Vector2::new(a.cos(), a.sin()) * settings.random_walk_step;
                    if let Some(b) = settings.random_walk_bound {
                        p = p.map(|x| reflect_into(x, b));
                    }
                    out.push(p);
                }
                ("random-walk".to_owned(), out)
            }
            TrajectoryKind::Csv => {
                let path = settings.csv.as_ref().ok_or_else(|| TrajectoryError::Csv {
                    path: PathBuf::new(),
                    line: 0,
                    message: "trajectory.kind = \"csv\" needs trajectory.csv".into(),
                })?;
                return Self::from_table(&CsvTrajectory::from_file(path)?, settings, path, steps, dt);
            }
        };
        Ok(Self { name, positions, dt })
    }

    /// The trajectory of `scenario` over its `simulation.steps`, the random walk drawn from
    /// the trajectory stream of its `simulation.seed`. A trajectory file's row that puts the
    /// target outside the workspace is an error naming its line (a built-in path may leave a
    /// workspace narrower than itself: the filter's target region then acts, MODEL.md §5).
    pub fn for_scenario(scenario: &occtrack_core::Scenario) -> Result<Self, TrajectoryError> {
        Self::for_trajectory(scenario, &scenario.target_list()[0].1, occtrack_core::rng::streams::TRAJECTORY)
    }

    /// Every target's path ([`occtrack_core::Scenario::target_list`]): target 0's as
    /// [`Self::for_scenario`], target j's (j ≥ 1) random walk from stream
    /// [`occtrack_core::rng::streams::target_trajectory`]`(j)` of the seed.
    pub fn all_for_scenario(scenario: &occtrack_core::Scenario) -> Result<Vec<Self>, TrajectoryError> {
        scenario
            .target_list()
            .iter()
            .enumerate()
            .map(|(j, (_, tr))| Self::for_trajectory(scenario, tr, occtrack_core::rng::streams::target_trajectory(j)))
            .collect()
    }

    /// The path `tr` over the scenario's `simulation.steps`, the random walk drawn from
    /// `stream` of its seed, shifted by `tr.offset`.
    fn for_trajectory(
        scenario: &occtrack_core::Scenario,
        tr: &TrajectorySettings,
        stream: u64,
    ) -> Result<Self, TrajectoryError> {
        let mut path = Self::unshifted(scenario, tr, stream)?;
        let offset = Vector2::from(tr.offset);
        if offset != Vector2::zeros() {
            for p in &mut path.positions {
                *p += offset;
            }
        }
        Ok(path)
    }

    fn unshifted(
        scenario: &occtrack_core::Scenario,
        tr: &TrajectorySettings,
        stream: u64,
    ) -> Result<Self, TrajectoryError> {
        let mut rng = occtrack_core::rng::rng_for(scenario.simulation.seed, stream);
        let (steps, dt) = (scenario.simulation.steps, scenario.world.dt);
        let offset = Vector2::from(tr.offset);
        let w = &scenario.workspace;
        let inside = |p: &Vector2<f64>| {
            let p = p + offset;
            (w.x[0]..=w.x[1]).contains(&p.x) && (w.y[0]..=w.y[1]).contains(&p.y)
        };
        let workspace = format!("workspace x [{}, {}] m, y [{}, {}] m", w.x[0], w.x[1], w.y[0], w.y[1]);
        if let (TrajectoryKind::Csv, Some(file)) = (tr.kind, &tr.csv) {
            // The path interpolates between the rows it uses, so checking those rows (the box is
            // convex) checks every sampled position.
            let table = CsvTrajectory::from_file(file)?;
            let path = Self::from_table(&table, tr, file, steps, dt)?;
            if let Some((line, t, p)) = table.used_samples(steps as f64 * dt).find(|(_, _, p)| !inside(p)) {
                return Err(TrajectoryError::Csv {
                    path: file.clone(),
                    line,
                    message: format!(
                        "the target at t = {t} s, ({}, {}) m, is outside the {workspace}: is the row, or its \
                         unit (metres), right?",
                        p.x, p.y
                    ),
                });
            }
            return Ok(path);
        }
        Self::sample(tr, steps, dt, &mut rng)
    }

    /// The path of a trajectory file over `steps` steps of `dt`: an error if the file does not
    /// cover the episode, unless `settings.hold_last`.
    fn from_table(
        table: &CsvTrajectory,
        settings: &TrajectorySettings,
        path: &Path,
        steps: usize,
        dt: f64,
    ) -> Result<Self, TrajectoryError> {
        let (first, last) = table.span();
        let end = steps as f64 * dt;
        if !settings.hold_last && (first > 0.0 || last < end * (1.0 - 1e-12)) {
            return Err(TrajectoryError::Coverage { path: path.to_owned(), first, last, end, steps, dt });
        }
        let positions = (0..=steps).map(|k| table.position(k as f64 * dt)).collect();
        Ok(Self { name: format!("csv:{}", path.display()), positions, dt })
    }

    /// The velocity at the start, (p_1 − p_0)/Δt (the filter's initial velocity estimate).
    pub fn initial_velocity(&self) -> Vector2<f64> {
        if self.positions.len() < 2 { Vector2::zeros() } else { (self.positions[1] - self.positions[0]) / self.dt }
    }
}

/// `x` folded into [−b, b] by reflection at ±b (as a walker bouncing off the arena's walls).
pub fn reflect_into(x: f64, b: f64) -> f64 {
    if x.abs() <= b {
        return x;
    }
    let y = (x + b).rem_euclid(4.0 * b);
    if y > 2.0 * b { 3.0 * b - y } else { y - b }
}

/// The figure eight at arc length `s` (looped): MODEL.md §8's five pieces — a straight of length r
/// from the origin, an arc of 1.5πr, a crossing straight of 2r, an arc of 1.5πr, a straight of r
/// back to the origin (total (4 + 3π) r).
pub fn figure_eight(r: f64, s: f64) -> Vector2<f64> {
    let arc = 1.5 * PI * r;
    let total = 4.0 * r + 2.0 * arc;
    let mut s = s.rem_euclid(total);
    if s < r {
        return Vector2::new(s, s) * FRAC_1_SQRT_2;
    }
    s -= r;
    if s < arc {
        let a = 0.75 * PI - s / r;
        return Vector2::new(r * (SQRT_2 + a.cos()), r * a.sin());
    }
    s -= arc;
    if s < 2.0 * r {
        return Vector2::new(r * FRAC_1_SQRT_2 - s * FRAC_1_SQRT_2, -r * FRAC_1_SQRT_2 + s * FRAC_1_SQRT_2);
    }
    s -= 2.0 * r;
    if s < arc {
        let a = 0.25 * PI + s / r;
        return Vector2::new(r * (-SQRT_2 + a.cos()), r * a.sin());
    }
    s -= arc;
    Vector2::new(-r * FRAC_1_SQRT_2 + s * FRAC_1_SQRT_2, -r * FRAC_1_SQRT_2 + s * FRAC_1_SQRT_2)
}

/// Archimedean spiral ρ = bθ from the origin out to radius R after `turns` turns, travelled by
/// arc length, then back inward along the same curve, looped.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Spiral {
    b: f64,
    theta_max: f64,
    length: f64,
}

impl Spiral {
    /// Spiral reaching `radius` after `turns` turns.
    pub fn new(radius: f64, turns: f64) -> Self {
        let theta_max = 2.0 * PI * turns;
        let b = radius / theta_max;
        let mut s = Self { b, theta_max, length: 0.0 };
        s.length = s.arc_length(theta_max);
        s
    }

    /// Arc length from the origin to angle θ: (b/2)(θ√(1+θ²) + asinh θ).
    pub fn arc_length(&self, theta: f64) -> f64 {
        0.5 * self.b * (theta * (1.0 + theta * theta).sqrt() + theta.asinh())
    }

    /// Length of one way out.
    pub fn length(&self) -> f64 {
        self.length
    }

    /// Position at arc length `s` along the out-and-back loop.
    pub fn position(&self, s: f64) -> Vector2<f64> {
        let mut s = s.rem_euclid(2.0 * self.length);
        if s > self.length {
            s = 2.0 * self.length - s;
        }
        // Newton on arc_length(θ) = s, ds/dθ = b√(1+θ²); start from the large-θ approximation.
        let mut theta = (2.0 * s / self.b).sqrt().min(self.theta_max);
        for _ in 0..50 {
            let f = self.arc_length(theta) - s;
            let step = f / (self.b * (1.0 + theta * theta).sqrt());
            theta = (theta - step).clamp(0.0, self.theta_max);
            if step.abs() < 1e-14 * self.theta_max.max(1.0) {
                break;
            }
        }
        Vector2::new(theta.cos(), theta.sin()) * (self.b * theta)
    }
}

/// A trajectory given as samples (t, x, y), linearly interpolated; before the first sample the
/// target is at the first position, after the last at the last (used only with
/// `trajectory.hold_last`: [`TargetPath::sample`] refuses a file that does not cover the
/// episode).
#[derive(Debug, Clone, PartialEq)]
pub struct CsvTrajectory {
    samples: Vec<(f64, Vector2<f64>)>,
    /// The file's line of each sample (1-based), for errors.
    lines: Vec<u64>,
}

/// The names a trajectory file's header may give each column (case-insensitive): the short
/// `t,x,y` and the unit-suffixed names of occtrack's own outputs.
const COLUMN_NAMES: [(&str, [&str; 3]); 3] =
    [("t", ["t", "time_s", "time"]), ("x", ["x", "x_m", "target_x_m"]), ("y", ["y", "y_m", "target_y_m"])];

impl CsvTrajectory {
    /// Reads a trajectory file: see [`Self::from_csv_str`].
    pub fn from_file(path: &Path) -> Result<Self, TrajectoryError> {
        let text = occtrack_core::input::read_file(path, occtrack_core::input::MAX_DATA_BYTES)
            .map_err(|e| TrajectoryError::Io { path: path.to_owned(), message: e.to_string() })?;
        Self::from_csv_str(&text, path)
    }

    /// Parses CSV text; `path` is used in errors. With a header line, columns are found by
    /// name in any order (time `t` or `time_s`, positions `x`/`y` or `x_m`/`y_m`, in seconds
    /// and metres; other columns are ignored); without one, every row is exactly `t,x,y`. Times
    /// strictly increase.
    pub fn from_csv_str(text: &str, path: &Path) -> Result<Self, TrajectoryError> {
        let err = |line: u64, message: String| TrajectoryError::Csv { path: path.to_owned(), line, message };
        let text = text.strip_prefix('\u{feff}').unwrap_or(text);
        let mut reader = csv::ReaderBuilder::new()
            .has_headers(false)
            .flexible(true)
            .trim(csv::Trim::All)
            .from_reader(text.as_bytes());
        let short = |f: &str| occtrack_core::error::shorten(f, occtrack_core::error::MAX_ECHO);
        let max = occtrack_core::settings::MAX_COORDINATE;
        let mut samples: Vec<(f64, Vector2<f64>)> = Vec::new();
        let mut lines = Vec::new();
        // The field index of t, x and y, and the number of fields of a row.
        let mut columns: Option<([usize; 3], usize)> = None;
        for (idx, record) in reader.records().enumerate() {
            let record = record.map_err(|e| err(idx as u64 + 1, e.to_string()))?;
            let line = record.position().map_or(idx as u64 + 1, |p| p.line());
            if idx == 0 && record.iter().any(|f| f.parse::<f64>().is_err()) {
                columns = Some((Self::header(&record).map_err(|m| err(line, m))?, record.len()));
                continue;
            }
            let (cols, width) = columns.unwrap_or(([0, 1, 2], 3));
            if record.len() != width {
                let expected = if columns.is_some() { "as many as the header".to_owned() } else { "t,x,y".to_owned() };
                return Err(err(line, format!("expected {width} fields ({expected}), found {}", record.len())));
            }
            let mut v = [0.0; 3];
            for (k, &c) in cols.iter().enumerate() {
                let field = &record[c];
                let name = COLUMN_NAMES[k].0;
                v[k] = field
                    .parse::<f64>()
                    .map_err(|_| err(line, format!("{name}: '{}' is not a number", short(field))))?;
                if !v[k].is_finite() {
                    return Err(err(line, format!("{name}: '{}' is not finite", short(field))));
                }
                // Times are bounded like the episode (at most MAX_STEPS of MAX_DT).
                let bound = if k == 0 { occtrack_core::settings::MAX_DT * 1e6 } else { max };
                if v[k].abs() > bound {
                    return Err(err(line, format!("{name} = {:e} is beyond ±{bound:e}", v[k])));
                }
            }
            if let Some(&(t_prev, _)) = samples.last()
                && v[0] <= t_prev
            {
                return Err(err(line, format!("time {} s does not increase (previous {t_prev} s)", v[0])));
            }
            samples.push((v[0], Vector2::new(v[1], v[2])));
            lines.push(line);
        }
        if samples.is_empty() {
            return Err(err(1, "no samples (expected rows t,x,y: seconds, metres, metres)".into()));
        }
        Ok(Self { samples, lines })
    }

    /// The field index of t, x and y named by a header row.
    fn header(record: &csv::StringRecord) -> Result<[usize; 3], String> {
        let mut cols = [None; 3];
        for (c, field) in record.iter().enumerate() {
            for (k, (_, names)) in COLUMN_NAMES.iter().enumerate() {
                if names.iter().any(|n| n.eq_ignore_ascii_case(field)) {
                    if cols[k].is_some() {
                        return Err(format!("the header names column {} twice", COLUMN_NAMES[k].0));
                    }
                    cols[k] = Some(c);
                }
            }
        }
        let missing: Vec<&str> = (0..3).filter(|&k| cols[k].is_none()).map(|k| COLUMN_NAMES[k].0).collect();
        if !missing.is_empty() {
            let shown = occtrack_core::error::shorten(&record.iter().collect::<Vec<_>>().join(","), 80);
            return Err(format!(
                "the header '{shown}' has no column {} (expected t,x,y or time_s,x_m,y_m: seconds, metres)",
                missing.join(", ")
            ));
        }
        Ok(cols.map(|c| c.expect("checked above")))
    }

    /// The times of the first and the last sample, seconds.
    pub fn span(&self) -> (f64, f64) {
        (self.samples[0].0, self.samples[self.samples.len() - 1].0)
    }

    /// Every sample whose position enters the path over `[0, end]` (interpolated or held):
    /// (line, time, position).
    fn used_samples(&self, end: f64) -> impl Iterator<Item = (u64, f64, Vector2<f64>)> + '_ {
        let s = &self.samples;
        let first = s.partition_point(|(t, _)| *t <= 0.0).saturating_sub(1);
        let last = s.partition_point(|(t, _)| *t < end).min(s.len() - 1);
        (first..=last).map(move |i| (self.lines[i], s[i].0, s[i].1))
    }

    /// Position at time `t`.
    pub fn position(&self, t: f64) -> Vector2<f64> {
        let s = &self.samples;
        if t <= s[0].0 {
            return s[0].1;
        }
        let k = s.partition_point(|(ts, _)| *ts <= t);
        if k >= s.len() {
            return s[s.len() - 1].1;
        }
        let ((t0, p0), (t1, p1)) = (s[k - 1], s[k]);
        p0 + (p1 - p0) * ((t - t0) / (t1 - t0))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn figure_eight_is_continuous_closed_and_unit_speed() {
        let r = 0.5;
        let total = (4.0 + 3.0 * PI) * r;
        assert!((figure_eight(r, 0.0) - figure_eight(r, total)).norm() < 1e-12);
        let ds = 1e-4;
        let mut s = 0.0;
        while s < total {
            let step = (figure_eight(r, s + ds) - figure_eight(r, s)).norm();
            assert!((step - ds).abs() < 1e-8, "speed at s = {s}: {}", step / ds);
            s += 0.01;
        }
        // Crosses itself at the origin and spans ±r(√2 + 1) along x.
        let xs: Vec<f64> = (0..10000).map(|k| figure_eight(r, total * k as f64 / 10000.0).x).collect();
        let max = xs.iter().cloned().fold(f64::MIN, f64::max);
        assert!((max - r * (SQRT_2 + 1.0)).abs() < 1e-3);
    }

    #[test]
    fn spiral_starts_at_origin_reaches_radius_and_returns() {
        let sp = Spiral::new(0.8, 3.0);
        assert!(sp.position(0.0).norm() < 1e-12);
        assert!((sp.position(sp.length()).norm() - 0.8).abs() < 1e-9);
        assert!(sp.position(2.0 * sp.length()).norm() < 1e-9);
        // Unit speed along the path.
        let ds = 1e-5;
        for k in 1..100 {
            let s = sp.length() * k as f64 / 100.0;
            let step = (sp.position(s + ds) - sp.position(s)).norm();
            assert!((step / ds - 1.0).abs() < 1e-3, "at s = {s}: {}", step / ds);
        }
    }

    #[test]
    fn random_walk_steps_have_fixed_length_and_are_seeded() {
        let st = TrajectorySettings { kind: TrajectoryKind::RandomWalk, ..Default::default() };
        let mut r1 = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let mut r2 = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let a = TargetPath::sample(&st, 50, 0.1, &mut r1).unwrap();
        let b = TargetPath::sample(&st, 50, 0.1, &mut r2).unwrap();
        assert_eq!(a, b);
        for w in a.positions.windows(2) {
            assert!(((w[1] - w[0]).norm() - 0.03).abs() < 1e-12);
        }
    }

    #[test]
    fn bounded_random_walk_reflects_at_the_walls() {
        // A 0.1 m arena and 0.03 m steps: the walk hits the walls constantly, stays inside,
        // and a step is shorter than 0.03 m only when it was reflected.
        let st =
            TrajectorySettings { kind: TrajectoryKind::RandomWalk, random_walk_bound: Some(0.1), ..Default::default() };
        let a = TargetPath::sample(&st, 2000, 0.1, &mut rand_chacha::ChaCha8Rng::seed_from_u64(3)).unwrap();
        let mut shortened = 0;
        for w in a.positions.windows(2) {
            assert!(w[1].x.abs() <= 0.1 && w[1].y.abs() <= 0.1, "{:?}", w[1]);
            let d = (w[1] - w[0]).norm();
            assert!(d <= 0.03 + 1e-12);
            if d < 0.03 - 1e-12 {
                shortened += 1;
            }
        }
        assert!(shortened > 100, "the walls must have been hit ({shortened})");
        // Reflection: 0.12 in a 0.1 arena is 0.08; −0.25 is 0.05; inside is unchanged.
        assert!((reflect_into(0.12, 0.1) - 0.08).abs() < 1e-15);
        assert!((reflect_into(-0.25, 0.1) - 0.05).abs() < 1e-15);
        assert_eq!(reflect_into(0.05, 0.1), 0.05);
    }

    #[test]
    fn csv_interpolates_and_rejects_bad_files() {
        let p = Path::new("x.csv");
        let t = CsvTrajectory::from_csv_str("t,x,y\n0,0,0\n1,1,2\n", p).unwrap();
        assert_eq!(t.position(0.5), Vector2::new(0.5, 1.0));
        assert_eq!(t.position(-1.0), Vector2::new(0.0, 0.0));
        assert_eq!(t.position(5.0), Vector2::new(1.0, 2.0));
        // 1e300 m made the run figure's tick search loop for ever (the bad-input issue).
        for bad in [
            "",
            "t,x,y\n",
            "0,0\n",
            "0,0,a\n",
            "0,0,0\n0,1,1\n",
            "0,0,nan\n",
            "0,0,0,0\n",
            "0,0,0\n1,1e300,0\n",
            "1e308,0,0\n",
        ] {
            let e = CsvTrajectory::from_csv_str(bad, p).unwrap_err();
            assert!(matches!(e, TrajectoryError::Csv { .. }), "{bad:?}: {e}");
        }
        // A byte-order mark and CRLF line ends are accepted.
        let t = CsvTrajectory::from_csv_str("\u{feff}t,x,y\r\n0,0,0\r\n1,1,2\r\n", p).unwrap();
        assert_eq!(t.position(1.0), Vector2::new(1.0, 2.0));
    }

    #[test]
    fn csv_columns_are_found_by_name_in_any_order() {
        let p = Path::new("x.csv");
        let reference = CsvTrajectory::from_csv_str("0,0,0\n1,1,2\n", p).unwrap();
        for text in [
            "t,x,y\n0,0,0\n1,1,2\n",
            "time_s,x_m,y_m\n0,0,0\n1,1,2\n",
            "y_m,time_s,x_m\n0,0,0\n2,1,1\n",
            "step,time_s,target_x_m,target_y_m,note\n0,0,0,0,a\n10,1,1,2,b\n",
            "T,X,Y\n0,0,0\n1,1,2\n",
        ] {
            let t = CsvTrajectory::from_csv_str(text, p).unwrap_or_else(|e| panic!("{text:?}: {e}"));
            assert_eq!(t, CsvTrajectory { lines: vec![2, 3], ..reference.clone() }, "{text:?}");
        }
        // A header must name all three, once; the message says what it expects.
        for (text, needle) in [
            ("time_s,x_m\n0,0\n", "no column y"),
            ("a,b,c\n0,0,0\n", "no column t, x, y"),
            ("t,x,x_m,y\n0,0,0,0\n", "column x twice"),
            ("t,x,y\n0,0\n", "expected 3 fields"),
            ("x,y,t\n0,0,zero\n", "t: 'zero' is not a number"),
        ] {
            let e = CsvTrajectory::from_csv_str(text, p).unwrap_err().to_string();
            assert!(e.contains(needle), "{text:?}: {e}");
        }
    }

    fn csv_scenario(text: &str, steps: usize) -> (occtrack_core::Scenario, PathBuf) {
        let dir = std::env::temp_dir().join(format!("occtrack-traj-{}-{}", std::process::id(), text.len()));
        std::fs::create_dir_all(&dir).unwrap();
        let file =
            dir.join(format!("{:x}.csv", text.bytes().fold(0u64, |h, b| h.wrapping_mul(31).wrapping_add(b as u64))));
        std::fs::write(&file, text).unwrap();
        let mut s = occtrack_core::Scenario::default();
        s.simulation.steps = steps;
        s.trajectory.kind = TrajectoryKind::Csv;
        s.trajectory.csv = Some(file.clone());
        (s, file)
    }

    #[test]
    fn a_file_shorter_than_the_episode_is_an_error_unless_held() {
        // 1 s of samples for 40 s of episode (400 steps of 0.1 s).
        let (mut s, _) = csv_scenario("t,x,y\n0,0,0\n1,0.5,0\n", 400);
        let e = TargetPath::for_scenario(&s).unwrap_err();
        assert!(matches!(e, TrajectoryError::Coverage { last, end, .. } if last == 1.0 && end == 40.0), "{e}");
        assert!(e.to_string().contains("trajectory.hold_last"), "{e}");
        // Held: the last point from t = 1 s on.
        s.trajectory.hold_last = true;
        let path = TargetPath::for_scenario(&s).unwrap();
        assert_eq!(path.positions.len(), 401);
        assert_eq!(path.positions[5], Vector2::new(0.25, 0.0));
        assert!(path.positions[10..].iter().all(|p| *p == Vector2::new(0.5, 0.0)));
        // A file starting after t = 0 is refused the same way; one covering exactly the
        // episode is accepted.
        let (s, _) = csv_scenario("t,x,y\n0.5,0,0\n40,0.5,0\n", 400);
        assert!(matches!(TargetPath::for_scenario(&s), Err(TrajectoryError::Coverage { first, .. }) if first == 0.5));
        let (s, _) = csv_scenario("t,x,y\n0,0,0\n4,0.5,0\n", 40);
        assert_eq!(TargetPath::for_scenario(&s).unwrap().positions[40], Vector2::new(0.5, 0.0));
    }

    #[test]
    fn a_target_outside_the_workspace_is_an_error_naming_the_row() {
        // The workspace is [−3, 3]² m; row 4 (line 4) is 47 m out.
        let (s, file) = csv_scenario("t,x,y\n0,0,0\n1,1,0\n2,50,0\n3,0,0\n", 30);
        let e = TargetPath::for_scenario(&s).unwrap_err();
        assert!(matches!(&e, TrajectoryError::Csv { line: 4, path, .. } if *path == file), "{e}");
        assert!(e.to_string().contains("outside the workspace"), "{e}");
        // A row after the episode's end (and after the row that ends it) is never used.
        let (s, _) = csv_scenario("t,x,y\n0,0,0\n3,1,0\n4,50,0\n", 30);
        assert!(TargetPath::for_scenario(&s).is_ok());
        // A built-in path may leave a narrower workspace (the filter's target region acts).
        let mut s = occtrack_core::Scenario::default();
        s.workspace.x = [-0.9, 0.9];
        s.workspace.y = [-0.4, 0.4];
        assert!(TargetPath::for_scenario(&s).unwrap().positions.iter().any(|p| p.x.abs() > 0.9));
    }
}
