//! MCAP: the tolerant reader and the writer (`bag`), records read with every length checked
//! (`records`), replay of a recording through the agent (`replay`), and the agent's outputs as
//! recorded messages (`outputs`).

pub mod bag;
pub mod outputs;
pub mod records;
pub mod replay;
