//! The one experiment engine: a study is a list of independent runs (run r of a cell × seed
//! grid), executed on a thread pool, each finished run appended to a journal, so that an
//! interrupted study continues where it stopped, and a study split into shards can be merged.
//!
//! Every study (`paper`, `stress`, `scaling`, `comm`, `sweep`) describes its runs as a count
//! and a function `run(r) → result`; the engine decides nothing about what a run is.
//!
//! **The journal.** A text file: a header line that names the work (its options, its
//! scenario; a journal of other work is refused), then one line per finished run, appended and
//! flushed as soon as the run ends, in the order runs end. Each line carries its run number.
//! Read back, a last line cut short by an interruption (no newline, or a line that does not
//! decode) is dropped and its run done again; no finished run is lost or duplicated. Results
//! are returned by run number, so nothing downstream depends on the order in which runs ended,
//! on the number of worker threads or on the sharding.
//!
//! **Formats.** [`JournalFormat`] turns a result into one line and back. [`JsonLines`] writes
//! any serde type as JSON (floats in shortest round-trip form: a result read back is the same
//! bits); the sweep keeps its CSV journal (`runs.csv`, one of its documented outputs). Every
//! line written is decoded again at once, so a result that would not survive the journal (a
//! NaN, which JSON cannot hold) is an error naming its run, not a silently redone run.
//!
//! **Shards.** [`Shard`] `K/N` runs the runs r with r mod N = K − 1; [`merge_journals`] joins
//! the journals of shards of one piece of work into one, from which [`execute`] runs nothing
//! that is there.
//!
//! **Workers.** [`worker_count`]: the requested threads (0: one per core), never more than the
//! cores nor than the runs left to do; more threads than cores only add contention.

use std::collections::BTreeMap;
use std::fs::{File, OpenOptions};
use std::io::{BufRead, BufReader, Write};
use std::marker::PhantomData;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

use rayon::prelude::*;
use serde::Serialize;
use serde::de::DeserializeOwned;

/// A slice of a study's runs: those r with r mod `count` = `index`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shard {
    /// 0-based.
    pub index: usize,
    /// Number of shards.
    pub count: usize,
}

impl Shard {
    /// Parses `K/N` (1 ≤ K ≤ N).
    ///
    /// # Errors
    /// The argument, when it is not of that form.
    pub fn parse(arg: &str) -> Result<Self, ShardError> {
        let parsed =
            arg.split_once('/').and_then(|(k, n)| Some((k.trim().parse::<usize>().ok()?, n.trim().parse().ok()?)));
        match parsed {
            Some((k, n)) if k >= 1 && k <= n => Ok(Self { index: k - 1, count: n }),
            _ => Err(ShardError(arg.to_owned())),
        }
    }

    /// Whether run `run` belongs to this shard.
    pub fn holds(&self, run: usize) -> bool {
        run % self.count == self.index
    }
}

/// A `--shard` argument that is not `K/N` with 1 ≤ K ≤ N.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("--shard {0:?}: expected K/N with 1 ≤ K ≤ N, e.g. 2/4")]
pub struct ShardError(pub String);

/// How results are written to a journal and read back, one line per run.
pub trait JournalFormat<T>: Sync {
    /// The first line (without newline): it names the work, so a journal of other work is
    /// refused.
    fn header(&self) -> String;
    /// Run `run`'s result as one line, without newline (and without a newline inside).
    fn encode(&self, run: usize, result: &T) -> String;
    /// A line back into its run number and result; `None` for a line that does not decode.
    fn decode(&self, line: &str) -> Option<(usize, T)>;
}

/// Any serde result as one JSON object per line: `{"run":R,"result":…}`.
#[derive(Debug, Clone)]
pub struct JsonLines<T> {
    header: String,
    _result: PhantomData<fn() -> T>,
}

impl<T> JsonLines<T> {
    /// A journal whose first line is `header` (one line; it should name the work and its
    /// options).
    pub fn new(header: impl Into<String>) -> Self {
        Self { header: header.into().replace('\n', " "), _result: PhantomData }
    }
}

#[derive(Serialize, serde::Deserialize)]
struct Entry<T> {
    run: usize,
    result: T,
}

impl<T: Serialize + DeserializeOwned> JournalFormat<T> for JsonLines<T> {
    fn header(&self) -> String {
        self.header.clone()
    }

