//! `occtrack run`: the files it writes, reproducibility, and clear errors.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn occtrack(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_occtrack")).args(args).output().expect("run occtrack")
}

fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("occtrack-run-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn ok(out: &Output) {
    assert!(out.status.success(), "stderr: {}", String::from_utf8_lossy(&out.stderr));
}

fn assert_clean_failure(out: &Output, needle: &str) {
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "expected failure");
    assert!(!stderr.contains("panicked"), "panic: {stderr}");
    assert!(stderr.contains(needle), "stderr does not mention '{needle}': {stderr}");
}

#[test]
fn writes_steps_summary_and_figure() {
    let dir = temp_dir("files");
    let out = occtrack(&[
        "run",
        "--steps",
        "30",
        "--quadrotors",
        "2",
        "--horizon",
        "3",
        "--seed",
        "4",
        "--out",
        dir.to_str().unwrap(),
    ]);
    ok(&out);
    let csv = std::fs::read_to_string(dir.join("steps.csv")).unwrap();
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(lines.len(), 31, "header + one row per step");
    let header: Vec<&str> = lines[0].split(',').collect();
    for col in [
        "time_s",
        "target_x_m",
        "target_y_m",
        "estimate_x_m",
        "estimate_y_m",
        "error_m",
        "target_trace",
        "target_nees",
        "measurements",
        "target_measurements",
        "target_lost",
        "plan_time_ms",
        "plan_status",
        "min_separation_m",
        "min_clearance_m",
        "collisions",
        "outside_workspace",
        "safety",
        "safety_correction_mps",
    ] {
        assert!(header.contains(&col), "missing column {col}");
    }
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    for key in [
        "planner",
        "trajectory",
        "quadrotors",
        "horizon",
        "steps",
        "seed",
        "mean_error_m",
        "max_error_m",
        "rmse_m",
        "mean_target_trace",
        "mean_target_nees",
        "collisions",
        "min_separation_m",
        "min_clearance_m",
        "lost_target",
        "lost_time_s",
        "longest_lost_s",
        "error_p99_m",
        "workspace_violations",
        "altitude_range_m",
        "safety_interventions",
        "safety_status_counts",
        "plan_status_counts",
        "plan_time_ms",
        "settings",
    ] {
        assert!(v.get(key).is_some(), "summary.json lacks {key}");
    }
    for key in ["mean", "p50", "p95", "max"] {
        assert!(v["plan_time_ms"][key].is_number());
    }
    assert_eq!(v["planner"], "robust");
    assert_eq!(v["quadrotors"], 2);
    // The initial belief of the 2-quadrotor state (dimension 10), and the measurement log: one
    // row per measurement the filter fused, as many as steps.csv counts.
    assert_eq!(v["initial_belief"]["mean"].as_array().unwrap().len(), 10);
    let cov = v["initial_belief"]["covariance"].as_array().unwrap();
    assert!(cov.len() == 10 && cov.iter().all(|r| r.as_array().unwrap().len() == 10));
    let log = std::fs::read_to_string(dir.join("measurements.csv")).unwrap();
    let mut log_lines = log.lines();
    assert_eq!(
        log_lines.next().unwrap(),
        "step,observer,observed,z_x_m,z_y_m,z_z_m,z_frame,noise_variance_m2,filter_variance_m2,predicted_availability"
    );
    let counted: usize = {
        let col = header.iter().position(|c| *c == "measurements").unwrap();
        lines[1..].iter().map(|l| l.split(',').nth(col).unwrap().parse::<usize>().unwrap()).sum()
    };
    let rows: Vec<Vec<&str>> = log_lines.map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.len(), counted);
    assert!(counted > 30, "{counted}");
    for r in &rows {
        let num = |i: usize| r[i].parse::<f64>().unwrap();
        assert!(r[1].starts_with("camera:") || r[1].starts_with("quadrotor:"), "{r:?}");
        assert!(r[2] == "target" || r[2].starts_with("quadrotor:"), "{r:?}");
        // A fixed camera's z is in the world frame, a quadrotor's relative to itself.
        assert_eq!(r[6], if r[1].starts_with("camera:") { "world" } else { "relative" }, "{r:?}");
        assert!(num(7) > 0.0 && num(8) > 0.0, "variances: {r:?}");
        assert!((0.0..=1.0).contains(&num(9)), "availability: {r:?}");
    }
    assert_eq!(v["horizon"], 3);
    assert_eq!(v["steps"], 30);
    assert_eq!(v["seed"], 4);
    // The settings are every value used, with the command-line overrides applied.
    assert_eq!(v["settings"]["team"]["count"], 2);
    assert_eq!(v["settings"]["planner"]["horizon"], 3);
    assert_eq!(v["settings"]["sensor"]["far"], 3.0);
    let png = std::fs::read(dir.join("run.png")).unwrap();
    assert_eq!(&png[1..4], b"PNG");
}

