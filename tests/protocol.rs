//! The rig protocol (docs/protocol.md): the document's hex examples against the encoder and the
//! decoder, every refusal, the link's bookkeeping under injected loss, reordering and
//! duplicates, and a replay of mutated datagrams (no panic, every one counted).

use scolio_studio::rig::link::{Dropped, LinkStats};
use scolio_studio::rig::protocol::{
    CHANNELS, ControllerId, DecodeError, GAIN_SLOTS, Gains, HEADER_LEN, MAX_DATAGRAM, Message,
    Payload, SetPoint, Target, Telemetry, crc32, decode, encode, hex_dump, status,
};
use scolio_studio::sim::noise::SplitMix64;

fn telemetry_example() -> Message {
    // Counts 2048 + 41 i, the strokes the shipped calibration reads from them (2048 counts is
    // 25.006 mm): what a rig sends is the stroke of the counts it read.
    let cal = scolio_studio::rig::calibration::Calibration::shipped();
    let counts: [u16; CHANNELS] = std::array::from_fn(|i| 2048 + 41 * i as u16);
    Message {
        sequence: 1000,
        timestamp_us: 1_000_000,
        payload: Payload::Telemetry(Telemetry {
            stroke_mm: std::array::from_fn(|i| cal.stroke_mm(i, counts[i]) as f32),
            adc_counts: counts,
            contact_n: std::array::from_fn(|i| 1.5 * i as f32),
            duty_permille: std::array::from_fn(|i| 100 * i as i16 - 900),
            controller: ControllerId::Mraic,
            status: status::ENABLED,
            gains_applied: 3,
            gains_refused: 1,
        }),
    }
}

fn setpoint_example() -> Message {
    let rest = Target {
        pose: [0.0; 6],
        duration_s: 1.0,
    };
    Message {
        sequence: 7,
        timestamp_us: 2_000_000,
        payload: Payload::SetPoint(SetPoint {
            enable: true,
            probe: false,
            coupled: false,
            controller: ControllerId::Mraic,
            targets: [
                rest,
                Target {
                    pose: [-0.01, -0.02, 0.01, 0.0, 0.0, 0.0],
                    duration_s: 1.0,
                },
                rest,
            ],
        }),
    }
}

fn gains_example() -> Message {
    let mut values = [0.0; GAIN_SLOTS];
    values[0..6].fill(2.0);
    values[6..12].fill(400.0);
    values[12..18].fill(40000.0);
    Message {
        sequence: 8,
        timestamp_us: 2_000_500,
        payload: Payload::Gains(Gains {
            sgp: 2,
            controller: ControllerId::Ic,
            values,
        }),
    }
}

fn examples() -> Vec<(&'static str, Message)> {
    vec![
        ("telemetry", telemetry_example()),
        ("set-point", setpoint_example()),
        ("gains", gains_example()),
        (
            "emergency-stop",
            Message {
                sequence: 9,
                timestamp_us: 2_500_000,
                payload: Payload::EmergencyStop { reason: 0 },
            },
        ),
        (
            "heartbeat",
            Message {
                sequence: 10,
                timestamp_us: 2_600_000,
                payload: Payload::Heartbeat,
            },
        ),
    ]
}

fn bytes_of(m: &Message) -> Vec<u8> {
    let mut buf = [0u8; MAX_DATAGRAM];
    let n = encode(m, &mut buf);
    buf[..n].to_vec()
}

/// The hex blocks of docs/protocol.md, each after a `<!-- example NAME -->` line.
fn doc_examples() -> Vec<(String, Vec<u8>)> {
    let doc =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/docs/protocol.md")).unwrap();
    let mut out = Vec::new();
    let mut lines = doc.lines();
    while let Some(line) = lines.next() {
        let Some(name) = line
            .strip_prefix("<!-- example ")
            .and_then(|l| l.strip_suffix(" -->"))
        else {
            continue;
        };
        assert_eq!(lines.next(), Some("```text"), "example {name}");
        let mut bytes = Vec::new();
        for l in lines.by_ref() {
            if l == "```" {
                break;
            }
            bytes.extend(
                l.split_whitespace()
                    .map(|h| u8::from_str_radix(h, 16).unwrap()),
            );
        }
        out.push((name.to_string(), bytes));
    }
    out
}

