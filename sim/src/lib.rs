//! The simulator the agent is measured in: procedural multi-room houses from a seed, ray-cast RGB-D
//! and semantics (parry3d), Habitat-style discrete and continuous robots, ObjNav / VLN / DDN episodes
//! and Habitat's metrics from geodesic distances.
//!
//! Everything is a pure function of its seed: the same seed gives the same house, the same episodes
//! and the same frames, bit for bit.

pub mod categories;
pub mod config;
pub mod demands;
pub mod detector;
pub mod episodes;
pub mod house;
pub mod metrics;
pub mod navgrid;
pub mod phrasing;
pub mod policy;
pub mod render;
pub mod robot;
pub mod runner;
pub mod scene;
pub mod topdown;

pub use config::SimConfig;
pub use episodes::{Episode, EpisodeKind, Suite};
pub use house::House;
pub use scene::Scene;

/// Simulator errors; each names what was wrong.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    #[error("unknown suite `{0}` (expected one of: objnav-mini, vln-mini, ddn-mini, objnav-val, vln-val, ddn-val)")]
    UnknownSuite(String),
    #[error("cannot read {file}: {reason}")]
    Io {
        file: std::path::PathBuf,
        reason: std::io::Error,
    },
    #[error("malformed {file}: {message}")]
    Malformed {
        file: std::path::PathBuf,
        message: String,
    },
    #[error("episode {id}: {message}")]
    BadEpisode { id: String, message: String },
    #[error("cannot write {file}: {message}")]
    Write {
        file: std::path::PathBuf,
        message: String,
    },
}

/// Splits a seed into independent streams (SplitMix64 of `seed ^ salt`).
pub fn derive_seed(seed: u64, salt: u64) -> u64 {
    let mut z = seed ^ salt.wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Wraps an angle to (-π, π] (the agent's own, from `instructnav-geom`).
pub use instructnav_geom::wrap_angle;
