//! The world's truth: the quadrotors' true motion with process noise and the target's true
//! path (MODEL.md §2). The world agent of a decentralized team owns it, as the episode loop
//! does for a centralized one.

use nalgebra::{DVector, Vector2, Vector3};
use occtrack_core::Scenario;
use occtrack_core::model::StateLayout;
use occtrack_core::rng::{rng_for, streams};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use crate::trajectory::TargetPath;

/// Three independent standard normal draws.
pub fn normal3(rng: &mut ChaCha8Rng) -> Vector3<f64> {
    Vector3::new(StandardNormal.sample(rng), StandardNormal.sample(rng), StandardNormal.sample(rng))
}

/// The true quadrotors and targets of one episode.
#[derive(Debug, Clone)]
pub struct Truth {
    /// True quadrotor positions.
    pub quadrotors: Vec<Vector3<f64>>,
    paths: Vec<TargetPath>,
    step: usize,
    dt: f64,
    sigma_q: f64,
    rng: ChaCha8Rng,
}

impl Truth {
    /// The truth at step 0: the quadrotors at `initial`, the target at the start of `path`;
    /// motion noise from stream [`streams::MOTION`] of `seed`.
    pub fn new(scenario: &Scenario, initial: &[Vector3<f64>], path: &TargetPath, seed: u64) -> Self {
        Self::with_paths(scenario, initial, std::slice::from_ref(path), seed)
    }

    /// [`Self::new`] with one path per target (target j at the start of `paths[j]`).
    pub fn with_paths(scenario: &Scenario, initial: &[Vector3<f64>], paths: &[TargetPath], seed: u64) -> Self {
        let dt = scenario.world.dt;
        Self {
            quadrotors: initial.to_vec(),
            paths: paths.to_vec(),
            step: 0,
            dt,
            sigma_q: scenario.quadrotor.sigma_v * dt,
            rng: rng_for(seed, streams::MOTION),
        }
    }

    /// Moves every quadrotor by its control over one step plus motion noise
    /// (p ← p + u Δt + q, q ~ N(0, (σ_v Δt)² I₃)) and the target to its next path position.
    pub fn step(&mut self, controls: &[Vector3<f64>]) {
        for (p, u) in self.quadrotors.iter_mut().zip(controls) {
            *p += u * self.dt + normal3(&mut self.rng) * self.sigma_q;
        }
        self.step += 1;
    }

    /// The step reached (the number of [`Self::step`] calls).
    pub fn steps(&self) -> usize {
        self.step
    }

    /// The true position now of the target (the first, with several).
    pub fn target(&self) -> Vector2<f64> {
        self.paths[0].positions[self.step]
    }

    /// The true position now of target `j`.
    pub fn target_at(&self, j: usize) -> Vector2<f64> {
        self.paths[j].positions[self.step]
    }

    /// The number of targets.
    pub fn targets(&self) -> usize {
        self.paths.len()
    }

    /// The true joint state in `layout`, with the target's entries past its position (velocity,
    /// acceleration) taken from `template` (the measurements do not depend on them).
    pub fn state(&self, layout: &StateLayout, template: &DVector<f64>) -> DVector<f64> {
        let mut truth = template.clone();
        for (i, p) in self.quadrotors.iter().enumerate() {
            truth.fixed_rows_mut::<3>(layout.quadrotor(i)).copy_from(p);
        }
        for j in 0..layout.targets().min(self.paths.len()) {
            truth.fixed_rows_mut::<2>(layout.target(j)).copy_from(&self.target_at(j));
        }
        truth
    }
}
