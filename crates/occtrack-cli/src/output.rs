//! Where the commands write: output folders that appear only when complete, and stdout that
//! survives a closed pipe or a full disk.
//!
//! **Output folders.** Every command with `--out DIR` writes into a hidden staging folder
//! beside `DIR` (`.DIR.partial-PID`) and renames it to `DIR` once every file is written, so a
//! failed or interrupted run never leaves a half-written or empty `DIR`, and files of an older
//! run never sit beside the new ones. `DIR` may be missing or empty. A `DIR` that holds an
//! earlier occtrack output (recognised by its [`MARKER`] file) is replaced only with
//! `--force`; a `DIR` holding anything else is never touched, whatever the flags. Ctrl-C
//! removes the staging folder too.
//!
//! **Resumable folders.** The studies (`paper`, `stress`, `scaling`, `comm`) stage into
//! `.DIR.partial` (no process number) and keep it when they are interrupted (Ctrl-C, a killed
//! process, a failed run): its journal holds every finished run, and the same command started
//! again continues from it ([`StagedDir::begin_resumable`]). The journal is removed when the
//! outputs are complete, so a continued study writes the same files as an uninterrupted one.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use anyhow::{Context, Result, bail};

/// Staging folders in use, removed by the Ctrl-C handler before the program exits.
static STAGING: Mutex<Vec<PathBuf>> = Mutex::new(Vec::new());

/// What the Ctrl-C handler says (a resumable sweep keeps what it finished).
static INTERRUPT_NOTE: Mutex<Option<String>> = Mutex::new(None);

/// Replaces the Ctrl-C handler's message.
pub fn set_interrupt_note(text: String) {
    if let Ok(mut n) = INTERRUPT_NOTE.lock() {
        *n = Some(text);
    }
}

/// Installs the Ctrl-C (SIGINT/SIGTERM) handler: it removes the staging folders of the
/// outputs being written, so an interrupted run leaves nothing behind, and exits with 130.
pub fn install_interrupt_handler() {
    let _ = ctrlc::set_handler(|| {
        if let Ok(dirs) = STAGING.lock() {
            for d in dirs.iter() {
                let _ = std::fs::remove_dir_all(d);
            }
        }
        let text = INTERRUPT_NOTE.lock().ok().and_then(|n| n.clone());
        note(text.as_deref().unwrap_or("interrupted: no outputs written"));
        std::process::exit(130);
    });
}

/// `--shard` and `--merge` of the studies.
#[derive(Debug, clap::Args)]
pub struct ShardArgs {
    /// Run one slice of the study, K/N: the runs r with r mod N = K − 1 (run r is
    /// configuration r / R, seed r mod R). Its --out holds the slice's journal; join the slices
    /// with --merge.
    #[arg(long, value_name = "K/N", conflicts_with = "merge")]
    pub shard: Option<String>,
    /// Join the folders of the shards of one study (each run with --shard and otherwise the
    /// same options as this command) and write the study's outputs into --out, as one
    /// uninterrupted run would (runs no shard holds are run now).
    #[arg(long, value_delimiter = ',', value_name = "DIR,…")]
    pub merge: Vec<PathBuf>,
}

/// `--out` and `--force`, shared by every command that writes a folder.
#[derive(Debug, clap::Args)]
pub struct OutArgs {
    /// Output folder: created if missing; it may be empty or hold an earlier occtrack output
    /// (replaced only with --force). Written in full or not at all.
    #[arg(long)]
    pub out: PathBuf,
    /// Replace the earlier occtrack output in --out.
    #[arg(long)]
    pub force: bool,
}

/// `p` as an absolute path without `.` and `..`, through the file system's own name of its
/// longest existing ancestor (symbolic links resolved), so that two spellings of one folder,
/// existing or not, compare equal.
fn normalized(p: &Path) -> PathBuf {
    let abs = if p.is_absolute() { p.to_path_buf() } else { std::env::current_dir().unwrap_or_default().join(p) };
    let mut clean = PathBuf::new();
    for c in abs.components() {
        match c {
            std::path::Component::CurDir => {}
            std::path::Component::ParentDir => {
                clean.pop();
            }
            other => clean.push(other),
        }
    }
    // The longest existing ancestor, canonicalised, with the rest appended.
    let mut rest = Vec::new();
    let mut head = clean.clone();
    loop {
        if let Ok(real) = head.canonicalize() {
            return rest.iter().rev().fold(real, |acc: PathBuf, name: &std::ffi::OsString| acc.join(name));
        }
        match (head.file_name().map(ToOwned::to_owned), head.parent().map(Path::to_path_buf)) {
            (Some(name), Some(parent)) => {
                rest.push(name);
                head = parent;
            }
            _ => return clean,
        }
    }
}

