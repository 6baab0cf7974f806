//! Simulator crate.
