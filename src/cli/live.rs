//! `scolio record`, `scolio studio` and `scolio rig-emulator`.

use super::RunArgs;
#[cfg(feature = "record")]
use super::shipped;
use std::path::PathBuf;

/// How a front end's link to the rig is secured (docs/protocol.md "Authentication").
#[derive(clap::Args, Debug, Clone, Default)]
pub struct LinkArgs {
    /// The pairing key shared with the rig (made once by `scolio rig pair --out FILE`, given to
    /// both ends; readable by its owner only): protocol version 2, every datagram tagged.
    #[arg(long, value_name = "FILE", conflicts_with = "insecure_v1")]
    pub key: Option<PathBuf>,
    /// Speak the unauthenticated protocol version 1 instead (both ends must ask for it): anyone
    /// who can send a datagram with the host's address can command the rig. Warned of at every
    /// start.
    #[arg(long)]
    pub insecure_v1: bool,
}

impl LinkArgs {
    pub fn security(&self) -> Result<crate::rig::auth::Security, String> {
        crate::rig::auth::Security::resolve(self.key.as_deref(), self.insecure_v1, "the rig link")
    }
}

#[derive(clap::Subcommand, Debug)]
pub enum RigCommand {
    /// Make a new pairing key: 32 random bytes in a new file, mode 0600 (never overwritten).
    /// Give the same file to the rig (`rig-emulator --key`) and to the host (`studio --key`,
    /// `record --source ... --key`, a study's `[live] key`).
    Pair {
        /// The key file to create.
        #[arg(long)]
        out: PathBuf,
    },
}

#[derive(clap::Args, Debug)]
pub struct RigArgs {
    #[command(subcommand)]
    pub command: RigCommand,
}

/// `scolio rig pair --out FILE`.
pub(super) fn rig_command(args: &RigArgs) -> Result<(), String> {
    match &args.command {
        RigCommand::Pair { out } => {
            let key = crate::rig::auth::PairingKey::generate()?;
            key.write_new(out)?;
            let id = key.key_id();
            eprintln!(
                "pairing key {} (id {:02x}{:02x}{:02x}{:02x}) written, mode 0600: give it to the \
                 rig and to the host",
                out.display(),
                id[0],
                id[1],
                id[2],
                id[3]
            );
            Ok(())
        }
    }
}

#[derive(clap::Args, Debug)]
pub struct RigEmulatorArgs {
    /// Address to receive commands on (loopback by default).
    #[arg(long, default_value = "127.0.0.1:9870")]
    pub bind: std::net::SocketAddr,
    /// The host: telemetry goes there, and commands are taken only from there.
    #[arg(long, default_value = "127.0.0.1:9871")]
    pub peer: std::net::SocketAddr,
    /// Seconds to run (of the rig's time: wall time unless --speed).
    #[arg(long, default_value_t = 60.0)]
    pub duration: f64,
    /// Run this many times faster than real time (a soak test: --speed 10 --duration 1800 sends
    /// 30 minutes of telemetry in 3): ticks and timestamps in rig time, the watchdog kept at
    /// 50 ms of wall time.
    #[arg(long, default_value_t = 1.0)]
    pub speed: f64,
    /// Probability of dropping a telemetry datagram.
    #[arg(long, default_value_t = 0.0)]
    pub loss: f64,
    /// Probability of sending one after the next (reordering).
    #[arg(long, default_value_t = 0.0)]
    pub reorder: f64,
    /// Probability of sending one twice.
    #[arg(long, default_value_t = 0.0)]
    pub duplicate: f64,
    /// Extra delay of every datagram (microseconds).
    #[arg(long, default_value_t = 0)]
    pub delay_us: u64,
    /// A potentiometer channel (0-17) that keeps its first reading.
    #[arg(long)]
    pub frozen_stroke: Option<usize>,
    /// A potentiometer channel with uniform noise, as CHANNEL:MM.
    #[arg(long)]
    pub noisy_stroke: Option<String>,
    /// A calibration file instead of assets/rig/calibration.toml.
    #[arg(long)]
    pub calibration: Option<PathBuf>,
    /// The machine the rig is (a machine file naming its coupled torso, as `scolio rings`
    /// writes) [default: the shipped patient's, assets/exoskeleton/machine.toml]. The host must
    /// be given the same one.
    #[arg(long)]
    pub machine: Option<PathBuf>,
    /// The torso the software rig's pads press on, a coupled-torso file (docs/cli.md, "Machine
    /// files"), in place of the one the machine file names: its tissue, its spine and its
    /// `[variation]` (the patient tenses, drifts, breathes); its pads' layout must be the
    /// machine's, which the host also reads.
    #[arg(long, value_name = "FILE")]
    pub torso_file: Option<PathBuf>,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    #[command(flatten)]
    pub link: LinkArgs,
}

