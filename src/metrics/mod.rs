//! Evaluation metrics shared by the models.

pub mod detection;
pub mod generative;
pub mod scene_flow;
