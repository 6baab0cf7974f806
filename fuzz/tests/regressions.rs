//! Every fuzz target's seeds, and every input a fuzzer ever crashed on (kept in
//! `fuzz/regressions/TARGET/`), through the target's body: none may panic or abort.

use std::alloc::{GlobalAlloc, Layout, System};
use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};

/// The system allocator, remembering the largest single allocation: libFuzzer's `-malloc_limit_mb`
/// on stable, so an input that once made a count drive a huge allocation fails here too (on this
/// machine such an allocation would simply succeed, untouched).
struct Largest;

static LARGEST: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Largest {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        LARGEST.fetch_max(layout.size(), Ordering::Relaxed);
        // SAFETY: forwarded unchanged to the system allocator.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` came from `alloc` above with this layout.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        LARGEST.fetch_max(new_size, Ordering::Relaxed);
        // SAFETY: as for `alloc`.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static ALLOCATOR: Largest = Largest;

/// The most one input may allocate at once (`scripts/fuzz`'s default malloc limit).
const MALLOC_LIMIT: usize = 512 << 20;

#[test]
fn every_seed_and_every_recorded_crash_is_handled() {
    let tmp = std::env::temp_dir().join(format!("instructnav-fuzz-seeds-{}", std::process::id()));
    let regressions = Path::new(env!("CARGO_MANIFEST_DIR")).join("regressions");
    for t in instructnav_fuzz::TARGETS {
        let dir = tmp.join(t.name);
        let seeds = instructnav_fuzz::seeds::write(t.name, &dir).unwrap();
        assert!(seeds > 0, "{}: no seeds", t.name);
        let mut inputs: Vec<_> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().path())
            .collect();
        if let Ok(d) = std::fs::read_dir(regressions.join(t.name)) {
            inputs.extend(d.map(|e| e.unwrap().path()));
        }
        for f in inputs {
            let data = std::fs::read(&f).unwrap();
            eprintln!("{}: {}", t.name, f.display());
            LARGEST.store(0, Ordering::Relaxed);
            (t.body)(&data);
            let largest = LARGEST.load(Ordering::Relaxed);
            assert!(
                largest <= MALLOC_LIMIT,
                "{}: {} allocated {largest} bytes at once",
                t.name,
                f.display()
            );
        }
    }
    let _ = std::fs::remove_dir_all(&tmp);
}

#[test]
fn the_seeds_reach_past_the_first_check() {
    // Seeds that every parser rejects at once would leave the fuzzer to find the format alone.
    let tmp = std::env::temp_dir().join(format!("instructnav-fuzz-valid-{}", std::process::id()));
    instructnav_fuzz::seeds::write("gguf", &tmp).unwrap();
    for e in std::fs::read_dir(&tmp).unwrap() {
        let f = e.unwrap().path();
        let data = std::fs::read(&f).unwrap();
        let r = instructnav_models::gguf::check_header(
            &mut std::io::Cursor::new(&data),
            data.len() as u64,
        );
        assert!(r.is_ok(), "{}: {r:?}", f.display());
    }
    let _ = std::fs::remove_dir_all(&tmp);
    let configs = tmp.with_extension("config");
    instructnav_fuzz::seeds::write("config", &configs).unwrap();
    let agent = std::fs::read(configs.join("0-agent.toml")).unwrap();
    let text = String::from_utf8(agent[1..].to_vec()).unwrap();
    instructnav_agent::config::AgentConfig::from_strs(
        &text,
        Path::new("agent.toml"),
        instructnav_agent::config::EMBEDDED_ROBOT_TOML,
        Path::new("robot.toml"),
    )
    .unwrap();
    let _ = std::fs::remove_dir_all(&configs);
}
