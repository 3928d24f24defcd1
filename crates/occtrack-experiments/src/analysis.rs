//! What the study says: Table I and a verdict on each of the paper's claims.
//!
//! A claim about a difference "holds" when the measured means point the paper's way and the
//! two 95% confidence intervals are disjoint; it "holds in the mean only" when the means point
//! that way but the intervals overlap; otherwise it "does not hold". Nothing here is tuned
//! toward the paper: the verdicts are computed from the runs.

use occtrack_planning::PlannerKind;
use occtrack_sim::TrajectoryName;
use serde::{Deserialize, Serialize};

use crate::stats::MeanCi;
use crate::study::{
    Ablation, BEYOND_METHODS, Config, ConfigStats, REFERENCE_METHOD, StressCase, StudyResults, TABLE1_METHODS, Variant,
};

/// The paper's mean step time of its optimizer with 3 quadrotors, seconds (IV-A.3).
pub const PAPER_STEP_TIME_S: f64 = 0.156;

/// One cell group of Table I.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Table1Row {
    /// Method.
    pub method: PlannerKind,
    /// Trajectory.
    pub trajectory: TrajectoryName,
    /// Average (over seeds) of the per-run maximum error.
    pub avg_max_error: MeanCi,
    /// Average (over seeds and steps) error.
    pub avg_error: MeanCi,
    /// Ratio of the worst method's avg max error to this one's (the paper's "rel." row).
    pub avg_max_error_rel: f64,
    /// Ratio of the worst method's avg error to this one's.
    pub avg_error_rel: f64,
    /// Mean planner step time, ms.
    pub mean_plan_time_ms: f64,
    /// Collisions (pair-steps with overlapping bodies) over all runs.
    pub collisions: usize,
    /// Smallest true centre distance over all runs, metres.
    pub min_separation_m: f64,
    /// Runs that lost the target.
    pub lost_runs: usize,
    /// Share of steps at which the safety layer changed the control (0 as published: it is off).
    pub safety_share: f64,
}

/// Table I: for every trajectory, the five methods in the paper's order.
pub fn table1(results: &StudyResults) -> Vec<Table1Row> {
    let mut rows = Vec::new();
    for t in TrajectoryName::ALL {
        let stats: Vec<_> = TABLE1_METHODS.iter().map(|&m| (m, results.stats(&Config::paper(m, t)))).collect();
        let worst_max = stats.iter().map(|(_, s)| s.max_error.mean).fold(f64::NAN, f64::max);
        let worst_avg = stats.iter().map(|(_, s)| s.mean_error.mean).fold(f64::NAN, f64::max);
        for (m, s) in stats {
            rows.push(Table1Row {
                method: m,
                trajectory: t,
                avg_max_error: s.max_error,
                avg_error: s.mean_error,
                avg_max_error_rel: worst_max / s.max_error.mean,
                avg_error_rel: worst_avg / s.mean_error.mean,
                mean_plan_time_ms: s.plan_time_ms.mean,
                collisions: s.total_collisions,
                min_separation_m: s.min_separation_m,
                lost_runs: s.lost_runs,
                safety_share: s.safety_share,
            });
        }
    }
    rows
}

/// A verdict on one claim.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Verdict {
    /// Holds, with disjoint 95% intervals where a difference is claimed.
    Holds,
    /// The means agree with the claim but the intervals overlap.
    HoldsInMeanOnly,
    /// Does not hold.
    DoesNotHold,
    /// No verdict: a figure it depends on is not available (fewer than 2 runs, or not finite).
    NotAvailable,
}

impl std::fmt::Display for Verdict {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Verdict::Holds => "holds",
            Verdict::HoldsInMeanOnly => "holds in the mean only (95% intervals overlap)",
            Verdict::DoesNotHold => "does not hold",
            Verdict::NotAvailable => "not available (fewer than 2 runs or a non-finite figure)",
        })
    }
}