/// A front end's `udp://ADDRESS:PORT` argument (`flag` names it in the error).
pub(super) fn udp_address(flag: &str, value: &str) -> Result<std::net::SocketAddr, String> {
    value
        .strip_prefix("udp://")
        .ok_or(format!("{flag} {value}: expected udp://ADDRESS:PORT"))?
        .parse()
        .map_err(|e| format!("{flag} {value}: {e}"))
}

/// The rig's machine: `path`, or the shipped patient's.
pub(super) fn rig_machine(
    path: Option<&std::path::Path>,
) -> Result<crate::rig::envelope::RigMachine, String> {
    match path {
        Some(p) => crate::rig::envelope::RigMachine::load(p),
        None => Ok(crate::rig::envelope::RigMachine::shipped()),
    }
}

#[derive(clap::Args, Debug)]
pub struct StudioArgs {
    /// A study file (patient, run, gains) to open [default: run M (the whole machine), MRAIC, the shipped patient].
    #[arg(long)]
    pub study: Option<PathBuf>,
    /// Save a screenshot of the window to this PNG and exit.
    #[arg(long)]
    pub screenshot: Option<PathBuf>,
    /// With --screenshot: frames drawn after the first run arrived before the screenshot.
    #[arg(long, default_value_t = 3)]
    pub exit_after_frames: u64,
    #[arg(long, default_value_t = 1600.0)]
    pub width: f32,
    #[arg(long, default_value_t = 1000.0)]
    pub height: f32,
    /// Start on the live rig: connect at once (the study's addresses, or --bind / --rig).
    #[arg(long)]
    pub live: bool,
    /// With --live: the host's address, udp://HOST:PORT or HOST:PORT [default: the study's,
    /// udp://127.0.0.1:9871].
    #[arg(long)]
    pub bind: Option<String>,
    /// With --live: the rig's address [default: the study's, udp://127.0.0.1:9870].
    #[arg(long)]
    pub rig: Option<String>,
    /// Open a sweep's table (`scolio sweep ... --out FILE.parquet`) in the sweep window.
    #[arg(long)]
    pub sweep: Option<PathBuf>,
    /// The live rig's link: --key FILE (or --insecure-v1) in place of the study's `[live] key`.
    #[command(flatten)]
    pub link: LinkArgs,
}

