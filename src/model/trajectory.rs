//! Desired motions of one platform in chi = [x y z alpha beta gamma]: cubic (eq 47) and quintic
//! point-to-point segments, holds and sinusoids, chained so that each segment starts where the
//! previous one ends. Sampling gives the pose, the twist and its derivative exactly (angle rates
//! converted through E(alpha, beta, gamma), see `pose::twist_from_chi_rates`).

use super::pose::{Accel, Pose, Twist, twist_from_chi_rates};
use std::f64::consts::TAU;
use std::fmt;

#[derive(Clone, Copy, Debug, PartialEq)]
pub enum SegmentKind {
    /// q(t) = q_s + (q_f - q_s)(3 u^2 - 2 u^3), u = t / T (eq 47).
    Cubic { to: [f64; 6] },
    /// q(t) = q_s + (q_f - q_s)(10 u^3 - 15 u^4 + 6 u^5): zero velocity and acceleration at both ends.
    Quintic { to: [f64; 6] },
    /// q(t) = q_s.
    Hold,
    /// q(t) = q_s + amplitude sin(2 pi f t), t from the segment's start.
    Sine { amplitude: [f64; 6], frequency: f64 },
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Segment {
    pub kind: SegmentKind,
    /// T (s).
    pub duration: f64,
}

/// A chain of segments from a start pose.
#[derive(Clone, Debug, PartialEq)]
pub struct Trajectory {
    start: [f64; 6],
    segments: Vec<Segment>,
    /// Start time and start chi of each segment.
    starts: Vec<(f64, [f64; 6])>,
    duration: f64,
}

/// One sample of a trajectory.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrajectoryPoint {
    pub t: f64,
    /// chi and its time derivatives in chi coordinates (angle rates).
    pub chi: [f64; 6],
    pub chi_d: [f64; 6],
    pub chi_dd: [f64; 6],
    pub pose: Pose,
    pub twist: Twist,
    pub accel: Accel,
}

/// A trajectory that cannot be built; `segment` is 1-based, `None` for the start.
#[derive(Clone, Debug, PartialEq)]
pub struct TrajectoryError {
    pub segment: Option<usize>,
    pub message: String,
}

impl fmt::Display for TrajectoryError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.segment {
            Some(k) => write!(f, "segment {k}: {}", self.message),
            None => write!(f, "start: {}", self.message),
        }
    }
}

impl std::error::Error for TrajectoryError {}

fn finite(v: &[f64; 6]) -> bool {
    v.iter().all(|x| x.is_finite())
}

/// Blend polynomial s(u) and its derivatives with respect to u.
fn blend(kind: &SegmentKind, u: f64) -> (f64, f64, f64) {
    match kind {
        SegmentKind::Cubic { .. } => (
            3.0 * u * u - 2.0 * u.powi(3),
            6.0 * u - 6.0 * u * u,
            6.0 - 12.0 * u,
        ),
        SegmentKind::Quintic { .. } => (
            10.0 * u.powi(3) - 15.0 * u.powi(4) + 6.0 * u.powi(5),
            30.0 * u * u - 60.0 * u.powi(3) + 30.0 * u.powi(4),
            60.0 * u - 180.0 * u * u + 120.0 * u.powi(3),
        ),
        _ => (0.0, 0.0, 0.0),
    }
}

impl Segment {
    /// chi, chi_d, chi_dd at time `t` from the segment's start `q_s`.
    fn eval(&self, q_s: &[f64; 6], t: f64) -> ([f64; 6], [f64; 6], [f64; 6]) {
        let mut q = *q_s;
        let mut qd = [0.0; 6];
        let mut qdd = [0.0; 6];
        match &self.kind {
            SegmentKind::Cubic { to } | SegmentKind::Quintic { to } => {
                let big_t = self.duration;
                let (s, sd, sdd) = blend(&self.kind, (t / big_t).clamp(0.0, 1.0));
                for k in 0..6 {
                    let dq = to[k] - q_s[k];
                    q[k] += dq * s;
                    qd[k] = dq * sd / big_t;
                    qdd[k] = dq * sdd / (big_t * big_t);
                }
            }
            SegmentKind::Hold => {}
            SegmentKind::Sine {
                amplitude,
                frequency,
            } => {
                let w = TAU * frequency;
                let (sn, cs) = (w * t).sin_cos();
                for k in 0..6 {
                    q[k] += amplitude[k] * sn;
                    qd[k] = amplitude[k] * w * cs;
                    qdd[k] = -amplitude[k] * w * w * sn;
                }
            }
        }
        (q, qd, qdd)
    }
}

impl Trajectory {
    /// Validate and chain the segments. Durations must be finite and > 0, every number finite.
    pub fn new(start: [f64; 6], segments: Vec<Segment>) -> Result<Self, TrajectoryError> {
        if !finite(&start) {
            return Err(TrajectoryError {
                segment: None,
                message: "start pose has a non-finite value".into(),
            });
        }
        if segments.is_empty() {
            return Err(TrajectoryError {
                segment: None,
                message: "a trajectory needs at least one segment".into(),
            });
        }
        let mut starts = Vec::with_capacity(segments.len());
        let (mut t, mut q) = (0.0, start);
        for (k, seg) in segments.iter().enumerate() {
            let bad = |message: String| TrajectoryError {
                segment: Some(k + 1),
                message,
            };
            if !(seg.duration.is_finite() && seg.duration > 0.0) {
                return Err(bad(format!(
                    "duration must be finite and > 0 s, got {}",
                    seg.duration
                )));
            }
            match &seg.kind {
                SegmentKind::Cubic { to } | SegmentKind::Quintic { to } if !finite(to) => {
                    return Err(bad("`to` has a non-finite value".into()));
                }
                SegmentKind::Sine {
                    amplitude,
                    frequency,
                } if !finite(amplitude) || !frequency.is_finite() || *frequency < 0.0 => {
                    return Err(bad(
                        "sine needs finite amplitudes and a finite frequency >= 0 Hz".into(),
                    ));
                }
                _ => {}
            }
            starts.push((t, q));
            q = seg.eval(&q, seg.duration).0;
            t += seg.duration;
        }
        Ok(Self {
            start,
            segments,
            starts,
            duration: t,
        })
    }

