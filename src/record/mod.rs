//! Headless recordings (feature `record`): a scene and its run written as a Rerun `.rrd` file,
//! with rendered frames from the project's renderer and a default blueprint. The entity paths
//! follow docs/recording.md; the tests decode the file with Rerun's own reader.

use crate::model::machine::RING_NAMES;
use crate::model::pose::{Pose, Vec6};
use crate::render::draw::{self, ArrowScale, Layers, palette, utilisation_color};
use crate::render::{Gpu, Offscreen};
use crate::scene::{Scene, SceneFrame};
use crate::sim::request::RunOutcome;
use rerun::blueprint::{
    Blueprint, BlueprintActivation, Horizontal, Spatial2DView, Spatial3DView, Tabs, TimeSeriesView,
    Vertical,
};
use rerun::{RecordingStream, TimeColumn};
use std::path::Path;
use std::time::Instant;

mod live;
pub mod rerun;
pub use live::{FLUSH_S, LiveRecordReport, LiveRecorder, LiveRecording};

/// The timeline every time-varying entity is logged on (seconds of simulated time).
pub const TIMELINE: &str = "sim_time";
/// The application id the viewer groups recordings by.
pub const APP_ID: &str = "scolio-studio";
/// Names of the six pose axes in plots (positions in mm, angles in deg).
pub const POSE_AXES: [&str; 6] = ["x", "y", "z", "alpha", "beta", "gamma"];

#[derive(Clone, Debug, PartialEq)]
pub struct RecordOptions {
    /// Frames rendered offscreen, evenly spread over the run (0: none).
    pub frames: usize,
    pub width: u32,
    pub height: u32,
    pub layers: Layers,
    pub arrows: ArrowScale,
    /// Also write each rendered frame as `frame_NNNN.png` into this folder.
    pub png_dir: Option<std::path::PathBuf>,
}

impl Default for RecordOptions {
    fn default() -> Self {
        Self {
            frames: 60,
            width: 640,
            height: 480,
            layers: Layers::default(),
            arrows: ArrowScale::default(),
            png_dir: None,
        }
    }
}

/// What a recording holds and what it cost.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RecordReport {
    pub samples: usize,
    pub frames_rendered: usize,
    /// The adapter the frames were drawn on.
    pub adapter: Option<String>,
    /// Why there are no frames, when frames were asked for and none could be drawn.
    pub no_images: Option<String>,
    pub data_s: f64,
    pub render_s: f64,
}

fn err(what: &str) -> impl Fn(rerun::RecordingStreamError) -> String + '_ {
    move |e| format!("recording {what}: {e}")
}

fn ser(what: &str) -> impl Fn(rerun::SerializationError) -> String + '_ {
    move |e| format!("recording {what}: {e}")
}

fn rgba(c: glam::Vec3, a: f32) -> rerun::Color {
    // Linear to sRGB, as the viewer expects 8-bit sRGB colours.
    let s = |x: f32| {
        let x = x.clamp(0.0, 1.0);
        let v = if x <= 0.003_130_8 {
            12.92 * x
        } else {
            1.055 * x.powf(1.0 / 2.4) - 0.055
        };
        (255.0 * v).round() as u8
    };
    rerun::Color::from_unmultiplied_rgba(s(c.x), s(c.y), s(c.z), (255.0 * a.clamp(0.0, 1.0)) as u8)
}

fn f3(v: &crate::model::pose::Vec3) -> [f32; 3] {
    [v.x as f32, v.y as f32, v.z as f32]
}

fn mesh3d(mesh: &crate::patient::mesh::TriMesh, color: rerun::Color) -> rerun::Mesh3D {
    let mut m = rerun::Mesh3D::new(mesh.positions.iter().map(f3))
        .with_triangle_indices(
            mesh.triangles
                .iter()
                .map(|t| rerun::TriangleIndices::from(*t)),
        )
        .with_albedo_factor(color.0);
    if let Some(n) = &mesh.normals {
        m = m.with_vertex_normals(n.iter().map(f3));
    }
    m
}

fn transform_columns(
    poses: &[Pose],
) -> Result<impl Iterator<Item = rerun::SerializedComponentColumn>, String> {
    rerun::Transform3D::update_fields()
        .with_many_translation(poses.iter().map(|p| f3(&p.position)))
        .with_many_quaternion(poses.iter().map(|p| {
            let q = p.rotation.quaternion();
            rerun::Quaternion::from_xyzw([q.i as f32, q.j as f32, q.k as f32, q.w as f32])
        }))
        .columns_of_unit_batches()
        .map_err(ser("ring transforms"))
}

