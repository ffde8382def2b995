//! Evaluation metrics shared by the models.

pub mod generative;
