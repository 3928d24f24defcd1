//! `occtrack sweep` (docs/MODEL.md §16): the tables, resuming after an interruption, shards and
//! their merge, and clear errors.

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

fn occtrack(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_occtrack")).args(args).output().expect("run occtrack")
}

fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("occtrack-sweep-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn ok(out: &Output) {
    assert!(out.status.success(), "stderr: {}", String::from_utf8_lossy(&out.stderr));
}

fn read(dir: &Path, f: &str) -> String {
    std::fs::read_to_string(dir.join(f)).unwrap_or_else(|e| panic!("{}: {e}", dir.join(f).display()))
}

/// A small sweep: 2 fields of view × 2 team sizes × 2 planners = 8 cells, 3 seeds.
const GRID: [&str; 11] = [
    "sweep",
    "--set",
    "sensor.fov_x_deg=30,50",
    "--set",
    "team.count=2,3",
    "--planners",
    "hausman2016,robust",
    "--runs",
    "3",
    "--no-timing",
    "--steps",
];

fn sweep(dir: &Path, steps: &str, extra: &[&str]) -> Output {
    let mut a: Vec<&str> = GRID.to_vec();
    a.push(steps);
    a.extend(["--out", dir.to_str().unwrap()]);
    a.extend(extra);
    occtrack(&a)
}

#[test]
fn a_sweep_writes_one_row_per_run_and_cell_means_of_them() {
    let dir = temp_dir("tables");
    ok(&sweep(&dir, "30", &[]));
    let rows: Vec<Vec<String>> =
        read(&dir, "sweep.csv").lines().skip(1).map(|l| l.split(',').map(str::to_owned).collect()).collect();
    assert_eq!(rows.len(), 8 * 3);
    // The swept values are the scenario's: the first axis slowest, the planner fastest.
    assert_eq!(&rows[0][..5], ["0", "30", "2", "hausman2016", "0"]);
    assert_eq!(&rows[23][..5], ["7", "50", "3", "robust", "2"]);
    // A narrower camera is a different run (not a relabelled copy).
    assert_ne!(rows[0][5], rows[12][5], "fov 30 and 50 gave the same error");
    // cells.csv: the mean of each cell's rows, recomputed here from sweep.csv.
    let cells = read(&dir, "cells.csv");
    let header: Vec<&str> = cells.lines().next().unwrap().split(',').collect();
    let col = header.iter().position(|h| *h == "mean_error_m_mean").unwrap();
    // docs/MODEL.md §10.3: an aggregate is a run metric's name (a column of sweep.csv) with
    // `_mean` or `_ci95`; every metric has both.
    let runs_header = read(&dir, "sweep.csv").lines().next().unwrap().to_owned();
    let run_columns: Vec<&str> = runs_header.split(',').collect();
    let mut aggregates = 0;
    for h in &header {
        if let Some(base) = h.strip_suffix("_mean").or_else(|| h.strip_suffix("_ci95")) {
            assert!(run_columns.contains(&base), "cells.csv: {h} aggregates {base}, not a column of sweep.csv");
            aggregates += 1;
        }
    }
    let metrics = run_columns.iter().skip_while(|c| **c != "seed").skip(1).count();
    assert!(metrics >= 10 && aggregates == 2 * metrics, "{aggregates} aggregates of {metrics} metrics: {header:?}");
    for (c, line) in cells.lines().skip(1).enumerate() {
        let f: Vec<&str> = line.split(',').collect();
        let values: Vec<f64> = rows.iter().filter(|r| r[0] == c.to_string()).map(|r| r[5].parse().unwrap()).collect();
        assert_eq!(values.len(), 3);
        let mean = values.iter().sum::<f64>() / 3.0;
        let got: f64 = f[col].parse().unwrap();
        assert!((got - mean).abs() <= 1e-12 * mean, "cell {c}: {got} vs {mean}");
        assert_eq!(f[4], "3", "runs of cell {c}");
    }
}

