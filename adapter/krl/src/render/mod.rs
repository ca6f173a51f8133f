//! KRL output: drilling programs (`.src`/`.dat` pairs) rendered from the askama templates
//! in `templates/krl/`, the controller-side files ([`controller`]: EKI/RSI config XML, the
//! EKI server and RSI programs), and writing a set of files atomically.
//!
//! What is enforced on every generated file (refused with a [`KrlError`], never written
//! half-valid): identifiers of at most 24 characters of `[A-Za-z0-9_]`, not starting with
//! a digit, not keywords, unique ignoring case (hole names are sanitised and two that meet
//! are refused); ASCII only; CRLF line endings; numbers with exactly three decimals, no
//! exponent, no `-0.000`; declarations before statements; every point a `.src` moves to is
//! declared in its `.dat`. [`lint`] checks the formatting rules on any text, and [`load`]
//! loads a generated set with the crate's own KRL loader (names, types, calls), both
//! independently of how the text was made.
//!
//! Conventions: the TCP target of a hole is its surface position; the tool's X axis (the
//! KUKA tool direction) points into the material, i.e. along −axis of the hole (the CSV
//! axis points out); the tool's Z axis is the component of `krl.roll_reference` orthogonal
//! to the hole axis. The approach (and retract) point is `p + approach_mm·axis`.
//!
//! This module computes no correction and reads no files; callers pass the product frame.

pub mod controller;
mod drill;
pub mod lint;
pub mod load;
pub mod names;
pub mod num;
pub mod rsi_context;

pub use controller::{render_controller_files, rsi_config};
pub use drill::{render_drilling, set_base_program};

use reentry_metrology::error::{Error, Result};
use std::fmt;
use std::path::Path;
use std::str::FromStr;

/// How hole coordinates are written.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Mode {
    /// Nominal {P} coordinates under `BASE_DATA[n]`; a small program sets `BASE_DATA[n]` to
    /// the product frame in the current base (re-run only that after a re-entry).
    #[default]
    Base,
    /// Every coordinate baked in the current robot base (`$BASE = $NULLFRAME`).
    Points,
}

impl FromStr for Mode {
    type Err = KrlError;
    fn from_str(s: &str) -> Result<Self, KrlError> {
        match s {
            "base" => Ok(Self::Base),
            "points" => Ok(Self::Points),
            other => Err(KrlError::Setting {
                field: "mode".into(),
                reason: format!(
                    "unknown mode `{}` (base or points)",
                    names::printable(other)
                ),
            }),
        }
    }
}

impl fmt::Display for Mode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::Base => "base",
            Self::Points => "points",
        })
    }
}

/// One generated controller file.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct KrlFile {
    /// File name without directory (e.g. `drill.src`).
    pub name: String,
    /// Contents: ASCII with CRLF line endings.
    pub contents: String,
}

/// Why KRL output was refused.
#[derive(Debug, thiserror::Error)]
pub enum KrlError {
    /// A name that would become an invalid KRL identifier.
    #[error("{what}: `{name}` {reason}")]
    Name {
        /// What the name is (e.g. `hole H-1 (line 3)`).
        what: String,
        /// The offending name (made printable).
        name: String,
        /// Which rule it breaks.
        reason: String,
    },
    /// Two sources give the same identifier (ignoring case) after sanitising.
    #[error(
        "{first} and {second} both become the KRL identifier `{ident}` (KRL ignores case; rename one)"
    )]
    Collision {
        /// The identifier.
        ident: String,
        /// The first source.
        first: String,
        /// The second source.
        second: String,
    },
    /// A number that cannot be written.
    #[error("{what}: {value} {reason}")]
    Value {
        /// Which value.
        what: String,
        /// The value.
        value: f64,
        /// Why.
        reason: String,
    },
    /// The roll reference is (nearly) parallel to a hole axis.
    #[error(
        "hole {hole} (line {line}): its axis is within {deg:.1}° of krl.roll_reference, so the tool roll is undefined; choose another roll_reference"
    )]
    Roll {
        /// Hole name (printable).
        hole: String,
        /// Line in the holes file.
        line: usize,
        /// The angle limit, degrees.
        deg: f64,
    },
    /// A setting of the cell file or the call is unusable.
    #[error("{field}: {reason}")]
    Setting {
        /// The setting (e.g. `krl.drill_out`).
        field: String,
        /// Why.
        reason: String,
    },
    /// A rendered file breaks a KRL rule (a generator bug; nothing is written).
    #[error("generated {file} is invalid: {reason}")]
    Invalid {
        /// File name.
        file: String,
        /// The first broken rule.
        reason: String,
    },
    /// The template engine failed.
    #[error("rendering {file}: {reason}")]
    Render {
        /// File name.
        file: String,
        /// The engine's message.
        reason: String,
    },
}

impl From<KrlError> for Error {
    fn from(e: KrlError) -> Self {
        Error::Config(e.to_string())
    }
}

/// Render template `t` as controller file `file` ([`finish`]: ASCII, CRLF).
pub(crate) fn render<T: askama::Template>(file: &str, t: &T) -> Result<KrlFile, KrlError> {
    let text = t.render().map_err(|e| KrlError::Render {
        file: file.to_string(),
        reason: e.to_string(),
    })?;
    finish(file.to_string(), &text)
}

/// A [`KrlError::Setting`] of cell field `field`.
pub(crate) fn setting(field: &str, reason: impl Into<String>) -> KrlError {
    KrlError::Setting {
        field: field.into(),
        reason: reason.into(),
    }
}