#[derive(clap::Args, Debug)]
pub struct RecordArgs {
    #[command(flatten)]
    pub spec: RunArgs,
    /// The recording to write.
    #[arg(long)]
    pub rrd: PathBuf,
    /// Frames rendered offscreen by the project's renderer, spread over the run (0: none).
    #[arg(long, default_value_t = 60)]
    pub frames: usize,
    #[arg(long, default_value_t = 640)]
    pub width: u32,
    #[arg(long, default_value_t = 480)]
    pub height: u32,
    /// The torso scan, in the patient frame [default: the shipped synthetic patient].
    #[arg(long, requires = "landmarks")]
    pub scan: Option<PathBuf>,
    /// Its `*.landmarks.json`.
    #[arg(long, requires = "scan")]
    pub landmarks: Option<PathBuf>,
    /// Also write the rendered frames as PNG files into this folder.
    #[arg(long)]
    pub png_dir: Option<PathBuf>,
    /// Record the live rig instead of a simulation: `udp://ADDR` is the host's address
    /// (loopback by default, e.g. udp://127.0.0.1:9871).
    #[arg(long)]
    pub source: Option<String>,
    /// The rig's address: commands go there and telemetry is taken only from there.
    #[arg(long, default_value = "127.0.0.1:9870")]
    pub rig: std::net::SocketAddr,
    /// Seconds of live data to record (wall clock).
    #[arg(long, default_value_t = 5.0)]
    pub duration: f64,
    /// With --source: the session log's folder, telemetry.csv (every message as it arrived)
    /// and commands.csv (every command sent), written as the session goes (docs/protocol.md
    /// "Session logs") [default: the .rrd's path with .session].
    #[arg(long, requires = "source")]
    pub log_dir: Option<PathBuf>,
    /// With --source: plot samples per second of rig time in the recording (the session log
    /// has every message).
    #[arg(long, default_value_t = 100.0, requires = "source")]
    pub rrd_rate: f64,
    /// With --source: 3D frames per second of rig time in the recording (at most --rrd-rate).
    #[arg(long, default_value_t = 25.0, requires = "source")]
    pub scene_rate: f64,
    /// With --source: the machine the rig is [default: the shipped patient's].
    #[arg(long, requires = "source")]
    pub rig_machine: Option<PathBuf>,
    /// With --source: the link's pairing key (--key FILE) or --insecure-v1.
    #[command(flatten)]
    pub link: LinkArgs,
    /// With --source: file the session in the clinic store for this patient (their code): a
    /// live session marked running at its start, completed and filed at its end; a recorder
    /// killed on the way leaves it running until `scolio clinic session recover` marks it
    /// interrupted and files its log (docs/clinic.md "Live sessions").
    #[arg(long, requires = "source")]
    pub clinic_patient: Option<String>,
    /// With --clinic-patient: the clinic store (as `scolio clinic --db`).
    #[arg(long, default_value = crate::study::DEFAULT_CLINIC_DB, requires = "clinic_patient")]
    pub clinic_db: String,
    /// With --clinic-patient: who the filing is audited under (default: the OS user).
    #[arg(long, requires = "clinic_patient")]
    pub clinic_user: Option<String>,
    /// With --clinic-patient: the plan the session delivers (its number in the store).
    #[arg(long, requires = "clinic_patient")]
    pub clinic_plan: Option<i64>,
    /// With --clinic-plan: which of its sessions (1-based).
    #[arg(long, requires = "clinic_plan")]
    pub clinic_session: Option<i64>,
    /// Record a run of the whole machine (as `scolio simulate --machine`): all three SGPs move,
    /// plots under /plots/sgp1, /plots/sgp2, /plots/sgp3.
    #[arg(long, conflicts_with = "source")]
    pub machine: Option<PathBuf>,
    /// Run M: the fraction of the way to the straight spine.
    #[arg(long, default_value_t = 1.0)]
    pub correction: f64,
}

#[cfg(feature = "record")]
impl RecordArgs {
    /// The recorder's options these arguments ask for.
    fn options(&self) -> crate::record::RecordOptions {
        crate::record::RecordOptions {
            frames: self.frames,
            width: self.width,
            height: self.height,
            png_dir: self.png_dir.clone(),
            ..crate::record::RecordOptions::default()
        }
    }
}

