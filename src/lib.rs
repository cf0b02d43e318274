//! scolio-studio: the engine and studio of a robotic spine exoskeleton, three Stewart-Gough
//! platforms in series on four rings (hip, T11, T7, T4). See ARCHITECTURE.md.
//!
//! - [`model`]: the immutable SGP model and its algorithms (kinematics, eqs 1-18). No I/O.
//! - [`sim`]: runs over time on the model.
//! - [`io`]: TOML and CSV at the edge.

pub mod cli;
#[cfg(feature = "clinic")]
pub mod clinic;
pub mod control;
#[cfg(feature = "figures")]
pub mod figures;
pub mod io;
pub mod model;
pub mod patient;
pub mod plan;
#[cfg(feature = "record")]
pub mod record;
#[cfg(feature = "render")]
pub mod render;
pub mod rig;
pub mod scene;
#[cfg(feature = "web")]
pub mod serve;
pub mod sim;
#[cfg(feature = "studio")]
pub mod studio;
pub mod study;
pub mod sweep;
pub mod tables;