/// One of the paper's claims, checked against the runs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Claim {
    /// Where the paper makes it.
    pub source: String,
    /// The claim.
    pub statement: String,
    /// The verdict.
    pub verdict: Verdict,
    /// The numbers behind the verdict.
    pub evidence: String,
}

fn better(a: &MeanCi, b: &MeanCi) -> Verdict {
    if !(a.available() && b.available()) {
        Verdict::NotAvailable
    } else if a.mean < b.mean {
        if a.separated_from(b) { Verdict::Holds } else { Verdict::HoldsInMeanOnly }
    } else {
        Verdict::DoesNotHold
    }
}

fn all(vs: &[Verdict]) -> Verdict {
    if vs.contains(&Verdict::NotAvailable) {
        Verdict::NotAvailable
    } else if vs.contains(&Verdict::DoesNotHold) {
        Verdict::DoesNotHold
    } else if vs.contains(&Verdict::HoldsInMeanOnly) {
        Verdict::HoldsInMeanOnly
    } else {
        Verdict::Holds
    }
}

fn fmt(m: &MeanCi) -> String {
    m.pm(4)
}

/// `v`, or no verdict when a figure it was computed from is not available.
fn gate(v: Verdict, inputs: &[&MeanCi]) -> Verdict {
    if inputs.iter().all(|m| m.available()) { v } else { Verdict::NotAvailable }
}

