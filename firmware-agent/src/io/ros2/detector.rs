//! The CPU detector as a ROS 2 node (`instructnav detect --live`, features `ros2` and
//! `local-models`): subscribes to the robot file's RGB topic (best effort), runs the detector on
//! the newest image (older ones waiting are skipped and counted: the camera outruns a CPU
//! detector), and publishes a `vision_msgs/Detection2DArray` with that image's header on the
//! detections topic (best effort), as [`crate::io::detect::to_message`] makes it. The agent node
//! then reads them with `semantics = "detections"`.

use super::{advertise, node, sensor_qos, subscribe, RosError};
use crate::config::AgentConfig;
use crate::io::detect::{rgb_pixels, to_message};
use crate::io::ros::msgs::{Detection2DArray, Image};
use instructnav_models::detect::YoloDetector;
use ros2_client::Context;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

/// What the node did.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct DetectorNodeStats {
    pub images: u64,
    /// Images superseded by a newer one before the detector got to them.
    pub images_skipped: u64,
    /// Images that could not be read (encoding, size).
    pub images_bad: u64,
    pub detections: u64,
    pub published: u64,
    pub ms_per_image_median: f64,
}

/// Runs until `stop` is set.
pub fn run_detector_node(
    ctx: &Context,
    cfg: &AgentConfig,
    det: &YoloDetector,
    stop: &Arc<AtomicBool>,
) -> Result<DetectorNodeStats, RosError> {
    let ros = &cfg.ros;
    let mut n = node(ctx, &ros.namespace, &format!("{}_detector", ros.node_name))?;
    let (rgb, out) = (
        ros.resolve(&ros.topics.rgb),
        ros.resolve(&ros.topics.detections),
    );
    let sub = subscribe::<Image>(&mut n, &rgb, sensor_qos())?;
    let publisher = advertise::<Detection2DArray>(&mut n, &out, sensor_qos())?;
    tracing::info!("detector node: {rgb} -> {out}");
    let mut s = DetectorNodeStats::default();
    let mut times = Vec::new();
    while !stop.load(Ordering::Relaxed) {
        let mut newest = None;
        loop {
            match sub.take() {
                Ok(Some((m, _))) => {
                    if newest.replace(m).is_some() {
                        s.images_skipped += 1;
                    }
                }
                Ok(None) => break,
                Err(e) => {
                    tracing::warn!("topic {rgb}: cannot read a message: {e:?}");
                    break;
                }
            }
        }
        let Some(img) = newest else {
            std::thread::sleep(Duration::from_millis(5));
            continue;
        };
        s.images += 1;
        let px = match rgb_pixels(&img) {
            Ok(p) => p,
            Err(e) => {
                s.images_bad += 1;
                if s.images_bad == 1 {
                    tracing::warn!("topic {rgb}: {e} (logged once, counted)");
                }
                continue;
            }
        };
        let t0 = std::time::Instant::now();
        let dets = det
            .detect(&px, img.width as usize, img.height as usize)
            .map_err(|e| RosError::Planner(format!("detector: {e}")))?;
        times.push(t0.elapsed().as_secs_f64() * 1e3);
        s.detections += dets.len() as u64;
        match publisher.publish(to_message(&img, &dets)) {
            Ok(()) => s.published += 1,
            Err(e) => tracing::warn!("topic {out}: cannot publish: {e:?}"),
        }
    }
    times.sort_by(f64::total_cmp);
    s.ms_per_image_median = times.get(times.len() / 2).copied().unwrap_or(0.0);
    Ok(s)
}
