//! `occtrack run`: one closed-loop episode.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::Args;
use occtrack_core::Scenario;
use occtrack_core::settings::TrajectoryKind;
use occtrack_experiments::format::count;
use occtrack_experiments::{CalibrationMode, calibrate};
use occtrack_planning::{ExitStatus, PlannerKind};
use occtrack_report::{RunSummary, write_run};
use occtrack_sim::{FlightOptions, TargetPath, TrajectoryName, fly};

use crate::output::{StagedDir, note, print_stdout};

/// Arguments of `occtrack run`.
#[derive(Debug, Args)]
pub struct RunArgs {
    /// Scenario TOML; every setting not given keeps its docs/MODEL.md default.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Planner: robust (the one to fly), hausman2016 (the paper's method; `ours` also works),
    /// hold, random, lattice, no-occlusion, level-based, or clairvoyant (robust planned from the simulator's truth: a
    /// reference, not a planner a robot can run).
    #[arg(long, default_value = "robust")]
    planner: PlannerKind,
    /// Reproduce the paper as published: no safety layer and the raw trace in the cost
    /// (every other setting as given).
    #[arg(long)]
    as_published: bool,
    /// Built-in target trajectory: figure-eight, spiral, random-walk (default: the scenario's).
    #[arg(long, conflicts_with = "trajectory_csv")]
    trajectory: Option<TrajectoryName>,
    /// Target trajectory from a CSV file: columns t,x,y or time_s,x_m,y_m (s, m; found by the
    /// header's names, any order), linearly interpolated; it must cover the episode
    #[arg(long)]
    trajectory_csv: Option<PathBuf>,
    /// With --trajectory-csv: hold the file's first and last points where it does not cover
    /// the episode (trajectory.hold_last), instead of an error
    #[arg(long)]
    hold_last: bool,
    /// Number of quadrotors (default: the scenario's team.count).
    #[arg(value_parser = crate::numbers::whole, long, allow_negative_numbers = true)]
    quadrotors: Option<usize>,
    /// Number of targets: N copies of the scenario's [target] and [trajectory], the paths 1 m
    /// from the trajectory's offset in the directions 2πj/N (docs/MODEL.md §8; default: the
    /// scenario's, one without [[targets]])
    #[arg(value_parser = crate::numbers::whole, long, allow_negative_numbers = true, conflicts_with = "decentralized")]
    targets: Option<usize>,
    /// Planning horizon in decision steps (default: the scenario's planner.horizon; robust holds each for robust.block_steps steps)
    #[arg(value_parser = crate::numbers::whole, long, allow_negative_numbers = true)]
    horizon: Option<usize>,
    /// Number of time steps (default: the scenario's simulation.steps).
    #[arg(value_parser = crate::numbers::whole, long, allow_negative_numbers = true)]
    steps: Option<usize>,
    /// Seed of every random draw (default: the scenario's simulation.seed).
    #[arg(value_parser = crate::numbers::seed, long, allow_negative_numbers = true)]
    seed: Option<u64>,
    #[command(flatten)]
    out: crate::output::OutArgs,
    /// Change one scalar setting of the scenario by its dotted key, e.g. --set
    /// sensor.fov_x_deg=30 (repeatable; applied after --config and before the other flags;
    /// `occtrack defaults` lists every key)
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<String>,
    /// Leave the plan_time_ms column of steps.csv empty, so that the file is byte-for-byte
    /// reproducible from the seed (wall time is the only quantity that is not).
    #[arg(long)]
    no_timing: bool,
    /// Also write run.gif: an animation of the top and side views (bodies, camera frusta,
    /// target and estimate), at most 100 frames.
    #[arg(long)]
    animate: bool,
    /// Also write the episode as a rerun recording (view with `rerun FILE`; needs a build with
    /// `--features rerun`).
    #[arg(long)]
    rerun: Option<PathBuf>,
    /// Also write the episode as a rosbag2 bag into this folder (metadata.yaml and one MCAP
    /// file; ROS 2's common_interfaces types, which ros2 bag, Foxglove and rosbags open as they
    /// are; topics and stamps in docs/MODEL.md §18). Like --out, it may be new, empty or an
    /// earlier occtrack output (replaced only with --force)
    #[arg(long)]
    bag: Option<PathBuf>,
    /// Decentralized: every quadrotor its own agent (own filter, planner and safety layer),
    /// sharing only messages (docs/MODEL.md §15); writes team_steps.csv, summary.json and
    /// team.png.
    #[arg(long, conflicts_with_all = ["animate", "rerun", "bag", "as_published"])]
    decentralized: bool,
    /// Transport of --decentralized: zenoh (one Zenoh session per agent over loopback TCP; the
    /// default when built with the zenoh feature) or memory (an in-process bus; same results).
    #[arg(long, requires = "decentralized")]
    transport: Option<crate::team::Transport>,
    /// First loopback port of the agents' Zenoh mesh (ports P … P + n).
    #[arg(value_parser = crate::numbers::port, long, default_value_t = 7447, requires = "decentralized")]
    base_port: u16,
    /// Real-time mode of --decentralized: the world paces the steps at Δt.
    #[arg(long, requires = "decentralized")]
    real_time: bool,
    #[command(flatten)]
    comm: crate::team::CommArgs,
}

