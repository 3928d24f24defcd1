//! The paper's horizon cost (Eq. 6, SPEC 6) and its analytic gradient.
//!
//! With the decision vector z = [u_0, …, u_{h−1}] (each u_k = [u_1(k), …, u_n(k)]):
//!
//! ```text
//! J(z) = Σ_{k=0}^{h−1} [ α tr(C Σ_k) + β c_coll(x_k) + γ ‖u_k‖² ] + α tr(C Σ_h) + β c_coll(x_h)
//! c_coll(x) = Σ_{i<j} max(d_max − ‖p_j − p_i‖², 0)
//! ```
//!
//! where x_k, Σ_k come from [`BeliefPropagator`] (maximum-likelihood means, smooth-availability
//! updates) and C selects the target block. The means are p_i(k) = p_i(0) + Δt Σ_{j<k} u_i(j),
//! so ∂J/∂u_i(j) = 2γ u_i(j) + Δt Σ_{k>j} ∂J/∂p_i(k); the trace part of ∂J/∂p comes from the
//! propagator's adjoint, the collision part in closed form.

use nalgebra::Vector3;
use occtrack_core::Scenario;
use occtrack_core::estimation::{Belief, BeliefPropagator, PropagationOptions, PropagationStats};
use occtrack_core::geometry::{OcclusionMode, Visibility};
use occtrack_core::model::JointModel;

/// Weights of the cost terms.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CostWeights {
    /// α, on the target covariance trace.
    pub alpha: f64,
    /// β, on the collision cost.
    pub beta: f64,
    /// γ, on the control effort.
    pub gamma: f64,
    /// d_max, the squared distance below which the collision cost acts, m².
    pub d_max: f64,
}

impl CostWeights {
    /// The weights of a scenario's `[planner]` section.
    pub fn from_scenario(s: &Scenario) -> Self {
        Self { alpha: s.planner.alpha, beta: s.planner.beta, gamma: s.planner.gamma, d_max: s.planner.d_max }
    }
}

/// Evaluates J and ∇J for one team size and horizon; holds the propagation workspace.
#[derive(Debug, Clone)]
pub struct HorizonCost {
    prop: BeliefPropagator,
    weights: CostWeights,
    n: usize,
    h: usize,
    dt: f64,
    controls: Vec<Vector3<f64>>,
    trace_weights: Vec<f64>,
    traces: Vec<f64>,
    positions: Vec<Vector3<f64>>,
    position_grad: Vec<Vector3<f64>>,
    suffix: Vec<Vector3<f64>>,
    evaluations: usize,
}

/// The collision cost of one configuration and, if `grad` is given, its gradient added into
/// `grad` (one entry per quadrotor) scaled by `scale`.
pub fn collision_cost(positions: &[Vector3<f64>], d_max: f64, mut grad: Option<(&mut [Vector3<f64>], f64)>) -> f64 {
    let mut c = 0.0;
    for i in 0..positions.len() {
        for j in i + 1..positions.len() {
            let diff = positions[j] - positions[i];
            let v = d_max - diff.norm_squared();
            if v > 0.0 {
                c += v;
                if let Some((g, scale)) = grad.as_mut() {
                    g[i] += diff * (2.0 * *scale);
                    g[j] -= diff * (2.0 * *scale);
                }
            }
        }
    }
    c
}

impl HorizonCost {
    /// The cost for `n` quadrotors over `horizon` steps, with or without occlusion reasoning.
    pub fn new(scenario: &Scenario, n: usize, horizon: usize, occlusion: OcclusionMode) -> Self {
        let model = JointModel::new(scenario, n);
        let options = PropagationOptions::from_scenario(scenario, occlusion);
        let weights = CostWeights::from_scenario(scenario);
        Self {
            prop: BeliefPropagator::new(model, Visibility::from_scenario(scenario), options),
            weights,
            n,
            h: horizon,
            dt: scenario.world.dt,
            controls: vec![Vector3::zeros(); n * horizon],
            trace_weights: vec![weights.alpha; horizon + 1],
            traces: Vec::with_capacity(horizon + 1),
            positions: Vec::with_capacity(n * (horizon + 1)),
            position_grad: Vec::with_capacity(n * (horizon + 1)),
            suffix: Vec::with_capacity(n),
            evaluations: 0,
        }
    }

    /// Number of decision variables 3·n·h.
    pub fn dim(&self) -> usize {
        3 * self.n * self.h
    }