/// Checks the paper's claims (Section IV and Table I).
pub fn claims(results: &StudyResults) -> Vec<Claim> {
    use PlannerKind::*;
    use TrajectoryName::*;
    let cfg = |m, t, n, h| Config::new(m, t, n, h, crate::study::Variant::Published);
    let err = |c: Config| results.stats(&c).mean_error;
    let mut out = Vec::new();

    // Fig. 4.
    let hs: Vec<(usize, MeanCi)> = [2, 5, 10].iter().map(|&h| (h, err(cfg(Hausman2016, FigureEight, 3, h)))).collect();
    let separated = hs.iter().enumerate().any(|(i, a)| hs[i + 1..].iter().any(|b| a.1.separated_from(&b.1)));
    out.push(Claim {
        source: "Fig. 4".into(),
        statement: "The horizon (2, 5, 10) has no significant effect on the tracking error.".into(),
        verdict: gate(
            if separated { Verdict::DoesNotHold } else { Verdict::Holds },
            &hs.iter().map(|(_, m)| m).collect::<Vec<_>>(),
        ),
        evidence: hs.iter().map(|(h, m)| format!("h = {h}: {} m", fmt(m))).collect::<Vec<_>>().join("; "),
    });

    // Fig. 5.
    let (r, l, o) = (
        err(cfg(Random, FigureEight, 3, 2)),
        err(cfg(Lattice, FigureEight, 3, 2)),
        err(cfg(Hausman2016, FigureEight, 3, 2)),
    );
    out.push(Claim {
        source: "Fig. 5".into(),
        statement: "Optimization tracks better than random and lattice sampling.".into(),
        verdict: all(&[better(&o, &r), better(&o, &l)]),
        evidence: format!("mean error: hausman2016 {} m, random {} m, lattice {} m", fmt(&o), fmt(&r), fmt(&l)),
    });
    out.push(Claim {
        source: "Fig. 5".into(),
        statement: "Lattice sampling is worse than random sampling.".into(),
        verdict: better(&r, &l),
        evidence: format!("mean error: random {} m, lattice {} m", fmt(&r), fmt(&l)),
    });

    // Fig. 6.
    let n: Vec<MeanCi> = [1, 3, 5].iter().map(|&k| err(cfg(Hausman2016, FigureEight, k, 2))).collect();
    let improves = all(&[better(&n[1], &n[0]), better(&n[2], &n[1])]);
    let diminishing = n[0].mean - n[1].mean > n[1].mean - n[2].mean;
    out.push(Claim {
        source: "Fig. 6".into(),
        statement: "More quadrotors track better (1 → 3 → 5), with diminishing returns.".into(),
        verdict: gate(if diminishing { improves } else { Verdict::DoesNotHold }, &[&n[0], &n[1], &n[2]]),
        evidence: format!(
            "mean error: 1: {} m, 3: {} m, 5: {} m; gain 1→3 {:.4} m, 3→5 {:.4} m",
            fmt(&n[0]),
            fmt(&n[1]),
            fmt(&n[2]),
            n[0].mean - n[1].mean,
            n[1].mean - n[2].mean
        ),
    });

    // Fig. 7.
    let mut v = Vec::new();
    let mut ev = Vec::new();
    for t in TrajectoryName::ALL {
        let (so, sn) = (results.stats(&cfg(Hausman2016, t, 3, 2)), results.stats(&cfg(NoOcclusion, t, 3, 2)));
        v.push(better(&so.mean_error, &sn.mean_error));
        v.push(better(&so.mean_trace, &sn.mean_trace));
        ev.push(format!(
            "{t}: error {} vs {} m, trace {:.3e} vs {:.3e}",
            fmt(&so.mean_error),
            fmt(&sn.mean_error),
            so.mean_trace.mean,
            sn.mean_trace.mean
        ));
    }
    out.push(Claim {
        source: "Fig. 7".into(),
        statement:
            "Reasoning about occlusions lowers the tracking error and the target uncertainty on all three trajectories."
                .into(),
        verdict: all(&v),
        evidence: format!("hausman2016 vs no-occlusion — {}", ev.join("; ")),
    });

    // Fig. 8.
    let lb = err(cfg(LevelBased, FigureEight, 3, 2));
    out.push(Claim {
        source: "Fig. 8".into(),
        statement: "The paper's method tracks better than the level-based method.".into(),
        verdict: better(&o, &lb),
        evidence: format!("mean error (figure eight): hausman2016 {} m, level-based {} m", fmt(&o), fmt(&lb)),
    });

    // Table I.
    let rows = table1(results);
    let mut v = Vec::new();
    let mut ev = Vec::new();
    let (mut best_max_ratio, mut best_avg_ratio) = (0.0f64, 0.0f64);
    for t in TrajectoryName::ALL {
        let of = |m: PlannerKind| rows.iter().find(|r| r.method == m && r.trajectory == t).expect("row");
        let ours = of(Hausman2016);
        let others: Vec<&Table1Row> = TABLE1_METHODS.iter().filter(|&&m| m != Hausman2016).map(|&m| of(m)).collect();
        for r in &others {
            v.push(better(&ours.avg_error, &r.avg_error));
            v.push(better(&ours.avg_max_error, &r.avg_max_error));
        }
        let next_max = others.iter().map(|r| r.avg_max_error.mean).fold(f64::INFINITY, f64::min);
        let next_avg = others.iter().map(|r| r.avg_error.mean).fold(f64::INFINITY, f64::min);
        best_max_ratio = best_max_ratio.max(next_max / ours.avg_max_error.mean);
        best_avg_ratio = best_avg_ratio.max(next_avg / ours.avg_error.mean);
        ev.push(format!(
            "{t}: next best / hausman2016 = {:.2}× (max), {:.2}× (avg)",
            next_max / ours.avg_max_error.mean,
            next_avg / ours.avg_error.mean
        ));
    }
    out.push(Claim {
        source: "Table I".into(),
        statement: "The paper's method has the smallest average and average maximum error of all five methods on every trajectory."
            .into(),
        verdict: all(&v),
        evidence: ev.join("; "),
    });
    out.push(Claim {
        source: "Abstract, IV-A.6".into(),
        statement: "Up to 8 times smaller maximum and up to 2 times smaller average error than the next best approach."
            .into(),
        // A claim about magnitudes: it holds only if the measured ratios reach them.
        verdict: gate(
            if best_max_ratio >= 8.0 && best_avg_ratio >= 2.0 { Verdict::Holds } else { Verdict::DoesNotHold },
            &rows.iter().flat_map(|r| [&r.avg_error, &r.avg_max_error]).collect::<Vec<_>>(),
        ),
        evidence: format!(
            "largest ratios measured: {best_max_ratio:.2}× (max error), {best_avg_ratio:.2}× (average error)"
        ),
    });
    out
}

