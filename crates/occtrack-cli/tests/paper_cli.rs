//! `occtrack paper`: a small study completes, writes every file with the right columns, and is
//! reproducible from its seeds.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn occtrack(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_occtrack")).args(args).output().expect("run occtrack")
}

fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("occtrack-paper-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn header(path: &Path) -> Vec<String> {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    text.lines().next().unwrap().split(',').map(str::to_owned).collect()
}

/// The naming rules of docs/MODEL.md §10.3 over every CSV of a study's folder: `planner`, never
/// `method`; an aggregate over runs is a run metric's name (a column of `runs.csv`, or of a
/// run's `steps.csv` for the per-step tables) with `_mean` or `_ci95`.
fn study_vocabulary(dir: &Path) {
    let runs = header(&dir.join("runs.csv"));
    let per_step = ["error_m", "target_trace"];
    let mut aggregates = 0;
    let mut files = 0;
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_none_or(|e| e != "csv") {
            continue;
        }
        files += 1;
        let h = header(&path);
        let name = path.file_name().unwrap().to_string_lossy().into_owned();
        assert!(!h.iter().any(|c| c == "method"), "{name}: 'method' where every other output says 'planner'");
        for c in &h {
            if let Some(base) = c.strip_suffix("_mean").or_else(|| c.strip_suffix("_ci95")) {
                aggregates += 1;
                assert!(
                    runs.iter().any(|r| r == base) || per_step.contains(&base),
                    "{name}: '{c}' aggregates '{base}', which no run reports"
                );
            }
        }
    }
    // Not vacuous: the folder has its tables, and they have aggregate columns.
    assert!(files >= 10 && aggregates >= 20, "{files} tables, {aggregates} aggregate columns");
}

const STUDIES: [&str; 5] = ["fig4_horizon", "fig5_sampling", "fig6_team_size", "fig7_occlusion", "fig8_level_based"];

