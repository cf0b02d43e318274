//! The studio's treatment plan (docs/plans.md, docs/studio.md): open, edit and save a plan for
//! the study's patient; the target as a Cobb angle or as the three vertebrae's moves; the
//! sessions; every edit re-checked in the background (one checker thread, the newest edit wins)
//! and the verdict and each session's margins shown; a session played on the machine in the 3D
//! view, its limiting limb or pad picked.

use super::StudioApp;
use crate::plan::check::{CheckCache, Depth, PlanCheck, check_with};
use crate::plan::file::{PlanFile, open_plan, parse_plan, plan_toml};
use crate::plan::{
    DRIVEN_RING_NAMES, Limits, Plan, PlanControl, Target, VertebraMove, rising_sessions,
};
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, Sender, channel};

/// The sessions' generator: how many, the fraction's rise, each session's times.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Schedule {
    pub sessions: usize,
    pub from: f64,
    pub to: f64,
    pub ramp_s: f64,
    pub hold_s: f64,
    pub release_s: f64,
}

impl Default for Schedule {
    fn default() -> Self {
        Self {
            sessions: 12,
            from: 0.3,
            to: 1.0,
            ramp_s: 2.0,
            hold_s: 5.0,
            release_s: 2.0,
        }
    }
}

type CheckResult = (u64, Result<PlanCheck, String>);

/// The plan being edited and its latest check.
pub struct PlanEditor {
    /// Where the plan is opened from and saved to.
    pub path: String,
    pub file: PlanFile,
    pub schedule: Schedule,
    /// The check of the latest edit, once it arrives (its preview first, then the full check);
    /// `checking` until the full check arrives.
    pub check: Option<PlanCheck>,
    pub checking: bool,
    pub error: Option<String>,
    pub message: String,
    jobs: Sender<(u64, Plan)>,
    done: Receiver<CheckResult>,
    latest: u64,
    /// The newest edit's number, shared with the checker (which drops a superseded check).
    newest: Arc<AtomicU64>,
    /// The session last sent to the live rig: what its check planned, kept as it was when it
    /// was sent (a later edit does not change it), beside what the rig has measured since.
    pub sent: Option<SentSession>,
}

/// A plan session on the live rig: its planned peaks beside the measured ones.
#[derive(Clone, Debug)]
pub struct SentSession {
    /// 1-based, as the panel lists it.
    pub session: usize,
    /// The session's check when it was sent: what the motion needs (inverse dynamics) and
    /// what the closed loop would do.
    pub planned: crate::plan::check::SessionCheck,
    /// Stroke, actuator force and pad force measured since it was sent (the rig's frames).
    pub measured: [crate::sim::limits::LimitWatch; 3],
}

impl PlanEditor {
    /// A plan for the study's patient (its landmarks and machine): target 10 deg below the
    /// patient's Cobb angle, 12 sessions rising from 30 % to 100 %. Nothing is checked yet.
    pub fn new(landmarks: PathBuf, machine: PathBuf, wake: impl Fn() + Send + 'static) -> Self {
        let (jobs, job_rx) = channel::<(u64, Plan)>();
        let (done_tx, done) = channel::<CheckResult>();
        let newest = Arc::new(AtomicU64::new(0));
        let seen = Arc::clone(&newest);
        std::thread::Builder::new()
            .name("scolio-plan".into())
            .spawn(move || {
                // Each edit: a preview (no closed loops) at once, then the full check, both sent;
                // a newer edit stops the full check between sessions and goes first. What an
                // edit did not change is taken from the checks before it (`CheckCache`): a
                // preview whose closed loops were all kept is the full check, sent once.
                let mut cache = CheckCache::default();
                while let Ok(mut next) = job_rx.recv() {
                    while let Ok(newer) = job_rx.try_recv() {
                        next = newer;
                    }
                    let (generation, plan) = next;
                    let wanted = || seen.load(Ordering::Relaxed) == generation;
                    for depth in [Depth::Preview, Depth::Full] {
                        if !wanted() {
                            break;
                        }
                        let r = check_with(&plan, depth, &wanted, &mut cache);
                        let finished = r.as_ref().map_or(true, |c| c.depth == Depth::Full);
                        wake();
                        if done_tx.send((generation, r)).is_err() {
                            return;
                        }
                        if finished {
                            break; // an error, or the full check already
                        }
                    }
                }
            })
            .expect("the plan checker starts");
        let schedule = Schedule::default();
        let mut file = PlanFile {
            name: "plan".into(),
            landmarks,
            machine,
            scan: None,
            target: Target::Cobb(0.0),
            sessions: Vec::new(),
            limits: Limits::default(),
            control: PlanControl::default(),
            torso: None,
        };
        let before = crate::io::landmarks::load_landmarks(&file.landmarks)
            .map(|l| crate::plan::major_cobb(&l.spine))
            .unwrap_or(20.0);
        file.target = Target::Cobb((before - 10.0).max(0.0).round());
        let mut editor = Self {
            path: "plan.toml".into(),
            file,
            schedule,
            check: None,
            checking: false,
            error: None,
            message: String::new(),
            jobs,
            done,
            latest: 0,
            newest,
            sent: None,
        };
        editor.apply_schedule();
        editor
    }