/// One row of the tables beyond the paper (the `beyond`, `ablation` and `stress` studies).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SafetyRow {
    /// Group label of the study.
    pub label: String,
    /// The configuration.
    pub config: Config,
    /// Its statistics.
    pub stats: ConfigStats,
    /// Its mean error divided by the clairvoyant reference's on the same setting and seeds
    /// (NaN where the study has no reference run).
    pub clairvoyant_ratio: f64,
}

/// The rows of study `id` of `results`, in the study's order.
pub fn safety_rows(results: &StudyResults, id: &str) -> Vec<SafetyRow> {
    results
        .studies
        .iter()
        .filter(|s| s.id == id)
        .flat_map(|s| s.groups.iter())
        .map(|(label, c)| {
            let stats = results.stats(c);
            let reference = results.stats(&Config { method: REFERENCE_METHOD, ..*c });
            let clairvoyant_ratio =
                if reference.runs > 0 { stats.mean_error.mean / reference.mean_error.mean } else { f64::NAN };
            SafetyRow { label: label.clone(), config: *c, stats, clairvoyant_ratio }
        })
        .collect()
}

/// Whether `robust` is the planner to fly on one setting of a study (the targets of
/// docs/MODEL.md §11.6): its mean error against the best other planner's on the same seeds,
/// and its lost runs against the fewest any other planner lost.
#[derive(Debug, Clone, PartialEq)]
pub struct RowVerdict {
    /// The setting: `robust`'s configuration.
    pub config: Config,
    /// `robust`'s mean error divided by the best other planner's.
    pub error_ratio: f64,
    /// The best other planner (by mean error).
    pub best_other: PlannerKind,
    /// Runs in which `robust` lost the target.
    pub lost: usize,
    /// The fewest runs in which another planner lost it.
    pub fewest_other_lost: usize,
    /// `robust`'s mean error divided by the clairvoyant reference's (NaN without one).
    pub clairvoyant_ratio: f64,
    /// `robust`'s runs on this setting.
    pub runs: usize,
}

impl RowVerdict {
    /// Never beaten on this setting: error ratio ≤ 1 and no planner lost fewer runs.
    pub fn holds(&self) -> bool {
        self.error_ratio <= 1.0 && self.lost <= self.fewest_other_lost
    }
}

/// One [`RowVerdict`] per setting of `rows` on which `robust` and another planner of
/// [`BEYOND_METHODS`] ran, in the rows' order.
pub fn row_verdicts(rows: &[SafetyRow]) -> Vec<RowVerdict> {
    let same = |a: &Config, b: &Config| {
        a.trajectory == b.trajectory && a.quadrotors == b.quadrotors && a.horizon == b.horizon && a.variant == b.variant
    };
    rows.iter()
        .filter(|r| r.config.method == PlannerKind::Robust && r.stats.runs > 0)
        .filter_map(|r| {
            let others: Vec<&SafetyRow> = rows
                .iter()
                .filter(|o| {
                    same(&o.config, &r.config)
                        && o.config.method != PlannerKind::Robust
                        && BEYOND_METHODS.contains(&o.config.method)
                        && o.stats.runs > 0
                })
                .collect();
            let best = others.iter().min_by(|a, b| a.stats.mean_error.mean.total_cmp(&b.stats.mean_error.mean))?;
            Some(RowVerdict {
                config: r.config,
                error_ratio: r.stats.mean_error.mean / best.stats.mean_error.mean,
                best_other: best.config.method,
                lost: r.stats.lost_runs,
                fewest_other_lost: others.iter().map(|o| o.stats.lost_runs).min().unwrap_or(0),
                clairvoyant_ratio: r.clairvoyant_ratio,
                runs: r.stats.runs.min(others.iter().map(|o| o.stats.runs).min().unwrap_or(0)),
            })
        })
        .collect()
}

