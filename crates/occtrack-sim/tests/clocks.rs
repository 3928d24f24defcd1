//! Cameras on their own clocks (docs/MODEL.md §3.2) in closed-loop episodes: on the tick they
//! are the paper's episode bit for bit; at their own rates and latencies every measurement is
//! captured when its clock says, reaches the filter a latency later, and the filter stays
//! consistent and on the target.

use occtrack_core::Scenario;
use occtrack_planning::{PlannerKind, build_planner};
use occtrack_sim::{Episode, EpisodeSpec, TargetPath, run_episode};

fn episode(scenario: &Scenario, kind: PlannerKind, steps: usize, seed: u64) -> Episode {
    let mut scenario = scenario.clone();
    scenario.simulation.steps = steps;
    scenario.simulation.seed = seed;
    let path = TargetPath::for_scenario(&scenario).unwrap();
    let spec = EpisodeSpec { log_measurements: true, timing: false, ..EpisodeSpec::from_scenario(&scenario, &path) };
    let mut planner = build_planner(kind, &scenario, scenario.team.count, seed).unwrap();
    run_episode(&spec, planner.as_mut(), |_| {}).unwrap()
}

/// Clocks at the tick rate (10 Hz with Δt = 0.1 s) and no latency go through the timeline and
/// give the records of the paper's clock, bit for bit (but for the bound, which the
/// asynchronous path does not advance, and the logs' clock columns).
#[test]
fn clocks_at_the_tick_rate_are_the_papers_episode() {
    let base = Scenario::default();
    let mut ticking = base.with_setting("sensor.rate_hz", "10").unwrap();
    ticking.cameras[0].rate_hz = Some(10.0);
    assert!(ticking.asynchronous());
    let (a, b) = (episode(&base, PlannerKind::Hausman2016, 80, 3), episode(&ticking, PlannerKind::Hausman2016, 80, 3));
    let mut fused = 0;
    for (x, y) in a.records.iter().zip(&b.records) {
        assert_eq!(x.controls, y.controls, "step {}", x.step);
        assert_eq!(x.quadrotor_estimates, y.quadrotor_estimates, "step {}", x.step);
        assert_eq!(x.estimate, y.estimate, "step {}", x.step);
        assert_eq!(x.target_trace.to_bits(), y.target_trace.to_bits(), "step {}", x.step);
        assert_eq!(x.measurements, y.measurements, "step {}", x.step);
        let (lx, ly) = (&x.measurement_log, &y.measurement_log);
        assert_eq!(lx.len(), ly.len());
        for (p, q) in lx.iter().zip(ly) {
            assert_eq!((p.pair, p.z, p.filter_variance), (q.pair, q.z, q.filter_variance));
            assert_eq!(q.clock, Some((x.time, x.time)), "captured and fused at the step's end");
        }
        fused += x.measurements;
    }
    assert!(fused > 80, "{fused} measurements: a vacuous pass");
}

/// A 7 Hz fixed camera with 0.25 s of latency and 30 Hz on-board cameras with 50 ms: each
/// logged measurement was captured on its clock, arrived its latency later, in the step it is
/// logged in, and is fused once; the target is never lost and the filter's NEES stays near the
/// target's dimension (2; the reference: a consistent filter's mean NEES is the dimension).
#[test]
fn own_rates_and_latencies() {
    let mut sc = Scenario::default().with_setting("sensor.rate_hz", "30").unwrap();
    sc = sc.with_setting("sensor.latency_s", "0.05").unwrap();
    sc.cameras[0].rate_hz = Some(7.0);
    sc.cameras[0].latency_s = 0.25;
    let sc = sc.validated().unwrap();
    let steps = 300;
    let e = episode(&sc, PlannerKind::Hausman2016, steps, 4);
    let dt = sc.world.dt;
    let (mut camera, mut onboard) = (0, 0);
    for r in &e.records {
        let (start, end) = (r.step as f64 * dt, (r.step + 1) as f64 * dt);
        for m in &r.measurement_log {
            let (captured, arrived) = m.clock.expect("a clock on every measurement");
            assert!(arrived > start - 1e-9 && arrived <= end + 1e-9, "step {}: arrived {arrived}", r.step);
            let (rate, latency) = match m.pair.observer {
                occtrack_core::model::Observer::Camera(_) => {
                    camera += 1;
                    (7.0, 0.25)
                }
                occtrack_core::model::Observer::Quadrotor(_) => {
                    onboard += 1;
                    (30.0, 0.05)
                }
            };
            let j = captured * rate;
            assert!((j - j.round()).abs() < 1e-6, "captured at {captured} s, not on a {rate} Hz clock");
            assert!((arrived - captured - latency).abs() < 1e-12);
            assert!(m.filter_variance > 0.0);
        }
    }
    // Camera 0 sees the target most of the time: about 7 captures a second reach the filter,
    // fewer than the 10 a second of the paper's clock; the on-board cameras 30 a second each
    // when they see something.
    let seconds = steps as f64 * dt;
    assert!(camera as f64 <= 7.0 * seconds * 4.0 + 1.0, "{camera} camera measurements");
    assert!(camera as f64 > 7.0 * seconds * 0.5, "{camera} camera measurements");
    assert!(onboard as f64 > 30.0 * seconds * 0.5, "{onboard} on-board measurements");
    assert!(!e.summary.lost_target, "{:?}", e.summary);
    assert!(e.summary.mean_error_m < 0.2, "{}", e.summary.mean_error_m);
    let nees = e.summary.mean_target_nees;
    assert!(nees > 0.5 && nees < 6.0, "mean NEES {nees}");
    assert!(e.summary.rmse_bound_m.is_none(), "the bound is not advanced on own clocks");
}

/// Latency costs accuracy: the same clocks with 0.5 s of latency on every camera give a larger
/// error than with none (the planner and the errors see a belief half a second old).
#[test]
fn latency_costs_accuracy() {
    let clocked = |latency: &str| {
        let mut sc = Scenario::default().with_setting("sensor.rate_hz", "20").unwrap();
        sc = sc.with_setting("sensor.latency_s", latency).unwrap();
        sc.cameras[0].rate_hz = Some(20.0);
        sc.cameras[0].latency_s = latency.parse().unwrap();
        sc.validated().unwrap()
    };
    let (fresh, stale) = (clocked("0"), clocked("0.5"));
    let mut worse = 0;
    for seed in 0..3 {
        let a = episode(&fresh, PlannerKind::Hausman2016, 200, seed).summary.mean_error_m;
        let b = episode(&stale, PlannerKind::Hausman2016, 200, seed).summary.mean_error_m;
        worse += usize::from(b > a);
    }
    assert_eq!(worse, 3, "half a second of latency should cost accuracy on every seed");
}

#[test]
fn bad_clocks_are_refused_with_the_field() {
    let e = Scenario::default().with_setting("sensor.rate_hz", "0").unwrap_err();
    assert!(e.to_string().contains("sensor.rate_hz"), "{e}");
    let e = Scenario::default().with_setting("sensor.latency_s", "-1").unwrap_err();
    assert!(e.to_string().contains("sensor.latency_s"), "{e}");
    let mut sc = Scenario::default();
    sc.cameras[0].latency_s = 100.0;
    let e = sc.validated().unwrap_err();
    assert!(e.to_string().contains("cameras[0].latency_s"), "{e}");
    let e = Scenario::default()
        .with_setting("sensor.latency_s", "0.1")
        .unwrap()
        .with_setting("sensor.labelled", "false")
        .unwrap_err();
    assert!(e.to_string().contains("sensor.labelled"), "{e}");
}
