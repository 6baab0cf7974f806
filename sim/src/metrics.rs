//! Habitat's episode metrics from geodesic distances on the true navigable grid.
//!
//! - success `S`: the robot called stop (or the step budget ended) with the success test met
//!   (ObjNav: within 1.0 m of a goal instance, VLN: within 3.0 m geodesic of the goal point, DDN:
//!   within 1.5 m of any satisfying instance);
//! - SPL `= S · l / max(p, l)`, `l` the geodesic start → goal, `p` the path length travelled;
//! - NE: geodesic distance from the final position to the goal;
//! - TL: `p`; OSR: the success test was met at any point of the trajectory.
//!
//! Habitat counts success only when the agent calls stop; an episode that runs out of steps fails.
//!
//! Also under Habitat's own names: `success`, `spl`, `soft_spl` `= (1 − d_T / d_0) · l / max(p, l)`
//! (`d_T` the final and `d_0` the start distance to the goal), `distance_to_goal` (NE),
//! `oracle_success` (OSR), `path_length` (TL), and for VLN `ndtw` `= exp(−DTW(R, Q) / (|R| · d_th))`
//! (Ilharco et al. 2019; `R` the shortest path, `Q` the robot's, both resampled every 0.25 m,
//! `d_th` = 3 m, the success radius) and `sdtw` `= success · ndtw`.
//!
//! A final position off the navigable grid (the robot pressed against furniture closer than its
//! radius) is measured from the nearest free cell that reaches the goal, plus the straight distance
//! to it (`ne_snapped`); it is never averaged as 0.

use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeResult {
    pub id: String,
    pub kind: crate::EpisodeKind,
    pub instruction: String,
    pub policy: String,
    pub success: bool,
    pub spl: f32,
    pub ne: f32,
    pub tl: f32,
    pub osr: bool,
    pub geodesic_m: f32,
    pub steps: usize,
    pub stop_called: bool,
    pub collisions: u32,
    /// Positions after every step, `[x, y]`.
    pub path: Vec<[f32; 2]>,
    #[serde(default)]
    pub soft_spl: f32,
    /// VLN only.
    #[serde(default)]
    pub ndtw: Option<f32>,
    #[serde(default)]
    pub sdtw: Option<f32>,
    /// NE was measured from the nearest reachable free cell (the end was off the grid).
    #[serde(default)]
    pub ne_snapped: bool,
    /// Whether a goal instance was ever in view (at least the detector's minimum area); `None`
    /// for policies that take no frames.
    #[serde(default)]
    pub goal_seen: Option<bool>,
    /// Why the episode failed; `None` on success.
    #[serde(default)]
    pub failure: Option<Failure>,
    /// `gt` or `detector`.
    #[serde(default)]
    pub perception: crate::detector::PerceptionMode,
}

/// Why an episode failed, first match in this order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Failure {
    /// Called stop where the success test fails (at the wrong object, or short of the goal).
    StoppedWrongPlace,
    /// Ran out of budget having moved less than 0.5 m over its last quarter.
    Stuck,
    /// Ran out of budget without a goal instance ever in view.
    NeverSawGoal,
    /// Saw a goal instance and came within the success radius, but never stopped there.
    SawGoalNotStopped,
    /// Ran out of budget otherwise (saw the goal but never reached it, or took no frames).
    Timeout,
}

impl Failure {
    pub fn name(self) -> &'static str {
        match self {
            Failure::StoppedWrongPlace => "stopped_wrong_place",
            Failure::Stuck => "stuck",
            Failure::NeverSawGoal => "never_saw_goal",
            Failure::SawGoalNotStopped => "saw_goal_not_stopped",
            Failure::Timeout => "timeout",
        }
    }

    /// The reason for an episode that did not succeed (see the variants).
    pub fn classify(
        stop_called: bool,
        path: &[[f32; 2]],
        goal_seen: Option<bool>,
        oracle_success: bool,
    ) -> Failure {
        if stop_called {
            return Failure::StoppedWrongPlace;
        }
        let tail = &path[path.len() - path.len().div_ceil(4).max(1)..];
        let last = tail[tail.len() - 1];
        let spread = tail
            .iter()
            .map(|p| (p[0] - last[0]).hypot(p[1] - last[1]))
            .fold(0.0, f32::max);
        if path.len() >= 8 && spread < 0.5 {
            return Failure::Stuck;
        }
        match goal_seen {
            Some(false) => Failure::NeverSawGoal,
            Some(true) if oracle_success => Failure::SawGoalNotStopped,
            _ => Failure::Timeout,
        }
    }
}