/// The claim that `robust` is never beaten on the settings of `verdicts`: its mean error at
/// most the best other planner's and no planner losing fewer runs, on every one.
pub fn never_beaten_claim(verdicts: &[RowVerdict]) -> Claim {
    let evidence = verdicts
        .iter()
        .map(|v| {
            format!(
                "{}{}: {:.2}× {} ({} vs fewest {} lost){}",
                case_label(v.config.variant),
                v.config.trajectory,
                v.error_ratio,
                v.best_other,
                v.lost,
                v.fewest_other_lost,
                if v.holds() { "" } else { " ✗" }
            )
        })
        .collect::<Vec<_>>()
        .join("; ");
    Claim {
        source: "robust".into(),
        statement: "robust is never beaten: on every setting its mean error ≤ 1.0 × the best other planner's on the \
                    same seeds, and no planner lost the target in fewer runs."
            .into(),
        // A mean of one run is a number, but not a statistic to decide on (MODEL.md §12).
        verdict: if verdicts.is_empty() || verdicts.iter().any(|v| v.runs < 2 || !v.error_ratio.is_finite()) {
            Verdict::NotAvailable
        } else if verdicts.iter().all(RowVerdict::holds) {
            Verdict::Holds
        } else {
            Verdict::DoesNotHold
        },
        evidence: format!(
            "{} of {} settings: {evidence}",
            verdicts.iter().filter(|v| v.holds()).count(),
            verdicts.len()
        ),
    }
}

fn case_label(v: Variant) -> String {
    match v {
        Variant::Stress(c) => format!("{}, ", c.name()),
        _ => String::new(),
    }
}

