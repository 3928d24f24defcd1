//! Decentralized teams from the command line (docs/MODEL.md §15): `run --decentralized` over the
//! in-process bus, and, with the `zenoh` feature, a team of separate `occtrack agent`
//! processes over loopback, a killed agent, and bad endpoints.

use std::path::PathBuf;
use std::process::{Command, Output};

/// Whether `team_steps.csv` has agent `agent` alive at `step` (read by column name).
fn alive_in(csv: &str, step: usize, agent: usize) -> bool {
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap_or_default().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap_or_else(|| panic!("no column {name}"));
    let (s, a, alive) = (col("step"), col("agent"), col("alive"));
    lines
        .map(|l| l.split(',').collect::<Vec<_>>())
        .any(|f| f[s] == step.to_string() && f[a] == agent.to_string() && f[alive] == "1")
}

fn occtrack(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_occtrack")).args(args).output().expect("run occtrack")
}

fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("occtrack-team-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn summary(dir: &std::path::Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap()
}

#[test]
fn decentralized_run_over_the_in_process_bus_writes_its_outputs() {
    let dir = temp_dir("memory");
    let d = dir.to_str().unwrap();
    let out = occtrack(&[
        "run",
        "--decentralized",
        "--transport",
        "memory",
        "--quadrotors",
        "3",
        "--steps",
        "60",
        "--drop",
        "0.3",
        "--kill",
        "2@30:45",
        "--out",
        d,
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    for f in ["summary.json", "team_steps.csv", "team.png"] {
        assert!(dir.join(f).exists(), "{f} missing");
    }
    let s = summary(&dir);
    assert_eq!(s["mode"], "decentralized");
    assert!(s["dropped"].as_u64().unwrap() > 20);
    assert_eq!(s["collisions"], 0);
    // One row per step and agent. Agent 2 is gone from the tick of step 30 on: its last report
    // is of step 28 (a step is reported at the next tick, when it is fused). Restarted at step
    // 45, it rejoins from its sponsor's snapshot and reports from step 45 on.
    let csv = std::fs::read_to_string(dir.join("team_steps.csv")).unwrap();
    assert_eq!(csv.lines().count(), 1 + 60 * 3);
    let alive = |step: usize, agent: usize| alive_in(&csv, step, agent);
    assert!(alive(28, 2) && !alive(29, 2) && !alive(44, 2), "{csv}");
    assert!(alive(45, 2) && alive(59, 2), "{csv}");
}

#[test]
fn every_planner_with_a_best_response_flies_a_team_and_the_others_are_named() {
    let dir = temp_dir("planners");
    let team = |planner: &str| {
        let o = dir.join(planner);
        let args = ["run", "--decentralized", "--transport", "memory", "--planner", planner, "--steps", "12"];
        (occtrack(&[&args[..], &["--no-timing", "--out", o.to_str().unwrap()]].concat()), o)
    };
    for planner in ["hausman2016", "no-occlusion", "robust"] {
        let (out, o) = team(planner);
        assert!(out.status.success(), "{planner}: {}", String::from_utf8_lossy(&out.stderr));
        let s = summary(&o);
        assert_eq!(s["planner"], planner);
        assert_eq!(s["collisions"], 0, "{planner}");
        assert!(s["plan_time_ms"].is_null(), "--no-timing records no wall time");
    }
    for planner in ["lattice", "hold", "level-based", "clairvoyant"] {
        let (out, o) = team(planner);
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success() && err.contains(&format!("'{planner}'")), "{planner}: {err}");
        assert!(err.contains("no best response") && err.contains("robust, hausman2016, no-occlusion"), "{err}");
        assert!(!o.exists());
    }
}

#[test]
fn bad_communication_flags_fail_with_the_flag_named() {
    let dir = temp_dir("bad");
    let d = dir.to_str().unwrap();
    for (args, needle) in [
        (vec!["--drop", "1.5"], "--drop"),
        (vec!["--kill", "7@10"], "--kill"),
        (vec!["--kill", "one"], "expected I@K"),
        (vec!["--kill", "1@10:x"], "expected I@K"),
        (vec!["--kill", "1@10:5"], "restart"),
    ] {
        let mut a = vec!["run", "--decentralized", "--transport", "memory", "--steps", "5", "--out", d];
        a.extend(args);
        let out = occtrack(&a);
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success() && err.contains(needle) && !err.contains("panicked"), "{needle}: {err}");
    }
    let out = occtrack(&["run", "--steps", "5", "--drop", "0.1", "--out", d]);
    assert!(String::from_utf8_lossy(&out.stderr).contains("add --decentralized"));
}

#[cfg(feature = "zenoh")]
mod processes {
    use super::*;
    use std::process::{Child, Stdio};
    use std::time::{Duration, Instant};

    fn base_port(offset: u16) -> u16 {
        21_000 + (std::process::id() % 15_000) as u16 + offset
    }

    fn spawn(args: &[String]) -> Child {
        Command::new(env!("CARGO_BIN_EXE_occtrack"))
            .args(args)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("spawn occtrack agent")
    }

