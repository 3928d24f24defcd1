//! Closed-loop behaviour: the paper's planner tracks better than holding still, and episodes
//! are reproducible from their seed.

use occtrack_core::Scenario;
use occtrack_planning::{PlannerKind, build_planner};
use occtrack_sim::{Episode, EpisodeSpec, TargetPath, run_episode};

fn episode(scenario: &Scenario, kind: PlannerKind, steps: usize, seed: u64) -> Episode {
    let mut scenario = scenario.clone();
    scenario.simulation.steps = steps;
    scenario.simulation.seed = seed;
    let path = TargetPath::for_scenario(&scenario).unwrap();
    let spec = EpisodeSpec::from_scenario(&scenario, &path);
    let mut planner = build_planner(kind, &scenario, scenario.team.count, seed).unwrap();
    run_episode(&spec, planner.as_mut(), |_| {}).unwrap()
}

#[test]
fn paper_planner_tracks_better_than_holding_still() {
    // MODEL.md §10's setting: 3 quadrotors, figure eight, 400 steps; several seeds.
    let scenario = Scenario::default();
    for seed in 0..3 {
        let ours = episode(&scenario, PlannerKind::Hausman2016, 400, seed);
        let hold = episode(&scenario, PlannerKind::Hold, 400, seed);
        assert!(
            ours.summary.mean_error_m < hold.summary.mean_error_m,
            "seed {seed}: hausman2016 {} m vs hold {} m",
            ours.summary.mean_error_m,
            hold.summary.mean_error_m
        );
        // Every executed control is in the box.
        for r in &ours.records {
            assert!(r.controls.iter().all(|u| u.iter().all(|v| v.abs() <= scenario.quadrotor.u_max)));
        }
    }
}

#[test]
fn same_seed_same_episode_other_seed_other_episode() {
    let mut scenario = Scenario::default();
    scenario.trajectory.kind = occtrack_core::settings::TrajectoryKind::RandomWalk;
    let strip = |e: &Episode| {
        e.records
            .iter()
            .map(|r| (r.target, r.estimate, r.quadrotors.clone(), r.controls.clone(), r.plan_cost.to_bits()))
            .collect::<Vec<_>>()
    };
    let a = episode(&scenario, PlannerKind::Hausman2016, 60, 7);
    let b = episode(&scenario, PlannerKind::Hausman2016, 60, 7);
    let c = episode(&scenario, PlannerKind::Hausman2016, 60, 8);
    assert_eq!(strip(&a), strip(&b));
    assert_ne!(strip(&a), strip(&c));
}

#[test]
fn summary_metrics_are_consistent_with_the_records() {
    let scenario = Scenario::default();
    let e = episode(&scenario, PlannerKind::Hausman2016, 50, 1);
    let errors: Vec<f64> = e.records.iter().map(|r| r.error).collect();
    let mean = errors.iter().sum::<f64>() / errors.len() as f64;
    assert!((e.summary.mean_error_m - mean).abs() < 1e-15);
    assert_eq!(e.summary.max_error_m, errors.iter().cloned().fold(0.0, f64::max));
    assert!(e.summary.rmse_m >= e.summary.mean_error_m);
    let t = e.summary.plan_time_ms.expect("timing is on by default");
    assert!(t.p50 <= t.p95 && t.p95 <= t.max && t.mean <= t.max);
}

