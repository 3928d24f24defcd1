//! Regression tests for each ingredient of the `robust` planner: on seeds where the ablation of
//! `occtrack paper --no-timing` (seeds 0–9 of each trajectory) showed robust keeping the target and robust without the
//! ingredient losing it, robust must keep it in every run, and robust without the ingredient
//! must lose it in most; the smaller effort weight, which pays in accuracy, must lower the error.
//! Each test fails if its ingredient stops doing its job (or is removed). The anchor's test
//! compares its threshold with the earlier one on a long run instead.

use occtrack_core::Scenario;
use occtrack_core::settings::TrajectoryKind;
use occtrack_planning::{PlannerKind, build_planner};
use occtrack_sim::{EpisodeSpec, TargetPath, run_episode};

/// The summary of robust's 400-step episode of `scenario` with `seed`.
fn episode(scenario: &Scenario, seed: u64) -> occtrack_sim::EpisodeSummary {
    let mut s = scenario.clone();
    s.simulation.seed = seed;
    let path = TargetPath::for_scenario(&s).unwrap();
    let spec = EpisodeSpec { timing: false, ..EpisodeSpec::from_scenario(&s, &path) };
    let mut planner = build_planner(PlannerKind::Robust, &s, s.team.count, seed).unwrap();
    run_episode(&spec, planner.as_mut(), |_| {}).unwrap().summary
}

