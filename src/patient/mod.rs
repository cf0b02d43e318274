//! The patient: the torso's surface scan, the spine and its Cobb angle, and the synthetic
//! patients the project ships. No GUI dependency.

pub mod mesh;
pub mod rings;
pub mod spine;
pub mod synthetic;