#[cfg(feature = "record")]
pub(super) fn record_command(args: &RecordArgs) -> Result<(), String> {
    use crate::io::{DEFAULT_LANDMARKS, DEFAULT_SCAN};
    use crate::record::record;
    use crate::scene::{load_patient, scene_of_run};
    let t0 = std::time::Instant::now();
    let (scan, landmarks) = match (&args.scan, &args.landmarks) {
        (Some(s), Some(l)) => (s.clone(), l.clone()),
        _ => (shipped(DEFAULT_SCAN), shipped(DEFAULT_LANDMARKS)),
    };
    let patient = load_patient(&scan, &landmarks)?;
    if let Some(source) = &args.source {
        return record_live(args, &patient, source, t0);
    }
    if let Some(machine) = super::engine::machine_of(&args.spec, args.machine.as_ref())? {
        return record_machine(args, &patient, &machine, t0);
    }
    let options = args.options();
    let outcome = crate::sim::request::run_request(&args.spec.request()?)?;
    let scene = scene_of_run(&patient, &outcome);
    let report = record(&args.rrd, &scene, &outcome, &options)?;
    say_renderer(&report);
    eprintln!(
        "{} with {}: {} samples and {} frames ({}x{}) written to {} in {:.2} s (data {:.2} s, frames {:.2} s)",
        outcome.scenario.name,
        outcome.controller,
        report.samples,
        report.frames_rendered,
        args.width,
        args.height,
        args.rrd.display(),
        t0.elapsed().as_secs_f64(),
        report.data_s,
        report.render_s,
    );
    if let Some(e) = &outcome.result.error {
        eprintln!("note: the run stopped early: {e}");
    }
    Ok(())
}

/// Which adapter drew the frames, or why there are none.
#[cfg(feature = "record")]
fn say_renderer(report: &crate::record::RecordReport) {
    match (&report.adapter, &report.no_images) {
        (Some(a), _) => eprintln!("renderer: {a}"),
        (None, Some(why)) => eprintln!("warning: no rendered frames in the recording: {why}"),
        _ => {}
    }
}

/// `scolio record --machine FILE`: a machine run on the patient as a recording.
#[cfg(feature = "record")]
fn record_machine(
    args: &RecordArgs,
    patient: &crate::scene::PatientModel,
    machine: &std::path::Path,
    t0: std::time::Instant,
) -> Result<(), String> {
    let (ex, torso, outcome) =
        super::engine::machine_outcome(&args.spec, machine, args.correction, &Default::default())?;
    let r = &outcome.result;
    let scene = crate::scene::scene_of_machine_run(patient, &ex, torso.as_ref(), r);
    let options = args.options();
    let report = crate::record::record_machine_run(&args.rrd, &scene, &outcome, &options)?;
    say_renderer(&report);
    eprintln!(
        "{} with {} on {}: {} samples and {} frames written to {} in {:.2} s",
        outcome.scenario.name,
        outcome.controller,
        ex.name,
        report.samples,
        report.frames_rendered,
        args.rrd.display(),
        t0.elapsed().as_secs_f64()
    );
    match &r.error {
        Some((k, e)) => Err(format!(
            "{}{e} (the recording holds the run up to the stop)",
            k.map_or(String::new(), |k| format!("SGP{}: ", k + 1))
        )),
        None => Ok(()),
    }
}

#[cfg(not(feature = "record"))]
pub(super) fn record_command(_: &RecordArgs) -> Result<(), String> {
    Err("this build has no recorder: build with the `record` feature (on by default)".into())
}

#[cfg(feature = "studio")]
pub(super) fn studio_command(args: &StudioArgs) -> Result<(), String> {
    crate::studio::run(crate::studio::StudioOptions {
        study: args.study.clone(),
        screenshot: args.screenshot.clone(),
        exit_after_frames: args.exit_after_frames,
        width: args.width,
        height: args.height,
        live: args.live.then(|| (args.bind.clone(), args.rig.clone())),
        key: args.link.key.clone(),
        insecure_v1: args.link.insecure_v1,
        sweep: args.sweep.clone(),
    })
}

#[cfg(not(feature = "studio"))]
pub(super) fn studio_command(_: &StudioArgs) -> Result<(), String> {
    Err("this build has no studio: build with the `studio` feature (on by default)".into())
}

