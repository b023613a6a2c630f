//! Geometry metrics: Chamfer distance ([`chamfer_1e3`], and the sample-to-sample variant
//! [`chamfer_points_1e3`]), the paper's topology statistics ([`topology`]) and a grid mesh's
//! edge counts ([`edge_stats`]).

mod bvh;
mod chamfer;
mod intersect;
mod kdtree;
mod topology;

pub use chamfer::{chamfer_1e3, chamfer_points_1e3, ChamferFirst, ChamferSampling, ChamferSecond};
pub use topology::{edge_stats, topology, EdgeStats, TopologyStats};
