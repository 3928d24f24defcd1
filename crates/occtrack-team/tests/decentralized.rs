//! Decentralized tracking in one process (docs/MODEL.md §15): equivalence with the centralized
//! filter, faults, and bad messages.

use nalgebra::Vector3;
use occtrack_core::Scenario;
use occtrack_core::estimation::{Belief, JointEkf};
use occtrack_core::model::JointModel;
use occtrack_core::settings::KillSettings;
use occtrack_planning::PlannerKind;
use occtrack_sim::TargetPath;
use occtrack_team::message::Sender;
use occtrack_team::{Key, ReplayEstimator, TeamEpisode, TeamSpec, run_in_process};

fn scenario(n: usize, steps: usize, seed: u64) -> Scenario {
    let mut s = Scenario::default();
    s.team.count = n;
    s.simulation.steps = steps;
    s.simulation.seed = seed;
    s
}

fn run(s: &Scenario, keep: bool) -> TeamEpisode {
    run_with(s, keep, PlannerKind::Robust)
}

fn run_with(s: &Scenario, keep: bool, planner: PlannerKind) -> TeamEpisode {
    let path = TargetPath::for_scenario(s).unwrap();
    let spec = TeamSpec { keep_beliefs: keep, planner, ..TeamSpec::from_scenario(s, &path) };
    run_in_process(&spec).unwrap()
}

#[test]
fn with_every_message_delivered_each_agent_equals_the_centralized_filter() {
    // The centralized joint EKF re-run on the world's log (every executed control, every
    // measurement in the canonical pair order): every agent's belief after every step equals it
    // to 1e-9 (mean and covariance, largest absolute difference).
    for (n, planner) in [(3, PlannerKind::Robust), (4, PlannerKind::Hausman2016)] {
        let s = scenario(n, 40, 5);
        let ep = run_with(&s, true, planner);
        let mut ekf = JointEkf::new(JointModel::new(&s, n));
        let mut central: Belief = ep.initial_belief.clone();
        let mut measured = 0;
        for (k, r) in ep.records.iter().enumerate() {
            ekf.predict(&mut central, &r.controls).unwrap();
            ekf.update_all(&mut central, &r.log).unwrap();
            measured += r.log.len();
            for (i, beliefs) in ep.beliefs.iter().enumerate() {
                let b = &beliefs[k];
                let dm = (&b.mean - &central.mean).amax();
                let dc = (&b.cov - &central.cov).amax();
                assert!(dm <= 1e-9 && dc <= 1e-9, "{planner:?}, agent {i}, step {k}: mean {dm:e}, covariance {dc:e}");
            }
        }
        assert!(measured > 40, "the run must measure ({measured})");
        assert!(ep.summary.dropped == 0 && ep.summary.replayed_steps == 0 && ep.summary.decode_errors == 0);
        assert!(!ep.summary.lost_target && ep.summary.collisions == 0, "{:?}", ep.summary);
    }
}

#[test]
fn the_same_seed_gives_the_same_run() {
    let mut s = scenario(3, 30, 2);
    s.communication.drop = 0.3;
    let (a, mut b) = (run(&s, false), run(&s, false));
    assert_eq!(a.records, b.records);
    // Everything but the wall times.
    assert!(a.summary.plan_time_ms.is_some());
    b.summary.plan_time_ms = a.summary.plan_time_ms;
    assert_eq!(a.summary, b.summary);
}

