//! One run of a sweep: the point's values set on the base's request, the run, and the row of
//! metrics it is judged by (docs/sweeps.md has every column). A run that cannot start (a gain
//! the controller refuses at this point) or stops (a limit, a diverging loop) is a row with its
//! reason, never an error of the sweep.

use super::table::{Cell, Column, Kind};
use super::{Base, Parameter, Sweep, Value, Values};
use crate::model::sgp::Sgp;
use crate::sim::closed_loop::{RunError, Sample, simulate};
use crate::sim::machine_runs::MachineDesign;
use crate::sim::machine_runs::{MachineRunRequest, prepare_machine, prepare_machine_on};
use crate::sim::plant::PlantError;
use crate::sim::request::{RunRequest, prepare};
use crate::sim::settings::RunSettings;

/// The axes' names in column names, x y z alpha beta gamma.
pub const AXES: [&str; 6] = ["x", "y", "z", "alpha", "beta", "gamma"];

/// A point's settings, whichever base it runs on: what run `i` of the sweep is, exactly.
#[derive(Clone, Debug, PartialEq)]
pub struct PointSettings {
    /// The base's settings with the point's values set (its inertial perturbation always
    /// given).
    pub settings: RunSettings,
    pub controller_name: String,
    /// The base's gains, then the varied ones, in order (a later one wins).
    pub gains: Vec<(String, f64)>,
}

/// The settings of run `i`.
pub fn point_settings(sweep: &Sweep, i: u64) -> PointSettings {
    let values: Vec<(usize, Value)> = sweep.point(i).into_iter().enumerate().collect();
    settings_of(sweep, &values)
}

fn settings_of(sweep: &Sweep, values: &[(usize, Value)]) -> PointSettings {
    let s = &sweep.settings;
    let name_of = |set: &RunSettings| {
        let coupled = set.design == MachineDesign::PerSgpCoupled;
        crate::control::registry::per_sgp_table()
            .iter()
            .find(|(_, c)| *c == (set.controller, coupled))
            .map(|(n, _)| n.to_string())
            .unwrap_or_default()
    };
    let mut settings = s.run;
    settings.inertial_perturbation = Some(settings.inertial());
    let mut p = PointSettings {
        controller_name: name_of(&settings),
        settings,
        gains: s.gains.clone(),
    };
    let (mut both, mut kin, mut inert) = (None, None, None);
    for &(j, v) in values {
        let d = &sweep.dimensions[j];
        let x = match v {
            Value::Number(x) => x,
            Value::Seed(s) => s as f64,
            Value::Label(_) => 0.0,
        };
        match &d.parameter {
            Parameter::Seed => {
                p.settings.seed = match v {
                    Value::Seed(s) => s,
                    _ => x as u64,
                }
            }
            Parameter::Perturbation => both = Some(x),
            Parameter::KinematicPerturbation => kin = Some(x),
            Parameter::InertialPerturbation => inert = Some(x),
            Parameter::NoiseScale => p.settings.noise_scale = x,
            Parameter::TorsoStiffnessScale => p.settings.environment.stiffness_scale = x,
            Parameter::TorsoDampingScale => p.settings.environment.damping_scale = x,
            Parameter::ContactOffsetMm => p.settings.environment.plane_offset_m = x * 1e-3,
            Parameter::Controller => {
                if let (Value::Label(i), Values::Labels(names)) = (v, &d.values) {
                    let name = &names[i];
                    if let Some((_, c)) = crate::control::registry::per_sgp_table()
                        .iter()
                        .find(|(n, _)| *n == name)
                    {
                        p.settings.controller = c.0;
                        p.settings.design = MachineDesign::per_sgp(c.1);
                        p.controller_name = name.clone();
                    }
                }
            }
            Parameter::Gain(name) => p.gains.push((name.clone(), x)),
        }
    }
    let set = &mut p.settings;
    set.perturbation = kin.or(both).unwrap_or(set.perturbation);
    set.inertial_perturbation = inert.or(both).or(set.inertial_perturbation);
    p
}

