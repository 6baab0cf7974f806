//! Perception on a synthetic room: floor becomes navigable, walls and objects obstacles, labels
//! become instances, and bad depth is skipped and counted.

mod support;

use instructnav_agent::config::AgentConfig;
use instructnav_agent::dcon::NavAction;
use instructnav_agent::frame::{DepthView, Frame, FrameError, Semantics};
use instructnav_agent::geom::Pose2;
use instructnav_agent::map::CellClass;
use instructnav_agent::{Agent, Decision};

fn frame<'a>(cfg: &AgentConfig, pose: Pose2, depth: &'a [f32], ids: &'a [u16]) -> Frame<'a> {
    support::frame(cfg, 0.0, pose, depth, ids)
}

fn class_at(agent: &Agent, x: f32, y: f32) -> CellClass {
    let s = agent.map.spec;
    let (r, c) = s.cell_of(x, y).unwrap();
    agent.map.class(s.index(r, c))
}

#[test]
fn a_look_around_maps_floor_walls_and_objects() {
    let cfg = AgentConfig::embedded();
    let mut agent = Agent::new(&cfg).unwrap();
    for k in 0..12 {
        let pose = Pose2 {
            x: 0.0,
            y: 0.0,
            yaw: k as f32 * std::f32::consts::TAU / 12.0,
        };
        let (depth, ids) = support::render(&cfg, pose);
        let st = agent.observe(&frame(&cfg, pose, &depth, &ids)).unwrap();
        assert!(st.floor_hits > 0 && st.obstacle_hits > 0, "{st:?}");
    }
    assert_eq!(class_at(&agent, 1.5, 0.0), CellClass::Navigable);
    assert_eq!(class_at(&agent, 3.0, -1.5), CellClass::Navigable);
    assert_eq!(
        class_at(&agent, 5.02, 0.0),
        CellClass::Obstacle,
        "east wall"
    );
    assert_eq!(
        class_at(&agent, 4.02, 0.0),
        CellClass::Obstacle,
        "sofa front"
    );
    assert_eq!(
        class_at(&agent, 8.0, 0.0),
        CellClass::Unknown,
        "beyond the wall"
    );
    let labels: Vec<&str> = agent.map.observed_labels().map(|(_, n)| n).collect();
    assert_eq!(labels, ["sofa", "tv_monitor"]);
    // Twelve overlapping views of the same sofa are one instance, not twelve.
    let sofa = agent.map.labels.find("sofa").unwrap();
    assert_eq!(
        agent
            .map
            .objects()
            .iter()
            .filter(|o| o.label == sofa && o.cells > 0)
            .count(),
        1
    );

    let out = agent.apply(&Decision {
        action: NavAction::Approach,
        landmark: Some("sofa"),
        intuition_yaw: None,
    });
    assert!(out.landmark_found);
    let wp = out.waypoint.unwrap();
    // Distance from the waypoint to the sofa box [4.0, 4.9] x [-1, 1].
    let dx = (4.0 - wp.x).max(wp.x - 4.9).max(0.0);
    let dy = (-1.0 - wp.y).max(wp.y - 1.0).max(0.0);
    assert!(dx.hypot(dy) < 0.3, "waypoint next to the sofa: {wp:?}");
    assert!(out.error.is_none(), "{out:?}");
    assert!(out.path_cells > 10);
}

#[test]
fn invalid_depth_is_skipped_and_counted() {
    let cfg = AgentConfig::embedded();
    let mut agent = Agent::new(&cfg).unwrap();
    let pose = Pose2::default();
    let (mut depth, ids) = support::render(&cfg, pose);
    let n = depth.len();
    for (i, d) in depth.iter_mut().enumerate() {
        match i % 4 {
            0 => *d = f32::NAN,
            1 => *d = 0.0,
            2 => *d = 80.0,
            _ => {}
        }
    }
    let st = agent.observe(&frame(&cfg, pose, &depth, &ids)).unwrap();
    let used = (n / 16) as u64; // stride 4 samples only pixel columns ≡ 0 (mod 4): all NaN
    assert_eq!(st.depth_invalid, used, "{st:?}");
    assert_eq!(st.points_used, 0);

    // Millimetre depth with zeros as holes.
    let mm: Vec<u16> = support::render(&cfg, pose)
        .0
        .iter()
        .enumerate()
        .map(|(i, d)| if i % 8 == 0 { 0 } else { (d * 1000.0) as u16 })
        .collect();
    let f = Frame {
        depth: DepthView::Millimetres(&mm),
        ..frame(&cfg, pose, &depth, &ids)
    };
    let st = agent.observe(&f).unwrap();
    assert!(st.depth_invalid > 0 && st.floor_hits > 0, "{st:?}");
}