#[test]
fn level_based_keeps_valid_topologies_and_switches_slowly() {
    use occtrack_planning::{LevelBasedPlanner, Plan, PlanRequest, Planner, Topology};
    struct Watch {
        inner: LevelBasedPlanner,
        seen: Vec<Topology>,
        vz: Vec<f64>,
    }
    impl Planner for Watch {
        fn name(&self) -> &'static str {
            "watch"
        }
        fn plan(&mut self, r: &PlanRequest<'_>) -> Plan {
            let p = self.inner.plan(r);
            self.seen.push(self.inner.topology().unwrap().clone());
            self.vz.extend(p.first().iter().map(|u| u.z));
            p
        }
    }
    // The paper's setting (the raw trace makes switches pay within 300 steps).
    let mut scenario = Scenario::paper();
    scenario.team.count = 4;
    scenario.simulation.steps = 300;
    scenario.simulation.seed = 2;
    let path = TargetPath::for_scenario(&scenario).unwrap();
    let spec = EpisodeSpec::from_scenario(&scenario, &path);
    let mut w = Watch { inner: LevelBasedPlanner::new(&scenario, 4), seen: Vec::new(), vz: Vec::new() };
    run_episode(&spec, &mut w, |_| {}).unwrap();
    assert!(w.seen.iter().all(Topology::is_valid));
    assert!(w.seen.iter().all(|t| t.num_levels() <= w.inner.max_levels()));
    let switches = w.seen.windows(2).filter(|p| p[0] != p[1]).count();
    assert!(switches >= 1, "the episode should exercise at least one switch");
    // A level (1 m) cannot be crossed in fewer than `level_switch_steps` steps.
    let b = &scenario.baselines;
    let v_max = scenario.quadrotor.u_max.min(b.level_spacing / (b.level_switch_steps as f64 * scenario.world.dt));
    assert!(w.vz.iter().all(|v| v.abs() <= v_max + 1e-12));
}

/// Drives every quadrotor at full speed towards the estimated centre of the team (so they all
/// meet), ignoring any cost.
struct Converge {
    n: usize,
}

impl occtrack_planning::Planner for Converge {
    fn name(&self) -> &'static str {
        "converge"
    }
    fn plan(&mut self, r: &occtrack_planning::PlanRequest<'_>) -> occtrack_planning::Plan {
        use nalgebra::Vector3;
        let p: Vec<Vector3<f64>> = (0..self.n).map(|i| r.belief.mean.fixed_rows::<3>(3 * i).into_owned()).collect();
        let centre = p.iter().sum::<Vector3<f64>>() / self.n as f64;
        let sequence = p
            .iter()
            .map(|q| {
                let d = centre - q;
                if d.norm() > 1e-9 { d / d.amax() } else { Vector3::zeros() }
            })
            .collect();
        occtrack_planning::Plan {
            sequence,
            quadrotors: self.n,
            report: occtrack_planning::PlanReport {
                status: occtrack_planning::ExitStatus::Selected,
                iterations: 0,
                evaluations: 0,
                cost: f64::NAN,
                initial_cost: f64::NAN,
                wall_time: std::time::Duration::ZERO,
                pairs: 0,
                searching: false,
                anchoring: false,
            },
        }
    }
}

#[test]
fn quadrotors_driven_at_each_other_never_overlap_with_the_safety_layer() {
    // Two and four quadrotors at one altitude, 1 m apart, all commanded at full speed to the
    // same point for 150 steps, over several seeds. With the safety layer no two true bodies
    // ever overlap; without it they do (so the test is not vacuous).
    for (n, seeds) in [(2usize, 0..6u64), (4, 0..4)] {
        let mut scenario = Scenario::default();
        scenario.team.count = n;
        scenario.team.positions = Some(
            (0..n)
                .map(|i| {
                    let a = std::f64::consts::TAU * i as f64 / n as f64;
                    [0.5 * a.cos(), 0.5 * a.sin(), 2.0]
                })
                .collect(),
        );
        scenario.simulation.steps = 150;
        let path = TargetPath::for_scenario(&scenario).unwrap();
        for seed in seeds {
            let spec = EpisodeSpec { seed, ..EpisodeSpec::from_scenario(&scenario, &path) };
            let safe = run_episode(&spec, &mut Converge { n }, |_| {}).unwrap();
            assert_eq!(safe.summary.collisions, 0, "n {n} seed {seed}: {:?}", safe.summary.min_clearance_m);
            assert!(safe.summary.min_clearance_m.unwrap() > 0.0);
            assert!(safe.summary.safety_interventions > 50, "the filter must have acted");
            let mut off = scenario.clone();
            off.safety.enabled = false;
            let spec = EpisodeSpec { seed, ..EpisodeSpec::from_scenario(&off, &path) };
            let unsafe_run = run_episode(&spec, &mut Converge { n }, |_| {}).unwrap();
            assert!(unsafe_run.summary.collisions > 0, "n {n} seed {seed}: without the layer they must collide");
        }
    }
}

