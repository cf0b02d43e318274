//! The studio's live source: a session with the rig (rig::host::LiveSession), its frames
//! appended to the shown run and scene as they arrive, so the 3D view, the plots, the plan and
//! the safety panel work as for a simulation; the link panel (rate, loss, reordering, latency,
//! CRC failures, status bits) and the control panel (enable, controller, targets, gains, the
//! emergency stop). Every command goes through the session, which clamps it to the envelope.

use super::StudioApp;
use super::state::{live_limits_start, live_limits_update};
use crate::control::ParamSpec;
use crate::rig::host::{ContactAction, LiveSession, LiveShared, outcome_of_live};
use crate::rig::protocol::{ControllerId, SetPoint, Target, status};
use crate::scene::{Scene, live_frame, live_statics};
use std::collections::BTreeMap;

/// The live scene keeps one frame per this much rig time (the plots keep every message).
pub const SCENE_FRAME_S: f64 = 0.01;
/// The plots follow the live stream over this window (s).
pub const PLOT_WINDOW_S: f64 = 10.0;

/// The live source's part of the studio: which source the source panel shows, the live view
/// while connected and after (its recording stays shown), and where its sessions are saved.
pub struct LivePanel {
    pub source: super::SourceKind,
    pub view: Option<LiveView>,
    /// Numbers the live views, so a scene shown is redrawn when a new one starts.
    pub generation: u64,
    /// The rig's controller parameters for the control panel's SGP.
    pub specs: Vec<ParamSpec>,
    /// Where a live session's samples are saved (CSV) when it ends, so a session is never lost
    /// by switching back to the simulation; `None` saves nothing (the window sets
    /// `live-sessions/`).
    pub save_dir: Option<std::path::PathBuf>,
}

impl Default for LivePanel {
    fn default() -> Self {
        Self {
            source: super::SourceKind::Simulation,
            view: None,
            generation: 0,
            specs: Vec::new(),
            save_dir: None,
        }
    }
}

/// What the control panel holds: the commands as the engineer sets them.
#[derive(Clone, Debug)]
pub struct ControlState {
    pub controller: ControllerId,
    /// The coupled computed torque on the rig (set-point byte 3): the rings reach their
    /// targets under the machine's own weight and the torso's load.
    pub coupled: bool,
    /// Target of each SGP as an offset from rest: x, y, z (mm), alpha, beta, gamma (deg).
    pub targets: [[f64; 6]; 3],
    /// Time to reach the targets (s).
    pub duration_s: f64,
    /// The SGP (1..3) whose gains the gains panel shows.
    pub gains_sgp: u8,
    /// Values set on the rig's presets, per SGP and controller (0: IC, 1: MRAIC).
    pub gains: [[BTreeMap<String, f64>; 2]; 3],
    pub typed: BTreeMap<String, String>,
    pub refused: BTreeMap<String, String>,
    /// The last set-point as sent (after the envelope).
    pub sent: Option<SetPoint>,
    pub message: String,
}

impl Default for ControlState {
    fn default() -> Self {
        Self {
            controller: ControllerId::Ic,
            coupled: true,
            targets: [[0.0; 6]; 3],
            duration_s: 1.0,
            gains_sgp: 2,
            gains: Default::default(),
            typed: BTreeMap::new(),
            refused: BTreeMap::new(),
            sent: None,
            message: String::new(),
        }
    }
}

impl ControlState {
    fn slot(&self) -> Option<usize> {
        match self.controller {
            ControllerId::Ic => Some(0),
            ControllerId::Mraic => Some(1),
            ControllerId::None => None,
        }
    }

    /// The gains set for the shown SGP and controller, as (name, value).
    pub fn gain_values(&self) -> Vec<(String, f64)> {
        self.slot().map_or(Vec::new(), |c| {
            self.gains[(self.gains_sgp - 1) as usize][c]
                .iter()
                .map(|(k, v)| (k.clone(), *v))
                .collect()
        })
    }

    /// The targets as the protocol carries them (m, rad).
    pub fn protocol_targets(&self) -> [Target; 3] {
        self.targets.map(|t| Target {
            pose: std::array::from_fn(|i| {
                if i < 3 {
                    (t[i] * 1e-3) as f32
                } else {
                    t[i].to_radians() as f32
                }
            }),
            duration_s: self.duration_s as f32,
        })
    }
}

