//! docs/results.md, "The variable impedance on the machine": the band study over many seeds,
//! each controller on the same seeds, under a stiffness step and under breathing. Prints the
//! table (median [5 % .. 95 %] over the seeds).
//!
//! cargo run --release --no-default-features --example machine_vic_results -- [SEEDS]
//!
//! With `floor` first (`-- floor [SEEDS]`), the stroke floor's scan instead: for each seed, VIC
//! under the step with the floor and with it taken away (a calibration that gives every limb a
//! metre of stroke), and the seeds where only the run without the floor stops (the stroke floor's
//! test, tests/machine_vic.rs, takes one of them).

use rayon::prelude::*;
use scolio_studio::io::machine_toml::{SHIPPED_MACHINE, load_machine_and_torso};
use scolio_studio::model::pose::Vec3;
use scolio_studio::model::torso::{Breathing, StiffnessStep, TorsoVariation};
use scolio_studio::sim::machine_band::{BandController, BandStudy, band_run, band_run_with};

fn quantile(v: &mut [f64], q: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q).round() as usize]
}

fn main() -> Result<(), String> {
    let mut args: Vec<String> = std::env::args().skip(1).collect();
    let floor = args.first().is_some_and(|a| a == "floor");
    if floor {
        args.remove(0);
    }
    let seeds: u64 = match args.first() {
        Some(s) => s.parse().map_err(|e| format!("SEEDS {s:?}: {e}"))?,
        None => 100,
    };
    let (ex, torso) =
        load_machine_and_torso(std::path::Path::new(SHIPPED_MACHINE)).map_err(|e| e.to_string())?;
    let torso = torso.ok_or("the shipped machine names its coupled torso")?;
    let step = TorsoVariation {
        step: Some(StiffnessStep {
            at_s: 3.0,
            fraction: 0.5,
            rise_s: 0.2,
        }),
        ..Default::default()
    };
    let breathing = TorsoVariation {
        breathing: Some(Breathing {
            amplitude_m: 0.003,
            frequency_hz: 0.25,
            direction: Vec3::new(1.0, 0.0, 0.0),
        }),
        ..Default::default()
    };
    // The study's set-up (docs/results.md): 80 % of run M's correction held 5 s, the band 20 to
    // 40 N judged from 2.5 s, under the torso's `variation`.
    let study_of = |variation| BandStudy {
        fraction: 0.8,
        hold_s: 5.0,
        variation,
        band: (20.0, 40.0),
        from_s: 2.5,
    };
    if floor {
        let study = study_of(step);
        let stops: Vec<_> = (1..=seeds)
            .into_par_iter()
            .map(|seed| {
                let with = band_run(&ex, &torso, &study, BandController::Vic, seed)?;
                let without = band_run_with(&ex, &torso, &study, BandController::Vic, seed, |r| {
                    r.stroke_calibration = Some([[(1.0, 1.0); 6]; 3])
                })?;
                Ok((seed, with.stopped, without.stopped))
            })
            .collect::<Result<_, String>>()?;
        let mut only_without = Vec::new();
        for (seed, with, without) in &stops {
            if with.is_some() || without.is_some() {
                println!("seed {seed}: with the floor {with:?}; without {without:?}");
            }
            if with.is_none() && without.is_some() {
                only_without.push(*seed);
            }
        }
        println!(
            "stopped without the floor only: {} of {seeds}: {only_without:?}",
            only_without.len()
        );
        return Ok(());
    }
    println!(
        "| torso | controller | T7 share in band | T11 / T4 share | peak pad (N) | T7 rms error (mm) | stopped |"
    );
    println!("|---|---|---|---|---|---|---|");
    for (label, variation) in [
        ("+50 % step at 3 s", step),
        ("breathing 3 mm, 0.25 Hz", breathing),
    ] {
        let study = study_of(variation);
        for c in BandController::ALL {
            let runs: Vec<_> = (1..=seeds)
                .into_par_iter()
                .map(|seed| band_run(&ex, &torso, &study, c, seed))
                .collect::<Result<_, _>>()?;
            let q = |f: &dyn Fn(&scolio_studio::sim::machine_band::BandMetrics) -> f64| {
                let mut v: Vec<f64> = runs.iter().map(f).collect();
                format!(
                    "{:.2} [{:.2} .. {:.2}]",
                    quantile(&mut v, 0.5),
                    quantile(&mut v, 0.05),
                    quantile(&mut v, 0.95)
                )
            };
            let mut others: Vec<f64> = runs
                .iter()
                .map(|m| 0.5 * (m.in_band[0] + m.in_band[2]))
                .collect();
            let stopped = runs.iter().filter(|m| m.stopped.is_some()).count();
            for (i, m) in runs.iter().enumerate() {
                if let Some(why) = &m.stopped {
                    eprintln!("{label} {} seed {}: stopped: {why}", c.name(), i + 1);
                }
                if m.peak_pad_n >= 70.0 {
                    eprintln!(
                        "{label} {} seed {}: a pad at {:.1} N, past the 70 N limit",
                        c.name(),
                        i + 1,
                        m.peak_pad_n
                    );
                }
            }
            println!(
                "| {label} | {} | {} | {:.2} | {} | {} | {stopped} of {seeds} |",
                c.name(),
                q(&|m| m.in_band[1]),
                quantile(&mut others, 0.5),
                q(&|m| m.peak_pad_n),
                q(&|m| m.rms_error_mm[1]),
            );
        }
    }
    Ok(())
}
