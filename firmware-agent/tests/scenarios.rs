//! The shipped scenarios against their hand-computed expectations (`*.expected.json`), through the
//! library and through the `instructnav debug value-maps` binary.

use instructnav_agent::inspect::scenario::Scenario;
use instructnav_agent::viz::npy::read_npy_f32;
use std::path::{Path, PathBuf};
use std::process::Command;

fn scenario_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/scenarios")
}

fn scenarios() -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(scenario_dir())
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| {
            p.extension().is_some_and(|e| e == "json")
                && !p.to_string_lossy().ends_with(".expected.json")
        })
        .collect();
    v.sort();
    v
}

fn grid(v: &serde_json::Value) -> Vec<f32> {
    v.as_array()
        .unwrap()
        .iter()
        .flat_map(|row| {
            row.as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_f64().unwrap() as f32)
        })
        .collect()
}

fn check(path: &Path, s: &Scenario) {
    let exp_path = path.with_extension("expected.json");
    let exp: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&exp_path).unwrap()).unwrap();
    for (name, got) in s.maps() {
        let want = grid(&exp[name]);
        assert_eq!(want.len(), got.len(), "{}: {name} size", path.display());
        for (i, (w, g)) in want.iter().zip(got).enumerate() {
            assert!(
                (w - g).abs() < 1e-5,
                "{}: {name}[{i}] = {g}, expected {w}",
                path.display()
            );
        }
    }
    let wp = s.outcome.waypoint.expect("a waypoint");
    assert_eq!(
        wp.row as u64,
        exp["waypoint"]["row"].as_u64().unwrap(),
        "{}",
        path.display()
    );
    assert_eq!(
        wp.col as u64,
        exp["waypoint"]["col"].as_u64().unwrap(),
        "{}",
        path.display()
    );
    assert!((wp.x as f64 - exp["waypoint"]["x"].as_f64().unwrap()).abs() < 1e-5);
    assert!((wp.y as f64 - exp["waypoint"]["y"].as_f64().unwrap()).abs() < 1e-5);
    let path_want: Vec<(usize, usize)> = exp["path"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| {
            (
                p[0].as_u64().unwrap() as usize,
                p[1].as_u64().unwrap() as usize,
            )
        })
        .collect();
    assert_eq!(s.path(), path_want.as_slice(), "{}: path", path.display());
}

#[test]
fn every_scenario_has_expectations_and_meets_them() {
    let all = scenarios();
    assert!(all.len() >= 5, "scenarios missing: {all:?}");
    for p in &all {
        let s = Scenario::load(p).unwrap_or_else(|e| panic!("{e}"));
        check(p, &s);
    }
}

#[test]
fn written_files_round_trip() {
    let p = scenario_dir().join("explore-frontier-intuition.json");
    let s = Scenario::load(&p).unwrap();
    let out = std::env::temp_dir().join(format!("instructnav-scenario-{}", std::process::id()));
    let files = s.write(&out).unwrap();
    assert_eq!(files.len(), 11);
    for (name, data) in s.maps() {
        let bytes = std::fs::read(out.join(format!("{name}.npy"))).unwrap();
        let (r, c, back) = read_npy_f32(&bytes).unwrap();
        assert_eq!((r, c), (4, 5));
        assert_eq!(back.as_slice(), data);
        let png = std::fs::read(out.join(format!("{name}.png"))).unwrap();
        assert_eq!(&png[1..4], b"PNG");
    }
    let wp: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("waypoint.json")).unwrap()).unwrap();
    assert_eq!(wp["row"], 2);
    assert_eq!(wp["col"], 3);
    assert_eq!(wp["path"], serde_json::json!([[1, 1], [2, 2], [2, 3]]));
    std::fs::remove_dir_all(&out).ok();
}

#[test]
fn cli_writes_the_maps_and_reports_bad_input() {
    let bin = env!("CARGO_BIN_EXE_instructnav");
    let out = std::env::temp_dir().join(format!("instructnav-cli-{}", std::process::id()));
    let scen = scenario_dir().join("corridor-approach.json");
    let o = Command::new(bin)
        .args(["debug", "value-maps", "--scenario"])
        .arg(&scen)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(String::from_utf8_lossy(&o.stdout).contains("waypoint row 0 col 3"));
    assert!(out.join("fused.png").exists());
    std::fs::remove_dir_all(&out).ok();

    let bad = std::env::temp_dir().join(format!("instructnav-bad-{}.json", std::process::id()));
    std::fs::write(&bad, r#"{"resolution": 1.0, "origin": [0, 0], "rows": ["..."], "robot": {"x": 0.5, "y": 0.5, "yaw": 0}, "action": "Fly"}"#).unwrap();
    let o = Command::new(bin)
        .args(["debug", "value-maps", "--scenario"])
        .arg(&bad)
        .args(["--out", "/tmp/unused"])
        .output()
        .unwrap();
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("unknown action `Fly`") && err.contains(&*bad.to_string_lossy()),
        "{err}"
    );
    assert!(!err.contains("panicked"), "{err}");
    std::fs::remove_file(&bad).ok();
}

