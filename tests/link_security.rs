//! The rig link's authentication (protocol version 2, docs/protocol.md "Authentication"): forged,
//! replayed, wrongly keyed, truncated and version-1 datagrams never move the rig or change a
//! gain, and every one is counted by its reason on the rig and reported to the host; the key
//! file's rules; the document's test vectors, checked against the encoder and against Python's
//! standard library (hmac, hashlib) as a second implementation.

mod common;

use scolio_studio::rig::auth::{Direction, PairingKey, Sealer, Security};
use scolio_studio::rig::emulator::{EmulatorReport, LinkFaults, RigSim, spawn};
use scolio_studio::rig::envelope::RigMachine;
use scolio_studio::rig::host::LiveSession;
use scolio_studio::rig::link::{Dropped, Opener, Role};
use scolio_studio::rig::protocol::{
    ControllerId, DecodeError, GAIN_SLOTS, Gains, HEADER_V2_LEN, MAX_DATAGRAM, Message, Payload,
    SetPoint, TAG_LEN, Target, encode,
};
use std::net::{SocketAddr, UdpSocket};
use std::time::Duration;

/// How the attacker sends "from the host": a raw socket writing its own UDP header with the
/// host's source port (the kernel adds the IP header, 127.0.0.1 on loopback), where the test may
/// open one (root, or CAP_NET_RAW: CI runs as root); otherwise a clone of the host's socket, an
/// injection at the socket layer. Either way the rig sees the host's address and port.
enum Spoofer {
    Raw {
        socket: socket2::Socket,
        source_port: u16,
    },
    Hook(UdpSocket),
}

impl Spoofer {
    fn of(host: &UdpSocket) -> Self {
        use socket2::{Domain, Protocol, Socket, Type};
        match Socket::new(Domain::IPV4, Type::RAW, Some(Protocol::UDP)) {
            Ok(socket) => Self::Raw {
                socket,
                source_port: host.local_addr().unwrap().port(),
            },
            Err(e) => {
                eprintln!("no raw socket ({e}): spoofing through a clone of the host's socket");
                Self::Hook(host.try_clone().unwrap())
            }
        }
    }

    fn send(&self, to: SocketAddr, payload: &[u8]) {
        match self {
            Self::Raw {
                socket,
                source_port,
            } => {
                // UDP header: source port, destination port, length, checksum 0 (none, IPv4).
                let mut d = Vec::with_capacity(8 + payload.len());
                d.extend(source_port.to_be_bytes());
                d.extend(to.port().to_be_bytes());
                d.extend(((8 + payload.len()) as u16).to_be_bytes());
                d.extend([0, 0]);
                d.extend(payload);
                socket.send_to(&d, &to.into()).unwrap();
            }
            Self::Hook(s) => {
                s.send_to(payload, to).unwrap();
            }
        }
    }
}

fn key() -> PairingKey {
    PairingKey::from_bytes([0x5c; 32])
}

fn paired() -> Security {
    Security::Paired(key())
}

/// The attacker's command: SGP2 20 mm along x in 0.1 s, IC enabled.
fn forged_setpoint() -> Payload {
    let rest = Target::rest(1.0);
    Payload::SetPoint(SetPoint {
        enable: true,
        controller: ControllerId::Ic,
        probe: false,
        coupled: false,
        targets: [
            rest,
            Target {
                pose: [0.02, 0.0, 0.0, 0.0, 0.0, 0.0],
                duration_s: 0.1,
            },
            rest,
        ],
    })
}

/// The attacker's gains: SGP2's IC with Kd = 0 (valid values: a rig that takes it applies it).
fn forged_gains() -> Payload {
    let mut values = [0.0f32; GAIN_SLOTS];
    values[0..6].fill(2.0);
    values[6..12].fill(400.0);
    Payload::Gains(Gains {
        sgp: 2,
        controller: ControllerId::Ic,
        values,
    })
}

