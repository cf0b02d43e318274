//! Sensor calibration of the rig (assets/rig/calibration.toml): ADC counts of the potentiometers
//! to strokes (linear, per channel) and of the FSR 402 force sensors to newtons (a monotonic
//! table). Both directions, so the emulator can quantise what the host will read.

use super::protocol::CHANNELS;
use serde::Deserialize;
use std::path::Path;

#[derive(Clone, Debug, PartialEq)]
pub struct Calibration {
    pub bits: u32,
    pub zero_counts: [f64; CHANNELS],
    pub mm_per_count: [f64; CHANNELS],
    /// FSR table: counts (strictly increasing) and force (N, non-decreasing).
    pub fsr_counts: Vec<f64>,
    pub fsr_force: Vec<f64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct File {
    potentiometers: Pots,
    fsr: Fsr,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Pots {
    bits: u32,
    zero_counts: Vec<f64>,
    mm_per_count: Vec<f64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Fsr {
    counts: Vec<f64>,
    force_n: Vec<f64>,
}

pub const SHIPPED: &str = include_str!("../../assets/rig/calibration.toml");

fn per_channel(v: &[f64], key: &str) -> Result<[f64; CHANNELS], String> {
    match v.len() {
        1 => Ok([v[0]; CHANNELS]),
        CHANNELS => Ok(std::array::from_fn(|i| v[i])),
        n => Err(format!(
            "{key} has {n} values: give 1 (all channels) or {CHANNELS}"
        )),
    }
}

impl Calibration {
    pub fn shipped() -> Self {
        Self::parse(SHIPPED, Path::new("assets/rig/calibration.toml"))
            .expect("the shipped calibration is valid")
    }

    pub fn load(path: &Path) -> Result<Self, String> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| format!("{}: cannot read: {e}", path.display()))?;
        Self::parse(&text, path)
    }

    pub fn parse(text: &str, source: &Path) -> Result<Self, String> {
        let at = |e: String| format!("{}: {e}", source.display());
        let f: File = toml::from_str(text).map_err(|e| at(e.to_string()))?;
        if !(8..=24).contains(&f.potentiometers.bits) {
            return Err(at(format!(
                "[potentiometers] bits = {} is not 8..24",
                f.potentiometers.bits
            )));
        }
        let zero = per_channel(
            &f.potentiometers.zero_counts,
            "[potentiometers] zero_counts",
        )
        .map_err(at)?;
        let scale = per_channel(
            &f.potentiometers.mm_per_count,
            "[potentiometers] mm_per_count",
        )
        .map_err(at)?;
        if zero.iter().chain(&scale).any(|v| !v.is_finite()) || scale.iter().any(|s| *s <= 0.0) {
            return Err(at(
                "[potentiometers] values must be finite, mm_per_count > 0".into(),
            ));
        }
        let (c, n) = (&f.fsr.counts, &f.fsr.force_n);
        if c.len() != n.len() || c.len() < 2 {
            return Err(at(format!(
                "[fsr] counts ({}) and force_n ({}) need the same length, at least 2",
                c.len(),
                n.len()
            )));
        }
        if c.iter().chain(n).any(|v| !v.is_finite())
            || c.windows(2).any(|w| w[1] <= w[0])
            || n.windows(2).any(|w| w[1] < w[0])
        {
            return Err(at(
                "[fsr] counts must increase strictly and force_n must not decrease".into(),
            ));
        }
        Ok(Self {
            bits: f.potentiometers.bits,
            zero_counts: zero,
            mm_per_count: scale,
            fsr_counts: c.clone(),
            fsr_force: n.clone(),
        })
    }

    pub fn max_count(&self) -> u16 {
        ((1u32 << self.bits) - 1).min(u16::MAX as u32) as u16
    }

    pub fn stroke_mm(&self, ch: usize, counts: u16) -> f64 {
        (counts as f64 - self.zero_counts[ch]) * self.mm_per_count[ch]
    }

    /// The ADC reading of a stroke (rounded, clamped to the converter's range).
    pub fn stroke_counts(&self, ch: usize, mm: f64) -> u16 {
        let c = (mm / self.mm_per_count[ch] + self.zero_counts[ch]).round();
        c.clamp(0.0, self.max_count() as f64) as u16
    }

    /// Force (N) of an FSR reading; `None` above the table (saturated).
    pub fn fsr_n(&self, counts: u16) -> Option<f64> {
        interp(&self.fsr_counts, &self.fsr_force, counts as f64)
    }

    /// The FSR reading of a force (rounded), for the emulator.
    pub fn fsr_counts_of(&self, force: f64) -> u16 {
        let c = interp(&self.fsr_force, &self.fsr_counts, force.max(0.0))
            .unwrap_or(*self.fsr_counts.last().expect("two points"));
        c.round().clamp(0.0, self.max_count() as f64) as u16
    }
}

/// Piecewise-linear y(x) on increasing xs; 0 below, None above the table.
fn interp(xs: &[f64], ys: &[f64], x: f64) -> Option<f64> {
    if x <= xs[0] {
        return Some(ys[0]);
    }
    let k = xs.partition_point(|v| *v < x);
    if k >= xs.len() {
        return if x == xs[xs.len() - 1] {
            Some(ys[ys.len() - 1])
        } else {
            None
        };
    }
    let (x0, x1, y0, y1) = (xs[k - 1], xs[k], ys[k - 1], ys[k]);
    Some(y0 + (y1 - y0) * (x - x0) / (x1 - x0))
}
