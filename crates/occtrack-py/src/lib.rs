//! `occtrack._occtrack`: the Python extension module (pyo3, abi3). The Python package
//! `occtrack` (python/occtrack) re-exports it with docstrings and type stubs.
//!
//! Every function validates its inputs with the library's own checks, so a bad setting raises
//! `occtrack.SettingsError` (a `ValueError`) whose message and `field` attribute name the
//! setting, as the command line does. Episodes and sweeps run with the GIL released; they check
//! for Ctrl-C every few steps and raise `KeyboardInterrupt`.

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};

use numpy::{PyArray1, PyArrayMethods};
use occtrack_core::Scenario;
use occtrack_core::error::SettingsError as RsSettingsError;
use occtrack_core::scene::{Scene, visibility_report};
use occtrack_experiments::{Axis, Shard, SweepSpec};
use occtrack_planning::{PlannerKind, build_planner};
use occtrack_sim::{FlightOptions, SimError, fly};
use pyo3::exceptions::{PyKeyboardInterrupt, PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;

pyo3::create_exception!(_occtrack, SettingsError, PyValueError, "A scenario setting is invalid; `field` names it.");

fn settings_err(py: Python<'_>, e: &RsSettingsError) -> PyErr {
    let err = SettingsError::new_err(e.to_string());
    let field = match e {
        RsSettingsError::Invalid { field, .. } => Some(field.clone()),
        RsSettingsError::Parse { .. } | RsSettingsError::Read { .. } => None,
    };
    let _ = err.value(py).setattr("field", field);
    err
}

fn json_to_py(py: Python<'_>, value: &impl serde::Serialize) -> PyResult<Py<PyAny>> {
    let text = serde_json::to_string(value).map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
    Ok(py.import("json")?.call_method1("loads", (text,))?.unbind())
}

/// A validated scenario: every setting of docs/MODEL.md, defaults where not given.
#[pyclass(name = "Scenario", module = "occtrack", frozen)]
struct PyScenario {
    inner: Scenario,
}

#[pymethods]
impl PyScenario {
    /// The default scenario.
    #[new]
    fn new() -> Self {
        Self { inner: Scenario::default() }
    }

    /// A scenario from TOML text (the format of `occtrack defaults`).
    #[staticmethod]
    fn from_toml(py: Python<'_>, text: &str) -> PyResult<Self> {
        Scenario::from_toml_str(text, None).map(|inner| Self { inner }).map_err(|e| settings_err(py, &e))
    }

    /// A scenario from a TOML file (a relative trajectory CSV is taken relative to it).
    #[staticmethod]
    fn from_file(py: Python<'_>, path: PathBuf) -> PyResult<Self> {
        Scenario::from_file(&path).map(|inner| Self { inner }).map_err(|e| settings_err(py, &e))
    }

    /// A scenario from a dict of sections, e.g. {"team": {"count": 5}}; missing settings take
    /// their defaults.
    #[staticmethod]
    fn from_dict(py: Python<'_>, settings: &Bound<'_, PyDict>) -> PyResult<Self> {
        // Through TOML, so that a parse error quotes the offending key as for a file.
        let text: String = py.import("json")?.call_method1("dumps", (settings,))?.extract()?;
        let json: serde_json::Value =
            serde_json::from_str(&text).map_err(|e| PyValueError::new_err(format!("settings: {e}")))?;
        let toml = toml::Value::try_from(json)
            .and_then(|v| toml::to_string(&v))
            .map_err(|e| PyValueError::new_err(format!("settings: not representable as TOML (a None?): {e}")))?;
        let s = Scenario::from_toml_str(&toml, Some("dict")).map_err(|e| settings_err(py, &e))?;
        Ok(Self { inner: s })
    }

    /// This scenario with one setting changed by its dotted key, e.g.
    /// `with_setting("sensor.fov_x_deg", 30)`.
    fn with_setting(&self, py: Python<'_>, key: &str, value: &Bound<'_, PyAny>) -> PyResult<Self> {
        let text: String = if value.is_instance_of::<pyo3::types::PyBool>() {
            if value.extract::<bool>()? { "true".into() } else { "false".into() }
        } else {
            value.str()?.extract()?
        };
        self.inner.with_setting(key, &text).map(|inner| Self { inner }).map_err(|e| settings_err(py, &e))
    }

    /// The scenario as TOML (every setting).
    fn to_toml(&self) -> String {
        self.inner.to_toml_string()
    }

    /// The scenario as a dict of sections.
    fn to_dict(&self, py: Python<'_>) -> PyResult<Py<PyAny>> {
        json_to_py(py, &self.inner)
    }

    fn __repr__(&self) -> String {
        format!(
            "Scenario(team.count={}, trajectory={:?}, steps={}, seed={})",
            self.inner.team.count, self.inner.trajectory.kind, self.inner.simulation.steps, self.inner.simulation.seed
        )
    }

    fn __eq__(&self, other: &Self) -> bool {
        self.inner == other.inner
    }
}

fn planner_kind(name: &str) -> PyResult<PlannerKind> {
    name.parse::<PlannerKind>().map_err(|e| PyValueError::new_err(format!("planner {name:?}: {e}")))
}

/// Polls Ctrl-C from a thread without the GIL.
struct Interrupt {
    flag: AtomicBool,
}

impl Interrupt {
    fn poll(&self) {
        if Python::attach(|py| py.check_signals()).is_err() {
            self.flag.store(true, Ordering::Relaxed);
        }
    }
}

/// Runs one closed-loop episode; returns a dict of NumPy arrays (one row per step) and the
/// summary (the `metrics` of `occtrack run`'s summary.json).
#[pyfunction(name = "run_episode")]
#[pyo3(signature = (scenario, planner = "robust", seed = None, steps = None, timing = true))]
fn run_episode_py(
    py: Python<'_>,
    scenario: &PyScenario,
    planner: &str,
    seed: Option<u64>,
    steps: Option<usize>,
    timing: bool,
) -> PyResult<Py<PyDict>> {
    let mut s = scenario.inner.clone();
    if let Some(seed) = seed {
        s.simulation.seed = seed;
    }
    if let Some(k) = steps {
        s.simulation.steps = k;
    }
    let s = s.validated().map_err(|e| settings_err(py, &e))?;
    let kind = planner_kind(planner)?;
    let interrupt = Interrupt { flag: AtomicBool::new(false) };
    let options = FlightOptions { timing, cancel: Some(&interrupt.flag), ..FlightOptions::default() };
    let start = std::time::Instant::now();
    let result = py.detach(|| {
        fly(&s, kind, options, |r| {
            if r.step % 16 == 15 {
                interrupt.poll();
            }
        })
    });
    let episode_seconds = start.elapsed().as_secs_f64();
    let (ep, _, _) = match result {
        Ok(flown) => flown,
        Err(SimError::Interrupted { step }) => {
            return Err(PyKeyboardInterrupt::new_err(format!("episode interrupted at step {step}")));
        }
        Err(e @ (SimError::Setup(_) | SimError::Trajectory(_) | SimError::Planner(_))) => {
            return Err(PyValueError::new_err(e.to_string()));
        }
        Err(e) => return Err(PyRuntimeError::new_err(format!("the episode failed: {e}"))),
    };
    let k = ep.records.len();
    let n = s.team.count;
    let d = PyDict::new(py);
    let col = |f: &dyn Fn(&occtrack_sim::StepRecord) -> f64| -> Vec<f64> { ep.records.iter().map(f).collect() };
    d.set_item("time", PyArray1::from_vec(py, col(&|r| r.time)))?;
    d.set_item("error", PyArray1::from_vec(py, col(&|r| r.error)))?;
    d.set_item("target_trace", PyArray1::from_vec(py, col(&|r| r.target_trace)))?;
    d.set_item("nees", PyArray1::from_vec(py, col(&|r| r.nees)))?;
    d.set_item("measurements", PyArray1::from_vec(py, col(&|r| r.measurements as f64)))?;
    d.set_item("lost", PyArray1::from_vec(py, ep.records.iter().map(|r| r.lost).collect::<Vec<bool>>()))?;
    let flat2 =
        |f: &dyn Fn(&occtrack_sim::StepRecord) -> [f64; 2]| -> Vec<f64> { ep.records.iter().flat_map(f).collect() };
    d.set_item("target", PyArray1::from_vec(py, flat2(&|r| [r.target.x, r.target.y])).reshape([k, 2])?)?;
    d.set_item("estimate", PyArray1::from_vec(py, flat2(&|r| [r.estimate.x, r.estimate.y])).reshape([k, 2])?)?;
    let flat3 = |f: &dyn Fn(&occtrack_sim::StepRecord) -> &[nalgebra::Vector3<f64>]| -> Vec<f64> {
        ep.records.iter().flat_map(|r| f(r).iter().flat_map(|v| [v.x, v.y, v.z])).collect()
    };
    d.set_item("quadrotors", PyArray1::from_vec(py, flat3(&|r| &r.quadrotors)).reshape([k, n, 3])?)?;
    d.set_item("quadrotor_estimates", PyArray1::from_vec(py, flat3(&|r| &r.quadrotor_estimates)).reshape([k, n, 3])?)?;
    d.set_item("controls", PyArray1::from_vec(py, flat3(&|r| &r.controls)).reshape([k, n, 3])?)?;
    d.set_item("summary", json_to_py(py, &ep.summary)?)?;
    // The Rust episode's own wall time: the bindings' overhead is the rest of the call.
    d.set_item("episode_seconds", episode_seconds)?;
    Ok(d.unbind())
}

/// One plan from a belief, as `occtrack plan`: `request` is the request of README "One plan"
/// ({"belief": {"mean": [...], "covariance": [[...]]}, "warm_start_mps": ..., "step": k}); the
/// scenario gives the cameras, sensor and planner settings (its team.count is taken from the
/// belief). Returns the response of `occtrack plan`.
#[pyfunction]
#[pyo3(signature = (scenario, request, planner = "robust", seed = 0))]
fn plan(
    py: Python<'_>,
    scenario: &PyScenario,
    request: &Bound<'_, PyDict>,
    planner: &str,
    seed: u64,
) -> PyResult<Py<PyAny>> {
    use occtrack_planning::oneshot::{PlanRequestInput, PlanResponse};
    let text: String = py.import("json")?.call_method1("dumps", (request,))?.extract()?;
    let bad = |e: &dyn std::fmt::Display| PyValueError::new_err(format!("request: {e}"));
    let req = PlanRequestInput::from_json_str(&text).map_err(|e| bad(&e))?;
    let n = req.quadrotors().map_err(|e| bad(&e))?;
    let belief = req.belief().map_err(|e| bad(&e))?;
    if req.controls.is_some() {
        return Err(bad(&"\"controls_mps\" is for evaluating the cost, not planning (the start is \"warm_start_mps\")"));
    }
    let mut s = scenario.inner.clone();
    if s.team.positions.as_ref().is_some_and(|p| p.len() != n) {
        return Err(bad(&format!("the belief has {n} quadrotors, the scenario lists other team.positions")));
    }
    s.team.count = n;
    let s = s.validated().map_err(|e| settings_err(py, &e))?;
    let kind = planner_kind(planner)?;
    let mut p = build_planner(kind, &s, n, seed).map_err(|e| PyValueError::new_err(e.to_string()))?;
    if let Some(w) = &req.warm_start {
        let layout = occtrack_planning::build_optimizer(kind, &s, n)
            .map_err(|e| bad(&format!("\"warm_start_mps\" is only used by a planner with a horizon cost: {e}")))?
            .decision();
        let z = PlanRequestInput::decision_vector("warm_start_mps", w, &layout, s.quadrotor.u_max).map_err(|e| bad(&e))?;
        p.set_warm_start(&z);
    }
    let out = py.detach(|| p.plan(&occtrack_planning::PlanRequest::new(&belief, req.step)));
    json_to_py(py, &PlanResponse::new(kind.name(), &out))
}

/// Signed distance and availability of every (observer, observed) pair of a team
/// configuration: `quadrotors` a list of [x, y, z], `target` [x, y].
#[pyfunction]
#[pyo3(signature = (scenario, quadrotors, target))]
fn visibility(
    py: Python<'_>,
    scenario: &PyScenario,
    quadrotors: Vec<[f64; 3]>,
    target: [f64; 2],
) -> PyResult<Py<PyAny>> {
    if quadrotors.iter().flatten().chain(&target).any(|v| !v.is_finite()) {
        return Err(PyValueError::new_err("visibility: every coordinate must be a finite number"));
    }
    let scene = Scene { quadrotors, target };
    json_to_py(py, &visibility_report(&scenario.inner, &scene))
}

/// Runs a sweep into `out` (see `occtrack sweep`); returns the number of runs done now and
/// resumed, and the paths of the tables.
#[pyfunction]
#[pyo3(signature = (scenario, out, settings = None, planners = None, runs = 10, shard = None, timing = false, jobs = 0))]
#[allow(clippy::too_many_arguments)]
fn sweep(
    py: Python<'_>,
    scenario: &PyScenario,
    out: PathBuf,
    settings: Option<Vec<(String, Vec<Bound<'_, PyAny>>)>>,
    planners: Option<Vec<String>>,
    runs: usize,
    shard: Option<(usize, usize)>,
    timing: bool,
    jobs: usize,
) -> PyResult<Py<PyDict>> {
    let mut axes = Vec::new();
    for (key, values) in settings.unwrap_or_default() {
        let values: Vec<String> = values.iter().map(|v| v.str().and_then(|s| s.extract())).collect::<PyResult<_>>()?;
        axes.push(Axis { key, values });
    }
    let planners = planners
        .unwrap_or_else(|| vec!["robust".into()])
        .iter()
        .map(|p| planner_kind(p))
        .collect::<PyResult<Vec<_>>>()?;
    let shard = match shard {
        Some((k, n)) => Some(Shard::parse(&format!("{k}/{n}")).map_err(|e| PyValueError::new_err(e.to_string()))?),
        None => None,
    };
    let spec = SweepSpec { base: scenario.inner.clone(), axes, planners, runs, timing };
    spec.cells().map_err(|e| sweep_err(py, e))?;
    // The sweep runs on its own thread; this (main) thread watches for Ctrl-C, which Python
    // delivers only to the main thread, and cancels it: the runs under way finish, no new one
    // starts.
    let cancel = AtomicBool::new(false);
    let result = py.detach(|| {
        std::thread::scope(|scope| {
            let worker =
                scope.spawn(|| occtrack_experiments::run_sweep(&spec, &out, shard, jobs, &|_, _| {}, Some(&cancel)));
            while !worker.is_finished() {
                std::thread::sleep(std::time::Duration::from_millis(50));
                if Python::attach(|py| py.check_signals()).is_err() {
                    cancel.store(true, Ordering::Relaxed);
                }
            }
            worker.join()
        })
    });
    let outcome = match result {
        Ok(Ok(o)) => o,
        Ok(Err(occtrack_experiments::SweepError::Engine(occtrack_experiments::EngineFailure::Interrupted))) => {
            return Err(PyKeyboardInterrupt::new_err(format!(
                "sweep interrupted; the finished runs are kept in {}",
                out.join("runs.csv").display()
            )));
        }
        Ok(Err(e)) => return Err(sweep_err(py, e)),
        Err(_) => return Err(PyRuntimeError::new_err("the sweep's thread panicked")),
    };
    let d = PyDict::new(py);
    d.set_item("ran", outcome.ran)?;
    d.set_item("resumed", outcome.resumed)?;
    d.set_item("planned", outcome.planned)?;
    d.set_item("sweep_csv", out.join("sweep.csv"))?;
    d.set_item("cells_csv", out.join("cells.csv"))?;
    Ok(d.unbind())
}

/// Joins the folders of shards of one sweep into `out` (see `occtrack sweep --merge`).
#[pyfunction]
fn merge(py: Python<'_>, dirs: Vec<PathBuf>, out: PathBuf) -> PyResult<Py<PyDict>> {
    let (spec, runs, cells) = py.detach(|| occtrack_experiments::merge(&dirs, &out)).map_err(|e| sweep_err(py, e))?;
    let d = PyDict::new(py);
    d.set_item("runs", runs)?;
    d.set_item("planned", cells.len() * spec.runs)?;
    d.set_item("sweep_csv", out.join("sweep.csv"))?;
    d.set_item("cells_csv", out.join("cells.csv"))?;
    Ok(d.unbind())
}

fn sweep_err(py: Python<'_>, e: occtrack_experiments::SweepError) -> PyErr {
    match &e {
        occtrack_experiments::SweepError::Setting { source, .. } => {
            let err = settings_err(py, source);
            let _ = err.value(py).setattr("args", (e.to_string() + ": " + &source.to_string(),));
            err
        }
        occtrack_experiments::SweepError::Axis { .. }
        | occtrack_experiments::SweepError::Shard(_)
        | occtrack_experiments::SweepError::Options(_)
        | occtrack_experiments::SweepError::Different { .. }
        | occtrack_experiments::SweepError::Engine(
            occtrack_experiments::EngineFailure::OtherWork { .. }
            | occtrack_experiments::EngineFailure::Journal { .. }
            | occtrack_experiments::EngineFailure::Threads { .. },
        ) => PyValueError::new_err(e.to_string()),
        _ => PyRuntimeError::new_err(format!("the sweep stopped (finished runs are kept): {e}")),
    }
}

/// The extension module.
#[pymodule]
fn _occtrack(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyScenario>()?;
    m.add_function(wrap_pyfunction!(run_episode_py, m)?)?;
    m.add_function(wrap_pyfunction!(visibility, m)?)?;
    m.add_function(wrap_pyfunction!(plan, m)?)?;
    m.add_function(wrap_pyfunction!(sweep, m)?)?;
    m.add_function(wrap_pyfunction!(merge, m)?)?;
    m.add("SettingsError", m.py().get_type::<SettingsError>())?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
