//! `occtrack visibility`: output format and values, and clear errors for bad input.

use std::path::PathBuf;
use std::process::{Command, Output};

fn occtrack(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_occtrack")).args(args).output().expect("run occtrack")
}

fn temp_file(name: &str, contents: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("occtrack-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join(name);
    std::fs::write(&p, contents).unwrap();
    p
}

fn assert_clean_failure(out: &Output, needle: &str) {
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "expected failure, stderr: {stderr}");
    assert!(!stderr.contains("panicked"), "panic: {stderr}");
    assert!(stderr.contains(needle), "stderr does not mention '{needle}': {stderr}");
}

#[test]
fn reports_every_ordered_pair_with_spec_values() {
    let scene = temp_file("one.json", r#"{"quadrotors": [[0.0, 0.0, 2.0], [1.0, 0.0, 1.0]], "target": [0.0, 0.0]}"#);
    let out = occtrack(&["visibility", "--scene", scene.to_str().unwrap()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let pairs = v["pairs"].as_array().unwrap();
    // camera:0 → {q0, q1, target}, q0 → {q1, target}, q1 → {q0, target}.
    let names: Vec<String> = pairs
        .iter()
        .map(|p| format!("{}>{}", p["observer"].as_str().unwrap(), p["observed"].as_str().unwrap()))
        .collect();
    assert_eq!(
        names,
        [
            "camera:0>quadrotor:0",
            "camera:0>quadrotor:1",
            "camera:0>target",
            "quadrotor:0>quadrotor:1",
            "quadrotor:0>target",
            "quadrotor:1>quadrotor:0",
            "quadrotor:1>target"
        ]
    );
    for p in pairs {
        for key in ["visible", "signed_distance_m", "availability", "signed_distance_ignoring_occlusion_m"] {
            assert!(p.get(key).is_some(), "missing {key}");
        }
    }
    let sd = |i: usize| pairs[i]["signed_distance_m"].as_f64().unwrap();
    let ty = 20f64.to_radians().tan();
    // Quadrotor 0 on the camera axis at depth 2: nearest footprint edge 2·tan 20°.
    assert!((sd(0) + 2.0 * ty).abs() < 1e-12);
    // The global camera at depth 4 cannot see the ground target: sd = 4 − 3.
    assert!((sd(2) - 1.0).abs() < 1e-12);
    assert_eq!(pairs[2]["visible"], false);
    // Quadrotor 0 looks at the target straight below it at depth 2.
    assert!((sd(4) + 2.0 * ty).abs() < 1e-12);
    assert_eq!(pairs[4]["visible"], true);
    // Quadrotor 1 (z = 1) looks down, and quadrotor 0 (z = 2) is above it: d = −1, sd = near − d.
    assert!((sd(5) - (0.3 + 1.0)).abs() < 1e-12);
}

#[test]
fn scenario_file_changes_the_cameras() {
    let scene = temp_file("two.json", r#"{"quadrotors": [[0.0, 0.0, 2.0]], "target": [0.0, 0.0]}"#);
    let config =
        temp_file("two.toml", "[[cameras]]\nposition = [0.0, 0.0, 3.0]\n[[cameras]]\nposition = [5.0, 0.0, 3.0]\n");
    let out = occtrack(&["visibility", "--scene", scene.to_str().unwrap(), "--config", config.to_str().unwrap()]);
    assert!(out.status.success());
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let pairs = v["pairs"].as_array().unwrap();
    assert_eq!(pairs.len(), 2 + 2 + 1);
    assert_eq!(pairs[2]["observer"], "camera:1");
    // Camera 0 at 3 m looks at the ground target (depth 3 = far, s_depth = 0) past quadrotor 0
    // at 2 m, whose shadow (scale 3/1, half-width 0.45) covers it: sd = 0.45.
    assert_eq!(pairs[1]["observer"], "camera:0");
    assert!((pairs[1]["signed_distance_m"].as_f64().unwrap() - 0.45).abs() < 1e-12);
    assert_eq!(pairs[1]["signed_distance_ignoring_occlusion_m"].as_f64().unwrap(), 0.0);
}

#[test]
fn bad_input_is_a_clear_error() {
    let good_scene = temp_file("good.json", r#"{"quadrotors": [[0.0, 0.0, 2.0]], "target": [0.0, 0.0]}"#);
    let g = good_scene.to_str().unwrap();
    let cases: Vec<(Vec<String>, &str)> = vec![
        (vec!["--scene".into(), temp_file("bad1.json", "{not json").display().to_string()], "scene file"),
        (
            vec![
                "--scene".into(),
                temp_file("bad2.json", r#"{"quadrotors": [[0, 0]], "target": [0, 0]}"#).display().to_string(),
            ],
            "scene file",
        ),
        (
            vec![
                "--scene".into(),
                temp_file("bad3.json", r#"{"quadrotors": [], "target": [0, 0], "extra": 1}"#).display().to_string(),
            ],
            "unknown field",
        ),
        (
            vec![
                "--scene".into(),
                temp_file("bad4.json", r#"{"quadrotors": [[0, 0, 1e999]], "target": [0, 0]}"#).display().to_string(),
            ],
            "scene file",
        ),
        (
            vec![
                "--scene".into(),
                temp_file("bad5.json", r#"{"quadrotors": [[0, 0, NaN]], "target": [0, 0]}"#).display().to_string(),
            ],
            "scene file",
        ),
        (vec!["--scene".into(), "/nonexistent/scene.json".into()], "cannot read scene file"),
        (
            vec![
                "--scene".into(),
                g.into(),
                "--config".into(),
                temp_file("c1.toml", "[sensor]\nfar = -1.0\n").display().to_string(),
            ],
            "sensor.far",
        ),
        (
            vec![
                "--scene".into(),
                g.into(),
                "--config".into(),
                temp_file("c2.toml", "[quadrotor]\nbody_height = -0.1\n").display().to_string(),
            ],
            "quadrotor.body_height",
        ),
        (
            vec![
                "--scene".into(),
                g.into(),
                "--config".into(),
                temp_file("c3.toml", "[sensor]\nfov_x_deg = nan\n").display().to_string(),
            ],
            "sensor.fov_x_deg",
        ),
        (
            vec![
                "--scene".into(),
                g.into(),
                "--config".into(),
                temp_file("c4.toml", "[sensor]\nfoo = 1\n").display().to_string(),
            ],
            "unknown field",
        ),
        (
            vec![
                "--scene".into(),
                g.into(),
                "--config".into(),
                temp_file("c5.toml", "[sensor\n").display().to_string(),
            ],
            "c5.toml",
        ),
        (
            vec![
                "--scene".into(),
                g.into(),
                "--config".into(),
                temp_file("c6.toml", "[quadrotor]\nbody = [[0,0],[1,1]]\n").display().to_string(),
            ],
            "quadrotor.body",
        ),
    ];
    for (args, needle) in cases {
        let mut all = vec!["visibility".to_string()];
        all.extend(args);
        let refs: Vec<&str> = all.iter().map(String::as_str).collect();
        assert_clean_failure(&occtrack(&refs), needle);
    }
}

#[test]
fn defaults_prints_a_loadable_scenario() {
    let out = occtrack(&["defaults"]);
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    let s = occtrack_core::Scenario::from_toml_str(&text, None).unwrap();
    assert_eq!(s, occtrack_core::Scenario::default());
}
