//! `occtrack sweep`: a grid over scenario settings and planners, every cell over seeds, in
//! parallel, resumable, in shards (docs/MODEL.md §16).

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::Args;
use occtrack_experiments::{Axis, Shard, SweepSpec, merge, run_sweep};
use occtrack_planning::PlannerKind;

use crate::output::{note, print_stdout, set_interrupt_note};

/// Arguments of `occtrack sweep`.
#[derive(Debug, Args)]
pub struct SweepArgs {
    /// An axis: a dotted scenario key and its values, e.g. --set sensor.fov_x_deg=30,40,50
    /// (repeatable; the first varies slowest). `occtrack defaults` lists every key.
    #[arg(long = "set", value_name = "KEY=V1,V2,…")]
    set: Vec<String>,
    /// Planners, comma-separated (the fastest axis).
    #[arg(long, value_delimiter = ',', default_value = "robust")]
    planners: Vec<PlannerKind>,
    /// Seeds per cell (0 … R − 1).
    #[arg(value_parser = crate::numbers::whole, long, default_value_t = 10)]
    runs: usize,
    /// Steps per episode (default: the scenario's simulation.steps).
    #[arg(value_parser = crate::numbers::whole, long)]
    steps: Option<usize>,
    /// Scenario TOML every cell starts from.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Output folder. Started again on the same folder, a sweep runs only what is missing.
    #[arg(long)]
    out: PathBuf,
    /// Replace the earlier sweep in --out (the whole folder, as the other studies' --force)
    /// instead of resuming it; without it a different sweep there is refused.
    #[arg(long, conflicts_with = "merge")]
    force: bool,
    /// Run one slice, K/N: the runs r with r mod N = K − 1 (merge the folders with --merge).
    #[arg(long)]
    shard: Option<String>,
    /// Join the folders of shards of one sweep into --out (no run is made).
    #[arg(long, value_delimiter = ',', conflicts_with_all = ["set", "shard", "config", "steps"])]
    merge: Vec<PathBuf>,
    /// Do not record planner wall times: the outputs are then the same bytes for the same sweep.
    #[arg(long)]
    no_timing: bool,
    /// Worker threads (0: one per core).
    #[arg(value_parser = crate::numbers::whole, long, default_value_t = 0)]
    jobs: usize,
}

/// `occtrack sweep`.
pub fn sweep(args: SweepArgs) -> Result<()> {
    if !args.merge.is_empty() {
        let (spec, runs, stats) = merge(&args.merge, &args.out).context("cannot merge the sweep folders")?;
        report(&args.out, &spec, &stats)?;
        let cells = stats.len();
        print_stdout(&format!(
            "merged {} folders: {runs} of {} runs; tables in {}\n",
            args.merge.len(),
            cells * spec.runs,
            args.out.display()
        ))?;
        return Ok(());
    }
    let (mut base, steps) = crate::study::study_base(args.runs, args.steps, args.config.as_deref())?;
    base.simulation.steps = steps;
    let axes = args.set.iter().map(|a| Axis::parse(a)).collect::<Result<Vec<_>, _>>()?;
    let shard = args.shard.as_deref().map(Shard::parse).transpose()?;
    if args.planners.is_empty() {
        bail!("--planners needs at least one planner");
    }
    let spec = SweepSpec { base, axes, planners: args.planners.clone(), runs: args.runs, timing: !args.no_timing };
    if args.force && args.out.join("sweep.json").is_file() {
        // Only a folder that holds a sweep (its sweep.json) is replaced.
        std::fs::remove_dir_all(&args.out)
            .with_context(|| format!("cannot remove the earlier sweep in {}", args.out.display()))?;
    }
    let cells = spec.cells()?;
    let total = spec.total_runs(cells.len());
    let planned = shard.map_or(total, |s| (0..total).filter(|r| r % s.count == s.index).count());
    set_interrupt_note(format!(
        "interrupted: the finished runs are in {}; the same command resumes the sweep",
        args.out.join("runs.csv").display()
    ));
    let bar = crate::progress::Progress::new("sweep", planned as u64, "runs");
    crate::output::note_workers(args.jobs);
    let start = std::time::Instant::now();
    let outcome = run_sweep(&spec, &args.out, shard, args.jobs, &|k, _| bar.set_position(k as u64), None)
        .with_context(|| format!("the sweep into {} stopped (finished runs are kept)", args.out.display()))?;
    bar.finish();
    report(&args.out, &spec, &outcome.cells)?;
    if outcome.resumed > 0 {
        note(&format!("resumed: {} of {} runs were done already", outcome.resumed, outcome.planned));
    }
    print_stdout(&format!(
        "{} × {}: {} runs now in {:.1} s; report: {}\n",
        occtrack_experiments::format::count(cells.len(), "cell"),
        occtrack_experiments::format::count(spec.runs, "seed"),
        outcome.ran,
        start.elapsed().as_secs_f64(),
        args.out.join("sweep.md").display()
    ))?;
    Ok(())
}

fn report(out: &std::path::Path, spec: &SweepSpec, cells: &[occtrack_experiments::CellStats]) -> Result<()> {
    let warnings = occtrack_report::write_sweep(out, spec, cells)
        .with_context(|| format!("cannot write the report into {}", out.display()))?;
    for w in warnings {
        note(&format!("warning: {w}"));
    }
    Ok(())
}