    pub fn start(&self) -> [f64; 6] {
        self.start
    }

    pub fn segments(&self) -> &[Segment] {
        &self.segments
    }

    /// Total duration (s).
    pub fn duration(&self) -> f64 {
        self.duration
    }

    /// The desired motion at time t; before 0 it is the start, after the end the final pose at rest.
    pub fn sample(&self, t: f64) -> TrajectoryPoint {
        let (chi, chi_d, chi_dd) = if t <= 0.0 {
            (self.start, [0.0; 6], [0.0; 6])
        } else if t >= self.duration {
            let last = self.segments.len() - 1;
            let (t0, q0) = self.starts[last];
            let (q, _, _) = self.segments[last].eval(&q0, self.duration - t0);
            (q, [0.0; 6], [0.0; 6])
        } else {
            // Segment k holds t in [t_k, t_k + T_k).
            let k = self.starts.partition_point(|(t0, _)| *t0 <= t) - 1;
            let (t0, q0) = self.starts[k];
            self.segments[k].eval(&q0, t - t0)
        };
        let (twist, accel) = twist_from_chi_rates(&chi, &chi_d, &chi_dd);
        TrajectoryPoint {
            t,
            chi,
            chi_d,
            chi_dd,
            pose: Pose::from_xyz_angles(&chi),
            twist,
            accel,
        }
    }
}

/// The paper's initial pose q0 of SGP2 (m, rad).
pub const PAPER_Q0: [f64; 6] = [-0.0653, 0.0025, 0.1168, 0.0221, 0.1819, -0.0495];

/// Run A (fig 7): cubic 2 cm in -x over 0..1 s, then back to q0 over 1..2 s.
pub fn run_a() -> Trajectory {
    let mut qf = PAPER_Q0;
    qf[0] -= 0.02;
    Trajectory::new(
        PAPER_Q0,
        vec![
            Segment {
                kind: SegmentKind::Cubic { to: qf },
                duration: 1.0,
            },
            Segment {
                kind: SegmentKind::Cubic { to: PAPER_Q0 },
                duration: 1.0,
            },
        ],
    )
    .expect("run A is a valid trajectory")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn derivatives_match_finite_differences() {
        let traj = Trajectory::new(
            PAPER_Q0,
            vec![
                Segment {
                    kind: SegmentKind::Quintic {
                        to: [-0.07, 0.01, 0.12, 0.05, 0.15, 0.0],
                    },
                    duration: 0.7,
                },
                Segment {
                    kind: SegmentKind::Sine {
                        amplitude: [0.01, 0.01, 0.005, 0.1, 0.05, 0.1],
                        frequency: 1.5,
                    },
                    duration: 1.0,
                },
            ],
        )
        .unwrap();
        let h = 1e-6;
        for &t in &[0.1, 0.35, 0.69, 0.9, 1.3] {
            let (a, b, c) = (traj.sample(t - h), traj.sample(t), traj.sample(t + h));
            for k in 0..6 {
                let v_fd = (c.chi[k] - a.chi[k]) / (2.0 * h);
                let a_fd = (c.chi_d[k] - a.chi_d[k]) / (2.0 * h);
                assert!((v_fd - b.chi_d[k]).abs() < 1e-7, "t {t} k {k}");
                assert!((a_fd - b.chi_dd[k]).abs() < 1e-5, "t {t} k {k}");
            }
        }
        // Segments chain: the sine starts where the quintic ends.
        let end_quintic = traj.sample(0.7 - 1e-12);
        let start_sine = traj.sample(0.7);
        for k in 0..6 {
            assert!((end_quintic.chi[k] - start_sine.chi[k]).abs() < 1e-9);
        }
    }

    #[test]
    fn run_a_goes_out_and_back() {
        let a = run_a();
        assert_eq!(a.duration(), 2.0);
        assert!((a.sample(1.0).chi[0] - (PAPER_Q0[0] - 0.02)).abs() < 1e-15);
        assert!((a.sample(0.5).chi[0] - (PAPER_Q0[0] - 0.01)).abs() < 1e-15);
        assert!((a.sample(2.0).chi[0] - PAPER_Q0[0]).abs() < 1e-15);
        assert!(a.sample(1.0).chi_d[0].abs() < 1e-15);
    }

    #[test]
    fn invalid_segments_are_refused() {
        let bad = Trajectory::new(
            PAPER_Q0,
            vec![Segment {
                kind: SegmentKind::Hold,
                duration: f64::NAN,
            }],
        );
        assert_eq!(bad.unwrap_err().segment, Some(1));
        assert!(Trajectory::new([f64::INFINITY; 6], vec![]).is_err());
    }
}
