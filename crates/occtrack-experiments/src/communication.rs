//! The communication study (docs/MODEL.md §15.5): decentralized tracking against the
//! centralized planner on the same seeds, over message drop probability × delay × team size.
//!
//! Every cell runs the figure eight over R seeds twice: the centralized `robust` planner with
//! one control per step, the agents' planner (`run_episode`), and the decentralized team with
//! the same planner as a best response
//! (`occtrack_team::run_in_process`, whose records equal a run over Zenoh for the same seed).
//! Runs go through the study engine ([`crate::engine`]: in parallel, journaled and resumable
//! when given a journal); the results depend only on the seeds (wall times aside).

use occtrack_core::Scenario;
use occtrack_core::settings::TrajectoryKind;
use occtrack_planning::{PlannerKind, build_best_response};
use occtrack_sim::{EpisodeSpec, TargetPath, mean_control_change, mean_step_change, run_episode};
use occtrack_team::{TeamSpec, run_in_process};
use serde::{Deserialize, Serialize};

use crate::engine::{Engine, EngineError, EngineFailure, JsonLines, execute};
use crate::metrics::Metric;
use crate::stats::MeanCi;

/// Drop probabilities of the study.
pub const COMM_DROPS: [f64; 4] = [0.0, 0.1, 0.3, 0.5];
/// Delays of the study, steps.
pub const COMM_DELAYS: [usize; 3] = [0, 1, 3];
/// Team sizes of the study.
pub const COMM_SIZES: [usize; 2] = [3, 10];

/// One cell of the grid.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CommCell {
    /// Quadrotors.
    pub quadrotors: usize,
    /// Drop probability.
    pub drop: f64,
    /// Delay, steps.
    pub delay: usize,
}

/// One seed of one cell: both runs' metrics.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CommRun {
    /// The cell.
    pub cell: CommCell,
    /// Seed.
    pub seed: u64,
    /// Centralized mean error, metres.
    pub central_error_m: f64,
    /// Centralized mean target trace.
    pub central_trace: f64,
    /// Centralized mean target NEES.
    pub central_nees: f64,
    /// Centralized: target lost at some step.
    pub central_lost: bool,
    /// Centralized collisions.
    pub central_collisions: usize,
    /// Decentralized mean error over agents, metres.
    pub team_error_m: f64,
    /// Decentralized mean target trace.
    pub team_trace: f64,
    /// Decentralized mean target NEES.
    pub team_nees: f64,
    /// Decentralized: some agent lost the target at some step.
    pub team_lost: bool,
    /// Decentralized collisions.
    pub team_collisions: usize,
    /// Decentralized smallest true clearance, metres.
    pub team_min_clearance_m: Option<f64>,
    /// Centralized mean change per step of the smallest true clearance, metres
    /// ([`mean_step_change`]; `None` for one quadrotor).
    pub central_clearance_step_m: Option<f64>,
    /// Decentralized mean change per step of the smallest true clearance, metres.
    pub team_clearance_step_m: Option<f64>,
    /// Centralized mean change per step of the executed controls, m/s
    /// ([`mean_control_change`]).
    pub central_control_step_mps: Option<f64>,
    /// Decentralized mean change per step of the executed controls, m/s.
    pub team_control_step_mps: Option<f64>,
    /// Shares dropped, delayed, and arriving after the window.
    pub dropped: usize,
    /// Shares delayed.
    pub delayed: usize,
    /// Shares too late for the window.
    pub too_late: usize,
    /// Per-agent planner step p50, milliseconds.
    pub team_plan_p50_ms: Option<f64>,
}

/// Across-seed statistics of one cell.
#[derive(Debug, Clone, PartialEq)]
pub struct CommRow {
    /// The cell.
    pub cell: CommCell,
    /// Decentralized / centralized mean error, per seed.
    pub error_ratio: MeanCi,
    /// Decentralized mean error, metres.
    pub team_error: MeanCi,
    /// Centralized mean error, metres.
    pub central_error: MeanCi,
    /// Decentralized mean NEES.
    pub team_nees: MeanCi,
    /// Decentralized mean trace.
    pub team_trace: MeanCi,
    /// Runs with a lost target (decentralized, centralized).
    pub lost: (usize, usize),
    /// Collisions summed (decentralized, centralized).
    pub collisions: (usize, usize),
    /// Decentralized / centralized change per step of the smallest clearance, per seed (how
    /// much more the decentralized team's closest pair moves: 1 is as smooth as centralized).
    pub smoothness_ratio: MeanCi,
    /// Decentralized / centralized change per step of the executed controls, per seed (how
    /// much more the decentralized team's commands jump: 1 is as steady as centralized).
    pub control_ratio: MeanCi,
}