/// What the rig did during a session whose host holds SGP2 at rest while `attack` sends from
/// the host's own address and port (a raw socket, or a clone of the host's socket: `Spoofer`)
/// for 0.6 s; `attack` gets the socket, the rig's address and the
/// session's id (public on the wire). Returns the largest move of SGP2's platform from rest
/// (mm, the rig's true poses), the rig's report and its gains counter, and the host's copy of
/// the rig's link report.
fn attacked(
    security: Security,
    attack: impl Fn(&Spoofer, SocketAddr, Option<u64>, u32),
) -> (
    f64,
    EmulatorReport,
    u8,
    Option<scolio_studio::rig::protocol::RigLinkReport>,
) {
    let mut rig = RigSim::new(3);
    rig.log.reserve(2000);
    let (session, emulator, rig_addr, spoofer) =
        common::software_rig_session(security, rig, RigMachine::shipped(), 1.4, Spoofer::of);
    session
        .set_point(true, ControllerId::Ic, &[Target::rest(1.0); 3])
        .unwrap();
    std::thread::sleep(Duration::from_millis(200));
    let sid = session.with(|s| s.session);
    for i in 0..120u32 {
        attack(&spoofer, rig_addr, sid, 1_000_000 + i);
        std::thread::sleep(Duration::from_millis(5));
    }
    std::thread::sleep(Duration::from_millis(300));
    let rig_link = session.with(|s| s.rig_link);
    drop(session);
    let (report, rig) = emulator.join().unwrap().unwrap();
    let rest = RigMachine::shipped().rest_chi(1);
    let moved = rig
        .log
        .iter()
        .map(|(_, p)| {
            let x = p[1].to_xyz_angles();
            (0..3).map(|i| (x[i] - rest[i]).abs()).fold(0.0, f64::max)
        })
        .fold(0.0, f64::max)
        * 1e3;
    (moved, report, rig.gains_applied, rig_link)
}

fn send(spoofer: &Spoofer, to: SocketAddr, bytes: &[u8]) {
    spoofer.send(to, bytes);
}

/// Seal `payload` under `key` in `session` with counter `sequence`.
fn sealed(key: &PairingKey, session: Option<u64>, sequence: u32, payload: &Payload) -> Vec<u8> {
    let mut s = Sealer::new(&Security::Paired(key.clone()), Direction::HostToRig);
    s.set_sequence(sequence - 1);
    let mut out = [0u8; MAX_DATAGRAM];
    let n = s.seal(session, payload, 0, &mut out).unwrap();
    out[..n].to_vec()
}

/// The claim: nothing the paired host did not send moves the rig. The forgeries leave a raw
/// socket with the host's source address and port (`Spoofer`; as root, as CI runs), as from any
/// machine on the segment. Its mechanism is the tag and
/// the session: with the tag's check removed from `Opener::receive` (checked once), the forged
/// set-points with the right key id and session move SGP2 and this test fails on `moved`. The
/// control is the same attack on a version-1 link (both ends `--insecure-v1`): there the forged
/// set-point moves SGP2 by millimetres (the issue measured 7.4 mm) and the forged gains are
/// applied, so the measure can see a move. The bound: the same session without the attack moves
/// SGP2 as much to within 0.2 mm (the hold at rest settling on the torso, about 1.4 mm, is the
/// same either way; the forged target is 20 mm).
#[test]
fn forged_datagrams_from_the_hosts_own_address_move_nothing_and_are_counted() {
    // Version 1: the attack works (the reason for version 2).
    let (moved, report, gains, _) = attacked(Security::InsecureV1, |s, to, _, seq| {
        for (j, p) in [forged_setpoint(), forged_gains()].into_iter().enumerate() {
            let mut out = [0u8; MAX_DATAGRAM];
            let n = encode(
                &Message {
                    sequence: 2 * seq + j as u32,
                    timestamp_us: 0,
                    payload: p,
                },
                &mut out,
            );
            send(s, to, &out[..n]);
        }
    });
    assert!(
        moved > 5.0,
        "version 1: the forged set-point moved SGP2 {moved:.2} mm"
    );
    assert!(gains > 0, "version 1: the forged gains were applied");
    assert!(report.link.accepted > 100);

    // Version 2, every forgery an outsider can make, each from the host's address and port.
    let other = PairingKey::from_bytes([0xa7; 32]);
    let real_id = key().key_id();
    let (moved, report, gains, rig_link) = attacked(paired(), |s, to, sid, seq| {
        for p in [forged_setpoint(), forged_gains()] {
            // A version-1 datagram.
            let mut out = [0u8; MAX_DATAGRAM];
            let n = encode(
                &Message {
                    sequence: seq,
                    timestamp_us: 0,
                    payload: p,
                },
                &mut out,
            );
            send(s, to, &out[..n]);
            // Tagged under another key, in the session seen on the wire.
            let wrong = sealed(&other, sid, seq, &p);
            send(s, to, &wrong);
            // The same with the real key's id (public): the tag does not verify.
            let mut forged = wrong.clone();
            forged[12..16].copy_from_slice(&real_id);
            send(s, to, &forged);
            // Its tag truncated by a byte (and its header's length left as it is).
            send(s, to, &forged[..forged.len() - 1]);
            // Its tag zeroed.
            let n = forged.len();
            forged[n - TAG_LEN..].fill(0);
            send(s, to, &forged);
        }
    });
    eprintln!("rig link: {:?}", report.link);
    // The same session without the attack: what the hold at rest moves by itself (the coupled
    // machine settling on the torso under IC).
    let (alone, ..) = attacked(paired(), |_, _, _, _| {});
    eprintln!("SGP2's largest move from rest: {moved:.3} mm attacked, {alone:.3} mm alone");
    assert!(
        (moved - alone).abs() < 0.2,
        "version 2: SGP2 moved {moved:.3} mm under forged set-points, {alone:.3} mm without"
    );
    assert_eq!(gains, 0, "version 2: no forged gains applied");
    let l = report.link;
    let sent = 120 * 2;
    assert_eq!(l.bad_version, sent, "version-1 datagrams");
    assert_eq!(l.wrong_key, sent, "another key");
    assert_eq!(l.bad_tag, 2 * sent, "forged and zeroed tags");
    assert_eq!(l.bad_length, sent, "truncated tags");
    // The host saw the rig's counters (kind 8, every 100 ms): its last report has the
    // forgeries that came before it.
    let r = rig_link.expect("the rig reported its link");
    assert!(
        r.bad_tag > 0 && r.wrong_key > 0 && r.bad_version > 0,
        "{r:?}"
    );
}

