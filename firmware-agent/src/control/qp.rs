//! Receding-horizon velocity smoother: one small QP per tick, solved with clarabel.
//!
//! Decision variables `x = (v_0 … v_{N-1}, ω_0 … ω_{N-1})`. With `v_{-1}`, `ω_{-1}` the last command
//! sent and `r` the tracker's references:
//!
//! `min Σ_k  w_tv (v_k − r^v_k)² + w_sv (v_k − v_{k−1})² + w_tω (ω_k − r^ω_k)² + w_sω (ω_k − ω_{k−1})²`
//!
//! `s.t. |v_k| ≤ v_max, |ω_k| ≤ ω_max, |v_k − v_{k−1}| ≤ a_max·dt, |ω_k − ω_{k−1}| ≤ α_max·dt.`
//!
//! In clarabel's form `½ xᵀPx + qᵀx, Ax + s = b, s ≥ 0`: per axis `P = 2(w_t I + w_s DᵀD)` with `D`
//! the first-difference matrix (`D_0 = e_0`), `q = −2 w_t r − 2 w_s x_{−1} e_0`; `A` stacks `±I` and
//! `±D`. Only `q` and `b` depend on the tick, so the solver is built once (presolve and zero-dropping
//! off, as clarabel's data updates require) and each tick updates `q` and `b` in place.
//! The first command is finally projected onto its feasible interval (a no-op up to solver
//! tolerance), and a solver that does not report `Solved` / `AlmostSolved` gives the decelerating
//! fallback instead.

use super::{Limits, Twist};
use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};
use std::time::Instant;

/// QP weights and horizon (`[control.qp]`).
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct QpParams {
    pub horizon: usize,
    pub w_track_v: f64,
    pub w_track_w: f64,
    pub w_smooth_v: f64,
    pub w_smooth_w: f64,
    pub deadband_v: f32,
    pub deadband_w: f32,
}

/// What happened in one smoothing step.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum SmoothStatus {
    Solved,
    AlmostSolved,
    /// Per-axis clamping (the Nav2-style mode).
    Clamped,
    /// The solver failed; the decelerating fallback was sent.
    Fallback,
    /// The reference was unusable (NaN, missing); the decelerating fallback was sent.
    BadInput,
}

impl SmoothStatus {
    pub fn name(self) -> &'static str {
        match self {
            SmoothStatus::Solved => "solved",
            SmoothStatus::AlmostSolved => "almost_solved",
            SmoothStatus::Clamped => "clamped",
            SmoothStatus::Fallback => "fallback",
            SmoothStatus::BadInput => "bad_input",
        }
    }
}

impl crate::params::Params for QpParams {
    fn validate(&self) -> Result<(), crate::params::ParamError> {
        use crate::params::{count_in_range, in_range};
        count_in_range("horizon", self.horizon, 1, 200)?;
        // The Hessian must stay positive definite: some tracking weight on each axis.
        in_range("w_track_v", self.w_track_v as f32, 1e-6, 1e4)?;
        in_range("w_track_w", self.w_track_w as f32, 1e-6, 1e4)?;
        in_range("w_smooth_v", self.w_smooth_v as f32, 0.0, 1e4)?;
        in_range("w_smooth_w", self.w_smooth_w as f32, 0.0, 1e4)?;
        in_range("deadband_v", self.deadband_v, 0.0, 1.0)?;
        in_range("deadband_w", self.deadband_w, 0.0, 1.0)
    }
}

#[derive(Debug, thiserror::Error)]
#[error("cannot build the QP smoother: {0}")]
pub struct QpBuildError(String);

pub struct QpSmoother {
    params: QpParams,
    limits: Limits,
    solver: DefaultSolver<f64>,
    q: Vec<f64>,
    b: Vec<f64>,
    plan: Vec<Twist>,
}

impl QpSmoother {
    pub fn new(params: QpParams, limits: Limits) -> Result<Self, QpBuildError> {
        let n = params.horizon;
        if n == 0 {
            return Err(QpBuildError("horizon must be at least 1".into()));
        }
        let p = Self::p_matrix(&params);
        let a = Self::a_matrix(n);
        let q = vec![0.0; 2 * n];
        let b = Self::b_vector(n, &limits, Twist::ZERO);
        let settings = DefaultSettingsBuilder::default()
            .verbose(false)
            .presolve_enable(false)
            .input_sparse_dropzeros(false)
            .max_iter(100)
            // The objective is O(v²) ≈ 1e-2, so clarabel's default 1e-8 gap tolerance leaves errors
            // of ~1e-4 m/s in x when the optimum sits on a constraint; with these the N = 1 QP matches
            // the clamp smoother to 1e-6 (unit test).
            .tol_gap_abs(1e-14)
            .tol_gap_rel(1e-14)
            .tol_feas(1e-10)
            .build()
            .map_err(|e| QpBuildError(format!("{e:?}")))?;
        let cones = [SupportedConeT::NonnegativeConeT(8 * n)];
        let solver = DefaultSolver::new(&p, &q, &a, &b, &cones, settings)
            .map_err(|e| QpBuildError(e.to_string()))?;
        if !solver.is_data_update_allowed() {
            return Err(QpBuildError(
                "clarabel refuses data updates for this problem".into(),
            ));
        }
        Ok(Self {
            params,
            limits,
            solver,
            q,
            b,
            plan: vec![Twist::ZERO; n],
        })
    }

