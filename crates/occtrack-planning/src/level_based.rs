//! The level-based 2D baseline with topology switching (Hausman et al., "Cooperative control
//! for target tracking with onboard sensing", ISER 2014, DOI 10.1007/978-3-319-23778-7_58, and
//! "Cooperative multi-robot control for target localization and tracking with onboard
//! sensing", IJRR 34(13), 2015, DOI 10.1177/0278364915602321; MODEL.md §7).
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
//! **Choices the paper leaves open, made here:**
//! * Within a topology the allowed pairs keep the frustum-only smooth availability (no
//!   occlusions), so the planar controls still keep the quadrotors in each other's view.
//! * Levels have fixed altitudes: there are `floor((level_top_altitude − sensor.near) /
//!   level_spacing) + 1` altitude slots (so that the lowest can still see the ground), and a
//!   topology's levels are its occupied slots. A neighbour moves one quadrotor one slot up or
//!   down: onto an occupied slot, into a gap left by a level that emptied, or — only if the
//!   mover's level keeps at least one member — onto a new slot above the top or below the
//!   bottom level. A slot that empties stops being a level; no other quadrotor moves.
//! * The initial topology puts each quadrotor on the slot nearest its altitude.
//! * A switch is not instantaneous: vertical velocity is
//!   clamp((z_slot − z)/Δt, ±v_s) with v_s = min(u_max, level_spacing / (level_switch_steps·Δt)),
//!   so a switch takes at least `level_switch_steps` steps; while any quadrotor is more than
//!   10% of the level spacing from its slot's altitude, no further switch is considered.
//! * The cost is the paper's horizon cost (trace, collision and effort terms), as for every
//!   other method, so that the comparison differs only in the planner.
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
use crate::solver::{SolverExit, SqpSettings, TrustRegionSqp, deadline_after};

/// An assignment of quadrotors to sensing levels.
///
/// Levels have fixed altitudes: slot σ ∈ {0, …, S−1} flies at `level_top_altitude −
/// σ·level_spacing` (σ = 0 highest). The *levels* of a topology are its occupied slots in
/// order from the top; a quadrotor's level is the rank of its slot among them, so levels are
/// always numbered 0…L−1 without gaps, and a slot that empties simply stops being a level
/// (the others keep their altitudes).
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct Topology {
    slots: Vec<usize>,
    max_levels: usize,
}

impl Topology {
    /// A topology from per-quadrotor slots; `None` if a slot is not below `max_levels`.
    pub fn new(slots: Vec<usize>, max_levels: usize) -> Option<Self> {
        let t = Self { slots, max_levels };
        t.is_valid().then_some(t)
    }

    /// Altitude slot of every quadrotor.
    pub fn slots(&self) -> &[usize] {
        &self.slots
    }

    /// Occupied slots, top first.
    fn occupied(&self) -> Vec<usize> {
        let mut o = self.slots.clone();
        o.sort_unstable();
        o.dedup();
        o
    }

    /// Level (0 = top) of every quadrotor: the rank of its slot among the occupied ones.
    pub fn levels(&self) -> Vec<usize> {
        let o = self.occupied();
        self.slots.iter().map(|s| o.binary_search(s).expect("occupied")).collect()
    }

    /// Number of levels L.
    pub fn num_levels(&self) -> usize {
        self.occupied().len()
    }

    /// Every quadrotor is on one slot inside the range (so its level is one of 0…L−1).
    pub fn is_valid(&self) -> bool {
        !self.slots.is_empty() && self.slots.iter().all(|&s| s < self.max_levels)
    }

    /// Each quadrotor on the slot nearest its altitude.
    pub fn from_altitudes(altitudes: &[f64], top: f64, spacing: f64, max_levels: usize) -> Self {
        let slots = altitudes
            .iter()
            .map(|z| (((top - z) / spacing).round().max(0.0) as usize).min(max_levels.saturating_sub(1)))
            .collect();
        Self { slots, max_levels }
    }

