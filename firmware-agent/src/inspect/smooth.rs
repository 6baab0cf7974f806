//! `instructnav debug smooth`: runs the velocity smoother over a CSV of references, so it can be
//! checked from outside.
//!
//! Input rows `t,v_ref,w_ref` at the control rate (a header line starting with `t` is skipped, blank
//! lines are ignored). Each tick sees the next `horizon` references (its look-ahead), cut short before
//! the first bad row. Output rows `t,v,w,solve_us,status`. A row with a missing, extra, unparsable or
//! non-finite value is reported as a bad input line and produces the decelerating command
//! (`status = bad_input`); it never stops the run.

use crate::control::clamp::clamp_step;
use crate::control::qp::{QpSmoother, SmoothStatus};
use crate::control::{Limits, Twist};
use std::fmt::Write as _;

/// One parsed input line.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum RefRow {
    Good { t: f64, r: Twist },
    Bad { t: Option<f64> },
}

/// A problem with one input line (1-based line number).
#[derive(Debug, Clone, PartialEq)]
pub struct BadLine {
    pub line: usize,
    pub reason: String,
}

/// Parses the CSV text; returns the rows (with their line numbers) and the bad lines.
pub fn parse_refs(text: &str) -> (Vec<(usize, RefRow)>, Vec<BadLine>) {
    let mut rows = Vec::new();
    let mut bad = Vec::new();
    for (i, raw) in text.lines().enumerate() {
        let line = raw.trim();
        if line.is_empty() || (rows.is_empty() && bad.is_empty() && line.starts_with('t')) {
            continue;
        }
        let fields: Vec<&str> = line.split(',').map(str::trim).collect();
        let t = fields
            .first()
            .and_then(|f| f.parse::<f64>().ok())
            .filter(|t| t.is_finite());
        let problem = if fields.len() != 3 {
            Some(format!(
                "expected 3 fields t,v_ref,w_ref, found {}",
                fields.len()
            ))
        } else if t.is_none() {
            Some(format!("time `{}` is not a finite number", fields[0]))
        } else {
            match (fields[1].parse::<f32>(), fields[2].parse::<f32>()) {
                (Ok(v), Ok(w)) if v.is_finite() && w.is_finite() => {
                    rows.push((
                        i + 1,
                        RefRow::Good {
                            t: t.unwrap(),
                            r: Twist { v, w },
                        },
                    ));
                    None
                }
                (Ok(_), Ok(_)) => Some("v_ref or w_ref is not finite".to_string()),
                _ => Some(format!(
                    "cannot parse `{}` / `{}` as numbers",
                    fields[1], fields[2]
                )),
            }
        };
        if let Some(reason) = problem {
            rows.push((i + 1, RefRow::Bad { t }));
            bad.push(BadLine {
                line: i + 1,
                reason,
            });
        }
    }
    (rows, bad)
}

/// Smooths `rows` with the QP (or with per-axis clamping when `qp` is `None`) and returns the output
/// CSV text.
pub fn smooth_rows(
    rows: &[(usize, RefRow)],
    mut qp: Option<&mut QpSmoother>,
    limits: &Limits,
    horizon: usize,
) -> String {
    let mut out = String::from("t,v,w,solve_us,status\n");
    let mut prev = Twist::ZERO;
    let mut window: Vec<Twist> = Vec::with_capacity(horizon);
    let mut last_t = 0.0;
    for (k, (_, row)) in rows.iter().enumerate() {
        let (t, cmd, us, status) = match row {
            RefRow::Bad { t } => {
                let t = t.unwrap_or(last_t + limits.dt as f64);
                (t, limits.decelerate(prev), 0.0, SmoothStatus::BadInput)
            }
            RefRow::Good { t, .. } => {
                window.clear();
                for (_, r) in rows[k..].iter().take(horizon) {
                    match r {
                        RefRow::Good { r, .. } => window.push(*r),
                        RefRow::Bad { .. } => break,
                    }
                }
                match qp.as_deref_mut() {
                    Some(qp) => {
                        let (c, s, us) = qp.step(&window, prev);
                        (*t, c, us, s)
                    }
                    None => (
                        *t,
                        clamp_step(window[0], prev, limits),
                        0.0,
                        SmoothStatus::Clamped,
                    ),
                }
            }
        };
        let _ = writeln!(
            out,
            "{t:.3},{:.6},{:.6},{us:.1},{}",
            cmd.v,
            cmd.w,
            status.name()
        );
        prev = cmd;
        last_t = t;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bad_lines_are_reported_and_decelerate() {
        let text = "t,v_ref,w_ref\n0.00,0.3,0\n0.05,0.3,0\n0.10,nan,0\n0.15,0.3\n\n0.20,abc,1\n0.25,0.3,0\n";
        let (rows, bad) = parse_refs(text);
        assert_eq!(rows.len(), 6);
        assert_eq!(bad.iter().map(|b| b.line).collect::<Vec<_>>(), [4, 5, 7]);
        let l = Limits {
            v_max: 0.31,
            w_max: 1.9,
            a_max: 0.9,
            alpha_max: 3.2,
            dt: 0.05,
        };
        let out = smooth_rows(&rows, None, &l, 10);
        let lines: Vec<&str> = out.lines().collect();
        assert_eq!(lines.len(), 7);
        assert!(lines[1].starts_with("0.000,0.045000"), "{}", lines[1]);
        assert!(
            lines[3].starts_with("0.100,0.045000") && lines[3].ends_with("bad_input"),
            "{}",
            lines[3]
        );
        assert!(
            lines[4].starts_with("0.150,0.000000") && lines[4].ends_with("bad_input"),
            "{}",
            lines[4]
        );
    }
}