#[test]
fn same_seed_gives_the_same_steps_csv_bytes() {
    let (a, b, c) = (temp_dir("det-a"), temp_dir("det-b"), temp_dir("det-c"));
    for (d, seed) in [(&a, "3"), (&b, "3"), (&c, "4")] {
        ok(&occtrack(&[
            "run",
            "--steps",
            "40",
            "--trajectory",
            "random-walk",
            "--seed",
            seed,
            "--no-timing",
            "--out",
            d.to_str().unwrap(),
        ]));
    }
    let read = |d: &PathBuf, f: &str| std::fs::read(d.join(f)).unwrap();
    assert_eq!(read(&a, "steps.csv"), read(&b, "steps.csv"));
    assert_ne!(read(&a, "steps.csv"), read(&c, "steps.csv"));
    // summary.json too: with --no-timing it holds no wall time.
    assert_eq!(read(&a, "summary.json"), read(&b, "summary.json"));
    let v: serde_json::Value = serde_json::from_slice(&read(&a, "summary.json")).unwrap();
    assert!(v["plan_time_ms"].is_null(), "{}", v["plan_time_ms"]);
}

#[test]
fn as_published_turns_the_additions_off() {
    let dir = temp_dir("published");
    ok(&occtrack(&[
        "run",
        "--planner",
        "hausman2016",
        "--as-published",
        "--steps",
        "20",
        "--out",
        dir.to_str().unwrap(),
    ]));
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    assert_eq!(v["settings"]["safety"]["enabled"], false);
    assert_eq!(v["settings"]["planner"]["trace_scaling"], "raw");
    assert_eq!(v["safety_status_counts"]["off"], 20);
}

#[test]
fn csv_trajectory_and_hold_planner() {
    let dir = temp_dir("csv");
    std::fs::create_dir_all(&dir).unwrap();
    let traj = dir.join("target.csv");
    std::fs::write(&traj, "t,x,y\n0,0,0\n2,0.4,0.2\n4,0,0\n").unwrap();
    let out_dir = dir.join("out");
    ok(&occtrack(&[
        "run",
        "--planner",
        "hold",
        "--trajectory-csv",
        traj.to_str().unwrap(),
        "--steps",
        "20",
        "--out",
        out_dir.to_str().unwrap(),
    ]));
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out_dir.join("summary.json")).unwrap()).unwrap();
    assert_eq!(v["planner"], "hold");
    assert!(v["trajectory"].as_str().unwrap().starts_with("csv:"));
}

#[test]
fn bad_input_is_a_clear_error() {
    let dir = temp_dir("bad");
    std::fs::create_dir_all(&dir).unwrap();
    let d = dir.join("out").to_str().unwrap().to_owned();
    let file = dir.join("a-file");
    std::fs::write(&file, "x").unwrap();
    let bad_csv = dir.join("bad.csv");
    std::fs::write(&bad_csv, "t,x,y\n0,0,0\n0,1,1\n").unwrap();
    let bad_toml = dir.join("bad.toml");
    std::fs::write(&bad_toml, "[planner]\nalpha = -1.0\n").unwrap();
    let unwritable = format!("{}/sub", file.display());
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (vec!["run", "--planner", "magic", "--out", &d], "unknown planner 'magic'"),
        (vec!["run", "--trajectory", "circle", "--out", &d], "unknown trajectory 'circle'"),
        (vec!["run", "--out", &unwritable, "--steps", "2"], "output folder"),
        (vec!["run", "--horizon", "0", "--out", &d], "planner.horizon"),
        (vec!["run", "--quadrotors", "0", "--out", &d], "team.count"),
        (vec!["run", "--steps", "0", "--out", &d], "simulation.steps"),
        (vec!["run", "--config", bad_toml.to_str().unwrap(), "--out", &d], "planner.alpha"),
        (vec!["run", "--trajectory-csv", bad_csv.to_str().unwrap(), "--steps", "2", "--out", &d], "line 3"),
        (
            vec!["run", "--trajectory-csv", "/nonexistent.csv", "--steps", "2", "--out", &d],
            "cannot read trajectory file",
        ),
        (vec!["run", "--seed=-1", "--out", &d], "--seed"),
        (vec!["run", "--steps", "ten", "--out", &d], "--steps"),
        (vec!["stress", "--runs", "0", "--out", &d], "--runs"),
    ];
    for (args, needle) in cases {
        assert_clean_failure(&occtrack(&args), needle);
    }
}

