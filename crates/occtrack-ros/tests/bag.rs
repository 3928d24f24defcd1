//! A flown episode written as a rosbag2 bag and read back with the MCAP reader: every message
//! decodes as its type and holds the record's numbers to the bit, with the stamps and order of
//! docs/MODEL.md §18. (CI also reads such a bag with `rosbags`, an independent ROS 2
//! implementation: `tools/check_bag.py`.)

use std::collections::BTreeMap;
use std::path::PathBuf;

use occtrack_core::Scenario;
use occtrack_core::model::{Entity, Observer};
use occtrack_planning::PlannerKind;
use occtrack_ros::messages::{
    Marker, MarkerArray, PointStamped, PoseStamped, PoseWithCovarianceStamped, RosMessage, TwistStamped, decode,
};
use occtrack_ros::{BagError, BagReadError, BagWriter, EpisodeBagError, write_episode_bag};
use occtrack_sim::{Episode, FlightOptions, fly};

fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("occtrack-ros-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn episode(scenario: &Scenario, keep: bool) -> Episode {
    let options = FlightOptions { timing: false, log_measurements: keep, keep_replay: keep, cancel: None };
    fly(scenario, PlannerKind::Robust, options, |_| {}).unwrap().0
}

/// (topic, log time, schema name, payload) of every message, in file order.
fn read(path: &std::path::Path) -> Vec<(String, u64, String, Vec<u8>)> {
    let bytes = std::fs::read(path).unwrap();
    mcap::MessageStream::new(&bytes)
        .unwrap()
        .map(|m| {
            let m = m.unwrap();
            let schema = m.channel.schema.as_ref().unwrap();
            assert_eq!(schema.encoding, "ros2msg");
            assert_eq!(m.channel.message_encoding, "cdr");
            assert_eq!(m.log_time, m.publish_time);
            (m.channel.topic.clone(), m.log_time, schema.name.clone(), m.data.into_owned())
        })
        .collect()
}

