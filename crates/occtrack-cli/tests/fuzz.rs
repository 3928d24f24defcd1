//! The fuzz harness: generated scenario TOML, scene JSON, trajectory CSV and flag combinations
//! (valid, extreme and malformed), run through the library's public entry points and through
//! the binary, each bounded in time. The properties, for every case:
//!
//! - no panic, no hang (30 s per case; the binary is killed past it);
//! - a rejection is an error with a message that names the field, the flag, the line or the
//!   file, and is short;
//! - a success writes only finite numbers (CSV cells, JSON numbers; JSON `null` only where
//!   a value is documented as not available).
//!
//! The corpus is generated from a fixed seed, so every run checks the same cases. The case
//! counts below run in CI in well under a minute; `OCCTRACK_FUZZ_SCALE=K` multiplies them
//! (the last full run: see the README's "Bad input" section).

use std::fs::File;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use occtrack_core::Scenario;
use occtrack_core::scene::{Scene, visibility_report};
use occtrack_planning::{PlannerKind, build_planner};
use occtrack_report::RunSummary;
use occtrack_sim::{CsvTrajectory, EpisodeSpec, TargetPath, run_episode};
use proptest::prelude::*;
use proptest::strategy::ValueTree;
use proptest::test_runner::{Config, RngSeed, TestRunner};

/// Longest a case may take before it counts as a hang.
const CASE_LIMIT: Duration = Duration::from_secs(30);

fn scale() -> u32 {
    std::env::var("OCCTRACK_FUZZ_SCALE").ok().and_then(|v| v.parse().ok()).unwrap_or(1)
}

/// `cases × scale()` values of `strategy`, drawn from a fixed seed.
fn corpus<S: Strategy>(strategy: S, cases: u32, seed: u64) -> Vec<S::Value> {
    let mut runner = TestRunner::new(Config { rng_seed: RngSeed::Fixed(seed), ..Config::default() });
    (0..cases * scale()).map(|_| strategy.new_tree(&mut runner).expect("a value").current()).collect()
}

/// Fails with every failing case (not only the first), each reproducible from its text.
fn assert_no_failures(what: &str, failures: &[String]) {
    assert!(failures.is_empty(), "{what}: {} failing cases:\n\n{}", failures.len(), failures.join("\n\n"));
}

// ---------------------------------------------------------------------------------------
// Generators.

