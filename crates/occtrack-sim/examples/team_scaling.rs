//! Planner step time and propagation work against team size, closed loop (diagnostics).
//! `cargo run --release -p occtrack-sim --example team_scaling -- [hausman2016|robust] [steps] [n ...]`
//! prints, per team size: planner step p50 / p95 (ms), pairs considered and measurements
//! applied per cost evaluation (per horizon step), cost evaluations per plan, mean error.

use occtrack_core::Scenario;
use occtrack_core::geometry::OcclusionMode;
use occtrack_planning::{Plan, PlanRequest, Planner, SqpPlanner};
use occtrack_sim::{EpisodeSpec, TargetPath, run_episode};

struct Counting {
    inner: SqpPlanner,
    pairs: Vec<f64>,
    updates: Vec<f64>,
    evaluations: Vec<f64>,
}

impl Planner for Counting {
    fn name(&self) -> &'static str {
        "counting"
    }
    fn plan(&mut self, r: &PlanRequest<'_>) -> Plan {
        let p = self.inner.plan(r);
        self.evaluations.push(p.report.evaluations as f64);
        let cost = self.inner.cost_mut();
        let steps = cost.lookahead() as f64;
        let s = cost.stats();
        self.pairs.push(s.pairs as f64 / steps);
        self.updates.push(s.updates as f64 / steps);
        p
    }
}

fn quantile(v: &mut [f64], q: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q).round() as usize]
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let robust = args.first().is_some_and(|a| a == "robust");
    let steps: usize = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(30);
    let ns: Vec<usize> = args.iter().skip(2).filter_map(|s| s.parse().ok()).collect();
    let ns = if ns.is_empty() { vec![3, 10, 20, 50] } else { ns };
    println!("n, p50_ms, p95_ms, pairs_per_step, updates_per_step, evaluations_per_plan, mean_error_m");
    for n in ns {
        let mut s = Scenario::default();
        s.team.count = n;
        s.simulation.steps = steps;
        s.simulation.seed = 3;
        let path = TargetPath::for_scenario(&s).unwrap();
        let spec = EpisodeSpec::from_scenario(&s, &path);
        let inner = if robust { SqpPlanner::robust(&s, n) } else { SqpPlanner::new(&s, n, OcclusionMode::Occluding) };
        let mut p = Counting { inner, pairs: Vec::new(), updates: Vec::new(), evaluations: Vec::new() };
        let ep = run_episode(&spec, &mut p, |_| {}).unwrap();
        let mut t: Vec<f64> = ep.records.iter().map(|r| r.plan_time.as_secs_f64() * 1e3).collect();
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
        println!(
            "{n}, {:.3}, {:.3}, {:.0}, {:.1}, {:.1}, {:.4}",
            quantile(&mut t.clone(), 0.5),
            quantile(&mut t, 0.95),
            mean(&p.pairs),
            mean(&p.updates),
            mean(&p.evaluations),
            ep.summary.mean_error_m
        );
    }
}