/// Whether two output folders overlap: one is the other, or inside it.
pub fn overlapping(a: &Path, b: &Path) -> bool {
    let (a, b) = (normalized(a), normalized(b));
    a.starts_with(&b) || b.starts_with(&a)
}

/// The file every occtrack output folder carries, so that `--force` only ever replaces a
/// folder occtrack wrote.
pub const MARKER: &str = ".occtrack-output";

/// An output folder being written: files go into [`StagedDir::path`]; [`StagedDir::commit`]
/// moves them into place. Dropped without commit, the staging folder is removed.
#[derive(Debug)]
pub struct StagedDir {
    target: PathBuf,
    staging: PathBuf,
    committed: bool,
    /// Kept when dropped without commit (a resumable study's journal).
    resumable: bool,
    /// The option that named the folder, for errors.
    flag: &'static str,
}

/// What is at the output path now.
enum Existing {
    Nothing,
    Empty,
    OccTrackOutput,
}

fn inspect(dir: &Path, flag: &str) -> Result<Existing> {
    let meta = match std::fs::symlink_metadata(dir) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Existing::Nothing),
        Err(e) => return Err(e).with_context(|| format!("cannot inspect output folder {}", dir.display())),
        Ok(m) => m,
    };
    if !meta.is_dir() {
        bail!("{flag} {} exists and is not a folder; choose a new or empty folder", dir.display());
    }
    let mut entries = std::fs::read_dir(dir).with_context(|| format!("cannot read output folder {}", dir.display()))?;
    if entries.next().is_none() {
        return Ok(Existing::Empty);
    }
    if dir.join(MARKER).is_file() {
        Ok(Existing::OccTrackOutput)
    } else {
        bail!(
            "{flag} {} is not empty and does not hold an occtrack output; choose a new or empty folder (occtrack never \
             overwrites files it did not write)",
            dir.display()
        )
    }
}

impl StagedDir {
    /// Checks `dir` (see the module documentation) and creates the staging folder beside it,
    /// before any long computation, so that an unusable `--out` fails at once.
    pub fn begin(dir: &Path, force: bool) -> Result<Self> {
        Self::start(dir, force, false, "--out")
    }

    /// As [`StagedDir::begin`] for a folder given by another option than `--out` (`flag`, named
    /// in the errors), e.g. `run --bag`.
    pub fn begin_for(dir: &Path, force: bool, flag: &'static str) -> Result<Self> {
        Self::start(dir, force, false, flag)
    }

    /// As [`StagedDir::begin`], for a study that journals its runs: the staging folder is
    /// `.DIR.partial`, kept when the study is interrupted or fails, and reused (with its
    /// journal) by the next call for the same `DIR`. Returns the folder and whether it holds
    /// an interrupted study.
    pub fn begin_resumable(dir: &Path, force: bool) -> Result<(Self, bool)> {
        let out = Self::start(dir, force, true, "--out")?;
        let resumed = std::fs::read_dir(&out.staging)
            .with_context(|| format!("cannot read {}", out.staging.display()))?
            .filter_map(Result::ok)
            .any(|e| e.file_name() != MARKER);
        Ok((out, resumed))
    }

    /// Empties a resumable staging folder (an interrupted study of other options, replaced).
    pub fn clear(&self) -> Result<()> {
        std::fs::remove_dir_all(&self.staging)
            .and_then(|()| std::fs::create_dir(&self.staging))
            .and_then(|()| std::fs::write(self.staging.join(MARKER), marker_text()))
            .with_context(|| format!("cannot empty {}", self.staging.display()))
    }

