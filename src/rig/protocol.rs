//! The rig's UDP protocol (docs/protocol.md): one message per datagram, little-endian, a fixed
//! payload per kind. Version 2 (the default) frames it with a 32-byte header carrying the pairing
//! key's id and the session, and ends it with a 16-byte tag (HMAC-SHA256 under the direction's
//! key, `rig::auth`) over every byte before it; version 1 (only on request: `--insecure-v1`) has
//! a 24-byte header and a CRC-32, which anyone can forge. Encoding writes into a caller's buffer
//! and decoding reads a borrowed slice: neither allocates, and no input, however malformed,
//! panics.

use std::fmt;

/// "SCOL".
pub const MAGIC: [u8; 4] = *b"SCOL";
/// Version 1: unauthenticated (a CRC only); spoken only where both ends ask for it.
pub const VERSION: u8 = 1;
/// Version 2: every datagram tagged under the pairing key, sessions, counters that only rise.
pub const VERSION_2: u8 = 2;
pub const HEADER_LEN: usize = 24;
pub const CRC_LEN: usize = 4;
/// Version 2's header: version 1's fields, the key id and the session.
pub const HEADER_V2_LEN: usize = 32;
/// Version 2's tag: HMAC-SHA256 truncated to its first 16 bytes.
pub const TAG_LEN: usize = 16;
/// Nonces of the pairing handshake (version 2).
pub const NONCE_LEN: usize = 16;
/// Actuators and force sensors of the three SGPs.
pub const CHANNELS: usize = 18;
/// Gains per message: the largest controller's parameter set (MRAIC: 10 x 6).
pub const GAIN_SLOTS: usize = 60;
/// The largest datagram (gains, version 2).
pub const MAX_DATAGRAM: usize = HEADER_V2_LEN + GAINS_LEN + TAG_LEN;

pub const TELEMETRY_LEN: usize = 4 * CHANNELS + 2 * CHANNELS + 4 * CHANNELS + 2 * CHANNELS + 4;
pub const SETPOINT_LEN: usize = 4 + 3 * 7 * 4;
pub const GAINS_LEN: usize = 4 + 4 * GAIN_SLOTS;
pub const STOP_LEN: usize = 4;
pub const HEARTBEAT_LEN: usize = 4;
pub const HELLO_LEN: usize = NONCE_LEN;
pub const WELCOME_LEN: usize = 2 * NONCE_LEN;
/// The rig's link counters ([`RigLinkReport`]): 12 x u32.
pub const LINK_REPORT_LEN: usize = 4 * RigLinkReport::FIELDS;

/// Status bits of telemetry.
pub mod status {
    pub const ENABLED: u8 = 1 << 0;
    pub const LIMIT_REACHED: u8 = 1 << 1;
    pub const WATCHDOG_TRIPPED: u8 = 1 << 2;
    pub const EMERGENCY_STOP: u8 = 1 << 3;
    /// The last set-point's targets were changed by the rig's envelope (from that set-point to
    /// the next).
    pub const TARGET_CLAMPED: u8 = 1 << 4;
    /// Every bit with its name, as the studio and the recordings say it.
    pub const NAMES: [(u8, &str); 5] = [
        (ENABLED, "enabled"),
        (LIMIT_REACHED, "limit reached"),
        (WATCHDOG_TRIPPED, "watchdog tripped"),
        (EMERGENCY_STOP, "emergency stop"),
        (TARGET_CLAMPED, "target clamped"),
    ];
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u8)]
pub enum Kind {
    Telemetry = 1,
    SetPoint = 2,
    Gains = 3,
    EmergencyStop = 4,
    Heartbeat = 5,
    /// Version 2 only: the host opens a session (its nonce).
    Hello = 6,
    /// Version 2 only: the rig's answer (the host's nonce again, the rig's).
    Welcome = 7,
    /// Version 2 only: the rig's link counters, every 100 ms.
    LinkReport = 8,
}