struct Series<'a> {
    rec: &'a RecordingStream,
    times: &'a [f64],
    /// Log each series' name (static) with its values: once per recording.
    names: bool,
}

impl Series<'_> {
    /// One entity of `names.len()` series (a group: one row per sample, one scalar per series),
    /// `values` row by row.
    fn send(
        &self,
        path: &str,
        names: &[String],
        values: impl Iterator<Item = f64>,
    ) -> Result<(), String> {
        if self.names {
            self.rec
                .log_static(
                    path,
                    &rerun::SeriesLines::new().with_names(names.iter().cloned()),
                )
                .map_err(err(path))?;
        }
        let cols = rerun::Scalars::new(values)
            .columns(std::iter::repeat_n(names.len(), self.times.len()))
            .map_err(ser(path))?;
        self.rec
            .send_columns(
                path,
                [TimeColumn::new_duration_secs(
                    TIMELINE,
                    self.times.iter().copied(),
                )],
                cols,
            )
            .map_err(err(path))
    }
}

/// The plotted signals of one SGP: its samples (a single-SGP run's, or one SGP of a machine
/// run), MRAIC's reference model, the desired impedance the Kalman estimate is compared with,
/// and its ring's six pad forces where the source has them. Logged under `/plots/sgp{sgp}`.
pub struct PlotSet<'a> {
    /// 1, 2 or 3.
    pub sgp: usize,
    pub samples: &'a [crate::sim::closed_loop::Sample],
    pub reference: Option<(Vec6, Vec6)>,
    pub desired: crate::control::impedance::ImpedanceGains,
    pub pads: Option<Vec<[f64; 6]>>,
    /// Channel groups left out (a live session's: what only the rig's controller knows).
    pub skip_groups: &'a [&'a str],
    /// Log the constant series (the desired impedance, the reference model) with this batch.
    pub constants: bool,
}

/// A timeline event: time, level, text.
pub type Event = (f64, rerun::TextLogLevel, String);

/// Write `scene` (built from `outcome`'s run) to `path` as an .rrd recording.
pub fn record(
    path: &Path,
    scene: &Scene,
    outcome: &RunOutcome,
    options: &RecordOptions,
) -> Result<RecordReport, String> {
    let set = PlotSet {
        sgp: 2,
        samples: &outcome.result.samples,
        reference: outcome.reference,
        desired: outcome.desired,
        pads: None,
        skip_groups: &[],
        constants: true,
    };
    record_sets(path, scene, &[set], &run_events(outcome), options)
}

/// Write a machine run and its `scene` to `path`: every SGP's plots under `/plots/sgpK` (each
/// SGP's view of the run, `MachineRunOutcome::sgp_outcome`), its ring's pads, the run's events.
pub fn record_machine_run(
    path: &Path,
    scene: &Scene,
    m: &crate::sim::machine_runs::MachineRunOutcome,
    options: &RecordOptions,
) -> Result<RecordReport, String> {
    let views: [RunOutcome; 3] = std::array::from_fn(|k| m.sgp_outcome(k));
    let samples = [0, 1, 2].map(|k| &views[k].result.samples[..]);
    let pads = std::array::from_fn(|k| m.result.samples.iter().map(|s| s.pads[k]).collect());
    let reference = [0, 1, 2].map(|k| views[k].reference);
    let sets = three_sets(samples, pads, reference, views[1].desired);
    record_sets(path, scene, &sets, &machine_events(&m.result), options)
}

/// The plot sets of the three SGPs (a machine run or a live session): each one's samples, its
/// ring's six pad forces, its reference model (MRAIC), and the desired impedance.
pub fn three_sets<'a>(
    samples: [&'a [crate::sim::closed_loop::Sample]; 3],
    pads: [Vec<[f64; 6]>; 3],
    reference: [Option<(Vec6, Vec6)>; 3],
    desired: crate::control::impedance::ImpedanceGains,
) -> Vec<PlotSet<'a>> {
    samples
        .into_iter()
        .zip(pads)
        .zip(reference)
        .enumerate()
        .map(|(k, ((samples, pads), reference))| PlotSet {
            sgp: k + 1,
            samples,
            reference,
            desired,
            pads: Some(pads),
            skip_groups: &[],
            constants: true,
        })
        .collect()
}