fn single_request(sweep: &Sweep, p: &PointSettings) -> Result<RunRequest, String> {
    let Base::Paper {
        run, trajectory, ..
    } = &sweep.base
    else {
        unreachable!("single-SGP request of a machine base")
    };
    if p.settings.design == MachineDesign::PerSgpCoupled {
        return Err("a coupled controller needs the machine".into());
    }
    let mut req = RunRequest::new(*run, p.settings.controller);
    req.trajectory = trajectory.clone();
    req.settings = p.settings;
    req.parameters = p.gains.clone();
    // The variable impedance follows the torso it identifies, on the probing motion.
    if req.settings.controller.entry().identifies {
        req.probe = Some(crate::sim::closed_loop::Probe::default_probe());
    }
    Ok(req)
}

fn machine_request(sweep: &Sweep, p: &PointSettings) -> Result<MachineRunRequest, String> {
    let run = match &sweep.base {
        Base::Machine { run, .. } => *run,
        Base::Session { .. } => crate::sim::machine_runs::MachineRun::M,
        Base::Paper { .. } => unreachable!("machine request of a single-SGP base"),
    };
    let mut req = MachineRunRequest::new(run, p.settings.controller);
    req.settings = p.settings;
    // The rings' variable impedance follows the torso it identifies, on the rings' probe.
    if req.settings.controller.entry().identifies {
        req.probe = Some(crate::sim::machine_loop::machine_default_probe());
    }
    if let Base::Machine { correction, .. } = &sweep.base {
        req.correction = *correction;
    }
    crate::sim::machine_runs::split_machine_parameters(&p.gains, &mut req.parameters)?;
    Ok(req)
}

/// Prepare (and drop) the run of `p`: what a refused value says, without running.
fn try_prepare(sweep: &Sweep, p: &PointSettings) -> Result<(), String> {
    match &sweep.base {
        Base::Paper { .. } => prepare(&single_request(sweep, p)?).map(|_| ()),
        Base::Machine { machine, torso, .. } => {
            prepare_machine(machine, torso.as_deref(), &machine_request(sweep, p)?).map(|_| ())
        }
        Base::Session {
            machine,
            torso,
            trajectory,
            ..
        } => prepare_machine_on(
            machine,
            Some(torso),
            &machine_request(sweep, p)?,
            String::new(),
            (**trajectory).clone(),
        )
        .map(|_| ()),
    }
}

/// The base alone must prepare.
pub fn check_base(sweep: &Sweep) -> Result<(), String> {
    try_prepare(sweep, &settings_of(sweep, &[]))
}

/// Each of a dimension's values (a range's ends) set alone on the base must prepare: a gain
/// name the controller does not have, a value out of its range, an offset without a plane.
pub fn check_dimension(sweep: &Sweep, j: usize) -> Result<(), String> {
    let d = &sweep.dimensions[j];
    let probes: Vec<Value> = match &d.values {
        Values::List(v) => v.iter().map(|x| Value::Number(*x)).collect(),
        Values::Labels(v) => (0..v.len()).map(Value::Label).collect(),
        Values::Range { lo, hi, .. } => vec![Value::Number(*lo), Value::Number(*hi)],
        Values::Seeds { from, .. } => vec![Value::Seed(*from)],
    };
    for v in probes {
        let p = settings_of(sweep, &[(j, v)]);
        try_prepare(sweep, &p).map_err(|e| {
            let shown = match v {
                Value::Number(x) => format!("{x}"),
                Value::Seed(s) => format!("{s}"),
                Value::Label(i) => match &d.values {
                    Values::Labels(n) => n[i].clone(),
                    _ => String::new(),
                },
            };
            format!("{} = {shown}: {e}", d.name)
        })?;
    }
    Ok(())
}