/// The beliefs a planner is given over an episode.
fn beliefs_of(scenario: &Scenario, kind: PlannerKind, steps: usize) -> Vec<occtrack_core::estimation::Belief> {
    struct Keep<'a> {
        inner: &'a mut dyn occtrack_planning::Planner,
        beliefs: Vec<occtrack_core::estimation::Belief>,
    }
    impl occtrack_planning::Planner for Keep<'_> {
        fn name(&self) -> &'static str {
            "keep"
        }
        fn plan(&mut self, r: &occtrack_planning::PlanRequest<'_>) -> occtrack_planning::Plan {
            self.beliefs.push(r.belief.clone());
            self.inner.plan(r)
        }
    }
    let mut s = scenario.clone();
    s.simulation.steps = steps;
    let path = TargetPath::for_scenario(&s).unwrap();
    let spec = EpisodeSpec::from_scenario(&s, &path);
    let mut planner = build_planner(kind, &s, s.team.count, 0).unwrap();
    let mut keep = Keep { inner: planner.as_mut(), beliefs: Vec::new() };
    run_episode(&spec, &mut keep, |_| {}).unwrap();
    keep.beliefs
}

#[test]
fn the_iteration_cap_costs_almost_nothing() {
    // On the beliefs of a closed-loop episode, solve each MPC step from the same warm start
    // (zero) with the default cap of 20 iterations and with 200. The paper's planner ends on a
    // convergence test in ≥ 90% of the steps; for both planners the cost reached within 20
    // iterations is, in the median step, within 10⁻³ of one reference trace's price of the cost
    // reached with 200 (one reference trace costs α·τ = 10 with the defaults).
    use occtrack_core::geometry::OcclusionMode;
    use occtrack_planning::{PlanRequest, Planner, SqpPlanner};
    let scenario = Scenario::default();
    let price = scenario.planner.alpha * scenario.planner.reference_trace;
    for kind in [PlannerKind::Hausman2016, PlannerKind::Robust] {
        let beliefs = beliefs_of(&scenario, kind, 120);
        let make = |cap: usize| {
            let mut p = match kind {
                PlannerKind::Hausman2016 => SqpPlanner::new(&scenario, 3, OcclusionMode::Occluding),
                _ => SqpPlanner::robust(&scenario, 3),
            };
            p.solver.set_max_iterations(cap);
            p
        };
        let (mut gaps, mut converged) = (Vec::new(), 0);
        for (step, b) in beliefs.iter().enumerate().skip(10).step_by(3) {
            let capped = make(20).plan(&PlanRequest::new(b, step));
            let long = make(200).plan(&PlanRequest::new(b, step));
            gaps.push((capped.report.cost - long.report.cost) / price);
            converged += usize::from(capped.report.status == occtrack_planning::ExitStatus::Converged);
        }
        gaps.sort_by(f64::total_cmp);
        let median = gaps[gaps.len() / 2];
        let share = converged as f64 / gaps.len() as f64;
        eprintln!(
            "{kind}: converged within 20 iterations in {:.0}% of {} steps; cost gap to 200 iterations in reference traces: median {median:.2e}, max {:.2e}",
            100.0 * share,
            gaps.len(),
            gaps[gaps.len() - 1]
        );
        assert!(median <= 1e-3, "{kind}: median gap {median:e}");
        if kind == PlannerKind::Hausman2016 {
            assert!(share >= 0.9, "{kind}: converged in {share}");
        }
    }
}

#[test]
fn screening_leaves_a_large_team_episode_unchanged() {
    // MODEL.md §13.1: screening skips only pairs the propagation would skip, so ten
    // quadrotors (screened: 111 pairs) fly exactly the same episode with it off.
    let mut s = Scenario::default();
    s.team.count = 10;
    let strip = |e: &Episode| {
        e.records
            .iter()
            .map(|r| (r.estimate, r.quadrotors.clone(), r.controls.clone(), r.plan_cost.to_bits()))
            .collect::<Vec<_>>()
    };
    let on = episode(&s, PlannerKind::Robust, 25, 4);
    s.planner.screening = false;
    let off = episode(&s, PlannerKind::Robust, 25, 4);
    assert_eq!(strip(&on), strip(&off));
}