/// `max(0, 1 − d_T / d_0) · l / max(p, l)` (Habitat's SoftSPL; `d_0 = l` here).
pub fn soft_spl(d_final: f32, d_start: f32, p: f32) -> f32 {
    if d_start <= 0.0 {
        return 1.0;
    }
    let progress = if d_final.is_finite() {
        (1.0 - d_final / d_start).max(0.0)
    } else {
        0.0
    };
    progress * d_start / p.max(d_start)
}

/// Points of `path` at least `step` apart (the first and last always kept).
pub fn resample(path: &[[f32; 2]], step: f32) -> Vec<[f32; 2]> {
    let mut out: Vec<[f32; 2]> = Vec::new();
    for &p in path {
        if out
            .last()
            .is_none_or(|q| (p[0] - q[0]).hypot(p[1] - q[1]) >= step)
        {
            out.push(p);
        }
    }
    if let (Some(&l), Some(q)) = (path.last(), out.last()) {
        if *q != l {
            out.push(l);
        }
    }
    out
}

/// Normalised dynamic time warping `exp(−DTW(R, Q) / (|R| · d_th))`, Euclidean point costs.
pub fn ndtw(reference: &[[f32; 2]], query: &[[f32; 2]], d_th: f32) -> f32 {
    if reference.is_empty() || query.is_empty() {
        return 0.0;
    }
    let m = query.len();
    let mut prev = vec![f32::INFINITY; m + 1];
    let mut cur = vec![f32::INFINITY; m + 1];
    prev[0] = 0.0;
    for r in reference {
        cur[0] = f32::INFINITY;
        for (j, q) in query.iter().enumerate() {
            let c = (r[0] - q[0]).hypot(r[1] - q[1]);
            cur[j + 1] = c + prev[j].min(prev[j + 1]).min(cur[j]);
        }
        std::mem::swap(&mut prev, &mut cur);
    }
    (-prev[m] / (reference.len() as f32 * d_th)).exp()
}

/// `S · l / max(p, l)`.
pub fn spl(success: bool, l: f32, p: f32) -> f32 {
    if !success {
        return 0.0;
    }
    if l <= 0.0 {
        return 1.0;
    }
    l / p.max(l)
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    pub suite: String,
    pub seed: u64,
    pub policy: String,
    /// True for privileged policies (an upper bound, not a result).
    pub privileged: bool,
    pub episodes: usize,
    pub sr: f32,
    pub spl: f32,
    pub ne: f32,
    pub tl: f32,
    pub osr: f32,
    /// Habitat's names for the same means (`success` = SR, `distance_to_goal` = NE, ...).
    pub success: f32,
    pub soft_spl: f32,
    pub distance_to_goal: f32,
    pub oracle_success: f32,
    pub path_length: f32,
    /// Means over the VLN episodes; `None` without any.
    pub ndtw: Option<f32>,
    pub sdtw: Option<f32>,
    /// Episodes whose NE was measured from the nearest reachable free cell.
    pub ne_snapped: usize,
    /// Failed episodes per reason ([`Failure::name`]).
    pub failures: std::collections::BTreeMap<String, usize>,
}

