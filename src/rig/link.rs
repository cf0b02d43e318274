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

/// [`check_datagram`] on `bytes`, and on a copy whose last four bytes are replaced by the CRC of
/// the rest (so a fuzzer's mutations reach the checks after the CRC, not only the CRC check).
/// Datagrams longer than 4096 bytes are checked as they are only.
pub fn check_datagram_and_sealed(bytes: &[u8]) -> Result<(), &'static str> {
    check_datagram(bytes)?;
    let n = bytes.len();
    if !(4..=4096).contains(&n) {
        return Ok(());
    }
    let mut sealed = [0u8; 4096];
    sealed[..n].copy_from_slice(bytes);
    let crc = super::protocol::crc32(&sealed[..n - 4]);
    sealed[n - 4..n].copy_from_slice(&crc.to_le_bytes());
    check_datagram(&sealed[..n])
}

/// What must hold for any datagram whatever its bytes (the fuzz target's property, replayed on
/// its corpus in the tests): decoding returns rather than panics; the datagram is counted exactly
/// once, and as malformed exactly when decoding refuses it; a second copy of an accepted message
/// counts as a duplicate; an accepted message encodes back to a datagram that decodes to the
/// same bytes again. Allocates nothing. Returns which property failed.
pub fn check_datagram(bytes: &[u8]) -> Result<(), &'static str> {
    use super::protocol::{MAX_DATAGRAM, encode};
    let mut link = LinkStats::default();
    let decoded = decode(bytes);
    let got = link.receive(bytes, true);
    let counted = link.accepted + link.malformed() + link.duplicates + link.reordered;
    if link.datagrams != 1 || counted != 1 {
        return Err("a datagram is counted exactly once");
    }
    match (&decoded, &got) {
        (Err(_), Err(Dropped::Malformed(_))) if link.malformed() == 1 => {}
        (Ok(a), Ok(b)) if a == b && link.accepted == 1 => {}
        _ => return Err("the link refuses exactly what decoding refuses and applies what decodes"),
    }
    let Ok(msg) = decoded else {
        return Ok(());
    };
    if link.receive(bytes, true) != Err(Dropped::Duplicate) || link.duplicates != 1 {
        return Err("the same message again is a duplicate");
    }
    let mut once = [0u8; MAX_DATAGRAM];
    let n = encode(&msg, &mut once);
    let Ok(again) = decode(&once[..n]) else {
        return Err("an accepted message re-encodes to a valid datagram");
    };
    let mut twice = [0u8; MAX_DATAGRAM];
    let m = encode(&again, &mut twice);
    if once[..n] != twice[..m] {
        return Err("encoding is stable over a decode");
    }
    Ok(())
}
