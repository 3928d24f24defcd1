//! The 3D replay of an episode as a rerun recording (`occtrack run --rerun FILE`, cargo feature
//! `rerun`; view it with `rerun FILE` from the `rerun-sdk==0.36.3` Python package).
//!
//! On the timeline `step` (one tick per time step) the recording holds:
//!
//! | entity path | what |
//! |---|---|
//! | `world/cameras/{c}` | each fixed camera (a box) and its truncated frustum (static) |
//! | `world/quadrotors/{i}/body` | the true body (a box of the body's extents and height) |
//! | `world/quadrotors/{i}/estimate` | the estimated position with its 2σ covariance ellipsoid |
//! | `world/quadrotors/{i}/frustum` | the quadrotor camera's truncated frustum (down-looking) |
//! | `world/quadrotors/{i}/plan` | the positions the step's plan leads to over the horizon |
//! | `world/target/path` | the target's whole true path (static) |
//! | `world/target/true`, `world/target/estimate` | the true target and its estimate |
//! | `world/target/ellipse` | the estimate's 2σ position ellipse on the ground |
//! | `world/rays/visible`, `…/occluded`, `…/outside` | a segment per (observer, observed) pair: measured, inside the frustum but occluded, or outside the frustum (exact visibility on the true positions, docs/MODEL.md §4) |
//! | `world/shadows` | for each occluded pair, the shadows of the bodies between camera and point, on the point's plane |
//! | `plots/error_m`, `plots/target_trace`, `plots/target_nees`, `plots/plan_time_ms` | scalar time series |
//!
//! The episode must have been run with `EpisodeSpec::keep_replay` (for the plans and the
//! quadrotors' covariances; without it those entities are left out); the rays and shadows are recomputed from the true positions with
//! the simulator's own visibility.

use std::path::Path;

use nalgebra::{Matrix3, Rotation3, SymmetricEigen, UnitQuaternion, Vector2, Vector3};
use occtrack_core::Scenario;
use occtrack_core::geometry::{Frustum, NO_OCCLUDER, OcclusionMode, Query, Visibility};
use occtrack_core::model::{Entity, Observer, all_pairs};
use occtrack_sim::Episode;

use crate::ReportError;

/// The rerun names this module uses, from the SDK crates themselves (the `rerun` umbrella crate
/// re-exports the same items).
mod rerun {
    pub use re_sdk::RecordingStreamBuilder;
    pub use re_sdk_types::archetypes::{Boxes3D, Ellipsoids3D, LineStrips3D, Points3D, Scalars, TextDocument};
    pub use re_sdk_types::components::Color;
    pub use re_sdk_types::datatypes::Quaternion;
}

fn f32s(v: Vector3<f64>) -> [f32; 3] {
    [v.x as f32, v.y as f32, v.z as f32]
}

/// The error of a failed write to the recording at `path`.
fn rr_err<E: std::fmt::Display>(path: &std::path::Path) -> impl Fn(E) -> ReportError + '_ {
    move |e| ReportError::Rerun { path: path.to_path_buf(), reason: e.to_string() }
}

/// The 12 edges of a truncated pyramid looking down from `c` (near and far rectangles and the
/// four side edges), as line strips.
fn frustum_strips(f: &Frustum, c: Vector3<f64>, far: f64) -> Vec<Vec<[f32; 3]>> {
    let corners = |d: f64| {
        let (hx, hy) = (d * f.tan_half_x, d * f.tan_half_y);
        [(-hx, -hy), (hx, -hy), (hx, hy), (-hx, hy)].map(|(x, y)| f32s(c + Vector3::new(x, y, -d)))
    };
    let (n, fr) = (corners(f.near), corners(far.max(f.near)));
    let mut strips = vec![vec![n[0], n[1], n[2], n[3], n[0]], vec![fr[0], fr[1], fr[2], fr[3], fr[0]]];
    strips.extend((0..4).map(|k| vec![n[k], fr[k]]));
    strips
}

