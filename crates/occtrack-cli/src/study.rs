//! `occtrack paper` (the paper's whole study with one command, and the study beyond it) and
//! `occtrack stress` (the stress set): many episodes over seeds, in parallel.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::Args;
use occtrack_experiments::study::{STUDY_CALIBRATIONS, STUDY_JOURNAL, total_work};
use occtrack_experiments::{
    CalibrationMode, SCALING_SIZES, StudyDef, StudyError, StudyOptions, StudyResults, beyond_studies, paper_studies,
    regime_studies, run_study, scaling_studies, stress_studies,
};
use occtrack_experiments::{RunResult, Shard};
use occtrack_report::{ReportError, write_scaling, write_stress, write_study, write_targets};

/// Arguments of `occtrack paper` and `occtrack stress`.
#[derive(Debug, Args)]
pub struct StudyArgs {
    /// Seeds per configuration: each configuration (each cell) flies seeds 0 … R − 1.
    #[arg(value_parser = crate::numbers::whole, long, default_value_t = 10, allow_negative_numbers = true)]
    pub runs: usize,
    /// Steps per episode (default: the scenario's simulation.steps, 400; a study's long
    /// episodes, such as the stress set's, keep their multiple of it).
    #[arg(value_parser = crate::numbers::whole, long, allow_negative_numbers = true)]
    pub steps: Option<usize>,
    /// Worker threads (default: one per core; never more than the cores).
    #[arg(value_parser = crate::numbers::whole, long, default_value_t = 0, allow_negative_numbers = true)]
    pub jobs: usize,
    /// Scenario TOML every configuration starts from (team size, horizon, trajectory and
    /// planner are set per configuration).
    #[arg(long)]
    pub config: Option<PathBuf>,
    #[command(flatten)]
    pub out: crate::output::OutArgs,
    /// Reproducible mode: calibrate the sampling baselines by counted work instead of wall
    /// time and leave the planner-time columns empty, so that every output depends only on
    /// the seeds.
    #[arg(long)]
    pub no_timing: bool,
    #[command(flatten)]
    pub shards: crate::output::ShardArgs,
}

/// `occtrack paper`: Figs. 4–8 and Table I as published, the regime study, then every planner with the safety
/// layer and the ablation of `robust`.
pub fn paper(args: StudyArgs) -> Result<()> {
    let mut studies = paper_studies();
    studies.extend(regime_studies());
    studies.extend(beyond_studies());
    run(args, studies, "paper study", "report.md", write_study)
}

/// Arguments of `occtrack scaling`.
#[derive(Debug, Args)]
pub struct ScalingArgs {
    #[command(flatten)]
    study: StudyArgs,
    /// Team sizes, comma-separated (default 1,2,3,5,10,20,30,50).
    #[arg(value_parser = crate::numbers::whole, long, value_delimiter = ',')]
    sizes: Option<Vec<usize>>,
}

/// `occtrack scaling`: the team-size study.
pub fn scaling(args: ScalingArgs) -> Result<()> {
    let sizes = args.sizes.unwrap_or_else(|| SCALING_SIZES.to_vec());
    let max = occtrack_core::settings::MAX_QUADROTORS;
    if sizes.is_empty() || sizes.iter().any(|&n| n == 0 || n > max) {
        bail!("--sizes must be team sizes in 1..={max}, got {sizes:?}");
    }
    run(args.study, scaling_studies(&sizes), "team-size study", "scaling.md", write_scaling)
}

/// Arguments of `occtrack targets`.
#[derive(Debug, Args)]
pub struct TargetsArgs {
    #[command(flatten)]
    study: StudyArgs,
    /// Target counts, comma-separated (default 1,2,3,5).
    #[arg(value_parser = crate::numbers::whole, long, value_delimiter = ',')]
    targets: Option<Vec<usize>>,
    /// Team sizes, comma-separated (default 3,5,8).
    #[arg(value_parser = crate::numbers::whole, long, value_delimiter = ',')]
    sizes: Option<Vec<usize>>,
    /// Sensings, comma-separated: `labelled` (position fixes) or `clutterK` (unlabelled, p_D
    /// 0.9, K false detections per camera per step), and the same with pinhole cameras:
    /// `pixel`, `pixel-clutterK`, `pixel-depth`, `pixel-depth-clutterK` (default
    /// labelled,pixel,clutter0,clutter1,clutter5).
    #[arg(long, value_delimiter = ',', value_parser = occtrack_experiments::Sensing::parse)]
    sensing: Option<Vec<occtrack_experiments::Sensing>>,
    /// Planners, comma-separated (default robust,hausman2016,no-occlusion,lattice,random).
    #[arg(long, value_delimiter = ',')]
    planners: Option<Vec<occtrack_planning::PlannerKind>>,
}

