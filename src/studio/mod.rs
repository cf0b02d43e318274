//! The interactive studio (feature `studio`): eframe/winit with the project's wgpu renderer in the
//! central panel, the source and gains on the left, the plan and the selection on the right, the
//! transport and the plots at the bottom. Every gain change re-runs the simulation on a worker
//! thread; the window keeps drawing the last good run until the new one arrives.

mod central;
pub mod clinic;
pub mod file_dialog;
mod gains;
pub mod live;
mod panels;
pub mod plan_editor;
pub mod plots;
pub mod state;
pub mod sweeps;
mod timeline;
pub mod viewport;
pub mod worker;

use crate::render::camera::ViewPreset;
use crate::scene::{PatientModel, Scene};
use crate::sim::request::RunOutcome;
pub use plots::{MAX_PLOT_POINTS, PlotKind, Series, plot_series, plot_series_in};

pub(crate) use gains::{gain_targets, gain_widgets};

const AXES: [&str; 6] = crate::control::AXES;
use state::{Study, Transport, safety};
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use worker::Worker;

/// How the studio is started.
#[derive(Clone, Debug, Default)]
pub struct StudioOptions {
    /// A study file to open instead of the default (run M, MRAIC, the shipped patient and its machine).
    pub study: Option<PathBuf>,
    /// Save a screenshot of the whole window here and exit.
    pub screenshot: Option<PathBuf>,
    /// With `screenshot`: the frames drawn (after the first run arrived) before it is taken.
    pub exit_after_frames: u64,
    pub width: f32,
    pub height: f32,
    /// Start on the live rig, connected at once; the addresses override the study's.
    pub live: Option<(Option<String>, Option<String>)>,
    /// A sweep's table to open in the sweep window.
    pub sweep: Option<PathBuf>,
    /// The live link's pairing key, or version 1, in place of the study's `[live]` ones.
    pub key: Option<PathBuf>,
    pub insecure_v1: bool,
}

/// A labelled path field for an optional file ("the run's own" when empty), with the desktop's
/// file dialog beside it; true when an edit was committed (focus left the field, or the dialog
/// gave a file).
fn optional_path_field(
    ui: &mut egui::Ui,
    label: &str,
    path: &mut Option<PathBuf>,
    dialogs: &mut file_dialog::FileDialogs,
    field: file_dialog::PathField,
) -> bool {
    let mut text = path
        .as_ref()
        .map(|p| p.display().to_string())
        .unwrap_or_default();
    let mut changed = false;
    ui.horizontal(|ui| {
        let l = ui.label(label);
        let r = ui
            .add(
                egui::TextEdit::singleline(&mut text)
                    .hint_text("the run's own")
                    .desired_width(160.0),
            )
            .labelled_by(l.id);
        if r.lost_focus() {
            *path = (!text.trim().is_empty()).then(|| PathBuf::from(text.trim()));
            changed = true;
        }
        dialogs.button(ui, field);
        if let Some(p) = dialogs.take_for(field) {
            *path = Some(p);
            changed = true;
        }
    });
    changed
}

/// Open the window; returns when it closes.
pub fn run(options: StudioOptions) -> Result<(), String> {
    let mut study = match &options.study {
        Some(p) => Study::load(p)?,
        None => Study::default(),
    };
    if let Some((bind, rig)) = &options.live {
        if let Some(b) = bind {
            study.live.bind = b.clone();
        }
        if let Some(r) = rig {
            study.live.rig = r.clone();
        }
        study.live.addresses().map_err(|e| format!("--live: {e}"))?;
    }
    if let Some(k) = &options.key {
        study.live.key = Some(k.display().to_string());
        study.live.insecure_v1 = false;
    }
    if options.insecure_v1 {
        study.live.key = None;
        study.live.insecure_v1 = true;
    }
    let mut sweep_view = sweeps::SweepView::default();
    if let Some(p) = &options.sweep {
        sweep_view.load(p)?;
        sweep_view.path = p.display().to_string();
        sweep_view.open = true;
    }
    let native = eframe::NativeOptions {
        viewport: egui::ViewportBuilder::default()
            .with_title("scolio-studio")
            .with_inner_size([options.width.max(640.0), options.height.max(480.0)]),
        renderer: eframe::Renderer::Wgpu,
        ..Default::default()
    };
    eframe::run_native(
        "scolio-studio",
        native,
        Box::new(move |cc| {
            let mut app = StudioApp::new(study, cc.egui_ctx.clone());
            app.view.wgpu = cc.wgpu_render_state.clone();
            app.frames.screenshot = options.screenshot.clone();
            app.frames.exit_after = options.exit_after_frames;
            app.live.save_dir = Some(PathBuf::from("live-sessions"));
            app.sweeps = sweep_view;
            if options.live.is_some() {
                app.live.source = SourceKind::Live;
                app.connect_live()?;
            }
            Ok(Box::new(app))
        }),
    )
    .map_err(|e| format!("the studio window could not open: {e}"))
}

