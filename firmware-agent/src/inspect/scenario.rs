//! `instructnav debug value-maps`: the value maps of one decision on a hand-drawn map.
//!
//! A scenario is a JSON file:
//! `{"resolution": m, "origin": [x, y], "rows": [...], "legend": {"a": "sofa"}, "robot": {"x","y","yaw"},
//!   "trajectory": [[x, y], ...], "action": "Move Forward", "landmark": "sofa", "intuition_yaw": rad|null,
//!   "hfov_deg": 79, "depth_range_m": 5.0, "profile": "paper"}`.
//! `rows[0]` is the top (largest y) row; `origin` is the bottom-left corner. `.` navigable, `#`
//! obstacle, ` ` unknown, a legend letter is an object cell (an obstacle with that label).
//! A landmark that is not in the legend is not an error: its semantic map is all zero.

use crate::agent::{plan_decision, PlanOutcome, ESCAPE_M, LETHAL_COST};
use crate::config::ValueProfile;
use crate::dcon::NavAction;
use crate::geom::Pose2;
use crate::map::{Cell, CellClass, GridSpec, WorldMap};
use crate::plan::{AStar, PlanParams};
use crate::values::{Footprint, IntuitionCone, ValueMaps, ValueQuery, Weights};
use crate::viz::{render_grid, write_npy_f32, write_rgb_png, GridPicture};
use serde::Deserialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    #[error("cannot read scenario {file}: {reason}")]
    Io {
        file: PathBuf,
        reason: std::io::Error,
    },
    #[error("malformed scenario {file}: {message}")]
    Malformed { file: PathBuf, message: String },
    #[error("cannot write {file}: {message}")]
    Write { file: PathBuf, message: String },
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScenarioFile {
    pub resolution: f32,
    pub origin: [f32; 2],
    pub rows: Vec<String>,
    #[serde(default)]
    pub legend: BTreeMap<String, String>,
    pub robot: Pose2,
    #[serde(default)]
    pub trajectory: Vec<[f32; 2]>,
    pub action: String,
    #[serde(default)]
    pub landmark: Option<String>,
    #[serde(default)]
    pub intuition_yaw: Option<f32>,
    #[serde(default = "default_hfov")]
    pub hfov_deg: f32,
    #[serde(default = "default_range")]
    pub depth_range_m: f32,
    #[serde(default)]
    pub profile: ValueProfile,
    /// Footprint radius for the planner's inflation (TurtleBot 4 by default).
    #[serde(default = "default_radius")]
    pub robot_radius_m: f32,
    /// The agent's `[values] approach_radius_m`; 0 (the default) is the paper's argmax.
    #[serde(default)]
    pub approach_radius_m: f32,
}

fn default_hfov() -> f32 {
    79.0
}
fn default_range() -> f32 {
    5.0
}
fn default_radius() -> f32 {
    0.17
}

/// A loaded scenario and everything computed for it.
pub struct Scenario {
    pub file: ScenarioFile,
    pub map: WorldMap,
    pub values: ValueMaps,
    pub planner: AStar,
    pub outcome: PlanOutcome,
}

impl Scenario {
    pub fn load(path: &Path) -> Result<Self, ScenarioError> {
        let text = std::fs::read_to_string(path).map_err(|source| ScenarioError::Io {
            file: path.to_path_buf(),
            reason: source,
        })?;
        Self::from_json(&text, path)
    }

