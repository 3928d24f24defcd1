//! Diagnostics: how close each closed-loop plan of the SQP comes to the optimum it could reach.
//! At every `every`-th step a copy of the planner plans again from the same warm start with
//! `max_iterations` = 1,000 and no progress test; the fraction of that plan's cost decrease that the real plan
//! reached is printed (median, minimum), with the share of steps that ended on a convergence
//! test. `cargo run --release -p occtrack-sim --example sqp_quality -- [hausman2016|robust] steps
//! seeds [scenario.toml] [trajectory]`.
use occtrack_core::Scenario;
use occtrack_core::geometry::OcclusionMode;
use occtrack_core::settings::TrajectoryKind;
use occtrack_planning::{ExitStatus, Plan, PlanRequest, Planner, SqpPlanner};
use occtrack_sim::{EpisodeSpec, TargetPath, run_episode};

struct Rec {
    inner: SqpPlanner,
    fractions: Vec<f64>,
    converged: usize,
    steps: usize,
    reference_iterations: Vec<(usize, ExitStatus)>,
}

impl Planner for Rec {
    fn name(&self) -> &'static str {
        "rec"
    }
    fn plan(&mut self, r: &PlanRequest<'_>) -> Plan {
        let mut reference = self.inner.clone();
        reference.solver.set_max_iterations(1000);
        reference.solver.set_progress_tolerance(0.0);
        let p = self.inner.plan(r);
        let q = reference.plan(r);
        self.steps += 1;
        self.reference_iterations.push((q.report.iterations, q.report.status));
        if p.report.status == ExitStatus::Converged {
            self.converged += 1;
        }
        let f0 = p.report.initial_cost;
        let best = q.report.cost.min(p.report.cost);
        self.fractions.push(if f0 - best > 1e-12 { (f0 - p.report.cost) / (f0 - best) } else { 1.0 });
        p
    }
}

fn main() {
    let a: Vec<String> = std::env::args().skip(1).collect();
    let robust = a.first().is_none_or(|s| s == "robust");
    let steps: usize = a.get(1).and_then(|s| s.parse().ok()).unwrap_or(100);
    let seeds: u64 = a.get(2).and_then(|s| s.parse().ok()).unwrap_or(2);
    let mut scenario = match a.get(3) {
        Some(p) if p != "-" => Scenario::from_file(std::path::Path::new(p)).expect("scenario"),
        _ => Scenario::default(),
    };
    if let Some(t) = a.get(4) {
        scenario.trajectory.kind = match t.as_str() {
            "spiral" => TrajectoryKind::Spiral,
            "random-walk" => TrajectoryKind::RandomWalk,
            _ => TrajectoryKind::FigureEight,
        };
    }
    scenario.simulation.steps = steps;
    let mut all = Vec::new();
    let (mut conv, mut total) = (0, 0);
    let mut its = Vec::new();
    for seed in 0..seeds {
        scenario.simulation.seed = seed;
        let path = TargetPath::for_scenario(&scenario).expect("built-in trajectory");
        let spec = EpisodeSpec { timing: false, ..EpisodeSpec::from_scenario(&scenario, &path) };
        let n = scenario.team.count;
        let inner = if robust {
            SqpPlanner::robust(&scenario, n)
        } else {
            SqpPlanner::new(&scenario, n, OcclusionMode::Occluding)
        };
        let mut rec = Rec { inner, fractions: Vec::new(), converged: 0, steps: 0, reference_iterations: Vec::new() };
        let ep = run_episode(&spec, &mut rec, |_| {}).expect("episode");
        conv += rec.converged;
        total += rec.steps;
        all.extend(rec.fractions);
        its.extend(rec.reference_iterations);
        eprintln!("seed {seed}: mean error {:.4} m", ep.summary.mean_error_m);
    }
    all.sort_by(f64::total_cmp);
    let mut it: Vec<usize> = its.iter().map(|x| x.0).collect();
    it.sort();
    let rc = its.iter().filter(|x| x.1 == ExitStatus::Converged).count();
    println!(
        "reference: converged {:.1}%, iterations median {} p90 {} max {}",
        100.0 * rc as f64 / its.len() as f64,
        it[it.len() / 2],
        it[it.len() * 9 / 10],
        it[it.len() - 1]
    );
    let q = |p: f64| all[((all.len() - 1) as f64 * p).round() as usize];
    println!(
        "converged {:.1}% of {total}; fraction of the 1,000-iteration decrease: median {:.4}, p5 {:.4}, min {:.4}",
        100.0 * conv as f64 / total as f64,
        q(0.5),
        q(0.05),
        all[0]
    );
}