/// The grid of the study.
pub fn comm_cells(sizes: &[usize], drops: &[f64], delays: &[usize]) -> Vec<CommCell> {
    let mut v = Vec::new();
    for &quadrotors in sizes {
        for &delay in delays {
            for &drop in drops {
                v.push(CommCell { quadrotors, drop, delay });
            }
        }
    }
    v
}

/// The scenario of one run: `base` with the cell's team and faults, the figure eight, `steps`
/// steps and `seed`; the replay window covers the delay with room for five more steps.
pub fn comm_scenario(base: &Scenario, cell: CommCell, steps: usize, seed: u64) -> Scenario {
    let mut s = base.clone();
    s.team.count = cell.quadrotors;
    s.team.positions = None;
    s.trajectory.kind = TrajectoryKind::FigureEight;
    s.simulation.steps = steps;
    s.simulation.seed = seed;
    s.communication.drop = cell.drop;
    s.communication.delay_steps = cell.delay;
    s.communication.window = s.communication.window.max(cell.delay + 5);
    s
}

/// A failure of the communication study.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CommError {
    /// A run failed.
    #[error("communication study, {quadrotors} quadrotors, drop {drop}, delay {delay}, seed {seed}")]
    Run {
        /// Team size.
        quadrotors: usize,
        /// Drop probability.
        drop: f64,
        /// Delay.
        delay: usize,
        /// Seed.
        seed: u64,
        /// What failed.
        source: CommCause,
    },
    /// The engine failed: the journal, the threads, a cancel.
    #[error(transparent)]
    Engine(#[from] EngineFailure),
}

