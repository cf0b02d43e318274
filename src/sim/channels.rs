//! The channels of a run: one table (name, unit, how to read it) of every signal a closed-loop
//! sample carries, which the CSV writer (`tables`), the recorder (`record`) and the studio's plots
//! all take, so that a column cannot exist in one and not another. A machine run has the same
//! channels per SGP (prefix `sgpk_` in the CSV, `/plots/sgpk/` in a recording) plus its ring's six
//! pads ([`PAD_CHANNELS`]).
//!
//! Each channel has its CSV column (SI units: m, rad, N, N m, s), its path in a recording under
//! `/plots/sgpK/` and its plot label and unit (the recording and the studio plot lengths in mm and
//! angles in deg, so `plot_scale` converts). [`derived`] adds what is computed from channels for
//! the plots (e - em); it has no CSV column, as it is two columns' difference.

use super::closed_loop::Sample;
use crate::control::AXES;
use std::sync::OnceLock;

/// One signal of a sample.
#[derive(Clone, Debug)]
pub struct Channel {
    /// The group it belongs to (`chi`, `e`, `tau`, `kal_kd`, ...): the CSV column's stem and the
    /// recording's folder.
    pub group: &'static str,
    /// Which of the group's values (0-based; 0 for a single value).
    pub index: usize,
    /// CSV column (after `t`): `chi_d_x`, `vx`, `tau1`, `contact`.
    pub column: String,
    /// Path under `/plots/sgpK/` in a recording: `chi_d/x`, `twist/vx`, `tau/1`, `contact`.
    pub path: String,
    /// What it is, in a few words (docs/cli.md lists the groups).
    pub what: &'static str,
    /// Unit of the CSV value (SI).
    pub unit: &'static str,
    /// Unit in plots and recordings, and the factor from `unit`.
    pub plot_unit: &'static str,
    pub plot_scale: f64,
    read: fn(&Sample) -> [f64; 6],
}

impl Channel {
    /// The value in SI units (the CSV's).
    #[inline]
    pub fn value(&self, s: &Sample) -> f64 {
        (self.read)(s)[self.index]
    }

    /// The value in plot units (the recording's and the studio's).
    #[inline]
    pub fn plot_value(&self, s: &Sample) -> f64 {
        self.value(s) * self.plot_scale
    }

    /// The plot's name of the series: `e x (mm)`.
    pub fn label(&self) -> String {
        let axis = self.path.rsplit('/').next().unwrap_or(&self.path);
        if self.path.contains('/') {
            format!("{} {axis} ({})", self.group, self.plot_unit)
        } else {
            format!("{} ({})", self.group, self.plot_unit)
        }
    }
}

