//! `occtrack plan`: one plan from a belief reproduces the closed loop's plan at that step,
//! `--evaluate` returns the cost and a gradient that matches finite differences, and bad
//! requests are clear errors.

use std::io::Write;
use std::path::PathBuf;
use std::process::{Command, Output, Stdio};

use occtrack_core::Scenario;
use occtrack_core::estimation::Belief;
use occtrack_planning::DecisionLayout;
use occtrack_planning::oneshot::{BeliefInput, PlanRequestInput, control_blocks};
use occtrack_planning::{Plan, PlanRequest, Planner, SqpPlanner};
use occtrack_sim::{EpisodeSpec, TargetPath, run_episode};

fn occtrack_with_stdin(args: &[&str], stdin: &str) -> Output {
    let mut child = Command::new(env!("CARGO_BIN_EXE_occtrack"))
        .args(args)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("run occtrack");
    child.stdin.take().unwrap().write_all(stdin.as_bytes()).unwrap();
    child.wait_with_output().unwrap()
}

/// The belief, warm start and plan of the robust planner at step `at` of a default episode.
struct Capture {
    inner: SqpPlanner,
    at: usize,
    got: Option<(Belief, Vec<f64>, Plan)>,
}

impl Planner for Capture {
    fn name(&self) -> &'static str {
        "capture"
    }
    fn plan(&mut self, r: &PlanRequest<'_>) -> Plan {
        let z0 = self.inner.warm_start();
        let p = self.inner.plan(r);
        if r.step == self.at {
            self.got = Some((r.belief.clone(), z0, p.clone()));
        }
        p
    }
}

fn captured(at: usize) -> (Belief, Vec<f64>, Plan) {
    let mut s = Scenario::default();
    s.simulation.steps = at + 1;
    s.simulation.seed = 5;
    let path = TargetPath::for_scenario(&s).unwrap();
    let spec = EpisodeSpec::from_scenario(&s, &path);
    let mut cap = Capture { inner: SqpPlanner::robust(&s, 3), at, got: None };
    run_episode(&spec, &mut cap, |_| {}).unwrap();
    cap.got.unwrap()
}

fn request_json(b: &Belief, warm: Option<&[f64]>, controls: Option<&[f64]>) -> String {
    let d = b.cov.nrows();
    let req = PlanRequestInput {
        belief: BeliefInput {
            mean: b.mean.iter().copied().collect(),
            covariance: (0..d).map(|r| (0..d).map(|c| b.cov[(r, c)]).collect()).collect(),
        },
        // The requests of these tests are for 3 quadrotors: 9 numbers per decision block.
        warm_start: warm.map(|z| control_blocks(z, &DecisionLayout::new(3, z.len() / 9, 1))),
        controls: controls.map(|z| control_blocks(z, &DecisionLayout::new(3, z.len() / 9, 1))),
        step: 0,
    };
    serde_json::to_string(&req).unwrap()
}

