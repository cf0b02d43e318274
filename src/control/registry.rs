//! The controller registry: every control law a run can name, in one table.
//!
//! A control law is one file in `control/` that implements [`Controller`] and defines its
//! [`ControllerEntry`] (its name, what it is, how it is built), plus one line in [`CONTROLLERS`].
//! The front ends (the CLI, study, sweep and plan files, the studio's controller choice) read
//! their choices from [`choices`], and the single-SGP and machine runs build each SGP's
//! controller through [`ControllerKind::build`]: none of them lists the laws itself.

use super::identify::IdentifySettings;
use super::impedance::ImpedanceGains;
use super::mraic::MraicGains;
use super::{ControlError, Controller};
use crate::model::sgp::Sgp;
use std::fmt;

/// The preset gains of the run a controller is built for (the paper's run's, or the machine's
/// run-B presets), from which each law takes what it uses.
#[derive(Clone, Copy, Debug)]
pub struct Presets {
    /// The desired impedance of the run (IC's gains; VIC starts from them).
    pub impedance: ImpedanceGains,
    pub mraic: MraicGains,
    /// The online identification's settings (the laws that identify the torso).
    pub identify: IdentifySettings,
}

/// How a law is built on one SGP's model from the run's presets.
pub type Build = fn(Sgp, &Presets) -> Result<Box<dyn Controller>, ControlError>;

/// One control law: what the front ends show and how a run builds it on one SGP.
pub struct ControllerEntry {
    /// Its name in files and on the command line (`ic`, `mraic`, `pd`).
    pub name: &'static str,
    /// Its name in the studio and in tables (`IC`).
    pub label: &'static str,
    /// One line: what it is (the CLI's help, the studio's hover text).
    pub about: &'static str,
    /// Build it on `model` (the controller's own, possibly perturbed, SGP model).
    pub build: Build,
    /// The name of its coupled computed-torque form on the machine (`ic-coupled`), if its law
    /// ends in the model's computed torque, which the machine's model can replace.
    pub coupled_form: Option<&'static str>,
    /// The name of its form as the rings' impedance in {H} on the machine (`ic-rings`), if it
    /// has one besides its per-SGP form.
    pub rings_form: Option<&'static str>,
    /// On the machine it is always the rings' controller (VIC: the rings' variable impedance).
    pub machine_rings_only: bool,
    /// It identifies the torso online and needs a probing motion for excitation.
    pub identifies: bool,
}

/// The laws, in the order the front ends list them. A new controller is one line here.
pub const CONTROLLERS: &[ControllerKind] = &[
    ControllerKind::IC,
    ControllerKind::MRAIC,
    ControllerKind::VIC,
    ControllerKind(&super::joint_pd::ENTRY),
];

/// A control law of the registry, compared by name.
#[derive(Clone, Copy)]
pub struct ControllerKind(pub &'static ControllerEntry);

impl ControllerKind {
    /// Impedance control, eq 24.
    pub const IC: Self = Self(&super::impedance::ENTRY);
    /// Model reference adaptive impedance control, eqs 31-46.
    pub const MRAIC: Self = Self(&super::mraic::ENTRY);
    /// Variable impedance from the identified torso, with an energy tank.
    pub const VIC: Self = Self(&super::variable_impedance::ENTRY);

    pub fn name(self) -> &'static str {
        self.0.name
    }

    pub fn entry(self) -> &'static ControllerEntry {
        self.0
    }

    /// The law named `name` (its file and command-line name, or its label).
    pub fn by_name(name: &str) -> Option<Self> {
        CONTROLLERS
            .iter()
            .copied()
            .find(|k| k.0.name == name || k.0.label == name)
    }

    /// Build it on `model` with the run's presets.
    pub fn build(self, model: Sgp, presets: &Presets) -> Result<Box<dyn Controller>, ControlError> {
        (self.0.build)(model, presets)
    }
}

