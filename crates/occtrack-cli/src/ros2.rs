//! `occtrack ros2`: the tracker as a ROS 2 node on rmw_zenoh's conventions, and with `--sim`
//! the simulator as the other node (docs/MODEL.md §18.2). Needs the `ros2` feature.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::Args;
use occtrack_planning::PlannerKind;

/// Arguments of `occtrack ros2`.
#[derive(Debug, Args)]
pub struct Ros2Args {
    /// Be the simulator (truth, sensing, robots executing /{ns}{i}/cmd_vel, /clock) instead of
    /// the tracker.
    #[arg(long)]
    sim: bool,
    /// Scenario TOML; the simulator and the tracker must be given the same one.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Change one scalar setting of the scenario by its dotted key (repeatable; after --config).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<String>,
    /// Number of quadrotors (default: the scenario's team.count).
    #[arg(value_parser = crate::numbers::whole, long, allow_negative_numbers = true)]
    quadrotors: Option<usize>,
    /// Number of steps (default: the scenario's simulation.steps); the same for both nodes.
    #[arg(value_parser = crate::numbers::whole, long, allow_negative_numbers = true)]
    steps: Option<usize>,
    /// Seed of the simulator's noise and of the tracker's planner (default: the scenario's
    /// simulation.seed); with the same seed the loop gives `occtrack run`'s records.
    #[arg(value_parser = crate::numbers::seed, long, allow_negative_numbers = true)]
    seed: Option<u64>,
    /// The tracker's planner (robust, hausman2016, no-occlusion, …; the clairvoyant reference
    /// needs the truth and cannot fly live).
    #[arg(long, default_value = "robust")]
    planner: PlannerKind,
    /// The ROS domain (default: ROS_DOMAIN_ID, else 0).
    #[arg(long)]
    domain: Option<u32>,
    /// Zenoh endpoint to connect to (repeatable; default rmw_zenoh's router at
    /// tcp/localhost:7447, none with --router).
    #[arg(long)]
    connect: Vec<String>,
    /// Be the Zenoh router yourself, listening at this endpoint (e.g. tcp/127.0.0.1:7447), so
    /// that no rmw_zenohd runs: the other node and ROS 2 tools connect here.
    #[arg(long, value_name = "ENDPOINT")]
    router: Option<String>,
    /// The robots' namespace prefix: robot i is /{namespace}{i} (Crazyswarm2's cf0, cf1, …).
    #[arg(long, default_value = "cf")]
    namespace: String,
    /// Simulator: step in real time, one step every world.dt (default: lock-step, as fast as the
    /// tracker plans); a command later than its tick is a missed tick.
    #[arg(long)]
    real_time: bool,
    /// Seconds to wait for the other node before giving up.
    #[arg(long, default_value_t = 30.0)]
    timeout: f64,
    /// Tracker: write steps.csv (as `occtrack replay` writes it: commands, estimates, errors where
    /// the simulator published the truth) and summary.json (with the planner's step time) here.
    /// Simulator: write summary.json (steps, missed ticks).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Replace the earlier occtrack output in --out.
    #[arg(long)]
    force: bool,
}

/// The scenario and the options of both nodes from the arguments.
#[cfg_attr(not(feature = "ros2"), allow(dead_code))]
fn setup(args: &Ros2Args) -> Result<occtrack_core::Scenario> {
    let mut s = crate::with_team(
        crate::with_settings(crate::load_scenario(args.config.as_deref())?, &args.set)?,
        args.quadrotors,
        None,
    )?;
    if let Some(k) = args.steps {
        s.simulation.steps = k;
    }
    if let Some(seed) = args.seed {
        s.simulation.seed = seed;
    }
    let s = s.validated().context("the scenario of --config, --set and --quadrotors is invalid")?;
    if !(args.timeout > 0.0 && args.timeout < 1e6) {
        bail!("--timeout {} must be a number of seconds in (0, 1e6)", args.timeout);
    }
    if args.real_time && !args.sim {
        bail!("--real-time is the simulator's pace: give it with --sim (the tracker follows /clock)");
    }
    if args.namespace.is_empty() || !args.namespace.chars().all(|c| c.is_ascii_alphanumeric() || c == '_') {
        bail!("--namespace {:?}: a ROS name (letters, digits, underscores)", args.namespace);
    }
    Ok(s)
}

/// Runs `occtrack ros2`.
pub fn ros2(args: Ros2Args) -> Result<()> {
    let scenario = setup(&args)?;
    run_node(&args, &scenario)
}

#[cfg(not(feature = "ros2"))]
fn run_node(_: &Ros2Args, _: &occtrack_core::Scenario) -> Result<()> {
    bail!(
        "occtrack ros2 needs occtrack built with the ros2 feature: cargo build --release -p occtrack-cli --features ros2"
    )
}

