//! `occtrack replay --bag DIR`: the joint EKF run offline on a rosbag2 bag's commands and
//! measurements (docs/MODEL.md §18.1).

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;
use occtrack_planning::PlannerKind;
use serde::Serialize;

use crate::output::{StagedDir, note, print_stdout};

/// Arguments of `occtrack replay`.
#[derive(Debug, Args)]
pub struct ReplayArgs {
    /// The rosbag2 folder (metadata.yaml and one MCAP file), written by `occtrack run --bag` or
    /// any tool, with the topics of docs/MODEL.md §18.
    #[arg(long)]
    bag: PathBuf,
    /// Scenario TOML of the flight (model, cameras, team layout, trajectory for the initial
    /// belief); every setting not given keeps its docs/MODEL.md default.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Change one scalar setting of the scenario by its dotted key (repeatable; after --config).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<String>,
    /// Number of quadrotors of the flight, as `run --quadrotors` (default: the scenario's).
    #[arg(value_parser = crate::numbers::whole, long, allow_negative_numbers = true)]
    quadrotors: Option<usize>,
    /// Number of targets of the flight, as `run --targets` (copies on a ring; default: the
    /// scenario's).
    #[arg(value_parser = crate::numbers::whole, long, allow_negative_numbers = true)]
    targets: Option<usize>,
    /// Also plan at every step with this planner (robust, hausman2016, no-occlusion, …; with
    /// the scenario's safety layer) on the replayed belief, and write what it would have
    /// commanded beside what was executed (`q{i}_plan_{x,y,z}_mps` in steps.csv).
    #[arg(long)]
    planner: Option<PlannerKind>,
    #[command(flatten)]
    out: crate::output::OutArgs,
}

/// `summary.json` of a replay.
#[derive(Debug, Serialize)]
struct ReplaySummary {
    bag: String,
    /// The planner replayed beside the executed commands, if any.
    planner: Option<&'static str>,
    trajectory: String,
    seed: u64,
    steps: usize,
    quadrotors: usize,
    target_count: usize,
    bag_messages: usize,
    fused_measurements: usize,
    unused_measurements: usize,
    skipped_topics: Vec<String>,
    /// Steps × targets with the target's truth in the bag (the errors' sample).
    truth_samples: usize,
    mean_error_m: Option<f64>,
    max_error_m: Option<f64>,
    rmse_m: Option<f64>,
    mean_target_trace: f64,
}

/// Replays the bag and writes steps.csv and summary.json.
pub fn replay(args: ReplayArgs) -> Result<()> {
    let scenario = crate::with_team(
        crate::with_settings(crate::load_scenario(args.config.as_deref())?, &args.set)?,
        args.quadrotors,
        args.targets,
    )?;
    let scenario =
        scenario.validated().context("the scenario of --config, --set, --quadrotors and --targets is invalid")?;
    if !scenario.sensor.labelled {
        note(
            "warning: the scenario's detections are unlabelled; the replay fuses each as a measurement of the target \
             the bag files it under (the association weights are not in a bag), so its estimates are not the run's",
        );
    }
    if crate::output::overlapping(&args.bag, &args.out.out) {
        anyhow::bail!(
            "--out {} and --bag {} overlap; write the replay into a folder of its own (it would replace the bag)",
            args.out.out.display(),
            args.bag.display()
        );
    }
    let out = StagedDir::begin(&args.out.out, args.out.force)?;
    let bag =
        occtrack_ros::read_bag(&args.bag).with_context(|| format!("cannot read the bag {}", args.bag.display()))?;
    let mut planner = match args.planner {
        Some(kind) => Some(
            occtrack_planning::build_planner(kind, &scenario, scenario.team.count, scenario.simulation.seed)
                .with_context(|| format!("cannot build the planner {kind} for the replay"))?,
        ),
        None => None,
    };
    let replayed = occtrack_ros::replay(
        &scenario,
        &bag,
        planner.as_mut().map(|p| p.as_mut() as &mut dyn occtrack_planning::Planner),
    )
    .with_context(|| {
        format!("cannot replay {} (give the flight's scenario with --config or --set)", args.bag.display())
    })?;
    let errors = replayed.errors();
    let trajectory =
        occtrack_sim::TargetPath::for_scenario(&scenario).context("the scenario's trajectory cannot be built")?.name;
    let steps = replayed.steps.len();
    let summary = ReplaySummary {
        bag: args.bag.display().to_string(),
        planner: args.planner.map(|k| k.name()),
        trajectory,
        seed: scenario.simulation.seed,
        steps,
        quadrotors: scenario.team.count,
        target_count: scenario.target_count(),
        bag_messages: bag.messages,
        fused_measurements: replayed.steps.iter().map(|s| s.measurements).sum(),
        unused_measurements: replayed.unused_measurements,
        skipped_topics: bag.skipped_topics.clone(),
        truth_samples: errors.map_or(0, |e| e.3),
        mean_error_m: errors.map(|e| e.0),
        max_error_m: errors.map(|e| e.1),
        rmse_m: errors.map(|e| e.2),
        mean_target_trace: replayed.steps.iter().flat_map(|s| s.target_traces.iter()).sum::<f64>()
            / (steps * scenario.target_count()).max(1) as f64,
    };
    let write = |name: &str, text: String| {
        std::fs::write(out.path().join(name), text)
            .with_context(|| format!("cannot write {name} into {}", args.out.out.display()))
    };
    write("steps.csv", replayed.steps_csv())?;
    write("summary.json", serde_json::to_string_pretty(&summary)? + "\n")?;
    let dir = out.commit()?;
    if summary.unused_measurements > 0 {
        note(&format!(
            "warning: {} measurements are stamped outside every step (at or before the first command, or after the last \
             step's end) and were not fused",
            summary.unused_measurements
        ));
    }
    let error =
        summary.mean_error_m.map_or_else(|| "no truth in the bag".to_owned(), |e| format!("mean error {e:.4} m"));
    print_stdout(&format!(
        "replayed {steps} steps of {} ({} measurements fused): {error}; outputs in {}\n",
        args.bag.display(),
        summary.fused_measurements,
        dir.display()
    ))
}
