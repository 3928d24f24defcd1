//! The level-based 2D baseline with topology switching (Hausman et al., "Cooperative control
//! for target tracking with onboard sensing", ISER 2014, DOI 10.1007/978-3-319-23778-7_58, and
//! "Cooperative multi-robot control for target localization and tracking with onboard
//! sensing", IJRR 34(13), 2015, DOI 10.1177/0278364915602321; SPEC 7).
//!
//! **Sensing topology.** Quadrotors are assigned to levels 0 (top) … L−1 (bottom); every level
//! is non-empty. The fixed cameras observe the quadrotors on the top level, every quadrotor on
//! level ℓ observes every quadrotor on level ℓ+1, and the bottom level observes the target.
//! No other measurement is assumed — which is how the method avoids reasoning about
//! occlusions. Level ℓ flies at altitude `level_top_altitude − ℓ·level_spacing`.
//!
//! **Control.** Each step, for the current topology and each neighbour, the planar velocities
//! (vx, vy) of all quadrotors — constant over the horizon — minimise the paper's horizon cost
//! (target covariance trace, collision, effort) under that topology's sensing model; the
//! cheapest topology is adopted. The optimisation is the same trust-region SQP as the paper's
//! planner on 2n variables.
//!
//! **Choices SPEC leaves open, made here:**
//! * Within a topology the allowed pairs keep the frustum-only smooth availability (no
//!   occlusions), so the planar controls still keep the quadrotors in each other's view.
//! * Neighbours move one quadrotor one level up or down. Moving beyond the top or bottom
//!   creates a new level only if the mover's level keeps at least one member and the number of
//!   levels stays within `floor((level_top_altitude − sensor.near) / level_spacing) + 1` (so
//!   that the bottom level can still see the ground); a level that empties vanishes.
//! * The initial topology puts each quadrotor on the level nearest its altitude.
//! * A switch is not instantaneous: vertical velocity is
//!   clamp((z_level − z)/Δt, ±v_s) with v_s = min(u_max, level_spacing / (level_switch_steps·Δt)),
//!   so a switch takes at least `level_switch_steps` steps; while any quadrotor is more than
//!   10% of the level spacing from its level's altitude, no further switch is considered.
//!   The planner's cost assumes the new topology's sensing from the moment of the switch (as
//!   the original method, which switched instantly); the simulator senses what is really
//!   visible.

use std::time::Instant;

use nalgebra::Vector3;
use occtrack_core::Scenario;
use occtrack_core::estimation::Belief;
use occtrack_core::geometry::OcclusionMode;
use occtrack_core::model::{Entity, Observer, Pair};

use crate::cost::HorizonCost;
use crate::planner::{ExitStatus, Plan, PlanReport, PlanRequest, Planner, sanitize};
use crate::sqp::TrustRegionSqp;

/// An assignment of quadrotors to sensing levels (0 = top).
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct Topology {
    levels: Vec<usize>,
}

impl Topology {
    /// A topology from per-quadrotor levels; `None` unless the levels are contiguous from 0.
    pub fn new(levels: Vec<usize>) -> Option<Self> {
        let t = Self { levels };
        t.is_valid().then_some(t)
    }

    /// Level of every quadrotor.
    pub fn levels(&self) -> &[usize] {
        &self.levels
    }

    /// Number of levels L.
    pub fn num_levels(&self) -> usize {
        self.levels.iter().max().map_or(0, |m| m + 1)
    }

    /// Every quadrotor is on one level and the levels 0…L−1 are all occupied.
    pub fn is_valid(&self) -> bool {
        !self.levels.is_empty() && (0..self.num_levels()).all(|l| self.levels.contains(&l))
    }

    /// Levels renumbered to be contiguous, preserving order.
    fn compacted(mut levels: Vec<usize>) -> Self {
        let mut used: Vec<usize> = levels.clone();
        used.sort_unstable();
        used.dedup();
        for l in levels.iter_mut() {
            *l = used.iter().position(|u| u == l).expect("level present");
        }
        Self { levels }
    }

    /// Each quadrotor on the level nearest its altitude (at most `max_levels` levels).
    pub fn from_altitudes(altitudes: &[f64], top: f64, spacing: f64, max_levels: usize) -> Self {
        let levels = altitudes
            .iter()
            .map(|z| (((top - z) / spacing).round().max(0.0) as usize).min(max_levels.saturating_sub(1)))
            .collect();
        Self::compacted(levels)
    }