/// Write `scene` with the plots of every SGP in `sets` and the `events` to `path` (the
/// machine's recordings have `/plots/sgp1`, `/plots/sgp2`, `/plots/sgp3`).
pub fn record_sets(
    path: &Path,
    scene: &Scene,
    sets: &[PlotSet],
    events: &[Event],
    options: &RecordOptions,
) -> Result<RecordReport, String> {
    let started = Instant::now();
    let rec = rerun::RecordingStreamBuilder::new(APP_ID)
        .save(path)
        .map_err(|e| format!("{}: cannot write the recording: {e}", path.display()))?;
    let sgps: Vec<usize> = sets.iter().map(|s| s.sgp).collect();
    send_blueprint(&rec, &sgps)?;
    log_static(&rec, &scene.statics)?;
    log_scene_frames(&rec, scene)?;
    for set in sets {
        log_plots(&rec, set, true)?;
    }
    log_events(&rec, events)?;
    let data_s = started.elapsed().as_secs_f64();
    let mut report = RecordReport {
        samples: scene.frames().len(),
        data_s,
        ..Default::default()
    };
    if options.frames > 0 {
        let t0 = Instant::now();
        match render_frames(&rec, scene, options) {
            Ok((n, adapter)) => {
                report.frames_rendered = n;
                report.adapter = Some(adapter);
            }
            Err(why) => report.no_images = Some(why),
        }
        report.render_s = t0.elapsed().as_secs_f64();
    }
    rec.flush_blocking()
        .map_err(|e| format!("{}: flushing the recording: {e}", path.display()))?;
    Ok(report)
}

/// The default blueprint over the plots of `sgps`, made active and default.
fn send_blueprint(rec: &RecordingStream, sgps: &[usize]) -> Result<(), String> {
    blueprint_of(sgps)
        .send(
            rec,
            BlueprintActivation {
                make_active: true,
                make_default: true,
            },
        )
        .map_err(err("the blueprint"))
}

/// The plots of SGP k (1-3): errors, contact wrench, and tabs of every other channel group.
fn plot_column(k: usize) -> Vertical {
    let o = format!("/plots/sgp{k}");
    let under = |g: &str| format!("{o}/{g}/**");
    let view = |title: &str, groups: &[&str]| -> rerun::blueprint::ContainerLike {
        TimeSeriesView::new(title)
            .with_origin(o.as_str())
            .with_contents(groups.iter().map(|g| under(g)).collect::<Vec<_>>())
            .into()
    };
    Vertical::new([
        view("e and em (mm, deg)", &["e", "em"]),
        view("e - em (mm, deg)", &["e_minus_em"]),
        view("contact wrench fe (N, N m)", &["fe"]),
        Tabs::new([
            view("actuator forces (N)", &["tau"]),
            view("pad forces (N)", &["pads"]),
            view("pose chi_d and chi (mm, deg)", &["chi_d", "chi"]),
            view("twist (mm/s, deg/s)", &["twist"]),
            view("A^ and Am", &["ahat", "am"]),
            view("B^ and Bm", &["bhat", "bm"]),
            view("c^", &["chat"]),
            view(
                "Kalman Md, Cd, Kd and desired",
                &["kal_md", "kal_cd", "kal_kd", "desired"],
            ),
            view("measured wrench fm (N, N m)", &["fm"]),
        ])
        .into(),
    ])
}

/// 3D view with the rendered frames under it, beside SGP2's plots (a single-SGP run).
pub fn blueprint() -> Blueprint {
    blueprint_of(&[2])
}

/// 3D view with the rendered frames under it, beside the plots of `sgps` (one column, or a tab
/// per SGP).
pub fn blueprint_of(sgps: &[usize]) -> Blueprint {
    let plots: rerun::blueprint::ContainerLike = match sgps {
        [k] => plot_column(*k).into(),
        _ => Tabs::new(sgps.iter().map(|k| plot_column(*k).into())).into(),
    };
    let views = Vertical::new([
        Spatial3DView::new("patient and exoskeleton")
            .with_origin("/")
            .with_contents(["/patient/**", "/exo/**"])
            .into(),
        Spatial2DView::new("rendered").with_origin("/render").into(),
    ])
    .with_row_shares([0.6, 0.4]);
    Blueprint::new(Horizontal::new([views.into(), plots]).with_column_shares([0.55, 0.45]))
}

