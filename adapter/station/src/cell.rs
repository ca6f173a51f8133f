//! The cell file (TOML): robot model, controller addresses, base/tool numbers, sweep
//! ranges, feature and hole files, plausibility and streaming limits, KRL settings.
//!
//! Every section and field has a default, so a cell file names only what differs. Unknown
//! keys are refused (a typo must not silently fall back to a default). Paths are relative
//! to the cell file's directory. The `[sim]` table belongs to the simulated cell
//! (fixtures) and is kept here uninterpreted. The commented example is
//! `fixtures/data/cell.toml`.

use reentry_kinematics::frames::Kuka;
use reentry_metrology::error::{Error, Location, Result};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// A whole cell file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Cell {
    /// Station name (free text, used in file headers).
    pub name: String,
    /// The robot model.
    pub robot: RobotSection,
    /// Controller addresses and numbers.
    pub controller: ControllerSection,
    /// TCP of the measuring/drilling tool in the flange frame (KUKA X Y Z A B C).
    pub tool: Kuka,
    /// Laser tracker source.
    pub tracker: DeviceSection,
    /// Line scanner source.
    pub scanner: DeviceSection,
    /// Initial (offline) calibration.
    pub calibration: CalibrationSection,
    /// Online compensation.
    pub compensation: CompensationSection,
    /// Live RSI correction limits.
    pub rsi: RsiSection,
    /// KRL program generation.
    pub krl: KrlSection,
    /// The simulated cell's own settings (read by fixtures only).
    pub sim: Option<toml::Table>,
    /// Directory of the cell file; relative paths resolve against it.
    #[serde(skip)]
    pub dir: PathBuf,
}

impl Default for Cell {
    fn default() -> Self {
        Self {
            name: "station".into(),
            robot: RobotSection::default(),
            controller: ControllerSection::default(),
            tool: Kuka::default(),
            tracker: DeviceSection::default(),
            scanner: DeviceSection::default(),
            calibration: CalibrationSection::default(),
            compensation: CompensationSection::default(),
            rsi: RsiSection::default(),
            krl: KrlSection::default(),
            sim: None,
            dir: PathBuf::from("."),
        }
    }
}

/// `[robot]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RobotSection {
    /// Robot model name; only `KR500_R2830` is built in.
    pub model: String,
}

impl Default for RobotSection {
    fn default() -> Self {
        Self {
            model: "KR500_R2830".into(),
        }
    }
}

/// `[controller]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControllerSection {
    /// EKI server address of the controller (`host:port`).
    pub eki: String,
    /// Address the adapter listens on for RSI datagrams.
    pub rsi_listen: String,
    /// Only datagrams from this controller address are answered (default: the first one).
    pub rsi_controller: Option<String>,
    /// RSI Ethernet config XML (default: the one `controller-files` generates).
    pub rsi_config: Option<PathBuf>,
    /// RSI cycle in ms (4 for #IPO_FAST, 12 for #IPO).
    pub rsi_cycle_ms: u32,
    /// Late/missing replies after which the controller stops RSI.
    pub rsi_timeout: u32,
    /// The controller's RSI generation, which decides the RSI files `controller-files`
    /// writes: `"3"` (KR C4 with KSS 8.2/8.3: `.rsi` + `.rsi.xml` + `.rsi.diagram`),
    /// `"4"` (KSS ≥ 8.5 on KR C4/C5: one `.rsix`, the default) or `"5"` (RSI 5 on
    /// KSS 8.7, same files as 4). A bare integer (`rsi = 3`) is accepted too.
    pub rsi: RsiGeneration,
    /// `BASE_DATA` index for the product frame.
    pub base: u8,
    /// `TOOL_DATA` index for the tool.
    pub tool: u8,
    /// May the adapter write the cell's `tool` into `TOOL_DATA[tool]` (EKI `SET_TOOL`)?
    /// Default `false`: every stage first reads the controller's tool back (GET_POSE at
    /// standstill, with the nominal model) and refuses to run when it is not the cell's,
    /// rather than rewrite a tool the controller's other programs use. With `true` it
    /// writes the tool only when it differs, once per run, and says so.
    pub set_tool: bool,
    /// Timeout of one EKI command, seconds (a motion can take long).
    pub command_timeout_s: f64,
    /// EKI receive buffer size (BUFFSIZE) in bytes.
    pub eki_buffer: usize,
}