#[test]
fn malformed_frames_are_rejected_without_changes() {
    let cfg = AgentConfig::embedded();
    let mut agent = Agent::new(&cfg).unwrap();
    let (depth, ids) = support::render(&cfg, Pose2::default());
    let mut f = frame(&cfg, Pose2::default(), &depth[..100], &ids);
    assert!(matches!(
        agent.observe(&f),
        Err(FrameError::DepthLength { .. })
    ));
    f.depth = DepthView::Metres(&depth);
    f.width = 320;
    assert!(matches!(
        agent.observe(&f),
        Err(FrameError::SizeMismatch { .. })
    ));
    f.width = cfg.camera.width;
    f.pose.x = f32::NAN;
    assert_eq!(agent.observe(&f).unwrap_err(), FrameError::BadPose);
    f.pose.x = 1000.0;
    assert_eq!(agent.observe(&f).unwrap_err(), FrameError::RobotOutsideMap);
    f.pose.x = 0.0;
    f.semantics = Semantics::LabelImage {
        ids: &ids[..10],
        labels: &support::LABELS,
    };
    assert!(matches!(
        agent.observe(&f),
        Err(FrameError::SemanticsLength { .. })
    ));
    assert!(agent.map.bounds().is_empty(), "nothing was integrated");
}

#[test]
fn memory_report_lists_every_arena() {
    let cfg = AgentConfig::embedded();
    let agent = Agent::new(&cfg).unwrap();
    let r = agent.memory_report();
    assert!(r.arenas.len() >= 10);
    assert!(r.arenas.iter().all(|(_, b)| *b > 0), "{r}");
    // 800 x 800 cells: the f32 value grids alone are 7 x 2.56 MB.
    assert!(r.total() > 20 << 20 && r.total() < 200 << 20, "{r}");
}

#[test]
fn detections_with_masks_give_the_same_objects_as_the_label_image() {
    use instructnav_agent::frame::Detection;
    let mut cfg = AgentConfig::embedded();
    // Each object is in view for a frame or two: count it at once.
    cfg.perception.object_min_frames = 1;
    let (w, h) = (cfg.camera.width, cfg.camera.height);
    let mut by_image = Agent::new(&cfg).unwrap();
    let mut by_masks = Agent::new(&cfg).unwrap();
    for k in 0..6 {
        let pose = Pose2 {
            x: 0.3,
            y: 0.2,
            yaw: k as f32 * 1.05,
        };
        let (depth, ids) = support::render(&cfg, pose);
        by_image.observe(&frame(&cfg, pose, &depth, &ids)).unwrap();
        // One full-frame mask per label present, with its bounding box.
        let masks: Vec<(usize, Vec<u8>, [u32; 4])> = (1..=support::LABELS.len())
            .filter_map(|l| {
                let mask: Vec<u8> = ids.iter().map(|&i| (i as usize == l) as u8).collect();
                let (mut u0, mut v0, mut u1, mut v1) = (w, h, 0, 0);
                for (p, &m) in mask.iter().enumerate() {
                    if m != 0 {
                        let (u, v) = (p % w, p / w);
                        (u0, v0, u1, v1) = (u0.min(u), v0.min(v), u1.max(u + 1), v1.max(v + 1));
                    }
                }
                (u1 > u0).then_some((l, mask, [u0 as u32, v0 as u32, u1 as u32, v1 as u32]))
            })
            .collect();
        let dets: Vec<Detection> = masks
            .iter()
            .map(|(l, mask, bbox)| Detection {
                label: support::LABELS[l - 1],
                score: 0.9,
                mask,
                bbox: *bbox,
                depth_m: None,
            })
            .collect();
        let f = Frame {
            semantics: Semantics::Masks(&dets),
            ..frame(&cfg, pose, &depth, &ids)
        };
        by_masks.observe(&f).unwrap();
    }
    let labels = |a: &Agent| {
        a.map
            .observed_labels()
            .map(|(_, n)| n.to_string())
            .collect::<Vec<_>>()
    };
    assert_eq!(labels(&by_image), labels(&by_masks));
    assert!(!labels(&by_masks).is_empty());
    // The same cells carry the same labels either way.
    let spec = by_image.map.spec;
    for i in 0..spec.len() {
        let a = by_image
            .map
            .object_label(i)
            .map(|l| by_image.map.labels.name(l).to_string());
        let b = by_masks
            .map
            .object_label(i)
            .map(|l| by_masks.map.labels.name(l).to_string());
        assert_eq!(a, b, "cell {i}");
    }
}

