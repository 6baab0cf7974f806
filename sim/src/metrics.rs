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
    Summary {
        suite: suite.to_string(),
        seed,
        policy: policy.to_string(),
        privileged,
        episodes: r.len(),
        sr: mean(&|e| e.success as u8 as f32),
        spl: mean(&|e| e.spl),
        ne: mean(&|e| if e.ne.is_finite() { e.ne } else { 0.0 }),
        tl: mean(&|e| e.tl),
        osr: mean(&|e| e.osr as u8 as f32),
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
    }
}