/// Why one run of the communication study failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CommCause {
    /// The cell's scenario is not valid.
    #[error(transparent)]
    Settings(#[from] occtrack_core::SettingsError),
    /// Its trajectory cannot be built.
    #[error(transparent)]
    Trajectory(#[from] occtrack_sim::TrajectoryError),
    /// The agents' planner cannot be built.
    #[error(transparent)]
    Planner(#[from] occtrack_planning::BuildError),
    /// The centralized episode failed.
    #[error("the centralized episode")]
    Centralized(#[source] occtrack_sim::SimError),
    /// The decentralized episode failed.
    #[error("the decentralized episode")]
    Decentralized(#[source] occtrack_team::TeamError),
}

/// How the communication study runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CommOptions {
    /// Seeds per cell.
    pub runs: usize,
    /// Steps per episode.
    pub steps: usize,
    /// Worker threads (0: one per core).
    pub threads: usize,
    /// Only this shard's runs.
    pub shard: Option<crate::engine::Shard>,
}

/// The journal of the communication study in its folder: one JSON line per finished seed.
pub const COMM_JOURNAL: &str = "journal.jsonl";

/// The work of one run of `cell` for progress: steps × n² (the team's pairs per step), so that
/// the time left a progress bar estimates follows the cost of the large teams.
pub fn comm_work(cell: &CommCell, steps: usize) -> usize {
    steps * cell.quadrotors.max(1).pow(2)
}

/// Runs every cell over seeds 0…runs−1 (or only the runs of the shard; run r = cell r / runs,
/// seed r mod runs), `steps` steps each, on the options' worker threads, calling `progress(k)` as
/// runs end with their work k ([`comm_work`] each; those read back from a journal at once). With a `journal` folder, every run
/// is appended to [`COMM_JOURNAL`] there as it ends, and the same call again runs only what is
/// missing (the same results, bit for bit).
///
/// # Errors
/// The first failed run; a journal of another study.
pub fn run_comm_study(
    base: &Scenario,
    cells: &[CommCell],
    options: CommOptions,
    journal: Option<&std::path::Path>,
    progress: &(dyn Fn(usize) + Sync),
) -> Result<Vec<CommRun>, CommError> {
    let CommOptions { runs, steps, threads, shard } = options;
    let jobs: Vec<(CommCell, u64)> = cells.iter().flat_map(|c| (0..runs as u64).map(move |s| (*c, s))).collect();
    #[derive(Serialize)]
    struct Header<'a> {
        journal: &'a str,
        version: u32,
        runs: usize,
        steps: usize,
        scenario: String,
        cells: &'a [CommCell],
    }
    let header = Header { journal: "occtrack comm", version: 1, runs, steps, scenario: base.to_toml_string(), cells };
    let format = JsonLines::<CommRun>::new(serde_json::to_string(&header).expect("a header serialises"));
    let path = journal.map(|d| d.join(COMM_JOURNAL));
    if let Some(p) = &path {
        let (rows, _) = crate::engine::read_journal::<CommRun>(p, &format)?;
        let held: std::collections::BTreeSet<usize> =
            rows.iter().map(|(r, _)| *r).filter(|r| shard.is_none_or(|s| s.holds(*r))).collect();
        if !held.is_empty() {
            progress(held.iter().map(|r| comm_work(&jobs[*r].0, steps)).sum());
        }
    }
    let engine = Engine {
        journal: path.as_deref().map(|p| (p, &format as &dyn crate::engine::JournalFormat<CommRun>)),
        on_run: &|_, _| {},
        shard,
        ..Engine::new(threads)
    };
    let batch = execute(&engine, jobs.len(), |r| {
        let (cell, seed) = jobs[r];
        let done = run_comm(base, cell, steps, seed);
        progress(comm_work(&cell, steps));
        done
    })
    .map_err(EngineError::flatten)?;
    let mut out: Vec<CommRun> = batch.results.into_values().collect();
    out.sort_by(|a, b| {
        (a.cell.quadrotors, a.cell.delay, a.cell.drop.to_bits(), a.seed).cmp(&(
            b.cell.quadrotors,
            b.cell.delay,
            b.cell.drop.to_bits(),
            b.seed,
        ))
    });
    Ok(out)
}

/// One seed of one cell, centralized and decentralized.
fn run_comm(base: &Scenario, cell: CommCell, steps: usize, seed: u64) -> Result<CommRun, CommError> {
    let fail = |source: CommCause| CommError::Run {
        quadrotors: cell.quadrotors,
        drop: cell.drop,
        delay: cell.delay,
        seed,
        source,
    };
    let s = comm_scenario(base, cell, steps, seed).validated().map_err(|e| fail(e.into()))?;
    let path = TargetPath::for_scenario(&s).map_err(|e| fail(e.into()))?;
    // The agents' planner (one control per step), so the cell compares the same
    // planner with and without the network.
    let mut planner = build_best_response(PlannerKind::Robust, &s, cell.quadrotors).map_err(|e| fail(e.into()))?;
    let c = run_episode(&EpisodeSpec::from_scenario(&s, &path), &mut *planner, |_| {})
        .map_err(|e| fail(CommCause::Centralized(e)))?;
    let t = run_in_process(&TeamSpec::from_scenario(&s, &path)).map_err(|e| fail(CommCause::Decentralized(e)))?;
    let (cs, ts) = (&c.summary, &t.summary);
    // Both runs' numbers through the one metric list; every one read here exists for both
    // kinds of run (a centralized summary always has them, so `expect` cannot fire).
    let central = |m: Metric| m.of(cs, true).expect("a centralized episode has every team metric");
    let team = |m: Metric| m.of_team(ts, true).expect("a team summary has this metric");
    Ok(CommRun {
        cell,
        seed,
        central_error_m: central(Metric::MeanError),
        central_trace: central(Metric::MeanTargetTrace),
        central_nees: central(Metric::MeanTargetNees),
        central_lost: central(Metric::LostTarget) > 0.0,
        central_collisions: central(Metric::Collisions) as usize,
        team_error_m: team(Metric::MeanError),
        team_trace: team(Metric::MeanTargetTrace),
        team_nees: team(Metric::MeanTargetNees),
        team_lost: team(Metric::LostTarget) > 0.0,
        team_collisions: team(Metric::Collisions) as usize,
        team_min_clearance_m: Metric::MinClearance.of_team(ts, true),
        central_clearance_step_m: mean_step_change(c.records.iter().map(|r| r.min_clearance)),
        team_clearance_step_m: mean_step_change(t.records.iter().map(|r| r.bodies.min_clearance)),
        central_control_step_mps: mean_control_change(c.records.iter().map(|r| r.controls.as_slice())),
        team_control_step_mps: mean_control_change(t.records.iter().map(|r| r.controls.as_slice())),
        dropped: ts.dropped,
        delayed: ts.delayed,
        too_late: ts.too_late,
        team_plan_p50_ms: Metric::PlanTimeP50.of_team(ts, true),
    })
}

/// Across-seed statistics per cell, in the order of `cells`.
pub fn comm_rows(cells: &[CommCell], runs: &[CommRun]) -> Vec<CommRow> {
    cells
        .iter()
        .map(|cell| {
            let r: Vec<&CommRun> = runs.iter().filter(|r| r.cell == *cell).collect();
            let of = |f: &dyn Fn(&CommRun) -> f64| MeanCi::of(&r.iter().map(|x| f(x)).collect::<Vec<_>>());
            CommRow {
                cell: *cell,
                error_ratio: of(&|x| x.team_error_m / x.central_error_m),
                team_error: of(&|x| x.team_error_m),
                central_error: of(&|x| x.central_error_m),
                team_nees: of(&|x| x.team_nees),
                team_trace: of(&|x| x.team_trace),
                lost: (r.iter().filter(|x| x.team_lost).count(), r.iter().filter(|x| x.central_lost).count()),
                collisions: (r.iter().map(|x| x.team_collisions).sum(), r.iter().map(|x| x.central_collisions).sum()),
                smoothness_ratio: MeanCi::of(
                    &r.iter()
                        .filter_map(|x| Some(x.team_clearance_step_m? / x.central_clearance_step_m?))
                        .filter(|v| v.is_finite())
                        .collect::<Vec<_>>(),
                ),
                control_ratio: MeanCi::of(
                    &r.iter()
                        .filter_map(|x| Some(x.team_control_step_mps? / x.central_control_step_mps?))
                        .filter(|v| v.is_finite())
                        .collect::<Vec<_>>(),
                ),
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(cell: CommCell, seed: u64, central: Option<f64>, team: Option<f64>) -> CommRun {
        CommRun {
            cell,
            seed,
            central_error_m: 0.1,
            central_trace: 0.0,
            central_nees: 2.0,
            central_lost: false,
            central_collisions: 0,
            team_error_m: 0.2,
            team_trace: 0.0,
            team_nees: 2.0,
            team_lost: seed == 0,
            team_collisions: 0,
            team_min_clearance_m: None,
            central_clearance_step_m: central,
            team_clearance_step_m: team,
            central_control_step_mps: central,
            team_control_step_mps: team,
            dropped: 0,
            delayed: 0,
            too_late: 0,
            team_plan_p50_ms: None,
        }
    }

    #[test]
    fn a_rows_smoothness_and_control_change_are_the_means_of_the_per_seed_ratios() {
        // Seeds 0 and 1: 0.04 / 0.02 = 2 and 0.03 / 0.01 = 3, mean 2.5; seed 2 has no pair (one
        // quadrotor) and is left out, not counted as zero.
        let cell = CommCell { quadrotors: 3, drop: 0.5, delay: 3 };
        let runs =
            [run(cell, 0, Some(0.02), Some(0.04)), run(cell, 1, Some(0.01), Some(0.03)), run(cell, 2, None, None)];
        let rows = comm_rows(&[cell], &runs);
        assert!((rows[0].smoothness_ratio.mean - 2.5).abs() < 1e-12, "{:?}", rows[0].smoothness_ratio);
        // The control change's ratio takes the same per-seed values here (the helper gives both
        // measures the same numbers), so the same mean, with the same seed left out.
        assert!((rows[0].control_ratio.mean - 2.5).abs() < 1e-12, "{:?}", rows[0].control_ratio);
        assert_eq!(rows[0].lost, (1, 0));
        assert!((rows[0].error_ratio.mean - 2.0).abs() < 1e-12);
    }
}
