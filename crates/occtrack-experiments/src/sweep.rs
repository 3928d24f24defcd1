//! Parameter sweeps (`occtrack sweep`, docs/MODEL.md §16): any grid over scalar scenario
//! settings and planners, every cell over seeds 0 … runs − 1, in parallel, resumable, in
//! shards.
//!
//! **Cells and runs.** A sweep is a list of axes (`key = v1, v2, …`, a dotted scenario key
//! and its values, set with [`Scenario::with_setting`], so a bad key or value is refused with
//! the setting's name before anything runs) and planners. Its cells are the cartesian product
//! in order: the first axis varies slowest, the planner fastest. Run r of the sweep is cell
//! r / runs with seed r mod runs.
//!
//! **The journal.** Every finished run is appended to `runs.csv` in the output folder, one
//! line, flushed, as soon as it ends (in the order runs end). A sweep started again on the same
//! folder reads the journal and runs only what is missing; a line cut short by an interruption
//! is dropped (its run is done again), so no finished run is lost and none is duplicated.
//! `sweep.json` records the sweep; another sweep in the same folder is refused.
//!
//! **Shards.** `--shard K/N` runs the runs r with r mod N = K − 1 into its own folder;
//! [`merge`] joins the journals of shards of one sweep. The tables are written from the
//! journal sorted by run, so they do not depend on the order in which runs ended, the number
//! of threads or the sharding: with `timing = false` (no wall times) the same sweep gives the
//! same bytes.
//!
//! **Calibration.** `calibration.json` records, per sampling cell whose scenario leaves a
//! sample count at 0, the samples its planner ran with and the calibration they came from.
//!
//! **Tables.** `sweep.csv`: one row per run, with every swept value, the planner, the seed and
//! the metrics of [`SWEEP_METRICS`]. `cells.csv`: per cell, the runs and, per metric, the mean and the
//! half-width of its 95 % interval (Student's t, [`MeanCi`]).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use occtrack_core::Scenario;
use occtrack_core::error::SettingsError;
use occtrack_planning::PlannerKind;
use occtrack_sim::{EpisodeSummary, FlightOptions, SimError, fly};
use serde::{Deserialize, Serialize};

use crate::calibration::{Calibration, CalibrationMode, calibrate};
use crate::engine::{self, Engine, EngineError, EngineFailure, JournalFormat, Shard, ShardError, execute};
use crate::metrics::SWEEP_METRICS;
use crate::stats::MeanCi;

/// One axis of a sweep: a dotted scenario key and its values.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Axis {
    /// The dotted key, e.g. `sensor.fov_x_deg`.
    pub key: String,
    /// Its values, as given.
    pub values: Vec<String>,
}

impl Axis {
    /// Parses `key=v1,v2,…`.
    ///
    /// # Errors
    /// [`SweepError::Axis`] for a missing `=`, an empty key or no value.
    pub fn parse(arg: &str) -> Result<Self, SweepError> {
        let bad = |reason: &str| SweepError::Axis { arg: arg.to_owned(), reason: reason.to_owned() };
        let (key, values) = arg.split_once('=').ok_or_else(|| bad("expected KEY=V1,V2,…"))?;
        let key = key.trim();
        let values: Vec<String> = values.split(',').map(|v| v.trim().to_owned()).collect();
        if key.is_empty() || values.iter().any(String::is_empty) {
            return Err(bad("expected KEY=V1,V2,… with a key and no empty value"));
        }
        Ok(Self { key: key.to_owned(), values })
    }
}

/// A sweep: a base scenario, axes, planners and seeds per cell.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SweepSpec {
    /// The scenario every cell starts from (as TOML in `sweep.json`).
    #[serde(with = "scenario_toml")]
    pub base: Scenario,
    /// The axes, slowest first.
    pub axes: Vec<Axis>,
    /// The planners (the fastest axis).
    pub planners: Vec<PlannerKind>,
    /// Seeds per cell (0 … runs − 1).
    pub runs: usize,
    /// Record planner wall times (`plan_time_p50_ms`); off, a sweep's outputs are reproducible
    /// byte for byte.
    pub timing: bool,
}