pub(super) fn rig_emulator_command(args: &RigEmulatorArgs) -> Result<(), String> {
    use crate::rig::emulator::{LinkFaults, RigSim, SensorFaults, run};
    let p = |name: &str, v: f64| {
        if (0.0..=1.0).contains(&v) {
            Ok(v)
        } else {
            Err(format!("--{name} {v} is not a probability in [0, 1]"))
        }
    };
    let faults = LinkFaults {
        loss: p("loss", args.loss)?,
        reorder: p("reorder", args.reorder)?,
        duplicate: p("duplicate", args.duplicate)?,
        delay_us: args.delay_us,
    };
    if !(args.duration.is_finite() && args.duration > 0.0) {
        return Err(format!("--duration {} must be positive", args.duration));
    }
    let channel = |c: usize| {
        if c < crate::rig::protocol::CHANNELS {
            Ok(c)
        } else {
            Err(format!("channel {c} is not 0..17"))
        }
    };
    let noisy = match &args.noisy_stroke {
        None => None,
        Some(s) => {
            let (c, a) = s
                .split_once(':')
                .ok_or(format!("--noisy-stroke {s}: expected CHANNEL:MM"))?;
            let c = c
                .parse()
                .map_err(|_| format!("--noisy-stroke {s}: bad channel"))?;
            let a: f64 = a
                .parse()
                .map_err(|_| format!("--noisy-stroke {s}: bad amplitude"))?;
            Some((channel(c)?, a))
        }
    };
    let mut machine = rig_machine(args.machine.as_deref())?;
    if let Some(path) = &args.torso_file {
        let torso = crate::io::machine_toml::load_coupled_torso(
            path,
            machine.exoskeleton.moving_ring_rest(),
        )
        .map_err(|e| e.to_string())?;
        machine
            .set_torso(torso)
            .map_err(|e| format!("{}: {e}", path.display()))?;
    }
    let mut rig = RigSim::with_machine(args.seed, machine);
    if let Some(path) = &args.calibration {
        rig.calibration = crate::rig::calibration::Calibration::load(path)?;
    }
    rig.faults = SensorFaults {
        frozen_stroke: args.frozen_stroke.map(channel).transpose()?,
        noisy_stroke: noisy,
    };
    let security = args.link.security()?;
    let socket = std::net::UdpSocket::bind(args.bind)
        .map_err(|e| format!("cannot bind {}: {e}", args.bind))?;
    eprintln!(
        "rig emulator on {} for {} s of rig time, telemetry to {} at {} Hz, {}",
        args.bind,
        args.duration,
        args.peer,
        1000.0 * args.speed,
        match &security {
            crate::rig::auth::Security::Paired(k) => format!("protocol version 2 ({k:?})"),
            crate::rig::auth::Security::InsecureV1 => "protocol version 1 (unauthenticated)".into(),
        }
    );
    if !(args.speed.is_finite() && (0.01..=100.0).contains(&args.speed)) {
        return Err(format!("--speed {} must be in [0.01, 100]", args.speed));
    }
    let report = run(
        &socket,
        args.peer,
        &security,
        &mut rig,
        faults,
        args.duration,
        args.speed,
    )
    .map_err(|e| format!("rig emulator: {e}"))?;
    eprintln!(
        "{} ticks; {} datagrams sent, {} dropped, {} reordered, {} duplicated; {} commands applied, {} refused{}",
        report.ticks,
        report.sent,
        report.dropped,
        report.reordered,
        report.duplicated,
        report.commands,
        report.refused,
        report
            .watchdog_at_us
            .map(|t| format!("; watchdog tripped at {:.3} s", t as f64 * 1e-6))
            .unwrap_or_default()
    );
    eprintln!("rig link: {}", link_counters(&report.link.report()));
    Ok(())
}

