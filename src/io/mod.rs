//! The engine's input formats: the SGP, torso, machine and trajectory TOML files, meshes and
//! landmarks (the run tables are `crate::tables`). Every error names the file, the line and the
//! key.

pub mod hash;
pub mod landmarks;
pub mod machine_toml;
pub mod mesh_io;
pub mod sgp_toml;
pub mod torso_toml;
pub mod trajectory_toml;

use std::fmt;
use std::path::{Path, PathBuf};

/// A file that could not be read or does not describe a valid model.
#[derive(Clone, Debug, PartialEq)]
pub struct FileError {
    pub file: PathBuf,
    /// 1-based line, where known.
    pub line: Option<usize>,
    /// Dotted key path, where known (e.g. `limb.piston_mass`).
    pub key: Option<String>,
    pub message: String,
}

impl fmt::Display for FileError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.file.display())?;
        if let Some(line) = self.line {
            write!(f, ":{line}")?;
        }
        if let Some(key) = &self.key {
            write!(f, ": `{key}`")?;
        }
        write!(f, ": {}", self.message)
    }
}

impl std::error::Error for FileError {}

/// The text of a TOML document and where it came from, for located errors.
pub(crate) struct Source<'a> {
    pub path: &'a Path,
    pub text: &'a str,
}

impl Source<'_> {
    pub fn line_of(&self, offset: usize) -> usize {
        self.text[..offset.min(self.text.len())]
            .bytes()
            .filter(|&b| b == b'\n')
            .count()
            + 1
    }

    pub fn error(
        &self,
        span: Option<std::ops::Range<usize>>,
        key: &str,
        message: impl Into<String>,
    ) -> FileError {
        FileError {
            file: self.path.to_path_buf(),
            line: span.map(|s| self.line_of(s.start)),
            key: (!key.is_empty()).then(|| key.to_string()),
            message: message.into(),
        }
    }

    /// Parse the document into `T`, turning a syntax or schema error into a located [`FileError`].
    pub fn parse<T: serde::de::DeserializeOwned>(&self) -> Result<T, FileError> {
        toml::from_str(self.text).map_err(|e| self.error(e.span(), "", e.message().to_string()))
    }

    /// The document's `format` key, read before anything else (a later format may change
    /// everything else): it must be present and equal `version`. `what` names the file kind.
    pub fn check_format(&self, what: &str, version: u32) -> Result<(), FileError> {
        #[derive(serde::Deserialize)]
        struct VersionToml {
            format: Option<toml::Spanned<i64>>,
        }
        let v: VersionToml = self.parse()?;
        match &v.format {
            None => Err(self.error(
                None,
                "format",
                format!("a {what} file starts with its format version (format = {version})"),
            )),
            Some(f) if *f.get_ref() != version as i64 => Err(self.error(
                Some(f.span()),
                "format",
                format!(
                    "{what} format {} is not one this build reads (format {version})",
                    f.get_ref()
                ),
            )),
            Some(_) => Ok(()),
        }
    }

    /// The value a string names in `table`, or a located error listing the accepted names
    /// (`what` is "unit" or "value").
    pub fn choice<T: Copy>(
        &self,
        v: &toml::Spanned<String>,
        key: &str,
        what: &str,
        table: &[(&str, T)],
    ) -> Result<T, FileError> {
        let name = v.get_ref().as_str();
        match table.iter().find(|(n, _)| *n == name) {
            Some((_, t)) => Ok(*t),
            None => {
                let known: Vec<_> = table.iter().map(|(n, _)| format!("\"{n}\"")).collect();
                Err(self.error(
                    Some(v.span()),
                    key,
                    format!(
                        "unknown {what} \"{name}\", expected one of {}",
                        known.join(", ")
                    ),
                ))
            }
        }
    }

    /// A finite number or a located error.
    pub fn finite(&self, v: &toml::Spanned<f64>, key: &str) -> Result<f64, FileError> {
        let x = *v.get_ref();
        if x.is_finite() {
            Ok(x)
        } else {
            Err(self.error(Some(v.span()), key, format!("{x} is not a finite number")))
        }
    }

    /// Six finite numbers or a located error naming the element.
    pub fn finite6(&self, v: &toml::Spanned<[f64; 6]>, key: &str) -> Result<[f64; 6], FileError> {
        self.finite_n(v, key)
    }

    pub fn finite3(&self, v: &toml::Spanned<[f64; 3]>, key: &str) -> Result<[f64; 3], FileError> {
        self.finite_n(v, key)
    }

    pub fn finite_n<const N: usize>(
        &self,
        v: &toml::Spanned<[f64; N]>,
        key: &str,
    ) -> Result<[f64; N], FileError> {
        let arr = *v.get_ref();
        match arr.iter().position(|x| !x.is_finite()) {
            None => Ok(arr),
            Some(k) => Err(self.error(
                Some(v.span()),
                &format!("{key}[{k}]"),
                format!("{} is not a finite number", arr[k]),
            )),
        }
    }
}

/// Read a file to a string, with the error naming it.
pub fn read_text(path: &Path) -> Result<String, FileError> {
    std::fs::read_to_string(path).map_err(|e| FileError {
        file: path.to_path_buf(),
        line: None,
        key: None,
        message: format!("cannot read: {e}"),
    })
}

/// A file that could not be written, named.
pub(crate) fn write_error(path: &Path, e: impl fmt::Display) -> FileError {
    FileError {
        file: path.to_path_buf(),
        line: None,
        key: None,
        message: format!("cannot write: {e}"),
    }
}

/// The shipped default patient: a synthetic 35 deg right thoracic curve (scans/), its scan and
/// its landmarks, relative to the repository (open them through [`shipped`]).
pub const DEFAULT_SCAN: &str = "scans/synthetic_right_thoracic_35deg.ply";
pub const DEFAULT_LANDMARKS: &str = "scans/synthetic_right_thoracic_35deg.landmarks.json";

/// The shipped file `rel` (a path relative to the repository, e.g. `scans/...`): found from the
/// working directory, then under `$SCOLIO_HOME`, then beside the executable and its parent
/// folders (an installed `bin/scolio` next to `scans/`, or `target/debug/scolio` in a checkout).
/// No build machine's path is baked in; when nothing has it, the relative path is returned and
/// the caller's read names it.
pub fn shipped(rel: &str) -> PathBuf {
    let here = PathBuf::from(rel);
    if here.exists() {
        return here;
    }
    let mut roots: Vec<PathBuf> = std::env::var_os("SCOLIO_HOME")
        .map(PathBuf::from)
        .into_iter()
        .collect();
    if let Ok(exe) = std::env::current_exe() {
        roots.extend(exe.ancestors().skip(1).take(4).map(Path::to_path_buf));
    }
    roots
        .into_iter()
        .map(|r| r.join(rel))
        .find(|p| p.exists())
        .unwrap_or(here)
}
