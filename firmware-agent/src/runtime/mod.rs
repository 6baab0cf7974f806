//! The runtime: what the robot does around the deterministic core, the same in the simulator, in
//! recorded-stream replay and on the robot (only the sources and sinks differ).
//!
//! - [`navigator`]: when to decide (typed [`Trigger`]s), the DCoN prompt, what an answer does, and
//!   the events the caller reports ([`Event`]);
//! - [`decision`]: a due decision as a self-contained [`DecisionJob`], answered by an
//!   [`Answerer`] (DCoN, then the intuition model given the DCoN step, paper Eq. 5) in lock-step
//!   or on another thread;
//! - [`look`]: the look-around that keeps a view per 30° for the intuition model;
//! - [`episode`]: the per-tick [`Runtime`]: bump and stall detection, the look-around, the
//!   progress clock, the triggers and the command.

pub mod decision;
pub mod episode;
pub mod look;
pub mod navigator;

pub use decision::{Answered, Answerer, DecisionJob, Interpreted};
pub use episode::{Command, DiscreteMove, IntuitionUse, Motion, RgbView, Runtime, Tick};
pub use navigator::{DecisionRecord, Event, Navigator, PendingDecision, Trigger};