impl Default for ControllerSection {
    fn default() -> Self {
        Self {
            eki: "127.0.0.1:54600".into(),
            rsi_listen: "0.0.0.0:49152".into(),
            rsi_controller: None,
            rsi_config: None,
            rsi_cycle_ms: 4,
            rsi_timeout: 100,
            rsi: RsiGeneration::default(),
            base: 1,
            tool: 1,
            set_tool: false,
            command_timeout_s: 120.0,
            eki_buffer: 16384,
        }
    }
}

/// Which RSI the controller runs (`controller.rsi`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum RsiGeneration {
    /// RSI 3.x (KR C4, KSS < 8.5): context `NAME.rsi` + `.rsi.xml` + `.rsi.diagram`.
    Rsi3,
    /// RSI 4.x (KSS ≥ 8.5): one `NAME.rsix`.
    #[default]
    Rsi4,
    /// RSI 5.x (KSS 8.7): one `NAME.rsix`, as RSI 4.
    Rsi5,
}

impl RsiGeneration {
    /// The key's value: `"3"`, `"4"` or `"5"`.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Rsi3 => "3",
            Self::Rsi4 => "4",
            Self::Rsi5 => "5",
        }
    }

    /// Whether the context is one `.rsix` file (RSI 4 and 5).
    pub fn uses_rsix(self) -> bool {
        !matches!(self, Self::Rsi3)
    }
}

impl std::str::FromStr for RsiGeneration {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s.trim() {
            "3" => Ok(Self::Rsi3),
            "4" => Ok(Self::Rsi4),
            "5" => Ok(Self::Rsi5),
            other => Err(format!(
                "unknown RSI generation `{}` (\"3\", \"4\" or \"5\"; RSI 2 on the KR C2 is not supported)",
                other.escape_debug()
            )),
        }
    }
}

impl Serialize for RsiGeneration {
    fn serialize<S: serde::Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        s.serialize_str(self.as_str())
    }
}

impl<'de> Deserialize<'de> for RsiGeneration {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        #[derive(Deserialize)]
        #[serde(untagged)]
        enum Raw {
            Text(String),
            Number(i64),
        }
        let text = match Raw::deserialize(d)? {
            Raw::Text(t) => t,
            Raw::Number(n) => n.to_string(),
        };
        text.parse().map_err(serde::de::Error::custom)
    }
}

/// How the re-entry correction ΔT is fitted (`compensation.method`, station.json
/// `method`). See `docs/accuracy.md` for the figures of each.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum CompensationMethod {
    /// (a) The robust fit of the CAD reference holes (through B_T_P) to the readings.
    Cad,
    /// (b) The robust fit of the rehearsal readings q⁰ (scanned at the calibration) to the
    /// readings now.
    Differential,
    /// (c) At the calibration the tracker measures the reference holes (hole adapter) and
    /// the TCP at each rehearsal scan, which calibrates the scanner's hand-eye offset; the
    /// robust fit maps the measured holes to the hand-eye-corrected readings.
    #[default]
    Tracked,
}

impl CompensationMethod {
    /// The key's value: `"cad"`, `"differential"` or `"tracked"`.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Cad => "cad",
            Self::Differential => "differential",
            Self::Tracked => "tracked",
        }
    }

    /// Whether the calibration must scan the reference holes (the rehearsal) for it.
    pub fn needs_rehearsal(self) -> bool {
        !matches!(self, Self::Cad)
    }
}

impl std::fmt::Display for CompensationMethod {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

impl std::str::FromStr for CompensationMethod {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s {
            "cad" => Ok(Self::Cad),
            "differential" => Ok(Self::Differential),
            "tracked" => Ok(Self::Tracked),
            other => Err(format!(
                "unknown compensation method `{}` (\"tracked\", \"cad\" or \"differential\")",
                other.escape_debug()
            )),
        }
    }
}

impl Serialize for CompensationMethod {
    fn serialize<S: serde::Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        s.serialize_str(self.as_str())
    }
}

impl<'de> Deserialize<'de> for CompensationMethod {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        String::deserialize(d)?
            .parse()
            .map_err(serde::de::Error::custom)
    }
}

/// `[tracker]` / `[scanner]`: where measurements come from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DeviceSection {
    /// `tcp://host:port` (JSON lines) or `csv:PATH` (exported points).
    pub source: String,
    /// 1-σ noise of one measurement in mm. Tracker: the floor of the σ the product best
    /// fit (unweighted) estimates from its residuals — its covariance in station.json and
    /// its collinearity refusal. Scanner: the noise the change since the rehearsal is
    /// judged by (limit [`crate::advisor::MAX_CHANGE_FACTOR`]·σ) and `advise-holes`'s
    /// reference-hole noise.
    pub sigma_mm: f64,
    /// Attempts per measurement before a failure (e.g. beam break) is reported.
    pub retries: u32,
}

