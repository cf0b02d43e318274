//! The studio's clinic (docs/studio.md "Clinic"): the clinic store the study names (`[clinic]
//! db`), its patients to pick from (a patient picked, their scan and landmarks are loaded from
//! the store), the patient's course in a window (the sessions, planned against achieved), and
//! the live session filed at its start and completed at its end (docs/clinic.md "Live
//! sessions"). The store lives on a thread of its own, so that a slow PostgreSQL server never
//! stalls a frame; that thread also beats for the live session filed, and every answer wakes
//! the window.

use crate::clinic::course::CourseReport;
use crate::clinic::files::PlanRecord;
use crate::clinic::live::{HEARTBEAT_MS, LiveSessionRow, LiveState, STALE_AFTER_MS};
use crate::clinic::session::RINGS;
use crate::clinic::{Location, Patient, Store};
use std::path::{Path, PathBuf};
use std::sync::mpsc::{Receiver, RecvTimeoutError, Sender, channel};
use std::time::Duration;

/// What the studio asks of the store's thread: a store to open, or work on the one open.
enum Job {
    Open { db: String, user: String },
    On(StoreJob),
}

/// Work on the store open.
enum StoreJob {
    Course(String),
    PatientFiles {
        code: String,
        cache: PathBuf,
    },
    /// File a live session running; the thread beats for it until it is completed.
    BeginLive {
        code: String,
        log_dir: PathBuf,
        machine: Option<PathBuf>,
        plan: Option<i64>,
    },
    /// Update the patient's torso from their new sessions (`clinic course update`).
    CourseUpdate {
        code: String,
        machine: Option<PathBuf>,
    },
    /// Complete the live session filed last.
    CompleteLive {
        plan_session: Option<i64>,
    },
}

/// What the store's thread answers.
enum Reply {
    Opened {
        location: String,
        version: i64,
        patients: Vec<Patient>,
        recovered: Vec<LiveSessionRow>,
    },
    Course(Box<Course>),
    PatientFiles {
        code: String,
        scan: PathBuf,
        landmarks: PathBuf,
    },
    LiveBegun {
        id: i64,
        code: String,
    },
    /// Recovery (another studio's, or `clinic session recover`) took the row for dead.
    LiveTaken(i64, LiveState),
    LiveCompleted(Box<LiveSessionRow>),
    /// A course update's outcome, a line per session.
    CourseUpdated {
        code: String,
        lines: Vec<String>,
    },
    /// A completion asked for where no live session was filed (its filing failed, and said so).
    NothingToComplete,
    Failed(String),
    /// The heartbeat failed (the store unreachable): said, not an answer to a job.
    BeatFailed(String),
}

impl Reply {
    /// Whether it answers a job sent (the heartbeat's replies come unasked).
    fn answers_job(&self) -> bool {
        !matches!(self, Self::LiveTaken(..) | Self::BeatFailed(_))
    }
}

/// A patient's course as the course window shows it.
#[derive(Clone, Debug)]
pub struct Course {
    pub report: CourseReport,
    /// Every live session filed for the patient, running, completed or interrupted.
    pub live: Vec<LiveSessionRow>,
    pub plans: Vec<PlanRecord>,
}

