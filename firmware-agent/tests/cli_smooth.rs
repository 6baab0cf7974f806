//! `instructnav debug smooth` end to end: a reversal with bad lines in it.

use std::process::Command;

#[test]
fn smooth_cli_reports_bad_lines_and_keeps_limits() {
    let dir = std::env::temp_dir().join(format!("instructnav-smooth-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let refs = dir.join("refs.csv");
    let mut csv = String::from("t,v_ref,w_ref\n");
    for k in 0..80 {
        let t = k as f64 * 0.05;
        let v = if k < 40 { 0.3 } else { -0.3 };
        let w = if k % 20 < 10 { 1.5 } else { -1.5 };
        match k {
            30 => csv.push_str(&format!("{t:.2},NaN,0\n")),
            31 => csv.push_str(&format!("{t:.2},0.3\n")),
            _ => csv.push_str(&format!("{t:.2},{v},{w}\n")),
        }
    }
    std::fs::write(&refs, csv).unwrap();
    let bin = env!("CARGO_BIN_EXE_instructnav");
    for smoother in ["qp", "clamp"] {
        let out = dir.join(format!("out-{smoother}.csv"));
        let o = Command::new(bin)
            .args(["debug", "smooth", "--refs"])
            .arg(&refs)
            .arg("--out")
            .arg(&out)
            .args(["--smoother", smoother])
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(
            err.contains("refs.csv:32: bad input line")
                && err.contains("refs.csv:33: bad input line"),
            "{err}"
        );
        let text = std::fs::read_to_string(&out).unwrap();
        let rows: Vec<Vec<String>> = text
            .lines()
            .skip(1)
            .map(|l| l.split(',').map(String::from).collect())
            .collect();
        assert_eq!(rows.len(), 80);
        let (mut pv, mut pw) = (0.0f64, 0.0f64);
        for r in &rows {
            let v: f64 = r[1].parse().unwrap();
            let w: f64 = r[2].parse().unwrap();
            assert!(v.abs() <= 0.31 + 1e-6 && w.abs() <= 1.9 + 1e-6, "{r:?}");
            assert!(
                (v - pv).abs() <= 0.9 * 0.05 + 1e-5 && (w - pw).abs() <= 3.2 * 0.05 + 1e-5,
                "{r:?}"
            );
            (pv, pw) = (v, w);
        }
        assert_eq!(rows[30][4], "bad_input");
        assert_eq!(rows[31][4], "bad_input");
        assert_eq!(
            rows[0][4],
            if smoother == "qp" {
                "solved"
            } else {
                "clamped"
            }
        );
    }
    let o = Command::new(bin)
        .args([
            "debug",
            "smooth",
            "--refs",
            "/nonexistent.csv",
            "--out",
            "/tmp/x.csv",
        ])
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("/nonexistent.csv"));
    std::fs::remove_dir_all(&dir).ok();
}
