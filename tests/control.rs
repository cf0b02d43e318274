//! Interaction control: the paper's claims for runs B and C as assertions across 10 seeds
//! (MODEL.md section 5; docs/results.md has the table of paper versus ours), and the checks of
//! the controllers, the Kalman filter and the plant that make those numbers trustworthy.

mod common;

use scolio_studio::control::impedance::{ImpedanceController, ImpedanceGains};
use scolio_studio::control::kalman::KalmanForm;
use scolio_studio::control::mraic::{AdaptationWeights, MraicController, MraicGains};
use scolio_studio::control::{ControlError, Controller};
use scolio_studio::model::pose::Vec6;
use scolio_studio::sim::closed_loop::{NoiseModel, RunError, RunResult, Scenario, simulate};
use scolio_studio::sim::plant::PlantError;
use scolio_studio::sim::runs::{PaperRun, RunDReference, ic_gains, mraic_gains, scenario};
use scolio_studio::sim::summary::Summary;

const SEEDS: std::ops::RangeInclusive<u64> = 1..=10;

fn perturbed(sc: &Scenario, seed: u64) -> scolio_studio::model::sgp::Sgp {
    common::perturbed(&sc.sgp, seed)
}

/// Run `run` with IC and with MRAIC (the paper's gains, 30 % perturbed model, the paper's noise).
fn both(run: PaperRun, seed: u64) -> (Summary, Summary, RunResult, RunResult) {
    let mut sc = scenario(run, seed);
    // Run C as published exceeds the 70 N contact limit: run it through and report
    // (`run_c_exceeds_the_contact_force_limit`).
    sc.contact_limit.stop = false;
    let mut ic = ImpedanceController::new(perturbed(&sc, seed), ic_gains(run)).unwrap();
    let r_ic = simulate(&sc, &mut ic);
    let g = mraic_gains(run, RunDReference::Paper);
    let mut mr = MraicController::new(perturbed(&sc, seed), g).unwrap();
    let r_mr = simulate(&sc, &mut mr);
    assert!(r_ic.error.is_none(), "IC seed {seed}: {:?}", r_ic.error);
    assert!(r_mr.error.is_none(), "MRAIC seed {seed}: {:?}", r_mr.error);
    (
        Summary::of(&r_ic, "B", "ic", seed, None),
        Summary::of(&r_mr, "B", "mraic", seed, Some((g.am.into(), g.bm.into()))),
        r_ic,
        r_mr,
    )
}

#[test]
fn run_b_contact_starts_at_0_46_s() {
    let mut times = Vec::new();
    for seed in SEEDS {
        let (ic, mr, _, _) = both(PaperRun::B, seed);
        for s in [&ic, &mr] {
            let t = s.contact_time_s.expect("the platform reaches the plane");
            times.push(t);
            assert!(
                (t - 0.46).abs() <= 0.02,
                "{} seed {seed}: contact at {t} s",
                s.controller
            );
        }
    }
    let (lo, hi) = times
        .iter()
        .fold((1.0f64, 0.0f64), |(a, b), t| (a.min(*t), b.max(*t)));
    eprintln!("contact times over 10 seeds, IC and MRAIC: {lo:.3} .. {hi:.3} s");
}

/// Paper: "the same tracking before contact". The two do not share gains (A^(0) = 2 Am,
/// B^(0) ~ 1.8 Bm), so ours is "alike": within a factor 4 per axis and under 0.3 mm (the factor
/// is a bound on the two laws' feedback being of one order, B^(0) = 2 Kd / Md; with IC 20 times
/// stiffer it fails: `mraic_is_better_after_contact_because_it_is_stiffer_not_because_it_adapts`).
#[test]
fn run_b_ic_and_mraic_track_alike_before_contact() {
    for seed in SEEDS {
        let (ic, mr, _, _) = both(PaperRun::B, seed);
        for k in 0..3 {
            let (a, b) = (
                ic.error_before_contact.rms[k],
                mr.error_before_contact.rms[k],
            );
            assert!(a < 3e-4 && b < 3e-4, "seed {seed} axis {k}: {a} {b}");
            assert!(
                a / b < 4.0 && b / a < 4.0,
                "seed {seed} axis {k}: IC {a} MRAIC {b}"
            );
        }
    }
}

