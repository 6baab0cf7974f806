//! Fixed-size grids: geometry, label interning, and the world-map layers (occupancy evidence,
//! explored, object instances, trajectory). Everything is allocated once, at construction.

pub mod grid;
pub mod labels;
pub mod world;

pub use grid::{Cell, GridSpec, Window};
pub use labels::{LabelId, LabelTable};
pub use world::{CellClass, MapOverflow, ObjectInstance, WorldMap};