/// Every reason a link refused datagrams for, in one line: a link's counters as the rig reports
/// them (kind 8; the host's own through `LinkStats::report`), so both ends print alike.
pub fn link_counters(r: &crate::rig::protocol::RigLinkReport) -> String {
    format!(
        "{} datagrams: {} accepted, {} handshakes; refused: {} bad tag, {} another key, {} old \
         session, {} other version, {} malformed, {} from other addresses, {} duplicates, {} \
         reordered; {} lost",
        r.datagrams,
        r.accepted,
        r.handshakes,
        r.bad_tag,
        r.wrong_key,
        r.old_session,
        r.bad_version,
        r.malformed,
        r.from_other_peer,
        r.duplicates,
        r.reordered,
        r.lost
    )
}

/// `scolio record --source udp://ADDR`: a live session with the rig, written as it arrives
/// (record::LiveRecorder: every message to the CSV, the recording at --rrd-rate), so that
/// memory stays flat and a crash loses at most the last half second.
#[cfg(feature = "record")]
fn record_live(
    args: &RecordArgs,
    patient: &crate::scene::PatientModel,
    source: &str,
    t0: std::time::Instant,
) -> Result<(), String> {
    use crate::record::{LiveRecorder, LiveRecording};
    use crate::rig::host::LiveSession;
    use crate::rig::protocol::ControllerId;
    use std::time::{Duration, Instant};
    let bind = udp_address("--source", source)?;
    if !(args.duration.is_finite() && args.duration > 0.0) {
        return Err(format!("--duration {} must be positive", args.duration));
    }
    for (name, rate) in [("rrd-rate", args.rrd_rate), ("scene-rate", args.scene_rate)] {
        if !(rate.is_finite() && rate > 0.0) {
            return Err(format!("--{name} {rate} must be positive"));
        }
    }
    let machine = rig_machine(args.rig_machine.as_deref())?;
    // The controller given (or the study's); without one, the rig's own.
    let chosen = match args.spec.controller_choice()? {
        None => None,
        Some(c) => Some(crate::rig::envelope::rig_controller(c.single()?)?),
    };
    let gains = live_gains(args)?;
    let targets = paper_run_targets(args)?;
    let log_dir = args
        .log_dir
        .clone()
        .unwrap_or_else(|| args.rrd.with_extension("session"));
    let what = LiveRecording {
        rrd: args.rrd.clone(),
        every_s: 1.0 / args.rrd_rate,
        scene_every_s: 1.0 / args.scene_rate,
        // As a simulation's: spread evenly over the session, the first at its start, the last
        // at its end.
        render: (args.frames > 0)
            .then(|| (args.frames, args.duration / (args.frames.max(2) - 1) as f64)),
        options: args.options(),
    };
    let rig = args.rig.to_string();
    let mut recorder = LiveRecorder::create(&what, patient, &machine, &rig)?;
    eprintln!(
        "live: {} s from the rig at {rig} (host {bind}), to {} and {}",
        args.duration,
        args.rrd.display(),
        log_dir.display()
    );
    let security = args.link.security()?;
    // Declared before the session: on an early return the session is dropped (its log closed)
    // first, then the filing completes.
    let mut filing = LiveFiling::begin(args, &log_dir)?;
    let session =
        LiveSession::connect_logged(bind, args.rig, security, machine.clone(), || {}, &log_dir)?;
    session.wait_paired(crate::rig::host::PAIRING_TIMEOUT)?;
    let started = Instant::now();
    let end_at = started + Duration::from_secs_f64(args.duration);
    // Without a controller given, the one the rig reports running (its first telemetry).
    let controller = match chosen {
        Some(c) => c,
        None => reported_controller(&session, &mut recorder, end_at)?,
    };
    if controller == ControllerId::None {
        eprintln!(
            "warning: the rig runs no controller and none was given (--controller ic|mraic): it stays where it is"
        );
    }
    session.set_point(true, controller, &targets)?;
    for (k, values) in gains.iter().enumerate() {
        if !values.is_empty() {
            if controller == ControllerId::None {
                return Err("--gain needs a controller: give --controller ic|mraic".into());
            }
            session.gains(k as u8 + 1, controller, values)?;
        }
    }
    let mut failed = None;
    while Instant::now() < end_at {
        std::thread::sleep(Duration::from_millis(50).min(end_at - Instant::now().min(end_at)));
        if let Err(e) = recorder.append(&session.drain_frames()) {
            failed = Some(e);
            break;
        }
        filing.beat();
    }
    let log_error = session.log_error();
    let live = session.finish();
    filing.complete();
    if let Some(e) = failed {
        return Err(format!("{e} (the files hold the session up to there)"));
    }
    recorder.append(&live.frames)?;
    let report = recorder.finish()?;
    print_live_report(&live, &report, &rig, controller, &log_dir, args, t0);
    if let Some(e) = log_error {
        return Err(format!("{e} (the log holds the session up to there)"));
    }
    if let Some(e) = live.error {
        return Err(format!("{e} (the files hold the session up to there)"));
    }
    if report.messages == 0 {
        return Err(format!(
            "no telemetry from the rig at {rig} in {} s",
            args.duration
        ));
    }
    Ok(())
}

