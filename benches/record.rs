//! Speed of the headless recorder (issue "One scene, the wgpu renderer, and headless Rerun
//! recordings"), on the 2-core CI machine with Mesa's lavapipe:
//! - `scolio record --run B --controller mraic` with 60 frames at 640x480: < 15 s
//! - the same recording without frames (the data alone):                   < 1 s
//! - the studio: a gain changed to the updated run (simulation and scene of run B): < 100 ms
//! - one offscreen frame at 640x480 and at 1920x1080 (draw list, render, readback): reported
//!   (the studio's 3D view at 1080p: 60 frames per second on a GPU is the studio's target)
//!
//! Each recording includes the closed-loop run and the scene; the patient (scan, rings) is
//! loaded once outside. Run: `cargo bench --bench record`.

use criterion::{Criterion, criterion_group, criterion_main};
use scolio_studio::io::{DEFAULT_LANDMARKS, DEFAULT_SCAN};
use scolio_studio::record::{RecordOptions, record};
use scolio_studio::render::{Gpu, Offscreen, draw};
use scolio_studio::scene::{load_patient, scene_of_run};
use scolio_studio::sim::request::{ControllerKind, RunRequest, run_request};
use scolio_studio::sim::runs::PaperRun;
use std::path::Path;
use std::time::Duration;

fn bench(c: &mut Criterion) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let patient = load_patient(&root.join(DEFAULT_SCAN), &root.join(DEFAULT_LANDMARKS)).unwrap();
    let rrd = std::env::temp_dir().join(format!("scolio-bench-{}.rrd", std::process::id()));
    let request = RunRequest::new(PaperRun::B, ControllerKind::MRAIC);
    let record_run = |frames: usize| {
        let outcome = run_request(&request).unwrap();
        let scene = scene_of_run(&patient, &outcome);
        let options = RecordOptions {
            frames,
            ..RecordOptions::default()
        };
        let report = record(&rrd, &scene, &outcome, &options).unwrap();
        assert_eq!(report.frames_rendered, frames, "{:?}", report.no_images);
    };
    let mut g = c.benchmark_group("record");
    g.sample_size(10);
    g.bench_function("run B, data only", |b| b.iter(|| record_run(0)));
    g.measurement_time(Duration::from_secs(100));
    g.bench_function("run B, 60 frames 640x480", |b| b.iter(|| record_run(60)));
    g.finish();

    // The studio's path from a slider to new plots: set the gain (checked against its range),
    // queue the run on the worker thread, wait for the simulation and the scene.
    let mut study = scolio_studio::studio::state::Study::default();
    study.run.controller = "ic".into();
    let mut app = scolio_studio::studio::StudioApp::new(study, egui::Context::default());
    assert!(app.wait_for_run(Duration::from_secs(60)));
    let mut kd = 40_000.0;
    c.bench_function("studio: gain change to updated run B", |b| {
        b.iter(|| {
            kd = if kd > 30_000.0 { 20_000.0 } else { 40_000.0 };
            app.set_gain("kd_x", kd).unwrap();
            assert!(app.wait_for_run(Duration::from_secs(10)));
        })
    });

    let outcome = run_request(&request).unwrap();
    let scene = scene_of_run(&patient, &outcome);
    let camera = draw::default_camera(&scene.statics);
    let options = RecordOptions::default();
    for (w, h) in [(640, 480), (1920, 1080)] {
        let gpu = Gpu::headless().unwrap();
        eprintln!("adapter: {}", gpu.describe());
        let mut off = Offscreen::new(gpu, &scene.statics, w, h).unwrap();
        c.bench_function(&format!("render one frame {w}x{h} with readback"), |b| {
            b.iter(|| {
                let list = draw::build(
                    &scene.statics,
                    scene.at(1.0),
                    &options.layers,
                    &options.arrows,
                );
                off.capture(&list, &camera).unwrap()
            })
        });
    }
    std::fs::remove_file(&rrd).ok();
}

criterion_group!(benches, bench);
criterion_main!(benches);
