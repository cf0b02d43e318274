//! A plan's session delivered on the software rig (issue 28): `rig::session_run` sends and
//! follows it over the authenticated link, `plan::delivery` holds what the strokes and the pads
//! read against the plan; the software rig's own truth (its torso's state, where its vertebrae
//! are) is the independent check of both the delivery and the host's estimate of the vertebrae.

mod common;

use scolio_studio::plan::file::load_plan;
use scolio_studio::rig::emulator::{RigMachine, RigSim};
use scolio_studio::rig::host::LiveSession;
use scolio_studio::rig::protocol::ControllerId;
use scolio_studio::rig::session_run::{SessionTimes, run_session, targets_to};
use std::net::UdpSocket;

/// `rig` on its real-time loop over loopback for `seconds`, and a host paired with it (the tests'
/// pairing key) that takes it to be `machine`.
fn paired(rig: RigSim, machine: RigMachine, seconds: f64) -> (LiveSession, common::RigThread) {
    let (live, emulator, _, ()) =
        common::software_rig_session(common::test_security(), rig, machine, seconds, |_| {});
    (live, emulator)
}

/// Session 12 of the shipped plan (the whole correction, 2 s ramp, 5 s hold, 2 s release) on
/// the software rig with MRAIC and the coupled computed torque, followed from a host.
///
/// The mechanism is the coupled computed torque (set-point byte 3, `RigSim::coupled`): with it
/// off, each SGP's controller knows nothing of the SGPs it carries, and the rings end 0.9 /
/// 1.6 / 1.9 mm from their plan (T11 / T7 / T4, mostly sagging under the machine's own weight),
/// failing the 1 mm bound (checked once, with `run_session` after `set_coupling(false)`).
#[test]
fn a_session_of_the_shipped_plan_reaches_its_rings_within_1_mm_and_its_vertebrae_within_1_deg() {
    let (file, plan) = load_plan(std::path::Path::new("assets/plans/shipped_25deg.toml")).unwrap();
    assert_eq!(file.sessions.len(), 12);
    let index = 11;
    let session = plan.sessions[index];
    let moves = scolio_studio::plan::check::resolve_moves(&plan).unwrap();
    let ex = &plan.machine;
    let targets = scolio_studio::plan::sgp_targets(ex, &plan.torso, &moves, session.fraction);
    let machine = RigMachine {
        exoskeleton: ex.clone(),
        torso: plan.torso.clone(),
    };
    let offsets = targets_to(&machine, &targets, session.ramp_s);
    let times = SessionTimes {
        ramp_s: session.ramp_s,
        hold_s: session.hold_s,
        release_s: session.release_s,
        probe: false,
    };
    let seconds = times.ramp_s + times.hold_s + times.release_s + 1.5;
    let mut rig = RigSim::with_machine(1, machine.clone());
    rig.log.reserve((seconds * 1000.0) as usize + 10);
    rig.torso_log.reserve((seconds * 1000.0) as usize + 10);
    let (live, emulator) = paired(rig, machine, seconds);
    live.set_coupling(true);
    let mut frames = 0usize;
    let mut kept = Vec::new();
    let hold_end_s = times.ramp_s + times.hold_s;
    let outcome = run_session(&live, ControllerId::Mraic, &offsets, times, |f| {
        frames += f.len();
        // The frames about the hold's end, for the live scene below.
        kept.extend(f.iter().filter(|x| (x.t - hold_end_s).abs() < 0.6).cloned());
        Ok(())
    })
    .unwrap();
    drop(live);
    let (_, rig) = emulator.join().unwrap().unwrap();
    assert!(frames > 8000, "{frames} frames over a 9 s session at 1 kHz");
    assert!(outcome.hold.frames >= 400, "{:?}", outcome.hold.frames);
    assert!(
        !outcome.clamped,
        "the plan's targets are inside the envelope"
    );
    let d = scolio_studio::plan::delivery::delivery(
        &plan,
        &moves,
        index,
        &outcome.hold.poses,
        &outcome.hold.pad_n,
    )
    .unwrap();
    eprintln!("{}", d.table());
    // The rings as the strokes read them, within 1 mm (the bound), and as the rig's
    // truth has them at the hold's last frame.
    assert!(d.rings_within_tolerance, "{}", d.table());
    fn at<T: Copy>(log: &[(u64, T)], t_us: u64) -> T {
        log.iter()
            .find(|(t, _)| *t == t_us)
            .expect("the rig logged the hold's last frame")
            .1
    }
    let truth = at(&rig.log, outcome.hold.rig_time_us);
    let planned = ex.ring_poses(&targets);
    let true_rings = ex.ring_poses(&truth);
    for k in 1..4 {
        let e = (true_rings[k].position - planned[k].position).norm() * 1e3;
        assert!(e < 1.0, "ring {k}: {e:.3} mm from its plan (the truth)");
    }
    // The vertebrae: the rig's true torso state, within 1 deg of the plan (the bound).
    let torso = at(&rig.torso_log, outcome.hold.rig_time_us);
    let spine =
        scolio_studio::patient::spine::Spine::new(plan.torso.vertebrae(&torso).to_vec()).unwrap();
    let true_cobb = scolio_studio::plan::major_cobb(&spine);
    assert!(
        (true_cobb - d.cobb_planned_deg).abs() < 1.0,
        "the vertebrae at {true_cobb:.2} deg, planned {:.2}",
        d.cobb_planned_deg
    );
    assert!(d.cobb_planned_deg < d.cobb_before_deg - 5.0, "{d:?}");
    // The host's estimate (the model's vertebrae at the measured rings) against that truth: the
    // strokes' 12-bit reading and the torso's damped settling leave it within 0.3 deg (a ring
    // error of 0.1 mm moves the Cobb angle by about 0.05 deg on this torso); and the measured
    // pads agree with the model the estimate comes from to within the FSR curve's reading.
    assert!(
        (d.cobb_estimate_deg - true_cobb).abs() < 0.3,
        "estimate {:.2} deg, truth {true_cobb:.2}",
        d.cobb_estimate_deg
    );
    assert!(d.pads_residual_rms_n < 2.0, "{}", d.pads_residual_rms_n);
    // The live view draws the same estimate, labelled as one (scene::SpineSource::Estimate):
    // the driven vertebrae of the hold's last frame within 0.3 mm of the rig's true ones. With
    // no torso model the scene falls back to the rings' curve, T7 millimetres away (the
    // mechanism: the estimate's chain equilibrium at the measured rings).
    use scolio_studio::scene::{SpineSource, live_frame, load_patient};
    let frame = kept
        .iter()
        .find(|f| f.rig_time_us == outcome.hold.rig_time_us)
        .expect("the hold's last frame was seen");
    let patient = load_patient(file.scan.as_ref().unwrap(), &file.landmarks).unwrap();
    let drawn = live_frame(&patient, ex, Some(&plan.torso), frame);
    let fallback = live_frame(&patient, ex, None, frame);
    assert_eq!(drawn.spine_is, SpineSource::Estimate);
    assert_eq!(fallback.spine_is, SpineSource::RingsCurve);
    let (now, rest) = (plan.torso.vertebrae(&torso), plan.torso.chain().rest());
    for level in ["T11", "T7", "T4"] {
        let v = scolio_studio::patient::spine::vertebra_index(level).unwrap();
        let truth = now[v] - rest[v];
        let estimate = drawn.spine[v] - patient.spine.centres[v];
        assert!(
            (estimate - truth).norm() < 3e-4,
            "{level}: estimated {:?} mm, true {:?} mm",
            estimate * 1e3,
            truth * 1e3
        );
        if level == "T7" {
            let carried = fallback.spine[v] - patient.spine.centres[v];
            assert!((carried - truth).norm() > 2e-3, "{:?}", carried * 1e3);
        }
    }
}

