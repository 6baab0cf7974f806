//! Fixed-size grids: geometry, label interning, and the world-map layers (occupancy evidence,
//! explored, object instances, trajectory). Everything is allocated once, at construction.

pub mod grid;
pub mod labels;
pub mod world;

use crate::params::{count_in_range, in_range, ParamError, Params};
pub use grid::{Cell, GridSpec, Window};

pub use labels::{LabelId, LabelTable};
pub use world::{CellClass, MapOverflow, ObjectInstance, WorldMap};

/// Map grid geometry. The grid is centred on the start pose.
#[derive(Debug, Clone, serde::Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct MapConfig {
    pub resolution_m: f32,
    pub rows: usize,
    pub cols: usize,
}

impl MapConfig {
    /// The grid, centred on the start pose (the map frame's origin).
    pub fn spec(&self) -> GridSpec {
        GridSpec {
            rows: self.rows,
            cols: self.cols,
            resolution: self.resolution_m,
            origin: [
                -(self.cols as f32) * self.resolution_m / 2.0,
                -(self.rows as f32) * self.resolution_m / 2.0,
            ],
        }
    }
}

impl Params for MapConfig {
    fn validate(&self) -> Result<(), ParamError> {
        in_range("resolution_m", self.resolution_m, 0.005, 1.0)?;
        count_in_range("rows", self.rows, 8, 8192)?;
        count_in_range("cols", self.cols, 8, 8192)
    }
}

/// Height bands in the map frame (z up, floor at z = 0).
#[derive(Debug, Clone, serde::Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct BandsConfig {
    pub floor_min_m: f32,
    pub floor_max_m: f32,
    pub ceiling_m: f32,
}

impl Params for BandsConfig {
    fn validate(&self) -> Result<(), ParamError> {
        in_range("floor_min_m", self.floor_min_m, -2.0, 0.0)?;
        in_range("floor_max_m", self.floor_max_m, 0.0, 0.5)?;
        in_range("ceiling_m", self.ceiling_m, self.floor_max_m + 0.05, 10.0)
    }
}