/// The studio's whole state. `ui` draws it; everything else is plain data, so the tests can
/// drive the real UI code in a harness without a window or a GPU.
pub struct StudioApp {
    /// What is run and shown: the patient's files, the run's settings, the gains, the link.
    pub study: Study,
    /// The study's patient as loaded, or why it could not be.
    pub patient: Option<Arc<PatientModel>>,
    pub patient_error: Option<String>,
    pub worker: Worker,
    /// The run shown: its outcome, its scene, its limits.
    pub shown: RunShown,
    pub transport: Transport,
    /// The central 3D view.
    pub view: viewport::View3d,
    /// The bottom panel's plot.
    pub plots: plots::PlotsPanel,
    /// The gains panel: the controller's parameters and what is typed in them.
    pub gains: gains::GainsPanel,
    /// The top bar: the study's file and the last message.
    pub top: TopBar,
    /// The window's frames: when the last was drawn, and the screenshot they lead to.
    frames: Frames,
    ctx: egui::Context,
    /// The live rig: its link, its control panel, where its sessions are saved.
    pub live: live::LivePanel,
    /// The treatment plan for the study's patient, and its background check.
    pub plan_editor: plan_editor::PlanEditor,
    /// The desktop's file dialog, at most one open, for the path fields.
    pub dialogs: file_dialog::FileDialogs,
    /// A sweep's table, its plots, and the run a click opens.
    pub sweeps: sweeps::SweepView,
    /// The clinic store, its patient picked, their course; the live session filed in it.
    pub clinic: clinic::ClinicPanel,
}

/// The run shown: the plots', the 3D view's and the safety panel's.
pub struct RunShown {
    /// The outcome the plots read: the run's, or for a machine run the shown SGP's view of it.
    pub outcome: Option<RunOutcome>,
    /// The machine run shown (run M): all three SGPs; `outcome` is SGP `sgp`'s view of it.
    pub machine: Option<crate::sim::machine_runs::MachineRunOutcome>,
    /// Which SGP (0-based) a machine run's plots show and its gains panel tunes.
    pub sgp: usize,
    /// The safety limits of the run shown, computed once when it arrives (stroke needs inverse
    /// kinematics at every tick, too much for every drawn frame).
    pub limits: Option<[crate::sim::limits::LimitWatch; 3]>,
    pub scene: Option<Scene>,
    /// Why the run shown stopped, or why none could be run.
    pub error: Option<String>,
    /// Request-to-result time of the run shown (ms).
    pub latency_ms: Option<f64>,
}

impl Default for RunShown {
    fn default() -> Self {
        Self {
            outcome: None,
            machine: None,
            sgp: 1,
            limits: None,
            scene: None,
            error: None,
            latency_ms: None,
        }
    }
}

/// The top bar's own state: the study file's path as typed, and the last message.
pub struct TopBar {
    pub file_path: String,
    pub message: String,
}

/// What the top bar asks of the app.
#[derive(Clone, Debug, PartialEq)]
pub enum TopAction {
    Open(PathBuf),
    Save(PathBuf),
    ExportCsv(PathBuf),
    ExportRrd(PathBuf),
    ToggleSweep,
    Screenshot(PathBuf),
}

impl Default for TopBar {
    fn default() -> Self {
        Self {
            file_path: "study.toml".into(),
            message: String::new(),
        }
    }
}