#[test]
fn small_study_writes_every_output() {
    let dir = temp_dir("all");
    let out = occtrack(&["paper", "--runs", "2", "--steps", "40", "--out", dir.to_str().unwrap()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    study_vocabulary(&dir);

    // Table I.
    assert_eq!(
        header(&dir.join("table1.csv")),
        [
            "planner",
            "trajectory",
            "max_error_m_mean",
            "max_error_m_ci95",
            "mean_error_m_mean",
            "mean_error_m_ci95",
            "plan_time_mean_ms",
            "collisions",
            "min_separation_m",
            "lost_runs",
            "safety_share"
        ]
    );
    let table = std::fs::read_to_string(dir.join("table1.csv")).unwrap();
    let rows: Vec<Vec<&str>> = table.lines().skip(1).map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.len(), 15);
    for m in ["level-based", "lattice", "random", "no-occlusion", "hausman2016"] {
        for t in ["figure-eight", "spiral", "random-walk"] {
            let r = rows.iter().find(|r| r[0] == m && r[1] == t).unwrap_or_else(|| panic!("no row {m} {t}"));
            for v in &r[2..] {
                assert!(v.parse::<f64>().is_ok_and(f64::is_finite), "{m} {t}: '{v}'");
            }
        }
    }
    let md = std::fs::read_to_string(dir.join("table1.md")).unwrap();
    assert!(md.contains("avg. max tracking error rel. (8)") && md.contains("avg. tracking error (rw) [m]"));

    // One CSV and one figure (PNG and SVG) per study.
    for s in STUDIES {
        let h = header(&dir.join(format!("{s}.csv")));
        for col in
            ["label", "planner", "time_s", "error_m_mean", "error_m_ci95", "target_trace_mean", "target_trace_ci95"]
        {
            assert!(h.iter().any(|c| c == col), "{s}.csv lacks {col}");
        }
        let png = std::fs::read(dir.join(format!("{s}.png"))).unwrap();
        assert_eq!(&png[1..4], b"PNG", "{s}.png");
        let svg = std::fs::read_to_string(dir.join(format!("{s}.svg"))).unwrap();
        assert!(svg.contains("<svg"), "{s}.svg");
    }
    // Every study's groups are in its CSV with 40 steps each.
    let fig7 = std::fs::read_to_string(dir.join("fig7_occlusion.csv")).unwrap();
    assert_eq!(fig7.lines().count(), 1 + 6 * 40);

    // The report: numbers, the step time beside the paper's, and the claims.
    let report = std::fs::read_to_string(dir.join("report.md")).unwrap();
    for needle in ["## Claims of the paper", "156", "Table I", "Fig. 4", "Fig. 8", "holds"] {
        assert!(report.contains(needle), "report.md lacks '{needle}'");
    }
    // The calibrated sample counts are recorded, for the paper's setting (against ours) and
    // beyond it (against robust).
    let cal: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("calibration.json")).unwrap()).unwrap();
    // The paper's 3-quadrotor calibration (the regime study adds 1 and 5 quadrotors).
    let published = cal
        .as_array()
        .unwrap()
        .iter()
        .find(|c| c["variant"] == "published" && c["quadrotors"] == 3)
        .expect("published, 3 quadrotors");
    let default = cal.as_array().unwrap().iter().find(|c| c["variant"] == "default").expect("default");
    assert_eq!((published["reference"].as_str(), default["reference"].as_str()), (Some("hausman2016"), Some("robust")));
    assert!(published["random_samples"].as_u64().unwrap() >= 1 && published["lattice_samples"].as_u64().unwrap() >= 1);
    let runs = std::fs::read_to_string(dir.join("runs.csv")).unwrap();
    // 19 configurations of the paper, 58 of the regime study (10 moved settings × 5 planners,
    // and the 4 baselines at team sizes 1 and 5; its other points are the paper's), 21 beyond it
    // (6 planners and the clairvoyant reference × 3 trajectories), and the ablation: 8 changes ×
    // 6 settings plus robust with narrow cameras on 3 trajectories.
    assert_eq!(runs.lines().count(), 1 + (19 + 58 + 21 + 48 + 3) * 2);
    check_regime(&dir, &runs, &report);
    assert!(
        runs.lines()
            .any(|l| l.starts_with("random,published,") && l.ends_with(&format!(",{}", published["random_samples"])))
    );

    // Beyond the paper: the tables with the safety columns, and the report's second part.
    for f in ["beyond.csv", "ablation.csv"] {
        let h = header(&dir.join(f));
        for col in SAFETY_COLUMNS {
            assert!(h.iter().any(|c| c == col), "{f} lacks {col}");
        }
    }
    for needle in
        ["# Part 2: beyond the paper", "## Targets", "## Ablation of `robust`", "safety layer", "never beaten"]
    {
        assert!(report.contains(needle), "report.md lacks '{needle}'");
    }
    check_clairvoyant_ratios(&dir, &runs);
}

/// beyond.csv's `clairvoyant_ratio` of every planner against an independent computation from
/// runs.csv: its mean error over the seeds divided by the clairvoyant reference's.
fn check_clairvoyant_ratios(dir: &Path, runs: &str) {
    let mut lines = runs.lines();
    let h: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |name: &str| h.iter().position(|c| *c == name).unwrap();
    let (m, v, t, e) = (col("planner"), col("variant"), col("trajectory"), col("mean_error_m"));
    let mean = |method: &str, traj: &str| {
        let xs: Vec<f64> = runs
            .lines()
            .skip(1)
            .map(|l| l.split(',').collect::<Vec<_>>())
            .filter(|f| f[m] == method && f[v] == "default" && f[t] == traj)
            .map(|f| f[e].parse::<f64>().unwrap())
            .collect();
        assert!(!xs.is_empty(), "no runs of {method} on {traj}");
        xs.iter().sum::<f64>() / xs.len() as f64
    };
    let beyond = std::fs::read_to_string(dir.join("beyond.csv")).unwrap();
    let bh: Vec<&str> = beyond.lines().next().unwrap().split(',').collect();
    let bcol = |name: &str| bh.iter().position(|c| *c == name).unwrap();
    let (bm, bt, br) = (bcol("planner"), bcol("trajectory"), bcol("clairvoyant_ratio"));
    let mut checked = 0;
    for line in beyond.lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        let expected = mean(f[bm], f[bt]) / mean("clairvoyant", f[bt]);
        let got: f64 = f[br].parse().unwrap();
        assert!((got - expected).abs() <= 1e-5 * expected, "{} on {}: {got} vs {expected}", f[bm], f[bt]);
        checked += 1;
    }
    assert_eq!(checked, 21, "every planner and the reference on 3 trajectories");
}

