//! The live ROS 2 nodes (feature `ros2`): the tracker and the simulator closing the loop over
//! Zenoh on loopback (the simulator's session is the router) give `occtrack run`'s records bit
//! for bit, for the paper's robots and for robots that lag.
#![cfg(feature = "ros2")]

use std::time::Duration;

use occtrack_core::Scenario;
use occtrack_planning::PlannerKind;
use occtrack_ros::live::nodes::{LiveOptions, check_live, run_simulator, run_tracker};
use occtrack_ros::live::{Ros2Error, Ros2Options};
use occtrack_sim::{FlightOptions, fly};

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

/// Flies `scenario` for `steps` over ROS 2 and as `occtrack run` does; every record must be
/// equal to the last bit.
fn loop_equals_run(scenario: &Scenario, kind: PlannerKind, steps: usize) {
    let scenario = Scenario {
        simulation: occtrack_core::settings::SimulationSettings { steps, ..scenario.simulation.clone() },
        ..scenario.clone()
    };
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let options = LiveOptions { steps, timeout: Duration::from_secs(60), ..LiveOptions::default() };
    let router = Ros2Options { listen: vec![endpoint.clone()], connect: vec![], router: true, domain: 17 };
    let peer = Ros2Options { connect: vec![endpoint], domain: 17, ..Ros2Options::default() };
    let (sim, tracker) = std::thread::scope(|s| {
        let sim = s.spawn(|| run_simulator(&router, &scenario, &options, |_| {}));
        // The tracker starts after the simulator has had time to listen (it retries the
        // connection otherwise; either order works, this one keeps the test quick).
        std::thread::sleep(Duration::from_millis(300));
        let tracker = run_tracker(&peer, &scenario, kind, &options, |_| {});
        (sim.join().expect("the simulator thread"), tracker)
    });
    let (sim, tracker) = (sim.expect("the simulator"), tracker.expect("the tracker"));
    let (episode, _, _) =
        fly(&scenario, kind, FlightOptions { timing: false, ..FlightOptions::default() }, |_| {}).unwrap();
    assert_eq!(sim.steps.len(), steps);
    assert_eq!(tracker.replay.steps.len(), steps);
    assert_eq!(sim.missed_ticks, 0);
    assert_eq!(tracker.replay.unused_measurements, 0);
    let mut fused = 0;
    for ((r, s), t) in episode.records.iter().zip(&sim.steps).zip(&tracker.replay.steps) {
        let k = r.step;
        assert_eq!(t.controls, r.controls, "step {k}: the commands");
        assert_eq!(s.commands, r.controls, "step {k}: the commands the simulator received");
        assert_eq!(s.flown, r.flown, "step {k}: the velocities flown");
        assert_eq!(tracker.flown[k], r.flown, "step {k}: the velocities the tracker predicted with");
        assert_eq!(s.quadrotors, r.quadrotors, "step {k}: the truth");
        assert_eq!(s.targets[0], r.target, "step {k}: the target");
        assert_eq!(t.quadrotor_estimates, r.quadrotor_estimates, "step {k}: the quadrotors' estimates");
        assert_eq!(t.target_estimates[0], r.estimate, "step {k}: the target's estimate");
        assert_eq!(t.target_traces[0].to_bits(), r.target_trace.to_bits(), "step {k}: the target's trace");
        assert_eq!(t.measurements, r.measurements, "step {k}: the measurements fused");
        assert_eq!(t.time_s, r.time, "step {k}: the stamp");
        assert_eq!(t.quadrotor_truth, r.quadrotors.iter().map(|p| Some(*p)).collect::<Vec<_>>(), "step {k}");
        fused += t.measurements;
    }
    // Guards against a vacuous pass: the team moved and measured.
    assert!(fused > steps, "{fused} measurements in {steps} steps");
    let last = episode.records.last().unwrap();
    assert!((last.quadrotors[0] - scenario.team.initial_positions()[0]).norm() > 0.1);
}

#[test]
fn ros2_loop_is_the_run() {
    loop_equals_run(&Scenario::default(), PlannerKind::Robust, 60);
}

#[test]
fn ros2_loop_with_lagging_robots_is_the_run() {
    let scenario = Scenario::default()
        .with_setting("quadrotor.dynamics", "first-order")
        .unwrap()
        .with_setting("quadrotor.latency_steps", "1")
        .unwrap();
    loop_equals_run(&scenario, PlannerKind::Hausman2016, 40);
}

#[test]
fn live_nodes_refuse_what_they_cannot_fly() {
    let unlabelled = Scenario::default().with_setting("sensor.labelled", "false").unwrap();
    let e = check_live(&unlabelled, None).unwrap_err();
    assert!(matches!(e, Ros2Error::Unsupported(_)) && e.to_string().contains("sensor.labelled"), "{e}");
    let e = check_live(&Scenario::default(), Some(PlannerKind::Clairvoyant)).unwrap_err();
    assert!(e.to_string().contains("clairvoyant"), "{e}");
    assert!(check_live(&Scenario::default(), Some(PlannerKind::Robust)).is_ok());
}

/// A tracker with nobody publishing `/clock` gives up after its timeout with an error that
/// says what it waited for.
#[test]
fn a_tracker_alone_says_what_it_waits_for() {
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let router = Ros2Options { listen: vec![endpoint], connect: vec![], router: true, domain: 18 };
    let options = LiveOptions { steps: 5, timeout: Duration::from_millis(800), ..LiveOptions::default() };
    let e = run_tracker(&router, &Scenario::default(), PlannerKind::Hausman2016, &options, |_| {}).unwrap_err();
    assert!(matches!(e, Ros2Error::Silent { step: 0, .. }), "{e}");
    assert!(e.to_string().contains("/clock"), "{e}");
}
