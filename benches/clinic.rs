//! Speed of the clinic store (issue 31), on the 2-core CI machine, with the targets:
//! - `session import` reads a live session's log whole (the commands replayed into the live
//!   state, every message's poses, pads and identification, the telemetry's SHA-256) before it
//!   files it: an hour at 1 kHz, about 1.9 GB, in < 60 s, so the reading goes at 32 MB/s
//!   or more. Measured on a 30 s session of the software rig (a set-point moved and held,
//!   the probe on), its throughput in bytes of telemetry.csv; memory is one row of each file.
//!   The filing that follows is one transaction of five rows, whatever the log's length.
//! - `course report` of a patient with 50 sessions and 6 radiographs in a SQLite store (the
//!   store read, report.json and report.html with its figure written):                  < 2 s
//! - `course update` (issue 32) of a patient with twelve new probed sessions: twelve
//!   revisions, each the posterior of every session up to it (`plan::adapt`), as
//!   `Store::course_update` computes them (its twelve one-row transactions are the store's
//!   ordinary writes, timed by the imports above):                                     < 3 s
//!
//! Run: `cargo bench --bench clinic`.

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use scolio_studio::clinic::session::summarize;
use scolio_studio::clinic::{Patient, Radiograph, Store};
use scolio_studio::plan::adapt::{AdaptSettings, TorsoBelief, course_posterior};
use scolio_studio::rig::emulator::RigSim;
use scolio_studio::rig::envelope::RigMachine;
use scolio_studio::rig::protocol::{ControllerId, Message, Payload, SetPoint, Target};
use scolio_studio::rig::session_log::SessionLog;
use std::time::{Duration, Instant};

/// A session of `seconds` of the software rig, logged as a live session is: a set-point 5 mm
/// to the left on every SGP in 2 s, then held, with heartbeats every 10 ms.
fn software_rig_log(dir: &std::path::Path, seconds: u32) {
    let mut rig = RigSim::new(7);
    let started = Instant::now();
    let mut log = SessionLog::create(dir, started).unwrap();
    let set_point = SetPoint {
        enable: true,
        controller: ControllerId::Mraic,
        targets: [Target {
            // A set-point is an offset from rest (docs/protocol.md "Set-point").
            pose: [0.0, 0.005, 0.0, 0.0, 0.0, 0.0],
            duration_s: 2.0,
        }; 3],
        probe: true,
        coupled: false,
    };
    let mut sequence = 0;
    let mut send = |rig: &mut RigSim, log: &mut SessionLog, at: Instant, payload: Payload| {
        sequence += 1;
        log.command(at, sequence, &payload).unwrap();
        rig.apply(&Message {
            sequence,
            timestamp_us: 0,
            payload,
        })
        .unwrap();
    };
    send(&mut rig, &mut log, started, Payload::SetPoint(set_point));
    for i in 0..seconds * 1000 {
        let at = started + Duration::from_millis(i.into());
        if i % 10 == 0 {
            send(&mut rig, &mut log, at, Payload::Heartbeat);
        }
        let t = rig.tick();
        log.telemetry(at, i, u64::from(i) * 1000, &t).unwrap();
    }
    log.finish().unwrap();
}

fn bench(c: &mut Criterion) {
    let dir = std::env::temp_dir().join(format!("scolio-bench-clinic-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    software_rig_log(&dir, 30);
    let bytes = std::fs::metadata(dir.join("telemetry.csv")).unwrap().len();
    let mut group = c.benchmark_group("clinic");
    group.sample_size(10);
    group.throughput(Throughput::Bytes(bytes));
    group.bench_function("session import: read a 30 s log", |b| {
        b.iter(|| summarize(&dir, RigMachine::shipped()).unwrap())
    });
    group.finish();
    let store = course_store(&dir);
    let mut group = c.benchmark_group("clinic");
    group.sample_size(10);
    let mut store = Store::open(&store, "bench").unwrap();
    let out = dir.join("report");
    group.bench_function("course report: 50 sessions", |b| {
        b.iter(|| {
            let r = store.course("P-1").unwrap();
            scolio_studio::clinic::course::write_course_report(&out, &r).unwrap()
        })
    });
    group.finish();
    let evidence = probed_evidence(&dir);
    let mut group = c.benchmark_group("clinic");
    group.sample_size(10);
    let machine = RigMachine::shipped();
    let settings = AdaptSettings::default();
    let prior = TorsoBelief::prior(&settings);
    group.bench_function("course update: 12 sessions, 12 revisions", |b| {
        b.iter(|| {
            for k in 1..=evidence.len() {
                course_posterior(&machine.torso, &prior, &evidence[..k], &settings).unwrap();
            }
        })
    });
    group.finish();
    let _ = std::fs::remove_dir_all(&dir);
}

/// Twelve probed 4 s sessions of the software rig, filed, as `course update` reads them.
fn probed_evidence(dir: &std::path::Path) -> Vec<scolio_studio::plan::adapt::SessionEvidence> {
    let mut store = Store::open(dir.join("torso.sqlite"), "bench").unwrap();
    store
        .add_patient(&Patient {
            code: "P-2".into(),
            birth_year: 2012,
            sex: "F".into(),
            curve_type: "right thoracic".into(),
            risser: 1,
        })
        .unwrap();
    let long = dir.join("probed");
    software_rig_log(&long, 4);
    let record = store
        .import_session("P-2", &long, RigMachine::shipped(), None, None)
        .unwrap();
    let ev = scolio_studio::clinic::torso::evidence(
        &record,
        &RigMachine::shipped(),
        &AdaptSettings::default(),
    )
    .unwrap();
    vec![ev; 12]
}

/// A SQLite store with one patient, 6 radiographs and 50 sessions (a 2 s log of the software
/// rig, each copy with one stroke changed so that each is its own session).
fn course_store(dir: &std::path::Path) -> std::path::PathBuf {
    let db = dir.join("course.sqlite");
    let mut store = Store::open(&db, "bench").unwrap();
    store
        .add_patient(&Patient {
            code: "P-1".into(),
            birth_year: 2012,
            sex: "F".into(),
            curve_type: "right thoracic".into(),
            risser: 1,
        })
        .unwrap();
    for m in 1..=6 {
        let r = Radiograph {
            date: format!("2026-{m:02}-15"),
            cobb_deg: 36.0 - m as f64,
            measurer: "dr-b".into(),
        };
        store.add_radiograph("P-1", &r).unwrap();
    }
    let short = dir.join("short");
    software_rig_log(&short, 2);
    let text = std::fs::read_to_string(short.join("telemetry.csv")).unwrap();
    let (header, rest) = text.split_once('\n').unwrap();
    let (first, others) = rest.split_once('\n').unwrap();
    for i in 0..50 {
        let copy = dir.join(format!("session-{i}"));
        std::fs::create_dir_all(&copy).unwrap();
        for f in ["commands.csv", "session.json"] {
            std::fs::copy(short.join(f), copy.join(f)).unwrap();
        }
        let mut fields: Vec<String> = first.split(',').map(String::from).collect();
        fields[5] = format!(
            "{}",
            fields[5].parse::<f32>().unwrap() + 1e-3 * (i + 1) as f32
        );
        std::fs::write(
            copy.join("telemetry.csv"),
            format!("{header}\n{}\n{others}", fields.join(",")),
        )
        .unwrap();
        store
            .import_session("P-1", &copy, RigMachine::shipped(), None, Some(i + 1))
            .unwrap();
    }
    db
}

criterion_group!(benches, bench);
criterion_main!(benches);
