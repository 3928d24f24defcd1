//! The regime study (docs/MODEL.md §17): where the paper's claim — its planner tracks better
//! than every baseline — holds.
//!
//! **Design.** One setting is moved at a time away from the paper's setting as published
//! (3 quadrotors, h = 2, the figure eight, 50° × 40° cameras, `Scenario::as_published`), along
//! seven axes: the cameras' field of view, the team size, the target's speed, the measurement
//! noise's σ₀ and k, the cost's trace scaling, and the trajectory. At every point, `hausman2016` and the
//! four baselines of Table I (level-based, lattice, random, no-occlusion) fly the same seeds. A
//! full grid of these axes would have 1,944 points; moving one at a time keeps the study inside
//! `occtrack paper` (every axis's base point, the trajectory axis and `hausman2016` on the team axis
//! are configurations the paper's figures already run, so they cost nothing extra).
//! `occtrack sweep` explores any grid beyond it.
//!
//! **The margin.** At each point, the margin of `hausman2016` is m = min_b ē_b / ē_ours, the mean
//! tracking error of the best baseline over that of `hausman2016` (m > 1: `hausman2016` is better). Its 95 %
//! interval is a paired percentile bootstrap over seeds ([`BOOTSTRAP_RESAMPLES`] resamples,
//! the same seeded draws at every point): every resample draws seeds with replacement, recomputes each planner's mean on
//! them and chooses the best baseline again, so the interval includes the choice of the best
//! baseline. With at least [`MIN_VERDICT_RUNS`] seeds, the verdict says "holds" when the whole interval lies above 1, "fails" when it
//! lies below 1, and "not resolved" otherwise. A lost target (MODEL.md §11.4) makes an error of
//! metres, which dominates a mean of centimetres, so the runs that lost the target are counted
//! beside the margin for `hausman2016` and the best baseline.

use occtrack_core::rng::{rng_for, streams};
use occtrack_planning::PlannerKind;
use occtrack_sim::TrajectoryName;
use rand::RngExt;
use serde::{Deserialize, Serialize};

use crate::study::{Config, StudyDef, StudyResults, Variant};

/// The baselines the margin is taken over: Table I's columns other than `hausman2016`.
pub const REGIME_BASELINES: [PlannerKind; 4] =
    [PlannerKind::LevelBased, PlannerKind::Lattice, PlannerKind::Random, PlannerKind::NoOcclusion];

/// Bootstrap resamples of the margin's interval.
pub const BOOTSTRAP_RESAMPLES: usize = 2000;

/// Fewest paired runs for a verdict other than "not resolved": a percentile bootstrap over
/// fewer seeds has too few distinct resamples (10 for 3 seeds) and its interval is too narrow.
pub const MIN_VERDICT_RUNS: usize = 5;

/// One setting moved away from the paper's, as integers so that a [`Variant`] stays `Ord` and
/// `Hash` (the scenario's values are these divided by the unit in each name).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RegimeSetting {
    /// `sensor.fov_x_deg`, `sensor.fov_y_deg`.
    Cameras {
        /// Full angle along x, degrees.
        fov_x_deg: u16,
        /// Full angle along y, degrees.
        fov_y_deg: u16,
    },
    /// `trajectory.speed` in mm/s.
    TargetSpeedMmS(u16),
    /// `sensor.sigma0` in mm.
    Sigma0Mm(u16),
    /// `sensor.noise_k` in tenths of m⁻².
    NoiseKTenths(u16),
    /// `planner.trace_scaling = "reference"` (the scale-free trace).
    ScaleFree,
}

impl RegimeSetting {
    /// Applies the setting to a scenario.
    pub fn apply(self, s: &mut occtrack_core::Scenario) {
        match self {
            RegimeSetting::Cameras { fov_x_deg, fov_y_deg } => {
                s.sensor.fov_x_deg = f64::from(fov_x_deg);
                s.sensor.fov_y_deg = f64::from(fov_y_deg);
            }
            RegimeSetting::TargetSpeedMmS(v) => s.trajectory.speed = f64::from(v) / 1000.0,
            RegimeSetting::Sigma0Mm(v) => s.sensor.sigma0 = f64::from(v) / 1000.0,
            RegimeSetting::NoiseKTenths(v) => s.sensor.noise_k = f64::from(v) / 10.0,
            RegimeSetting::ScaleFree => s.planner.trace_scaling = occtrack_core::settings::TraceScaling::Reference,
        }
    }
}

