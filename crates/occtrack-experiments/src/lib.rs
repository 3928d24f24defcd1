//! # occtrack-experiments
//!
//! The paper's study (SPEC 10): the configurations of Figs. 4–8 and Table I, the fair
//! calibration of the sampling baselines, parallel execution over seeds, across-seed
//! statistics, and the verdict on each of the paper's claims.

pub mod analysis;
pub mod calibration;
pub mod stats;
pub mod study;

pub use analysis::{Claim, PAPER_STEP_TIME_S, Table1Row, Verdict, claims, table1};
pub use calibration::{Calibration, CalibrationMode, calibrate};
pub use stats::MeanCi;
pub use study::{
    Config, RunResult, StudyDef, StudyError, StudyOptions, StudyResults, paper_studies, run_study, total_steps,
};