impl Default for DeviceSection {
    fn default() -> Self {
        Self {
            source: "tcp://127.0.0.1:54610".into(),
            sigma_mm: 0.02,
            retries: 3,
        }
    }
}

/// A joint sweep: the joint moves alone from `from_deg` to `to_deg` in `points` stops.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Sweep {
    /// First commanded angle, degrees.
    pub from_deg: f64,
    /// Last commanded angle, degrees.
    pub to_deg: f64,
    /// Number of measured stops (≥ 3).
    pub points: usize,
}

impl Sweep {
    /// The commanded angles of the stops, degrees.
    pub fn angles(&self) -> Vec<f64> {
        if self.points < 2 {
            return vec![self.from_deg];
        }
        let n = self.points - 1;
        (0..=n)
            .map(|i| self.from_deg + (self.to_deg - self.from_deg) * i as f64 / n as f64)
            .collect()
    }
}

/// `[calibration]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CalibrationSection {
    /// Home pose A1..A6, degrees.
    pub home: [f64; 6],
    /// A1 sweep (angles of A1, the other joints at home).
    pub a1_sweep: Sweep,
    /// A2 sweep (angles of A2, the other joints at home). The default spans 90°
    /// (−125..−35° in 5° steps: 5° inside the KR 500 R2830's −130° limit, and at −35°
    /// the TCP of a 400 mm tool pointing down is still 0.5 m above the floor). The arc's
    /// normal is the base's y axis, so its tilt sets the base's yaw; the tilt towards
    /// the arc's mid radius is fixed only by the arc's sagitta R·(1 − cos(arc/2)), 0.09·R
    /// on 50° and 0.29·R on 90°. With the sample cell's tracker the propagated yaw sd
    /// is 0.0105° for −110..−60° (11 stops) and 0.0029° for the default; 3 m away at
    /// the product 0.01° is 0.5 mm.
    pub a2_sweep: Sweep,
    /// Product features: nominal coordinates in {P} (points CSV).
    pub features: PathBuf,
    /// Number of validation poses (paper eq. 22 / 23).
    pub validation_poses: usize,
    /// Seed of the validation-pose sampler (poses must be reproducible).
    pub validation_seed: u64,
}

impl Default for CalibrationSection {
    fn default() -> Self {
        Self {
            home: [0.0, -90.0, 90.0, 0.0, 90.0, 0.0],
            a1_sweep: Sweep {
                from_deg: -40.0,
                to_deg: 40.0,
                points: 17,
            },
            a2_sweep: Sweep {
                from_deg: -125.0,
                to_deg: -35.0,
                points: 19,
            },
            features: PathBuf::from("features.csv"),
            validation_poses: 50,
            validation_seed: 22,
        }
    }
}

/// The default drilling tolerance, mm (`compensation.drilling_tolerance_mm`).
pub const DEFAULT_DRILLING_TOLERANCE_MM: f64 = 0.5;

/// The physical range of `compensation.drilling_tolerance_mm`, mm: below 0.01 mm no
/// tracker and arm can show it, above 10 mm it is no drilling tolerance.
pub const DRILLING_TOLERANCE_RANGE_MM: std::ops::RangeInclusive<f64> = 0.01..=10.0;

/// `[compensation]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CompensationSection {
    /// Reference holes measured at every re-entry (holes CSV, in {P}).
    pub reference_holes: PathBuf,
    /// Work holes to drill (holes CSV, in {P}).
    pub work_holes: PathBuf,
    /// Stand-off of the scanner from a hole when it measures it, mm along the hole axis.
    pub scan_standoff_mm: f64,
    /// A ΔT translating more than this is refused unless forced, mm.
    pub max_translation_mm: f64,
    /// A ΔT rotating more than this is refused unless forced, degrees.
    pub max_rotation_deg: f64,
    /// Remove gross outliers from the fit (reported by name).
    pub robust: bool,
    /// How `calibrate` prepares and `compensate` fits the re-entry correction
    /// ([`CompensationMethod`]): `"tracked"` (default), `"cad"` or `"differential"`.
    /// station.json records the method it was calibrated for; `compensate` uses that one.
    pub method: CompensationMethod,
    /// A reentry.json older than this (hours, from its `provenance.created_utc`) is
    /// refused by `stream` and `krl` unless `--accept-stale`: the platform may have moved
    /// since. 0 turns the check off.
    pub max_age_h: f64,
    /// The drilling tolerance, mm: the largest position error of a drilled hole the
    /// product allows. `reentry report` judges the station against it (the predicted 95 %
    /// error over the work holes and the measured eq. 22/23 maximum). Range 0.01..=10 mm.
    pub drilling_tolerance_mm: f64,
    /// 1-σ per axis of the tracker reflector's offset from the drill TCP, mm: the
    /// calibration validates the reflector, the drill makes the hole. Enters the
    /// predicted error ([`crate::advisor::UnseenBudget`]). Range [0, 1] mm.
    pub tcp_offset_sigma_mm: f64,
    /// 1-σ of the part's temperature change between the calibration and a re-entry, K
    /// (the predicted error's thermal term). Range [0, 50] K.
    pub part_temperature_sigma_k: f64,
    /// The part's linear expansion coefficient, µm/m/K (aluminium 23, steel 11.5, CFRP
    /// ~2). Range [0, 100] µm/m/K.
    pub part_expansion_um_per_m_k: f64,
}

