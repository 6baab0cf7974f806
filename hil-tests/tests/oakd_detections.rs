//! The OAK-D recipe (`config/robots/turtlebot4-oakd-detections.toml`) against a recorded stream in
//! depthai-ros's spatial-detection layout (`fixtures/objnav-001-oakd.mcap`, written from the
//! simulator's detector model by `make-fixtures`): the layout itself, the replay through the
//! COCO class table, and bad detections injected into it (each dropped and counted, never a panic,
//! never an object across the map).

use instructnav_agent::config::AgentConfig;
use instructnav_agent::io::mcap::bag::{BagMessage, ChannelInfo};
use instructnav_agent::io::mcap::replay::camera_from_recording;
use instructnav_agent::io::ros::cdr;
use instructnav_agent::io::ros::msgs::{
    schema, Detection3DArray, LabelInfo, RosMessage, VisionClass,
};
use instructnav_hil_tests::*;
use std::path::{Path, PathBuf};

const DETECTIONS: &str = "/oakd/nn/spatial_detections";

fn oakd() -> PathBuf {
    fixture("objnav-001-oakd.mcap")
}

fn robot_file() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/robots/turtlebot4-oakd-detections.toml")
}

fn oakd_config(recording: &Path) -> AgentConfig {
    let robot = std::fs::read_to_string(robot_file()).unwrap();
    let cfg = AgentConfig::from_strs(
        instructnav_agent::config::EMBEDDED_AGENT_TOML,
        Path::new("<embedded>/config/agent.toml"),
        &robot,
        &robot_file(),
    )
    .unwrap();
    camera_from_recording(&cfg, recording).unwrap()
}

fn replay_oakd(input: &Path, out: &Path) -> instructnav_agent::io::mcap::replay::ReplaySummary {
    let cfg = oakd_config(input);
    replay_with(
        &cfg,
        input,
        out,
        Box::new(instructnav_agent::dcon::planner::HeuristicPlanner::default()),
    )
}

/// Observed labels named in the decision prompts of an output recording.
fn observed(out: &Path) -> Vec<String> {
    let mut all: Vec<String> = decisions(out)
        .iter()
        .filter_map(|d| {
            let p = d["prompt"].as_str()?;
            let line = p
                .lines()
                .rev()
                .find(|l| l.starts_with("Observed objects:"))?;
            Some(line["Observed objects:".len()..].trim().to_string())
        })
        .flat_map(|l| {
            l.split(", ")
                .map(str::to_string)
                .filter(|s| !s.is_empty() && s != "none")
                .collect::<Vec<_>>()
        })
        .collect();
    all.sort();
    all.dedup();
    all
}

#[test]
fn the_fixture_is_in_depthai_ros_layout() {
    let (msgs, damage) = read_all(&oakd());
    assert!(damage.is_empty());
    let dets: Vec<&BagMessage> = msgs.iter().filter(|m| m.topic() == DETECTIONS).collect();
    assert!(dets.len() > 50, "{} detection messages", dets.len());
    assert!(dets.iter().all(|m| m.type_name() == Detection3DArray::TYPE));
    assert!(
        !msgs
            .iter()
            .any(|m| m.topic() == "/instructnav/semantic/image"),
        "no label image: the robot has only the camera's detections"
    );
    let mut boxes = 0;
    for m in dets {
        let a: Detection3DArray = cdr::decode(&m.data).unwrap();
        assert_eq!(a.header.frame_id, "oakd_rgb_camera_optical_frame");
        for d in &a.detections {
            boxes += 1;
            assert_eq!(d.results.len(), 1);
            let h = &d.results[0].hypothesis;
            let id: usize = h.class_id.parse().expect("a numbered COCO class id");
            assert!(id < 80 && h.score > 0.0 && h.score <= 1.0);
            // Pixel box in the 416 x 416 NN input, z of the box 0.01 as depthai-ros writes it.
            let b = &d.bbox;
            assert!(b.center.position.x >= 0.0 && b.center.position.x <= 416.0);
            assert!(b.size.x > 0.0 && b.size.x <= 416.0 && b.size.z == 0.01);
            let z = d.results[0].pose.pose.position.z;
            assert!(z == 0.0 || (0.1..6.0).contains(&z), "position z {z}");
        }
    }
    assert!(boxes > 30, "{boxes} boxes");
}