/// The parameter columns: the run's index, its seed and controller, then each varied number.
pub fn parameter_columns(sweep: &Sweep) -> Vec<Column> {
    let mut c = vec![
        Column::new("run", Kind::U64, ""),
        Column::new("seed", Kind::U64, ""),
        Column::new("controller", Kind::Str, ""),
    ];
    for d in &sweep.dimensions {
        if !matches!(d.parameter, Parameter::Seed | Parameter::Controller) {
            let unit = match d.parameter {
                Parameter::ContactOffsetMm => "mm",
                _ => "",
            };
            c.push(Column::new(&d.name, Kind::F64, unit));
        }
    }
    c
}

/// The metric columns of one SGP, each name prefixed (`""` alone, `sgp1_` on the machine).
fn sgp_metric_columns(prefix: &str, out: &mut Vec<Column>) {
    let mut add = |name: String, kind, unit: &str| out.push(Column::new(&name, kind, unit));
    add(format!("{prefix}contact_time_s"), Kind::F64, "s");
    for (group, unit) in [
        ("rms_before", "m|rad"),
        ("rms_after", "m|rad"),
        ("max_e_minus_em", "m|rad"),
    ] {
        for (k, a) in AXES.iter().enumerate() {
            add(
                format!("{prefix}{group}_{a}"),
                Kind::F64,
                axis_unit(unit, k),
            );
        }
    }
    add(format!("{prefix}peak_actuator_force_n"), Kind::F64, "N");
    add(format!("{prefix}peak_contact_force_n"), Kind::F64, "N");
    add(format!("{prefix}actuator_limit_ticks"), Kind::U64, "");
    add(format!("{prefix}actuator_limit_first_s"), Kind::F64, "s");
    add(format!("{prefix}stroke_travel_mm"), Kind::F64, "mm");
    add(format!("{prefix}stroke_margin_mm"), Kind::F64, "mm");
    for (group, unit) in [
        ("final_a_hat", "1/s"),
        ("final_b_hat", "1/s^2"),
        ("final_kalman_md", "kg|kg m^2"),
        ("final_kalman_cd", "N s/m|N m s/rad"),
        ("final_kalman_kd", "N/m|N m/rad"),
    ] {
        for (k, a) in AXES.iter().enumerate() {
            add(
                format!("{prefix}{group}_{a}"),
                Kind::F64,
                axis_unit(unit, k),
            );
        }
    }
}

/// The unit of axis k from "translation|rotation" (one unit for both when there is no `|`).
fn axis_unit(unit: &str, k: usize) -> &str {
    match unit.split_once('|') {
        Some((t, r)) => {
            if k < 3 {
                t
            } else {
                r
            }
        }
        None => unit,
    }
}

/// A column of the table: name, kind, unit.
type ColumnSpec = (&'static str, Kind, &'static str);

/// The machine run's limits, after the SGPs' metrics.
const MACHINE_LIMIT_COLUMNS: &[ColumnSpec] = &[
    ("peak_actuator_force_n", Kind::F64, "N"),
    ("stroke_margin_mm", Kind::F64, "mm"),
    ("peak_pad_force_n", Kind::F64, "N"),
    ("peak_pad", Kind::Str, ""),
    ("pad_limit_ticks", Kind::U64, ""),
    ("pad_limit_first_s", Kind::F64, "s"),
];

/// One SGP's contact limit.
const SGP_LIMIT_COLUMNS: &[ColumnSpec] = &[
    ("contact_limit_ticks", Kind::U64, ""),
    ("contact_limit_first_s", Kind::F64, "s"),
];

/// How every run ended.
const END_COLUMNS: &[ColumnSpec] = &[
    ("ticks", Kind::U64, ""),
    ("stopped", Kind::Bool, ""),
    ("stop_kind", Kind::Str, ""),
    ("stop_time_s", Kind::F64, "s"),
    ("stop_reason", Kind::Str, ""),
];

fn run_columns(machine: bool, out: &mut Vec<Column>) {
    let limits = if machine {
        MACHINE_LIMIT_COLUMNS
    } else {
        SGP_LIMIT_COLUMNS
    };
    for &(name, kind, unit) in limits.iter().chain(END_COLUMNS) {
        out.push(Column::new(name, kind, unit));
    }
}

