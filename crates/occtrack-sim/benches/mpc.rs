//! One MPC step of the paper's planner (h = 2, with the default scale-free cost) for teams of
//! 1 to 100 quadrotors, of the robust planner (also with three targets, and with pinhole
//! cameras), and one call of the safety layer.
//!
//! The belief is realistic: the state of a figure-eight episode after 40 closed-loop steps
//! with the same planner (seed 0). Each sample plans from a clone of the planner as it was
//! then (same warm start), so every sample does the same work.

use std::sync::Mutex;

use nalgebra::Vector3;
use occtrack_core::Scenario;
use occtrack_core::estimation::Belief;
use occtrack_core::geometry::OcclusionMode;
use occtrack_core::settings::SensorKind;
use occtrack_planning::{Plan, PlanRequest, Planner, SafetyFilter, SqpPlanner};
use occtrack_sim::{EpisodeSpec, TargetPath, run_episode};

fn main() {
    divan::main();
}

/// Records the belief handed to the planner, and the planner as it was then, at every step of
/// `at`.
struct Capture {
    inner: SqpPlanner,
    at: Vec<usize>,
    captured: Vec<(Belief, SqpPlanner)>,
}

impl Planner for Capture {
    fn name(&self) -> &'static str {
        "capture"
    }
    fn plan(&mut self, r: &PlanRequest<'_>) -> Plan {
        if self.at.contains(&r.step) {
            self.captured.push((r.belief.clone(), self.inner.clone()));
        }
        self.inner.plan(r)
    }
}

/// Flies `scenario` (seed 0, up to the last step of `at`, ascending) with the paper's planner
/// (`robust = false`) or robust, and returns the belief and planner at each step of `at`.
fn capture(mut scenario: Scenario, robust: bool, at: Vec<usize>) -> Vec<(Belief, SqpPlanner)> {
    let n = scenario.team.count;
    scenario.simulation.steps = at[at.len() - 1] + 1;
    scenario.simulation.seed = 0;
    let paths = TargetPath::all_for_scenario(&scenario).unwrap();
    let spec = EpisodeSpec { other_paths: &paths[1..], ..EpisodeSpec::from_scenario(&scenario, &paths[0]) };
    let inner =
        if robust { SqpPlanner::robust(&scenario, n) } else { SqpPlanner::new(&scenario, n, OcclusionMode::Occluding) };
    let mut cap = Capture { inner, at, captured: Vec::new() };
    run_episode(&spec, &mut cap, |_| {}).unwrap();
    cap.captured
}

/// The belief and planner after the warm-up, for the paper's planner (`robust = false`) or
/// robust, built on first use. The warm-up is 40 steps, 10 for teams of 50 and more (their
/// steps take 0.2–1.5 s).
fn state(n: usize, robust: bool) -> &'static (Belief, SqpPlanner) {
    state_with_targets(n, 1, robust)
}

/// [`state`] with `m` targets (`Scenario::with_target_count`: the paths 1 m from the
/// trajectory's offset, MODEL.md §8).
fn state_with_targets(n: usize, m: usize, robust: bool) -> &'static (Belief, SqpPlanner) {
    state_with_sensor(n, m, robust, SensorKind::Position)
}

/// [`state_with_targets`] with cameras that measure as `sensor` does (MODEL.md §3.1).
fn state_with_sensor(n: usize, m: usize, robust: bool, sensor: SensorKind) -> &'static (Belief, SqpPlanner) {
    let warmup = if n >= 50 { 10 } else { 40 };
    &captured(n, m, robust, sensor, vec![warmup])[0]
}

