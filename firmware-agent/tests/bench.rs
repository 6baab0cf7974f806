//! `instructnav bench` end to end, through the binary: four shards merged equal the unsharded run
//! episode for episode; a killed run resumes and loses nothing already written; a cut line is
//! reported by number and the rest kept; two shards writing the same episode are caught at merge.
#![cfg(feature = "sim")]

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// Runs `program` in the repository root with `env` added; fails the test unless it succeeds.
fn run_ok(program: &Path, args: &[&str], env: &[(&str, &str)]) -> String {
    let out = Command::new(program)
        .current_dir(root())
        .args(args)
        .envs(env.iter().copied())
        .output()
        .expect("the program runs");
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(out.status.success(), "{program:?} {args:?} failed:\n{text}");
    text
}

fn instructnav(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_instructnav"))
        .current_dir(root())
        .args(args)
        .output()
        .expect("the binary runs")
}

fn ok(args: &[&str]) -> String {
    run_ok(Path::new(env!("CARGO_BIN_EXE_instructnav")), args, &[])
}

/// The deterministic part of every line of the results files in `dir`, by (cell, episode).
fn episodes(dir: &Path) -> BTreeMap<(String, String), serde_json::Value> {
    let mut out = BTreeMap::new();
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        let name = p.file_name().unwrap().to_string_lossy().into_owned();
        if !(name.starts_with("results") && name.ends_with(".jsonl")) {
            continue;
        }
        for line in std::fs::read_to_string(&p).unwrap().lines() {
            let Ok(mut v) = serde_json::from_str::<serde_json::Value>(line) else {
                continue;
            };
            let o = v.as_object_mut().unwrap();
            o.remove("wall_s");
            o.remove("latency_ms");
            let key = (
                o["cell"].as_str().unwrap().to_string(),
                o["episode"].as_str().unwrap().to_string(),
            );
            assert!(
                out.insert(key.clone(), v).is_none(),
                "{key:?} twice in {dir:?}"
            );
        }
    }
    out
}

/// `bench run --plan PLAN --out OUT EXTRA…`.
fn run_args<'a>(plan: &'a str, out: &'a Path, extra: &[&'a str]) -> Vec<&'a str> {
    let mut a = vec!["bench", "run", "--plan", plan, "--out", s(out)];
    a.extend_from_slice(extra);
    a
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