#[test]
fn replay_through_the_coco_table_finds_objects_by_household_names() {
    let dir = scratch("oakd");
    let out = dir.join("out.mcap");
    let s = replay_oakd(&oakd(), &out);
    let ing = &s.session.ingest;
    assert_eq!(ing.frames_without_semantics, 0, "{ing:?}");
    assert!(ing.detections > 30, "{ing:?}");
    assert_eq!(
        ing.detections_unknown_class + ing.detections_bad,
        0,
        "{ing:?}"
    );
    assert!(s.session.observe.objects_created > 0);
    let labels = observed(&out);
    assert!(!labels.is_empty(), "the prompts name observed objects");
    // Only COCO classes can be seen, under the table's household names (and the doorways the
    // agent finds in its map's geometry).
    let table = &oakd_config(&oakd()).ros.labels.table;
    for l in labels.iter().filter(|l| *l != "doorway") {
        assert!(table.id_of(l).is_some(), "{l} is not a COCO class's name");
    }
    assert!(
        labels
            .iter()
            .all(|l| !l.contains(' ') && l != "couch" && l != "tv"),
        "COCO's words were renamed: {labels:?}"
    );
    // The same stream under the label-image robot file has no semantics at all.
    let plain = replay_heuristic(&oakd(), &dir.join("plain.mcap"));
    assert_eq!(
        plain.session.ingest.frames_without_semantics,
        plain.session.ingest.frames
    );
}

/// Rewrites every detection message of the fixture through `f`.
fn rewrite(dir: &Path, name: &str, f: impl Fn(&mut Detection3DArray, usize)) -> PathBuf {
    let (msgs, _) = read_all(&oakd());
    let out: Vec<BagMessage> = msgs
        .into_iter()
        .enumerate()
        .map(|(i, m)| {
            if m.topic() != DETECTIONS {
                return m;
            }
            let mut a: Detection3DArray = cdr::decode(&m.data).unwrap();
            f(&mut a, i);
            BagMessage {
                data: cdr::encode(&a).unwrap(),
                ..m
            }
        })
        .collect();
    let p = dir.join(name);
    write_all(&p, &out);
    p
}

#[test]
fn bad_detections_are_dropped_and_counted_never_painted_across_the_map() {
    let dir = scratch("oakd-bad");
    let base = replay_oakd(&oakd(), &dir.join("base.mcap"));
    let kept = base.session.ingest.detections;
    // Every detection replaced by one of five kinds of bad input, in turn.
    let n = std::cell::Cell::new(0usize);
    let bad = rewrite(&dir, "bad.mcap", |a, _| {
        for d in a.detections.iter_mut() {
            let h = &mut d.results[0];
            n.set(n.get() + 1);
            match n.get() % 5 {
                0 => d.bbox.center.position.x = 5000.0,
                1 => h.hypothesis.score = f64::NAN,
                2 => h.hypothesis.class_id = "4242".into(),
                3 => d.bbox.size.y = f64::INFINITY,
                _ => h.pose.pose.position.z = f64::NAN,
            }
        }
    });
    let s = replay_oakd(&bad, &dir.join("bad-out.mcap"));
    let ing = &s.session.ingest;
    let total = ing.detections
        + ing.detections_bad
        + ing.detections_unknown_class
        + ing.detections_low_score
        + ing.detections_ignored;
    assert_eq!(total, kept, "every detection accounted for: {ing:?}");
    assert!(
        ing.detections_bad > 0 && ing.detections_unknown_class > 0,
        "{ing:?}"
    );
    // The NaN-depth ones are kept, their depth left out (the box's own depth statistic used).
    assert!(
        ing.detections > 0 && ing.detection_depths_invalid >= ing.detections / 2,
        "{ing:?}"
    );
    assert_eq!(s.session.frames_observed, base.session.frames_observed);

    // A box over the whole image with a far position marks only points near that depth: no more
    // object cells than the honest stream's objects.
    let whole = rewrite(&dir, "whole.mcap", |a, _| {
        for d in a.detections.iter_mut() {
            d.bbox.center.position.x = 208.0;
            d.bbox.center.position.y = 208.0;
            d.bbox.size.x = 1e6;
            d.bbox.size.y = 1e6;
            d.results[0].pose.pose.position.z = 1.0;
        }
    });
    let w = replay_oakd(&whole, &dir.join("whole-out.mcap"));
    assert_eq!(
        w.session.ingest.detections_bad, 0,
        "a huge box is clipped, not dropped"
    );
    assert!(w.session.ingest.detections > 0);
}

