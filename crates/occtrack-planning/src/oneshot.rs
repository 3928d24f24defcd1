//! One plan from a belief, outside a closed loop: the request and response of `occtrack plan`
//! (docs/MODEL.md §14), for robot stacks and scripts.
//!
//! **Request** (JSON):
//!
//! ```json
//! {
//!   "belief": { "mean": [x1, y1, z1, …, xn, yn, zn, tx, ty, tvx, tvy],
//!               "covariance": [[…], …] },
//!   "warm_start_mps": [[[ux, uy, uz], … one per quadrotor], … one per decision block],
//!   "controls_mps": same shape (only for --evaluate),
//!   "step": 0
//! }
//! ```
//!
//! The mean is the joint state in the layout of [`occtrack_core::model::StateLayout`]
//! (quadrotor i at 3i…3i+2, then the target's position and velocity); the team size is
//! (len − 4)/3. The covariance is that state's, symmetric positive definite. A decision block is
//! one horizon step (or `robust.block_steps` of them). `warm_start_mps` (optional, m/s) is where the
//! optimizer starts (default: zeros, as at the first step of an episode); `step` (optional) is
//! the time-step index a planner may use (none of the built-in ones does). Unknown fields are
//! errors. Every error names the field it is about. The keys and their units are the table of
//! docs/MODEL.md §10.4; the names before it (`warm_start`, `controls`) are still read.

use nalgebra::{DMatrix, DVector, Vector3};
use occtrack_core::estimation::Belief;
use occtrack_core::model::StateLayout;
use serde::{Deserialize, Serialize};

use crate::decision::DecisionLayout;
use crate::planner::{ExitStatus, Plan};

/// A request could not be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RequestError {
    /// Not JSON, or not the request's shape.
    #[error("the request is not valid: {0}")]
    Parse(String),
    /// A field has an unusable value.
    #[error("{field}: {reason}")]
    Invalid {
        /// The field, e.g. `belief.covariance`.
        field: String,
        /// What is wrong, and what is expected.
        reason: String,
    },
}

fn invalid(field: &str, reason: impl Into<String>) -> RequestError {
    RequestError::Invalid { field: field.to_owned(), reason: reason.into() }
}

/// The belief of a request.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BeliefInput {
    /// Joint state mean, 3n + 4 numbers.
    pub mean: Vec<f64>,
    /// Joint state covariance, (3n + 4) rows of 3n + 4 numbers.
    pub covariance: Vec<Vec<f64>>,
}

/// Controls per decision block and quadrotor, m/s.
pub type ControlBlocks = Vec<Vec<[f64; 3]>>;

/// A request of `occtrack plan`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlanRequestInput {
    /// The belief to plan from.
    pub belief: BeliefInput,
    /// Where the optimizer starts (default zeros), m/s: `warm_start_mps` (or `warm_start`).
    #[serde(default, rename = "warm_start_mps", alias = "warm_start")]
    pub warm_start: Option<ControlBlocks>,
    /// The controls at which `--evaluate` evaluates the cost and its gradient, m/s:
    /// `controls_mps` (or `controls`).
    #[serde(default, rename = "controls_mps", alias = "controls")]
    pub controls: Option<ControlBlocks>,
    /// Time-step index.
    #[serde(default)]
    pub step: usize,
}

impl PlanRequestInput {
    /// Parses a request (a byte-order mark is skipped). A run's `summary.json` is a request
    /// too: its `initial_belief` (the same `mean` and `covariance`) is planned from at step 0.
    pub fn from_json_str(text: &str) -> Result<Self, RequestError> {
        let text = text.strip_prefix('\u{feff}').unwrap_or(text);
        let value: serde_json::Value = serde_json::from_str(text).map_err(|e| RequestError::Parse(e.to_string()))?;
        if let serde_json::Value::Object(map) = &value
            && !map.contains_key("belief")
            && let Some(initial) = map.get("initial_belief")
        {
            let belief = BeliefInput::deserialize(initial)
                .map_err(|e| RequestError::Parse(format!("initial_belief of a run's summary.json: {e}")))?;
            return Ok(Self { belief, warm_start: None, controls: None, step: 0 });
        }
        // Parsed again from the text, so that an error says its field, line and column.
        occtrack_core::settings::from_json_with_path(text).map_err(RequestError::Parse)
    }