#[test]
fn the_documents_hex_examples_are_what_the_encoder_writes_and_decode_back() {
    let doc = doc_examples();
    for (name, msg) in examples() {
        let bytes = bytes_of(&msg);
        let Some((_, documented)) = doc.iter().find(|(n, _)| n == name) else {
            panic!(
                "docs/protocol.md has no example {name}; it is:\n{}",
                hex_dump(&bytes)
            );
        };
        assert_eq!(
            documented,
            &bytes,
            "example {name} differs from the encoder's:\n{}",
            hex_dump(&bytes)
        );
        assert_eq!(decode(documented).unwrap(), msg, "{name}");
    }
    assert_eq!(doc.len(), examples().len());
}

#[test]
fn the_crc_is_the_ieee_crc32_and_covers_every_byte_before_it() {
    // The check value of CRC-32/ISO-HDLC (zlib, Ethernet).
    assert_eq!(crc32(b"123456789"), 0xCBF4_3926);
    let good = bytes_of(&telemetry_example());
    for i in 0..good.len() {
        let mut bad = good.clone();
        bad[i] ^= 0x10;
        assert!(decode(&bad).is_err(), "flipping byte {i} went unnoticed");
    }
}

#[test]
fn every_malformed_datagram_is_refused_with_its_reason() {
    let good = bytes_of(&telemetry_example());
    assert!(matches!(
        decode(&good[..10]),
        Err(DecodeError::Short { len: 10 })
    ));
    let mut b = good.clone();
    b[0] = b'X';
    assert_eq!(decode(&b), Err(DecodeError::BadMagic));
    // A future version is detected before anything else of the datagram is read.
    let mut b = good.clone();
    b[4] = 2;
    assert_eq!(decode(&b), Err(DecodeError::Version { got: 2 }));
    let msg = DecodeError::Version { got: 2 }.to_string();
    assert!(
        msg.contains("version 2") && msg.contains("version 1"),
        "{msg}"
    );
    let mut b = good.clone();
    b[5] = 77;
    assert_eq!(decode(&b), Err(DecodeError::Kind { got: 77 }));
    assert!(matches!(
        decode(&good[..good.len() - 1]),
        Err(DecodeError::Length { .. })
    ));
    // Well-formed frame, CRC recomputed, but a field out of its domain.
    let reseal = |mut b: Vec<u8>| {
        let n = b.len();
        let crc = crc32(&b[..n - 4]);
        b[n - 4..].copy_from_slice(&crc.to_le_bytes());
        b
    };
    let mut b = good.clone();
    b[HEADER_LEN..HEADER_LEN + 4].copy_from_slice(&f32::NAN.to_le_bytes());
    assert_eq!(
        decode(&reseal(b)),
        Err(DecodeError::Field { name: "stroke_mm" })
    );
    let mut b = bytes_of(&gains_example());
    b[HEADER_LEN] = 4;
    assert_eq!(decode(&reseal(b)), Err(DecodeError::Field { name: "sgp" }));
    let mut b = bytes_of(&setpoint_example());
    b[HEADER_LEN + 1] = 9;
    assert_eq!(
        decode(&reseal(b)),
        Err(DecodeError::Field { name: "controller" })
    );
    // The probe byte (set-point byte 2): 1 switches the probing motion on, 2 is refused.
    let mut b = bytes_of(&setpoint_example());
    b[HEADER_LEN + 2] = 1;
    match decode(&reseal(b)).unwrap().payload {
        Payload::SetPoint(sp) => assert!(sp.probe),
        other => panic!("{other:?}"),
    }
    let mut b = bytes_of(&setpoint_example());
    b[HEADER_LEN + 2] = 2;
    assert_eq!(
        decode(&reseal(b)),
        Err(DecodeError::Field { name: "probe" })
    );
    // The coupling byte (set-point byte 3, reserved in version 1's first release): 1 is the
    // coupled computed torque, written by the encoder where it is on; 2 is refused.
    let mut b = bytes_of(&setpoint_example());
    b[HEADER_LEN + 3] = 1;
    match decode(&reseal(b.clone())).unwrap().payload {
        Payload::SetPoint(sp) => {
            assert!(sp.coupled && !sp.probe);
            let mut again = setpoint_example();
            if let Payload::SetPoint(s) = &mut again.payload {
                s.coupled = true;
            }
            assert_eq!(bytes_of(&again), reseal(b.clone()));
        }
        other => panic!("{other:?}"),
    }
    b[HEADER_LEN + 3] = 2;
    assert_eq!(
        decode(&reseal(b)),
        Err(DecodeError::Field { name: "coupling" })
    );
    let mut b = good.clone();
    b[6] = 0;
    assert!(matches!(
        decode(&reseal(b)),
        Err(DecodeError::PayloadLength { .. })
    ));
}