pub fn summarize(
    suite: &str,
    seed: u64,
    policy: &str,
    privileged: bool,
    r: &[EpisodeResult],
) -> Summary {
    let n = r.len().max(1) as f32;
    let mean = |f: &dyn Fn(&EpisodeResult) -> f32| r.iter().map(f).sum::<f32>() / n;
    let vln: Vec<&EpisodeResult> = r.iter().filter(|e| e.ndtw.is_some()).collect();
    let vln_mean = |f: &dyn Fn(&EpisodeResult) -> f32| {
        (!vln.is_empty()).then(|| vln.iter().map(|e| f(e)).sum::<f32>() / vln.len() as f32)
    };
    let mut failures = std::collections::BTreeMap::new();
    for f in r.iter().filter_map(|e| e.failure) {
        *failures.entry(f.name().to_string()).or_insert(0) += 1;
    }
    let sr = mean(&|e| e.success as u8 as f32);
    // A non-finite NE (no reachable cell at all: cannot happen for a valid episode) would poison
    // the mean; it is counted as the start distance, the distance of no progress.
    let ne = mean(&|e| if e.ne.is_finite() { e.ne } else { e.geodesic_m });
    let tl = mean(&|e| e.tl);
    let osr = mean(&|e| e.osr as u8 as f32);
    Summary {
        suite: suite.to_string(),
        seed,
        policy: policy.to_string(),
        privileged,
        episodes: r.len(),
        sr,
        spl: mean(&|e| e.spl),
        ne,
        tl,
        osr,
        success: sr,
        soft_spl: mean(&|e| e.soft_spl),
        distance_to_goal: ne,
        oracle_success: osr,
        path_length: tl,
        ndtw: vln_mean(&|e| e.ndtw.unwrap_or(0.0)),
        sdtw: vln_mean(&|e| e.sdtw.unwrap_or(0.0)),
        ne_snapped: r.iter().filter(|e| e.ne_snapped).count(),
        failures,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spl_follows_its_definition() {
        assert_eq!(spl(false, 5.0, 5.0), 0.0);
        assert_eq!(spl(true, 5.0, 10.0), 0.5);
        assert_eq!(spl(true, 5.0, 4.0), 1.0);
        assert_eq!(spl(true, 0.0, 1.0), 1.0);
        assert_eq!(soft_spl(0.0, 4.0, 8.0), 0.5);
        assert_eq!(soft_spl(2.0, 4.0, 4.0), 0.5);
        assert_eq!(soft_spl(6.0, 4.0, 4.0), 0.0);
    }

    #[test]
    fn ndtw_is_one_on_the_reference_and_falls_with_distance() {
        let r: Vec<[f32; 2]> = (0..20).map(|i| [i as f32 * 0.25, 0.0]).collect();
        assert!((ndtw(&r, &r, 3.0) - 1.0).abs() < 1e-6);
        let off = |dy: f32| r.iter().map(|p| [p[0], dy]).collect::<Vec<_>>();
        let (a, b) = (ndtw(&r, &off(0.5), 3.0), ndtw(&r, &off(2.0), 3.0));
        assert!((a - (-0.5f32 / 3.0).exp()).abs() < 1e-5, "{a}");
        assert!(b < a && b > 0.0);
        // Dwelling on a point costs nothing extra in the warping; going elsewhere does.
        let mut q = r.clone();
        q.extend(std::iter::repeat_n([4.75, 0.0], 10));
        assert!((ndtw(&r, &q, 3.0) - 1.0).abs() < 1e-6);
        assert_eq!(
            resample(&[[0.0, 0.0], [0.1, 0.0], [0.3, 0.0], [0.35, 0.0]], 0.25).len(),
            3
        );
    }

    #[test]
    fn failures_are_classified_in_order() {
        let line: Vec<[f32; 2]> = (0..40).map(|i| [i as f32 * 0.1, 0.0]).collect();
        let still = vec![[1.0, 1.0]; 40];
        use Failure::*;
        assert_eq!(
            Failure::classify(true, &line, Some(true), true),
            StoppedWrongPlace
        );
        assert_eq!(Failure::classify(false, &still, Some(true), true), Stuck);
        assert_eq!(
            Failure::classify(false, &line, Some(false), false),
            NeverSawGoal
        );
        assert_eq!(
            Failure::classify(false, &line, Some(true), true),
            SawGoalNotStopped
        );
        assert_eq!(Failure::classify(false, &line, Some(true), false), Timeout);
        assert_eq!(Failure::classify(false, &line, None, false), Timeout);
    }

    #[test]
    fn summaries_never_average_a_missing_ne_as_zero() {
        let ep = |ne: f32, geo: f32| EpisodeResult {
            id: "e".into(),
            kind: crate::EpisodeKind::Objnav,
            instruction: String::new(),
            policy: "p".into(),
            success: false,
            spl: 0.0,
            ne,
            tl: 1.0,
            osr: false,
            geodesic_m: geo,
            steps: 1,
            stop_called: false,
            collisions: 0,
            path: vec![],
            soft_spl: 0.0,
            ndtw: None,
            sdtw: None,
            ne_snapped: false,
            goal_seen: None,
            failure: Some(Failure::Timeout),
            perception: Default::default(),
        };
        let s = summarize("s", 0, "p", false, &[ep(2.0, 5.0), ep(f32::INFINITY, 6.0)]);
        assert_eq!(s.ne, 4.0);
        assert_eq!(s.distance_to_goal, 4.0);
        assert_eq!(s.failures["timeout"], 2);
        assert_eq!(s.ndtw, None);
    }
}
