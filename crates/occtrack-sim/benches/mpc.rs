//! One MPC step of the paper's planner (h = 2) for teams of 1, 3, 5, 10 and 20 quadrotors.
//!
//! The belief is realistic: the state of a figure-eight episode after 40 closed-loop steps
//! with the same planner (seed 0). Each sample plans from a clone of the planner as it was
//! then (same warm start), so every sample does the same work.

use std::sync::OnceLock;

use occtrack_core::Scenario;
use occtrack_core::estimation::Belief;
use occtrack_core::geometry::OcclusionMode;
use occtrack_planning::{Plan, PlanRequest, Planner, SqpPlanner};
use occtrack_sim::{EpisodeSpec, TargetPath, run_episode};

fn main() {
    divan::main();
}

/// Records the belief handed to the planner at the last step of the warm-up.
struct Capture {
    inner: SqpPlanner,
    at: usize,
    captured: Option<(Belief, SqpPlanner)>,
}

impl Planner for Capture {
    fn name(&self) -> &'static str {
        "capture"
    }
    fn plan(&mut self, r: &PlanRequest<'_>) -> Plan {
        if r.step == self.at {
            self.captured = Some((r.belief.clone(), self.inner.clone()));
        }
        self.inner.plan(r)
    }
}

fn state(n: usize) -> &'static (Belief, SqpPlanner) {
    static CACHE: OnceLock<Vec<(usize, (Belief, SqpPlanner))>> = OnceLock::new();
    let all = CACHE.get_or_init(|| {
        [1, 3, 5, 10, 20]
            .into_iter()
            .map(|n| {
                let mut scenario = Scenario::default();
                scenario.team.count = n;
                let warmup = 40;
                scenario.simulation.steps = warmup + 1;
                scenario.simulation.seed = 0;
                let path = TargetPath::for_scenario(&scenario).unwrap();
                let spec = EpisodeSpec::from_scenario(&scenario, &path);
                let mut cap = Capture {
                    inner: SqpPlanner::new(&scenario, n, OcclusionMode::Occluding),
                    at: warmup,
                    captured: None,
                };
                run_episode(&spec, &mut cap, |_| {}).unwrap();
                (n, cap.captured.unwrap())
            })
            .collect()
    });
    &all.iter().find(|(k, _)| *k == n).unwrap().1
}

#[divan::bench(args = [1, 3, 5, 10, 20], sample_count = 60)]
fn mpc_step_h2(bencher: divan::Bencher, n: usize) {
    let (belief, planner) = state(n);
    bencher.with_inputs(|| planner.clone()).bench_local_values(|mut p| {
        let plan = p.plan(&PlanRequest { belief, step: 0 });
        divan::black_box(plan.report.cost)
    });
}

/// The same step with pruning off (`planner.prune_delta = 0`): what pruning saves.
#[divan::bench(args = [3, 10], sample_count = 40)]
fn mpc_step_h2_no_pruning(bencher: divan::Bencher, n: usize) {
    let (belief, planner) = state(n);
    bencher
        .with_inputs(|| {
            let mut p = planner.clone();
            p.cost_mut().set_prune_delta(0.0);
            p
        })
        .bench_local_values(|mut p| {
            let plan = p.plan(&PlanRequest { belief, step: 0 });
            divan::black_box(plan.report.cost)
        });
}

/// One evaluation of the horizon cost and its gradient (the hot path: belief propagation
/// forward and adjoint) at the warm start of the benchmark state.
#[divan::bench(args = [3, 10, 20], sample_count = 100)]
fn cost_and_gradient_h2(bencher: divan::Bencher, n: usize) {
    let (belief, planner) = state(n);
    let mut p = planner.clone();
    let z = p.warm_start();
    let mut g = vec![0.0; z.len()];
    bencher.bench_local(|| divan::black_box(p.cost_mut().evaluate_with_gradient(belief, &z, &mut g)));
}