#[test]
fn the_shipped_examples_run() {
    let ex = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../examples");
    let dir = temp_dir("examples");
    ok(&occtrack(&[
        "run",
        "--config",
        ex.join("five_quadrotors.toml").to_str().unwrap(),
        "--steps",
        "10",
        "--out",
        dir.join("a").to_str().unwrap(),
    ]));
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("a/summary.json")).unwrap()).unwrap();
    assert_eq!(
        (v["quadrotors"].as_u64(), v["horizon"].as_u64(), v["trajectory"].as_str()),
        (Some(5), Some(3), Some("spiral"))
    );
    ok(&occtrack(&[
        "run",
        "--trajectory-csv",
        ex.join("target.csv").to_str().unwrap(),
        "--steps",
        "10",
        "--out",
        dir.join("b").to_str().unwrap(),
    ]));
    ok(&occtrack(&["visibility", "--scene", ex.join("scene.json").to_str().unwrap()]));
}

#[test]
fn a_huge_time_limit_is_rejected_naming_the_field() {
    // A limit beyond what a Duration holds used to panic ("cannot convert float seconds").
    let dir = temp_dir("limit");
    std::fs::create_dir_all(&dir).unwrap();
    let cfg = dir.join("s.toml");
    std::fs::write(&cfg, "[planner]\ntime_limit_ms = 1e23\n").unwrap();
    let out =
        occtrack(&["run", "--config", cfg.to_str().unwrap(), "--steps", "3", "--out", dir.join("o").to_str().unwrap()]);
    assert_clean_failure(&out, "planner.time_limit_ms");
    assert!(!dir.join("o").exists(), "a failed run leaves no output folder");
}

#[test]
fn time_column_keeps_full_precision() {
    // time_s was printed with one decimal: dt = 0.01 gave duplicate times, dt = 1e-6 zeros.
    let dir = temp_dir("time");
    std::fs::create_dir_all(&dir).unwrap();
    let cfg = dir.join("s.toml");
    std::fs::write(&cfg, "[world]\ndt = 1e-6\n").unwrap();
    let out = dir.join("o");
    ok(&occtrack(&["run", "--config", cfg.to_str().unwrap(), "--steps", "5", "--out", out.to_str().unwrap()]));
    let text = std::fs::read_to_string(out.join("steps.csv")).unwrap();
    let times: Vec<f64> = text.lines().skip(1).map(|l| l.split(',').nth(1).unwrap().parse().unwrap()).collect();
    let expected: Vec<f64> = (1..=5).map(|k| k as f64 * 1e-6).collect();
    assert_eq!(times, expected);
}

#[test]
fn animate_writes_a_small_gif() {
    let dir = temp_dir("animate");
    ok(&occtrack(&["run", "--steps", "40", "--animate", "--no-timing", "--out", dir.to_str().unwrap()]));
    let gif = std::fs::read(dir.join("run.gif")).unwrap();
    assert!(gif.starts_with(b"GIF89a") || gif.starts_with(b"GIF87a"), "not a GIF");
    // 40 steps give 40 frames (one per step below 100 steps) of 720 × 360.
    assert_eq!(u16::from_le_bytes([gif[6], gif[7]]), 720);
    assert_eq!(u16::from_le_bytes([gif[8], gif[9]]), 360);
    assert_eq!(gif_frames(&gif), 40);
    assert!(gif.len() < 2_000_000, "{} bytes", gif.len());
    // Without --animate there is none.
    let plain = temp_dir("no-animate");
    ok(&occtrack(&["run", "--steps", "5", "--no-timing", "--out", plain.to_str().unwrap()]));
    assert!(!plain.join("run.gif").exists());
    let _ = std::fs::remove_dir_all(&dir);
    let _ = std::fs::remove_dir_all(&plain);
}

