//! The software rig: its watchdog, emergency stop, sensor quantisation and calibration, gains
//! refused whole, and the emulator on loopback with and without injected link faults.

use scolio_studio::rig::calibration::Calibration;
use scolio_studio::rig::emulator::{
    LinkFaults, RAMP_US, RigSim, TICK_US, WATCHDOG_US, gain_names, run,
};
use scolio_studio::rig::link::LinkStats;
use scolio_studio::rig::protocol::{
    ControllerId, GAIN_SLOTS, Gains, MAX_DATAGRAM, Message, Payload, SetPoint, Target, encode,
    status,
};
use std::path::Path;

fn setpoint(seq: u32, controller: ControllerId, sgp2: [f32; 6]) -> Message {
    let rest = Target {
        pose: [0.0; 6],
        duration_s: 1.0,
    };
    Message {
        sequence: seq,
        timestamp_us: 0,
        payload: Payload::SetPoint(SetPoint {
            enable: true,
            controller,
            targets: [
                rest,
                Target {
                    pose: sgp2,
                    duration_s: 1.0,
                },
                rest,
            ],
        }),
    }
}

fn max_force(rig: &RigSim) -> f64 {
    rig.actuator_forces()
        .iter()
        .fold(0.0, |m, f| m.max(f.abs()))
}

#[test]
fn the_watchdog_ramps_the_actuators_to_zero_within_60_ms_of_the_last_command() {
    let mut rig = RigSim::new(1);
    rig.apply(&setpoint(1, ControllerId::Ic, [0.0; 6])).unwrap();
    let mut tripped_at = None;
    let mut zero_at = None;
    for _ in 0..100 {
        let t = rig.tick();
        if t.status & status::WATCHDOG_TRIPPED != 0 {
            tripped_at.get_or_insert(rig.now_us - TICK_US);
        }
        if tripped_at.is_some() && max_force(&rig) == 0.0 {
            zero_at.get_or_insert(rig.now_us - TICK_US);
        }
        if tripped_at.is_none() {
            // Holding the platform against gravity takes force until the watchdog trips.
            assert!(max_force(&rig) > 0.1, "at {} us", rig.now_us);
        }
    }
    let tripped = tripped_at.expect("the watchdog trips");
    let zero = zero_at.expect("the forces reach zero");
    eprintln!("watchdog tripped at {tripped} us, zero force at {zero} us");
    assert!(
        (WATCHDOG_US..=WATCHDOG_US + TICK_US).contains(&tripped),
        "{tripped}"
    );
    assert!(zero <= tripped + RAMP_US && zero <= 60_000, "{zero}");
    // A heartbeat alone does not re-arm it (the trip latches); a set-point does.
    rig.apply(&Message {
        sequence: 2,
        timestamp_us: 0,
        payload: Payload::Heartbeat,
    })
    .unwrap();
    assert_ne!(rig.tick().status & status::WATCHDOG_TRIPPED, 0);
    assert_eq!(max_force(&rig), 0.0);
    rig.apply(&setpoint(3, ControllerId::Ic, [0.0; 6])).unwrap();
    assert_eq!(rig.tick().status & status::WATCHDOG_TRIPPED, 0);
    assert!(max_force(&rig) > 0.1);
}

#[test]
fn an_emergency_stop_takes_effect_at_the_next_tick() {
    let mut rig = RigSim::new(1);
    rig.apply(&setpoint(1, ControllerId::Mraic, [0.0; 6]))
        .unwrap();
    for _ in 0..20 {
        rig.tick();
    }
    assert!(max_force(&rig) > 0.1);
    rig.apply(&Message {
        sequence: 2,
        timestamp_us: 0,
        payload: Payload::EmergencyStop { reason: 0 },
    })
    .unwrap();
    let t = rig.tick();
    assert_eq!(max_force(&rig), 0.0);
    assert_ne!(t.status & status::EMERGENCY_STOP, 0);
    assert_eq!(t.status & status::ENABLED, 0);
    // Only an explicit enable clears it.
    rig.apply(&Message {
        sequence: 3,
        timestamp_us: 0,
        payload: Payload::Heartbeat,
    })
    .unwrap();
    assert_ne!(rig.tick().status & status::EMERGENCY_STOP, 0);
}

#[test]
fn strokes_are_quantised_as_a_12_bit_adc_and_forces_through_the_fsr_curve() {
    let mut rig = RigSim::new(1);
    rig.apply(&setpoint(
        1,
        ControllerId::Mraic,
        [-0.01, -0.02, 0.01, 0.0, 0.0, 0.0],
    ))
    .unwrap();
    let lsb = 50.0 / 4095.0;
    let mut contact_seen = false;
    for k in 0..1500 {
        if k % 20 == 0 {
            rig.apply(&Message {
                sequence: 2 + k,
                timestamp_us: 0,
                payload: Payload::Heartbeat,
            })
            .unwrap();
        }
        let t = rig.tick();
        for ch in 0..18 {
            let err = (t.stroke_mm[ch] as f64 - rig.true_stroke_mm[ch]).abs();
            assert!(err <= 0.5 * lsb + 1e-4, "channel {ch}: {err} mm");
            assert_eq!(
                t.stroke_mm[ch] as f64,
                rig.calibration.stroke_mm(ch, t.adc_counts[ch]) as f32 as f64
            );
        }
        contact_seen |= t.contact_n[6..12].iter().any(|f| *f > 0.5);
    }
    assert!(
        contact_seen,
        "SGP2 reaches run B's plane on the way to its target"
    );
    // The platform moved towards the target: the rig's own record of SGP2's pose.
    let q = rig.truth[1].position;
    let q0 = scolio_studio::model::trajectory::PAPER_Q0;
    assert!((q.y - q0[1] + 0.02).abs() < 0.003, "y {}", q.y - q0[1]);
}