/// The targets of the trustworthy-planning issue that the `beyond` and `ablation` studies
/// measure, each with a verdict computed from the runs ("holds" or "does not hold").
pub fn beyond_targets(results: &StudyResults) -> Vec<Claim> {
    use PlannerKind::*;
    let mut out = Vec::new();
    let stat = |m, t| results.stats(&Config::new(m, t, 3, 2, Variant::Default));
    let verdict = |ok: bool| if ok { Verdict::Holds } else { Verdict::DoesNotHold };
    // Collisions of every planner with the safety layer.
    let rows = safety_rows(results, "beyond");
    if rows.is_empty() {
        return out;
    }
    let collisions: usize = rows.iter().map(|r| r.stats.total_collisions).sum();
    let min_clear = rows.iter().map(|r| r.stats.min_clearance_m).fold(f64::NAN, f64::min);
    out.push(Claim {
        source: "safety layer".into(),
        statement: "0 collisions in every run of every planner with the safety layer.".into(),
        verdict: verdict(collisions == 0),
        evidence: format!(
            "{collisions} collisions over {} runs; smallest true clearance {min_clear:.3} m",
            rows.iter().map(|r| r.stats.runs).sum::<usize>()
        ),
    });
    let mut lost = Vec::new();
    let mut drift = Vec::new();
    let (mut lost_ok, mut drift_ok) = (true, true);
    let mut inputs: Vec<MeanCi> = Vec::new();
    for t in TrajectoryName::ALL {
        let r = stat(Robust, t);
        lost_ok &= r.lost_runs == 0;
        lost.push(format!("{t}: {} of {}", r.lost_runs, r.runs));
        drift_ok &= r.drift_ratio.mean <= 1.1;
        drift.push(format!("{t}: {}", r.drift_ratio.pm(2)));
        inputs.push(r.drift_ratio);
    }
    let verdicts = row_verdicts(&rows);
    out.push(never_beaten_claim(&verdicts));
    out.push(Claim {
        source: "robust".into(),
        statement: "robust never loses the target (error > lost_error or no target measurement for lost_unseen_s)."
            .into(),
        verdict: verdict(lost_ok),
        evidence: format!("runs with a lost target: {}", lost.join("; ")),
    });
    out.push(Claim {
        source: "robust".into(),
        statement: "robust does not drift: mean error over the last 10 s ≤ 1.1 × over seconds 5–15.".into(),
        verdict: gate(verdict(drift_ok), &inputs.iter().collect::<Vec<_>>()),
        evidence: format!("drift ratio: {}", drift.join("; ")),
    });
    let ratios: Vec<f64> = verdicts.iter().map(|v| v.clairvoyant_ratio).collect();
    out.push(Claim {
        source: "robust".into(),
        statement: "robust's mean error ≤ 1.15 × the clairvoyant reference's (the truth in place of the estimate) on \
                    the three trajectories."
            .into(),
        verdict: if ratios.iter().all(|r| r.is_finite()) && !ratios.is_empty() && verdicts.iter().all(|v| v.runs >= 2) {
            verdict(ratios.iter().all(|&r| r <= 1.15))
        } else {
            Verdict::NotAvailable
        },
        evidence: verdicts
            .iter()
            .map(|v| format!("{}: {:.2}×", v.config.trajectory, v.clairvoyant_ratio))
            .collect::<Vec<_>>()
            .join("; "),
    });
    // Each ingredient must pay: robust against robust with the ingredient changed, on six
    // settings (three trajectories, default and narrow cameras). Losing the target matters
    // before accuracy: robust is better when it lost the target in fewer runs over the six
    // settings, or in as many with a lower mean error on most settings.
    for change in Ablation::ALL {
        let mut ev = Vec::new();
        let (mut lost_r, mut lost_w, mut better) = (0, 0, 0);
        let (mut share_r, mut share_w) = (0.0, 0.0);
        let mut used: Vec<MeanCi> = Vec::new();
        for narrow_fov in [false, true] {
            for t in TrajectoryName::ALL {
                let plain = if narrow_fov { Variant::Stress(StressCase::NarrowFov) } else { Variant::Default };
                let r = results.stats(&Config::new(Robust, t, 3, 2, plain));
                let w = results.stats(&Config::new(Robust, t, 3, 2, Variant::Ablation { change, narrow_fov }));
                if w.runs == 0 {
                    continue;
                }
                lost_r += r.lost_runs;
                lost_w += w.lost_runs;
                share_r += r.safety_share / 6.0;
                share_w += w.safety_share / 6.0;
                used.extend([r.mean_error, w.mean_error]);
                if r.mean_error.mean < w.mean_error.mean {
                    better += 1;
                }
                ev.push(format!(
                    "{t}{}: {:.4} m ({} lost) vs {:.4} m ({} lost)",
                    if narrow_fov { " narrow" } else { "" },
                    r.mean_error.mean,
                    r.lost_runs,
                    w.mean_error.mean,
                    w.lost_runs
                ));
            }
        }
        if ev.is_empty() {
            continue;
        }
        out.push(Claim {
            source: "ablation".into(),
            statement: format!(
                "robust is better than {} over six settings (fewer lost runs; if as many, lower error on most).",
                change.label()
            ),
            verdict: gate(
                verdict(lost_r < lost_w || (lost_r == lost_w && better * 2 > ev.len())),
                &used.iter().collect::<Vec<_>>(),
            ),
            evidence: format!(
                "lost runs {lost_r} vs {lost_w}; lower error on {better} of {}; safety layer changed {:.0}% vs {:.0}% of \
                 the steps; robust vs changed: {}",
                ev.len(),
                100.0 * share_r,
                100.0 * share_w,
                ev.join("; ")
            ),
        });
    }
    out
}