    /// The sessions from the schedule.
    pub fn apply_schedule(&mut self) {
        let s = &self.schedule;
        self.file.sessions = rising_sessions(
            s.sessions.clamp(1, 200),
            s.from.clamp(0.0, 1.0),
            s.to.clamp(0.0, 1.0),
            s.ramp_s.max(0.1),
            s.hold_s.max(0.0),
            s.release_s.max(0.1),
        );
    }

    /// An edit was made: check the plan in the background (the newest edit wins).
    pub fn recheck(&mut self) {
        match open_plan(&self.file) {
            Ok(plan) => {
                self.latest += 1;
                self.newest.store(self.latest, Ordering::Relaxed);
                self.checking = true;
                self.error = None;
                let _ = self.jobs.send((self.latest, plan));
            }
            Err(e) => {
                self.error = Some(e.to_string());
                self.checking = false;
            }
        }
    }

    /// Take the check of the latest edit if it arrived (a preview, or the full check). Returns
    /// whether one did.
    pub fn poll(&mut self) -> bool {
        let mut changed = false;
        while let Ok((generation, r)) = self.done.try_recv() {
            if generation != self.latest {
                continue;
            }
            changed = true;
            match r {
                Ok(c) => {
                    self.checking = c.depth != Depth::Full;
                    self.check = Some(c);
                    self.error = None;
                }
                Err(e) => {
                    self.checking = false;
                    self.error = Some(e);
                }
            }
        }
        changed
    }

    /// Whether the check shown is a preview (no closed loops yet).
    pub fn previewing(&self) -> bool {
        self.check
            .as_ref()
            .is_some_and(|c| c.depth == Depth::Preview)
    }

    /// Wait (up to `timeout`) for the latest edit's check: for tests and scripts.
    pub fn wait(&mut self, timeout: std::time::Duration) -> bool {
        let until = std::time::Instant::now() + timeout;
        while self.checking && std::time::Instant::now() < until {
            if !self.poll() {
                std::thread::sleep(std::time::Duration::from_millis(10));
            }
        }
        !self.checking
    }

    /// Open the plan at `path`: its file, its sessions, a check.
    pub fn open(&mut self) {
        let path = PathBuf::from(self.path.trim());
        let read = crate::io::read_text(&path).and_then(|t| parse_plan(&t, &path));
        match read {
            Ok(f) => {
                self.file = f;
                self.message = format!("opened {}", path.display());
                self.recheck();
            }
            Err(e) => self.message = e.to_string(),
        }
    }

    /// Save the plan to `path` (its patient's paths relative to the file's folder).
    pub fn save(&mut self) {
        let path = PathBuf::from(self.path.trim());
        let dir = path.parent().map(PathBuf::from).unwrap_or_default();
        self.message = match std::fs::write(&path, plan_toml(&self.file, &dir)) {
            Ok(()) => format!("saved {}", path.display()),
            Err(e) => format!("{}: {e}", path.display()),
        };
    }
}

/// The limb, pad or ring a check's first violation names (`SGP2 limb 3`, `T7 pad 4`, `SGP1`).
pub fn limiting_part(at: &str) -> Option<super::viewport::Picked> {
    use super::viewport::Picked;
    let words: Vec<&str> = at.split_whitespace().collect();
    let number = |w: &str| w.parse::<usize>().ok().filter(|n| *n >= 1).map(|n| n - 1);
    match words.as_slice() {
        [sgp, "limb" | "actuator", i] => {
            let k = number(sgp.strip_prefix("SGP")?)?;
            Some(Picked::Limb(k, number(i)?))
        }
        [ring, "pad", i] => {
            let k = DRIVEN_RING_NAMES.iter().position(|v| v == ring)?;
            Some(Picked::Pad(k, number(i)?))
        }
        [sgp] => Some(Picked::Ring(number(sgp.strip_prefix("SGP")?)? + 1)),
        _ => None,
    }
}