// Every pool starts with values that are usually accepted (half the draws come from the first
// [`PLAUSIBLE`] entries), then the extreme and malformed ones.
const NUM: &[&str] = &[
    "0.5", "2", "0.05", "1.5", "0", "-1", "1e-300", "1e-12", "30", "1e6", "1e12", "1e23", "1e100", "1e308", "-1e308",
    "nan", "inf", "-inf", "\"x\"", "true", "[1]",
];
const COUNT: &[&str] = &["1", "3", "5", "12", "2", "0", "201", "18446744073709551615", "-1", "1.5", "\"x\""];
const HORIZON: &[&str] = &["1", "2", "5", "3", "0", "601", "18446744073709551615", "\"x\""];
const ITERATIONS: &[&str] = &["1", "20", "5", "50", "0", "10001", "18446744073709551615"];
const SAMPLES: &[&str] = &["0", "1", "100", "20", "100001", "1000000000", "18446744073709551615"];
const DIRECTIONS: &[&str] = &["2", "26", "8", "100", "0", "1", "10001", "18446744073709551615"];
const ROUNDS: &[&str] = &["0", "1", "3", "2", "21"];
const BLOCK: &[&str] = &["1", "3", "2", "5", "0", "51"];
const BOOL: &[&str] = &["true", "false", "true", "false", "1", "\"yes\""];
const STEPS: &[&str] = &["1", "3", "10", "400", "0", "1000001"];
const SEED: &[&str] = &["0", "7", "18446744073709551615", "3", "-1"];
/// How many entries at the start of each pool are plausible.
const PLAUSIBLE: usize = 4;
const POINT3: &[&str] = &[
    "[0, 0, 4]",
    "[0.5, -0.5, 3.5]",
    "[1, 1, 4]",
    "[-1, 0, 3.5]",
    "[0, 0, 4, 1]",
    "[0, 4]",
    "[]",
    "[nan, 0, 4]",
    "[1e308, 0, 4]",
    "[1e5, 0, 4]",
    "[0, 0, -4]",
    "[0, 0, 0.2]",
];
const RANGE: &[&str] = &[
    "[-3, 3]",
    "[-1, 1]",
    "[-2, 4]",
    "[-5, 5]",
    "[3, -3]",
    "[0, 0]",
    "[-3, 0, 3]",
    "[-1e308, 1e308]",
    "[]",
    "[-0.2, 0.2]",
];
const BODY: &[&str] = &[
    "[[-0.15,-0.15],[0.15,-0.15],[0.15,0.15],[-0.15,0.15]]",
    "[[-0.1,-0.1],[0.1,-0.1],[0,0.1]]",
    "[[0,0],[0,0.3],[0.3,0.3],[0.3,0]]",
    "[[-0.2,-0.1],[0.2,-0.1],[0.2,0.1],[-0.2,0.1]]",
    "[[0,0],[1,0]]",
    "[[0,0,0],[1,0,0],[0,1,0]]",
    "[[-1e200,-1],[1,-1],[0,1]]",
    "[]",
    "[[-2,-2],[2,-2],[2,2],[-2,2]]",
];
const POSITIONS: &[&str] = &[
    "[[0,0,1],[1,0,2],[0,1,3]]",
    "[[0,0,1.5],[1,1,2],[-1,0,3]]",
    "[[0,0,1],[0,0,2],[0,0,3]]",
    "[[0.5,0,1],[-0.5,0,2],[0,0.5,3]]",
    "[[0,0,1]]",
    "[[0,0,1],[0,0,1],[0,0,1]]",
    "[[0,0,1,2],[1,0,2],[0,1,3]]",
    "[[nan,0,1],[1,0,2],[0,1,3]]",
    "[[0,0,100],[1,0,2],[0,1,3]]",
];
const TRAJECTORY: &[&str] =
    &["\"figure-eight\"", "\"spiral\"", "\"random-walk\"", "\"spiral\"", "\"csv\"", "\"circle\""];
const SCALING: &[&str] = &["\"reference\"", "\"raw\"", "\"reference\"", "\"raw\"", "\"none\""];
const BLOCK_KIND: &[&str] = &["\"full\"", "\"position\"", "\"full\"", "\"position\"", "\"x\""];
const JUNK: &[&str] = &[
    "[bogus]\nx = 1\n",
    "[sensor]\nfov = 3\n",
    "[sensor\n",
    "= 3\n",
    "[world]\ndt = 0.1\n[world]\ndt = 0.2\n",
    "\u{feff}",
    "[[cameras]]\n",
];