/// [`capture`] of `n` quadrotors, `m` targets and `sensor`, built on first use and kept.
fn captured(n: usize, m: usize, robust: bool, sensor: SensorKind, at: Vec<usize>) -> &'static [(Belief, SqpPlanner)] {
    type Key = (usize, usize, bool, SensorKind, Vec<usize>);
    type Cache = Vec<(Key, &'static [(Belief, SqpPlanner)])>;
    static CACHE: Mutex<Cache> = Mutex::new(Vec::new());
    let mut cache = CACHE.lock().unwrap();
    let key = (n, m, robust, sensor, at);
    if let Some((_, s)) = cache.iter().find(|(k, _)| *k == key) {
        return s;
    }
    let mut scenario = Scenario::default().with_target_count(m);
    scenario.team.count = n;
    scenario.sensor.set_model(sensor);
    let built: &'static [(Belief, SqpPlanner)] = Box::leak(capture(scenario, robust, key.4.clone()).into_boxed_slice());
    cache.push((key, built));
    built
}

#[divan::bench(args = [1, 3, 5, 10, 20], sample_count = 60)]
fn mpc_step_h2(bencher: divan::Bencher, n: usize) {
    let (belief, planner) = state(n, false);
    bencher.with_inputs(|| planner.clone()).bench_local_values(|mut p| {
        let plan = p.plan(&PlanRequest::new(belief, 0));
        divan::black_box(plan.report.cost)
    });
}

/// The same step for large teams (few samples: a step takes 0.2–1.5 s), exact (`FROZEN` =
/// false, the default) and with the pair freezing of MODEL.md §13.8 at ε = 10⁻⁴.
#[divan::bench(args = [50, 100], consts = [false, true], sample_count = 5, sample_size = 1)]
fn mpc_step_h2_large<const FROZEN: bool>(bencher: divan::Bencher, n: usize) {
    let (belief, planner) = state(n, false);
    bencher.with_inputs(|| frozen(planner, FROZEN)).bench_local_values(|mut p| {
        let plan = p.plan(&PlanRequest::new(belief, 0));
        divan::black_box(plan.report.cost)
    });
}

/// The same step with pruning off (`planner.prune_delta = 0`): what pruning saves.
#[divan::bench(args = [3, 10], sample_count = 40)]
fn mpc_step_h2_no_pruning(bencher: divan::Bencher, n: usize) {
    let (belief, planner) = state(n, false);
    bencher
        .with_inputs(|| {
            let mut p = planner.clone();
            p.cost_mut().set_prune_delta(0.0);
            p
        })
        .bench_local_values(|mut p| {
            let plan = p.plan(&PlanRequest::new(belief, 0));
            divan::black_box(plan.report.cost)
        });
}

/// One evaluation of the horizon cost and its gradient (the hot path: belief propagation
/// forward and adjoint) at the warm start of the benchmark state.
#[divan::bench(args = [3, 10, 20, 50, 100], sample_count = 40)]
fn cost_and_gradient_h2(bencher: divan::Bencher, n: usize) {
    let (belief, planner) = state(n, false);
    let mut p = planner.clone();
    let z = p.warm_start();
    let mut g = vec![0.0; z.len()];
    bencher.bench_local(|| divan::black_box(p.cost_mut().evaluate_with_gradient(belief, &z, &mut g)));
}

/// One evaluation of the robust cost and its gradient (h = 2 blocks of 3 steps: 6 steps of
/// look-ahead) at the warm start, with the covariance split by axis (`SPLIT`, the default,
/// MODEL.md §13.7) and joint, for the team sizes whose axis blocks the split takes
/// (`AXIS_SPLIT_MAX_BLOCK`; to time it on larger teams, raise that constant).
#[divan::bench(args = [3, 5, 10], consts = [true, false], sample_count = 40)]
fn robust_cost_and_gradient_h2<const SPLIT: bool>(bencher: divan::Bencher, n: usize) {
    let (belief, planner) = state(n, true);
    let mut p = planner.clone();
    p.cost_mut().set_axis_split(SPLIT);
    let z = p.warm_start();
    let mut g = vec![0.0; z.len()];
    p.cost_mut().prepare(belief);
    p.cost_mut().evaluate(belief, &z).unwrap();
    assert_eq!(p.cost_mut().split_by_axis(), SPLIT, "the benchmark belief must allow the split");
    bencher.bench_local(|| divan::black_box(p.cost_mut().evaluate_with_gradient(belief, &z, &mut g)));
}

