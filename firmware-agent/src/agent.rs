//! The deterministic core: [`Agent::new`] allocates every arena, then `observe` (mapping), `apply`
//! (value maps, waypoint, path) run without allocating.

use crate::config::AgentConfig;
use crate::control::qp::QpBuildError;
use crate::control::{ControlOutput, Controller, Twist};
use crate::dcon::NavAction;
use crate::frame::{Frame, FrameError, Semantics};
use crate::geom::Pose2;
use crate::map::{Cell, CellClass, GridSpec, LabelId, WorldMap};
use crate::perception::doorways::DoorwayFinder;
use crate::perception::objects::ObjectScratch;
use crate::perception::{for_line, ObserveStats, Projector};
use crate::plan::{AStar, PlanError, PlanParams};
use crate::values::{Footprint, IntuitionCone, ValueMaps, ValueQuery, Waypoint, Weights};

/// Step-cost multiplier for cells inside the robot radius of an obstacle (see `plan::astar`).
pub const LETHAL_COST: f32 = 50.0;

/// Around the robot, cells its bare footprint would touch stay open to the planner so that it can
/// leave a tight spot (see [`Footprint`]): a little more than the footprint's radius, so the way out
/// reaches a cell it fits on.
pub const ESCAPE_M: f32 = 0.3;

/// What the LLM / VLM decided, borrowed from the backend's answer.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Decision<'a> {
    pub action: NavAction,
    pub landmark: Option<&'a str>,
    /// World yaw of the view the multimodal model picked, if any.
    pub intuition_yaw: Option<f32>,
}

/// The result of one `apply`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct PlanOutcome {
    pub action: NavAction,
    /// Whether the (normalised) landmark is an observed label.
    pub landmark_found: bool,
    pub waypoint: Option<Waypoint>,
    pub path_cells: usize,
    pub error: Option<PlanError>,
}

#[derive(Debug, Clone)]
struct Scratch {
    /// Per strided point: its cell index if the point is in the obstacle band, else `u32::MAX`.
    point_cell: Vec<u32>,
    floor_cells: Vec<u32>,
    obstacle_cells: Vec<u32>,
    /// Per grid cell: the frame number that last listed it (de-duplicates endpoints without clearing).
    stamp: Vec<u32>,
    objects: ObjectScratch,
    /// Depths of one detection box's points (capacity: every ray).
    box_depths: Vec<f32>,
}

/// Why an agent could not be built.
#[derive(Debug, thiserror::Error)]
pub enum AgentError {
    #[error(transparent)]
    Control(#[from] QpBuildError),
}

pub struct Agent {
    cfg: AgentConfig,
    pub controller: Controller,
    /// Newest pose stamp (frames and odometry) and newest sensor frame stamp, for the watchdog.
    last_stamp: Option<f64>,
    last_frame_stamp: Option<f64>,
    pub map: WorldMap,
    projector: Projector,
    /// Value maps and A* of the lock-step decisions ([`Agent::apply`]).
    pub planning: PlanningCore,
    /// The path being followed (the last plan's, whether planned here or [`adopted`](Agent::adopt)).
    followed: Vec<Cell>,
    scratch: Scratch,
    /// Doorways from the map's geometry, searched every `[perception.doorways] every_frames`.
    pub doorways: DoorwayFinder,
    frame_no: u32,
    pose: Pose2,
    totals: ObserveStats,
    outcome: Option<PlanOutcome>,
}

/// What turns a [`Decision`] into a waypoint and a path: the value maps and A* with the parameters
/// they take from the config. The agent holds one for lock-step decisions; the robot node runs a
/// second one on its decision thread against a snapshot of the map, so that a decision never
/// delays a control tick (see `io::ros2`).
pub struct PlanningCore {
    pub values: ValueMaps,
    astar: AStar,
    params: PlanParams,
    footprint: Footprint,
    hfov: f32,
    range: f32,
    profile: crate::config::ValueProfile,
    approach_radius_m: f32,
    weights: Weights,
}

impl PlanningCore {
    /// Allocates the value maps and the A* arenas for maps of `spec`'s size.
    pub fn new(cfg: &AgentConfig, spec: GridSpec) -> Self {
        let v = &cfg.values;
        PlanningCore {
            values: ValueMaps::new(
                spec,
                cfg.robot.radius_m
                    + cfg.control.safety.margin_m
                    + cfg.map.resolution_m
                    + cfg.plan.inflation_margin_m,
            ),
            astar: AStar::new(
                spec,
                cfg.arena.astar_open_capacity,
                cfg.arena.max_path_cells,
            ),
            params: plan_params(cfg),
            footprint: footprint(cfg),
            hfov: cfg.camera.hfov(),
            range: cfg.camera.depth_max_m,
            profile: v.profile,
            approach_radius_m: v.approach_radius_m,
            weights: Weights {
                semantic: v.w_semantic,
                action: v.w_action,
                trajectory: v.w_trajectory,
                intuition: v.w_intuition,
            },
        }
    }