#[test]
fn one_target_written_as_a_targets_entry_flies_the_same_episode() {
    // [[targets]] with one entry equal to [target] + [trajectory] is the one-target scenario:
    // the same records bit for bit (the several-target code path reduces to the paper's).
    let mut scenario = Scenario::default();
    scenario.simulation.steps = 60;
    let mut listed = scenario.clone();
    listed.targets = vec![occtrack_core::settings::TargetSettings {
        trajectory: Some(scenario.trajectory.clone()),
        ..scenario.target.clone()
    }];
    let options = occtrack_sim::FlightOptions { timing: false, ..Default::default() };
    let (mut a, _, _) = occtrack_sim::fly(&scenario, PlannerKind::Robust, options, |_| {}).unwrap();
    let (mut b, _, _) = occtrack_sim::fly(&listed, PlannerKind::Robust, options, |_| {}).unwrap();
    // Wall times are the one thing that differs.
    for r in a.records.iter_mut().chain(b.records.iter_mut()) {
        r.plan_time = std::time::Duration::ZERO;
    }
    assert_eq!(a.records, b.records);
    assert_eq!(a.summary, b.summary);
}

#[test]
fn two_and_three_targets_are_all_tracked() {
    // `run --targets N`'s placement, 3 quadrotors, 300 steps (30 s): nobody collides, robust
    // loses no target, and with two targets each one's mean error stays below 0.2 m for robust
    // and the paper's planner (one target alone: ≈ 0.06–0.09 m; the paper's planner loses
    // target 0 for one step here, 0.51 m off, as it loses the one target more often than
    // robust does, docs/RESULTS.md). Three targets for three quadrotors are tracked (never lost) but
    // not to that accuracy: every quadrotor flies low over its target, none stays where the
    // global camera fixes the team, and the common translation drifts (docs/MODEL.md §11.9).
    // The summary's per-target metrics and GOSPA agree with the records.
    for (count, kind) in [(2, PlannerKind::Robust), (2, PlannerKind::Hausman2016), (3, PlannerKind::Robust)] {
        let mut scenario = Scenario::default().with_target_count(count);
        scenario.simulation.steps = 300;
        let options = occtrack_sim::FlightOptions { timing: false, ..Default::default() };
        let (e, _, _) = occtrack_sim::fly(&scenario, kind, options, |_| {}).unwrap();
        let s = &e.summary;
        assert_eq!(s.targets.len(), count);
        assert_eq!(s.collisions, 0, "{count} targets, {kind}");
        for (j, t) in s.targets.iter().enumerate() {
            assert!(kind != PlannerKind::Robust || !t.lost_target, "{count} targets, {kind}: target {j} lost {t:?}");
            assert!(count > 2 || t.mean_error_m < 0.2, "{count} targets, {kind}: target {j} {t:?}");
        }
        assert!(e.records.iter().all(|r| r.targets.len() == count));
        let mean: f64 = s.targets.iter().map(|t| t.mean_error_m).sum::<f64>() / count as f64;
        assert!((s.mean_error_m - mean).abs() < 1e-12, "the top level is the mean over the targets");
        // GOSPA per step is at most the root of the summed squared (cut-off) errors: the
        // labelled assignment is one candidate.
        let g = s.gospa_m.expect("several targets have a GOSPA");
        let labelled: f64 = e
            .records
            .iter()
            .map(|r| r.targets.iter().map(|t| t.error.min(scenario.simulation.lost_error).powi(2)).sum::<f64>().sqrt())
            .sum::<f64>()
            / e.records.len() as f64;
        assert!(g > 0.0 && g <= labelled + 1e-12, "GOSPA {g} vs labelled {labelled}");
        // Every target is measured.
        for j in 0..count {
            assert!(e.records.iter().filter(|r| r.targets[j].measurements > 0).count() > 150, "target {j} rarely seen");
        }
    }
}