#[test]
fn late_data_replayed_in_the_window_give_the_in_order_belief() {
    // Out-of-sequence handling: the same data given step by step in order, and given with every
    // other step's controls and measurements three steps late, end in the same belief once all
    // have arrived (bit for bit: the replay applies the same operations in the same order).
    let s = scenario(3, 20, 9);
    let ep = run(&s, true);
    let n = 3;
    let mut in_order = ReplayEstimator::new(&s, n, ep.initial_belief.clone(), 8);
    let mut late = ReplayEstimator::new(&s, n, ep.initial_belief.clone(), 8);
    let zero = vec![Vector3::zeros(); n];
    for (k, r) in ep.records.iter().enumerate() {
        for est in [&mut in_order, &mut late] {
            est.open_step(k, zero.clone());
        }
        for (j, u) in r.controls.iter().enumerate() {
            in_order.add_control(k, j, *u);
        }
        for m in &r.log {
            in_order.add_measurement(k, m);
        }
        in_order.refresh().unwrap();
        let give = |est: &mut ReplayEstimator, k: usize| {
            for (j, u) in ep.records[k].controls.iter().enumerate() {
                assert!(est.add_control(k, j, *u));
            }
            for m in &ep.records[k].log {
                assert!(est.add_measurement(k, m));
            }
        };
        if k % 2 == 0 {
            give(&mut late, k);
        }
        if k >= 3 && (k - 3) % 2 == 1 {
            give(&mut late, k - 3);
        }
        late.refresh().unwrap();
    }
    // The last odd step's data (17 or 19) arrive now.
    let last = ep.records.len() - 1;
    for k in [last - 2, last].into_iter().filter(|k| k % 2 == 1) {
        for (j, u) in ep.records[k].controls.iter().enumerate() {
            late.add_control(k, j, *u);
        }
        for m in &ep.records[k].log {
            late.add_measurement(k, m);
        }
    }
    late.refresh().unwrap();
    assert!(late.stats().replayed_steps > 10, "{:?}", late.stats());
    assert_eq!(late.belief().mean, in_order.belief().mean);
    assert_eq!(late.belief().cov, in_order.belief().cov);
    // Data older than the window are refused and counted.
    assert!(!late.add_control(0, 0, Vector3::zeros()));
    assert_eq!(late.stats().too_late, 1);
}

#[test]
fn thirty_percent_drops_keep_the_team_consistent_and_tracking() {
    // 30 % of the shares lost at every receiver: the replay window recovers most (each share
    // repeats the last steps), unknown controls inflate the belief, and the team keeps the
    // target with a consistent filter and no collision.
    let mut s = scenario(3, 150, 4);
    s.communication.drop = 0.3;
    let lossy = run(&s, false);
    let clean = run(&scenario(3, 150, 4), false);
    let sum = &lossy.summary;
    assert!(sum.dropped > 100, "{sum:?}");
    assert!(!sum.lost_target && sum.collisions == 0, "{sum:?}");
    assert!((0.3..6.0).contains(&sum.mean_target_nees), "NEES {}", sum.mean_target_nees);
    assert!(
        sum.mean_error_m <= 1.5 * clean.summary.mean_error_m,
        "{} vs {}",
        sum.mean_error_m,
        clean.summary.mean_error_m
    );
}

#[test]
fn delayed_shares_are_replayed() {
    let mut s = scenario(3, 60, 6);
    s.communication.delay_steps = 2;
    let ep = run(&s, false);
    let sum = &ep.summary;
    assert!(sum.delayed > 100 && sum.replayed_steps > 100 && sum.too_late == 0, "{sum:?}");
    assert!(!sum.lost_target && sum.collisions == 0, "{sum:?}");
}

#[test]
fn a_killed_agent_leaves_its_body_and_the_others_keep_tracking() {
    let mut s = scenario(3, 120, 8);
    s.communication.kill = vec![KillSettings { quadrotor: 1, step: 30, restart: None }];
    let ep = run(&s, false);
    assert!(ep.records[29].alive == 3 && ep.records[30].alive == 2);
    // The body stays: hovering, it moves only by motion noise.
    let (a, b) = (ep.records[40].quadrotors[1], ep.records[119].quadrotors[1]);
    assert!((a - b).norm() < 0.5, "drifted {:.3} m", (a - b).norm());
    assert!(ep.records[119].reports[1].is_none() && ep.records[119].reports[0].is_some());
    assert!(!ep.summary.lost_target && ep.summary.collisions == 0, "{:?}", ep.summary);
}

/// Largest absolute difference of two beliefs (mean and covariance).
fn belief_gap(a: &Belief, b: &Belief) -> f64 {
    (&a.mean - &b.mean).amax().max((&a.cov - &b.cov).amax())
}

/// Agent `i`'s belief after `step`, if it fused that step.
fn belief_at(ep: &TeamEpisode, i: usize, step: usize) -> Option<&Belief> {
    let steps = &ep.belief_steps[i];
    steps.iter().position(|&s| s == step).map(|k| &ep.beliefs[i][k])
}