/// The regime study's table against an independent computation from `runs.csv`: at each
/// point, the mean error of ours and of each baseline, the best baseline, the margin and the
/// lost-target counts; and the figure and the report's section exist.
fn check_regime(dir: &Path, runs: &str, report: &str) {
    let mut lines = runs.lines();
    let h: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |name: &str| h.iter().position(|c| *c == name).unwrap_or_else(|| panic!("runs.csv lacks {name}"));
    let (m, v, t, n, hz, e, lost) = (
        col("planner"),
        col("variant"),
        col("trajectory"),
        col("quadrotors"),
        col("horizon"),
        col("mean_error_m"),
        col("lost_target"),
    );
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    let mut reader = csv::Reader::from_path(dir.join("regime.csv")).unwrap();
    let rh = reader.headers().unwrap().clone();
    let rc = |name: &str| rh.iter().position(|c| c == name).unwrap_or_else(|| panic!("regime.csv lacks {name}"));
    let records: Vec<csv::StringRecord> = reader.records().map(Result::unwrap).collect();
    // 4 + 3 + 3 + 3 + 3 + 2 + 3 points on the seven axes.
    assert_eq!(records.len(), 21);
    assert_eq!(records.iter().filter(|r| &r[rc("base")] == "true").count(), 7);
    for r in &records {
        let at = |method: &str| -> Vec<&Vec<&str>> {
            rows.iter()
                .filter(|x| {
                    x[m] == method
                        && x[v] == &r[rc("variant")]
                        && x[t] == &r[rc("trajectory")]
                        && x[n] == &r[rc("quadrotors")]
                        && x[hz] == "2"
                })
                .collect()
        };
        let mean = |xs: &[&Vec<&str>]| xs.iter().map(|x| x[e].parse::<f64>().unwrap()).sum::<f64>() / xs.len() as f64;
        let ours = at("hausman2016");
        assert_eq!(ours.len(), 2, "{:?}", r);
        let bases: Vec<(&str, f64)> =
            ["level-based", "lattice", "random", "no-occlusion"].map(|b| (b, mean(&at(b)))).to_vec();
        let best = bases.iter().min_by(|a, b| a.1.total_cmp(&b.1)).unwrap();
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-5 * b.abs();
        let got = |name: &str| r[rc(name)].parse::<f64>().unwrap();
        assert!(close(got("hausman2016_error_m"), mean(&ours)), "{r:?}");
        assert_eq!(&r[rc("best")], best.0, "{r:?}");
        assert!(close(got("margin"), best.1 / mean(&ours)), "{r:?}");
        let lost_of = |xs: &[&Vec<&str>]| xs.iter().filter(|x| x[lost] == "1").count().to_string();
        assert_eq!(&r[rc("hausman2016_lost")], lost_of(&ours), "{r:?}");
        // Two seeds are too few for a verdict.
        assert_eq!(&r[rc("verdict")], "not-resolved", "{r:?}");
    }
    let png = std::fs::read(dir.join("regime.png")).unwrap();
    assert_eq!(&png[1..4], b"PNG");
    assert!(std::fs::read_to_string(dir.join("regime.svg")).unwrap().contains("<svg"));
    assert!(report.contains("## Where the paper's margin holds (regime study)") && report.contains("regime.png"));
}

/// The columns the safety tables must have (the list and more).
const SAFETY_COLUMNS: [&str; 12] = [
    "planner",
    "case",
    "clairvoyant_ratio",
    "rmse_bound_ratio",
    "runs",
    "lost_runs",
    "collisions",
    "min_separation_m",
    "min_clearance_m",
    "safety_share",
    "mean_error_m_mean",
    "mean_error_m_ci95",
];