    /// Forgets every cached field (a new episode, or a map whose grid moved).
    pub fn reset(&mut self, spec: GridSpec) {
        self.values.reset(spec);
        self.astar.reset(spec);
    }

    pub fn set_weights(&mut self, w: Weights) {
        self.weights = w;
    }

    /// The value maps of `d` on `map` for the robot at `robot`, the waypoint and the A* path to it.
    pub fn plan(&mut self, map: &WorldMap, robot: Pose2, d: &Decision) -> PlanOutcome {
        if self.astar_spec() != map.spec {
            self.reset(map.spec);
        }
        let (action, landmark) = d.action.normalise(d.landmark);
        let landmark: Option<LabelId> = landmark.and_then(|l| map.labels.find(l));
        let q = ValueQuery {
            robot,
            action,
            landmark,
            intuition: d.intuition_yaw.map(|yaw| IntuitionCone {
                yaw,
                hfov: self.hfov,
                range: self.range,
            }),
            profile: self.profile,
            weights: self.weights,
            footprint: self.footprint,
            approach_radius_m: self.approach_radius_m,
        };
        plan_decision(&mut self.values, &mut self.astar, map, &q, &self.params)
    }

    /// The path of the last successful [`plan`](Self::plan), as cells (start first).
    pub fn path(&self) -> &[Cell] {
        self.astar.path()
    }

    fn astar_spec(&self) -> GridSpec {
        self.astar.spec()
    }

    pub fn memory(&self) -> impl Iterator<Item = (&'static str, usize)> {
        self.values.memory().into_iter().chain(self.astar.memory())
    }
}

/// Bytes held per arena.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct MemoryReport {
    pub arenas: Vec<(&'static str, usize)>,
}

impl MemoryReport {
    pub fn total(&self) -> usize {
        self.arenas.iter().map(|a| a.1).sum()
    }
}

impl std::fmt::Display for MemoryReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        for (name, bytes) in &self.arenas {
            writeln!(
                f,
                "  {name:<22} {:>10.2} MiB",
                *bytes as f64 / (1 << 20) as f64
            )?;
        }
        write!(
            f,
            "  {:<22} {:>10.2} MiB",
            "total",
            self.total() as f64 / (1 << 20) as f64
        )
    }
}

impl Agent {
    /// Allocates every arena from `cfg`; the grid is centred on the map-frame origin (see
    /// [`reset`](Self::reset) to centre it on a start pose).
    pub fn new(cfg: &AgentConfig) -> Result<Self, AgentError> {
        let spec = cfg.map.spec();
        let projector = Projector::new(&cfg.camera, cfg.perception.pixel_stride);
        let points = projector.rays().len().min(cfg.arena.max_points_per_frame);
        let mut agent = Self {
            controller: Controller::new(cfg)?,
            last_stamp: None,
            last_frame_stamp: None,
            map: WorldMap::new(
                spec,
                cfg.arena.max_objects,
                cfg.arena.max_labels,
                cfg.arena.max_trajectory,
            ),
            planning: PlanningCore::new(cfg, spec),
            followed: Vec::with_capacity(cfg.arena.max_path_cells),
            scratch: Scratch {
                point_cell: vec![u32::MAX; projector.rays().len()],
                box_depths: Vec::with_capacity(projector.rays().len()),
                floor_cells: Vec::with_capacity(points),
                obstacle_cells: Vec::with_capacity(points),
                stamp: vec![0; spec.len()],
                objects: ObjectScratch::new(points, cfg.arena.max_objects),
            },
            projector,
            doorways: DoorwayFinder::new(&cfg.perception.doorways),
            frame_no: 0,
            pose: Pose2::default(),
            totals: ObserveStats::default(),
            outcome: None,
            cfg: cfg.clone(),
        };
        agent
            .map
            .set_min_object_frames(cfg.perception.object_min_frames);
        tracing::info!(
            "agent arenas ({}x{} cells at {} m):\n{}",
            spec.rows,
            spec.cols,
            spec.resolution,
            agent.memory_report()
        );
        Ok(agent)
    }

