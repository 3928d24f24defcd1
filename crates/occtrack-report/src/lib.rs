//! # occtrack-report
//!
//! Files a person can open: per-step CSV, JSON summaries and figures (PNG and SVG) of runs
//! and studies.

pub mod communication;
pub mod plot;
pub mod regime;
#[cfg(feature = "rerun")]
pub mod replay;
pub mod run;
pub mod scaling;
pub mod study;
pub mod sweep;
pub mod team;

pub use communication::write_communication;
pub use regime::{regime_markdown, write_regime};
pub use run::{InitialBelief, RunSummary, write_animation, write_measurements_csv, write_run, write_steps_csv};
pub use scaling::write_scaling;
pub use study::{write_stress, write_study};
pub use sweep::write_sweep;
pub use team::{TeamRunSummary, write_team_run};

use std::path::PathBuf;

/// A failure to write an output.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// A file could not be written.
    #[error("cannot write {path}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// CSV encoding failed.
    #[error("CSV output failed")]
    Csv(#[from] csv::Error),
    /// Drawing a figure failed.
    #[error("figure: {0}")]
    Plot(String),
    /// Writing the rerun recording failed.
    #[error("rerun recording: {0}")]
    Rerun(String),
    /// A figure cannot be drawn because an axis range is not finite or astronomically large;
    /// the other outputs are still written and the figure is skipped with this as a warning.
    #[error("figure skipped: {0}")]
    Unplottable(String),
}

impl ReportError {
    /// An I/O error on `path`.
    pub fn io(path: PathBuf, source: std::io::Error) -> Self {
        Self::Io { path, source }
    }
}

impl From<std::io::Error> for ReportError {
    fn from(source: std::io::Error) -> Self {
        Self::Io { path: PathBuf::new(), source }
    }
}