    fn start(dir: &Path, force: bool, resumable: bool, flag: &'static str) -> Result<Self> {
        if let Existing::OccTrackOutput = inspect(dir, flag)?
            && !force
        {
            bail!(
                "{flag} {} holds the outputs of an earlier run; pass --force to replace them, or choose another folder",
                dir.display()
            );
        }
        let name = dir
            .file_name()
            .with_context(|| format!("{flag} {} does not name a folder", dir.display()))?
            .to_string_lossy()
            .into_owned();
        let parent = match dir.parent() {
            Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
            _ => PathBuf::from("."),
        };
        std::fs::create_dir_all(&parent)
            .with_context(|| format!("cannot create the folder {} for {flag}", parent.display()))?;
        let staging = if resumable {
            parent.join(format!(".{name}.partial"))
        } else {
            parent.join(format!(".{name}.partial-{}", std::process::id()))
        };
        if staging.exists() && !resumable {
            std::fs::remove_dir_all(&staging)
                .with_context(|| format!("cannot remove the stale staging folder {}", staging.display()))?;
        }
        if !staging.is_dir() {
            std::fs::create_dir(&staging)
                .with_context(|| format!("cannot create output folder {} (in {})", dir.display(), parent.display()))?;
        }
        if resumable {
            set_interrupt_note(format!(
                "interrupted: the finished runs are kept in {}; the same command continues from them",
                staging.display()
            ));
        } else if let Ok(mut dirs) = STAGING.lock() {
            dirs.push(staging.clone());
        }
        let out = Self { target: dir.to_path_buf(), staging, committed: false, resumable, flag };
        std::fs::write(out.staging.join(MARKER), marker_text())
            .with_context(|| format!("output folder {} is not writable", parent.display()))?;
        Ok(out)
    }

    /// The folder to write into now.
    pub fn path(&self) -> &Path {
        &self.staging
    }

    /// A resumable staging folder that held nothing before a `--merge`: if the study fails
    /// (a folder that is not a shard's, shards of other options), it is removed like a
    /// non-resumable one instead of being kept for a resume that has nothing to continue.
    pub fn set_transient(&mut self) {
        self.resumable = false;
    }

    /// Removes a file of the staging folder that is not an output (a study's journal) before
    /// [`StagedDir::commit`].
    pub fn remove(&self, name: &str) -> Result<()> {
        match std::fs::remove_file(self.staging.join(name)) {
            Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
                Err(e).with_context(|| format!("cannot remove {}", self.staging.join(name).display()))
            }
            _ => Ok(()),
        }
    }

    /// Moves the finished outputs into place, replacing an empty folder or (checked by
    /// [`StagedDir::begin`]) an earlier occtrack output.
    pub fn commit(mut self) -> Result<PathBuf> {
        // Checked again: the folder may have changed while the run was going.
        let existing = inspect(&self.target, self.flag)?;
        if let Existing::Empty | Existing::OccTrackOutput = existing {
            let old = self.staging.with_file_name(format!(
                ".{}.old-{}",
                self.target.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default(),
                std::process::id()
            ));
            std::fs::rename(&self.target, &old)
                .with_context(|| format!("cannot move the earlier {} aside", self.target.display()))?;
            if let Err(e) = std::fs::rename(&self.staging, &self.target) {
                let _ = std::fs::rename(&old, &self.target);
                return Err(e).with_context(|| format!("cannot move the outputs into {}", self.target.display()));
            }
            std::fs::remove_dir_all(&old)
                .with_context(|| format!("cannot remove the earlier outputs moved to {}", old.display()))?;
        } else {
            std::fs::rename(&self.staging, &self.target)
                .with_context(|| format!("cannot move the outputs into {}", self.target.display()))?;
        }
        self.committed = true;
        Ok(self.target.clone())
    }
}

impl Drop for StagedDir {
    fn drop(&mut self) {
        if let Ok(mut dirs) = STAGING.lock() {
            dirs.retain(|d| d != &self.staging);
        }
        if !self.committed && !self.resumable {
            let _ = std::fs::remove_dir_all(&self.staging);
        }
    }
}