    pub fn from_json(text: &str, path: &Path) -> Result<Self, ScenarioError> {
        let bad = |message: String| ScenarioError::Malformed {
            file: path.to_path_buf(),
            message,
        };
        let file: ScenarioFile = serde_json::from_str(text).map_err(|e| bad(e.to_string()))?;
        if !(file.resolution.is_finite() && file.resolution > 0.0) {
            return Err(bad(format!(
                "`resolution` must be positive, got {}",
                file.resolution
            )));
        }
        if !file.origin.iter().all(|v| v.is_finite()) {
            return Err(bad("`origin` must be finite".into()));
        }
        if !(file.robot.x.is_finite() && file.robot.y.is_finite() && file.robot.yaw.is_finite()) {
            return Err(bad("`robot` pose must be finite".into()));
        }
        if !(file.hfov_deg > 0.0 && file.hfov_deg <= 360.0) {
            return Err(bad(format!(
                "`hfov_deg` must be in (0, 360], got {}",
                file.hfov_deg
            )));
        }
        if !(file.depth_range_m > 0.0 && file.depth_range_m.is_finite()) {
            return Err(bad(format!(
                "`depth_range_m` must be positive, got {}",
                file.depth_range_m
            )));
        }
        if !(file.robot_radius_m >= 0.0 && file.robot_radius_m.is_finite()) {
            return Err(bad("`robot_radius_m` must be non-negative".into()));
        }
        let action: NavAction = file
            .action
            .parse()
            .map_err(|e: crate::dcon::action::UnknownAction| bad(e.to_string()))?;
        let rows = file.rows.len();
        if rows == 0 {
            return Err(bad("`rows` is empty".into()));
        }
        let cols = file.rows[0].chars().count();
        if cols == 0 {
            return Err(bad("`rows[0]` is empty".into()));
        }
        if rows * cols > 8192 * 8192 {
            return Err(bad(format!(
                "{rows} x {cols} cells is larger than 8192 x 8192"
            )));
        }
        let mut legend: BTreeMap<char, &str> = BTreeMap::new();
        for (k, v) in &file.legend {
            let mut it = k.chars();
            match (it.next(), it.next()) {
                (Some(ch), None) if !matches!(ch, '.' | '#' | ' ') => {
                    legend.insert(ch, v.as_str());
                }
                _ => {
                    return Err(bad(format!(
                        "legend key `{k}` must be one character other than '.', '#' and ' '"
                    )))
                }
            }
        }
        let spec = GridSpec {
            rows,
            cols,
            resolution: file.resolution,
            origin: file.origin,
        };
        let mut map = WorldMap::new(
            spec,
            legend.len().max(1),
            legend.len().max(1),
            file.trajectory.len().max(1),
        );
        // One instance per label: the value maps only use the union of a label's cells.
        let mut instance: BTreeMap<char, usize> = BTreeMap::new();
        for (r, line) in file.rows.iter().enumerate() {
            let n = line.chars().count();
            if n != cols {
                return Err(bad(format!("rows[{r}] has {n} cells, rows[0] has {cols}")));
            }
            for (c, ch) in line.chars().enumerate() {
                match ch {
                    '.' => map.set_class((r, c), CellClass::Navigable),
                    '#' => map.set_class((r, c), CellClass::Obstacle),
                    ' ' => {}
                    ch => {
                        let Some(label) = legend.get(&ch) else {
                            return Err(bad(format!(
                                "rows[{r}][{c}] is '{ch}', which is neither '.', '#', ' ' nor a legend key"
                            )));
                        };
                        let obj = match instance.get(&ch) {
                            Some(&o) => o,
                            None => {
                                let id = map
                                    .labels
                                    .intern(label)
                                    .expect("label table sized to the legend");
                                let o = map
                                    .new_object(id, 0)
                                    .expect("object table sized to the legend");
                                instance.insert(ch, o);
                                o
                            }
                        };
                        map.set_class((r, c), CellClass::Obstacle);
                        map.assign_object((r, c), obj, 0);
                    }
                }
            }
        }
        for (k, p) in file.trajectory.iter().enumerate() {
            if !(p[0].is_finite() && p[1].is_finite()) {
                return Err(bad(format!("trajectory[{k}] is not finite")));
            }
            map.push_pose(p[0], p[1], 0.0);
        }
        let (action, landmark_name) = action.normalise(file.landmark.as_deref());
        let landmark = landmark_name.and_then(|l| map.labels.find(l));
        let q = ValueQuery {
            robot: file.robot,
            action,
            landmark,
            intuition: file.intuition_yaw.map(|yaw| IntuitionCone {
                yaw,
                hfov: file.hfov_deg.to_radians(),
                range: file.depth_range_m,
            }),
            profile: file.profile,
            weights: Weights::ONES,
            footprint: Footprint {
                contact_m: file.robot_radius_m,
                escape_m: ESCAPE_M,
            },
            approach_radius_m: file.approach_radius_m,
        };
        let params = PlanParams {
            radius_m: file.robot_radius_m,
            lethal_cost: LETHAL_COST,
            costs: crate::plan::PlanCosts {
                value_cost: 1.0,
                inflation_margin_m: 0.15,
                inflation_cost: 2.0,
            },
        };
        let mut values = ValueMaps::new(spec, params.radius_m + params.costs.inflation_margin_m);
        let mut planner = AStar::new(spec, spec.len() * 8, spec.len());
        let outcome = plan_decision(&mut values, &mut planner, &map, &q, &params);
        Ok(Scenario {
            file,
            map,
            values,
            planner,
            outcome,
        })
    }