/// [`robust_cost_and_gradient_h2`] for teams too large for the split pass, with the information
/// form's inverses axis by axis (`BY_AXIS`, the default, MODEL.md §13.7) and joint.
#[divan::bench(args = [20, 50, 100], consts = [true, false], sample_count = 20)]
fn cost_and_gradient_h2_inverses<const BY_AXIS: bool>(bencher: divan::Bencher, n: usize) {
    let (belief, planner) = state(n, true);
    let mut p = planner.clone();
    p.cost_mut().set_axis_split(BY_AXIS);
    let z = p.warm_start();
    let mut g = vec![0.0; z.len()];
    p.cost_mut().prepare(belief);
    p.cost_mut().evaluate(belief, &z).unwrap();
    assert_eq!(p.cost_mut().inverses_by_axis(), BY_AXIS, "the benchmark belief must allow inverses by axis");
    bencher.bench_local(|| divan::black_box(p.cost_mut().evaluate_with_gradient(belief, &z, &mut g)));
}

/// [`cost_and_gradient_h2`] with bearing-only pinhole cameras: what the 3 × 3 information
/// block and its derivative cost over the position model's scalar weight.
#[divan::bench(args = [3, 10], sample_count = 40)]
fn cost_and_gradient_h2_pixel(bencher: divan::Bencher, n: usize) {
    let (belief, planner) = state_with_sensor(n, 1, false, SensorKind::Pixel);
    let mut p = planner.clone();
    let z = p.warm_start();
    let mut g = vec![0.0; z.len()];
    bencher.bench_local(|| divan::black_box(p.cost_mut().evaluate_with_gradient(belief, &z, &mut g)));
}

/// One robust step (h = 2) with bearing-only pinhole cameras.
#[divan::bench(args = [3, 5], sample_count = 60)]
fn robust_step_h2_pixel(bencher: divan::Bencher, n: usize) {
    let (belief, planner) = state_with_sensor(n, 1, true, SensorKind::Pixel);
    bencher.with_inputs(|| planner.clone()).bench_local_values(|mut p| {
        let plan = p.plan(&PlanRequest::new(belief, 0));
        divan::black_box(plan.report.cost)
    });
}

/// One MPC step of the robust planner (h = 2).
#[divan::bench(args = [3, 5, 10, 20], sample_count = 60)]
fn robust_step_h2(bencher: divan::Bencher, n: usize) {
    let (belief, planner) = state(n, true);
    bencher.with_inputs(|| planner.clone()).bench_local_values(|mut p| {
        let plan = p.plan(&PlanRequest::new(belief, 0));
        divan::black_box(plan.report.cost)
    });
}

/// One robust step (h = 2) of five quadrotors tracking one or three targets (the aim: at most
/// 5 ms with three, one as fast as a single-target team).
#[divan::bench(args = [1, 3], sample_count = 60)]
fn robust_step_h2_five_quadrotors_targets(bencher: divan::Bencher, m: usize) {
    let (belief, planner) = state_with_targets(5, m, true);
    bencher.with_inputs(|| planner.clone()).bench_local_values(|mut p| {
        let plan = p.plan(&PlanRequest::new(belief, 0));
        divan::black_box(plan.report.cost)
    });
}

/// Beliefs and planners (as they were at that step) captured every 4 steps from step 20 to 56 of
/// a closed-loop robust episode (figure eight, seed 0) of `n` quadrotors and `m` targets.
fn beliefs_along_an_episode(n: usize, m: usize) -> &'static [(Belief, SqpPlanner)] {
    captured(n, m, true, SensorKind::Position, (20..=56).step_by(4).collect())
}