impl Kind {
    /// The kinds of version 1 (1-5).
    pub fn from_byte(b: u8) -> Option<Self> {
        Some(match b {
            1 => Self::Telemetry,
            2 => Self::SetPoint,
            3 => Self::Gains,
            4 => Self::EmergencyStop,
            5 => Self::Heartbeat,
            _ => return None,
        })
    }

    /// The kinds of version 2 (1-8).
    pub fn from_byte_v2(b: u8) -> Option<Self> {
        Some(match b {
            6 => Self::Hello,
            7 => Self::Welcome,
            8 => Self::LinkReport,
            _ => return Self::from_byte(b),
        })
    }

    pub fn payload_len(self) -> usize {
        match self {
            Self::Telemetry => TELEMETRY_LEN,
            Self::SetPoint => SETPOINT_LEN,
            Self::Gains => GAINS_LEN,
            Self::EmergencyStop => STOP_LEN,
            Self::Heartbeat => HEARTBEAT_LEN,
            Self::Hello => HELLO_LEN,
            Self::Welcome => WELCOME_LEN,
            Self::LinkReport => LINK_REPORT_LEN,
        }
    }
}

/// The controller a rig runs (or is asked to run).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u8)]
pub enum ControllerId {
    None = 0,
    Ic = 1,
    Mraic = 2,
}

impl ControllerId {
    pub fn from_byte(b: u8) -> Option<Self> {
        Some(match b {
            0 => Self::None,
            1 => Self::Ic,
            2 => Self::Mraic,
            _ => return None,
        })
    }
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Header {
    pub kind: Kind,
    pub sequence: u32,
    /// Sender's clock, microseconds.
    pub timestamp_us: u64,
}

/// Rig to host, every control tick (1 kHz).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Telemetry {
    /// Actuator strokes from the potentiometers (mm), SGP1 limbs 1-6, SGP2, SGP3.
    pub stroke_mm: [f32; CHANNELS],
    /// The raw ADC counts the strokes came from (12 bit, 0..4095).
    pub adc_counts: [u16; CHANNELS],
    /// Contact force of each force-sensor pad (N), T11 pads 1-6, T7, T4.
    pub contact_n: [f32; CHANNELS],
    /// Actuator duty cycle in permille, the sign giving the direction (+ extends), -1000..1000.
    pub duty_permille: [i16; CHANNELS],
    pub controller: ControllerId,
    /// [`status`] bits.
    pub status: u8,
    /// Gains messages the rig applied since it started, wrapping at 256 (the acknowledgement).
    pub gains_applied: u8,
    /// Gains messages it refused (a value outside the controller's range), wrapping at 256.
    pub gains_refused: u8,
}

/// Target of one SGP: its platform pose in its base frame and the time to reach it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Target {
    /// x, y, z (m) and the fixed-axis angles alpha, beta, gamma (rad).
    pub pose: [f32; 6],
    /// Seconds to reach it (a quintic from the present pose).
    pub duration_s: f32,
}

impl Target {
    /// Rest (no offset), reached in `duration_s`.
    pub fn rest(duration_s: f32) -> Self {
        Self {
            pose: [0.0; 6],
            duration_s,
        }
    }
}

/// Host to rig.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SetPoint {
    pub enable: bool,
    pub controller: ControllerId,
    pub targets: [Target; 3],
    /// The rings' probing motion on (byte 2; docs/protocol.md "Set-point"): the rig adds it to
    /// every SGP's motion, ramped in and out, for the torso's identification.
    pub probe: bool,
    /// The coupled computed torque on (byte 3; docs/protocol.md "Set-point"): each SGP's
    /// controller is given what the machine's model says its own model leaves out (the SGPs
    /// above it, their weight, inertia and pads' reaction), so the rings reach their targets
    /// under the torso's load.
    pub coupled: bool,
}

