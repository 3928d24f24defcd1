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
    /// A line of the CSV file is not `t,x,y` with finite numbers and increasing t.
    #[error("trajectory file {path}, line {line}: {message}")]
    Csv {
        /// The file.
        path: PathBuf,
        /// 1-based line number.
        line: u64,
        /// What is wrong.
        message: String,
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
                let table = CsvTrajectory::from_file(path)?;
                (format!("csv:{}", path.display()), times.map(|t| table.position(t)).collect())
            }
        };
        Ok(Self { name, positions, dt })
    }

    /// The trajectory of `scenario` over its `simulation.steps`, the random walk drawn from
    /// the trajectory stream of its `simulation.seed`.
    pub fn for_scenario(scenario: &occtrack_core::Scenario) -> Result<Self, TrajectoryError> {
        let mut rng = occtrack_core::rng::rng_for(scenario.simulation.seed, occtrack_core::rng::streams::TRAJECTORY);
        Self::sample(&scenario.trajectory, scenario.simulation.steps, scenario.world.dt, &mut rng)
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
/// target is at the first position, after the last at the last.
#[derive(Debug, Clone, PartialEq)]
pub struct CsvTrajectory {
    samples: Vec<(f64, Vector2<f64>)>,
}

impl CsvTrajectory {
    /// Reads `t,x,y` rows (an optional header line `t,x,y`; times strictly increasing).
    pub fn from_file(path: &Path) -> Result<Self, TrajectoryError> {
        let text = occtrack_core::input::read_file(path, occtrack_core::input::MAX_DATA_BYTES)
            .map_err(|e| TrajectoryError::Io { path: path.to_owned(), message: e.to_string() })?;
        Self::from_csv_str(&text, path)
    }

    /// Parses CSV text; `path` is used in errors.
    pub fn from_csv_str(text: &str, path: &Path) -> Result<Self, TrajectoryError> {
        let err = |line: u64, message: String| TrajectoryError::Csv { path: path.to_owned(), line, message };
        let text = text.strip_prefix('\u{feff}').unwrap_or(text);
        let mut reader = csv::ReaderBuilder::new().has_headers(false).trim(csv::Trim::All).from_reader(text.as_bytes());
        let short = |f: &str| occtrack_core::error::shorten(f, occtrack_core::error::MAX_ECHO);
        let max = occtrack_core::settings::MAX_COORDINATE;
        let mut samples: Vec<(f64, Vector2<f64>)> = Vec::new();
        for (idx, record) in reader.records().enumerate() {
            let record = record.map_err(|e| err(idx as u64 + 1, e.to_string()))?;
            let line = record.position().map_or(idx as u64 + 1, |p| p.line());
            if record.len() != 3 {
                return Err(err(line, format!("expected 3 fields t,x,y, found {}", record.len())));
            }
            if idx == 0 && record.iter().zip(["t", "x", "y"]).all(|(a, b)| a.eq_ignore_ascii_case(b)) {
                continue;
            }
            let mut v = [0.0; 3];
            for (k, field) in record.iter().enumerate() {
                v[k] = field.parse::<f64>().map_err(|_| err(line, format!("'{}' is not a number", short(field))))?;
                if !v[k].is_finite() {
                    return Err(err(line, format!("'{}' is not finite", short(field))));
                }
                // Times are bounded like the episode (at most MAX_STEPS of MAX_DT).
                let bound = if k == 0 { occtrack_core::settings::MAX_DT * 1e6 } else { max };
                if v[k].abs() > bound {
                    let name = ["t", "x", "y"][k];
                    return Err(err(line, format!("{name} = {:e} is beyond ±{bound:e}", v[k])));
                }
            }
            if let Some(&(t_prev, _)) = samples.last()
                && v[0] <= t_prev
            {
                return Err(err(line, format!("time {} does not increase (previous {t_prev})", v[0])));
            }
            samples.push((v[0], Vector2::new(v[1], v[2])));
        }
        if samples.is_empty() {
            return Err(err(1, "no samples".into()));
        }
        Ok(Self { samples })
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
}