/// (section, key, values). `cameras` is an array of tables.
const FIELDS: &[(&str, &str, &[&str])] = &[
    ("world", "dt", NUM),
    ("cameras", "position", POINT3),
    ("sensor", "fov_x_deg", NUM),
    ("sensor", "fov_y_deg", NUM),
    ("sensor", "near", NUM),
    ("sensor", "far", NUM),
    ("sensor", "sigma0", NUM),
    ("sensor", "noise_k", NUM),
    ("quadrotor", "body", BODY),
    ("quadrotor", "body_height", NUM),
    ("quadrotor", "u_max", NUM),
    ("quadrotor", "sigma_v", NUM),
    ("team", "count", COUNT),
    ("team", "altitude_low", NUM),
    ("team", "altitude_high", NUM),
    ("team", "altitude_single", NUM),
    ("team", "radius", NUM),
    ("team", "position_std", NUM),
    ("team", "positions", POSITIONS),
    ("target", "sigma_a", NUM),
    ("target", "position_std", NUM),
    ("target", "velocity_std", NUM),
    ("visibility", "slope", NUM),
    ("planner", "horizon", HORIZON),
    ("planner", "alpha", NUM),
    ("planner", "beta", NUM),
    ("planner", "gamma", NUM),
    ("planner", "d_max", NUM),
    ("planner", "trace_scaling", SCALING),
    ("planner", "target_block", BLOCK_KIND),
    ("planner", "reference_trace", NUM),
    ("planner", "reference_distance", NUM),
    ("planner", "prune_delta", NUM),
    ("planner", "max_iterations", ITERATIONS),
    ("planner", "trust_radius", NUM),
    ("planner", "min_trust_radius", NUM),
    ("planner", "time_limit_ms", NUM),
    ("planner", "continuation_rounds", ROUNDS),
    ("planner", "continuation_factor", NUM),
    ("baselines", "random_samples", SAMPLES),
    ("baselines", "lattice_samples", SAMPLES),
    ("baselines", "lattice_directions", DIRECTIONS),
    ("baselines", "level_top_altitude", NUM),
    ("baselines", "level_spacing", NUM),
    ("baselines", "level_switch_steps", COUNT),
    ("robust", "uncertain_availability", BOOL),
    ("robust", "localization_weight", NUM),
    ("robust", "block_steps", BLOCK),
    ("robust", "coverage_weight", NUM),
    ("robust", "reach_weight", NUM),
    ("robust", "effort_scale", NUM),
    ("robust", "footprint_availability", BOOL),
    ("robust", "footprint_steps", COUNT),
    ("robust", "max_iterations", ITERATIONS),
    ("safety", "enabled", BOOL),
    ("safety", "confidence", NUM),
    ("safety", "clearance", NUM),
    ("safety", "rate", NUM),
    ("safety", "max_position_std", NUM),
    ("workspace", "floor", NUM),
    ("workspace", "ceiling", NUM),
    ("workspace", "x", RANGE),
    ("workspace", "y", RANGE),
    ("trajectory", "kind", TRAJECTORY),
    ("trajectory", "speed", NUM),
    ("trajectory", "figure_eight_radius", NUM),
    ("trajectory", "spiral_turns", NUM),
    ("trajectory", "spiral_radius", NUM),
    ("trajectory", "random_walk_step", NUM),
    ("trajectory", "random_walk_bound", NUM),
    ("simulation", "steps", STEPS),
    ("simulation", "seed", SEED),
    ("simulation", "lost_error", NUM),
    ("simulation", "lost_unseen_s", NUM),
];

/// A scenario file: 1–3 mutated fields, sometimes a malformed snippet; and the mutated keys.
#[derive(Debug, Clone)]
struct TomlCase {
    text: String,
    keys: Vec<String>,
    junk: bool,
}

fn toml_case() -> impl Strategy<Value = TomlCase> {
    let field = (0..FIELDS.len(), prop::bool::ANY, any::<prop::sample::Index>());
    let count = prop_oneof![3 => Just(1usize), 2 => Just(2usize), 1 => Just(3usize)];
    (count.prop_flat_map(move |k| prop::collection::vec(field.clone(), k)), prop::option::weighted(0.1, 0..JUNK.len()))
        .prop_map(|(fields, junk)| {
            let mut text = String::new();
            let mut keys = Vec::new();
            if let Some(j) = junk {
                text.push_str(JUNK[j]);
            }
            // One table per section (a repeated table is a parse error, tried by JUNK).
            let mut sections: Vec<(&str, Vec<String>)> = Vec::new();
            for (f, plausible, v) in fields {
                let (section, key, values) = FIELDS[f];
                if keys.iter().any(|k| k == key) {
                    continue;
                }
                let value =
                    values[if plausible { v.index(PLAUSIBLE.min(values.len())) } else { v.index(values.len()) }];
                match sections.iter_mut().find(|(s, _)| *s == section) {
                    Some((_, lines)) => lines.push(format!("{key} = {value}")),
                    None => sections.push((section, vec![format!("{key} = {value}")])),
                }
                keys.push(key.to_owned());
            }
            for (section, lines) in sections {
                let header = if section == "cameras" { "[[cameras]]".to_owned() } else { format!("[{section}]") };
                text.push_str(&format!("{header}\n{}\n", lines.join("\n")));
            }
            TomlCase { text, keys, junk: junk.is_some() }
        })
}