    /// The team size of the belief: (len(mean) − 4)/3.
    pub fn quadrotors(&self) -> Result<usize, RequestError> {
        let len = self.belief.mean.len();
        if len < 7 || !(len - 4).is_multiple_of(3) {
            return Err(invalid(
                "belief.mean",
                format!(
                    "has {len} numbers; a team of n quadrotors and the target has 3n + 4 (7, 10, 13, …): each \
                     quadrotor's x, y, z, then the target's x, y, vx, vy (plan takes the paper's one \
                     constant-velocity target, not the Singer model or several targets)"
                ),
            ));
        }
        Ok((len - 4) / 3)
    }

    /// The belief, checked: finite, the covariance square of the mean's dimension, symmetric
    /// (to 10⁻⁹ of its largest entry; then made exactly symmetric) and positive definite.
    pub fn belief(&self) -> Result<Belief, RequestError> {
        let n = self.quadrotors()?;
        let dim = StateLayout::new(n).dim();
        let b = &self.belief;
        if let Some(i) = b.mean.iter().position(|v| !v.is_finite()) {
            return Err(invalid("belief.mean", format!("entry {i} is not a finite number")));
        }
        if b.covariance.len() != dim || b.covariance.iter().any(|r| r.len() != dim) {
            let rows = b.covariance.len();
            let bad = b.covariance.iter().position(|r| r.len() != dim);
            let detail = match bad {
                Some(r) if rows == dim => format!("row {r} has {} numbers", b.covariance[r].len()),
                _ => format!("it has {rows} rows"),
            };
            return Err(invalid(
                "belief.covariance",
                format!("must be {dim} rows of {dim} numbers (the mean has {dim}); {detail}"),
            ));
        }
        let cov = DMatrix::from_fn(dim, dim, |r, c| b.covariance[r][c]);
        if let Some(k) = cov.iter().position(|v| !v.is_finite()) {
            return Err(invalid(
                "belief.covariance",
                format!("entry ({}, {}) is not a finite number", k % dim, k / dim),
            ));
        }
        let scale = cov.amax();
        for r in 0..dim {
            for c in 0..r {
                if (cov[(r, c)] - cov[(c, r)]).abs() > 1e-9 * scale {
                    return Err(invalid(
                        "belief.covariance",
                        format!(
                            "is not symmetric: entry ({r}, {c}) = {:e} but ({c}, {r}) = {:e}",
                            cov[(r, c)],
                            cov[(c, r)]
                        ),
                    ));
                }
            }
        }
        let cov = (&cov + cov.transpose()) * 0.5;
        let belief = Belief { mean: DVector::from_column_slice(&b.mean), cov };
        belief.check("the request").map_err(|_| {
            // Said in terms of the state: the direction with the least variance and its value.
            let eig = nalgebra::SymmetricEigen::new(belief.cov.clone());
            let (k, smallest) = eig
                .eigenvalues
                .iter()
                .copied()
                .enumerate()
                .fold((0, f64::INFINITY), |a, (i, v)| if v < a.1 { (i, v) } else { a });
            let v = eig.eigenvectors.column(k);
            let entry = v.iamax();
            invalid(
                "belief.covariance",
                format!(
                    "is not positive definite: some combination of the state has a variance of {smallest:e} (every \
                     variance must be > 0), mostly along entry {entry} of the mean (in the layout: quadrotor i at \
                     3i…3i+2, then the target's x, y, vx, vy)"
                ),
            )
        })?;
        Ok(belief)
    }

