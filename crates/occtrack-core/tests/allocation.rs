//! The planner's hot path — belief propagation forward and backward, including the
//! signed-distance fast paths — does not touch the heap once its workspace has grown.
//!
//! A counting global allocator wraps the system allocator for this test binary only. It counts
//! the allocations of the thread that measures (a thread-local switch), not the test harness's
//! own threads: libtest's main thread waits on a channel with a timeout while a test runs, and
//! that wait may allocate (4 allocations were once counted on a loaded machine). The propagator
//! runs on the calling thread at this team size (no worker threads below the threading
//! threshold), so nothing it does escapes the count.
#![allow(unsafe_code)] // GlobalAlloc can only be implemented with `unsafe impl`.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicUsize, Ordering};

use nalgebra::{Vector2, Vector3};
use occtrack_core::Scenario;
use occtrack_core::estimation::{Belief, BeliefPropagator, PropagationOptions};
use occtrack_core::geometry::{OcclusionMode, Visibility};
use occtrack_core::model::JointModel;

struct Counting;
static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

thread_local! {
    /// Whether this thread's allocations are counted (a const initialiser: reading it never
    /// allocates).
    static COUNTED: Cell<bool> = const { Cell::new(false) };
}

fn count() {
    if COUNTED.try_with(Cell::get).unwrap_or(false) {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
    }
}

// SAFETY: forwards every call unchanged to the system allocator.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count();
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count();
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn propagation_does_not_allocate_after_warm_up() {
    let scenario = Scenario::default();
    let n = 3;
    let model = JointModel::new(&scenario, n);
    // MODEL.md §9's initial team: some bodies are between cameras and points (shadows exist), but
    // no point is inside a shadow, so every query takes a closed form.
    let quads = scenario.team.initial_positions();
    let belief = Belief::initial(&scenario, &quads, Vector2::new(0.05, 0.0), Vector2::new(0.3, 0.0));
    let options = PropagationOptions::from_scenario(&scenario, OcclusionMode::Occluding);
    let mut prop = BeliefPropagator::new(model, Visibility::from_scenario(&scenario), options);
    let h = 5;
    let controls: Vec<Vector3<f64>> = (0..n * h).map(|k| Vector3::new(0.1 * (k % 3) as f64, -0.2, 0.05)).collect();
    let weights = vec![1e6; h + 1];
    // Few enough queries that the propagator stays on this thread (what the count sees).
    let queries = h * occtrack_core::model::all_pairs(scenario.cameras.len(), n, 1).len();
    assert!(queries < occtrack_core::estimation::propagation::PARALLEL_MIN_QUERIES, "{queries} queries");
    prop.forward(&belief.mean, &belief.cov, &controls, true).unwrap();
    prop.backward(&weights, &[], &[]);
    // The count sees this thread's allocations: one vector allocated while counting must show.
    COUNTED.with(|c| c.set(true));
    let probe = std::hint::black_box(vec![0u8; 16]);
    let before = ALLOCATIONS.load(Ordering::Relaxed);
    assert!(before >= 1, "the counting allocator did not count this thread's allocation");
    drop(probe);
    for _ in 0..100 {
        prop.forward(&belief.mean, &belief.cov, &controls, true).unwrap();
        prop.backward(&weights, &[], &[]);
    }
    let after = ALLOCATIONS.load(Ordering::Relaxed);
    COUNTED.with(|c| c.set(false));
    let stats = prop.stats();
    assert!(stats.updates > 0, "the scene must apply updates");
    assert_eq!(stats.polygon_ops, 0, "the scene was chosen to stay on the fast paths");
    assert_eq!(after - before, 0, "allocations in 100 forward + backward passes");
}