/// `record --source --clinic-patient`: the live session's row in the clinic store, running from
/// before the link opens until its log is closed. What the store refuses at the start stops the
/// recording before it starts; a failure later (the store unreachable) is said and the session
/// goes on, its log on disk to import by hand.
#[cfg(feature = "record")]
struct LiveFiling {
    #[cfg(feature = "clinic")]
    row: Option<(crate::clinic::Store, i64, std::time::Instant)>,
}

#[cfg(feature = "record")]
impl LiveFiling {
    #[cfg(feature = "clinic")]
    fn begin(args: &RecordArgs, log_dir: &std::path::Path) -> Result<Self, String> {
        let Some(code) = &args.clinic_patient else {
            return Ok(Self { row: None });
        };
        let user = args
            .clinic_user
            .clone()
            .unwrap_or_else(crate::clinic::os_user);
        let location = crate::clinic::Location::parse(&args.clinic_db)
            .map_err(|e| format!("--clinic-db {e}"))?;
        let mut store = crate::clinic::Store::open(location, &user).map_err(|e| e.to_string())?;
        let id = store
            .begin_live_session(
                code,
                log_dir,
                args.rig_machine.as_deref(),
                args.clinic_plan,
                args.clinic_session,
            )
            .map_err(|e| e.to_string())?;
        eprintln!(
            "clinic: live session {id} of {code} filed running in {}",
            store.location()
        );
        Ok(Self {
            row: Some((store, id, std::time::Instant::now())),
        })
    }

    #[cfg(not(feature = "clinic"))]
    fn begin(args: &RecordArgs, _: &std::path::Path) -> Result<Self, String> {
        match &args.clinic_patient {
            Some(_) => Err("--clinic-patient needs a build with the clinic feature".into()),
            None => Ok(Self {}),
        }
    }

    /// The heartbeat, every HEARTBEAT_MS.
    fn beat(&mut self) {
        #[cfg(feature = "clinic")]
        if let Some((store, id, last)) = &mut self.row
            && last.elapsed().as_millis() as i64 >= crate::clinic::live::HEARTBEAT_MS
        {
            *last = std::time::Instant::now();
            if let Err(e) = store.live_heartbeat(*id) {
                eprintln!("warning: clinic: live session {id}'s heartbeat: {e}");
            }
        }
    }

    /// The session's end: its log filed and the row completed (once).
    fn complete(&mut self) {
        #[cfg(feature = "clinic")]
        if let Some((mut store, id, _)) = self.row.take() {
            match store.complete_live_session(id, None) {
                Ok(row) => eprintln!(
                    "clinic: live session {id} completed{}{}",
                    row.session_id
                        .map_or(String::new(), |s| format!(", filed as session {s}")),
                    row.note.map_or(String::new(), |n| format!(" ({n})"))
                ),
                Err(e) => eprintln!(
                    "warning: clinic: live session {id} could not be completed: {e} (its log \
                     stays on disk: scolio clinic session recover, or session import)"
                ),
            }
        }
    }
}