/// The scenario of the arguments: the file (or defaults) with the command-line overrides.
fn scenario_of(args: &RunArgs) -> Result<Scenario> {
    let mut s = crate::with_settings(crate::load_scenario(args.config.as_deref())?, &args.set)?;
    if let Some(h) = args.horizon {
        s.planner.horizon = h;
    }
    if let Some(k) = args.steps {
        s.simulation.steps = k;
    }
    if let Some(seed) = args.seed {
        s.simulation.seed = seed;
    }
    if let Some(t) = args.trajectory {
        s.trajectory.kind = t.kind();
    }
    if let Some(p) = &args.trajectory_csv {
        s.trajectory.kind = TrajectoryKind::Csv;
        s.trajectory.csv = Some(p.clone());
    }
    if args.hold_last {
        s.trajectory.hold_last = true;
    }
    s = crate::with_team(s, args.quadrotors, args.targets)?;
    if args.as_published {
        s = s.as_published();
    }
    args.comm.apply(&mut s)?;
    s.validated().map_err(|e| {
        // Name the flag that set the field, if one did.
        let flag = match &e {
            occtrack_core::error::SettingsError::Invalid { field, .. } => match field.as_str() {
                "team.count" if args.quadrotors.is_some() => Some("--quadrotors"),
                "planner.horizon" if args.horizon.is_some() => Some("--horizon"),
                "simulation.steps" if args.steps.is_some() => Some("--steps"),
                "communication.drop" if args.comm.drop.is_some() => Some("--drop"),
                "communication.window" if args.comm.delay.is_some() => Some("--delay"),
                f if f.starts_with("communication.kill") && !args.comm.kill.is_empty() => Some("--kill"),
                _ => None,
            },
            _ => None,
        };
        anyhow::Error::new(e).context(match flag {
            Some(f) => format!("{f} gives an invalid scenario"),
            None => "the command-line options give an invalid scenario".to_owned(),
        })
    })
}