    /// The neighbouring topologies: one quadrotor moved one slot up or down. Joining an
    /// occupied slot is always allowed; opening a new level above the top or below the bottom
    /// level only if the mover's level keeps at least one member; moving into a gap between
    /// levels (left by a level that emptied) is allowed.
    pub fn neighbours(&self) -> Vec<Topology> {
        let occupied = self.occupied();
        let (top, bottom) = (occupied[0], occupied[occupied.len() - 1]);
        let mut out: Vec<Topology> = Vec::new();
        for i in 0..self.slots.len() {
            let si = self.slots[i];
            let shared = self.slots.iter().filter(|&&x| x == si).count() > 1;
            for target in [si.checked_sub(1), Some(si + 1)].into_iter().flatten() {
                if target >= self.max_levels {
                    continue;
                }
                let opens_extreme = !occupied.contains(&target) && (target < top || target > bottom);
                if opens_extreme && !shared {
                    continue;
                }
                let mut slots = self.slots.clone();
                slots[i] = target;
                let t = Topology { slots, max_levels: self.max_levels };
                if !out.contains(&t) {
                    out.push(t);
                }
            }
        }
        out
    }

    /// Whether `pair` is a measurement of this topology.
    pub fn allows(&self, pair: Pair) -> bool {
        Self::allowed(&self.levels(), pair)
    }

    /// Writes into `mask` whether each of `pairs` is a measurement of this topology (the levels
    /// are computed once).
    pub fn pair_mask(&self, pairs: &[Pair], mask: &mut [bool]) {
        let levels = self.levels();
        for (m, &p) in mask.iter_mut().zip(pairs) {
            *m = Self::allowed(&levels, p);
        }
    }

    fn allowed(levels: &[usize], pair: Pair) -> bool {
        let bottom = levels.iter().max().copied().unwrap_or(0);
        match (pair.observer, pair.observed) {
            (Observer::Camera(_), Entity::Quadrotor(j)) => levels[j] == 0,
            (Observer::Camera(_), Entity::Target(_)) => false,
            (Observer::Quadrotor(i), Entity::Quadrotor(j)) => levels[j] == levels[i] + 1,
            (Observer::Quadrotor(i), Entity::Target(_)) => levels[i] == bottom,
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
    time_limit_ms: f64,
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
            // The effort term's curvature on a planar control held over h steps: 2γh.
            solver: TrustRegionSqp::new(
                SqpSettings::from_planner(&scenario.planner, (2.0 * scenario.planner.gamma * h as f64).max(1e-6)),
                2 * n,
            ),
            topology: None,
            top: b.level_top_altitude,
            spacing: b.level_spacing,
            max_levels,
            switch_speed: u_max.min(b.level_spacing / (b.level_switch_steps as f64 * dt)),
            u_max,
            dt,
            planar: vec![0.0; 2 * n],
            switches: 0,
            time_limit_ms: scenario.planner.time_limit_ms,
        }
    }

    fn deadline(&self, start: Instant) -> Option<Instant> {
        deadline_after(start, self.time_limit_ms)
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

    fn altitude(&self, slot: usize) -> f64 {
        self.top - slot as f64 * self.spacing
    }

    fn vertical_speeds(&self, topology: &Topology, altitudes: &[f64]) -> Vec<f64> {
        altitudes
            .iter()
            .zip(topology.slots())
            .map(|(z, &slot)| ((self.altitude(slot) - z) / self.dt).clamp(-self.switch_speed, self.switch_speed))
            .collect()
    }

    /// Optimises the planar controls for `topology`; returns (cost, planar controls, status,
    /// iterations).
    fn optimise(
        &mut self,
        belief: &Belief,
        topology: &Topology,
        altitudes: &[f64],
        deadline: Option<Instant>,
    ) -> (f64, Vec<f64>, ExitStatus, usize) {
        let n = altitudes.len();
        let h = self.cost.horizon();
        topology.pair_mask(self.cost.pairs(), &mut self.mask);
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
            let v = cost.evaluate_with_gradient(belief, full, grad_full)?;
            g.fill(0.0);
            for k in 0..h {
                for i in 0..n {
                    let o = (k * n + i) * 3;
                    g[2 * i] += grad_full[o];
                    g[2 * i + 1] += grad_full[o + 1];
                }
            }
            Ok(v)
        };
        self.solver.reset();
        let st = self.solver.minimize(&mut f, &mut z, &lo, &hi, deadline);
        // A topology whose cost cannot be evaluated is never chosen.
        let value = if st.exit == SolverExit::EvaluationFailed { f64::INFINITY } else { st.cost };
        (value, z, st.exit.into(), st.iterations)
    }
}