#[test]
fn the_link_counts_loss_reordering_duplicates_and_bad_datagrams_as_injected() {
    let mut rng = SplitMix64::new(5);
    let mut link = LinkStats::default();
    let n = 5000u32;
    let (mut lost, mut dup, mut late, mut corrupt) = (0u64, 0u64, 0u64, 0u64);
    let mut held: Option<Vec<u8>> = None;
    for seq in 1..=n {
        let mut m = telemetry_example();
        m.sequence = seq;
        let bytes = bytes_of(&m);
        let u = rng.unit();
        if u < 0.05 {
            lost += 1;
            continue;
        }
        if u < 0.08 && held.is_none() && seq < n {
            // Held back and sent after the next one: reordered.
            held = Some(bytes);
            late += 1;
            continue;
        }
        if u < 0.10 {
            let mut b = bytes.clone();
            b[40] ^= 0xff;
            corrupt += 1;
            assert!(matches!(
                link.receive(&b, true),
                Err(Dropped::Malformed(DecodeError::Crc { .. }))
            ));
            // The good copy follows, so the corruption is not a loss.
        }
        assert!(link.receive(&bytes, true).is_ok(), "seq {seq}");
        if u > 0.97 {
            dup += 1;
            assert_eq!(link.receive(&bytes, true), Err(Dropped::Duplicate));
        }
        if let Some(h) = held.take() {
            assert_eq!(link.receive(&h, true), Err(Dropped::Stale));
        }
    }
    assert_eq!(link.lost, lost);
    assert_eq!(link.reordered, late);
    assert_eq!(link.duplicates, dup);
    assert_eq!(link.bad_crc, corrupt);
    assert_eq!(link.accepted, u64::from(n) - lost - late);
    assert_eq!(link.last_status, Some(status::ENABLED));
    // A datagram from another address is never applied.
    let mut m = telemetry_example();
    m.sequence = n + 1;
    assert_eq!(link.receive(&bytes_of(&m), false), Err(Dropped::OtherPeer));
    assert_eq!(link.from_other_peer, 1);
    eprintln!("{link:?}");
}

#[test]
fn sequence_numbers_wrap_without_loss() {
    let mut link = LinkStats::default();
    for seq in [u32::MAX - 1, u32::MAX, 0, 1] {
        let mut m = setpoint_example();
        m.sequence = seq;
        assert!(link.receive(&bytes_of(&m), true).is_ok(), "{seq}");
    }
    assert_eq!((link.lost, link.reordered), (0, 0));
}