#[test]
fn a_restarted_agent_rejoins_from_its_sponsor_and_equals_it_bit_for_bit() {
    // Quadrotor 1 is killed at step 20 and restarted, with no memory, at step 40. Its sponsor
    // (quadrotor 0, the lowest that shared step 39) sends it its replay window; replaying it,
    // and with every message delivered from then on, agent 1's belief equals agent 0's after
    // every step from 40 on, bit for bit. Before the kill they were equal too (both equal the
    // centralized filter); while it was down, agent 1 fused nothing.
    let mut s = scenario(3, 80, 4);
    s.communication.kill = vec![KillSettings { quadrotor: 1, step: 20, restart: Some(40) }];
    let ep = run(&s, true);
    let a = &ep.agents[1];
    assert!(a.rejoins == 1 && a.rejoins_from_prior == 0, "{a:?}");
    assert!(ep.records[19].alive == 3 && ep.records[20].alive == 2 && ep.records[39].alive == 2);
    assert!(ep.records[40].alive == 3 && ep.records[79].alive == 3);
    assert!(ep.records[30].reports[1].is_none() && ep.records[40].reports[1].is_some());
    // Killed at tick 20, it never fused step 19 (fused at the start of step 20).
    for k in 19..40 {
        assert!(belief_at(&ep, 1, k).is_none(), "agent 1 fused step {k} while down");
    }
    for k in (0..19).chain(40..80) {
        let (b0, b1) = (belief_at(&ep, 0, k).unwrap(), belief_at(&ep, 1, k).unwrap());
        assert_eq!(belief_gap(b0, b1), 0.0, "step {k}");
        assert!(belief_gap(b1, belief_at(&ep, 2, k).unwrap()) == 0.0, "step {k}: agents 1 and 2");
    }
    // Not vacuous: the belief it rejoined with is far from the common prior it would have
    // without the snapshot.
    assert!(belief_gap(belief_at(&ep, 1, 40).unwrap(), &ep.initial_belief) > 0.1);
    assert!(!ep.summary.lost_target && ep.summary.collisions == 0, "{:?}", ep.summary);
}

#[test]
fn a_restart_under_drops_keeps_tracking_and_one_with_no_one_to_ask_starts_from_the_prior() {
    // 30 % drops: the rejoined agent keeps the target and stays consistent.
    let mut s = scenario(4, 160, 6);
    s.communication.drop = 0.3;
    s.communication.kill = vec![KillSettings { quadrotor: 2, step: 30, restart: Some(60) }];
    let ep = run(&s, false);
    assert_eq!(ep.agents[2].rejoins, 1);
    assert!(ep.records[100].reports[2].is_some());
    let sum = &ep.summary;
    assert!(!sum.lost_target && sum.collisions == 0, "{sum:?}");
    assert!(sum.mean_target_nees > 0.5 && sum.mean_target_nees < 6.0, "{sum:?}");
    // Quadrotor 0 is gone for good at step 10, quadrotor 1 restarts at 30: no quadrotor shared
    // step 29, so there is no sponsor and it starts again from the common prior, and the run
    // goes on to the end instead of stalling.
    let mut s = scenario(2, 60, 6);
    s.communication.kill = vec![
        KillSettings { quadrotor: 0, step: 10, restart: None },
        KillSettings { quadrotor: 1, step: 20, restart: Some(30) },
    ];
    let ep = run(&s, false);
    assert!(ep.agents[1].rejoins == 1 && ep.agents[1].rejoins_from_prior == 1, "{:?}", ep.agents[1]);
    assert!(ep.records[25].alive == 0 && ep.records[59].alive == 1 && ep.records[59].reports[1].is_some());
}

#[test]
fn a_sponsor_killed_at_the_restart_step_is_passed_over() {
    // Quadrotor 0, the lowest that shared step 39, is killed at tick 40, when quadrotor 1
    // rejoins: the tick names quadrotor 2 the sponsor instead (with 0 as sponsor the joiner
    // would wait for a snapshot that never comes, and the run would stall).
    let mut s = scenario(3, 70, 5);
    s.communication.kill = vec![
        KillSettings { quadrotor: 0, step: 40, restart: None },
        KillSettings { quadrotor: 1, step: 20, restart: Some(40) },
    ];
    let ep = run(&s, true);
    assert!(ep.agents[1].rejoins == 1 && ep.agents[1].rejoins_from_prior == 0, "{:?}", ep.agents[1]);
    for k in 40..70 {
        assert_eq!(belief_gap(belief_at(&ep, 1, k).unwrap(), belief_at(&ep, 2, k).unwrap()), 0.0, "step {k}");
    }
    assert!(ep.records[69].alive == 2 && !ep.summary.lost_target, "{:?}", ep.summary);
}

