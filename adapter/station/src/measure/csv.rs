//! Measurements from a points CSV exported by tracker software: `measure(name)` returns
//! the row of that name. Reading the file is the only I/O; the format is `points`'.

use super::Measurement;
use reentry_metrology::error::{Error, Location, Result};
use reentry_metrology::points::{PointSet, read_points};
use std::path::Path;

/// Points of an exported file, served by name.
#[derive(Debug, Clone)]
pub struct CsvSource {
    set: PointSet,
}

impl CsvSource {
    /// Read the file.
    pub fn open(path: &Path) -> Result<Self> {
        Ok(Self {
            set: read_points(path)?,
        })
    }

    /// The point called `name`.
    pub fn measure(&self, name: &str) -> Result<Measurement> {
        let p = self.set.by_name(name).ok_or_else(|| {
            Error::input(
                Location::file(&self.set.source).at_field("name"),
                format!("no point named `{name}`"),
            )
        })?;
        Ok(Measurement {
            p: p.p,
            sigma_mm: p.sigma,
        })
    }
}
