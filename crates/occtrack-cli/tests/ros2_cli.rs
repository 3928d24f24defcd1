//! `occtrack ros2` (docs/MODEL.md §18.2): its argument errors, the message of a build without
//! the `ros2` feature, and, with it, the simulator and the tracker as two processes over
//! loopback giving the `steps.csv` of `occtrack run`.

#[cfg(feature = "ros2")]
use std::path::PathBuf;
use std::process::{Command, Output};

fn occtrack(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_occtrack")).args(args).output().expect("run occtrack")
}

#[cfg(feature = "ros2")]
fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("occtrack-ros2-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn bad_arguments_are_refused_with_the_option_named() {
    let o = occtrack(&["ros2", "--real-time"]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("--real-time") && stderr(&o).contains("--sim"), "{}", stderr(&o));
    let o = occtrack(&["ros2", "--timeout", "0"]);
    assert!(!o.status.success() && stderr(&o).contains("--timeout"), "{}", stderr(&o));
    let o = occtrack(&["ros2", "--namespace", "c/f"]);
    assert!(!o.status.success() && stderr(&o).contains("--namespace"), "{}", stderr(&o));
    let o = occtrack(&["ros2", "--set", "sensor.labelled=false", "--timeout", "1"]);
    assert!(!o.status.success());
    let text = stderr(&o);
    if cfg!(feature = "ros2") {
        assert!(text.contains("sensor.labelled"), "{text}");
    } else {
        assert!(text.contains("--features ros2"), "{text}");
    }
}

#[cfg(feature = "ros2")]
#[test]
fn simulator_and_tracker_processes_give_the_run() {
    let dir = temp_dir("loop");
    let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let (sim_out, tracker_out, run_out) = (dir.join("sim"), dir.join("tracker"), dir.join("run"));
    let common = ["--steps", "80", "--seed", "5", "--domain", "23", "--timeout", "60"];
    let mut sim = Command::new(env!("CARGO_BIN_EXE_occtrack"))
        .args(["ros2", "--sim", "--router", &endpoint, "--out", sim_out.to_str().unwrap()])
        .args(common)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let tracker = occtrack(
        &[&["ros2", "--connect", &endpoint, "--out", tracker_out.to_str().unwrap()][..], &common[..]].concat(),
    );
    let sim_status = sim.wait().unwrap();
    assert!(tracker.status.success(), "tracker: {}", stderr(&tracker));
    assert!(sim_status.success(), "the simulator failed");
    let run = occtrack(&["run", "--steps", "80", "--seed", "5", "--no-timing", "--out", run_out.to_str().unwrap()]);
    assert!(run.status.success(), "{}", stderr(&run));

    let read = |d: &PathBuf| std::fs::read_to_string(d.join("steps.csv")).unwrap();
    let (live, flown) = (read(&tracker_out), read(&run_out));
    let table =
        |s: &str| -> Vec<Vec<String>> { s.lines().map(|l| l.split(',').map(str::to_owned).collect()).collect() };
    let (live, flown) = (table(&live), table(&flown));
    assert_eq!(live.len(), 81, "a header and 80 steps");
    assert_eq!(live.len(), flown.len());
    // Every column of the tracker's steps.csv is one of the run's, with the same cells.
    let mut compared = 0;
    for (c, name) in live[0].iter().enumerate() {
        let r = flown[0].iter().position(|n| n == name).unwrap_or_else(|| panic!("the run has no column {name}"));
        for k in 1..live.len() {
            assert_eq!(live[k][c], flown[k][r], "step {}: {name}", k - 1);
            compared += 1;
        }
    }
    assert!(compared >= 80 * 30, "{compared} cells compared");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(tracker_out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["steps"], 80);
    assert!(summary["plan_time_ms"][0].as_f64().is_some_and(|t| t > 0.0));
    let sim_summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(sim_out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(sim_summary["missed_ticks"], 0);
    let _ = std::fs::remove_dir_all(&dir);
}