#[test]
fn kill_settings_are_checked() {
    let mut s = scenario(3, 50, 1);
    s.communication.kill = vec![KillSettings { quadrotor: 1, step: 20, restart: Some(20) }];
    let e = s.clone().validated().unwrap_err().to_string();
    assert!(e.contains("communication.kill[0].restart"), "{e}");
    s.communication.kill = vec![
        KillSettings { quadrotor: 1, step: 20, restart: None },
        KillSettings { quadrotor: 1, step: 30, restart: None },
    ];
    let e = s.validated().unwrap_err().to_string();
    assert!(e.contains("communication.kill[1].quadrotor"), "{e}");
}

#[test]
fn a_gone_agents_body_is_known_to_hover_and_ten_quadrotors_keep_the_target() {
    // Quadrotor 1 of 10 is killed at step 50. The ticks list it as hovered, so every agent
    // knows its control (zero) and its position uncertainty grows by motion noise only: while
    // it is unobserved, the trace of its position block grows by 3 (σ_v Δt)² per step at most
    // (the process noise; measurements only shrink it). Treated as an unknown control, it would
    // grow by 3 (u_max Δt)²/3 = 0.01 m² per step (100 times more), and before this was known the
    // team lost the target in this run: the safety layer kept κ = 4 standard deviations from a
    // neighbour metres uncertain, and the team was pushed off the target.
    let mut s = scenario(10, 300, 1);
    s.communication.kill = vec![KillSettings { quadrotor: 1, step: 50, restart: None }];
    let ep = run(&s, true);
    let layout = JointModel::new(&s, 10).layout;
    let o = layout.quadrotor(1);
    let tr = |k: usize| {
        let b = belief_at(&ep, 0, k).unwrap();
        (0..3).map(|a| b.cov[(o + a, o + a)]).sum::<f64>()
    };
    let q = 3.0 * (s.quadrotor.sigma_v * s.world.dt).powi(2);
    // Step by step from step 60 on: it grows by the motion noise at most, and shrinks when a
    // teammate's camera sees it.
    let growth: Vec<f64> = (60..290).map(|k| tr(k + 1) - tr(k)).collect();
    for (k, g) in growth.iter().enumerate() {
        assert!(*g <= q * (1.0 + 1e-9), "step {}: grew by {g:.3e} m², motion noise allows {q:.3e}", 61 + k);
    }
    // Not vacuous: it went unobserved, its uncertainty growing, for 2 s or more (as an unknown
    // control it would grow 100 times as much in each of those steps).
    let unobserved = growth.iter().filter(|g| **g > 0.5 * q).count();
    assert!(unobserved >= 20, "unobserved in {unobserved} of 230 steps");
    // The nine left keep the target: at most 1 s of agent-steps lost per live agent in all.
    // (This run, with the defaults of this version: 54 agent-steps, 0.6 s at the figure eight's turn at step 270, where
    // the estimate ran on straight without a target measurement for 1.2 s.)
    let sum = &ep.summary;
    assert!(sum.lost_agent_steps <= 9 * 10 && sum.collisions == 0, "{sum:?}");
}

#[test]
fn malformed_and_wrong_version_messages_are_dropped_without_harm() {
    let s = scenario(3, 25, 3);
    let path = TargetPath::for_scenario(&s).unwrap();
    let spec = TeamSpec::from_scenario(&s, &path);
    let clean = run_in_process(&spec).unwrap();
    let mut count = 0;
    let mut inject = |_step: usize, key: Key| {
        count += 1;
        match (key, count % 3) {
            (Key::Share(Sender::Quadrotor(_)), 0) => Some(b"not a message".to_vec()),
            (Key::Share(_), 1) => {
                let mut m = occtrack_team::encode(&occtrack_team::Body::Stop);
                m[2] = 99;
                Some(m)
            }
            (Key::Tick, _) => Some(vec![b'O', b'T', 1, 250, 3]),
            _ => None,
        }
    };
    let noisy = occtrack_team::team::run_with_injection(&spec, &mut inject).unwrap();
    assert!(noisy.summary.decode_errors > 20, "{}", noisy.summary.decode_errors);
    assert_eq!(noisy.records, clean.records);
}

