//! The metrics of one run, in one place (docs/MODEL.md §10): the name every table gives a
//! metric, what it measures, and how it is read from a run's summary — a centralized
//! episode's [`EpisodeSummary`] or a decentralized team's [`TeamSummary`]. The sweep's columns
//! ([`SWEEP_METRICS`]), the study's statistics ([`crate::ConfigStats`]) and the communication
//! study's runs ([`crate::CommRun`]) all read their numbers through [`Metric`], so one metric
//! has one definition and one name across every output.
//!
//! Across runs, a metric is summarised by [`MeanCi`] over the runs that have it
//! ([`mean_over`]); a run without it (one quadrotor has no clearance, a short episode no
//! drift, a run without timing no planner time) is left out, never counted as zero.

use occtrack_sim::EpisodeSummary;
use occtrack_team::TeamSummary;

use crate::stats::MeanCi;

/// One scalar metric of a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Metric {
    /// Mean target position error over the steps, metres.
    MeanError,
    /// Largest target position error, metres.
    MaxError,
    /// Root mean square target position error, metres.
    Rmse,
    /// Mean trace of the target covariance block, m².
    MeanTargetTrace,
    /// Mean NEES of the target position (2 for a consistent filter).
    MeanTargetNees,
    /// 1 when the target counted as lost at some step, else 0 (MODEL.md §11.4).
    LostTarget,
    /// Time the target counted as lost, seconds (centralized runs only).
    LostTime,
    /// Body-overlap pair-steps.
    Collisions,
    /// Smallest true body clearance, metres (absent for one quadrotor).
    MinClearance,
    /// Smallest true centre distance, metres (absent for one quadrotor; centralized runs only).
    MinSeparation,
    /// Quadrotor-steps outside the workspace.
    WorkspaceViolations,
    /// Steps at which the safety layer changed the control (centralized runs only).
    SafetyInterventions,
    /// Median planner step, milliseconds (absent without timing).
    PlanTimeP50,
    /// Mean planner step, milliseconds (absent without timing).
    PlanTimeMean,
    /// Mean error of the last 10 s over the mean error of seconds 5–15 (absent for episodes
    /// shorter than 25 s; centralized runs only).
    DriftRatio,
    /// Root mean square error over its posterior Cramér–Rao bound (MODEL.md §11.8; absent
    /// where the bound was not computed; centralized runs only).
    BoundRatio,
}

/// The metrics of every sweep run, in the column order of the sweep's tables.
pub const SWEEP_METRICS: [Metric; 13] = [
    Metric::MeanError,
    Metric::MaxError,
    Metric::Rmse,
    Metric::MeanTargetTrace,
    Metric::MeanTargetNees,
    Metric::LostTarget,
    Metric::LostTime,
    Metric::Collisions,
    Metric::MinClearance,
    Metric::WorkspaceViolations,
    Metric::SafetyInterventions,
    Metric::DriftRatio,
    Metric::PlanTimeP50,
];

impl Metric {
    /// The column name of the metric in every table (unit suffix included).
    pub const fn name(self) -> &'static str {
        match self {
            Self::MeanError => "mean_error_m",
            Self::MaxError => "max_error_m",
            Self::Rmse => "rmse_m",
            Self::MeanTargetTrace => "mean_target_trace",
            Self::MeanTargetNees => "mean_target_nees",
            Self::LostTarget => "lost_target",
            Self::LostTime => "lost_time_s",
            Self::Collisions => "collisions",
            Self::MinClearance => "min_clearance_m",
            Self::MinSeparation => "min_separation_m",
            Self::WorkspaceViolations => "workspace_violations",
            Self::SafetyInterventions => "safety_interventions",
            Self::PlanTimeP50 => "plan_time_p50_ms",
            Self::PlanTimeMean => "plan_time_mean_ms",
            Self::DriftRatio => "drift_ratio",
            Self::BoundRatio => "rmse_bound_ratio",
        }
    }

    /// The metric of a centralized episode; planner times only with `timing`.
    pub fn of(self, s: &EpisodeSummary, timing: bool) -> Option<f64> {
        let count = |c: usize| Some(c as f64);
        match self {
            Self::MeanError => Some(s.mean_error_m),
            Self::MaxError => Some(s.max_error_m),
            Self::Rmse => Some(s.rmse_m),
            Self::MeanTargetTrace => Some(s.mean_target_trace),
            Self::MeanTargetNees => Some(s.mean_target_nees),
            Self::LostTarget => Some(f64::from(u8::from(s.lost_target))),
            Self::LostTime => Some(s.lost_time_s),
            Self::Collisions => count(s.collisions),
            Self::MinClearance => s.min_clearance_m,
            Self::MinSeparation => s.min_separation_m,
            Self::WorkspaceViolations => count(s.workspace_violations),
            Self::SafetyInterventions => count(s.safety_interventions),
            Self::PlanTimeP50 => s.plan_time_ms.filter(|_| timing).map(|t| t.p50),
            Self::PlanTimeMean => s.plan_time_ms.filter(|_| timing).map(|t| t.mean),
            Self::DriftRatio => s.drift_ratio,
            Self::BoundRatio => s.rmse_bound_m.map(|b| s.rmse_m / b),
        }
    }

    /// The metric of a decentralized team (over every live agent's report at every step);
    /// `None` for what a team's summary does not hold.
    pub fn of_team(self, s: &TeamSummary, timing: bool) -> Option<f64> {
        let count = |c: usize| Some(c as f64);
        match self {
            Self::MeanError => Some(s.mean_error_m),
            Self::MaxError => Some(s.max_error_m),
            Self::MeanTargetTrace => Some(s.mean_target_trace),
            Self::MeanTargetNees => Some(s.mean_target_nees),
            Self::LostTarget => Some(f64::from(u8::from(s.lost_target))),
            Self::Collisions => count(s.collisions),
            Self::MinClearance => s.min_clearance_m,
            Self::WorkspaceViolations => count(s.workspace_violations),
            Self::PlanTimeP50 => s.plan_time_ms.filter(|_| timing).map(|t| t.p50),
            Self::PlanTimeMean => s.plan_time_ms.filter(|_| timing).map(|t| t.mean),
            Self::Rmse
            | Self::LostTime
            | Self::MinSeparation
            | Self::SafetyInterventions
            | Self::DriftRatio
            | Self::BoundRatio => None,
        }
    }
}

