//! Diagnostics: what the top quadrotor's altitude is worth to `robust`'s horizon cost. At every
//! `every`-th step from `from` to `to` of a closed-loop `robust` run (default scenario), it prints
//! the highest quadrotor's estimated altitude, the deviation of the team's common translation
//! (the root of the largest eigenvalue of (1/n²) Σ_ij P_ij, what `robust.anchor_std` is compared
//! with), the cost's gradient in that quadrotor's vertical controls at the plan, and the cost and
//! the target's trace at the end of the look-ahead with its vertical controls set to hold
//! (0), climb (+0.15 m/s) and sink (−0.15 m/s), relative to the plan's (docs/MODEL.md §11.6 item
//! 8). `cargo run --release -p occtrack-sim --example top_altitude -- figure-eight|spiral|random-walk
//! seed from to [every]`.
use occtrack_core::Scenario;
use occtrack_core::settings::TrajectoryKind;
use occtrack_planning::{Plan, PlanRequest, Planner, SqpPlanner};
use occtrack_sim::{EpisodeSpec, TargetPath, run_episode};

struct Probe {
    inner: SqpPlanner,
    k: usize,
    from: usize,
    to: usize,
    every: usize,
}

impl Planner for Probe {
    fn name(&self) -> &'static str {
        "top-altitude probe"
    }
    fn plan(&mut self, r: &PlanRequest<'_>) -> Plan {
        let p = self.inner.plan(r);
        let k = self.k;
        self.k += 1;
        if k < self.from || k > self.to || !(k - self.from).is_multiple_of(self.every) {
            return p;
        }
        let d = self.inner.decision();
        let n = d.quadrotors();
        let bs = d.block_steps();
        let layout = self.inner.cost_mut().layout();
        let zs: Vec<f64> = (0..d.blocks())
            .flat_map(|b| (0..n).flat_map(move |i| (0..3).map(move |c| (b, i, c))))
            .map(|(b, i, c)| p.sequence[b * bs * n + i][c])
            .collect();
        let top = (0..n)
            .max_by(|&a, &b| {
                layout.quad_position(&r.belief.mean, a).z.total_cmp(&layout.quad_position(&r.belief.mean, b).z)
            })
            .unwrap();
        let alt = layout.quad_position(&r.belief.mean, top).z;
        let mut common = nalgebra::Matrix3::<f64>::zeros();
        for i in 0..n {
            for j in 0..n {
                common += r.belief.cov.fixed_view::<3, 3>(layout.quadrotor(i), layout.quadrotor(j));
            }
        }
        let common = (common + common.transpose()) * (0.5 / (n * n) as f64);
        let dev = common.symmetric_eigenvalues().max().sqrt();
        let mut out = format!("k {k} top q{top} z {alt:.2} dev {dev:.4}:");
        let mut g = vec![0.0; zs.len()];
        let j0 = self.inner.cost_mut().evaluate_with_gradient(r.belief, &zs, &mut g).unwrap();
        out += &format!(" dJ/duz {:+.3e} {:+.3e} |", g[3 * top + 2], g[3 * n + 3 * top + 2]);
        for (name, uz) in [("plan", None), ("hold", Some(0.0)), ("up", Some(0.15)), ("down", Some(-0.15))] {
            let mut z = zs.clone();
            if let Some(u) = uz {
                for b in 0..d.blocks() {
                    z[b * 3 * n + 3 * top + 2] = u;
                }
            }
            let c = self.inner.cost_mut();
            let j = c.evaluate(r.belief, &z).unwrap();
            let tr = c.traces().to_vec();
            let reach = c.reach_value();
            out += &format!(
                " {name} uz {:+.2} J {:+.5} tr_end {:.5} reach {:.4} |",
                z[3 * top + 2],
                j - j0,
                tr[tr.len() - 1],
                reach
            );
        }
        println!("{out}");
        p
    }
    fn reset(&mut self) {
        self.inner.reset();
    }
}

fn main() {
    let a: Vec<String> = std::env::args().skip(1).collect();
    if a.len() < 4 {
        eprintln!("usage: top_altitude figure-eight|spiral|random-walk seed from to [every]");
        std::process::exit(2);
    }
    let mut scenario = Scenario::default();
    scenario.trajectory.kind = match a[0].as_str() {
        "spiral" => TrajectoryKind::Spiral,
        "random-walk" => TrajectoryKind::RandomWalk,
        _ => TrajectoryKind::FigureEight,
    };
    scenario.simulation.seed = a[1].parse().unwrap();
    let from: usize = a[2].parse().unwrap();
    let to: usize = a[3].parse().unwrap();
    let every: usize = a.get(4).map_or(10, |s| s.parse().unwrap());
    scenario.simulation.steps = to + 1;
    let path = TargetPath::for_scenario(&scenario).unwrap();
    let spec = EpisodeSpec { timing: false, ..EpisodeSpec::from_scenario(&scenario, &path) };
    let mut probe = Probe { inner: SqpPlanner::robust(&scenario, scenario.team.count), k: 0, from, to, every };
    let ep = run_episode(&spec, &mut probe, |_| {}).unwrap();
    eprintln!("mean error {:.4}", ep.summary.mean_error_m);
}
