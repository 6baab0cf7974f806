//! Closed loop in the simulator on the `*-mini` suites with the heuristic planner: every episode runs
//! to an outcome, the outputs are complete, and the same run twice gives identical
//! `decisions.jsonl` (the run is deterministic).

use std::path::Path;
use std::process::Command;

mod support;

fn run(out: &Path, suite: &str, extra: &[&str]) -> serde_json::Value {
    let args = ["--suite", suite, "--dcon", "heuristic"];
    support::sim_run_small(args.iter().chain(extra), out)
}

#[test]
fn heuristic_agent_closes_the_loop_deterministically_on_the_mini_suites() {
    let base = std::env::temp_dir().join(format!("instructnav-closed-loop-{}", std::process::id()));
    for suite in ["objnav-mini", "vln-mini", "ddn-mini"] {
        let a = base.join(format!("{suite}-a"));
        let b = base.join(format!("{suite}-b"));
        let sa = run(&a, suite, &["--maps", "fused"]);
        let sb = run(&b, suite, &["--maps", "none"]);
        assert_eq!(sa["episodes"], 3);
        assert_eq!(
            sa["privileged"], false,
            "the heuristic agent is not privileged"
        );
        assert_eq!(sa["dcon"], "heuristic");
        assert!(sa["decisions"].as_u64().unwrap() >= 3, "{sa}");
        let la = std::fs::read_to_string(a.join("decisions.jsonl")).unwrap();
        let lb = std::fs::read_to_string(b.join("decisions.jsonl")).unwrap();
        // Latencies are wall-clock; everything else must match.
        let strip = |s: &str| -> Vec<serde_json::Value> {
            s.lines()
                .map(|l| {
                    let mut v: serde_json::Value = serde_json::from_str(l).unwrap();
                    v.as_object_mut().unwrap().remove("latency_ms");
                    v
                })
                .collect()
        };
        assert_eq!(
            strip(&la),
            strip(&lb),
            "{suite}: decisions differ between two identical runs"
        );
        for rec in strip(&la) {
            assert!(rec["prompt"]
                .as_str()
                .unwrap()
                .contains("## Episode information"));
            assert!(
                instructnav_agent::dcon::parse::parse_dcon(rec["answer"].as_str().unwrap()).is_ok()
            );
        }
        for f in ["episodes/", "topdown/"] {
            assert_eq!(
                std::fs::read_dir(a.join(f)).unwrap().count(),
                3,
                "{suite}: {f}"
            );
        }
        assert!(
            a.join("maps").read_dir().unwrap().count() == 3,
            "{suite}: per-episode value-map pictures"
        );
        assert!(sa["sr"] == sb["sr"] && sa["spl"] == sb["spl"]);
        // ObjNav and DDN in these small houses: the heuristic finds most goals.
        if suite != "vln-mini" {
            assert!(sa["sr"].as_f64().unwrap() >= 0.66, "{suite}: {sa}");
        }
    }
    // Bad flags are clear errors.
    let o = Command::new(env!("CARGO_BIN_EXE_instructnav"))
        .args([
            "sim",
            "run",
            "--suite",
            "objnav-mini",
            "--dcon",
            "heuristic",
            "--without",
            "smell",
            "--out",
        ])
        .arg(base.join("x"))
        .output()
        .unwrap();
    assert!(
        !o.status.success()
            && String::from_utf8_lossy(&o.stderr).contains("unknown --without `smell`")
    );
    std::fs::remove_dir_all(&base).ok();
}

/// The agent on the continuous robot (20 Hz, tracker → QP → safety, back-up recovery) reaches the
/// ObjNav and DDN goals of the mini suites. It used to freeze where a path grazed the safety
/// margin (SR 0.00 on objnav-mini). Observing at 20 Hz must not fill the object arena (it did in
/// objnav-mini-001 within a minute: a microwave on a counter lost its cells to the counter and was
/// made again at every sighting, and one-cell shifts of a face between frames did not associate).
#[test]
fn the_agent_drives_the_continuous_robot_to_the_goals() {
    let base = std::env::temp_dir().join(format!("instructnav-continuous-{}", std::process::id()));
    for suite in ["objnav-mini", "ddn-mini"] {
        let s = run(
            &base.join(suite),
            suite,
            &["--maps", "none", "--robot", "continuous"],
        );
        assert_eq!(s["robot"], "continuous");
        assert!(s["sr"].as_f64().unwrap() >= 0.66, "{suite}: {s}");
        assert_eq!(s["episodes_with_full_map_arenas"], 0, "{suite}: {s}");
        for ep in std::fs::read_dir(base.join(suite).join("episodes")).unwrap() {
            let e: serde_json::Value =
                serde_json::from_slice(&std::fs::read(ep.unwrap().path()).unwrap()).unwrap();
            let m = &e["map"];
            assert_eq!(m["objects_refused"], 0, "{m}");
            assert!(
                m["objects"].as_u64().unwrap() <= m["max_objects"].as_u64().unwrap() / 2,
                "{m}"
            );
        }
    }
    std::fs::remove_dir_all(&base).ok();
}