impl std::fmt::Display for RegimeSetting {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            RegimeSetting::Cameras { fov_x_deg, fov_y_deg } => write!(f, "fov={fov_x_deg}x{fov_y_deg}"),
            RegimeSetting::TargetSpeedMmS(v) => write!(f, "speed={}", f64::from(*v) / 1000.0),
            RegimeSetting::Sigma0Mm(v) => write!(f, "sigma0={}", f64::from(*v) / 1000.0),
            RegimeSetting::NoiseKTenths(v) => write!(f, "k={}", f64::from(*v) / 10.0),
            RegimeSetting::ScaleFree => f.write_str("scale-free"),
        }
    }
}

/// One point of an axis: the configuration of a planner there.
#[derive(Debug, Clone, PartialEq)]
pub struct RegimePoint {
    /// Its value, for tables and figures (e.g. `30°×24°`).
    pub label: String,
    /// Whether it is the paper's setting.
    pub base: bool,
    /// Target trajectory.
    pub trajectory: TrajectoryName,
    /// Team size.
    pub quadrotors: usize,
    /// The scenario variant (published, or published with one setting moved).
    pub variant: Variant,
}

impl RegimePoint {
    /// The configuration of `method` at this point (horizon 2).
    pub fn config(&self, method: PlannerKind) -> Config {
        Config::new(method, self.trajectory, self.quadrotors, 2, self.variant)
    }
}

/// One axis of the regime study.
#[derive(Debug, Clone, PartialEq)]
pub struct RegimeAxis {
    /// What it moves, e.g. `cameras (fov x × y)`.
    pub name: &'static str,
    /// Its points, in increasing order of the setting.
    pub points: Vec<RegimePoint>,
}

/// The seven axes, each through the paper's setting (MODEL.md §17).
pub fn regime_axes() -> Vec<RegimeAxis> {
    use TrajectoryName::FigureEight;
    let base = || RegimePoint {
        label: String::new(),
        base: true,
        trajectory: FigureEight,
        quadrotors: 3,
        variant: Variant::Published,
    };
    let moved = |label: String, setting: Option<RegimeSetting>| match setting {
        None => RegimePoint { label, ..base() },
        Some(r) => RegimePoint { label, base: false, variant: Variant::Regime(r), ..base() },
    };
    let cameras = [(30u16, 24u16), (40, 32), (50, 40), (60, 48)]
        .map(|(x, y)| {
            let setting = (x != 50).then_some(RegimeSetting::Cameras { fov_x_deg: x, fov_y_deg: y });
            moved(format!("{x}°×{y}°"), setting)
        })
        .to_vec();
    let speed = [150u16, 300, 600]
        .map(|v| moved(format!("{}", f64::from(v) / 1000.0), (v != 300).then_some(RegimeSetting::TargetSpeedMmS(v))))
        .to_vec();
    let sigma0 = [10u16, 20, 40]
        .map(|v| moved(format!("{}", f64::from(v) / 1000.0), (v != 20).then_some(RegimeSetting::Sigma0Mm(v))))
        .to_vec();
    let k = [25u16, 50, 100]
        .map(|v| moved(format!("{}", f64::from(v) / 10.0), (v != 50).then_some(RegimeSetting::NoiseKTenths(v))))
        .to_vec();
    let scaling = vec![moved("raw".into(), None), moved("scale-free".into(), Some(RegimeSetting::ScaleFree))];
    let team =
        [1usize, 3, 5].map(|n| RegimePoint { label: n.to_string(), base: n == 3, quadrotors: n, ..base() }).to_vec();
    let trajectory = TrajectoryName::ALL
        .map(|t| RegimePoint { label: t.to_string(), base: t == FigureEight, trajectory: t, ..base() })
        .to_vec();
    vec![
        RegimeAxis { name: "cameras (fov x × y)", points: cameras },
        RegimeAxis { name: "team size", points: team },
        RegimeAxis { name: "target speed [m/s]", points: speed },
        RegimeAxis { name: "noise σ0 [m]", points: sigma0 },
        RegimeAxis { name: "noise k [1/m²]", points: k },
        RegimeAxis { name: "trace scaling", points: scaling },
        RegimeAxis { name: "trajectory", points: trajectory },
    ]
}

/// The regime study as a [`StudyDef`] (id `regime`): `hausman2016` and [`REGIME_BASELINES`] at every
/// point of [`regime_axes`].
pub fn regime_studies() -> Vec<StudyDef> {
    let mut groups = Vec::new();
    for axis in regime_axes() {
        for p in &axis.points {
            for m in std::iter::once(PlannerKind::Hausman2016).chain(REGIME_BASELINES) {
                groups.push((format!("{}: {}, {m}", axis.name, p.label), p.config(m)));
            }
        }
    }
    vec![StudyDef {
        id: "regime".into(),
        title: "Regime study: the margin of hausman2016 over the best baseline, one setting moved at a time".into(),
        groups,
    }]
}