/// The store's thread: jobs in, replies out, `wake` after each reply.
struct StoreThread {
    jobs: Option<Sender<Job>>,
    replies: Receiver<Reply>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl StoreThread {
    fn spawn(wake: impl Fn() + Send + 'static) -> Result<Self, String> {
        let (jobs, inbox) = channel::<Job>();
        let (outbox, replies) = channel();
        let thread = std::thread::Builder::new()
            .name("scolio-clinic".into())
            .spawn(move || {
                serve(&inbox, &|r| {
                    // The studio gone: nothing to tell (its last jobs were still done).
                    let _ = outbox.send(r);
                    wake();
                })
            })
            .map_err(|e| format!("the clinic store's thread could not start: {e}"))?;
        Ok(Self {
            jobs: Some(jobs),
            replies,
            thread: Some(thread),
        })
    }

    fn send(&self, job: Job) -> Result<(), String> {
        self.jobs
            .as_ref()
            .and_then(|j| j.send(job).ok())
            .ok_or_else(|| "the clinic store's thread stopped".into())
    }
}

impl Drop for StoreThread {
    /// The jobs queued (a live session's completion above all) are done before the studio
    /// ends.
    fn drop(&mut self) {
        self.jobs = None;
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn serve(inbox: &Receiver<Job>, reply: &dyn Fn(Reply)) {
    let mut store: Option<Store> = None;
    // The live session filed running, which this thread beats for.
    let mut live: Option<i64> = None;
    let beat = Duration::from_millis(HEARTBEAT_MS as u64);
    loop {
        let job = match inbox.recv_timeout(beat) {
            Ok(job) => job,
            Err(RecvTimeoutError::Timeout) => {
                if let (Some(s), Some(id)) = (store.as_mut(), live) {
                    match s.live_heartbeat(id) {
                        Ok(LiveState::Running) => {}
                        Ok(state) => {
                            live = None;
                            reply(Reply::LiveTaken(id, state));
                        }
                        Err(e) => reply(Reply::BeatFailed(format!(
                            "live session {id}'s heartbeat: {e}"
                        ))),
                    }
                }
                continue;
            }
            Err(RecvTimeoutError::Disconnected) => return,
        };
        let job = match job {
            Job::Open { db, user } => {
                match open(&db, &user) {
                    Ok((s, r)) => {
                        store = Some(s);
                        live = None;
                        reply(r);
                    }
                    Err(e) => reply(Reply::Failed(e)),
                }
                continue;
            }
            Job::On(job) => job,
        };
        let Some(s) = store.as_mut() else {
            reply(Reply::Failed("no clinic store is open".into()));
            continue;
        };
        reply(match job {
            StoreJob::Course(code) => course(s, &code),
            StoreJob::PatientFiles { code, cache } => patient_files(s, &code, &cache),
            StoreJob::BeginLive {
                code,
                log_dir,
                machine,
                plan,
            } => match s.begin_live_session(&code, &log_dir, machine.as_deref(), plan, None) {
                Ok(id) => {
                    live = Some(id);
                    Reply::LiveBegun { id, code }
                }
                Err(e) => Reply::Failed(format!("the live session could not be filed: {e}")),
            },
            StoreJob::CourseUpdate { code, machine } => {
                let lines = crate::clinic::replan::course_update(
                    s,
                    &code,
                    machine.as_deref(),
                    &Default::default(),
                    &Default::default(),
                );
                match lines {
                    Ok(lines) => Reply::CourseUpdated { code, lines },
                    Err(e) => Reply::Failed(format!("{code}'s torso update: {e}")),
                }
            }
            StoreJob::CompleteLive { plan_session } => match live.take() {
                Some(id) => match s.complete_live_session(id, plan_session) {
                    Ok(row) => Reply::LiveCompleted(Box::new(row)),
                    Err(e) => Reply::Failed(format!(
                        "live session {id} could not be completed ({e}); it stays running, \
                         and recovery files its log"
                    )),
                },
                None => Reply::NothingToComplete,
            },
        });
    }
}

fn open(db: &str, user: &str) -> Result<(Store, Reply), String> {
    let location = Location::parse(db).map_err(|e| format!("clinic store: {e}"))?;
    let shown = location.to_string();
    let mut store = Store::open(location, user).map_err(|e| format!("{shown}: {e}"))?;
    let version = store.version().map_err(|e| format!("{shown}: {e}"))?;
    // A studio or recorder that died with a session running: filed now, marked interrupted.
    let recovered = store
        .recover_live_sessions(STALE_AFTER_MS)
        .map_err(|e| format!("{shown}: recovering live sessions: {e}"))?;
    let patients = store.patients().map_err(|e| format!("{shown}: {e}"))?;
    Ok((
        store,
        Reply::Opened {
            location: shown,
            version,
            patients,
            recovered,
        },
    ))
}

fn course(s: &mut Store, code: &str) -> Reply {
    let read = |s: &mut Store| -> Result<Course, crate::clinic::ClinicError> {
        Ok(Course {
            report: s.course(code)?,
            live: s.live_sessions(code)?,
            plans: s.plans(code)?,
        })
    };
    match read(s) {
        Ok(c) => Reply::Course(Box::new(c)),
        Err(e) => Reply::Failed(format!("{code}'s course: {e}")),
    }
}

/// The patient's newest scan and landmarks, written from the store into `cache` (one folder per
/// content hash, under the name each was filed with, so a mesh keeps its extension).
fn patient_files(s: &mut Store, code: &str, cache: &Path) -> Reply {
    let run = |s: &mut Store| -> Result<(PathBuf, PathBuf), String> {
        let files = s.files(code).map_err(|e| e.to_string())?;
        let mut out = Vec::new();
        for kind in ["scan", "landmarks"] {
            let f = files.iter().rev().find(|f| f.kind == kind).ok_or_else(|| {
                format!("{code} has no {kind} filed (scolio clinic scan add {code} SCAN LANDMARKS)")
            })?;
            let name = Path::new(&f.name)
                .file_name()
                .map_or_else(|| kind.into(), |n| n.to_string_lossy().into_owned());
            let dir = cache.join(&f.sha256);
            let path = dir.join(name);
            if !path.is_file() {
                let bytes = s.file_content(&f.sha256).map_err(|e| e.to_string())?;
                std::fs::create_dir_all(&dir)
                    .and_then(|()| std::fs::write(&path, bytes))
                    .map_err(|e| format!("{}: {e}", path.display()))?;
            }
            out.push(path);
        }
        let landmarks = out.pop().expect("two files");
        Ok((out.pop().expect("two files"), landmarks))
    };
    match run(s) {
        Ok((scan, landmarks)) => Reply::PatientFiles {
            code: code.into(),
            scan,
            landmarks,
        },
        Err(e) => Reply::Failed(format!("{code}'s files: {e}")),
    }
}

/// Which figure of the rings the course window plots.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RingFigure {
    /// The pose at the hold, planned against achieved, on one axis.
    Pose(usize),
    /// The identified stiffness on one axis.
    Stiffness(usize),
}

/// The studio's clinic panel: the store, its patients, the one picked, their course.
pub struct ClinicPanel {
    /// The store as typed: a SQLite file's path or a PostgreSQL URL.
    pub db: String,
    /// Who changes are audited under: the study's `[clinic] user`, or the OS user.
    pub user: String,
    thread: Option<StoreThread>,
    /// The store open, in words (a URL's password hidden), and its schema version.
    pub opened: Option<(String, i64)>,
    pub patients: Vec<Patient>,
    /// The patient picked (their files load into the study).
    pub picked: Option<String>,
    pub course: Option<Course>,
    pub course_open: bool,
    /// The plan the next live session delivers (the store's number); `None`: none named.
    pub plan: Option<i64>,
    /// The live session filed running: its number once the store answered.
    pub live: Option<Option<i64>>,
    pub figure: RingFigure,
    /// The last thing the store said.
    pub message: String,
    /// Jobs sent and not answered yet.
    pub pending: usize,
    /// Where the patients' files from the store are written to be loaded.
    pub cache_dir: PathBuf,
    /// A session was filed since the last torso update: the course window offers one.
    pub offer_update: bool,
    /// The last torso update's lines, a line per session.
    pub update_lines: Vec<String>,
}

impl Default for ClinicPanel {
    fn default() -> Self {
        Self {
            db: crate::study::DEFAULT_CLINIC_DB.into(),
            user: crate::clinic::os_user(),
            thread: None,
            opened: None,
            patients: Vec::new(),
            picked: None,
            course: None,
            course_open: false,
            plan: None,
            live: None,
            figure: RingFigure::Pose(0),
            message: String::new(),
            pending: 0,
            cache_dir: std::env::temp_dir().join("scolio-clinic-files"),
            offer_update: false,
            update_lines: Vec::new(),
        }
    }
}

/// What the store's answers ask of the studio.
pub enum ClinicEvent {
    /// The picked patient's files, to load as the study's patient.
    PatientFiles { scan: PathBuf, landmarks: PathBuf },
}

impl ClinicPanel {
    fn send(&mut self, job: Job, wake: impl Fn() + Send + 'static) {
        if self.thread.is_none() {
            match StoreThread::spawn(wake) {
                Ok(t) => self.thread = Some(t),
                Err(e) => {
                    self.message = e;
                    return;
                }
            }
        }
        match self.thread.as_ref().map(|t| t.send(job)) {
            Some(Ok(())) => self.pending += 1,
            Some(Err(e)) => self.message = e,
            None => {}
        }
    }