#[test]
fn any_order_a_mesh_can_deliver_gives_the_same_run() {
    // Over Zenoh each link keeps its order and nothing orders two links: a sponsor's snapshot
    // can overtake the world's tick that lets the joiner in, a neighbour's share can overtake
    // the world's sense. Every order drawn below gives the in-process run's records, with
    // drops and delays, and with a restart (where an overtaking snapshot, dropped by an agent
    // not yet let in, once left it waiting forever).
    let mut faults = scenario(3, 30, 11);
    faults.communication.drop = 0.3;
    faults.communication.delay_steps = 2;
    let mut restart = scenario(3, 40, 12);
    restart.communication.drop = 0.1;
    restart.communication.kill = vec![KillSettings { quadrotor: 2, step: 10, restart: Some(20) }];
    for s in [faults, restart] {
        let path = TargetPath::for_scenario(&s).unwrap();
        let spec = TeamSpec::from_scenario(&s, &path);
        let bus = run_in_process(&spec).unwrap();
        for order in 0..12 {
            let mixed = occtrack_team::team::run_interleaved(&spec, order)
                .unwrap_or_else(|e| panic!("order {order}, kill {:?}: {e}", s.communication.kill));
            assert!(mixed.records == bus.records, "order {order}, kill {:?}", s.communication.kill);
        }
    }
}

#[cfg(feature = "zenoh")]
mod over_zenoh {
    use super::*;
    use occtrack_team::zenoh_link::{Endpoints, LoopOptions, ZenohLink, run_threads};

    /// A free base port for `count` consecutive loopback ports (probed; the OS may reuse them,
    /// so each test takes its own range).
    fn ports(count: u16, offset: u16) -> u16 {
        let base = 20_000 + (std::process::id() % 20_000) as u16 + offset;
        for p in base..base + count {
            assert!(std::net::TcpListener::bind(("127.0.0.1", p)).is_ok(), "port {p} is taken");
        }
        base
    }

    #[test]
    fn a_team_over_zenoh_equals_the_in_process_run() {
        // World + 3 quadrotors, each with its own Zenoh session on loopback, 30 % drops: the
        // same records as over the in-process bus (the agents decide on what has arrived).
        let mut s = scenario(3, 30, 11);
        s.communication.drop = 0.3;
        let path = TargetPath::for_scenario(&s).unwrap();
        let spec = TeamSpec::from_scenario(&s, &path);
        let bus = run_in_process(&spec).unwrap();
        let (z, stats) = run_threads(&spec, ports(4, 0), LoopOptions::default()).unwrap();
        assert_eq!(z.records, bus.records);
        assert!(stats.latencies_ms.len() > 100 && stats.decode_errors == 0);
    }

    #[test]
    fn a_restart_over_zenoh_equals_the_in_process_run() {
        // The restarted agent says hello over Zenoh, the world waits for it, and the sponsor's
        // snapshot travels on the snapshot key: the same records as over the bus.
        let mut s = scenario(3, 40, 12);
        s.communication.drop = 0.1;
        s.communication.kill = vec![KillSettings { quadrotor: 2, step: 10, restart: Some(20) }];
        let path = TargetPath::for_scenario(&s).unwrap();
        let spec = TeamSpec::from_scenario(&s, &path);
        let bus = run_in_process(&spec).unwrap();
        assert!(bus.records[25].reports[2].is_some());
        let (z, _) = run_threads(&spec, ports(4, 10), LoopOptions::default()).unwrap();
        assert_eq!(z.records, bus.records);
    }

    #[test]
    fn bad_endpoints_fail_with_a_clear_message() {
        for (ep, needle) in [
            ("udp/127.0.0.1:7447", "only tcp"),
            ("tcp/127.0.0.1", "no port"),
            ("tcp/0.0.0.0:7447", "all interfaces"),
            ("tcp/127.0.0.1:99999", "port"),
        ] {
            let e = ZenohLink::open("occtrack", Some(0), &Endpoints { listen: vec![ep.into()], connect: vec![] })
                .unwrap_err()
                .to_string();
            assert!(e.contains(ep) && e.contains(needle), "{ep}: {e}");
        }
    }
}