const COORD: &[&str] =
    &["0", "0.5", "-1.2", "2.5", "3", "1e4", "1e6", "1e100", "1e300", "-1e300", "1e400", "null", "\"NaN\"", "true"];

fn coords(len: std::ops::RangeInclusive<usize>) -> impl Strategy<Value = String> {
    prop::collection::vec(prop_oneof![4 => 0..5usize, 1 => 0..COORD.len()], len)
        .prop_map(|v| format!("[{}]", v.iter().map(|&i| COORD[i]).collect::<Vec<_>>().join(", ")))
}

/// A scene JSON text.
fn scene_case() -> impl Strategy<Value = String> {
    let quad = prop_oneof![8 => coords(3..=3), 1 => coords(2..=4)];
    (
        prop::collection::vec(quad, 0..6),
        prop_oneof![8 => coords(2..=2), 1 => coords(1..=3)],
        prop::bool::weighted(0.1),
        prop::bool::weighted(0.1),
        prop::bool::weighted(0.05),
    )
        .prop_map(|(quads, target, bom, garbage, extra)| {
            format!(
                "{}{{\"quadrotors\": [{}], \"target\": {target}{}}}{}",
                if bom { "\u{feff}" } else { "" },
                quads.join(", "),
                if extra { ", \"extra\": 1" } else { "" },
                if garbage { ",}" } else { "" }
            )
        })
}

const CELL: &[&str] = &["0", "1", "2", "0.5", "-1", "3.5", "1e4", "1e308", "nan", "inf", "x", ""];

/// A trajectory CSV text.
fn csv_case() -> impl Strategy<Value = String> {
    let cell = prop_oneof![6 => 0..6usize, 1 => 0..CELL.len()];
    let row = prop_oneof![10 => prop::collection::vec(cell.clone(), 3..=3), 1 => prop::collection::vec(cell, 1..=4)];
    (
        prop::collection::vec(row, 0..6),
        prop::bool::weighted(0.7),
        prop::bool::weighted(0.1),
        prop::bool::weighted(0.2),
        prop::bool::weighted(0.5),
    )
        .prop_map(|(rows, header, bom, crlf, increasing)| {
            let eol = if crlf { "\r\n" } else { "\n" };
            let mut text = String::from(if bom { "\u{feff}" } else { "" });
            if header {
                text.push_str("t,x,y");
                text.push_str(eol);
            }
            for (k, r) in rows.iter().enumerate() {
                let mut cells: Vec<String> = r.iter().map(|&i| CELL[i].to_owned()).collect();
                if increasing {
                    // Mostly valid files: times 0, 1, 2, … with the generated positions.
                    cells[0] = k.to_string();
                }
                text.push_str(&cells.join(","));
                text.push_str(eol);
            }
            text
        })
}

/// Command-line flags of `run`.
fn flags_case() -> impl Strategy<Value = Vec<String>> {
    let opt = |flag: &'static str, values: &'static [&'static str]| {
        prop::option::weighted(0.4, 0..values.len()).prop_map(move |v| {
            v.map_or_else(Vec::new, |i| {
                if values[i].is_empty() { vec![flag.to_owned()] } else { vec![flag.to_owned(), values[i].to_owned()] }
            })
        })
    };
    (
        opt(
            "--planner",
            &["robust", "hausman2016", "hold", "random", "lattice", "no-occlusion", "level-based", "magic"],
        ),
        opt("--quadrotors", &["0", "1", "2", "5", "12", "201", "-1", "abc", "1e3"]),
        opt("--horizon", &["0", "1", "3", "601", "x"]),
        opt("--steps", &["0", "1", "3", "1000001", "-5", "x"]),
        opt("--seed", &["0", "18446744073709551615", "18446744073709551616", "-1"]),
        opt("--trajectory", &["figure-eight", "spiral", "random-walk", "circle"]),
        opt("--as-published", &[""]),
        opt("--force", &[""]),
        opt("--bogus", &["", "1"]),
    )
        .prop_map(|(a, b, c, d, e, f, g, h, i)| [a, b, c, d, e, f, g, h, i].concat())
}