    /// Open the store named in `db` (its migrations run, its interrupted live sessions
    /// recovered, its patients listed).
    pub fn open(&mut self, wake: impl Fn() + Send + 'static) {
        let (db, user) = (self.db.trim().to_string(), self.user.clone());
        self.opened = None;
        self.patients.clear();
        self.course = None;
        self.message = "opening the clinic store...".into();
        self.send(Job::Open { db, user }, wake);
    }

    /// Pick the patient under `code`: their files and course are asked for.
    pub fn pick(&mut self, code: &str, wake: impl Fn() + Send + Clone + 'static) {
        self.picked = Some(code.to_string());
        self.course = None;
        self.plan = None;
        let cache = self.cache_dir.clone();
        self.send(
            Job::On(StoreJob::PatientFiles {
                code: code.into(),
                cache,
            }),
            wake.clone(),
        );
        self.send(Job::On(StoreJob::Course(code.into())), wake);
    }

    /// File a live session running for the patient picked, its log going to `log_dir`.
    /// Nothing is filed without a store open and a patient picked (the message says so).
    pub fn begin_live(
        &mut self,
        log_dir: &Path,
        machine: Option<&Path>,
        wake: impl Fn() + Send + 'static,
    ) {
        let (Some(_), Some(code)) = (&self.opened, self.picked.clone()) else {
            self.message = "this live session is not filed: no clinic store open and patient \
                            picked (its log is on disk; `scolio clinic session import` files it)"
                .into();
            return;
        };
        self.live = Some(None);
        self.send(
            Job::On(StoreJob::BeginLive {
                code,
                log_dir: log_dir.to_path_buf(),
                machine: machine.map(Path::to_path_buf),
                plan: self.plan,
            }),
            wake,
        );
    }