/// Ten robust steps (h = 2), one from each belief of [`beliefs_along_an_episode`] of five
/// quadrotors and `m` targets: the time per step is the sample's time over 10 (divan's
/// throughput column counts the steps). One belief alone measures how many SQP iterations that
/// belief happens to take, which moves with any change of round-off; ten spread over the
/// episode measure the planner (the aim for three targets: at most 5 ms a step).
#[divan::bench(args = [1, 3], sample_count = 20)]
fn robust_steps_h2_five_quadrotors_along_an_episode(bencher: divan::Bencher, m: usize) {
    let states = beliefs_along_an_episode(5, m);
    bencher
        .counter(divan::counter::ItemsCount::new(states.len()))
        .with_inputs(|| states.iter().map(|(_, p)| p.clone()).collect::<Vec<_>>())
        .bench_local_values(|planners| {
            let mut cost = 0.0;
            for (mut p, (belief, _)) in planners.into_iter().zip(states) {
                cost += p.plan(&PlanRequest::new(belief, 0)).report.cost;
            }
            divan::black_box(cost)
        });
}

/// A clone of `planner`, with the pair freezing of MODEL.md §13.8 at ε = 10⁻⁴ if `on`.
fn frozen(planner: &SqpPlanner, on: bool) -> SqpPlanner {
    let mut p = planner.clone();
    if on {
        p.cost_mut().set_freeze_tolerance(1e-4);
    }
    p
}

/// The robust step for large teams, exact and with the pair freezing.
#[divan::bench(args = [50, 100], consts = [false, true], sample_count = 5, sample_size = 1)]
fn robust_step_h2_large<const FROZEN: bool>(bencher: divan::Bencher, n: usize) {
    let (belief, planner) = state(n, true);
    bencher.with_inputs(|| frozen(planner, FROZEN)).bench_local_values(|mut p| {
        let plan = p.plan(&PlanRequest::new(belief, 0));
        divan::black_box(plan.report.cost)
    });
}

/// One call of the safety layer with the robust planner's own control on the benchmark belief
/// (the usual case: already safe, no QP).
#[divan::bench(args = [3, 10], sample_count = 200)]
fn safety_filter_safe_control(bencher: divan::Bencher, n: usize) {
    let (belief, planner) = state(n, true);
    let safe = planner.clone().plan(&PlanRequest::new(belief, 0)).first().to_vec();
    let mut filter = SafetyFilter::new(&Scenario::default(), n);
    bencher.with_inputs(|| safe.clone()).bench_local_values(|mut u| divan::black_box(filter.filter(belief, &mut u)));
}

/// One call of the safety layer that has to change the control (solves its QP): the team on a
/// circle of radius 0.4 m at one altitude, every quadrotor sent at full speed to the centre.
#[divan::bench(args = [3, 10], sample_count = 200)]
fn safety_filter_converging_control(bencher: divan::Bencher, n: usize) {
    let scenario = Scenario::default();
    let quads: Vec<Vector3<f64>> = (0..n)
        .map(|i| {
            let a = std::f64::consts::TAU * i as f64 / n as f64;
            Vector3::new(0.4 * a.cos(), 0.4 * a.sin(), 2.0)
        })
        .collect();
    let belief = Belief::initial(&scenario, &quads, nalgebra::Vector2::zeros(), nalgebra::Vector2::zeros());
    let converge: Vec<Vector3<f64>> = quads.iter().map(|q| -q.xy().push(0.0) / q.xy().amax()).collect();
    let mut filter = SafetyFilter::new(&scenario, n);
    assert_ne!(
        filter.filter(&belief, &mut converge.clone()).status,
        occtrack_planning::safety::SafetyStatus::Unchanged
    );
    bencher
        .with_inputs(|| converge.clone())
        .bench_local_values(|mut u| divan::black_box(filter.filter(&belief, &mut u)));
}