    pub fn path(&self) -> &[Cell] {
        if self.outcome.error.is_none() {
            self.planner.path()
        } else {
            &[]
        }
    }

    /// The maps by output name, in file order.
    pub fn maps(&self) -> [(&'static str, &[f32]); 5] {
        [
            ("semantic", &self.values.semantic),
            ("action", &self.values.action),
            ("trajectory", &self.values.trajectory),
            ("intuition", &self.values.intuition),
            ("fused", &self.values.fused),
        ]
    }

    /// `waypoint.json`: `{"row","col","x","y","value","path":[[row,col],...],"error"}`.
    pub fn waypoint_json(&self) -> serde_json::Value {
        let path: Vec<[usize; 2]> = self.path().iter().map(|&(r, c)| [r, c]).collect();
        match self.outcome.waypoint {
            Some(w) => serde_json::json!({
                "row": w.row, "col": w.col, "x": w.x, "y": w.y, "value": w.value,
                "action": self.outcome.action.name(),
                "landmark_found": self.outcome.landmark_found,
                "path": path,
                "error": self.outcome.error.map(|e| e.to_string()),
            }),
            None => serde_json::json!({
                "row": null, "col": null, "x": null, "y": null, "path": path,
                "error": "no navigable cell",
            }),
        }
    }

    /// Writes `<name>.npy` and `<name>.png` for every map, plus `waypoint.json`, into `dir`.
    pub fn write(&self, dir: &Path) -> Result<Vec<PathBuf>, ScenarioError> {
        let werr = |file: &Path, e: &dyn std::fmt::Display| ScenarioError::Write {
            file: file.to_path_buf(),
            message: e.to_string(),
        };
        std::fs::create_dir_all(dir).map_err(|e| werr(dir, &e))?;
        let spec = self.map.spec;
        let scale = (512 / spec.rows.max(spec.cols)).clamp(1, 32);
        let robot = spec.cell_of(self.file.robot.x, self.file.robot.y);
        let waypoint = self.outcome.waypoint.map(|w| (w.row, w.col));
        let mut written = Vec::new();
        for (name, data) in self.maps() {
            let npy = dir.join(format!("{name}.npy"));
            write_npy_f32(&npy, spec.rows, spec.cols, data).map_err(|e| werr(&npy, &e))?;
            let png = dir.join(format!("{name}.png"));
            let pic = GridPicture {
                map: &self.map,
                values: data,
                robot,
                waypoint,
                path: if name == "fused" { self.path() } else { &[] },
            };
            let (w, h, px) = render_grid(&pic, scale);
            write_rgb_png(&png, w, h, &px).map_err(|e| werr(&png, &e))?;
            written.push(npy);
            written.push(png);
        }
        let wp = dir.join("waypoint.json");
        let text =
            serde_json::to_string_pretty(&self.waypoint_json()).expect("json values serialise");
        std::fs::write(&wp, text + "\n").map_err(|e| werr(&wp, &e))?;
        written.push(wp);
        Ok(written)
    }
}