    /// Update the picked patient's torso from their sessions filed since its last revision,
    /// which ran on `machine` (`None`: the shipped machine).
    pub fn update_torso(&mut self, machine: Option<&Path>, wake: impl Fn() + Send + 'static) {
        let Some(code) = self.picked.clone() else {
            return;
        };
        let machine = machine.map(Path::to_path_buf);
        self.message = format!("updating {code}'s torso...");
        self.send(Job::On(StoreJob::CourseUpdate { code, machine }), wake);
    }

    /// The live session filed running ended: its log is filed and the row completed.
    pub fn complete_live(&mut self, plan_session: Option<i64>, wake: impl Fn() + Send + 'static) {
        if self.live.take().is_some() {
            self.send(Job::On(StoreJob::CompleteLive { plan_session }), wake);
        }
    }

    /// Take the store's answers; what they ask of the studio.
    pub fn poll(&mut self, wake: impl Fn() + Send + Clone + 'static) -> Vec<ClinicEvent> {
        let mut replies = Vec::new();
        if let Some(t) = &self.thread {
            while let Ok(r) = t.replies.try_recv() {
                replies.push(r);
            }
        }
        let mut events = Vec::new();
        for r in replies {
            if r.answers_job() {
                self.pending = self.pending.saturating_sub(1);
            }
            match r {
                Reply::Opened {
                    location,
                    version,
                    patients,
                    recovered,
                } => {
                    self.message = format!(
                        "{location}: schema version {version}, {} patient(s)",
                        patients.len()
                    );
                    for row in &recovered {
                        self.message += &format!(
                            "; live session {} of {} recovered as interrupted",
                            row.id, row.patient
                        );
                    }
                    self.patients = patients;
                    self.opened = Some((location, version));
                    let picked = self.picked.clone();
                    match picked {
                        Some(code) if self.patients.iter().any(|p| p.code == code) => {
                            self.pick(&code, wake.clone())
                        }
                        Some(code) => {
                            self.message += &format!("; no patient {code} in this store");
                            self.picked = None;
                        }
                        None => {}
                    }
                }
                Reply::Course(c) => {
                    if self.picked.as_deref() == Some(c.report.patient.code.as_str()) {
                        // The plan a live session delivers: the newest feasible one by default.
                        if self.plan.is_none() {
                            self.plan = c.plans.iter().rev().find(|p| p.feasible).map(|p| p.id);
                        }
                        self.course = Some(*c);
                    }
                }
                Reply::PatientFiles {
                    code,
                    scan,
                    landmarks,
                } => {
                    if self.picked.as_deref() == Some(code.as_str()) {
                        self.message = format!("{code}'s scan and landmarks loaded from the store");
                        events.push(ClinicEvent::PatientFiles { scan, landmarks });
                    }
                }
                Reply::LiveBegun { id, code } => {
                    if self.live == Some(None) {
                        self.live = Some(Some(id));
                    }
                    self.message = format!("live session {id} filed for {code}, running");
                    self.send(Job::On(StoreJob::Course(code)), wake.clone());
                }
                Reply::LiveTaken(id, state) => {
                    self.live = None;
                    self.message = format!(
                        "live session {id} was marked {} by a recovery (its heartbeat was \
                         missed); its log is on disk",
                        state.as_str()
                    );
                }
                Reply::LiveCompleted(row) => {
                    self.message = format!(
                        "live session {} completed{}{}",
                        row.id,
                        row.session_id
                            .map_or(String::new(), |s| format!(", filed as session {s}")),
                        row.note
                            .as_ref()
                            .map_or(String::new(), |n| format!(" ({n})"))
                    );
                    let code = row.patient.clone();
                    self.offer_update |= row.session_id.is_some();
                    if self.picked.as_deref() == Some(code.as_str()) {
                        self.send(Job::On(StoreJob::Course(code)), wake.clone());
                    }
                }
                Reply::CourseUpdated { code, lines } => {
                    self.offer_update = false;
                    self.message = match lines.len() {
                        0 => format!("{code}: no session filed since the last torso revision"),
                        n => format!("{code}'s torso: {n} session(s) read (below)"),
                    };
                    self.update_lines = lines;
                    if self.picked.as_deref() == Some(code.as_str()) {
                        self.send(Job::On(StoreJob::Course(code)), wake.clone());
                    }
                }
                Reply::NothingToComplete => {}
                Reply::Failed(e) | Reply::BeatFailed(e) => self.message = e,
            }
        }
        events
    }