/// Number of images in a GIF (walks the block structure: extensions, image descriptors and
/// their data sub-blocks, up to the trailer).
fn gif_frames(g: &[u8]) -> usize {
    let table = |flags: u8| if flags & 0x80 != 0 { 3 << ((flags & 7) + 1) } else { 0 };
    let mut i = 13 + table(g[10]);
    let skip_sub_blocks = |mut i: usize| {
        while g[i] != 0 {
            i += g[i] as usize + 1;
        }
        i + 1
    };
    let mut frames = 0;
    loop {
        match g[i] {
            0x21 => i = skip_sub_blocks(i + 2),
            0x2C => {
                frames += 1;
                i += 10 + table(g[i + 9]);
                i = skip_sub_blocks(i + 1);
            }
            0x3B => return frames,
            b => panic!("unexpected GIF block {b:#x} at {i}"),
        }
    }
}

#[cfg(not(feature = "rerun"))]
#[test]
fn rerun_without_the_feature_is_a_clear_error() {
    let dir = temp_dir("rerun-off");
    let out = occtrack(&["run", "--steps", "3", "--rerun", "/tmp/x.rrd", "--out", dir.to_str().unwrap()]);
    assert_clean_failure(&out, "--features rerun");
    assert!(!dir.exists(), "nothing is written");
}

/// With the feature: a recording rerun can read (the entity paths and step counts are checked
/// with rerun's own tooling by `tools/check_rrd.py` in CI).
#[cfg(feature = "rerun")]
#[test]
fn rerun_writes_a_recording() {
    let dir = temp_dir("rerun-on");
    let rrd = std::env::temp_dir().join(format!("occtrack-{}.rrd", std::process::id()));
    ok(&occtrack(&["run", "--steps", "20", "--rerun", rrd.to_str().unwrap(), "--out", dir.to_str().unwrap()]));
    let bytes = std::fs::read(&rrd).unwrap();
    assert!(bytes.starts_with(b"RRF"), "not an rrd file");
    assert!(bytes.len() > 10_000, "{} bytes", bytes.len());
    let _ = std::fs::remove_file(&rrd);
    let _ = std::fs::remove_dir_all(&dir);
}

/// The mistakes a newcomer makes in a first hour, each with a message that says what to do.
#[test]
fn a_newcomers_mistakes_get_messages_to_act_on() {
    let dir = temp_dir("newcomer");
    std::fs::create_dir_all(&dir).unwrap();
    let d = dir.join("out").to_str().unwrap().to_owned();
    let file = |name: &str, text: &str| {
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        p.to_str().unwrap().to_owned()
    };
    let one_table = file("cameras.toml", "[cameras]\nposition = [0.0, 0.0, 4.0]\n");
    let short = file("short.csv", "t,x,y\n0,0,0\n1,0.5,0\n");
    let far = file("far.csv", "t,x,y\n0,0,0\n20,47,0\n40,0,0\n");
    let missing = dir.join("no-such.toml").to_str().unwrap().to_owned();
    let cases: Vec<(Vec<&str>, Vec<&str>)> = vec![
        // A negative count: the flag, the value and what it takes.
        (
            vec!["run", "--steps", "-5", "--out", &d],
            vec!["--steps", "'-5'", "expected a whole number", "cannot be negative"],
        ),
        (vec!["run", "--decentralized", "--drop", "abc", "--out", &d], vec!["--drop", "expected a finite number"]),
        // One table for a list.
        (vec!["run", "--config", &one_table, "--out", &d], vec!["hint:", "[[cameras]]"]),
        // A missing file, in words.
        (vec!["run", "--config", &missing, "--out", &d], vec!["no-such.toml", "no such file"]),
        // A key that does not exist: the nearest ones.
        (vec!["run", "--set", "sensor.fov=30", "--out", &d], vec!["did you mean sensor.fov_x_deg, sensor.fov_y_deg?"]),
        (vec!["sweep", "--set", "sensor.fov=30,40", "--out", &d], vec!["did you mean sensor.fov_x_deg"]),
        // A planner that cannot fly in a team names the ones that can.
        (vec!["agent", "--role", "quadrotor", "--id", "0", "--planner", "lattice"], vec!["planners that do: robust"]),
        // A trajectory that ends before the episode, or leaves the workspace.
        (vec!["run", "--trajectory-csv", &short, "--out", &d], vec!["covers t = 0 … 1 s", "40 s", "--hold-last"]),
        (vec!["run", "--trajectory-csv", &far, "--steps", "100", "--out", &d], vec!["line 3", "outside the workspace"]),
    ];
    for (args, needles) in cases {
        let o = occtrack(&args);
        for needle in needles {
            assert_clean_failure(&o, needle);
        }
    }
    assert!(!Path::new(&d).exists(), "a failed command wrote its output folder");
    // Our own column names, in any order, are read by name; --hold-last holds the last point.
    let own = file("own.csv", "y_m,time_s,x_m\n0,0,0\n0.2,4,0.4\n");
    ok(&occtrack(&["run", "--trajectory-csv", &own, "--planner", "hold", "--steps", "20", "--out", &d]));
    let steps = std::fs::read_to_string(dir.join("out/steps.csv")).unwrap();
    let header: Vec<&str> = steps.lines().next().unwrap().split(',').collect();
    let row: Vec<&str> = steps.lines().nth(20).unwrap().split(',').collect();
    let col = |name: &str| row[header.iter().position(|h| *h == name).unwrap()].parse::<f64>().unwrap();
    // Step 19 is captured at t = 2 s, half way: (0.2, 0.1) m.
    assert!((col("target_x_m") - 0.2).abs() < 1e-12 && (col("target_y_m") - 0.1).abs() < 1e-12, "{row:?}");
    ok(&occtrack(&[
        "run",
        "--trajectory-csv",
        &short,
        "--hold-last",
        "--planner",
        "hold",
        "--steps",
        "20",
        "--out",
        &d,
        "--force",
    ]));
}