impl PartialEq for ControllerKind {
    fn eq(&self, other: &Self) -> bool {
        self.0.name == other.0.name
    }
}

impl Eq for ControllerKind {}

impl fmt::Debug for ControllerKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "ControllerKind({})", self.0.name)
    }
}

impl fmt::Display for ControllerKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.0.name)
    }
}

/// How a controller law is laid over the machine.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum MachineDesign {
    /// One controller per SGP, each on its own SGP's model (the paper's design, decentralised).
    #[default]
    PerSgp,
    /// One per SGP with the coupled computed torque (`ic-coupled`, `mraic-coupled`): the
    /// controllers' machine model feeds each SGP's base motion and the reaction of the SGP above
    /// forward.
    PerSgpCoupled,
    /// The rings' impedance in {H} (`control::ring_impedance`; `ic-rings`, and `vic`): one
    /// controller of the whole machine.
    Rings,
}

impl MachineDesign {
    /// Whether `kind` laid so is a machine's form only (a coupled computed torque, or the
    /// rings' impedance of a law that has a per-SGP form too), which a single SGP's run cannot
    /// take.
    pub fn machine_only(self, kind: ControllerKind) -> bool {
        self == Self::PerSgpCoupled || (self == Self::Rings && !kind.0.machine_rings_only)
    }

    /// One per SGP, coupled or not.
    pub fn per_sgp(coupled: bool) -> Self {
        if coupled {
            Self::PerSgpCoupled
        } else {
            Self::PerSgp
        }
    }
}

/// A name a user may give: a law and how it is laid over the machine.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Choice {
    /// `mraic`, `mraic-coupled`, `ic-rings`, ...
    pub name: &'static str,
    pub kind: ControllerKind,
    pub design: MachineDesign,
}

impl Choice {
    /// Whether it is a machine's form only, which a single SGP's run cannot take.
    pub fn machine_only(&self) -> bool {
        self.design.machine_only(self.kind)
    }
}

/// Every name a user may give, in the registry's order: each law, its `-coupled` form, its
/// rings' form.
pub fn choices() -> Vec<Choice> {
    let mut out = Vec::new();
    for &kind in CONTROLLERS {
        let e = kind.0;
        let design = if e.machine_rings_only {
            MachineDesign::Rings
        } else {
            MachineDesign::PerSgp
        };
        out.push(Choice {
            name: e.name,
            kind,
            design,
        });
        if let Some(name) = e.coupled_form {
            out.push(Choice {
                name,
                kind,
                design: MachineDesign::PerSgpCoupled,
            });
        }
        if let Some(name) = e.rings_form {
            out.push(Choice {
                name,
                kind,
                design: MachineDesign::Rings,
            });
        }
    }
    out
}

/// The choice named `name`, or an error listing the names there are.
pub fn choice(name: &str) -> Result<Choice, String> {
    let all = choices();
    if let Some(c) = all.iter().find(|c| c.name == name) {
        return Ok(*c);
    }
    // The studio's label of a law (`MRAIC`) names its plain form.
    if let Some(k) = ControllerKind::by_name(name) {
        return Ok(all
            .into_iter()
            .find(|c| c.kind == k)
            .expect("every law has its plain form"));
    }
    Err(format!(
        "controller \"{name}\" is not one of {}",
        all.iter().map(|c| c.name).collect::<Vec<_>>().join(", ")
    ))
}

/// The names a plan or a sweep may give, each with its law and whether its computed torque is
/// the machine's (the `-coupled` forms): every choice but the rings' fixed impedance.
pub fn per_sgp_table() -> Vec<(&'static str, (ControllerKind, bool))> {
    choices()
        .into_iter()
        .filter(|c| c.design != MachineDesign::Rings || c.kind.0.machine_rings_only)
        .map(|c| (c.name, (c.kind, c.design == MachineDesign::PerSgpCoupled)))
        .collect()
}
