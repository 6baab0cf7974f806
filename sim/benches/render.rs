//! Simulator benchmark: frames per second for depth + labels + RGB at 640x480 and 160x120 on 1 and 2
//! threads, and episodes per minute for the shortest-path policy.
//!
//! `cargo bench -p instructnav-sim --bench render`

use instructnav_sim::house::House;
use instructnav_sim::policy::{RobotMode, ShortestPath};
use instructnav_sim::render::{render, Frame};
use instructnav_sim::runner::{run_suite, HouseCache};
use instructnav_sim::scene::Scene;
use instructnav_sim::{SimConfig, Suite};
use std::time::Instant;

fn main() {
    let cfg = SimConfig::default();
    let house = House::generate(3, &cfg.house, cfg.robot.radius_m);
    let scene = Scene::new(&house);
    // Poses along the free floor of every room, looking around.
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
            let mut ms = Vec::new();
            let rounds = if w == 640 { 2 } else { 10 };
            pool.install(|| {
                for round in 0..rounds {
                    for (n, p) in poses.iter().enumerate() {
                        let t = Instant::now();
                        render(&scene, &house, &cam, *p, n as u32, &mut frame);
                        if round > 0 || rounds == 1 {
                            ms.push(t.elapsed().as_secs_f64() * 1e3);
                        }
                    }
                }
            });
            ms.sort_by(f64::total_cmp);
            let med = ms[ms.len() / 2];
            println!("render {w}x{h} depth+labels+rgb, {threads} thread(s): median {med:.1} ms/frame = {:.1} fps (n={})", 1e3 / med, ms.len());
        }
    }
    let suite = Suite::generate("objnav-template", 2024, &cfg).unwrap();
    let mut cache = HouseCache::default();
    for ep in &suite.episodes {
        cache.get(ep.house_seed, &suite, &cfg);
    }
    let t = Instant::now();
    let (_, s) = run_suite(
        &suite,
        &mut ShortestPath::default(),
        RobotMode::Discrete,
        &cfg,
        &mut cache,
        |_| {},
    )
    .unwrap();
    let secs = t.elapsed().as_secs_f64();
    println!(
        "shortest-path on objnav-val (50 episodes, houses prebuilt, no rendering): {:.0} episodes/min (SR {:.3}, SPL {:.3})",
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
