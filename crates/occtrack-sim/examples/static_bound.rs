//! What the noise model allows: the smallest steady-state target position uncertainty that any
//! *fixed* configuration of the team reaches for a target standing at (x, 0), found by random
//! search (then local refinement) over configurations. The covariance recursion is the
//! planner's maximum-likelihood propagation with an almost exact availability (slope 10⁴ m⁻¹),
//! run for 30 s with the quadrotors holding still.
//!
//! `cargo run --release -p occtrack-sim --example static_bound -- [x] [n] [scenario.toml]`
//!
//! The result bounds what a planner can achieve on a slowly moving target: with the defaults and
//! 3 quadrotors it is ≈ 0.048 m per axis at x = 0 (a mean 2-D error of ≈ 0.06 m), against
//! ≈ 0.08 m measured for every planner in closed loop.

use nalgebra::{Vector2, Vector3};
use occtrack_core::Scenario;
use occtrack_core::estimation::{Belief, BeliefPropagator, PropagationOptions};
use occtrack_core::geometry::{OcclusionMode, Visibility};
use occtrack_core::model::JointModel;
use occtrack_core::settings::TargetBlock;
use rand::{RngExt, SeedableRng};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let tx: f64 = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(0.0);
    let n: usize = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(3);
    let sc = match args.get(3) {
        Some(p) => Scenario::from_file(std::path::Path::new(p)).expect("scenario"),
        None => Scenario::default(),
    };
    let model = JointModel::new(&sc, n);
    let mut opts = PropagationOptions::from_scenario(&sc, OcclusionMode::Occluding);
    opts.slope = 1e4;
    opts.target_block = TargetBlock::Position;
    let mut prop = BeliefPropagator::new(model, Visibility::from_scenario(&sc), opts);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let steps = (30.0 / sc.world.dt).round() as usize;
    let hold = vec![Vector3::zeros(); n * steps];
    let top = sc.ceiling() - 0.3;
    let mut best: (f64, Vec<Vector3<f64>>) = (f64::INFINITY, Vec::new());
    for it in 0..20_000 {
        let quads: Vec<Vector3<f64>> = if it < 10_000 || best.1.is_empty() {
            (0..n)
                .map(|_| {
                    Vector3::new(
                        tx + rng.random_range(-1.5..1.5),
                        rng.random_range(-1.0..1.0),
                        rng.random_range(sc.workspace.floor..top),
                    )
                })
                .collect()
        } else {
            best.1.iter().map(|p| p + Vector3::from_fn(|_, _| rng.random_range(-0.1..0.1))).collect()
        };
        let belief = Belief::initial(&sc, &quads, Vector2::new(tx, 0.0), Vector2::zeros());
        let Ok(traces) = prop.forward(&belief.mean, &belief.cov, &hold, false) else { continue };
        if traces[steps] < best.0 {
            best = (traces[steps], quads);
        }
    }
    let round = |v: f64| (v * 100.0).round() / 100.0;
    println!(
        "target at ({tx}, 0), {n} quadrotors: best steady-state position std {:.4} m per axis (mean 2-D error ≈ {:.4} m) at {:?}",
        (best.0 / 2.0).sqrt(),
        (best.0 / 2.0).sqrt() * (std::f64::consts::PI / 2.0).sqrt(),
        best.1.iter().map(|p| [round(p.x), round(p.y), round(p.z)]).collect::<Vec<_>>()
    );
}
