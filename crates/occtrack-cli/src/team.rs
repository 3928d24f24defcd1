//! `occtrack run --decentralized`, `occtrack agent` and `occtrack comm`: decentralized teams
//! (docs/MODEL.md §15).

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::{Args, ValueEnum};
use occtrack_core::Scenario;
use occtrack_core::settings::KillSettings;
use occtrack_experiments::communication::COMM_JOURNAL;
use occtrack_experiments::{COMM_DELAYS, COMM_DROPS, COMM_SIZES, CommError, CommOptions, comm_cells, run_comm_study};
use occtrack_planning::{PlannerEntry, PlannerKind};
use occtrack_sim::TargetPath;
use occtrack_team::{TeamEpisode, TeamSpec};

use crate::output::{StagedDir, note, print_stdout};

/// How the agents of `run --decentralized` talk.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Transport {
    /// One Zenoh session per agent, meshed over loopback TCP (needs the `zenoh` feature).
    Zenoh,
    /// An in-process bus (the same messages and the same results, no sockets).
    Memory,
}

impl Transport {
    fn name(self) -> &'static str {
        match self {
            Transport::Zenoh => "zenoh",
            Transport::Memory => "memory",
        }
    }
}

/// The communication flags shared by `run --decentralized` and `agent`.
#[derive(Debug, Args, Clone)]
pub struct CommArgs {
    /// Probability that a receiver loses a shared message (communication.drop).
    #[arg(value_parser = crate::numbers::number, long)]
    pub drop: Option<f64>,
    /// Steps by which shared messages are delayed (communication.delay_steps).
    #[arg(value_parser = crate::numbers::whole, long)]
    pub delay: Option<usize>,
    /// Kill quadrotor agent I at step K, as I@K, or kill it and restart it at step R, as
    /// I@K:R (repeatable; communication.kill).
    #[arg(long, value_name = "I@K[:R]")]
    pub kill: Vec<String>,
}

impl CommArgs {
    /// Applies the flags to `s` (validated later).
    pub fn apply(&self, s: &mut Scenario) -> Result<()> {
        if let Some(d) = self.drop {
            s.communication.drop = d;
        }
        if let Some(d) = self.delay {
            s.communication.delay_steps = d;
            s.communication.window = s.communication.window.max(d + 1);
        }
        for k in &self.kill {
            let parsed = k.split_once('@').and_then(|(i, rest)| {
                let (step, restart) = match rest.split_once(':') {
                    Some((s, r)) => (s, Some(r.trim().parse().ok()?)),
                    None => (rest, None),
                };
                Some((i.trim().parse().ok()?, step.trim().parse().ok()?, restart))
            });
            let Some((quadrotor, step, restart)) = parsed else {
                bail!(
                    "--kill {k:?}: expected I@K (quadrotor I killed at step K) or I@K:R (restarted at step R), e.g. --kill 1@100 or --kill 1@100:200"
                );
            };
            s.communication.kill.push(KillSettings { quadrotor, step, restart });
        }
        Ok(())
    }
}

/// The planner of a decentralized team: one with a best response, or an error naming it.
pub fn team_planner(kind: PlannerKind) -> Result<PlannerKind> {
    PlannerEntry::of(kind).check_best_response().context("--planner of a decentralized team")?;
    Ok(kind)
}

/// Options of `run --decentralized`.
#[derive(Debug)]
pub struct DecentralizedRun<'a> {
    /// The validated scenario.
    pub scenario: &'a Scenario,
    /// Its target path.
    pub path: &'a TargetPath,
    /// The planner (one with a best response).
    pub planner: PlannerKind,
    /// The transport.
    pub transport: Option<Transport>,
    /// First loopback port.
    pub base_port: u16,
    /// Pace at Δt.
    pub real_time: bool,
    /// Record the agents' planner wall times (off: `--no-timing`, the outputs depend only on
    /// the seed).
    pub timing: bool,
}

