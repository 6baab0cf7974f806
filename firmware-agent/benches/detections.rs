//! Per-frame cost of the detections path on a 640 x 480 camera: decoding a `Detection3DArray`
//! (CDR) and ingesting it (class table, boxes), then `Agent::observe` of the frame with those
//! boxes, against the same frame without detections (the baseline, in the same run); and one
//! doorway search over a 20 m x 20 m seen window.
//!
//! `cargo bench -p instructnav-agent --bench detections`

use instructnav_agent::agent::Agent;
use instructnav_agent::config::{AgentConfig, SemanticsSource};
use instructnav_agent::frame::{DepthView, Frame, Semantics};
use instructnav_agent::geom::Pose2;
use instructnav_agent::io::ros::cdr;
use instructnav_agent::io::ros::msgs::{
    Detection3D, Detection3DArray, Header, ObjectHypothesisWithPose, RosMessage,
};
use instructnav_agent::io::ros::sync::Ingest;
use instructnav_agent::io::ros::topics::Input;
use instructnav_agent::map::CellClass;
use instructnav_agent::perception::doorways::DoorwayFinder;
use std::time::Instant;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn time(reps: usize, mut f: impl FnMut()) -> f64 {
    let mut t = Vec::with_capacity(reps);
    for _ in 0..reps {
        let t0 = Instant::now();
        f();
        t.push(t0.elapsed().as_secs_f64() * 1e3);
    }
    median(t)
}

fn message(n: usize) -> Detection3DArray {
    let detections = (0..n)
        .map(|k| {
            let mut d = Detection3D::default();
            let mut h = ObjectHypothesisWithPose::default();
            h.hypothesis.class_id = (56 + k % 8).to_string();
            h.hypothesis.score = 0.8;
            h.pose.pose.position.z = 1.5 + (k % 5) as f64 * 0.5;
            d.results.push(h);
            d.bbox.center.position.x = 40.0 + (k * 37 % 340) as f64;
            d.bbox.center.position.y = 60.0 + (k * 53 % 300) as f64;
            (d.bbox.size.x, d.bbox.size.y, d.bbox.size.z) = (80.0, 90.0, 0.01);
            d
        })
        .collect();
    Detection3DArray {
        header: Header::new(1.0, "oakd_rgb_camera_optical_frame"),
        detections,
    }
}

fn main() {
    let mut cfg = AgentConfig::embedded();
    cfg.ros.semantics = SemanticsSource::Detections3d;
    cfg.ros.detections_image = Some([416, 416]);
    cfg.perception.doorways.enabled = false;
    let (w, h) = (cfg.camera.width, cfg.camera.height);
    // A wall 3 m ahead with the floor in front of it (a plausible depth image).
    let depth: Vec<f32> = (0..w * h)
        .map(|i| if i / w > h / 2 + 40 { 1.2 } else { 3.0 })
        .collect();
    let topic = cfg.ros.resolve(&cfg.ros.topics.detections);
    println!("camera {w}x{h}, stride {}", cfg.perception.pixel_stride);
    println!(
        "{:>6} {:>10} {:>12} {:>12} {:>12} {:>8}",
        "boxes", "CDR bytes", "decode+ingest", "observe", "observe/0", "ratio"
    );
    let mut agent = Agent::new(&cfg).unwrap();
    fn frame<'a>(w: usize, h: usize, depth: &'a [f32], semantics: Semantics<'a>) -> Frame<'a> {
        Frame {
            stamp: 0.0,
            pose: Pose2::default(),
            width: w,
            height: h,
            depth: DepthView::Metres(depth),
            rgb: None,
            semantics,
        }
    }
    let base = time(200, || {
        agent
            .observe(&frame(w, h, &depth, Semantics::None))
            .unwrap();
    });
    for n in [1usize, 10, 50] {
        let bytes = cdr::encode(&message(n)).unwrap();
        let mut ingest = Ingest::new(&cfg);
        let mut dets = Vec::new();
        let t_ingest = time(200, || {
            let m: Detection3DArray = cdr::decode(&bytes).unwrap();
            std::hint::black_box(ingest.push(&topic, Input::Detections3d(m)).unwrap());
        });
        // The boxes as the ingest makes them, for observe.
        let m: Detection3DArray = cdr::decode(&bytes).unwrap();
        assert_eq!(Detection3DArray::TYPE, "vision_msgs/msg/Detection3DArray");
        let mut one = Ingest::new(&cfg);
        let _ = one.push(&topic, Input::Detections3d(m));
        let depth_msg = instructnav_agent::io::ros::msgs::Image {
            header: Header::new(1.0, "oakd"),
            height: h as u32,
            width: w as u32,
            encoding: "32FC1".into(),
            is_bigendian: 0,
            step: w as u32 * 4,
            data: depth.iter().flat_map(|z| z.to_le_bytes()).collect(),
        };
        let odom = instructnav_agent::io::ros::msgs::Odometry {
            header: Header::new(1.0, "odom"),
            ..Default::default()
        };
        let odom_topic = cfg.ros.resolve(&cfg.ros.topics.odom);
        let _ = one.push(&odom_topic, Input::Odom(odom));
        let depth_topic = cfg.ros.resolve(&cfg.ros.topics.depth);
        for i in one.push(&depth_topic, Input::Depth(depth_msg)).unwrap() {
            if let instructnav_agent::io::ros::sync::Ingested::Frame(f) = i {
                dets = f.detections.clone();
            }
        }
        assert_eq!(dets.len(), n, "every box reaches the frame");
        let views: Vec<_> = dets.iter().map(|d| d.view()).collect();
        let t_obs = time(200, || {
            agent
                .observe(&frame(w, h, &depth, Semantics::Masks(&views)))
                .unwrap();
        });
        println!(
            "{n:>6} {:>10} {t_ingest:>10.3} ms {t_obs:>9.3} ms {base:>9.3} ms {:>8.2}",
            bytes.len(),
            t_obs / base
        );
    }
    // Doorway search: a 20 m x 20 m seen window of 4 x 4 rooms with a door in every wall.
    let mut map = Agent::new(&AgentConfig::embedded()).unwrap().map;
    let (r0, c0) = (200usize, 200usize);
    for r in r0..r0 + 400 {
        for c in c0..c0 + 400 {
            let (lr, lc) = ((r - r0) % 100, (c - c0) % 100);
            let wall = lr < 2 || lc < 2;
            let door = (lr < 2 && (40..58).contains(&lc)) || (lc < 2 && (40..58).contains(&lr));
            let class = if wall && !door {
                CellClass::Obstacle
            } else {
                CellClass::Navigable
            };
            map.set_class((r, c), class);
        }
    }
    let mut finder = DoorwayFinder::new(&AgentConfig::embedded().perception.doorways);
    let t = time(20, || finder.search(&map));
    println!(
        "doorway search, 400 x 400 cells seen: {t:.2} ms median, {} doorways",
        finder.doorways().len()
    );
}
