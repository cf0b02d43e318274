//! The studio's real UI code driven in egui_kittest's harness (no window, no GPU), its state
//! against the model, and the real window under Xvfb with lavapipe (`--screenshot`).
#![cfg(feature = "studio")]

use egui::accesskit::Role;
use egui_kittest::Harness;
use egui_kittest::kittest::Queryable;
use scolio_studio::studio::state::{Study, Transport, plan_at, safety};
use scolio_studio::studio::{PlotKind, StudioApp, plot_series};
use std::time::Duration;

/// A studio on run B (one SGP) with `controller`.
fn app(controller: &str) -> StudioApp {
    let mut study = Study::default();
    study.run.run = "B".into();
    study.run.controller = controller.into();
    let mut app = StudioApp::new(study, egui::Context::default());
    assert!(
        app.wait_for_run(Duration::from_secs(60)),
        "the first run arrives"
    );
    app
}

fn harness(app: StudioApp) -> Harness<'static, StudioApp> {
    Harness::builder()
        .with_size(egui::vec2(1600.0, 1000.0))
        .build_ui_state(|ui, app: &mut StudioApp| app.show(ui), app)
}

/// The samples of the run shown (one SGP's).
fn shown_samples(app: &StudioApp) -> &[scolio_studio::sim::closed_loop::Sample] {
    &app.shown
        .outcome
        .as_ref()
        .expect("a run is shown")
        .result
        .samples
}

/// The name of the run shown (which SGP's view of a machine run).
fn shown_name(app: &StudioApp) -> &str {
    &app.shown
        .outcome
        .as_ref()
        .expect("a run is shown")
        .scenario
        .name
}

fn last_e_x(app: &StudioApp) -> f64 {
    app.shown
        .outcome
        .as_ref()
        .unwrap()
        .result
        .samples
        .last()
        .unwrap()
        .e[0]
}

mod common;

/// The tests' pairing key as a key file, for a study's `[live] key`.
fn live_key() -> String {
    let dir = std::env::temp_dir().join(format!("scolio-studio-key-{}", std::process::id()));
    let path = dir.join("rig.key");
    if !path.exists() {
        common::test_key_file(&dir);
    }
    path.display().to_string()
}

#[test]
fn moving_a_gain_slider_reruns_the_simulation_and_changes_the_plots() {
    let mut h = harness(app("ic"));
    h.run();
    let before_e = last_e_x(h.state());
    let before_plot = plot_series(
        h.state().shown.outcome.as_ref().unwrap(),
        PlotKind::Kalman,
        0,
    );
    h.get_by_role_and_label(Role::Slider, "kd_x")
        .set_value_accesskit(10_000.0);
    // The run is queued and the window keeps drawing (a spinner) while it runs.
    h.step();
    h.step();
    assert_eq!(h.state().study.gains.get("kd_x"), Some(&10_000.0));
    assert!(h.state_mut().wait_for_run(Duration::from_secs(60)));
    h.run();
    let o = h.state().shown.outcome.as_ref().unwrap();
    eprintln!(
        "gain change to updated run: {:.1} ms",
        h.state().shown.latency_ms.unwrap()
    );
    assert_eq!(o.desired.kd[0], 10_000.0, "the run used the new gain");
    let after_e = last_e_x(h.state());
    // A softer Kd along x leaves a larger steady error against the plane (the run holds at the
    // plane in x): the controller's own law, not a copy of the old run.
    assert!((after_e - before_e).abs() > 1e-6, "{before_e} vs {after_e}");
    let after_plot = plot_series(o, PlotKind::Kalman, 0);
    assert_ne!(
        before_plot, after_plot,
        "the plotted data follow the new run"
    );
}

#[test]
fn scrubbing_the_timeline_moves_the_rings() {
    let mut h = harness(app("mraic"));
    h.run();
    let at0 = h.state().shown.scene.as_ref().unwrap().at(0.0).rings[2];
    h.get_by_role_and_label(Role::Slider, "time (s)")
        .set_value_accesskit(1.5);
    h.run();
    let t = h.state().transport.t;
    assert!((t - 1.5).abs() < 1e-9, "{t}");
    let scene = h.state().shown.scene.as_ref().unwrap();
    let now = scene.at(t).rings[2];
    let moved = (now.position - at0.position).norm();
    // Run B moves T7's ring by [-10, -20, 10] mm: at 1.5 s it has arrived (up to the plane).
    assert!(moved > 0.015 && moved < 0.03, "{moved}");
    // And the plan follows the scrubbed time.
    let p = h.state().patient.clone().unwrap();
    let plan = plan_at(&p, scene.at(0.0), scene.at(t));
    let t7 = plan.moves.iter().find(|m| m.level == "T7").unwrap();
    assert!(t7.coronal_mm.abs() > 5.0, "{t7:?}");
}

#[test]
fn an_invalid_typed_gain_is_refused_where_it_is_typed_and_nothing_runs() {
    let mut h = harness(app("ic"));
    h.run();
    let before = h.state().worker.shown;
    for (typed, why) in [("-5", "outside"), ("abc", "not a number")] {
        h.get_by_label("kd_x value").focus();
        h.run();
        h.get_by_label("kd_x value").set_text_value_accesskit(typed);
        h.run();
        h.key_press(egui::Key::Enter);
        h.run();
        let refused = h.state().gains.refused.get("kd_x").cloned();
        assert!(
            refused.as_deref().is_some_and(|r| r.contains(why)),
            "{typed}: {refused:?}"
        );
        assert!(!h.state().study.gains.contains_key("kd_x"));
        assert!(!h.state().worker.busy(), "no run was queued");
        assert_eq!(h.state().worker.shown, before);
    }
    // The API refuses the same way, naming the range.
    let err = h.state_mut().set_gain("kd_x", 1e12).unwrap_err();
    assert!(err.contains("kd_x") && err.contains("outside"), "{err}");
}

