//! Runs one episode per planner and seed and prints the summaries: a quick look at the
//! closed loop. `cargo run --release -p occtrack-sim --example compare -- [steps] [seeds]`.

use occtrack_core::Scenario;
use occtrack_planning::{PlannerKind, build_planner};
use occtrack_sim::{EpisodeSpec, TargetPath, run_episode};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let steps: usize = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(400);
    let seeds: u64 = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(3);
    let scenario = match args.get(3) {
        Some(p) => Scenario::from_file(std::path::Path::new(p)).expect("scenario"),
        None => Scenario::default(),
    };
    let kinds: Vec<PlannerKind> = match args.get(4) {
        Some(list) => list.split(',').map(|k| k.parse().expect("planner name")).collect(),
        None => vec![PlannerKind::Hold, PlannerKind::Ours, PlannerKind::NoOcclusion],
    };
    let n = scenario.team.count;
    for kind in kinds {
        let mut mean_err = Vec::new();
        let mut time = Vec::new();
        for seed in 0..seeds {
            let mut scenario = scenario.clone();
            scenario.simulation.steps = steps;
            scenario.simulation.seed = seed;
            let path = TargetPath::for_scenario(&scenario).expect("built-in trajectory");
            let spec = EpisodeSpec::from_scenario(&scenario, &path);
            let mut planner = build_planner(kind, &scenario, n, seed).expect("planner available");
            let ep = run_episode(&spec, planner.as_mut(), |_| {}).expect("episode");
            let s = &ep.summary;
            mean_err.push(s.mean_error_m);
            time.push(s.plan_time_ms.mean);
            println!(
                "{:<13} seed {seed}: mean err {:.4} max {:.4} trace {:.2e} nees {:.2} meas {:.1} coll {} minsep {:?} time ms mean {:.3} p50 {:.3} p95 {:.3} status {:?}",
                kind.name(),
                s.mean_error_m,
                s.max_error_m,
                s.mean_target_trace,
                s.mean_target_nees,
                s.mean_measurements,
                s.collisions,
                s.min_separation_m.map(|v| (v * 1000.0).round() / 1000.0),
                s.plan_time_ms.mean,
                s.plan_time_ms.p50,
                s.plan_time_ms.p95,
                s.plan_status_counts
            );
        }
        println!(
            "{:<13} over {seeds} seeds: mean error {:.4} m, mean plan time {:.3} ms",
            kind.name(),
            mean_err.iter().sum::<f64>() / seeds as f64,
            time.iter().sum::<f64>() / seeds as f64
        );
    }
}