#[test]
fn mutated_and_random_datagrams_never_panic_and_are_all_counted() {
    let mut rng = SplitMix64::new(11);
    let mut link = LinkStats::default();
    let seeds: Vec<Vec<u8>> = examples().iter().map(|(_, m)| bytes_of(m)).collect();
    let mut refused = 0u64;
    let trials = 20_000;
    for k in 0..trials {
        let mut b = seeds[k % seeds.len()].clone();
        match k % 4 {
            0 => {
                let i = (rng.unit() * b.len() as f64) as usize % b.len();
                b[i] = (rng.unit() * 256.0) as u8;
            }
            1 => b.truncate((rng.unit() * b.len() as f64) as usize),
            2 => b.extend((0..(rng.unit() * 8.0) as usize).map(|_| (rng.unit() * 256.0) as u8)),
            _ => {
                let len = (rng.unit() * 300.0) as usize;
                b = (0..len).map(|_| (rng.unit() * 256.0) as u8).collect();
            }
        }
        if link.receive(&b, true).is_err() {
            refused += 1;
        }
    }
    assert_eq!(link.datagrams, trials as u64);
    assert_eq!(
        link.accepted + link.malformed() + link.duplicates + link.reordered,
        trials as u64
    );
    assert!(link.malformed() > trials as u64 / 2, "{link:?}");
    assert_eq!(refused, link.malformed() + link.duplicates + link.reordered);
}

/// The fuzz target's corpus (fuzz/corpus/decode): the seeds (seed-*, written by
/// fuzz/seed_corpus.py from the document's examples) and the inputs `cargo fuzz run decode` found
/// and that were kept (named by their hash); every file as a datagram.
fn fuzz_corpus() -> Vec<(String, Vec<u8>)> {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/fuzz/corpus/decode");
    let mut files: Vec<(String, Vec<u8>)> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| {
            let p = e.unwrap().path();
            (
                p.file_name().unwrap().to_string_lossy().into_owned(),
                std::fs::read(&p).unwrap(),
            )
        })
        .collect();
    files.sort();
    files
}

#[test]
fn the_fuzz_corpus_replays_with_every_property_holding() {
    use scolio_studio::rig::link::check_datagram_and_sealed;
    let corpus = fuzz_corpus();
    let mut accepted = Vec::new();
    let mut refused = std::collections::BTreeMap::<&str, usize>::new();
    for (name, bytes) in &corpus {
        if let Err(p) = check_datagram_and_sealed(bytes) {
            panic!("fuzz/corpus/decode/{name}: {p}");
        }
        if let Err(p) = scolio_studio::rig::link::check_datagram_v2_and_sealed(bytes) {
            panic!("fuzz/corpus/decode/{name}, version 2: {p}");
        }
        // The seeds say what they are by name; the inputs the fuzzer found are only replayed.
        let Some(seed) = name.strip_prefix("seed-") else {
            continue;
        };
        match decode(bytes) {
            Ok(_) => accepted.push(seed),
            Err(e) => {
                let why = match e {
                    DecodeError::Short { .. } => "short",
                    DecodeError::BadMagic => "magic",
                    DecodeError::Version { .. } => "version",
                    DecodeError::Kind { .. } => "kind",
                    DecodeError::Length { .. } | DecodeError::PayloadLength { .. } => "length",
                    DecodeError::Crc { .. } => "crc",
                    DecodeError::Field { .. } => "field",
                    DecodeError::WrongKey { .. } | DecodeError::Tag => "tag",
                };
                *refused.entry(why).or_default() += 1;
            }
        }
    }
    eprintln!(
        "{} files: accepted {accepted:?}; refused {refused:?}",
        corpus.len()
    );
    // The corpus is what it says: the five examples (and their wrapped sequences) decode, and
    // every way of being malformed is in it.
    for kind in [
        "telemetry",
        "set-point",
        "gains",
        "emergency-stop",
        "heartbeat",
    ] {
        assert!(accepted.contains(&kind), "{kind}");
        assert!(accepted.contains(&format!("{kind}-sequence-wrap").as_str()));
    }
    assert_eq!(accepted.len(), 10, "{accepted:?}");
    for why in [
        "short", "magic", "version", "kind", "length", "crc", "field",
    ] {
        assert!(
            refused.get(why).copied().unwrap_or(0) > 0,
            "no {why} in the corpus"
        );
    }
}