fn log_static(rec: &RecordingStream, s: &crate::scene::SceneStatic) -> Result<(), String> {
    rec.log_static("/", &rerun::ViewCoordinates::FLU())
        .map_err(err("view coordinates"))?;
    rec.log_static("/patient/scan", &mesh3d(&s.scan, rgba(palette::SKIN, 0.45)))
        .map_err(err("/patient/scan"))?;
    for (k, level) in RING_NAMES.iter().enumerate() {
        let ring = format!("/exo/ring/{level}/mesh");
        rec.log_static(
            ring.as_str(),
            &mesh3d(&s.rings[k], rgba(palette::RING, 1.0)),
        )
        .map_err(err(&ring))?;
        if k > 0 {
            let ghost = format!("/exo/ghost/{level}/mesh");
            rec.log_static(
                ghost.as_str(),
                &mesh3d(&s.rings[k], rgba(palette::GHOST, 0.25)),
            )
            .map_err(err(&ghost))?;
        }
    }
    let notes = s
        .labels
        .iter()
        .map(|l| format!("- {l}\n"))
        .collect::<String>();
    rec.log_static(
        "/notes",
        &rerun::TextDocument::new(format!("# Sources of this scene\n\n{notes}"))
            .with_media_type(rerun::MediaType::markdown()),
    )
    .map_err(err("/notes"))?;
    Ok(())
}

fn log_scene_frames(rec: &RecordingStream, scene: &Scene) -> Result<(), String> {
    let frames = scene.frames();
    let times: Vec<f64> = frames.iter().map(|f| f.t).collect();
    let time = || {
        [TimeColumn::new_duration_secs(
            TIMELINE,
            times.iter().copied(),
        )]
    };
    for (k, level) in RING_NAMES.iter().enumerate() {
        let ring: Vec<Pose> = frames.iter().map(|f| f.rings[k]).collect();
        let path = format!("/exo/ring/{level}");
        rec.send_columns(path.as_str(), time(), transform_columns(&ring)?)
            .map_err(err(&path))?;
        if k > 0 {
            let ghost: Vec<Pose> = frames.iter().map(|f| f.ghost[k]).collect();
            let path = format!("/exo/ghost/{level}");
            rec.send_columns(path.as_str(), time(), transform_columns(&ghost)?)
                .map_err(err(&path))?;
        }
    }
    for k in 0..3 {
        for i in 0..6 {
            let path = format!("/exo/sgp{}/limb/{}", k + 1, i + 1);
            let strips = frames.iter().map(|f| {
                rerun::LineStrip3D::from_iter([
                    f3(&f.limbs[k][i].base),
                    f3(&f.limbs[k][i].platform),
                ])
            });
            let colors = frames
                .iter()
                .map(|f| rgba(utilisation_color(f.limbs[k][i].utilisation), 1.0));
            let cols = rerun::LineStrips3D::update_fields()
                .with_strips(strips)
                .with_colors(colors)
                .with_radii(std::iter::repeat_n(0.006f32, frames.len()))
                .columns_of_unit_batches()
                .map_err(ser(&path))?;
            rec.send_columns(path.as_str(), time(), cols)
                .map_err(err(&path))?;
        }
        let level = RING_NAMES[k + 1];
        let path = format!("/exo/pads/{level}");
        let cols = rerun::Points3D::update_fields()
            .with_positions(
                frames
                    .iter()
                    .flat_map(|f| f.pads[k].map(|p| f3(&p.position))),
            )
            .with_colors(
                frames
                    .iter()
                    .flat_map(|f| f.pads[k].map(|p| rgba(utilisation_color(p.utilisation), 1.0))),
            )
            .with_radii(std::iter::repeat_n(0.015f32, 6 * frames.len()))
            .columns(std::iter::repeat_n(6, frames.len()))
            .map_err(ser(&path))?;
        rec.send_columns(path.as_str(), time(), cols)
            .map_err(err(&path))?;
        log_wrench(rec, frames, k, level)?;
    }
    let cols = rerun::LineStrips3D::update_fields()
        .with_strips(
            frames
                .iter()
                .map(|f| rerun::LineStrip3D::from_iter(f.spine.iter().map(f3))),
        )
        .with_colors(std::iter::repeat_n(rgba(palette::SPINE, 1.0), frames.len()))
        .columns_of_unit_batches()
        .map_err(ser("/patient/spine"))?;
    rec.send_columns("/patient/spine", time(), cols)
        .map_err(err("/patient/spine"))?;
    let driven: Vec<usize> = RING_NAMES[1..]
        .iter()
        .filter_map(|l| crate::patient::spine::vertebra_index(l))
        .collect();
    let cols = rerun::Points3D::update_fields()
        .with_positions(
            frames
                .iter()
                .flat_map(|f| driven.iter().map(|&i| f3(&f.spine[i]))),
        )
        .with_colors(std::iter::repeat_n(
            rgba(palette::DRIVEN, 1.0),
            driven.len() * frames.len(),
        ))
        .with_radii(std::iter::repeat_n(0.01f32, driven.len() * frames.len()))
        .columns(std::iter::repeat_n(driven.len(), frames.len()))
        .map_err(ser("/patient/spine/driven"))?;
    rec.send_columns("/patient/spine/driven", time(), cols)
        .map_err(err("/patient/spine/driven"))?;
    rec.log_static(
        "/patient/spine/driven",
        &rerun::Points3D::update_fields().with_labels(RING_NAMES[1..].iter().copied()),
    )
    .map_err(err("/patient/spine/driven"))?;
    Ok(())
}