/// Host to rig: the parameters of one SGP's controller, in the documented order (IC: Md, Cd, Kd;
/// MRAIC: Am, Bm, A^(0), B^(0), c^(0), Qa, Qb, Qc, P1, P2; each x, y, z, alpha, beta, gamma);
/// unused slots are zero.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Gains {
    /// 1, 2 or 3.
    pub sgp: u8,
    pub controller: ControllerId,
    pub values: [f32; GAIN_SLOTS],
}

/// What the rig's link did with the host's datagrams since it started (version 2, kind 8): the
/// rig's own [`crate::rig::link::LinkStats`] as it reports them, each wrapping at 2^32.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RigLinkReport {
    pub datagrams: u32,
    pub accepted: u32,
    pub from_other_peer: u32,
    /// Too short, bad magic, unknown kind, bad length, a field out of its domain.
    pub malformed: u32,
    /// Another protocol version (a version-1 datagram at a version-2 rig).
    pub bad_version: u32,
    /// The key id is this rig's but the tag is wrong: forged or corrupted.
    pub bad_tag: u32,
    /// Tagged under another pairing key (another host's, another rig's).
    pub wrong_key: u32,
    /// A valid tag for a session that is not the rig's now (an old one, replayed).
    pub old_session: u32,
    /// The same counter again in the session (a network duplicate or a replay).
    pub duplicates: u32,
    /// An older counter than the last applied (reordered or replayed).
    pub reordered: u32,
    pub lost: u32,
    /// Hellos answered.
    pub handshakes: u32,
}

impl RigLinkReport {
    pub const FIELDS: usize = 12;

    /// The fields in their order on the wire.
    pub fn fields(&self) -> [u32; Self::FIELDS] {
        [
            self.datagrams,
            self.accepted,
            self.from_other_peer,
            self.malformed,
            self.bad_version,
            self.bad_tag,
            self.wrong_key,
            self.old_session,
            self.duplicates,
            self.reordered,
            self.lost,
            self.handshakes,
        ]
    }