    /// A control field (`warm_start` or `controls`) as the optimizer's decision vector in
    /// `layout`: its blocks of n controls, each component finite and within ±`u_max`. The field
    /// may hold one entry per decision block, or one per look-ahead step (each block repeated
    /// for its `block_steps` steps, the shape of a plan's response `controls_mps`), so that a
    /// response feeds the next request as it is; the steps of one block must then be equal.
    pub fn decision_vector(
        field: &str,
        value: &ControlBlocks,
        layout: &DecisionLayout,
        u_max: f64,
    ) -> Result<Vec<f64>, RequestError> {
        let (n, blocks, b) = (layout.quadrotors(), layout.blocks(), layout.block_steps());
        let per_step = b > 1 && value.len() == layout.lookahead();
        if !(value.len() == blocks || per_step) || value.iter().any(|e| e.len() != n) {
            let steps = if b > 1 {
                format!(
                    ", or {} look-ahead steps (each block repeated for its {b} steps, as a plan's response)",
                    layout.lookahead()
                )
            } else {
                String::new()
            };
            return Err(invalid(
                field,
                format!(
                    "must be {blocks} decision blocks (planner.horizon){steps} of {n} controls [ux, uy, uz], one \
                     per quadrotor; got {} entries of {:?}",
                    value.len(),
                    value.iter().map(Vec::len).collect::<Vec<_>>()
                ),
            ));
        }
        let stride = if per_step { b } else { 1 };
        if per_step {
            for (k, entry) in value.iter().enumerate() {
                let first = layout.first_step(layout.block_of_step(k));
                if k != first && *entry != value[first] {
                    return Err(invalid(
                        &format!("{field}[{k}]"),
                        format!(
                            "differs from {field}[{first}]: look-ahead steps {first}…{} share one decision block \
                             (robust.block_steps = {b}), so their controls must be equal",
                            first + b - 1
                        ),
                    ));
                }
            }
        }
        let mut z = vec![0.0; layout.dim()];
        for (e, entry) in value.iter().enumerate().step_by(stride) {
            for (i, u) in entry.iter().enumerate() {
                for (a, &v) in u.iter().enumerate() {
                    if !v.is_finite() || v.abs() > u_max {
                        return Err(invalid(
                            &format!("{field}[{e}][{i}][{a}]"),
                            format!("{v} must be finite and within ±{u_max} m/s (quadrotor.u_max)"),
                        ));
                    }
                }
                layout.set_control(&mut z, e / stride, i, &Vector3::from(*u));
            }
        }
        Ok(z)
    }
}

/// The decision vector `z` of `layout` as its blocks of n controls.
pub fn control_blocks(z: &[f64], layout: &DecisionLayout) -> ControlBlocks {
    (0..layout.blocks()).map(|k| (0..layout.quadrotors()).map(|i| layout.control(z, k, i).into()).collect()).collect()
}

/// The response of `occtrack plan`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlanResponse {
    /// The planner's name.
    pub planner: String,
    /// Why it stopped.
    pub status: ExitStatus,
    /// Optimizer iterations (0 for planners that do not iterate).
    pub iterations: usize,
    /// Cost evaluations.
    pub evaluations: usize,
    /// Cost of the plan (the planner's own objective).
    pub cost: f64,
    /// Cost of the warm start.
    pub initial_cost: f64,
    /// Wall time of the plan, ms.
    pub plan_time_ms: f64,
    /// The controls (`controls_mps`): one entry per horizon step, each one [ux, uy, uz] per
    /// quadrotor, m/s. The first is the one to execute.
    #[serde(rename = "controls_mps")]
    pub controls: Vec<Vec<[f64; 3]>>,
}

impl PlanResponse {
    /// The response for `plan` made by `planner`.
    pub fn new(planner: &str, plan: &Plan) -> Self {
        let n = plan.quadrotors.max(1);
        let controls =
            plan.sequence.chunks(n).map(|step| step.iter().map(|u: &Vector3<f64>| [u.x, u.y, u.z]).collect());
        Self {
            planner: planner.to_owned(),
            status: plan.report.status,
            iterations: plan.report.iterations,
            evaluations: plan.report.evaluations,
            cost: plan.report.cost,
            initial_cost: plan.report.initial_cost,
            plan_time_ms: plan.report.wall_time.as_secs_f64() * 1e3,
            controls: controls.collect(),
        }
    }
}

/// The response of `occtrack plan --evaluate`: the horizon cost J at the given controls and its
/// gradient, in the shape of the controls.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvaluateResponse {
    /// The planner whose cost this is.
    pub planner: String,
    /// J.
    pub cost: f64,
    /// ∂J/∂controls, per decision block and quadrotor (J per m/s).
    pub gradient: ControlBlocks,
}

#[cfg(test)]
mod tests {
    use super::*;

    fn request(mean: Vec<f64>, cov: Vec<Vec<f64>>) -> PlanRequestInput {
        PlanRequestInput { belief: BeliefInput { mean, covariance: cov }, warm_start: None, controls: None, step: 0 }
    }

    fn identity(d: usize, s: f64) -> Vec<Vec<f64>> {
        (0..d).map(|r| (0..d).map(|c| if r == c { s } else { 0.0 }).collect()).collect()
    }

