//! Pictures and arrays for people and notebooks: `.npy` grids and jet-coloured PNG maps.

pub mod colormap;
pub mod decision_maps;
pub mod npy;
pub mod png_file;
pub mod png_out;

pub use colormap::jet;
pub use decision_maps::{write_decision_maps, MapPictures};
pub use npy::write_npy_f32;
pub use png_out::{render_grid, render_window, write_gray16_png, write_rgb_png, GridPicture};