/// Runs a decentralized episode and writes its outputs into `out`.
pub fn run_decentralized(run: DecentralizedRun<'_>, out: StagedDir, out_name: &std::path::Path) -> Result<()> {
    let transport = run.transport.unwrap_or(if cfg!(feature = "zenoh") { Transport::Zenoh } else { Transport::Memory });
    let spec = TeamSpec { planner: run.planner, ..TeamSpec::from_scenario(run.scenario, run.path) };
    let n = spec.initial_quadrotors.len();
    let steps = run.scenario.simulation.steps;
    note(&format!("{n} quadrotor agents and the world, over {} ...", transport.name()));
    let (mut episode, latency): (TeamEpisode, Option<[f64; 2]>) = match transport {
        Transport::Memory => {
            if run.real_time {
                bail!("--real-time paces the Zenoh agents; the in-process bus runs as fast as it can");
            }
            (occtrack_team::run_in_process(&spec).context("the decentralized episode failed")?, None)
        }
        Transport::Zenoh => zenoh_run(&spec, run.base_port, run.real_time, run.scenario.world.dt)?,
    };
    if !run.timing {
        episode.summary.plan_time_ms = None;
    }
    let planner = run.planner.name();
    let summary = occtrack_team_summary(run, transport, planner, &episode, latency);
    let warnings = occtrack_report::write_team_run(out.path(), &summary, &episode)
        .with_context(|| format!("cannot write the outputs into {}", out_name.display()))?;
    for w in warnings {
        note(&format!("warning: {w}"));
    }
    let dir = out.commit()?;
    let m = &episode.summary;
    let lat = latency.map_or(String::new(), |[p50, p99]| format!(", message latency p50 {p50:.3} ms, p99 {p99:.3} ms"));
    let plan =
        m.plan_time_ms.map_or(String::new(), |t| format!(", per-agent planner p50 {:.3} ms (p95 {:.3})", t.p50, t.p95));
    print_stdout(&format!(
        "decentralized {planner} with {n} quadrotor agents over {}, {steps} steps: mean error {:.4} m, max {:.4} m, \
         NEES {:.2} (2 is consistent), target lost: {}, {} collisions, min clearance {}, {} shares dropped, {} replayed steps{plan}{lat}; \
         outputs in {}\n",
        transport.name(),
        m.mean_error_m,
        m.max_error_m,
        m.mean_target_nees,
        if m.lost_target { "yes" } else { "no" },
        m.collisions,
        m.min_clearance_m.map_or("-".to_owned(), |c| format!("{c:.3} m")),
        m.dropped,
        m.replayed_steps,
        dir.display()
    ))?;
    Ok(())
}

fn occtrack_team_summary<'a>(
    run: DecentralizedRun<'a>,
    transport: Transport,
    planner: &'a str,
    episode: &'a TeamEpisode,
    latency: Option<[f64; 2]>,
) -> occtrack_report::TeamRunSummary<'a> {
    occtrack_report::TeamRunSummary {
        mode: "decentralized",
        transport: transport.name(),
        planner,
        trajectory: &run.path.name,
        quadrotors: episode.records.first().map_or(0, |r| r.reports.len()),
        steps: run.scenario.simulation.steps,
        seed: run.scenario.simulation.seed,
        communication: &run.scenario.communication,
        metrics: &episode.summary,
        latency_ms: latency,
        dt: run.scenario.world.dt,
    }
}

/// p50 and p99 of latencies (ms).
#[cfg_attr(not(feature = "zenoh"), allow(dead_code))]
fn percentiles(mut v: Vec<f64>) -> Option<[f64; 2]> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let at = |p: f64| v[((p * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1];
    Some([at(0.5), at(0.99)])
}

/// The pacing of `--real-time`: one step every Δt.
#[cfg_attr(not(feature = "zenoh"), allow(dead_code))]
fn pace(real_time: bool, dt: f64) -> Result<Option<std::time::Duration>> {
    if !real_time {
        return Ok(None);
    }
    match std::time::Duration::try_from_secs_f64(dt) {
        Ok(d) => Ok(Some(d)),
        Err(_) => bail!("--real-time cannot pace steps of world.dt = {dt} s"),
    }
}

#[cfg(feature = "zenoh")]
fn zenoh_run(spec: &TeamSpec<'_>, base_port: u16, real_time: bool, dt: f64) -> Result<(TeamEpisode, Option<[f64; 2]>)> {
    use occtrack_team::zenoh_link::{LoopOptions, run_threads};
    let options =
        LoopOptions { pace: real_time.then(|| std::time::Duration::from_secs_f64(dt)), ..LoopOptions::default() };
    let (ep, stats) = run_threads(spec, base_port, options).context("the decentralized episode over Zenoh failed")?;
    Ok((ep, percentiles(stats.latencies_ms)))
}

#[cfg(not(feature = "zenoh"))]
fn zenoh_run(_: &TeamSpec<'_>, _: u16, _: bool, _: f64) -> Result<(TeamEpisode, Option<[f64; 2]>)> {
    bail!(
        "--transport zenoh needs occtrack built with the zenoh feature: cargo build --release -p occtrack-cli --features \
         zenoh (or use --transport memory)"
    )
}

/// The role of `occtrack agent`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Role {
    /// Truth, sensing, the fixed cameras and the clock; writes the outputs.
    World,
    /// One quadrotor: its own filter, planner and safety layer.
    Quadrotor,
}