    fn wait(mut c: Child, limit: Duration) -> Output {
        let start = Instant::now();
        while c.try_wait().unwrap().is_none() {
            if start.elapsed() > limit {
                let _ = c.kill();
                panic!("an agent did not finish within {limit:?}");
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        c.wait_with_output().unwrap()
    }

    fn team(port: u16, n: usize, extra: &[&str], out: &str) -> (Child, Vec<Child>) {
        let common = |role: &str| -> Vec<String> {
            let mut v: Vec<String> =
                ["agent", "--role", role, "--quadrotors", &n.to_string(), "--base-port", &port.to_string()]
                    .iter()
                    .map(|s| s.to_string())
                    .collect();
            v.extend(extra.iter().map(|s| s.to_string()));
            v
        };
        let quads = (0..n)
            .map(|i| {
                let mut a = common("quadrotor");
                a.extend(["--id".into(), i.to_string()]);
                spawn(&a)
            })
            .collect();
        let mut w = common("world");
        w.extend(["--out".into(), out.into()]);
        (spawn(&w), quads)
    }

    #[test]
    fn three_quadrotor_processes_and_the_world_track_over_loopback() {
        let dir = temp_dir("procs");
        let (world, quads) =
            team(base_port(0), 3, &["--steps", "40", "--drop", "0.3", "--seed", "4"], dir.to_str().unwrap());
        let w = wait(world, Duration::from_secs(120));
        assert!(w.status.success(), "world: {}", String::from_utf8_lossy(&w.stderr));
        for q in quads {
            let o = wait(q, Duration::from_secs(30));
            assert!(o.status.success(), "quadrotor: {}", String::from_utf8_lossy(&o.stderr));
        }
        let s = summary(&dir);
        assert_eq!(s["transport"], "zenoh");
        assert_eq!(s["lost_target"], false);
        assert!(s["latency_ms"][0].as_f64().unwrap() > 0.0);
        // The same run as over the in-process bus (the agents decide on what has arrived).
        let mem = temp_dir("procs-memory");
        let o = occtrack(&[
            "run",
            "--decentralized",
            "--transport",
            "memory",
            "--quadrotors",
            "3",
            "--steps",
            "40",
            "--drop",
            "0.3",
            "--seed",
            "4",
            "--out",
            mem.to_str().unwrap(),
        ]);
        assert!(o.status.success());
        let strip = |p: &std::path::Path| std::fs::read_to_string(p.join("team_steps.csv")).unwrap();
        assert_eq!(strip(&dir), strip(&mem));
    }

    #[test]
    fn a_killed_quadrotor_process_leaves_the_others_tracking_and_a_restarted_one_rejoins() {
        // Real time (10 Hz), 100 steps: quadrotor 1's process is killed (SIGKILL) after about
        // 2.5 s; its liveliness token goes, the world stops waiting for it and the others go on.
        // About 3 s later a new process with --rejoin says hello, the world lets it in at the
        // next step and the sponsor sends it its window: it reports again to the end.
        let dir = temp_dir("kill");
        let port = base_port(10);
        let args = ["--steps", "100", "--real-time", "--seed", "2"];
        let (world, mut quads) = team(port, 3, &args, dir.to_str().unwrap());
        std::thread::sleep(Duration::from_millis(2500));
        quads[1].kill().unwrap();
        let _ = quads[1].wait();
        std::thread::sleep(Duration::from_millis(3000));
        let mut again: Vec<String> = ["agent", "--role", "quadrotor", "--id", "1", "--rejoin", "--quadrotors", "3"]
            .iter()
            .chain(&["--base-port", &port.to_string()])
            .chain(&args)
            .map(|s| s.to_string())
            .collect();
        again.retain(|a| a != "--real-time");
        let rejoined = spawn(&again);
        let w = wait(world, Duration::from_secs(120));
        assert!(w.status.success(), "world: {}", String::from_utf8_lossy(&w.stderr));
        let r = wait(rejoined, Duration::from_secs(30));
        let r_out = String::from_utf8_lossy(&r.stdout);
        assert!(
            r.status.success() && r_out.contains("1 rejoins (0 from the prior)"),
            "{r_out} {}",
            String::from_utf8_lossy(&r.stderr)
        );
        let s = summary(&dir);
        assert_eq!(s["lost_target"], false);
        let csv = std::fs::read_to_string(dir.join("team_steps.csv")).unwrap();
        let absent: Vec<usize> = (0..100).filter(|k| !super::alive_in(&csv, *k, 1)).collect();
        assert!(absent.len() >= 10, "agent 1 was never gone: {absent:?}");
        assert!(super::alive_in(&csv, 99, 1), "agent 1 did not rejoin: absent {absent:?}");
        assert!(super::alive_in(&csv, 99, 0));
        for (i, q) in quads.into_iter().enumerate() {
            if i != 1 {
                assert!(wait(q, Duration::from_secs(30)).status.success());
            }
        }
    }

    #[test]
    fn bad_endpoints_fail_with_a_clear_message() {
        for (args, needle) in [
            (vec!["--listen", "tcp/0.0.0.0:7447"], "all interfaces"),
            (vec!["--listen", "udp/127.0.0.1:7447"], "only tcp"),
            (vec!["--listen", "tcp/127.0.0.1:7447", "--connect", "tcp/127.0.0.1"], "no port"),
        ] {
            let mut a = vec!["agent", "--role", "world", "--steps", "5"];
            a.extend(args);
            let out = occtrack(&a);
            let err = String::from_utf8_lossy(&out.stderr);
            assert!(!out.status.success() && err.contains(needle) && !err.contains("panicked"), "{needle}: {err}");
        }
        // Nobody to connect to: a clear timeout, not a hang.
        let out = occtrack(&[
            "agent",
            "--role",
            "quadrotor",
            "--id",
            "0",
            "--quadrotors",
            "2",
            "--base-port",
            &base_port(20).to_string(),
            "--startup-timeout",
            "1",
        ]);
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success() && err.contains("connected to 0 of the 2 other agents"), "{err}");
    }
}