/// A live source in the studio: the session while connected, and what it recorded.
pub struct LiveView {
    pub session: Option<LiveSession>,
    pub rig: String,
    /// The machine the rig is: the study's machine file, or the shipped patient's.
    pub machine: crate::rig::envelope::RigMachine,
    /// A copy of the session's state taken at each drawn frame (and kept after it ended).
    pub snapshot: Option<LiveShared>,
    pub generation: u64,
    /// Keep the time cursor at the newest frame.
    pub follow: bool,
    pub control: ControlState,
    pub error: Option<String>,
    /// Where the session's log goes (rig::session_log: every telemetry message and command,
    /// written by the session's thread and flushed every 0.5 s).
    pub log_dir: Option<std::path::PathBuf>,
    /// A plan session sent to the rig: when its hold ends, and its release (s) and number. Any
    /// other command (a set-point, the emergency stop, disconnecting) cancels it.
    pub release: Option<PendingRelease>,
    /// The live histories of the SGPs the plots do not show (the shown one is the app's
    /// outcome): `show_sgp` swaps them.
    pub others: [Option<crate::sim::request::RunOutcome>; 3],
}

/// The shown run keeps the last this many seconds of samples at full rate by default...
pub const FULL_RATE_S: f64 = crate::study::DEFAULT_HISTORY_S;
/// ...and at most this many older samples, thinned evenly (the whole session is on disk); the
/// study's `[live] history_s` and `history_older` set both.
pub const OLDER_SAMPLES: usize = crate::study::DEFAULT_HISTORY_OLDER;

/// Keep `samples` bounded with the default sizes ([`crate::scene::bound_history`]).
pub fn bound_history(samples: &mut Vec<crate::sim::closed_loop::Sample>) {
    crate::scene::bound_history(samples, |s| s.t, FULL_RATE_S, OLDER_SAMPLES);
}

/// The release a plan session sent to the rig is waiting for.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PendingRelease {
    pub at: std::time::Instant,
    pub release_s: f64,
    pub session: usize,
}

impl LiveView {
    pub fn connected(&self) -> bool {
        self.session.is_some()
    }

    /// The stream stopped (or the session ended).
    pub fn stopped(&self) -> bool {
        self.session.is_none() || self.snapshot.as_ref().is_none_or(|s| s.stream_stopped())
    }
}