#[test]
fn an_interrupted_sweep_resumes_without_losing_or_repeating_a_run() {
    let fresh = temp_dir("fresh");
    ok(&sweep(&fresh, "120", &["--jobs", "1"]));
    // Interrupt a sweep with SIGINT once a few runs are in its journal, then start it again.
    let dir = temp_dir("interrupted");
    let mut a: Vec<String> = GRID.iter().map(|s| s.to_string()).collect();
    a.extend(["120", "--jobs", "1", "--out", dir.to_str().unwrap()].map(String::from));
    let child = Command::new(env!("CARGO_BIN_EXE_occtrack"))
        .args(&a)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let start = Instant::now();
    loop {
        let lines = std::fs::read_to_string(dir.join("runs.csv")).map_or(0, |t| t.lines().count());
        if lines >= 4 || start.elapsed() > Duration::from_secs(60) {
            break;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    // The shell's own `kill` (a builtin of sh), so no procps package is needed.
    let sigint = Command::new("sh").args(["-c", &format!("kill -INT {}", child.id())]).status().unwrap();
    assert!(sigint.success());
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    let journal = read(&dir, "runs.csv");
    let before = journal.lines().count() - 1;
    assert!(
        !out.status.success() && stderr.contains("resumes"),
        "the sweep finished before the interruption ({before} runs): {stderr}"
    );
    assert!((3..24).contains(&before), "{before} runs before the interruption");
    // Cut the last line in half too (as a crash during a write would).
    let cut = &journal[..journal.len() - 7];
    std::fs::write(dir.join("runs.csv"), cut).unwrap();
    let again = sweep(&dir, "120", &["--jobs", "1"]);
    ok(&again);
    assert!(String::from_utf8_lossy(&again.stderr).contains("resumed"));
    // Every run exactly once, and the same bytes as the uninterrupted sweep.
    let mut runs: Vec<usize> =
        read(&dir, "runs.csv").lines().skip(1).map(|l| l.split(',').next().unwrap().parse().unwrap()).collect();
    runs.sort();
    assert_eq!(runs, (0..24).collect::<Vec<_>>());
    assert_eq!(read(&dir, "sweep.csv"), read(&fresh, "sweep.csv"));
    assert_eq!(read(&dir, "cells.csv"), read(&fresh, "cells.csv"));
}

#[test]
fn shards_merged_equal_the_whole_sweep() {
    let whole = temp_dir("whole");
    ok(&sweep(&whole, "30", &[]));
    let (a, b, m) = (temp_dir("shard1"), temp_dir("shard2"), temp_dir("merged"));
    ok(&sweep(&a, "30", &["--shard", "1/2"]));
    ok(&sweep(&b, "30", &["--shard", "2/2"]));
    assert_eq!(read(&a, "sweep.csv").lines().count(), 1 + 12);
    let merge = format!("{},{}", a.display(), b.display());
    ok(&occtrack(&["sweep", "--merge", &merge, "--out", m.to_str().unwrap()]));
    assert_eq!(read(&m, "sweep.csv"), read(&whole, "sweep.csv"));
    assert_eq!(read(&m, "cells.csv"), read(&whole, "cells.csv"));
}

#[test]
fn bad_sweeps_fail_with_the_setting_named() {
    let dir = temp_dir("bad");
    let d = dir.to_str().unwrap();
    for (args, needle) in [
        (vec!["--set", "sensor.fov_typo=30"], "sensor.fov_typo"),
        (vec!["--set", "team.count=two"], "integer"),
        (vec!["--set", "sensor.fov_x_deg=-5"], "sensor.fov_x_deg"),
        (vec!["--set", "sensor.fov_x_deg"], "KEY=V1"),
        (vec!["--set", "quadrotor.body=1"], "scalar"),
        (vec!["--shard", "3/2"], "--shard"),
        (vec!["--planners", "nope"], "nope"),
    ] {
        let mut a = vec!["sweep", "--runs", "1", "--steps", "5", "--out", d];
        a.extend(args);
        let out = occtrack(&a);
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success() && err.contains(needle) && !err.contains("panicked"), "{needle}: {err}");
    }
    // A folder holding anything but a sweep is not written into.
    let other = temp_dir("other");
    std::fs::create_dir_all(&other).unwrap();
    std::fs::write(other.join("notes.txt"), "mine").unwrap();
    let out = occtrack(&["sweep", "--runs", "1", "--steps", "5", "--out", other.to_str().unwrap()]);
    assert!(!out.status.success() && String::from_utf8_lossy(&out.stderr).contains("no sweep"));
    assert_eq!(std::fs::read_dir(&other).unwrap().count(), 1);
    // Another sweep into the folder of a first one is refused.
    ok(&occtrack(&["sweep", "--runs", "1", "--steps", "5", "--out", d]));
    let out = occtrack(&["sweep", "--runs", "2", "--steps", "5", "--out", d]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("different sweep") && err.contains("--force"), "{err}");
    // With --force it replaces the first: the tables are the second sweep's (2 seeds).
    ok(&occtrack(&["sweep", "--runs", "2", "--steps", "5", "--out", d, "--force"]));
    let rows = std::fs::read_to_string(Path::new(d).join("sweep.csv")).unwrap().lines().count();
    assert_eq!(rows, 1 + 2, "a header and the second sweep's 2 runs");
    // --force never removes a folder that holds no sweep.
    let out = occtrack(&["sweep", "--runs", "1", "--steps", "5", "--force", "--out", other.to_str().unwrap()]);
    assert!(!out.status.success() && other.join("notes.txt").is_file());
}

#[test]
fn a_sweep_records_the_sample_counts_of_its_sampling_cells() {
    let dir = temp_dir("calibration");
    let args = [
        "sweep",
        "--set",
        "team.count=1,2",
        "--planners",
        "hausman2016,random",
        "--runs",
        "1",
        "--steps",
        "15",
        "--no-timing",
        "--out",
        dir.to_str().unwrap(),
    ];
    ok(&occtrack(&args));
    let cal: serde_json::Value = serde_json::from_str(&read(&dir, "calibration.json")).unwrap();
    let entries = cal.as_array().unwrap();
    // One entry per random cell (cells 1 and 3), none for ours.
    assert_eq!(entries.iter().map(|e| e["cell"].as_u64().unwrap()).collect::<Vec<_>>(), [1, 3]);
    for e in entries {
        let c = &e["calibration"];
        assert_eq!(
            (e["planner"].as_str(), c["mode"].as_str(), c["reference"].as_str()),
            (Some("random"), Some("work"), Some("hausman2016"))
        );
        // Counted work: N = round(evaluations per step × 1.8), recomputed from the record
        // (calibration.rs, GRADIENT_EVALUATION_COST).
        let evals = c["optimizer_evaluations_per_step"].as_f64().unwrap();
        assert_eq!(c["random_samples"].as_f64().unwrap(), (evals * 1.8).round().max(1.0), "{e}");
        assert_eq!(e["samples"], c["random_samples"], "{e}");
    }
    // A count the scenario sets is the one the cell ran with, and the one recorded.
    let fixed = temp_dir("calibration-fixed");
    let cfg = fixed.with_extension("toml");
    std::fs::write(&cfg, "[baselines]\nrandom_samples = 7\n").unwrap();
    let mut a: Vec<&str> = args[..args.len() - 1].to_vec();
    a.extend([fixed.to_str().unwrap(), "--config", cfg.to_str().unwrap()]);
    ok(&occtrack(&a));
    let cal: serde_json::Value = serde_json::from_str(&read(&fixed, "calibration.json")).unwrap();
    for e in cal.as_array().unwrap() {
        assert_eq!(e["samples"], 7, "{e}");
    }
    // Merged onto one of its own shards, the record survives.
    ok(&occtrack(&["sweep", "--merge", dir.to_str().unwrap(), "--out", dir.to_str().unwrap()]));
    assert_eq!(
        serde_json::from_str::<serde_json::Value>(&read(&dir, "calibration.json")).unwrap(),
        serde_json::Value::Array(entries.clone())
    );
    assert_eq!(entries[0]["calibration"]["quadrotors"], 1);
    assert_eq!(entries[1]["calibration"]["quadrotors"], 2);
}
