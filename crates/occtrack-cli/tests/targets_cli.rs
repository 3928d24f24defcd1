//! `occtrack targets`: a small several-target study completes, writes its files with the counts
//! its grid implies, is reproducible from its seeds, and refuses bad options with a message.

use std::path::PathBuf;
use std::process::{Command, Output};

fn occtrack(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_occtrack")).args(args).output().expect("run occtrack")
}

fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("occtrack-targets-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// The rows of a CSV as maps from column name to value.
fn rows(path: &std::path::Path) -> Vec<std::collections::BTreeMap<String, String>> {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    lines.map(|l| header.iter().zip(l.split(',')).map(|(h, v)| ((*h).to_owned(), v.to_owned())).collect()).collect()
}

const SMALL: [&str; 14] = [
    "targets",
    "--runs",
    "2",
    "--steps",
    "30",
    "--targets",
    "1,2",
    "--sizes",
    "3",
    "--sensing",
    "labelled,clutter1,pixel-clutter1",
    "--planners",
    "robust,lattice",
    "--no-timing",
];

#[test]
fn a_small_targets_study_writes_its_tables_and_figure_reproducibly() {
    let dir = temp_dir("small");
    let out = occtrack(&[&SMALL[..], &["--out", dir.to_str().unwrap()]].concat());
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    for f in ["targets.md", "targets.csv", "targets.png", "targets.svg", "runs.csv", "calibration.json"] {
        assert!(dir.join(f).is_file(), "{f} missing");
    }
    // 2 target counts × 1 team × 3 sensings × 2 planners = 12 cells of 2 seeds.
    let cells = rows(&dir.join("targets.csv"));
    assert_eq!(cells.len(), 12);
    for c in &cells {
        let m: usize = c["targets"].parse().unwrap();
        assert_eq!(c["runs"], "2");
        assert_eq!(c["target_runs"].parse::<usize>().unwrap(), 2 * m, "{c:?}");
        let g: f64 = c["gospa_m_mean"].parse().unwrap();
        // GOSPA is cut at c = simulation.lost_error = 0.5 m per target: at most c · √m.
        assert!(g > 0.0 && g <= 0.5 * (m as f64).sqrt() + 1e-12, "{c:?}");
        assert_eq!(c["collisions"], "0", "{c:?}");
        // Resets only where the detections are unlabelled.
        if c["sensing"] == "labelled" {
            assert_eq!(c["track_resets"], "0");
        }
    }
    // runs.csv: one row per seed with the study's columns; its GOSPA per run averages to the
    // cell's (the table is computed from the runs, not separately).
    let runs = rows(&dir.join("runs.csv"));
    assert_eq!(runs.len(), 24);
    for c in &cells {
        let mine: Vec<f64> = runs
            .iter()
            .filter(|r| r["planner"] == c["planner"] && r["targets"] == c["targets"] && r["sensing"] == c["sensing"])
            .map(|r| r["gospa_m"].parse().unwrap())
            .collect();
        assert_eq!(mine.len(), 2);
        let mean = mine.iter().sum::<f64>() / 2.0;
        let cell: f64 = c["gospa_m_mean"].parse().unwrap();
        // Both are written with seven significant digits.
        assert!((mean - cell).abs() <= 1e-6 * cell, "{mean} vs {cell}");
    }
    let md = std::fs::read_to_string(dir.join("targets.md")).unwrap();
    assert!(md.contains("## labelled") && md.contains("## clutter1") && md.contains("paper's margins"), "{md}");
    assert!(md.contains("## pixel-clutter1"), "{md}");
    // The same seeds give the same bytes.
    let again = temp_dir("again");
    let out = occtrack(&[&SMALL[..], &["--out", again.to_str().unwrap()]].concat());
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    for f in ["targets.md", "targets.csv", "runs.csv"] {
        assert_eq!(std::fs::read(dir.join(f)).unwrap(), std::fs::read(again.join(f)).unwrap(), "{f} differs");
    }
}

#[test]
fn bad_targets_options_are_clear_errors() {
    let d = temp_dir("bad");
    let out = d.join("out");
    let config = d.join("two.toml");
    std::fs::create_dir_all(&d).unwrap();
    std::fs::write(&config, "[[targets]]\n[[targets]]\n").unwrap();
    let pixel = d.join("pixel.toml");
    std::fs::write(&pixel, "[sensor]\nmodel = \"pixel\"\n").unwrap();
    let o = out.to_str().unwrap();
    for (args, needle) in [
        (vec!["targets", "--targets", "0", "--out", o], "--targets"),
        (vec!["targets", "--sizes", "3,0", "--out", o], "--sizes"),
        (vec!["targets", "--sensing", "clutter", "--out", o], "clutterK"),
        (vec!["targets", "--planners", "clairvoyant", "--out", o], "clairvoyant"),
        (vec!["targets", "--config", config.to_str().unwrap(), "--out", o], "[[targets]]"),
        (vec!["targets", "--config", pixel.to_str().unwrap(), "--out", o], "--sensing pixel"),
        (vec!["targets", "--sensing", "pixel-labelled", "--out", o], "pixel-depth"),
    ] {
        let r = occtrack(&args);
        let stderr = String::from_utf8_lossy(&r.stderr);
        assert!(!r.status.success() && !stderr.contains("panicked") && stderr.contains(needle), "{args:?}: {stderr}");
    }
}
