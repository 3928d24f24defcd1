//! # occtrack-report
//!
//! Files a person can open: per-step CSV, JSON summaries and figures (PNG and SVG) of runs
//! and studies.

pub mod communication;
pub mod glyphs;
pub mod plot;
pub mod regime;
#[cfg(feature = "rerun")]
pub mod replay;
pub mod run;
pub mod scaling;
pub mod study;
pub mod sweep;
pub mod targets;
pub mod team;

pub use communication::write_communication;
pub use regime::{regime_markdown, write_regime};
pub use run::{InitialBelief, RunSummary, write_animation, write_measurements_csv, write_run, write_steps_csv};
pub use scaling::write_scaling;
pub use study::{write_stress, write_study};
pub use sweep::write_sweep;
pub use targets::write_targets;
pub use team::{TeamRunSummary, write_team_run};

use std::path::PathBuf;

/// A failure to write an output; every variant names the file.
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
    /// A CSV file could not be written.
    #[error("cannot write {path}")]
    Csv {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: csv::Error,
    },
    /// A JSON file could not be encoded.
    #[error("cannot encode {path}")]
    Json {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: serde_json::Error,
    },
    /// Drawing a figure failed.
    #[error("cannot draw {path}: {reason}")]
    Plot {
        /// The figure's file.
        path: PathBuf,
        /// What the plotting library said.
        reason: String,
    },
    /// Writing the rerun recording failed.
    #[error("cannot write the rerun recording {path}: {reason}")]
    Rerun {
        /// The recording's file.
        path: PathBuf,
        /// What the rerun SDK said.
        reason: String,
    },
    /// A figure cannot be drawn because an axis range is not finite or astronomically large;
    /// the other outputs are still written and the figure is skipped with this as a warning.
    #[error("figure {path} skipped: {reason}")]
    Unplottable {
        /// The figure's file.
        path: PathBuf,
        /// Which axis, over which range.
        reason: String,
    },
}

impl ReportError {
    /// An I/O error on `path`.
    pub fn io(path: PathBuf, source: std::io::Error) -> Self {
        Self::Io { path, source }
    }
}

/// Why a figure could not be drawn, before the figure's file is attached
/// ([`FigureError::at`]): the drawing code does not know which file it draws into.
#[derive(Debug)]
pub(crate) enum FigureError {
    /// The plotting library failed.
    Draw(String),
    /// An axis range cannot be drawn (see [`ReportError::Unplottable`]).
    Unplottable(String),
}

impl FigureError {
    /// The error of the figure written to `path`.
    pub(crate) fn at(self, path: &std::path::Path) -> ReportError {
        let path = path.to_path_buf();
        match self {
            FigureError::Draw(reason) => ReportError::Plot { path, reason },
            FigureError::Unplottable(reason) => ReportError::Unplottable { path, reason },
        }
    }
}

/// A CSV file being written: every failure names the file.
pub(crate) struct CsvFile {
    path: PathBuf,
    writer: csv::Writer<std::io::BufWriter<std::fs::File>>,
}

impl CsvFile {
    /// Creates (or truncates) the file at `path`.
    pub(crate) fn create(path: PathBuf) -> Result<Self, ReportError> {
        let file = std::fs::File::create(&path).map_err(|e| ReportError::io(path.clone(), e))?;
        Ok(Self { path, writer: csv::Writer::from_writer(std::io::BufWriter::new(file)) })
    }

    /// Writes one row of fields.
    pub(crate) fn record<I, T>(&mut self, row: I) -> Result<(), ReportError>
    where
        I: IntoIterator<Item = T>,
        T: AsRef<[u8]>,
    {
        self.writer.write_record(row).map_err(|source| ReportError::Csv { path: self.path.clone(), source })
    }

    /// Writes one row from a serializable record (its field names are the header, once).
    pub(crate) fn serialize<S: serde::Serialize>(&mut self, row: S) -> Result<(), ReportError> {
        self.writer.serialize(row).map_err(|source| ReportError::Csv { path: self.path.clone(), source })
    }

    /// Flushes the file; an error here is the last chance to hear that it was not written.
    pub(crate) fn finish(mut self) -> Result<(), ReportError> {
        self.writer.flush().map_err(|e| ReportError::io(self.path.clone(), e))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A CSV file that cannot be written (a full device) fails naming the file, whether the
    /// failure comes while rows are written or when the file is flushed.
    #[cfg(target_os = "linux")]
    #[test]
    fn a_csv_failure_names_the_file() {
        let full = PathBuf::from("/dev/full");
        if !full.exists() {
            return;
        }
        let mut w = CsvFile::create(full.clone()).expect("/dev/full opens for writing");
        let mut failed = None;
        for i in 0..100_000 {
            if let Err(e) = w.record([i.to_string(), "a field long enough to fill buffers".into()]) {
                failed = Some(e);
                break;
            }
        }
        let e = match failed {
            Some(e) => e,
            None => w.finish().expect_err("flushing to a full device fails"),
        };
        assert!(matches!(&e, ReportError::Csv { path, .. } | ReportError::Io { path, .. } if *path == full), "{e:?}");
        assert!(e.to_string().contains("/dev/full"), "{e}");
    }
}