// ---------------------------------------------------------------------------------------
// Checks.

/// JSON keys whose value may be `null`: documented as "not available".
const NULLABLE: &[&str] = &[
    "drift_ratio",
    "min_separation_m",
    "min_clearance_m",
    "plan_time_ms",
    "positions",
    "ceiling",
    "csv",
    "random_walk_bound",
];

fn check_json(value: &serde_json::Value, key: &str, what: &str) -> Result<(), String> {
    match value {
        serde_json::Value::Null if !NULLABLE.contains(&key) => Err(format!("{what}: `{key}` is null")),
        serde_json::Value::Number(n) if !n.as_f64().is_some_and(f64::is_finite) => {
            Err(format!("{what}: `{key}` = {n} is not finite"))
        }
        serde_json::Value::Array(v) => v.iter().try_for_each(|x| check_json(x, key, what)),
        serde_json::Value::Object(m) => m.iter().try_for_each(|(k, x)| check_json(x, k, what)),
        _ => Ok(()),
    }
}

fn check_csv(text: &str, what: &str) -> Result<(), String> {
    for (line, row) in text.lines().enumerate() {
        for cell in row.split(',') {
            if let Ok(v) = cell.trim().parse::<f64>()
                && !v.is_finite()
            {
                return Err(format!("{what}, line {}: cell '{cell}' is not finite", line + 1));
            }
        }
    }
    Ok(())
}

/// Every output file of a successful run: only finite numbers.
fn check_outputs(dir: &Path) -> Result<(), String> {
    let entries = std::fs::read_dir(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    for entry in entries {
        let path = entry.map_err(|e| e.to_string())?.path();
        let name = path.display().to_string();
        match path.extension().and_then(|e| e.to_str()) {
            Some("csv") | Some("md") => check_csv(&std::fs::read_to_string(&path).map_err(|e| e.to_string())?, &name)?,
            Some("json") => {
                let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&path).unwrap())
                    .map_err(|e| format!("{name}: not JSON: {e}"))?;
                check_json(&v, "", &name)?;
            }
            _ => {}
        }
    }
    Ok(())
}

/// A rejection message names what is wrong: a field (backquoted or as a scene field), a
/// flag, a line of a file, or the file, and stays short.
fn check_message(message: &str) -> Result<(), String> {
    if message.trim().is_empty() {
        return Err("empty error message".into());
    }
    if message.contains("panicked") {
        return Err(format!("panic: {message}"));
    }
    if message.len() > 2000 {
        return Err(format!("error message of {} characters", message.len()));
    }
    let names = ["`", "--", "line ", "scene field", "cannot read", "scene file", "scenario file", "unknown planner"];
    if names.iter().any(|n| message.contains(n)) {
        Ok(())
    } else {
        Err(format!("the message names no field, flag, line or file: {message}"))
    }
}

// ---------------------------------------------------------------------------------------
// The binary, bounded in time.

struct Outcome {
    code: Option<i32>,
    stdout: String,
    stderr: String,
}

