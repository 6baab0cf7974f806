//! The baselines that prove the metrics: the privileged shortest-path follower must score
//! SR ≥ 0.95 and SPL ≥ 0.90 on every suite (else the metrics or the geometry are wrong); the random
//! policy must do far worse. The `*-mini` suites run here; `*-val` figures are in docs/benchmarks.md.

use instructnav_sim::policy::{RandomPolicy, RobotMode, ShortestPath};
use instructnav_sim::runner::{run_suite, HouseCache};
use instructnav_sim::{SimConfig, Suite};

#[test]
fn shortest_path_follower_scores_near_perfect_and_random_does_not() {
    let cfg = SimConfig::default();
    let mut cache = HouseCache::default();
    for name in ["objnav-mini", "vln-mini", "ddn-mini"] {
        let suite = Suite::generate(name, 2024, &cfg).unwrap();
        for mode in [RobotMode::Discrete, RobotMode::Continuous] {
            let (res, s) = run_suite(
                &suite,
                &mut ShortestPath::default(),
                mode,
                &cfg,
                &mut cache,
                |_| {},
            )
            .unwrap();
            eprintln!("{name} {mode:?}: {s:?}");
            for r in &res {
                eprintln!(
                    "  {} success {} spl {:.3} l {:.2} p {:.2} ne {:.2} steps {} collisions {}",
                    r.id, r.success, r.spl, r.geodesic_m, r.tl, r.ne, r.steps, r.collisions
                );
            }
            assert!(s.sr >= 0.95 && s.spl >= 0.90, "{name} {mode:?}: {s:?}");
            assert!(s.privileged);
        }
        let (_, s) = run_suite(
            &suite,
            &mut RandomPolicy::new(1),
            RobotMode::Discrete,
            &cfg,
            &mut cache,
            |_| {},
        )
        .unwrap();
        eprintln!("{name} random: {s:?}");
        assert!(s.spl < 0.5, "{name} random: {s:?}");
        assert!(!s.privileged);
    }
}
