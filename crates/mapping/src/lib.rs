//! Mapping sessions, as `airswarm slam` runs them and a user's program can: a recorded sequence
//! (EuRoC, TUM RGB-D, a Tello's folder or recording, a ROS 2 bag) or live ROS 2 topics through
//! the SLAM ([`session::run`]), written as the relocalization map, the trajectory, a top view,
//! and a summary scored against the recording's ground truth when it has one (only to score).
//!
//! Beside it: [`relocalization::evaluate`] (`reloc eval`: a recording's pictures relocalized
//! against a map and scored), [`prior`] (`map build`, `map align`, `map info`) and [`merge`]
//! (`map merge`, `map optimize` over files).
//!
//! It owns the session around the SLAM (input, progress, extending an existing map, files,
//! summary); the SLAM itself is `airswarm-slam`'s. It must not know terminals or flags: progress
//! goes to a [`session::SessionProgress`] the caller implements.
#![warn(missing_docs)]

pub mod merge;
pub mod prior;
pub mod relocalization;
pub mod sequence;
pub mod session;

/// Why a mapping session stopped, with what it was doing.
#[derive(Debug, thiserror::Error)]
#[error("{what}{}", source.as_ref().map_or(String::new(), |s| format!(": {s}")))]
pub struct MappingError {
    what: String,
    source: Option<Box<dyn std::error::Error + Send + Sync>>,
}

impl MappingError {
    /// An error with no cause below it.
    pub fn msg(what: impl Into<String>) -> MappingError {
        MappingError {
            what: what.into(),
            source: None,
        }
    }
}

/// Adds what the session was doing to an error, as it travels up.
pub(crate) trait Context<T> {
    fn context(self, what: impl Into<String>) -> Result<T, MappingError>;
    fn with_context<S: Into<String>>(self, what: impl FnOnce() -> S) -> Result<T, MappingError>;
}

impl<T, E: std::error::Error + Send + Sync + 'static> Context<T> for Result<T, E> {
    fn context(self, what: impl Into<String>) -> Result<T, MappingError> {
        self.map_err(|e| MappingError {
            what: what.into(),
            source: Some(Box::new(e)),
        })
    }
    fn with_context<S: Into<String>>(self, what: impl FnOnce() -> S) -> Result<T, MappingError> {
        self.map_err(|e| MappingError {
            what: what().into(),
            source: Some(Box::new(e)),
        })
    }
}

impl<T> Context<T> for Option<T> {
    fn context(self, what: impl Into<String>) -> Result<T, MappingError> {
        self.ok_or_else(|| MappingError::msg(what))
    }
    fn with_context<S: Into<String>>(self, what: impl FnOnce() -> S) -> Result<T, MappingError> {
        self.ok_or_else(|| MappingError::msg(what()))
    }
}

macro_rules! bail {
    ($($t:tt)*) => {
        return Err($crate::MappingError::msg(format!($($t)*)))
    };
}
pub(crate) use bail;