fn case_dir(tag: &str) -> PathBuf {
    use std::sync::atomic::{AtomicUsize, Ordering};
    static NEXT: AtomicUsize = AtomicUsize::new(0);
    let d = std::env::temp_dir()
        .join(format!("occtrack-fuzz-{}", std::process::id()))
        .join(format!("{tag}-{}", NEXT.fetch_add(1, Ordering::Relaxed)));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Runs the binary in `dir` with stdout and stderr in files (no pipe can fill up), killing it
/// after [`CASE_LIMIT`].
fn occtrack(dir: &Path, args: &[String]) -> Result<Outcome, String> {
    let (out, err) = (dir.join("stdout"), dir.join("stderr"));
    let mut child = Command::new(env!("CARGO_BIN_EXE_occtrack"))
        .args(args)
        .current_dir(dir)
        .env("RUST_BACKTRACE", "0")
        .stdin(Stdio::null())
        .stdout(File::create(&out).unwrap())
        .stderr(File::create(&err).unwrap())
        .spawn()
        .map_err(|e| e.to_string())?;
    let start = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().map_err(|e| e.to_string())? {
            break s;
        }
        if start.elapsed() > CASE_LIMIT {
            let _ = child.kill();
            let _ = child.wait();
            return Err(format!("hang: still running after {CASE_LIMIT:?}: occtrack {}", args.join(" ")));
        }
        std::thread::sleep(Duration::from_millis(5));
    };
    Ok(Outcome {
        code: status.code(),
        stdout: std::fs::read_to_string(out).unwrap_or_default(),
        stderr: std::fs::read_to_string(err).unwrap_or_default(),
    })
}

/// The binary's outcome satisfies the properties: success with finite outputs in `out`, or
/// exit 1 with a message.
fn check_binary(o: &Outcome, out: Option<&Path>, what: &str) -> Result<(), String> {
    match o.code {
        Some(0) => {
            if let Some(out) = out {
                check_outputs(out).map_err(|e| format!("{what}: {e}"))?;
            }
            if o.stdout.trim().is_empty() {
                return Err(format!("{what}: success with nothing on stdout"));
            }
            Ok(())
        }
        // 1: our errors; 2: clap's usage errors.
        Some(1) | Some(2) => check_message(&o.stderr).map_err(|e| format!("{what}: {e}")),
        other => Err(format!("{what}: exit status {other:?} (killed or aborted); stderr: {}", o.stderr)),
    }
}

// ---------------------------------------------------------------------------------------
// The library, bounded in time.

/// Runs `f`, turning a panic into an error and a run past [`CASE_LIMIT`] into one too.
fn bounded<T>(what: &str, f: impl FnOnce() -> T) -> Result<T, String> {
    let start = Instant::now();
    let r = catch_unwind(AssertUnwindSafe(f)).map_err(|p| {
        let msg = p.downcast_ref::<String>().cloned().or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()));
        format!("{what}: panic: {}", msg.unwrap_or_default())
    })?;
    if start.elapsed() > CASE_LIMIT {
        return Err(format!("{what}: took {:?}", start.elapsed()));
    }
    Ok(r)
}

/// Tallies what the cases did, printed at the end so a run shows its coverage.
#[derive(Debug, Default)]
struct Tally {
    accepted: usize,
    rejected: usize,
    failed_during_run: usize,
}

/// The library path of one scenario file: parse and validate, then a 3-step episode with
/// each kind of planner in turn.
fn library_scenario(case: &TomlCase, planner: PlannerKind, tally: &mut Tally) -> Result<(), String> {
    let what = format!("scenario\n{}", case.text);
    let parsed = bounded(&what, || Scenario::from_toml_str(&case.text, Some("fuzz.toml")))?;
    let mut s = match parsed {
        Err(e) => {
            tally.rejected += 1;
            let m = e.to_string();
            check_message(&m).map_err(|e| format!("{what}: {e}"))?;
            // The message names one of the mutated fields (a derived check names the field it
            // blames and the settings of the quantity it computed, among them the mutated one).
            if !case.junk && !case.keys.iter().any(|k| m.contains(k.as_str())) {
                return Err(format!("{what}: the message names none of {:?}: {m}", case.keys));
            }
            return Ok(());
        }
        Ok(s) => s,
    };
    tally.accepted += 1;
    s.simulation.steps = 3;
    if s.baselines.random_samples == 0 {
        s.baselines.random_samples = 50;
    }
    if s.baselines.lattice_samples == 0 {
        s.baselines.lattice_samples = 50;
    }
    let s = s.validated().map_err(|e| format!("{what}: a 3-step copy is invalid: {e}"))?;
    let result = bounded(&what, || -> Result<RunSummary, String> {
        let path = TargetPath::for_scenario(&s).map_err(|e| e.to_string())?;
        let mut p = build_planner(planner, &s, s.team.count, 0).map_err(|e| e.to_string())?;
        let spec = EpisodeSpec::from_scenario(&s, &path);
        let ep = run_episode(&spec, p.as_mut(), |_| {}).map_err(|e| e.to_string())?;
        for r in &ep.records {
            if let Some(bad) = r.first_non_finite() {
                return Err(format!("PROPERTY: step {}: {bad} is not finite in a successful episode", r.step));
            }
        }
        Ok(RunSummary::new(planner.name(), &path.name, &s, &ep, p.parameters()))
    })?;
    match result {
        Ok(summary) => check_json(&serde_json::to_value(&summary).unwrap(), "", &what),
        Err(e) if e.starts_with("PROPERTY") => Err(format!("{what}: {e}")),
        Err(e) => {
            tally.failed_during_run += 1;
            check_message(&format!("`run` {e}")).map_err(|e| format!("{what}: {e}"))
        }
    }
}