#[test]
fn the_calibration_round_trips_and_bad_files_are_refused_with_the_key() {
    let c = Calibration::shipped();
    for mm in [0.0, 0.3, 12.5, 49.99] {
        let counts = c.stroke_counts(0, mm);
        assert!((c.stroke_mm(0, counts) - mm).abs() <= 0.5 * c.mm_per_count[0] + 1e-12);
    }
    for f in [0.0, 0.5, 3.0, 20.0, 55.0] {
        let back = c.fsr_n(c.fsr_counts_of(f)).unwrap();
        // One count of the steepest segment of the table.
        assert!((back - f).abs() < 0.05, "{f} N -> {back} N");
    }
    assert_eq!(c.fsr_n(4095), Some(80.0));
    let bad = Calibration::parse(
        "[potentiometers]\nbits = 12\nzero_counts = [0.0, 1.0]\nmm_per_count = [0.01]\n[fsr]\ncounts = [0.0, 1.0]\nforce_n = [0.0, 1.0]\n",
        Path::new("cal.toml"),
    )
    .unwrap_err();
    assert!(
        bad.contains("cal.toml") && bad.contains("zero_counts"),
        "{bad}"
    );
    let bad = Calibration::parse(
        "[potentiometers]\nbits = 12\nzero_counts = [0.0]\nmm_per_count = [0.01]\n[fsr]\ncounts = [0.0, 5.0, 2.0]\nforce_n = [0.0, 1.0, 2.0]\n",
        Path::new("cal.toml"),
    )
    .unwrap_err();
    assert!(bad.contains("[fsr]"), "{bad}");
}

#[test]
fn gains_out_of_range_are_refused_whole() {
    let mut rig = RigSim::new(1);
    let names = gain_names(ControllerId::Ic);
    assert_eq!(&names[..3], ["md_x", "md_y", "md_z"]);
    let mut values = [0.0f32; GAIN_SLOTS];
    values[0..6].fill(2.0);
    values[6..12].fill(400.0);
    values[12..18].fill(40000.0);
    values[12] = -1.0;
    let msg = |values| Message {
        sequence: 1,
        timestamp_us: 0,
        payload: Payload::Gains(Gains {
            sgp: 2,
            controller: ControllerId::Ic,
            values,
        }),
    };
    let err = rig.apply(&msg(values)).unwrap_err();
    assert!(err.contains("kd_x"), "{err}");
    values[12] = 30000.0;
    rig.apply(&msg(values)).unwrap();
}

/// Host side of a loopback run: send set-points every 10 ms, count telemetry.
fn loopback(
    faults: LinkFaults,
    seconds: f64,
) -> (LinkStats, scolio_studio::rig::emulator::EmulatorReport) {
    let rig_socket = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let host = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let rig_addr = rig_socket.local_addr().unwrap();
    let host_addr = host.local_addr().unwrap();
    let emulator = std::thread::spawn(move || {
        let mut rig = RigSim::new(3);
        run(&rig_socket, host_addr, &mut rig, faults, seconds).unwrap()
    });
    host.set_read_timeout(Some(std::time::Duration::from_millis(2)))
        .unwrap();
    let mut stats = LinkStats::default();
    let mut buf = [0u8; 2048];
    let mut out = [0u8; MAX_DATAGRAM];
    let start = std::time::Instant::now();
    let mut seq = 0;
    let mut next_cmd = start;
    while start.elapsed().as_secs_f64() < seconds + 0.3 {
        if std::time::Instant::now() >= next_cmd && start.elapsed().as_secs_f64() < seconds {
            seq += 1;
            let n = encode(&setpoint(seq, ControllerId::Mraic, [0.0; 6]), &mut out);
            host.send_to(&out[..n], rig_addr).unwrap();
            next_cmd += std::time::Duration::from_millis(10);
        }
        if let Ok((n, from)) = host.recv_from(&mut buf) {
            let _ = stats.receive(&buf[..n], from == rig_addr);
        }
    }
    (stats, emulator.join().unwrap())
}

