//! One safety limit watched over a run, value by value as the run makes them: the largest value,
//! where and when it was, the margin left, and the first time the limit was reached. The one
//! accumulator of limits: the plan's check (report.json), the studio's safety panel and its live
//! limits take it.

use serde::Serialize;

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct LimitWatch {
    /// What is limited: "stroke", "actuator force", "pad force", ...
    #[serde(rename = "limit")]
    pub name: &'static str,
    pub unit: &'static str,
    /// The limit.
    pub allowed: f64,
    /// The largest value seen (a non-finite value is taken as the peak: it counts as passed).
    pub peak: f64,
    /// allowed - peak (negative: passed).
    pub margin: f64,
    /// Which limb, actuator, pad or SGP, e.g. "SGP2 limb 3", "T7 pad 4" (empty where the
    /// watcher was not told).
    pub at: String,
    /// When the peak was (s).
    pub t_s: f64,
    /// The first time (s) a value reached the limit (to 1e-9); `None` if none did.
    #[serde(skip)]
    pub reached_at: Option<f64>,
}

impl LimitWatch {
    pub fn new(name: &'static str, unit: &'static str, allowed: f64) -> Self {
        Self {
            name,
            unit,
            allowed,
            peak: 0.0,
            margin: allowed,
            at: String::new(),
            t_s: 0.0,
            reached_at: None,
        }
    }

    /// One value at time `t`, made at `at` (called only for a new peak).
    pub fn observe(&mut self, value: f64, at: impl FnOnce() -> String, t: f64) {
        if value > self.peak || !value.is_finite() {
            self.peak = value;
            self.margin = self.allowed - value;
            self.at = at();
            self.t_s = t;
        }
        // A value that is not a number counts as reaching the limit.
        let below = value < self.allowed - 1e-9;
        if self.reached_at.is_none() && !below {
            self.reached_at = Some(t);
        }
    }

    /// One value at time `t`, without saying where.
    pub fn observe_value(&mut self, value: f64, t: f64) {
        self.observe(value, String::new, t);
    }

    /// Whether the peak passed the limit (a non-finite peak counts as passed).
    pub fn passed(&self) -> bool {
        self.margin.partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater) && self.margin != 0.0
    }

    /// The peak's share of the limit.
    pub fn utilisation(&self) -> f64 {
        self.peak / self.allowed
    }
}

#[cfg(test)]
mod tests {
    use super::LimitWatch;

    /// The peak, its place and time are the largest value's; the first time at the limit is the
    /// first value at it, not the peak's; a NaN sticks as passed.
    #[test]
    fn a_watch_keeps_the_peak_where_and_when_and_the_first_time_at_the_limit() {
        let mut w = LimitWatch::new("force", "N", 90.0);
        for (i, v) in [10.0, 90.0, 50.0, 120.0, 30.0].into_iter().enumerate() {
            w.observe(v, || format!("actuator {i}"), i as f64);
        }
        assert_eq!((w.peak, w.at.as_str(), w.t_s), (120.0, "actuator 3", 3.0));
        assert_eq!(w.margin, -30.0);
        assert_eq!(w.reached_at, Some(1.0));
        assert!(w.passed());
        let mut ok = LimitWatch::new("force", "N", 90.0);
        ok.observe_value(89.0, 0.5);
        assert!(!ok.passed() && ok.reached_at.is_none());
        ok.observe_value(f64::NAN, 0.6);
        ok.observe_value(10.0, 0.7);
        assert!(ok.passed() && ok.peak.is_nan() && ok.t_s == 0.6);
    }
}
