//! The patient's torso learnt over a course (plan::adapt, docs/model.md "The torso over a
//! course"): the update against a second formulation (the batch posterior of a linear model),
//! against a torso truth it was not told, and its refusals.

use nalgebra::{DMatrix, DVector};
use scolio_studio::model::coupled_torso::CoupledTorso;
use scolio_studio::model::pose::Pose;
use scolio_studio::plan::adapt::{
    AdaptSettings, RingStiffness, SCALES, SessionEvidence, TorsoBelief, course_posterior,
    posterior, scaled, update,
};
use scolio_studio::sim::noise::SplitMix64;

fn shipped() -> CoupledTorso {
    scolio_studio::io::machine_toml::shipped_machine().1
}

/// A standard normal draw (Box-Muller).
fn normal(rng: &mut SplitMix64) -> f64 {
    let (u, v) = (rng.unit().max(1e-300), rng.unit());
    (-2.0 * u.ln()).sqrt() * (2.0 * std::f64::consts::PI * v).cos()
}

/// What a session on `truth` identifies at the rings' rest: x and y of each ring, each with a
/// relative error of `sd` (lognormal), at `excitation`.
fn session_on(
    truth: &CoupledTorso,
    rng: &mut SplitMix64,
    sd: f64,
    excitation: f64,
) -> SessionEvidence {
    let rings = truth.ring_rest;
    let mut identified = Vec::new();
    for k in 0..3 {
        let (kk, _) = truth.ring_impedance(k, &rings).expect("held at rest");
        for axis in 0..2 {
            identified.push(RingStiffness {
                ring: k,
                axis,
                stiffness: kk[(axis, axis)] * (sd * normal(rng)).exp(),
                excitation,
            });
        }
    }
    SessionEvidence { rings, identified }
}

#[test]
fn the_update_of_a_linear_model_is_the_batch_posterior() {
    // Second formulation: three sessions applied one after another, each a Gauss-Newton update
    // of the previous posterior, against the information form of all three at once,
    // P = (P0^-1 + sum H' R^-1 H)^-1, m = P (P0^-1 m0 + sum H' R^-1 (z - b)).
    let m0 = DVector::from_vec(vec![0.1, -0.2, 0.05, 0.0]);
    let p0 = DMatrix::from_diagonal(&DVector::from_vec(vec![0.16, 0.16, 0.16, 0.48]));
    // Each session: (H, b, z, R) of z = H x + b + e, e ~ N(0, R).
    type Linear = (DMatrix<f64>, DVector<f64>, DVector<f64>, DMatrix<f64>);
    let sessions: Vec<Linear> = (0..3)
        .map(|s| {
            let f = s as f64;
            let h = DMatrix::from_fn(5, SCALES, |i, j| {
                ((i * 7 + j * 3 + s) % 5) as f64 * 0.4 - 0.6 + 0.1 * f
            });
            let b = DVector::from_fn(5, |i, _| 0.3 * i as f64 - f);
            let z = DVector::from_fn(5, |i, _| (i as f64 * 0.7 + f).sin());
            let r = DMatrix::from_diagonal(&DVector::from_fn(5, |i, _| 0.01 * (1 + i) as f64));
            (h, b, z, r)
        })
        .collect();
    let (mut m, mut p) = (m0.clone(), p0.clone());
    for (h, b, z, r) in &sessions {
        let model = |x: &DVector<f64>| Ok(h * x + b);
        (m, p) = posterior(&m, &p, z, r, model, 3).unwrap();
    }
    let mut info = p0.clone().try_inverse().unwrap();
    let mut shift = &info * &m0;
    for (h, b, z, r) in &sessions {
        let ri = r.clone().try_inverse().unwrap();
        info += h.transpose() * &ri * h;
        shift += h.transpose() * &ri * (z - b);
    }
    let p_batch = info.try_inverse().unwrap();
    let m_batch = &p_batch * shift;
    assert!((&m - &m_batch).amax() < 1e-9, "{m} against {m_batch}");
    assert!((&p - &p_batch).amax() < 1e-9, "{p} against {p_batch}");
}

