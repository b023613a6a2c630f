//! One module per subcommand; each owns its `Args` and `run`.

pub mod batch;
pub mod bench;
pub mod bench_requests;
pub mod chamfer;
pub mod common;
pub mod dataset;
pub mod detokenize;
pub mod edit;
pub mod eval;
pub mod generate;
pub mod import;
pub mod library;
pub mod pool;
pub mod pool_dataset;
pub mod remote;
pub mod render;
pub mod sequence;
pub mod serve;
pub mod sketch;
pub mod split;
pub mod stats;
pub mod stream;
pub mod tokenize;
