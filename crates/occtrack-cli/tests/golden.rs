//! The golden file: `steps.csv` of one short `occtrack run --no-timing`, committed in
//! `tests/golden/robust_steps.csv`, against the same run of this build. A change of behaviour
//! (model, planner, filter, safety layer, output format) shows here and must be accepted on
//! purpose by regenerating the file:
//!
//! ```text
//! OCCTRACK_BLESS=1 cargo test --release -p occtrack-cli --test golden
//! ```
//!
//! (then look at the diff of the CSV before committing it). The header, the row count and every
//! non-numeric cell (statuses, safety outcomes) must match exactly; numbers to 10⁻⁹ relative
//! (or absolute below 1): the same binary gives the same bytes on one machine (tested in
//! `run_cli.rs`), but linear-algebra kernels are chosen at run time by CPU feature (AVX-512,
//! AVX2, FMA), so another machine may round differently in the last bits.

use std::path::PathBuf;
use std::process::Command;

const ARGS: [&str; 9] = ["run", "--planner", "robust", "--steps", "25", "--seed", "11", "--no-timing", "--out"];

fn golden_path() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/golden/robust_steps.csv")
}

fn close(a: f64, b: f64) -> bool {
    a == b || (a - b).abs() <= 1e-9 * a.abs().max(b.abs()).max(1.0)
}

#[test]
fn steps_csv_matches_the_golden_file() {
    let dir = std::env::temp_dir().join(format!("occtrack-golden-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let out = Command::new(env!("CARGO_BIN_EXE_occtrack")).args(ARGS).arg(&dir).output().expect("run occtrack");
    assert!(out.status.success(), "stderr: {}", String::from_utf8_lossy(&out.stderr));
    let produced = std::fs::read_to_string(dir.join("steps.csv")).unwrap();
    let _ = std::fs::remove_dir_all(&dir);
    if std::env::var_os("OCCTRACK_BLESS").is_some() {
        std::fs::write(golden_path(), &produced).unwrap();
        eprintln!("wrote {}", golden_path().display());
        return;
    }
    let golden = std::fs::read_to_string(golden_path()).expect("the golden file (regenerate: see the module docs)");
    let (g, p): (Vec<&str>, Vec<&str>) = (golden.lines().collect(), produced.lines().collect());
    assert_eq!(g.len(), p.len(), "row count (regenerate on purpose: see the module docs)");
    assert_eq!(g[0], p[0], "header");
    let header: Vec<&str> = g[0].split(',').collect();
    let mut numbers = 0;
    for (row, (gl, pl)) in g.iter().zip(&p).enumerate().skip(1) {
        let (gc, pc): (Vec<&str>, Vec<&str>) = (gl.split(',').collect(), pl.split(',').collect());
        assert_eq!(gc.len(), pc.len(), "row {row}: cell count");
        for (c, (a, b)) in gc.iter().zip(&pc).enumerate() {
            let same = match (a.parse::<f64>(), b.parse::<f64>()) {
                (Ok(x), Ok(y)) => {
                    numbers += 1;
                    close(x, y)
                }
                _ => a == b,
            };
            assert!(
                same,
                "step row {row}, column {}: golden {a}, this build {b} (a change of behaviour: if it is \
                 intended, regenerate the golden file, see the module docs)",
                header[c]
            );
        }
    }
    // Not vacuous: 25 steps of a three-quadrotor team have thousands of numbers.
    assert!(numbers > 1000, "{numbers}");
}
