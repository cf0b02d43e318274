//! A live session recorded as it happens (`scolio record --source`): a Rerun recording written
//! incrementally at a lower rate than the telemetry (the scene and the plots, by default every
//! 10 ms of rig time for the plots, 40 ms for the 3D frames: a 3D frame at 1 kHz shows nothing
//! a frame every 40 ms does not), in batches of [`FLUSH_S`] (one chunk per entity per batch:
//! Rerun's per-chunk overhead is what made small chunks cost gigabytes an hour), flushed after
//! each, so that a crash or `kill -9` loses at most that and the file reads up to there. Every message at full rate goes to the
//! session log beside it (rig::session_log, written by the session's own thread). Nothing of
//! the session is held in memory but the current batch: memory stays flat however long it
//! runs. While it runs the recording has no footer (Rerun's footer manifest grows with every
//! chunk of the stream, #12623 of rerun-io/rerun): a killed session reads as a stream. A session
//! that ends cleanly ([`LiveRecorder::finish`]) is written once more with Rerun's footer (its
//! manifest of every chunk), read back message by message, and put in place of the stream.

use super::rerun::{self, RecordingStream};
use super::{
    APP_ID, PlotSet, RecordOptions, TIMELINE, err, log_plots, log_scene_frames, log_static,
    send_blueprint,
};
use crate::render::draw;
use crate::rig::envelope::RigMachine;
use crate::rig::live_state::LiveFrame;
use crate::scene::{PatientModel, Scene, SceneStatic, live_frame};
use crate::sim::closed_loop::Sample;
use std::path::PathBuf;
use std::time::Instant;

/// The longest the recording goes unflushed (s of wall time): a batch this long is one chunk
/// per entity, and a chunk costs about 3 kB on disk besides its data (its Arrow schema), so
/// shorter batches grow the file (0.5 s: 2.3 GB an hour; 0.8 s: about 1.4 GB) while a crash
/// loses at most this (the session log beside it loses at most 0.5 s of every message).
pub const FLUSH_S: f64 = 0.8;

/// The channel groups a live recording leaves out: the rig's controller's internals the
/// telemetry does not carry (the reference-model error, A^, B^, c^; the host's samples hold
/// zeros there), and fm, which on the rig is fe (both are the pads' wrench).
pub const HOST_UNKNOWN: &[&str] = &[
    "em",
    "e_minus_em",
    "ahat",
    "bhat",
    "chat",
    "fm",
    "kd",
    "tank",
];

/// Where and how a live session is recorded.
#[derive(Clone, Debug)]
pub struct LiveRecording {
    pub rrd: PathBuf,
    /// Rig time between the recording's plot samples (s); the session log has every message.
    pub every_s: f64,
    /// Rig time between its 3D frames (s; at least `every_s`): the scene costs several times
    /// what the plots cost per sample, and 25 frames a second play smoothly.
    pub scene_every_s: f64,
    /// Rendered frames: at most this many, one per this much rig time (s), from the start;
    /// `None` for no frames.
    pub render: Option<(usize, f64)>,
    pub options: RecordOptions,
}

/// The offscreen renderer of a live recording, and when it draws next.
struct LiveRender {
    off: crate::render::Offscreen,
    camera: crate::render::camera::OrbitCamera,
    every_s: f64,
    next_t: f64,
    left: usize,
}

/// What a live recording wrote.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LiveRecordReport {
    /// Telemetry frames seen.
    pub messages: u64,
    /// Samples in the recording (every `every_s`).
    pub samples: u64,
    pub frames_rendered: usize,
    pub adapter: Option<String>,
    pub no_images: Option<String>,
    /// Rig time of the last message (s since the first).
    pub last_t: f64,
}

/// A live session's recording, written as the frames arrive.
pub struct LiveRecorder {
    rec: RecordingStream,
    patient: PatientModel,
    machine: RigMachine,
    statics: SceneStatic,
    /// The kept frames not yet written (at most [`FLUSH_S`] of them).
    pending: Vec<LiveFrame>,
    every_s: f64,
    next_t: f64,
    scene_every_s: f64,
    next_scene_t: f64,
    names_logged: bool,
    finishing: bool,
    last_frame: Option<LiveFrame>,
    status: Option<u8>,
    render: Option<LiveRender>,
    options: RecordOptions,
    last_flush: Instant,
    rrd: PathBuf,
    report: LiveRecordReport,
}