impl Default for CompensationSection {
    fn default() -> Self {
        Self {
            reference_holes: PathBuf::from("reference_holes.csv"),
            work_holes: PathBuf::from("holes.csv"),
            scan_standoff_mm: 150.0,
            max_translation_mm: 20.0,
            max_rotation_deg: 1.0,
            robust: true,
            method: CompensationMethod::default(),
            max_age_h: 24.0,
            drilling_tolerance_mm: DEFAULT_DRILLING_TOLERANCE_MM,
            tcp_offset_sigma_mm: 0.02,
            part_temperature_sigma_k: 1.0,
            part_expansion_um_per_m_k: 23.0,
        }
    }
}

/// `[rsi]`: limits of the live correction.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RsiSection {
    /// Largest correction translation, mm (per axis of RKorr).
    pub max_translation_mm: f64,
    /// Largest correction rotation, degrees (per angle of RKorr).
    pub max_rotation_deg: f64,
    /// Largest change of the translation per cycle, mm.
    pub max_step_mm: f64,
    /// Largest change of the rotation per cycle, degrees.
    pub max_step_deg: f64,
    /// Largest axis correction AK, degrees.
    pub max_axis_deg: f64,
    /// The adapter ends the stream when no datagram came for this long, ms.
    pub link_timeout_ms: u64,
}

impl Default for RsiSection {
    /// The stream's own default limits (one statement of them), and a 100 ms link timeout.
    fn default() -> Self {
        let l = reentry_stream::Limits::default();
        Self {
            max_translation_mm: l.max_translation_mm,
            max_rotation_deg: l.max_rotation_deg,
            max_step_mm: l.max_step_mm,
            max_step_deg: l.max_step_deg,
            max_axis_deg: l.max_axis_deg,
            link_timeout_ms: 100,
        }
    }
}

/// The stream's limits are the `[rsi]` section's.
impl From<&RsiSection> for reentry_stream::Limits {
    fn from(rsi: &RsiSection) -> Self {
        Self {
            max_translation_mm: rsi.max_translation_mm,
            max_rotation_deg: rsi.max_rotation_deg,
            max_step_mm: rsi.max_step_mm,
            max_step_deg: rsi.max_step_deg,
            max_axis_deg: rsi.max_axis_deg,
        }
    }
}

/// The stream's settings from a cell file (limits, cycle, link timeout, controller
/// address).
impl TryFrom<&Cell> for reentry_stream::Settings {
    type Error = Error;

    fn try_from(cell: &Cell) -> Result<Self> {
        let controller = match &cell.controller.rsi_controller {
            None => None,
            Some(s) => Some(
                reentry_stream::session::controller_address(s).ok_or_else(|| {
                    Error::Config(format!(
                        "controller.rsi_controller `{s}` is not an address ip or ip:port"
                    ))
                })?,
            ),
        };
        Ok(Self {
            limits: (&cell.rsi).into(),
            mode: None,
            cycle_ms: cell.controller.rsi_cycle_ms,
            link_timeout: std::time::Duration::from_millis(cell.rsi.link_timeout_ms),
            controller,
            model: reentry_kinematics::robot::RobotModel::kr500_r2830(),
        })
    }
}

#[cfg(test)]
#[test]
fn the_stream_defaults_are_the_rsi_sections() {
    let l = reentry_stream::Limits::from(&RsiSection::default());
    assert_eq!(l, reentry_stream::Limits::default());
}