    pub fn params(&self) -> &QpParams {
        &self.params
    }

    pub fn limits(&self) -> &Limits {
        &self.limits
    }

    /// Upper triangle of `P`, column by column: the super-diagonal entry of the same axis, then the
    /// diagonal.
    fn p_matrix(pp: &QpParams) -> CscMatrix<f64> {
        let n = pp.horizon;
        let mut colptr = vec![0];
        let mut rowval = Vec::new();
        let mut nzval = Vec::new();
        for axis in 0..2 {
            let (wt, ws) = if axis == 0 {
                (pp.w_track_v, pp.w_smooth_v)
            } else {
                (pp.w_track_w, pp.w_smooth_w)
            };
            for k in 0..n {
                let j = axis * n + k;
                if k > 0 {
                    rowval.push(j - 1);
                    nzval.push(-2.0 * ws);
                }
                let dtd = if k + 1 < n { 2.0 } else { 1.0 };
                rowval.push(j);
                nzval.push(2.0 * (wt + ws * dtd));
                colptr.push(rowval.len());
            }
        }
        CscMatrix::new(2 * n, 2 * n, colptr, rowval, nzval)
    }

    /// `A` (8N x 2N): rows `[0, 2N)` `+x ≤ max`, `[2N, 4N)` `−x ≤ max`, `[4N, 6N)` `+Dx ≤ δ`,
    /// `[6N, 8N)` `−Dx ≤ δ` (the last command enters `b`).
    fn a_matrix(n: usize) -> CscMatrix<f64> {
        let m = 8 * n;
        let mut colptr = vec![0];
        let mut rowval = Vec::new();
        let mut nzval = Vec::new();
        for axis in 0..2 {
            for k in 0..n {
                let j = axis * n + k;
                let mut push = |r: usize, v: f64| {
                    rowval.push(r);
                    nzval.push(v);
                };
                push(j, 1.0);
                push(2 * n + j, -1.0);
                push(4 * n + j, 1.0);
                if k + 1 < n {
                    push(4 * n + j + 1, -1.0);
                }
                push(6 * n + j, -1.0);
                if k + 1 < n {
                    push(6 * n + j + 1, 1.0);
                }
                colptr.push(rowval.len());
            }
        }
        CscMatrix::new(m, 2 * n, colptr, rowval, nzval)
    }

    fn b_vector(n: usize, l: &Limits, prev: Twist) -> Vec<f64> {
        let mut b = vec![0.0; 8 * n];
        Self::fill_b(&mut b, n, l, prev);
        b
    }

    fn fill_b(b: &mut [f64], n: usize, l: &Limits, prev: Twist) {
        for axis in 0..2 {
            let (max, d, p) = if axis == 0 {
                (l.v_max as f64, l.dv() as f64, prev.v as f64)
            } else {
                (l.w_max as f64, l.dw() as f64, prev.w as f64)
            };
            for k in 0..n {
                let j = axis * n + k;
                b[j] = max;
                b[2 * n + j] = max;
                b[4 * n + j] = if k == 0 { d + p } else { d };
                b[6 * n + j] = if k == 0 { d - p } else { d };
            }
        }
    }