/// Every column of the sweep's table, parameters first.
pub fn columns(sweep: &Sweep) -> Vec<Column> {
    let mut c = parameter_columns(sweep);
    if sweep.base.is_machine() {
        for k in 1..=3 {
            sgp_metric_columns(&format!("sgp{k}_"), &mut c);
        }
        run_columns(true, &mut c);
    } else {
        sgp_metric_columns("", &mut c);
        run_columns(false, &mut c);
    }
    c
}

/// One SGP's metrics as the row's cells.
struct SgpMetrics(crate::sim::summary::RunMetrics);

impl SgpMetrics {
    fn new() -> Self {
        Self(Default::default())
    }

    fn add(&mut self, s: &Sample, sgp: &Sgp) {
        self.0.add(s, sgp.actuator.max_force);
        self.0.add_limbs(s, sgp);
    }

    fn cells(&self, out: &mut Vec<Cell>) {
        let m = &self.0;
        out.push(Cell::F64(m.contact_time()));
        for after in [false, true] {
            let e = m.error(after);
            for k in 0..6 {
                out.push(Cell::F64((e.samples > 0).then_some(e.rms[k])));
            }
        }
        for x in m.max_e_minus_em() {
            out.push(Cell::F64(Some(x)));
        }
        out.push(Cell::F64(Some(m.peak_tau)));
        out.push(Cell::F64(Some(m.peak_f)));
        out.push(Cell::U64(m.limit_ticks));
        out.push(Cell::F64(m.limit_first));
        out.push(Cell::F64(m.travel().map(|x| x * 1e3)));
        out.push(Cell::F64(m.stroke_margin().map(|x| x * 1e3)));
        let last = m.last.as_ref();
        for v in [
            last.map(|s| s.a_hat),
            last.map(|s| s.b_hat),
            last.map(|s| s.kal_md),
            last.map(|s| s.kal_cd),
            last.map(|s| s.kal_kd),
        ] {
            for k in 0..6 {
                out.push(Cell::F64(v.map(|v| v[k])));
            }
        }
    }
}

/// Why a run stopped, as the `stop_kind` column names it.
pub fn stop_kind(e: &RunError) -> &'static str {
    match e {
        RunError::Plant {
            source: PlantError::StrokeEnd { .. },
            ..
        } => "stroke_end",
        RunError::Plant { .. } => "dynamics",
        RunError::Control { .. } => "control",
        RunError::ContactLimit { .. } => "contact_limit",
        RunError::BadSettings(_) => "settings",
    }
}

fn stop_time(e: &RunError) -> Option<f64> {
    match e {
        RunError::Plant { t, .. }
        | RunError::Control { t, .. }
        | RunError::ContactLimit { t, .. } => Some(*t),
        RunError::BadSettings(_) => None,
    }
}

fn stop_cells(ticks: usize, error: Option<(&RunError, String)>, out: &mut Vec<Cell>) {
    out.push(Cell::U64(ticks as u64));
    out.push(Cell::Bool(error.is_some()));
    match error {
        Some((e, reason)) => {
            out.push(Cell::Str(Some(stop_kind(e).into())));
            out.push(Cell::F64(stop_time(e)));
            out.push(Cell::Str(Some(reason)));
        }
        None => {
            out.push(Cell::Str(None));
            out.push(Cell::F64(None));
            out.push(Cell::Str(None));
        }
    }
}

