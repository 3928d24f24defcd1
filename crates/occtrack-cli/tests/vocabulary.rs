//! One vocabulary: every column of a run's `steps.csv` and `measurements.csv` and of a
//! decentralized run's `team_steps.csv`, and every top-level key of both runs' `summary.json`,
//! is in the tables of docs/MODEL.md §10.1–10.2 for that file, every name the tables give a file
//! is in it, and a name's suffix is the unit the table gives it.

use std::path::Path;
use std::process::Command;

/// One row of the table: the names' patterns, the unit, the files (S, T, M).
struct Entry {
    patterns: Vec<String>,
    unit: String,
    files: String,
}

fn table(heading: &str) -> Vec<Entry> {
    let model = std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("../../docs/MODEL.md")).unwrap();
    let start = model.find(heading).unwrap_or_else(|| panic!("MODEL.md has {heading}"));
    let section = &model[start..];
    let section = &section[..section[4..].find("\n#").map_or(section.len(), |e| e + 4)];
    let entries: Vec<Entry> = section
        .lines()
        .filter(|l| l.starts_with("| `"))
        .map(|l| {
            let cells: Vec<&str> = l.trim().trim_matches('|').split('|').map(str::trim).collect();
            assert_eq!(cells.len(), 4, "a row of 4 cells: {l}");
            Entry {
                patterns: cells[0].split(", ").map(|p| p.trim_matches('`').to_owned()).collect(),
                unit: cells[1].to_owned(),
                files: cells[3].to_owned(),
            }
        })
        .collect();
    assert!(entries.len() > 20, "the table has its rows ({})", entries.len());
    entries
}

/// Whether `name` is an instance of `pattern` (`{i}`: digits, `{a}`: x, y or z).
fn matches(pattern: &str, name: &str) -> bool {
    let (mut p, mut n) = (pattern, name);
    loop {
        if p.is_empty() {
            return n.is_empty();
        }
        if let Some(rest) = p.strip_prefix("{i}") {
            let digits = n.chars().take_while(char::is_ascii_digit).count();
            if digits == 0 {
                return false;
            }
            (p, n) = (rest, &n[digits..]);
        } else if let Some(rest) = p.strip_prefix("{a}") {
            if !n.starts_with(['x', 'y', 'z']) {
                return false;
            }
            (p, n) = (rest, &n[1..]);
        } else {
            let c = p.chars().next().unwrap();
            if !n.starts_with(c) {
                return false;
            }
            (p, n) = (&p[c.len_utf8()..], &n[c.len_utf8()..]);
        }
    }
}

/// The suffix a unit's names end with (`None`: no unit, so no unit suffix).
fn suffix(unit: &str) -> Option<&'static str> {
    match unit {
        "m" => Some("_m"),
        "m²" => Some("_m2"),
        "s" => Some("_s"),
        "m/s" => Some("_mps"),
        "ms" => Some("_ms"),
        "bytes" => Some("_bytes"),
        "" | "flag" | "count" | "word" | "mixed" => None,
        other => panic!("a unit the table's legend does not give: {other}"),
    }
}

fn header(path: &Path) -> Vec<String> {
    let text = std::fs::read_to_string(path).unwrap();
    text.lines().next().unwrap().split(',').map(str::to_owned).collect()
}

/// Every name of `table` ends in the suffix of its unit, and a name without a unit in none.
fn check_units(table: &[Entry]) {
    for e in table {
        for p in &e.patterns {
            match suffix(&e.unit) {
                Some(s) => assert!(p.ends_with(s), "{p}: its unit {} needs the suffix {s}", e.unit),
                None => {
                    for s in ["_m", "_m2", "_s", "_mps", "_ms", "_bytes"] {
                        assert!(!p.ends_with(s), "{p} has the suffix {s} but no unit in the table");
                    }
                }
            }
        }
    }
}

/// `names` (of a file with `letter` in the table) against `table`, both ways.
fn check_names(table: &[Entry], file: &str, letter: char, names: &[String]) {
    let for_file: Vec<&Entry> = table.iter().filter(|e| e.files.contains(letter)).collect();
    for c in names {
        assert!(
            for_file.iter().any(|e| e.patterns.iter().any(|p| matches(p, c))),
            "{file}: {c} is not in MODEL.md's table for this file"
        );
    }
    for e in &for_file {
        for p in &e.patterns {
            assert!(names.iter().any(|c| matches(p, c)), "{file}: MODEL.md's table lists {p}, the file has none");
        }
    }
}

#[test]
fn every_column_and_key_of_a_runs_files_is_in_the_tables_with_its_unit() {
    let columns = table("### 10.1 The columns of a run's files");
    let keys = table("### 10.2 The keys of a run's `summary.json`");
    check_units(&columns);
    check_units(&keys);
    let dir = std::env::temp_dir().join(format!("occtrack-vocabulary-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let run = |args: &[&str], out: &str| {
        let o =
            Command::new(env!("CARGO_BIN_EXE_occtrack")).args(args).arg("--out").arg(dir.join(out)).output().unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    };
    run(&["run", "--steps", "5", "--no-timing"], "run");
    run(&["run", "--decentralized", "--steps", "5", "--no-timing"], "team");
    for (file, letter) in [("run/steps.csv", 'S'), ("run/measurements.csv", 'M'), ("team/team_steps.csv", 'T')] {
        check_names(&columns, file, letter, &header(&dir.join(file)));
    }
    for (file, letter) in [("run/summary.json", 'R'), ("team/summary.json", 'D')] {
        let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.join(file)).unwrap()).unwrap();
        let names: Vec<String> = v.as_object().unwrap().keys().cloned().collect();
        check_names(&keys, file, letter, &names);
    }
    let _ = std::fs::remove_dir_all(&dir);
    // The matcher itself.
    assert!(matches("q{i}_true_{a}_m", "q12_true_z_m") && !matches("q{i}_true_{a}_m", "q_true_z_m"));
    assert!(!matches("z_{a}_m", "z_frame") && matches("z_frame", "z_frame"));
}
