//! Measurement devices: the laser tracker (points in {M}) and the line scanner (hole
//! centres in the tool frame {T}) behind one interface, [`Instrument`], with sources:
//!
//! - [`tcp::JsonLinesClient`]: the JSON-lines protocol of [`wire`] over TCP — what the
//!   simulated cell serves, and what a site bridges its vendor SDK to in a few lines;
//! - [`csv::CsvSource`]: points exported from tracker software, looked up by name.
//!
//! Every measurement is asked for by name (e.g. `A1_03`, `R2`): a CSV source finds the row
//! of that name, a live device labels its reply with it. This module does not decide what
//! to measure or what a measurement means; the workflow does.
//!
//! A reading outside the instrument's range is refused before anyone sees it (and so
//! before it is journalled), naming the point and the value: tracker points farther than
//! [`TRACKER_RANGE_MM`] from the tracker, scanner points farther than [`SCANNER_FIELD_MM`]
//! from the tool frame's origin. Such a reading is a device or bridge fault, not a
//! measurement, and is not retried.

pub mod csv;
pub mod tcp;
pub mod wire;

use crate::cell::DeviceSection;
use nalgebra::Vector3;
use reentry_metrology::error::{Error, Result};
use std::path::Path;

/// The laser tracker's stated range: 80 m from the head (the AT960 class the sample cell
/// models measures to 80 m radius), mm.
pub const TRACKER_RANGE_MM: f64 = 80_000.0;

/// The line scanner's field: hole centres lie at the stand-off in front of the tool
/// (the sample cell's 100–200 mm); anything farther than 1 m from the tool frame's origin
/// is outside any line scanner's field, mm.
pub const SCANNER_FIELD_MM: f64 = 1_000.0;

/// One measured point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measurement {
    /// Coordinates, mm (tracker: {M}; scanner: {T}).
    pub p: Vector3<f64>,
    /// 1-σ uncertainty reported by the device, mm, when it reports one.
    pub sigma_mm: Option<f64>,
}

/// Why a measurement failed.
#[derive(Debug, thiserror::Error)]
pub enum MeasureError {
    /// The device answered but could not measure (e.g. beam break, no hole in view).
    /// Worth retrying.
    #[error("{device}: measuring `{name}` failed: {reason}")]
    Failed {
        /// Device name.
        device: String,
        /// Measurement name.
        name: String,
        /// The device's reason.
        reason: String,
    },
    /// Anything else (link lost, protocol error, missing row): not worth retrying.
    #[error(transparent)]
    Other(#[from] Error),
}

/// What a measurement asks the device for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Reading {
    /// The current reading, labelled with its name (a tracker: the reflector wherever it
    /// is; a scanner: the hole in its view).
    #[default]
    Point,
    /// A tracker's hole-adapter reading of the product's hole of that name
    /// ([`wire::Op::MeasureHole`]); a CSV source looks the name up as for a point.
    HoleAdapter,
}

/// Where measurements come from.
#[derive(Debug)]
pub enum Source {
    /// A live device over the JSON-lines protocol.
    Tcp(tcp::JsonLinesClient),
    /// Points from an exported CSV file.
    Csv(csv::CsvSource),
}

/// A source of measurements with its role and range.
#[derive(Debug)]
pub struct Instrument {
    /// The source.
    pub source: Source,
    /// `tracker` or `scanner` (names it in errors).
    pub role: String,
    /// Largest distance of a reading from the instrument's origin, mm.
    pub range_mm: f64,
}

/// The range of an instrument by role: [`TRACKER_RANGE_MM`] for `tracker`,
/// [`SCANNER_FIELD_MM`] otherwise.
pub fn range_of(role: &str) -> f64 {
    if role == "tracker" {
        TRACKER_RANGE_MM
    } else {
        SCANNER_FIELD_MM
    }
}

impl Instrument {
    /// An instrument over `source` playing `role` (its range: [`range_of`]).
    pub fn new(source: Source, role: &str) -> Self {
        Self {
            source,
            role: role.to_owned(),
            range_mm: range_of(role),
        }
    }

    /// Open the source a cell's `[tracker]` or `[scanner]` names: `tcp://host:port` or
    /// `csv:PATH` (relative to `base_dir`).
    pub async fn open(section: &DeviceSection, role: &str, base_dir: &Path) -> Result<Self> {
        let src = section.source.trim();
        if let Some(addr) = src.strip_prefix("tcp://") {
            let c = tcp::JsonLinesClient::connect(addr, role).await?;
            Ok(Self::new(Source::Tcp(c), role))
        } else if let Some(path) = src.strip_prefix("csv:") {
            let c = csv::CsvSource::open(&base_dir.join(path))?;
            Ok(Self::new(Source::Csv(c), role))
        } else {
            Err(Error::Config(format!(
                "{role}.source `{src}`: expected tcp://HOST:PORT or csv:PATH"
            )))
        }
    }

    /// Measure the point called `name`; a reading outside the range is refused.
    pub async fn measure(&mut self, name: &str) -> Result<Measurement, MeasureError> {
        self.measure_as(name, Reading::Point).await
    }

    /// Take the reading `what` of `name`; a reading outside the range is refused.
    pub async fn measure_as(
        &mut self,
        name: &str,
        what: Reading,
    ) -> Result<Measurement, MeasureError> {
        let m = match (&mut self.source, what) {
            (Source::Tcp(c), Reading::Point) => c.measure(name).await?,
            (Source::Tcp(c), Reading::HoleAdapter) => c.measure_hole(name).await?,
            (Source::Csv(c), _) => c.measure(name).map_err(MeasureError::Other)?,
        };
        self.check_range(name, &m)?;
        Ok(m)
    }

    /// Refuses a reading farther than the range from the instrument's origin.
    fn check_range(&self, name: &str, m: &Measurement) -> Result<(), MeasureError> {
        let d = m.p.norm();
        if d.is_finite() && d <= self.range_mm {
            return Ok(());
        }
        let short = protocols::rsi::Short;
        Err(MeasureError::Other(Error::Peer {
            peer: self.role.clone(),
            reason: format!(
                "reading of `{name}` (x {} y {} z {} mm) is {} mm from the {}, beyond its range of {} mm: refused, not journalled",
                short(m.p.x),
                short(m.p.y),
                short(m.p.z),
                short(d),
                self.role,
                short(self.range_mm)
            ),
        }))
    }

    /// Measure with up to `attempts` tries while the device reports a retryable failure.
    /// Returns the measurement and the number of failed attempts before it.
    pub async fn measure_retrying(
        &mut self,
        name: &str,
        attempts: u32,
    ) -> Result<(Measurement, u32), MeasureError> {
        self.measure_retrying_as(name, Reading::Point, attempts)
            .await
    }

    /// [`Self::measure_retrying`] of the reading `what`.
    pub async fn measure_retrying_as(
        &mut self,
        name: &str,
        what: Reading,
        attempts: u32,
    ) -> Result<(Measurement, u32), MeasureError> {
        let attempts = attempts.max(1);
        let mut failures = 0;
        loop {
            match self.measure_as(name, what).await {
                Ok(m) => return Ok((m, failures)),
                Err(MeasureError::Failed { .. }) if failures + 1 < attempts => {
                    failures += 1;
                    tracing::warn!(name, failures, "measurement failed, retrying");
                }
                Err(e) => return Err(e),
            }
        }
    }
}
