//! The "hold still" reference planner: u = 0 for every quadrotor.

use std::time::Instant;

use nalgebra::Vector3;

use crate::planner::{ExitStatus, Plan, PlanReport, PlanRequest, Planner};

/// Always returns zero velocity.
#[derive(Debug, Clone)]
pub struct HoldPlanner {
    n: usize,
}

impl HoldPlanner {
    /// Hold planner for `n` quadrotors.
    pub fn new(n: usize) -> Self {
        Self { n }
    }
}

impl Planner for HoldPlanner {
    fn name(&self) -> &'static str {
        "hold"
    }

    fn plan(&mut self, _request: &PlanRequest<'_>) -> Plan {
        let start = Instant::now();
        Plan {
            sequence: vec![Vector3::zeros(); self.n],
            quadrotors: self.n,
            report: PlanReport {
                status: ExitStatus::Selected,
                iterations: 0,
                evaluations: 0,
                cost: f64::NAN,
                initial_cost: f64::NAN,
                wall_time: start.elapsed(),
                pairs: 0,
                searching: false,
                anchoring: false,
            },
        }
    }
}
