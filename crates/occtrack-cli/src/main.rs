//! `occtrack`: the command-line interface. A thin layer over the library crates: it parses
//! arguments, reads and writes files, shows progress, and reports errors a user can act on.

mod numbers;
mod output;
mod plan;
mod progress;
mod replay;
mod ros2;
mod run;
mod study;
mod sweep;
mod team;

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use occtrack_core::Scenario;
use occtrack_core::scene::{Scene, visibility_report};

/// Occlusion-aware cooperative target tracking by a team of quadrotors (Hausman et al., IROS 2016).
#[derive(Debug, Parser)]
#[command(name = "occtrack", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Run one closed-loop tracking episode (by default with the robust planner and the safety
    /// layer) and write steps.csv, measurements.csv, summary.json and run.png.
    Run(run::RunArgs),
    /// Reproduce the paper's study (Figs. 4–8, Table I, as published), find where its margin
    /// holds (the regime study: one setting moved at a time) and go beyond it (every
    /// planner with the safety layer, the robust planner and its ablation): every configuration
    /// over R seeds, in parallel; writes tables, per-study CSVs, figures and report.md.
    /// At the defaults, 1,490 episodes: 4 min 30 s on 2 idle cores (the `dist` build, 2026-12-21).
    Paper(study::StudyArgs),
    /// The stress set: every planner with the safety layer under model mismatch, horizon 10,
    /// five quadrotors, a fast target, long episodes, two cameras, narrow cameras and robots
    /// that lag; writes stress.md, stress.csv, runs.csv and calibration.json. At the defaults,
    /// 700 episodes: the 630 without the lagging robots took 14 min 20 s on 2 idle cores (the
    /// `dist` build, 2026-12-21; three quarters of it the horizon-10 runs), the lagging robots'
    /// 70 take about 25 s more.
    Stress(study::StudyArgs),
    /// The team-size study: `hausman2016` and `robust` on the figure eight for teams of 1 to 50 (or
    /// --sizes), over R seeds in parallel; writes scaling.md, scaling.csv, scaling.png/.svg
    /// (step time against team size, log-log, with the fitted exponent) and runs.csv. At the
    /// defaults, 160 episodes: 32 min on 2 idle cores (the `dist` build, 2026-12-23).
    Scaling(study::ScalingArgs),
    /// The several-target study: m targets (--targets, default 1,2,3,5) × n quadrotors
    /// (--sizes, default 3,5,8) × sensing (--sensing: labelled position fixes, labelled pixel
    /// cameras, or unlabelled with 0, 1, 5 false detections per camera per step) × planner, over
    /// R seeds in parallel; writes targets.md (GOSPA and lost targets per cell, the paper's
    /// margins), targets.csv, targets.png/.svg, runs.csv and calibration.json. At the defaults,
    /// 3,000 episodes; 900 of them (m = 1, 3, 5; n = 3, 5; labelled, clutter 1 and 5) took 21 min
    /// on one core (2026-12-24).
    Targets(study::TargetsArgs),
    /// The joint EKF run offline on a rosbag2 bag (written by `run --bag` or any tool): its
    /// commands and measurements under the flight's scenario; writes steps.csv and
    /// summary.json, with errors where the bag has the truth (docs/MODEL.md §18.1).
    Replay(replay::ReplayArgs),
    /// Which measurements a team configuration gets: signed distance and availability of every
    /// ordered (observer, observed) pair, as JSON on stdout.
    Visibility {
        /// Scene JSON: {"quadrotors": [[x, y, z], ...], "target": [x, y]}.
        #[arg(long)]
        scene: PathBuf,
        /// Scenario TOML (cameras, sensor, body); defaults from docs/MODEL.md when omitted.
        #[arg(long)]
        config: Option<PathBuf>,
    },
    /// One plan from a belief (JSON in, JSON out on stdout), for robot stacks and scripts;
    /// with --evaluate, the horizon cost and its gradient at given controls.
    Plan(plan::PlanArgs),
    /// One agent of a decentralized team over Zenoh (docs/MODEL.md §15): the world (truth,
    /// sensing, fixed cameras, clock; it writes the outputs) or quadrotor I. n + 1 processes
    /// with the same scenario form one team. Needs the zenoh feature.
    Agent(team::AgentArgs),
    /// The tracker as a live ROS 2 node on rmw_zenoh's wire conventions (docs/MODEL.md §18.2):
    /// it follows /clock, fuses /occtrack/{observer}/sees/{observed} and each robot's
    /// /{ns}{i}/velocity, publishes /{ns}{i}/cmd_vel (geometry_msgs/msg/Twist) and its
    /// estimates; with --sim, the simulator on the other side. Needs the ros2 feature.
    Ros2(ros2::Ros2Args),
    /// The communication study: decentralized against centralized tracking over message drop
    /// × delay × team size (figure eight, R seeds); writes communication.md, .csv and .png.
    /// At the defaults, 240 decentralized and 240 centralized episodes: 8 min 6 s on 2 idle
    /// cores (the `dist` build, 2026-12-23).
    Comm(team::CommStudyArgs),
    /// A parameter sweep: any grid over scenario settings (--set KEY=V1,V2,…) and planners,
    /// every cell over R seeds, in parallel; resumable, in shards (--shard K/N, --merge);
    /// writes sweep.csv (one row per run) and cells.csv (means and 95 % intervals).
    Sweep(sweep::SweepArgs),
    /// Print the complete default scenario as TOML, each setting with its meaning and unit as a
    /// comment, the unset optional ones commented out (a starting point for --config files).
    Defaults,
}