#[test]
fn several_targets_write_each_targets_columns_and_metrics() {
    let dir = temp_dir("targets");
    let out = occtrack(&[
        "run",
        "--targets",
        "2",
        "--steps",
        "30",
        "--seed",
        "2",
        "--no-timing",
        "--out",
        dir.to_str().unwrap(),
    ]);
    ok(&out);
    let steps = std::fs::read_to_string(dir.join("steps.csv")).unwrap();
    let header: Vec<&str> = steps.lines().next().unwrap().split(',').collect();
    for j in 0..2 {
        for c in ["x_m", "y_m", "est_x_m", "est_y_m", "error_m", "trace"] {
            assert!(header.contains(&format!("target{j}_{c}").as_str()), "missing target{j}_{c}: {header:?}");
        }
    }
    assert!(!header.contains(&"target_x_m") && header.contains(&"error_m"), "{header:?}");
    // target0 starts 1 m to +x of the figure eight, target1 1 m to −x.
    let row: Vec<&str> = steps.lines().nth(1).unwrap().split(',').collect();
    let col = |name: &str| row[header.iter().position(|h| *h == name).unwrap()].parse::<f64>().unwrap();
    assert!(col("target0_x_m") > 0.5 && col("target1_x_m") < -0.5);
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["targets"].as_array().map(Vec::len), Some(2));
    assert!(summary["gospa_m"].as_f64().is_some_and(|g| g.is_finite() && g > 0.0));
    assert_eq!(summary["settings"]["targets"].as_array().map(Vec::len), Some(2));
    let ms = std::fs::read_to_string(dir.join("measurements.csv")).unwrap();
    assert!(ms.contains(",target:0,") && ms.contains(",target:1,") && !ms.contains(",target,"));
    let _ = std::fs::remove_dir_all(&dir);
    // What cannot take several targets says so.
    let bad = temp_dir("targets-bad");
    let out = bad.to_str().unwrap();
    assert_clean_failure(&occtrack(&["run", "--targets", "0", "--steps", "5", "--out", out]), "--targets 0");
    let clairvoyant = ["run", "--targets", "2", "--planner", "clairvoyant", "--steps", "5", "--out", out];
    assert_clean_failure(&occtrack(&clairvoyant), "tracks one target");
    let team = ["run", "--targets", "2", "--decentralized", "--steps", "5", "--out", out];
    assert_clean_failure(&occtrack(&team), "--targets");
    let team = ["run", "--set", "sensor.labelled=false", "--decentralized", "--steps", "5", "--out", out];
    assert_clean_failure(&occtrack(&team), "sensor.labelled");
    // Clutter needs unlabelled detections; the detection probability lies in (0, 1].
    let clutter = ["run", "--set", "sensor.clutter_rate=1", "--steps", "5", "--out", out];
    assert_clean_failure(&occtrack(&clutter), "sensor.clutter_rate");
    let p_d = ["run", "--set", "sensor.detection_probability=0", "--steps", "5", "--out", out];
    assert_clean_failure(&occtrack(&p_d), "sensor.detection_probability");
    let _ = std::fs::remove_dir_all(&bad);
}

