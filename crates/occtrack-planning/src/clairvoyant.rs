//! The clairvoyant reference (`clairvoyant`, MODEL.md §11.8): `robust`'s optimizer and cost,
//! planned from the truth.
//!
//! At every step it is shown what no real planner knows ([`crate::TruthPreview`]): the true
//! quadrotor positions and the target's true path over the horizon. It plans with `robust`'s
//! cost on the filter's covariance (the information the team will gather is still the filter's)
//! but with the means replaced by the truth: the quadrotors where they are, the target where it
//! is and will be (its true future positions instead of the constant-velocity prediction), and
//! availability at those exact positions (no slope flattening for an uncertain relative
//! position, since the relative positions are known). Its controls then pass the same safety
//! layer, on the same estimate, as every planner's.
//!
//! It is a reference, not a proof of a bound: it removes what estimation error does to planning
//! (a footprint centred on the estimate instead of the target, a turn seen late) and keeps the
//! optimizer, the horizon and the noise. A planner's error divided by the clairvoyant's on the
//! same seeds says how much of the error is the planner's. Without a truth (e.g. `occtrack plan`)
//! it plans from the belief as given.

use nalgebra::Vector2;
use occtrack_core::Scenario;
use occtrack_core::estimation::Belief;

use crate::planner::{Plan, PlanRequest, Planner};
use crate::sqp::SqpPlanner;

/// The clairvoyant reference planner.
#[derive(Debug, Clone)]
pub struct ClairvoyantPlanner {
    inner: SqpPlanner,
    belief: Option<Belief>,
    path: Vec<Vector2<f64>>,
    dt: f64,
    layout: occtrack_core::model::StateLayout,
}

impl ClairvoyantPlanner {
    /// The reference for `n` quadrotors: `robust` under `scenario`, with availability at the
    /// exact relative positions and without screening (its bounds assume the model's target
    /// prediction) and without the search for a lost target (it knows where the target is: its
    /// reach term aims at the true position).
    pub fn new(scenario: &Scenario, n: usize) -> Self {
        let mut s = scenario.clone();
        s.planner.screening = false;
        s.robust.search_coverage = 0.0;
        let inner = SqpPlanner::robust(&s, n);
        let layout = occtrack_core::model::JointModel::new(&s, n).layout;
        Self { inner, belief: None, path: Vec::new(), dt: s.world.dt, layout }
    }
}

impl Planner for ClairvoyantPlanner {
    fn name(&self) -> &'static str {
        "clairvoyant"
    }

    fn plan(&mut self, request: &PlanRequest<'_>) -> Plan {
        let Some(truth) = request.truth else {
            self.inner.cost_mut().set_target_path(None);
            return self.inner.plan(request);
        };
        let layout = &self.layout;
        let belief = match &mut self.belief {
            Some(b) => {
                b.clone_from(request.belief);
                b
            }
            none => none.insert(request.belief.clone()),
        };
        for (i, p) in truth.quadrotors.iter().enumerate() {
            belief.mean.fixed_rows_mut::<3>(layout.quadrotor(i)).copy_from(p);
        }
        let path = truth.target_path;
        let t = layout.target(0);
        belief.mean.fixed_rows_mut::<2>(t).copy_from(&path[0]);
        if path.len() > 1 {
            let v = (path[1] - path[0]) / self.dt;
            belief.mean.fixed_rows_mut::<2>(t + 2).copy_from(&v);
        }
        self.path.clear();
        self.path.extend_from_slice(&path[1..]);
        self.inner.cost_mut().set_target_path(Some(&self.path));
        self.inner.plan(&PlanRequest { belief, step: request.step, truth: request.truth, actuator: request.actuator })
    }

    fn reset(&mut self) {
        self.inner.reset();
    }

    fn set_warm_start(&mut self, z: &[f64]) -> bool {
        self.inner.set_warm_start(z)
    }

    fn parameters(&self) -> Vec<(String, f64)> {
        self.inner.parameters()
    }
}