mod scenario_toml {
    use occtrack_core::Scenario;
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(s: &Scenario, ser: S) -> Result<S::Ok, S::Error> {
        ser.serialize_str(&s.to_toml_string())
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(de: D) -> Result<Scenario, D::Error> {
        let text = String::deserialize(de)?;
        Scenario::from_toml_str(&text, Some("sweep.json")).map_err(serde::de::Error::custom)
    }
}

/// One cell of a sweep.
#[derive(Debug, Clone)]
pub struct Cell {
    /// Its index (the first axis slowest, the planner fastest).
    pub index: usize,
    /// The value of each axis.
    pub values: Vec<String>,
    /// The planner.
    pub planner: PlannerKind,
    /// Its scenario (seed and steps not yet set per run).
    pub scenario: Scenario,
}

/// One finished run: its number and the metrics of [`SWEEP_METRICS`] (`None`: not available).
#[derive(Debug, Clone, PartialEq)]
pub struct RunRow {
    /// The run number r (cell r / runs, seed r mod runs).
    pub run: usize,
    /// The metrics.
    pub metrics: Vec<Option<f64>>,
}

/// One cell's statistics over its runs.
#[derive(Debug, Clone, PartialEq)]
pub struct CellStats {
    /// The cell's index.
    pub index: usize,
    /// The value of each axis.
    pub values: Vec<String>,
    /// The planner.
    pub planner: PlannerKind,
    /// Runs in the table.
    pub runs: usize,
    /// Per metric of [`SWEEP_METRICS`]: mean and 95 % interval over the runs that have it.
    pub metrics: Vec<MeanCi>,
}

/// What a sweep did.
#[derive(Debug, Clone, PartialEq)]
pub struct SweepOutcome {
    /// Runs of this shard (all runs without a shard).
    pub planned: usize,
    /// Runs found done in the journal.
    pub resumed: usize,
    /// Runs done now.
    pub ran: usize,
    /// Every cell's statistics (over the runs in the journal).
    pub cells: Vec<CellStats>,
}

/// A failure of a sweep.
#[derive(Debug, thiserror::Error)]
pub enum SweepError {
    /// A bad `--set` argument.
    #[error("--set {arg:?}: {reason}")]
    Axis {
        /// The argument.
        arg: String,
        /// What is wrong.
        reason: String,
    },
    /// A value the scenario refuses.
    #[error("--set {key}={value}")]
    Setting {
        /// The key.
        key: String,
        /// The value.
        value: String,
        /// The scenario's error (names the setting).
        #[source]
        source: SettingsError,
    },
    /// The engine failed: the journal, the threads, or a cancel (Ctrl-C in the Python
    /// bindings; finished runs are kept).
    #[error(transparent)]
    Engine(#[from] EngineFailure),
    /// A bad `--shard`.
    #[error(transparent)]
    Shard(#[from] ShardError),
    /// The options are unusable.
    #[error("{0}")]
    Options(String),
    /// The output folder holds another sweep.
    #[error(
        "{dir} holds a different sweep (its sweep.json differs); give another --out (occtrack sweep --force replaces it)"
    )]
    Different {
        /// The folder.
        dir: PathBuf,
    },
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// A run failed.
    #[error("cell {cell} ({values}), seed {seed}")]
    Run {
        /// The cell.
        cell: usize,
        /// Its values, `key=value` joined.
        values: String,
        /// The seed.
        seed: u64,
        /// The cause.
        #[source]
        source: SimError,
    },
}

fn io(path: &Path) -> impl Fn(std::io::Error) -> SweepError + '_ {
    move |source| SweepError::Io { path: path.to_owned(), source }
}

impl SweepSpec {
    /// The cells, each scenario set and validated.
    ///
    /// # Errors
    /// [`SweepError::Setting`] for a key or value the scenario refuses; [`SweepError::Options`]
    /// for no planner, no seed or a repeated key.
    pub fn cells(&self) -> Result<Vec<Cell>, SweepError> {
        if self.planners.is_empty() || self.runs == 0 {
            return Err(SweepError::Options("a sweep needs at least one planner and one run".into()));
        }
        for (i, a) in self.axes.iter().enumerate() {
            if self.axes[..i].iter().any(|b| b.key == a.key) {
                return Err(SweepError::Options(format!("--set {} is given twice", a.key)));
            }
        }
        let mut combos: Vec<(Vec<String>, Scenario)> = vec![(Vec::new(), self.base.clone())];
        for a in &self.axes {
            let mut next = Vec::with_capacity(combos.len() * a.values.len());
            for (vals, s) in &combos {
                for v in &a.values {
                    let s = s.with_setting(&a.key, v).map_err(|source| SweepError::Setting {
                        key: a.key.clone(),
                        value: v.clone(),
                        source,
                    })?;
                    let mut vals = vals.clone();
                    vals.push(v.clone());
                    next.push((vals, s));
                }
            }
            combos = next;
        }
        let mut cells = Vec::with_capacity(combos.len() * self.planners.len());
        for (values, scenario) in combos {
            for &planner in &self.planners {
                cells.push(Cell { index: cells.len(), values: values.clone(), planner, scenario: scenario.clone() });
            }
        }
        Ok(cells)
    }