impl StudioApp {
    /// Play session `k` (0-based) of the plan checked: the machine's closed loop on its
    /// trajectory with the study's controllers, shown as a machine run; the limiting part picked.
    pub fn play_session(&mut self, k: usize) {
        let Some(check) = &self.plan_editor.check else {
            return;
        };
        let Some(patient) = self.patient.clone() else {
            return;
        };
        let (req, ex, torso) = match self.study.machine_request() {
            Ok(x) => x,
            Err(e) => {
                self.shown.error = Some(e);
                return;
            }
        };
        let Some(torso_model) = torso.clone() else {
            self.shown.error = Some("the study's machine has no coupled torso".into());
            return;
        };
        let Some(session) = self.plan_editor.file.sessions.get(k).copied() else {
            return;
        };
        let targets = crate::plan::sgp_targets(&ex, &torso_model, &check.moves, session.fraction);
        let trajectory = match crate::plan::session_trajectory(&ex, &targets, &session) {
            Ok(t) => t,
            Err(e) => {
                self.shown.error = Some(e);
                return;
            }
        };
        let name = format!("{}: session {}", self.plan_editor.file.name, k + 1);
        self.view.picked = check
            .sessions
            .get(k)
            .and_then(|s| {
                s.inverse_dynamics
                    .iter()
                    .chain(s.closed_loop.iter().flat_map(|c| &c.limits))
                    .min_by(|a, b| (a.margin / a.allowed).total_cmp(&(b.margin / b.allowed)))
            })
            .and_then(|p| limiting_part(&p.at));
        self.transport.t = 0.0;
        self.transport.playing = true;
        self.worker.submit(
            super::worker::Request::Machine {
                request: Box::new(req),
                machine: std::sync::Arc::new((ex, torso)),
                on: Some((name, Box::new(trajectory))),
            },
            patient,
        );
    }

    /// Send session `k` (0-based) of the plan checked to the live rig: each SGP's target as its
    /// offset from rest on the rig, reached in the session's ramp time, enabled with the control
    /// panel's controller (clamped to the envelope as every set-point is). The release is the
    /// operator's (the control panel's targets back to rest).
    pub fn send_session_to_rig(&mut self, k: usize) -> Result<(), String> {
        let check = self
            .plan_editor
            .check
            .as_ref()
            .ok_or("check the plan first")?;
        let session = *self
            .plan_editor
            .file
            .sessions
            .get(k)
            .ok_or(format!("the plan has no session {}", k + 1))?;
        let planned = check
            .sessions
            .get(k)
            .cloned()
            .ok_or(format!("the check has no session {}", k + 1))?;
        let live = self.live.view.as_mut().ok_or("connect to the rig first")?;
        let m = &live.machine;
        let measured = super::state::live_limits_start(&m.exoskeleton);
        let targets =
            crate::plan::sgp_targets(&m.exoskeleton, &m.torso, &check.moves, session.fraction);
        let c = &mut live.control;
        for (j, t) in targets.iter().enumerate() {
            let (to, rest) = (t.to_xyz_angles(), m.rest_chi(j));
            c.targets[j] = std::array::from_fn(|i| {
                let d = to[i] - rest[i];
                if i < 3 { d * 1e3 } else { d.to_degrees() }
            });
        }
        c.duration_s = session.ramp_s;
        if c.controller == crate::rig::protocol::ControllerId::None {
            c.controller = crate::rig::protocol::ControllerId::Ic;
        }
        self.live_set_point(true)?;
        self.plan_editor.sent = Some(SentSession {
            session: k + 1,
            planned,
            measured,
        });
        if let Some(l) = &mut self.live.view {
            // Timed: the release follows the hold by itself (any other command cancels it).
            l.release = Some(super::live::PendingRelease {
                at: std::time::Instant::now()
                    + std::time::Duration::from_secs_f64(session.ramp_s + session.hold_s),
                release_s: session.release_s,
                session: k + 1,
            });
            l.control.message = format!(
                "session {} sent to the rig ({:.0} %, {} s ramp, {} s hold, then {} s release); {}",
                k + 1,
                session.fraction * 100.0,
                session.ramp_s,
                session.hold_s,
                session.release_s,
                l.control.message
            );
        }
        Ok(())
    }
}

/// What the treatment panel asks of the app.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PlanAction {
    /// Play session k (0-based) through the worker.
    Play(usize),
    /// Send session k (0-based) to the connected rig.
    ToRig(usize),
}