impl TopBar {
    /// The bar: the file field with its dialogs, the buttons; what was clicked.
    fn ui(
        &mut self,
        ui: &mut egui::Ui,
        dialogs: &mut file_dialog::FileDialogs,
    ) -> Option<TopAction> {
        let mut action = None;
        ui.horizontal(|ui| {
            ui.strong("scolio-studio");
            ui.separator();
            let l = ui.label("file");
            ui.add(egui::TextEdit::singleline(&mut self.file_path).desired_width(220.0))
                .labelled_by(l.id);
            dialogs.button(ui, file_dialog::PathField::OpenStudy);
            let mut open = false;
            if let Some(p) = dialogs.take_for(file_dialog::PathField::OpenStudy) {
                self.file_path = p.display().to_string();
                open = true;
            }
            let mut save = false;
            if let Some(p) = dialogs.take_for(file_dialog::PathField::SaveStudy) {
                self.file_path = p.display().to_string();
                save = true;
            }
            let path = PathBuf::from(&self.file_path);
            if ui.button("Open study").clicked() || open {
                action = Some(TopAction::Open(path.clone()));
            }
            if ui.button("Save study").clicked() || save {
                action = Some(TopAction::Save(path.clone()));
            }
            dialogs.button(ui, file_dialog::PathField::SaveStudy);
            if ui.button("Export CSV").clicked() {
                action = Some(TopAction::ExportCsv(path.with_extension("csv")));
            }
            if ui.button("Export .rrd").clicked() {
                action = Some(TopAction::ExportRrd(path.with_extension("rrd")));
            }
            if ui.button("Sweep").clicked() {
                action = Some(TopAction::ToggleSweep);
            }
            if ui.button("Screenshot").clicked() {
                action = Some(TopAction::Screenshot(path.with_extension("png")));
            }
            ui.separator();
            ui.label(&self.message);
        });
        action
    }
}

/// The window's frames: when the last was drawn, how many since the run shown arrived, and the
/// screenshot `--screenshot FILE --exit-after-frames N` takes after N of them.
#[derive(Default)]
struct Frames {
    last: Option<std::time::Instant>,
    since_run: u64,
    screenshot: Option<PathBuf>,
    exit_after: u64,
    shot: Arc<Mutex<Option<Result<PathBuf, String>>>>,
    shot_requested: bool,
}

/// The two sources of a studio: a simulation or the live rig.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SourceKind {
    Simulation,
    Live,
}

impl StudioApp {
    /// A studio on `study`; the first run is queued at once. `ctx` is woken when a run finishes.
    pub fn new(study: Study, ctx: egui::Context) -> Self {
        let wake = ctx.clone();
        let worker = Worker::spawn(move || wake.request_repaint());
        let wake = ctx.clone();
        let plan_editor =
            plan_editor::PlanEditor::new(
                study.patient.landmarks.clone(),
                study.run.machine.clone().unwrap_or_else(|| {
                    crate::io::shipped(crate::io::machine_toml::SHIPPED_MACHINE)
                }),
                move || wake.request_repaint(),
            );
        let mut app = Self {
            plan_editor,
            study,
            patient: None,
            patient_error: None,
            worker,
            shown: RunShown::default(),
            transport: Transport::default(),
            view: viewport::View3d::default(),
            plots: plots::PlotsPanel::default(),
            gains: gains::GainsPanel::default(),
            top: TopBar::default(),
            frames: Frames::default(),
            ctx,
            live: live::LivePanel::default(),
            sweeps: sweeps::SweepView::default(),
            dialogs: Default::default(),
            clinic: clinic::ClinicPanel::default(),
        };
        app.load_patient();
        app.rerun();
        app.open_study_clinic();
        app
    }