/// `[krl]`: drilling program settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct KrlSection {
    /// Approach distance out along the hole axis, mm.
    pub approach_mm: f64,
    /// Cartesian speed of LIN moves, m/s (`$VEL.CP`).
    pub vel_cp_m_s: f64,
    /// PTP speed, percent of the axis maximum.
    pub vel_ptp_pct: f64,
    /// `$OUT` number that starts the drilling cycle.
    pub drill_out: u32,
    /// `$IN` number that signals the cycle is done.
    pub done_in: u32,
    /// Seconds to wait for the done signal before the program halts.
    pub drill_timeout_s: f64,
    /// `$TIMER` number the drilling cycle uses for its timeout (1..=64).
    pub drill_timer: u32,
    /// Holes per module file of a large program.
    pub holes_per_module: usize,
    /// Reference direction in {P} fixing the tool's roll about the hole axis: the tool's
    /// Z axis is the component of this direction orthogonal to the hole axis.
    pub roll_reference: [f64; 3],
    /// Program name (≤ 24 characters, a KRL identifier).
    pub program: String,
}

impl Default for KrlSection {
    fn default() -> Self {
        Self {
            approach_mm: 50.0,
            vel_cp_m_s: 0.2,
            vel_ptp_pct: 30.0,
            drill_out: 17,
            done_in: 17,
            drill_timeout_s: 30.0,
            drill_timer: 1,
            holes_per_module: 500,
            roll_reference: [0.0, 0.0, 1.0],
            program: "drill".into(),
        }
    }
}

/// The physical range of one numeric cell key, checked by [`Cell::parse`] and printed by
/// `cell-check`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KeyRange {
    /// The key, `section.name`.
    pub key: &'static str,
    /// Lowest allowed value.
    pub min: f64,
    /// Whether `min` itself is allowed (else the range is open there: `> min`).
    pub min_inclusive: bool,
    /// Highest allowed value (inclusive).
    pub max: f64,
    /// Unit, for messages.
    pub unit: &'static str,
}

impl KeyRange {
    const fn new(
        key: &'static str,
        min: f64,
        min_inclusive: bool,
        max: f64,
        unit: &'static str,
    ) -> Self {
        Self {
            key,
            min,
            min_inclusive,
            max,
            unit,
        }
    }

    /// Whether `v` lies within the range (NaN never does).
    pub fn contains(&self, v: f64) -> bool {
        let above = if self.min_inclusive {
            v >= self.min
        } else {
            v > self.min
        };
        above && v <= self.max
    }
}

impl std::fmt::Display for KeyRange {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let open = if self.min_inclusive { '[' } else { '(' };
        write!(f, "{open}{}, {}]", self.min, self.max)?;
        if !self.unit.is_empty() {
            write!(f, " {}", self.unit)?;
        }
        Ok(())
    }
}

/// Smallest `controller.eki_buffer`: the largest message of the EKI contract (an Ack with
/// pose, axes and an 80-character message) is well under 1 KiB.
pub const MIN_EKI_BUFFER: f64 = 1024.0;