    /// The number of runs.
    pub fn total_runs(&self, cells: usize) -> usize {
        cells * self.runs
    }
}

/// The metrics of one episode, in [`SWEEP_METRICS`] order.
pub fn metrics_of(s: &EpisodeSummary, timing: bool) -> Vec<Option<f64>> {
    SWEEP_METRICS.iter().map(|m| m.of(s, timing)).collect()
}

/// The column names of [`SWEEP_METRICS`].
fn metric_names() -> Vec<&'static str> {
    SWEEP_METRICS.iter().map(|m| m.name()).collect()
}

/// The journal's and tables' cells: shortest round trip, so the journal parses back to the
/// same bits.
fn fmt(v: Option<f64>) -> String {
    crate::format::shortest_opt(v)
}

const JOURNAL: &str = "runs.csv";
const SPEC: &str = "sweep.json";

/// The sweep's journal, `runs.csv`: a header `run,<metrics>`, then one CSV line per run.
struct CsvJournal;

impl JournalFormat<RunRow> for CsvJournal {
    fn header(&self) -> String {
        format!("run,{}", metric_names().join(","))
    }

    fn encode(&self, run: usize, row: &RunRow) -> String {
        format!("{run},{}", row.metrics.iter().map(|v| fmt(*v)).collect::<Vec<_>>().join(","))
    }

    fn decode(&self, line: &str) -> Option<(usize, RunRow)> {
        let fields: Vec<&str> = line.split(',').collect();
        if fields.len() != SWEEP_METRICS.len() + 1 {
            return None;
        }
        let run = fields[0].parse().ok()?;
        let metrics: Option<Vec<Option<f64>>> =
            fields[1..].iter().map(|f| if f.is_empty() { Some(None) } else { f.parse().ok().map(Some) }).collect();
        Some((run, RunRow { run, metrics: metrics? }))
    }
}

fn read_journal(path: &Path) -> Result<Vec<RunRow>, SweepError> {
    engine::read_journal(path, &CsvJournal)
        .map(|(rows, _)| rows.into_iter().map(|(_, r)| r).collect())
        .map_err(SweepError::from)
}

/// Runs the sweep (or its `shard`) into `out`, resuming from the journal there, on `jobs`
/// threads (0: one per core). `on_run` is called after each run with the number done so far
/// (resumed ones included) and the number planned. When `cancel` is set, no further run
/// starts and the sweep stops with [`EngineFailure::Interrupted`] (the finished runs stay in the
/// journal). Writes `sweep.csv` and `cells.csv` from the journal at the end.
///
/// # Errors
/// [`SweepError`]: a bad spec, another sweep in `out`, a file error or a failed run (the runs
/// finished before it stay in the journal).
pub fn run_sweep(
    spec: &SweepSpec,
    out: &Path,
    shard: Option<Shard>,
    jobs: usize,
    on_run: &(dyn Fn(usize, usize) + Sync),
    cancel: Option<&std::sync::atomic::AtomicBool>,
) -> Result<SweepOutcome, SweepError> {
    let cells = spec.cells()?;
    std::fs::create_dir_all(out).map_err(io(out))?;
    check_spec(spec, out)?;
    let journal = out.join(JOURNAL);
    let calibrations = calibrations(&cells)?;
    write_calibrations(&cells, &calibrations, out)?;
    let engine = Engine { threads: jobs, shard, journal: Some((journal.as_path(), &CsvJournal)), on_run, cancel };
    let batch = execute(&engine, spec.total_runs(cells.len()), |run| {
        let cell = &cells[run / spec.runs];
        let seed = (run % spec.runs) as u64;
        run_cell(spec, cell, seed, calibrations[cell.index].as_ref()).map(|metrics| RunRow { run, metrics })
    })
    .map_err(EngineError::flatten)?;
    // The tables cover the whole journal (another shard's runs merged into this folder too).
    let rows = read_journal(&journal)?;
    let stats = write_tables(spec, &cells, &rows, out)?;
    Ok(SweepOutcome { planned: batch.planned, resumed: batch.resumed, ran: batch.ran, cells: stats })
}