    fn encode(&self, run: usize, result: &T) -> String {
        #[derive(Serialize)]
        struct EntryRef<'a, T> {
            run: usize,
            result: &'a T,
        }
        // A serde type of this crate's results always serialises (no map with non-string keys).
        serde_json::to_string(&EntryRef { run, result }).expect("a study result serialises to JSON")
    }

    fn decode(&self, line: &str) -> Option<(usize, T)> {
        serde_json::from_str::<Entry<T>>(line).ok().map(|e| (e.run, e.result))
    }
}

/// How the engine itself failed, whatever its runs are: a cancel, the journal, the threads.
/// Every study's error wraps it (`From<EngineFailure>`), so one type says it for all. (The
/// I/O cause is kept as text so that the studies' errors stay `Clone` and comparable.)
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EngineFailure {
    /// The work was cancelled; finished runs are kept in the journal.
    #[error("interrupted (the finished runs are kept in the journal)")]
    Interrupted,
    /// The journal could not be read or written.
    #[error("{path}: {reason}")]
    Io {
        /// The journal.
        path: PathBuf,
        /// The cause, as the operating system said it.
        reason: String,
    },
    /// The journal belongs to other work (another study, other options or another version).
    #[error("{path} is the journal of other work (another study, other options or another version)")]
    OtherWork {
        /// The journal.
        path: PathBuf,
    },
    /// A result does not survive the journal, or the journal's folder is not usable.
    #[error("{path}: {reason}")]
    Journal {
        /// The journal.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// The worker threads could not be started.
    #[error("cannot start {threads} worker threads: {reason}")]
    Threads {
        /// How many.
        threads: usize,
        /// The cause.
        reason: String,
    },
}

/// A failure of [`execute`]: one of its runs (`E`), or the engine itself.
#[derive(Debug, thiserror::Error)]
pub enum EngineError<E: std::error::Error + 'static> {
    /// A run failed (the runs finished before it stay in the journal).
    #[error(transparent)]
    Run(E),
    /// The engine failed.
    #[error(transparent)]
    Engine(#[from] EngineFailure),
}

impl<E: std::error::Error + From<EngineFailure> + 'static> EngineError<E> {
    /// The run's error, or the engine's failure as one: what a study returns.
    pub fn flatten(self) -> E {
        match self {
            EngineError::Run(e) => e,
            EngineError::Engine(f) => f.into(),
        }
    }
}

/// The number of worker threads for `requested` (0: one per core) and `runs` runs to do:
/// never more than the cores, never more than the runs, at least one.
pub fn worker_count(requested: usize, runs: usize) -> usize {
    let cores = std::thread::available_parallelism().map_or(1, std::num::NonZeroUsize::get);
    let wanted = if requested == 0 { cores } else { requested };
    wanted.min(cores).min(runs).max(1)
}

/// The rows of a journal: run number and result, in file order.
pub type JournalRows<T> = Vec<(usize, T)>;

/// Reads a journal: its runs and results (in file order), and the byte length of its complete
/// lines. A missing file is an empty journal; a last line cut short (no newline, or not
/// decoding) is not counted.
///
/// # Errors
/// [`EngineFailure::OtherWork`] when the header is not `format`'s, [`EngineFailure::Io`].
pub fn read_journal<T>(path: &Path, format: &dyn JournalFormat<T>) -> Result<(JournalRows<T>, u64), EngineFailure> {
    let io = |e: std::io::Error| EngineFailure::Io { path: path.to_owned(), reason: e.to_string() };
    let f = match File::open(path) {
        Ok(f) => f,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok((Vec::new(), 0)),
        Err(e) => return Err(io(e)),
    };
    let mut rows = Vec::new();
    let mut good = 0u64;
    let mut reader = BufReader::new(f);
    let mut line = String::new();
    let mut first = true;
    loop {
        line.clear();
        let read = reader.read_line(&mut line).map_err(io)?;
        if read == 0 || !line.ends_with('\n') {
            break;
        }
        let text = line.trim_end_matches(['\n', '\r']);
        if first {
            if text != format.header() {
                return Err(EngineFailure::OtherWork { path: path.to_owned() });
            }
            first = false;
        } else {
            match format.decode(text) {
                Some(row) => rows.push(row),
                None => break,
            }
        }
        good += read as u64;
    }
    Ok((rows, good))
}