#[test]
fn scenario_files_through_the_library() {
    let mut tally = Tally::default();
    let mut failures = Vec::new();
    for (k, case) in corpus(toml_case(), 96, 8001).iter().enumerate() {
        let planner = PlannerKind::ALL[k % PlannerKind::ALL.len()];
        if let Err(e) = library_scenario(case, planner, &mut tally) {
            failures.push(format!("[{planner}] {e}"));
        }
    }
    eprintln!("scenario files through the library: {tally:?}");
    assert_no_failures("scenario files through the library", &failures);
    assert!(tally.accepted > 0 && tally.rejected > 0, "the corpus exercises both outcomes: {tally:?}");
}

#[test]
fn scenario_files_through_the_binary() {
    let (mut ok, mut rejected, mut failures) = (0, 0, Vec::new());
    for (k, case) in corpus(toml_case(), 40, 8002).iter().enumerate() {
        let dir = case_dir("toml");
        std::fs::write(dir.join("s.toml"), &case.text).unwrap();
        let planner = PlannerKind::ALL[k % PlannerKind::ALL.len()].name();
        let args: Vec<String> =
            ["run", "--config", "s.toml", "--steps", "3", "--no-timing", "--planner", planner, "--out", "out"]
                .map(String::from)
                .to_vec();
        let what = format!("occtrack {} with s.toml =\n{}", args.join(" "), case.text);
        let result = occtrack(&dir, &args).and_then(|o| {
            if o.code == Some(0) {
                ok += 1
            } else {
                rejected += 1
            }
            check_binary(&o, Some(&dir.join("out")), &what)?;
            if o.code != Some(0) && dir.join("out").exists() {
                return Err(format!("{what}: a failed run left its output folder"));
            }
            Ok(())
        });
        match result {
            Ok(()) => {
                let _ = std::fs::remove_dir_all(&dir);
            }
            Err(e) => failures.push(e),
        }
    }
    eprintln!("scenario files through the binary: {ok} ran, {rejected} rejected");
    assert_no_failures("scenario files through the binary", &failures);
    assert!(ok > 0 && rejected > 0);
}

#[test]
fn flags_through_the_binary() {
    let (mut ok, mut rejected, mut failures) = (0, 0, Vec::new());
    for flags in corpus(flags_case(), 40, 8003) {
        let dir = case_dir("flags");
        let mut args: Vec<String> = vec!["run".into()];
        args.extend(flags);
        args.extend(["--out".into(), "out".into()]);
        if !args.iter().any(|a| a == "--steps") {
            args.extend(["--steps".into(), "3".into()]);
        }
        let result = occtrack(&dir, &args).and_then(|o| {
            if o.code == Some(0) {
                ok += 1
            } else {
                rejected += 1
            }
            check_binary(&o, Some(&dir.join("out")), &format!("occtrack {}", args.join(" ")))
        });
        match result {
            Ok(()) => {
                let _ = std::fs::remove_dir_all(&dir);
            }
            Err(e) => failures.push(e),
        }
    }
    eprintln!("flags through the binary: {ok} ran, {rejected} rejected");
    assert_no_failures("flags through the binary", &failures);
    assert!(ok > 0 && rejected > 0);
}