/// The shipped machine's rest poses, rest strokes and pads as docs/protocol.md gives them (what
/// a host needs to read strokes and pads and to send set-points), written from the model.
fn machine_table() -> String {
    use scolio_studio::model::kinematics::inverse_kinematics;
    // Fixed decimals, and no "-0.00" for a value that rounds to zero.
    let n = |x: f64, d: usize| {
        let s = format!("{x:.d$}");
        match s.strip_prefix('-') {
            Some(r) if r.chars().all(|c| c == '0' || c == '.') => r.to_string(),
            _ => s,
        }
    };
    let m = scolio_studio::rig::envelope::RigMachine::shipped();
    let ex = &m.exoskeleton;
    let mut out = String::from(
        "| SGP | ring | rest x, y, z (mm) | rest alpha, beta, gamma (deg) | rest strokes 1-6 (mm) |\n|---|---|---|---|---|\n",
    );
    for k in 0..3 {
        let c = m.rest_chi(k);
        let sgp = &ex.sgps[k];
        let l = inverse_kinematics(sgp, &ex.rest[k]).length;
        let strokes: Vec<String> = (0..6)
            .map(|i| n((l[i] - sgp.actuator.retracted_length[i]) * 1e3, 2))
            .collect();
        out += &format!(
            "| {} | {} | {}, {}, {} | {}, {}, {} | {} |\n",
            k + 1,
            scolio_studio::model::machine::RING_NAMES[k + 1],
            n(c[0] * 1e3, 2),
            n(c[1] * 1e3, 2),
            n(c[2] * 1e3, 2),
            n(c[3].to_degrees(), 2),
            n(c[4].to_degrees(), 2),
            n(c[5].to_degrees(), 2),
            strokes.join(", ")
        );
    }
    out += "\n| ring | pad | point in {B_k} (mm) | push direction in {B_k} |\n|---|---|---|---|\n";
    for (k, level) in m.torso.levels.iter().enumerate() {
        for (i, p) in level.pads.iter().enumerate() {
            out += &format!(
                "| {} | {} | {}, {}, {} | {}, {}, {} |\n",
                scolio_studio::model::machine::RING_NAMES[k + 1],
                i + 1,
                n(p.point.x * 1e3, 1),
                n(p.point.y * 1e3, 1),
                n(p.point.z * 1e3, 1),
                n(p.direction.x, 3),
                n(p.direction.y, 3),
                n(p.direction.z, 3)
            );
        }
    }
    out
}

#[test]
fn the_documented_rest_poses_strokes_and_pads_are_the_shipped_machines() {
    let doc =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/docs/protocol.md")).unwrap();
    let table = machine_table();
    let open = "<!-- machine table -->\n";
    let start = doc.find(open).map(|i| i + open.len());
    let end = doc.find("<!-- /machine table -->");
    let (Some(start), Some(end)) = (start, end) else {
        panic!("docs/protocol.md has no <!-- machine table --> block; it is:\n{table}");
    };
    assert_eq!(
        &doc[start..end],
        table,
        "docs/protocol.md's machine table is not the shipped machine's; it is:\n{table}"
    );
}

/// Fixed decimals, and no "-0.0" for a value that rounds to zero.
fn fixed(x: f64, d: usize) -> String {
    let s = format!("{x:.d$}");
    match s.strip_prefix('-') {
        Some(r) if r.chars().all(|c| c == '0' || c == '.') => r.to_string(),
        _ => s,
    }
}