/// The physical range of every numeric cell key (docs/contracts.md "Cell file"). Keys with
/// other rules: `controller.rsi_cycle_ms` is 4 or 12; `calibration.home` and the sweeps'
/// angles lie within the KR 500 R2830's joint limits; `krl.roll_reference` is a finite
/// non-zero direction; addresses are `host:port`.
pub const RANGES: &[KeyRange] = &[
    KeyRange::new("controller.rsi_timeout", 1.0, true, 1000.0, "late packets"),
    KeyRange::new("controller.base", 1.0, true, 32.0, "(BASE_DATA index)"),
    KeyRange::new("controller.tool", 1.0, true, 16.0, "(TOOL_DATA index)"),
    KeyRange::new("controller.command_timeout_s", 0.0, false, 86_400.0, "s"),
    KeyRange::new(
        "controller.eki_buffer",
        MIN_EKI_BUFFER,
        true,
        65_536.0,
        "bytes",
    ),
    KeyRange::new("tool.x", -2000.0, true, 2000.0, "mm"),
    KeyRange::new("tool.y", -2000.0, true, 2000.0, "mm"),
    KeyRange::new("tool.z", -2000.0, true, 2000.0, "mm"),
    KeyRange::new("tool.a", -360.0, true, 360.0, "°"),
    KeyRange::new("tool.b", -360.0, true, 360.0, "°"),
    KeyRange::new("tool.c", -360.0, true, 360.0, "°"),
    KeyRange::new("tracker.sigma_mm", 0.0, false, 5.0, "mm"),
    KeyRange::new("tracker.retries", 1.0, true, 20.0, "attempts"),
    KeyRange::new("scanner.sigma_mm", 0.0, false, 5.0, "mm"),
    KeyRange::new("scanner.retries", 1.0, true, 20.0, "attempts"),
    KeyRange::new("calibration.a1_sweep.points", 3.0, true, 1000.0, "stops"),
    KeyRange::new("calibration.a2_sweep.points", 3.0, true, 1000.0, "stops"),
    KeyRange::new("calibration.validation_poses", 1.0, true, 1000.0, "poses"),
    KeyRange::new("compensation.scan_standoff_mm", 0.0, false, 1000.0, "mm"),
    KeyRange::new("compensation.max_translation_mm", 0.0, false, 500.0, "mm"),
    KeyRange::new("compensation.max_rotation_deg", 0.0, false, 20.0, "°"),
    KeyRange::new(
        "compensation.max_age_h",
        0.0,
        true,
        720.0,
        "h (0: no limit)",
    ),
    KeyRange::new("compensation.tcp_offset_sigma_mm", 0.0, true, 1.0, "mm"),
    KeyRange::new(
        "compensation.part_temperature_sigma_k",
        0.0,
        true,
        50.0,
        "K",
    ),
    KeyRange::new(
        "compensation.part_expansion_um_per_m_k",
        0.0,
        true,
        100.0,
        "µm/m/K",
    ),
    KeyRange::new("rsi.max_translation_mm", 0.0, false, 50.0, "mm"),
    KeyRange::new("rsi.max_rotation_deg", 0.0, false, 5.0, "°"),
    KeyRange::new("rsi.max_step_mm", 0.0, false, 1.0, "mm per cycle"),
    KeyRange::new("rsi.max_step_deg", 0.0, false, 0.1, "° per cycle"),
    KeyRange::new("rsi.max_axis_deg", 0.0, false, 5.0, "°"),
    KeyRange::new("rsi.link_timeout_ms", 1.0, true, 60_000.0, "ms"),
    KeyRange::new("krl.approach_mm", 0.0, true, 500.0, "mm"),
    KeyRange::new("krl.vel_cp_m_s", 0.0, false, 2.0, "m/s"),
    KeyRange::new("krl.vel_ptp_pct", 1.0, true, 100.0, "%"),
    KeyRange::new("krl.drill_out", 1.0, true, 4096.0, "($OUT number)"),
    KeyRange::new("krl.done_in", 1.0, true, 4096.0, "($IN number)"),
    KeyRange::new("krl.drill_timeout_s", 0.0, false, 86_400.0, "s"),
    KeyRange::new("krl.drill_timer", 1.0, true, 64.0, "($TIMER number)"),
    KeyRange::new("krl.holes_per_module", 1.0, true, 10_000.0, "holes"),
];

impl Cell {
    /// The value of every key of [`RANGES`], in its order.
    fn range_values(&self) -> [f64; RANGES.len()] {
        let c = &self.controller;
        let (k, t, sc) = (&self.krl, &self.tracker, &self.scanner);
        let cal = &self.calibration;
        let comp = &self.compensation;
        let r = &self.rsi;
        [
            f64::from(c.rsi_timeout),
            f64::from(c.base),
            f64::from(c.tool),
            c.command_timeout_s,
            c.eki_buffer as f64,
            self.tool.x,
            self.tool.y,
            self.tool.z,
            self.tool.a,
            self.tool.b,
            self.tool.c,
            t.sigma_mm,
            f64::from(t.retries),
            sc.sigma_mm,
            f64::from(sc.retries),
            cal.a1_sweep.points as f64,
            cal.a2_sweep.points as f64,
            cal.validation_poses as f64,
            comp.scan_standoff_mm,
            comp.max_translation_mm,
            comp.max_rotation_deg,
            comp.max_age_h,
            comp.tcp_offset_sigma_mm,
            comp.part_temperature_sigma_k,
            comp.part_expansion_um_per_m_k,
            r.max_translation_mm,
            r.max_rotation_deg,
            r.max_step_mm,
            r.max_step_deg,
            r.max_axis_deg,
            r.link_timeout_ms as f64,
            k.approach_mm,
            k.vel_cp_m_s,
            k.vel_ptp_pct,
            f64::from(k.drill_out),
            f64::from(k.done_in),
            k.drill_timeout_s,
            f64::from(k.drill_timer),
            k.holes_per_module as f64,
        ]
    }