fn status_text(bits: u8) -> [(&'static str, bool); 5] {
    status::NAMES.map(|(bit, name)| (name, bits & bit != 0))
}

/// How the stream is, in words, for the 3D view and the link panel.
pub fn stream_note(live: &LiveView) -> Option<String> {
    if !live.connected() {
        return Some(format!(
            "live session with {} ended: replaying its recording",
            live.rig
        ));
    }
    let s = live.snapshot.as_ref()?;
    if s.stream_stopped() {
        Some(match s.last_arrival {
            Some(_) => format!(
                "no telemetry from {} for {:.1} s: the stream stopped (showing the last state)",
                live.rig,
                s.silence().as_secs_f64()
            ),
            None => format!("waiting for telemetry from {}", live.rig),
        })
    } else {
        None
    }
}

impl StudioApp {
    /// Connect to the rig at the study's addresses: the shown run becomes the live session.
    pub fn connect_live(&mut self) -> Result<(), String> {
        let (bind, rig) = self.study.live.addresses()?;
        if self.patient.is_none() {
            return Err("no patient loaded".into());
        }
        let machine = match &self.study.run.machine {
            Some(path) => crate::rig::envelope::RigMachine::load(path)?,
            None => crate::rig::envelope::RigMachine::shipped(),
        };
        let ctx = self.ctx.clone();
        let wake = move || ctx.request_repaint();
        let log_dir = self.live.save_dir.as_ref().map(|dir| {
            let stamp = std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(0, |d| d.as_millis());
            dir.join(format!("live-{stamp}"))
        });
        let security = self.study.live.security()?;
        let session = match &log_dir {
            Some(dir) => {
                LiveSession::connect_logged(bind, rig, security, machine.clone(), wake, dir)
            }
            None => LiveSession::connect(bind, rig, security, machine.clone(), wake),
        }?;
        self.disconnect_live();
        if let Some(dir) = &log_dir {
            let wake = self.waker();
            let machine = self.study.run.machine.clone();
            self.clinic.begin_live(dir, machine.as_deref(), wake);
        }
        self.live.generation += 1;
        self.live.view = Some(LiveView {
            log_dir,
            release: None,
            others: [None, None, None],
            session: Some(session),
            rig: rig.to_string(),
            machine,
            snapshot: None,
            generation: (1 << 63) + self.live.generation,
            follow: true,
            control: ControlState::default(),
            error: None,
        });
        self.shown.outcome = None;
        self.shown.scene = None;
        self.shown.limits = self
            .live
            .view
            .as_ref()
            .map(|l| live_limits_start(&l.machine.exoskeleton));
        self.transport.playing = false;
        self.transport.t = 0.0;
        self.view.picked = None;
        self.shown.error = None;
        self.refresh_live_specs();
        Ok(())
    }

    /// End the session (the rig is disabled first); its recording stays shown, to scrub and
    /// export like a simulation.
    pub fn disconnect_live(&mut self) {
        let Some(live) = &mut self.live.view else {
            return;
        };
        let Some(session) = live.session.take() else {
            return;
        };
        // The frames not yet taken and the link's figures at the end, then the session's end.
        let rest = session.drain_frames();
        live.snapshot = Some(session.with(LiveShared::summary));
        let log_error = session.log_error();
        let run = session.finish();
        live.error = run.error;
        self.append_live(rest);
        self.save_live_session(log_error);
    }

    /// The session's log, written as the session went (closed by its end): where it is, in
    /// the message line.
    fn save_live_session(&mut self, log_error: Option<String>) {
        let Some(live) = &mut self.live.view else {
            return;
        };
        let Some(dir) = live.log_dir.take() else {
            return;
        };
        // The plan session sent in it, where it delivers a plan of the store's.
        let plan_session = self
            .clinic
            .plan
            .and(self.plan_editor.sent.as_ref())
            .map(|s| s.session as i64);
        let wake = self.waker();
        self.clinic.complete_live(plan_session, wake);
        self.top.message = match log_error {
            None => format!(
                "live session saved to {} (telemetry.csv: every message; commands.csv)",
                dir.display()
            ),
            Some(e) => format!("the live session's log is incomplete: {e}"),
        };
    }

    /// Back to the simulation.
    pub fn use_simulation(&mut self) {
        self.disconnect_live();
        self.live.view = None;
        self.shown.outcome = None;
        self.shown.scene = None;
        self.shown.limits = None;
        self.rerun();
    }

    /// Append what arrived since the last drawn frame to the shown run and scene.
    pub fn pump_live(&mut self) {
        let Some(live) = &mut self.live.view else {
            return;
        };
        let Some(session) = &live.session else {
            return;
        };
        let frames = session.drain_frames();
        live.snapshot = Some(session.with(LiveShared::summary));
        // A rig that stopped itself (or was stopped) is not re-enabled by a scheduled release:
        // an enabling set-point would clear its emergency stop.
        let stopped = live.snapshot.as_ref().is_some_and(|s| {
            s.estop_requested
                || s.stats
                    .last_status
                    .is_some_and(|b| b & status::EMERGENCY_STOP != 0)
        });
        if stopped && live.release.take().is_some() {
            live.control.message = "the session's release was cancelled: the rig is stopped".into();
        }
        let due = live.release.filter(|r| std::time::Instant::now() >= r.at);
        if live.error.is_none() {
            live.error = session.log_error();
        }
        self.append_live(frames);
        if let Some(r) = due {
            self.release_plan_session(r);
        }
    }

    /// The hold of a plan session sent to the rig is over: every SGP back to rest in the
    /// session's release time (a set-point like any other, clamped and logged).
    fn release_plan_session(&mut self, r: PendingRelease) {
        let Some(live) = &mut self.live.view else {
            return;
        };
        live.control.targets = [[0.0; 6]; 3];
        live.control.duration_s = r.release_s;
        let msg = match self.live_set_point(true) {
            Ok(_) => format!(
                "session {} released: back to rest in {} s",
                r.session, r.release_s
            ),
            Err(e) => format!("session {}: the release could not be sent: {e}", r.session),
        };
        if let Some(l) = &mut self.live.view {
            l.control.message = msg;
        }
    }

    /// Append live frames to the shown run (every sample) and scene (a frame per 10 ms).
    fn append_live(&mut self, frames: Vec<crate::rig::live_state::LiveFrame>) {
        let Some(patient) = self.patient.clone() else {
            return;
        };
        let Some(live) = &mut self.live.view else {
            return;
        };
        if frames.is_empty() {
            return;
        }
        let (recent_s, older) = (self.study.live.history_s, self.study.live.history_older);
        // The plots follow the chosen SGP; the other two SGPs' histories are kept beside it
        // (`LiveView::others`), so `show_sgp` swaps them in whole.
        let k = self.shown.sgp;
        // The whole bounded history at once (1 kHz): no doubling of a large buffer later.
        let bound = (recent_s * 1000.0 * 1.05) as usize + older + 4096;
        let (rig, machine, controller) = (&live.rig, &live.machine, frames[0].controller);
        let new_outcome = |j: usize| {
            let mut o = outcome_of_live(Vec::with_capacity(bound), rig, machine, j, controller);
            o.result.identified.reserve_exact(bound);
            o
        };
        if self.shown.outcome.is_none() {
            self.shown.outcome = Some(new_outcome(k));
        }
        for j in (0..3).filter(|&j| j != k) {
            if live.others[j].is_none() {
                live.others[j] = Some(new_outcome(j));
            }
        }
        let ex = &live.machine.exoskeleton;
        let torso = Some(&live.machine.torso);
        let limits = self
            .shown
            .limits
            .get_or_insert_with(|| live_limits_start(ex));
        let mut new_scene = false;
        for f in &frames {
            live_limits_update(limits, ex, f);
            if let Some(sent) = &mut self.plan_editor.sent {
                live_limits_update(&mut sent.measured, ex, f);
            }
            match &mut self.shown.scene {
                Some(scene) => {
                    if f.t >= scene.duration() + SCENE_FRAME_S {
                        scene.push(live_frame(&patient, ex, torso, f));
                    }
                }
                None => {
                    self.shown.scene = Scene::new(
                        live_statics(&patient, ex, &live.rig),
                        vec![live_frame(&patient, ex, torso, f)],
                    );
                    new_scene = true;
                }
            }
        }
        if let Some(scene) = &mut self.shown.scene {
            scene.bound_history(recent_s, older / 10);
        }
        let first_over = limits[2].reached_at;
        let shown = self.shown.outcome.iter_mut().map(|o| (k, o));
        let others = live.others.iter_mut().enumerate();
        for (j, o) in shown.chain(others.filter_map(|(j, o)| o.as_mut().map(|o| (j, o)))) {
            push_live_frames(o, &frames, j, recent_s, older, first_over);
        }
        if let Some(scene) = &self.shown.scene {
            if new_scene {
                self.view.home =
                    super::viewport::home(scene, crate::render::camera::ViewPreset::Oblique);
                self.view.camera = self.view.home;
                self.view.pick_meshes = super::viewport::pick_meshes(scene);
                if let Some(g) = &mut self.view.gpu {
                    g.set_scene(scene);
                }
            }
            if live.follow {
                self.transport.t = scene.duration();
            }
        }
    }

    /// Do what the live control panel asked; a refusal goes to the message line, a gain's to
    /// its field.
    fn live_action(&mut self, action: LiveAction) {
        let result = match action {
            LiveAction::EmergencyStop => self.live_emergency_stop(),
            LiveAction::TargetsFromPlan => self.live_targets_from_plan(),
            LiveAction::SetPoint(enable) => self.live_set_point(enable).map(|_| ()),
            LiveAction::RefreshSpecs => {
                self.refresh_live_specs();
                Ok(())
            }
            LiveAction::Gain(name, value) => {
                let result = self.live_gain(&name, value);
                if let Some(live) = &mut self.live.view {
                    let c = &mut live.control;
                    super::gains::settle(&mut c.typed, &mut c.refused, name, value, result);
                }
                Ok(())
            }
        };
        if let Err(e) = result {
            self.top.message = e;
        }
    }

    /// The rig's parameters for the control panel's SGP and controller.
    pub fn refresh_live_specs(&mut self) {
        let Some(live) = &mut self.live.view else {
            return;
        };
        let c = &live.control;
        match crate::rig::host::rig_parameter_specs(c.controller, &c.gain_values()) {
            Ok(specs) => self.live.specs = specs,
            Err(e) => live.control.message = e,
        }
    }

    /// Send the control panel's set-point: `enable` with its controller and targets (clamped
    /// to the envelope by the session; the panel says when a target was changed by it).
    pub fn live_set_point(&mut self, enable: bool) -> Result<SetPoint, String> {
        let live = self.live.view.as_mut().ok_or("no live session")?;
        live.release = None;
        let session = live.session.as_ref().ok_or("the live session ended")?;
        let c = &mut live.control;
        let asked = c.protocol_targets();
        session.set_coupling(c.coupled);
        let sent = session.set_point(enable, c.controller, &asked)?;
        let changed: Vec<String> = (0..3)
            .filter(|&k| (0..6).any(|i| (sent.targets[k].pose[i] - asked[k].pose[i]).abs() > 1e-7))
            .map(|k| format!("SGP{}", k + 1))
            .collect();
        c.message = if changed.is_empty() {
            format!("sent: {}", if enable { "enabled" } else { "disabled" })
        } else {
            format!(
                "sent; {} clamped to the envelope (+-50 mm, +-20 deg, inside the stroke)",
                changed.join(", ")
            )
        };
        // Show what was sent.
        for (k, t) in sent.targets.iter().enumerate() {
            c.targets[k] = std::array::from_fn(|i| {
                if i < 3 {
                    t.pose[i] as f64 * 1e3
                } else {
                    (t.pose[i] as f64).to_degrees()
                }
            });
        }
        c.sent = Some(sent);
        Ok(sent)
    }

    /// The emergency stop (button and key).
    pub fn live_emergency_stop(&mut self) -> Result<(), String> {
        let live = self.live.view.as_mut().ok_or("no live session")?;
        // First of all, nothing scheduled may re-enable the rig after a stop.
        live.release = None;
        let session = live.session.as_ref().ok_or("the live session ended")?;
        session.emergency_stop()?;
        live.control.message = "EMERGENCY STOP sent".into();
        Ok(())
    }

    /// Set one rig gain (or its six axes when shared) on the control panel's SGP and send the
    /// SGP's whole parameter set; a value the controller refuses sends nothing.
    pub fn live_gain(&mut self, name: &str, value: f64) -> Result<(), String> {
        let shared = self.gains.shared_axes;
        let live = self.live.view.as_mut().ok_or("no live session")?;
        let session = live.session.as_ref().ok_or("the live session ended")?;
        let c = &mut live.control;
        let slot = c.slot().ok_or("choose IC or MRAIC to set its gains")?;
        let names = super::gain_targets(name, shared);
        let mut values = c.gain_values();
        values.retain(|(k, _)| !names.contains(k));
        values.extend(names.iter().map(|n| (n.clone(), value)));
        session.gains(c.gains_sgp, c.controller, &values)?;
        let map = &mut c.gains[(c.gains_sgp - 1) as usize][slot];
        for n in names {
            map.insert(n, value);
        }
        c.message = format!("gains of SGP{} sent", c.gains_sgp);
        let sgp2_ic = c.gains_sgp == 2 && c.controller == ControllerId::Ic;
        self.refresh_live_specs();
        // The plots' desired impedance is SGP2's IC (what the Kalman estimate is held against).
        if sgp2_ic && let Some(o) = &mut self.shown.outcome {
            use crate::control::axis_of;
            for p in &self.live.specs {
                let d = &mut o.desired;
                for (prefix, v) in [("md", &mut d.md), ("cd", &mut d.cd), ("kd", &mut d.kd)] {
                    if let Some(axis) = axis_of(&p.name, prefix) {
                        v[axis] = p.value;
                    }
                }
            }
        }
        Ok(())
    }

    /// The plan's targets: SGP2 to the end of the study's trajectory (from its start), SGP1 and
    /// SGP3 at rest.
    pub fn live_targets_from_plan(&mut self) -> Result<(), String> {
        let req = self.study.request()?;
        let traj = req
            .trajectory
            .unwrap_or_else(|| crate::sim::runs::trajectory(req.run));
        let start = traj.sample(0.0).chi;
        let end = traj.sample(traj.duration()).chi;
        let live = self.live.view.as_mut().ok_or("no live session")?;
        let c = &mut live.control;
        c.targets = [[0.0; 6]; 3];
        // The plan's single-SGP motion on the SGP the plots show.
        c.targets[self.shown.sgp] = std::array::from_fn(|i| {
            let d = end[i] - start[i];
            if i < 3 { d * 1e3 } else { d.to_degrees() }
        });
        c.duration_s = traj.duration().clamp(0.05, 30.0);
        c.message = "targets from the plan (not sent yet)".into();
        Ok(())
    }

    pub(super) fn live_source_panel(&mut self, ui: &mut egui::Ui) {
        let connected = self.live.view.as_ref().is_some_and(LiveView::connected);
        ui.add_enabled_ui(!connected, |ui| {
            ui.horizontal(|ui| {
                let l = ui.label("host (bind)");
                ui.add(egui::TextEdit::singleline(&mut self.study.live.bind).desired_width(150.0))
                    .labelled_by(l.id);
            });
            ui.horizontal(|ui| {
                let l = ui.label("rig");
                ui.add(egui::TextEdit::singleline(&mut self.study.live.rig).desired_width(150.0))
                    .labelled_by(l.id);
            });
        });
        ui.horizontal(|ui| {
            if connected {
                if ui.button("Disconnect").clicked() {
                    self.disconnect_live();
                }
            } else if ui.button("Connect").clicked()
                && let Err(e) = self.connect_live()
            {
                self.top.message = e;
            }
        });
        let Some(live) = &self.live.view else {
            ui.small(
                "udp://, protocol v1 (docs/protocol.md); telemetry only from the rig's address",
            );
            return;
        };
        ui.separator();
        self.live.link_ui(ui);
        if connected {
            ui.separator();
            let actions = self.live.control_ui(ui, &mut self.gains.shared_axes);
            for action in actions {
                self.live_action(action);
            }
        } else if let Some(e) = &live.error {
            ui.colored_label(egui::Color32::LIGHT_RED, e);
        }
    }
}

/// What the live control panel asks of the app.
#[derive(Clone, Debug, PartialEq)]
pub enum LiveAction {
    EmergencyStop,
    /// The targets of the plan's session, into the control panel.
    TargetsFromPlan,
    /// Send the set-point, enabled or not.
    SetPoint(bool),
    /// The controller or the SGP tuned changed: read the rig's parameters again.
    RefreshSpecs,
    /// Set one of the rig's gains (the six axes of it when shared).
    Gain(String, f64),
}

impl LivePanel {
    /// The link panel: the stream's state, its rate, loss and latency, both ends' counters.
    pub fn link_ui(&self, ui: &mut egui::Ui) {
        let Some(live) = &self.view else {
            return;
        };
        ui.heading("Link");
        if let Some(note) = stream_note(live) {
            ui.colored_label(egui::Color32::from_rgb(230, 120, 60), note);
        } else {
            ui.colored_label(egui::Color32::from_rgb(80, 190, 90), "streaming");
        }
        let Some(s) = &live.snapshot else {
            return;
        };
        // The link's security: paired (version 2, the session's id), still pairing, or the
        // unauthenticated version 1 asked for.
        match (s.insecure, s.session) {
            (true, _) => ui.colored_label(
                egui::Color32::from_rgb(230, 60, 50),
                "protocol version 1: NOT authenticated (--insecure-v1)",
            ),
            (false, Some(id)) => ui.colored_label(
                egui::Color32::from_rgb(80, 190, 90),
                format!("paired: version 2, session {id:016x}"),
            ),
            (false, None) => ui.colored_label(
                egui::Color32::from_rgb(230, 120, 60),
                "pairing: waiting for the rig's answer (same key file on both ends?)",
            ),
        };
        let st = &s.stats;
        let expected = st.accepted + st.lost;
        let pct = |n: u64| {
            if expected == 0 {
                0.0
            } else {
                100.0 * n as f64 / expected as f64
            }
        };
        egui::Grid::new("link").striped(true).show(ui, |ui| {
            let mut row = |k: &str, v: String| {
                ui.label(k);
                ui.label(v);
                ui.end_row();
            };
            row("message rate", format!("{:.0} Hz", s.rate_hz()));
            row("telemetry", format!("{} accepted", st.accepted));
            row("lost", format!("{} ({:.2} %)", st.lost, pct(st.lost)));
            row(
                "reordered",
                format!("{} ({:.2} %)", st.reordered, pct(st.reordered)),
            );
            row("duplicates", format!("{}", st.duplicates));
            row("CRC failures", format!("{}", st.bad_crc));
            row(
                "other malformed",
                format!("{}", st.malformed() - st.bad_crc),
            );
            row("from other addresses", format!("{}", st.from_other_peer));
            row(
                "refused: bad tag / other key / old session / other version",
                format!(
                    "{} / {} / {} / {}",
                    st.bad_tag, st.wrong_key, st.old_session, st.bad_version
                ),
            );
            if let Some(r) = s.rig_link {
                // The rig's own account of what reached it (kind 8, every 100 ms).
                row(
                    "rig: accepted / duplicates / reordered",
                    format!("{} / {} / {}", r.accepted, r.duplicates, r.reordered),
                );
                row(
                    "rig refused: bad tag / other key / old session / other version",
                    format!(
                        "{} / {} / {} / {}",
                        r.bad_tag, r.wrong_key, r.old_session, r.bad_version
                    ),
                );
                row(
                    "rig: malformed / from other addresses",
                    format!("{} / {}", r.malformed, r.from_other_peer),
                );
            }
            row(
                "latency p50 / p99",
                match (s.latency_us(0.5), s.latency_us(0.99)) {
                    (Some(a), Some(b)) => format!("{a:.0} / {b:.0} us"),
                    _ => "n/a".into(),
                },
            );
            row("poses not solved", format!("{}", s.fk_failures));
            row("watchdog re-arms", format!("{}", s.rearms));
            row("sent", format!("{} ({} failed)", s.sent, s.send_errors));
            if let Some((applied, refused)) = s.rig_gains {
                // The rig's acknowledgement (counters wrapping at 256).
                row(
                    "rig: gains taken / refused",
                    format!("{applied} / {refused}"),
                );
            }
            if s.frames_dropped > 0 {
                row(
                    "frames not shown (fell behind)",
                    format!("{}", s.frames_dropped),
                );
            }
        });
        ui.horizontal_wrapped(|ui| {
            ui.label("status:");
            match st.last_status {
                Some(bits) => {
                    for (name, on) in status_text(bits) {
                        let color = match (name, on) {
                            (_, false) => egui::Color32::GRAY,
                            ("enabled", true) => egui::Color32::from_rgb(80, 190, 90),
                            _ => egui::Color32::from_rgb(230, 60, 50),
                        };
                        ui.colored_label(
                            color,
                            if on {
                                name.to_string()
                            } else {
                                format!("not {name}")
                            },
                        );
                    }
                }
                None => {
                    ui.label("none yet");
                }
            }
        });
        if let Some(t) = s.contact_limit_at {
            let what = match s.options.on_contact_limit {
                ContactAction::Retreat => "the host sent every SGP back to rest",
                ContactAction::EmergencyStop => "the host stopped the rig",
            };
            ui.colored_label(
                egui::Color32::from_rgb(230, 60, 50),
                format!(
                    "a pad reached {:.0} N at t = {t:.3} s: {what}",
                    s.options.contact_limit_n
                ),
            );
        }
        if s.rig_estops > 0 {
            ui.colored_label(
                egui::Color32::from_rgb(230, 60, 50),
                format!("the rig sent {} emergency stop(s)", s.rig_estops),
            );
        }
    }

    /// The control panel: the emergency stop, the contact guard's action, the controller, the
    /// targets, enable and disable, the rig's gains (`shared_axes` the gains panel's); what the
    /// user asked of the app, in order.
    pub fn control_ui(&mut self, ui: &mut egui::Ui, shared_axes: &mut bool) -> Vec<LiveAction> {
        let mut actions = Vec::new();
        ui.heading("Control");
        let estop = egui::Button::new(
            egui::RichText::new("EMERGENCY STOP (Esc)")
                .size(20.0)
                .strong()
                .color(egui::Color32::WHITE),
        )
        .fill(egui::Color32::from_rgb(200, 30, 30))
        .min_size(egui::vec2(ui.available_width(), 52.0));
        if ui.add(estop).clicked() {
            actions.push(LiveAction::EmergencyStop);
        }
        let Some(live) = &mut self.view else {
            return actions;
        };
        ui.checkbox(&mut live.follow, "follow the live stream");
        if let Some(session) = &live.session {
            let mut o = session.with(|s| s.options);
            let before = o;
            ui.horizontal(|ui| {
                ui.label(format!("a pad at {:.0} N:", o.contact_limit_n));
                ui.selectable_value(
                    &mut o.on_contact_limit,
                    ContactAction::Retreat,
                    "back to rest",
                );
                ui.selectable_value(
                    &mut o.on_contact_limit,
                    ContactAction::EmergencyStop,
                    "emergency stop",
                );
            });
            if o != before
                && let Err(e) = session.set_options(o)
            {
                live.control.message = e;
            }
        }
        let c = &mut live.control;
        let mut controller_changed = false;
        ui.horizontal(|ui| {
            ui.label("controller");
            for (id, label) in [
                (ControllerId::None, "none"),
                (ControllerId::Ic, "IC"),
                (ControllerId::Mraic, "MRAIC"),
            ] {
                controller_changed |= ui.selectable_value(&mut c.controller, id, label).changed();
            }
        });
        ui.checkbox(&mut c.coupled, "coupled computed torque")
            .on_hover_text("sent with the next set-point: each SGP's controller is given what the machine's model says its own model leaves out (the SGPs above it, the pads' reaction), so the rings reach their targets under the load; off, each SGP is on its own model, as in the paper");
        ui.label("targets from rest (mm, deg)");
        egui::Grid::new("targets").show(ui, |ui| {
            ui.label("");
            for a in ["x", "y", "z", "alpha", "beta", "gamma"] {
                ui.label(a);
            }
            ui.end_row();
            for (k, t) in c.targets.iter_mut().enumerate() {
                ui.label(format!("SGP{}", k + 1));
                for (i, v) in t.iter_mut().enumerate() {
                    let lim = if i < 3 { 50.0 } else { 20.0 };
                    ui.add(
                        egui::DragValue::new(v)
                            .range(-lim..=lim)
                            .speed(0.1)
                            .max_decimals(2),
                    );
                }
                ui.end_row();
            }
        });
        ui.add(
            egui::Slider::new(&mut c.duration_s, 0.05..=30.0)
                .logarithmic(true)
                .text("time to reach (s)"),
        );
        ui.horizontal(|ui| {
            if ui.button("targets from the plan").clicked() {
                actions.push(LiveAction::TargetsFromPlan);
            }
            if ui.button("Enable and send").clicked() {
                actions.push(LiveAction::SetPoint(true));
            }
            if ui.button("Disable").clicked() {
                actions.push(LiveAction::SetPoint(false));
            }
        });
        ui.label(&c.message);
        ui.separator();
        ui.heading("Rig gains");
        let mut sgp_changed = false;
        ui.horizontal(|ui| {
            ui.label("SGP");
            for k in 1..=3u8 {
                sgp_changed |= ui
                    .selectable_value(&mut live.control.gains_sgp, k, format!("SGP{k}"))
                    .changed();
            }
        });
        if sgp_changed {
            live.control.typed.clear();
            live.control.refused.clear();
        }
        if controller_changed || sgp_changed {
            // The specs shown below are the old controller's or SGP's until the app refreshes
            // them, next frame.
            actions.push(LiveAction::RefreshSpecs);
        }
        if self.specs.is_empty() {
            ui.label("no controller: nothing to tune");
            return actions;
        }
        ui.checkbox(shared_axes, "one value for all six axes");
        let c = &mut live.control;
        if let Some((name, value)) =
            super::gain_widgets(ui, &self.specs, *shared_axes, &mut c.typed, &mut c.refused)
        {
            actions.push(LiveAction::Gain(name, value));
        }
        actions
    }
}

/// Add SGP `k`'s part of `frames` to a live outcome (its samples and its ring's identification),
/// its history kept bounded (`recent_s` whole, `older` thinned), its time the last frame's.
fn push_live_frames(
    o: &mut crate::sim::request::RunOutcome,
    frames: &[crate::rig::live_state::LiveFrame],
    k: usize,
    recent_s: f64,
    older: usize,
    first_over: Option<f64>,
) {
    for f in frames {
        o.result.samples.push(f.samples[k]);
        o.result.identified.push(f.identified[k]);
    }
    let r = &mut o.result;
    crate::scene::bound_history_with(&mut r.samples, |s| s.t, recent_s, older, &mut r.identified);
    let last_t = frames.last().map_or(0.0, |f| f.t);
    o.scenario.duration = last_t;
    o.result.wall_time_s = last_t;
    if o.result.contact_limit_first_s.is_none() {
        o.result.contact_limit_first_s = first_over;
    }
}
