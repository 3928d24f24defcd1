//! One vocabulary: every column of a run's `steps.csv` and `measurements.csv` and of a
//! decentralized run's `team_steps.csv`, every top-level key of both runs' `summary.json`, and
//! every key of the JSON of `plan` and `visibility`, is in the tables of docs/MODEL.md
//! §10.1, 10.2 and 10.4 for that file, every name the tables give a file is in it, and a name's
//! suffix is the unit the table gives it.

use std::path::Path;
use std::process::Command;

/// One row of the table: the names' patterns, the unit, the files (S, T, M).
struct Entry {
    patterns: Vec<String>,
    unit: String,
    files: String,
}

fn table(heading: &str, rows: usize) -> Vec<Entry> {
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
    assert!(entries.len() >= rows, "the table has its rows ({} of at least {rows})", entries.len());
    entries
}

/// Whether `name` is an instance of `pattern` (`{i}`, `{j}`: digits, `{a}`: x, y or z).
fn matches(pattern: &str, name: &str) -> bool {
    let (mut p, mut n) = (pattern, name);
    loop {
        if p.is_empty() {
            return n.is_empty();
        }
        if let Some(rest) = p.strip_prefix("{i}").or_else(|| p.strip_prefix("{j}")) {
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
        "px" => Some("_px"),
        "px²" => Some("_px2"),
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
                    for s in ["_m", "_m2", "_s", "_mps", "_ms", "_bytes", "_px", "_px2"] {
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
    let columns = table("### 10.1 The columns of a run's files", 20);
    let keys = table("### 10.2 The keys of a run's `summary.json`", 20);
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
    // The two-target run has unlabelled detections with clutter (their columns and keys).
    let unlabelled = ["--set", "sensor.labelled=false", "--set", "sensor.clutter_rate=1"];
    run(&[&["run", "--targets", "2", "--steps", "5", "--no-timing"][..], &unlabelled[..]].concat(), "targets");
    run(&["run", "--decentralized", "--steps", "5", "--no-timing"], "team");
    // Pixel cameras, bearing only and with depth (their measurement columns).
    run(&["run", "--steps", "5", "--no-timing", "--set", "sensor.model=pixel"], "pixel");
    run(&["run", "--steps", "5", "--no-timing", "--set", "sensor.model=pixel-depth"], "pixel-depth");
    // Robots that lag (their flown velocities, MODEL.md §2.1).
    let lag = ["--set", "quadrotor.dynamics=first-order", "--set", "quadrotor.latency_steps=1"];
    run(&[&["run", "--steps", "5", "--no-timing"][..], &lag[..]].concat(), "lagging");
    // On-board cameras on their own clock (their capture and arrival times, MODEL.md §3.2).
    let clocked = ["--set", "sensor.rate_hz=30", "--set", "sensor.latency_s=0.05"];
    run(&[&["run", "--steps", "5", "--no-timing"][..], &clocked[..]].concat(), "clocked");
    // Replays (§18.1): of a one-target bag with a planner beside, and of a two-target bag.
    let bag = |name: &str| dir.join(name).to_string_lossy().into_owned();
    run(&["run", "--steps", "5", "--no-timing", "--bag", &bag("bag1")], "bagged1");
    run(&["run", "--steps", "5", "--targets", "2", "--no-timing", "--bag", &bag("bag2")], "bagged2");
    run(&["replay", "--bag", &bag("bag1"), "--planner", "robust"], "replay1");
    run(&["replay", "--bag", &bag("bag2"), "--targets", "2"], "replay2");
    // A run's files: the names of a one-target run, a two-target unlabelled run, the pixel runs
    // and the lagging one together (some names are only in one of them), each name in the table.
    let both = |file: &str, read: &dyn Fn(&Path) -> Vec<String>| -> Vec<String> {
        let mut names = read(&dir.join("run").join(file));
        for other in ["targets", "pixel", "pixel-depth", "lagging", "clocked"] {
            for c in read(&dir.join(other).join(file)) {
                if !names.contains(&c) {
                    names.push(c);
                }
            }
        }
        names
    };
    let json_keys = |path: &Path| -> Vec<String> {
        let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
        v.as_object().unwrap().keys().cloned().collect()
    };
    for (file, letter) in [("steps.csv", 'S'), ("measurements.csv", 'M')] {
        check_names(&columns, &format!("run/{file}"), letter, &both(file, &|p| header(p)));
    }
    check_names(&columns, "team/team_steps.csv", 'T', &header(&dir.join("team/team_steps.csv")));
    check_names(&keys, "run/summary.json", 'R', &both("summary.json", &json_keys));
    check_names(&keys, "team/summary.json", 'D', &json_keys(&dir.join("team/summary.json")));
    let replays = |file: &str, read: &dyn Fn(&Path) -> Vec<String>| -> Vec<String> {
        let mut names = read(&dir.join("replay1").join(file));
        names.extend(
            read(&dir.join("replay2").join(file)).into_iter().filter(|c| !names.contains(c)).collect::<Vec<_>>(),
        );
        names
    };
    check_names(&columns, "replay/steps.csv", 'P', &replays("steps.csv", &|p| header(p)));
    check_names(&keys, "replay/summary.json", 'Y', &replays("summary.json", &json_keys));
    let _ = std::fs::remove_dir_all(&dir);
    // The matcher itself.
    assert!(matches("q{i}_true_{a}_m", "q12_true_z_m") && !matches("q{i}_true_{a}_m", "q_true_z_m"));
    assert!(!matches("z_{a}_m", "z_frame") && matches("z_frame", "z_frame"));
}

/// The keys of a JSON object.
fn keys(v: &serde_json::Value) -> Vec<String> {
    v.as_object().unwrap_or_else(|| panic!("an object: {v}")).keys().cloned().collect()
}

#[test]
fn every_key_of_plan_and_visibility_is_in_the_table_with_its_unit() {
    let table = table("### 10.4 The keys of `plan` and `visibility`", 15);
    check_units(&table);
    let dir = std::env::temp_dir().join(format!("occtrack-vocabulary-json-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let occtrack = |args: &[&str]| -> serde_json::Value {
        let o = Command::new(env!("CARGO_BIN_EXE_occtrack")).args(args).output().unwrap();
        assert!(o.status.success(), "{args:?}: {}", String::from_utf8_lossy(&o.stderr));
        serde_json::from_slice(&o.stdout).unwrap()
    };
    let run = dir.join("run");
    let o = Command::new(env!("CARGO_BIN_EXE_occtrack"))
        .args(["run", "--steps", "3", "--no-timing", "--out"])
        .arg(&run)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // A request with every key: the run's initial belief, a warm start and the controls to
    // evaluate (3 quadrotors, the default horizon of 2 blocks).
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("summary.json")).unwrap()).unwrap();
    let block = serde_json::json!([[0.1, 0.0, 0.0], [0.0, 0.1, 0.0], [0.0, 0.0, -0.1]]);
    let blocks = serde_json::json!([block, block]);
    let request = serde_json::json!({
        "belief": summary["initial_belief"],
        "warm_start_mps": blocks,
        "controls_mps": blocks,
        "step": 0,
    });
    let write = |name: &str, v: &serde_json::Value| {
        let path = dir.join(name);
        std::fs::write(&path, v.to_string()).unwrap();
        path.to_str().unwrap().to_owned()
    };
    let full = write("full.json", &request);
    let mut plan_request = request.clone();
    plan_request.as_object_mut().unwrap().remove("controls_mps");
    let plan_path = write("plan.json", &plan_request);
    check_names(&table, "the request", 'Q', &keys(&request));
    let plan = occtrack(&["plan", "--request", &plan_path]);
    check_names(&table, "plan's response", 'P', &keys(&plan));
    let evaluate = occtrack(&["plan", "--request", &full, "--evaluate"]);
    check_names(&table, "plan --evaluate's response", 'E', &keys(&evaluate));
    // The names before the table's are still read, with the same meaning.
    let mut old = plan_request.clone();
    let map = old.as_object_mut().unwrap();
    let warm = map.remove("warm_start_mps").unwrap();
    map.insert("warm_start".into(), warm);
    // (No time limit by default, so the plan is the same; only its wall time differs.)
    let mut old_plan = occtrack(&["plan", "--request", &write("old.json", &old)]);
    let mut new_plan = plan.clone();
    for v in [&mut old_plan, &mut new_plan] {
        v.as_object_mut().unwrap().remove("plan_time_ms");
    }
    assert_eq!(old_plan, new_plan, "warm_start reads as warm_start_mps");
    let mut old_eval = request.clone();
    let map = old_eval.as_object_mut().unwrap();
    map.remove("warm_start_mps");
    let controls = map.remove("controls_mps").unwrap();
    map.insert("controls".into(), controls);
    assert_eq!(occtrack(&["plan", "--request", &write("old_eval.json", &old_eval), "--evaluate"]), evaluate);
    // Guard: the evaluated controls are not the plan's, so the two costs differ.
    assert_ne!(evaluate["cost"], plan["cost"]);
    let scene = write("scene.json", &serde_json::json!({"quadrotors": [[0, 0, 2], [1, 0, 1]], "target": [0, 0]}));
    let visibility = occtrack(&["visibility", "--scene", &scene]);
    check_names(&table, "visibility's report", 'W', &keys(&visibility));
    let pairs = visibility["pairs"].as_array().unwrap();
    assert!(pairs.len() >= 4, "one camera and two quadrotors make several pairs: {pairs:?}");
    for pair in pairs {
        check_names(&table, "an entry of visibility's pairs", 'V', &keys(pair));
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_communication_studys_columns_are_the_runs_metrics_of_both_sides() {
    // docs/MODEL.md §15.5: the cell and seed, then §10.2's metrics of the centralized run
    // (`central_`, a run's keys R) and of the decentralized one (`team_`, keys D), and three
    // columns of the study's own, named in §15.5.
    let keys = table("### 10.2 The keys of a run's `summary.json`", 20);
    let model = std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("../../docs/MODEL.md")).unwrap();
    let dir = std::env::temp_dir().join(format!("occtrack-vocabulary-comm-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let o = Command::new(env!("CARGO_BIN_EXE_occtrack"))
        .args(["comm", "--sizes", "3", "--drops", "0.3", "--delays", "1", "--runs", "1", "--steps", "5", "--no-timing"])
        .arg("--out")
        .arg(&dir)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let columns = header(&dir.join("communication.csv"));
    let is_key = |name: &str, letter: char| {
        keys.iter().any(|e| e.files.contains(letter) && e.patterns.iter().any(|p| matches(p, name)))
    };
    let (mut central, mut team) = (0, 0);
    for c in &columns {
        if ["quadrotors", "drop", "delay_steps", "seed"].contains(&c.as_str()) {
            continue;
        }
        if [
            "central_clearance_step_m",
            "team_clearance_step_m",
            "central_control_step_mps",
            "team_control_step_mps",
            "team_plan_time_p50_ms",
        ]
        .contains(&c.as_str())
        {
            assert!(model.contains(&format!("`{c}`")), "{c}: the study's own column is named in MODEL.md §15.5");
        } else if let Some(k) = c.strip_prefix("central_") {
            assert!(is_key(k, 'R'), "{c}: {k} is not a run's summary key (MODEL.md §10.2)");
            central += 1;
        } else if let Some(k) = c.strip_prefix("team_") {
            assert!(is_key(k, 'D'), "{c}: {k} is not a decentralized run's summary key (MODEL.md §10.2)");
            team += 1;
        } else {
            assert!(is_key(c, 'D'), "{c}: neither the cell, a prefixed metric nor a decentralized run's key");
        }
    }
    // Not vacuous: both sides report their metrics.
    assert!(central >= 5 && team >= 6, "{central} centralized and {team} decentralized metrics: {columns:?}");
    let _ = std::fs::remove_dir_all(&dir);
}