/// How a group's six values are named and what units they carry.
#[derive(Clone, Copy)]
enum Kind {
    /// x, y, z then alpha, beta, gamma: m and rad (plots mm and deg).
    Pose,
    /// vx..wz: m/s and rad/s (plots mm/s and deg/s); columns without the group's stem.
    Twist,
    /// fe_x..fe_gamma: N then N m.
    Wrench,
    /// tau1..tau6: N.
    Limbs,
    /// A per-axis quantity with one unit for translation and one for rotation.
    PerAxis(&'static str, &'static str),
    /// One value: 0 or 1.
    Flag,
    /// One value in this unit.
    Scalar(&'static str),
}

struct Group {
    name: &'static str,
    what: &'static str,
    kind: Kind,
    read: fn(&Sample) -> [f64; 6],
}

const fn g(
    name: &'static str,
    what: &'static str,
    kind: Kind,
    read: fn(&Sample) -> [f64; 6],
) -> Group {
    Group {
        name,
        what,
        kind,
        read,
    }
}

fn v6(v: &crate::model::pose::Vec6) -> [f64; 6] {
    std::array::from_fn(|i| v[i])
}

const DEG: f64 = 180.0 / std::f64::consts::PI;

fn channel(g: &Group, index: usize) -> Channel {
    let axis = AXES[index];
    let (column, path, unit, plot_unit, plot_scale) = match g.kind {
        Kind::Pose => {
            let (u, pu, s) = if index < 3 {
                ("m", "mm", 1e3)
            } else {
                ("rad", "deg", DEG)
            };
            (
                format!("{}_{axis}", g.name),
                format!("{}/{axis}", g.name),
                u,
                pu,
                s,
            )
        }
        Kind::Twist => {
            let names = ["vx", "vy", "vz", "wx", "wy", "wz"];
            let (u, pu, s) = if index < 3 {
                ("m/s", "mm/s", 1e3)
            } else {
                ("rad/s", "deg/s", DEG)
            };
            (
                names[index].to_string(),
                format!("{}/{}", g.name, names[index]),
                u,
                pu,
                s,
            )
        }
        Kind::Wrench => {
            let u = if index < 3 { "N" } else { "N m" };
            (
                format!("{}_{axis}", g.name),
                format!("{}/{axis}", g.name),
                u,
                u,
                1.0,
            )
        }
        Kind::Limbs => (
            format!("{}{}", g.name, index + 1),
            format!("{}/{}", g.name, index + 1),
            "N",
            "N",
            1.0,
        ),
        Kind::PerAxis(lin, rot) => {
            let u = if index < 3 { lin } else { rot };
            (
                format!("{}_{axis}", g.name),
                format!("{}/{axis}", g.name),
                u,
                u,
                1.0,
            )
        }
        Kind::Flag => (g.name.to_string(), g.name.to_string(), "1", "1", 1.0),
        Kind::Scalar(u) => (g.name.to_string(), g.name.to_string(), u, u, 1.0),
    };
    Channel {
        group: g.name,
        index,
        column,
        path,
        what: g.what,
        unit,
        plot_unit,
        plot_scale,
        read: g.read,
    }
}

fn width(kind: Kind) -> usize {
    if matches!(kind, Kind::Flag | Kind::Scalar(_)) {
        1
    } else {
        6
    }
}

/// The groups after the pose, in the CSV's order.
const GROUPS: [Group; 15] = [
    g(
        "twist",
        "the platform's true twist in {A}",
        Kind::Twist,
        |s| v6(&s.twist.to_vector()),
    ),
    g("e", "true tracking error chi_d - chi", Kind::Pose, |s| {
        v6(&s.e)
    }),
    g(
        "em",
        "MRAIC's reference-model error (0 for IC)",
        Kind::Pose,
        |s| v6(&s.em),
    ),
    g(
        "fe",
        "true wrench the platform exerts on its environment, at O_B in {A}",
        Kind::Wrench,
        |s| v6(&s.fe),
    ),
    g(
        "tau",
        "applied actuator forces, after the limits (+ extending)",
        Kind::Limbs,
        |s| s.tau,
    ),
    g(
        "ahat",
        "MRAIC's adapted A^ (diagonal), against Am (eqs 41-43; 0 for IC)",
        Kind::PerAxis("1/s", "1/s"),
        |s| v6(&s.a_hat),
    ),
    g(
        "bhat",
        "MRAIC's adapted B^ (diagonal), against Bm (0 for IC)",
        Kind::PerAxis("1/s^2", "1/s^2"),
        |s| v6(&s.b_hat),
    ),
    g(
        "chat",
        "MRAIC's adapted c^ (0 for IC)",
        Kind::PerAxis("m/s^2", "rad/s^2"),
        |s| v6(&s.c_hat),
    ),
    g(
        "kal_md",
        "Kalman estimate of the realised inertia (eqs 25-30)",
        Kind::PerAxis("kg", "kg m^2"),
        |s| v6(&s.kal_md),
    ),
    g(
        "kal_cd",
        "Kalman estimate of the realised damping",
        Kind::PerAxis("N s/m", "N m s/rad"),
        |s| v6(&s.kal_cd),
    ),
    g(
        "kal_kd",
        "Kalman estimate of the realised stiffness",
        Kind::PerAxis("N/m", "N m/rad"),
        |s| v6(&s.kal_kd),
    ),
    g(
        "contact",
        "1 in contact with the environment, else 0",
        Kind::Flag,
        |s| [if s.contact { 1.0 } else { 0.0 }, 0.0, 0.0, 0.0, 0.0, 0.0],
    ),
    g(
        "fm",
        "measured wrench F_m (what the controller and the estimate take)",
        Kind::Wrench,
        |s| v6(&s.fm),
    ),
    g(
        "kd",
        "the desired stiffness Kd in effect (IC's; the variable-impedance controller's as it varies; 0 for MRAIC and on the rig)",
        Kind::PerAxis("N/m", "N m/rad"),
        |s| v6(&s.kd),
    ),
    g(
        "tank",
        "the variable-impedance controller's energy tank (0 for the others)",
        Kind::Scalar("J"),
        |s| [s.tank_j, 0.0, 0.0, 0.0, 0.0, 0.0],
    ),
];

const DESIRED: Group = g("chi_d", "desired pose of {B} in {A}", Kind::Pose, |s| {
    s.chi_d
});

const ACTUAL: Group = g(
    "chi",
    "the plant's true pose of {B} in {A}",
    Kind::Pose,
    |s| s.chi,
);

const E_MINUS_EM: Group = g(
    "e_minus_em",
    "e - em: how far the loop is from MRAIC's reference model",
    Kind::Pose,
    |s| v6(&(s.e - s.em)),
);

/// Every channel of a closed-loop sample, in the CSV's order (after `t`): for each axis
/// `chi_d_a, chi_a`, then the twist, e, em, fe, tau, A^, B^, c^, the Kalman estimate, contact, and
/// the measured wrench.
pub fn channels() -> &'static [Channel] {
    static TABLE: OnceLock<Vec<Channel>> = OnceLock::new();
    TABLE.get_or_init(|| {
        let mut out = Vec::with_capacity(92);
        for i in 0..6 {
            out.push(channel(&DESIRED, i));
            out.push(channel(&ACTUAL, i));
        }
        for g in &GROUPS {
            out.extend((0..width(g.kind)).map(|i| channel(g, i)));
        }
        out
    })
}

