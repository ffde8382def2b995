//! Training: optimizers, learning-rate schedules, losses, checkpoints and the
//! training loop. A training step is one graph (forward, `Graph::grad`,
//! in-place optimizer updates) compiled to one Plan and run as one submit.

pub mod checkpoint;
pub mod curves;
pub mod export;
pub mod losses;
pub mod optimizer;
pub mod schedule;
pub mod trainer;

pub use checkpoint::Checkpoint;
pub use optimizer::Optimizer;
pub use schedule::LrSchedule;
pub use trainer::{DataSource, TrainConfig, TrainState, Trainer};
