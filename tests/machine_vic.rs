//! The rings' impedance in {H} and the machine's variable impedance (control::ring_impedance):
//! the law held against the machine's forward dynamics (a second formulation: the mass matrix
//! of the 39 bodies, not the Newton-Euler pass the controller inverts), and the band's claims
//! over seeds on the band study (sim::machine_band; docs/results.md, "The variable impedance on
//! the machine").
#![allow(clippy::needless_range_loop)] // index loops over rings and axes, as the equations read

use scolio_studio::control::identify::IdentifySettings;
use scolio_studio::control::impedance::ImpedanceGains;
use scolio_studio::control::ring_impedance::{
    MachineControlInput, MachineController, RingImpedanceController, RingVariable,
};
use scolio_studio::io::machine_toml::{SHIPPED_MACHINE, load_machine_and_torso};
use scolio_studio::model::coupled_torso::CoupledTorso;
use scolio_studio::model::machine::{
    Exoskeleton, MachineState, chain_motion, chain_velocities, forward_dynamics,
};
use scolio_studio::model::pose::{Accel, Pose, Twist, Vec3, Vec6};
use scolio_studio::model::torso::{StiffnessStep, TorsoVariation};
use scolio_studio::model::trajectory::TrajectoryPoint;
use scolio_studio::sim::machine_band::{BandController, BandStudy, band_run, band_run_with};
use scolio_studio::sim::machine_loop::{MachineControllers, Samples, simulate_machine_with};
use scolio_studio::sim::machine_runs::{
    MachineRun, MachineRunRequest, prepare_machine_on, stroke_at_rest,
};
use scolio_studio::sim::request::ControllerKind;
use std::path::Path;

fn shipped() -> (Exoskeleton, CoupledTorso) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let (ex, torso) = load_machine_and_torso(&root.join(SHIPPED_MACHINE)).unwrap();
    (ex, torso.unwrap())
}

struct Rng(u64);