/// Turn rendered text (LF line endings) into a controller file: refuses non-ASCII and
/// carriage returns in the text, converts every line ending to CRLF and ends the file with
/// one.
pub(crate) fn finish(name: String, text: &str) -> Result<KrlFile, KrlError> {
    if let Some(i) = text
        .bytes()
        .position(|b| !(b.is_ascii_graphic() || b == b' ' || b == b'\n'))
    {
        let line = text[..i].matches('\n').count() + 1;
        let c = text[i..].chars().next().unwrap_or('?');
        return Err(KrlError::Invalid {
            file: name,
            reason: format!("line {line}: character {c:?} is not printable ASCII"),
        });
    }
    let body = text.trim_end_matches('\n');
    let lines = body.matches('\n').count() + 1;
    let mut out = String::with_capacity(body.len() + lines + 2);
    for line in body.split('\n') {
        out.push_str(line);
        out.push_str("\r\n");
    }
    Ok(KrlFile {
        name,
        contents: out,
    })
}

/// Threads that sync written files (see [`write_files`]).
const SYNC_THREADS: usize = 16;

/// Write `files` into `dir` (created if missing) as one unit: every file goes to a
/// temporary name first (written and synced); only when all are written are they renamed
/// into place. On an error no temporary file is left and no final name was touched (a
/// failed rename, after every file was written, can leave the earlier renames done).
pub fn write_files(dir: &Path, files: &[KrlFile]) -> Result<()> {
    use std::io::Write;
    for f in files {
        let bad = f.name.is_empty()
            || f.name.starts_with('.')
            || f.name.contains(['/', '\\'])
            || f.name.contains("..");
        if bad {
            return Err(Error::Config(format!(
                "refusing to write a file named `{}`",
                names::printable(&f.name)
            )));
        }
    }
    std::fs::create_dir_all(dir)
        .map_err(|e| Error::io(format!("creating {}", dir.display()), e))?;
    let pid = std::process::id();
    let mut temps = Vec::with_capacity(files.len());
    let cleanup = |temps: &[std::path::PathBuf]| {
        for t in temps {
            let _ = std::fs::remove_file(t);
        }
    };
    for f in files {
        let tmp = dir.join(format!(".{}.tmp{pid}", f.name));
        let res = std::fs::File::create(&tmp).and_then(|mut h| h.write_all(f.contents.as_bytes()));
        temps.push(tmp);
        if let Err(e) = res {
            cleanup(&temps);
            return Err(Error::io(
                format!("writing {}", dir.join(&f.name).display()),
                e,
            ));
        }
    }
    // Sync from several threads: the file system commits concurrent syncs together,
    // where one after the other each waits for its own journal commit.
    let chunk = temps.len().div_ceil(SYNC_THREADS).max(1);
    let synced: std::io::Result<()> = std::thread::scope(|sc| {
        let handles: Vec<_> = temps
            .chunks(chunk)
            .map(|part| {
                sc.spawn(move || {
                    part.iter()
                        .try_for_each(|t| std::fs::File::open(t).and_then(|h| h.sync_all()))
                })
            })
            .collect();
        handles.into_iter().try_for_each(|h| {
            h.join()
                .unwrap_or_else(|_| Err(std::io::Error::other("sync thread panicked")))
        })
    });
    if let Err(e) = synced {
        cleanup(&temps);
        return Err(Error::io(format!("syncing files in {}", dir.display()), e));
    }
    for (i, (tmp, f)) in temps.iter().zip(files).enumerate() {
        let dest = dir.join(&f.name);
        if let Err(e) = std::fs::rename(tmp, &dest) {
            cleanup(&temps[i..]);
            return Err(Error::io(format!("renaming to {}", dest.display()), e));
        }
    }
    if let Ok(d) = std::fs::File::open(dir) {
        let _ = d.sync_all();
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn finish_makes_crlf_and_refuses_non_ascii() {
        let f = finish("a.src".into(), "A\nB\n\n").map_err(|e| e.to_string());
        assert_eq!(f.map(|f| f.contents), Ok("A\r\nB\r\n".to_string()));
        assert!(finish("a.src".into(), "A\r\nB").is_err());
        assert!(finish("a.src".into(), "; Ä").is_err());
        assert!(finish("a.src".into(), "\tX").is_err());
    }

    #[test]
    fn write_files_is_all_or_nothing() -> Result<()> {
        let dir = tempfile::tempdir().map_err(|e| Error::io("tempdir", e))?;
        let good = KrlFile {
            name: "a.src".into(),
            contents: "x\r\n".into(),
        };
        let bad = KrlFile {
            name: "../b.src".into(),
            contents: String::new(),
        };
        assert!(write_files(dir.path(), &[good.clone(), bad]).is_err());
        let count = || {
            std::fs::read_dir(dir.path())
                .map(|d| d.count())
                .unwrap_or(99)
        };
        assert_eq!(count(), 0);
        // A directory in the way of a temporary file makes the write fail midway.
        std::fs::create_dir(dir.path().join(format!(".c.src.tmp{}", std::process::id())))
            .map_err(|e| Error::io("mkdir", e))?;
        let c = KrlFile {
            name: "c.src".into(),
            contents: "y\r\n".into(),
        };
        assert!(write_files(dir.path(), &[good.clone(), c]).is_err());
        assert!(!dir.path().join("a.src").exists());
        assert_eq!(count(), 1);
        write_files(dir.path(), &[good])?;
        let got =
            std::fs::read_to_string(dir.path().join("a.src")).map_err(|e| Error::io("read", e))?;
        assert_eq!(got, "x\r\n");
        Ok(())
    }
}
