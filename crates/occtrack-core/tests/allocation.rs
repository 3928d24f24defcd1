//! The planner's hot path — belief propagation forward and backward, including the
//! signed-distance fast paths — does not touch the heap once its workspace has grown.
//!
//! A counting global allocator wraps the system allocator for this test binary only.
#![allow(unsafe_code)] // GlobalAlloc can only be implemented with `unsafe impl`.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use nalgebra::{Vector2, Vector3};
use occtrack_core::Scenario;
use occtrack_core::estimation::{Belief, BeliefPropagator, PropagationOptions};
use occtrack_core::geometry::{OcclusionMode, Visibility};
use occtrack_core::model::JointModel;

struct Counting;
static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

// SAFETY: forwards every call unchanged to the system allocator.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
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
    prop.forward(&belief.mean, &belief.cov, &controls, true).unwrap();
    prop.backward(&weights, &[], &[]);
    let before = ALLOCATIONS.load(Ordering::Relaxed);
    for _ in 0..100 {
        prop.forward(&belief.mean, &belief.cov, &controls, true).unwrap();
        prop.backward(&weights, &[], &[]);
    }
    let after = ALLOCATIONS.load(Ordering::Relaxed);
    let stats = prop.stats();
    assert!(stats.updates > 0, "the scene must apply updates");
    assert_eq!(stats.polygon_ops, 0, "the scene was chosen to stay on the fast paths");
    assert_eq!(after - before, 0, "allocations in 100 forward + backward passes");
}