    pub fn config(&self) -> &AgentConfig {
        &self.cfg
    }

    /// Starts a new episode at `start`: clears the map and centres the grid on the start position.
    pub fn reset(&mut self, start: Pose2) {
        let spec = &mut self.map.spec;
        spec.origin = [
            start.x - spec.cols as f32 * spec.resolution / 2.0,
            start.y - spec.rows as f32 * spec.resolution / 2.0,
        ];
        let spec = *spec;
        self.map.clear();
        self.planning.reset(spec);
        self.followed.clear();
        self.scratch.stamp.fill(0);
        self.frame_no = 0;
        self.pose = start;
        self.totals = ObserveStats::default();
        self.outcome = None;
        self.controller.reset();
        self.last_stamp = None;
        self.last_frame_stamp = None;
    }

    /// Overrides the fusion weights (ablations: a zero weight removes a source).
    pub fn set_weights(&mut self, w: Weights) {
        self.planning.set_weights(w);
    }

    pub fn pose(&self) -> Pose2 {
        self.pose
    }

    /// The newest pose stamp (frames and odometry), if any.
    pub fn last_stamp(&self) -> Option<f64> {
        self.last_stamp
    }

    /// Counters summed over every frame since the last reset.
    pub fn totals(&self) -> &ObserveStats {
        &self.totals
    }

    pub fn last_outcome(&self) -> Option<&PlanOutcome> {
        self.outcome.as_ref()
    }

    /// The path being followed, as cells (start first): the last plan's, empty after a plan
    /// that failed.
    pub fn path(&self) -> &[Cell] {
        &self.followed
    }

