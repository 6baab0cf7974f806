//! Inspection tools behind `instructnav debug ...`: they run the real core on a hand-written input
//! and write what it computed, for people and for tests.

pub mod scenario;
pub mod smooth;