/// Whether the margin's interval lies above 1, below 1, or neither.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RegimeVerdict {
    /// The whole interval lies above 1: `hausman2016` tracks better than every baseline.
    Holds,
    /// The whole interval lies below 1: a baseline tracks better.
    Fails,
    /// The interval contains 1, or there are fewer than [`MIN_VERDICT_RUNS`] runs.
    NotResolved,
}

impl std::fmt::Display for RegimeVerdict {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            RegimeVerdict::Holds => "holds",
            RegimeVerdict::Fails => "fails",
            RegimeVerdict::NotResolved => "not resolved",
        })
    }
}

/// The outcome at one point of the regime study.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RegimeRow {
    /// The axis.
    pub axis: String,
    /// The point's value.
    pub label: String,
    /// Whether it is the paper's setting.
    pub base: bool,
    /// The point's scenario variant (as in `runs.csv`).
    pub variant: String,
    /// Its trajectory.
    pub trajectory: TrajectoryName,
    /// Its team size.
    pub quadrotors: usize,
    /// Paired runs (seeds every planner has).
    pub runs: usize,
    /// Mean tracking error of `hausman2016`, metres.
    pub hausman2016_error_m: f64,
    /// The baseline with the smallest mean error.
    pub best: PlannerKind,
    /// Its mean error, metres.
    pub best_error_m: f64,
    /// The margin: best baseline's mean error over ours.
    pub margin: f64,
    /// 2.5 % point of the margin's bootstrap distribution (`None` for one run).
    pub margin_lo: Option<f64>,
    /// 97.5 % point (`None` for one run).
    pub margin_hi: Option<f64>,
    /// The ratio of the medians over seeds (best baseline by median error), which a lost target
    /// moves less than the mean.
    pub median_margin: f64,
    /// Runs of `hausman2016` that lost the target.
    pub hausman2016_lost: usize,
    /// Runs of the best baseline that lost the target.
    pub best_lost: usize,
    /// Runs of any baseline that lost the target, over all four.
    pub baselines_lost: usize,
    /// The verdict.
    pub verdict: RegimeVerdict,
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len() as f64
}

/// The median of a non-empty sample (every point has at least one paired seed).
fn median(v: &[f64]) -> f64 {
    crate::stats::median(v).unwrap_or(f64::NAN)
}

/// The margin at one point from paired per-seed mean errors: `ours[i]` and `baselines[b][i]` of
/// seed i. Returns (margin, index of the best baseline, 2.5 % and 97.5 % points of the paired
/// bootstrap with `resamples` resamples drawn from `rng`).
pub fn margin_with_interval(
    ours: &[f64],
    baselines: &[Vec<f64>],
    resamples: usize,
    rng: &mut impl rand::Rng,
) -> (f64, usize, f64, f64) {
    let n = ours.len();
    assert!(baselines.iter().all(|b| b.len() == n), "every baseline needs one value per seed of hausman2016");
    let best_of = |means: &[f64]| {
        means.iter().enumerate().min_by(|a, b| a.1.total_cmp(b.1)).map_or((0, f64::NAN), |(i, &v)| (i, v))
    };
    let (best, best_mean) = best_of(&baselines.iter().map(|b| mean(b)).collect::<Vec<_>>());
    let margin = best_mean / mean(ours);
    if n < 2 || resamples == 0 {
        return (margin, best, f64::NAN, f64::NAN);
    }
    let mut draws = Vec::with_capacity(resamples);
    let mut idx = vec![0usize; n];
    let mut sums = vec![0.0; baselines.len()];
    for _ in 0..resamples {
        for i in &mut idx {
            *i = rng.random_range(0..n);
        }
        let o: f64 = idx.iter().map(|&i| ours[i]).sum();
        for (s, b) in sums.iter_mut().zip(baselines) {
            *s = idx.iter().map(|&i| b[i]).sum();
        }
        draws.push(best_of(&sums).1 / o);
    }
    draws.sort_by(f64::total_cmp);
    let q = |p: f64| draws[((p * (resamples - 1) as f64).round() as usize).min(resamples - 1)];
    (margin, best, q(0.025), q(0.975))
}