#[test]
fn small_stress_set_writes_its_tables() {
    let dir = temp_dir("stress");
    let out = occtrack(&["stress", "--runs", "1", "--steps", "20", "--no-timing", "--out", dir.to_str().unwrap()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let h = header(&dir.join("stress.csv"));
    for col in SAFETY_COLUMNS {
        assert!(h.iter().any(|c| c == col), "stress.csv lacks {col}");
    }
    let table = std::fs::read_to_string(dir.join("stress.csv")).unwrap();
    // 10 (case, trajectory) settings × (6 planners and the clairvoyant reference).
    assert_eq!(table.lines().count(), 1 + 10 * 7);
    let md = std::fs::read_to_string(dir.join("stress.md")).unwrap();
    assert!(md.contains("robust is never beaten"), "stress.md lacks the verdict");
    for case in [
        "model-mismatch",
        "horizon-10",
        "five-quadrotors",
        "fast-target",
        "long-episode",
        "two-cameras",
        "narrow-fov",
        "lagging-robots",
    ] {
        assert!(md.contains(&format!("## {case}")), "stress.md lacks {case}");
    }
    // The long case runs 7.5 × the steps.
    let runs = std::fs::read_to_string(dir.join("runs.csv")).unwrap();
    let hr: Vec<&str> = runs.lines().next().unwrap().split(',').collect();
    let steps = hr.iter().position(|c| *c == "steps").unwrap();
    let long = runs.lines().find(|l| l.contains("stress:long-episode")).unwrap();
    assert_eq!(long.split(',').nth(steps), Some("150"));
}

/// Complete lines of a study's journal (the header included), 0 when it does not exist yet.
fn journal_lines(partial: &Path) -> usize {
    std::fs::read_to_string(partial.join("journal.jsonl")).map_or(0, |t| t.matches('\n').count())
}

/// Starts `occtrack args`, waits until its journal holds more than `after` complete lines,
/// stops it with `signal` ("KILL": a killed machine; "INT": Ctrl-C) and returns the lines then.
fn interrupt(args: &[&str], partial: &Path, after: usize, signal: &str) -> usize {
    let mut child = Command::new(env!("CARGO_BIN_EXE_occtrack"))
        .args(args)
        .stderr(std::process::Stdio::null())
        .spawn()
        .expect("start occtrack");
    let start = std::time::Instant::now();
    while journal_lines(partial) <= after {
        assert!(child.try_wait().unwrap().is_none(), "the study ended before it could be interrupted");
        assert!(start.elapsed().as_secs() < 600, "no run finished in 10 minutes");
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    let status = Command::new("kill").args([&format!("-{signal}"), &child.id().to_string()]).status().unwrap();
    assert!(status.success());
    let exit = child.wait().unwrap();
    assert!(!exit.success(), "the study was stopped by SIG{signal}");
    journal_lines(partial)
}

#[test]
fn an_interrupted_study_continues_to_the_same_bytes() {
    // The same seeds give the same bytes; a study killed twice (a killed machine, then Ctrl-C)
    // and started again with the same command gives the bytes of an uninterrupted one.
    let (a, b) = (temp_dir("det-a"), temp_dir("det-b"));
    let args = |d: &Path| -> Vec<String> {
        ["paper", "--runs", "2", "--steps", "30", "--no-timing", "--out", d.to_str().unwrap()]
            .map(str::to_owned)
            .to_vec()
    };
    let a_args = args(&a);
    let out = occtrack(&a_args.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let total = std::fs::read_to_string(a.join("runs.csv")).unwrap().lines().count() - 1;

    let b_args = args(&b);
    let b_args: Vec<&str> = b_args.iter().map(String::as_str).collect();
    let partial = b.with_file_name(format!(".{}.partial", b.file_name().unwrap().to_string_lossy()));
    let first = interrupt(&b_args, &partial, 10, "KILL");
    let second = interrupt(&b_args, &partial, first + 10, "INT");
    // Guards against a vacuous pass: both interruptions came mid-study, after runs of their own.
    assert!(first > 10 && second > first && second < total, "{first} {second} of {total}");
    assert!(!b.exists(), "no output folder before the study is complete");
    let out = occtrack(&b_args);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success() && stderr.contains("continuing from the journal"), "{stderr}");
    assert!(!partial.exists(), "the staging folder became the output");

    let mut names: Vec<String> =
        std::fs::read_dir(&a).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
    names.sort();
    let mut b_names: Vec<String> =
        std::fs::read_dir(&b).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
    b_names.sort();
    assert_eq!(names, b_names, "the same files (no journal left behind)");
    for f in &names {
        assert_eq!(std::fs::read(a.join(f)).unwrap(), std::fs::read(b.join(f)).unwrap(), "{f} differs");
    }

    // Another study in the same staging folder is refused, naming it; --force replaces it.
    let c = temp_dir("det-c");
    let c_partial = c.with_file_name(format!(".{}.partial", c.file_name().unwrap().to_string_lossy()));
    let c_args = args(&c);
    let c_args: Vec<&str> = c_args.iter().map(String::as_str).collect();
    interrupt(&c_args, &c_partial, 3, "KILL");
    let mut other = c_args.clone();
    other[4] = "20";
    let out = occtrack(&other);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && stderr.contains("interrupted study of other options"), "{stderr}");
    assert!(stderr.contains(&*c_partial.file_name().unwrap().to_string_lossy()), "{stderr}");
    other.push("--force");
    let out = occtrack(&other);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success() && stderr.contains("replaced"), "{stderr}");
    assert!(c.join("report.md").exists() && !c_partial.exists());
}

#[test]
fn shards_merged_write_the_bytes_of_the_whole_study() {
    let (whole, s1, s2, merged) = (temp_dir("sh-whole"), temp_dir("sh-1"), temp_dir("sh-2"), temp_dir("sh-m"));
    let study = |out: &Path, extra: &[&str]| {
        let args = ["paper", "--runs", "1", "--steps", "6", "--no-timing", "--out", out.to_str().unwrap()];
        let o = occtrack(&[&args[..], extra].concat());
        assert!(o.status.success(), "{extra:?}: {}", String::from_utf8_lossy(&o.stderr));
        o
    };
    study(&whole, &[]);
    study(&s1, &["--shard", "1/2"]);
    study(&s2, &["--shard", "2/2"]);
    // A shard's folder is its journal: no report yet.
    assert!(s1.join("journal.jsonl").exists() && !s1.join("report.md").exists());
    let o = study(&merged, &["--merge", &format!("{},{}", s1.display(), s2.display())]);
    let total = std::fs::read_to_string(whole.join("runs.csv")).unwrap().lines().count() - 1;
    assert!(String::from_utf8_lossy(&o.stderr).contains(&format!("merged {total} runs from 2 folders")));
    let names = |d: &Path| {
        let mut v: Vec<String> =
            std::fs::read_dir(d).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
        v.sort();
        v
    };
    assert_eq!(names(&whole), names(&merged));
    for f in names(&whole) {
        assert_eq!(std::fs::read(whole.join(&f)).unwrap(), std::fs::read(merged.join(&f)).unwrap(), "{f} differs");
    }
    // Shards of other options are refused, naming what to give.
    let other = temp_dir("sh-other");
    let args = ["paper", "--runs", "1", "--steps", "7", "--no-timing", "--out", other.to_str().unwrap()];
    let o = occtrack(&[&args[..], &["--merge", s1.to_str().unwrap()]].concat());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && e.contains("options the shards ran with"), "{e}");
    // A failed merge leaves nothing behind: neither the folder nor its staging folder.
    let partial = |d: &Path| d.with_file_name(format!(".{}.partial", d.file_name().unwrap().to_string_lossy()));
    assert!(!other.exists() && !partial(&other).exists(), "a failed merge left {}", partial(&other).display());
    // Nor does a folder that is not a shard's, and the error names it.
    let missing = temp_dir("sh-missing");
    let o = occtrack(&[&args[..], &["--merge", missing.to_str().unwrap()]].concat());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && e.contains("not the output folder of a --shard run") && e.contains("sh-missing"),
        "{e}"
    );
    assert!(!partial(&other).exists());
}