fn free_port() -> u16 {
    UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// `scolio plan run` against `scolio rig-emulator` (two processes, a pairing key): the table of
/// planned against achieved on stdout, delivery.json and the session's log in --log-dir, exit 0
/// for a session delivered within 1 mm.
#[test]
fn plan_run_sends_a_session_to_the_rig_and_prints_planned_against_achieved() {
    let dir = std::env::temp_dir().join(format!("scolio-plan-run-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let key = common::test_key_file(&dir.join("key"));
    let (rig, host) = (free_port(), free_port());
    let emulator = std::process::Command::new(env!("CARGO_BIN_EXE_scolio"))
        .args(["rig-emulator", "--duration", "13"])
        .args(["--key", key.to_str().unwrap()])
        .args(["--bind", &format!("127.0.0.1:{rig}")])
        .args(["--peer", &format!("127.0.0.1:{host}")])
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let plan = std::fs::canonicalize("assets/plans/shipped_25deg.toml").unwrap();
    let log = dir.join("session");
    let out = common::scolio_in(
        &[
            "plan",
            "run",
            plan.to_str().unwrap(),
            "--session",
            "1",
            "--rig",
            &format!("udp://127.0.0.1:{rig}"),
            "--bind",
            &format!("127.0.0.1:{host}"),
            "--key",
            key.to_str().unwrap(),
            "--log-dir",
            log.to_str().unwrap(),
        ],
        &dir,
    );
    let _ = emulator.wait_with_output();
    let (stdout, stderr) = (
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr),
    );
    assert_eq!(out.status.code(), Some(0), "{stdout}\n{stderr}");
    assert!(stdout.contains("session 1 (30 %)"), "{stdout}");
    assert!(stdout.contains("estimated"), "{stdout}");
    assert!(stdout.contains("rings within 1 mm: yes"), "{stdout}");
    assert!(stderr.contains("coupled computed torque"), "{stderr}");
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(log.join("delivery.json")).unwrap()).unwrap();
    let d = &json["delivery"];
    assert_eq!(d["session"], 1);
    assert_eq!(d["rings"].as_array().unwrap().len(), 3);
    assert_eq!(d["pads_measured_n"].as_array().unwrap().len(), 18);
    let planned = d["cobb_planned_deg"].as_f64().unwrap();
    assert!(
        (planned - 32.0).abs() < 0.5,
        "session 1 plans {planned} deg"
    );
    assert!((d["cobb_estimate_deg"].as_f64().unwrap() - planned).abs() < 1.0);
    // The session's log, written as it went: every telemetry message of a 9 s session.
    let telemetry = std::fs::read_to_string(log.join("telemetry.csv")).unwrap();
    assert!(
        telemetry.lines().count() > 8000,
        "{}",
        telemetry.lines().count()
    );
}

/// `scolio plan run PLAN --session N --rig RIG --insecure-v1` in `dir`, expected to be refused
/// (exit 1): its standard error.
fn refused_run(dir: &std::path::Path, plan: &str, session: &str, rig: &str) -> String {
    let out = common::scolio_in(
        &[
            "plan",
            "run",
            plan,
            "--session",
            session,
            "--rig",
            rig,
            "--insecure-v1",
        ],
        dir,
    );
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert_eq!(out.status.code(), Some(1), "{err}");
    err
}

/// Bad input is refused before anything is sent: a session the plan does not have, a rig
/// address that is not one.
#[test]
fn plan_run_refuses_a_session_the_plan_lacks_and_a_bad_rig_address() {
    let dir = std::env::temp_dir();
    let plan = std::fs::canonicalize("assets/plans/shipped_25deg.toml").unwrap();
    let p = plan.to_str().unwrap();
    let err = refused_run(&dir, p, "13", "udp://127.0.0.1:9");
    assert!(
        err.contains("--session 13: the plan has sessions 1 to 12"),
        "{err}"
    );
    let err = refused_run(&dir, p, "1", "127.0.0.1:9");
    assert!(err.contains("expected udp://ADDRESS:PORT"), "{err}");
}

/// Nothing goes to the rig that the plan's check finds beyond a limit: the shipped plan with a
/// 5 N pad limit (its last session presses about 10 N on T7's pads) is refused before any
/// datagram, naming the limit, the pad and the time. The mechanism is `plan run`'s
/// check (`refuse_beyond_limits`): without it the command goes on to the (absent) rig and
/// fails on its silence instead (checked once).
#[test]
fn plan_run_refuses_a_session_beyond_the_plans_limits_before_sending_anything() {
    let dir = std::env::temp_dir().join(format!("scolio-plan-run-limits-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let text = common::shipped_plan_text();
    let plan = dir.join("strict.toml");
    std::fs::write(&plan, format!("{text}\n[limits]\ncontact_n = 5.0\n")).unwrap();
    let err = refused_run(&dir, plan.to_str().unwrap(), "12", "udp://127.0.0.1:9");
    assert!(
        err.contains("session 12: pad force passed at T") && err.contains("not sent to the rig"),
        "{err}"
    );
    assert!(
        !err.contains("plan run: session"),
        "nothing was started: {err}"
    );
    // A hold too short to probe the torso in (2 s: the probe needs 2 s, 1 s to stop, and the
    // reading's 0.5 s) is refused with --probe, before anything is sent.
    let short = dir.join("short.toml");
    std::fs::write(&short, text.replace("hold_s = 5.0", "hold_s = 2.0")).unwrap();
    let out = common::scolio_in(
        &[
            "plan",
            "run",
            short.to_str().unwrap(),
            "--session",
            "1",
            "--probe",
            "--rig",
            "udp://127.0.0.1:9",
            "--insecure-v1",
        ],
        &dir,
    );
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains("too short to probe the torso") && err.contains("not sent to the rig"),
        "{err}"
    );
}

/// A session the host's contact guard interrupts (here a guard at 5 N, where the shipped plan's
/// last session presses up to 10 N) ends with an error naming the guard, not with a "delivery"
/// read off a rig that was sent back to rest. The mechanism is `run_session`'s check of
/// `LiveShared::contact_limit_at`: without it the session ran on and reported the retreat's
/// rings as achieved (checked once).
#[test]
fn a_session_the_contact_guard_interrupts_is_an_error_not_a_delivery() {
    use scolio_studio::rig::host::{ContactAction, LiveOptions};
    let (_, plan) = load_plan(std::path::Path::new("assets/plans/shipped_25deg.toml")).unwrap();
    let moves = scolio_studio::plan::check::resolve_moves(&plan).unwrap();
    let ex = &plan.machine;
    let targets = scolio_studio::plan::sgp_targets(ex, &plan.torso, &moves, 1.0);
    let machine = RigMachine {
        exoskeleton: ex.clone(),
        torso: plan.torso.clone(),
    };
    let times = SessionTimes {
        ramp_s: 1.0,
        hold_s: 1.0,
        release_s: 1.0,
        probe: false,
    };
    let (live, emulator) = paired(
        RigSim::with_machine(1, machine.clone()),
        machine.clone(),
        4.0,
    );
    live.set_options(LiveOptions {
        contact_limit_n: 5.0,
        on_contact_limit: ContactAction::Retreat,
    })
    .unwrap();
    live.set_coupling(true);
    let offsets = targets_to(&machine, &targets, times.ramp_s);
    let err = run_session(&live, ControllerId::Mraic, &offsets, times, |_| Ok(())).unwrap_err();
    drop(live);
    let _ = emulator.join();
    assert!(err.contains("contact guard"), "{err}");
}