fn load_err(json: &str) -> String {
    match Scenario::from_json(json, Path::new("x.json")) {
        Ok(_) => panic!("expected an error for {json}"),
        Err(e) => e.to_string(),
    }
}

#[test]
fn malformed_scenarios_get_clear_errors() {
    let base = r#""resolution": 1.0, "origin": [0, 0], "robot": {"x": 0.5, "y": 0.5, "yaw": 0}, "action": "Explore""#;
    assert!(load_err("{").contains("x.json"));
    assert!(
        load_err(&format!(r#"{{{base}, "rows": ["...", ".."]}}"#)).contains("rows[1] has 2 cells")
    );
    assert!(load_err(&format!(r#"{{{base}, "rows": [".z."]}}"#)).contains("rows[0][1] is 'z'"));
    assert!(load_err(&format!(r#"{{{base}, "rows": []}}"#)).contains("`rows` is empty"));
    assert!(load_err(&format!(
        r#"{{{base}, "rows": ["."], "legend": {{"ab": "sofa"}}}}"#
    ))
    .contains("legend key `ab`"));
    assert!(
        load_err(&format!(r#"{{{base}, "rows": ["."], "colour": 1}}"#))
            .contains("unknown field `colour`")
    );
    let neg = r#"{"resolution": -1.0, "origin": [0, 0], "rows": ["."], "robot": {"x": 0.5, "y": 0.5, "yaw": 0}, "action": "Explore"}"#;
    assert!(load_err(neg).contains("`resolution` must be positive"));
}

#[test]
fn landmark_not_in_legend_is_an_all_zero_semantic_map() {
    let json = r#"{"resolution": 1.0, "origin": [0, 0], "rows": ["..a"], "legend": {"a": "sofa"},
        "robot": {"x": 0.5, "y": 0.5, "yaw": 0}, "action": "Approach", "landmark": "fridge"}"#;
    let s = Scenario::from_json(json, Path::new("x.json")).unwrap();
    assert!(!s.outcome.landmark_found);
    assert!(s.values.semantic.iter().all(|&v| v == 0.0));
}

/// The trajectory map, normalised over the map, can outweigh the semantic map's slope near the
/// landmark: here the robot has driven the corridor up to the sofa, and the paper's argmax is the
/// corridor's far end beyond it, 2.4 m from the sofa. With `approach_radius_m` the waypoint is the
/// best reachable cell within that distance of it; the maps themselves are the same.
#[test]
fn an_approach_radius_keeps_the_waypoint_near_the_landmark() {
    let run = |radius: f32| {
        let wall = "#".repeat(70);
        let sofa_row = format!("{}a{}", ".".repeat(40), ".".repeat(29));
        let trajectory: Vec<[f32; 2]> = (5..39).map(|c| [c as f32 * 0.1 + 0.05, 0.15]).collect();
        let json = serde_json::json!({
            "resolution": 0.1, "origin": [0, 0],
            "rows": [wall, sofa_row, sofa_row, sofa_row, ".".repeat(70), ".".repeat(70), wall],
            "legend": {"a": "sofa"}, "robot": {"x": 3.85, "y": 0.15, "yaw": 0},
            "trajectory": trajectory, "robot_radius_m": 0.05,
            "action": "Approach", "landmark": "sofa", "approach_radius_m": radius
        })
        .to_string();
        Scenario::from_json(&json, Path::new("x.json")).unwrap()
    };
    // The sofa: x in [4.0, 4.1], y in [0.3, 0.6].
    let to_sofa = |s: &Scenario| {
        let wp = s.outcome.waypoint.unwrap();
        let dx = (4.0 - wp.x).max(wp.x - 4.1).max(0.0);
        dx.hypot((0.3 - wp.y).max(wp.y - 0.6).max(0.0))
    };
    let (paper, near) = (run(0.0), run(0.8));
    assert!(to_sofa(&paper) > 2.0, "{:?}", paper.outcome);
    assert!(to_sofa(&near) <= 0.8, "{:?}", near.outcome);
    assert!(near.outcome.error.is_none(), "{:?}", near.outcome);
    assert_eq!(paper.values.fused, near.values.fused);
}
