//! `scolio clinic`: the clinic's records (docs/clinic.md), a thin layer over `clinic::Store`.

use crate::clinic::{Patient, Radiograph, Store, os_user};
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct ClinicArgs {
    /// The clinic store: a SQLite file, created (mode 0600) where it does not exist, or a
    /// PostgreSQL database, postgres://USER[:PASSWORD]@HOST[:PORT]/DATABASE (it must exist;
    /// its tables are created on first use).
    #[arg(long, default_value = "clinic.sqlite", global = true)]
    pub db: String,
    /// Who the changes are audited under (default: the OS user).
    #[arg(long, global = true)]
    pub user: Option<String>,
    #[command(subcommand)]
    pub command: ClinicCommand,
}

#[derive(clap::Subcommand, Debug)]
pub enum ClinicCommand {
    /// Create the store (or bring an older one up to this build's schema) and print its version.
    Init,
    /// The patients: add, list, show.
    Patient {
        #[command(subcommand)]
        command: PatientCommand,
    },
    /// A follow-up radiograph's measurement.
    Radiograph {
        #[command(subcommand)]
        command: RadiographCommand,
    },
    /// The audit trail: every change with who made it and when (of one record with --key).
    Audit {
        #[arg(long)]
        key: Option<String>,
    },
}

#[derive(clap::Subcommand, Debug)]
pub enum PatientCommand {
    /// File a patient under a pseudonymous code (no name is stored).
    Add {
        code: String,
        #[arg(long)]
        birth_year: i32,
        /// F, M or X.
        #[arg(long)]
        sex: String,
        /// The curve's type (Lenke or King class, "right thoracic", ...).
        #[arg(long)]
        curve: String,
        /// Risser grade, 0 to 5.
        #[arg(long)]
        risser: u8,
    },
    /// Every patient, one line each.
    List,
    /// One patient and their radiographs, as JSON.
    Show { code: String },
    /// Every record of a patient into one folder: patient.json (the patient and their
    /// radiographs, as `show` prints them) and audit.json (every audit row of theirs).
    Export {
        code: String,
        #[arg(long)]
        out_dir: PathBuf,
    },
    /// Remove a patient and every record of theirs; the removal is audited.
    Delete { code: String },
}

#[derive(clap::Subcommand, Debug)]
pub enum RadiographCommand {
    /// Record a radiograph's Cobb angle for a patient.
    Add {
        code: String,
        /// The day it was taken, YYYY-MM-DD.
        #[arg(long)]
        date: String,
        /// The major curve's Cobb angle (deg).
        #[arg(long)]
        cobb: f64,
        /// Who measured it (default: the user).
        #[arg(long)]
        measurer: Option<String>,
    },
}

/// The store `--db` names: a PostgreSQL URL, or a SQLite file's path.
fn open(args: &ClinicArgs, user: &str) -> Result<Store, String> {
    let location = crate::clinic::Location::parse(&args.db).map_err(|e| format!("--db {e}"))?;
    Store::open(location, user).map_err(|e| e.to_string())
}

/// A patient and their radiographs, as `patient show` prints them.
fn patient_json(store: &mut Store, code: &str) -> Result<String, String> {
    let json = serde_json::json!({
        "patient": store.patient(code).map_err(|e| e.to_string())?,
        "radiographs": store.radiographs(code).map_err(|e| e.to_string())?,
    });
    serde_json::to_string_pretty(&json).map_err(|e| e.to_string())
}

pub fn clinic_command(args: &ClinicArgs) -> Result<(), String> {
    let user = args.user.clone().unwrap_or_else(os_user);
    let mut store = open(args, &user)?;
    let e = |e: crate::clinic::ClinicError| e.to_string();
    match &args.command {
        ClinicCommand::Init => {
            let v = store.version().map_err(e)?;
            println!(
                "{}: schema version {v} (this build's: {})",
                store.location(),
                crate::clinic::SCHEMA_VERSION
            );
        }
        ClinicCommand::Patient { command } => match command {
            PatientCommand::Add {
                code,
                birth_year,
                sex,
                curve,
                risser,
            } => {
                store
                    .add_patient(&Patient {
                        code: code.clone(),
                        birth_year: *birth_year,
                        sex: sex.clone(),
                        curve_type: curve.clone(),
                        risser: *risser,
                    })
                    .map_err(e)?;
                eprintln!("patient {code} filed by {user}");
            }
            PatientCommand::List => {
                for p in store.patients().map_err(e)? {
                    println!(
                        "{}\tborn {}\t{}\t{}\tRisser {}",
                        p.code, p.birth_year, p.sex, p.curve_type, p.risser
                    );
                }
            }
            PatientCommand::Show { code } => {
                println!("{}", patient_json(&mut store, code)?);
            }
            PatientCommand::Export { code, out_dir } => {
                let patient = patient_json(&mut store, code)?;
                let trail = store.audit_trail(Some(code)).map_err(e)?;
                let audit = serde_json::to_string_pretty(&trail).map_err(|e| e.to_string())?;
                std::fs::create_dir_all(out_dir)
                    .map_err(|e| format!("{}: {e}", out_dir.display()))?;
                for (name, text) in [("patient.json", patient), ("audit.json", audit)] {
                    let path = out_dir.join(name);
                    std::fs::write(&path, text + "\n")
                        .map_err(|e| format!("{}: {e}", path.display()))?;
                }
                eprintln!("patient {code} exported to {}", out_dir.display());
            }
            PatientCommand::Delete { code } => {
                let radiographs = store.delete_patient(code).map_err(e)?;
                eprintln!("patient {code} and {radiographs} radiographs deleted by {user}");
            }
        },
        ClinicCommand::Radiograph { command } => match command {
            RadiographCommand::Add {
                code,
                date,
                cobb,
                measurer,
            } => {
                let r = Radiograph {
                    date: date.clone(),
                    cobb_deg: *cobb,
                    measurer: measurer.clone().unwrap_or_else(|| user.clone()),
                };
                store.add_radiograph(code, &r).map_err(e)?;
                eprintln!("radiograph of {code} on {date} filed by {user}");
            }
        },
        ClinicCommand::Audit { key } => {
            for a in store.audit_trail(key.as_deref()).map_err(e)? {
                println!(
                    "{}\t{}\t{}\t{}\t{}\t{}",
                    a.at, a.user, a.action, a.entity, a.key, a.detail
                );
            }
        }
    }
    Ok(())
}