/// The verdict of a margin's interval over `runs` paired seeds: "holds" when it lies above 1,
/// "fails" when it lies below 1, "not resolved" otherwise, without an interval or with fewer
/// than [`MIN_VERDICT_RUNS`] seeds.
pub fn verdict(runs: usize, lo: Option<f64>, hi: Option<f64>) -> RegimeVerdict {
    match (lo, hi) {
        _ if runs < MIN_VERDICT_RUNS => RegimeVerdict::NotResolved,
        (Some(l), Some(_)) if l > 1.0 => RegimeVerdict::Holds,
        (Some(_), Some(h)) if h < 1.0 => RegimeVerdict::Fails,
        _ => RegimeVerdict::NotResolved,
    }
}

/// [`regime_axes`] with the base points of the cameras, speed and noise axes labelled with the
/// values of `base` (the study's scenario, which a `--config` may change; team size, horizon,
/// trajectory and trace scaling of the base point are the configuration's, whatever the file).
pub fn regime_axes_for(base: &occtrack_core::Scenario) -> Vec<RegimeAxis> {
    let mut axes = regime_axes();
    let labels = [
        format!("{}°×{}°", base.sensor.fov_x_deg, base.sensor.fov_y_deg),
        format!("{}", base.trajectory.speed),
        format!("{}", base.sensor.sigma0),
        format!("{}", base.sensor.noise_k),
    ];
    // The axes' order of `regime_axes`: cameras, team, speed, σ₀, k, scaling, trajectory.
    for (i, label) in [(0usize, &labels[0]), (2, &labels[1]), (3, &labels[2]), (4, &labels[3])] {
        for p in axes[i].points.iter_mut().filter(|p| p.base) {
            p.label.clone_from(label);
        }
    }
    axes
}