/// Joins the journals `sources` (shards of one piece of work: the same header) into a new
/// journal at `into`: the header and every run once, by run number. Returns the number of
/// runs.
///
/// # Errors
/// [`EngineFailure::OtherWork`] naming the first source whose header is not `format`'s, file
/// errors.
pub fn merge_journals<T>(
    sources: &[PathBuf],
    into: &Path,
    format: &dyn JournalFormat<T>,
) -> Result<usize, EngineFailure> {
    let mut runs = BTreeMap::new();
    for path in sources {
        if !path.exists() {
            return Err(EngineFailure::Io { path: path.clone(), reason: "no journal here".into() });
        }
        for (r, value) in read_journal(path, format)?.0 {
            runs.entry(r).or_insert(value);
        }
    }
    let mut text = format.header() + "\n";
    for (r, value) in &runs {
        text.push_str(&(format.encode(*r, value) + "\n"));
    }
    std::fs::write(into, text).map_err(|e| EngineFailure::Io { path: into.to_owned(), reason: e.to_string() })?;
    Ok(runs.len())
}

/// Joins the JSON-lines journals named `journal` in the folders `sources` (shards of one
/// study, their header taken from the first) into `into`, with each file of `companions`
/// (e.g. the calibrations) copied, which must be the same bytes in every source or absent from
/// all. Returns the number of runs.
///
/// # Errors
/// [`EngineFailure::OtherWork`] for a source of other work, [`EngineFailure::Journal`] for
/// companions that differ (shards calibrated by wall time, each its own), file errors.
pub fn merge_folders<T: Serialize + DeserializeOwned>(
    sources: &[PathBuf],
    into: &Path,
    journal: &str,
    companions: &[&str],
) -> Result<usize, EngineFailure> {
    let Some(first) = sources.first() else {
        return Err(EngineFailure::Journal { path: into.to_owned(), reason: "no folder to merge".into() });
    };
    let path = first.join(journal);
    let text =
        std::fs::read_to_string(&path).map_err(|e| EngineFailure::Io { path: path.clone(), reason: e.to_string() })?;
    let format = JsonLines::<T>::new(text.lines().next().unwrap_or_default());
    let journals: Vec<PathBuf> = sources.iter().map(|d| d.join(journal)).collect();
    let runs = merge_journals(&journals, &into.join(journal), &format)?;
    for name in companions {
        let read = |d: &PathBuf| std::fs::read(d.join(name)).ok();
        let contents: Vec<Option<Vec<u8>>> = sources.iter().map(read).collect();
        if contents.iter().any(|c| c != &contents[0]) {
            return Err(EngineFailure::Journal {
                path: first.join(name),
                reason: format!(
                    "differs between the folders (each shard calibrated by wall time?); the shards of one study must share their {name}"
                ),
            });
        }
        if let Some(bytes) = &contents[0] {
            std::fs::write(into.join(name), bytes)
                .map_err(|e| EngineFailure::Io { path: into.join(name), reason: e.to_string() })?;
        }
    }
    Ok(runs)
}

/// The results of [`execute`], by run number (the runs of the shard, resumed ones included).
#[derive(Debug, Clone, PartialEq)]
pub struct Batch<T> {
    /// Every result of the shard (all runs without a shard), by run number.
    pub results: BTreeMap<usize, T>,
    /// Runs of the shard.
    pub planned: usize,
    /// Runs found done in the journal.
    pub resumed: usize,
    /// Runs done now.
    pub ran: usize,
    /// Worker threads used.
    pub workers: usize,
}

/// How [`execute`] runs: threads, shard, journal, progress and cancellation.
pub struct Engine<'a, T> {
    /// Requested worker threads (0: one per core; see [`worker_count`]).
    pub threads: usize,
    /// Only the runs of this shard.
    pub shard: Option<Shard>,
    /// The journal file and its format; `None`: no journal (nothing to resume).
    pub journal: Option<(&'a Path, &'a dyn JournalFormat<T>)>,
    /// Called after each run with the number of the shard's runs done (resumed ones included)
    /// and the number planned.
    pub on_run: &'a (dyn Fn(usize, usize) + Sync),
    /// When set, no further run starts and [`execute`] ends with [`EngineFailure::Interrupted`].
    pub cancel: Option<&'a AtomicBool>,
}

impl<T> std::fmt::Debug for Engine<'_, T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Engine")
            .field("threads", &self.threads)
            .field("shard", &self.shard)
            .field("journal", &self.journal.map(|(p, _)| p))
            .finish_non_exhaustive()
    }
}

impl<'a, T> Engine<'a, T> {
    /// An engine on `threads` threads (0: one per core), all runs, no journal, no progress.
    pub fn new(threads: usize) -> Self {
        Self { threads, shard: None, journal: None, on_run: &|_, _| {}, cancel: None }
    }
}