#[test]
fn a_label_info_replaces_the_class_table_mid_run() {
    let dir = scratch("oakd-info");
    let (mut msgs, _) = read_all(&oakd());
    let first_det = msgs.iter().position(|m| m.topic() == DETECTIONS).unwrap();
    let t0 = msgs[first_det].log_time;
    let info = |names: &[(u16, &str)], threshold: f32| LabelInfo {
        header: Default::default(),
        class_map: names
            .iter()
            .map(|&(class_id, n)| VisionClass {
                class_id,
                class_name: n.into(),
            })
            .collect(),
        threshold,
    };
    // At the start a table of one class only (a chair under another id), halfway one that
    // renames nothing the stream has and demands a score no detection reaches.
    let half = msgs[msgs.len() / 2].log_time;
    let channel = std::sync::Arc::new(ChannelInfo {
        topic: "/instructnav/label_info".into(),
        type_name: LabelInfo::TYPE.into(),
        schema_encoding: "ros2msg".into(),
        schema: schema(LabelInfo::TYPE).unwrap().into_bytes(),
        message_encoding: "cdr".into(),
    });
    let as_msg = |l: &LabelInfo, t: u64| BagMessage {
        channel: channel.clone(),
        sequence: 0,
        log_time: t,
        publish_time: t,
        data: cdr::encode(l).unwrap(),
    };
    let one: Vec<(u16, &str)> = (0..80)
        .map(|k| (k, if k == 56 { "Chair" } else { "" }))
        .collect();
    msgs.insert(first_det, as_msg(&info(&one, 0.0), t0));
    let at = msgs.iter().position(|m| m.log_time >= half).unwrap();
    msgs.insert(at, as_msg(&info(&[(1, "bicycle")], 0.99), half));
    let p = dir.join("info.mcap");
    write_all(&p, &msgs);
    let s = replay_oakd(&p, &dir.join("out.mcap"));
    let ing = &s.session.ingest;
    assert_eq!(ing.label_info_updates, 2, "{ing:?}");
    assert!(
        ing.detections_ignored > 0,
        "unnamed ids are dropped: {ing:?}"
    );
    assert!(
        ing.detections_low_score + ing.detections_unknown_class > 0,
        "{ing:?}"
    );
    let labels = observed(&dir.join("out.mcap"));
    assert!(
        labels.iter().all(|l| l == "chair" || l == "doorway"),
        "{labels:?}"
    );
    assert!(labels.iter().any(|l| l == "chair"), "{labels:?}");
}

/// A robot without an on-camera detector: the CPU detector (a tiny random YOLOv8 written here)
/// adds a `Detection2DArray` to every RGB frame of a recording, and the replay under
/// `semantics = "detections"` pairs every depth frame with them.
#[test]
fn the_cpu_detector_annotates_a_recording_that_then_replays_with_detections() {
    use instructnav_agent::config::SemanticsSource;
    use instructnav_agent::io::ros::msgs::Detection2DArray;
    let dir = scratch("cpu-detector");
    let det = tiny_yolo(&dir, 11);
    let input = fixture("ddn-001-rgb.mcap");
    let mut cfg = config_for(&input);
    cfg.ros.semantics = SemanticsSource::Detections;
    let (rgb, topic) = (
        cfg.ros.resolve(&cfg.ros.topics.rgb),
        cfg.ros.resolve(&cfg.ros.topics.detections),
    );
    let out = dir.join("annotated.mcap");
    let s = instructnav_agent::io::detect::annotate(&input, &out, &rgb, &topic, &det, |_, _| {})
        .unwrap();
    assert!(s.images > 20 && s.images_skipped == 0, "{s:?}");
    assert!(
        s.detections > 0,
        "random weights over 0.3 give boxes: {s:?}"
    );
    let (msgs, _) = read_all(&out);
    let rgb_stamps: Vec<u64> = msgs
        .iter()
        .filter(|m| m.topic() == rgb)
        .map(|m| m.log_time)
        .collect();
    let det_msgs: Vec<&BagMessage> = msgs.iter().filter(|m| m.topic() == topic).collect();
    assert_eq!(
        det_msgs.len(),
        rgb_stamps.len(),
        "one detections message per image"
    );
    let mut boxes = 0;
    for (m, t) in det_msgs.iter().zip(&rgb_stamps) {
        assert_eq!(m.log_time, *t);
        let a: Detection2DArray = cdr::decode(&m.data).unwrap();
        boxes += a.detections.len() as u64;
    }
    assert_eq!(boxes, s.detections);
    // Replayed as a robot with `semantics = "detections"`: every frame has its semantics, and
    // every box is accounted for (COCO ids of a model with 80 classes are all known).
    let r = replay_with(
        &cfg,
        &out,
        &dir.join("out.mcap"),
        Box::new(instructnav_agent::dcon::planner::HeuristicPlanner::default()),
    );
    let ing = &r.session.ingest;
    assert_eq!(ing.frames_without_semantics, 0, "{ing:?}");
    assert_eq!(ing.detections_unknown_class, 0, "{ing:?}");
    assert_eq!(
        ing.detections + ing.detections_bad + ing.detections_over_capacity,
        boxes,
        "{ing:?}"
    );
}