#[test]
fn ten_quadrotors_with_drops_and_three_step_delays_never_touch() {
    // Safety under delay (docs/MODEL.md §15.3): each side holds every pair's barrier against
    // what the neighbour can have done since it was last heard from and can do next. On this
    // run (seed 2, drop 0.5, 3-step delays) the split conditions of the earlier safety layer
    // let two bodies overlap at step 17; here none comes closer than the clearance, and none
    // leaves the workspace (the bound wins where it conflicts with a separation condition).
    let mut s = scenario(10, 60, 2);
    s.communication.drop = 0.5;
    s.communication.delay_steps = 3;
    let sum = run(&s, false).summary;
    assert!(sum.delayed > 100 && sum.dropped > 100, "the faults happened: {sum:?}");
    assert_eq!(sum.collisions, 0, "{sum:?}");
    assert_eq!(sum.workspace_violations, 0, "{sum:?}");
    assert!(sum.min_clearance_m.is_some_and(|c| c >= s.safety.clearance), "{sum:?}");
}

#[test]
fn every_agent_holds_its_rate_bound_or_brakes_towards_a_hover() {
    // docs/MODEL.md §15.3: an agent's control changes by at most communication.
    // max_control_change per axis and step, or moves towards zero (braking, which the
    // neighbours' intervals allow for). Measured on the world's record of executed controls,
    // with 3-step delays and drops, where the safety layer acts most.
    let mut s = scenario(3, 150, 4);
    s.communication.drop = 0.3;
    s.communication.delay_steps = 3;
    let eps = s.communication.max_control_change;
    let ep = run(&s, false);
    let (mut changes, mut brakes) = (0usize, 0usize);
    for w in ep.records.windows(2) {
        for (a, b) in w[0].controls.iter().zip(&w[1].controls) {
            for k in 0..3 {
                let (prev, now) = (a[k], b[k]);
                let within = (now - prev).abs() <= eps + 1e-9;
                // Between the rate interval and zero.
                let braking = now * prev >= 0.0 && now.abs() <= prev.abs();
                assert!(within || braking, "step {}: {prev} -> {now} (bound {eps})", w[1].step);
                changes += usize::from((now - prev).abs() > 1e-6);
                brakes += usize::from(!within);
            }
        }
    }
    // Guards against a vacuous pass: the controls did change, and often by the full bound.
    assert!(changes > 500, "{changes} changes");
    let largest = ep
        .records
        .windows(2)
        .flat_map(|w| w[0].controls.iter().zip(&w[1].controls).map(|(a, b)| (b - a).amax()))
        .fold(0.0, f64::max);
    assert!(largest >= 0.9 * eps, "largest change {largest} ({brakes} brakes)");
    assert_eq!(ep.summary.collisions, 0, "{:?}", ep.summary);
}

#[test]
fn three_quadrotors_with_three_step_delays_keep_the_target_and_move_smoothly() {
    // docs/MODEL.md §15.3: an agent plans with the covariance of its newest belief that misses
    // no share. Planning on its own belief instead (it lacks the teammates' last 4 steps of
    // measurements), 3 of these 10 seeds lost the target at some step (an agent's error above
    // 0.5 m; `occtrack comm --sizes 3 --delays 3`, drop 0, 2026-12-21), and the closest pair's
    // clearance changed 3.1 times as much per step as under the centralized planner.
    let mut ratios = Vec::new();
    for seed in 0..10 {
        let mut s = scenario(3, 400, seed);
        s.communication.delay_steps = 3;
        s.communication.window = s.communication.window.max(8);
        let path = TargetPath::for_scenario(&s).unwrap();
        let team = run(&s, false);
        assert!(team.summary.delayed > 1000, "the faults happened: {:?}", team.summary);
        assert!(!team.summary.lost_target, "seed {seed}: {:?}", team.summary);
        assert_eq!(team.summary.collisions, 0, "seed {seed}");
        let mut planner = occtrack_planning::build_best_response(PlannerKind::Robust, &s, 3).unwrap();
        let central =
            occtrack_sim::run_episode(&occtrack_sim::EpisodeSpec::from_scenario(&s, &path), &mut *planner, |_| {})
                .unwrap();
        let team_step = occtrack_sim::mean_step_change(team.records.iter().map(|r| r.bodies.min_clearance)).unwrap();
        let central_step = occtrack_sim::mean_step_change(central.records.iter().map(|r| r.min_clearance)).unwrap();
        ratios.push(team_step / central_step);
    }
    // The bound on smooth motion: within 2× the centralized run's, on the mean.
    let mean = ratios.iter().sum::<f64>() / ratios.len() as f64;
    assert!(mean <= 2.0, "clearance change per step, decentralized ÷ centralized: {ratios:?}");
}
