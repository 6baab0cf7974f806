//! `hot_path_does_not_allocate`: after warm-up, `observe` and `apply` make no heap allocation, and a
//! control tick (tracker, smoother, safety, watchdog) makes none of its own. clarabel 0.11's `solve()`
//! rebuilds one nested timer map per call (`timers.rs`: `reset_timer("solve")` clears the sub-timers,
//! and the next `timeit!` re-creates a `HashMap` that allocates on first insert), which no setting turns
//! off; the QP tick is therefore pinned at exactly that one allocation, and the clamp tick at zero. A
//! counting global allocator counts allocations made on this test's thread while armed.

mod support;

use instructnav_agent::config::AgentConfig;
use instructnav_agent::dcon::NavAction;
use instructnav_agent::frame::{DepthView, Frame};
use instructnav_agent::geom::Pose2;
use instructnav_agent::{Agent, Decision};
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

struct Counting;

thread_local! {
    static ARMED: Cell<bool> = const { Cell::new(false) };
    static COUNT: Cell<u64> = const { Cell::new(0) };
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        if ARMED.with(|a| a.get()) {
            COUNT.with(|c| c.set(c.get() + 1));
        }
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        if ARMED.with(|a| a.get()) {
            COUNT.with(|c| c.set(c.get() + 1));
        }
        unsafe { System.realloc(p, l, n) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn counted<R>(f: impl FnOnce() -> R) -> (R, u64) {
    COUNT.with(|c| c.set(0));
    ARMED.with(|a| a.set(true));
    let r = f();
    ARMED.with(|a| a.set(false));
    (r, COUNT.with(|c| c.get()))
}

#[test]
fn hot_path_does_not_allocate() {
    let cfg = AgentConfig::embedded();
    let mut agent = Agent::new(&cfg).unwrap();
    let poses: Vec<Pose2> = (0..8)
        .map(|k| Pose2 {
            x: 0.2 * k as f32,
            y: 0.1,
            yaw: k as f32 * 0.8,
        })
        .collect();
    let frames: Vec<(Vec<f32>, Vec<u16>)> =
        poses.iter().map(|p| support::render(&cfg, *p)).collect();
    let mm: Vec<u16> = frames[0].0.iter().map(|d| (d * 1000.0) as u16).collect();
    let decisions = [
        Decision {
            action: NavAction::Explore,
            landmark: None,
            intuition_yaw: Some(0.3),
        },
        Decision {
            action: NavAction::Approach,
            landmark: Some("sofa"),
            intuition_yaw: None,
        },
        Decision {
            action: NavAction::Exit,
            landmark: Some("bedroom"),
            intuition_yaw: None,
        },
        Decision {
            action: NavAction::TurnLeft,
            landmark: Some("tv monitor"),
            intuition_yaw: Some(-1.0),
        },
    ];
    let frame =
        |k: usize| support::frame(&cfg, k as f64 * 0.2, poses[k], &frames[k].0, &frames[k].1);
    // Warm-up: first sight of every label interns it (within the preallocated arena anyway).
    for k in 0..2 {
        agent.observe(&frame(k)).unwrap();
    }
    agent.apply(&decisions[0]);
    agent.control(0.35);

    let mut total = 0;
    let mut control_allocs = 0;
    let mut ticks = 0;
    for k in 2..poses.len() {
        let (st, n) = counted(|| agent.observe(&frame(k)).unwrap());
        assert!(st.points_used > 0);
        total += n;
        let (out, n) = counted(|| agent.apply(&decisions[k % decisions.len()]));
        assert!(out.waypoint.is_some());
        total += n;
        for j in 0..4 {
            // Frames every 0.2 s, control every 0.05 s.
            let (cmd, n) = counted(|| agent.control(k as f64 * 0.2 + 0.05 * j as f64));
            assert!(cmd.watchdog.is_none(), "{cmd:?}");
            control_allocs += n;
            ticks += 1;
        }
    }
    let mm_frame = Frame {
        depth: DepthView::Millimetres(&mm),
        ..frame(0)
    };
    let (_, n) = counted(|| agent.observe(&mm_frame).unwrap());
    total += n;
    assert_eq!(
        total, 0,
        "observe / apply allocated {total} times after warm-up"
    );
    assert_eq!(
        control_allocs, ticks,
        "a QP control tick allocates exactly clarabel's timer map"
    );

    // The same with the clamp smoother: no allocation at all.
    let mut cfg2 = cfg.clone();
    cfg2.control.smoother = instructnav_agent::control::controller::SmootherKind::Clamp;
    let mut agent = Agent::new(&cfg2).unwrap();
    agent.observe(&frame(0)).unwrap();
    agent.apply(&decisions[1]);
    agent.control(0.0);
    for j in 1..8 {
        let (cmd, n) = counted(|| agent.control(0.05 * j as f64));
        assert!(cmd.watchdog.is_none(), "{cmd:?}");
        assert_eq!(n, 0, "clamp control tick {j} allocated");
    }

    // The counter itself works: an allocation while armed is seen.
    let (_, n) = counted(|| std::hint::black_box(vec![1u8; 16]));
    assert_eq!(n, 1);
}