/// Mean and 95 % interval of `metric` over the summaries that have it.
pub fn mean_over<'a>(metric: Metric, summaries: impl IntoIterator<Item = &'a EpisodeSummary>, timing: bool) -> MeanCi {
    MeanCi::of(&summaries.into_iter().filter_map(|s| metric.of(s, timing)).collect::<Vec<_>>())
}

#[cfg(test)]
mod tests {
    use super::*;
    use occtrack_core::Scenario;
    use occtrack_planning::PlannerKind;
    use occtrack_sim::{FlightOptions, fly};

    fn episode(quadrotors: usize, steps: usize) -> EpisodeSummary {
        let mut s = Scenario::default();
        s.team.count = quadrotors;
        s.simulation.steps = steps;
        let options = FlightOptions { timing: true, ..FlightOptions::default() };
        fly(&s, PlannerKind::Hold, options, |_| {}).expect("a short episode flies").0.summary
    }

    #[test]
    fn a_metric_reads_its_field_and_a_run_without_it_is_left_out() {
        let (one, three) = (episode(1, 4), episode(3, 4));
        assert_eq!(Metric::MeanError.of(&three, false), Some(three.mean_error_m));
        assert_eq!(Metric::BoundRatio.of(&three, false), three.rmse_bound_m.map(|b| three.rmse_m / b));
        // Planner times only on request, though the episode recorded them.
        assert!(three.plan_time_ms.is_some());
        assert_eq!(Metric::PlanTimeP50.of(&three, false), None);
        assert_eq!(Metric::PlanTimeP50.of(&three, true), three.plan_time_ms.map(|t| t.p50));
        // One quadrotor has no clearance: the mean over both runs is the three-quadrotor run's
        // value alone (n = 1), not an average with a zero.
        assert_eq!(Metric::MinClearance.of(&one, false), None);
        let c = mean_over(Metric::MinClearance, [&one, &three], false);
        assert_eq!((c.n, c.mean), (1, three.min_clearance_m.expect("three quadrotors have a clearance")));
        let e = mean_over(Metric::MeanError, [&one, &three], false);
        assert_eq!(e.n, 2);
        assert!((e.mean - 0.5 * (one.mean_error_m + three.mean_error_m)).abs() < 1e-15);
    }

    #[test]
    fn a_team_summary_gives_what_it_holds_and_none_of_the_rest() {
        let mut s = Scenario::default();
        s.simulation.steps = 4;
        let path = occtrack_sim::TargetPath::for_scenario(&s).expect("the default path");
        let t = occtrack_team::run_in_process(&occtrack_team::TeamSpec::from_scenario(&s, &path))
            .expect("a short team run")
            .summary;
        assert_eq!(Metric::MeanError.of_team(&t, false), Some(t.mean_error_m));
        assert_eq!(Metric::MeanTargetNees.of_team(&t, false), Some(t.mean_target_nees));
        assert_eq!(Metric::Collisions.of_team(&t, false), Some(t.collisions as f64));
        assert_eq!(Metric::MinClearance.of_team(&t, false), t.min_clearance_m);
        assert!(t.min_clearance_m.is_some() && t.plan_time_ms.is_some(), "{t:?}");
        assert_eq!(Metric::PlanTimeP50.of_team(&t, false), None);
        assert_eq!(Metric::PlanTimeP50.of_team(&t, true), t.plan_time_ms.map(|p| p.p50));
        for m in [Metric::Rmse, Metric::LostTime, Metric::MinSeparation, Metric::DriftRatio, Metric::BoundRatio] {
            assert_eq!(m.of_team(&t, true), None, "{}", m.name());
        }
    }

    #[test]
    fn column_names_are_unique_and_carry_their_unit() {
        let names: std::collections::BTreeSet<&str> = SWEEP_METRICS.iter().map(|m| m.name()).collect();
        assert_eq!(names.len(), SWEEP_METRICS.len());
        for m in [Metric::MeanError, Metric::MaxError, Metric::Rmse, Metric::MinClearance, Metric::MinSeparation] {
            assert!(m.name().ends_with("_m"), "{}", m.name());
        }
        assert!(Metric::PlanTimeP50.name().ends_with("_ms") && Metric::LostTime.name().ends_with("_s"));
    }
}