    /// Wait (a test's or the exit's) until every job sent is answered, taking the answers.
    pub fn wait(
        &mut self,
        timeout: Duration,
        wake: impl Fn() + Send + Clone + 'static,
    ) -> Vec<ClinicEvent> {
        let end = std::time::Instant::now() + timeout;
        let mut events = Vec::new();
        while self.pending > 0 && std::time::Instant::now() < end {
            std::thread::sleep(Duration::from_millis(10));
            events.extend(self.poll(wake.clone()));
        }
        events
    }

    /// The source panel's section: the store (typed, or a SQLite file from the dialog), its
    /// patients.
    pub fn ui(
        &mut self,
        ui: &mut egui::Ui,
        dialogs: &mut super::file_dialog::FileDialogs,
        wake: impl Fn() + Send + Clone + 'static,
    ) {
        let field = super::file_dialog::PathField::ClinicStore;
        ui.horizontal(|ui| {
            let l = ui.label("store");
            ui.add(
                egui::TextEdit::singleline(&mut self.db)
                    .hint_text("clinic.sqlite or postgres://...")
                    .desired_width(120.0),
            )
            .labelled_by(l.id);
            dialogs.button(ui, field);
            let chosen = dialogs.take_for(field);
            if let Some(p) = &chosen {
                self.db = p.display().to_string();
            }
            if ui.button("Open store").clicked() || chosen.is_some() {
                self.open(wake.clone());
            }
        });
        if self.opened.is_some() {
            let mut chosen = None;
            ui.horizontal(|ui| {
                let l = ui.label("clinic patient");
                egui::ComboBox::from_id_salt("clinic patient")
                    .selected_text(self.picked.as_deref().unwrap_or("pick one"))
                    .show_ui(ui, |ui| {
                        for p in &self.patients {
                            let text = format!(
                                "{} ({}, {}, {}, Risser {})",
                                p.code, p.birth_year, p.sex, p.curve_type, p.risser
                            );
                            if ui
                                .selectable_label(self.picked.as_deref() == Some(&p.code), text)
                                .clicked()
                            {
                                chosen = Some(p.code.clone());
                            }
                        }
                    })
                    .response
                    .labelled_by(l.id);
                if self.picked.is_some() {
                    ui.toggle_value(&mut self.course_open, "Course");
                }
            });
            if let Some(code) = chosen {
                self.pick(&code, wake.clone());
                self.course_open = true;
            }
        }
        if let Some(Some(id)) = self.live {
            ui.small(format!("live session {id} filed, running"));
        }
        if !self.message.is_empty() {
            ui.small(&self.message);
        }
    }

    /// The course window: the sessions in order, the live sessions not completed, and the
    /// planned-against-achieved figures.
    /// `machine`: the machine file the sessions run on (the study's), for a torso update.
    pub fn course_window(
        &mut self,
        ctx: &egui::Context,
        machine: Option<&Path>,
        wake: impl Fn() + Send + 'static,
    ) {
        if !self.course_open {
            return;
        }
        let mut open = true;
        let title = match &self.picked {
            Some(code) => format!("Course of {code}"),
            None => "Course".into(),
        };
        egui::Window::new(title)
            .id(egui::Id::unique("clinic course"))
            .open(&mut open)
            .default_size([960.0, 600.0])
            // Over the 3D view, beside the source panel (which holds its toggle).
            .default_pos([330.0, 60.0])
            .show(ctx, |ui| match self.course.clone() {
                Some(c) => {
                    egui::ScrollArea::vertical()
                        .id_salt("course window")
                        .show(ui, |ui| self.course_ui(ui, &c, machine, wake));
                }
                None => {
                    ui.label("reading the course from the store...");
                }
            });
        self.course_open = open;
    }