    /// One tick: `refs` are the references over the horizon (shorter is padded with its last
    /// element, empty means "stop"), `prev` the last command sent. Returns the command, the status and
    /// the solve time in microseconds; the whole predicted sequence is in [`plan`](Self::plan).
    pub fn step(&mut self, refs: &[Twist], prev: Twist) -> (Twist, SmoothStatus, f32) {
        let l = self.limits;
        let n = self.params.horizon;
        let prev = l.sanitize(prev);
        let bad = refs.iter().any(|r| !(r.v.is_finite() && r.w.is_finite()));
        if bad {
            let t = l.decelerate(prev);
            self.plan.fill(t);
            return (t, SmoothStatus::BadInput, 0.0);
        }
        let pp = self.params;
        for k in 0..n {
            let r = refs
                .get(k)
                .or(refs.last())
                .map(|r| l.sanitize(*r))
                .unwrap_or(Twist::ZERO);
            self.q[k] = -2.0 * pp.w_track_v * r.v as f64;
            self.q[n + k] = -2.0 * pp.w_track_w * r.w as f64;
        }
        self.q[0] -= 2.0 * pp.w_smooth_v * prev.v as f64;
        self.q[n] -= 2.0 * pp.w_smooth_w * prev.w as f64;
        Self::fill_b(&mut self.b, n, &l, prev);
        let t0 = Instant::now();
        let updated =
            self.solver.update_q(&self.q).is_ok() && self.solver.update_b(&self.b).is_ok();
        if updated {
            self.solver.solve();
        }
        let us = t0.elapsed().as_secs_f32() * 1e6;
        let status = match (updated, self.solver.solution.status) {
            (true, SolverStatus::Solved) => SmoothStatus::Solved,
            (true, SolverStatus::AlmostSolved) => SmoothStatus::AlmostSolved,
            _ => SmoothStatus::Fallback,
        };
        if status == SmoothStatus::Fallback {
            let t = l.decelerate(prev);
            self.plan.fill(t);
            return (t, status, us);
        }
        let x = &self.solver.solution.x;
        for k in 0..n {
            self.plan[k] = Twist {
                v: x[k] as f32,
                w: x[n + k] as f32,
            };
        }
        // Project the command actually sent onto its feasible interval, then apply the deadband
        // where zero is itself feasible.
        let v = (x[0] as f32).clamp(
            (prev.v - l.dv()).max(-l.v_max),
            (prev.v + l.dv()).min(l.v_max),
        );
        let w = (x[n] as f32).clamp(
            (prev.w - l.dw()).max(-l.w_max),
            (prev.w + l.dw()).min(l.w_max),
        );
        let v = if v.abs() < pp.deadband_v && prev.v.abs() <= l.dv() {
            0.0
        } else {
            v
        };
        let w = if w.abs() < pp.deadband_w && prev.w.abs() <= l.dw() {
            0.0
        } else {
            w
        };
        let t = Twist { v, w };
        self.plan[0] = t;
        (t, status, us)
    }

    /// The predicted commands of the last step (first = the command sent).
    pub fn plan(&self) -> &[Twist] {
        &self.plan
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::clamp::clamp_step;

    /// The shipped TurtleBot 4 limits (0.31 m/s, 1.9 rad/s, 0.9 m/s², 3.2 rad/s², 20 Hz).
    fn limits() -> Limits {
        Limits::from_robot(&crate::config::AgentConfig::embedded().robot)
    }

    fn params(n: usize, smooth: f64) -> QpParams {
        QpParams {
            horizon: n,
            w_track_v: 1.0,
            w_track_w: 1.0,
            w_smooth_v: smooth,
            w_smooth_w: smooth,
            deadband_v: 0.0,
            deadband_w: 0.0,
        }
    }

    #[test]
    fn horizon_one_without_smoothing_equals_the_clamp_smoother() {
        let l = limits();
        let mut qp = QpSmoother::new(params(1, 0.0), l).unwrap();
        let mut prev_q = Twist::ZERO;
        let mut prev_c = Twist::ZERO;
        let refs = [0.3, 0.3, -0.2, -0.3, 0.05, 1.0, -5.0, 0.0, 0.2, 0.31];
        for (k, &v) in refs.iter().cycle().take(200).enumerate() {
            let r = Twist {
                v,
                w: (k as f32 * 0.7).sin() * 2.5,
            };
            let (q, st, _) = qp.step(&[r], prev_q);
            assert_eq!(st, SmoothStatus::Solved);
            let c = clamp_step(r, prev_c, &l);
            assert!(
                (q.v - c.v).abs() < 1e-6 && (q.w - c.w).abs() < 1e-6,
                "tick {k}: qp {q:?} clamp {c:?}"
            );
            prev_q = q;
            prev_c = c;
        }
    }

    #[test]
    fn look_ahead_brakes_before_a_reversal() {
        let l = limits();
        let mut qp = QpSmoother::new(params(10, 0.5), l).unwrap();
        // Cruise forward, then the reference flips to full reverse in 5 ticks.
        let fwd = Twist { v: 0.3, w: 0.0 };
        let back = Twist { v: -0.3, w: 0.0 };
        let mut prev = Twist { v: 0.3, w: 0.0 };
        let mut prev_clamp = prev;
        let mut refs = [fwd; 10];
        for r in refs.iter_mut().skip(5) {
            *r = back;
        }
        let (t, _, _) = qp.step(&refs, prev);
        let c = clamp_step(refs[0], prev_clamp, &l);
        assert!(t.v < prev.v - 1e-3, "the QP starts braking: {t:?}");
        assert!(
            (c.v - 0.3).abs() < 1e-6,
            "the clamp smoother does not: {c:?}"
        );
        prev = t;
        prev_clamp = c;
        let _ = (prev, prev_clamp);
    }

    #[test]
    fn nan_reference_decelerates() {
        let l = limits();
        let mut qp = QpSmoother::new(params(10, 1.0), l).unwrap();
        let (t, st, _) = qp.step(
            &[Twist {
                v: f32::NAN,
                w: 0.0,
            }],
            Twist { v: 0.3, w: 1.0 },
        );
        assert_eq!(st, SmoothStatus::BadInput);
        assert!((t.v - (0.3 - l.dv())).abs() < 1e-6 && (t.w - (1.0 - l.dw())).abs() < 1e-6);
    }
}
