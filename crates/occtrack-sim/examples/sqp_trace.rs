//! Prints the SQP iterations of a few MPC steps of an episode with the paper's planner
//! (diagnostics). `cargo run --release -p occtrack-sim --example sqp_trace -- [step]`.

use nalgebra::Vector3;
use occtrack_core::Scenario;
use occtrack_core::geometry::OcclusionMode;
use occtrack_planning::{PlanRequest, Planner, SqpPlanner};
use occtrack_sim::{EpisodeSpec, TargetPath, rng_for, run_episode, streams};

fn main() {
    let at: usize = std::env::args().nth(1).and_then(|s| s.parse().ok()).unwrap_or(100);
    let scenario = Scenario::default();
    let n = scenario.team.count;
    let path =
        TargetPath::sample(&scenario.trajectory, at + 5, scenario.world.dt, &mut rng_for(0, streams::TRAJECTORY))
            .unwrap();
    let quads: Vec<Vector3<f64>> = scenario.team.initial_positions().iter().map(|p| Vector3::from(*p)).collect();
    let spec = EpisodeSpec { scenario: &scenario, initial_quadrotors: quads, path: &path, steps: at, seed: 0 };
    let mut planner = SqpPlanner::new(&scenario, n, OcclusionMode::Occluding);
    let ep = run_episode(&spec, &mut planner, |_| {}).unwrap();
    let last = ep.records.last().unwrap();
    println!("after {at} steps: quads {:?} target {:?}", last.quadrotors, last.target);
    // Rebuild the belief by re-running is not possible from records; run a fresh planner on the
    // filter state by replaying the episode with recording on for the final step.
    let mut planner2 = SqpPlanner::new(&scenario, n, OcclusionMode::Occluding);
    planner2.solver.record_iterations = true;
    let spec2 = EpisodeSpec { steps: at + 3, ..spec.clone() };
    let mut count = 0;
    struct Wrap<'a>(&'a mut SqpPlanner, &'a mut usize, usize);
    impl Planner for Wrap<'_> {
        fn name(&self) -> &'static str {
            "trace"
        }
        fn plan(&mut self, r: &PlanRequest<'_>) -> occtrack_planning::Plan {
            let p = self.0.plan(r);
            *self.1 += 1;
            if *self.1 > self.2 {
                println!(
                    "step {}: status {:?} iterations {} cost {:.6} (start {:.6})",
                    r.step, p.report.status, p.report.iterations, p.report.cost, p.report.initial_cost
                );
                for it in &self.0.solver.iterations_log {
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
    run_episode(&spec2, &mut Wrap(&mut planner2, &mut count, at), |_| {}).unwrap();
}