/// Runs a journaled study in the resumable staging folder `out` (`resumed`: it held one;
/// `merged`: it holds the journals of `--merge`): `run(folder)` continues the journal there.
/// When the journal is another study's (`is_other`), `--force` empties the folder and starts
/// again (`restart` is told first); without it, the error names the folder. Merged shards of
/// other options are an error.
pub fn run_journaled<T, E: std::error::Error + Send + Sync + 'static>(
    out: &StagedDir,
    force: bool,
    resumed: bool,
    merged: bool,
    is_other: fn(&E) -> bool,
    restart: impl Fn(),
    mut run: impl FnMut(&Path) -> Result<T, E>,
) -> Result<Result<T, E>> {
    if resumed && !merged {
        note(&format!("note: continuing from the journal in {}", out.path().display()));
    }
    match run(out.path()) {
        Err(e) if is_other(&e) && merged => bail!(
            "the folders of --merge hold shards of another study or of other options; give this command the \
             options the shards ran with (--runs, --steps, --config, --no-timing, and the study's own)"
        ),
        Err(e) if is_other(&e) && force => {
            note("note: --force: the interrupted study of other options in the staging folder is replaced");
            out.clear()?;
            restart();
            Ok(run(out.path()))
        }
        Err(e) if is_other(&e) => bail!(
            "{} holds an interrupted study of other options; run that command again to continue it, or pass --force \
             to start this one instead",
            out.path().display()
        ),
        other => Ok(other),
    }
}

/// Checks, before anything is written, that every folder of `--merge` holds a shard's
/// `journal` (so that a mistyped folder leaves no staging folder behind).
pub fn check_shard_folders(sources: &[PathBuf], journal: &str) -> Result<()> {
    for s in sources {
        if !s.join(journal).is_file() {
            bail!(
                "--merge {}: not the output folder of a --shard run (it has no {journal}); give the --out folders of \
                 the shard runs",
                s.display()
            );
        }
    }
    Ok(())
}

/// Merges the journals of `--merge` (`sources`) into the staging folder `out` (journal `journal`
/// and the `companions` beside it) and says how many runs they held.
pub fn merge_into<T: serde::Serialize + serde::de::DeserializeOwned>(
    out: &StagedDir,
    sources: &[PathBuf],
    journal: &str,
    companions: &[&str],
) -> Result<()> {
    let runs = occtrack_experiments::merge_folders::<T>(sources, out.path(), journal, companions)
        .context("cannot merge the shard folders of --merge")?;
    note(&format!("merged {runs} runs from {} folders", sources.len()));
    Ok(())
}

/// Says so when `--jobs` asks for more worker threads than there are cores (the engine uses
/// one per core at most).
pub fn note_workers(requested: usize) {
    let workers = occtrack_experiments::worker_count(requested, usize::MAX);
    if requested > workers {
        note(&format!(
            "note: --jobs {requested}: {}, one per core",
            occtrack_experiments::format::count(workers, "worker thread")
        ));
    }
}

fn marker_text() -> String {
    format!("occtrack {}\n", env!("CARGO_PKG_VERSION"))
}

/// Writes `text` to stdout. A closed pipe (`occtrack visibility … | head -1`) ends the
/// program quietly with status 0, as Unix tools do; any other failure (a full disk) is an
/// error naming stdout.
pub fn print_stdout(text: &str) -> Result<()> {
    let mut out = std::io::stdout().lock();
    match out.write_all(text.as_bytes()).and_then(|()| out.flush()) {
        Ok(()) => Ok(()),
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => std::process::exit(0),
        Err(e) => Err(e).context("cannot write to standard output"),
    }
}

/// A message to the user on stderr; a closed or full stderr is ignored (there is nowhere
/// left to report it).
pub fn note(text: &str) {
    let _ = writeln!(std::io::stderr(), "{text}");
}

#[cfg(test)]
mod overlap_tests {
    use super::*;

    #[test]
    fn spellings_of_one_folder_and_nested_folders_overlap() {
        assert!(overlapping(Path::new("x"), Path::new("./x")));
        assert!(overlapping(Path::new("r"), Path::new("r/bag")));
        assert!(overlapping(Path::new("a/../r/bag"), Path::new("r")));
        assert!(!overlapping(Path::new("r"), Path::new("rb")));
        assert!(!overlapping(Path::new("out/run"), Path::new("out/bag")));
    }
}