#[test]
fn a_bag_holds_every_record_of_the_episode_to_the_bit() {
    let mut scenario = Scenario::default();
    scenario.simulation.steps = 30;
    let ep = episode(&scenario, true);
    let dir = temp_dir("episode");
    let summary = write_episode_bag(&ep, &scenario, &dir, "episode").unwrap();
    assert_eq!(summary.mcap, dir.join("episode_0.mcap"));
    let messages = read(&summary.mcap);
    assert_eq!(messages.len() as u64, summary.messages);

    let dt_ns = 100_000_000u64;
    let n = scenario.team.count;
    let mut by_topic: BTreeMap<String, Vec<(u64, Vec<u8>)>> = BTreeMap::new();
    for (topic, t, schema, data) in &messages {
        let expected_schema = match topic.rsplit('/').next().unwrap() {
            "truth" => PoseStamped::TYPE,
            "estimate" => PoseWithCovarianceStamped::TYPE,
            "cmd_vel" => TwistStamped::TYPE,
            "markers" => MarkerArray::TYPE,
            _ if topic.contains("/sees/") => PointStamped::TYPE,
            other => panic!("unexpected topic {topic} ({other})"),
        };
        assert_eq!(schema, expected_schema, "{topic}");
        by_topic.entry(topic.clone()).or_default().push((*t, data.clone()));
    }
    // File order: stamps never decrease, and at one stamp the command comes last.
    for w in messages.windows(2) {
        let ((ta, a), (tb, b)) = ((&w[0].0, w[0].1), (&w[1].0, w[1].1));
        let command_first = ta.ends_with("/cmd_vel") && !tb.ends_with("/cmd_vel");
        assert!(b > a || (b == a && !command_first), "{tb} after {ta}");
    }

    for i in 0..n {
        let truth = &by_topic[&format!("/occtrack/quadrotor{i}/truth")];
        let est = &by_topic[&format!("/occtrack/quadrotor{i}/estimate")];
        let cmd = &by_topic[&format!("/occtrack/quadrotor{i}/cmd_vel")];
        assert_eq!((truth.len(), est.len(), cmd.len()), (30, 30, 30));
        for (k, r) in ep.records.iter().enumerate() {
            let t: PoseStamped = decode(&truth[k].1).unwrap();
            let e: PoseWithCovarianceStamped = decode(&est[k].1).unwrap();
            let u: TwistStamped = decode(&cmd[k].1).unwrap();
            assert_eq!(
                (truth[k].0, est[k].0, cmd[k].0),
                ((k as u64 + 1) * dt_ns, (k as u64 + 1) * dt_ns, k as u64 * dt_ns)
            );
            assert_eq!(t.header.stamp.nanoseconds(), Some(truth[k].0));
            assert_eq!(t.header.frame_id, "world");
            let p = t.pose.position;
            assert_eq!([p.x, p.y, p.z], [r.quadrotors[i].x, r.quadrotors[i].y, r.quadrotors[i].z]);
            let q = e.pose.pose.position;
            let qe = r.quadrotor_estimates[i];
            assert_eq!([q.x, q.y, q.z], [qe.x, qe.y, qe.z]);
            let c = &e.pose.covariance;
            for a in 0..6 {
                for b in 0..6 {
                    let want = if a < 3 && b < 3 { r.quadrotor_covariances[i][(a, b)] } else { 0.0 };
                    assert_eq!(c[6 * a + b], want, "quadrotor {i} step {k} covariance ({a}, {b})");
                }
            }
            let v = u.twist.linear;
            assert_eq!([v.x, v.y, v.z], [r.controls[i].x, r.controls[i].y, r.controls[i].z]);
            assert_eq!(e.pose.pose.orientation.w, 1.0);
        }
    }
    let target = &by_topic["/occtrack/target/truth"];
    let target_est = &by_topic["/occtrack/target/estimate"];
    for (k, r) in ep.records.iter().enumerate() {
        let t: PoseStamped = decode(&target[k].1).unwrap();
        let e: PoseWithCovarianceStamped = decode(&target_est[k].1).unwrap();
        assert_eq!([t.pose.position.x, t.pose.position.y, t.pose.position.z], [r.target.x, r.target.y, 0.0]);
        assert_eq!([e.pose.pose.position.x, e.pose.pose.position.y], [r.estimate.x, r.estimate.y]);
        let c = &e.pose.covariance;
        assert_eq!(
            [c[0], c[1], c[6], c[7]],
            [r.target_cov[(0, 0)], r.target_cov[(0, 1)], r.target_cov[(1, 0)], r.target_cov[(1, 1)]]
        );
        assert!(c.iter().enumerate().all(|(x, v)| [0, 1, 6, 7].contains(&x) || *v == 0.0));
    }

    // The scene: per step, each quadrotor's body at its truth, its estimate's ellipsoid, each
    // frustum, the target and its ellipse.
    let scenes = &by_topic["/occtrack/markers"];
    assert_eq!(scenes.len(), 30);
    for (k, r) in ep.records.iter().enumerate() {
        assert_eq!(scenes[k].0, (k as u64 + 1) * dt_ns);
        let a: MarkerArray = decode(&scenes[k].1).unwrap();
        let of = |ns: &str| a.markers.iter().filter(|m| m.ns == ns).collect::<Vec<_>>();
        assert_eq!((of("bodies").len(), of("estimates").len(), of("quadrotor_cameras").len()), (n, n, n));
        assert_eq!((of("cameras").len(), of("targets").len(), of("target_estimates").len()), (1, 1, 1));
        for (i, b) in of("bodies").iter().enumerate() {
            let p = b.pose.position;
            assert_eq!(
                (b.id, b.kind, [p.x, p.y, p.z]),
                (i as i32, Marker::CUBE, [r.quadrotors[i].x, r.quadrotors[i].y, r.quadrotors[i].z])
            );
        }
        let t = of("targets")[0].pose.position;
        assert_eq!([t.x, t.y], [r.target.x, r.target.y]);
        assert!(of("cameras")[0].points.len() == 24 && of("cameras")[0].points.iter().all(|p| p.z < 4.0));
    }

    // Every measurement fused, on its pair's topic, in its observer's frame.
    let mut expected: BTreeMap<String, Vec<(u64, [f64; 3], String)>> = BTreeMap::new();
    let mut count = 0;
    for r in &ep.records {
        for l in &r.measurement_log {
            let (observer, z) = match l.pair.observer {
                Observer::Camera(c) => {
                    let cam = scenario.cameras[c].position;
                    (format!("camera{c}"), [l.z.x - cam[0], l.z.y - cam[1], l.z.z - cam[2]])
                }
                Observer::Quadrotor(i) => (format!("quadrotor{i}"), [l.z.x, l.z.y, l.z.z]),
            };
            let observed = match l.pair.observed {
                Entity::Quadrotor(i) => format!("quadrotor{i}"),
                Entity::Target(_) => "target".to_owned(),
            };
            expected.entry(format!("/occtrack/{observer}/sees/{observed}")).or_default().push((
                (r.step as u64 + 1) * dt_ns,
                z,
                observer,
            ));
            count += 1;
        }
    }
    assert!(count > 100, "a vacuous check: {count} measurements");
    let bag_count: usize = by_topic.iter().filter(|(t, _)| t.contains("/sees/")).map(|(_, v)| v.len()).sum();
    assert_eq!(bag_count, count);
    for (topic, want) in &expected {
        let got = &by_topic[topic];
        assert_eq!(got.len(), want.len(), "{topic}");
        for ((t, data), (wt, z, frame)) in got.iter().zip(want) {
            let p: PointStamped = decode(data).unwrap();
            assert_eq!(*t, *wt);
            assert_eq!(&p.header.frame_id, frame);
            assert_eq!([p.point.x, p.point.y, p.point.z], *z, "{topic} at {t} ns");
        }
    }

    // metadata.yaml: each topic's type hash and count, and the totals.
    let meta = std::fs::read_to_string(dir.join("metadata.yaml")).unwrap();
    assert!(meta.contains("  version: 9\n") && meta.contains("storage_identifier: mcap"), "{meta}");
    assert!(meta.contains(&format!("  message_count: {}\n", messages.len())), "{meta}");
    assert!(meta.contains("    - episode_0.mcap\n"), "{meta}");
    assert!(meta.contains(&format!("  duration:\n    nanoseconds: {}\n", 30 * dt_ns)), "{meta}");
    for (topic, msgs) in &by_topic {
        let entry = format!("        name: {topic}\n");
        let at = meta.find(&entry).unwrap_or_else(|| panic!("{topic} not in metadata.yaml"));
        let block = &meta[at..];
        let count_line = block.find("      message_count: ").unwrap();
        let count: usize = block[count_line + 21..].lines().next().unwrap().parse().unwrap();
        assert_eq!(count, msgs.len(), "{topic}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn several_targets_have_a_topic_each() {
    let mut scenario = Scenario::default().with_target_count(2);
    scenario.simulation.steps = 5;
    let ep = episode(&scenario, true);
    let dir = temp_dir("targets");
    let summary = write_episode_bag(&ep, &scenario, &dir, "targets").unwrap();
    let messages = read(&summary.mcap);
    for j in 0..2 {
        let truth: Vec<_> = messages.iter().filter(|m| m.0 == format!("/occtrack/target{j}/truth")).collect();
        let est: Vec<_> = messages.iter().filter(|m| m.0 == format!("/occtrack/target{j}/estimate")).collect();
        assert_eq!((truth.len(), est.len()), (5, 5));
        for (k, r) in ep.records.iter().enumerate() {
            let t: PoseStamped = decode(&truth[k].3).unwrap();
            let e: PoseWithCovarianceStamped = decode(&est[k].3).unwrap();
            assert_eq!([t.pose.position.x, t.pose.position.y], [r.targets[j].truth.x, r.targets[j].truth.y]);
            assert_eq!(
                [e.pose.pose.position.x, e.pose.pose.position.y],
                [r.targets[j].estimate.x, r.targets[j].estimate.y]
            );
            assert_eq!(e.pose.covariance[7], r.targets[j].cov[(1, 1)]);
        }
    }
    assert!(!messages.iter().any(|m| m.0 == "/occtrack/target/truth"));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn an_episode_without_logs_or_a_topic_of_two_types_is_an_error() {
    let mut scenario = Scenario::default();
    scenario.simulation.steps = 3;
    let dir = temp_dir("errors");
    let err = write_episode_bag(&episode(&scenario, false), &scenario, &dir, "errors").unwrap_err();
    assert!(matches!(err, EpisodeBagError::Missing { step: 0, option: "keep_replay = true", .. }), "{err}");
    assert!(std::fs::read_dir(&dir).unwrap().next().is_none(), "nothing is written for an episode without its logs");
    let options = FlightOptions { timing: false, log_measurements: false, keep_replay: true, cancel: None };
    let unlogged = fly(&scenario, PlannerKind::Robust, options, |_| {}).unwrap().0;
    let err = write_episode_bag(&unlogged, &scenario, &dir, "errors").unwrap_err();
    assert!(matches!(err, EpisodeBagError::Missing { option: "log_measurements = true", .. }), "{err}");
    let mut bag = BagWriter::create(&dir, "errors").unwrap();
    bag.add("/a", 5, &PointStamped::default()).unwrap();
    let err = bag.add("/a", 6, &TwistStamped::default()).unwrap_err();
    assert!(matches!(err, BagError::TopicType { .. }), "{err}");
    assert!(err.to_string().contains("/a") && err.to_string().contains("geometry_msgs/msg/TwistStamped"), "{err}");
    let err = bag.add("/b", 4, &PointStamped::default()).unwrap_err();
    assert!(matches!(err, BagError::Order { stamp: 4, last: 5, .. }), "{err}");
    assert_eq!(bag.finish().unwrap().messages, 1);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn stamps_are_k_dt_rounded_to_the_nanosecond() {
    // 30 Hz: Δt is no whole number of nanoseconds; each stamp is k·Δt rounded on its own, so
    // the stamps do not drift from the episode's time.
    let mut scenario = Scenario::default();
    scenario.world.dt = 1.0 / 30.0;
    scenario.simulation.steps = 4;
    let ep = episode(&scenario, true);
    let dir = temp_dir("stamps");
    let summary = write_episode_bag(&ep, &scenario, &dir, "stamps").unwrap();
    let stamps: Vec<u64> =
        read(&summary.mcap).into_iter().filter(|m| m.0 == "/occtrack/quadrotor0/truth").map(|m| m.1).collect();
    assert_eq!(stamps, [33_333_333, 66_666_667, 100_000_000, 133_333_333]);
    let _ = std::fs::remove_dir_all(&dir);
}

/// The largest difference between a replay's estimates and the episode's.
fn replay_gap(ep: &Episode, r: &occtrack_ros::Replay) -> f64 {
    assert_eq!(r.steps.len(), ep.records.len());
    let mut worst: f64 = 0.0;
    for (s, rec) in r.steps.iter().zip(&ep.records) {
        for (a, b) in s.quadrotor_estimates.iter().zip(&rec.quadrotor_estimates) {
            worst = worst.max((a - b).amax());
        }
        let targets: Vec<_> =
            if rec.targets.is_empty() { vec![rec.estimate] } else { rec.targets.iter().map(|t| t.estimate).collect() };
        for (a, b) in s.target_estimates.iter().zip(&targets) {
            worst = worst.max((a - b).amax());
        }
        assert_eq!(s.measurements, rec.measurements, "step {}", rec.step);
    }
    worst
}

#[test]
fn a_bag_replays_to_the_estimates_of_its_run() {
    for (model, targets) in [("position", 1), ("pixel-depth", 1), ("pixel", 1), ("position", 2)] {
        let mut scenario = Scenario::default().with_setting("sensor.model", model).unwrap();
        if targets > 1 {
            scenario = scenario.with_target_count(targets);
        }
        scenario.simulation.steps = 60;
        let scenario = scenario.validated().unwrap();
        let ep = episode(&scenario, true);
        let dir = temp_dir(&format!("replay-{model}-{targets}"));
        write_episode_bag(&ep, &scenario, &dir, "replay").unwrap();
        let contents = occtrack_ros::read_bag(&dir).unwrap();
        let r = occtrack_ros::replay(&scenario, &contents, None).unwrap();
        let gap = replay_gap(&ep, &r);
        assert!(gap <= 1e-9, "{model}, {targets} targets: replay off by {gap:e}");
        assert_eq!(r.unused_measurements, 0);
        // Errors against the bag's truth are the run's.
        let (mean, ..) = r.errors().unwrap();
        assert!((mean - ep.summary.mean_error_m).abs() < 1e-9, "{model}: {mean} vs {}", ep.summary.mean_error_m);
        let _ = std::fs::remove_dir_all(&dir);
    }
}

/// The bag `build` writes, in a fresh folder.
fn bag_of(name: &str, build: impl FnOnce(&mut BagWriter)) -> PathBuf {
    let dir = temp_dir(name);
    let mut bag = BagWriter::create(&dir, name).unwrap();
    build(&mut bag);
    bag.finish().unwrap();
    dir
}

#[test]
fn bad_bags_are_errors_that_name_the_topic() {
    let scenario = Scenario::default();
    let cmd = |t: u64| TwistStamped {
        header: occtrack_ros::messages::Header {
            stamp: occtrack_ros::messages::Time::from_nanoseconds(t),
            frame_id: "world".into(),
        },
        ..TwistStamped::default()
    };
    // Quadrotor 2's commands missing.
    let dir = bag_of("missing", |b| {
        for i in 0..2 {
            b.add(&format!("/occtrack/quadrotor{i}/cmd_vel"), 0, &cmd(0)).unwrap();
        }
    });
    let err = occtrack_ros::replay(&scenario, &occtrack_ros::read_bag(&dir).unwrap(), None).unwrap_err();
    assert!(err.to_string().contains("/occtrack/quadrotor2/cmd_vel"), "{err}");
    // Out-of-order stamps on a topic (the header's stamp; the log time is sorted).
    let dir = bag_of("order", |b| {
        b.add("/occtrack/quadrotor0/cmd_vel", 0, &cmd(200)).unwrap();
        b.add("/occtrack/quadrotor0/cmd_vel", 1, &cmd(100)).unwrap();
    });
    let err = occtrack_ros::read_bag(&dir).unwrap_err();
    assert!(matches!(err, BagReadError::OutOfOrder { index: 1, stamp: 100, previous: 200, .. }), "{err}");
    assert!(err.to_string().contains("/occtrack/quadrotor0/cmd_vel"), "{err}");
    // A known topic of another type.
    let dir = bag_of("type", |b| b.add("/occtrack/quadrotor0/cmd_vel", 0, &PointStamped::default()).unwrap());
    let err = occtrack_ros::read_bag(&dir).unwrap_err();
    assert!(matches!(err, BagReadError::Type { expected: "geometry_msgs/msg/TwistStamped", .. }), "{err}");
    assert!(err.to_string().contains("geometry_msgs/msg/PointStamped"), "{err}");
    // A truncated file, at every tenth of its length: an error, never a panic.
    let dir = bag_of("truncated", |b| {
        for k in 0..50 {
            b.add("/occtrack/quadrotor0/cmd_vel", k * 100, &cmd(k * 100)).unwrap();
        }
    });
    let file = dir.join("truncated_0.mcap");
    let bytes = std::fs::read(&file).unwrap();
    for cut in (1..10).map(|t| bytes.len() * t / 10) {
        std::fs::write(&file, &bytes[..cut]).unwrap();
        let err = occtrack_ros::read_bag(&dir).unwrap_err();
        assert!(matches!(err, BagReadError::Mcap { .. }), "cut at {cut}: {err}");
    }
    // No storage file at all.
    let empty = temp_dir("empty");
    assert!(matches!(occtrack_ros::read_bag(&empty).unwrap_err(), BagReadError::Storage(_)));
    // Measurements by a camera the scenario does not have.
    let dir = bag_of("camera", |b| {
        for i in 0..3 {
            b.add(&format!("/occtrack/quadrotor{i}/cmd_vel"), 0, &cmd(0)).unwrap();
        }
        b.add("/occtrack/camera4/sees/target", 100, &PointStamped::default()).unwrap();
    });
    let err = occtrack_ros::replay(&scenario, &occtrack_ros::read_bag(&dir).unwrap(), None).unwrap_err();
    assert!(err.to_string().contains("camera4"), "{err}");
    // Commands 0.1 s apart replayed under Δt = 0.05 s: the flight's scenario is another.
    let dir = bag_of("dt", |b| {
        for k in 0..3 {
            for i in 0..3 {
                b.add(&format!("/occtrack/quadrotor{i}/cmd_vel"), k * 100_000_000, &cmd(k * 100_000_000)).unwrap();
            }
        }
    });
    let mut fast = scenario.clone();
    fast.world.dt = 0.05;
    let err = occtrack_ros::replay(&fast, &occtrack_ros::read_bag(&dir).unwrap(), None).unwrap_err();
    assert!(err.to_string().contains("world.dt is 0.05"), "{err}");
    assert!(occtrack_ros::replay(&scenario, &occtrack_ros::read_bag(&dir).unwrap(), None).is_ok());
    // A command that is not a number.
    let dir = bag_of("nan", |b| {
        let mut bad = cmd(0);
        bad.twist.linear.y = f64::NAN;
        b.add("/occtrack/quadrotor1/cmd_vel", 0, &bad).unwrap();
    });
    let err = occtrack_ros::read_bag(&dir).unwrap_err();
    assert!(matches!(err, BagReadError::NonFinite { index: 0, .. }) && err.to_string().contains("quadrotor1"), "{err}");
    for d in ["missing", "order", "type", "truncated", "empty", "camera", "dt", "nan"] {
        let _ = std::fs::remove_dir_all(std::env::temp_dir().join(format!("occtrack-ros-{}-{d}", std::process::id())));
    }
}

#[test]
fn the_flights_planner_replayed_commands_what_was_executed() {
    // Replayed with the run's own planner, the plan at each step is made on the same belief
    // (to rounding: a fixed camera's point goes through −c + c), so it commands what the run
    // executed; a different planner does not.
    let mut scenario = Scenario::default();
    scenario.simulation.steps = 40;
    let ep = episode(&scenario, true);
    let dir = temp_dir("planner");
    write_episode_bag(&ep, &scenario, &dir, "planner").unwrap();
    let contents = occtrack_ros::read_bag(&dir).unwrap();
    let gap = |kind: PlannerKind| {
        let n = scenario.team.count;
        let mut planner = occtrack_planning::build_planner(kind, &scenario, n, scenario.simulation.seed).unwrap();
        let r = occtrack_ros::replay(&scenario, &contents, Some(planner.as_mut())).unwrap();
        r.steps.iter().flat_map(|s| s.planned.iter().zip(&s.controls).map(|(p, u)| (p - u).amax())).fold(0.0, f64::max)
    };
    let same = gap(PlannerKind::Robust);
    assert!(same <= 1e-6, "robust's replayed commands differ from the executed ones by {same:e}");
    let other = gap(PlannerKind::Hausman2016);
    assert!(other > 1e-3, "a different planner gives the same commands ({other:e}): the check is vacuous");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_damaged_bag_is_an_error_or_a_bag_never_a_panic() {
    // Seeded byte flips anywhere in a small bag's MCAP file: `read_bag` (and the replay of
    // whatever it reads) returns, whatever the damage.
    use rand::{RngExt, SeedableRng};
    let mut scenario = Scenario::default();
    scenario.simulation.steps = 4;
    let ep = episode(&scenario, true);
    let dir = temp_dir("damaged");
    let summary = write_episode_bag(&ep, &scenario, &dir, "damaged").unwrap();
    let clean = std::fs::read(&summary.mcap).unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(17);
    let (mut errors, mut read) = (0, 0);
    for _ in 0..300 {
        let mut bytes = clean.clone();
        for _ in 0..rng.random_range(1..4) {
            let at = rng.random_range(0..bytes.len());
            bytes[at] = rng.random();
        }
        std::fs::write(&summary.mcap, &bytes).unwrap();
        let outcome = std::panic::catch_unwind(|| {
            occtrack_ros::read_bag(&dir).map(|c| occtrack_ros::replay(&scenario, &c, None).is_ok())
        });
        match outcome {
            Ok(Ok(_)) => read += 1,
            Ok(Err(_)) => errors += 1,
            Err(_) => panic!("read_bag panicked on a damaged file"),
        }
    }
    assert!(errors > 0 && read > 0, "{errors} errors, {read} read: the damage never (or always) mattered");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn an_unlabelled_runs_bag_holds_the_detections_the_filter_fused() {
    // Clutter and detections the filter took for clutter are not in the bag; the detections
    // it associated are, under the target it associated them with.
    let mut scenario = Scenario::default()
        .with_setting("sensor.labelled", "false")
        .unwrap()
        .with_setting("sensor.clutter_rate", "2")
        .unwrap()
        .with_setting("sensor.detection_probability", "0.9")
        .unwrap();
    scenario.simulation.steps = 40;
    let scenario = scenario.validated().unwrap();
    let ep = episode(&scenario, true);
    let logs: Vec<_> = ep.records.iter().flat_map(|r| &r.measurement_log).collect();
    let fused = logs.iter().filter(|l| l.detection.is_none_or(|d| d.associated.is_some())).count();
    let dropped = logs.len() - fused;
    assert!(dropped > 0, "a vacuous check: the filter took nothing for clutter");
    let dir = temp_dir("unlabelled");
    let summary = write_episode_bag(&ep, &scenario, &dir, "unlabelled").unwrap();
    let sees = read(&summary.mcap).iter().filter(|m| m.0.contains("/sees/")).count();
    assert_eq!(sees, fused, "{} logged, {dropped} taken for clutter", logs.len());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_lagging_teams_bag_replays_through_its_actuators() {
    // Robots that lag (MODEL.md §2.1): the bag's cmd_vel are the commands sent; the replay flies
    // them through the scenario's actuator model, as the run's filter did, to the run's
    // estimates (1e-9), and its planner, fed the same actuator state, commands what was sent.
    // Guard: replayed as the paper's robots (each command flown at once) the estimates differ.
    let mut scenario = Scenario::default();
    scenario.quadrotor.dynamics = occtrack_core::settings::QuadrotorDynamics::FirstOrder;
    scenario.quadrotor.latency_steps = 1;
    scenario.simulation.steps = 60;
    let scenario = scenario.validated().unwrap();
    let ep = episode(&scenario, true);
    let dir = temp_dir("lagging");
    write_episode_bag(&ep, &scenario, &dir, "lagging").unwrap();
    let contents = occtrack_ros::read_bag(&dir).unwrap();
    let n = scenario.team.count;
    let mut planner =
        occtrack_planning::build_planner(PlannerKind::Robust, &scenario, n, scenario.simulation.seed).unwrap();
    let r = occtrack_ros::replay(&scenario, &contents, Some(planner.as_mut())).unwrap();
    let gap = replay_gap(&ep, &r);
    assert!(gap <= 1e-9, "replay off by {gap:e}");
    let commanded =
        r.steps.iter().flat_map(|s| s.planned.iter().zip(&s.controls).map(|(p, u)| (p - u).amax())).fold(0.0, f64::max);
    assert!(commanded <= 1e-6, "the replayed planner commands differ from the sent ones by {commanded:e}");
    let mut paper = scenario.clone();
    paper.quadrotor.dynamics = occtrack_core::settings::QuadrotorDynamics::Velocity;
    paper.quadrotor.latency_steps = 0;
    let wrong = occtrack_ros::replay(&paper, &contents, None).unwrap();
    let off = wrong
        .steps
        .iter()
        .zip(&ep.records)
        .flat_map(|(s, rec)| s.quadrotor_estimates.iter().zip(&rec.quadrotor_estimates).map(|(a, b)| (a - b).amax()))
        .fold(0.0, f64::max);
    assert!(off > 1e-3, "the paper's robots replay the same estimates ({off:e}): the check is vacuous");
    let _ = std::fs::remove_dir_all(&dir);
}