/// `occtrack targets`: the several-target study.
pub fn targets(args: TargetsArgs) -> Result<()> {
    use occtrack_experiments::{TARGET_COUNTS, TARGET_METHODS, TARGET_SENSINGS, TARGET_TEAM_SIZES, targets_studies};
    use occtrack_planning::PlannerKind;
    let targets = args.targets.unwrap_or_else(|| TARGET_COUNTS.to_vec());
    let sizes = args.sizes.unwrap_or_else(|| TARGET_TEAM_SIZES.to_vec());
    let sensings = args.sensing.unwrap_or_else(|| TARGET_SENSINGS.to_vec());
    let planners = args.planners.unwrap_or_else(|| TARGET_METHODS.to_vec());
    let (max_n, max_m) = (occtrack_core::settings::MAX_QUADROTORS, occtrack_core::settings::MAX_TARGETS);
    if targets.is_empty() || targets.iter().any(|&m| m == 0 || m > max_m) {
        bail!("--targets must be target counts in 1..={max_m}, got {targets:?}");
    }
    if sizes.is_empty() || sizes.iter().any(|&n| n == 0 || n > max_n) {
        bail!("--sizes must be team sizes in 1..={max_n}, got {sizes:?}");
    }
    if sensings.is_empty() || planners.is_empty() {
        bail!("--sensing and --planners need at least one value each");
    }
    if planners.contains(&PlannerKind::Clairvoyant) {
        bail!("--planners: the clairvoyant reference takes one target only");
    }
    let base = crate::load_scenario(args.study.config.as_deref())?;
    if !base.targets.is_empty() {
        bail!(
            "the scenario of --config has [[targets]]: the targets study places its own (--targets counts on the ring rule \
             of `run --targets`); give a scenario with one [target] and [trajectory]"
        );
    }
    if !base.sensor.labelled || base.sensor.clutter_rate > 0.0 {
        bail!("the scenario of --config sets unlabelled sensing: the targets study sets it per cell (--sensing)");
    }
    if base.sensor.model != occtrack_core::settings::SensorKind::Position {
        bail!(
            "the scenario of --config sets sensor.model = \"{}\": the targets study sets the cameras per cell \
             (--sensing pixel or pixel-depth)",
            base.sensor.model.name()
        );
    }
    run(
        args.study,
        targets_studies(&targets, &sizes, &sensings, &planners),
        "targets study",
        "targets.md",
        write_targets,
    )
}

/// `occtrack stress`: every planner with the safety layer on the stress cases.
pub fn stress(args: StudyArgs) -> Result<()> {
    run(args, stress_studies(), "stress set", "stress.md", write_stress)
}

/// The base scenario of a study (`--config`) and its episode length, after checking `--runs`
/// and `--steps`.
pub fn study_base(
    runs: usize,
    steps: Option<usize>,
    config: Option<&std::path::Path>,
) -> Result<(occtrack_core::Scenario, usize)> {
    if runs == 0 || runs > 1000 {
        bail!("--runs must lie in 1..=1000, got {runs}");
    }
    let base = crate::load_scenario(config)?;
    let steps = steps.unwrap_or(base.simulation.steps);
    if steps == 0 || steps > occtrack_core::settings::MAX_STEPS / 8 {
        bail!("--steps must lie in 1..={}, got {steps}", occtrack_core::settings::MAX_STEPS / 8);
    }
    Ok((base, steps))
}

fn run(
    args: StudyArgs,
    studies: Vec<StudyDef>,
    what: &str,
    report: &str,
    write: fn(&std::path::Path, &StudyResults, bool) -> Result<Vec<String>, ReportError>,
) -> Result<()> {
    let (base, steps) = study_base(args.runs, args.steps, args.config.as_deref())?;
    let shard = args.shards.shard.as_deref().map(Shard::parse).transpose()?;
    crate::output::check_shard_folders(&args.shards.merge, STUDY_JOURNAL)?;
    let (mut out, resumed) = crate::output::StagedDir::begin_resumable(&args.out.out, args.out.force)?;
    let merged = !args.shards.merge.is_empty();
    if merged && !resumed {
        out.set_transient();
    }
    if merged {
        crate::output::merge_into::<RunResult>(&out, &args.shards.merge, STUDY_JOURNAL, &[STUDY_CALIBRATIONS])?;
    }
    let options = StudyOptions {
        runs: args.runs,
        steps,
        jobs: args.jobs,
        calibration: if args.no_timing { CalibrationMode::Work } else { CalibrationMode::WallTime },
        base,
        shard,
    };
    let bar = crate::progress::Progress::new(what, total_work(&studies, &options) as u64, "");
    crate::output::note_workers(options.jobs);
    let progress = |k: usize| bar.inc(k as u64);
    let results = crate::output::run_journaled(
        &out,
        args.out.force,
        resumed,
        merged,
        |e| matches!(e, StudyError::Engine(occtrack_experiments::EngineFailure::OtherWork { .. })),
        || bar.set_position(0),
        |dir| run_study(studies.clone(), options.clone(), Some(dir), &progress),
    )?
    .with_context(|| format!("the {what} failed"))?;
    bar.finish();
    if let Some(s) = shard {
        // A shard's output is its journal (and calibrations), for --merge.
        let dir = out.commit()?;
        return crate::output::print_stdout(&format!(
            "shard {}/{}: {} episodes in {:.1} s, journaled in {}; join the shards with --merge DIR,… --out DIR\n",
            s.index + 1,
            s.count,
            results.runs.values().map(Vec::len).sum::<usize>(),
            results.wall_time.as_secs_f64(),
            dir.display()
        ));
    }
    out.remove(STUDY_JOURNAL)?;
    out.remove(STUDY_CALIBRATIONS)?;
    let warnings = write(out.path(), &results, !args.no_timing)
        .with_context(|| format!("cannot write the outputs into {}", args.out.out.display()))?;
    for w in warnings {
        crate::output::note(&format!("warning: {w}"));
    }
    let dir = out.commit()?;
    crate::output::print_stdout(&format!(
        "{} episodes in {:.1} s; report: {}\n",
        results.runs.values().map(Vec::len).sum::<usize>(),
        results.wall_time.as_secs_f64(),
        dir.join(report).display()
    ))?;
    Ok(())
}