#[test]
fn shards_merge_to_the_unsharded_run_and_runs_resume() {
    let tmp = tempfile::tempdir().unwrap();
    let (all, sharded, report): (PathBuf, PathBuf, PathBuf) = (
        tmp.path().join("all"),
        tmp.path().join("sharded"),
        tmp.path().join("report"),
    );
    let plan = "bench/smoke.toml";
    ok(&run_args(plan, &all, &["--jobs", "2"]));
    for i in 0..4 {
        let shard = format!("{i}/4");
        ok(&run_args(
            plan,
            &sharded,
            &["--jobs", "1", "--shard", &shard],
        ));
    }
    let (a, b) = (episodes(&all), episodes(&sharded));
    assert_eq!(a.len(), 12, "2 suites x 3 episodes x 2 planners");
    assert_eq!(
        a, b,
        "the merged shards are the unsharded run, episode for episode"
    );

    // The Slurm job file and a Kubernetes Indexed Job's index variables pick the same shards.
    let slurm = tmp.path().join("slurm");
    let bin = env!("CARGO_BIN_EXE_instructnav");
    run_ok(
        &root().join("bench/slurm.sbatch"),
        &[],
        &[
            ("INSTRUCTNAV", bin),
            ("PLAN", plan),
            ("OUT", s(&slurm)),
            ("SLURM_ARRAY_TASK_ID", "1"),
            ("SLURM_ARRAY_TASK_COUNT", "4"),
            ("SLURM_CPUS_PER_TASK", "1"),
        ],
    );
    let k8s = tmp.path().join("k8s");
    run_ok(
        Path::new(bin),
        &run_args(plan, &k8s, &["--jobs", "1"]),
        &[("JOB_COMPLETION_INDEX", "2"), ("INSTRUCTNAV_SHARDS", "4")],
    );
    let read = |f: PathBuf| {
        let d = tempfile::tempdir().unwrap();
        std::fs::copy(&f, d.path().join("results.jsonl")).unwrap_or_else(|e| panic!("{f:?}: {e}"));
        episodes(d.path())
    };
    assert_eq!(
        read(slurm.join("results-1-of-4.jsonl")),
        read(sharded.join("results-1-of-4.jsonl"))
    );
    assert_eq!(
        read(k8s.join("results-2-of-4.jsonl")),
        read(sharded.join("results-2-of-4.jsonl"))
    );

    // The reports of both agree (the layout table has no wall-clock figures).
    ok(&["bench", "report", s(&all), "--out", s(&report.join("a"))]);
    ok(&[
        "bench",
        "report",
        s(&sharded),
        "--out",
        s(&report.join("b")),
    ]);
    let table = |d: &str| std::fs::read_to_string(report.join(d).join("table.csv")).unwrap();
    assert_eq!(table("a"), table("b"));
    let md = std::fs::read_to_string(report.join("a/report.md")).unwrap();
    assert!(
        md.contains("### objnav-mini") && md.contains("| heuristic |"),
        "{md}"
    );
    // The plots: real PNGs with ink on them, named in report.md, inlined in index.html.
    for name in [
        "table1-objnav-mini-sr-spl.png",
        "table1-vln-mini-latency.png",
    ] {
        let file = report.join("a").join(name);
        let d = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(&file).unwrap()));
        let mut r = d.read_info().unwrap();
        let mut buf = vec![0; r.output_buffer_size().unwrap()];
        let info = r.next_frame(&mut buf).unwrap();
        assert!(info.width >= 400 && info.height >= 100, "{name}: {info:?}");
        let ink = buf.iter().filter(|&&b| b < 200).count();
        assert!(ink > buf.len() / 50, "{name} is nearly blank");
        assert!(md.contains(&format!("]({name})")), "report.md shows {name}");
    }
    let html = std::fs::read_to_string(report.join("a/index.html")).unwrap();
    assert!(html.contains("<table>") && html.contains("data:image/png;base64,"));
    assert!(
        !html.contains(".png\""),
        "index.html needs no file beside it"
    );

    // Two shards writing the same episode: caught at merge, naming both files.
    std::fs::copy(
        sharded.join("results-0-of-4.jsonl"),
        sharded.join("results-copy.jsonl"),
    )
    .unwrap();
    let out = instructnav(&[
        "bench",
        "report",
        s(&sharded),
        "--out",
        s(&report.join("c")),
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && err.contains("results-copy.jsonl"),
        "{err}"
    );

    // Rerunning into a directory with results needs --resume.
    let out = instructnav(&run_args(plan, &all, &[]));
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--resume"));

    // A run killed after five episodes, in the middle of writing the sixth line.
    let file = all.join("results.jsonl");
    let text = std::fs::read_to_string(&file).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    let cut = format!(
        "{}\n{}",
        lines[..5].join("\n"),
        &lines[5][..lines[5].len() / 2]
    );
    std::fs::write(&file, cut).unwrap();
    let log = ok(&run_args(plan, &all, &["--jobs", "2", "--resume"]));
    assert!(
        log.contains("line 6"),
        "the cut line is reported by number:\n{log}"
    );
    assert!(log.contains("5 already done"), "{log}");
    assert_eq!(episodes(&all), a, "nothing lost, nothing run twice");
    let log = ok(&["bench", "report", s(&all), "--out", s(&report.join("d"))]);
    assert!(log.contains("line 6"), "{log}");
    assert_eq!(table("d"), table("a"));
}

#[test]
fn bad_plans_are_refused_before_anything_runs() {
    let tmp = tempfile::tempdir().unwrap();
    let plan = tmp.path().join("plan.toml");
    std::fs::write(
        &plan,
        "table = \"table1\"\nsuites = [\"objnav-mini\"]\n[[planner]]\nname = \"x\"\ndcon = \"local\"\nbackend = \"missing-backend.toml\"\n",
    )
    .unwrap();
    let out_dir = tmp.path().join("out");
    let out = instructnav(&run_args(s(&plan), &out_dir, &[]));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && err.contains("missing-backend.toml"),
        "{err}"
    );
    assert!(!out_dir.exists(), "nothing ran");
}