    pub fn from_fields(f: [u32; Self::FIELDS]) -> Self {
        Self {
            datagrams: f[0],
            accepted: f[1],
            from_other_peer: f[2],
            malformed: f[3],
            bad_version: f[4],
            bad_tag: f[5],
            wrong_key: f[6],
            old_session: f[7],
            duplicates: f[8],
            reordered: f[9],
            lost: f[10],
            handshakes: f[11],
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Payload {
    Telemetry(Telemetry),
    SetPoint(SetPoint),
    Gains(Gains),
    /// Either way; the reason code is informative (0 operator, 1 watchdog, 2 limit, 3 fault).
    EmergencyStop {
        reason: u8,
    },
    Heartbeat,
    /// Version 2: host to rig, opening a session.
    Hello {
        host_nonce: [u8; NONCE_LEN],
    },
    /// Version 2: rig to host, the session's other half (its header carries the session).
    Welcome {
        host_nonce: [u8; NONCE_LEN],
        rig_nonce: [u8; NONCE_LEN],
    },
    /// Version 2: rig to host, its link counters.
    LinkReport(RigLinkReport),
}

impl Payload {
    pub fn kind(&self) -> Kind {
        match self {
            Self::Telemetry(_) => Kind::Telemetry,
            Self::SetPoint(_) => Kind::SetPoint,
            Self::Gains(_) => Kind::Gains,
            Self::EmergencyStop { .. } => Kind::EmergencyStop,
            Self::Heartbeat => Kind::Heartbeat,
            Self::Hello { .. } => Kind::Hello,
            Self::Welcome { .. } => Kind::Welcome,
            Self::LinkReport(_) => Kind::LinkReport,
        }
    }
}

/// What version 2's header says beyond version 1's.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Envelope {
    /// The pairing key's id (bytes 12-15).
    pub key_id: [u8; 4],
    /// The session (bytes 16-23); 0 on a Hello, which opens one.
    pub session: u64,
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Message {
    pub sequence: u32,
    pub timestamp_us: u64,
    pub payload: Payload,
}

/// Why a datagram was refused. Every variant is counted by the link; none is ever applied.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DecodeError {
    /// Shorter than a header and a CRC.
    Short {
        len: usize,
    },
    BadMagic,
    /// A version this build does not speak (a future or an old one).
    Version {
        got: u8,
    },
    Kind {
        got: u8,
    },
    /// The datagram's length is not the kind's.
    Length {
        kind: Kind,
        expected: usize,
        got: usize,
    },
    /// The header's payload length disagrees with the kind's.
    PayloadLength {
        kind: Kind,
        expected: usize,
        got: usize,
    },
    Crc {
        computed: u32,
        received: u32,
    },
    /// Version 2: tagged under another pairing key (the header's key id is not ours).
    WrongKey {
        got: [u8; 4],
    },
    /// Version 2: our key's id, but the tag does not verify (forged, corrupted or truncated).
    Tag,
    /// A field out of its domain (a non-finite number, an unknown controller, an SGP index).
    Field {
        name: &'static str,
    },
}

impl fmt::Display for DecodeError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Short { len } => write!(
                f,
                "datagram of {len} bytes is shorter than a header and a CRC ({} bytes)",
                HEADER_LEN + CRC_LEN
            ),
            Self::BadMagic => write!(f, "not a scolio rig datagram (magic is not \"SCOL\")"),
            Self::Version { got } => write!(
                f,
                "protocol version {got} is not what this link speaks (version {VERSION_2}, \
                 or version {VERSION} where both ends ask for --insecure-v1)"
            ),
            Self::Kind { got } => write!(f, "unknown message kind {got}"),
            Self::Length {
                kind,
                expected,
                got,
            } => write!(f, "{kind:?} datagram of {got} bytes (expected {expected})"),
            Self::PayloadLength {
                kind,
                expected,
                got,
            } => write!(
                f,
                "{kind:?} header says a payload of {got} bytes (expected {expected})"
            ),
            Self::Crc { computed, received } => write!(
                f,
                "CRC mismatch: computed {computed:#010x}, received {received:#010x}"
            ),
            Self::Field { name } => write!(f, "field {name} is out of its domain"),
            Self::WrongKey { got } => write!(
                f,
                "tagged under another pairing key (key id {:02x}{:02x}{:02x}{:02x})",
                got[0], got[1], got[2], got[3]
            ),
            Self::Tag => write!(f, "the tag does not verify under the pairing key"),
        }
    }
}

impl std::error::Error for DecodeError {}

pub fn crc32(bytes: &[u8]) -> u32 {
    crc32fast::hash(bytes)
}

/// Little-endian writer over a fixed buffer.
struct W<'a> {
    buf: &'a mut [u8],
    at: usize,
}

impl W<'_> {
    fn bytes(&mut self, b: &[u8]) {
        self.buf[self.at..self.at + b.len()].copy_from_slice(b);
        self.at += b.len();
    }
    fn u8(&mut self, v: u8) {
        self.bytes(&[v]);
    }
    fn u16(&mut self, v: u16) {
        self.bytes(&v.to_le_bytes());
    }
    fn i16(&mut self, v: i16) {
        self.bytes(&v.to_le_bytes());
    }
    fn u32(&mut self, v: u32) {
        self.bytes(&v.to_le_bytes());
    }
    fn u64(&mut self, v: u64) {
        self.bytes(&v.to_le_bytes());
    }
    fn f32(&mut self, v: f32) {
        self.bytes(&v.to_le_bytes());
    }
}

/// Little-endian reader over a slice whose length was checked.
struct R<'a> {
    buf: &'a [u8],
    at: usize,
}

impl R<'_> {
    fn take<const N: usize>(&mut self) -> [u8; N] {
        let mut out = [0; N];
        out.copy_from_slice(&self.buf[self.at..self.at + N]);
        self.at += N;
        out
    }
    fn u8(&mut self) -> u8 {
        self.take::<1>()[0]
    }
    fn u16(&mut self) -> u16 {
        u16::from_le_bytes(self.take())
    }
    fn i16(&mut self) -> i16 {
        i16::from_le_bytes(self.take())
    }
    fn u32(&mut self) -> u32 {
        u32::from_le_bytes(self.take())
    }
    fn u64(&mut self) -> u64 {
        u64::from_le_bytes(self.take())
    }
    fn f32(&mut self, name: &'static str) -> Result<f32, DecodeError> {
        let v = f32::from_le_bytes(self.take());
        if v.is_finite() {
            Ok(v)
        } else {
            Err(DecodeError::Field { name })
        }
    }
}

