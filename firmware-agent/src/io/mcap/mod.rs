//! MCAP: the tolerant reader and the writer (`bag`), replay of a recording through the agent
//! (`replay`), and the agent's outputs as recorded messages (`outputs`).

pub mod bag;
pub mod outputs;
pub mod replay;
