//! Speed of a correction plan's check (issue "Correction plans"), on the 2-core CI machine:
//! - the shipped patient, target 25 deg, 12 sessions (2 s ramp, 5 s hold, 2 s release): the
//!   planner, every session's inverse dynamics and closed loop, the feasible fraction:  < 2 s
//! - the studio's re-check after an edit, its first answer: the same plan's preview (the
//!   planner, every session's inverse dynamics, the feasible fraction; the closed loops follow
//!   in the background):                                                                < 300 ms
//! - the studio's re-check after an edit of one session's times (the checker keeps the rest
//!   from the check before: `CheckCache`), its first answer:                          < 300 ms
//! - the full check with classical RK4 in the closed loops (the mass matrix at every stage, the
//!   plan file's `mass_matrix = "every-stage"`): reported, beside the first.
//! - the planner alone (least torso load for 25 deg): reported.
//! - `clinic course update`'s re-check and re-plan (issue 32): the shipped plan's sessions 2-12
//!   re-checked on a learnt torso (the spine 80 % stiffer: session 12 falls 1.1 deg short) and
//!   planned again there, the revision's full check included (with the torso update's own
//!   0.1 s per session, benches/clinic.rs, the whole command's target is < 3 s):        < 2.5 s
//!
//! Run: `cargo bench --no-default-features --bench plan`.

use criterion::{Criterion, criterion_group, criterion_main};
use scolio_studio::plan::{Limits, Plan, PlanControl, Target, rising_sessions};
use std::hint::black_box;

fn shipped_plan() -> Plan {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let lm = scolio_studio::io::landmarks::load_landmarks(
        &root.join("scans/synthetic_right_thoracic_35deg.landmarks.json"),
    )
    .unwrap();
    let (machine, torso) = scolio_studio::io::machine_toml::shipped_machine();
    Plan {
        name: "bench".into(),
        spine: lm.spine,
        machine,
        torso,
        target: Target::Cobb(25.0),
        sessions: rising_sessions(12, 0.3, 1.0, 2.0, 5.0, 2.0),
        limits: Limits::default(),
        control: PlanControl::default(),
    }
}

fn bench(c: &mut Criterion) {
    let plan = shipped_plan();
    let mut group = c.benchmark_group("plan");
    group.sample_size(10);
    group.bench_function("check a 12-session plan (target 25 deg)", |b| {
        b.iter(|| black_box(scolio_studio::plan::check::check(&plan).unwrap()))
    });
    // The same check with classical RK4 in the closed loops' plant (the mass matrix made at
    // every stage, not once per step): what the plan's default `mass_matrix` saves. Reported.
    let mut classical = plan.clone();
    classical.control.mass_update = scolio_studio::plan::MassMatrixUpdate::EveryStage;
    group.bench_function(
        "check a 12-session plan, mass matrix at every RK4 stage",
        |b| b.iter(|| black_box(scolio_studio::plan::check::check(&classical).unwrap())),
    );
    group.bench_function("studio re-check preview of the 12-session plan", |b| {
        b.iter(|| {
            black_box(
                scolio_studio::plan::check::check_at(
                    &plan,
                    scolio_studio::plan::check::Depth::Preview,
                    &|| true,
                )
                .unwrap(),
            )
        })
    });
    group.bench_function("studio re-check preview after one session's edit", |b| {
        use scolio_studio::plan::check::{CheckCache, Depth, check_with};
        // Two plans a hold apart in session 6; each iteration checks the other one, so the
        // kept check is always the one before the edit.
        let mut edited = plan.clone();
        edited.sessions[5].hold_s += 0.5;
        let mut cache = CheckCache::default();
        check_with(&plan, Depth::Preview, &|| true, &mut cache).unwrap();
        let mut flip = false;
        b.iter(|| {
            flip = !flip;
            let p = if flip { &edited } else { &plan };
            black_box(check_with(p, Depth::Preview, &|| true, &mut cache).unwrap())
        })
    });
    group.bench_function("planner: least-load moves for 25 deg", |b| {
        b.iter(|| {
            black_box(
                scolio_studio::plan::planner::plan_for_cobb(
                    &plan.spine,
                    &plan.machine,
                    &plan.torso,
                    25.0,
                )
                .unwrap(),
            )
        })
    });
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let (file, shipped) =
        scolio_studio::plan::file::load_plan(&root.join("assets/plans/shipped_25deg.toml"))
            .unwrap();
    let scales = scolio_studio::plan::TorsoScales {
        revision: Some(1),
        scales: [1.0, 1.3, 0.8, 1.8],
    };
    let learnt = scales.apply(&shipped.torso);
    group.bench_function(
        "course update's re-check and re-plan (sessions 2-12, spine x1.8)",
        |b| {
            b.iter(|| {
                use scolio_studio::plan::revise::{
                    COBB_TOLERANCE_DEG, RevisionInputs, recheck, revise,
                };
                let r = recheck(&shipped, &learnt, 2, COBB_TOLERANCE_DEG).unwrap();
                assert!(r.revise_because.is_some(), "1.1 deg short");
                let inputs = RevisionInputs {
                    scales,
                    recheck: &r,
                    course_session: 2,
                    learnt_note: "",
                };
                black_box(revise(&file, &shipped, &shipped.torso, &inputs).unwrap())
            })
        },
    );
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