/// Runs the episode and writes its outputs.
pub fn run(args: RunArgs) -> Result<()> {
    if args.rerun.is_some() && !cfg!(feature = "rerun") {
        bail!(
            "--rerun needs occtrack built with the rerun feature: cargo build --release -p occtrack-cli --features rerun"
        );
    }
    let scenario = scenario_of(&args)?;
    if !args.decentralized && (args.comm.drop.is_some() || args.comm.delay.is_some() || !args.comm.kill.is_empty()) {
        bail!("--drop, --delay and --kill act on the messages of a decentralized team: add --decentralized");
    }
    if args.decentralized {
        let path = TargetPath::for_scenario(&scenario)?;
        let out = StagedDir::begin(&args.out.out, args.out.force)?;
        let run = crate::team::DecentralizedRun {
            scenario: &scenario,
            path: &path,
            planner: crate::team::team_planner(args.planner)?,
            transport: args.transport,
            base_port: args.base_port,
            real_time: args.real_time,
            timing: !args.no_timing,
        };
        return crate::team::run_decentralized(run, out, &args.out.out);
    }
    let n = scenario.team.count;
    let steps = scenario.simulation.steps;
    let path = TargetPath::for_scenario(&scenario)?;
    let out = StagedDir::begin(&args.out.out, args.out.force)?;
    let bag_dir = match &args.bag {
        Some(_) if scenario.asynchronous() => bail!(
            "--bag: the scenario gives some camera its own rate_hz or latency_s (docs/MODEL.md §3.2), and a bag's \
             replay fuses measurements on the tick; fly it without --bag"
        ),
        Some(b) if crate::output::overlapping(b, &args.out.out) => {
            bail!(
                "--bag {} and --out {} overlap; give the bag a folder of its own",
                b.display(),
                args.out.out.display()
            )
        }
        Some(b) => Some(StagedDir::begin_for(b, args.out.force, "--bag")?),
        None => None,
    };
    let mut scenario = scenario;
    let sampling = matches!(args.planner, PlannerKind::Random | PlannerKind::Lattice);
    if sampling && (scenario.baselines.random_samples == 0 || scenario.baselines.lattice_samples == 0) {
        let mode = if args.no_timing { CalibrationMode::Work } else { CalibrationMode::WallTime };
        note("calibrating the sample count against the optimizer's step time ...");
        // The samplers get the step time of the optimizer they stand beside: the paper's when
        // reproducing the paper, robust otherwise.
        let reference = if args.as_published { PlannerKind::Hausman2016 } else { PlannerKind::Robust };
        let cal = calibrate(&scenario, n, reference, mode).context("calibration of the sampling baseline failed")?;
        if scenario.baselines.random_samples == 0 {
            scenario.baselines.random_samples = cal.random_samples;
        }
        if scenario.baselines.lattice_samples == 0 {
            scenario.baselines.lattice_samples = cal.lattice_samples;
        }
    }
    let scenario = scenario;
    let options = FlightOptions {
        timing: !args.no_timing,
        log_measurements: true,
        keep_replay: args.rerun.is_some() || args.bag.is_some(),
        cancel: None,
    };
    let bar = crate::progress::Progress::new(&format!("{} on {}", args.planner, path.name), steps as u64, "steps");
    let (episode, _, planner) = fly(&scenario, args.planner, options, |_| bar.inc(1)).context("the episode failed")?;
    bar.finish();

    let summary = RunSummary::new(args.planner.name(), &path.name, &scenario, &episode, planner.parameters());
    let warnings = write_run(out.path(), &summary, &episode, &scenario, !args.no_timing)
        .with_context(|| format!("cannot write the outputs into {}", args.out.out.display()))?;
    for w in warnings {
        note(&format!("warning: {w}"));
    }
    if args.animate {
        let warnings = occtrack_report::write_animation(out.path(), &summary, &episode, &scenario)
            .with_context(|| format!("cannot write run.gif into {}", args.out.out.display()))?;
        for w in warnings {
            note(&format!("warning: {w}"));
        }
    }
    let bag = match (bag_dir, &args.bag) {
        (Some(staged), Some(b)) => {
            let name = b.file_name().map_or_else(|| "occtrack".to_owned(), |n| n.to_string_lossy().into_owned());
            let written = occtrack_ros::write_episode_bag(&episode, &scenario, staged.path(), &name)
                .with_context(|| format!("cannot write the bag into {}", b.display()))?;
            Some((staged, written))
        }
        _ => None,
    };
    let dir = out.commit()?;
    if let Some((staged, written)) = bag {
        let b = staged.commit()?;
        note(&format!("bag: {} messages on {} topics in {}", written.messages, written.topics, b.display()));
    }
    #[cfg(feature = "rerun")]
    if let Some(rrd) = &args.rerun {
        occtrack_report::replay::write_rerun(
            rrd,
            &episode,
            &scenario,
            &format!("{} on {}", summary.planner, summary.trajectory),
        )
        .with_context(|| format!("cannot write the rerun recording {}", rrd.display()))?;
    }
    let failed = episode.records.iter().filter(|r| r.plan_status == ExitStatus::EvaluationFailed).count();
    if failed > 0 {
        note(&format!(
            "warning: the planner could not evaluate its cost at {failed} of {steps} steps and held still there \
             (plan_status = evaluation-failed in steps.csv); check the [planner] weights and scales"
        ));
    }
    let m = &summary.metrics;
    let timing =
        m.plan_time_ms.map_or(String::new(), |t| format!(", planner {:.3} ms/step (p95 {:.3})", t.mean, t.p95));
    print_stdout(&format!(
        "{} on {} with {}, {}: mean error {:.4} m, max {:.4} m, target lost {:.1} s, {}, min clearance {}, \
         {}{timing}; outputs in {}\n",
        summary.planner,
        summary.trajectory,
        count(n, "quadrotor"),
        count(steps, "step"),
        m.mean_error_m,
        m.max_error_m,
        m.lost_time_s,
        count(m.collisions, "collision"),
        m.min_clearance_m.map_or("-".to_owned(), |c| format!("{c:.3} m")),
        count(m.safety_interventions, "safety intervention"),
        dir.display()
    ))?;
    Ok(())
}
