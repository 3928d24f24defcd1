//! Prints the SQP iterations of the MPC steps `at`, `at + 1`, `at + 2` of a figure-eight
//! episode (diagnostics).
//! `cargo run --release -p occtrack-sim --example sqp_trace -- [at] [hausman2016|robust] [scenario.toml]`.

use occtrack_core::Scenario;
use occtrack_core::geometry::OcclusionMode;
use occtrack_planning::{Plan, PlanRequest, Planner, SqpPlanner};
use occtrack_sim::{EpisodeSpec, TargetPath, run_episode};

/// Records the solver's iterations and prints them from step `from` on.
struct Trace {
    inner: SqpPlanner,
    from: usize,
}

impl Planner for Trace {
    fn name(&self) -> &'static str {
        "trace"
    }
    fn plan(&mut self, r: &PlanRequest<'_>) -> Plan {
        let p = self.inner.plan(r);
        if r.step >= self.from {
            let q: Vec<_> = (0..self.inner.cost_mut().quadrotors())
                .map(|i| r.belief.mean.fixed_rows::<3>(3 * i).into_owned())
                .collect();
            println!("step {}: estimated quadrotors {q:?}", r.step);
            println!(
                "  status {} iterations {} cost {:.6} (start {:.6})",
                p.report.status, p.report.iterations, p.report.cost, p.report.initial_cost
            );
            for it in &self.inner.solver.iterations_log {
                println!(
                    "  f {:.6} pg {:.3e} pred {:.3e} act {:.3e} radius {:.3e} step {:.3e} {}",
                    it.cost,
                    it.projected_gradient,
                    it.predicted,
                    it.actual,
                    it.radius,
                    it.step,
                    if it.accepted { "ok" } else { "rej" }
                );
            }
        }
        p
    }
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let at: usize = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(100);
    let mut scenario = match args.get(3) {
        Some(p) => Scenario::from_file(std::path::Path::new(p)).expect("scenario"),
        None => Scenario::default(),
    };
    scenario.simulation.steps = at + 3;
    let path = TargetPath::for_scenario(&scenario).expect("built-in trajectory");
    let spec = EpisodeSpec::from_scenario(&scenario, &path);
    let n = scenario.team.count;
    let mut inner = match args.get(2).map(String::as_str) {
        Some("robust") => SqpPlanner::robust(&scenario, n),
        _ => SqpPlanner::new(&scenario, n, OcclusionMode::Occluding),
    };
    inner.solver.record_iterations = true;
    run_episode(&spec, &mut Trace { inner, from: at }, |_| {}).expect("episode");
}