fn check_spec(spec: &SweepSpec, out: &Path) -> Result<(), SweepError> {
    let path = out.join(SPEC);
    // A folder with other files and no sweep of its own is not written into.
    if !path.exists() && std::fs::read_dir(out).map_err(io(out))?.next().is_some() {
        return Err(SweepError::Options(format!(
            "{} holds files but no sweep (no {SPEC}); give an empty or new folder",
            out.display()
        )));
    }
    let text = serde_json::to_string_pretty(spec).expect("a sweep serialises") + "\n";
    match std::fs::read_to_string(&path) {
        Ok(old) if old == text => Ok(()),
        Ok(_) => Err(SweepError::Different { dir: out.to_owned() }),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => std::fs::write(&path, text).map_err(io(&path)),
        Err(e) => Err(io(&path)(e)),
    }
}

/// The sampling baselines' counts, per cell, when the cell's scenario leaves them unset:
/// calibrated by counted work (reproducible) against `hausman2016` (MODEL.md §10).
fn calibrations(cells: &[Cell]) -> Result<Vec<Option<Calibration>>, SweepError> {
    cells
        .iter()
        .map(|c| {
            let b = &c.scenario.baselines;
            let needs = matches!(c.planner, PlannerKind::Random | PlannerKind::Lattice)
                && (b.random_samples == 0 || b.lattice_samples == 0);
            if !needs {
                return Ok(None);
            }
            calibrate(&c.scenario, c.scenario.team.count, PlannerKind::Hausman2016, CalibrationMode::Work)
                .map(Some)
                .map_err(|source| SweepError::Run { cell: c.index, values: c.values.join(","), seed: 0, source })
        })
        .collect()
}

const CALIBRATIONS: &str = "calibration.json";

/// `calibration.json`: per calibrated sampling cell, the samples its planner ran with (a count
/// the scenario sets is kept, `Calibration::apply`) and the calibration.
fn write_calibrations(cells: &[Cell], cals: &[Option<Calibration>], out: &Path) -> Result<(), SweepError> {
    #[derive(Serialize)]
    struct Entry<'a> {
        cell: usize,
        values: &'a [String],
        planner: PlannerKind,
        samples: usize,
        calibration: &'a Calibration,
    }
    let entries: Vec<Entry<'_>> = cells
        .iter()
        .zip(cals)
        .filter_map(|(c, cal)| {
            cal.as_ref().map(|calibration| {
                let mut s = c.scenario.clone();
                calibration.apply(&mut s);
                let samples = if c.planner == PlannerKind::Random {
                    s.baselines.random_samples
                } else {
                    s.baselines.lattice_samples
                };
                Entry { cell: c.index, values: &c.values, planner: c.planner, samples, calibration }
            })
        })
        .collect();
    let path = out.join(CALIBRATIONS);
    let text = serde_json::to_string_pretty(&entries).expect("calibrations serialise") + "\n";
    std::fs::write(&path, text).map_err(io(&path))
}

fn run_cell(
    spec: &SweepSpec,
    cell: &Cell,
    seed: u64,
    cal: Option<&Calibration>,
) -> Result<Vec<Option<f64>>, SweepError> {
    let mut s = cell.scenario.clone();
    s.simulation.seed = seed;
    if let Some(cal) = cal {
        cal.apply(&mut s);
    }
    let fail = |source| SweepError::Run { cell: cell.index, values: describe(spec, cell), seed, source };
    let (ep, _, _) = fly(&s, cell.planner, FlightOptions { timing: spec.timing, ..FlightOptions::default() }, |_| {})
        .map_err(fail)?;
    Ok(metrics_of(&ep.summary, spec.timing))
}

fn describe(spec: &SweepSpec, cell: &Cell) -> String {
    spec.axes
        .iter()
        .zip(&cell.values)
        .map(|(a, v)| format!("{}={v}", a.key))
        .chain(std::iter::once(format!("planner={}", cell.planner)))
        .collect::<Vec<_>>()
        .join(", ")
}

