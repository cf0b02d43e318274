//! `scolio record`, `scolio studio` and `scolio rig-emulator`.

use super::RunArgs;
#[cfg(feature = "record")]
use super::shipped;
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct RigEmulatorArgs {
    /// Address to receive commands on (loopback by default).
    #[arg(long, default_value = "127.0.0.1:9870")]
    pub bind: std::net::SocketAddr,
    /// The host: telemetry goes there, and commands are taken only from there.
    #[arg(long, default_value = "127.0.0.1:9871")]
    pub peer: std::net::SocketAddr,
    /// Seconds to run (real time).
    #[arg(long, default_value_t = 60.0)]
    pub duration: f64,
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
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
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
    /// Seconds of live data to record.
    #[arg(long, default_value_t = 5.0)]
    pub duration: f64,
    /// With --source: the machine the rig is [default: the shipped patient's].
    #[arg(long, requires = "source")]
    pub rig_machine: Option<PathBuf>,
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
    use crate::record::record;
    use crate::scene::{DEFAULT_LANDMARKS, DEFAULT_SCAN, load_patient, scene_of_run};
    let t0 = std::time::Instant::now();
    let (scan, landmarks) = match (&args.scan, &args.landmarks) {
        (Some(s), Some(l)) => (s.clone(), l.clone()),
        _ => (shipped(DEFAULT_SCAN), shipped(DEFAULT_LANDMARKS)),
    };
    let patient = load_patient(&scan, &landmarks)?;
    if let Some(machine) = &args.machine {
        return record_machine(args, &patient, machine, t0);
    }
    let options = args.options();
    let (outcome, report) = match &args.source {
        None => {
            let outcome = crate::sim::request::run_request(&args.spec.request()?)?;
            let scene = scene_of_run(&patient, &outcome);
            let report = record(&args.rrd, &scene, &outcome, &options)?;
            (outcome, report)
        }
        Some(source) => {
            // All three SGPs live: each with its own samples and impedance estimate, its ring's
            // six pads.
            let machine = rig_machine(args.rig_machine.as_deref())?;
            let (outcome, frames) = live_outcome(source, args, &machine)?;
            let scene = crate::scene::scene_of_live(
                &patient,
                &machine.exoskeleton,
                &frames,
                &args.rig.to_string(),
            );
            let per: [Vec<crate::sim::closed_loop::Sample>; 3] =
                std::array::from_fn(|k| frames.iter().map(|f| f.samples[k]).collect());
            let pads = std::array::from_fn(|k| {
                frames
                    .iter()
                    .map(|f| std::array::from_fn(|j| f.pad_n[6 * k + j]))
                    .collect()
            });
            let samples = [&per[0][..], &per[1][..], &per[2][..]];
            let sets = crate::record::three_sets(samples, pads, [None; 3], outcome.desired);
            let events = crate::record::run_events(&outcome);
            let report = crate::record::record_sets(&args.rrd, &scene, &sets, &events, &options)?;
            (outcome, report)
        }
    };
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
    let (ex, outcome) = super::engine::machine_outcome(&args.spec, machine, args.correction)?;
    let r = &outcome.result;
    let scene = crate::scene::scene_of_machine_run(patient, &ex, r);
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
    let mut rig = RigSim::with_machine(args.seed, rig_machine(args.machine.as_deref())?);
    if let Some(path) = &args.calibration {
        rig.calibration = crate::rig::calibration::Calibration::load(path)?;
    }
    rig.faults = SensorFaults {
        frozen_stroke: args.frozen_stroke.map(channel).transpose()?,
        noisy_stroke: noisy,
    };
    let socket = std::net::UdpSocket::bind(args.bind)
        .map_err(|e| format!("cannot bind {}: {e}", args.bind))?;
    eprintln!(
        "rig emulator on {} for {} s, telemetry to {} at 1 kHz",
        args.bind, args.duration, args.peer
    );
    let report = run(&socket, args.peer, &mut rig, faults, args.duration)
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
    Ok(())
}

/// A live session with the rig, as the outcome of a run (so the plots and the recorder take it)
/// and its frames (the scene of all three SGPs).
#[cfg(feature = "record")]
fn live_outcome(
    source: &str,
    args: &RecordArgs,
    machine: &crate::rig::envelope::RigMachine,
) -> Result<
    (
        crate::sim::request::RunOutcome,
        Vec<crate::rig::host::LiveFrame>,
    ),
    String,
> {
    use crate::rig::protocol::{ControllerId, Target};
    let bind: std::net::SocketAddr = source
        .strip_prefix("udp://")
        .ok_or(format!("--source {source}: expected udp://ADDRESS:PORT"))?
        .parse()
        .map_err(|e| format!("--source {source}: {e}"))?;
    if !(args.duration.is_finite() && args.duration > 0.0) {
        return Err(format!("--duration {} must be positive", args.duration));
    }
    let controller = match args.spec.controller.single()? {
        crate::sim::request::ControllerKind::Ic => ControllerId::Ic,
        crate::sim::request::ControllerKind::Mraic => ControllerId::Mraic,
    };
    // The run's motion for SGP2 (its end point relative to the paper's rest, as an offset from
    // the rig's SGP2 rest), SGP1 and SGP3 held at rest.
    let req = args.spec.request()?;
    let run = crate::sim::runs::trajectory(req.run);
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
    eprintln!(
        "live: {} s from the rig at {} (host {bind})",
        args.duration, args.rig
    );
    let live = crate::rig::host::run_live(
        bind,
        args.rig,
        machine.clone(),
        controller,
        [rest, sgp2, rest],
        args.duration,
    )?;
    let s = &live.stats;
    eprintln!(
        "live: {} telemetry messages, {} lost, {} reordered, {} duplicates, {} malformed, {} from other addresses; {} poses not solved",
        s.accepted,
        s.lost,
        s.reordered,
        s.duplicates,
        s.malformed(),
        s.from_other_peer,
        live.fk_failures
    );
    if live.frames.is_empty() {
        return Err(format!(
            "no telemetry from the rig at {} in {} s",
            args.rig, args.duration
        ));
    }
    let outcome = crate::rig::host::outcome_of_live(
        live.sgp_samples(1),
        &args.rig.to_string(),
        machine,
        1,
        controller,
    );
    Ok((outcome, live.frames))
}
