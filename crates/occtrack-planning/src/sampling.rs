//! Sampling baselines (paper IV-A.2, MODEL.md §7): random sampling and lattice sampling.
//!
//! Both score every sampled control sequence with the same horizon cost as the optimizer
//! (occlusion-aware smooth availability, collision and effort terms) and execute the first
//! control of the cheapest.
//!
//! * **Random sampling**: N sequences, every component uniform in [−u_max, u_max].
//! * **Lattice sampling**: the lattice is a fixed set of K directions on the sphere of radius
//!   u_max — a Fibonacci (golden-angle) lattice, which spreads K points almost evenly for any K
//!   (the paper does not say which points it used). A sample gives every quadrotor one lattice
//!   direction, held constant over the horizon; N samples are drawn uniformly from the Kⁿ
//!   combinations. Every lattice control has norm u_max, which is why the paper sees lattice
//!   plans overshoot.
//!
//! N is a parameter; `occtrack` calibrates it so that a step takes about as long as the
//! optimizer's step (MODEL.md §7) and records the value.

use std::time::Instant;

use nalgebra::Vector3;
use occtrack_core::Scenario;
use occtrack_core::geometry::OcclusionMode;
use rand::RngExt;
use rand_chacha::ChaCha8Rng;

use crate::cost::HorizonCost;
use crate::planner::{ExitStatus, Plan, PlanReport, PlanRequest, Planner, sanitize};

/// Which sampling baseline.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SamplingKind {
    /// Uniform control sequences in the box.
    Random,
    /// Constant lattice directions of norm u_max.
    Lattice,
}

/// `count` directions of a Fibonacci lattice on the sphere of radius `radius`.
pub fn fibonacci_sphere(count: usize, radius: f64) -> Vec<Vector3<f64>> {
    let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
    (0..count)
        .map(|k| {
            let z = 1.0 - 2.0 * (k as f64 + 0.5) / count as f64;
            let r = (1.0 - z * z).sqrt();
            let a = golden * k as f64;
            Vector3::new(r * a.cos(), r * a.sin(), z) * radius
        })
        .collect()
}

/// A sampling planner.
#[derive(Debug, Clone)]
pub struct SamplingPlanner {
    kind: SamplingKind,
    cost: HorizonCost,
    samples: usize,
    u_max: f64,
    directions: Vec<Vector3<f64>>,
    rng: ChaCha8Rng,
    z: Vec<f64>,
    best: Vec<f64>,
}

impl SamplingPlanner {
    /// A planner of `kind` drawing `samples` (≥ 1) sequences per step from `rng`.
    pub fn new(scenario: &Scenario, n: usize, kind: SamplingKind, samples: usize, rng: ChaCha8Rng) -> Self {
        let cost = HorizonCost::new(scenario, n, scenario.planner.horizon, OcclusionMode::Occluding);
        let dim = cost.dim();
        Self {
            kind,
            cost,
            samples: samples.max(1),
            u_max: scenario.quadrotor.u_max,
            directions: fibonacci_sphere(scenario.baselines.lattice_directions, scenario.quadrotor.u_max),
            rng,
            z: vec![0.0; dim],
            best: vec![0.0; dim],
        }
    }

    /// The lattice directions.
    pub fn directions(&self) -> &[Vector3<f64>] {
        &self.directions
    }

    fn draw(&mut self) {
        let n = self.cost.quadrotors();
        match self.kind {
            SamplingKind::Random => {
                for v in self.z.iter_mut() {
                    *v = self.rng.random_range(-self.u_max..=self.u_max);
                }
            }
            SamplingKind::Lattice => {
                for i in 0..n {
                    let d = self.directions[self.rng.random_range(0..self.directions.len())];
                    for k in 0..self.cost.horizon() {
                        self.z[(k * n + i) * 3..(k * n + i) * 3 + 3].copy_from_slice(d.as_slice());
                    }
                }
            }
        }
    }
}

impl Planner for SamplingPlanner {
    fn name(&self) -> &'static str {
        match self.kind {
            SamplingKind::Random => "random",
            SamplingKind::Lattice => "lattice",
        }
    }

    fn plan(&mut self, request: &PlanRequest<'_>) -> Plan {
        let start = Instant::now();
        let mut best_cost = f64::INFINITY;
        self.cost.set_actuator(request.actuator);
        self.cost.prepare(request.belief);
        for _ in 0..self.samples {
            self.draw();
            // A sample whose cost cannot be evaluated (non-finite belief) is never chosen.
            let c = self.cost.evaluate(request.belief, &self.z).unwrap_or(f64::INFINITY);
            if c < best_cost {
                best_cost = c;
                self.best.copy_from_slice(&self.z);
            }
        }
        let mut sequence: Vec<Vector3<f64>> =
            self.best.chunks_exact(3).map(|c| Vector3::new(c[0], c[1], c[2])).collect();
        let finite = best_cost.is_finite() && sanitize(&mut sequence, self.u_max);
        if !finite {
            sequence.iter_mut().for_each(|u| *u = Vector3::zeros());
        }
        Plan {
            sequence,
            quadrotors: self.cost.quadrotors(),
            report: PlanReport {
                status: if finite { ExitStatus::Selected } else { ExitStatus::Fallback },
                iterations: 0,
                evaluations: self.samples,
                cost: best_cost,
                initial_cost: f64::NAN,
                wall_time: start.elapsed(),
                pairs: self.cost.screened_pairs(),
                searching: false,
                anchoring: false,
            },
        }
    }

    fn parameters(&self) -> Vec<(String, f64)> {
        let mut p = vec![("samples".to_owned(), self.samples as f64)];
        if self.kind == SamplingKind::Lattice {
            p.push(("lattice_directions".to_owned(), self.directions.len() as f64));
        }
        p
    }
}