impl Rng {
    fn next(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((self.0 >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    }

    fn v(&mut self, m: f64) -> Vec3 {
        Vec3::new(self.next() * m, self.next() * m, self.next() * m)
    }
}

fn point(pose: Pose, twist: Twist, accel: Accel) -> TrajectoryPoint {
    TrajectoryPoint {
        t: 0.0,
        chi: pose.to_xyz_angles(),
        chi_d: [0.0; 6],
        chi_dd: [0.0; 6],
        pose,
        twist,
        accel,
    }
}

/// With the exact model, the 18 forces the rings' impedance computes make every ring's
/// acceleration in {H} the one its own impedance asks for, alpha_k = a_d,k + Md^-1 (Cd e_d,k +
/// Kd e_k - F_k), at random moving states, desired motions and torso wrenches: checked through
/// the machine's forward dynamics (the mass matrix of the 39 bodies) and the chain's outward
/// kinematics, not through the Newton-Euler pass the controller inverts. Each ring's gains
/// differ, so a ring answering with a neighbour's would fail. Checked once: feeding the rings'
/// accelerations to the inverse dynamics as if they were the relative ones (no
/// `relative_accels`) fails it by about 10 m/s^2.
#[test]
fn the_rings_impedance_gives_each_ring_its_own_impedance_in_h() {
    let (ex, _) = shipped();
    let gains = [
        ImpedanceGains::uniform(2.0, 400.0, 40000.0),
        ImpedanceGains::uniform(1.5, 300.0, 20000.0),
        ImpedanceGains::uniform(3.0, 600.0, 60000.0),
    ];
    let mut c = RingImpedanceController::new(ex.clone(), gains, None).unwrap();
    let mut rng = Rng(7);
    for trial in 0..10 {
        let mut measured = ex.rest_state();
        let mut desired = [point(Pose::identity(), Twist::default(), Accel::default()); 3];
        for k in 0..3 {
            measured.pose[k] = ex.rest[k].retract(&rng.v(0.004), &rng.v(0.03));
            measured.twist[k] = Twist::new(rng.v(0.03), rng.v(0.3));
            desired[k] = point(
                ex.rest[k].retract(&rng.v(0.004), &rng.v(0.03)),
                Twist::new(rng.v(0.03), rng.v(0.3)),
                Accel::new(rng.v(0.5), rng.v(5.0)),
            );
        }
        let wrench: [Vec6; 3] = std::array::from_fn(|_| {
            let (f, m) = (rng.v(30.0), rng.v(1.0));
            Vec6::new(f.x, f.y, f.z, m.x, m.y, m.z)
        });
        let input = MachineControlInput {
            t: 0.0,
            dt: 1e-3,
            desired: &desired,
            measured: &measured,
            wrench: &wrench,
        };
        let tau = c.step(&input).unwrap();
        let accel = forward_dynamics(&ex, &measured, &tau, &wrench).unwrap();
        let got = chain_motion(&ex, &measured, &accel);
        let wanted_state = MachineState {
            pose: desired.map(|d| d.pose),
            twist: desired.map(|d| d.twist),
        };
        let wanted = chain_motion(&ex, &wanted_state, &desired.map(|d| d.accel));
        let now = chain_velocities(&ex, &measured);
        for k in 0..3 {
            let (r, w) = (&now.rings[k + 1], &wanted.rings[k + 1]);
            let dp = w.pose.position - r.pose.position;
            let dr = (w.pose.rotation * r.pose.rotation.inverse()).scaled_axis();
            let e = Vec6::new(dp.x, dp.y, dp.z, dr.x, dr.y, dr.z);
            let e_d = w.twist.to_vector() - r.twist.to_vector();
            let g = &gains[k];
            let alpha = w.accel.to_vector()
                + (g.cd.component_mul(&e_d) + g.kd.component_mul(&e) - wrench[k])
                    .component_div(&g.md);
            let off = (got.rings[k + 1].accel.to_vector() - alpha).norm();
            assert!(
                off < 1e-6 * (1.0 + alpha.norm()),
                "trial {trial} ring {}: off by {off} (|alpha| {})",
                k + 1,
                alpha.norm()
            );
        }
    }
}

/// The controllers' own machine for `req` (its perturbed SGPs), as `prepare_machine_on` makes it.
fn controllers_machine(ex: &Exoskeleton, req: &MachineRunRequest) -> Exoskeleton {
    Exoskeleton {
        sgps: scolio_studio::sim::machine_runs::controllers_models(ex, req).unwrap(),
        ..ex.clone()
    }
}

fn step_study() -> BandStudy {
    BandStudy {
        fraction: 0.8,
        hold_s: 5.0,
        variation: TorsoVariation {
            step: Some(StiffnessStep {
                at_s: 3.0,
                fraction: 0.5,
                rise_s: 0.2,
            }),
            ..Default::default()
        },
        band: (20.0, 40.0),
        from_s: 2.5,
    }
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// When the patient tenses (+50 % in 0.2 s at 3 s) under 80 % of run M's correction, the rings'
/// variable impedance keeps T7's force (the ring the correction loads) in the 20-40 N band
/// far longer than the same impedance held fixed (ic-rings) and than IC on each SGP: the
/// medians over 9 seeds, with the 100-seed table in docs/results.md (VIC's median 0.82
/// there, the fixed controllers' 0.46 or less; the bound 0.5 sits between). VIC's runs
/// never stop (the stroke floor keeps the yield inside the strokes) and no pad reaches 70 N. A
/// fixed controller's run may reach a stroke end (ic-rings on seed 8 does, at 3.19 s, on the
/// calibrated torso, after a pad at 94 N): its ticks not reached count as out of the band. The mechanism is the
/// stiffness following the identified torso: pinned at the fixed impedance's 40,000 N/m
/// (kd_min 39,999, kd_max 40,000, through the front ends' parameters) it is ic-rings again: its
/// median is under the bound and within 0.15 of ic-rings' (asserted on the same seeds).
#[test]
fn the_rings_variable_impedance_keeps_t7_in_its_band_when_the_patient_tenses() {
    let (ex, torso) = shipped();
    let study = step_study();
    let share = |c: BandController, seed: u64| {
        let m = band_run(&ex, &torso, &study, c, seed).unwrap();
        if c == BandController::Vic {
            assert!(m.stopped.is_none(), "vic seed {seed}: {:?}", m.stopped);
            assert!(m.peak_pad_n < 70.0, "vic seed {seed}: {}", m.peak_pad_n);
        } else if m.stopped.is_some() || m.peak_pad_n >= 70.0 {
            eprintln!(
                "{} seed {seed}: stopped {:?}, peak pad {:.1} N",
                c.name(),
                m.stopped,
                m.peak_pad_n
            );
        }
        m.in_band[1]
    };
    let seeds = 1..=9u64;
    let median_of = |c: BandController| median(seeds.clone().map(|s| share(c, s)).collect());
    let vic = median_of(BandController::Vic);
    let fixed = median_of(BandController::IcRings);
    let ic = median_of(BandController::Ic);
    eprintln!("T7 in band, median of 9 seeds: vic {vic:.2}, ic-rings {fixed:.2}, ic {ic:.2}");
    assert!(vic >= 0.5, "vic {vic}");
    assert!(
        vic > fixed + 0.3 && vic > ic + 0.3,
        "vic {vic} ic-rings {fixed} ic {ic}"
    );

    // Pinned: the variable part on, its stiffness held at the fixed impedance's, on the same
    // seeds: the claim above fails, and the share is the fixed impedance's again.
    let pinned = median(
        seeds
            .clone()
            .map(|seed| {
                let m = band_run_with(&ex, &torso, &study, BandController::Vic, seed, |r| {
                    for p in &mut r.parameters {
                        p.push(("kd_min".into(), 39999.0));
                        p.push(("kd_max".into(), 40000.0));
                    }
                })
                .unwrap();
                m.in_band[1]
            })
            .collect(),
    );
    eprintln!("pinned: median {pinned:.2}");
    assert!(
        pinned < 0.5 && (pinned - fixed).abs() < 0.15,
        "pinned {pinned} ic-rings {fixed}"
    );
}

/// The tanks' ledgers balance on the band study's VIC (seeds 1 to 3): each ring's tank level is
/// its start plus what it recovered and was returned less what it injected, to 1e-12 J, never
/// under its floor; and the energy the stroke floor forced past an empty tank stays small.
#[test]
fn the_rings_tanks_balance_their_ledgers_on_the_band_study() {
    let (ex, torso) = shipped();
    let study = step_study();
    let trajectory =
        scolio_studio::sim::machine_band::band_trajectory(&ex, &torso, 0.8, 5.0).unwrap();
    for seed in 1..=3u64 {
        let mut req = MachineRunRequest::new(MachineRun::M, ControllerKind::VIC);
        req.settings.seed = seed;
        req.probe = Some(scolio_studio::sim::machine_loop::machine_default_probe());
        req.variation = Some(study.variation);
        req.settings.stop_at_contact_limit = false;
        let (sc, _) =
            prepare_machine_on(&ex, Some(&torso), &req, "ledger".into(), trajectory.clone())
                .unwrap();
        let model = controllers_machine(&ex, &req);
        let base = ImpedanceGains::uniform(2.0, 400.0, 40000.0);
        let v = RingVariable::new(base, IdentifySettings::rings(), stroke_at_rest(&ex)).unwrap();
        let mut c = RingImpedanceController::new(model.clone(), [base; 3], Some(v)).unwrap();
        let mut ignore = |_: &scolio_studio::sim::machine_loop::MachineRunSample| {};
        let r = simulate_machine_with(
            &sc,
            MachineControllers::Rings(&mut c),
            Samples::Observe(&mut ignore),
        );
        assert!(r.error.is_none(), "seed {seed}: {:?}", r.error);
        let v = c.variable.as_ref().unwrap();
        for (k, t) in v.tanks().iter().enumerate() {
            let l = t.ledger;
            eprintln!(
                "seed {seed} ring {k}: {} rises forced by the stroke floor, {:.4} J",
                l.forced, l.forced_j
            );
            let level = v.gains[k].tank_initial_j + l.recovered_j - l.injected_j + l.returned_j;
            assert!(
                (t.level_j - level).abs() < 1e-12,
                "seed {seed} ring {k}: {l:?}"
            );
            assert!(t.level_j >= v.gains[k].tank_min_j);
            // Passive but for the stroke floor's forced rises, which stay small: 0.19 J at T4
            // and 0.12 J at T7 on seed 1, 0.03 J on seed 2, none on seed 3 (the bound 0.5 J,
            // two and a half times the largest), none at T11.
            assert!(l.forced_j < 0.5, "seed {seed} ring {k}: {l:?}");
        }
    }
}

/// The stroke floor is what keeps the yield inside the strokes. Seed 1 is one of the three seeds
/// of the band study's 100 whose model error (30 %) pushes a ring past its desired pose at the
/// soft stiffness the band asks for (`cargo run --release --no-default-features --example
/// machine_vic_results -- floor 100` lists them: 1, 18 and 54): with the floor (including its
/// rises the tank cannot pay) the front ends' VIC runs to the end, and with the floor taken away
/// (a calibration that says every limb has a metre of stroke, so the floor, and the guard with
/// it, are next to nothing) an SGP runs a limb into its stroke end (SGP3's limb 2 at 2.1 s).
#[test]
fn the_stroke_floor_keeps_the_yield_inside_the_strokes() {
    let (ex, torso) = shipped();
    let study = step_study();
    let seed = 1;
    let with_floor = band_run(&ex, &torso, &study, BandController::Vic, seed).unwrap();
    assert!(
        with_floor.stopped.is_none(),
        "with the floor: {:?}",
        with_floor.stopped
    );
    let without = band_run_with(&ex, &torso, &study, BandController::Vic, seed, |r| {
        r.stroke_calibration = Some([[(1.0, 1.0); 6]; 3])
    })
    .unwrap();
    assert!(
        without
            .stopped
            .as_ref()
            .is_some_and(|why| why.contains("end of its stroke")),
        "without the floor: {:?}",
        without.stopped
    );
}

/// The band's stiffness smoothed and the stroke guard are what keep the band study's worst seed
/// inside the strokes. On seed 54 of the 100 (`machine_vic_results -- floor 100`) the band's
/// Kd = F* k^ / (k^ |D| - F*) swung T7 between 5,000 and 80,000 N/m within 0.1 s as the probe
/// moved D; against the 30 % wrong model T7's force reached 112 N and SGP2 ran limb 5 into its
/// stroke end. With both (the defaults) the run goes to the end; with the stiffness followed
/// unfiltered (kd_smoothing_s = 0), or with the guard off, SGP2's limb 5 reaches its stroke end.
/// The controller is built here as the front ends build it (`band_run` gives the same share).
#[test]
fn the_smoothed_band_stiffness_and_the_stroke_guard_keep_seed_54_inside_the_strokes() {
    use scolio_studio::sim::machine_loop::{
        held_rings, machine_default_probe, probe_level_inertia,
    };
    let (ex, torso) = shipped();
    let study = step_study();
    let seed = 54;
    let trajectory =
        scolio_studio::sim::machine_band::band_trajectory(&ex, &torso, 0.8, study.hold_s).unwrap();
    let mut req = MachineRunRequest::new(MachineRun::M, ControllerKind::VIC);
    req.settings.seed = seed;
    req.probe = Some(machine_default_probe());
    req.variation = Some(study.variation);
    req.settings.stop_at_contact_limit = false;
    let (sc, _) =
        prepare_machine_on(&ex, Some(&torso), &req, "seed 54".into(), trajectory).unwrap();
    let model = controllers_machine(&ex, &req);
    let base = scolio_studio::sim::runs::machine_ic_gains();
    let inertia =
        probe_level_inertia(&torso, req.probe.as_ref().unwrap(), &held_rings(&sc)).unwrap();
    let run = |smoothing: f64, guard: bool| {
        let mut v = RingVariable::new(base, IdentifySettings::rings(), stroke_at_rest(&ex))
            .unwrap()
            .with_level_inertia(inertia);
        v.kd_smoothing_s = smoothing;
        v.stroke_guard = guard;
        let mut c = RingImpedanceController::new(model.clone(), [base; 3], Some(v)).unwrap();
        for k in 0..3 {
            c.set_parameter(k, "band_lo_n", study.band.0).unwrap();
            c.set_parameter(k, "band_hi_n", study.band.1).unwrap();
        }
        let r = simulate_machine_with(&sc, MachineControllers::Rings(&mut c), Samples::Keep);
        let judged: Vec<_> = r.samples.iter().filter(|s| s.t >= study.from_s).collect();
        let inb = judged
            .iter()
            .filter(|s| (20.0..=40.0).contains(&s.sgp[1].fe.fixed_rows::<3>(0).norm()))
            .count();
        (
            r.error.map(|(_, e)| e.to_string()),
            inb as f64 / judged.len().max(1) as f64,
        )
    };
    let (stop, share) = run(0.25, true);
    assert!(stop.is_none(), "with both: {stop:?}");
    let front = band_run(&ex, &torso, &study, BandController::Vic, seed).unwrap();
    assert!(
        (front.in_band[1] - share).abs() < 1e-12,
        "the front ends' vic {} against this one {share}",
        front.in_band[1]
    );
    for (what, smoothing, guard) in [
        ("unfiltered", 0.0, true),
        ("without the guard", 0.25, false),
    ] {
        let (stop, _) = run(smoothing, guard);
        assert!(
            stop.as_ref()
                .is_some_and(|why| why.contains("end of its stroke")),
            "{what}: {stop:?}"
        );
    }
}

/// `vic` on the machine is the rings' variable impedance from every front end's request: its
/// outcome is named `vic-rings`, carries each ring's band for the studio's plots (each ring's
/// own: T7's set apart here) and reports each ring's stiffness in {H} in SGP k's samples, which
/// falls from run B's 40,000 N/m where the band asks; IC on each SGP has no band.
#[test]
fn a_machine_vic_request_runs_the_rings_variable_impedance_with_its_bands() {
    use scolio_studio::sim::machine_runs::run_machine;
    let (ex, torso) = shipped();
    let mut req = MachineRunRequest::new(MachineRun::M, ControllerKind::VIC);
    req.probe = Some(scolio_studio::sim::machine_loop::machine_default_probe());
    // All of the correction: T7's force (46 N at rest on the chain's calibrated torso) above
    // its band, so the band asks the stiffness down.
    req.correction = 1.0;
    req.parameters[1] = vec![("band_lo_n".into(), 25.0), ("band_hi_n".into(), 45.0)];
    let out = run_machine(&ex, Some(&torso), &req).unwrap();
    assert!(out.result.error.is_none(), "{:?}", out.result.error);
    assert_eq!(out.controller, "vic-rings");
    assert_eq!(
        out.force_band,
        [Some((20.0, 40.0)), Some((25.0, 45.0)), Some((20.0, 40.0))]
    );
    assert_eq!(out.sgp_outcome(1).force_band, Some((25.0, 45.0)));
    let last = out.result.samples.last().unwrap();
    assert!(
        last.sgp[1].kd[1] < 40000.0,
        "T7's kd_y {}",
        last.sgp[1].kd[1]
    );
    assert!(last.sgp[1].tank_j > 0.0);
    let ic = run_machine(
        &ex,
        Some(&torso),
        &MachineRunRequest::new(MachineRun::M, ControllerKind::IC),
    )
    .unwrap();
    assert_eq!(ic.controller, "ic");
    assert_eq!(ic.force_band, [None; 3]);
    // The rings' fixed impedance is asked for by its design, and MRAIC has no rings' form.
    let mut rings = MachineRunRequest::new(MachineRun::M, ControllerKind::IC);
    rings.settings.design = scolio_studio::sim::machine_runs::MachineDesign::Rings;
    assert_eq!(
        run_machine(&ex, Some(&torso), &rings).unwrap().controller,
        "ic-rings"
    );
    rings.settings.controller = ControllerKind::MRAIC;
    let err = run_machine(&ex, Some(&torso), &rings).err().unwrap();
    assert!(err.contains("no rings' form"), "{err}");
}

/// A measurement that is not a number (a broken sensor reading) gives the rings' variable
/// impedance an error naming it, never a panic and never forces: in the pose, the twist or the
/// wrench, past the variable part's start (its identification and band running).
#[test]
fn a_non_finite_measurement_is_an_error_of_the_rings_controller() {
    let (ex, _) = shipped();
    let base = ImpedanceGains::uniform(2.0, 400.0, 40000.0);
    let v = RingVariable::new(base, IdentifySettings::default(), stroke_at_rest(&ex)).unwrap();
    let mut c = RingImpedanceController::new(ex.clone(), [base; 3], Some(v)).unwrap();
    let desired = ex
        .rest
        .map(|p| point(p, Twist::default(), Accel::default()));
    for bad in 0..3 {
        let mut measured = ex.rest_state();
        let mut wrench = [Vec6::new(1.0, 20.0, 0.0, 0.0, 0.0, 0.0); 3];
        match bad {
            0 => measured.pose[1].position.x = f64::NAN,
            1 => measured.twist[2].linear.y = f64::NAN,
            _ => wrench[0][1] = f64::NAN,
        }
        let input = MachineControlInput {
            t: 1.5,
            dt: 1e-3,
            desired: &desired,
            measured: &measured,
            wrench: &wrench,
        };
        let r = c.step(&input);
        assert!(r.is_err(), "case {bad}: {r:?}");
        eprintln!("case {bad}: {}", r.unwrap_err());
    }
}
