//! Diagnostics: the SQP's work per closed-loop plan (evaluations, iterations, wall time) and the
//! episode's error, over seeds. `cargo run --release -p occtrack-sim --example sqp_effort --
//! [hausman2016|robust] steps seeds n`
use occtrack_core::Scenario;
use occtrack_core::geometry::OcclusionMode;
use occtrack_planning::{Plan, PlanRequest, Planner, SqpPlanner};
use occtrack_sim::{EpisodeSpec, TargetPath, run_episode};

struct Rec {
    inner: SqpPlanner,
    evaluations: Vec<usize>,
    iterations: Vec<usize>,
    times: Vec<f64>,
}

impl Planner for Rec {
    fn name(&self) -> &'static str {
        "rec"
    }
    fn plan(&mut self, r: &PlanRequest<'_>) -> Plan {
        let p = self.inner.plan(r);
        self.evaluations.push(p.report.evaluations);
        self.iterations.push(p.report.iterations);
        self.times.push(p.report.wall_time.as_secs_f64() * 1e3);
        p
    }
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() {
    let a: Vec<String> = std::env::args().skip(1).collect();
    let robust = a[0] == "robust";
    let steps: usize = a[1].parse().unwrap();
    let seeds: u64 = a[2].parse().unwrap();
    let n: usize = a[3].parse().unwrap();
    let (mut evals, mut iters, mut times, mut errors) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for seed in 0..seeds {
        let mut s = Scenario::default();
        s.team.count = n;
        s.simulation.steps = steps;
        s.simulation.seed = seed;
        let path = TargetPath::for_scenario(&s).unwrap();
        let spec = EpisodeSpec::from_scenario(&s, &path);
        let inner = if robust { SqpPlanner::robust(&s, n) } else { SqpPlanner::new(&s, n, OcclusionMode::Occluding) };
        let mut p = Rec { inner, evaluations: Vec::new(), iterations: Vec::new(), times: Vec::new() };
        let ep = run_episode(&spec, &mut p, |_| {}).unwrap();
        errors.push(ep.summary.mean_error_m);
        evals.extend(p.evaluations.iter().map(|&e| e as f64));
        iters.extend(p.iterations.iter().map(|&e| e as f64));
        times.extend(p.times);
    }
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    println!(
        "errors {:?} mean {:.4}; evaluations mean {:.2}; iterations mean {:.2}; plan ms mean {:.3} p50 {:.3}",
        errors.iter().map(|e| (e * 1e4).round() / 1e4).collect::<Vec<_>>(),
        mean(&errors),
        mean(&evals),
        mean(&iters),
        mean(&times),
        median(&mut times)
    );
}