/// Replays: a genuine datagram of an earlier session (sealed with the key, as the real host
/// sent it then) and an old genuine one of this session, both from the host's address. The
/// mechanism is the session id agreed by the handshake and the counter that only rises: with the
/// session check removed from `Opener::receive` the old session's set-point is taken and moves
/// SGP2 13 mm (checked once), and this test fails. The bound: the forged target is 20 mm along
/// x; the hold at rest moves SGP2 along x by well under 1 mm.
#[test]
fn replayed_datagrams_of_an_old_session_or_an_old_counter_move_nothing() {
    // Session 1: a host pairs and leaves; its session id is what a capture would hold.
    let rig_socket = UdpSocket::bind("127.0.0.1:0").unwrap();
    let host = UdpSocket::bind("127.0.0.1:0").unwrap();
    let (rig_addr, host_addr) = (rig_socket.local_addr().unwrap(), host.local_addr().unwrap());
    let mut rig = RigSim::new(3);
    rig.log.reserve(3000);
    let emulator = spawn(
        rig_socket,
        host_addr,
        paired(),
        rig,
        LinkFaults::default(),
        2.0,
    );
    let s1 = LiveSession::start(host, rig_addr, paired(), RigMachine::shipped(), || {}).unwrap();
    s1.wait_paired(Duration::from_secs(2)).unwrap();
    let first = s1.with(|s| s.session);
    s1.set_point(true, ControllerId::Ic, &[Target::rest(1.0); 3])
        .unwrap();
    std::thread::sleep(Duration::from_millis(100));
    drop(s1);
    // Session 2 on the same address.
    let host = UdpSocket::bind(host_addr).unwrap();
    let spoofer = Spoofer::of(&host);
    let s2 = LiveSession::start(host, rig_addr, paired(), RigMachine::shipped(), || {}).unwrap();
    s2.wait_paired(Duration::from_secs(2)).unwrap();
    s2.set_point(true, ControllerId::Ic, &[Target::rest(1.0); 3])
        .unwrap();
    std::thread::sleep(Duration::from_millis(100));
    let sid2 = s2.with(|s| s.session);
    assert_ne!(first, sid2, "a new session each pairing");
    for i in 0..100u32 {
        // Session 1's, with a counter far ahead.
        send(
            &spoofer,
            rig_addr,
            &sealed(&key(), first, 1_000_000 + i, &forged_setpoint()),
        );
        // Session 2's, with a counter the host has passed (its second message).
        send(
            &spoofer,
            rig_addr,
            &sealed(&key(), sid2, 2, &forged_setpoint()),
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    std::thread::sleep(Duration::from_millis(200));
    drop(s2);
    let (report, rig) = emulator.join().unwrap().unwrap();
    let rest = RigMachine::shipped().rest_chi(1);
    let moved = rig
        .log
        .iter()
        .map(|(_, p)| (p[1].to_xyz_angles()[0] - rest[0]).abs())
        .fold(0.0, f64::max)
        * 1e3;
    eprintln!("rig link: {:?}", report.link);
    assert!(moved < 1.0, "replays moved SGP2 {moved:.2} mm");
    assert!(report.link.old_session >= 100, "{:?}", report.link);
    assert!(report.link.reordered >= 100, "{:?}", report.link);
    assert_eq!(report.link.handshakes, 2);
}

/// One rig-side link with a session opened by a host-side one (in memory).
fn pair_in_memory() -> (Opener, Sealer, Opener, Sealer) {
    let mut host = Opener::new(&paired(), Role::Host);
    let mut host_seal = Sealer::new(&paired(), Direction::HostToRig);
    let mut rig = Opener::new(&paired(), Role::Rig);
    let mut rig_seal = Sealer::new(&paired(), Direction::RigToHost);
    let mut out = [0u8; MAX_DATAGRAM];
    let hello = host.hello().unwrap();
    let n = host_seal.seal(None, &hello, 0, &mut out).unwrap();
    rig.receive(&out[..n], true).unwrap();
    let (sid, welcome) = rig.welcome().unwrap();
    let n = rig_seal.seal(Some(sid), &welcome, 0, &mut out).unwrap();
    host.receive(&out[..n], true).unwrap();
    assert_eq!(host.session(), Some(sid));
    assert_eq!(rig.session(), None, "pending until the host uses it");
    let n = host_seal
        .seal(host.session(), &Payload::Heartbeat, 0, &mut out)
        .unwrap();
    rig.receive(&out[..n], true).unwrap();
    assert_eq!(rig.session(), Some(sid));
    (host, host_seal, rig, rig_seal)
}

#[test]
fn every_single_bit_flipped_in_a_sealed_datagram_is_refused() {
    let (host, mut seal, mut rig, _) = pair_in_memory();
    let mut out = [0u8; MAX_DATAGRAM];
    let n = seal
        .seal(host.session(), &forged_setpoint(), 0, &mut out)
        .unwrap();
    let genuine = out[..n].to_vec();
    for byte in 0..n {
        for bit in 0..8 {
            let mut d = genuine.clone();
            d[byte] ^= 1 << bit;
            assert!(
                rig.receive(&d, true).is_err(),
                "byte {byte} bit {bit} flipped was accepted"
            );
        }
    }
    let s = rig.stats;
    assert_eq!(s.accepted, 2, "the Hello and the heartbeat only");
    // Header bytes past the version are covered by the tag too.
    assert!(
        s.bad_tag > 8 * (n as u64 - HEADER_V2_LEN as u64) / 2,
        "{s:?}"
    );
    // The genuine one is still good, once.
    assert!(rig.receive(&genuine, true).is_ok());
    assert_eq!(rig.receive(&genuine, true), Err(Dropped::Duplicate));
}

#[test]
fn a_datagram_reflected_to_its_sender_or_a_welcome_replayed_is_refused() {
    let (mut host, mut host_seal, mut rig, mut rig_seal) = pair_in_memory();
    let mut out = [0u8; MAX_DATAGRAM];
    // A host's emergency stop sent back to the host: the directions' keys differ.
    let n = host_seal
        .seal(
            host.session(),
            &Payload::EmergencyStop { reason: 0 },
            0,
            &mut out,
        )
        .unwrap();
    assert_eq!(
        host.receive(&out[..n], true),
        Err(Dropped::Malformed(DecodeError::Tag))
    );
    // A rig's telemetry-direction datagram sent to the rig: refused the same way.
    let n = rig_seal
        .seal(
            rig.session(),
            &Payload::EmergencyStop { reason: 3 },
            0,
            &mut out,
        )
        .unwrap();
    assert_eq!(
        rig.receive(&out[..n], true),
        Err(Dropped::Malformed(DecodeError::Tag))
    );
    // The host pairs again (a new Hello): a Welcome to the first Hello, replayed, is refused.
    let (_, old_welcome) = {
        let mut r2 = Opener::new(&paired(), Role::Rig);
        let mut h2 = Opener::new(&paired(), Role::Host);
        let mut s2 = Sealer::new(&paired(), Direction::HostToRig);
        let n = s2.seal(None, &h2.hello().unwrap(), 0, &mut out).unwrap();
        r2.receive(&out[..n], true).unwrap();
        r2.welcome().unwrap()
    };
    let _ = host.hello();
    let n = rig_seal
        .seal(Some(1234), &old_welcome, 0, &mut out)
        .unwrap();
    assert!(host.receive(&out[..n], true).is_err());
    assert!(
        host.stats.old_session + host.stats.bad_field >= 1,
        "{:?}",
        host.stats
    );
    // Before any session a version-2 sender can send only a Hello.
    let mut fresh = Sealer::new(&paired(), Direction::HostToRig);
    assert!(fresh.seal(None, &Payload::Heartbeat, 0, &mut out).is_err());
    // A counter at its end must pair again; a receiver never takes a wrapped one.
    let mut end = Sealer::new(&paired(), Direction::HostToRig);
    end.set_sequence(u32::MAX);
    assert!(end.seal(Some(1), &Payload::Heartbeat, 0, &mut out).is_err());
}

#[test]
fn a_key_file_is_32_bytes_owner_only_and_never_overwritten() {
    use std::os::unix::fs::PermissionsExt;
    let dir = std::env::temp_dir().join(format!("scolio-key-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("rig.key");
    // `scolio rig pair` as a user runs it.
    let out = common::scolio_in(&["rig", "pair", "--out", "rig.key"], &dir);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let meta = std::fs::metadata(&path).unwrap();
    assert_eq!(meta.len(), 32);
    assert_eq!(meta.permissions().mode() & 0o777, 0o600);
    let k = PairingKey::load(&path).unwrap();
    assert_ne!(k.bytes(), &[0u8; 32]);
    // Again: refused, the key kept.
    let again = common::scolio_in(&["rig", "pair", "--out", "rig.key"], &dir);
    assert!(!again.status.success());
    assert!(String::from_utf8_lossy(&again.stderr).contains("not overwritten"));
    assert_eq!(PairingKey::load(&path).unwrap(), k);
    // Readable by others: refused, naming the file and the fix.
    std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o644)).unwrap();
    let e = PairingKey::load(&path).unwrap_err();
    assert!(e.contains("rig.key") && e.contains("chmod 600"), "{e}");
    let emu = common::scolio_in(
        &["rig-emulator", "--duration", "0.1", "--key", "rig.key"],
        &dir,
    );
    assert!(!emu.status.success());
    assert!(String::from_utf8_lossy(&emu.stderr).contains("mode 644"));
    // The wrong size.
    let short = dir.join("short.key");
    std::fs::write(&short, [1u8; 31]).unwrap();
    std::fs::set_permissions(&short, std::fs::Permissions::from_mode(0o600)).unwrap();
    assert!(
        PairingKey::load(&short)
            .unwrap_err()
            .contains("exactly 32 bytes")
    );
    // Neither a key nor --insecure-v1: refused, naming both.
    let none = common::scolio_in(&["rig-emulator", "--duration", "0.1"], &dir);
    assert!(!none.status.success());
    let e = String::from_utf8_lossy(&none.stderr);
    assert!(e.contains("--key") && e.contains("--insecure-v1"), "{e}");
    // Version 1 on request: warned of.
    let v1 = common::scolio_in(
        &[
            "rig-emulator",
            "--duration",
            "0.05",
            "--insecure-v1",
            "--bind",
            "127.0.0.1:0",
        ],
        &dir,
    );
    assert!(
        v1.status.success(),
        "{}",
        String::from_utf8_lossy(&v1.stderr)
    );
    assert!(String::from_utf8_lossy(&v1.stderr).contains("not authenticated"));
}

/// The hex blocks of docs/protocol.md after `<!-- vector NAME -->`.
fn doc_vector(name: &str) -> Vec<u8> {
    let doc =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/docs/protocol.md")).unwrap();
    let open = format!("<!-- vector {name} -->\n```text\n");
    let start = doc.find(&open).unwrap_or_else(|| panic!("vector {name}")) + open.len();
    let end = start + doc[start..].find("```").unwrap();
    doc[start..end]
        .split_whitespace()
        .map(|h| u8::from_str_radix(h, 16).unwrap())
        .collect()
}

/// The document's vectors: the key 00 01 .. 1f, its derived keys and id, the session of the
/// handshake's two nonces, and a sealed set-point, byte for byte what the encoder writes; and
/// the tag computed again by Python's standard library from the document's recipe alone.
#[test]
fn the_documents_test_vectors_are_the_encoders_and_pythons() {
    let key = PairingKey::from_bytes(std::array::from_fn(|i| i as u8));
    assert_eq!(doc_vector("v2-key"), key.bytes().to_vec());
    assert_eq!(doc_vector("v2-key-id"), key.key_id().to_vec());
    assert_eq!(
        doc_vector("v2-host-to-rig-key"),
        key.direction_key(Direction::HostToRig).to_vec()
    );
    assert_eq!(
        doc_vector("v2-rig-to-host-key"),
        key.direction_key(Direction::RigToHost).to_vec()
    );
    let host_nonce: [u8; 16] = std::array::from_fn(|i| 0x10 + i as u8);
    let rig_nonce: [u8; 16] = std::array::from_fn(|i| 0x20 + i as u8);
    let sid = key.session_id(&host_nonce, &rig_nonce);
    assert_eq!(doc_vector("v2-session"), sid.to_le_bytes().to_vec());
    let mut s = Sealer::new(&Security::Paired(key.clone()), Direction::HostToRig);
    s.set_sequence(6);
    let mut out = [0u8; MAX_DATAGRAM];
    let sp = match forged_setpoint() {
        Payload::SetPoint(mut sp) => {
            sp.controller = ControllerId::Mraic;
            sp.targets[1] = Target {
                pose: [-0.01, -0.02, 0.01, 0.0, 0.0, 0.0],
                duration_s: 1.0,
            };
            Payload::SetPoint(sp)
        }
        _ => unreachable!(),
    };
    let n = s.seal(Some(sid), &sp, 2_000_000, &mut out).unwrap();
    let datagram = doc_vector("v2-set-point");
    assert_eq!(
        scolio_studio::rig::protocol::hex_dump(&datagram),
        scolio_studio::rig::protocol::hex_dump(&out[..n])
    );
    // Python: the tag from the key, the labels and the bytes, with hmac and hashlib only.
    let hex = |b: &[u8]| b.iter().map(|x| format!("{x:02x}")).collect::<String>();
    let script = format!(
        "import hmac, hashlib\n\
         k = bytes.fromhex('{}')\n\
         d = bytes.fromhex('{}')\n\
         kd = hmac.new(k, b'scolio-rig v2 host to rig', hashlib.sha256).digest()\n\
         kid = hmac.new(k, b'scolio-rig v2 key id', hashlib.sha256).digest()[:4]\n\
         sid = hmac.new(k, b'scolio-rig v2 session' + bytes(range(0x10, 0x20)) + bytes(range(0x20, 0x30)), hashlib.sha256).digest()[:8]\n\
         assert d[12:16] == kid, 'key id'\n\
         assert d[16:24] == sid, 'session'\n\
         tag = hmac.new(kd, d[:-16], hashlib.sha256).digest()[:16]\n\
         print(tag.hex())\n",
        hex(key.bytes()),
        hex(&datagram)
    );
    let py = std::process::Command::new("python3")
        .args(["-c", &script])
        .output()
        .expect("python3 (the README's set-up installs it where missing)");
    assert!(
        py.status.success(),
        "{}",
        String::from_utf8_lossy(&py.stderr)
    );
    assert_eq!(
        String::from_utf8_lossy(&py.stdout).trim(),
        hex(&datagram[datagram.len() - TAG_LEN..])
    );
}