fn json(out: &Output) -> serde_json::Value {
    assert!(out.status.success(), "stderr: {}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).unwrap()
}

#[test]
fn plan_reproduces_the_closed_loop_plan_of_a_step() {
    let (belief, z0, plan) = captured(12);
    assert!(z0.iter().any(|v| *v != 0.0), "a real warm start");
    let out = occtrack_with_stdin(&["plan", "--request", "-"], &request_json(&belief, Some(&z0), None));
    let v = json(&out);
    assert_eq!(v["planner"], "robust");
    let first = &v["controls_mps"][0];
    for i in 0..3 {
        for a in 0..3 {
            let got = first[i][a].as_f64().unwrap();
            assert_eq!(got, plan.sequence[i][a], "quadrotor {i}, axis {a}");
        }
    }
    assert_eq!(v["iterations"].as_u64().unwrap() as usize, plan.report.iterations);
    assert_eq!(v["cost"].as_f64().unwrap(), plan.report.cost);
    // One entry per look-ahead step: the horizon's 2 decision blocks, each held for
    // robust.block_steps = 3 steps.
    let steps = v["controls_mps"].as_array().unwrap();
    assert_eq!(steps.len(), 6, "one entry per look-ahead step");
    for k in 0..6 {
        assert_eq!(steps[k], steps[3 * (k / 3)], "step {k} is its block's control");
    }
    assert_ne!(steps[0], steps[3], "two blocks");
    // The response feeds the next request as it is: as the warm start (the optimizer starts
    // at the plan, so its initial cost is the plan's cost) and as the controls --evaluate reads.
    let mut req: serde_json::Value = serde_json::from_str(&request_json(&belief, None, None)).unwrap();
    req["warm_start_mps"] = v["controls_mps"].clone();
    let again = json(&occtrack_with_stdin(&["plan", "--request", "-"], &req.to_string()));
    assert_eq!(again["initial_cost"].as_f64().unwrap(), v["cost"].as_f64().unwrap());
    let mut req: serde_json::Value = serde_json::from_str(&request_json(&belief, None, None)).unwrap();
    req["controls_mps"] = v["controls_mps"].clone();
    let eval = json(&occtrack_with_stdin(&["plan", "--evaluate", "--request", "-"], &req.to_string()));
    assert_eq!(eval["cost"].as_f64().unwrap(), v["cost"].as_f64().unwrap());
    assert_eq!(eval["gradient"].as_array().unwrap().len(), 2, "the gradient per decision block");
}

#[test]
fn evaluate_gives_the_cost_and_its_gradient() {
    let (belief, z0, _) = captured(8);
    let eval = |z: &[f64]| {
        let out = occtrack_with_stdin(
            &["plan", "--planner", "hausman2016", "--evaluate", "--request", "-"],
            &request_json(&belief, None, Some(z)),
        );
        json(&out)
    };
    let v = eval(&z0);
    let j = v["cost"].as_f64().unwrap();
    let grad: Vec<f64> = v["gradient"]
        .as_array()
        .unwrap()
        .iter()
        .flat_map(|b| b.as_array().unwrap().clone())
        .flat_map(|u| u.as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect::<Vec<_>>())
        .collect();
    assert_eq!(grad.len(), z0.len());
    assert!(grad.iter().any(|g| g.abs() > 1e-3), "a non-trivial gradient");
    // The plan's initial cost at the same start is the same J.
    let p = json(&occtrack_with_stdin(
        &["plan", "--planner", "hausman2016", "--request", "-"],
        &request_json(&belief, Some(&z0), None),
    ));
    assert_eq!(p["initial_cost"].as_f64().unwrap(), j);
    // Central differences on the first quadrotor's controls of both steps (6 coordinates;
    // the start is inside the box).
    let h = 1e-6;
    let mut compared = 0;
    for idx in [0, 1, 2, 9, 10, 11] {
        let mut zp = z0.clone();
        zp[idx] += h;
        let mut zm = z0.clone();
        zm[idx] -= h;
        let (jp, jm) = (eval(&zp)["cost"].as_f64().unwrap(), eval(&zm)["cost"].as_f64().unwrap());
        let fd = (jp - jm) / (2.0 * h);
        let tol = 1e-5 * grad[idx].abs().max(1.0) + 1e-13 * j.abs() / h;
        assert!((fd - grad[idx]).abs() <= tol, "coordinate {idx}: analytic {}, finite difference {fd}", grad[idx]);
        compared += 1;
    }
    assert_eq!(compared, 6);
}

#[test]
fn bad_requests_are_clear_errors() {
    let (belief, z0, _) = captured(2);
    let good = request_json(&belief, None, None);
    let mut asym: serde_json::Value = serde_json::from_str(&good).unwrap();
    asym["belief"]["covariance"][2][0] = serde_json::json!(0.5);
    let mut indefinite: serde_json::Value = serde_json::from_str(&good).unwrap();
    indefinite["belief"]["covariance"][4][4] = serde_json::json!(-1.0);
    let mut short: serde_json::Value = serde_json::from_str(&good).unwrap();
    short["belief"]["mean"].as_array_mut().unwrap().pop();
    let wrong_warm = request_json(&belief, Some(&z0[..9]), None);
    let cases: Vec<(Vec<&str>, String, &str)> = vec![
        (vec![], "{ not json".to_owned(), "not valid"),
        (vec![], r#"{"belief": {"mean": [], "covariance": []}, "extra": 1}"#.to_owned(), "unknown field"),
        (vec![], short.to_string(), "belief.mean"),
        (
            vec![],
            r#"{"belief": {"mean": [0, 0, 1, 0, "x"], "covariance": []}}"#.to_owned(),
            "belief.mean[4]: invalid type",
        ),
        (vec![], asym.to_string(), "not symmetric"),
        (vec![], indefinite.to_string(), "not positive definite"),
        (vec![], wrong_warm, "warm_start_mps: must be 2 decision blocks"),
        (vec!["--evaluate"], good.clone(), "needs \"controls_mps\""),
        (vec!["--evaluate", "--planner", "hold"], good.clone(), "--evaluate needs a planner"),
        (vec!["--planner", "random"], good.clone(), "sample count"),
    ];
    for (extra, body, needle) in cases {
        let mut args = vec!["plan", "--request", "-"];
        args.extend(extra);
        let out = occtrack_with_stdin(&args, &body);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{needle}: expected failure");
        assert!(!stderr.contains("panicked"), "{needle}: {stderr}");
        assert!(stderr.contains(needle), "stderr does not mention '{needle}': {stderr}");
    }
    // A missing file names the file.
    let missing = PathBuf::from("/nonexistent/request.json");
    let out = occtrack_with_stdin(&["plan", "--request", missing.to_str().unwrap()], "");
    assert!(String::from_utf8_lossy(&out.stderr).contains("/nonexistent/request.json"));
}

#[test]
fn a_runs_summary_is_a_request_for_its_initial_belief() {
    // `occtrack run` writes the filter's initial belief into summary.json; that file, as it is,
    // plans from it at step 0, as the same belief given as a request does.
    let dir = std::env::temp_dir().join(format!("occtrack-plan-summary-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let o = Command::new(env!("CARGO_BIN_EXE_occtrack"))
        .args(["run", "--steps", "3", "--no-timing", "--out"])
        .arg(&dir)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let summary = dir.join("summary.json");
    let from_summary = json(&occtrack_with_stdin(&["plan", "--request", summary.to_str().unwrap()], ""));
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&summary).unwrap()).unwrap();
    let request = serde_json::json!({ "belief": v["initial_belief"], "step": 0 }).to_string();
    let from_request = json(&occtrack_with_stdin(&["plan", "--request", "-"], &request));
    assert_eq!(from_summary["controls_mps"], from_request["controls_mps"]);
    assert!(from_summary["plan_time_ms"].as_f64().is_some(), "{from_summary}");
    let _ = std::fs::remove_dir_all(&dir);
}