#[test]
fn scenes_through_the_library_and_the_binary() {
    let scenario = Scenario::default();
    let (mut ok, mut rejected, mut failures) = (0, 0, Vec::new());
    for (k, text) in corpus(scene_case(), 64, 8004).iter().enumerate() {
        let what = format!("scene {text}");
        let library = bounded(&what, || Scene::from_json_str(text)).and_then(|parsed| match parsed {
            Err(e) => {
                rejected += 1;
                check_message(&format!("scene file: {e}")).map_err(|e| format!("{what}: {e}"))
            }
            Ok(scene) => {
                ok += 1;
                let report = bounded(&what, || visibility_report(&scenario, &scene))?;
                check_json(&serde_json::to_value(&report).unwrap(), "", &what)
            }
        });
        if let Err(e) = library {
            failures.push(e);
        }
        // Every other case also through the binary.
        if k % 2 == 0 {
            let dir = case_dir("scene");
            std::fs::write(dir.join("s.json"), text).unwrap();
            let args = ["visibility", "--scene", "s.json"].map(String::from).to_vec();
            let binary = occtrack(&dir, &args).and_then(|o| {
                check_binary(&o, None, &what)?;
                if o.code == Some(0) {
                    let v: serde_json::Value =
                        serde_json::from_str(&o.stdout).map_err(|e| format!("{what}: stdout is not JSON: {e}"))?;
                    check_json(&v, "", &what)?;
                }
                Ok(())
            });
            match binary {
                Ok(()) => {
                    let _ = std::fs::remove_dir_all(&dir);
                }
                Err(e) => failures.push(format!("binary: {e}")),
            }
        }
    }
    eprintln!("scenes: {ok} accepted, {rejected} rejected");
    assert_no_failures("scenes", &failures);
    assert!(ok > 0 && rejected > 0);
}

#[test]
fn trajectory_files_through_the_library_and_the_binary() {
    let (mut ok, mut rejected, mut failures) = (0, 0, Vec::new());
    for (k, text) in corpus(csv_case(), 48, 8005).iter().enumerate() {
        let what = format!("trajectory CSV {text:?}");
        let library =
            bounded(&what, || CsvTrajectory::from_csv_str(text, Path::new("t.csv"))).and_then(|parsed| match parsed {
                Err(e) => {
                    rejected += 1;
                    check_message(&e.to_string()).map_err(|e| format!("{what}: {e}"))
                }
                Ok(table) => {
                    ok += 1;
                    for t in [-1.0, 0.0, 0.05, 1.5, 1e9] {
                        let p = table.position(t);
                        if !(p.x.is_finite() && p.y.is_finite()) {
                            return Err(format!("{what}: position at t = {t} is {p:?}"));
                        }
                    }
                    Ok(())
                }
            });
        if let Err(e) = library {
            failures.push(e);
        }
        if k % 2 == 0 {
            let dir = case_dir("csv");
            std::fs::write(dir.join("t.csv"), text).unwrap();
            let args = ["run", "--trajectory-csv", "t.csv", "--planner", "hold", "--steps", "3", "--out", "out"]
                .map(String::from)
                .to_vec();
            match occtrack(&dir, &args).and_then(|o| check_binary(&o, Some(&dir.join("out")), &what)) {
                Ok(()) => {
                    let _ = std::fs::remove_dir_all(&dir);
                }
                Err(e) => failures.push(format!("binary: {e}")),
            }
        }
    }
    eprintln!("trajectory files: {ok} accepted, {rejected} rejected");
    assert_no_failures("trajectory files", &failures);
    assert!(ok > 0 && rejected > 0);
}