/// Whether robust lost the target in the 400-step episode of `scenario` with `seed`.
fn lost(scenario: &Scenario, seed: u64) -> bool {
    episode(scenario, seed).lost_target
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

/// (robust's, the changed planner's) lost runs over `cases` of (trajectory, seed) in narrow
/// cameras, the changed planner being robust with `change` applied.
///
/// The cases are runs that the ablation of `occtrack paper --no-timing` found lost
/// by the changed planner and kept by robust. Uncertainty-aware availability is compared with
/// the reach term off on the ablated side: the reach term rescues some of its runs on its own.
fn compare_cases(cases: &[(TrajectoryKind, u64)], change: impl Fn(&mut Scenario)) -> (usize, usize) {
    let (mut a, mut b) = (0, 0);
    for &(kind, seed) in cases {
        let with = narrow(kind);
        let mut without = with.clone();
        change(&mut without);
        let (x, y) = compare(&with, &without, &[seed]);
        a += x;
        b += y;
    }
    (a, b)
}

#[test]
fn footprint_aware_availability_keeps_the_target_in_narrow_cameras() {
    use TrajectoryKind::*;
    let cases = [(FigureEight, 9), (Spiral, 6), (Spiral, 7), (Spiral, 8), (RandomWalk, 6), (RandomWalk, 7)];
    let (a, b) = compare_cases(&cases, |s| s.robust.footprint_availability = false);
    assert_eq!(a, 0, "robust lost the target in {a} of {} runs", cases.len());
    assert!(b * 2 >= cases.len(), "without footprint-aware availability only {b} of {} runs lost it", cases.len());
}

#[test]
fn uncertainty_aware_availability_keeps_the_target_in_narrow_cameras() {
    use TrajectoryKind::*;
    let cases = [(Spiral, 3), (Spiral, 4), (Spiral, 5), (RandomWalk, 0), (RandomWalk, 4), (RandomWalk, 5)];
    let (a, b) = compare_cases(&cases, |s| {
        s.robust.uncertain_availability = false;
        s.robust.reach_weight = 0.0;
    });
    assert_eq!(a, 0, "robust lost the target in {a} of {} runs", cases.len());
    assert!(b * 2 >= cases.len(), "without uncertainty-aware availability only {b} of {} runs lost it", cases.len());
}

#[test]
fn the_reach_term_keeps_the_target_in_narrow_cameras() {
    // Narrow cameras, seeds 0–9 of each trajectory, in the ablation: robust lost the target in 0
    // of 30 runs, robust without the reach term in 5 (spiral seeds 1, 3, 4, 7, 9).
    use TrajectoryKind::*;
    let cases = [(Spiral, 1), (Spiral, 3), (Spiral, 7)];
    let (a, b) = compare_cases(&cases, |s| s.robust.reach_weight = 0.0);
    assert_eq!(a, 0, "robust lost the target in {a} of {} runs", cases.len());
    assert!(b >= 2, "without the reach term only {b} of {} runs lost it", cases.len());
}

#[test]
fn three_step_blocks_keep_the_target_in_narrow_cameras() {
    // Narrow cameras, robust with one control per step and without the search for a lost target
    // (it rescues such runs on its own), seeds 0–39 of each trajectory (`occtrack sweep`,
    // 2026-12-25): 9 of 120 runs lost the target, the spiral's seeds 6, 24 and 29 among them
    // (2.4, 0.7 and 0.7 s); robust with 3-step blocks lost none of these three (it lost other
    // spiral seeds: 9 of seeds 0–49, none for more than 2.5 s, MODEL.md §11.6 item 5).
    use TrajectoryKind::*;
    let cases = [(Spiral, 6), (Spiral, 24), (Spiral, 29)];
    assert_eq!(Scenario::default().robust.block_steps, 3);
    let (a, b) = compare_cases(&cases, |s| {
        s.robust.block_steps = 1;
        s.robust.search_coverage = 0.0;
    });
    assert_eq!(a, 0, "robust lost the target in {a} of {} runs", cases.len());
    assert!(b >= 2, "with one control per step only {b} of {} runs lost it", cases.len());
}

#[test]
fn the_smaller_effort_weight_lowers_the_error() {
    // Default cameras, figure eight, seeds 0–4: the ablation measured robust's mean error below
    // the paper's effort weight's on each of them (0.074 against 0.088 m on average).
    let with = Scenario::default();
    let mut without = with.clone();
    without.robust.effort_scale = 1.0;
    let seeds = [0, 1, 2, 3, 4];
    let (a, b): (Vec<f64>, Vec<f64>) = std::thread::scope(|sc| {
        let a = sc.spawn(|| seeds.iter().map(|&k| episode(&with, k).mean_error_m).collect());
        let b = sc.spawn(|| seeds.iter().map(|&k| episode(&without, k).mean_error_m).collect());
        (a.join().unwrap(), b.join().unwrap())
    });
    let lower = a.iter().zip(&b).filter(|(x, y)| x < y).count();
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    assert!(lower >= 4 && mean(&a) < mean(&b), "robust {a:?} vs the paper's effort weight {b:?}");
}

#[test]
fn the_search_finds_a_lost_target_again() {
    // Narrow cameras, seeds 0–49 of the spiral and the random walk (`occtrack sweep`,
    // 2026-12-25): without the search the spiral's seed 15 lost the target for 13.8 s (the
    // longest loss of the 100 runs; 16.7 s lost over them); with it (`robust.search_coverage`
    // 0.7) for 2.5 s, and no run for longer (5.4 s over the 100 runs, docs/MODEL.md §11.6
    // item 7). Asserted on that seed: at least 10 s without the search, at most 3 s with it.
    use TrajectoryKind::*;
    assert!(Scenario::default().robust.search_coverage > 0.0);
    let longest = |search: bool| -> f64 {
        let mut s = narrow(Spiral);
        if !search {
            s.robust.search_coverage = 0.0;
        }
        episode(&s, 15).longest_lost_s
    };
    let (a, b) = std::thread::scope(|sc| {
        let a = sc.spawn(|| longest(true));
        let b = sc.spawn(|| longest(false));
        (a.join().unwrap(), b.join().unwrap())
    });
    assert!(a <= 3.0, "with the search, the longest loss {a} s");
    assert!(b >= 10.0, "without it, the longest loss only {b} s");
}

#[test]
fn the_anchor_keeps_a_quadrotor_near_the_camera_on_long_runs() {
    // Over 120-s episodes (seeds 0–5 of each default trajectory, 2026-12-23) the team of three
    // flies at about 0.45 / 1.1 / 2.2 m; the top quadrotor, 1.8 m under the global camera, is
    // the one that camera fixes well (σ ≈ 0.3 m against 0.8 m from 1.2 m up), and through it
    // the team's common translation. Its altitude hardly changes the 0.6-s look-ahead's cost
    // (the target's trace at its end moves by about 10⁻³ of itself between climbing and sinking at
    // 0.15 m/s: the `top_altitude` example), so with the anchor's earlier threshold of 0.1 m it
    // sinks below 1.6 m: after 20 s of spiral seeds 1 and 2 in 70 % and 79 % of the steps, and
    // with the threshold at 0.06 m in 8 % and 21 % (seeds 0–5: 0–21 %), at mean errors after 20 s
    // of 0.061 and 0.064 m against 0.069 and 0.066 m (2026-12-25; docs/MODEL.md §11.6 item 8).
    // Asserted on both seeds: at most a third of the low steps of the 0.1-m threshold, and a
    // lower mean error after 20 s.
    let run = |seed: u64, anchor_std: f64| -> (f64, f64) {
        let mut s = Scenario::default();
        s.trajectory.kind = TrajectoryKind::Spiral;
        s.simulation.seed = seed;
        s.simulation.steps = 1200;
        s.robust.anchor_std = anchor_std;
        let path = TargetPath::for_scenario(&s).unwrap();
        let spec = EpisodeSpec { timing: false, ..EpisodeSpec::from_scenario(&s, &path) };
        let mut planner = build_planner(PlannerKind::Robust, &s, s.team.count, 2).unwrap();
        let (mut low, mut late, mut error) = (0usize, 0usize, 0.0);
        run_episode(&spec, planner.as_mut(), |r| {
            if r.time > 20.0 {
                let top = r.quadrotors.iter().map(|p| p.z).fold(f64::MIN, f64::max);
                late += 1;
                low += usize::from(top < 1.6);
                error += r.error;
            }
        })
        .unwrap();
        (low as f64 / late as f64, error / late as f64)
    };
    let default = Scenario::default().robust.anchor_std;
    for seed in [1, 2] {
        let ((low, error), (low_before, error_before)) = std::thread::scope(|sc| {
            let a = sc.spawn(|| run(seed, default));
            let b = sc.spawn(|| run(seed, 0.1));
            (a.join().unwrap(), b.join().unwrap())
        });
        assert!(
            3.0 * low <= low_before,
            "seed {seed}: the top quadrotor below 1.6 m in {:.0}% of the steps after 20 s, with the 0.1-m threshold {:.0}%",
            100.0 * low,
            100.0 * low_before
        );
        assert!(
            error < error_before,
            "seed {seed}: mean error after 20 s {error:.4} m, with the 0.1-m threshold {error_before:.4} m"
        );
    }
}