#[test]
fn unlabelled_detections_are_logged_raw_with_their_source_and_association() {
    let dir = temp_dir("unlabelled");
    let out = occtrack(&[
        "run",
        "--targets",
        "2",
        "--steps",
        "40",
        "--no-timing",
        "--set",
        "sensor.labelled=false",
        "--set",
        "sensor.clutter_rate=1",
        "--set",
        "sensor.detection_probability=0.9",
        "--out",
        dir.to_str().unwrap(),
    ]);
    ok(&out);
    let ms = std::fs::read_to_string(dir.join("measurements.csv")).unwrap();
    let header: Vec<&str> = ms.lines().next().unwrap().split(',').collect();
    let at = |name: &str| header.iter().position(|h| *h == name).unwrap_or_else(|| panic!("no {name}: {header:?}"));
    let (observed, source, weight) = (at("observed"), at("source"), at("association_weight"));
    let (mut clutter, mut associated, mut quads) = (0, 0, 0);
    for line in ms.lines().skip(1) {
        let row: Vec<&str> = line.split(',').collect();
        assert_eq!(row.len(), header.len(), "{line}");
        let w: f64 = row[weight].parse().unwrap();
        assert!((0.0..=1.0).contains(&w), "{line}");
        match (row[observed], row[source]) {
            (o, s) if o.starts_with("quadrotor:") => {
                assert_eq!(o, s, "a quadrotor's measurement stays labelled: {line}");
                quads += 1;
            }
            (o, "clutter") => {
                assert!(o == "none" || o.starts_with("target:"), "{line}");
                clutter += 1;
            }
            (o, s) => {
                assert!(s.starts_with("target:") && (o == "none" || o.starts_with("target:")), "{line}");
                associated += usize::from(o == s);
            }
        }
    }
    assert!(
        clutter > 20 && associated > 20 && quads > 20,
        "clutter {clutter}, associated {associated}, quadrotors {quads}"
    );
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    let d = &summary["detections"];
    assert_eq!(d["clutter"].as_u64(), Some(clutter as u64), "{d}");
    assert!(summary["identity_swaps"].as_u64().is_some());
    assert_eq!(summary["settings"]["sensor"]["association"].as_str(), Some("jpda"));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn lagging_robots_fly_their_flown_velocities_and_the_filter_predicts_with_them() {
    // `quadrotor.dynamics = "first-order"` with one step of latency (MODEL.md §2.1): steps.csv
    // gains the flown velocities. Checked here from the outputs alone: the first step flies
    // hover (the latency), each later step's velocity follows the command sent a step earlier by
    // the first-order response (clipped by norm at a_max·Δt).
    let dir = temp_dir("lagging");
    let set = |kv: &str| ["--set".to_string(), kv.to_string()];
    let mut args: Vec<String> =
        ["run", "--steps", "120", "--seed", "3", "--no-timing", "--out"].iter().map(|s| s.to_string()).collect();
    args.push(dir.to_str().unwrap().into());
    for kv in ["quadrotor.dynamics=first-order", "quadrotor.latency_steps=1"] {
        args.extend(set(kv));
    }
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    ok(&occtrack(&args));
    let text = std::fs::read_to_string(dir.join("steps.csv")).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let rows: Vec<Vec<f64>> =
        lines.map(|l| l.split(',').map(|v| v.parse::<f64>().unwrap_or(f64::NAN)).collect()).collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap_or_else(|| panic!("no column {name}"));
    let (alpha, reach) = (-(-0.1f64 / 0.3).exp_m1(), 2.0 * 0.1);
    let mut clipped = 0;
    for i in 0..3 {
        let axes = ["x", "y", "z"];
        let u = |k: usize| axes.map(|a| rows[k][col(&format!("q{i}_u_{a}_mps"))]);
        let w = |k: usize| axes.map(|a| rows[k][col(&format!("q{i}_flown_{a}_mps"))]);
        assert_eq!(w(0), [0.0; 3], "quadrotor {i} hovers while its first command is on its way");
        for k in 1..rows.len() {
            let d: Vec<f64> = (0..3).map(|a| (u(k - 1)[a] - w(k - 1)[a]) * alpha).collect();
            let norm = d.iter().map(|x| x * x).sum::<f64>().sqrt();
            let scale = if norm > reach { reach / norm } else { 1.0 };
            clipped += usize::from(norm > reach);
            for a in 0..3 {
                let expect = w(k - 1)[a] + d[a] * scale;
                assert!((w(k)[a] - expect).abs() < 1e-12, "quadrotor {i} step {k} axis {a}: {} vs {expect}", w(k)[a]);
            }
        }
    }
    assert!(clipped > 0, "the acceleration bound never acted");
    assert_eq!(text.lines().count(), 121);
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["collisions"].as_u64(), Some(0));
    assert_eq!(summary["settings"]["quadrotor"]["dynamics"].as_str(), Some("first-order"));
    let _ = std::fs::remove_dir_all(&dir);
    // The paper's model writes no such columns.
    let plain = temp_dir("not-lagging");
    ok(&occtrack(&["run", "--steps", "5", "--no-timing", "--out", plain.to_str().unwrap()]));
    assert!(!std::fs::read_to_string(plain.join("steps.csv")).unwrap().contains("_flown_"));
    let _ = std::fs::remove_dir_all(&plain);
    // A decentralized team refuses robots that lag; a latency the horizon cannot see is an error.
    let bad = temp_dir("lagging-bad");
    let out = bad.to_str().unwrap();
    let team = ["run", "--set", "quadrotor.latency_steps=1", "--decentralized", "--steps", "5", "--out", out];
    assert_clean_failure(&occtrack(&team), "quadrotor.latency_steps = 1");
    let late = ["run", "--set", "quadrotor.latency_steps=2", "--steps", "5", "--out", out];
    assert_clean_failure(&occtrack(&late), "planner.horizon");
}

