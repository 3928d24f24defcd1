//! # occtrack-experiments
//!
//! The studies: the paper's (MODEL.md §10: the configurations of Figs. 4–8 and Table I, as
//! published), beyond the paper (every planner with the safety layer, and the ablation of
//! `robust`), the regime study (where the paper's margin holds), the stress set, the communication study of decentralized teams and the several-target study; the fair calibration of the sampling baselines, one engine for parallel,
//! journaled, resumable execution over seeds, the metrics of a run (one name and definition each), across-seed statistics, and the verdict on each claim.

pub mod analysis;
pub mod calibration;
pub mod communication;
pub mod engine;
pub mod format;
pub mod metrics;
pub mod regime;
pub mod stats;
pub mod study;
pub mod sweep;
pub mod targets;

pub use analysis::{
    Claim, PAPER_STEP_TIME_S, RowVerdict, SafetyRow, Table1Row, Verdict, beyond_targets, claims, never_beaten_claim,
    row_verdicts, safety_rows, table1,
};
pub use calibration::{Calibration, CalibrationMode, calibrate};
pub use communication::{
    COMM_DELAYS, COMM_DROPS, COMM_SIZES, CommCause, CommCell, CommError, CommOptions, CommRow, CommRun, comm_cells,
    comm_rows, comm_scenario, comm_work, run_comm_study,
};
pub use engine::{
    Batch, Engine, EngineError, EngineFailure, JournalFormat, JsonLines, Shard, ShardError, execute, merge_folders,
    merge_journals, worker_count,
};
pub use metrics::{Metric, SWEEP_METRICS, mean_over};
pub use regime::{
    MIN_VERDICT_RUNS, REGIME_BASELINES, RegimeAxis, RegimePoint, RegimeRow, RegimeSetting, RegimeVerdict, regime_axes,
    regime_axes_for, regime_rows, regime_studies, verdict,
};
pub use stats::MeanCi;
pub use study::{
    Ablation, BEYOND_METHODS, Config, ConfigStats, REFERENCE_METHOD, RunResult, SCALING_SIZES, StressCase, StudyDef,
    StudyError, StudyOptions, StudyResults, TABLE1_METHODS, Variant, beyond_studies, fit_power_law, paper_studies,
    run_study, scaling_studies, step_work, stress_studies, total_work,
};
pub use sweep::{Axis, CellStats, SweepError, SweepOutcome, SweepSpec, merge, run_sweep};
pub use targets::{
    Sensing, TARGET_COUNTS, TARGET_METHODS, TARGET_SENSINGS, TARGET_TEAM_SIZES, TargetsCase, TargetsRow, margin,
    targets_rows, targets_studies,
};
