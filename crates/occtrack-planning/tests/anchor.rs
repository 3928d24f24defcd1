//! `robust`'s anchor to a fixed camera (docs/MODEL.md §11.6 item 8): when the team's common
//! translation grows uncertain, one quadrotor is drawn into the camera's useful region, with
//! hysteresis; otherwise nothing changes.

use nalgebra::{Vector2, Vector3};
use occtrack_core::Scenario;
use occtrack_core::estimation::Belief;
use occtrack_planning::cost::{AnchorRegion, anchor_cost};
use occtrack_planning::{PlanRequest, Planner, SqpPlanner};

/// The team of the long random walk's loss: low, near the wall, away from the global camera's
/// view; with the common translation's variance `common` (m², per axis) added to every pair of
/// quadrotor blocks (and the target's, which the relative measurements tie to them).
fn belief(scenario: &Scenario, common: f64) -> Belief {
    let quads = [Vector3::new(0.0, -1.45, 0.45), Vector3::new(0.4, -1.5, 1.0), Vector3::new(-0.4, -1.4, 1.1)];
    let mut b = Belief::initial(scenario, &quads, Vector2::new(0.0, -1.45), Vector2::zeros());
    let layout = occtrack_core::model::StateLayout::new(3);
    let blocks: Vec<(usize, usize)> =
        (0..3).map(|i| (layout.quadrotor(i), 3)).chain(std::iter::once((layout.target(0), 2))).collect();
    for &(r, nr) in &blocks {
        for &(c, nc) in &blocks {
            for a in 0..nr.min(nc).min(2) {
                b.cov[(r + a, c + a)] += common;
            }
        }
    }
    b
}

/// The deviation of the common translation of `b`'s three quadrotors (the planner's rule).
fn deviation(b: &Belief) -> f64 {
    let layout = occtrack_core::model::StateLayout::new(3);
    let mut c = nalgebra::Matrix3::<f64>::zeros();
    for i in 0..3 {
        for j in 0..3 {
            c += b.cov.fixed_view::<3, 3>(layout.quadrotor(i), layout.quadrotor(j));
        }
    }
    (c / 9.0).symmetric_eigenvalues().max().sqrt()
}

#[test]
fn a_drifting_team_draws_one_quadrotor_to_the_camera_with_hysteresis() {
    let scenario = Scenario::default();
    let std = scenario.robust.anchor_std;
    let region = AnchorRegion::from_scenario(&scenario, Vector3::from(scenario.cameras[0].position));
    let mut planner = SqpPlanner::robust(&scenario, 3);
    // Anchored: above the threshold (twice it).
    let wide = belief(&scenario, (2.0 * std).powi(2));
    assert!(deviation(&wide) > std, "{}", deviation(&wide));
    let plan = planner.plan(&PlanRequest::new(&wide, 0));
    assert!(plan.report.anchoring, "{:?}", plan.report);
    let (drawn, r) = planner.cost_mut().anchor().expect("an anchor is set");
    assert_eq!(r, region);
    // The quadrotor nearest to the region by its cost: quadrotor 2 (the highest, 1.1 m).
    let layout = occtrack_core::model::StateLayout::new(3);
    let costs: Vec<f64> = (0..3).map(|i| anchor_cost(&layout.quad_position(&wide.mean, i), &region, None)).collect();
    let nearest = (0..3).min_by(|&a, &b| costs[a].total_cmp(&costs[b])).unwrap();
    assert_eq!(drawn, nearest, "costs {costs:?}");
    // The plan moves it towards the region (its anchor cost after the look-ahead falls), and
    // more than the same plan without the anchor does.
    let end = |planner: &mut SqpPlanner, b: &Belief| {
        let plan = planner.plan(&PlanRequest::new(b, 0));
        let n = plan.quadrotors;
        let steps = plan.sequence.len() / n;
        let moved: Vector3<f64> =
            (0..steps).map(|k| plan.sequence[k * n + drawn]).sum::<Vector3<f64>>() * scenario.world.dt;
        anchor_cost(&(layout.quad_position(&b.mean, drawn) + moved), &region, None)
    };
    let anchored = end(&mut planner, &wide);
    let mut off = scenario.clone();
    off.robust.anchor_std = 0.0;
    let free = end(&mut SqpPlanner::robust(&off, 3), &wide);
    assert!(
        anchored < costs[drawn] && anchored < free,
        "anchor cost {} → {anchored}; without the anchor {free}",
        costs[drawn]
    );
    // Hysteresis: still on at 0.75 of the threshold (above half of it), the same quadrotor; off
    // near zero.
    let between = belief(&scenario, (0.75 * std).powi(2));
    assert!(deviation(&between) > 0.5 * std && deviation(&between) < std);
    assert!(planner.plan(&PlanRequest::new(&between, 1)).report.anchoring);
    assert_eq!(planner.cost_mut().anchor().map(|a| a.0), Some(drawn));
    let narrow = belief(&scenario, 0.0);
    assert!(deviation(&narrow) < 0.5 * std, "{}", deviation(&narrow));
    assert!(!planner.plan(&PlanRequest::new(&narrow, 2)).report.anchoring);
    assert!(planner.cost_mut().anchor().is_none());
    // And from off, 0.75 of the threshold does not switch it on.
    assert!(!planner.plan(&PlanRequest::new(&between, 3)).report.anchoring);
}