/// How far each SGP of the shipped machine reaches along each coordinate alone from rest, inside
/// the strokes: the rig's envelope (`clamp_target_to_stroke`) applied to a target at the
/// +-50 mm / +-20 deg box along that coordinate.
fn reach_table() -> String {
    use scolio_studio::rig::envelope::clamp_target_to_stroke;
    let m = scolio_studio::rig::envelope::RigMachine::shipped();
    let mut out = String::from(
        "| SGP | x (mm) | y (mm) | z (mm) | alpha (deg) | beta (deg) | gamma (deg) |\n|---|---|---|---|---|---|---|\n",
    );
    for k in 0..3 {
        let sgp = &m.exoskeleton.sgps[k];
        let rest = m.rest_chi(k);
        let cells: Vec<String> = (0..6)
            .map(|i| {
                let box_edge = if i < 3 { 0.05 } else { 20f32.to_radians() };
                let reach = |sign: f32| {
                    let mut pose = [0.0f32; 6];
                    pose[i] = sign * box_edge;
                    let t = clamp_target_to_stroke(
                        sgp,
                        &rest,
                        &Target {
                            pose,
                            duration_s: 1.0,
                        },
                    );
                    let v = t.pose[i] as f64;
                    if i < 3 { v * 1e3 } else { v.to_degrees() }
                };
                format!("{} / +{}", fixed(reach(-1.0), 1), fixed(reach(1.0), 1))
            })
            .collect();
        out += &format!("| {} | {} |\n", k + 1, cells.join(" | "));
    }
    out
}

/// The rig's gains: each parameter's unit, valid range and the preset every SGP starts with
/// (the paper's run B), from the controllers themselves.
fn gains_table() -> String {
    use scolio_studio::control::Controller;
    let m = scolio_studio::rig::envelope::RigMachine::shipped();
    let (ic, mraic) = scolio_studio::rig::envelope::preset_controllers(&m.exoskeleton.sgps[1]);
    let mut out = String::from(
        "| controller | slots | parameter | unit | valid range | preset x, y, z, alpha, beta, gamma |\n|---|---|---|---|---|---|\n",
    );
    let g = |x: f64| {
        if x == 0.0 {
            "0".to_string()
        } else if x.abs() >= 1e5 || x.abs() < 1e-2 {
            format!("{x:e}")
        } else {
            format!("{}", (x * 1e4).round() / 1e4)
        }
    };
    for (name, c, id) in [
        ("IC", &ic as &dyn Controller, ControllerId::Ic),
        ("MRAIC", &mraic as &dyn Controller, ControllerId::Mraic),
    ] {
        let specs = c.parameters();
        let names = scolio_studio::rig::envelope::gain_names(id);
        for (j, group) in names.chunks(6).enumerate() {
            let s: Vec<&scolio_studio::control::ParamSpec> = group
                .iter()
                .map(|n| specs.iter().find(|p| &p.name == n).unwrap())
                .collect();
            let stem = group[0].trim_end_matches("_x");
            let ranges: Vec<String> = s
                .iter()
                .map(|p| format!("{} to {}", g(p.min), g(p.max)))
                .collect();
            let range = if ranges.iter().all(|r| r == &ranges[0]) {
                ranges[0].clone()
            } else {
                format!(
                    "{} (x, y, z); {} (alpha, beta, gamma)",
                    ranges[0], ranges[3]
                )
            };
            out += &format!(
                "| {name} | {}-{} | {stem} | {} | {range} | {} |\n",
                6 * j + 1,
                6 * j + 6,
                // "translation | rotation" where the two differ.
                s[0].unit.replace(" | ", " (x, y, z), ").to_string()
                    + if s[0].unit.contains(" | ") {
                        " (alpha, beta, gamma)"
                    } else {
                        ""
                    },
                s.iter().map(|p| g(p.value)).collect::<Vec<_>>().join(", ")
            );
        }
    }
    out
}

fn doc_block(name: &str) -> Option<String> {
    let doc =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/docs/protocol.md")).unwrap();
    let open = format!("<!-- {name} -->\n");
    let start = doc.find(&open)? + open.len();
    let end = doc.find(&format!("<!-- /{name} -->"))?;
    Some(doc[start..end].to_string())
}

#[test]
fn the_documented_reach_and_gains_are_the_rigs() {
    for (name, table) in [
        ("reach table", reach_table()),
        ("gains table", gains_table()),
    ] {
        assert_eq!(
            doc_block(name).as_deref(),
            Some(table.as_str()),
            "docs/protocol.md's <!-- {name} --> block is not the rig's; it is:\n{table}"
        );
    }
}
