//! The live rig (issue 7): the UDP protocol between the rig's real-time controller and the host
//! (docs/protocol.md) and the host's view of the link. No sockets here: the codec and the link
//! bookkeeping are pure, so the rig, the emulator and the tests share them.

pub mod auth;
pub mod calibration;
pub mod emulator;
pub mod envelope;
pub mod host;
pub mod link;
pub mod live_state;
pub mod protocol;
pub mod session_log;
pub mod session_run;