#[test]
fn twelve_sessions_on_a_stiffer_t7_and_a_softer_t4_predict_the_rings_as_the_truth_does() {
    // The course of issue 32: the patient's tissue 30 % stiffer at T7 and 20 % softer at T4
    // than the plan's torso; each session identifies x and y at each ring with the
    // identification's 5 % error (AdaptSettings::sd_at_reference). What the sessions tell well
    // is the rings' stiffness, which is what a plan's correction depends on: after twelve, the
    // updated torso predicts T7's y stiffness within 2.5 % of the truth's on every one of 8
    // seeds (measured: worst 1.08 %), and the six axes' RMS error below 0.6 of the plan's
    // torso's (measured: worst 0.43). The mechanism is the update: the plan's torso (the
    // ablation, no update) is 4.95 % off at T7 y and 3.15 % RMS, which both bounds refuse (the
    // spine carries most of the rings' stiffness, so 30 % more tissue is 5 % more ring). What
    // they tell poorly is how the tissue and the spine share
    // that stiffness (the rings' stiffness is 0.5-0.8 of the spine's scale and 0.02-0.3 of a
    // ring's tissue): the belief says so, its sd of T4's tissue stays near the prior's, and the
    // truth lies within 3.5 of the belief's own sd on every scale and seed (32 draws: a
    // calibrated Gaussian passes 3.5 sd with 1.5 % chance).
    let base = shipped();
    let truth_scales = [1.0, 1.3, 0.8, 1.0];
    let truth = scaled(&base, &truth_scales.map(f64::ln));
    let s = AdaptSettings::default();
    let rings = base.ring_rest;
    let stiffness = |t: &CoupledTorso| -> Vec<f64> {
        (0..3)
            .flat_map(|k| {
                let (kk, _) = t.ring_impedance(k, &rings).unwrap();
                [kk[(0, 0)], kk[(1, 1)]]
            })
            .collect()
    };
    let (truth_k, plan_k) = (stiffness(&truth), stiffness(&base));
    // T7's y (the correction's plane at the apex ring; index 3), and the RMS over the six.
    let t7y = |a: &[f64]| (a[3] / truth_k[3] - 1.0).abs();
    let rms = |a: &[f64]| -> f64 {
        (a.iter()
            .zip(&truth_k)
            .map(|(a, t)| (a / t - 1.0).powi(2))
            .sum::<f64>()
            / 6.0)
            .sqrt()
    };
    assert!(t7y(&plan_k) > 0.045, "the ablation: {}", t7y(&plan_k));
    let prior = TorsoBelief::prior(&s);
    for seed in 1..=8u64 {
        let mut rng = SplitMix64::new(seed);
        let sessions: Vec<SessionEvidence> = (0..12)
            .map(|_| session_on(&truth, &mut rng, s.sd_at_reference, s.reference_excitation))
            .collect();
        let belief = course_posterior(&base, &prior, &sessions, &s)
            .unwrap()
            .belief;
        let predicted = stiffness(&belief.torso(&base));
        assert!(t7y(&predicted) < 0.025, "seed {seed}: {}", t7y(&predicted));
        assert!(rms(&predicted) < 0.6 * rms(&plan_k), "seed {seed}");
        for (k, t) in truth_scales.iter().enumerate() {
            let z = (belief.mean[k] - t.ln()) / belief.sd(k);
            assert!(z.abs() < 3.5, "seed {seed} scale {k}: {z} sd: {belief:?}");
        }
        // T7's tissue is told somewhat, the spine well, T4's tissue hardly.
        assert!(belief.sd(1) < 0.5 * prior.sd(1));
        assert!(belief.sd(3) < 0.1 * prior.sd(3));
        assert!(belief.sd(2) > 0.6 * prior.sd(2));
    }
}

#[test]
fn a_noise_free_session_finds_the_tissue_scales_it_was_made_on() {
    // Against the truth directly: measurements exact and their error small, one session, the
    // posterior's mode is the truth's scales (the spine's too: six axes tell four scales).
    let base = shipped();
    let truth_scales = [0.9, 1.25, 0.75, 1.1];
    let truth = scaled(&base, &truth_scales.map(f64::ln));
    let s = AdaptSettings {
        sd_at_reference: 1e-4,
        sd_persistent: 0.0,
        iterations: 20,
        ..Default::default()
    };
    let ev = session_on(&truth, &mut SplitMix64::new(1), 0.0, s.reference_excitation);
    let u = update(&base, &TorsoBelief::prior(&s), &ev, &s).unwrap();
    for (k, t) in truth_scales.iter().enumerate() {
        assert!(
            (u.belief.scale(k) / t - 1.0).abs() < 2e-3,
            "scale {k}: {} against {t}",
            u.belief.scale(k)
        );
    }
    // The model after the update predicts what was measured.
    for ((m, _), after) in u.used.iter().zip(&u.predicted_after) {
        assert!((after / m.stiffness - 1.0).abs() < 1e-3);
    }
}