/// Runs `run(r)` for every run r < `count` of `engine.shard` that its journal does not hold
/// yet, in parallel, appending each result to the journal as it ends; returns every result of
/// the shard by run number (read back from the journal for resumed runs).
///
/// # Errors
/// The first failed run ([`EngineError::Run`]; the runs finished before it stay in the
/// journal), a journal of other work or a file error, cancellation.
pub fn execute<T, E>(
    engine: &Engine<'_, T>,
    count: usize,
    run: impl Fn(usize) -> Result<T, E> + Sync,
) -> Result<Batch<T>, EngineError<E>>
where
    T: Send,
    E: std::error::Error + Send + 'static,
{
    let planned: Vec<usize> = (0..count).filter(|r| engine.shard.is_none_or(|s| s.holds(*r))).collect();
    let mut results = BTreeMap::new();
    let mut journal = None;
    if let Some((path, format)) = engine.journal {
        let (rows, good) = read_journal(path, format)?;
        for (r, value) in rows {
            if r < count && engine.shard.is_none_or(|s| s.holds(r)) {
                results.entry(r).or_insert(value);
            }
        }
        let io = |e: std::io::Error| EngineFailure::Io { path: path.to_owned(), reason: e.to_string() };
        if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
            std::fs::create_dir_all(parent).map_err(io)?;
        }
        // Drop a cut line, then append.
        let mut file = OpenOptions::new().create(true).append(true).open(path).map_err(io)?;
        file.set_len(good).map_err(io)?;
        if good == 0 {
            writeln!(file, "{}", format.header()).map_err(io)?;
        }
        journal = Some((path, format, Mutex::new(file)));
    }
    let todo: Vec<usize> = planned.iter().copied().filter(|r| !results.contains_key(r)).collect();
    let resumed = planned.len() - todo.len();
    let workers = worker_count(engine.threads, todo.len());
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(workers)
        .build()
        .map_err(|e| EngineFailure::Threads { threads: workers, reason: e.to_string() })?;
    let done = AtomicUsize::new(resumed);
    let fresh: Vec<(usize, T)> = pool.install(|| {
        todo.par_iter()
            .map(|&r| -> Result<(usize, T), EngineError<E>> {
                if engine.cancel.is_some_and(|c| c.load(Ordering::Relaxed)) {
                    return Err(EngineFailure::Interrupted.into());
                }
                let value = run(r).map_err(EngineError::Run)?;
                if let Some((path, format, file)) = &journal {
                    let line = format.encode(r, &value);
                    if line.contains('\n') || format.decode(&line).is_none_or(|(back, _)| back != r) {
                        return Err(EngineFailure::Journal {
                            path: path.to_path_buf(),
                            reason: format!("run {r}'s result does not survive the journal (a non-finite number?)"),
                        }
                        .into());
                    }
                    let mut f = file.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
                    f.write_all(format!("{line}\n").as_bytes())
                        .and_then(|()| f.flush())
                        .map_err(|e| EngineFailure::Io { path: path.to_path_buf(), reason: e.to_string() })?;
                }
                let k = done.fetch_add(1, Ordering::Relaxed) + 1;
                (engine.on_run)(k, planned.len());
                Ok((r, value))
            })
            .collect::<Result<Vec<_>, _>>()
    })?;
    let ran = fresh.len();
    results.extend(fresh);
    Ok(Batch { results, planned: planned.len(), resumed, ran, workers })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, thiserror::Error)]
    #[error("run {0} failed")]
    struct Failed(usize);

    fn square(r: usize) -> Result<f64, Failed> {
        // An irrational, so the journal's round trip is tested on full-precision bits.
        Ok((r as f64).sqrt() / 3.0)
    }

    #[test]
    fn an_interrupted_journal_resumes_to_the_same_results() {
        let dir = std::env::temp_dir().join(format!("occtrack-engine-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let path = dir.join("journal.jsonl");
        let format = JsonLines::<f64>::new("test work v1");
        let whole = execute(&Engine::new(2), 20, square).unwrap();
        assert_eq!(whole.results.len(), 20);
        assert_eq!((whole.resumed, whole.ran), (0, 20));

        // A first attempt that fails at run 7 (one worker, so runs 0…6 end first).
        let engine = Engine { journal: Some((path.as_path(), &format)), ..Engine::new(1) };
        let err = execute(&engine, 20, |r| if r == 7 { Err(Failed(r)) } else { square(r) }).unwrap_err();
        assert!(matches!(err, EngineError::Run(Failed(7))), "{err}");
        // A line cut short by a killed process.
        let mut f = OpenOptions::new().append(true).open(&path).unwrap();
        f.write_all(b"{\"run\":7,\"resu").unwrap();
        drop(f);

        let calls = AtomicUsize::new(0);
        let again = execute(&engine, 20, |r| {
            calls.fetch_add(1, Ordering::Relaxed);
            square(r)
        })
        .unwrap();
        assert_eq!(again.resumed, 7, "runs 0…6 were journaled");
        assert_eq!(calls.load(Ordering::Relaxed), 13, "only the missing runs ran");
        assert_eq!(again.results, whole.results, "the same bits as an uninterrupted run");
        // The cut line is gone: the journal is the header and 20 complete lines.
        let text = std::fs::read_to_string(&path).unwrap();
        assert_eq!(text.lines().count(), 21);
        assert!(text.ends_with('\n'));

        // A journal of other work is refused.
        let other = JsonLines::<f64>::new("other work v1");
        let engine = Engine { journal: Some((path.as_path(), &other)), ..Engine::new(1) };
        let err = execute(&engine, 20, square).unwrap_err();
        assert!(matches!(err, EngineError::Engine(EngineFailure::OtherWork { .. })), "{err}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn shards_partition_the_runs_and_a_nan_is_refused() {
        let shards: Vec<Batch<f64>> = (0..3)
            .map(|k| {
                let engine = Engine { shard: Some(Shard { index: k, count: 3 }), ..Engine::new(0) };
                execute(&engine, 10, square).unwrap()
            })
            .collect();
        let mut all: Vec<usize> = shards.iter().flat_map(|b| b.results.keys().copied()).collect();
        all.sort_unstable();
        assert_eq!(all, (0..10).collect::<Vec<_>>(), "every run in exactly one shard");
        assert_eq!(shards.iter().map(|b| b.planned).collect::<Vec<_>>(), [4, 3, 3]);

        let dir = std::env::temp_dir().join(format!("occtrack-engine-nan-{}", std::process::id()));
        let path = dir.join("j.jsonl");
        let format = JsonLines::<f64>::new("nan work");
        let engine = Engine { journal: Some((path.as_path(), &format)), ..Engine::new(1) };
        let err = execute(&engine, 3, |r| if r == 1 { Ok::<f64, Failed>(f64::NAN) } else { square(r) }).unwrap_err();
        assert!(err.to_string().contains("run 1"), "{err}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn merged_shard_journals_equal_the_whole() {
        let dir = std::env::temp_dir().join(format!("occtrack-engine-merge-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let format = JsonLines::<f64>::new("merge work");
        let paths: Vec<PathBuf> = (0..3).map(|k| dir.join(format!("shard{k}.jsonl"))).collect();
        for (k, path) in paths.iter().enumerate() {
            let engine = Engine {
                shard: Some(Shard { index: k, count: 3 }),
                journal: Some((path.as_path(), &format)),
                ..Engine::new(1)
            };
            execute(&engine, 10, square).unwrap();
        }
        let whole = dir.join("whole.jsonl");
        assert_eq!(merge_journals::<f64>(&paths, &whole, &format).unwrap(), 10);
        // Every run read back, none run again.
        let engine = Engine { journal: Some((whole.as_path(), &format)), ..Engine::new(1) };
        let batch = execute(&engine, 10, |r| Err::<f64, Failed>(Failed(r))).unwrap();
        assert_eq!((batch.resumed, batch.ran), (10, 0));
        assert_eq!(batch.results, execute(&Engine::new(1), 10, square).unwrap().results);
        // A journal of other work is refused, naming it.
        let other = dir.join("other.jsonl");
        std::fs::write(&other, "other work\n").unwrap();
        let err = merge_journals::<f64>(&[paths[0].clone(), other.clone()], &whole, &format).unwrap_err();
        assert!(err.to_string().contains("other.jsonl"), "{err}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn workers_never_exceed_cores_or_work() {
        let cores = std::thread::available_parallelism().map_or(1, std::num::NonZeroUsize::get);
        assert_eq!(worker_count(10_000, 1_000_000), cores);
        assert_eq!(worker_count(0, 1), 1);
        assert_eq!(worker_count(10_000, 0), 1);
        assert_eq!(worker_count(1, 50), 1);
    }

    #[test]
    fn shard_arguments_parse_or_name_themselves() {
        assert_eq!(Shard::parse("2/4").unwrap(), Shard { index: 1, count: 4 });
        for bad in ["0/4", "5/4", "x", "1/0", "/"] {
            assert!(Shard::parse(bad).unwrap_err().to_string().contains(bad), "{bad}");
        }
    }
}
