//! Diagnostics: decentralized against centralized tracking on the same seeds.
//! `cargo run --release -p occtrack-team --example compare_central -- n steps seeds drop delay`
use occtrack_core::Scenario;
use occtrack_planning::SqpPlanner;
use occtrack_sim::{EpisodeSpec, TargetPath, run_episode};
use occtrack_team::{TeamSpec, run_in_process};

fn main() {
    let a: Vec<f64> = std::env::args().skip(1).map(|s| s.parse().unwrap()).collect();
    let (n, steps, seeds, drop, delay) = (a[0] as usize, a[1] as usize, a[2] as u64, a[3], a[4] as usize);
    println!(
        "seed, central_error, team_error, central_nees, team_nees, team_lost, team_collisions, plan_p50_ms, min_clearance"
    );
    for seed in 0..seeds {
        let mut s = Scenario::default();
        s.team.count = n;
        s.simulation.steps = steps;
        s.simulation.seed = seed;
        s.communication.drop = drop;
        s.communication.delay_steps = delay;
        s.communication.window = s.communication.window.max(delay + 1);
        let path = TargetPath::for_scenario(&s).unwrap();
        let mut p = SqpPlanner::robust(&s, n);
        let c = run_episode(&EpisodeSpec::from_scenario(&s, &path), &mut p, |_| {}).unwrap();
        let t = run_in_process(&TeamSpec::from_scenario(&s, &path)).unwrap();
        println!(
            "{seed}, {:.4}, {:.4}, {:.2}, {:.2}, {}, {}, {:.2}, {:.3}",
            c.summary.mean_error_m,
            t.summary.mean_error_m,
            c.summary.mean_target_nees,
            t.summary.mean_target_nees,
            t.summary.lost_target,
            t.summary.collisions,
            t.summary.plan_time_ms.map_or(0.0, |x| x.p50),
            t.summary.min_clearance_m.unwrap_or(f64::NAN)
        );
    }
}
