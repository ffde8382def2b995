//! Evaluation metrics shared by the models.

pub mod detection;
pub mod ego_readout;
pub mod generative;
pub mod scene_flow;