    #[test]
    fn beliefs_are_checked_field_by_field() {
        let ok = request(vec![0.0; 10], identity(10, 0.01));
        assert_eq!(ok.quadrotors().unwrap(), 2);
        assert!(ok.belief().is_ok());
        let field = |r: &PlanRequestInput| match r.belief() {
            Err(RequestError::Invalid { field, reason }) => format!("{field}: {reason}"),
            other => panic!("{other:?}"),
        };
        assert!(field(&request(vec![0.0; 9], identity(9, 0.01))).starts_with("belief.mean: has 9"));
        assert!(field(&request(vec![0.0; 10], identity(7, 0.01))).contains("10 rows of 10"));
        let mut asym = identity(10, 0.01);
        asym[3][1] = 0.001;
        assert!(field(&request(vec![0.0; 10], asym)).contains("not symmetric: entry (3, 1)"));
        let mut indefinite = identity(10, 0.01);
        indefinite[4][4] = -1.0;
        assert!(field(&request(vec![0.0; 10], indefinite)).contains("not positive definite"));
        let mut nan = vec![0.0; 10];
        nan[5] = f64::NAN;
        assert!(field(&request(nan, identity(10, 0.01))).contains("entry 5"));
    }

    #[test]
    fn control_blocks_round_trip_and_are_bounded() {
        let blocks = vec![vec![[0.1, 0.2, 0.3], [0.4, 0.5, 0.6]], vec![[0.0, -0.1, 1.0], [1.0, 1.0, -1.0]]];
        let layout = DecisionLayout::new(2, 2, 1);
        let z = PlanRequestInput::decision_vector("warm_start_mps", &blocks, &layout, 1.0).unwrap();
        // Block-major, quadrotor within block (the layout's order), as written.
        assert_eq!(z[..6], [0.1, 0.2, 0.3, 0.4, 0.5, 0.6]);
        assert_eq!(control_blocks(&z, &layout), blocks);
        let three = DecisionLayout::new(2, 3, 1);
        let err = PlanRequestInput::decision_vector("warm_start_mps", &blocks, &three, 1.0).unwrap_err();
        assert!(err.to_string().starts_with("warm_start_mps: must be 3 decision blocks"), "{err}");
        let err = PlanRequestInput::decision_vector("controls_mps", &blocks, &layout, 0.5).unwrap_err();
        assert!(err.to_string().starts_with("controls_mps[0][1][2]: 0.6"), "{err}");
    }

    #[test]
    fn a_response_shape_feeds_a_request() {
        // Two blocks of three steps: the response lists six look-ahead steps, each block's
        // three equal; read back, they give the two blocks.
        let blocks = vec![vec![[0.1, 0.2, 0.3]], vec![[-0.4, 0.5, 0.0]]];
        let layout = DecisionLayout::new(1, 2, 3);
        let steps: ControlBlocks = (0..6).map(|k| blocks[k / 3].clone()).collect();
        let from_steps = PlanRequestInput::decision_vector("warm_start_mps", &steps, &layout, 1.0).unwrap();
        let from_blocks = PlanRequestInput::decision_vector("warm_start_mps", &blocks, &layout, 1.0).unwrap();
        assert_eq!(from_steps, from_blocks);
        assert_eq!(control_blocks(&from_steps, &layout), blocks);
        // Unequal steps of one block, or a count that is neither, are errors naming the entry.
        let mut uneven = steps.clone();
        uneven[4][0][1] = 0.6;
        let err = PlanRequestInput::decision_vector("warm_start_mps", &uneven, &layout, 1.0).unwrap_err();
        assert!(err.to_string().starts_with("warm_start_mps[4]: differs from warm_start_mps[3]"), "{err}");
        let err = PlanRequestInput::decision_vector("controls_mps", &steps[..5].to_vec(), &layout, 1.0).unwrap_err();
        assert!(
            err.to_string().contains("must be 2 decision blocks (planner.horizon), or 6 look-ahead steps"),
            "{err}"
        );
        // An out-of-range entry names its look-ahead step.
        let mut fast = steps;
        for e in &mut fast[3..] {
            e[0][0] = -1.5;
        }
        let err = PlanRequestInput::decision_vector("controls_mps", &fast, &layout, 1.0).unwrap_err();
        assert!(err.to_string().starts_with("controls_mps[3][0][0]: -1.5"), "{err}");
    }

    #[test]
    fn unknown_fields_are_errors() {
        let e = PlanRequestInput::from_json_str(r#"{"belief": {"mean": [], "covariance": []}, "warmstart": []}"#);
        assert!(matches!(e, Err(RequestError::Parse(m)) if m.contains("warmstart")));
    }
}