    fn course_ui(
        &mut self,
        ui: &mut egui::Ui,
        c: &Course,
        machine: Option<&Path>,
        wake: impl Fn() + Send + 'static,
    ) {
        let p = &c.report.patient;
        ui.label(format!(
            "{}: born {}, {}, {}, Risser {}; {} session(s), {} radiograph(s)",
            p.code,
            p.birth_year,
            p.sex,
            p.curve_type,
            p.risser,
            c.report.sessions.len(),
            c.report.radiographs.len()
        ));
        ui.horizontal(|ui| {
            let l = ui.label("live sessions deliver");
            let text = self
                .plan
                .and_then(|id| c.plans.iter().find(|p| p.id == id))
                .map_or("no plan".to_string(), plan_text);
            egui::ComboBox::from_id_salt("clinic plan")
                .selected_text(text)
                .show_ui(ui, |ui| {
                    ui.selectable_value(&mut self.plan, None, "no plan");
                    for plan in &c.plans {
                        ui.selectable_value(&mut self.plan, Some(plan.id), plan_text(plan));
                    }
                })
                .response
                .labelled_by(l.id);
        });
        let mut update = false;
        ui.horizontal(|ui| {
            let label = "Update the torso from the new sessions";
            update = ui
                .add(egui::Button::new(label).selected(self.offer_update))
                .on_hover_text("scolio clinic course update: docs/clinic.md \"Torso revisions\"")
                .clicked();
            if self.offer_update {
                ui.small("a session was filed: what it identified can update the torso");
            }
        });
        if update {
            self.update_torso(machine, wake);
        }
        for line in &self.update_lines {
            ui.small(line.replace('\t', "  "));
        }
        ui.separator();
        egui::ScrollArea::vertical()
            .id_salt("course sessions")
            .max_height(170.0)
            .show(ui, |ui| sessions_grid(ui, c));
        ui.separator();
        ui.columns(3, |cols| {
            cobb_plot(&mut cols[0], c);
            self.ring_plot(&mut cols[1], c);
            torso_plot(&mut cols[2], c);
        });
        for r in &c.report.torso_revisions {
            ui.small(format!("torso revision {}: {}", r.revision, r.note));
        }
        for p in c.plans.iter().filter(|p| p.revises.is_some()) {
            ui.small(format!(
                "plan {} revises plan {} from the course's session {}: {}",
                p.id,
                p.revises.unwrap_or_default(),
                p.first_session,
                p.reason.as_deref().unwrap_or("")
            ));
        }
    }