/// What the plots and recordings show besides the channels, computed from them.
pub fn derived() -> &'static [Channel] {
    static TABLE: OnceLock<Vec<Channel>> = OnceLock::new();
    TABLE.get_or_init(|| (0..6).map(|i| channel(&E_MINUS_EM, i)).collect())
}

/// The channels (or derived series) of one group, in order.
pub fn group(name: &str) -> impl Iterator<Item = &'static Channel> + '_ {
    channels()
        .iter()
        .chain(derived())
        .filter(move |c| c.group == name)
}

/// The groups, in the CSV's order, then the derived ones.
pub fn group_names() -> Vec<&'static str> {
    let mut out: Vec<&'static str> = Vec::new();
    for c in channels().iter().chain(derived()) {
        if !out.contains(&c.group) {
            out.push(c.group);
        }
    }
    out
}

/// A machine run's channels of ring k's pads (beside SGP k's): the force of each pad along its
/// push direction (N, + pushing into the torso). CSV `pad1..pad6` (with the `sgpk_` prefix),
/// recording `pads/1..pads/6`.
pub const PAD_CHANNELS: [(&str, &str); 6] = [
    ("pad1", "pads/1"),
    ("pad2", "pads/2"),
    ("pad3", "pads/3"),
    ("pad4", "pads/4"),
    ("pad5", "pads/5"),
    ("pad6", "pads/6"),
];

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_channel_reads_its_own_field() {
        // A sample whose every value is distinct: each channel must read exactly one of them,
        // and no two channels the same one.
        let mut s = Sample {
            t: 0.0,
            chi_d: [0.0; 6],
            chi: [0.0; 6],
            twist: Default::default(),
            e: Default::default(),
            em: Default::default(),
            fe: Default::default(),
            tau: [0.0; 6],
            a_hat: Default::default(),
            b_hat: Default::default(),
            c_hat: Default::default(),
            kal_md: Default::default(),
            kal_cd: Default::default(),
            kal_kd: Default::default(),
            contact: true,
            fm: Default::default(),
            kd: Default::default(),
            tank_j: 0.0,
        };
        let mut k = 2.0;
        let mut next = || {
            k += 1.0;
            k
        };
        for i in 0..6 {
            s.chi_d[i] = next();
            s.chi[i] = next();
        }
        let lin = crate::model::pose::Vec3::new(next(), next(), next());
        let ang = crate::model::pose::Vec3::new(next(), next(), next());
        s.twist = crate::model::pose::Twist::new(lin, ang);
        for v in [&mut s.e, &mut s.em, &mut s.fe] {
            for i in 0..6 {
                v[i] = next();
            }
        }
        for i in 0..6 {
            s.tau[i] = next();
        }
        for v in [
            &mut s.a_hat,
            &mut s.b_hat,
            &mut s.c_hat,
            &mut s.kal_md,
            &mut s.kal_cd,
            &mut s.kal_kd,
        ] {
            for i in 0..6 {
                v[i] = next();
            }
        }
        let contact = channels()
            .iter()
            .position(|c| c.group == "contact")
            .unwrap();
        for i in 0..6 {
            s.fm[i] = next();
        }
        for i in 0..6 {
            s.kd[i] = next();
        }
        s.tank_j = next();
        // In the CSV's order the values count up from 3, contact (1) in its place.
        let mut expected = 3.0;
        for (j, c) in channels().iter().enumerate() {
            if j == contact {
                assert_eq!(c.value(&s), 1.0);
                continue;
            }
            assert_eq!(c.value(&s), expected, "{}", c.column);
            expected += 1.0;
        }
        assert_eq!(channels().len(), 92);
        let mut columns: Vec<&str> = channels().iter().map(|c| c.column.as_str()).collect();
        columns.sort();
        columns.dedup();
        assert_eq!(columns.len(), 92, "column names are unique");
        // e - em is e's value less em's.
        for (i, d) in derived().iter().enumerate() {
            assert_eq!(d.value(&s), s.e[i] - s.em[i]);
        }
    }
}