#[test]
fn a_study_saves_and_opens_to_the_same_run_and_bad_files_name_the_problem() {
    let mut study = Study::default();
    study.run.run = "C".into();
    study.run.controller = "ic".into();
    study.gains.insert("kd_y".into(), 20_000.0);
    let dir = std::env::temp_dir().join(format!("scolio-study-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("s.toml");
    study.save(&path).unwrap();
    assert_eq!(Study::load(&path).unwrap(), study);
    std::fs::write(&path, "[run]\nrun = \"Q\"\ncontroller = \"ic\"\n").unwrap();
    let err = Study::load(&path).unwrap_err();
    assert!(err.contains("s.toml"), "{err}");
    let text = study.to_toml().replace("noise_scale", "noise_scael");
    let err = Study::parse(&text, &path).unwrap_err();
    assert!(err.contains("noise_scael"), "{err}");
    // The live rig's addresses: udp://HOST:PORT or HOST:PORT; anything else is refused naming
    // the table, the key and the value.
    assert!(study.to_toml().contains("udp://127.0.0.1:9870"));
    let mut live = study.live.clone();
    live.rig = "127.0.0.1:9000".into();
    assert_eq!(live.addresses().unwrap().1.port(), 9000);
    let text = study
        .to_toml()
        .replace("udp://127.0.0.1:9870", "udp://rig.local");
    let err = Study::parse(&text, &path).unwrap_err();
    assert!(
        err.contains("[live]") && err.contains("rig \"udp://rig.local\""),
        "{err}"
    );
    // The rings' fixed impedance is a machine controller: run M asks for it, a run of one SGP
    // is refused naming it.
    let mut rings = study.clone();
    rings.run.controller = "ic-rings".into();
    let err = rings.request().unwrap_err();
    assert!(err.contains("ic-rings") && err.contains("run M"), "{err}");
    rings.run.run = "M".into();
    rings.gains.clear();
    assert_eq!(
        rings.machine_request().unwrap().0.settings.design,
        scolio_studio::sim::machine_runs::MachineDesign::Rings
    );
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn safety_indicators_agree_with_the_run() {
    let mut study = Study::default();
    study.run.run = "C".into();
    study.run.controller = "ic".into();
    let mut a = StudioApp::new(study, egui::Context::default());
    assert!(a.wait_for_run(Duration::from_secs(60)));
    let o = a.shown.outcome.as_ref().unwrap();
    let [stroke, force, contact] = safety(o);
    // Run C as published passes the 70 N limit and stops there (docs/results.md).
    assert_eq!(contact.reached_at, o.result.contact_limit_first_s);
    assert!(
        contact.reached_at.is_some() && contact.peak >= 70.0,
        "{contact:?}"
    );
    let peak_tau = o
        .result
        .samples
        .iter()
        .flat_map(|s| s.tau)
        .fold(0.0f64, |m, f| m.max(f.abs()));
    assert_eq!(force.peak, peak_tau);
    assert!(stroke.peak < stroke.allowed && stroke.reached_at.is_none());
}

#[test]
fn the_transport_plays_loops_and_steps() {
    let mut t = Transport {
        playing: true,
        speed: 2.0,
        ..Transport::default()
    };
    t.advance(0.5, 2.0);
    assert!((t.t - 1.0).abs() < 1e-12);
    t.advance(0.75, 2.0);
    assert!((t.t - 0.5).abs() < 1e-12, "looped: {}", t.t);
    t.looping = false;
    t.advance(5.0, 2.0);
    assert_eq!((t.t, t.playing), (2.0, false));
    t.step(-1.0, 1e-3, 2.0);
    assert!((t.t - 1.999).abs() < 1e-12);
}

#[test]
fn the_studio_window_renders_real_frames_under_xvfb() {
    let (skin, ring, saved) = window_screenshot("studio", &[]);
    assert!(saved.is_empty(), "no live session, nothing saved");
    assert!(skin > 0.3, "the torso is in view: {skin}");
    assert!(ring > 0.02, "the rings are in view: {ring}");
}

/// The software rig on loopback for `seconds`, sending to a free port the studio binds: (that
/// port's address, the rig's, the rig's thread).
fn software_rig(
    seed: u64,
    seconds: f64,
) -> (
    std::net::SocketAddr,
    std::net::SocketAddr,
    std::thread::JoinHandle<
        std::io::Result<(
            scolio_studio::rig::emulator::EmulatorReport,
            scolio_studio::rig::emulator::RigSim,
        )>,
    >,
) {
    use scolio_studio::rig::emulator::{LinkFaults, RigSim, spawn};
    let host_addr = std::net::UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap();
    let rig_socket = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let rig_addr = rig_socket.local_addr().unwrap();
    let rig = spawn(
        rig_socket,
        host_addr,
        common::test_security(),
        RigSim::new(seed),
        LinkFaults::default(),
        seconds,
    );
    (host_addr, rig_addr, rig)
}

#[test]
fn the_studio_window_renders_the_live_rig_under_xvfb() {
    // Long enough for the window to start and draw (it is not waited for).
    let (host_addr, rig_addr, _rig) = software_rig(2, 60.0);
    let bind = format!("udp://{host_addr}");
    let rig = format!("udp://{rig_addr}");
    let key = common::test_key_file(
        &std::env::temp_dir().join(format!("scolio-live-key-{}", std::process::id())),
    );
    let key = key.display().to_string();
    let (skin, ring, saved) = window_screenshot(
        "live",
        &["--live", "--bind", &bind, "--rig", &rig, "--key", &key],
    );
    assert!(skin > 0.3, "the torso is in view: {skin}");
    assert!(ring > 0.02, "the rings are in view: {ring}");
    // Closing the window ended the session and saved it.
    assert_eq!(saved.len(), 1, "{saved:?}");
    assert!(saved[0].lines().count() > 2, "a header and samples");
}

/// The real window under Xvfb with these arguments, its screenshot taken 3 frames after the
/// first scene: the fractions of skin and ring pixels in the middle of the window, and the live
/// sessions it saved (the files' contents).
fn window_screenshot(name: &str, args: &[&str]) -> (f64, f64, Vec<String>) {
    let dir = std::env::temp_dir().join(format!("scolio-shot-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let shot = dir.join("studio.png");
    let out = std::process::Command::new("xvfb-run")
        .args(["-a", "-s", "-screen 0 1600x1000x24"])
        .arg(env!("CARGO_BIN_EXE_scolio"))
        .args(["studio", "--exit-after-frames", "3", "--screenshot"])
        .arg(&shot)
        .args(args)
        .current_dir(&dir)
        // Run outside the repository, the studio finds the shipped patient through SCOLIO_HOME
        // (io::shipped), as an installed binary would.
        .env("SCOLIO_HOME", env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("xvfb-run (Debian package xvfb) runs the studio without a display");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    let decoder = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(&shot).unwrap()));
    let mut reader = decoder.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size().unwrap()];
    let info = reader.next_frame(&mut buf).unwrap();
    assert_eq!((info.width, info.height), (1600, 1000));
    // The 3D view fills the middle of the window: skin and ring pixels must be there, in the
    // proportions of the patient in view (the panels are grey and dark).
    let (w, h) = (info.width as usize, info.height as usize);
    let (mut skin, mut ring, mut n) = (0, 0, 0);
    for y in h / 5..h / 2 {
        for x in 2 * w / 5..3 * w / 5 {
            let p = &buf[4 * (y * w + x)..4 * (y * w + x) + 3];
            let (r, b) = (p[0] as i32, p[2] as i32);
            skin += (r > b + 20) as usize;
            ring += (b > r + 20) as usize;
            n += 1;
        }
    }
    let (skin, ring) = (skin as f64 / n as f64, ring as f64 / n as f64);
    eprintln!("{name}: centre of the window: skin {skin:.3}, ring {ring:.3}");
    // Each session's log folder: its telemetry.
    let saved = std::fs::read_dir(dir.join("live-sessions"))
        .map(|d| {
            d.map(|e| std::fs::read_to_string(e.unwrap().path().join("telemetry.csv")).unwrap())
                .collect()
        })
        .unwrap_or_default();
    std::fs::remove_dir_all(&dir).ok();
    (skin, ring, saved)
}

#[test]
fn clicking_where_a_limb_is_drawn_picks_that_limb_and_empty_space_picks_nothing() {
    use scolio_studio::render::draw;
    use scolio_studio::studio::viewport::{Picked, pick, pick_meshes};
    let a = app("mraic");
    let scene = a.shown.scene.as_ref().unwrap();
    let frame = scene.at(1.0);
    let camera = draw::default_camera(&scene.statics);
    let rings = pick_meshes(scene);
    let size = egui::vec2(800.0, 600.0);
    let vp = camera.view_projection(size.x / size.y);
    let mut own = 0;
    for k in 0..3 {
        for i in 0..6 {
            let l = &frame.limbs[k][i];
            let mid = draw::v3(&(0.5 * (l.base + l.platform)));
            let c = vp * mid.extend(1.0);
            let ndc = c.truncate() / c.w;
            let px = egui::vec2((ndc.x + 1.0) * 0.5 * size.x, (1.0 - ndc.y) * 0.5 * size.y);
            match pick(&rings, frame, &camera, px, size) {
                Some(Picked::Limb(pk, pi)) if (pk, pi) == (k, i) => own += 1,
                // Something nearer the eye covers it there: a ring, a pad or another limb.
                Some(_) => {}
                None => panic!("nothing picked over SGP{} limb {}", k + 1, i + 1),
            }
        }
    }
    assert!(
        own >= 12,
        "only {own} of 18 limbs picked at their own midpoint"
    );
    assert_eq!(
        pick(&rings, frame, &camera, egui::vec2(2.0, 2.0), size),
        None
    );
}

/// Step the harness (drawing the real UI) until `done` or `timeout`.
fn step_until(
    h: &mut Harness<'static, StudioApp>,
    timeout: Duration,
    done: impl Fn(&StudioApp) -> bool,
) -> bool {
    let start = std::time::Instant::now();
    while start.elapsed() < timeout {
        h.step();
        if done(h.state()) {
            return true;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    false
}

fn live_status(app: &StudioApp) -> u8 {
    app.live
        .view
        .as_ref()
        .and_then(|l| l.snapshot.as_ref())
        .and_then(|s| s.stats.last_status)
        .unwrap_or(0)
}

#[test]
fn the_studio_shows_the_live_rig_and_drives_it_within_the_envelope() {
    use scolio_studio::rig::protocol::status;
    let mut study = Study::default();
    // The plan targets of run B (SGP2 moving), as the rig runs SGP2.
    study.run.run = "B".into();
    study.run.controller = "ic".into();
    let mut app = StudioApp::new(study, egui::Context::default());
    assert!(app.wait_for_run(Duration::from_secs(60)));
    // The rig emulator on loopback, started once the studio is ready (its clock runs from
    // here: on a loaded machine the first simulation alone can take seconds); the studio
    // binds the port the rig sends to.
    // 15 s: the steps below take up to 11 s where 17 other studio tests share two cores, and a
    // rig that has ended refuses the set-point (8 s failed there once).
    let (host_addr, rig_addr, emulator) = software_rig(5, 15.0);
    app.study.live.bind = host_addr.to_string();
    app.study.live.rig = rig_addr.to_string();
    app.study.live.key = Some(live_key());
    let save_dir = std::env::temp_dir().join(format!("scolio-live-{}", std::process::id()));
    app.live.save_dir = Some(save_dir.clone());
    let mut h = harness(app);
    h.run();
    h.get_by_label("live rig").click();
    h.run();
    h.get_by_label("Connect").click();
    assert!(
        step_until(&mut h, Duration::from_secs(3), |a| a.shown.scene.is_some()),
        "telemetry arrives: {}",
        h.state().top.message
    );
    // The link panel streams at the rig's rate, all three SGPs and the pads are in the scene.
    assert!(step_until(&mut h, Duration::from_secs(3), |a| {
        a.live
            .view
            .as_ref()
            .and_then(|l| l.snapshot.as_ref())
            .is_some_and(|s| s.rate_hz() > 500.0)
    }));
    h.get_by_label("streaming");
    h.get_by_label("message rate");
    let frame = h.state().shown.scene.as_ref().unwrap().frames()[0].clone();
    assert!(frame.pads.iter().flatten().all(|p| p.force.is_some()));
    assert!(frame.limbs.iter().flatten().all(|l| l.force.is_some()));
    // Targets from the plan (run B's motion for SGP2), an out-of-envelope one typed for SGP3,
    // then enable: the rig moves the T7 ring, and the SGP3 target is sent clamped.
    h.get_by_label("targets from the plan").click();
    h.step();
    h.state_mut().live.view.as_mut().unwrap().control.targets[2] = [0.0, 0.0, 0.0, 0.0, 0.0, 35.0];
    // The click is re-made (up to 3 times) when the frame after it sent nothing: twice on
    // 2026-12-22, under scripts/test's load, the frame after the click had no set-point and no
    // message, the cause not found. Each click is a whole set-point; the claims below are on
    // the one sent.
    for _ in 0..3 {
        h.get_by_label("Enable and send").click();
        h.step();
        if h.state().live.view.as_ref().unwrap().control.sent.is_some() {
            break;
        }
        h.step();
    }
    let control = &h.state().live.view.as_ref().unwrap().control;
    let sent = control.sent.unwrap_or_else(|| {
        panic!(
            "nothing sent: {} (the studio: {})",
            control.message,
            h.state().top.message
        )
    });
    assert!(sent.enable);
    assert!(sent.targets[2].pose[5] <= 20f32.to_radians() + 1e-6);
    assert!(
        h.state()
            .live
            .view
            .as_ref()
            .unwrap()
            .control
            .message
            .contains("SGP3 clamped"),
        "{}",
        h.state().live.view.as_ref().unwrap().control.message
    );
    let t7_start = frame.rings[2].position;
    // The rig runs in real time beside the other studio tests (17 on two cores under
    // scripts/test): 3 s once did not see the 1 s move through; the rig runs 15 s.
    assert!(step_until(&mut h, Duration::from_secs(8), |a| {
        let s = a.shown.scene.as_ref().unwrap();
        (s.at(s.duration()).rings[2].position - t7_start).norm() > 0.012
    }));
    assert!(live_status(h.state()) & status::ENABLED != 0);
    // A gain through the same widgets as a simulation's: sent to the rig's SGP2; a value the
    // controller refuses is not sent and says why.
    h.get_by_role_and_label(Role::Slider, "kd_x")
        .set_value_accesskit(30_000.0);
    h.step();
    h.step();
    let c = &h.state().live.view.as_ref().unwrap().control;
    assert_eq!(c.gains[1][0].get("kd_x"), Some(&30_000.0), "{}", c.message);
    assert!(c.message.contains("gains of SGP2 sent"));
    // The Kalman plot's desired impedance follows the rig's SGP2 IC.
    assert_eq!(
        h.state().shown.outcome.as_ref().unwrap().desired.kd[0],
        30_000.0
    );
    assert!(h.state_mut().live_gain("kd_x", -5.0).is_err());
    assert_eq!(
        h.state().live.view.as_ref().unwrap().control.gains[1][0].get("kd_x"),
        Some(&30_000.0)
    );
    // The plots follow the chosen SGP (issue 30): SGP3's own history, as long as SGP2's (kept
    // beside it all along), then SGP2's again, whole.
    let sgp2 = shown_samples(h.state()).to_vec();
    h.state_mut().show_sgp(2);
    let o = h.state().shown.outcome.as_ref().unwrap();
    assert!(o.scenario.name.contains("SGP3"), "{}", o.scenario.name);
    assert_eq!(o.result.samples.len(), sgp2.len());
    assert_ne!(
        o.result.samples.last().unwrap().chi,
        sgp2.last().unwrap().chi
    );
    h.step();
    h.state_mut().show_sgp(1);
    let o = h.state().shown.outcome.as_ref().unwrap();
    assert!(o.scenario.name.contains("SGP2"), "{}", o.scenario.name);
    assert!(o.result.samples.len() > sgp2.len() && o.result.samples[..sgp2.len()] == sgp2[..]);
    // The emergency-stop key: the rig reports it and every actuator is at zero force.
    h.key_press(egui::Key::Escape);
    assert!(step_until(&mut h, Duration::from_secs(1), |a| {
        live_status(a) & status::EMERGENCY_STOP != 0
    }));
    assert!(step_until(&mut h, Duration::from_secs(1), |a| {
        let o = a.shown.outcome.as_ref().unwrap();
        o.result
            .samples
            .last()
            .unwrap()
            .tau
            .iter()
            .all(|f| *f == 0.0)
    }));
    // The rig stops sending: the 3D view greys out and says so; the recording stays.
    let (report, _) = emulator.join().unwrap().unwrap();
    assert_eq!(report.refused, 0, "{report:?}");
    assert!(step_until(&mut h, Duration::from_secs(2), |a| {
        a.live.view.as_ref().unwrap().stopped()
    }));
    h.step();
    // Said twice: over the 3D view and in the link panel.
    assert_eq!(
        h.query_all_by_label_contains("the stream stopped").count(),
        2
    );
    let n = shown_samples(h.state()).len();
    assert!(n > 2000, "{n} samples recorded");
    h.get_by_label("Disconnect").click();
    h.step();
    // The session is saved when it ends (nothing is lost by going back to the simulation).
    let saved: Vec<_> = std::fs::read_dir(&save_dir).unwrap().collect();
    assert_eq!(saved.len(), 1);
    let log = saved[0].as_ref().unwrap().path();
    let csv = std::fs::read_to_string(log.join("telemetry.csv")).unwrap();
    assert_eq!(csv.lines().count(), n + 1, "a header and every message");
    // The commands sent are logged too: the set-point of "Enable and send", clamped as sent.
    let commands = std::fs::read_to_string(log.join("commands.csv")).unwrap();
    assert!(
        commands.lines().any(|l| l.contains(",setpoint,1,")),
        "{commands}"
    );
    assert!(h.state().top.message.contains("live session saved to"));
    std::fs::remove_dir_all(&save_dir).unwrap();
    assert_eq!(
        h.query_all_by_label_contains("replaying its recording")
            .count(),
        2
    );
    // The recording scrubs like a simulation.
    h.get_by_role_and_label(Role::Slider, "time (s)")
        .set_value_accesskit(0.5);
    h.step();
    assert!((h.state().transport.t - 0.5).abs() < 1e-9);
}

/// The studio opens on run M of the shipped patient: the whole machine, all three SGPs moving
/// in the scene, the safety panel over all 18 actuators and 18 pads, the plots and the gains of
/// the SGP chosen (SGP2 first), and a gain set for SGP1 re-runs the machine with it: SGP1's
/// controller yields more with a softer Kd (its rms error grows), the others' gains unchanged.
#[test]
fn the_studio_opens_on_run_m_and_tunes_each_sgp_of_the_machine() {
    let mut study = Study::default();
    study.run.controller = "ic".into();
    let mut a = StudioApp::new(study, egui::Context::default());
    assert!(a.wait_for_run(Duration::from_secs(120)), "run M arrives");
    assert!(a.study.is_machine());
    let m = a.shown.machine.as_ref().expect("a machine run is shown");
    assert!(m.result.error.is_none(), "{:?}", m.result.error);
    let scene = a.shown.scene.as_ref().unwrap();
    let (first, last) = (&scene.frames()[0], scene.frames().last().unwrap());
    for k in 1..4 {
        assert!(
            (last.rings[k].position - first.rings[k].position).norm() > 5e-3,
            "ring {k}"
        );
    }
    assert!(shown_name(&a).contains("SGP2"));
    // The safety panel covers the 18 actuators and the 18 pads.
    let limits = a.shown.limits.as_ref().unwrap();
    let peak_tau = m
        .result
        .samples
        .iter()
        .flat_map(|s| s.sgp.iter().flat_map(|x| x.tau))
        .fold(0.0_f64, |p, t| p.max(t.abs()));
    let peak_pad = m
        .result
        .samples
        .iter()
        .flat_map(|s| s.pads.iter().flatten().copied())
        .fold(0.0_f64, |p, f| p.max(f.abs()));
    assert_eq!(limits[1].name, "actuator force (18)");
    assert!((limits[1].peak - peak_tau).abs() < 1e-12);
    assert!((limits[2].peak - peak_pad).abs() < 1e-12 && peak_pad > 1.0);
    // SGP1's view, and its gains.
    a.show_sgp(0);
    assert!(shown_name(&a).contains("SGP1"));
    let rms = |a: &StudioApp| {
        let s = &a.shown.outcome.as_ref().unwrap().result.samples;
        (s.iter().map(|x| x.e[1] * x.e[1]).sum::<f64>() / s.len() as f64).sqrt()
    };
    let before = rms(&a);
    a.set_gain("kd_y", 10_000.0).unwrap();
    assert_eq!(a.study.gains.get("sgp1/kd_y"), Some(&10_000.0));
    assert!(a.set_gain("kd_y", -1.0).is_err(), "out of range is refused");
    assert!(a.wait_for_run(Duration::from_secs(120)));
    let after = rms(&a);
    assert!(
        after > 1.5 * before,
        "SGP1 yields more with Kd_y 10000: {before} -> {after}"
    );
    // The whole UI draws on a machine run.
    let mut h = harness(a);
    h.run();
    assert_eq!(h.state().shown.sgp, 0);
}

#[test]
fn the_treatment_plan_is_edited_checked_in_the_background_and_a_session_played() {
    let mut a = StudioApp::new(Study::default(), egui::Context::default());
    assert!(a.wait_for_run(Duration::from_secs(120)), "run M arrives");
    let mut h = harness(a);
    h.run();
    // The target as a Cobb angle, set on its slider: the plan is re-checked off the UI thread.
    h.get_by_role_and_label(Role::Slider, "target Cobb (deg)")
        .set_value_accesskit(26.0);
    h.step();
    assert!(h.state().plan_editor.checking, "the edit starts a check");
    // Its preview (no closed loops) comes first, then the full check replaces it.
    let until = std::time::Instant::now() + Duration::from_secs(120);
    let mut saw_preview = false;
    while h.state().plan_editor.checking && std::time::Instant::now() < until {
        h.state_mut().plan_editor.poll();
        saw_preview |= h.state().plan_editor.previewing();
        std::thread::sleep(Duration::from_millis(2));
    }
    assert!(saw_preview, "no preview came before the full check");
    assert!(h.state_mut().plan_editor.wait(Duration::from_secs(120)));
    h.run();
    let c = h
        .state()
        .plan_editor
        .check
        .clone()
        .expect("the check arrived");
    assert_eq!(c.depth, scolio_studio::plan::check::Depth::Full);
    assert!(c.sessions.iter().all(|s| s.closed_loop.is_some()));
    assert!(c.feasible, "{:?}", c.first_violation);
    assert!(
        (c.cobb_after_deg - 26.0).abs() < 0.05,
        "{}",
        c.cobb_after_deg
    );
    assert_eq!(c.sessions.len(), 12);
    h.get_by_label("feasible");
    // Play the last session: the machine's closed loop on its trajectory is shown, and the part
    // with the least margin is picked in the 3D view.
    h.get_by_label("play 12").click();
    h.step();
    assert!(h.state().transport.playing, "the session plays");
    assert!(h.state_mut().wait_for_run(Duration::from_secs(120)));
    // Paused, so that the harness settles.
    h.state_mut().transport.playing = false;
    h.run();
    let m = h
        .state()
        .shown
        .machine
        .as_ref()
        .expect("a machine run is shown");
    assert!(
        m.scenario.name.contains("session 12"),
        "{}",
        m.scenario.name
    );
    assert!((m.scenario.duration - 9.0).abs() < 1e-9);
    assert!(h.state().view.picked.is_some());
    // The plan saves and opens again as the same plan.
    let dir = std::env::temp_dir().join(format!("scolio-studio-plan-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("plan.toml");
    h.state_mut().plan_editor.path = path.display().to_string();
    h.get_by_label("Save plan").click();
    h.run();
    let saved = h.state().plan_editor.file.clone();
    let text = std::fs::read_to_string(&path).unwrap();
    let back = scolio_studio::plan::file::parse_plan(&text, &path).unwrap();
    assert_eq!(back.target, saved.target);
    assert_eq!(back.sessions, saved.sessions);
}

#[test]
fn a_violation_names_the_part_the_studio_picks() {
    use scolio_studio::studio::plan_editor::limiting_part;
    use scolio_studio::studio::viewport::Picked;
    assert_eq!(limiting_part("SGP2 limb 3"), Some(Picked::Limb(1, 2)));
    assert_eq!(limiting_part("SGP1 actuator 6"), Some(Picked::Limb(0, 5)));
    assert_eq!(limiting_part("T4 pad 1"), Some(Picked::Pad(2, 0)));
    assert_eq!(limiting_part("SGP3"), Some(Picked::Ring(3)));
    assert_eq!(limiting_part("T9 pad 1"), None);
    assert_eq!(limiting_part("SGP0 limb 1"), None);
}

#[test]
fn a_plan_session_goes_to_the_live_rig_and_planned_sits_beside_measured() {
    // The plan is checked first (off the rig's clock), then the rig is started: the session's
    // targets (each SGP's offset from its rest on the rig's machine) are sent, and the T7 ring
    // moves as the plan moves T7.
    let mut study = Study::default();
    let mut app = StudioApp::new(study.clone(), egui::Context::default());
    assert!(app.wait_for_run(Duration::from_secs(120)));
    app.plan_editor.file.target = scolio_studio::plan::Target::Cobb(30.0);
    app.plan_editor.recheck();
    assert!(app.plan_editor.wait(Duration::from_secs(120)));
    let c = app.plan_editor.check.clone().expect("checked");
    assert!(c.feasible, "{:?}", c.first_violation);
    let (host_addr, rig_addr, emulator) = software_rig(7, 6.0);
    study.live.bind = host_addr.to_string();
    study.live.rig = rig_addr.to_string();
    study.live.key = Some(live_key());
    app.study.live = study.live.clone();
    let mut h = harness(app);
    h.run();
    h.get_by_label("live rig").click();
    h.run();
    h.get_by_label("Connect").click();
    assert!(step_until(&mut h, Duration::from_secs(3), |a| a
        .shown
        .scene
        .is_some()));
    let t7_start = h.state().shown.scene.as_ref().unwrap().frames()[0].rings[2].position;
    // "to rig 12": the last session, all of the correction, in its 2 s ramp.
    h.get_by_label("to rig 12").click();
    h.step();
    let control = &h.state().live.view.as_ref().unwrap().control;
    let sent = control
        .sent
        .unwrap_or_else(|| panic!("nothing sent: {}", control.message));
    assert!(sent.enable);
    assert!((sent.targets[1].duration_s - 2.0).abs() < 1e-6);
    let planned = c.moves[1].coronal_mm * 1e-3;
    assert!(planned.abs() > 2e-3, "{planned}");
    assert!(
        step_until(&mut h, Duration::from_secs(4), |a| {
            let s = a.shown.scene.as_ref().unwrap();
            let dy = s.at(s.duration()).rings[2].position.y - t7_start.y;
            // Toward the plan, at least half of it: the rig's impedance controllers yield to
            // the coupled torso (Kd is imposed against the measured force only), which holds
            // T7 about a third short here (4.2 of 6.4 mm).
            dy / planned > 0.5 && dy / planned < 1.3
        }),
        "T7 moves by the plan's {planned} m: it moved {} m",
        {
            let s = h.state().shown.scene.as_ref().unwrap();
            s.at(s.duration()).rings[2].position.y - t7_start.y
        }
    );
    // Planned beside measured in the plan panel: the session sent, as its check planned it, and
    // what the rig measured since.
    h.get_by_label("session 12 on the rig: planned beside measured");
    {
        let sent = h.state().plan_editor.sent.as_ref().expect("a session sent");
        assert_eq!(sent.session, 12);
        assert_eq!(
            sent.planned.inverse_dynamics[0].peak,
            c.sessions[11].inverse_dynamics[0].peak
        );
        // The rig moved toward the plan: its measured stroke is more than nothing.
        assert!(sent.measured[0].peak > 0.0, "{:?}", sent.measured);
    }
    // The release is timed: due at the end of the session's ramp and hold (2 + 5 s)...
    let pending = h
        .state()
        .live
        .view
        .as_ref()
        .unwrap()
        .release
        .expect("a release is due");
    assert_eq!(pending.session, 12);
    assert!((pending.release_s - 2.0).abs() < 1e-9);
    // ...and when its time comes (brought forward here, not waited for), every SGP is sent back
    // to rest in the session's release time, by itself.
    h.state_mut()
        .live
        .view
        .as_mut()
        .unwrap()
        .release
        .as_mut()
        .unwrap()
        .at = std::time::Instant::now();
    h.step();
    let live = h.state().live.view.as_ref().unwrap();
    assert!(live.release.is_none(), "released once");
    let sent = live.control.sent.unwrap();
    assert!(sent.enable && sent.targets.iter().all(|t| t.pose == [0.0; 6]));
    assert!((sent.targets[1].duration_s - 2.0).abs() < 1e-6);
    assert!(
        live.control.message.contains("session 12 released"),
        "{}",
        live.control.message
    );
    // Another session sent: its own planned peaks (session 3, not the last), and the measured
    // ones start again from nothing.
    h.state_mut().send_session_to_rig(2).unwrap();
    {
        let sent = h.state().plan_editor.sent.as_ref().expect("a session sent");
        assert_eq!(sent.session, 3);
        assert_eq!(
            sent.planned.inverse_dynamics[1].peak,
            c.sessions[2].inverse_dynamics[1].peak
        );
        assert!(
            sent.measured.iter().all(|m| m.peak == 0.0),
            "{:?}",
            sent.measured
        );
    }
    h.step();
    h.get_by_label("session 3 on the rig: planned beside measured");
    // An emergency stop cancels a pending release: nothing scheduled re-enables a stopped rig.
    h.get_by_label("to rig 12").click();
    h.step();
    assert!(h.state().live.view.as_ref().unwrap().release.is_some());
    h.state_mut().live_emergency_stop().unwrap();
    assert!(h.state().live.view.as_ref().unwrap().release.is_none());
    h.state_mut().disconnect_live();
    let _ = emulator.join();
}

#[test]
fn a_live_history_stays_bounded_however_long_the_session() {
    // An hour of 1 kHz samples pushed as the studio pushes them: the shown history stays within
    // the full-rate window and the thinned older part, and the newest window is whole.
    use scolio_studio::studio::live::{FULL_RATE_S, OLDER_SAMPLES, bound_history};
    let a = app("ic");
    let proto = a.shown.outcome.as_ref().unwrap().result.samples[0];
    let mut samples = Vec::new();
    let mut peak = 0;
    for k in 0..3_600_000u64 {
        let mut s = proto;
        s.t = k as f64 * 1e-3;
        samples.push(s);
        if k % 16 == 0 {
            // A drawn frame every 16 ms appends what arrived.
            bound_history(&mut samples);
            peak = peak.max(samples.len());
        }
    }
    let bound = (FULL_RATE_S * 1000.0) as usize + OLDER_SAMPLES + 20;
    assert!(peak <= bound, "{peak} samples held, bound {bound}");
    let t_end = samples.last().unwrap().t;
    let recent = samples
        .iter()
        .filter(|s| s.t >= t_end - FULL_RATE_S)
        .count();
    assert!(recent >= (FULL_RATE_S * 1000.0) as usize);
    // The older part still spans the session from its start.
    assert_eq!(samples[0].t, 0.0);
    assert!(samples.windows(2).all(|w| w[1].t > w[0].t));
}

/// A sweep's table in the studio: opened from its path, plotted (scatter, then histogram), and
/// a point clicked where the plot draws it opens that run as the study, with its exact
/// parameters: the studio's re-run gives the row's own metric to the last bit.
#[test]
fn a_sweep_table_opens_and_a_clicked_point_opens_that_exact_run() {
    use scolio_studio::sweep::{Shard, file::parse_sweep, table::read_table};
    let dir = std::env::temp_dir().join(format!("scolio-studio-sweep-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let spec = "format = 1\nname = \"studio\"\n[base]\nrun = \"B\"\nstop_at_contact_limit = false\n\
        [[vary]]\nparameter = \"seed\"\nfrom = 3\ncount = 2\n\
        [[vary]]\nparameter = \"contact_offset_mm\"\nvalues = [0.0, 1.5]\n\
        [[vary]]\nparameter = \"controller\"\nvalues = [\"ic\", \"mraic\"]\n";
    let s = parse_sweep(spec, &dir.join("spec.toml")).unwrap();
    let table = dir.join("runs.parquet");
    scolio_studio::sweep::run(&s, &table, Shard::ALL, 2, &mut |_, _| {}).unwrap();
    let t = read_table(&table).unwrap();
    let mut a = app("ic");
    a.sweeps.open = true;
    a.sweeps.path = table.display().to_string();
    let mut h = harness(a);
    h.run();
    h.get_by_label("Open table").click();
    h.run();
    assert!(
        h.state().sweeps.table.is_some(),
        "{}",
        h.state().sweeps.message
    );
    // Scatter rms after contact on x against the offset; click run 6's point (seed 4, offset
    // 1.5 mm, IC).
    h.state_mut().sweeps.x = "contact_offset_mm".into();
    h.state_mut().sweeps.y = "rms_after_x".into();
    h.run();
    let row = 6;
    let (x, y) = (
        t.column("contact_offset_mm").unwrap().number(row).unwrap(),
        t.column("rms_after_x").unwrap().number(row).unwrap(),
    );
    // Runs 4 and 6 (seed 4, IC, offsets 0 and 1.5) and the MRAIC ones sit apart on screen.
    let at = h
        .state()
        .sweeps
        .transform
        .unwrap()
        .position_from_point(&egui_plot::PlotPoint::new(x, y));
    h.hover_at(at);
    h.event(egui::Event::PointerButton {
        pos: at,
        button: egui::PointerButton::Primary,
        pressed: true,
        modifiers: Default::default(),
    });
    h.event(egui::Event::PointerButton {
        pos: at,
        button: egui::PointerButton::Primary,
        pressed: false,
        modifiers: Default::default(),
    });
    // The click starts the run: the window keeps drawing while it runs.
    h.run_steps(2);
    assert_eq!(
        h.state().sweeps.selected,
        Some(row),
        "{}",
        h.state().top.message
    );
    let study = &h.state().study;
    assert_eq!((study.run.seed, study.run.controller.as_str()), (4, "ic"));
    assert_eq!(study.run.contact_offset_mm, 1.5);
    assert!(h.state_mut().wait_for_run(Duration::from_secs(60)));
    h.run();
    let o = h.state().shown.outcome.as_ref().unwrap();
    let after: Vec<f64> = o
        .result
        .samples
        .iter()
        .skip_while(|s| !s.contact)
        .map(|s| s.e[0])
        .collect();
    let rms = (after.iter().map(|e| e * e).sum::<f64>() / after.len() as f64).sqrt();
    assert_eq!(rms, y, "the studio's run is the sweep's run {row}");
    // The histogram of a metric draws too.
    h.state_mut().sweeps.plot = scolio_studio::studio::sweeps::SweepPlot::Histogram;
    h.run();
}

/// The torso identified in the studio: the study's switches reach the run, and the plots show
/// the estimate beside the torso's own (six pads on run D) and the excitation; the estimate
/// ends within 10 % of the truth on x and y.
#[test]
fn the_studio_identifies_the_torso_and_plots_the_estimate_beside_the_truth() {
    use scolio_studio::studio::plot_series;
    let mut study = Study::default();
    study.run.run = "D".into();
    study.run.controller = "ic".into();
    study.run.identify = true;
    study.run.probe = true;
    study.run.torso_file = Some(std::path::absolute("assets/torso/six_pads.toml").unwrap());
    let mut a = StudioApp::new(study, egui::Context::default());
    assert!(
        a.wait_for_run(Duration::from_secs(120)),
        "{:?}",
        a.shown.error
    );
    let o = a.shown.outcome.as_ref().expect("the run arrives");
    assert_eq!(o.result.identified.len(), o.result.samples.len());
    for axis in 0..2 {
        let s = plot_series(o, PlotKind::TorsoIdentified, axis);
        assert_eq!(s.len(), 4, "estimate and truth, stiffness and damping");
        let (k, truth) = (s[0].1.last().unwrap()[1], s[1].1.last().unwrap()[1]);
        assert!(
            (k - truth).abs() < 0.1 * truth,
            "axis {axis}: {k} vs {truth}"
        );
    }
    let ex = plot_series(o, PlotKind::Excitation, 0);
    assert_eq!(ex.len(), 6);
    assert!(ex[0].1.last().unwrap()[1] > 0.01);
    // A study file keeps the switches.
    let text = a.study.to_toml();
    assert!(
        text.contains("identify = true") && text.contains("probe = true"),
        "{text}"
    );
    // The window draws the new plots.
    let mut h = harness(a);
    h.state_mut().plots.kind = PlotKind::TorsoIdentified;
    h.run();
    h.state_mut().plots.kind = PlotKind::Excitation;
    h.run();
}

/// The variable-impedance controller in the studio (issue: "the tank's energy, the force
/// band"): the contact-wrench plot carries the force's magnitude and the band's two lines, the
/// `tank` and `kd` channels are plots of their own (the tank moves, Kd varies); and run M with
/// the identification shows each SGP's ring's estimate alone (no truth: that view has no torso).
#[test]
fn the_studio_shows_the_vics_band_and_tank_and_run_ms_identification() {
    use scolio_studio::studio::plot_series;
    let mut study = Study::default();
    study.run.run = "D".into();
    study.run.controller = "vic".into();
    study.run.probe = true;
    study.run.torso_file = Some(std::path::absolute("assets/torso/six_pads_tensing.toml").unwrap());
    let mut a = StudioApp::new(study, egui::Context::default());
    assert!(
        a.wait_for_run(Duration::from_secs(120)),
        "{:?}",
        a.shown.error
    );
    let o = a.shown.outcome.as_ref().expect("the run arrives");
    assert_eq!(o.force_band, Some((20.0, 40.0)));
    let w = plot_series(o, PlotKind::Wrench, 0);
    let names: Vec<&str> = w.iter().map(|s| s.0.as_str()).collect();
    assert!(
        names.contains(&"band 20 N") && names.contains(&"band 40 N"),
        "{names:?}"
    );
    let tank = plot_series(o, PlotKind::Channels("tank"), 0);
    let values: Vec<f64> = tank[0].1.iter().map(|p| p[1]).collect();
    let (lo, hi) = values
        .iter()
        .fold((f64::MAX, f64::MIN), |(a, b), v| (a.min(*v), b.max(*v)));
    assert!(hi > lo && lo >= 0.0, "the tank moves: {lo} .. {hi}");
    let kd = plot_series(o, PlotKind::Channels("kd"), 0);
    let kx: Vec<f64> = kd[0].1.iter().map(|p| p[1]).collect();
    assert!(
        kx.iter().any(|v| (v - kx[0]).abs() > 1.0),
        "the VIC's Kd varies"
    );
    let mut h = harness(a);
    h.state_mut().plots.kind = PlotKind::Channels("tank");
    h.run();
    // Run M with the identification: the estimate alone, for the chosen SGP's ring.
    let mut study = Study::default();
    study.run.identify = true;
    study.run.probe = true;
    assert!(study.is_machine());
    let mut m = StudioApp::new(study, egui::Context::default());
    assert!(
        m.wait_for_run(Duration::from_secs(180)),
        "{:?}",
        m.shown.error
    );
    let o = m.shown.outcome.as_ref().expect("run M arrives");
    assert_eq!(o.result.identified.len(), o.result.samples.len());
    let s = plot_series(o, PlotKind::TorsoIdentified, 0);
    assert_eq!(s.len(), 2, "stiffness and damping, no truth");
    let k = s[0].1.last().unwrap()[1];
    assert!(k > 1000.0 && k < 10000.0, "T7's x stiffness {k}");
    // Run M under VIC: the rings' variable impedance. The plots of SGP2 show ring T7's band on
    // its contact wrench, and its Kd (in {H}) varies.
    let mut study = Study::default();
    study.run.controller = "vic".into();
    study.run.probe = true;
    let mut v = StudioApp::new(study, egui::Context::default());
    assert!(
        v.wait_for_run(Duration::from_secs(180)),
        "{:?}",
        v.shown.error
    );
    let o = v.shown.outcome.as_ref().expect("run M under vic arrives");
    assert!(o.controller.contains("vic-rings"), "{}", o.controller);
    assert_eq!(o.force_band, Some((20.0, 40.0)));
    let names: Vec<String> = plot_series(o, PlotKind::Wrench, 0)
        .into_iter()
        .map(|s| s.0)
        .collect();
    assert!(names.iter().any(|n| n == "band 40 N"), "{names:?}");
    let kd = plot_series(o, PlotKind::Channels("kd"), 0);
    let ky: Vec<f64> = kd[1].1.iter().map(|p| p[1]).collect();
    assert!(ky.iter().any(|x| (x - ky[0]).abs() > 1.0), "T7's Kd varies");
}

/// Every path the studio takes has the desktop's file dialog beside it: the study file (open
/// and save as), the trajectory, the torso file, the scan, the landmarks and the plan file.
#[test]
fn every_path_field_has_a_file_dialog_beside_it() {
    let mut h = harness(app("ic"));
    h.run();
    let browse = h.query_all_by_label("Browse").count();
    assert_eq!(
        browse, 7,
        "study, clinic store, trajectory, torso file, scan, landmarks, plan"
    );
    h.get_by_label("Save as");
}

#[test]
fn the_clinic_patient_is_picked_from_the_store_and_a_live_session_is_filed_running_then_completed()
{
    // The mechanisms: the patient's files are read from the store (not the study's paths), and
    // `connect_live` files the live session running; without `begin_live` in `connect_live` no
    // row is filed and the wait for it after *Connect* fails (checked once).
    use scolio_studio::clinic::live::LiveState;
    use scolio_studio::clinic::{Patient, Store};
    let dir = std::env::temp_dir().join(format!("scolio-studio-clinic-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let db = dir.join("clinic.sqlite");
    let shipped = Study::default().patient;
    {
        let mut store = Store::open(db.as_path(), "dr-s").unwrap();
        store
            .add_patient(&Patient {
                code: "P-3".into(),
                birth_year: 2011,
                sex: "F".into(),
                curve_type: "right thoracic".into(),
                risser: 2,
            })
            .unwrap();
        store
            .add_scan("P-3", &shipped.scan, &shipped.landmarks)
            .unwrap();
    }
    let mut study = Study::default();
    study.run.run = "B".into();
    study.run.controller = "ic".into();
    study.clinic.db = Some(db.display().to_string());
    study.clinic.patient = Some("P-3".into());
    study.clinic.user = Some("dr-s".into());
    let mut app = StudioApp::new(study, egui::Context::default());
    app.clinic.cache_dir = dir.join("files");
    assert!(
        app.wait_for_clinic(Duration::from_secs(60)),
        "{}",
        app.clinic.message
    );
    // The study's patient is now the store's files, byte for byte.
    let scan = app.study.patient.scan.clone();
    assert!(scan.starts_with(dir.join("files")), "{}", scan.display());
    assert_eq!(
        std::fs::read(&scan).unwrap(),
        std::fs::read(&shipped.scan).unwrap()
    );
    assert!(app.patient.is_some(), "{:?}", app.patient_error);
    assert_eq!(
        app.clinic.course.as_ref().unwrap().report.patient.code,
        "P-3"
    );
    assert!(app.wait_for_run(Duration::from_secs(60)));

    let (host_addr, rig_addr, emulator) = software_rig(11, 8.0);
    app.study.live.bind = host_addr.to_string();
    app.study.live.rig = rig_addr.to_string();
    app.study.live.key = Some(live_key());
    app.live.save_dir = Some(dir.join("live-sessions"));
    let mut h = harness(app);
    h.run();
    // A study of a patient opens on their course.
    assert!(h.state().clinic.course_open);
    h.get_by_label_contains("P-3: born 2011");
    // No session has taught the torso anything yet: the plan's torso stands, and says so.
    h.get_by_label_contains("no revision yet");
    // Closed again: the window lies over the source panel.
    h.get_by_label("Course").click();
    h.run();
    assert!(!h.state().clinic.course_open);
    h.get_by_label("live rig").click();
    h.run();
    h.get_by_label("Connect").click();
    assert!(step_until(&mut h, Duration::from_secs(5), |a| {
        a.shown.scene.is_some() && matches!(a.clinic.live, Some(Some(_)))
    }));
    // Filed running at its start, with its log folder.
    let log_dir = h
        .state()
        .live
        .view
        .as_ref()
        .unwrap()
        .log_dir
        .clone()
        .unwrap();
    let rows = Store::open(db.as_path(), "t")
        .unwrap()
        .live_sessions("P-3")
        .unwrap();
    assert_eq!(rows.len(), 1);
    assert_eq!(rows[0].state, LiveState::Running);
    assert_eq!(
        std::path::Path::new(&rows[0].log_dir),
        std::path::absolute(&log_dir).unwrap()
    );
    assert!(
        h.query_all_by_label_contains("filed, running").count() >= 1,
        "{}",
        h.state().clinic.message
    );
    std::thread::sleep(Duration::from_millis(500));
    h.step();
    h.get_by_label("Disconnect").click();
    h.step();
    assert!(h.state_mut().wait_for_clinic(Duration::from_secs(60)));
    h.run();
    // Completed at its end: its log filed as the patient's session, the course shows it.
    let mut store = Store::open(db.as_path(), "t").unwrap();
    let row = store.live_sessions("P-3").unwrap().remove(0);
    assert_eq!(row.state, LiveState::Completed, "{:?}", row.note);
    let sessions = store.sessions("P-3").unwrap();
    assert_eq!(sessions.len(), 1);
    assert_eq!(row.session_id, Some(sessions[0].id));
    assert!(sessions[0].messages > 100, "{}", sessions[0].messages);
    assert_eq!(
        h.state()
            .clinic
            .course
            .as_ref()
            .unwrap()
            .report
            .sessions
            .len(),
        1
    );
    assert!(
        h.query_all_by_label_contains("completed, filed as session")
            .count()
            >= 1,
        "{}",
        h.state().clinic.message
    );
    // The course offers a torso update once a session is filed; this one ran without the
    // probe, so it identified nothing, and the update says so and revises nothing.
    assert!(h.state().clinic.offer_update);
    h.get_by_label("Course").click();
    h.run();
    h.get_by_label("Update the torso from the new sessions")
        .click();
    h.run();
    assert!(h.state_mut().wait_for_clinic(Duration::from_secs(60)));
    h.run();
    let lines = h.state().clinic.update_lines.clone();
    assert_eq!(lines.len(), 1, "{lines:?} {}", h.state().clinic.message);
    assert!(
        lines[0].contains("not used") && lines[0].contains("nothing identified"),
        "{lines:?}"
    );
    assert!(!h.state().clinic.offer_update);
    assert!(store.torso_revisions("P-3").unwrap().is_empty());
    let _ = emulator.join();
    std::fs::remove_dir_all(&dir).unwrap();
}