/// The scenario of `--config`, or the defaults.
pub fn load_scenario(path: Option<&Path>) -> Result<Scenario> {
    match path {
        None => Ok(Scenario::default()),
        Some(p) => Scenario::from_file(p).with_context(|| format!("scenario file {} is not usable", p.display())),
    }
}

/// `scenario` with every `--set KEY=VALUE` of `sets` applied in order.
pub fn with_settings(mut scenario: Scenario, sets: &[String]) -> Result<Scenario> {
    for kv in sets {
        let Some((key, value)) = kv.split_once('=') else {
            anyhow::bail!("--set {kv}: expected KEY=VALUE, e.g. --set sensor.fov_x_deg=30");
        };
        scenario = scenario.with_setting(key.trim(), value).with_context(|| format!("--set {kv}"))?;
    }
    Ok(scenario)
}

/// `scenario` with `--quadrotors N` (team.count; it must agree with explicit team.positions)
/// and `--targets M` (M copies of its [target] and [trajectory] on a ring, docs/MODEL.md §8; it
/// must agree with explicit [[targets]]).
pub fn with_team(mut s: Scenario, quadrotors: Option<usize>, targets: Option<usize>) -> Result<Scenario> {
    if let Some(n) = quadrotors {
        if s.team.positions.as_ref().is_some_and(|p| p.len() != n) {
            anyhow::bail!(
                "--quadrotors {n} conflicts with the {} explicit team.positions of the scenario",
                s.team.positions.as_ref().map_or(0, Vec::len)
            );
        }
        s.team.count = n;
    }
    if let Some(m) = targets {
        if m == 0 {
            anyhow::bail!("--targets 0: an episode needs at least one target");
        }
        if !s.targets.is_empty() && m != s.targets.len() {
            anyhow::bail!("--targets {m} conflicts with the {} [[targets]] of the scenario", s.targets.len());
        }
        if s.targets.is_empty() {
            s = s.with_target_count(m);
        }
    }
    Ok(s)
}

fn main() {
    let cli = Cli::parse();
    output::install_interrupt_handler();
    if let Err(e) = execute(cli) {
        // Printed by hand rather than by returning the error from main: one line per cause,
        // never a backtrace, and a closed stderr does not panic.
        let mut text = format!("error: {e}");
        for cause in e.chain().skip(1) {
            text.push_str(&format!("\n  caused by: {cause}"));
        }
        output::note(&text);
        std::process::exit(1);
    }
}

fn execute(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Run(args) => run::run(args)?,
        Command::Paper(args) => study::paper(args)?,
        Command::Stress(args) => study::stress(args)?,
        Command::Scaling(args) => study::scaling(args)?,
        Command::Targets(args) => study::targets(args)?,
        Command::Replay(args) => replay::replay(args)?,
        Command::Visibility { scene, config } => {
            let scenario = load_scenario(config.as_deref())?;
            let text = occtrack_core::input::read_file(&scene, occtrack_core::input::MAX_DATA_BYTES)
                .with_context(|| format!("cannot read scene file {}", scene.display()))?;
            let scene_value =
                Scene::from_json_str(&text).with_context(|| format!("scene file {} is not usable", scene.display()))?;
            let report = visibility_report(&scenario, &scene_value);
            output::print_stdout(&(serde_json::to_string_pretty(&report)? + "\n"))?;
        }
        Command::Plan(args) => plan::plan(args)?,
        Command::Agent(args) => team::agent(args)?,
        Command::Ros2(args) => ros2::ros2(args)?,
        Command::Comm(args) => team::comm(args)?,
        Command::Sweep(args) => sweep::sweep(args)?,
        Command::Defaults => output::print_stdout(&Scenario::default().to_commented_toml())?,
    }
    Ok(())
}
