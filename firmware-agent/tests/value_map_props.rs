//! Property tests: on random maps every value map is in [0, 1] and zero off the navigable set, and
//! the fused map is zero off it and bounded by the sum of the weights; the waypoint is the best
//! reachable cell, or with an approach radius the best reachable cell that near the landmark.

use instructnav_agent::config::ValueProfile;
use instructnav_agent::dcon::NavAction;
use instructnav_agent::geom::Pose2;
use instructnav_agent::map::{CellClass, GridSpec, WorldMap};
use instructnav_agent::values::{Footprint, IntuitionCone, ValueMaps, ValueQuery, Weights};
use proptest::prelude::*;

type Case = (
    usize,
    usize,
    Vec<u8>,
    Vec<(usize, usize)>,
    Pose2,
    usize,
    bool,
    Option<f32>,
    Option<f32>,
);

fn arb_case() -> impl Strategy<Value = Case> {
    (2usize..20, 2usize..20).prop_flat_map(|(rows, cols)| {
        (
            Just(rows),
            Just(cols),
            proptest::collection::vec(0u8..6, rows * cols),
            proptest::collection::vec((0..rows, 0..cols), 0..6),
            (0.0f32..cols as f32, 0.0f32..rows as f32, -4.0f32..4.0)
                .prop_map(|(x, y, yaw)| Pose2 { x, y, yaw }),
            0usize..8,
            any::<bool>(),
            proptest::option::of(-4.0f32..4.0),
            proptest::option::of(0.2f32..1.5),
        )
    })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(300))]
    #[test]
    fn maps_are_bounded_and_zero_off_navigable((rows, cols, cells, visited, robot, action, reference, iyaw, radius) in arb_case()) {
        let spec = GridSpec { rows, cols, resolution: 0.25, origin: [0.0, 0.0] };
        let mut map = WorldMap::new(spec, 4, 4, 16);
        let sofa = map.labels.intern("sofa").unwrap();
        let inst = map.new_object(sofa, 0).unwrap();
        for (i, &k) in cells.iter().enumerate() {
            let cell = spec.cell_of_index(i);
            match k {
                0..=2 => map.set_class(cell, CellClass::Navigable),
                3 => map.set_class(cell, CellClass::Obstacle),
                4 => { map.set_class(cell, CellClass::Obstacle); map.assign_object(cell, inst, 0); }
                _ => {}
            }
        }
        for (r, c) in visited {
            let [x, y] = spec.center(r, c);
            map.push_pose(x, y, 0.0);
        }
        let robot = Pose2 { x: robot.x * 0.25, y: robot.y * 0.25, yaw: robot.yaw };
        let q = ValueQuery {
            robot,
            action: NavAction::ALL[action].normalise(None).0,
            landmark: Some(sofa),
            intuition: iyaw.map(|yaw| IntuitionCone { yaw, hfov: 1.4, range: 3.0 }),
            profile: if reference { ValueProfile::ReferenceCode } else { ValueProfile::Paper },
            weights: Weights::ONES,
            // Closes the cells next to obstacles, except within two cells of the robot.
            footprint: Footprint { contact_m: 0.3, escape_m: 0.5 },
            approach_radius_m: radius.unwrap_or(0.0),
        };
        let mut v = ValueMaps::new(spec, 0.5);
        let wp = v.compute(&map, &q);
        for i in 0..spec.len() {
            let nav = map.is_navigable(i);
            for (name, m) in [("semantic", &v.semantic), ("action", &v.action), ("trajectory", &v.trajectory), ("intuition", &v.intuition)] {
                prop_assert!((0.0..=1.0).contains(&m[i]), "{name}[{i}] = {}", m[i]);
                if !nav { prop_assert_eq!(m[i], 0.0, "{}[{}] off the navigable set", name, i); }
            }
            prop_assert!(v.fused[i] >= 0.0 && v.fused[i] <= 4.0 + 1e-5);
            if !nav { prop_assert_eq!(v.fused[i], 0.0); }
        }
        // The waypoint is the best cell the robot can reach.
        for i in 0..spec.len() {
            prop_assert!(!v.reachable[i] || map.is_navigable(i), "reachable cells are navigable");
        }
        let any_reachable = (0..spec.len()).any(|i| v.reachable[i]);
        prop_assert_eq!(wp.is_some(), any_reachable);
        // Brute force: the cells within the approach radius of a sofa cell (centre to centre).
        let sofa_cells: Vec<usize> = (0..spec.len()).filter(|&i| map.object_label(i) == Some(sofa)).collect();
        let near = |i: usize| {
            let (r, c) = spec.cell_of_index(i);
            sofa_cells.iter().any(|&j| {
                let (rj, cj) = spec.cell_of_index(j);
                let d = (r as f32 - rj as f32).hypot(c as f32 - cj as f32) * spec.resolution;
                d <= radius.unwrap_or(0.0) + 1e-4
            })
        };
        let restricted = radius.is_some() && q.action == NavAction::Approach && !sofa_cells.is_empty();
        let candidates: Vec<usize> = (0..spec.len()).filter(|&i| v.reachable[i]).collect();
        let near_ones: Vec<usize> = candidates.iter().copied().filter(|&i| restricted && near(i)).collect();
        if let Some(w) = wp {
            let at = spec.index(w.row, w.col);
            prop_assert!(v.reachable[at]);
            let pool = if near_ones.is_empty() { &candidates } else { &near_ones };
            prop_assert!(pool.contains(&at), "waypoint {:?} outside the approach radius", w);
            prop_assert!(pool.iter().all(|&i| v.fused[i] <= w.value));
        }
    }
}
