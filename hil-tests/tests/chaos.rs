//! Endpoint chaos: the remote planner against a real loopback server that misbehaves in every way
//! a chat endpoint does (no answer, a byte a second, a reset mid-body, 429 with Retry-After, 500 /
//! 503, JSON cut short or not UTF-8, 100 MB, a correct answer after failures).
//!
//! Per fault class: the decision is answered or has failed within its deadline, the failure
//! names the endpoint and the class in one line, and memory stays bounded (the response cap). In
//! the simulator: an episode whose every other request is a fault runs to its end, every decision
//! inside its deadline. (The ROS 2 node under the same server: `ros2_loopback.rs`.)

use instructnav_agent::dcon::planner::{LlmPlanner, Planner};
use instructnav_agent::dcon::prompt::DecisionRequest;
use instructnav_hil_tests::chaos::{ChaosServer, Fault, HUGE_BYTES};
use instructnav_hil_tests::{objnav_mini_with, scratch};
use std::path::Path;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

/// The decision deadline of these tests, and each request's own timeout within it.
const DEADLINE: Duration = Duration::from_millis(2500);
const TIMEOUT_S: f64 = 1.5;
/// Slack over the deadline for the last read to notice it and the thread to wake.
const SLACK: Duration = Duration::from_millis(400);

fn planner(backend: &Path) -> LlmPlanner {
    let mut p = LlmPlanner::new(instructnav_models::build_backend(backend).unwrap(), "chaos");
    p.set_deadline(DEADLINE);
    p
}

fn request() -> (DecisionRequest, String) {
    let req = DecisionRequest {
        instruction: "Find the sofa.".into(),
        previous: vec![],
        observed: vec!["chair".into(), "sofa".into()],
    };
    let prompt = "Instruction: Find the sofa.\nObserved objects: chair, sofa\n".to_string();
    (req, prompt)
}

/// The tests run one at a time: the memory check reads the process's peak RSS.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// Peak resident memory of this process so far (kB).
fn peak_rss_kb() -> u64 {
    instructnav_agent::io::process::peak_rss_mib().map_or(0, |m| (m * 1024.0) as u64)
}

#[test]
fn every_fault_class_is_answered_or_failed_within_the_deadline_with_one_clear_reason() {
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = scratch("chaos-classes");
    let server = ChaosServer::start(vec![]);
    let backend = server.backend_file(&dir, TIMEOUT_S, 3);
    let (req, prompt) = request();
    let rss0 = peak_rss_kb();
    for fault in Fault::ALL {
        server.set_schedule(vec![fault]);
        let mut p = planner(&backend);
        let before = server.requests.load(Ordering::SeqCst);
        let t0 = Instant::now();
        let r = p.answer(&req, &prompt);
        let took = t0.elapsed();
        let asked = server.requests.load(Ordering::SeqCst) - before;
        eprintln!("{fault:?}: {took:?}, {asked} request(s): {r:?}");
        assert!(
            took <= DEADLINE + SLACK,
            "{fault:?} held the decision {took:?}"
        );
        let expect = match fault {
            Fault::NoAnswer | Fault::SlowBody => "did not answer within",
            Fault::ResetMidBody => "reading the HTTP 200 body",
            Fault::RetryAfter => "HTTP 429",
            Fault::Status(500) => "HTTP 500",
            Fault::Status(_) => "HTTP 503",
            Fault::TruncatedJson => "not a chat completion",
            Fault::Huge => "max_response_bytes",
            Fault::NonUtf8 | Fault::None => "(answered)",
        };
        match r {
            // Bytes that are not UTF-8 are replaced; the answer still parses.
            Ok(text) => {
                assert_eq!(fault, Fault::NonUtf8, "{fault:?} answered {text:?}");
                assert!(
                    instructnav_agent::dcon::parse::parse_dcon(&text).is_ok(),
                    "{text}"
                );
            }
            Err(e) => {
                let e = e.to_string();
                assert!(e.contains(expect), "{fault:?}: {e}");
                assert!(
                    e.contains(&server.base_url),
                    "{fault:?} names the endpoint: {e}"
                );
                assert!(!e.contains('\n'), "one line: {e}");
            }
        }
        // Retried: resets, 429 and 5xx (within the deadline); not retried: stalls (the deadline
        // is spent), bad bodies (the server answered).
        match fault {
            Fault::ResetMidBody | Fault::Status(_) => assert!(asked >= 2, "{fault:?}: {asked}"),
            Fault::NoAnswer | Fault::SlowBody | Fault::TruncatedJson | Fault::Huge => {
                assert_eq!(asked, 1, "{fault:?}")
            }
            _ => {}
        }
    }
    // The 100 MB body was never read whole, nor held: the client hung up after the cap.
    let sent = server.huge_bytes_sent.load(Ordering::SeqCst);
    assert!(
        sent < HUGE_BYTES / 4,
        "the client read {sent} bytes of the huge body"
    );
    let grew_mb = peak_rss_kb().saturating_sub(rss0) / 1024;
    assert!(grew_mb < 40, "peak RSS grew {grew_mb} MB");

    // A correct answer after failures: two 503s, then the answer, inside one decision.
    server.set_schedule(vec![Fault::Status(503), Fault::Status(503), Fault::None]);
    let mut p = planner(&backend);
    let t0 = Instant::now();
    let text = p.answer(&req, &prompt).unwrap();
    assert!(instructnav_agent::dcon::parse::parse_dcon(&text).is_ok());
    assert!(t0.elapsed() <= DEADLINE);
    // 429 with Retry-After 1 s then the answer: waited the server's second.
    server.set_schedule(vec![Fault::RetryAfter, Fault::None]);
    let mut p = planner(&backend);
    let t0 = Instant::now();
    assert!(p.answer(&req, &prompt).is_ok());
    assert!(
        t0.elapsed() >= Duration::from_millis(950),
        "{:?}",
        t0.elapsed()
    );
}

#[test]
fn episodes_in_the_simulator_survive_a_faulty_endpoint() {
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = scratch("chaos-sim");
    // Every other request faulty, through every class in turn.
    let mut schedule = Vec::new();
    for f in Fault::ALL {
        schedule.push(Fault::None);
        schedule.push(f);
    }
    let server = ChaosServer::start(schedule);
    let backend = server.backend_file(&dir, TIMEOUT_S, 2);
    let mut policy = objnav_mini_with(Box::new(planner(&backend)), Some(60.0));
    let records = policy.records_mut();
    let fell_back = records.iter().filter(|d| d.fallback.is_some()).count();
    let mut reasons: Vec<String> = records.iter().filter_map(|d| d.fallback.clone()).collect();
    reasons.sort();
    reasons.dedup();
    eprintln!(
        "{} decisions ({fell_back} fell back), {} requests; reasons: {reasons:#?}",
        records.len(),
        server.requests.load(Ordering::SeqCst)
    );
    assert!(records.len() >= 4, "{} decisions", records.len());
    assert!(
        fell_back >= 1 && fell_back < records.len(),
        "{fell_back} of {}",
        records.len()
    );
    for d in records.iter() {
        assert!(
            d.latency_ms <= (DEADLINE + SLACK).as_secs_f64() * 1e3,
            "decision at step {} took {:.0} ms ({:?})",
            d.step,
            d.latency_ms,
            d.fallback
        );
    }
}