#[test]
fn cameras_on_their_own_clocks_from_the_command_line() {
    // A config file sets the fixed camera's clock (a [[cameras]] field), --set the on-board
    // cameras' (MODEL.md §3.2): measurements.csv says when each was captured and arrived.
    let dir = temp_dir("clocks");
    std::fs::create_dir_all(&dir).unwrap();
    let config = dir.join("clocks.toml");
    std::fs::write(&config, "[[cameras]]\nposition = [0.0, 0.0, 4.0]\nrate_hz = 7.0\nlatency_s = 0.25\n").unwrap();
    let out = dir.join("run");
    let c = config.to_str().unwrap();
    let o = out.to_str().unwrap();
    let args = ["run", "--config", c, "--set", "sensor.rate_hz=30", "--set", "sensor.latency_s=0.05"];
    ok(&occtrack(&[&args[..], &["--steps", "60", "--no-timing", "--out", o]].concat()));
    let text = std::fs::read_to_string(out.join("measurements.csv")).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |n: &str| header.iter().position(|h| *h == n).unwrap_or_else(|| panic!("no column {n}"));
    let (step, observer, captured, arrived) =
        (col("step"), col("observer"), col("capture_time_s"), col("arrival_time_s"));
    let mut by_camera = 0;
    for line in lines {
        let f: Vec<&str> = line.split(',').collect();
        let (k, t, a): (usize, f64, f64) =
            (f[step].parse().unwrap(), f[captured].parse().unwrap(), f[arrived].parse().unwrap());
        let latency = if f[observer].starts_with("camera") { 0.25 } else { 0.05 };
        by_camera += usize::from(f[observer].starts_with("camera"));
        assert!((a - t - latency).abs() < 1e-12, "{line}");
        assert!(a > k as f64 * 0.1 - 1e-9 && a <= (k + 1) as f64 * 0.1 + 1e-9, "{line}: arrived outside its step");
    }
    assert!(by_camera > 10, "{by_camera} fixes of the 7 Hz camera in 6 s");
    // The outputs a bag would need on the tick are refused, naming the settings.
    let bag = dir.join("bag");
    let o2 = dir.join("run2");
    assert_clean_failure(
        &occtrack(
            &[&args[..], &["--steps", "5", "--out", o2.to_str().unwrap(), "--bag", bag.to_str().unwrap()]].concat(),
        ),
        "rate_hz",
    );
    assert_clean_failure(
        &occtrack(&[&args[..], &["--steps", "5", "--decentralized", "--out", o2.to_str().unwrap()]].concat()),
        "rate_hz",
    );
    let _ = std::fs::remove_dir_all(&dir);
}