/// The payload's bytes, the same in both versions.
fn write_payload(w: &mut W, payload: &Payload) {
    match payload {
        Payload::Telemetry(t) => {
            t.stroke_mm.iter().for_each(|v| w.f32(*v));
            t.adc_counts.iter().for_each(|v| w.u16(*v));
            t.contact_n.iter().for_each(|v| w.f32(*v));
            t.duty_permille.iter().for_each(|v| w.i16(*v));
            w.u8(t.controller as u8);
            w.u8(t.status);
            w.u8(t.gains_applied);
            w.u8(t.gains_refused);
        }
        Payload::SetPoint(s) => {
            w.u8(s.enable as u8);
            w.u8(s.controller as u8);
            w.u8(s.probe as u8);
            w.u8(s.coupled as u8);
            for t in &s.targets {
                t.pose.iter().for_each(|v| w.f32(*v));
                w.f32(t.duration_s);
            }
        }
        Payload::Gains(g) => {
            w.u8(g.sgp);
            w.u8(g.controller as u8);
            w.u16(0);
            g.values.iter().for_each(|v| w.f32(*v));
        }
        Payload::EmergencyStop { reason } => {
            w.u8(*reason);
            w.bytes(&[0; 3]);
        }
        Payload::Heartbeat => w.u32(0),
        Payload::Hello { host_nonce } => w.bytes(host_nonce),
        Payload::Welcome {
            host_nonce,
            rig_nonce,
        } => {
            w.bytes(host_nonce);
            w.bytes(rig_nonce);
        }
        Payload::LinkReport(r) => r.fields().iter().for_each(|v| w.u32(*v)),
    }
}

/// Encode `msg` as version 1 into `out`; returns the datagram's length. Version 1 is
/// unauthenticated: a link speaks it only where both ends ask for it (`--insecure-v1`).
pub fn encode(msg: &Message, out: &mut [u8; MAX_DATAGRAM]) -> usize {
    let kind = msg.payload.kind();
    let len = HEADER_LEN + kind.payload_len() + CRC_LEN;
    let mut w = W { buf: out, at: 0 };
    w.bytes(&MAGIC);
    w.u8(VERSION);
    w.u8(kind as u8);
    w.u16(kind.payload_len() as u16);
    w.u32(msg.sequence);
    w.u64(msg.timestamp_us);
    w.u32(0); // reserved
    write_payload(&mut w, &msg.payload);
    let crc = crc32(&w.buf[..w.at]);
    w.u32(crc);
    debug_assert_eq!(w.at, len);
    len
}

/// Encode `msg` as version 2 into `out`, everything but the tag: the header (with `envelope`) and
/// the payload. Returns the length of the part the tag covers; the caller appends
/// [`TAG_LEN`] bytes of tag there (`rig::auth::Sealer` does both).
pub fn encode_v2_untagged(
    msg: &Message,
    envelope: &Envelope,
    out: &mut [u8; MAX_DATAGRAM],
) -> usize {
    let kind = msg.payload.kind();
    let mut w = W { buf: out, at: 0 };
    w.bytes(&MAGIC);
    w.u8(VERSION_2);
    w.u8(kind as u8);
    w.u16(kind.payload_len() as u16);
    w.u32(msg.sequence);
    w.bytes(&envelope.key_id);
    w.u64(envelope.session);
    w.u64(msg.timestamp_us);
    write_payload(&mut w, &msg.payload);
    debug_assert_eq!(w.at, HEADER_V2_LEN + kind.payload_len());
    w.at
}