impl PlanEditor {
    /// The treatment panel: the plan file, the target, the schedule, the limits, the check and
    /// its sessions; `live` when a rig is connected (a session can go to it). What the user
    /// asked of the app: play a session, or send it to the rig.
    pub fn ui(
        &mut self,
        ui: &mut egui::Ui,
        dialogs: &mut super::file_dialog::FileDialogs,
        live: bool,
    ) -> Option<PlanAction> {
        ui.heading("Treatment plan");
        let mut edited = false;
        let e = self;
        ui.horizontal(|ui| {
            let l = ui.label("plan file");
            ui.add(egui::TextEdit::singleline(&mut e.path).desired_width(140.0))
                .labelled_by(l.id);
            dialogs.button(ui, super::file_dialog::PathField::Plan);
            let chosen = dialogs.take_for(super::file_dialog::PathField::Plan);
            if let Some(p) = &chosen {
                e.path = p.display().to_string();
            }
            if ui.button("Open plan").clicked() || chosen.is_some() {
                e.open();
            }
            if ui.button("Save plan").clicked() {
                e.save();
            }
        });
        let mut cobb = matches!(e.file.target, Target::Cobb(_));
        ui.horizontal(|ui| {
            ui.label("target:");
            if ui.radio_value(&mut cobb, true, "Cobb angle").changed() {
                e.file.target = Target::Cobb(20.0);
                edited = true;
            }
            if ui.radio_value(&mut cobb, false, "vertebra moves").changed() {
                e.file.target =
                    Target::Moves(e.check.as_ref().map_or(Default::default(), |c| c.moves));
                edited = true;
            }
        });
        match &mut e.file.target {
            Target::Cobb(c) => {
                edited |= ui
                    .add(egui::Slider::new(c, 0.0..=60.0).text("target Cobb (deg)"))
                    .changed();
            }
            Target::Moves(moves) => {
                egui::Grid::new("plan moves").show(ui, |ui| {
                    for h in ["", "coronal mm", "sagittal mm", "axial mm", "derot deg"] {
                        ui.label(h);
                    }
                    ui.end_row();
                    for (v, m) in DRIVEN_RING_NAMES.iter().zip(moves.iter_mut()) {
                        let row = ui.label(*v);
                        let VertebraMove {
                            coronal_mm,
                            sagittal_mm,
                            axial_mm,
                            derotation_deg,
                        } = m;
                        for x in [coronal_mm, sagittal_mm, axial_mm, derotation_deg] {
                            edited |= ui
                                .add(egui::DragValue::new(x).speed(0.1))
                                .labelled_by(row.id)
                                .changed();
                        }
                        ui.end_row();
                    }
                });
            }
        }
        let s = &mut e.schedule;
        let mut sched = false;
        let mut field = |ui: &mut egui::Ui, name: &str, d: egui::DragValue| {
            let l = ui.label(name);
            sched |= ui.add(d).labelled_by(l.id).changed();
        };
        ui.horizontal(|ui| {
            field(
                ui,
                "sessions",
                egui::DragValue::new(&mut s.sessions).range(1..=200),
            );
            field(
                ui,
                "from",
                egui::DragValue::new(&mut s.from)
                    .range(0.0..=1.0)
                    .speed(0.01),
            );
            field(
                ui,
                "to",
                egui::DragValue::new(&mut s.to).range(0.0..=1.0).speed(0.01),
            );
        });
        ui.horizontal(|ui| {
            for (name, x) in [
                ("ramp s", &mut s.ramp_s),
                ("hold s", &mut s.hold_s),
                ("release s", &mut s.release_s),
            ] {
                field(
                    ui,
                    name,
                    egui::DragValue::new(x).range(0.0..=60.0).speed(0.1),
                );
            }
        });
        if sched {
            e.apply_schedule();
            edited = true;
        }
        if ui.button("Check plan").clicked() {
            edited = true;
        }
        if edited {
            e.recheck();
        }
        if e.checking {
            ui.horizontal(|ui| {
                ui.spinner();
                ui.label(if e.previewing() {
                    "preview (what the plan needs of the machine); the closed loops are running"
                } else {
                    "checking"
                });
            });
        }
        if let Some(err) = &e.error {
            ui.colored_label(egui::Color32::LIGHT_RED, err);
        }
        if !e.message.is_empty() {
            ui.small(&e.message);
        }
        let mut play = None;
        let mut to_rig = None;
        if let Some(c) = &e.check {
            let verdict = match &c.first_violation {
                None => (egui::Color32::LIGHT_GREEN, "feasible".to_string()),
                Some(v) if v.by == "planner" => (
                    egui::Color32::LIGHT_RED,
                    format!("out of reach: the moves reach {:.1} deg", v.value),
                ),
                Some(v) => (
                    egui::Color32::LIGHT_RED,
                    format!(
                        "not feasible: {} at {} in session {} ({:.1} of {:.1})",
                        v.limit, v.at, v.session, v.value, v.allowed
                    ),
                ),
            };
            let so_far = if c.depth == Depth::Preview {
                " (so far: the closed loops are not in yet)"
            } else {
                ""
            };
            ui.colored_label(verdict.0, format!("{}{so_far}", verdict.1));
            ui.label(format!(
                "Cobb {:.1} -> {:.1} deg; {:.0} % of it within every limit ({:.1} deg)",
                c.cobb_before_deg,
                c.cobb_after_deg,
                c.feasible_fraction * 100.0,
                c.cobb_at_feasible_fraction_deg
            ));
            egui::Grid::new("plan sessions")
                .striped(true)
                .show(ui, |ui| {
                    for h in [
                        "session",
                        "fraction",
                        "Cobb (vertebrae)",
                        "rings' curve",
                        "least margin",
                        "",
                    ] {
                        ui.label(h);
                    }
                    ui.end_row();
                    for (i, s) in c.sessions.iter().enumerate() {
                        let least = s
                            .inverse_dynamics
                            .iter()
                            .chain(s.closed_loop.iter().flat_map(|c| &c.limits))
                            .chain(&s.hold_limits)
                            .min_by(|a, b| {
                                (a.margin / a.allowed).total_cmp(&(b.margin / b.allowed))
                            });
                        ui.label(format!("{}", s.session));
                        ui.label(format!("{:.0} %", s.times.fraction * 100.0));
                        ui.label(format!("{:.1} deg", s.cobb_deg));
                        ui.label(format!("{:.1} deg", s.spine_at_hold.rings_cobb_deg));
                        match least {
                            Some(p) => {
                                let pct = 100.0 * p.margin / p.allowed;
                                let text = format!("{pct:.0} % {} ({})", p.name, p.at);
                                if p.passed() {
                                    ui.colored_label(egui::Color32::LIGHT_RED, text);
                                } else {
                                    ui.label(text);
                                }
                            }
                            None => {
                                ui.label("");
                            }
                        }
                        if ui.button(format!("play {}", i + 1)).clicked() {
                            play = Some(i);
                        }
                        if live && ui.button(format!("to rig {}", i + 1)).clicked() {
                            to_rig = Some(i);
                        }
                        ui.end_row();
                    }
                });
        }
        if let (true, Some(sent)) = (live, &e.sent) {
            planned_beside_measured(ui, sent);
        }
        play.map(PlanAction::Play).or(to_rig.map(PlanAction::ToRig))
    }
}

