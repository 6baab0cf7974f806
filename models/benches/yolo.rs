//! The CPU detector's time per frame at 320 x 320 and 640 x 640 network inputs, on a 640 x 480
//! RGB frame (the OAK-D preview), with YOLOv8n's shapes (80 classes) and random weights written
//! here: no trained checkpoint ships with the repository, and the time does not depend on the
//! weights' values. Prints the median of 10 runs after 2 warm-up runs, and the share of it that
//! is the network (letterbox and decode + NMS are the rest).
//!
//! `cargo bench -p instructnav-models --bench yolo`

use candle_core::{Device, Tensor};
use instructnav_models::detect::letterbox::letterbox;
use instructnav_models::detect::yolo::{write_random_checkpoint, Scale};
use instructnav_models::detect::{YoloConfig, YoloDetector};
use std::time::Instant;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() {
    let dir = std::env::temp_dir().join("instructnav-bench-yolo");
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("yolov8n-random.safetensors");
    write_random_checkpoint(&file, Scale::N, 80, 1).unwrap();
    let (w, h) = (640, 480);
    let rgb: Vec<u8> = (0..w * h * 3).map(|i| ((i * 7919) % 251) as u8).collect();
    println!(
        "YOLOv8n shapes, {} threads (candle CPU), frame {w} x {h}",
        std::thread::available_parallelism().map_or(1, |n| n.get())
    );
    println!(
        "{:>6} {:>12} {:>12} {:>10}",
        "input", "frame ms", "network ms", "boxes"
    );
    for input in [320usize, 640] {
        let det = YoloDetector::load(&YoloConfig {
            weights: file.clone(),
            input,
            ..Default::default()
        })
        .unwrap();
        let (chw, _) = letterbox(&rgb, w, h, input).unwrap();
        let x = Tensor::from_vec(chw, (1, 3, input, input), &Device::Cpu).unwrap();
        let (mut frame, mut net, mut boxes) = (Vec::new(), Vec::new(), 0);
        for k in 0..12 {
            let t0 = Instant::now();
            boxes = det.detect(&rgb, w, h).unwrap().len();
            let t1 = Instant::now();
            std::hint::black_box(det.net.forward(&x).unwrap());
            let t2 = Instant::now();
            if k >= 2 {
                frame.push((t1 - t0).as_secs_f64() * 1e3);
                net.push((t2 - t1).as_secs_f64() * 1e3);
            }
        }
        println!(
            "{input:>6} {:>12.1} {:>12.1} {boxes:>10}",
            median(frame),
            median(net)
        );
    }
    std::fs::remove_file(&file).ok();
}