/// Arguments of `occtrack agent`.
#[derive(Debug, Args)]
pub struct AgentArgs {
    /// world or quadrotor.
    #[arg(long)]
    role: Role,
    /// The quadrotor's index (0-based; quadrotor role only).
    #[arg(value_parser = crate::numbers::whole, long)]
    id: Option<usize>,
    /// Scenario TOML (every agent of a team must get the same one).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Number of quadrotors (default: the scenario's team.count).
    #[arg(value_parser = crate::numbers::whole, long)]
    quadrotors: Option<usize>,
    /// Number of time steps (default: the scenario's simulation.steps).
    #[arg(value_parser = crate::numbers::whole, long)]
    steps: Option<usize>,
    /// Seed (default: the scenario's simulation.seed).
    #[arg(value_parser = crate::numbers::seed, long)]
    seed: Option<u64>,
    /// Planner: robust, hausman2016 (the paper's method) or no-occlusion.
    #[arg(long, default_value = "robust")]
    planner: occtrack_planning::PlannerKind,
    #[command(flatten)]
    comm: CommArgs,
    /// First port of the loopback mesh: the world listens on P, quadrotor i on P + 1 + i, and
    /// each agent connects to the ones before it. Ignored with --listen.
    #[arg(value_parser = crate::numbers::port, long, default_value_t = 7447)]
    base_port: u16,
    /// Endpoint to listen on, e.g. tcp/192.168.1.5:7447 (several machines; with --connect).
    #[arg(long)]
    listen: Option<String>,
    /// Endpoints to connect to, comma-separated (with --listen).
    #[arg(long, value_delimiter = ',', requires = "listen")]
    connect: Vec<String>,
    /// Key-expression prefix of the team.
    #[arg(long, default_value = "occtrack")]
    team: String,
    /// Output folder of the world agent (team_steps.csv, summary.json, team.png).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Replace the earlier occtrack output in --out.
    #[arg(long)]
    force: bool,
    /// Real-time mode (world): start step k no earlier than k·Δt after step 0.
    #[arg(long)]
    real_time: bool,
    /// Seconds to wait for the other agents at the start.
    #[arg(value_parser = crate::numbers::number, long, default_value_t = 30.0)]
    startup_timeout: f64,
    /// A restarted quadrotor agent: it joins a running team at the next step, from a live
    /// agent's snapshot (quadrotor role; it connects to every other agent of the mesh).
    #[arg(long)]
    rejoin: bool,
}

/// `occtrack agent`: one agent of a team in this process.
pub fn agent(args: AgentArgs) -> Result<()> {
    let mut s = crate::load_scenario(args.config.as_deref())?;
    if let Some(n) = args.quadrotors {
        s.team.count = n;
    }
    if let Some(k) = args.steps {
        s.simulation.steps = k;
    }
    if let Some(seed) = args.seed {
        s.simulation.seed = seed;
    }
    args.comm.apply(&mut s)?;
    let s = s.validated().context("the options give an invalid scenario")?;
    occtrack_team::check_scenario(&s)?;
    let planner = team_planner(args.planner)?;
    let n = s.team.count;
    let index = match (args.role, args.id) {
        (Role::World, None) => 0,
        (Role::World, Some(_)) => bail!("--id is for the quadrotor role"),
        (Role::Quadrotor, Some(i)) if i < n => i + 1,
        (Role::Quadrotor, Some(i)) => bail!("--id {i}: the team has quadrotors 0..{n}"),
        (Role::Quadrotor, None) => bail!("the quadrotor role needs --id I"),
    };
    if args.role == Role::World && args.rejoin {
        bail!("--rejoin is for a restarted quadrotor agent, not the world");
    }
    if args.role == Role::Quadrotor && args.out.is_some() {
        bail!("--out is for the world agent (it writes the team's outputs)");
    }
    if !(args.startup_timeout > 0.0 && args.startup_timeout < 1e6) {
        bail!("--startup-timeout must be a number of seconds in (0, 1e6)");
    }
    agent_run(&args, &s, planner, index)
}

