//! One module per subcommand; each owns its `Args` and `run`.

pub mod bench;
pub mod chamfer;
pub mod dataset;
pub mod detokenize;
pub mod eval;
pub mod generate;
pub mod import;
pub mod sketch;
pub mod stats;
pub mod tokenize;