/// The contact wrench of moving ring k+1 as two arrows (force in N at 4 mm/N, moment in N m at
/// 100 mm/(N m)), only over the frames where the source has one.
fn log_wrench(
    rec: &RecordingStream,
    frames: &[SceneFrame],
    k: usize,
    level: &str,
) -> Result<(), String> {
    let scale = ArrowScale::default();
    let with: Vec<&SceneFrame> = frames.iter().filter(|f| f.wrenches[k].is_some()).collect();
    if with.is_empty() {
        return Ok(());
    }
    let times = || {
        [TimeColumn::new_duration_secs(
            TIMELINE,
            with.iter().map(|f| f.t),
        )]
    };
    for (name, color, scale) in [
        ("force", palette::FORCE, scale.force),
        ("moment", palette::MOMENT, scale.moment),
    ] {
        let path = format!("/exo/wrench/{level}/{name}");
        let vectors = with.iter().map(|f| {
            let w = f.wrenches[k].expect("filtered");
            let v = if name == "force" { w.force } else { w.moment };
            f3(&(v * scale))
        });
        let cols = rerun::Arrows3D::update_fields()
            .with_vectors(vectors)
            .with_origins(
                with.iter()
                    .map(|f| f3(&f.wrenches[k].expect("filtered").origin)),
            )
            .with_colors(std::iter::repeat_n(rgba(color, 1.0), with.len()))
            .columns_of_unit_batches()
            .map_err(ser(&path))?;
        rec.send_columns(path.as_str(), times(), cols)
            .map_err(err(&path))?;
    }
    Ok(())
}

fn log_plots(rec: &RecordingStream, set: &PlotSet, names: bool) -> Result<(), String> {
    use crate::sim::channels::{Channel, PAD_CHANNELS, group_names};
    let samples = set.samples;
    let o = format!("/plots/sgp{}", set.sgp);
    let times: Vec<f64> = samples.iter().map(|s| s.t).collect();
    let series = Series {
        rec,
        times: &times,
        names,
    };
    // Every channel of the run's table (sim::channels, the CSV's columns) in plot units, and
    // what the plots derive from them: one entity per group, one series per channel (a row of
    // six scalars costs one row id and one time, where six entities cost six of each).
    for group in group_names()
        .into_iter()
        .filter(|g| !set.skip_groups.contains(g))
    {
        let cs: Vec<&Channel> = crate::sim::channels::group(group).collect();
        let names: Vec<String> = cs.iter().map(|c| c.label()).collect();
        series.send(
            &format!("{o}/{group}"),
            &names,
            samples
                .iter()
                .flat_map(|s| cs.iter().map(move |c| c.plot_value(s))),
        )?;
    }
    // The references the adapted and estimated values are read against (constants of the run).
    if set.constants {
        let constant = |group: &str, v: &Vec6| -> Result<(), String> {
            let names: Vec<String> = POSE_AXES.iter().map(|a| format!("{group} {a}")).collect();
            series.send(
                &format!("{o}/{group}"),
                &names,
                samples.iter().flat_map(|_| v.iter().copied()),
            )
        };
        if let Some((am, bm)) = &set.reference {
            constant("am", am)?;
            constant("bm", bm)?;
        }
        let d = &set.desired;
        for (group, v) in [("md", &d.md), ("cd", &d.cd), ("kd", &d.kd)] {
            constant(&format!("desired/{group}"), v)?;
        }
    }
    if let Some(pads) = &set.pads {
        let names: Vec<String> = (1..=PAD_CHANNELS.len())
            .map(|j| format!("pad {j} (N)"))
            .collect();
        series.send(
            &format!("{o}/pads"),
            &names,
            pads.iter().flat_map(|p| p.iter().copied()),
        )?;
    }
    Ok(())
}