#[test]
fn a_poorly_excited_axis_moves_the_belief_less() {
    // The weighting by excitation: the same stiffness, 30 % above the plan's at T7 x, identified
    // at the reference excitation and at a tenth of it; how far the model's T7 x moves toward
    // it. Weighting removed (one sd for every excitation), both moves are equal and this fails.
    let base = shipped();
    let s = AdaptSettings::default();
    let (kk, _) = base.ring_impedance(1, &base.ring_rest).unwrap();
    let at = |excitation: f64| {
        let ev = SessionEvidence {
            rings: base.ring_rest,
            identified: vec![RingStiffness {
                ring: 1,
                axis: 0,
                stiffness: kk[(0, 0)] * 1.3,
                excitation,
            }],
        };
        let u = update(&base, &TorsoBelief::prior(&s), &ev, &s).unwrap();
        // The fraction of the way (in ln K) from the plan's to the measured.
        let moved = (u.predicted_after[0] / u.predicted_before[0]).ln() / 1.3f64.ln();
        (moved, u.belief)
    };
    let ((well, wb), (poorly, pb)) = (
        at(s.reference_excitation),
        at(s.reference_excitation / 10.0),
    );
    assert!(well > 0.9 && well <= 1.0, "{well}");
    assert!(
        poorly > 0.0 && poorly < well - 0.05,
        "{poorly} against {well}"
    );
    assert!(pb.sd(3) > wb.sd(3));
}

#[test]
fn a_session_with_nothing_identified_updates_nothing_and_says_why() {
    let base = shipped();
    let s = AdaptSettings::default();
    let nothing = SessionEvidence {
        rings: base.ring_rest,
        identified: Vec::new(),
    };
    let e = update(&base, &TorsoBelief::prior(&s), &nothing, &s).unwrap_err();
    assert!(e.contains("nothing identified"), "{e}");
    // A z axis only (not used: the pads do not hold z) is nothing either.
    let z_only = SessionEvidence {
        rings: base.ring_rest,
        identified: vec![RingStiffness {
            ring: 0,
            axis: 2,
            stiffness: 1000.0,
            excitation: 0.1,
        }],
    };
    assert!(update(&base, &TorsoBelief::prior(&s), &z_only, &s).is_err());
    // NaN is refused by name.
    let nan = SessionEvidence {
        rings: [Pose::identity(); 3].map(|_| base.ring_rest[0]),
        identified: vec![RingStiffness {
            ring: 0,
            axis: 0,
            stiffness: f64::NAN,
            excitation: 0.1,
        }],
    };
    let e = update(&base, &TorsoBelief::prior(&s), &nan, &s).unwrap_err();
    assert!(e.contains("no measurement"), "{e}");
}

/// The persistent error (`AdaptSettings::sd_persistent`) against a second formulation: twelve
/// sessions that identified the same stiffness, each with its own error sd and the error they
/// share, tell what one session tells whose error has the variance sd^2 / 12 + persistent^2
/// (the mean of twelve measurements with one shared error), to 1e-8 in the belief's mean and
/// covariance. The mechanism bounds what repetition tells: without it (persistent 0) the twelve
/// claim a spine's sd of 0.59 of what they claim with it (for one linear measurement,
/// (sd^2 / 12)^0.5 against (sd^2 / 12 + persistent^2)^0.5: 0.58); asserted below 0.7.
#[test]
fn sessions_that_share_an_error_tell_what_their_mean_tells() {
    let base = shipped();
    let truth = scaled(&base, &[0.0, 1.3f64.ln(), 0.8f64.ln(), 0.2]);
    let s = AdaptSettings::default();
    let ev = session_on(
        &truth,
        &mut SplitMix64::new(3),
        0.03,
        s.reference_excitation,
    );
    let prior = TorsoBelief::prior(&s);
    let twelve = vec![ev.clone(); 12];
    let many = course_posterior(&base, &prior, &twelve, &s).unwrap().belief;
    let one_sd = (s.sd_at_reference.powi(2) / 12.0 + s.sd_persistent.powi(2)).sqrt();
    let single = AdaptSettings {
        sd_at_reference: one_sd,
        sd_persistent: 0.0,
        ..s
    };
    let one = course_posterior(&base, &prior, &[ev], &single)
        .unwrap()
        .belief;
    for i in 0..SCALES {
        assert!(
            (many.mean[i] - one.mean[i]).abs() < 1e-8,
            "{many:?} against {one:?}"
        );
        for j in 0..SCALES {
            assert!(
                (many.covariance[i][j] - one.covariance[i][j]).abs() < 1e-8,
                "{many:?} against {one:?}"
            );
        }
    }
    let independent = AdaptSettings {
        sd_persistent: 0.0,
        ..s
    };
    let claimed = course_posterior(&base, &prior, &twelve, &independent)
        .unwrap()
        .belief;
    assert!(
        claimed.sd(3) < 0.7 * many.sd(3),
        "{claimed:?} against {many:?}"
    );
}