    /// Something for a background thread to wake the window with.
    pub fn waker(&self) -> impl Fn() + Send + Clone + 'static {
        let ctx = self.ctx.clone();
        move || ctx.request_repaint()
    }

    /// The study's `[clinic]`: its store opened where it names one or a patient, and that
    /// patient picked once the store answers.
    pub fn open_study_clinic(&mut self) {
        let c = &self.study.clinic;
        self.clinic.db = c.db().to_string();
        if let Some(user) = &c.user {
            self.clinic.user = user.clone();
        }
        self.clinic.picked = c.patient.clone();
        // A study of a patient opens on their course.
        self.clinic.course_open = c.patient.is_some();
        if c.db.is_some() || c.patient.is_some() {
            let wake = self.waker();
            self.clinic.open(wake);
        }
    }

    /// The clinic store's answers: a patient's files picked become the study's patient.
    pub fn pump_clinic(&mut self) {
        let events = self.clinic.poll(self.waker());
        self.clinic_events(events);
    }

    /// Wait until the clinic store answered everything asked of it (a test's, the exit's).
    pub fn wait_for_clinic(&mut self, timeout: std::time::Duration) -> bool {
        let events = self.clinic.wait(timeout, self.waker());
        self.clinic_events(events);
        self.clinic.pending == 0
    }

    fn clinic_events(&mut self, events: Vec<clinic::ClinicEvent>) {
        for e in events {
            match e {
                clinic::ClinicEvent::PatientFiles { scan, landmarks } => {
                    self.study.clinic.patient = self.clinic.picked.clone();
                    self.study.clinic.db = Some(self.clinic.db.trim().to_string());
                    self.plan_editor.file.landmarks = landmarks.clone();
                    self.plan_editor.file.scan = Some(scan.clone());
                    self.study.patient.scan = scan;
                    self.study.patient.landmarks = landmarks;
                    self.load_patient();
                    self.rerun();
                }
            }
        }
    }

    /// (Re)load the study's patient: scan, landmarks, rings, derived SGPs.
    pub fn load_patient(&mut self) {
        match crate::scene::load_patient(&self.study.patient.scan, &self.study.patient.landmarks) {
            Ok(p) => {
                self.patient = Some(Arc::new(p));
                self.patient_error = None;
            }
            Err(e) => {
                self.patient = None;
                self.patient_error = Some(e);
            }
        }
    }

    /// Queue a run of the current study (the one running, if any, is superseded).
    pub fn rerun(&mut self) {
        let Some(patient) = self.patient.clone() else {
            self.shown.error = Some("no patient loaded".into());
            return;
        };
        if self.study.is_machine() {
            self.rerun_machine(patient);
            return;
        }
        match self.study.request() {
            Ok(req) => {
                match crate::sim::request::parameter_specs(&req) {
                    Ok(specs) => self.gains.specs = specs,
                    Err(e) => {
                        self.shown.error = Some(e);
                        return;
                    }
                }
                self.worker
                    .submit(worker::Request::Single(Box::new(req)), patient);
            }
            Err(e) => self.shown.error = Some(e),
        }
    }

    /// Queue the machine run of the study: the three controllers' parameters are read (checked
    /// by the controllers as they are built), then the run goes to the worker.
    fn rerun_machine(&mut self, patient: Arc<PatientModel>) {
        let (req, ex, torso) = match self.study.machine_request() {
            Ok(x) => x,
            Err(e) => {
                self.shown.error = Some(e);
                return;
            }
        };
        match crate::sim::machine_runs::prepare_machine(&ex, torso.as_ref(), &req) {
            Ok((_, controllers)) => {
                self.gains.machine_specs = std::array::from_fn(|k| controllers.parameters(k));
                self.gains.specs = self.gains.machine_specs[self.shown.sgp].clone();
            }
            Err(e) => {
                self.shown.error = Some(e);
                return;
            }
        }
        let machine = Arc::new((ex, torso));
        self.worker.submit(
            worker::Request::Machine {
                request: Box::new(req),
                machine,
                on: None,
            },
            patient,
        );
    }

    /// Show SGP `k` (0-based) of a machine run in the plots and the gains panel (no re-run).
    pub fn show_sgp(&mut self, k: usize) {
        let old = self.shown.sgp;
        self.shown.sgp = k.min(2);
        if let Some(m) = &self.shown.machine {
            self.shown.outcome = Some(m.sgp_outcome(self.shown.sgp));
        } else if let Some(live) = self.live.view.as_mut()
            && old != self.shown.sgp
        {
            // The live plots: the new SGP's history in, the old one's kept beside the others.
            live.others[old] = self.shown.outcome.take();
            self.shown.outcome = live.others[self.shown.sgp].take();
        }
        if self.study.is_machine() {
            self.gains.specs = self.gains.machine_specs[self.shown.sgp].clone();
        }
    }

    /// Take a finished run if one arrived. Returns whether the shown run changed.
    pub fn poll(&mut self) -> bool {
        let Some(done) = self.worker.poll() else {
            return false;
        };
        self.accept(done);
        true
    }

    /// Block until the latest queued run is shown (tests, screenshots).
    pub fn wait_for_run(&mut self, timeout: std::time::Duration) -> bool {
        match self.worker.wait(timeout) {
            Some(done) => {
                self.accept(done);
                true
            }
            None => false,
        }
    }

    fn accept(&mut self, done: worker::Done) {
        if self.live.view.is_some() {
            // The live source is shown; a simulation that finishes meanwhile is not.
            return;
        }
        self.shown.latency_ms = Some(done.latency.as_secs_f64() * 1e3);
        self.frames.since_run = 0;
        match done.result {
            Ok((shown, scene)) => {
                let first = self.shown.scene.is_none();
                if first {
                    self.view.home = viewport::home(&scene, ViewPreset::Oblique);
                    self.view.camera = self.view.home;
                }
                if first || self.view.pick_meshes.is_empty() {
                    self.view.pick_meshes = viewport::pick_meshes(&scene);
                }
                if let Some(g) = &mut self.view.gpu {
                    g.set_scene(&scene);
                }
                self.transport.t = self.transport.t.min(scene.duration());
                let outcome = match shown {
                    worker::Outcome::Machine(m) => {
                        self.shown.limits = Some(state::machine_safety(&m));
                        let view = m.sgp_outcome(self.shown.sgp);
                        self.shown.machine = Some(*m);
                        view
                    }
                    worker::Outcome::Single(outcome) => {
                        self.shown.limits = Some(safety(&outcome));
                        self.shown.machine = None;
                        *outcome
                    }
                };
                self.shown.error = outcome
                    .result
                    .error
                    .as_ref()
                    .map(|e| format!("run stopped: {e}"));
                self.shown.outcome = Some(outcome);
                self.shown.scene = Some(scene);
            }
            Err(e) => self.shown.error = Some(e),
        }
    }

    /// Set one gain (or the six axes of it when shared) and re-run; a value outside the
    /// controller's range is refused here, with the reason, and nothing runs.
    pub fn set_gain(&mut self, name: &str, value: f64) -> Result<(), String> {
        let names = gain_targets(name, self.gains.shared_axes);
        for n in &names {
            let Some(spec) = self.gains.specs.iter().find(|s| &s.name == n) else {
                return Err(format!("{n} is not a parameter of this controller"));
            };
            if !(value.is_finite() && value >= spec.min && value <= spec.max) {
                return Err(format!(
                    "{n} = {value} is outside [{}, {}] {}",
                    spec.min, spec.max, spec.unit
                ));
            }
        }
        for n in names {
            let key = if self.study.is_machine() {
                state::machine_gain_key(self.shown.sgp, &n)
            } else {
                n
            };
            self.study.gains.insert(key, value);
        }
        self.rerun();
        Ok(())
    }

    /// The whole window's contents.
    pub fn show(&mut self, ui: &mut egui::Ui) {
        self.poll();
        self.plan_editor.poll();
        self.pump_live();
        self.pump_clinic();
        let connected = self
            .live
            .view
            .as_ref()
            .is_some_and(live::LiveView::connected);
        // The emergency-stop key works wherever the focus is.
        if connected
            && ui.input(|i| i.key_pressed(egui::Key::Escape))
            && let Err(e) = self.live_emergency_stop()
        {
            self.top.message = e;
        }
        let following = self
            .live
            .view
            .as_ref()
            .is_some_and(|l| l.connected() && l.follow);
        let now = std::time::Instant::now();
        if let (Some(last), Some(scene)) = (self.frames.last, &self.shown.scene)
            && !following
        {
            self.transport
                .advance((now - last).as_secs_f64(), scene.duration());
        }
        self.frames.last = Some(now);
        if self.dialogs.open() {
            // The dialog's answer comes on its thread: look for it.
            ui.ctx()
                .request_repaint_after(std::time::Duration::from_millis(100));
        }
        if self.transport.playing || self.worker.busy() || self.plan_editor.checking {
            ui.ctx().request_repaint();
        }
        if connected {
            // The link panel's clocks (silence, rate) move even when no telemetry comes.
            ui.ctx()
                .request_repaint_after(std::time::Duration::from_millis(100));
        }
        let top = egui::Panel::top("menu")
            .show(ui, |ui| self.top.ui(ui, &mut self.dialogs))
            .inner;
        if let Some(action) = top {
            self.top_action(ui.ctx(), action);
        }
        egui::Panel::left("source")
            .resizable(true)
            .default_size(300.0)
            .show(ui, |ui| {
                egui::ScrollArea::vertical().show(ui, |ui| self.source_panel(ui));
            });
        egui::Panel::right("plan")
            .resizable(true)
            .default_size(280.0)
            .show(ui, |ui| {
                egui::ScrollArea::vertical().show(ui, |ui| self.plan_panel(ui));
            });
        egui::Panel::bottom("transport")
            .resizable(true)
            .default_size(280.0)
            .min_size(180.0)
            .show(ui, |ui| self.bottom_panel(ui));
        egui::CentralPanel::default_margins().show(ui, |ui| self.view_3d(ui));
        if self.sweeps.open {
            let (mut open, mut row) = (true, None);
            egui::Window::new("Sweep")
                .open(&mut open)
                .default_size([720.0, 520.0])
                .show(ui.ctx(), |ui| row = self.sweeps.ui(ui, &mut self.dialogs));
            self.sweeps.open = open;
            if let Some(row) = row {
                self.open_sweep_run(row);
            }
        }
        // A torso update is of the machine the study runs.
        let wake = self.waker();
        self.clinic
            .course_window(ui.ctx(), self.study.run.machine.as_deref(), wake);
        self.screenshot_mode(ui.ctx());
    }

    /// Open row `row` of the sweep window's table as the study: that run, with its exact
    /// parameters, on the study's patient.
    pub fn open_sweep_run(&mut self, row: usize) {
        let Some(t) = self.sweeps.table.clone() else {
            return;
        };
        let Some(i) = t.column("run").and_then(|v| v.number(row)) else {
            return;
        };
        let study = match &self.sweeps.sweep {
            Some(Ok(sweep)) => {
                crate::study::Study::of_sweep_run(sweep, i as u64, self.study.patient.clone())
            }
            Some(Err(e)) => Err(e.clone()),
            None => Err("no sweep open".into()),
        };
        match study {
            Ok(s) => {
                self.study = s;
                self.rerun();
                self.top.message = format!("sweep run {i}: {}", sweeps::row_summary(&t, row));
            }
            Err(e) => self.top.message = e,
        }
    }

    /// Do what the top bar asked.
    fn top_action(&mut self, ctx: &egui::Context, action: TopAction) {
        match action {
            TopAction::Open(path) => match Study::load(&path) {
                Ok(s) => {
                    self.study = s;
                    self.load_patient();
                    self.rerun();
                    self.top.message = format!("opened {}", path.display());
                }
                Err(e) => self.top.message = e,
            },
            TopAction::Save(path) => {
                self.top.message = match self.study.save(&path) {
                    Ok(()) => format!("saved {}", path.display()),
                    Err(e) => e,
                };
            }
            TopAction::ExportCsv(path) => self.top.message = self.export_csv(&path),
            TopAction::ExportRrd(path) => self.top.message = self.export_rrd(&path),
            TopAction::ToggleSweep => self.sweeps.open = !self.sweeps.open,
            TopAction::Screenshot(path) => self.request_screenshot(ctx, path),
        }
    }

    pub fn export_csv(&self, path: &std::path::Path) -> String {
        if let Some(m) = &self.shown.machine {
            return match crate::tables::write_machine_closed_loop(path, &m.result.samples) {
                Ok(()) => format!("wrote {} (all three SGPs)", path.display()),
                Err(e) => e.to_string(),
            };
        }
        match &self.shown.outcome {
            Some(o) => match crate::tables::write_closed_loop(path, &o.result.samples) {
                Ok(()) => format!("wrote {}", path.display()),
                Err(e) => e.to_string(),
            },
            None => "no run to export yet".into(),
        }
    }

    pub fn export_rrd(&self, path: &std::path::Path) -> String {
        match (&self.shown.outcome, &self.shown.scene) {
            (Some(o), Some(s)) => {
                let options = crate::record::RecordOptions {
                    layers: self.view.layers,
                    ..Default::default()
                };
                let written = match &self.shown.machine {
                    Some(m) => crate::record::record_machine_run(path, s, m, &options),
                    None => crate::record::record(path, s, o, &options),
                };
                match written {
                    Ok(r) => format!(
                        "wrote {} ({} samples, {} frames{})",
                        path.display(),
                        r.samples,
                        r.frames_rendered,
                        r.no_images.map(|w| format!("; {w}")).unwrap_or_default()
                    ),
                    Err(e) => e,
                }
            }
            _ => "no run to export yet".into(),
        }
    }

    fn request_screenshot(&mut self, ctx: &egui::Context, path: PathBuf) {
        let slot = self.frames.shot.clone();
        let wake = ctx.clone();
        ctx.request_screenshot(move |image| {
            let result = save_color_image(&image, &path).map(|()| path);
            if let Ok(mut s) = slot.lock() {
                *s = Some(result);
            }
            wake.request_repaint();
        });
    }

    /// `--screenshot FILE --exit-after-frames N`: once the first run is shown and N frames have
    /// been drawn with it, take the window's screenshot, save it and close.
    fn screenshot_mode(&mut self, ctx: &egui::Context) {
        let taken = self.frames.shot.lock().ok().and_then(|mut s| s.take());
        if let Some(result) = taken {
            self.top.message = match &result {
                Ok(p) => format!("screenshot saved to {}", p.display()),
                Err(e) => e.clone(),
            };
            if self.frames.screenshot.is_some() {
                if let Err(e) = &result {
                    eprintln!("error: {e}");
                } else {
                    eprintln!("{}", self.top.message);
                }
                ctx.send_viewport_cmd(egui::ViewportCommand::Close);
            }
            return;
        }
        let Some(path) = self.frames.screenshot.clone() else {
            return;
        };
        if self.shown.scene.is_none() && self.shown.error.is_none() {
            ctx.request_repaint();
            return;
        }
        self.frames.since_run += 1;
        if self.frames.since_run >= self.frames.exit_after.max(1) && !self.frames.shot_requested {
            self.frames.shot_requested = true;
            self.request_screenshot(ctx, path);
        }
        ctx.request_repaint();
    }

    fn source_panel(&mut self, ui: &mut egui::Ui) {
        let wake = self.waker();
        egui::CollapsingHeader::new("Clinic")
            .default_open(true)
            .show(ui, |ui| self.clinic.ui(ui, &mut self.dialogs, wake));
        ui.separator();
        ui.heading("Source");
        let before = self.live.source;
        ui.horizontal(|ui| {
            ui.selectable_value(&mut self.live.source, SourceKind::Simulation, "simulation");
            ui.selectable_value(&mut self.live.source, SourceKind::Live, "live rig");
        });
        if before != self.live.source
            && self.live.source == SourceKind::Simulation
            && self.live.view.is_some()
        {
            self.use_simulation();
        }
        if self.live.source == SourceKind::Live {
            self.live_source_panel(ui);
            return;
        }
        let mut changed = false;
        ui.horizontal(|ui| {
            ui.label("run");
            for r in ["M", "B", "C", "D"] {
                changed |= ui
                    .selectable_value(&mut self.study.run.run, r.to_string(), r)
                    .changed();
            }
        });
        ui.horizontal(|ui| {
            ui.label("controller");
            for k in crate::control::registry::CONTROLLERS {
                let e = k.entry();
                changed |= ui
                    .selectable_value(&mut self.study.run.controller, e.name.to_string(), e.label)
                    .on_hover_text(e.about)
                    .changed();
            }
            // Run M: the rings' fixed impedance in {H} too (VIC is the rings' variable one).
            if self.study.is_machine() {
                let c = crate::study::RINGS_CONTROLLER;
                changed |= ui
                    .selectable_value(&mut self.study.run.controller, c.to_string(), "IC rings")
                    .on_hover_text("each ring's impedance in {H}, through the machine model")
                    .changed();
            }
        });
        changed |= optional_path_field(
            ui,
            "trajectory",
            &mut self.study.run.trajectory,
            &mut self.dialogs,
            file_dialog::PathField::Trajectory,
        );
        changed |= ui
            .add(egui::Slider::new(&mut self.study.run.seed, 0..=1000).text("seed"))
            .changed();
        changed |= ui
            .add(
                egui::Slider::new(&mut self.study.run.perturbation, 0.0..=0.5)
                    .text("model perturbation"),
            )
            .changed();
        changed |= ui
            .add(egui::Slider::new(&mut self.study.run.noise_scale, 0.0..=3.0).text("noise scale"))
            .changed();
        // Runs B-D identify the torso at SGP2's ring, run M at each ring (the plots show the
        // chosen SGP's); the torso file is a `[[pad]]` file, or run M's coupled torso.
        ui.horizontal(|ui| {
            changed |= ui
                .checkbox(&mut self.study.run.identify, "identify the torso")
                .changed();
            ui.add_enabled_ui(self.study.run.identify, |ui| {
                changed |= ui
                    .checkbox(&mut self.study.run.probe, "probing motion")
                    .changed();
            });
        });
        changed |= optional_path_field(
            ui,
            "torso file",
            &mut self.study.run.torso_file,
            &mut self.dialogs,
            file_dialog::PathField::TorsoFile,
        );
        ui.separator();
        ui.label("patient");
        let mut scan = self.study.patient.scan.display().to_string();
        let mut lm = self.study.patient.landmarks.display().to_string();
        let dialogs = &mut self.dialogs;
        let mut chosen = false;
        let mut field = |ui: &mut egui::Ui, label: &str, text: &mut String, width, which| {
            ui.horizontal(|ui| {
                let l = ui.label(label);
                let r = ui
                    .add(egui::TextEdit::singleline(text).desired_width(width))
                    .labelled_by(l.id);
                dialogs.button(ui, which);
                if let Some(p) = dialogs.take_for(which) {
                    *text = p.display().to_string();
                    chosen = true;
                }
                r
            })
            .inner
        };
        let a = field(ui, "scan", &mut scan, 160.0, file_dialog::PathField::Scan);
        let b = field(
            ui,
            "landmarks",
            &mut lm,
            130.0,
            file_dialog::PathField::Landmarks,
        );
        if (a.lost_focus() || b.lost_focus() || chosen)
            && (scan != self.study.patient.scan.display().to_string()
                || lm != self.study.patient.landmarks.display().to_string())
        {
            self.study.patient.scan = PathBuf::from(scan);
            self.study.patient.landmarks = PathBuf::from(lm);
            self.load_patient();
            changed = true;
        }
        if let Some(e) = &self.patient_error {
            ui.colored_label(egui::Color32::LIGHT_RED, e);
        }
        if self.study.is_machine() {
            ui.label("run M: the whole machine, T11, T7 and T4 toward the straight spine (the trajectory field is for runs B-D)");
        }
        if changed {
            // A new run or controller starts from its own presets.
            let specs: Vec<String> = self.gains.specs.iter().map(|s| s.name.clone()).collect();
            let machine: Vec<String> = (0..3)
                .flat_map(|k| {
                    self.gains.machine_specs[k]
                        .iter()
                        .map(move |s| state::machine_gain_key(k, &s.name))
                })
                .collect();
            self.study
                .gains
                .retain(|k, _| specs.contains(k) || machine.contains(k));
            self.rerun();
        }
        ui.separator();
        self.gains_panel(ui);
    }

    fn gains_panel(&mut self, ui: &mut egui::Ui) {
        let sgp = self.study.is_machine().then_some(self.shown.sgp);
        match self.gains.ui(ui, sgp) {
            Some(gains::GainAction::Set(name, value)) => {
                let result = self.set_gain(&name, value);
                self.gains.settled(name, value, result);
            }
            Some(gains::GainAction::Reset) => {
                self.study.gains.clear();
                self.rerun();
            }
            Some(gains::GainAction::ShowSgp(k)) => self.show_sgp(k),
            None => {}
        }
    }

    /// Which SGP of a machine run the plots show and the gains panel tunes.
    fn sgp_selector(&mut self, ui: &mut egui::Ui, label: &str) {
        if let Some(k) = gains::sgp_selector(ui, label, self.shown.sgp) {
            self.show_sgp(k);
        }
    }
}

impl eframe::App for StudioApp {
    fn ui(&mut self, ui: &mut egui::Ui, _frame: &mut eframe::Frame) {
        self.show(ui);
    }

    /// Closing the window with a live session connected ends it as *Disconnect* does: the rig
    /// is disabled and the session's samples are saved.
    fn on_exit(&mut self) {
        if self
            .live
            .view
            .as_ref()
            .is_some_and(live::LiveView::connected)
        {
            self.disconnect_live();
            eprintln!("{}", self.top.message);
        }
        // The live session's filing (its log read and filed) finishes before the window goes.
        if self.clinic.pending > 0 {
            self.wait_for_clinic(std::time::Duration::from_secs(120));
            eprintln!("{}", self.clinic.message);
        }
    }
}

/// Save an egui screenshot as PNG.
pub fn save_color_image(image: &egui::ColorImage, path: &std::path::Path) -> Result<(), String> {
    let [w, h] = image.size;
    let pixels: Vec<u8> = image.pixels.iter().flat_map(|c| c.to_array()).collect();
    crate::render::RgbaImage {
        width: w as u32,
        height: h as u32,
        pixels,
    }
    .save_png(path)
}
