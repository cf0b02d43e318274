//! CSV tables written by the commands: one header row, then numbers with 13 significant digits.

use super::FileError;
use crate::sim::inverse_dynamics_run::InverseDynamicsSample;
use std::path::Path;

/// Columns of the inverse-dynamics table, in order (docs/cli.md).
pub const INVERSE_DYNAMICS_COLUMNS: [&str; 31] = [
    "t", "px", "py", "pz", "alpha", "beta", "gamma", "vx", "vy", "vz", "wx", "wy", "wz", "l1",
    "l2", "l3", "l4", "l5", "l6", "tau1", "tau2", "tau3", "tau4", "tau5", "tau6", "fex", "fey",
    "fez", "fmx", "fmy", "fmz",
];

fn number(x: f64) -> String {
    format!("{x:.12e}")
}

fn write_error(path: &Path, e: impl std::fmt::Display) -> FileError {
    FileError {
        file: path.to_path_buf(),
        line: None,
        key: None,
        message: format!("cannot write: {e}"),
    }
}

/// Write the inverse-dynamics table to `path`.
pub fn write_inverse_dynamics(
    path: &Path,
    samples: &[InverseDynamicsSample],
) -> Result<(), FileError> {
    let mut w = csv::Writer::from_path(path).map_err(|e| write_error(path, e))?;
    w.write_record(INVERSE_DYNAMICS_COLUMNS)
        .map_err(|e| write_error(path, e))?;
    let mut row: Vec<String> = Vec::with_capacity(INVERSE_DYNAMICS_COLUMNS.len());
    for s in samples {
        row.clear();
        row.push(number(s.t));
        row.extend(s.chi.iter().map(|&x| number(x)));
        row.extend(s.twist.to_vector().iter().map(|&x| number(x)));
        row.extend(s.lengths.iter().map(|&x| number(x)));
        row.extend(s.tau.iter().map(|&x| number(x)));
        row.extend(s.wrench.iter().map(|&x| number(x)));
        w.write_record(&row).map_err(|e| write_error(path, e))?;
    }
    w.flush().map_err(|e| write_error(path, e))
}