/// The row of run `i`: its parameters, then its metrics (in the order of [`columns`]).
pub fn run_row(sweep: &Sweep, i: u64) -> Vec<Cell> {
    let point = sweep.point(i);
    let values: Vec<(usize, Value)> = point.iter().copied().enumerate().collect();
    let p = settings_of(sweep, &values);
    let mut row = Vec::with_capacity(160);
    row.push(Cell::U64(i));
    row.push(Cell::U64(p.settings.seed));
    row.push(Cell::Str(Some(p.controller_name.clone())));
    for (d, v) in sweep.dimensions.iter().zip(&point) {
        if !matches!(d.parameter, Parameter::Seed | Parameter::Controller) {
            let x = match v {
                Value::Number(x) => *x,
                Value::Seed(s) => *s as f64,
                Value::Label(l) => *l as f64,
            };
            row.push(Cell::F64(Some(x)));
        }
    }
    let params = row.len();
    let ok = match &sweep.base {
        Base::Paper { .. } => single_row(sweep, &p, &mut row),
        _ => machine_row(sweep, &p, &mut row),
    };
    if let Err(e) = ok {
        // The run could not start: every metric empty, the reason kept.
        row.truncate(params);
        let all = columns(sweep);
        for c in &all[params..] {
            row.push(match c.name.as_str() {
                "stopped" => Cell::Bool(true),
                "stop_kind" => Cell::Str(Some("settings".into())),
                "stop_reason" => Cell::Str(Some(e.clone())),
                _ => Cell::empty(c.kind),
            });
        }
    }
    row
}

fn single_row(sweep: &Sweep, p: &PointSettings, row: &mut Vec<Cell>) -> Result<(), String> {
    let prepared = prepare(&single_request(sweep, p)?)?;
    let (scenario, mut controller) = (prepared.scenario, prepared.controller);
    let r = simulate(&scenario, controller.as_mut());
    let mut m = SgpMetrics::new();
    for s in &r.samples {
        m.add(s, &scenario.sgp);
    }
    m.cells(row);
    row.push(Cell::U64(r.contact_limit_ticks));
    row.push(Cell::F64(r.contact_limit_first_s));
    stop_cells(
        r.samples.len(),
        r.error.as_ref().map(|e| (e, e.to_string())),
        row,
    );
    Ok(())
}

fn machine_row(sweep: &Sweep, p: &PointSettings, row: &mut Vec<Cell>) -> Result<(), String> {
    let req = machine_request(sweep, p)?;
    let (scenario, mut controllers) = match &sweep.base {
        Base::Machine { machine, torso, .. } => prepare_machine(machine, torso.as_deref(), &req)?,
        Base::Session {
            machine,
            torso,
            trajectory,
            plan,
            session,
        } => prepare_machine_on(
            machine,
            Some(torso),
            &req,
            format!("{plan}: session {}", session + 1),
            (**trajectory).clone(),
        )?,
        Base::Paper { .. } => unreachable!("a machine row of a single-SGP base"),
    };
    // Each tick's metrics taken as it is made, no sample kept.
    let mut m = [SgpMetrics::new(), SgpMetrics::new(), SgpMetrics::new()];
    let mut peak = crate::sim::summary::PeakPad::default();
    let mut ticks = 0usize;
    let mut observe = |s: &crate::sim::machine_loop::MachineRunSample| {
        ticks += 1;
        for (k, mk) in m.iter_mut().enumerate() {
            mk.add(&s.sgp[k], &scenario.machine.sgps[k]);
        }
        peak.observe(&s.pads);
    };
    let r = crate::sim::machine_loop::simulate_machine_to(
        &scenario,
        &mut controllers,
        crate::sim::machine_loop::Samples::Observe(&mut observe),
    );
    for x in &m {
        x.cells(row);
    }
    row.push(Cell::F64(Some(
        m.iter().map(|x| x.0.peak_tau).fold(0.0, f64::max),
    )));
    let margin = m
        .iter()
        .filter_map(|x| x.0.stroke_margin())
        .fold(f64::INFINITY, f64::min);
    row.push(Cell::F64(margin.is_finite().then_some(margin * 1e3)));
    row.push(Cell::F64(Some(peak.force_n)));
    row.push(Cell::Str(
        peak.named().map(|(ring, pad)| format!("{ring} pad {pad}")),
    ));
    row.push(Cell::U64(r.contact_limit_ticks));
    row.push(Cell::F64(r.contact_limit_first_s));
    let reason = r.error.as_ref().map(|(k, e)| {
        (
            e,
            match k {
                Some(k) => format!("SGP{}: {e}", k + 1),
                None => e.to_string(),
            },
        )
    });
    stop_cells(ticks, reason, row);
    Ok(())
}
