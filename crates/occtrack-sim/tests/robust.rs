//! Regression tests for each ingredient of the `robust` planner: on seeds where the ablation of
//! `occtrack paper` showed robust keeping the target and robust without the ingredient losing
//! it, robust must keep it in every run, and robust without the ingredient must lose it in most.
//! Each test fails if its ingredient stops doing its job (or is removed).

use occtrack_core::Scenario;
use occtrack_core::settings::TrajectoryKind;
use occtrack_planning::{PlannerKind, build_planner};
use occtrack_sim::{EpisodeSpec, TargetPath, run_episode};

/// Whether robust lost the target in the 400-step episode of `scenario` with `seed`.
fn lost(scenario: &Scenario, seed: u64) -> bool {
    let mut s = scenario.clone();
    s.simulation.seed = seed;
    let path = TargetPath::for_scenario(&s).unwrap();
    let spec = EpisodeSpec { timing: false, ..EpisodeSpec::from_scenario(&s, &path) };
    let mut planner = build_planner(PlannerKind::Robust, &s, s.team.count, seed).unwrap();
    run_episode(&spec, planner.as_mut(), |_| {}).unwrap().summary.lost_target
}

fn narrow(kind: TrajectoryKind) -> Scenario {
    let mut s = Scenario::default();
    s.sensor.fov_x_deg = 30.0;
    s.sensor.fov_y_deg = 24.0;
    s.trajectory.kind = kind;
    s
}

/// Runs the seeds on two threads; returns (robust's lost runs, the changed planner's).
fn compare(with: &Scenario, without: &Scenario, seeds: &[u64]) -> (usize, usize) {
    std::thread::scope(|sc| {
        let a = sc.spawn(|| seeds.iter().filter(|&&k| lost(with, k)).count());
        let b = sc.spawn(|| seeds.iter().filter(|&&k| lost(without, k)).count());
        (a.join().unwrap(), b.join().unwrap())
    })
}

#[test]
fn the_coverage_term_keeps_the_target_in_narrow_cameras() {
    let with = narrow(TrajectoryKind::FigureEight);
    let mut without = with.clone();
    without.robust.coverage_weight = 0.0;
    let seeds = [0, 6, 7, 9];
    let (a, b) = compare(&with, &without, &seeds);
    assert_eq!(a, 0, "robust lost the target in {a} of {} runs", seeds.len());
    assert!(b * 2 >= seeds.len(), "without the coverage term only {b} of {} runs lost the target", seeds.len());
}

#[test]
fn uncertainty_aware_availability_keeps_the_target_in_narrow_cameras() {
    let with = narrow(TrajectoryKind::RandomWalk);
    let mut without = with.clone();
    without.robust.uncertain_availability = false;
    let seeds = [1, 5, 7, 9];
    let (a, b) = compare(&with, &without, &seeds);
    assert_eq!(a, 0, "robust lost the target in {a} of {} runs", seeds.len());
    assert!(b * 2 >= seeds.len(), "without uncertainty-aware availability only {b} of {} runs lost it", seeds.len());
}

#[test]
fn the_smaller_effort_weight_keeps_up_with_turns() {
    let with = narrow(TrajectoryKind::Spiral);
    let mut without = with.clone();
    without.robust.effort_scale = 1.0;
    let seeds = [0, 4, 5, 6];
    let (a, b) = compare(&with, &without, &seeds);
    assert_eq!(a, 0, "robust lost the target in {a} of {} runs", seeds.len());
    assert!(b * 2 >= seeds.len(), "with the paper's effort weight only {b} of {} runs lost it", seeds.len());
}