impl LiveRecorder {
    /// Create the recording (its blueprint and scene) for the live
    /// session of a rig that is `machine`, on `patient`, at address `rig`.
    pub fn create(
        what: &LiveRecording,
        patient: &PatientModel,
        machine: &RigMachine,
        rig: &str,
    ) -> Result<Self, String> {
        if !(what.every_s.is_finite() && what.every_s > 0.0) {
            return Err(format!(
                "the recording's sample period {} s must be positive",
                what.every_s
            ));
        }
        let sink = rerun::sink::FileSink::with_options(
            &what.rrd,
            rerun::sink::FileSinkOptions {
                write_footer: false,
            },
        )
        .map_err(|e| format!("{}: cannot write the recording: {e}", what.rrd.display()))?;
        let rec = rerun::RecordingStreamBuilder::new(APP_ID)
            .set_sinks((sink,))
            .map_err(|e| format!("{}: cannot write the recording: {e}", what.rrd.display()))?;
        send_blueprint(&rec, &[1, 2, 3])?;
        let statics = crate::scene::live_statics(patient, &machine.exoskeleton, rig);
        log_static(&rec, &statics)?;
        let mut report = LiveRecordReport::default();
        let render = match what.render {
            Some((left, every_s)) if left > 0 => match start_render(&statics, &what.options) {
                Ok((off, adapter)) => {
                    report.adapter = Some(adapter);
                    Some(LiveRender {
                        off,
                        camera: draw::default_camera(&statics),
                        every_s: every_s.max(0.0),
                        next_t: 0.0,
                        left,
                    })
                }
                Err(why) => {
                    report.no_images = Some(why);
                    None
                }
            },
            _ => None,
        };
        Ok(Self {
            rec,
            patient: patient.clone(),
            machine: machine.clone(),
            statics,
            pending: Vec::with_capacity(128),
            every_s: what.every_s,
            next_t: 0.0,
            scene_every_s: what.scene_every_s.max(what.every_s),
            next_scene_t: 0.0,
            names_logged: false,
            finishing: false,
            last_frame: None,
            status: None,
            render,
            options: what.options.clone(),
            last_flush: Instant::now(),
            rrd: what.rrd.clone(),
            report,
        })
    }

    /// Append `frames` (in order, as the session drained them): one per sample period to the
    /// batch; the batch written and flushed when [`FLUSH_S`] has passed.
    pub fn append(&mut self, frames: &[LiveFrame]) -> Result<(), String> {
        if let Some(f) = frames.last() {
            self.report.messages += frames.len() as u64;
            self.report.last_t = f.t;
            self.last_frame = Some(*f);
        }
        for f in frames {
            // A tenth of a tick early still counts: the rig's clock is in whole microseconds.
            if f.t + 1e-4 >= self.next_t {
                self.next_t = f.t + self.every_s;
                self.pending.push(*f);
            }
        }
        self.log_status(frames)?;
        if self.last_flush.elapsed().as_secs_f64() >= FLUSH_S {
            self.flush()?;
        }
        Ok(())
    }

    /// The scene, the plots and any rendered frame of the kept frames.
    fn log_kept(&mut self, kept: &[LiveFrame]) -> Result<(), String> {
        let mut scene_frames = Vec::with_capacity(kept.len());
        for f in kept {
            if f.t + 1e-4 >= self.next_scene_t {
                self.next_scene_t = f.t + self.scene_every_s;
                scene_frames.push(live_frame(
                    &self.patient,
                    &self.machine.exoskeleton,
                    Some(&self.machine.torso),
                    f,
                ));
            }
        }
        let scene = Scene::new(self.statics.clone(), scene_frames);
        if let Some(scene) = &scene {
            log_scene_frames(&self.rec, scene)?;
        }
        let desired = crate::sim::runs::machine_ic_gains();
        for k in 0..3 {
            let samples: Vec<Sample> = kept.iter().map(|f| f.samples[k]).collect();
            let pads = kept
                .iter()
                .map(|f| std::array::from_fn(|j| f.pad_n[6 * k + j]))
                .collect();
            let set = PlotSet {
                sgp: k + 1,
                samples: &samples,
                reference: None,
                desired,
                pads: Some(pads),
                skip_groups: HOST_UNKNOWN,
                // The constant lines need two points: the first batch's and the last's.
                constants: !self.names_logged || self.finishing,
            };
            log_plots(&self.rec, &set, !self.names_logged)?;
        }
        self.names_logged = true;
        self.report.samples += kept.len() as u64;
        if let Some(scene) = &scene {
            for f in scene.frames() {
                let due = self
                    .render
                    .as_ref()
                    .is_some_and(|r| r.left > 1 && f.t + 1e-4 >= r.next_t);
                if due {
                    self.render_frame(f)?;
                }
            }
        }
        Ok(())
    }

    /// Render `f` offscreen into the recording, one of the frames asked for.
    fn render_frame(&mut self, f: &crate::scene::SceneFrame) -> Result<(), String> {
        let Some(r) = &mut self.render else {
            return Ok(());
        };
        r.next_t = f.t + r.every_s;
        r.left -= 1;
        let list = draw::build(&self.statics, f, &self.options.layers, &self.options.arrows);
        let image = r.off.capture(&list, &r.camera).map_err(|e| e.to_string())?;
        self.rec.set_duration_secs(TIMELINE, f.t);
        self.rec
            .log(
                "/render/camera",
                &rerun::EncodedImage::from_file_contents(image.to_png()?)
                    .with_media_type(rerun::MediaType::png()),
            )
            .map_err(err("/render/camera"))?;
        self.rec.reset_time();
        self.report.frames_rendered += 1;
        Ok(())
    }