/// A single-SGP run's events: contact onset, the contact limit, the run's stop.
pub fn run_events(outcome: &RunOutcome) -> Vec<Event> {
    let r = &outcome.result;
    let mut events: Vec<Event> = Vec::new();
    if let Some(s) = r.samples.iter().find(|s| s.contact) {
        events.push((
            s.t,
            rerun::TextLogLevel::INFO.into(),
            format!("contact at t = {:.4} s", s.t),
        ));
    }
    if let Some(t) = r.contact_limit_first_s {
        events.push((
            t,
            rerun::TextLogLevel::WARN.into(),
            format!(
                "contact force over the {:.0} N limit",
                r.contact_force_limit
            ),
        ));
    }
    if let Some(e) = &r.error {
        let t = r.samples.last().map_or(0.0, |s| s.t);
        events.push((
            t,
            rerun::TextLogLevel::ERROR.into(),
            format!("run stopped: {e}"),
        ));
    }
    events
}

/// A machine run's events: a pad over the limit, the run's stop (with its SGP).
pub fn machine_events(r: &crate::sim::machine_loop::MachineRunResult) -> Vec<Event> {
    let mut events: Vec<Event> = Vec::new();
    if let Some(t) = r.contact_limit_first_s {
        events.push((
            t,
            rerun::TextLogLevel::WARN.into(),
            format!("a pad force over the {:.0} N limit", r.contact_force_limit),
        ));
    }
    if let Some((k, e)) = &r.error {
        let t = r.samples.last().map_or(0.0, |s| s.t);
        let who = k.map_or(String::new(), |k| format!("SGP{}: ", k + 1));
        events.push((
            t,
            rerun::TextLogLevel::ERROR.into(),
            format!("run stopped: {who}{e}"),
        ));
    }
    events
}

/// Events on the timeline as text.
fn log_events(rec: &RecordingStream, events: &[Event]) -> Result<(), String> {
    for (t, level, text) in events {
        rec.set_duration_secs(TIMELINE, *t);
        rec.log(
            "/events",
            &rerun::TextLog::new(text.as_str()).with_level(level.clone()),
        )
        .map_err(err("/events"))?;
    }
    rec.reset_time();
    Ok(())
}

/// The sample times of `n` frames spread evenly over the scene.
pub fn frame_times(scene: &Scene, n: usize) -> Vec<f64> {
    let d = scene.duration();
    match n {
        0 => Vec::new(),
        1 => vec![0.0],
        _ => (0..n).map(|j| d * j as f64 / (n - 1) as f64).collect(),
    }
}

fn render_frames(
    rec: &RecordingStream,
    scene: &Scene,
    options: &RecordOptions,
) -> Result<(usize, String), String> {
    let gpu = Gpu::headless().map_err(|e| e.to_string())?;
    let adapter = gpu.describe();
    let mut off = Offscreen::new(gpu, &scene.statics, options.width, options.height)
        .map_err(|e| e.to_string())?;
    let camera = draw::default_camera(&scene.statics);
    if let Some(dir) = &options.png_dir {
        std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    }
    let mut n = 0;
    for t in frame_times(scene, options.frames) {
        let frame = scene.at(t);
        let list = draw::build(&scene.statics, frame, &options.layers, &options.arrows);
        let image = off.capture(&list, &camera).map_err(|e| e.to_string())?;
        let png = image.to_png()?;
        if let Some(dir) = &options.png_dir {
            let file = dir.join(format!("frame_{n:04}.png"));
            std::fs::write(&file, &png)
                .map_err(|e| format!("{}: cannot write: {e}", file.display()))?;
        }
        rec.set_duration_secs(TIMELINE, frame.t);
        rec.log(
            "/render/camera",
            &rerun::EncodedImage::from_file_contents(png).with_media_type(rerun::MediaType::png()),
        )
        .map_err(err("/render/camera"))?;
        n += 1;
    }
    rec.reset_time();
    Ok((n, adapter))
}