/// Half sizes and rotation of the 2σ ellipsoid of a 3×3 covariance.
fn ellipsoid(cov: &Matrix3<f64>) -> ([f32; 3], [f32; 4]) {
    let eig = SymmetricEigen::new(*cov);
    let mut v = eig.eigenvectors;
    if v.determinant() < 0.0 {
        v.column_mut(2).neg_mut();
    }
    let q = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(v));
    let half = eig.eigenvalues.map(|l| 2.0 * l.max(0.0).sqrt());
    ([half.x as f32, half.y as f32, half.z as f32], [q.i as f32, q.j as f32, q.k as f32, q.w as f32])
}

/// Writes the recording of `episode` to `path` (see the module documentation).
pub fn write_rerun(path: &Path, episode: &Episode, scenario: &Scenario, title: &str) -> Result<(), ReportError> {
    let rec = rerun::RecordingStreamBuilder::new("occtrack").save(path).map_err(rr_err(path))?;
    let n = episode.initial_quadrotors.len();
    let frustum = Frustum::from_settings(&scenario.sensor);
    let mut vis = Visibility::from_scenario(scenario);
    let pairs = all_pairs(scenario.cameras.len(), n, 1);
    let body_half = scenario
        .quadrotor
        .body
        .iter()
        .fold([0.0f32; 2], |a, b| [a[0].max(b[0].abs() as f32), a[1].max(b[1].abs() as f32)]);
    let half_height = (scenario.quadrotor.body_height / 2.0) as f32;
    let cams: Vec<Vector3<f64>> = scenario.cameras.iter().map(|c| Vector3::from(c.position)).collect();

    rec.log_static("world", &rerun::TextDocument::new(title.to_owned())).map_err(rr_err(path))?;
    for (c, cam) in cams.iter().enumerate() {
        rec.log_static(
            format!("world/cameras/{c}"),
            &rerun::Boxes3D::from_centers_and_half_sizes([f32s(*cam)], [[0.08f32, 0.08, 0.04]])
                .with_colors([rerun::Color::from_rgb(0, 0, 0)]),
        )
        .map_err(rr_err(path))?;
        rec.log_static(
            format!("world/cameras/{c}/frustum"),
            &rerun::LineStrips3D::new(frustum_strips(&frustum, *cam, frustum.far.min(cam.z)))
                .with_colors([rerun::Color::from_rgb(90, 90, 90)]),
        )
        .map_err(rr_err(path))?;
    }
    rec.log_static(
        "world/target/path",
        &rerun::LineStrips3D::new([episode.records.iter().map(|r| [r.target.x as f32, r.target.y as f32, 0.0])])
            .with_colors([rerun::Color::from_rgb(31, 119, 180)]),
    )
    .map_err(rr_err(path))?;

    let colors: Vec<rerun::Color> = (0..n)
        .map(|i| {
            let c = crate::plot::quad_color(i);
            rerun::Color::from_rgb(c.0, c.1, c.2)
        })
        .collect();
    let dt = scenario.world.dt;
    for r in &episode.records {
        rec.set_time_sequence("step", r.step as i64);
        for i in 0..n {
            let q = r.quadrotors[i];
            let base = format!("world/quadrotors/{i}");
            rec.log(
                format!("{base}/body"),
                &rerun::Boxes3D::from_centers_and_half_sizes([f32s(q)], [[body_half[0], body_half[1], half_height]])
                    .with_colors([colors[i]]),
            )
            .map_err(rr_err(path))?;
            if let Some(cov) = r.quadrotor_covariances.get(i) {
                let (half, quat) = ellipsoid(cov);
                rec.log(
                    format!("{base}/estimate"),
                    &rerun::Ellipsoids3D::from_centers_and_half_sizes([f32s(r.quadrotor_estimates[i])], [half])
                        .with_quaternions([rerun::Quaternion::from_xyzw(quat)])
                        .with_colors([colors[i]]),
                )
                .map_err(rr_err(path))?;
            }
            rec.log(
                format!("{base}/frustum"),
                &rerun::LineStrips3D::new(frustum_strips(&frustum, q, frustum.far.min(q.z.max(frustum.near))))
                    .with_colors([colors[i]]),
            )
            .map_err(rr_err(path))?;
            if !r.plan_sequence.is_empty() {
                let mut p = r.quadrotor_estimates[i];
                let mut strip = vec![f32s(p)];
                for step in r.plan_sequence.chunks(n) {
                    p += step[i] * dt;
                    strip.push(f32s(p));
                }
                rec.log(format!("{base}/plan"), &rerun::LineStrips3D::new([strip]).with_colors([colors[i]]))
                    .map_err(rr_err(path))?;
            }
        }
        rec.log(
            "world/target/true",
            &rerun::Points3D::new([[r.target.x as f32, r.target.y as f32, 0.0]])
                .with_radii([0.05f32])
                .with_colors([rerun::Color::from_rgb(31, 119, 180)]),
        )
        .map_err(rr_err(path))?;
        rec.log(
            "world/target/estimate",
            &rerun::Points3D::new([[r.estimate.x as f32, r.estimate.y as f32, 0.0]])
                .with_radii([0.04f32])
                .with_colors([rerun::Color::from_rgb(214, 39, 40)]),
        )
        .map_err(rr_err(path))?;
        let ellipse: Vec<[f32; 3]> = crate::plot::covariance_ellipse(r.estimate, &r.target_cov, 2.0)
            .into_iter()
            .map(|(x, y)| [x as f32, y as f32, 0.0])
            .collect();
        rec.log(
            "world/target/ellipse",
            &rerun::LineStrips3D::new([ellipse]).with_colors([rerun::Color::from_rgb(214, 39, 40)]),
        )
        .map_err(rr_err(path))?;

        // Rays and shadows from exact visibility on the true positions.
        let (mut visible, mut occluded, mut outside, mut shadows) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        for pair in &pairs {
            let cam = match pair.observer {
                Observer::Camera(c) => cams[c],
                Observer::Quadrotor(i) => r.quadrotors[i],
            };
            let obs = match pair.observed {
                Entity::Quadrotor(j) => r.quadrotors[j],
                Entity::Target(_) => Vector3::new(r.target.x, r.target.y, 0.0),
            };
            let skip =
                [pair.observer_quadrotor().unwrap_or(NO_OCCLUDER), pair.observed_quadrotor().unwrap_or(NO_OCCLUDER)];
            let q = Query { camera: cam, observed: obs, bodies: &r.quadrotors, skip };
            let segment = vec![f32s(cam), f32s(obs)];
            if vis.signed_distance(&q, OcclusionMode::Occluding, f64::INFINITY).visible() {
                visible.push(segment);
            } else if vis.frustum_signed_distance(&q).visible() {
                occluded.push(segment);
                let d = cam.z - obs.z;
                for (k, b) in r.quadrotors.iter().enumerate() {
                    if skip.contains(&k) || !(obs.z < b.z && b.z < cam.z) {
                        continue;
                    }
                    let lambda = d / (cam.z - b.z);
                    let mut poly: Vec<[f32; 3]> = scenario
                        .quadrotor
                        .body
                        .iter()
                        .map(|v| {
                            let s = cam.xy() + (b.xy() + Vector2::new(v[0], v[1]) - cam.xy()) * lambda;
                            [s.x as f32, s.y as f32, obs.z as f32]
                        })
                        .collect();
                    poly.push(poly[0]);
                    shadows.push(poly);
                }
            } else {
                outside.push(segment);
            }
        }
        for (name, strips, color) in [
            ("visible", visible, rerun::Color::from_rgb(44, 160, 44)),
            ("occluded", occluded, rerun::Color::from_rgb(255, 127, 14)),
            ("outside", outside, rerun::Color::from_unmultiplied_rgba(127, 127, 127, 90)),
        ] {
            rec.log(format!("world/rays/{name}"), &rerun::LineStrips3D::new(strips).with_colors([color]))
                .map_err(rr_err(path))?;
        }
        rec.log("world/shadows", &rerun::LineStrips3D::new(shadows).with_colors([rerun::Color::from_rgb(50, 50, 50)]))
            .map_err(rr_err(path))?;

        for (name, v) in [
            ("error_m", r.error),
            ("target_trace", r.target_trace),
            ("target_nees", r.nees),
            ("plan_time_ms", r.plan_time.as_secs_f64() * 1e3),
        ] {
            rec.log(format!("plots/{name}"), &rerun::Scalars::single(v)).map_err(rr_err(path))?;
        }
    }
    rec.flush_blocking().map_err(rr_err(path))?;
    Ok(())
}
