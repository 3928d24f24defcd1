//! Where the binary writes: output folders written in full or not at all, no overwriting
//! of a folder without `--force` (and never of one occtrack did not write), and stdout that
//! survives a closed pipe or a full disk. Regression tests of the bad-input issue.

use std::path::PathBuf;
use std::process::{Command, Output, Stdio};

fn occtrack(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_occtrack")).args(args).env("RUST_BACKTRACE", "0").output().expect("run occtrack")
}

fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("occtrack-io-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

fn files(dir: &std::path::Path) -> Vec<String> {
    let mut v: Vec<String> =
        std::fs::read_dir(dir).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
    v.sort();
    v
}

#[test]
fn output_folder_is_replaced_only_with_force_and_only_if_occtrack_wrote_it() {
    let root = temp_dir("out");
    let out = root.join("run");
    let o = out.to_str().unwrap();
    let run = |extra: &[&str]| occtrack(&[&["run", "--steps", "3", "--no-timing", "--out", o], extra].concat());
    assert!(run(&[]).status.success());
    assert_eq!(files(&out), [".occtrack-output", "measurements.csv", "run.png", "steps.csv", "summary.json"]);
    let first = std::fs::read(out.join("summary.json")).unwrap();
    // A second run into it is refused, naming the flag that allows it.
    let again = run(&["--seed", "5"]);
    assert!(!again.status.success() && stderr(&again).contains("--force"), "{}", stderr(&again));
    assert_eq!(std::fs::read(out.join("summary.json")).unwrap(), first, "the refused run changed the folder");
    // With --force the folder is replaced as a whole: a stray file of the old run is gone.
    std::fs::write(out.join("old-file.txt"), "from before").unwrap();
    let forced = run(&["--seed", "5", "--force"]);
    assert!(forced.status.success(), "{}", stderr(&forced));
    assert_eq!(files(&out), [".occtrack-output", "measurements.csv", "run.png", "steps.csv", "summary.json"]);
    assert_ne!(std::fs::read(out.join("summary.json")).unwrap(), first);
    // A folder occtrack did not write is never touched, even with --force.
    let foreign = root.join("mine");
    std::fs::create_dir_all(&foreign).unwrap();
    std::fs::write(foreign.join("thesis.tex"), "precious").unwrap();
    let refused = occtrack(&["run", "--steps", "3", "--force", "--out", foreign.to_str().unwrap()]);
    assert!(!refused.status.success() && stderr(&refused).contains("does not hold an occtrack output"));
    assert_eq!(files(&foreign), ["thesis.tex"]);
    // An empty folder is used as is.
    let empty = root.join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    assert!(occtrack(&["run", "--steps", "3", "--out", empty.to_str().unwrap()]).status.success());
    assert!(empty.join("steps.csv").is_file());
    // Nothing is left beside the outputs (no staging folders).
    assert_eq!(files(&root), ["empty", "mine", "run"]);
}

#[test]
fn a_failed_run_leaves_no_output_folder() {
    let root = temp_dir("failed");
    let cfg = root.join("s.toml");
    std::fs::write(&cfg, "[world]\ndt = 1e12\n").unwrap();
    let out = root.join("o");
    let o = occtrack(&["run", "--config", cfg.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert!(!o.status.success() && stderr(&o).contains("world.dt"), "{}", stderr(&o));
    assert!(!out.exists());
    // A trajectory file that fails to parse is found before the output folder is made.
    let csv = root.join("t.csv");
    std::fs::write(&csv, "t,x,y\n0,0,0\n0,1,1\n").unwrap();
    let o = occtrack(&["run", "--trajectory-csv", csv.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert!(!o.status.success() && stderr(&o).contains("line 3"), "{}", stderr(&o));
    assert_eq!(files(&root), ["s.toml", "t.csv"]);
}

#[test]
fn a_full_disk_is_a_clear_error_and_a_closed_pipe_a_quiet_exit() {
    if !std::path::Path::new("/dev/full").exists() {
        return;
    }
    let scene = temp_dir("stdout").join("s.json");
    std::fs::write(&scene, r#"{"quadrotors": [[0, 0, 2], [1, 0, 1]], "target": [0, 0]}"#).unwrap();
    let scene = scene.to_str().unwrap();
    for args in [vec!["defaults"], vec!["visibility", "--scene", scene]] {
        let o = Command::new(env!("CARGO_BIN_EXE_occtrack"))
            .args(&args)
            .stdout(std::fs::File::create("/dev/full").unwrap())
            .output()
            .unwrap();
        assert_eq!(o.status.code(), Some(1), "{args:?}: {}", stderr(&o));
        assert!(stderr(&o).contains("cannot write to standard output") && !stderr(&o).contains("panicked"));
        // A reader that stops after the first byte: the program ends quietly, status 0.
        let mut child = Command::new(env!("CARGO_BIN_EXE_occtrack"))
            .args(&args)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        drop(child.stdout.take());
        let o = child.wait_with_output().unwrap();
        assert_eq!(o.status.code(), Some(0), "{args:?}: {}", stderr(&o));
        assert!(stderr(&o).is_empty(), "{args:?}: {}", stderr(&o));
    }
}

#[test]
fn negative_numbers_are_errors_of_their_flag() {
    let d = temp_dir("neg");
    for flag in ["--seed", "--quadrotors", "--horizon", "--steps"] {
        let o = occtrack(&["run", flag, "-1", "--out", d.join("o").to_str().unwrap()]);
        assert!(!o.status.success() && stderr(&o).contains(flag), "{flag}: {}", stderr(&o));
    }
    let o = occtrack(&["run", "--quadrotors", "500", "--out", d.join("o").to_str().unwrap()]);
    assert!(stderr(&o).contains("--quadrotors") && stderr(&o).contains("team.count"), "{}", stderr(&o));
}

#[test]
fn scenes_with_a_byte_order_mark_or_wrong_arrays() {
    let d = temp_dir("scene");
    let bom = d.join("bom.json");
    std::fs::write(&bom, "\u{feff}{\"quadrotors\": [[0, 0, 2]], \"target\": [0, 0]}").unwrap();
    assert!(occtrack(&["visibility", "--scene", bom.to_str().unwrap()]).status.success());
    for (text, needle) in [
        (r#"{"quadrotors": [[0, 0, 2, 1]], "target": [0, 0]}"#, "exactly 3"),
        (r#"{"quadrotors": [[0, 0, 2]], "target": [0]}"#, "exactly 2"),
        (r#"{"quadrotors": [[1e300, 0, 2]], "target": [0, 0]}"#, "quadrotors[0][0]"),
        // A value of the wrong type: the field's path and the type in words.
        (r#"{"quadrotors": [[0, 0, 2], [0, 1, "a"]], "target": [0, 0]}"#, "quadrotors[1][2]: invalid type: string"),
        (r#"{"quadrotors": [[0, 0, 2]], "target": [0, true]}"#, "expected a number such as 0.5"),
        (r#"{"quadrotors": 3, "target": [0, 0]}"#, "quadrotors: invalid type: integer `3`, expected a list"),
    ] {
        let p = d.join("s.json");
        std::fs::write(&p, text).unwrap();
        let o = occtrack(&["visibility", "--scene", p.to_str().unwrap()]);
        assert!(!o.status.success() && stderr(&o).contains(needle), "{text}: {}", stderr(&o));
    }
}

#[test]
fn an_interrupted_run_leaves_nothing_behind() {
    let root = temp_dir("interrupt");
    let out = root.join("o");
    let child = Command::new(env!("CARGO_BIN_EXE_occtrack"))
        .args(["run", "--steps", "200000", "--out", out.to_str().unwrap()])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Wait until the staging folder exists (the run is under way), then press Ctrl-C.
    let start = std::time::Instant::now();
    while files(&root).is_empty() && start.elapsed() < std::time::Duration::from_secs(20) {
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    assert!(!files(&root).is_empty(), "the run never started writing");
    let signal = Command::new("kill").args(["-INT", &child.id().to_string()]).status().unwrap();
    assert!(signal.success());
    let o = child.wait_with_output().unwrap();
    assert_eq!(o.status.code(), Some(130), "{}", stderr(&o));
    assert!(files(&root).is_empty(), "left behind: {:?}", files(&root));
}

#[test]
fn endless_inputs_are_refused_at_once_naming_the_file() {
    // /dev/zero never ends: every input is read with a bound and refused past it.
    let root = temp_dir("endless");
    let o = root.join("out");
    let cases: [(&[&str], &str); 3] = [
        (&["run", "--config", "/dev/zero", "--out", o.to_str().unwrap()], "/dev/zero"),
        (&["visibility", "--scene", "/dev/zero"], "/dev/zero"),
        (&["plan", "--request", "/dev/zero"], "/dev/zero"),
    ];
    for (args, needle) in cases {
        let out = occtrack(args);
        let e = stderr(&out);
        assert!(!out.status.success() && e.contains(needle) && e.contains("MiB") && !e.contains("panicked"), "{e}");
    }
    assert!(!o.exists());
}

#[test]
fn more_jobs_than_cores_use_one_worker_per_core_with_a_note() {
    let root = temp_dir("jobs");
    let o = root.join("out");
    let out = occtrack(&[
        "paper",
        "--jobs",
        "10000",
        "--runs",
        "1",
        "--steps",
        "2",
        "--no-timing",
        "--out",
        o.to_str().unwrap(),
    ]);
    let e = stderr(&out);
    assert!(out.status.success() && e.contains("--jobs 10000") && e.contains("one per core"), "{e}");
}

#[test]
fn long_work_reports_progress_in_lines_when_stderr_is_not_a_terminal() {
    // stderr is a pipe here: no bar, but lines (one per update with the interval at 0 s) that
    // say how far it is and how long it has run.
    let root = temp_dir("progress");
    let out = root.join("c");
    let o = Command::new(env!("CARGO_BIN_EXE_occtrack"))
        .args(["comm", "--sizes", "3", "--drops", "0", "--delays", "0", "--runs", "2", "--steps", "20", "--no-timing"])
        .arg("--out")
        .arg(&out)
        .env("OCCTRACK_PROGRESS_S", "0")
        .output()
        .expect("run occtrack");
    assert!(o.status.success(), "{}", stderr(&o));
    let lines: Vec<String> =
        stderr(&o).lines().filter(|l| l.starts_with("communication study: ")).map(str::to_owned).collect();
    // Two seeds of one cell, of equal work: a line after the first (the last is the final
    // summary on stdout).
    assert_eq!(lines.len(), 1, "{}", stderr(&o));
    assert!(lines[0].starts_with("communication study: 50%, ") && lines[0].contains("elapsed"), "{lines:?}");
    // Without the variable, a short job prints no line (the default interval is 30 s), and
    // never a terminal's control characters.
    let o = occtrack(&["run", "--steps", "5", "--no-timing", "--out", root.join("r").to_str().unwrap()]);
    assert!(o.status.success() && !stderr(&o).contains('\r') && !stderr(&o).contains('\u{1b}'), "{}", stderr(&o));
}

#[test]
fn exit_statuses_are_the_documented_ones() {
    // README "Bad input, long runs, and where outputs go": 0 success, 1 an error the program
    // reports, 2 a command line that cannot be parsed (130, interrupted, is tested above).
    let root = temp_dir("status");
    let out = root.join("run");
    let o = out.to_str().unwrap();
    assert_eq!(occtrack(&["run", "--steps", "2", "--no-timing", "--out", o]).status.code(), Some(0));
    for args in [vec!["run", "--bogus"], vec!["run", "--steps", "-5", "--out", o], vec!["no-such-command"]] {
        let r = occtrack(&args);
        assert_eq!(r.status.code(), Some(2), "{args:?}: {}", stderr(&r));
    }
    let missing = root.join("missing.toml");
    let r = occtrack(&["run", "--config", missing.to_str().unwrap(), "--out", o, "--force"]);
    assert_eq!(r.status.code(), Some(1), "{}", stderr(&r));
    assert!(stderr(&r).contains("missing.toml"), "{}", stderr(&r));
}

#[test]
fn a_bag_folder_is_written_in_full_and_replaced_only_as_out_is() {
    let root = temp_dir("bag");
    let (out, bag) = (root.join("run"), root.join("flight"));
    let (o, b) = (out.to_str().unwrap(), bag.to_str().unwrap());
    let run =
        |extra: &[&str]| occtrack(&[&["run", "--steps", "4", "--no-timing", "--out", o, "--bag", b], extra].concat());
    let first = run(&[]);
    assert!(first.status.success(), "{}", stderr(&first));
    assert_eq!(files(&bag), [".occtrack-output", "flight_0.mcap", "metadata.yaml"]);
    assert!(stderr(&first).contains("bag: "), "{}", stderr(&first));
    // The bag replays to the run's estimates: the same cells of steps.csv, to the character.
    let replayed = root.join("replayed");
    let rep = occtrack(&["replay", "--bag", b, "--out", replayed.to_str().unwrap()]);
    assert!(rep.status.success(), "{}", stderr(&rep));
    let table = |p: PathBuf| -> Vec<std::collections::BTreeMap<String, String>> {
        let text = std::fs::read_to_string(p).unwrap();
        let mut lines = text.lines();
        let head: Vec<String> = lines.next().unwrap().split(',').map(String::from).collect();
        lines.map(|l| head.iter().cloned().zip(l.split(',').map(String::from)).collect()).collect()
    };
    let (ran, again) = (table(out.join("steps.csv")), table(replayed.join("steps.csv")));
    assert_eq!(ran.len(), again.len());
    for (a, b) in ran.iter().zip(&again) {
        for col in
            ["estimate_x_m", "estimate_y_m", "error_m", "target_trace", "q2_est_z_m", "q1_u_x_mps", "measurements"]
        {
            assert_eq!(a[col], b[col], "{col}");
        }
    }
    // A folder that is no bag: an error that says so.
    let nobag = root.join("nobag");
    std::fs::create_dir_all(&nobag).unwrap();
    let none = occtrack(&["replay", "--bag", nobag.to_str().unwrap(), "--out", root.join("r2").to_str().unwrap()]);
    assert!(!none.status.success() && stderr(&none).contains("no metadata.yaml and no .mcap"), "{}", stderr(&none));
    // Again without --force: refused, naming --bag's folder (the --out folder is checked first).
    let again =
        occtrack(&["run", "--steps", "4", "--no-timing", "--out", root.join("run2").to_str().unwrap(), "--bag", b]);
    assert!(!again.status.success());
    assert!(stderr(&again).contains("--bag") && stderr(&again).contains("--force"), "{}", stderr(&again));
    assert!(run(&["--force"]).status.success());
    // The bag cannot be the --out folder, nor a folder of someone else's files.
    let same = occtrack(&["run", "--steps", "2", "--out", o, "--bag", o, "--force"]);
    assert!(!same.status.success() && stderr(&same).contains("of its own"), "{}", stderr(&same));
    // … nor inside it, however spelt; and a replay cannot be written over its bag.
    let nested = occtrack(&["run", "--steps", "2", "--out", o, "--force", "--bag", &format!("{o}/./inner")]);
    assert!(!nested.status.success() && stderr(&nested).contains("overlap"), "{}", stderr(&nested));
    let over = occtrack(&["replay", "--bag", b, "--out", &format!("{b}/../flight"), "--force"]);
    assert!(!over.status.success() && stderr(&over).contains("overlap"), "{}", stderr(&over));
    assert!(bag.join("metadata.yaml").is_file(), "the bag survived");
    let foreign = root.join("foreign");
    std::fs::create_dir_all(&foreign).unwrap();
    std::fs::write(foreign.join("notes.txt"), "mine").unwrap();
    let refused = occtrack(&["run", "--steps", "2", "--out", o, "--force", "--bag", foreign.to_str().unwrap()]);
    assert!(!refused.status.success() && stderr(&refused).contains("--bag"), "{}", stderr(&refused));
    assert_eq!(files(&foreign), ["notes.txt"]);
    let _ = std::fs::remove_dir_all(&root);
}