#[cfg(feature = "record")]
impl Drop for LiveFiling {
    fn drop(&mut self) {
        self.complete();
    }
}

/// The gains to send to each SGP: the study's, then `--gain` (SGP-prefixed names).
#[cfg(feature = "record")]
fn live_gains(args: &RecordArgs) -> Result<[Vec<(String, f64)>; 3], String> {
    let mut gains: [Vec<(String, f64)>; 3] = Default::default();
    if let Some(study) = args.spec.study()? {
        let values: Vec<(String, f64)> = study.gains.into_iter().collect();
        crate::sim::machine_runs::split_machine_parameters(&values, &mut gains)?;
    }
    crate::sim::machine_runs::split_machine_parameters(&args.spec.gain_values()?, &mut gains)?;
    Ok(gains)
}

/// The run's motion for SGP2 (its end point relative to the paper's rest, as an offset from the
/// rig's SGP2 rest), SGP1 and SGP3 held at rest.
#[cfg(feature = "record")]
fn paper_run_targets(args: &RecordArgs) -> Result<[crate::rig::protocol::Target; 3], String> {
    use crate::rig::protocol::Target;
    let run = crate::sim::runs::trajectory(args.spec.paper_run()?);
    let end = run.sample(run.duration()).chi;
    let q0 = crate::model::trajectory::PAPER_Q0;
    let rest = Target {
        pose: [0.0; 6],
        duration_s: 1.0,
    };
    let sgp2 = Target {
        pose: std::array::from_fn(|i| (end[i] - q0[i]) as f32),
        duration_s: 1.0,
    };
    Ok([rest, sgp2, rest])
}

/// The controller the rig reports running in its first telemetry (recorded as it comes), or
/// none by `end_at`.
#[cfg(feature = "record")]
fn reported_controller(
    session: &crate::rig::host::LiveSession,
    recorder: &mut crate::record::LiveRecorder,
    end_at: std::time::Instant,
) -> Result<crate::rig::protocol::ControllerId, String> {
    use crate::rig::protocol::ControllerId;
    use std::time::{Duration, Instant};
    loop {
        let frames = session.drain_frames();
        recorder.append(&frames)?;
        if let Some(f) = frames.first() {
            return Ok(f.controller);
        }
        if Instant::now() >= end_at {
            return Ok(ControllerId::None);
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// What a live recording gave, on stderr: both ends' link counters, the renderer, the counts.
#[cfg(feature = "record")]
fn print_live_report(
    live: &crate::rig::host::LiveRun,
    report: &crate::record::LiveRecordReport,
    rig: &str,
    controller: crate::rig::protocol::ControllerId,
    log_dir: &std::path::Path,
    args: &RecordArgs,
    t0: std::time::Instant,
) {
    eprintln!(
        "live: host link: {}; {} poses not solved",
        link_counters(&live.stats.report()),
        live.fk_failures
    );
    match &live.rig_link {
        Some(r) => eprintln!("live: rig link (its last report): {}", link_counters(r)),
        None => eprintln!("live: rig link: no report from the rig (version 1 has none)"),
    }
    match (&report.adapter, &report.no_images) {
        (Some(a), _) => eprintln!("renderer: {a}"),
        (None, Some(why)) => eprintln!("warning: no rendered frames in the recording: {why}"),
        _ => {}
    }
    eprintln!(
        "live rig at {rig} with {controller:?}: {} messages ({:.2} s of rig time) logged to {}, {} samples and {} frames to {} in {:.2} s",
        report.messages,
        report.last_t,
        log_dir.display(),
        report.samples,
        report.frames_rendered,
        args.rrd.display(),
        t0.elapsed().as_secs_f64()
    );
}
