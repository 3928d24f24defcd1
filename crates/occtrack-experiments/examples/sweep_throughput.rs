//! Time target of `occtrack sweep` (MODEL.md §16, "Time targets"): a 100-cell sweep against the same episodes
//! run by the study engine of `occtrack paper` (`run_study`), on this machine's cores.
//!
//! ```text
//! cargo run --release -p occtrack-experiments --example sweep_throughput -- [RUNS] [STEPS] [OUT]
//! ```
//!
//! The grid: `team.count` ∈ {1, 2, 3, 4} × `planner.horizon` ∈ {1, …, 5} × the planners hausman2016,
//! no-occlusion, robust, random and lattice, on the figure eight with the defaults: 100 cells,
//! RUNS seeds each (default 10), STEPS steps (default 400). The sampling baselines get fixed
//! sample counts, so neither engine calibrates and both run exactly the same episodes; the
//! example checks that every run's mean error, maximum error and collision count agree bit for
//! bit before it reports the ratio.
//! Both run without wall-time recording. OUT (default a folder in the system's temporary
//! directory, emptied first) receives the sweep.

use std::path::PathBuf;
use std::time::Instant;

use occtrack_core::Scenario;
use occtrack_experiments::{
    Axis, CalibrationMode, Config, StudyDef, StudyOptions, SweepSpec, Variant, run_study, run_sweep,
};
use occtrack_planning::PlannerKind;
use occtrack_sim::TrajectoryName;

const TEAMS: [usize; 4] = [1, 2, 3, 4];
const HORIZONS: [usize; 5] = [1, 2, 3, 4, 5];
const PLANNERS: [PlannerKind; 5] = [
    PlannerKind::Hausman2016,
    PlannerKind::NoOcclusion,
    PlannerKind::Robust,
    PlannerKind::Random,
    PlannerKind::Lattice,
];

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let runs: usize = args.first().map_or(Ok(10), |a| a.parse())?;
    let steps: usize = args.get(1).map_or(Ok(400), |a| a.parse())?;
    let out = args.get(2).map_or_else(|| std::env::temp_dir().join("occtrack-sweep-throughput"), PathBuf::from);
    let mut base = Scenario::default();
    base.simulation.steps = steps;
    // Fixed counts (of the order a calibration gives), so that no engine calibrates.
    base.baselines.random_samples = 150;
    base.baselines.lattice_samples = 150;

    let spec = SweepSpec {
        base: base.clone(),
        axes: vec![
            Axis { key: "team.count".into(), values: TEAMS.map(|n| n.to_string()).to_vec() },
            Axis { key: "planner.horizon".into(), values: HORIZONS.map(|h| h.to_string()).to_vec() },
        ],
        planners: PLANNERS.to_vec(),
        runs,
        timing: false,
    };
    let groups: Vec<(String, Config)> = TEAMS
        .iter()
        .flat_map(|&n| {
            HORIZONS.iter().flat_map(move |&h| {
                PLANNERS.map(|m| {
                    (format!("{m} n={n} h={h}"), Config::new(m, TrajectoryName::FigureEight, n, h, Variant::Default))
                })
            })
        })
        .collect();
    println!("{} cells × {runs} seeds × {steps} steps", groups.len());

    if out.exists() {
        std::fs::remove_dir_all(&out)?;
    }
    let t = Instant::now();
    let swept = run_sweep(&spec, &out, None, 0, &|_, _| {}, None)?;
    let sweep_s = t.elapsed().as_secs_f64();
    println!("sweep: {} runs in {sweep_s:.1} s", swept.ran);

    let options = StudyOptions { runs, steps, jobs: 0, calibration: CalibrationMode::Work, base, shard: None };
    let studies = vec![StudyDef { id: "throughput".into(), title: "throughput".into(), groups }];
    let t = Instant::now();
    let study = run_study(studies, options, None, &|_| {})?;
    let study_s = t.elapsed().as_secs_f64();
    println!("study engine: {} runs in {study_s:.1} s", study.runs.values().map(Vec::len).sum::<usize>());

    // The same episodes: every run's mean error, maximum error and collision count in
    // `sweep.csv` (shortest round-trip numbers, so they parse back to the same bits) equal the
    // study engine's run of the same configuration and seed.
    let table = std::fs::read_to_string(out.join("sweep.csv"))?;
    let mut lines = table.lines();
    let head: Vec<&str> = lines.next().ok_or("empty sweep.csv")?.split(',').collect();
    let col = |name: &str| head.iter().position(|c| *c == name).ok_or(format!("sweep.csv lacks {name}"));
    let (cn, ch, cp, cs) = (col("team.count")?, col("planner.horizon")?, col("planner")?, col("seed")?);
    let (ce, cm, cc) = (col("mean_error_m")?, col("max_error_m")?, col("collisions")?);
    let mut compared = 0;
    for line in lines {
        let f: Vec<&str> = line.split(',').collect();
        let method: PlannerKind = f[cp].parse().map_err(|e| format!("{e:?}"))?;
        let cfg = Config::new(method, TrajectoryName::FigureEight, f[cn].parse()?, f[ch].parse()?, Variant::Default);
        let seed: u64 = f[cs].parse()?;
        let run = study.runs_of(&cfg).iter().find(|r| r.seed == seed).ok_or(format!("no study run for {line}"))?;
        let s = &run.summary;
        let same = f[ce].parse::<f64>()?.to_bits() == s.mean_error_m.to_bits()
            && f[cm].parse::<f64>()?.to_bits() == s.max_error_m.to_bits()
            && f[cc].parse::<f64>()? == s.collisions as f64;
        if !same {
            return Err(format!("not the same episode: sweep {line} ≠ study {s:?}").into());
        }
        compared += 1;
    }
    if compared != 100 * runs {
        return Err(format!("compared {compared} runs, expected {}", 100 * runs).into());
    }
    println!("same episodes: {compared} runs agree bit for bit (mean error, max error, collisions)");
    println!("sweep / study engine = {:.3} (target ≤ 1.5)", sweep_s / study_s);
    Ok(())
}
