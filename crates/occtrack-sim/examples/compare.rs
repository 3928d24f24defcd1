//! Runs one episode per planner and seed and prints the summaries: a quick look at the
//! closed loop.
//! `cargo run --release -p occtrack-sim --example compare -- [steps] [seeds] [scenario.toml|-] [planners]`
//! (planners comma-separated; seeds run on two threads).

use occtrack_core::Scenario;
use occtrack_planning::{PlannerKind, build_planner};
use occtrack_sim::{EpisodeSpec, EpisodeSummary, TargetPath, run_episode};

fn run(scenario: &Scenario, kind: PlannerKind, steps: usize, seed: u64) -> EpisodeSummary {
    let mut scenario = scenario.clone();
    scenario.simulation.steps = steps;
    scenario.simulation.seed = seed;
    if scenario.baselines.random_samples == 0 {
        scenario.baselines.random_samples = 200;
    }
    if scenario.baselines.lattice_samples == 0 {
        scenario.baselines.lattice_samples = 200;
    }
    let path = TargetPath::for_scenario(&scenario).expect("trajectory");
    let spec = EpisodeSpec::from_scenario(&scenario, &path);
    let mut planner = build_planner(kind, &scenario, scenario.team.count, seed).expect("planner available");
    run_episode(&spec, planner.as_mut(), |_| {}).expect("episode").summary
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let steps: usize = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(400);
    let seeds: u64 = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(3);
    let scenario = match args.get(3).map(String::as_str) {
        Some(p) if p != "-" => Scenario::from_file(std::path::Path::new(p)).expect("scenario"),
        _ => Scenario::default(),
    };
    let kinds: Vec<PlannerKind> = match args.get(4) {
        Some(list) => list.split(',').map(|k| k.parse().expect("planner name")).collect(),
        None => vec![PlannerKind::Robust, PlannerKind::Hausman2016],
    };
    for kind in kinds {
        let summaries: Vec<(u64, EpisodeSummary)> = std::thread::scope(|s| {
            let handles: Vec<_> = (0..2u64)
                .map(|t| {
                    let scenario = &scenario;
                    s.spawn(move || {
                        (0..seeds)
                            .filter(|k| k % 2 == t)
                            .map(|k| (k, run(scenario, kind, steps, k)))
                            .collect::<Vec<_>>()
                    })
                })
                .collect();
            let mut all: Vec<_> = handles.into_iter().flat_map(|h| h.join().expect("worker")).collect();
            all.sort_by_key(|x| x.0);
            all
        });
        for (seed, s) in &summaries {
            println!(
                "{:<12} seed {seed}: err {:.4} max {:.3} p99 {:.3} drift {:.2} lost {:.1}s (longest {:.1}s) coll {} clear {:.3} z {:.2}..{:.2} out {} safety {} time {:.2} ms status {:?}",
                kind.name(),
                s.mean_error_m,
                s.max_error_m,
                s.error_p99_m,
                s.drift_ratio.unwrap_or(f64::NAN),
                s.lost_time_s,
                s.longest_lost_s,
                s.collisions,
                s.min_clearance_m.unwrap_or(f64::NAN),
                s.altitude_range_m[0],
                s.altitude_range_m[1],
                s.workspace_violations,
                s.safety_interventions,
                s.plan_time_ms.map_or(f64::NAN, |t| t.mean),
                s.plan_status_counts
            );
        }
        let k = summaries.len() as f64;
        let mean = |f: &dyn Fn(&EpisodeSummary) -> f64| summaries.iter().map(|(_, s)| f(s)).sum::<f64>() / k;
        println!(
            "{:<12} over {seeds} seeds: mean error {:.4} m, max {:.3} m, lost runs {}, collisions {}, plan {:.3} ms",
            kind.name(),
            mean(&|s| s.mean_error_m),
            mean(&|s| s.max_error_m),
            summaries.iter().filter(|(_, s)| s.lost_target).count(),
            summaries.iter().map(|(_, s)| s.collisions).sum::<usize>(),
            mean(&|s| s.plan_time_ms.map_or(f64::NAN, |t| t.mean)),
        );
    }
}