    /// Parse a cell file from text; `origin` names it in errors and gives the directory.
    pub fn parse(text: &str, origin: &Path) -> Result<Self> {
        let mut cell: Cell = toml::from_str(text).map_err(|e| {
            let mut loc = Location::file(origin);
            if let Some(span) = e.span() {
                let line = text[..span.start.min(text.len())].matches('\n').count() + 1;
                loc = loc.at_line(line);
            }
            Error::input(loc, e.message().to_string())
        })?;
        cell.dir = origin
            .parent()
            .map(Path::to_path_buf)
            .unwrap_or_else(|| PathBuf::from("."));
        cell.validate(origin)?;
        Ok(cell)
    }

    /// Read and parse a cell file.
    pub fn load(path: &Path) -> Result<Self> {
        let text = crate::fsutil::read_text(path)?;
        Self::parse(&text, path)
    }

    /// A path from the cell file, resolved against the cell file's directory.
    pub fn resolve(&self, p: &Path) -> PathBuf {
        if p.is_absolute() {
            p.to_path_buf()
        } else {
            self.dir.join(p)
        }
    }

    fn validate(&self, origin: &Path) -> Result<()> {
        let bad = |field: &str, reason: String| {
            Err(Error::input(Location::file(origin).at_field(field), reason))
        };
        if self.robot.model != "KR500_R2830" {
            return bad(
                "robot.model",
                format!(
                    "unknown model `{}` (built in: KR500_R2830)",
                    self.robot.model
                ),
            );
        }
        for (range, v) in RANGES.iter().zip(self.range_values()) {
            if !range.contains(v) {
                return bad(
                    range.key,
                    format!("{} is outside its range {range}", protocols::rsi::Short(v)),
                );
            }
        }
        let c = &self.controller;
        if !matches!(c.rsi_cycle_ms, 4 | 12) {
            return bad(
                "controller.rsi_cycle_ms",
                format!("must be 4 (#IPO_FAST) or 12 (#IPO), got {}", c.rsi_cycle_ms),
            );
        }
        let tol = self.compensation.drilling_tolerance_mm;
        if !DRILLING_TOLERANCE_RANGE_MM.contains(&tol) {
            return bad(
                "compensation.drilling_tolerance_mm",
                format!(
                    "must be {}..={} mm, got {tol}",
                    DRILLING_TOLERANCE_RANGE_MM.start(),
                    DRILLING_TOLERANCE_RANGE_MM.end()
                ),
            );
        }
        for (key, addr) in [
            ("controller.eki", &c.eki),
            ("controller.rsi_listen", &c.rsi_listen),
        ] {
            if !has_port(addr) {
                return bad(key, format!("`{addr}` is not host:port"));
            }
        }
        if let Some(a) = &c.rsi_controller
            && reentry_stream::session::controller_address(a).is_none()
        {
            return bad(
                "controller.rsi_controller",
                format!("`{a}` is not an address ip or ip:port"),
            );
        }
        self.validate_joints(origin)?;
        let roll = self.krl.roll_reference;
        let norm = roll.iter().map(|v| v * v).sum::<f64>().sqrt();
        if !(norm.is_finite() && norm > 1e-9) {
            return bad(
                "krl.roll_reference",
                "must be a finite, non-zero direction".into(),
            );
        }
        Ok(())
    }

    /// `calibration.home` and both sweeps lie within the robot's joint limits.
    fn validate_joints(&self, origin: &Path) -> Result<()> {
        let bad = |field: &str, reason: String| {
            Err(Error::input(Location::file(origin).at_field(field), reason))
        };
        let limits = reentry_kinematics::robot::RobotModel::kr500_r2830().limits;
        for (i, (v, l)) in self.calibration.home.iter().zip(&limits).enumerate() {
            if !l.contains(*v) {
                return bad(
                    "calibration.home",
                    format!(
                        "A{} = {}° is outside the joint's range [{}, {}]°",
                        i + 1,
                        protocols::rsi::Short(*v),
                        l.min_deg,
                        l.max_deg
                    ),
                );
            }
        }
        for (name, s, l) in [
            (
                "calibration.a1_sweep",
                &self.calibration.a1_sweep,
                limits[0],
            ),
            (
                "calibration.a2_sweep",
                &self.calibration.a2_sweep,
                limits[1],
            ),
        ] {
            for v in [s.from_deg, s.to_deg] {
                if !l.contains(v) {
                    return bad(
                        name,
                        format!(
                            "angle {}° is outside the joint's range [{}, {}]°",
                            protocols::rsi::Short(v),
                            l.min_deg,
                            l.max_deg
                        ),
                    );
                }
            }
        }
        Ok(())
    }
}