    /// The neighbouring topologies: one quadrotor moved one level up or down (see the module
    /// docs for new and vanishing levels).
    pub fn neighbours(&self, max_levels: usize) -> Vec<Topology> {
        let l = self.num_levels();
        let mut out: Vec<Topology> = Vec::new();
        for i in 0..self.levels.len() {
            let li = self.levels[i];
            let shared = self.levels.iter().filter(|&&x| x == li).count() > 1;
            for up in [true, false] {
                let mut levels = self.levels.clone();
                let candidate = if up && li == 0 {
                    if !shared || l >= max_levels {
                        continue;
                    }
                    // New top level: everyone else moves one level down in numbering.
                    levels.iter_mut().for_each(|x| *x += 1);
                    levels[i] = 0;
                    Self::compacted(levels)
                } else if !up && li + 1 == l {
                    if !shared || l >= max_levels {
                        continue;
                    }
                    levels[i] = l;
                    Self::compacted(levels)
                } else {
                    levels[i] = if up { li - 1 } else { li + 1 };
                    Self::compacted(levels)
                };
                if candidate != *self && !out.contains(&candidate) {
                    out.push(candidate);
                }
            }
        }
        out
    }

    /// Whether `pair` is a measurement of this topology.
    pub fn allows(&self, pair: Pair) -> bool {
        let bottom = self.num_levels() - 1;
        match (pair.observer, pair.observed) {
            (Observer::Camera(_), Entity::Quadrotor(j)) => self.levels[j] == 0,
            (Observer::Camera(_), Entity::Target) => false,
            (Observer::Quadrotor(i), Entity::Quadrotor(j)) => self.levels[j] == self.levels[i] + 1,
            (Observer::Quadrotor(i), Entity::Target) => self.levels[i] == bottom,
        }
    }
}

/// The level-based planner.
#[derive(Debug, Clone)]
pub struct LevelBasedPlanner {
    cost: HorizonCost,
    solver: TrustRegionSqp,
    topology: Option<Topology>,
    top: f64,
    spacing: f64,
    max_levels: usize,
    switch_speed: f64,
    u_max: f64,
    dt: f64,
    planar: Vec<f64>,
    switches: usize,
    full: Vec<f64>,
    grad_full: Vec<f64>,
    mask: Vec<bool>,
}

impl LevelBasedPlanner {
    /// The planner for `n` quadrotors under `scenario` (`[baselines]` level settings).
    pub fn new(scenario: &Scenario, n: usize) -> Self {
        let b = &scenario.baselines;
        let h = scenario.planner.horizon;
        let cost = HorizonCost::new(scenario, n, h, OcclusionMode::IgnoreOcclusions);
        let max_levels =
            (((b.level_top_altitude - scenario.sensor.near) / b.level_spacing).floor().max(0.0) as usize) + 1;
        let dt = scenario.world.dt;
        let u_max = scenario.quadrotor.u_max;
        Self {
            mask: vec![false; cost.pairs().len()],
            full: vec![0.0; cost.dim()],
            grad_full: vec![0.0; cost.dim()],
            cost,
            solver: TrustRegionSqp::new(&scenario.planner, 2 * n),
            topology: None,
            top: b.level_top_altitude,
            spacing: b.level_spacing,
            max_levels,
            switch_speed: u_max.min(b.level_spacing / (b.level_switch_steps as f64 * dt)),
            u_max,
            dt,
            planar: vec![0.0; 2 * n],
            switches: 0,
        }
    }

    /// The current topology (after the first step).
    pub fn topology(&self) -> Option<&Topology> {
        self.topology.as_ref()
    }

    /// Number of topology switches so far.
    pub fn switches(&self) -> usize {
        self.switches
    }

    /// Maximum number of levels.
    pub fn max_levels(&self) -> usize {
        self.max_levels
    }

    fn altitude(&self, level: usize) -> f64 {
        self.top - level as f64 * self.spacing
    }

    fn vertical_speeds(&self, topology: &Topology, altitudes: &[f64]) -> Vec<f64> {
        altitudes
            .iter()
            .zip(topology.levels())
            .map(|(z, &l)| ((self.altitude(l) - z) / self.dt).clamp(-self.switch_speed, self.switch_speed))
            .collect()
    }

    /// Optimises the planar controls for `topology`; returns (cost, planar controls, status,
    /// iterations).
    fn optimise(
        &mut self,
        belief: &Belief,
        topology: &Topology,
        altitudes: &[f64],
    ) -> (f64, Vec<f64>, ExitStatus, usize) {
        let n = altitudes.len();
        let h = self.cost.horizon();
        for (m, &p) in self.mask.iter_mut().zip(self.cost.pairs()) {
            *m = topology.allows(p);
        }
        self.cost.set_pair_mask(Some(&self.mask));
        let vz = self.vertical_speeds(topology, altitudes);
        let mut z = self.planar.clone();
        let lo = vec![-self.u_max; 2 * n];
        let hi = vec![self.u_max; 2 * n];
        let (cost, full, grad_full) = (&mut self.cost, &mut self.full, &mut self.grad_full);
        let mut f = |p: &[f64], g: &mut [f64]| {
            for k in 0..h {
                for i in 0..n {
                    let o = (k * n + i) * 3;
                    full[o] = p[2 * i];
                    full[o + 1] = p[2 * i + 1];
                    full[o + 2] = vz[i];
                }
            }
            let v = cost.evaluate_with_gradient(belief, full, grad_full);
            g.fill(0.0);
            for k in 0..h {
                for i in 0..n {
                    let o = (k * n + i) * 3;
                    g[2 * i] += grad_full[o];
                    g[2 * i + 1] += grad_full[o + 1];
                }
            }
            v
        };
        self.solver.reset();
        let (status, it, value, _) = self.solver.minimize(&mut f, &mut z, &lo, &hi, None);
        (value, z, status, it)
    }
}

