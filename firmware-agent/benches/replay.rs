//! Replay benchmark on the committed fixtures: how fast a recorded stream goes through the agent,
//! against reading and decoding the same file alone (the floor any replay pays), in one run.
//!
//! `cargo bench -p instructnav-agent --bench replay`

use instructnav_agent::config::AgentConfig;
use instructnav_agent::dcon::planner::HeuristicPlanner;
use instructnav_agent::io::mcap::bag::{Bag, BagItem};
use instructnav_agent::io::mcap::replay::{camera_from_recording, replay, ReplayOptions};
use instructnav_agent::io::ros::decode::decode;
use instructnav_agent::io::ros::topics::TopicMap;
use std::path::Path;
use std::time::Instant;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../hil-tests/fixtures");
    let out = std::env::temp_dir().join("instructnav-bench-replay.mcap");
    println!(
        "{:<20} {:>8} {:>8} {:>12} {:>12} {:>8} {:>14} {:>12}",
        "fixture",
        "stream s",
        "msgs",
        "decode ms",
        "replay ms",
        "ratio",
        "x real time",
        "observe p50"
    );
    for name in ["objnav-000.mcap", "vln-000.mcap", "ddn-001-rgb.mcap"] {
        let input = root.join(name);
        let cfg = camera_from_recording(&AgentConfig::embedded(), &input).unwrap();
        let topics = TopicMap::from_config(&cfg.ros);
        let (mut dec, mut rep, mut obs) = (Vec::new(), Vec::new(), Vec::new());
        let (mut msgs, mut span) = (0, 0.0);
        for _ in 0..7 {
            // Baseline: map the file, read every message, decode every mapped one.
            let t0 = Instant::now();
            let bag = Bag::open(&input).unwrap();
            let mut n = 0;
            for item in bag.reader() {
                if let BagItem::Message(m) = item {
                    if let Some(k) = topics.kind(m.topic()) {
                        std::hint::black_box(decode(k, m.topic(), m.type_name(), &m.data).unwrap());
                    }
                    n += 1;
                }
            }
            dec.push(t0.elapsed().as_secs_f64() * 1e3);
            msgs = n;
            // The agent: ingest, mapping, decisions, 20 Hz control, outputs written.
            let t0 = Instant::now();
            let s = replay(
                &cfg,
                &input,
                &out,
                &mut instructnav_agent::runtime::Answerer::new(Box::new(
                    HeuristicPlanner::default(),
                )),
                ReplayOptions::default(),
            )
            .unwrap();
            rep.push(t0.elapsed().as_secs_f64() * 1e3);
            obs.push(s.observe_ms_median);
            span = s.stream_end_s - s.stream_start_s;
        }
        let (d, r) = (median(dec), median(rep));
        println!(
            "{name:<20} {span:>8.1} {msgs:>8} {d:>12.1} {r:>12.1} {:>8.1} {:>14.0} {:>9.3} ms",
            r / d,
            span * 1e3 / r,
            median(obs)
        );
    }
    std::fs::remove_file(&out).ok();
}
