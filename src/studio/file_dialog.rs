//! The desktop's own file dialog beside each typed path (rfd; on Linux the XDG desktop portal),
//! opened on a thread so that the window keeps drawing (and a live session keeps its frames)
//! while the user chooses; the path chosen reaches the field that asked on a later frame. With
//! no desktop to ask (no portal, as under Xvfb in CI) the dialog returns nothing and the typed
//! path stays.

use std::path::PathBuf;
use std::sync::mpsc::{Receiver, TryRecvError, channel};

/// The path fields a dialog can fill.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PathField {
    /// The study file to open (the top bar's).
    OpenStudy,
    /// The study file to save to.
    SaveStudy,
    Trajectory,
    TorsoFile,
    Scan,
    Landmarks,
    /// The plan file of the treatment plan.
    Plan,
    /// A sweep's Parquet table.
    SweepTable,
    /// The clinic store's SQLite file (a PostgreSQL store is typed as its URL).
    ClinicStore,
}

impl PathField {
    /// The dialog's filter: its name and the file endings it shows.
    fn filter(self) -> (&'static str, &'static [&'static str]) {
        match self {
            Self::OpenStudy | Self::SaveStudy => ("study", &["toml"]),
            Self::Trajectory => ("trajectory", &["toml"]),
            Self::TorsoFile => ("torso", &["toml"]),
            Self::Scan => ("surface scan", &["ply", "stl", "obj"]),
            Self::Landmarks => ("landmarks", &["json"]),
            Self::Plan => ("plan", &["toml"]),
            Self::SweepTable => ("sweep table", &["parquet"]),
            Self::ClinicStore => ("clinic store (SQLite)", &["sqlite", "db"]),
        }
    }

    fn title(self) -> &'static str {
        match self {
            Self::OpenStudy => "Open a study",
            Self::SaveStudy => "Save the study as",
            Self::Trajectory => "The run's trajectory",
            Self::TorsoFile => "The torso to press on",
            Self::Scan => "The patient's surface scan",
            Self::Landmarks => "The patient's landmarks",
            Self::Plan => "A treatment plan",
            Self::SweepTable => "A sweep's table",
            Self::ClinicStore => "The clinic store (a SQLite file)",
        }
    }
}

/// At most one dialog open at a time, and the field it is for.
#[derive(Default)]
pub struct FileDialogs {
    pending: Option<(PathField, Receiver<Option<PathBuf>>)>,
}

impl FileDialogs {
    /// Whether a dialog is open.
    pub fn open(&self) -> bool {
        self.pending.is_some()
    }

    /// The button beside `field`'s typed path: a click opens its dialog (none while another is
    /// open).
    pub fn button(&mut self, ui: &mut egui::Ui, field: PathField) {
        let label = match field {
            PathField::SaveStudy => "Save as",
            _ => "Browse",
        };
        let r = ui
            .add_enabled(!self.open(), egui::Button::new(label))
            .on_hover_text(format!("{}: the desktop's file dialog", field.title()));
        if r.clicked() {
            self.start(field);
        }
    }

    fn start(&mut self, field: PathField) {
        let (tx, rx) = channel();
        let (name, endings) = field.filter();
        std::thread::spawn(move || {
            let dialog = rfd::FileDialog::new()
                .set_title(field.title())
                .add_filter(name, endings);
            let chosen = match field {
                PathField::SaveStudy => dialog.save_file(),
                _ => dialog.pick_file(),
            };
            // The window may have closed meanwhile: nobody to tell.
            let _ = tx.send(chosen);
        });
        self.pending = Some((field, rx));
    }

    /// The path chosen for `field`, once, on the frame it arrives (nothing while its dialog is
    /// open, when it was cancelled, or when the dialog open is another field's).
    pub fn take_for(&mut self, field: PathField) -> Option<PathBuf> {
        if self.pending.as_ref().is_some_and(|(f, _)| *f == field) {
            self.take().map(|(_, p)| p)
        } else {
            None
        }
    }

    /// The path chosen, once, on the frame it arrives, with the field it is for; nothing while
    /// the dialog is open or when it was cancelled.
    pub fn take(&mut self) -> Option<(PathField, PathBuf)> {
        let (field, rx) = self.pending.as_ref()?;
        let field = *field;
        match rx.try_recv() {
            Err(TryRecvError::Empty) => None,
            Ok(chosen) => {
                self.pending = None;
                chosen.map(|p| (field, p))
            }
            Err(TryRecvError::Disconnected) => {
                self.pending = None;
                None
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The path a dialog gives reaches the field that asked, once; another field's take sees
    /// nothing and leaves it; a cancelled dialog gives nothing and closes.
    #[test]
    fn a_chosen_path_reaches_only_the_field_that_asked_and_only_once() {
        let (tx, rx) = channel();
        let mut d = FileDialogs {
            pending: Some((PathField::Scan, rx)),
        };
        assert_eq!(d.take_for(PathField::Scan), None, "nothing chosen yet");
        tx.send(Some(PathBuf::from("patient.ply"))).unwrap();
        assert_eq!(d.take_for(PathField::Landmarks), None);
        assert!(d.open(), "another field's look leaves it");
        assert_eq!(
            d.take_for(PathField::Scan),
            Some(PathBuf::from("patient.ply"))
        );
        assert!(!d.open());
        assert_eq!(d.take_for(PathField::Scan), None, "once");
        let (tx, rx) = channel();
        d.pending = Some((PathField::Plan, rx));
        tx.send(None).unwrap();
        assert_eq!(d.take_for(PathField::Plan), None);
        assert!(!d.open(), "a cancelled dialog closes");
    }
}