    /// A change of the rig's status bits as an event on the timeline.
    fn log_status(&mut self, frames: &[LiveFrame]) -> Result<(), String> {
        use crate::rig::protocol::status;
        for f in frames {
            if self.status == Some(f.status) {
                continue;
            }
            let was = self.status.unwrap_or(0);
            self.status = Some(f.status);
            let set = f.status & !was;
            let names = status::NAMES;
            let on: Vec<&str> = names
                .iter()
                .filter(|(b, _)| set & b != 0)
                .map(|(_, n)| *n)
                .collect();
            let off: Vec<&str> = names
                .iter()
                .filter(|(b, _)| was & b != 0 && f.status & b == 0)
                .map(|(_, n)| *n)
                .collect();
            let level = if set & (status::EMERGENCY_STOP | status::WATCHDOG_TRIPPED) != 0 {
                rerun::TextLogLevel::WARN
            } else {
                rerun::TextLogLevel::INFO
            };
            let text = format!(
                "rig status 0x{:02x}{}{}",
                f.status,
                if on.is_empty() {
                    String::new()
                } else {
                    format!(", set: {}", on.join(", "))
                },
                if off.is_empty() {
                    String::new()
                } else {
                    format!(", cleared: {}", off.join(", "))
                }
            );
            self.rec.set_duration_secs(TIMELINE, f.t);
            self.rec
                .log("/events", &rerun::TextLog::new(text).with_level(level))
                .map_err(err("/events"))?;
            self.rec.reset_time();
        }
        Ok(())
    }

    /// Write the batch and push everything so far to disk.
    pub fn flush(&mut self) -> Result<(), String> {
        let batch = std::mem::take(&mut self.pending);
        if !batch.is_empty() {
            self.log_kept(&batch)?;
        }
        self.pending = batch;
        self.pending.clear();
        self.rec
            .flush_blocking()
            .map_err(|e| format!("{}: flushing the recording: {e}", self.rrd.display()))?;
        self.last_flush = Instant::now();
        Ok(())
    }

    /// Write what is left, flush and close; what was written.
    pub fn finish(mut self) -> Result<LiveRecordReport, String> {
        self.finishing = true;
        if self.pending.is_empty()
            && let Some(last) = self.last_frame
        {
            // The constant lines' second point.
            self.pending.push(last);
        }
        // The last rendered frame is the session's end (the others were spread before it).
        if let Some(last) = self.last_frame
            && self.render.as_ref().is_some_and(|r| r.left > 0)
        {
            let frame = live_frame(
                &self.patient,
                &self.machine.exoskeleton,
                Some(&self.machine.torso),
                &last,
            );
            self.render_frame(&frame)?;
        }
        self.flush()?;
        let (report, rrd) = (self.report.clone(), self.rrd.clone());
        // Close the stream (the sink writes out and lets go of the file), then add the footer.
        drop(self);
        add_footer(&rrd)?;
        Ok(report)
    }
}

/// Write the recording at `path` again with Rerun's footer: every message read back in order
/// and encoded into `PATH.footer-tmp`, which then takes the stream's place (a rename: a crash
/// meanwhile leaves the stream as it was). Memory holds the footer's manifest (per chunk), not
/// the data.
pub fn add_footer(path: &std::path::Path) -> Result<(), String> {
    use rerun::external::re_log_encoding::{CrateVersion, DecoderApp, Encoder, EncodingOptions};
    let what = |e: &dyn std::fmt::Display| format!("{}: adding the footer: {e}", path.display());
    let tmp = path.with_extension("rrd.footer-tmp");
    let input = std::fs::File::open(path).map_err(|e| what(&e))?;
    let output = std::fs::File::create(&tmp).map_err(|e| what(&e))?;
    let mut encoder = Encoder::new_eager(
        CrateVersion::LOCAL,
        EncodingOptions::PROTOBUF_COMPRESSED,
        std::io::BufWriter::new(output),
    )
    .map_err(|e| what(&e))?;
    for msg in DecoderApp::decode_lazy(std::io::BufReader::new(input)) {
        let msg = msg.map_err(|e| what(&e))?;
        encoder.append(&msg).map_err(|e| what(&e))?;
    }
    encoder.finish().map_err(|e| what(&e))?;
    let file = encoder
        .into_inner()
        .map_err(|e| what(&e))?
        .into_inner()
        .map_err(|e| what(&e.error()))?;
    file.sync_all().map_err(|e| what(&e))?;
    std::fs::rename(&tmp, path).map_err(|e| what(&e))
}

fn start_render(
    statics: &SceneStatic,
    options: &RecordOptions,
) -> Result<(crate::render::Offscreen, String), String> {
    let gpu = crate::render::Gpu::headless().map_err(|e| e.to_string())?;
    let adapter = gpu.describe();
    let off = crate::render::Offscreen::new(gpu, statics, options.width, options.height)
        .map_err(|e| e.to_string())?;
    Ok((off, adapter))
}