#[test]
fn on_loopback_every_tick_arrives_and_injected_faults_are_counted_as_injected() {
    let (clean, report) = loopback(LinkFaults::default(), 0.5);
    eprintln!("clean: {clean:?}\nrig: {report:?}");
    assert_eq!(report.ticks, 500);
    assert_eq!(clean.accepted, report.sent);
    assert_eq!(
        clean.lost + clean.reordered + clean.duplicates + clean.malformed(),
        0
    );
    assert!(report.commands >= 40, "the rig got the host's set-points");
    assert_eq!(
        clean.last_status.map(|s| s & status::WATCHDOG_TRIPPED),
        Some(0)
    );

    let faults = LinkFaults {
        loss: 0.1,
        reorder: 0.03,
        duplicate: 0.03,
        delay_us: 0,
    };
    let (noisy, report) = loopback(faults, 0.5);
    eprintln!("faults: {noisy:?}\nrig: {report:?}");
    assert_eq!(noisy.duplicates, report.duplicated);
    // A datagram held back at the very end may never be sent: it then counts as lost.
    assert!(noisy.reordered + 1 >= report.reordered && noisy.reordered <= report.reordered);
    assert!(noisy.lost >= report.dropped && noisy.lost <= report.dropped + 1);
    assert!(report.dropped > 20, "{report:?}");
}

#[test]
fn a_live_session_on_loopback_sees_what_the_rig_did_and_the_host_clamps_its_commands() {
    use scolio_studio::rig::host::{clamp_target, run_live_on};
    let rig_socket = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let host = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let (rig_addr, host_addr) = (rig_socket.local_addr().unwrap(), host.local_addr().unwrap());
    let seconds = 5.0;
    let emulator = std::thread::spawn(move || {
        let mut rig = RigSim::new(3);
        rig.log.reserve(6000);
        let report = run(
            &rig_socket,
            host_addr,
            &mut rig,
            LinkFaults::default(),
            seconds + 0.2,
        )
        .unwrap();
        (report, rig.log)
    });
    // Run B's motion for SGP2, and an out-of-envelope target for SGP3 that the host clamps.
    let targets = [
        Target {
            pose: [0.0; 6],
            duration_s: 1.0,
        },
        Target {
            pose: [-0.01, -0.02, 0.01, 0.0, 0.0, 0.0],
            duration_s: 1.0,
        },
        Target {
            pose: [0.2, 0.0, 0.0, 0.0, 0.0, 1.0],
            duration_s: 1.0,
        },
    ];
    assert_eq!(clamp_target(&targets[2]).pose[0], 0.05);
    assert_eq!(clamp_target(&targets[2]).pose[5], 20f32.to_radians());
    let live = run_live_on(&host, rig_addr, ControllerId::Mraic, targets, seconds).unwrap();
    let (report, log) = emulator.join().unwrap();
    eprintln!(
        "rig {report:?}\nhost {:?}, set-points sent again after a watchdog trip: {}",
        live.stats, live.rearms
    );
    // Loopback UDP loses nothing unless the host's socket buffer overflows while the machine is
    // starved (several real-time tests share two cores): every datagram is accounted for, and
    // nearly all arrive.
    let s = &live.stats;
    assert_eq!(s.reordered + s.malformed() + s.duplicates, 0, "{s:?}");
    let span = u64::from(s.last_sequence.unwrap());
    assert!(span - (s.accepted + s.lost) <= 50, "{s:?}");
    assert!(s.lost * 50 < s.accepted, "{s:?}");
    assert!(live.samples.len() >= 4900, "{} samples", live.samples.len());
    assert_eq!(live.fk_failures, 0);
    // Poses from the strokes match the rig's own log at the same timestamps, within what the
    // 12-bit quantisation of the strokes allows.
    let (mut dp, mut da) = (0.0f64, 0.0f64);
    for s in &live.samples {
        let t_us = (s.t * 1e6).round() as u64;
        let Ok(k) = log.binary_search_by_key(&t_us, |e| e.0) else {
            panic!("no rig log at {t_us} us");
        };
        let truth = log[k].1;
        let pose = scolio_studio::model::pose::Pose::from_xyz_angles(&s.chi);
        dp = dp.max((pose.position - truth.position).norm());
        da = da.max((pose.rotation.inverse() * truth.rotation).angle());
    }
    eprintln!(
        "max pose error: {:.4} mm, {:.4} deg",
        dp * 1e3,
        da.to_degrees()
    );
    assert!(dp < 5e-5 && da < 2e-4, "{dp} m, {da} rad");
    // SGP2 went where it was sent (up to run B's plane). The rig's clock and the host's are not
    // the same: the rig may trip its watchdog once the host has stopped, or before its first
    // command, and then holds (lead screws do not back-drive), so only the motion is checked.
    let q0 = scolio_studio::model::trajectory::PAPER_Q0;
    let reached = live
        .samples
        .iter()
        .map(|s| s.chi[1] - q0[1])
        .fold(0.0f64, f64::min);
    assert!(
        reached < -0.017 && reached > -0.023,
        "y reached {reached} m"
    );
    // Arrival to updated state: p99 under 500 us (measured here in the debug build).
    let mut p = live.processing_us.clone();
    p.sort_by(f64::total_cmp);
    let p99 = p[(p.len() * 99) / 100];
    eprintln!(
        "datagram to state: median {:.1} us, p99 {p99:.1} us",
        p[p.len() / 2]
    );
}