    /// Horizon h.
    pub fn horizon(&self) -> usize {
        self.h
    }

    /// Number of quadrotors n.
    pub fn quadrotors(&self) -> usize {
        self.n
    }

    /// The sigmoid slope in use.
    pub fn slope(&self) -> f64 {
        self.prop.options.slope
    }

    /// Changes the sigmoid slope (slope continuation).
    pub fn set_slope(&mut self, slope: f64) {
        self.prop.options.slope = slope;
    }

    /// Changes the pruning threshold on δ (0 disables pruning).
    pub fn set_prune_delta(&mut self, prune_delta: f64) {
        self.prop.options.prune_delta = prune_delta;
    }

    /// Every (observer, observed) pair, in the order a pair mask refers to.
    pub fn pairs(&self) -> &[occtrack_core::model::Pair] {
        self.prop.pairs()
    }

    /// Restricts the cost to the pairs whose mask entry is true (`None`: all pairs).
    pub fn set_pair_mask(&mut self, mask: Option<&[bool]>) {
        self.prop.set_pair_mask(mask);
    }

    /// Number of evaluations since construction.
    pub fn evaluations(&self) -> usize {
        self.evaluations
    }

    /// Propagation counters of the last evaluation.
    pub fn stats(&self) -> PropagationStats {
        self.prop.stats()
    }

    /// Largest |δ − exact availability| of the last evaluation.
    pub fn max_availability_gap(&self) -> f64 {
        self.prop.max_availability_gap()
    }

    /// Copies the means of the last propagation into `positions` and returns the cost value.
    fn value_from_propagation(&mut self) -> f64 {
        let w = self.weights;
        let (n, h) = (self.n, self.h);
        let layout = self.prop.model().layout;
        self.positions.clear();
        for m in self.prop.means() {
            self.positions.extend((0..n).map(|i| layout.quad_position(m, i)));
        }
        let mut j = 0.0;
        for k in 0..=h {
            j += w.alpha * self.traces[k] + w.beta * collision_cost(&self.positions[k * n..(k + 1) * n], w.d_max, None);
            if k < h {
                j += w.gamma * self.controls[k * n..(k + 1) * n].iter().map(|u| u.norm_squared()).sum::<f64>();
            }
        }
        j
    }

    fn propagate(&mut self, start: &Belief, z: &[f64], record: bool) -> f64 {
        assert_eq!(z.len(), self.dim(), "decision vector has the wrong length");
        for (u, c) in self.controls.iter_mut().zip(z.chunks_exact(3)) {
            *u = Vector3::new(c[0], c[1], c[2]);
        }
        self.evaluations += 1;
        let traces = self.prop.forward(&start.mean, &start.cov, &self.controls, record);
        self.traces.clear();
        self.traces.extend_from_slice(traces);
        self.value_from_propagation()
    }

    /// J(z) for the belief `start`.
    pub fn evaluate(&mut self, start: &Belief, z: &[f64]) -> f64 {
        self.propagate(start, z, false)
    }

    /// J(z) and ∇J(z) (written into `grad`, length [`Self::dim`]).
    pub fn evaluate_with_gradient(&mut self, start: &Belief, z: &[f64], grad: &mut [f64]) -> f64 {
        let value = self.propagate(start, z, true);
        let (n, h) = (self.n, self.h);
        let w = self.weights;
        let gp = self.prop.backward(&self.trace_weights);
        self.position_grad.clear();
        self.position_grad.extend_from_slice(gp);
        for k in 0..=h {
            let range = k * n..(k + 1) * n;
            collision_cost(&self.positions[range.clone()], w.d_max, Some((&mut self.position_grad[range], w.beta)));
        }
        // ∂J/∂u_i(j) = 2γ u_i(j) + Δt Σ_{k>j} ∂J/∂p_i(k): accumulate the suffix sums backwards.
        self.suffix.clear();
        self.suffix.resize(n, Vector3::zeros());
        for j in (0..h).rev() {
            for i in 0..n {
                self.suffix[i] += self.position_grad[(j + 1) * n + i];
                let g = self.suffix[i] * self.dt + self.controls[j * n + i] * (2.0 * w.gamma);
                grad[(j * n + i) * 3..(j * n + i) * 3 + 3].copy_from_slice(g.as_slice());
            }
        }
        value
    }
}