#[cfg(feature = "zenoh")]
fn agent_run(args: &AgentArgs, s: &Scenario, planner: PlannerKind, index: usize) -> Result<()> {
    use occtrack_team::zenoh_link::{Endpoints, LoopOptions, ZenohLink, run_quadrotor, run_world};
    use occtrack_team::{QuadrotorAgent, WorldAgent};
    let n = s.team.count;
    let endpoints = match &args.listen {
        Some(l) => Endpoints { listen: vec![l.clone()], connect: args.connect.clone() },
        None if args.rejoin => Endpoints::loopback_mesh_all(args.base_port, index, n + 1),
        None => Endpoints::loopback_mesh(args.base_port, index),
    };
    let options = LoopOptions {
        startup: std::time::Duration::from_secs_f64(args.startup_timeout),
        pace: pace(args.real_time, s.world.dt)?,
        ..LoopOptions::default()
    };
    let path = TargetPath::for_scenario(s)?;
    let spec = TeamSpec { planner, ..TeamSpec::from_scenario(s, &path) };
    let seed = s.simulation.seed;
    match args.role {
        Role::World => {
            let staged = match &args.out {
                Some(o) => Some(StagedDir::begin(o, args.force)?),
                None => None,
            };
            let link = ZenohLink::open(&args.team, None, &endpoints)?;
            let mut world = WorldAgent::new(s, &spec.initial_quadrotors, &path, seed, false);
            let stats = run_world(&mut world, &link, n, options)?;
            let messages = (stats.latencies_ms.len(), 0, stats.decode_errors);
            let episode = occtrack_team::finish_world(s, world, spec.initial_belief(), messages);
            let latency = percentiles(stats.latencies_ms);
            let m = &episode.summary;
            print_stdout(&format!(
                "world: {n} quadrotor agents, {} steps: mean error {:.4} m, lost: {}, {} collisions, per-agent planner p50 {} ms, \
                 message latency p50/p99 {} ms\n",
                s.simulation.steps,
                m.mean_error_m,
                if m.lost_target { "yes" } else { "no" },
                m.collisions,
                m.plan_time_ms.map_or("-".into(), |t| format!("{:.3}", t.p50)),
                latency.map_or("-".into(), |[a, b]| format!("{a:.3}/{b:.3}")),
            ))?;
            if let (Some(staged), Some(o)) = (staged, &args.out) {
                let summary = occtrack_report::TeamRunSummary {
                    mode: "decentralized",
                    transport: "zenoh",
                    planner: planner.name(),
                    trajectory: &path.name,
                    quadrotors: n,
                    steps: s.simulation.steps,
                    seed,
                    communication: &s.communication,
                    metrics: &episode.summary,
                    latency_ms: latency,
                    dt: s.world.dt,
                };
                occtrack_report::write_team_run(staged.path(), &summary, &episode)
                    .with_context(|| format!("cannot write the outputs into {}", o.display()))?;
                staged.commit()?;
            }
        }
        Role::Quadrotor => {
            let i = index - 1;
            let link = ZenohLink::open(&args.team, Some(i as u32), &endpoints)?;
            let mut agent = QuadrotorAgent::new(
                s,
                n,
                i,
                occtrack_planning::build_best_response(planner, s, n)?,
                spec.initial_belief(),
                seed,
            );
            if args.rejoin {
                agent = agent.restarted();
            }
            let stats = run_quadrotor(&mut agent, &link, n, options)?;
            let a = agent.stats();
            print_stdout(&format!(
                "quadrotor {i}: {} plans, {} shares dropped, {} delayed, {} replayed steps, {} rejoins ({} from the prior), \
                 {} decode errors\n",
                a.plans,
                a.dropped,
                a.delayed,
                a.estimator.replayed_steps,
                a.rejoins,
                a.rejoins_from_prior,
                stats.decode_errors
            ))?;
        }
    }
    Ok(())
}

#[cfg(not(feature = "zenoh"))]
fn agent_run(_: &AgentArgs, _: &Scenario, _: PlannerKind, _: usize) -> Result<()> {
    bail!(
        "occtrack agent needs occtrack built with the zenoh feature: cargo build --release -p occtrack-cli --features zenoh"
    )
}

