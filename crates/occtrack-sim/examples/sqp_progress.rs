//! Diagnostics: how much of each plan's cost decrease the SQP reaches after k iterations,
//! closed loop. `cargo run --release -p occtrack-sim --example sqp_progress -- [hausman2016|robust] steps n`
use occtrack_core::Scenario;
use occtrack_core::geometry::OcclusionMode;
use occtrack_planning::{Plan, PlanRequest, Planner, SqpPlanner};
use occtrack_sim::{EpisodeSpec, TargetPath, run_episode};

struct Rec {
    inner: SqpPlanner,
    fractions: Vec<Vec<f64>>,
    accepted: Vec<usize>,
}

impl Planner for Rec {
    fn name(&self) -> &'static str {
        "rec"
    }
    fn plan(&mut self, r: &PlanRequest<'_>) -> Plan {
        let p = self.inner.plan(r);
        let log = &self.inner.solver.iterations_log;
        if let (Some(first), Some(_)) = (log.first(), log.last()) {
            let f0 = first.cost;
            let ff = p.report.cost;
            let mut cur = f0;
            let mut fr = Vec::new();
            for it in log {
                if it.accepted {
                    cur = it.cost - it.actual;
                }
                fr.push(if f0 > ff { (f0 - cur) / (f0 - ff) } else { 1.0 });
            }
            self.accepted.push(log.iter().filter(|i| i.accepted).count());
            self.fractions.push(fr);
        }
        p
    }
}

fn main() {
    let a: Vec<String> = std::env::args().skip(1).collect();
    let robust = a[0] == "robust";
    let steps: usize = a[1].parse().unwrap();
    let n: usize = a[2].parse().unwrap();
    let mut s = Scenario::default();
    s.team.count = n;
    s.simulation.steps = steps;
    s.simulation.seed = 3;
    let path = TargetPath::for_scenario(&s).unwrap();
    let spec = EpisodeSpec::from_scenario(&s, &path);
    let mut inner = if robust { SqpPlanner::robust(&s, n) } else { SqpPlanner::new(&s, n, OcclusionMode::Occluding) };
    inner.solver.record_iterations = true;
    let mut p = Rec { inner, fractions: Vec::new(), accepted: Vec::new() };
    let ep = run_episode(&spec, &mut p, |_| {}).unwrap();
    println!("mean error {:.4}", ep.summary.mean_error_m);
    for k in [1, 2, 3, 5, 8, 10, 15, 20] {
        let v: Vec<f64> = p.fractions.iter().map(|f| f.get(k - 1).copied().unwrap_or(1.0)).collect();
        let mut sorted = v.clone();
        sorted.sort_by(f64::total_cmp);
        println!(
            "after {k:2} iterations: mean {:.3}, p10 {:.3} of the decrease",
            v.iter().sum::<f64>() / v.len() as f64,
            sorted[v.len() / 10]
        );
    }
    println!("accepted per plan: {:?}", p.accepted);
}