#[test]
fn bad_options_are_clear_errors() {
    let d = temp_dir("bad");
    for (args, needle) in [
        (vec!["paper", "--runs", "0", "--out", d.to_str().unwrap()], "--runs"),
        (vec!["paper", "--steps", "0", "--out", d.to_str().unwrap()], "--steps"),
        (vec!["paper", "--config", "/nonexistent.toml", "--out", d.to_str().unwrap()], "scenario file"),
    ] {
        let out = occtrack(&args);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success() && !stderr.contains("panicked") && stderr.contains(needle), "{stderr}");
    }
}

#[test]
fn one_run_gives_no_interval_and_no_verdict_from_statistics() {
    // With one seed there is no confidence interval: it is written as n/a (CSV: empty), and
    // no verdict is drawn from it (the bad-input issue found "holds" from "NaN ± NaN m").
    let dir = temp_dir("one-run");
    let out = occtrack(&["paper", "--runs", "1", "--steps", "10", "--no-timing", "--out", dir.to_str().unwrap()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    for entry in std::fs::read_dir(&dir).unwrap() {
        let p = entry.unwrap().path();
        if matches!(p.extension().and_then(|e| e.to_str()), Some("md" | "csv" | "json")) {
            let text = std::fs::read_to_string(&p).unwrap();
            for bad in ["NaN", "nan", "inf"] {
                assert!(!text.contains(bad), "{} contains {bad}", p.display());
            }
        }
    }
    let report = std::fs::read_to_string(dir.join("report.md")).unwrap();
    let verdicts: Vec<&str> = report.lines().filter(|l| l.starts_with("| ") && l.contains("**")).collect();
    assert!(verdicts.len() > 10, "{report}");
    for line in &verdicts {
        // Only counts (collisions, lost runs) can decide with one run.
        let from_counts = line.contains("collisions") || line.contains("never loses");
        assert!(from_counts || line.contains("**not available"), "a verdict from one run: {line}");
    }
    assert!(report.contains("± n/a"));
}

#[test]
fn small_team_size_study_writes_its_outputs() {
    let dir = temp_dir("scaling");
    let out =
        occtrack(&["scaling", "--runs", "2", "--steps", "6", "--sizes", "1,3,10", "--out", dir.to_str().unwrap()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    for f in ["scaling.md", "scaling.csv", "scaling.png", "scaling.svg", "runs.csv"] {
        assert!(dir.join(f).is_file(), "{f} missing");
    }
    let csv = std::fs::read_to_string(dir.join("scaling.csv")).unwrap();
    // Two planners × three sizes, each with its step times and pair counts.
    assert_eq!(csv.lines().count(), 1 + 6);
    let h: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    let col = |name: &str| h.iter().position(|c| *c == name).unwrap();
    for line in csv.lines().skip(1) {
        let c: Vec<&str> = line.split(',').collect();
        assert!(c[col("step_p50_ms")].parse::<f64>().unwrap() > 0.0, "{line}");
        let (kept, all): (f64, f64) =
            (c[col("pairs_considered")].parse().unwrap(), c[col("all_pairs")].parse().unwrap());
        assert!(kept > 0.0 && kept <= all, "{line}");
    }
    assert!(std::fs::read_to_string(dir.join("scaling.md")).unwrap().contains("p = "));
    let bad = occtrack(&["scaling", "--sizes", "0,3", "--out", dir.join("x").to_str().unwrap()]);
    assert!(!bad.status.success() && String::from_utf8_lossy(&bad.stderr).contains("--sizes"));
}

#[test]
fn sample_counts_set_by_the_scenario_are_used_without_calibration() {
    let dir = temp_dir("fixed-samples");
    let cfg = dir.with_extension("toml");
    std::fs::write(&cfg, "[baselines]\nrandom_samples = 11\nlattice_samples = 13\n").unwrap();
    let out = occtrack(&[
        "paper",
        "--runs",
        "1",
        "--steps",
        "10",
        "--no-timing",
        "--config",
        cfg.to_str().unwrap(),
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let cal: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("calibration.json")).unwrap()).unwrap();
    assert_eq!(cal, serde_json::json!([]));
    let report = std::fs::read_to_string(dir.join("report.md")).unwrap();
    assert!(report.contains("11 samples (random), 13 samples (lattice) per step, as the scenario sets them"));
    // Every sampling run used the scenario's count.
    let runs = std::fs::read_to_string(dir.join("runs.csv")).unwrap();
    let mut lines = runs.lines();
    let h: Vec<&str> = lines.next().unwrap().split(',').collect();
    let (m, samples) =
        (h.iter().position(|c| *c == "planner").unwrap(), h.iter().position(|c| *c == "samples").unwrap());
    let mut seen = 0;
    for l in lines {
        let f: Vec<&str> = l.split(',').collect();
        match f[m] {
            "random" => assert_eq!(f[samples], "11", "{l}"),
            "lattice" => assert_eq!(f[samples], "13", "{l}"),
            _ => continue,
        }
        seen += 1;
    }
    assert!(seen > 20, "{seen} sampling runs");
}