/// A detector's box around a near chair also covers the wall behind it: only the chair's points
/// become the chair (the box's depth band), unless the band is opened wide.
#[test]
fn a_box_over_a_near_object_does_not_paint_the_wall_behind() {
    use instructnav_agent::perception::boxes::OwnedDetection;
    use instructnav_agent::perception::synthetic::{BoxRoom, LabelledBox};
    let chair = LabelledBox {
        min: [2.0, -0.25, 0.0],
        max: [2.5, 0.25, 0.9],
        label: 1,
    };
    let room = BoxRoom {
        min: [-1.0, -2.5],
        max: [5.0, 2.5],
        height: 2.5,
        boxes: vec![chair],
    };
    let chair_cells = |band: [f32; 2], measured: Option<f64>| {
        let mut cfg = AgentConfig::embedded();
        cfg.perception.box_depth_band_m = band;
        cfg.perception.object_min_frames = 1;
        let c = &cfg.camera;
        let (w, h) = (c.width, c.height);
        let mut depth = vec![0.0; w * h];
        let mut ids = vec![0u16; w * h];
        let pose = Pose2 {
            x: 0.0,
            y: 0.0,
            yaw: 0.0,
        };
        room.render(c, pose, &mut depth, &mut ids);
        // The chair's pixel box, widened by half its width on each side (a loose detector box).
        let (mut u0, mut v0, mut u1, mut v1) = (w, h, 0, 0);
        for v in 0..h {
            for u in 0..w {
                if ids[v * w + u] == 1 {
                    (u0, v0, u1, v1) = (u0.min(u), v0.min(v), u1.max(u + 1), v1.max(v + 1));
                }
            }
        }
        let bw = (u1 - u0) as f64;
        let det = OwnedDetection::from_box(
            "chair",
            0.9,
            [(u0 + u1) as f64 / 2.0, (v0 + v1) as f64 / 2.0],
            [2.0 * bw, (v1 - v0) as f64],
            w,
            h,
        )
        .unwrap();
        let det = match measured {
            Some(z) => det.with_depth(z),
            None => det,
        };
        let dets = [det.view()];
        let mut agent = Agent::new(&cfg).unwrap();
        agent
            .observe(&Frame {
                stamp: 0.0,
                pose,
                width: w,
                height: h,
                depth: DepthView::Metres(&depth),
                rgb: None,
                semantics: Semantics::Masks(&dets),
            })
            .unwrap();
        let label = agent.map.labels.find("chair").unwrap();
        let s = agent.map.spec;
        let mut xs = Vec::new();
        for i in 0..s.rows * s.cols {
            if agent.map.object_label(i) == Some(label) {
                let (r, c) = s.cell_of_index(i);
                xs.push(s.center(r, c)[0]);
            }
        }
        xs
    };
    let banded = chair_cells([0.3, 0.8], None);
    assert!(!banded.is_empty());
    assert!(
        banded.iter().all(|&x| (1.8..=2.8).contains(&x)),
        "{banded:?}"
    );
    // With the detector's measured depth (a Detection3D's position, the chair's centre at
    // 2.25 m), the band is around it: the chair again, not the wall.
    let measured = chair_cells([100.0, 100.0], Some(2.25));
    assert!(!measured.is_empty());
    assert!(
        measured.iter().all(|&x| (1.6..=2.9).contains(&x)),
        "{measured:?}"
    );
    let open = chair_cells([100.0, 100.0], None);
    assert!(
        open.iter().any(|&x| x > 4.5),
        "the whole box paints the wall"
    );
}
