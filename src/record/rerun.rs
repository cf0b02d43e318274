//! Rerun's logging SDK, under the names the `rerun` crate gives it (`rerun::Points`,
//! `rerun::blueprint`, `rerun::sink`, ...), built from `re_sdk` and `re_sdk_types` directly.
//!
//! The `rerun` crate itself always builds its catalog-server client as well (`re_redap_client`,
//! and under it `re_auth`, `jsonwebtoken`, `ring` and `aws-lc-sys`, two C libraries): 52 crates
//! that a recorder writing `.rrd` files never calls, and several minutes of a cold build on
//! two cores (issue 30). What this module re-exports is what the `rerun` crate re-exports
//! from the same two crates (its `sdk.rs`), so the recorder and the tests read as Rerun's
//! documentation does.

pub use re_sdk::*;

pub use re_sdk::log::TimeColumn;
pub use re_sdk_types::archetypes::*;
pub use re_sdk_types::components::{
    Color, LineStrip3D, MediaType, Position3D, Radius, Text, TextLogLevel, TriangleIndices,
    Vector3D,
};
pub use re_sdk_types::datatypes::{Quaternion, Rgba32, Vec3D};
pub use re_sdk_types::{archetypes, components, datatypes};