impl Planner for LevelBasedPlanner {
    fn name(&self) -> &'static str {
        "level-based"
    }

    fn plan(&mut self, request: &PlanRequest<'_>) -> Plan {
        let start = Instant::now();
        let layout = occtrack_core::model::StateLayout::new(self.cost.quadrotors());
        let n = layout.quadrotors();
        let altitudes: Vec<f64> = (0..n).map(|i| layout.quad_position(&request.belief.mean, i).z).collect();
        let current = match self.topology.take() {
            Some(t) => t,
            None => Topology::from_altitudes(&altitudes, self.top, self.spacing, self.max_levels),
        };
        let switching =
            altitudes.iter().zip(current.levels()).any(|(z, &l)| (z - self.altitude(l)).abs() > 0.1 * self.spacing);
        let mut candidates = vec![current.clone()];
        if !switching {
            candidates.extend(current.neighbours(self.max_levels));
        }
        let evals0 = self.cost.evaluations();
        let mut best: Option<(f64, Vec<f64>, ExitStatus, Topology)> = None;
        let mut iterations = 0;
        for t in candidates {
            let (c, planar, status, it) = self.optimise(request.belief, &t, &altitudes);
            iterations += it;
            if best.as_ref().is_none_or(|b| c < b.0) {
                best = Some((c, planar, status, t));
            }
        }
        let (cost, planar, status, topology) = best.expect("at least the current topology");
        if topology != current {
            self.switches += 1;
        }
        let vz = self.vertical_speeds(&topology, &altitudes);
        let h = self.cost.horizon();
        let mut sequence: Vec<Vector3<f64>> =
            (0..h).flat_map(|_| (0..n).map(|i| Vector3::new(planar[2 * i], planar[2 * i + 1], vz[i]))).collect();
        let finite = sanitize(&mut sequence, self.u_max);
        if finite {
            self.planar = planar;
        }
        self.topology = Some(topology);
        Plan {
            sequence,
            quadrotors: n,
            report: PlanReport {
                status: if finite { status } else { ExitStatus::Fallback },
                iterations,
                evaluations: self.cost.evaluations() - evals0,
                cost,
                initial_cost: f64::NAN,
                wall_time: start.elapsed(),
            },
        }
    }

    fn reset(&mut self) {
        self.topology = None;
        self.planar.fill(0.0);
        self.switches = 0;
        self.solver.reset();
    }

    fn parameters(&self) -> Vec<(String, f64)> {
        vec![
            ("max_levels".to_owned(), self.max_levels as f64),
            ("switch_speed_mps".to_owned(), self.switch_speed),
            ("switches".to_owned(), self.switches as f64),
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn neighbours_of_a_chain() {
        let chain = Topology::new(vec![2, 1, 0]).unwrap();
        // With 3 levels at most, nobody can leave the chain's ends (their levels would empty
        // and no fourth level may be created); moves inside it merge levels.
        let nb = chain.neighbours(3);
        assert!(nb.iter().all(Topology::is_valid));
        assert!(nb.contains(&Topology::new(vec![1, 1, 0]).unwrap()));
        assert!(nb.contains(&Topology::new(vec![1, 0, 0]).unwrap()));
        // Quadrotor 0 alone on the bottom level moving down would empty its level: no.
        assert!(nb.iter().all(|t| t.num_levels() <= 3));
    }

    #[test]
    fn a_shared_level_can_spawn_a_new_level() {
        let t = Topology::new(vec![0, 0, 1]).unwrap();
        let nb = t.neighbours(3);
        assert!(nb.contains(&Topology::new(vec![0, 1, 2]).unwrap()), "{nb:?}");
        assert!(nb.contains(&Topology::new(vec![1, 0, 2]).unwrap()));
        assert!(nb.iter().all(Topology::is_valid));
        // With at most 2 levels no new level appears.
        assert!(t.neighbours(2).iter().all(|x| x.num_levels() <= 2));
    }

    #[test]
    fn sensing_follows_adjacent_levels() {
        let t = Topology::new(vec![1, 0, 1]).unwrap();
        let p = |o, e| Pair { observer: o, observed: e };
        assert!(t.allows(p(Observer::Camera(0), Entity::Quadrotor(1))));
        assert!(!t.allows(p(Observer::Camera(0), Entity::Quadrotor(0))));
        assert!(t.allows(p(Observer::Quadrotor(1), Entity::Quadrotor(0))));
        assert!(!t.allows(p(Observer::Quadrotor(0), Entity::Quadrotor(2))));
        assert!(t.allows(p(Observer::Quadrotor(0), Entity::Target)));
        assert!(!t.allows(p(Observer::Quadrotor(1), Entity::Target)));
    }
}