/// Writes `sweep.csv` and `cells.csv` from the journal rows (sorted by run; a run in the
/// journal twice, as after merging overlapping shards, counts once).
///
/// # Errors
/// [`SweepError::Io`].
pub fn write_tables(
    spec: &SweepSpec,
    cells: &[Cell],
    rows: &[RunRow],
    out: &Path,
) -> Result<Vec<CellStats>, SweepError> {
    let mut by_run: BTreeMap<usize, &RunRow> = BTreeMap::new();
    for r in rows {
        by_run.entry(r.run).or_insert(r);
    }
    let axis_cols: Vec<&str> = spec.axes.iter().map(|a| a.key.as_str()).collect();
    let mut sweep = format!("cell,{}planner,seed,{}\n", prefix(&axis_cols), metric_names().join(","));
    let mut per_cell: Vec<Vec<&RunRow>> = vec![Vec::new(); cells.len()];
    for (&run, r) in &by_run {
        let Some(cell) = cells.get(run / spec.runs) else { continue };
        per_cell[cell.index].push(r);
        sweep.push_str(&format!(
            "{},{}{},{},{}\n",
            cell.index,
            prefix(&cell.values.iter().map(String::as_str).collect::<Vec<_>>()),
            cell.planner,
            run % spec.runs,
            r.metrics.iter().map(|v| fmt(*v)).collect::<Vec<_>>().join(",")
        ));
    }
    let path = out.join("sweep.csv");
    std::fs::write(&path, sweep).map_err(io(&path))?;
    let metric_cols: Vec<String> =
        metric_names().iter().flat_map(|m| [format!("{m}_mean"), format!("{m}_ci95")]).collect();
    let mut table = format!("cell,{}planner,runs,{}\n", prefix(&axis_cols), metric_cols.join(","));
    let mut all = Vec::with_capacity(cells.len());
    for cell in cells {
        let rs = &per_cell[cell.index];
        let metrics: Vec<MeanCi> = (0..SWEEP_METRICS.len())
            .map(|m| MeanCi::of(&rs.iter().filter_map(|r| r.metrics[m]).collect::<Vec<f64>>()))
            .collect();
        let stats: Vec<String> = metrics.iter().flat_map(|s| [fmt(Some(s.mean)), fmt(Some(s.ci))]).collect();
        table.push_str(&format!(
            "{},{}{},{},{}\n",
            cell.index,
            prefix(&cell.values.iter().map(String::as_str).collect::<Vec<_>>()),
            cell.planner,
            rs.len(),
            stats.join(",")
        ));
        all.push(CellStats {
            index: cell.index,
            values: cell.values.clone(),
            planner: cell.planner,
            runs: rs.len(),
            metrics,
        });
    }
    let path = out.join("cells.csv");
    std::fs::write(&path, table).map_err(io(&path))?;
    Ok(all)
}

/// `a,b,` for the axis columns (empty without axes). Values with a comma or quote are quoted.
fn prefix(items: &[&str]) -> String {
    items
        .iter()
        .map(|s| if s.contains([',', '"']) { format!("\"{}\",", s.replace('"', "\"\"")) } else { format!("{s},") })
        .collect()
}

/// Joins the journals of `dirs` (shards of one sweep) into `out` and writes its tables.
/// Returns the sweep and the number of distinct runs.
///
/// # Errors
/// [`SweepError::Different`] when the folders hold different sweeps, [`SweepError::Options`]
/// for no folder, file errors.
pub fn merge(dirs: &[PathBuf], out: &Path) -> Result<(SweepSpec, usize, Vec<CellStats>), SweepError> {
    let Some(first) = dirs.first() else {
        return Err(SweepError::Options("merge needs at least one sweep folder".into()));
    };
    let read_spec = |d: &Path| -> Result<SweepSpec, SweepError> {
        let p = d.join(SPEC);
        let text = std::fs::read_to_string(&p).map_err(io(&p))?;
        serde_json::from_str(&text).map_err(|e| SweepError::Options(format!("{}: {e}", p.display())))
    };
    let spec = read_spec(first)?;
    let mut rows = Vec::new();
    for d in dirs {
        if read_spec(d)? != spec {
            return Err(SweepError::Different { dir: d.clone() });
        }
        rows.extend(read_journal(&d.join(JOURNAL))?);
    }
    rows.sort_by_key(|r| r.run);
    rows.dedup_by_key(|r| r.run);
    std::fs::create_dir_all(out).map_err(io(out))?;
    check_spec(&spec, out)?;
    let journal = out.join(JOURNAL);
    let mut text = CsvJournal.header() + "\n";
    for r in &rows {
        text.push_str(&(CsvJournal.encode(r.run, r) + "\n"));
    }
    std::fs::write(&journal, text).map_err(io(&journal))?;
    // The shards calibrated the same cells the same way (counted work); keep the first's record.
    // (Read, then written: `out` may be one of the shards.)
    let cal = first.join(CALIBRATIONS);
    if cal.exists() {
        let text = std::fs::read(&cal).map_err(io(&cal))?;
        let dst = out.join(CALIBRATIONS);
        std::fs::write(&dst, text).map_err(io(&dst))?;
    }
    let cells = spec.cells()?;
    let stats = write_tables(&spec, &cells, &rows, out)?;
    Ok((spec, rows.len(), stats))
}
