//! Freezing the pairs the gradient does not feel (MODEL.md §13.8): an approximation for large
//! teams.
//!
//! In a team of a hundred most measured pairs are quadrotors seeing quadrotors far from any
//! target's observers; they shape Σ, but the target's covariance hardly moves when they move
//! (measured at n = 100: 187 of 2,482 measured pairs carry 99.99 % of the size of the
//! gradient, the 101 target pairs 98.8 %). Yet every evaluation of the plan queries all their
//! signed distances, the cost of a step at n = 100.
//!
//! [`BeliefPropagator::freeze`] ranks the pairs of the last recorded pass by their share of
//! its gradient, s_m = Σ_k |∂J/∂w_mk| · ‖∂w_mk/∂(positions)‖ (accumulated by the adjoint), keeps
//! the target pairs and the largest s_m until they hold 1 − ε of Σ_m s_m, and freezes the
//! others: until [`BeliefPropagator::thaw`], every forward pass takes a frozen pair's outcome
//! of that pass (its w and δ at each step, or pruned) instead of querying it, with every
//! derivative zero. The pass then computes J_ε(z), the cost with the frozen pairs' weights
//! held at the freezing point z₀: a smooth function of the controls whose gradient is exactly
//! the live pairs' (the frozen weights are constants), equal to J at z₀ bit for bit (the same
//! weights in the same order), and whose gradient at z₀ differs from J's by at most ε of the
//! gradient's size measure. The approximation is in J_ε − J away from z₀: what the frozen
//! pairs' motion would have changed.
//!
//! Only the position sensor's pairs are frozen (a pixel camera's information block depends on
//! the relative position inside the update itself).

use super::BeliefPropagator;
use super::queries::Outcome;
use crate::model::Entity;

/// What [`BeliefPropagator::freeze`] holds: the frozen pairs' outcomes stay in the query
/// buffer, and only the live items are queried again.
#[derive(Debug, Clone)]
pub(super) struct Frozen {
    /// Horizon steps and considered pairs of the pass they come from.
    steps: usize,
    considered: usize,
    /// The (step, considered pair) items of the live pairs, step-major.
    live_items: Vec<usize>,
}

impl Frozen {
    /// Whether the buffer belongs to a pass of `steps` steps over `considered` pairs.
    pub(super) fn fits(&self, steps: usize, considered: usize) -> bool {
        self.steps == steps && self.considered == considered
    }

    /// The items to query again.
    pub(super) fn live_items(&self) -> &[usize] {
        &self.live_items
    }
}

impl BeliefPropagator {
    /// Freezes every pair but the target pairs and those that carry 1 − `tolerance` of the
    /// last backward pass's gradient (module docs), at their outcomes of the last forward
    /// pass, which must be the recorded pass that backward pass went through. Returns the
    /// number of live (still queried) pairs. A `tolerance` ≤ 0, a pixel sensor, or no recorded
    /// pass ranked by [`Self::rank_pairs`] freezes nothing.
    pub fn freeze(&mut self, tolerance: f64) -> usize {
        let considered = self.selection.active.as_ref().map_or(self.selection.pairs.len(), Vec::len);
        self.frozen = None;
        let items = self.queries.outcomes.len();
        let sens = &self.adjoint.sensitivity;
        if tolerance.is_nan()
            || tolerance <= 0.0
            || !self.model.measurement.sensor.is_position()
            || considered == 0
            || !items.is_multiple_of(considered)
            || sens.len() != self.selection.pairs.len()
        {
            return considered;
        }
        let index = |ai: usize| self.selection.active.as_ref().map_or(ai, |a| a[ai]);
        let mut live = vec![false; considered];
        let mut ranked = Vec::with_capacity(considered);
        for (ai, l) in live.iter_mut().enumerate() {
            let pi = index(ai);
            if matches!(self.selection.pairs[pi].observed, Entity::Target(_)) {
                *l = true;
            } else {
                ranked.push((sens[pi], ai));
            }
        }
        let total: f64 = ranked.iter().map(|r| r.0).sum();
        // The largest shares first (ties by pair order): live until 1 − ε of the total.
        ranked.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
        let mut kept = 0.0;
        for (s, ai) in ranked {
            if kept >= (1.0 - tolerance) * total || s <= 0.0 {
                break;
            }
            live[ai] = true;
            kept += s;
        }
        let steps = items / considered;
        for (item, o) in self.queries.outcomes.iter_mut().enumerate() {
            if live[item % considered] {
                continue;
            }
            if let Outcome::Measured { rec, .. } = o {
                rec.dw_dd = 0.0;
                rec.dw_dsd = 0.0;
                rec.dd_dobs = nalgebra::Vector3::zeros();
                rec.sd_grad = crate::geometry::SdGradient {
                    camera: nalgebra::Vector3::zeros(),
                    observed: nalgebra::Vector3::zeros(),
                    occluders: [(crate::geometry::NO_OCCLUDER, nalgebra::Vector3::zeros()); 2],
                };
                rec.ddelta = 0.0;
                rec.ddelta_rel = nalgebra::Vector3::zeros();
                rec.dw_drel = nalgebra::Vector3::zeros();
            }
        }
        let live_items: Vec<usize> = (0..items).filter(|item| live[item % considered]).collect();
        let live_count = live.iter().filter(|l| **l).count();
        self.frozen = Some(Frozen { steps, considered, live_items });
        live_count
    }

    /// Queries every pair again (undoes [`Self::freeze`]).
    pub fn thaw(&mut self) {
        self.frozen = None;
    }

    /// Whether the backward passes rank the pairs for [`Self::freeze`] (off by default: the
    /// ranking is needed once per plan, not on every evaluation).
    pub fn rank_pairs(&mut self, on: bool) {
        self.adjoint.ranking = on;
    }
}
