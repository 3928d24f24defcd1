//! `occtrack paper`: the paper's whole study with one command.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use occtrack_experiments::{CalibrationMode, StudyOptions, paper_studies, run_study, study::total_steps};
use occtrack_report::write_study;

/// Arguments of `occtrack paper`.
#[derive(Debug, Args)]
pub struct PaperArgs {
    /// Seeds per configuration.
    #[arg(long, default_value_t = 10)]
    runs: usize,
    /// Steps per episode (default: the scenario's simulation.steps, 400).
    #[arg(long)]
    steps: Option<usize>,
    /// Worker threads (default: one per core).
    #[arg(long, default_value_t = 0)]
    jobs: usize,
    /// Scenario TOML every configuration starts from (team size, horizon, trajectory and
    /// planner are set per configuration).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Output folder (created if missing).
    #[arg(long)]
    out: PathBuf,
    /// Reproducible mode: calibrate the sampling baselines by counted work instead of wall
    /// time and leave the planner-time columns empty, so that every output depends only on
    /// the seeds.
    #[arg(long)]
    no_timing: bool,
}

/// Runs the study and writes its outputs.
pub fn paper(args: PaperArgs) -> Result<()> {
    if args.runs == 0 || args.runs > 1000 {
        bail!("--runs must lie in 1..=1000, got {}", args.runs);
    }
    let base = crate::load_scenario(args.config.as_deref())?;
    let steps = args.steps.unwrap_or(base.simulation.steps);
    if steps == 0 || steps > occtrack_core::settings::MAX_STEPS {
        bail!("--steps must lie in 1..={}, got {steps}", occtrack_core::settings::MAX_STEPS);
    }
    crate::run::prepare_out_dir(&args.out)?;
    let options = StudyOptions {
        runs: args.runs,
        steps,
        jobs: args.jobs,
        calibration: if args.no_timing { CalibrationMode::Work } else { CalibrationMode::WallTime },
        base,
    };
    let studies = paper_studies();
    let bar = ProgressBar::new(total_steps(&studies, &options) as u64);
    bar.set_style(
        ProgressStyle::with_template(
            "{spinner} paper study [{bar:40}] {percent}% {pos}/{len} steps ({elapsed} elapsed, {eta} left)",
        )
        .expect("valid template")
        .progress_chars("=> "),
    );
    let results = run_study(studies, options, &|| bar.inc(1)).context("the study failed")?;
    bar.finish_and_clear();
    write_study(&args.out, &results, !args.no_timing)
        .with_context(|| format!("cannot write the study's outputs into {}", args.out.display()))?;
    println!(
        "{} episodes in {:.1} s; report: {}",
        results.runs.values().map(Vec::len).sum::<usize>(),
        results.wall_time.as_secs_f64(),
        args.out.join("report.md").display()
    );
    Ok(())
}