/// The check of "MRAIC tracks better than IC after contact" on one seed: on x and z, and on the
/// position error as a whole by a factor of two; `Err` says where it fails.
fn mraic_better_after_contact(ic: &Summary, mr: &Summary) -> Result<(), String> {
    let (a, b) = (&ic.error_after_contact.rms, &mr.error_after_contact.rms);
    for k in [0, 2] {
        if b[k] >= a[k] {
            return Err(format!("axis {k}: MRAIC {} IC {}", b[k], a[k]));
        }
    }
    let norm = |v: &[f64; 6]| (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    if norm(b) >= 0.5 * norm(a) {
        return Err(format!("|e|: MRAIC {} IC {}", norm(b), norm(a)));
    }
    Ok(())
}

/// IC on `run` with its stiffness raised `factor` times (Kd x factor, Cd x sqrt(factor): the
/// same damping ratio), the model and noise of `seed`.
fn stiffened_ic(run: PaperRun, seed: u64, factor: f64) -> Summary {
    let mut sc = scenario(run, seed);
    sc.contact_limit.stop = false;
    let mut g = ic_gains(run);
    g.kd *= factor;
    g.cd *= factor.sqrt();
    let mut ic = ImpedanceController::new(perturbed(&sc, seed), g).unwrap();
    let r = simulate(&sc, &mut ic);
    assert!(r.error.is_none(), "stiffened IC seed {seed}: {:?}", r.error);
    Summary::of(&r, "B", "ic", seed, None)
}

/// Paper: after contact MRAIC tracks better than IC. Ours: on x and z on every seed, on the
/// position error as a whole on every seed, and on y on 9 of the 10 seeds (docs/results.md,
/// "y on one seed"; 9 and the median ratio 5 are the distribution over these 10 seeds).
/// The mechanism is not adaptation (the printed gains leave A^, B^ at A^(0), B^(0): the same
/// holds with Qa = Qb = Qc = 0, `..._because_it_is_stiffer_not_because_it_adapts`) but MRAIC's
/// feedback, B^(0) = 40,000 1/s^2 on the platform's inertia, against which the contact force
/// moves the platform far less than against IC's Kd = 40,000 N/m, which yields to it by design.
#[test]
fn run_b_mraic_tracks_better_than_ic_after_contact() {
    let mut y_better = 0;
    let mut ratio_x = Vec::new();
    for seed in SEEDS {
        let (ic, mr, _, _) = both(PaperRun::B, seed);
        let (a, b) = (&ic.error_after_contact.rms, &mr.error_after_contact.rms);
        if let Err(e) = mraic_better_after_contact(&ic, &mr) {
            panic!("seed {seed}: {e}");
        }
        y_better += usize::from(b[1] < a[1]);
        ratio_x.push(a[0] / b[0]);
        eprintln!(
            "seed {seed}: rms after contact IC [{:.3} {:.3} {:.3}] mm, MRAIC [{:.3} {:.3} {:.3}] mm",
            a[0] * 1e3,
            a[1] * 1e3,
            a[2] * 1e3,
            b[0] * 1e3,
            b[1] * 1e3,
            b[2] * 1e3
        );
    }
    eprintln!("MRAIC better on y on {y_better} of 10 seeds");
    assert!(y_better >= 9, "MRAIC better on y on {y_better} of 10 seeds");
    ratio_x.sort_by(|a, b| a.partial_cmp(b).unwrap());
    assert!(
        ratio_x[5] > 5.0,
        "median IC/MRAIC rms ratio on x {}",
        ratio_x[5]
    );
}

/// What the run-B MRAIC claims rest on, by mutation. Adaptation off (Qa = Qb = Qc = 0): the
/// runs are the same to 1e-6 of their errors, so no claim of this file tests adaptation (the
/// issue's finding, kept as an assertion). The stiffness: IC made 20 times stiffer (Kd x 20,
/// Cd x sqrt 20) tracks as well as MRAIC or better after contact, and the claim of
/// `run_b_mraic_tracks_better_than_ic_after_contact` fails on every seed; so does "alike before
/// contact" (the two laws' feedback no longer alike).
#[test]
fn mraic_is_better_after_contact_because_it_is_stiffer_not_because_it_adapts() {
    for seed in SEEDS {
        let (ic, mr, _, _) = both(PaperRun::B, seed);
        let mut sc = scenario(PaperRun::B, seed);
        sc.contact_limit.stop = false;
        let mut g = mraic_gains(PaperRun::B, RunDReference::Paper);
        g.qa = Vec6::zeros();
        g.qb = Vec6::zeros();
        g.qc = Vec6::zeros();
        let mut fixed = MraicController::new(perturbed(&sc, seed), g).unwrap();
        let off = Summary::of(&simulate(&sc, &mut fixed), "B", "mraic", seed, None);
        for k in 0..3 {
            let (a, b) = (
                mr.error_after_contact.rms[k],
                off.error_after_contact.rms[k],
            );
            assert!(
                (a - b).abs() <= 1e-6 * a,
                "seed {seed} axis {k}: {a} vs {b}"
            );
        }
        let stiff = stiffened_ic(PaperRun::B, seed, 20.0);
        assert!(
            mraic_better_after_contact(&stiff, &mr).is_err(),
            "seed {seed}: MRAIC still better than a 20x stiffer IC"
        );
        let alike = (0..3).all(|k| {
            let (a, b) = (
                stiff.error_before_contact.rms[k],
                mr.error_before_contact.rms[k],
            );
            a / b < 4.0 && b / a < 4.0
        });
        assert!(!alike, "seed {seed}: a 20x stiffer IC still tracks alike");
        assert!(mraic_better_after_contact(&ic, &mr).is_ok());
    }
}

/// Whether max |e - em| of `mr` is inside the bounds of `run_b_mraic_keeps_e_minus_em_small`.
fn e_minus_em_small(mr: &Summary) -> bool {
    let xi = mr.max_abs_e_minus_em;
    xi[..3].iter().all(|x| *x < 0.5e-3) && xi[3..].iter().all(|a| a.to_degrees() < 0.5)
}

/// Paper: max |e - em| 0.02 mm (x), 0.015 mm (y), 0.22 mm (z), < 0.001 deg in orientation, which
/// it reads as MRAIC following its reference model. Ours: under 0.5 mm and 0.5 deg on every seed
/// (z as the paper; x and y: e - em starts at -em(0) = -0.05 mm, and the paper's moment noise,
/// U[0,1) N m on a ring of ~1e-3 kg m^2, moves the orientation by ~0.1 deg; docs/results.md).
/// What this tests is less than the paper's reading: with the printed gains the adaptation that
/// would drive e towards em is inert (`run_b_printed_adaptation_gains_barely_move_a_hat_and_b_hat`),
/// so e - em stays small because e and em each do. The mechanism is MRAIC's stiff feedback (as
/// for tracking after contact): 30 times softer (B^(0) / 30, A^(0) / sqrt 30), the bound fails
/// on most seeds (`..._fails_with_a_soft_feedback`).
#[test]
fn run_b_mraic_keeps_e_minus_em_small() {
    for seed in SEEDS {
        let (_, mr, _, _) = both(PaperRun::B, seed);
        assert!(
            e_minus_em_small(&mr),
            "seed {seed}: {:?}",
            mr.max_abs_e_minus_em
        );
        let xi = mr.max_abs_e_minus_em;
        eprintln!(
            "seed {seed}: max |e - em| [{:.3} {:.3} {:.3}] mm, [{:.3} {:.3} {:.3}] deg",
            xi[0] * 1e3,
            xi[1] * 1e3,
            xi[2] * 1e3,
            xi[3].to_degrees(),
            xi[4].to_degrees(),
            xi[5].to_degrees()
        );
        assert!(xi[2] < 0.5e-3, "seed {seed}: z {}", xi[2]);
        assert!(xi[0] < 0.5e-3 && xi[1] < 0.5e-3, "seed {seed}: {xi:?}");
        for angle in &xi[3..] {
            assert!(
                angle.to_degrees() < 0.5,
                "seed {seed}: {} deg",
                angle.to_degrees()
            );
        }
        // At t = 0 the error is exactly em(0): the 0.05 mm bound is met with equality.
        assert!((xi[0] - 5e-5).abs() < 1e-4);
    }
}

/// The mutation of `run_b_mraic_keeps_e_minus_em_small`: MRAIC's feedback 30 times softer.
#[test]
fn run_b_mraic_keeps_e_minus_em_small_fails_with_a_soft_feedback() {
    let mut failed = 0;
    for seed in SEEDS {
        let mut sc = scenario(PaperRun::B, seed);
        sc.contact_limit.stop = false;
        let mut g = mraic_gains(PaperRun::B, RunDReference::Paper);
        g.a0 /= 30f64.sqrt();
        g.b0 /= 30.0;
        let mut soft = MraicController::new(perturbed(&sc, seed), g).unwrap();
        let s = Summary::of(&simulate(&sc, &mut soft), "B", "mraic", seed, None);
        failed += usize::from(!e_minus_em_small(&s));
    }
    assert!(failed >= 8, "the bound fails on {failed} of 10 seeds only");
}

/// MODEL.md: with Qa = Qb = Qc = I and P1 = P2 = 0.001 I, omega is ~1e-8 and A^, B^ move by
/// less than 1e-6 over 2 s, so they stay at A^(0) = 2 Am and B^(0) ~ 1.8 Bm; the paper's figs 13-14
/// (A^ -> Am, B^ -> Bm within 5 %) cannot come from the printed gains. This is what we get,
/// bounded by what an active adaptation breaks: Qa, Qb, Qc a million times the printed ones
/// move A^ by more than 1e-3 (`..._but_stronger_ones_do`).
#[test]
fn run_b_printed_adaptation_gains_barely_move_a_hat_and_b_hat() {
    for seed in SEEDS {
        let (_, mr, _, _) = both(PaperRun::B, seed);
        let (am, bm) = (mr.am.unwrap(), mr.bm.unwrap());
        for k in 0..3 {
            assert!(
                (mr.final_a_hat[k] - 400.0).abs() < 1e-3,
                "seed {seed}: {}",
                mr.final_a_hat[k]
            );
            assert!(
                (mr.final_b_hat[k] - 40000.0).abs() < 1e-2,
                "seed {seed}: {}",
                mr.final_b_hat[k]
            );
            assert!(mr.final_a_hat[k] / am[k] > 1.9 && mr.final_b_hat[k] / bm[k] > 1.7);
        }
    }
}

/// The mutation of `run_b_printed_adaptation_gains_barely_move_a_hat_and_b_hat`: a million times
/// the printed Qa, Qb, Qc (seed 1, which stays stable with them) moves A^ past its 1e-3 bound.
#[test]
fn run_b_printed_adaptation_gains_barely_move_a_hat_but_stronger_ones_do() {
    let mut sc = scenario(PaperRun::B, 1);
    sc.contact_limit.stop = false;
    let mut g = mraic_gains(PaperRun::B, RunDReference::Paper);
    g.qa *= 1e6;
    g.qb *= 1e6;
    g.qc *= 1e6;
    let mut mr = MraicController::new(perturbed(&sc, 1), g).unwrap();
    let r = simulate(&sc, &mut mr);
    assert!(r.error.is_none(), "{:?}", r.error);
    let s = Summary::of(&r, "B", "mraic", 1, None);
    let moved = (0..3)
        .map(|k| (s.final_a_hat[k] - 400.0).abs())
        .fold(0.0, f64::max);
    assert!(moved > 1e-3, "A^ moved only {moved}");
}

/// How well an impedance estimate explains the measured wrench on axis `j` over the last 0.3 s
/// of a run: the relative rms of Md^ e_dd + Cd^ e_d + Kd^ e - F_m, with e_d and e_dd by central
/// differences of the plant's true error (independent of the filter's own noisy inputs).
fn force_residual(r: &RunResult, est: (f64, f64, f64), j: usize, dt: f64) -> f64 {
    let s = &r.samples;
    let n = s.len();
    let (mut num, mut den) = (0.0, 0.0);
    for k in n - 300..n - 1 {
        let e = |i: usize| s[i].e[j];
        let e_d = (e(k + 1) - e(k - 1)) / (2.0 * dt);
        let e_dd = (e(k + 1) - 2.0 * e(k) + e(k - 1)) / (dt * dt);
        let predicted = est.0 * e_dd + est.1 * e_d + est.2 * e(k);
        num += (predicted - s[k].fm[j]).powi(2);
        den += s[k].fm[j].powi(2);
    }
    (num / den).sqrt()
}

/// Paper: the Kalman estimate of IC's realised impedance does not reach Md, Cd, Kd.
#[test]
fn run_b_kalman_estimate_of_ic_is_off_the_desired_impedance() {
    let g = ic_gains(PaperRun::B);
    for seed in SEEDS {
        let (_, _, r_ic, _) = both(PaperRun::B, seed);
        let last = r_ic.samples.last().unwrap();
        eprintln!(
            "seed {seed}: IC's Kalman estimate x: Md {:.2} Cd {:.0} Kd {:.0}",
            last.kal_md[0], last.kal_cd[0], last.kal_kd[0]
        );
        for k in 0..3 {
            let off_m = (last.kal_md[k] - g.md[k]).abs() / g.md[k];
            assert!(off_m > 0.2, "seed {seed} axis {k}: Md^ {}", last.kal_md[k]);
        }
        // ...and it is an estimate: it explains the measured wrench on x and z (the axes the
        // contact loads) to 10 % over the last 0.3 s (over the 10 seeds it does to 3 %). A
        // filter that never updates fails here (`..._fails_when_the_filter_is_frozen`).
        for j in [0, 2] {
            let est = (last.kal_md[j], last.kal_cd[j], last.kal_kd[j]);
            let res = force_residual(&r_ic, est, j, 1e-3);
            assert!(res < 0.1, "seed {seed} axis {j}: residual {res}");
        }
    }
}

/// The mutation of `run_b_kalman_estimate_of_ic_is_off_the_desired_impedance`: a filter that
/// never updates (P(0) = 0: zero gain) stays at theta(0) and explains none of the wrench.
#[test]
fn run_b_kalman_estimate_of_ic_fails_when_the_filter_is_frozen() {
    for seed in [1, 2, 3] {
        let mut sc = scenario(PaperRun::B, seed);
        sc.contact_limit.stop = false;
        sc.kalman.p0 = [0.0; 3];
        let mut ic = ImpedanceController::new(perturbed(&sc, seed), ic_gains(PaperRun::B)).unwrap();
        let r = simulate(&sc, &mut ic);
        let last = r.samples.last().unwrap();
        let est = (last.kal_md[0], last.kal_cd[0], last.kal_kd[0]);
        assert_eq!(est, (0.0, 0.0, 0.0), "frozen at theta(0)");
        assert!(force_residual(&r, est, 0, 1e-3) >= 0.1);
    }
}

/// Run C goes 20/30/15 mm and back: contact, release, and MRAIC again better after contact (by
/// its stiffer feedback: a 20x stiffer IC is as good or better, checked on every seed).
#[test]
fn run_c_contact_and_release() {
    for seed in SEEDS {
        let (ic, mr, r_ic, _) = both(PaperRun::C, seed);
        assert!(ic.contact_time_s.unwrap() < 0.46 && mr.contact_time_s.unwrap() < 0.46);
        assert!(
            !r_ic.samples.last().unwrap().contact,
            "back at q0 the plane is released"
        );
        let n = |v: &[f64; 6]| (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
        assert!(
            n(&mr.error_after_contact.rms) < n(&ic.error_after_contact.rms),
            "seed {seed}"
        );
        // The mechanism as in run B: against a 20x stiffer IC it no longer holds.
        let stiff = stiffened_ic(PaperRun::C, seed, 20.0);
        assert!(
            n(&mr.error_after_contact.rms) >= n(&stiff.error_after_contact.rms),
            "seed {seed}: MRAIC better than a 20x stiffer IC on run C"
        );
    }
}

/// IC with an exact model and no noise realises Md e_dd + Cd e_d + Kd e = F_m (eq 22): the
/// Kalman filter, from zero, recovers the desired impedance, and closer as the control period
/// shrinks (the 1 kHz zero-order hold takes about Kd dt / 2 off the realised damping). A filter
/// that never updates stays at theta(0) = 0 and fails every bound here.
#[test]
fn exact_ic_realises_the_desired_impedance_and_the_kalman_filter_sees_it() {
    let g = ic_gains(PaperRun::B);
    let mut errors = Vec::new();
    for (dt, form) in [
        (1e-3, KalmanForm::PerAxis),
        (1e-4, KalmanForm::PerAxis),
        (1e-4, KalmanForm::Shared),
    ] {
        let mut sc = scenario(PaperRun::B, 1);
        sc.noise = NoiseModel::none();
        sc.dt = dt;
        sc.kalman.form = form;
        let mut ic = ImpedanceController::new(sc.sgp.clone(), g).unwrap();
        let r = simulate(&sc, &mut ic);
        let l = r.samples.last().unwrap();
        let rel = |a: f64, b: f64| (a - b).abs() / b;
        eprintln!(
            "exact IC, dt {dt}, {form:?}: Md {:.3} Cd {:.2} Kd {:.1}",
            l.kal_md[0], l.kal_cd[0], l.kal_kd[0]
        );
        let e = [
            rel(l.kal_md[0], 2.0),
            rel(l.kal_cd[0], 400.0),
            rel(l.kal_kd[0], 40000.0),
        ];
        assert!(e[2] < 1e-3, "{dt} {form:?}: Kd^ {}", l.kal_kd[0]);
        errors.push(e);
    }
    // At 0.1 ms: Md within 3 %, Cd within 1.5 %.
    for e in &errors[1..] {
        assert!(e[0] < 0.03 && e[1] < 0.015, "{e:?}");
    }
    // Shrinking dt tenfold shrinks the Md and Cd errors at least fivefold.
    assert!(
        errors[1][0] < errors[0][0] / 5.0 && errors[1][1] < errors[0][1] / 5.0,
        "{errors:?}"
    );
}

/// Without contact, noise or perturbation, IC and MRAIC track the free motion to within 1e-5 m.
#[test]
fn exact_free_motion_is_tracked() {
    let mut sc = scenario(PaperRun::B, 1);
    sc.noise = NoiseModel::none();
    sc.environment = scolio_studio::sim::plant::EnvironmentModel::Torso(
        scolio_studio::model::torso::Torso::none(sc.trajectory.sample(0.0).pose),
    );
    let mut ic = ImpedanceController::new(sc.sgp.clone(), ic_gains(PaperRun::B)).unwrap();
    let s = Summary::of(&simulate(&sc, &mut ic), "", "", 1, None);
    assert!(
        s.error_before_contact.max_abs.iter().all(|e| *e < 1e-5),
        "{:?}",
        s.error_before_contact
    );
    let mut g = mraic_gains(PaperRun::B, RunDReference::Paper);
    g.em0 = Vec6::zeros();
    g.c0 = Vec6::zeros();
    let mut mr = MraicController::new(sc.sgp.clone(), g).unwrap();
    let s = Summary::of(&simulate(&sc, &mut mr), "", "", 1, None);
    assert!(
        s.error_before_contact.max_abs.iter().all(|e| *e < 1e-5),
        "{:?}",
        s.error_before_contact
    );
}

#[test]
fn bad_gains_are_refused_with_a_message() {
    let sgp = scenario(PaperRun::B, 1).sgp;
    let mut g = ic_gains(PaperRun::B);
    g.md[2] = -2.0;
    let err = ImpedanceController::new(sgp.clone(), g).err().unwrap();
    assert!(err.to_string().contains("md"), "{err}");
    let mut ic =
        ImpedanceController::new(sgp.clone(), ImpedanceGains::uniform(2.0, 400.0, 4e4)).unwrap();
    assert!(ic.set_parameter("kd_x", f64::NAN).is_err());
    assert!(ic.set_parameter("kd_q", 1.0).is_err());
    ic.set_parameter("kd_x", 1000.0).unwrap();
    assert!(
        ic.parameters()
            .iter()
            .any(|p| p.name == "kd_x" && p.value == 1000.0)
    );

    let mut m = mraic_gains(PaperRun::B, RunDReference::Paper);
    m.bm[0] = 0.0; // an unstable (not asymptotically stable) reference model
    assert!(matches!(
        MraicController::new(sgp.clone(), m),
        Err(ControlError::BadParameter { .. })
    ));
    let mut m = mraic_gains(PaperRun::B, RunDReference::Paper);
    m.qa[1] = f64::INFINITY;
    assert!(MraicController::new(sgp.clone(), m).is_err());
    let mut mr = MraicController::new(sgp, mraic_gains(PaperRun::B, RunDReference::Paper)).unwrap();
    assert!(mr.set_parameter("am_z", -1.0).is_err());
    assert_eq!(
        mr.gains().am[2],
        200.0,
        "a refused value leaves the gains as they were"
    );
}

/// P from the Lyapunov equation (eq 46) works in the loop and satisfies the equation.
#[test]
fn lyapunov_weights_run_b() {
    let sc = scenario(PaperRun::B, 1);
    let mut g: MraicGains = mraic_gains(PaperRun::B, RunDReference::Paper);
    g.weights = AdaptationWeights::Lyapunov {
        q_xi: Vec6::repeat(1.0),
        q_xi_d: Vec6::repeat(1.0),
    };
    let (p1, p2) = g.p1_p2().unwrap();
    // Per axis: p12 = q1 / (2 b), p22 = (p12 + q2 / 2) / a.
    for k in 0..6 {
        let p12 = 1.0 / (2.0 * g.bm[k]);
        assert!((p1[(k, k)] - p12).abs() < 1e-12);
        assert!((p2[(k, k)] - (p12 + 0.5) / g.am[k]).abs() < 1e-12);
    }
    let mut mr = MraicController::new(perturbed(&sc, 1), g).unwrap();
    let r = simulate(&sc, &mut mr);
    assert!(r.error.is_none(), "{:?}", r.error);
}

/// A gain that destabilises the loop stops the run with the time and the cause, and keeps the
/// samples up to the stop.
#[test]
fn a_destabilising_gain_stops_the_run_and_keeps_the_data() {
    let sc = scenario(PaperRun::B, 1);
    let mut g = mraic_gains(PaperRun::B, RunDReference::Paper);
    g.weights = AdaptationWeights::Direct {
        p1: Vec6::repeat(1.0),
        p2: Vec6::repeat(1.0),
    };
    g.qa = Vec6::repeat(1e8);
    let mut mr = MraicController::new(perturbed(&sc, 1), g).unwrap();
    let r = simulate(&sc, &mut mr);
    let err = r.error.clone().expect("the run must stop");
    let stop_t = match &err {
        RunError::Plant {
            t,
            source: PlantError::StrokeEnd { .. },
        } => *t,
        RunError::Control { t, .. } | RunError::Plant { t, .. } => *t,
        other => panic!("{other}"),
    };
    assert!(err.to_string().contains("t = "), "{err}");
    assert!(!r.samples.is_empty() && (r.samples.last().unwrap().t - stop_t).abs() < 1.5e-3);
    assert!(r.samples.len() < 2001);
}

#[test]
fn actuator_limits_are_enforced_and_counted() {
    let sc = scenario(PaperRun::B, 1);
    // A huge stiffness asks for far more than 90 N once in contact.
    let mut ic =
        ImpedanceController::new(perturbed(&sc, 1), ImpedanceGains::uniform(0.02, 400.0, 4e7))
            .unwrap();
    let r = simulate(&sc, &mut ic);
    let bad: Vec<_> = r
        .samples
        .iter()
        .filter(|s| !s.tau.iter().all(|t| t.abs() <= 90.0))
        .map(|s| (s.t, s.tau))
        .take(3)
        .collect();
    assert!(bad.is_empty(), "{bad:?} {:?}", r.error);
    let counted: u64 = r.saturations.iter().sum();
    let seen = r
        .samples
        .iter()
        .filter(|s| s.tau.iter().any(|t| t.abs() == 90.0))
        .count() as u64;
    assert!(counted > 0 && counted >= seen, "{counted} {seen}");
}

/// Run D (the rig's gains): MRAIC's A^(0) = 9000 1/s is stable at the preset 0.1 ms period and
/// unstable at 1 kHz (A^ dt = 9 > 2), where the run stops at a stroke end and says so.
#[test]
fn run_d_needs_a_fast_control_period() {
    let mut sc = scenario(PaperRun::D, 1);
    assert_eq!(sc.dt, 1e-4);
    for reference in [RunDReference::Paper, RunDReference::Eq34] {
        let g = mraic_gains(PaperRun::D, reference);
        let mut mr = MraicController::new(perturbed(&sc, 1), g).unwrap();
        let r = simulate(&sc, &mut mr);
        assert!(r.error.is_none(), "{reference:?}: {:?}", r.error);
        let s = Summary::of(&r, "D", "mraic", 1, None);
        assert!(
            s.error_after_contact.max_abs[1] < 1e-3,
            "{:?}",
            s.error_after_contact
        );
        assert!(s.peak_actuator_force_n < 90.0);
    }
    sc.dt = 1e-3;
    let mut mr = MraicController::new(
        perturbed(&sc, 1),
        mraic_gains(PaperRun::D, RunDReference::Paper),
    )
    .unwrap();
    let r = simulate(&sc, &mut mr);
    let err = r.error.expect("unstable at 1 kHz");
    assert!(err.to_string().contains("stroke"), "{err}");
    assert!(r.samples.len() < 200);
    // IC with run D's gains is stable at 1 kHz.
    let mut ic = ImpedanceController::new(perturbed(&sc, 1), ic_gains(PaperRun::D)).unwrap();
    assert!(simulate(&sc, &mut ic).error.is_none());
}

/// Why figs 13-14 cannot come from eqs 41-44 with positive gains: once em has decayed, the
/// diagonal of A^ changes by Qa [P1 (e^2(t) - e^2(t1)) / 2 + P2 int e_d^2 dt], which only grows,
/// so A^ cannot come down from A^(0) = 2 Am to Am (docs/results.md). Checked with adaptation 1e7
/// times the printed rate (P from eq 46, translational axes), still stable: A^ never gets 1 (of
/// the 200 to Am) below A^(0) (the proportional term omega e_d^T dips by ~0.03), it ends above
/// A^(0), and B^ stays within 0.01 % of B^(0).
#[test]
fn a_hat_cannot_approach_am_from_above() {
    let tr = |v: f64| Vec6::new(v, v, v, 0.0, 0.0, 0.0);
    for seed in 1..=3 {
        let sc = scenario(PaperRun::B, seed);
        let mut g = mraic_gains(PaperRun::B, RunDReference::Paper);
        g.weights = AdaptationWeights::Lyapunov {
            q_xi: Vec6::repeat(1.0),
            q_xi_d: Vec6::repeat(1.0),
        };
        g.qa = tr(1e7);
        g.qb = tr(1e9);
        g.qc = tr(1.0);
        let mut mr = MraicController::new(perturbed(&sc, seed), g).unwrap();
        let r = simulate(&sc, &mut mr);
        assert!(r.error.is_none(), "seed {seed}: {:?}", r.error);
        let late: Vec<_> = r.samples.iter().filter(|s| s.t > 0.1).collect();
        for k in 0..3 {
            let min_a = late
                .iter()
                .map(|s| s.a_hat[k])
                .fold(f64::INFINITY, f64::min);
            let end_a = late.last().unwrap().a_hat[k];
            assert!(
                min_a >= g.a0[k] - 1.0,
                "seed {seed} axis {k}: A^ fell to {min_a}"
            );
            assert!(
                end_a > g.a0[k],
                "seed {seed} axis {k}: A^ did not grow ({end_a})"
            );
            let min_b = late
                .iter()
                .map(|s| s.b_hat[k])
                .fold(f64::INFINITY, f64::min);
            assert!(
                (min_b - g.b0[k]).abs() < 1e-4 * g.b0[k],
                "seed {seed}: B^ {min_b}"
            );
        }
    }
}

/// The safety limit: run B stays under 70 N of contact force; the paper's run C reaches about
/// 100 N, so by default it stops at the first tick over 70 N with the time and the force, and,
/// run through, it reports when the limit was first exceeded.
#[test]
fn run_c_exceeds_the_contact_force_limit() {
    let (ic_b, mr_b, _, _) = both(PaperRun::B, 1);
    for s in [&ic_b, &mr_b] {
        assert!(s.peak_contact_force_n < 70.0 && s.contact_limit_exceeded_at_s.is_none());
    }
    let (ic, mr, _, _) = both(PaperRun::C, 1);
    for s in [&ic, &mr] {
        assert!(s.peak_contact_force_n > 90.0, "{}", s.peak_contact_force_n);
        let t = s.contact_limit_exceeded_at_s.unwrap();
        assert!(t > s.contact_time_s.unwrap() && t < 1.0 && s.contact_limit_ticks > 0);
    }
    let sc = scenario(PaperRun::C, 1);
    let mut mr = MraicController::new(
        perturbed(&sc, 1),
        mraic_gains(PaperRun::C, RunDReference::Paper),
    )
    .unwrap();
    let r = simulate(&sc, &mut mr);
    match r.error {
        Some(RunError::ContactLimit { t, force, limit }) => {
            assert_eq!(limit, 70.0);
            assert!(
                force > 70.0 && force < 72.0,
                "stops at the first tick over: {force}"
            );
            assert_eq!(Some(t), r.contact_limit_first_s);
            assert_eq!(
                r.samples.last().unwrap().t,
                t,
                "the sample over the limit is kept"
            );
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn a_run_request_sets_controller_parameters_refuses_bad_ones_and_scales_the_noise() {
    use scolio_studio::sim::request::{ControllerKind, RunRequest, run_request};
    let mut req = RunRequest::new(PaperRun::B, ControllerKind::IC);
    req.parameters = vec![("kd_x".into(), -1.0)];
    let err = run_request(&req).expect_err("a negative stiffness is refused");
    assert!(err.contains("kd_x") && err.contains("-1"), "{err}");
    req.parameters = vec![("kd_x".into(), 20_000.0)];
    let o = run_request(&req).unwrap();
    assert_eq!(o.desired.kd[0], 20_000.0);
    // Without noise and without model perturbation the seed changes nothing; with the paper's
    // noise it does.
    req.parameters.clear();
    req.settings.noise_scale = 0.0;
    req.settings.perturbation = 0.0;
    let last = |r: &RunRequest| run_request(r).unwrap().result.samples.last().unwrap().e;
    let a = last(&req);
    req.settings.seed = 7;
    assert_eq!(a, last(&req));
    req.settings.noise_scale = 1.0;
    assert_ne!(a, last(&req));
    req.settings.noise_scale = -1.0;
    assert!(run_request(&req).is_err());
}