/// Arguments of `occtrack comm`.
#[derive(Debug, Args)]
pub struct CommStudyArgs {
    #[command(flatten)]
    study: crate::study::StudyArgs,
    /// Team sizes, comma-separated (default 3,10).
    #[arg(value_parser = crate::numbers::whole, long, value_delimiter = ',')]
    sizes: Option<Vec<usize>>,
    /// Drop probabilities, comma-separated (default 0,0.1,0.3,0.5).
    #[arg(value_parser = crate::numbers::number, long, value_delimiter = ',')]
    drops: Option<Vec<f64>>,
    /// Delays in steps, comma-separated (default 0,1,3).
    #[arg(value_parser = crate::numbers::whole, long, value_delimiter = ',')]
    delays: Option<Vec<usize>>,
}

/// `occtrack comm`: the communication study.
pub fn comm(args: CommStudyArgs) -> Result<()> {
    let (base, steps) = crate::study::study_base(args.study.runs, args.study.steps, args.study.config.as_deref())?;
    let sizes = args.sizes.unwrap_or_else(|| COMM_SIZES.to_vec());
    let drops = args.drops.unwrap_or_else(|| COMM_DROPS.to_vec());
    let delays = args.delays.unwrap_or_else(|| COMM_DELAYS.to_vec());
    let max = occtrack_core::settings::MAX_QUADROTORS;
    if sizes.is_empty() || sizes.iter().any(|&n| n == 0 || n > max) {
        bail!("--sizes must be team sizes in 1..={max}, got {sizes:?}");
    }
    if drops.is_empty() || drops.iter().any(|d| !(0.0..1.0).contains(d)) {
        bail!("--drops must be probabilities in [0, 1), got {drops:?}");
    }
    if delays.is_empty() || delays.iter().any(|&d| d > 100) {
        bail!("--delays must be steps in 0..=100, got {delays:?}");
    }
    let shard = args.study.shards.shard.as_deref().map(occtrack_experiments::Shard::parse).transpose()?;
    crate::output::check_shard_folders(&args.study.shards.merge, COMM_JOURNAL)?;
    let (mut out, resumed) = StagedDir::begin_resumable(&args.study.out.out, args.study.out.force)?;
    let merged = !args.study.shards.merge.is_empty();
    if merged && !resumed {
        out.set_transient();
    }
    if merged {
        crate::output::merge_into::<occtrack_experiments::CommRun>(&out, &args.study.shards.merge, COMM_JOURNAL, &[])?;
    }
    let cells = comm_cells(&sizes, &drops, &delays);
    let total = cells.len() * args.study.runs;
    // Progress by work (steps × n² per run), so the time left follows the large teams' cost.
    let work: usize = (0..total)
        .filter(|r| shard.is_none_or(|s| s.holds(*r)))
        .map(|r| occtrack_experiments::comm_work(&cells[r / args.study.runs], steps))
        .sum();
    let bar = crate::progress::Progress::new("communication study", work as u64, "");
    let start = std::time::Instant::now();
    let progress = |k: usize| bar.inc(k as u64);
    let runs = crate::output::run_journaled(
        &out,
        args.study.out.force,
        resumed,
        merged,
        |e| matches!(e, CommError::Engine(occtrack_experiments::EngineFailure::OtherWork { .. })),
        || bar.set_position(0),
        |dir| {
            let options = CommOptions { runs: args.study.runs, steps, threads: args.study.jobs, shard };
            run_comm_study(&base, &cells, options, Some(dir), &progress)
        },
    )?
    .context("the communication study failed")?;
    bar.finish();
    if let Some(s) = shard {
        // A shard's output is its journal, for --merge.
        let dir = out.commit()?;
        return print_stdout(&format!(
            "shard {}/{}: {} runs (each centralized and decentralized), journaled in {}; join the shards with \
             --merge DIR,… --out DIR\n",
            s.index + 1,
            s.count,
            runs.len(),
            dir.display()
        ));
    }
    out.remove(COMM_JOURNAL)?;
    let warnings = occtrack_report::write_communication(out.path(), &cells, &runs, !args.study.no_timing)
        .with_context(|| format!("cannot write the outputs into {}", args.study.out.out.display()))?;
    for w in warnings {
        note(&format!("warning: {w}"));
    }
    let dir = out.commit()?;
    print_stdout(&format!(
        "{} × {} (each centralized and decentralized) in {:.1} s; report: {}\n",
        occtrack_experiments::format::count(cells.len(), "cell"),
        occtrack_experiments::format::count(args.study.runs, "seed"),
        start.elapsed().as_secs_f64(),
        dir.join("communication.md").display()
    ))?;
    Ok(())
}