impl Planner for LevelBasedPlanner {
    fn name(&self) -> &'static str {
        "level-based"
    }

    fn plan(&mut self, request: &PlanRequest<'_>) -> Plan {
        let start = Instant::now();
        self.cost.set_actuator(request.actuator);
        let layout = occtrack_core::model::StateLayout::new(self.cost.quadrotors());
        let n = layout.quadrotors();
        let altitudes: Vec<f64> = (0..n).map(|i| layout.quad_position(&request.belief.mean, i).z).collect();
        let current = match self.topology.take() {
            Some(t) => t,
            None => Topology::from_altitudes(&altitudes, self.top, self.spacing, self.max_levels),
        };
        let switching = altitudes
            .iter()
            .zip(current.slots())
            .any(|(z, &slot)| (z - self.altitude(slot)).abs() > 0.1 * self.spacing);
        let mut candidates = vec![current.clone()];
        if !switching {
            candidates.extend(current.neighbours());
        }
        let evals0 = self.cost.evaluations();
        let mut best: Option<(f64, Vec<f64>, ExitStatus, Topology)> = None;
        let mut iterations = 0;
        for t in candidates {
            let (c, planar, status, it) = self.optimise(request.belief, &t, &altitudes, self.deadline(start));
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
                pairs: self.cost.stats().pairs / self.cost.lookahead().max(1),
                searching: false,
                anchoring: false,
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
    fn only_the_mover_changes_slot() {
        // Chain on slots 2, 1, 0 (1 m, 2 m, 3 m). Quadrotor 1 moving up joins slot 0: the
        // middle slot empties and stops being a level, quadrotor 0 stays at slot 2 (1 m).
        let chain = Topology::new(vec![2, 1, 0], 3).unwrap();
        let nb = chain.neighbours();
        let up = Topology::new(vec![2, 0, 0], 3).unwrap();
        assert!(nb.contains(&up));
        assert_eq!(up.levels(), vec![1, 0, 0]);
        for t in &nb {
            assert_eq!((0..3).filter(|&i| t.slots()[i] != chain.slots()[i]).count(), 1);
        }
        // Nobody alone on the bottom or top slot can open a new level, and slots stay in range.
        assert!(nb.iter().all(|t| t.num_levels() <= 3 && t.is_valid()));
    }

    #[test]
    fn a_shared_level_can_open_a_new_level_and_gaps_can_be_refilled() {
        let t = Topology::new(vec![1, 1, 2], 3).unwrap();
        let nb = t.neighbours();
        assert!(nb.contains(&Topology::new(vec![0, 1, 2], 3).unwrap()), "{nb:?}");
        // Quadrotor 2 alone at the bottom cannot go lower (no slot 3) but can join slot 1.
        assert!(nb.contains(&Topology::new(vec![1, 1, 1], 3).unwrap()));
        // A gap (slot 1 empty) can be refilled by a lone mover.
        let gap = Topology::new(vec![0, 2], 3).unwrap();
        assert!(gap.neighbours().contains(&Topology::new(vec![1, 2], 3).unwrap()));
        assert!(Topology::new(vec![3], 3).is_none());
    }

    #[test]
    fn sensing_follows_adjacent_levels() {
        // Slots 1, 0, 1 (the levels are slot 0 then slot 1).
        let t = Topology::new(vec![1, 0, 1], 3).unwrap();
        let p = |o, e| Pair { observer: o, observed: e };
        assert!(t.allows(p(Observer::Camera(0), Entity::Quadrotor(1))));
        assert!(!t.allows(p(Observer::Camera(0), Entity::Quadrotor(0))));
        assert!(t.allows(p(Observer::Quadrotor(1), Entity::Quadrotor(0))));
        assert!(!t.allows(p(Observer::Quadrotor(0), Entity::Quadrotor(2))));
        assert!(t.allows(p(Observer::Quadrotor(0), Entity::Target(0))));
        assert!(!t.allows(p(Observer::Quadrotor(1), Entity::Target(0))));
        // With a gap (slots 0 and 2), the level below slot 0 is slot 2.
        let g = Topology::new(vec![0, 2], 3).unwrap();
        assert!(g.allows(p(Observer::Quadrotor(0), Entity::Quadrotor(1))));
        assert!(g.allows(p(Observer::Quadrotor(1), Entity::Target(0))));
    }
}
