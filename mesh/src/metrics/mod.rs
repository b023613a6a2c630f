//! Geometry metrics: Chamfer distance ([`chamfer_1e3`]) and the paper's topology statistics
//! ([`topology`]).

mod chamfer;
mod intersect;
mod kdtree;
mod topology;

pub use chamfer::chamfer_1e3;
pub use topology::{topology, TopologyStats};
