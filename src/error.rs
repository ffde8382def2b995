//! One error type for the whole engine. Every failure a user can cause (a bad
//! file, a wrong shape, an unknown attribute, a missing driver) comes back as
//! an `Error` whose message is one line that says what is wrong and where.

use std::path::{Path, PathBuf};

pub type Result<T, E = Error> = std::result::Result<T, E>;

#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A shape or dtype that an op or a graph refuses.
    #[error("{0}")]
    Shape(String),
    /// A bad attribute: unknown name, wrong type, out of range.
    #[error("{0}")]
    Attr(String),
    /// A file that cannot be read or written, or whose contents are malformed.
    #[error("{path}: {msg}")]
    File { path: PathBuf, msg: String },
    /// No usable GPU adapter; the message says how to install one.
    #[error("{0}")]
    NoAdapter(String),
    /// The device refused something or was lost.
    #[error("device: {0}")]
    Device(String),
    /// A binding, buffer or dispatch exceeds what the adapter allows.
    #[error("adapter limit: {0}")]
    Limit(String),
    /// An op with no backward pass was asked for one.
    #[error("{0} is not differentiable")]
    NotDifferentiable(&'static str),
    /// Anything else a caller did wrong (unknown op, unknown input name, ...).
    #[error("{0}")]
    Invalid(String),
}

impl Error {
    pub fn file(path: impl AsRef<Path>, msg: impl Into<String>) -> Self {
        Error::File { path: path.as_ref().to_path_buf(), msg: msg.into() }
    }
    pub fn io(path: impl AsRef<Path>, e: std::io::Error) -> Self {
        Error::file(path, e.to_string())
    }

    /// The same error with `what` (the node, file or step it happened in) in
    /// front of its message. The kind stays: a caller that tells a shape
    /// error from an adapter limit still can after an executor added the node.
    pub fn context(self, what: impl std::fmt::Display) -> Self {
        match self {
            Error::Shape(m) => Error::Shape(format!("{what}: {m}")),
            Error::Attr(m) => Error::Attr(format!("{what}: {m}")),
            Error::File { path, msg } => Error::File { path, msg: format!("{what}: {msg}") },
            Error::NoAdapter(m) => Error::NoAdapter(format!("{what}: {m}")),
            Error::Device(m) => Error::Device(format!("{what}: {m}")),
            Error::Limit(m) => Error::Limit(format!("{what}: {m}")),
            // The op's name is the whole message; an executor that meets it
            // has a graph bug to report, so the node matters more than the kind.
            Error::NotDifferentiable(op) => Error::Invalid(format!("{what}: {op} is not differentiable")),
            Error::Invalid(m) => Error::Invalid(format!("{what}: {m}")),
        }
    }
}

/// Shorthand for returning an `Error::Invalid` with a formatted message.
#[macro_export]
macro_rules! invalid {
    ($($t:tt)*) => { $crate::Error::Invalid(format!($($t)*)) };
}

/// Shorthand for returning an `Error::Shape` with a formatted message.
#[macro_export]
macro_rules! shape_err {
    ($($t:tt)*) => { $crate::Error::Shape(format!($($t)*)) };
}