/// The payload of `kind` from `r` (its length checked), every field in its domain.
fn read_payload(r: &mut R, kind: Kind) -> Result<Payload, DecodeError> {
    let controller =
        |b: u8| ControllerId::from_byte(b).ok_or(DecodeError::Field { name: "controller" });
    Ok(match kind {
        Kind::Telemetry => {
            let mut t = Telemetry {
                stroke_mm: [0.0; CHANNELS],
                adc_counts: [0; CHANNELS],
                contact_n: [0.0; CHANNELS],
                duty_permille: [0; CHANNELS],
                controller: ControllerId::None,
                status: 0,
                gains_applied: 0,
                gains_refused: 0,
            };
            for v in &mut t.stroke_mm {
                *v = r.f32("stroke_mm")?;
            }
            for v in &mut t.adc_counts {
                *v = r.u16();
            }
            for v in &mut t.contact_n {
                *v = r.f32("contact_n")?;
            }
            for v in &mut t.duty_permille {
                *v = r.i16();
                if !(-1000..=1000).contains(v) {
                    return Err(DecodeError::Field {
                        name: "duty_permille",
                    });
                }
            }
            t.controller = controller(r.u8())?;
            t.status = r.u8();
            t.gains_applied = r.u8();
            t.gains_refused = r.u8();
            Payload::Telemetry(t)
        }
        Kind::SetPoint => {
            let enable = match r.u8() {
                0 => false,
                1 => true,
                _ => return Err(DecodeError::Field { name: "enable" }),
            };
            let c = controller(r.u8())?;
            let probe = match r.u8() {
                0 => false,
                1 => true,
                _ => return Err(DecodeError::Field { name: "probe" }),
            };
            let coupled = match r.u8() {
                0 => false,
                1 => true,
                _ => return Err(DecodeError::Field { name: "coupling" }),
            };
            let mut targets = [Target {
                pose: [0.0; 6],
                duration_s: 0.0,
            }; 3];
            for t in &mut targets {
                for v in &mut t.pose {
                    *v = r.f32("target pose")?;
                }
                t.duration_s = r.f32("duration_s")?;
                if t.duration_s < 0.0 {
                    return Err(DecodeError::Field { name: "duration_s" });
                }
            }
            Payload::SetPoint(SetPoint {
                enable,
                controller: c,
                targets,
                probe,
                coupled,
            })
        }
        Kind::Gains => {
            let sgp = r.u8();
            if !(1..=3).contains(&sgp) {
                return Err(DecodeError::Field { name: "sgp" });
            }
            // Gains are for a controller: 1 IC or 2 MRAIC (0, none, has no parameters).
            let c = controller(r.u8())?;
            if c == ControllerId::None {
                return Err(DecodeError::Field {
                    name: "gains controller",
                });
            }
            let _ = r.u16();
            let mut values = [0.0; GAIN_SLOTS];
            for v in &mut values {
                *v = r.f32("gains")?;
            }
            Payload::Gains(Gains {
                sgp,
                controller: c,
                values,
            })
        }
        Kind::EmergencyStop => Payload::EmergencyStop { reason: r.u8() },
        Kind::Heartbeat => Payload::Heartbeat,
        Kind::Hello => Payload::Hello {
            host_nonce: r.take(),
        },
        Kind::Welcome => Payload::Welcome {
            host_nonce: r.take(),
            rig_nonce: r.take(),
        },
        Kind::LinkReport => {
            let mut f = [0u32; RigLinkReport::FIELDS];
            for v in &mut f {
                *v = r.u32();
            }
            Payload::LinkReport(RigLinkReport::from_fields(f))
        }
    })
}

