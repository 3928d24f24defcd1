//! Diagnostics: one decentralized run, step by step (quadrotor altitudes, who sees the target,
//! each agent's error and trace).
//! `cargo run --release -p occtrack-team --example delay_trace -- n steps seed drop delay from to [kill_robot kill_step]`
use occtrack_core::Scenario;
use occtrack_core::model::{Entity, Observer};
use occtrack_sim::TargetPath;
use occtrack_team::{TeamSpec, run_in_process};

fn main() {
    let a: Vec<f64> = std::env::args().skip(1).map(|s| s.parse().unwrap()).collect();
    let (n, steps, seed, drop, delay) = (a[0] as usize, a[1] as usize, a[2] as u64, a[3], a[4] as usize);
    let (from, to) = (a[5] as usize, a[6] as usize);
    let mut s = Scenario::default();
    s.team.count = n;
    s.simulation.steps = steps;
    s.simulation.seed = seed;
    s.communication.drop = drop;
    s.communication.delay_steps = delay;
    s.communication.window = s.communication.window.max(delay + 5);
    if a.len() >= 9 {
        s.communication.kill = vec![occtrack_core::settings::KillSettings {
            quadrotor: a[7] as usize,
            step: a[8] as usize,
            restart: None,
        }];
    }
    let path = TargetPath::for_scenario(&s).unwrap();
    let mut spec = TeamSpec::from_scenario(&s, &path);
    spec.keep_beliefs = true;
    let t = run_in_process(&spec).unwrap();
    let mut unseen = 0;
    for r in &t.records {
        unseen = if r.target_measurements > 0 { 0 } else { unseen + 1 };
        let worst = r
            .reports
            .iter()
            .flatten()
            .map(|x| ((x.estimate[0] - r.target[0]).powi(2) + (x.estimate[1] - r.target[1]).powi(2)).sqrt())
            .fold(0.0, f64::max);
        let w = &s.workspace;
        for (i, p) in r.quadrotors.iter().enumerate() {
            if p.z < w.floor || p.z > s.ceiling() || p.x < w.x[0] || p.x > w.x[1] || p.y < w.y[0] || p.y > w.y[1] {
                println!("OUTSIDE step {} quadrotor {i} at ({:.3}, {:.3}, {:.3})", r.step, p.x, p.y, p.z);
            }
        }
        if worst > s.simulation.lost_error || unseen >= 10 {
            println!("LOST step {} worst error {worst:.2} unseen {unseen}", r.step);
        }
    }
    println!("lost agent-steps {:?}", t.summary.lost_agent_steps);
    for r in &t.records[from..to.min(t.records.len())] {
        let seers: Vec<String> = r
            .log
            .iter()
            .filter(|m| m.pair.observed == Entity::Target(0))
            .map(|m| match m.pair.observer {
                Observer::Camera(c) => format!("c{c}"),
                Observer::Quadrotor(i) => format!("q{i}"),
            })
            .collect();
        let pos: Vec<String> = r.quadrotors.iter().map(|p| format!("({:+.2},{:+.2},{:.2})", p.x, p.y, p.z)).collect();
        let rep: Vec<String> = r
            .reports
            .iter()
            .map(|x| {
                x.map_or("-".into(), |x| {
                    let e = ((x.estimate[0] - r.target[0]).powi(2) + (x.estimate[1] - r.target[1]).powi(2)).sqrt();
                    format!("e{e:.2}/t{:.2}", x.trace)
                })
            })
            .collect();
        println!(
            "{:3} tgt({:+.2},{:+.2}) {} sees[{}] {}",
            r.step,
            r.target[0],
            r.target[1],
            pos.join(" "),
            seers.join(","),
            rep.join(" ")
        );
    }
}