/// The regime study's rows, axis by axis, from the study's runs (empty without the study).
pub fn regime_rows(results: &StudyResults) -> Vec<RegimeRow> {
    if !results.studies.iter().any(|s| s.id == "regime") {
        return Vec::new();
    }
    let mut rows = Vec::new();
    for axis in regime_axes_for(&results.options.base) {
        for p in &axis.points {
            // Paired by seed: only the seeds every planner ran.
            let methods: Vec<PlannerKind> = std::iter::once(PlannerKind::Hausman2016).chain(REGIME_BASELINES).collect();
            let runs_of: Vec<&[crate::study::RunResult]> =
                methods.iter().map(|&m| results.runs_of(&p.config(m))).collect();
            let seeds: Vec<u64> = runs_of[0]
                .iter()
                .map(|r| r.seed)
                .filter(|s| runs_of[1..].iter().all(|rs| rs.iter().any(|r| r.seed == *s)))
                .collect();
            if seeds.is_empty() {
                continue;
            }
            let paired = |k: usize| -> Vec<&crate::study::RunResult> {
                seeds.iter().filter_map(|s| runs_of[k].iter().find(|r| r.seed == *s)).collect()
            };
            let errors = |k: usize| -> Vec<f64> { paired(k).iter().map(|r| r.summary.mean_error_m).collect() };
            let lost = |k: usize| paired(k).iter().filter(|r| r.summary.lost_target).count();
            let runs = seeds.len();
            let ours = errors(0);
            let bases: Vec<Vec<f64>> = (1..methods.len()).map(errors).collect();
            // The same draws at every point, so that a point on several axes (the paper's) gets
            // the same interval on each.
            let mut rng = rng_for(0, streams::ANALYSIS);
            let (margin, bi, lo, hi) = margin_with_interval(&ours, &bases, BOOTSTRAP_RESAMPLES, &mut rng);
            let median_best = bases.iter().map(|b| median(b)).fold(f64::INFINITY, f64::min);
            let best = REGIME_BASELINES[bi];
            let (lo, hi) = (lo.is_finite().then_some(lo), hi.is_finite().then_some(hi));
            let verdict = verdict(runs, lo, hi);
            rows.push(RegimeRow {
                axis: axis.name.to_owned(),
                label: p.label.clone(),
                base: p.base,
                variant: p.variant.to_string(),
                trajectory: p.trajectory,
                quadrotors: p.quadrotors,
                runs,
                hausman2016_error_m: mean(&ours),
                best,
                best_error_m: mean(&bases[bi]),
                margin,
                margin_lo: lo,
                margin_hi: hi,
                median_margin: median_best / median(&ours),
                hausman2016_lost: lost(0),
                best_lost: lost(bi + 1),
                baselines_lost: (1..methods.len()).map(lost).sum(),
                verdict,
            });
        }
    }
    rows
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn margin_and_interval_of_a_known_sample() {
        // ours = 1 every seed, the baselines 2 and 3 every seed: the margin is exactly 2 and
        // every resample gives 2 (analytic), so the interval is [2, 2].
        let mut rng = rng_for(0, streams::ANALYSIS);
        let (m, b, lo, hi) = margin_with_interval(&[1.0; 5], &[vec![3.0; 5], vec![2.0; 5]], 200, &mut rng);
        assert_eq!((m, b, lo, hi), (2.0, 1, 2.0, 2.0));
        // A sample whose ratio varies: the interval contains the point estimate and is not
        // degenerate, and the same seed gives the same interval.
        let ours = [1.0, 2.0, 0.5, 1.5, 1.0, 3.0];
        let b = vec![vec![1.2, 1.9, 0.9, 1.4, 1.1, 2.5]];
        let (m, _, lo, hi) = margin_with_interval(&ours, &b, 2000, &mut rng_for(1, streams::ANALYSIS));
        assert!((m - 9.0 / 9.0).abs() < 1e-12, "{m}");
        assert!(lo < m && m < hi && hi - lo > 0.05, "{lo} {m} {hi}");
        let again = margin_with_interval(&ours, &b, 2000, &mut rng_for(1, streams::ANALYSIS));
        assert_eq!((again.2, again.3), (lo, hi));
    }

    #[test]
    fn verdicts_follow_the_interval() {
        assert_eq!(verdict(10, Some(1.01), Some(2.0)), RegimeVerdict::Holds);
        assert_eq!(verdict(10, Some(0.2), Some(0.99)), RegimeVerdict::Fails);
        assert_eq!(verdict(10, Some(0.9), Some(1.1)), RegimeVerdict::NotResolved);
        // Touching 1 is not enough either way.
        assert_eq!(verdict(10, Some(1.0), Some(1.5)), RegimeVerdict::NotResolved);
        assert_eq!(verdict(10, Some(0.5), Some(1.0)), RegimeVerdict::NotResolved);
        // Too few seeds, or no interval.
        assert_eq!(verdict(MIN_VERDICT_RUNS - 1, Some(2.0), Some(3.0)), RegimeVerdict::NotResolved);
        assert_eq!(verdict(MIN_VERDICT_RUNS, Some(2.0), Some(3.0)), RegimeVerdict::Holds);
        assert_eq!(verdict(10, None, None), RegimeVerdict::NotResolved);
    }

    #[test]
    fn base_labels_follow_the_scenario() {
        let mut s = occtrack_core::Scenario::default();
        s.sensor.fov_x_deg = 44.0;
        s.trajectory.speed = 0.25;
        let axes = regime_axes_for(&s);
        let base = |i: usize| axes[i].points.iter().find(|p| p.base).unwrap().label.clone();
        assert_eq!(
            (base(0), base(1), base(2), base(3), base(4)),
            ("44°×40°".to_owned(), "3".to_owned(), "0.25".to_owned(), "0.02".to_owned(), "5".to_owned())
        );
        // The defaults give the labels of `regime_axes`.
        assert_eq!(regime_axes_for(&occtrack_core::Scenario::default()), regime_axes());
    }

    #[test]
    fn every_axis_passes_through_the_papers_setting_once() {
        let axes = regime_axes();
        assert_eq!(axes.len(), 7);
        let paper = Config::paper(PlannerKind::Hausman2016, TrajectoryName::FigureEight);
        for a in &axes {
            let bases: Vec<&RegimePoint> = a.points.iter().filter(|p| p.base).collect();
            assert_eq!(bases.len(), 1, "{}", a.name);
            assert_eq!(bases[0].config(PlannerKind::Hausman2016), paper, "{}", a.name);
            assert!(
                a.points.iter().filter(|p| !p.base).all(|p| p.config(PlannerKind::Hausman2016) != paper),
                "{}",
                a.name
            );
        }
        // Every moved setting gives a valid scenario that differs from the paper's.
        let base = occtrack_core::Scenario::default();
        for a in &axes {
            for p in a.points.iter().filter(|p| !p.base) {
                let s = crate::study::scenario_for(&base, &p.config(PlannerKind::Hausman2016), 10, 0, None);
                s.validate().unwrap_or_else(|e| panic!("{} {}: {e}", a.name, p.label));
                let published = crate::study::scenario_for(
                    &base,
                    &Config::paper(PlannerKind::Hausman2016, TrajectoryName::FigureEight),
                    10,
                    0,
                    None,
                );
                assert_ne!(s, published, "{} {}", a.name, p.label);
            }
        }
    }
}