#[cfg(feature = "ros2")]
fn run_node(args: &Ros2Args, scenario: &occtrack_core::Scenario) -> Result<()> {
    use occtrack_ros::live::Ros2Options;
    use occtrack_ros::live::nodes::{LiveOptions, run_simulator, run_tracker};
    use serde::Serialize;

    let domain = match args.domain {
        Some(d) => d,
        None => match std::env::var("ROS_DOMAIN_ID") {
            Ok(v) if !v.trim().is_empty() => {
                v.trim().parse().with_context(|| format!("ROS_DOMAIN_ID = {v:?} is not a domain number"))?
            }
            _ => 0,
        },
    };
    let ros = match &args.router {
        Some(listen) => {
            Ros2Options { domain, listen: vec![listen.clone()], connect: args.connect.clone(), router: true }
        }
        None if args.connect.is_empty() => Ros2Options { domain, ..Ros2Options::default() },
        None => Ros2Options { domain, connect: args.connect.clone(), listen: Vec::new(), router: false },
    };
    let steps = scenario.simulation.steps;
    let options = LiveOptions {
        namespace: args.namespace.clone(),
        steps,
        timeout: std::time::Duration::from_secs_f64(args.timeout),
        rate_hz: args.real_time.then(|| 1.0 / scenario.world.dt),
    };
    let out = match &args.out {
        Some(dir) => Some(crate::output::StagedDir::begin(dir, args.force)?),
        None => None,
    };
    let write = |name: &str, text: String| -> Result<()> {
        if let Some(o) = &out {
            std::fs::write(o.path().join(name), text).with_context(|| format!("cannot write {name}"))?;
        }
        Ok(())
    };
    if args.sim {
        #[derive(Serialize)]
        struct SimSummary {
            node: &'static str,
            steps: usize,
            seed: u64,
            quadrotors: usize,
            real_time: bool,
            missed_ticks: usize,
            measurements: usize,
        }
        let bar = crate::progress::Progress::new("simulator", steps as u64, "steps");
        let run = run_simulator(&ros, scenario, &options, |_| bar.inc(1)).context("the simulator node failed")?;
        bar.finish();
        let summary = SimSummary {
            node: "simulator",
            steps: run.steps.len(),
            seed: scenario.simulation.seed,
            quadrotors: scenario.team.count,
            real_time: args.real_time,
            missed_ticks: run.missed_ticks,
            measurements: run.steps.iter().map(|s| s.measurements).sum(),
        };
        write("summary.json", serde_json::to_string_pretty(&summary)? + "\n")?;
        let place = match out {
            Some(o) => format!("; summary in {}", o.commit()?.display()),
            None => String::new(),
        };
        crate::output::print_stdout(&format!(
            "simulated {} steps{}: {} missed ticks{place}\n",
            summary.steps,
            if args.real_time { " in real time" } else { " lock-stepped" },
            summary.missed_ticks
        ))
    } else {
        #[derive(Serialize)]
        struct TrackerSummary {
            node: &'static str,
            planner: &'static str,
            steps: usize,
            seed: u64,
            quadrotors: usize,
            fused_measurements: usize,
            unused_measurements: usize,
            mean_error_m: Option<f64>,
            max_error_m: Option<f64>,
            rmse_m: Option<f64>,
            /// p50 and p99 of the planning step (planner and safety layer), ms.
            plan_time_ms: Option<[f64; 2]>,
        }
        let bar = crate::progress::Progress::new(&format!("tracker ({})", args.planner), steps as u64, "steps");
        let run =
            run_tracker(&ros, scenario, args.planner, &options, |_| bar.inc(1)).context("the tracker node failed")?;
        bar.finish();
        let errors = run.replay.errors();
        let mut times: Vec<f64> = run.plan_times_s.iter().map(|t| t * 1e3).collect();
        times.sort_by(f64::total_cmp);
        let at = |p: f64| times[((p * times.len() as f64).ceil() as usize).clamp(1, times.len()) - 1];
        let summary = TrackerSummary {
            node: "tracker",
            planner: args.planner.name(),
            steps: run.replay.steps.len(),
            seed: scenario.simulation.seed,
            quadrotors: scenario.team.count,
            fused_measurements: run.replay.steps.iter().map(|s| s.measurements).sum(),
            unused_measurements: run.replay.unused_measurements,
            mean_error_m: errors.map(|e| e.0),
            max_error_m: errors.map(|e| e.1),
            rmse_m: errors.map(|e| e.2),
            plan_time_ms: (!times.is_empty()).then(|| [at(0.5), at(0.99)]),
        };
        write("steps.csv", run.replay.steps_csv())?;
        write("summary.json", serde_json::to_string_pretty(&summary)? + "\n")?;
        let place = match out {
            Some(o) => format!("; outputs in {}", o.commit()?.display()),
            None => String::new(),
        };
        let error =
            summary.mean_error_m.map_or_else(|| "no truth received".to_owned(), |e| format!("mean error {e:.4} m"));
        let time = summary
            .plan_time_ms
            .map_or(String::new(), |[p50, p99]| format!(", planning p50 {p50:.2} ms, p99 {p99:.2} ms"));
        crate::output::print_stdout(&format!("tracked {} steps: {error}{time}{place}\n", summary.steps))
    }
}
