//! Simulator benchmark: frames per second for depth + labels + RGB at 640x480 and 160x120 on 1 and 2
//! threads, against a per-pixel BVH cast of the same rays in the same run (the renderer before the
//! column caster), in a standard and a hard house; and episodes per minute for the shortest-path
//! policy.
//!
//! `cargo bench -p instructnav-sim --bench render`

use instructnav_sim::config::CameraSpec;
use instructnav_sim::house::House;
use instructnav_sim::policy::{RobotMode, ShortestPath};
use instructnav_sim::render::{render, Frame};
use instructnav_sim::runner::{run_suite, HouseCache};
use instructnav_sim::scene::Scene;
use instructnav_sim::{SimConfig, Suite};
use rayon::prelude::*;
use std::time::Instant;

/// Poses on the free floor of every room, four headings each.
fn poses(house: &House) -> Vec<[f32; 3]> {
    let mut poses = Vec::new();
    for (k, room) in house.rooms.iter().enumerate() {
        let [x, y] = room.center();
        if let Some(i) = house.nav.nearest_free(x, y, 3.0) {
            let (r, c) = house.grid.cell(i);
            let [x, y] = house.grid.center(r, c);
            for j in 0..4 {
                poses.push([x, y, (k * 4 + j) as f32 * 0.9]);
            }
        }
    }
    poses
}

/// Depth of every pixel by one BVH ray cast each (what `render` did before the column caster).
fn bvh_depth(scene: &Scene, cam: &CameraSpec, pose: [f32; 3], depth: &mut [f32]) {
    let (w, h) = (cam.width, cam.height);
    let f = cam.focal();
    let (c, s) = (pose[2].cos(), pose[2].sin());
    depth.par_chunks_mut(w).enumerate().for_each(|(v, row)| {
        let b = -(v as f32 - h as f32 / 2.0) / f;
        for (u, d) in row.iter_mut().enumerate() {
            let a = -(u as f32 - w as f32 / 2.0) / f;
            let dir = [c - s * a, s + c * a, b];
            *d = scene
                .cast([pose[0], pose[1], cam.height_m], dir, 40.0)
                .map_or(0.0, |hit| hit.toi);
        }
    });
}

fn median(mut ms: Vec<f64>) -> f64 {
    ms.sort_by(f64::total_cmp);
    ms[ms.len() / 2]
}

fn main() {
    let cfg = SimConfig::default();
    for (name, seed, spec) in [("standard", 3, cfg.house), ("hard", 11, cfg.hard_house)] {
        let house = House::generate(seed, &spec, cfg.robot.radius_m);
        let scene = Scene::new(&house);
        println!(
            "{name} house (seed {seed}): {:.1} m x {:.1} m, {} rooms, {} objects, {} boxes",
            house.size[0],
            house.size[1],
            house.rooms.len(),
            house.objects.len(),
            scene.boxes.len()
        );
        frames(&house, &scene, &cfg);
    }
    episodes(&cfg);
}

fn frames(house: &House, scene: &Scene, cfg: &SimConfig) {
    let poses = poses(house);
    for (w, h) in [(640, 480), (160, 120)] {
        for threads in [1, 2] {
            let mut cam = cfg.camera;
            cam.width = w;
            cam.height = h;
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            let mut frame = Frame::new(w, h);
            let mut depth = vec![0.0; w * h];
            let (mut ms, mut bvh) = (Vec::new(), Vec::new());
            let rounds = if w == 640 { 2 } else { 10 };
            pool.install(|| {
                for round in 0..rounds {
                    for (n, p) in poses.iter().enumerate() {
                        // Alternate the two, so both see the same machine state.
                        let t = Instant::now();
                        render(scene, house, &cam, *p, n as u32, &mut frame);
                        let a = t.elapsed().as_secs_f64() * 1e3;
                        let t = Instant::now();
                        bvh_depth(scene, &cam, *p, &mut depth);
                        let b = t.elapsed().as_secs_f64() * 1e3;
                        if round > 0 {
                            ms.push(a);
                            bvh.push(b);
                        }
                    }
                }
            });
            let (med, base) = (median(ms), median(bvh));
            println!(
                "  {w}x{h}, {threads} thread(s): render (depth+labels+rgb) median {med:.2} ms/frame = {:.0} fps; per-pixel BVH cast (depth only) {base:.2} ms; ratio {:.1}x (n={})",
                1e3 / med,
                base / med,
                poses.len() * (rounds - 1)
            );
        }
    }
}

fn episodes(cfg: &SimConfig) {
    let suite = Suite::generate("objnav-template", 2024, cfg).unwrap();
    let mut cache = HouseCache::default();
    for ep in &suite.episodes {
        cache.get(ep.house_seed, &suite, cfg);
    }
    let t = Instant::now();
    let (_, s) = run_suite(
        &suite,
        &mut ShortestPath::default(),
        RobotMode::Discrete,
        cfg,
        &mut cache,
        |_| {},
    )
    .unwrap();
    let secs = t.elapsed().as_secs_f64();
    println!(
        "shortest-path on objnav-template ({} episodes, houses prebuilt, no rendering): {:.0} episodes/min (SR {:.3}, SPL {:.3})",
        s.episodes,
        s.episodes as f64 / secs * 60.0,
        s.sr,
        s.spl
    );
    let t = Instant::now();
    for ep in suite.episodes.iter().take(10) {
        let _ = House::generate(ep.house_seed ^ 1, &cfg.house, cfg.robot.radius_m);
    }
    println!(
        "house generation: {:.0} ms per house",
        t.elapsed().as_secs_f64() * 1e3 / 10.0
    );
}