/// The session sent to the rig, limit by limit: what the plan needs of the machine (inverse
/// dynamics), what its closed loop would do, and what the rig has measured since it was sent.
fn planned_beside_measured(ui: &mut egui::Ui, sent: &SentSession) {
    ui.label(format!(
        "session {} on the rig: planned beside measured",
        sent.session
    ));
    egui::Grid::new("planned measured")
        .striped(true)
        .show(ui, |ui| {
            for h in ["limit", "needs", "closed loop", "measured", "allowed"] {
                ui.label(h);
            }
            ui.end_row();
            let peak = |p: Option<&crate::sim::limits::LimitWatch>| {
                p.map_or("n/a".into(), |p| format!("{:.1} {}", p.peak, p.unit))
            };
            // The plan's peaks and the rig's limits in the same order: stroke, actuator force,
            // pad force.
            for (j, m) in sent.measured.iter().enumerate() {
                ui.label(m.name);
                ui.label(peak(sent.planned.inverse_dynamics.get(j)));
                ui.label(peak(
                    sent.planned
                        .closed_loop
                        .as_ref()
                        .and_then(|c| c.limits.get(j)),
                ));
                let text = format!("{:.1} {}", m.peak, m.unit);
                if m.reached_at.is_some() {
                    ui.colored_label(egui::Color32::LIGHT_RED, text);
                } else {
                    ui.label(text);
                }
                ui.label(format!("{:.0} {}", m.allowed, m.unit));
                ui.end_row();
            }
        });
}