/// `host:port` with a numeric port.
fn has_port(s: &str) -> bool {
    s.rsplit_once(':')
        .is_some_and(|(h, p)| !h.is_empty() && p.parse::<u16>().is_ok())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_and_overrides() -> Result<()> {
        let c = Cell::parse(
            "name = \"s1\"\n[controller]\neki = \"10.0.0.2:54600\"\n",
            Path::new("x/cell.toml"),
        )?;
        assert_eq!(c.controller.eki, "10.0.0.2:54600");
        assert_eq!(c.controller.base, 1);
        assert!(
            !c.controller.set_tool,
            "the controller's tool is not written by default"
        );
        let w = Cell::parse("[controller]\nset_tool = true\n", Path::new("c.toml"))?;
        assert!(w.controller.set_tool);
        assert_eq!(c.resolve(Path::new("f.csv")), PathBuf::from("x/f.csv"));
        Ok(())
    }

    #[test]
    fn rsi_generation_key() -> Result<()> {
        assert_eq!(Cell::default().controller.rsi, RsiGeneration::Rsi4);
        let c = Cell::parse("[controller]\nrsi = \"3\"\n", Path::new("c.toml"))?;
        assert_eq!(c.controller.rsi, RsiGeneration::Rsi3);
        let c = Cell::parse("[controller]\nrsi = 5\n", Path::new("c.toml"))?;
        assert_eq!(c.controller.rsi, RsiGeneration::Rsi5);
        for bad in [
            "rsi = \"2\"",
            "rsi = \"4.1\"",
            "rsi_cycle_ms = 8",
            "rsi_timeout = 0",
        ] {
            let e = Cell::parse(&format!("[controller]\n{bad}\n"), Path::new("c.toml"));
            let msg = e
                .map(|_| ())
                .err()
                .map(|e| e.to_string())
                .unwrap_or_default();
            assert!(msg.starts_with("c.toml"), "{bad}: {msg}");
        }
        Ok(())
    }

    #[test]
    fn compensation_method_key() -> Result<()> {
        assert_eq!(
            Cell::default().compensation.method,
            CompensationMethod::Tracked
        );
        for (text, m) in [
            ("cad", CompensationMethod::Cad),
            ("differential", CompensationMethod::Differential),
            ("tracked", CompensationMethod::Tracked),
        ] {
            let c = Cell::parse(
                &format!("[compensation]\nmethod = \"{text}\"\n"),
                Path::new("c.toml"),
            )?;
            assert_eq!(c.compensation.method, m);
            assert_eq!(m.as_str(), text);
        }
        for bad in ["\"paper\"", "\"Tracked\"", "3", "\"\""] {
            let e = Cell::parse(
                &format!("name = \"s\"\n[compensation]\nmethod = {bad}\n"),
                Path::new("c.toml"),
            );
            let msg = e
                .map(|_| ())
                .err()
                .map(|e| e.to_string())
                .unwrap_or_default();
            assert!(msg.starts_with("c.toml:3"), "{bad}: {msg}");
            assert!(!msg.contains('\n'), "{bad}: one line: {msg}");
        }
        Ok(())
    }

    #[test]
    fn unknown_key_is_refused_with_line() {
        let e = Cell::parse("name = \"s\"\n[krl]\napproach = 3\n", Path::new("c.toml"));
        let msg = e
            .map(|_| ())
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(msg.starts_with("c.toml:3"), "{msg}");
    }

    #[test]
    fn drilling_tolerance_defaults_and_is_bounded() -> Result<()> {
        let c = Cell::parse("", Path::new("c.toml"))?;
        assert_eq!(c.compensation.drilling_tolerance_mm, 0.5);
        let c = Cell::parse(
            "[compensation]\ndrilling_tolerance_mm = 0.2\n",
            Path::new("c.toml"),
        )?;
        assert_eq!(c.compensation.drilling_tolerance_mm, 0.2);
        for bad in ["0", "-0.5", "0.005", "11", "nan"] {
            let e = Cell::parse(
                &format!("[compensation]\ndrilling_tolerance_mm = {bad}\n"),
                Path::new("c.toml"),
            )
            .map(|_| ())
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
            assert!(
                e.contains("compensation.drilling_tolerance_mm") && e.contains("0.01..=10 mm"),
                "{bad}: {e}"
            );
        }
        Ok(())
    }

    #[test]
    fn sweep_angles_span_the_range() {
        let s = Sweep {
            from_deg: -10.0,
            to_deg: 10.0,
            points: 5,
        };
        assert_eq!(s.angles(), vec![-10.0, -5.0, 0.0, 5.0, 10.0]);
    }
}
