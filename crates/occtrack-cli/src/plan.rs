//! `occtrack plan`: one plan (or one cost evaluation) from a belief given as JSON.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::Args;
use occtrack_core::input::{MAX_DATA_BYTES, read_file, read_text};
use occtrack_planning::oneshot::{EvaluateResponse, PlanRequestInput, PlanResponse, control_blocks};
use occtrack_planning::{PlanRequest, PlannerKind, build_optimizer, build_planner};

use crate::output::print_stdout;

/// Arguments of `occtrack plan`.
#[derive(Debug, Args)]
pub struct PlanArgs {
    /// Request JSON (`-` for standard input): {"belief": {"mean": [...], "covariance": [[...]]},
    /// "warm_start_mps": [[[ux, uy, uz], ...], ...], "controls_mps": ..., "step": 0}; see README "One plan".
    #[arg(long)]
    request: PathBuf,
    /// Scenario TOML (cameras, sensor, planner settings); team.count is taken from the belief.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Planner: robust, hausman2016 (the paper's method; `ours` also works), hold, random, lattice,
    /// no-occlusion, level-based.
    #[arg(long, default_value = "robust")]
    planner: PlannerKind,
    /// Return the horizon cost J and its gradient at the request's "controls_mps" instead of
    /// optimizing (hausman2016, robust, no-occlusion).
    #[arg(long)]
    evaluate: bool,
    /// Seed of the sampling planners' random draws.
    #[arg(value_parser = crate::numbers::seed, long, default_value_t = 0)]
    seed: u64,
}

/// Plans (or evaluates) and prints the JSON response.
pub fn plan(args: PlanArgs) -> Result<()> {
    let text = if args.request.as_os_str() == "-" {
        read_text(std::io::stdin().lock(), MAX_DATA_BYTES).context("cannot read the request from standard input")?
    } else {
        read_file(&args.request, MAX_DATA_BYTES)
            .with_context(|| format!("cannot read request file {}", args.request.display()))?
    };
    let source =
        if args.request.as_os_str() == "-" { "standard input".to_owned() } else { args.request.display().to_string() };
    let request = PlanRequestInput::from_json_str(&text).with_context(|| format!("request {source} is not usable"))?;
    let n = request.quadrotors().with_context(|| format!("request {source} is not usable"))?;
    let belief = request.belief().with_context(|| format!("request {source} is not usable"))?;
    let mut scenario = crate::load_scenario(args.config.as_deref())?;
    if scenario.team.positions.as_ref().is_some_and(|p| p.len() != n) {
        bail!(
            "the belief has {n} quadrotors but the scenario lists {} team.positions",
            scenario.team.positions.as_ref().map_or(0, Vec::len)
        );
    }
    scenario.team.count = n;
    let scenario = scenario.validated().context("the scenario is not valid for the belief's team size")?;
    let u_max = scenario.quadrotor.u_max;
    if args.evaluate {
        let mut planner =
            build_optimizer(args.planner, &scenario, n).context("--evaluate needs a planner with a horizon cost")?;
        let cost = planner.cost_mut();
        let layout = cost.decision();
        let Some(controls) = &request.controls else {
            bail!(
                "--evaluate needs \"controls_mps\" in the request: {} decision blocks (or {} look-ahead steps, as a \
                 plan's response) of {n} [ux, uy, uz]",
                layout.blocks(),
                layout.lookahead()
            );
        };
        let z = PlanRequestInput::decision_vector("controls_mps", controls, &layout, u_max)
            .with_context(|| format!("request {source} is not usable"))?;
        cost.prepare(&belief);
        let mut grad = vec![0.0; z.len()];
        let j = cost
            .evaluate_with_gradient(&belief, &z, &mut grad)
            .context("the cost could not be evaluated at these controls")?;
        let response = EvaluateResponse {
            planner: args.planner.name().to_owned(),
            cost: j,
            gradient: control_blocks(&grad, &layout),
        };
        return print_stdout(&(serde_json::to_string_pretty(&response)? + "\n"));
    }
    if request.controls.is_some() {
        bail!("\"controls_mps\" is only read with --evaluate (the optimizer's start is \"warm_start_mps\")");
    }
    let mut planner = build_planner(args.planner, &scenario, n, args.seed)
        .with_context(|| format!("cannot build planner {}", args.planner))?;
    if let Some(w) = &request.warm_start {
        let layout = build_optimizer(args.planner, &scenario, n)
            .context("\"warm_start_mps\" is only used by a planner that optimises a horizon cost")?
            .decision();
        let z = PlanRequestInput::decision_vector("warm_start_mps", w, &layout, u_max)
            .with_context(|| format!("request {source} is not usable"))?;
        assert!(planner.set_warm_start(&z), "an SQP planner takes a start of its own dimension");
    }
    let plan = planner.plan(&PlanRequest::new(&belief, request.step));
    print_stdout(&(serde_json::to_string_pretty(&PlanResponse::new(args.planner.name(), &plan))? + "\n"))
}