/// Decode one version-1 datagram.
pub fn decode(d: &[u8]) -> Result<Message, DecodeError> {
    if d.len() < HEADER_LEN + CRC_LEN {
        return Err(DecodeError::Short { len: d.len() });
    }
    if d[0..4] != MAGIC {
        return Err(DecodeError::BadMagic);
    }
    if d[4] != VERSION {
        return Err(DecodeError::Version { got: d[4] });
    }
    let kind = Kind::from_byte(d[5]).ok_or(DecodeError::Kind { got: d[5] })?;
    let expected = HEADER_LEN + kind.payload_len() + CRC_LEN;
    if d.len() != expected {
        return Err(DecodeError::Length {
            kind,
            expected,
            got: d.len(),
        });
    }
    let body = &d[..d.len() - CRC_LEN];
    let received = u32::from_le_bytes([
        d[expected - 4],
        d[expected - 3],
        d[expected - 2],
        d[expected - 1],
    ]);
    let computed = crc32(body);
    if computed != received {
        return Err(DecodeError::Crc { computed, received });
    }
    let mut r = R { buf: body, at: 6 };
    let payload_len = r.u16() as usize;
    if payload_len != kind.payload_len() {
        return Err(DecodeError::PayloadLength {
            kind,
            expected: kind.payload_len(),
            got: payload_len,
        });
    }
    let sequence = r.u32();
    let timestamp_us = r.u64();
    let _reserved = r.u32();
    let payload = read_payload(&mut r, kind)?;
    Ok(Message {
        sequence,
        timestamp_us,
        payload,
    })
}

/// A version-2 datagram's frame, checked as far as it can be without the key: length, magic,
/// version, kind, lengths. Returns the kind, the envelope and where the tag starts.
pub fn frame_v2(d: &[u8]) -> Result<(Kind, Envelope, usize), DecodeError> {
    if d.len() < HEADER_V2_LEN + TAG_LEN {
        // A version-1 datagram (or anything) shorter than a version-2 frame: its version byte
        // says which it is when it has one.
        if d.len() >= 5 && d[0..4] == MAGIC && d[4] != VERSION_2 {
            return Err(DecodeError::Version { got: d[4] });
        }
        return Err(DecodeError::Short { len: d.len() });
    }
    if d[0..4] != MAGIC {
        return Err(DecodeError::BadMagic);
    }
    if d[4] != VERSION_2 {
        return Err(DecodeError::Version { got: d[4] });
    }
    let kind = Kind::from_byte_v2(d[5]).ok_or(DecodeError::Kind { got: d[5] })?;
    let tag_at = HEADER_V2_LEN + kind.payload_len();
    let expected = tag_at + TAG_LEN;
    if d.len() != expected {
        return Err(DecodeError::Length {
            kind,
            expected,
            got: d.len(),
        });
    }
    let payload_len = u16::from_le_bytes([d[6], d[7]]) as usize;
    if payload_len != kind.payload_len() {
        return Err(DecodeError::PayloadLength {
            kind,
            expected: kind.payload_len(),
            got: payload_len,
        });
    }
    let mut session = [0u8; 8];
    session.copy_from_slice(&d[16..24]);
    let envelope = Envelope {
        key_id: [d[12], d[13], d[14], d[15]],
        session: u64::from_le_bytes(session),
    };
    Ok((kind, envelope, tag_at))
}

/// The message of a version-2 datagram whose frame [`frame_v2`] checked and whose tag the
/// caller verified (`rig::auth::Opener`): only then are its fields read.
pub fn decode_v2_verified(d: &[u8], kind: Kind, tag_at: usize) -> Result<Message, DecodeError> {
    let body = &d[..tag_at];
    let mut r = R { buf: body, at: 8 };
    let sequence = r.u32();
    r.at = 24;
    let timestamp_us = r.u64();
    let payload = read_payload(&mut r, kind)?;
    Ok(Message {
        sequence,
        timestamp_us,
        payload,
    })
}

/// Lower-case hex with a space every byte, 16 bytes a line (the form of docs/protocol.md).
pub fn hex_dump(bytes: &[u8]) -> String {
    bytes
        .chunks(16)
        .map(|line| {
            line.iter()
                .map(|b| format!("{b:02x}"))
                .collect::<Vec<_>>()
                .join(" ")
        })
        .collect::<Vec<_>>()
        .join("\n")
}