    pub fn memory_report(&self) -> MemoryReport {
        let mut arenas: Vec<(&'static str, usize)> = Vec::new();
        arenas.extend(self.map.memory());
        arenas.extend(self.planning.memory());
        arenas.push((
            "plan.followed",
            self.followed.capacity() * std::mem::size_of::<Cell>(),
        ));
        arenas.push(("perception.rays", self.projector.bytes()));
        arenas.push((
            "perception.scratch",
            self.scratch.point_cell.capacity() * 4
                + (self.scratch.floor_cells.capacity() + self.scratch.obstacle_cells.capacity())
                    * 4
                + self.scratch.stamp.capacity() * 4
                + self.scratch.box_depths.capacity() * 4
                + self.scratch.objects.bytes(),
        ));
        arenas.push(("perception.doorways", self.doorways.bytes()));
        MemoryReport { arenas }
    }

    fn check(&self, f: &Frame) -> Result<(), FrameError> {
        let (w, h) = (self.projector.width, self.projector.height);
        if f.width != w || f.height != h {
            return Err(FrameError::SizeMismatch {
                got_w: f.width,
                got_h: f.height,
                want_w: w,
                want_h: h,
            });
        }
        if f.depth.len() != w * h {
            return Err(FrameError::DepthLength {
                got: f.depth.len(),
                want: w * h,
            });
        }
        let sem_len = match f.semantics {
            Semantics::None => w * h,
            Semantics::LabelImage { ids, .. } => ids.len(),
            Semantics::Masks(dets) => dets
                .iter()
                .map(|d| d.mask.len())
                .find(|&l| l != w * h && l != 0)
                .unwrap_or(w * h),
        };
        if sem_len != w * h {
            return Err(FrameError::SemanticsLength {
                got: sem_len,
                want: w * h,
            });
        }
        if !(f.pose.x.is_finite() && f.pose.y.is_finite() && f.pose.yaw.is_finite()) {
            return Err(FrameError::BadPose);
        }
        if self.map.spec.cell_of(f.pose.x, f.pose.y).is_none() {
            return Err(FrameError::RobotOutsideMap);
        }
        Ok(())
    }

    /// Integrates one frame into the map. A rejected frame changes nothing.
    pub fn observe(&mut self, f: &Frame) -> Result<ObserveStats, FrameError> {
        self.check(f)?;
        // Frame numbers live in the upper 30 bits of the stamps; wrap before they overflow.
        self.frame_no = if self.frame_no >= (1 << 30) - 1 {
            1
        } else {
            self.frame_no + 1
        };
        let frame = self.frame_no;
        let mut st = ObserveStats::default();
        let spec = self.map.spec;
        let bands = &self.cfg.bands;
        let t = self.projector.world_from_optical(f.pose);
        let robot_cell = spec.cell_of(f.pose.x, f.pose.y).expect("checked above");
        let Scratch {
            point_cell,
            floor_cells,
            obstacle_cells,
            stamp,
            ..
        } = &mut self.scratch;
        floor_cells.clear();
        obstacle_cells.clear();
        let budget = self.cfg.arena.max_points_per_frame;
        let (dmin, dmax) = (self.projector.depth_min, self.projector.depth_max);
        for (k, &(pix, ray)) in self.projector.rays().iter().enumerate() {
            point_cell[k] = u32::MAX;
            let z = f.depth.metres(pix as usize);
            if !z.is_finite() || z <= 0.0 {
                st.depth_invalid += 1;
                continue;
            }
            if z < dmin || z > dmax {
                st.depth_out_of_range += 1;
                continue;
            }
            if st.points_used as usize >= budget {
                st.points_truncated += 1;
                continue;
            }
            st.points_used += 1;
            let p = Projector::to_world(&t, ray, z);
            let Some((r, c)) = spec.cell_of(p.x, p.y) else {
                st.out_of_map += 1;
                continue;
            };
            let i = spec.index(r, c);
            if p.z < bands.floor_min_m {
                st.below_floor += 1;
            } else if p.z <= bands.floor_max_m {
                st.floor_hits += 1;
                if mark_once(stamp, i, frame, FLOOR_BIT) {
                    floor_cells.push(i as u32);
                }
            } else if p.z <= bands.ceiling_m {
                st.obstacle_hits += 1;
                point_cell[k] = i as u32;
                if mark_once(stamp, i, frame, OBSTACLE_BIT) {
                    obstacle_cells.push(i as u32);
                }
            } else {
                st.above_ceiling += 1;
            }
        }
        // Free space along each floor ray, except through cells that hit an obstacle this frame.
        for &e in floor_cells.iter() {
            let end = spec.cell_of_index(e as usize);
            let map = &mut self.map;
            for_line(robot_cell, end, |r, c| {
                let i = spec.index(r, c);
                if !is_marked(stamp, i, frame, OBSTACLE_BIT) {
                    map.mark_free((r, c));
                }
            });
        }
        // The footprint is floor: the robot stands on it.
        let radius_cells = self.cfg.robot.radius_m / spec.resolution;
        let rad = radius_cells.ceil() as isize;
        for dr in -rad..=rad {
            for dc in -rad..=rad {
                let (r, c) = (robot_cell.0 as isize + dr, robot_cell.1 as isize + dc);
                let inside = ((dr * dr + dc * dc) as f32) <= radius_cells * radius_cells;
                if inside
                    && r >= 0
                    && c >= 0
                    && (r as usize) < spec.rows
                    && (c as usize) < spec.cols
                {
                    let cell = (r as usize, c as usize);
                    if !self.map.is_navigable(spec.index(cell.0, cell.1)) {
                        self.map.set_class(cell, CellClass::Navigable);
                    }
                }
            }
        }
        for &i in obstacle_cells.iter() {
            self.map.mark_obstacle(spec.cell_of_index(i as usize));
        }
        self.lift_objects(f, &mut st, frame);
        let d = &self.cfg.perception.doorways;
        if d.enabled && frame.is_multiple_of(d.every_frames) {
            self.doorways.update(&mut self.map, frame);
        }
        self.map.push_pose(f.pose.x, f.pose.y, f.pose.yaw);
        self.pose = f.pose;
        self.last_stamp = Some(self.last_stamp.map_or(f.stamp, |s| s.max(f.stamp)));
        self.last_frame_stamp = Some(f.stamp);
        self.totals.add(&st);
        Ok(st)
    }

    fn lift_objects(&mut self, f: &Frame, st: &mut ObserveStats, frame: u32) {
        let Scratch {
            point_cell,
            objects,
            box_depths,
            ..
        } = &mut self.scratch;
        objects.clear();
        let rays = self.projector.rays();
        let cap = objects.det_label.capacity();
        match f.semantics {
            Semantics::None => return,
            Semantics::LabelImage { ids, labels } => {
                for l in labels.iter().take(cap) {
                    let id = self.map.labels.intern(l);
                    if id.is_none() {
                        self.map.overflow.labels_refused += 1;
                    }
                    objects.det_label.push(id);
                }
                for (k, &(pix, _)) in rays.iter().enumerate() {
                    let id = ids[pix as usize];
                    if id > 0
                        && point_cell[k] != u32::MAX
                        && (id as usize) <= objects.det_label.len()
                    {
                        objects.pairs.push((id - 1, point_cell[k]));
                    }
                }
            }
            Semantics::Masks(dets) => {
                for d in dets.iter().take(cap) {
                    let id = self.map.labels.intern(d.label);
                    if id.is_none() {
                        self.map.overflow.labels_refused += 1;
                    }
                    objects.det_label.push(id);
                }
                let s = self.projector.stride;
                let w = self.projector.width;
                let h = self.projector.height;
                let per_row = w.div_ceil(s);
                let p = &self.cfg.perception;
                for (di, d) in dets.iter().take(cap).enumerate() {
                    let [u0, v0, u1, v1] = d.bbox.map(|x| x as usize);
                    let (u1, v1) = (u1.min(w), v1.min(h));
                    // First strided row / column at or after the box corner.
                    let (ku0, kv0) = (u0.div_ceil(s), v0.div_ceil(s));
                    // The box's points: strided pixels in the mask that hit the obstacle band.
                    let points = |each: &mut dyn FnMut(usize, f32)| {
                        for kv in kv0.. {
                            let v = kv * s;
                            if v >= v1 {
                                break;
                            }
                            for ku in ku0.. {
                                let u = ku * s;
                                if u >= u1 {
                                    break;
                                }
                                let k = kv * per_row + ku;
                                if (d.mask.is_empty() || d.mask[v * w + u] != 0)
                                    && point_cell[k] != u32::MAX
                                {
                                    each(k, f.depth.metres(rays[k].0 as usize));
                                }
                            }
                        }
                    };
                    // A box is a box, not the object: keep the points near the object's depth
                    // (measured by the detector, else the depth of the box's nearer part, a
                    // quantile), not the wall seen past a chair's legs.
                    let (lo, hi) = if let Some(z) = d.depth_m {
                        (z - p.box_position_band_m[0], z + p.box_position_band_m[1])
                    } else {
                        box_depths.clear();
                        points(&mut |_, z| box_depths.push(z));
                        if box_depths.is_empty() {
                            continue;
                        }
                        let q = ((box_depths.len() - 1) as f32 * p.box_depth_quantile) as usize;
                        let (_, &mut zq, _) = box_depths.select_nth_unstable_by(q, f32::total_cmp);
                        (zq - p.box_depth_band_m[0], zq + p.box_depth_band_m[1])
                    };
                    points(&mut |k, z| {
                        if (lo..=hi).contains(&z) {
                            objects.pairs.push((di as u16, point_cell[k]));
                        }
                    });
                }
            }
        }
        let p = &self.cfg.perception;
        objects.associate(
            &mut self.map,
            frame,
            p.object_min_cells,
            p.association_overlap,
            st,
        );
    }

    /// Computes the value maps for `d`, picks the waypoint and plans the path to it; the robot
    /// follows it from the next control tick.
    pub fn apply(&mut self, d: &Decision) -> PlanOutcome {
        let outcome = self.planning.plan(&self.map, self.pose, d);
        let Agent {
            planning,
            followed,
            controller,
            map,
            ..
        } = self;
        adopt_path(followed, controller, map.spec, &outcome, planning.path());
        self.outcome = Some(outcome);
        outcome
    }

    /// Follows a plan made elsewhere (a [`PlanningCore`] on another thread, on a snapshot of this
    /// map): `path` is its cells. A path longer than the arena's capacity is cut to it.
    pub fn adopt(&mut self, outcome: PlanOutcome, path: &[Cell]) {
        adopt_path(
            &mut self.followed,
            &mut self.controller,
            self.map.spec,
            &outcome,
            path,
        );
        self.outcome = Some(outcome);
    }

    /// One control tick at `now` (seconds, the frames' clock): tracker, smoother, safety, watchdog.
    /// Never blocks and never allocates; call it at the control rate whether or not a decision is
    /// pending.
    pub fn control(&mut self, now: f64) -> ControlOutput {
        self.controller.tick(
            now,
            self.pose,
            self.last_frame_stamp,
            self.last_stamp,
            &self.map,
        )
    }

    /// One control tick toward a fixed `reference` instead of the path (the look-around's turn in
    /// place, braking before it): smoother, safety and watchdog as in [`Agent::control`].
    pub fn control_toward(&mut self, now: f64, reference: Twist) -> ControlOutput {
        self.controller.tick_with(
            now,
            self.pose,
            self.last_frame_stamp,
            self.last_stamp,
            &self.map,
            Some(reference),
        )
    }

    /// A bump (the base's hazard sensor, or a forward move that did not move): the cells just ahead of
    /// the footprint, within ±30° of the heading, become obstacles so the next plan goes around them.
    pub fn observe_bump(&mut self, pose: Pose2) {
        let spec = self.map.spec;
        let r = self.cfg.robot.radius_m + spec.resolution;
        for k in -3..=3 {
            let a = pose.yaw + k as f32 * 10f32.to_radians();
            for d in [r, r + spec.resolution] {
                if let Some(cell) = spec.cell_of(pose.x + d * a.cos(), pose.y + d * a.sin()) {
                    for _ in 0..(crate::map::world::EVIDENCE_MAX / crate::map::world::OBSTACLE_HIT)
                    {
                        self.map.mark_obstacle(cell);
                    }
                }
            }
        }
    }

    /// Updates the pose between frames (odometry at a higher rate than the camera).
    pub fn update_pose(&mut self, pose: Pose2, stamp: f64) {
        if pose.x.is_finite() && pose.y.is_finite() && pose.yaw.is_finite() {
            self.pose = pose;
            self.last_stamp = Some(self.last_stamp.map_or(stamp, |s| s.max(stamp)));
        }
    }

    /// The planner's footprint is the safety layer's: radius plus safety margin, plus half a cell
    /// because obstacle distances run between cell centres while the safety layer tests the cell
    /// squares. A path the planner calls clear is then one the safety layer lets the robot drive.
    pub fn plan_params(&self) -> PlanParams {
        plan_params(&self.cfg)
    }

    /// The bare footprint (the safety layer's hard limit) on the grid: a robot centred on a cell
    /// touches an obstacle cell's square when their centres are closer than radius + half a cell.
    pub fn footprint(&self) -> Footprint {
        footprint(&self.cfg)
    }
}

/// See [`Agent::plan_params`].
fn plan_params(cfg: &AgentConfig) -> PlanParams {
    PlanParams {
        radius_m: cfg.robot.radius_m + cfg.control.safety.margin_m + cfg.map.resolution_m * 0.5,
        lethal_cost: LETHAL_COST,
        costs: cfg.plan,
    }
}

/// See [`Agent::footprint`].
fn footprint(cfg: &AgentConfig) -> Footprint {
    Footprint {
        contact_m: cfg.robot.radius_m + cfg.map.resolution_m * 0.5,
        escape_m: ESCAPE_M,
    }
}

/// The path after a plan: `path` (within capacity), and the tracker on it; when the plan failed,
/// a tracker that holds still rather than follow a stale path. (A failed plan's `path` is what
/// the A* holds: empty, or the previous path when the failure came before the search; the
/// discrete robot's rotate-then-forward follows it until the `no_path` re-plan.)
fn adopt_path(
    followed: &mut Vec<Cell>,
    controller: &mut Controller,
    spec: GridSpec,
    outcome: &PlanOutcome,
    path: &[Cell],
) {
    followed.clear();
    let n = path.len().min(followed.capacity());
    followed.extend_from_slice(&path[..n]);
    if outcome.error.is_none() {
        controller
            .tracker
            .set_path(followed.iter().map(|&(r, c)| spec.center(r, c)));
    } else {
        controller.tracker.clear();
    }
}

/// Value maps → waypoint → A*, shared by the agent and the scenario inspector.
pub fn plan_decision(
    values: &mut ValueMaps,
    planner: &mut AStar,
    map: &WorldMap,
    q: &ValueQuery,
    params: &PlanParams,
) -> PlanOutcome {
    let waypoint = values.compute(map, q);
    let mut outcome = PlanOutcome {
        action: q.action,
        landmark_found: q.landmark.is_some(),
        waypoint,
        path_cells: 0,
        error: None,
    };
    let Some(wp) = waypoint else {
        outcome.error = Some(PlanError::GoalNotNavigable);
        return outcome;
    };
    let Some(start) = map.spec.cell_of(q.robot.x, q.robot.y) else {
        outcome.error = Some(PlanError::StartOutside);
        return outcome;
    };
    match planner.plan(values.plan_grid(), start, (wp.row, wp.col), params) {
        Ok(path) => outcome.path_cells = path.len(),
        Err(e) => outcome.error = Some(e),
    }
    outcome
}

const FLOOR_BIT: u32 = 1;
const OBSTACLE_BIT: u32 = 2;

/// Per-cell, per-frame flags packed as `frame << 2 | bits`, so nothing is cleared between frames.
#[inline]
fn is_marked(stamp: &[u32], i: usize, frame: u32, bit: u32) -> bool {
    stamp[i] >> 2 == frame && stamp[i] & bit != 0
}

/// Sets `bit` for cell `i` in this frame; true if it was not set yet.
#[inline]
fn mark_once(stamp: &mut [u32], i: usize, frame: u32, bit: u32) -> bool {
    let cur = if stamp[i] >> 2 == frame {
        stamp[i] & 3
    } else {
        0
    };
    if cur & bit != 0 {
        return false;
    }
    stamp[i] = (frame << 2) | cur | bit;
    true
}

/// Capacities of every arena allocated in `Agent::new`.
#[derive(Debug, Clone, serde::Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ArenaConfig {
    pub max_points_per_frame: usize,
    pub max_objects: usize,
    pub max_labels: usize,
    pub max_trajectory: usize,
    pub astar_open_capacity: usize,
    pub max_path_cells: usize,
}

impl crate::params::Params for ArenaConfig {
    fn validate(&self) -> Result<(), crate::params::ParamError> {
        use crate::params::count_in_range;
        count_in_range(
            "max_points_per_frame",
            self.max_points_per_frame,
            1,
            100_000_000,
        )?;
        count_in_range("max_objects", self.max_objects, 1, 65534)?;
        count_in_range("max_labels", self.max_labels, 1, 65534)?;
        count_in_range("max_trajectory", self.max_trajectory, 1, 10_000_000)?;
        count_in_range(
            "astar_open_capacity",
            self.astar_open_capacity,
            16,
            100_000_000,
        )?;
        count_in_range("max_path_cells", self.max_path_cells, 2, 10_000_000)
    }
}
