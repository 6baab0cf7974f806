//! `instructnav sim ...` end to end, including bad input.

use std::path::Path;
use std::process::{Command, Output};

fn run(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_instructnav"))
        .args(args)
        .output()
        .unwrap()
}

fn tmp(name: &str) -> std::path::PathBuf {
    std::env::temp_dir().join(format!("instructnav-cli-sim-{}-{name}", std::process::id()))
}

fn png_info(p: &Path) -> (u32, u32, u8) {
    let b = std::fs::read(p).unwrap();
    assert_eq!(&b[1..4], b"PNG", "{}", p.display());
    (
        u32::from_be_bytes(b[16..20].try_into().unwrap()),
        u32::from_be_bytes(b[20..24].try_into().unwrap()),
        b[24],
    )
}

#[test]
fn render_writes_the_four_pictures() {
    let out = tmp("render");
    let o = run(&[
        "sim",
        "render",
        "--seed",
        "5",
        "--out",
        out.to_str().unwrap(),
        "--sim-config",
        concat!(env!("CARGO_MANIFEST_DIR"), "/../config/sim/small.toml"),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(png_info(&out.join("rgb.png")), (160, 120, 8));
    assert_eq!(png_info(&out.join("depth.png")), (160, 120, 16));
    assert_eq!(png_info(&out.join("labels.png")), (160, 120, 8));
    assert!(png_info(&out.join("topdown.png")).0 > 100);
    std::fs::remove_dir_all(&out).ok();
}

#[test]
fn episodes_and_baseline_run_with_summary() {
    let dir = tmp("run");
    std::fs::create_dir_all(&dir).unwrap();
    let a = dir.join("a.json");
    let b = dir.join("b.json");
    for f in [&a, &b] {
        let o = run(&[
            "sim",
            "episodes",
            "--suite",
            "vln-mini",
            "--seed",
            "11",
            "--out",
            f.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    }
    assert_eq!(
        std::fs::read(&a).unwrap(),
        std::fs::read(&b).unwrap(),
        "same seed, same suite"
    );
    let out = dir.join("out");
    let o = run(&[
        "sim",
        "run",
        "--episodes",
        a.to_str().unwrap(),
        "--policy",
        "shortest-path",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    for k in ["suite", "seed", "episodes", "sr", "spl", "ne", "tl", "osr"] {
        assert!(s.get(k).is_some(), "summary lacks {k}: {s}");
    }
    assert_eq!(s["episodes"], 3);
    assert!(
        s["sr"].as_f64().unwrap() >= 0.95 && s["spl"].as_f64().unwrap() >= 0.9,
        "{s}"
    );
    assert_eq!(s["privileged"], true);
    assert_eq!(std::fs::read_dir(out.join("episodes")).unwrap().count(), 3);
    assert_eq!(std::fs::read_dir(out.join("topdown")).unwrap().count(), 3);

    // Bad input: unknown suite, malformed file, unreachable start.
    let o = run(&[
        "sim",
        "episodes",
        "--suite",
        "objnav-huge",
        "--out",
        dir.join("x.json").to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("unknown suite `objnav-huge`"));
    let bad = dir.join("bad.json");
    std::fs::write(
        &bad,
        "{\"suite\": \"x\", \"seed\": 1, \"episodes\": [{\"id\": 3}]}",
    )
    .unwrap();
    let o = run(&[
        "sim",
        "run",
        "--episodes",
        bad.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("malformed") && err.contains("bad.json"),
        "{err}"
    );
    let mut suite: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&a).unwrap()).unwrap();
    suite["episodes"][0]["start"] = serde_json::json!([-0.1, -0.1, 0.0]);
    let walled = dir.join("walled.json");
    std::fs::write(&walled, suite.to_string()).unwrap();
    let o = run(&[
        "sim",
        "run",
        "--episodes",
        walled.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("vln-mini-000") && err.contains("not on free floor"),
        "{err}"
    );
    assert!(!err.contains("panicked"), "{err}");
    std::fs::remove_dir_all(&dir).ok();
}

/// Output into a closed pipe (`instructnav ... | head -1`) ends the process without a panic.
#[test]
fn a_closed_stdout_pipe_is_no_panic() {
    let out = tmp("pipe.json");
    let mut child = Command::new(env!("CARGO_BIN_EXE_instructnav"))
        .args(["sim", "episodes", "--suite", "objnav-mini", "--out"])
        .arg(&out)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take());
    let o = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(!stderr.contains("panicked"), "{stderr}");
    std::fs::remove_file(&out).ok();
}

/// `--prompts DIR` replaces the shipped DCoN prompt (what every decision records), and a template
/// without its placeholders is refused with its file named.
#[test]
fn a_prompts_directory_replaces_the_dcon_prompt() {
    let dir = tmp("prompts");
    std::fs::create_dir_all(dir.join("good")).unwrap();
    std::fs::create_dir_all(dir.join("bad")).unwrap();
    let suite = dir.join("suite.json");
    let small = concat!(env!("CARGO_MANIFEST_DIR"), "/../config/sim/small.toml");
    let o = run(&[
        "sim",
        "episodes",
        "--suite",
        "objnav-mini",
        "--out",
        suite.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let mut s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&suite).unwrap()).unwrap();
    s["episodes"].as_array_mut().unwrap().truncate(1);
    std::fs::write(&suite, s.to_string()).unwrap();
    std::fs::write(
        dir.join("good/dcon.txt"),
        "CUSTOM PROMPT. Do {instruction}; so far {previous_plan}; seen {observed}; one of {actions}.",
    )
    .unwrap();
    std::fs::write(dir.join("bad/dcon.txt"), "no placeholders here").unwrap();
    let sim = |prompts: &Path, out: &Path| {
        run(&[
            "sim",
            "--sim-config",
            small,
            "run",
            "--episodes",
            suite.to_str().unwrap(),
            "--dcon",
            "heuristic",
            "--maps",
            "none",
            "--prompts",
            prompts.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ])
    };
    let out = dir.join("out");
    let o = sim(&dir.join("good"), &out);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let decisions = std::fs::read_to_string(out.join("decisions.jsonl")).unwrap();
    let first: serde_json::Value = serde_json::from_str(decisions.lines().next().unwrap()).unwrap();
    let prompt = first["prompt"].as_str().unwrap();
    assert!(prompt.starts_with("CUSTOM PROMPT. Do Find the"), "{prompt}");
    let o = sim(&dir.join("bad"), &dir.join("out-bad"));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("bad/dcon.txt") && err.contains("{instruction}"),
        "{err}"
    );
    std::fs::remove_dir_all(&dir).ok();
}
