//! What the host knows about the link: every datagram counted by what became of it. Only a
//! valid message from the configured peer with a sequence newer than the last one is applied;
//! everything else is counted and dropped.

use super::protocol::{DecodeError, Message, Payload, decode};

#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LinkStats {
    pub datagrams: u64,
    pub accepted: u64,
    /// Sequence numbers skipped and never seen since.
    pub lost: u64,
    /// Arrived after a newer one (dropped: stale).
    pub reordered: u64,
    /// The same sequence again (dropped).
    pub duplicates: u64,
    pub from_other_peer: u64,
    pub short: u64,
    pub bad_magic: u64,
    pub bad_version: u64,
    pub bad_kind: u64,
    pub bad_length: u64,
    pub bad_crc: u64,
    pub bad_field: u64,
    pub last_sequence: Option<u32>,
    /// Status bits of the last accepted telemetry.
    pub last_status: Option<u8>,
}

impl LinkStats {
    /// Datagrams refused for their content (not for their order or sender).
    pub fn malformed(&self) -> u64 {
        self.short
            + self.bad_magic
            + self.bad_version
            + self.bad_kind
            + self.bad_length
            + self.bad_crc
            + self.bad_field
    }

    fn count(&mut self, e: &DecodeError) {
        match e {
            DecodeError::Short { .. } => self.short += 1,
            DecodeError::BadMagic => self.bad_magic += 1,
            DecodeError::Version { .. } => self.bad_version += 1,
            DecodeError::Kind { .. } => self.bad_kind += 1,
            DecodeError::Length { .. } | DecodeError::PayloadLength { .. } => self.bad_length += 1,
            DecodeError::Crc { .. } => self.bad_crc += 1,
            DecodeError::Field { .. } => self.bad_field += 1,
        }
    }

    /// One datagram: the message to apply, or why not.
    pub fn receive(&mut self, bytes: &[u8], from_peer: bool) -> Result<Message, Dropped> {
        self.datagrams += 1;
        if !from_peer {
            self.from_other_peer += 1;
            return Err(Dropped::OtherPeer);
        }
        let msg = decode(bytes).map_err(|e| {
            self.count(&e);
            Dropped::Malformed(e)
        })?;
        if let Some(last) = self.last_sequence {
            // Serial-number arithmetic: the sequence wraps after 2^32 messages.
            let ahead = msg.sequence.wrapping_sub(last) as i32;
            if ahead == 0 {
                self.duplicates += 1;
                return Err(Dropped::Duplicate);
            }
            if ahead < 0 {
                self.reordered += 1;
                // It was counted lost when the newer one skipped over it.
                self.lost = self.lost.saturating_sub(1);
                return Err(Dropped::Stale);
            }
            self.lost += (ahead - 1) as u64;
        }
        self.last_sequence = Some(msg.sequence);
        self.accepted += 1;
        if let Payload::Telemetry(t) = &msg.payload {
            self.last_status = Some(t.status);
        }
        Ok(msg)
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Dropped {
    OtherPeer,
    Malformed(DecodeError),
    Duplicate,
    Stale,
}