    fn ring_plot(&mut self, ui: &mut egui::Ui, c: &Course) {
        const AXES: [&str; 6] = ["x", "y", "z", "alpha", "beta", "gamma"];
        ui.horizontal(|ui| {
            for (i, a) in AXES.iter().enumerate() {
                ui.selectable_value(&mut self.figure, RingFigure::Pose(i), *a)
                    .on_hover_text(format!("planned and achieved {a} at the hold"));
            }
        });
        ui.horizontal(|ui| {
            ui.label("stiffness");
            for (i, a) in AXES.iter().enumerate() {
                ui.selectable_value(&mut self.figure, RingFigure::Stiffness(i), *a);
            }
        });
        let (title, unit) = match self.figure {
            RingFigure::Pose(i) => (
                format!(
                    "rings at the hold: {} planned (dashed) and achieved",
                    AXES[i]
                ),
                if i < 3 { "mm" } else { "deg" },
            ),
            RingFigure::Stiffness(i) => (
                format!("identified stiffness, {}", AXES[i]),
                if i < 3 { "N/m" } else { "N m/rad" },
            ),
        };
        ui.label(title);
        let figure = self.figure;
        // Per ring: (planned, achieved) over the sessions.
        let series: Vec<(Series, Series)> = (0..RINGS.len())
            .map(|k| {
                let (mut planned, mut achieved) = (Vec::new(), Vec::new());
                for (n, s) in c.report.sessions.iter().enumerate() {
                    let Some(r) = s.record.rings.get(k) else {
                        continue;
                    };
                    let x = (n + 1) as f64;
                    match figure {
                        RingFigure::Pose(i) => {
                            if let Some(v) = r.planned {
                                planned.push([x, v[i]]);
                            }
                            if let Some(v) = r.achieved {
                                achieved.push([x, v[i]]);
                            }
                        }
                        RingFigure::Stiffness(i) => {
                            if let Some(v) = r.stiffness[i] {
                                achieved.push([x, v]);
                            }
                        }
                    }
                }
                (planned, achieved)
            })
            .collect();
        let ys: Vec<f64> = series
            .iter()
            .flat_map(|(p, a)| p.iter().chain(a).map(|v| v[1]))
            .collect();
        egui_plot::Plot::new(("course rings", format!("{figure:?}")))
            .height(220.0)
            .include_y(headroom(&ys))
            .legend(egui_plot::Legend::default())
            .x_axis_label("session")
            .y_axis_label(unit)
            .show(ui, |plot| {
                for (k, ring) in RINGS.iter().enumerate() {
                    let (planned, achieved) = series[k].clone();
                    let color = RING_COLORS[k];
                    if !planned.is_empty() {
                        plot.line(
                            egui_plot::Line::new(format!("{ring} planned"), planned)
                                .color(color)
                                .style(egui_plot::LineStyle::dashed_loose()),
                        );
                    }
                    let name = match figure {
                        RingFigure::Pose(_) => format!("{ring} achieved"),
                        RingFigure::Stiffness(_) => ring.to_string(),
                    };
                    if !achieved.is_empty() {
                        plot.line(
                            egui_plot::Line::new(name.clone(), achieved.clone()).color(color),
                        );
                        plot.points(
                            egui_plot::Points::new(name, achieved)
                                .color(color)
                                .radius(3.0),
                        );
                    }
                }
            });
    }
}

/// The patient's torso learnt over the sessions (`clinic course update`): each scale of the
/// plan's torso at each revision, its mean with a bar of one sd either side, and the revisions'
/// reasons.
fn torso_plot(ui: &mut egui::Ui, c: &Course) {
    use crate::plan::adapt::{SCALE_NAMES, SCALES};
    let revisions = &c.report.torso_revisions;
    if revisions.is_empty() {
        ui.label("torso: no revision yet, the plan's torso stands (scolio clinic course update)");
        return;
    }
    ui.label("the torso learnt: each scale on the plan's torso, +- 1 sd");
    // A revision's x: the number of the session it came from in the course's order.
    let x_of = |r: &crate::clinic::torso::TorsoRevision| {
        r.session_id
            .and_then(|id| c.report.sessions.iter().position(|s| s.record.id == id))
            .map_or(r.revision as f64, |n| (n + 1) as f64)
    };
    const COLORS: [egui::Color32; SCALES] = [
        RING_COLORS[0],
        RING_COLORS[1],
        RING_COLORS[2],
        egui::Color32::from_rgb(200, 200, 200),
    ];
    egui_plot::Plot::new("course torso")
        .height(250.0)
        .legend(egui_plot::Legend::default())
        .x_axis_label("session")
        .y_axis_label("scale")
        .include_y(1.0)
        .show(ui, |plot| {
            for (i, name) in SCALE_NAMES.iter().enumerate() {
                let means: Series = revisions
                    .iter()
                    .map(|r| [x_of(r), r.belief.scale(i)])
                    .collect();
                for r in revisions {
                    let (m, sd) = (r.belief.mean[i], r.belief.sd(i));
                    let x = x_of(r);
                    plot.line(
                        egui_plot::Line::new(*name, vec![[x, (m - sd).exp()], [x, (m + sd).exp()]])
                            .color(COLORS[i]),
                    );
                }
                plot.line(egui_plot::Line::new(*name, means.clone()).color(COLORS[i]));
                plot.points(
                    egui_plot::Points::new(*name, means)
                        .color(COLORS[i])
                        .radius(3.0),
                );
            }
        });
}

/// A figure's points, (x, y).
type Series = Vec<[f64; 2]>;

const RING_COLORS: [egui::Color32; 3] = [
    egui::Color32::from_rgb(230, 120, 60),
    egui::Color32::from_rgb(90, 170, 90),
    egui::Color32::from_rgb(80, 140, 230),
];

/// A y value above `ys` that leaves the plot's top for its legend (the top right corner), so
/// that no point is drawn under it.
fn headroom(ys: &[f64]) -> f64 {
    let (lo, hi) = ys
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &y| {
            (lo.min(y), hi.max(y))
        });
    if !lo.is_finite() {
        return 0.0;
    }
    hi + 0.8 * (hi - lo).max(0.1 * hi.abs()).max(1.0)
}

fn plan_text(p: &PlanRecord) -> String {
    format!("plan {}: {} ({})", p.id, p.name, p.verdict())
}

fn opt(v: Option<f64>, digits: usize) -> String {
    v.map_or("-".into(), |v| format!("{v:.digits$}"))
}

/// The sessions in the order they started, and the live sessions not completed (running, or
/// interrupted with their note).
fn sessions_grid(ui: &mut egui::Ui, c: &Course) {
    egui::Grid::new("course sessions grid")
        .striped(true)
        .show(ui, |ui| {
            for h in [
                "#",
                "started (UTC)",
                "plan: session",
                "s",
                "ended",
                "peak pad N",
                "peak actuator N",
                "e-stops",
                "Cobb planned",
                "Cobb achieved",
                "Cobb predicted",
            ] {
                ui.strong(h);
            }
            ui.end_row();
            for (n, s) in c.report.sessions.iter().enumerate() {
                let r = &s.record;
                ui.label(format!("{}", n + 1));
                ui.label(s.started_at.get(..19).unwrap_or(&s.started_at));
                ui.label(format!(
                    "{}: {}",
                    r.plan_id.map_or("-".into(), |k| k.to_string()),
                    r.plan_session.map_or("-".into(), |k| k.to_string())
                ));
                ui.label(format!("{:.1}", r.duration_s));
                if r.interrupted {
                    ui.colored_label(egui::Color32::LIGHT_RED, "interrupted");
                } else {
                    ui.label("completed");
                }
                ui.label(format!("{:.1}", r.peak_pad_n));
                ui.label(format!("{:.1}", r.peak_actuator_n));
                ui.label(r.emergency_stops.len().to_string());
                ui.label(opt(r.cobb_planned_deg, 1));
                ui.label(opt(r.cobb_achieved_deg, 1));
                ui.label(opt(c.report.predicted_deg(r.id), 1))
                    .on_hover_text("the vertebrae at the hold on the torso learnt up to it");
                ui.end_row();
            }
        });
    for l in c.live.iter().filter(|l| l.state != LiveState::Completed) {
        let text = format!(
            "live session {} ({}): {}{}",
            l.id,
            l.started_at.get(..19).unwrap_or(&l.started_at),
            l.state.as_str(),
            l.note.as_ref().map_or(String::new(), |n| format!(" - {n}"))
        );
        match l.state {
            LiveState::Interrupted => ui.colored_label(egui::Color32::LIGHT_RED, text),
            _ => ui.label(text),
        };
    }
}

/// The Cobb angle over the course: the sessions' estimates (as planned and as achieved at the
/// hold) and the radiographs' measurements, against days since the first.
fn cobb_plot(ui: &mut egui::Ui, c: &Course) {
    ui.label("Cobb angle over the course (days)");
    let points = &c.report.cobb_over_time;
    let of = |kind: &str| -> Vec<[f64; 2]> {
        points
            .iter()
            .filter(|p| p.kind == kind)
            .map(|p| [p.day, p.cobb_deg])
            .collect()
    };
    let (estimates, radiographs) = (of("estimate"), of("radiograph"));
    // Planned beside achieved, on the achieved estimates' days.
    let planned: Vec<[f64; 2]> = points
        .iter()
        .filter(|p| p.kind == "estimate")
        .filter_map(|p| {
            let s = c
                .report
                .sessions
                .iter()
                .find(|s| Some(s.record.id) == p.session)?;
            Some([p.day, s.record.cobb_planned_deg?])
        })
        .collect();
    let all: Vec<f64> = points.iter().map(|p| p.cobb_deg).collect();
    // Each torso revision's estimate, on the day of the session it came from.
    let learnt: Vec<[f64; 2]> = c
        .report
        .torso_revisions
        .iter()
        .filter_map(|r| {
            let day = points
                .iter()
                .find(|p| p.kind == "estimate" && p.session == r.session_id)?
                .day;
            Some([day, r.cobb_predicted_deg?])
        })
        .collect();
    egui_plot::Plot::new("course cobb")
        .height(250.0)
        .include_y(headroom(&all))
        .legend(egui_plot::Legend::default())
        .x_axis_label("day")
        .y_axis_label("deg")
        .show(ui, |plot| {
            if !planned.is_empty() {
                plot.points(
                    egui_plot::Points::new("planned (model)", planned)
                        .shape(egui_plot::MarkerShape::Diamond)
                        .radius(3.0),
                );
            }
            if !estimates.is_empty() {
                plot.points(egui_plot::Points::new("achieved (model)", estimates).radius(3.5));
            }
            if !learnt.is_empty() {
                plot.points(
                    egui_plot::Points::new("achieved (learnt torso)", learnt)
                        .shape(egui_plot::MarkerShape::Cross)
                        .radius(4.0),
                );
            }
            if !radiographs.is_empty() {
                plot.points(
                    egui_plot::Points::new("radiograph", radiographs)
                        .shape(egui_plot::MarkerShape::Square)
                        .radius(4.5),
                );
            }
        });
}
