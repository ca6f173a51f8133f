//! Whole stages as the CLI (and the demo) run them: read the cell's input files, connect
//! the devices, open the journal next to the result, run the stage, write the result
//! atomically, and retire the journal.
//!
//! Journal files: the result `DIR/station.json` journals into
//! `DIR/station.<stage>.journal.jsonl` while it runs. When the stage succeeds the journal
//! is renamed to `DIR/station.<stage>.measurements.jsonl` (the raw data stays on disk, and
//! the next run starts afresh); when it fails or is interrupted the journal stays and the
//! next run of the same stage with the same inputs resumes from it (`fresh` discards it).
//! Reference-hole scans resume only within [`MAX_SCAN_RESUME_AGE`] (the platform may
//! have moved since; nothing in the inputs says so).
//!
//! The tool: every stage starts with [`Devices::ensure_tool`] — the controller's
//! `TOOL_DATA[controller.tool]` read back and compared with the cell's `tool`, written
//! only when they differ and the cell allows it (`controller.set_tool`); a refusal comes
//! before any motion and leaves no output.

use super::compensate::{ScanJob, scan_holes};
use super::drive::{Rig, drive};
use super::journal::Journal;
use super::sequence::{finish_points, hole_adapter_plan};
use super::targets::validation_holes;
use super::tracked::{HandEyeSample, hand_eye_offset, hole_in_base};
use super::validate::{validate_vectors, validation_of};
use super::{
    Arm, CalibrateInput, CompensateInput, Compensation, Progress, ValidateInput, WorkflowError,
    calibrate, compensate, validate,
};
use crate::cell::{Cell, CompensationMethod};
use crate::eki::{Command, EkiError, EkiLink, LinkOptions};
use crate::measure::Instrument;
use crate::station::{
    ErrorVector, HandEyeJson, HoleSource, MeasuredHole, Provenance, ReentryFile, Rehearsal,
    RehearsalScan, StationFile, TrackedCalibration, Validation, sha256_hex,
};
use nalgebra::Vector3;
use reentry_kinematics::frames::{Kuka, Transform, rotation_angle_deg};
use reentry_metrology::error::Error;
use reentry_metrology::points::{Hole, PointSet, read_holes, read_points};
use std::path::{Path, PathBuf};

/// The connected controller and instruments.
#[derive(Debug)]
pub struct Devices {
    /// The EKI link to the controller.
    pub link: EkiLink,
    /// The tracker, when the stage needs one.
    pub tracker: Option<Instrument>,
    /// The scanner, when the stage needs one.
    pub scanner: Option<Instrument>,
    /// What [`Self::ensure_tool`] found: its write, if it wrote, else its last check.
    tool: Option<ToolReport>,
}

/// The controller's tool counts as the cell's when its TCP lies within this of the
/// cell's, mm (the read-back itself is good to ~1e-4 mm: 6 decimals, KRL's 32-bit REAL).
pub const TOOL_TOLERANCE_MM: f64 = 0.01;
/// ... and its orientation within this, degrees.
pub const TOOL_TOLERANCE_DEG: f64 = 0.001;

/// What a run did about the controller's tool.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ToolAction {
    /// The controller's tool is the cell's: nothing written.
    Verified,
    /// It was not, and the cell allows writing it: SET_TOOL, read back.
    Written,
}

/// The controller's tool against the cell's ([`Devices::ensure_tool`]).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct ToolReport {
    /// `TOOL_DATA` index (`controller.tool`).
    pub tool: u8,
    /// What was done.
    pub action: ToolAction,
    /// The controller's tool as read before anything was written (flange → TCP).
    pub controller: Kuka,
    /// Distance of its TCP from the cell's, mm.
    pub difference_mm: f64,
    /// Angle between its orientation and the cell's, degrees.
    pub difference_deg: f64,
}

impl ToolReport {
    /// One line for the operator.
    pub fn summary(&self) -> String {
        match self.action {
            ToolAction::Verified => format!(
                "TOOL_DATA[{}] on the controller is the cell's tool ({:.4} mm / {:.5}°): not written",
                self.tool, self.difference_mm, self.difference_deg
            ),
            ToolAction::Written => format!(
                "TOOL_DATA[{}] was {} ({:.3} mm / {:.4}° from the cell's tool): written with the cell's tool (controller.set_tool = true)",
                self.tool,
                kuka_text(&self.controller),
                self.difference_mm,
                self.difference_deg
            ),
        }
    }
}

fn kuka_text(k: &Kuka) -> String {
    format!(
        "X {:.3} Y {:.3} Z {:.3} A {:.4} B {:.4} C {:.4}",
        k.x, k.y, k.z, k.a, k.b, k.c
    )
}

/// The arm must stand still between the two GET_POSEs of [`controller_tool`]: axes
/// reported further apart than this (degrees) refuse the check.
const STANDSTILL_DEG: f64 = 1e-3;

/// The controller's tool `TOOL_DATA[tool]` (flange_T_tool) as its GET_POSEs show it at
/// standstill: the pose with tool 0 (`$NULLFRAME`, the flange) and with `tool`, both in
/// the same base, give flange_T_tool = inv(base_T_flange)·base_T_tcp. Both poses come from
/// the controller's own kinematic model, so the check holds whatever model it runs (an
/// "absolutely accurate" one too); the adapter's nominal model does not enter.
async fn controller_tool(link: &mut EkiLink, tool: u8) -> Result<Transform, WorkflowError> {
    let flange = link.command(Command::GetPose { tool: 0 }).await?;
    let tcp = link.command(Command::GetPose { tool }).await?;
    let lacks = |r: &crate::eki::Reply| EkiError::Protocol {
        peer: link.peer().to_string(),
        reason: format!(
            "Ack {} to GET_POSE lacks Pos: the tool cannot be checked",
            r.id
        ),
    };
    let (Some(f), Some(t)) = (flange.pos, tcp.pos) else {
        let r = if flange.pos.is_none() { &flange } else { &tcp };
        return Err(lacks(r).into());
    };
    if let (Some(a), Some(b)) = (flange.axis, tcp.axis) {
        let moved = a
            .iter()
            .zip(&b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f64::max);
        if moved > STANDSTILL_DEG {
            return Err(WorkflowError::Config(format!(
                "the arm moved by {moved:.4}° between the two GET_POSEs of the tool check: it must stand still"
            )));
        }
    }
    Ok(f.to_transform().inverse() * t.to_transform())
}

/// (TCP distance mm, orientation angle degrees) between two tools.
fn tool_difference(a: &Transform, b: &Transform) -> (f64, f64) {
    (
        (a.translation.vector - b.translation.vector).norm(),
        rotation_angle_deg(&(a.inverse() * b)),
    )
}

fn same_tool(d: (f64, f64)) -> bool {
    d.0 <= TOOL_TOLERANCE_MM && d.1 <= TOOL_TOLERANCE_DEG
}

/// The instruments a stage connects besides the controller.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Instruments {
    /// The laser tracker.
    pub tracker: bool,
    /// The scanner.
    pub scanner: bool,
}

impl Instruments {
    /// Both instruments.
    pub const BOTH: Self = Self {
        tracker: true,
        scanner: true,
    };
    /// The tracker only.
    pub const TRACKER: Self = Self {
        tracker: true,
        scanner: false,
    };
    /// The scanner only.
    pub const SCANNER: Self = Self {
        tracker: false,
        scanner: true,
    };
    /// Neither: the controller alone.
    pub const NONE: Self = Self {
        tracker: false,
        scanner: false,
    };
}

impl Devices {
    /// Connect to the controller of `cell` and to the instruments asked for.
    pub async fn connect(cell: &Cell, with: Instruments) -> Result<Self, WorkflowError> {
        let link = EkiLink::connect(&cell.controller.eki, LinkOptions::of_cell(cell)).await?;
        let tracker = match with.tracker {
            true => Some(Instrument::open(&cell.tracker, "tracker", &cell.dir).await?),
            false => None,
        };
        let scanner = match with.scanner {
            true => Some(Instrument::open(&cell.scanner, "scanner", &cell.dir).await?),
            false => None,
        };
        Ok(Self {
            link,
            tracker,
            scanner,
            tool: None,
        })
    }

    /// Make sure `TOOL_DATA[controller.tool]` is the cell's tool before anything moves
    /// (see the module docs): read it back; the same (within [`TOOL_TOLERANCE_MM`] and
    /// [`TOOL_TOLERANCE_DEG`]): nothing written; different: refused, unless the cell says
    /// `controller.set_tool = true` — then SET_TOOL with the cell's tool, read back again
    /// (refused when it still differs). The read-back is two GET_POSEs at standstill,
    /// with tool 0 (the flange) and with `controller.tool`, compared in the controller's
    /// own kinematics ([`controller_tool`]). Every stage checks again (nothing moves), so a tool changed on the pendant between stages is caught and a
    /// tool written once is found right afterwards: at most one write per run.
    pub async fn ensure_tool(
        &mut self,
        cell: &Cell,
        arm: &Arm,
    ) -> Result<ToolReport, WorkflowError> {
        let n = cell.controller.tool;
        let before = controller_tool(&mut self.link, n).await?;
        let d = tool_difference(&before, &arm.tool);
        let controller = Kuka::from_transform(&before);
        let cell_text = kuka_text(&cell.tool);
        let action = if same_tool(d) {
            ToolAction::Verified
        } else if !cell.controller.set_tool {
            let flange = if n == 0 {
                " (tool 0 is the bare flange)"
            } else {
                ""
            };
            return Err(WorkflowError::Config(format!(
                "TOOL_DATA[{n}] on the controller is {}{flange}, the cell's tool is {cell_text}: {:.3} mm / {:.4}° apart, so every target and every reported pose would be off. Correct `tool` in the cell file or teach the tool on the controller; `controller.set_tool = true` lets the adapter overwrite it",
                kuka_text(&controller),
                d.0,
                d.1
            )));
        } else {
            self.link.set_tool(n, &cell.tool).await?;
            let after = tool_difference(&controller_tool(&mut self.link, n).await?, &arm.tool);
            if !same_tool(after) {
                return Err(WorkflowError::Config(format!(
                    "after SET_TOOL of TOOL_DATA[{n}] the controller's TCP is still {:.3} mm / {:.4}° from the cell's tool: it did not take the tool",
                    after.0, after.1
                )));
            }
            ToolAction::Written
        };
        let report = ToolReport {
            tool: n,
            action,
            controller,
            difference_mm: d.0,
            difference_deg: d.1,
        };
        match action {
            ToolAction::Verified => tracing::info!(tool = n, "{}", report.summary()),
            ToolAction::Written => tracing::warn!(tool = n, "{}", report.summary()),
        }
        if !matches!(&self.tool, Some(r) if r.action == ToolAction::Written) {
            self.tool = Some(report.clone());
        }
        Ok(report)
    }

    /// What [`Self::ensure_tool`] found over this connection: its write, if it wrote,
    /// else its last check (`None` before the first stage).
    pub fn tool_report(&self) -> Option<&ToolReport> {
        self.tool.as_ref()
    }

    fn tracker(&mut self) -> Result<(&mut EkiLink, &mut Instrument), WorkflowError> {
        match self.tracker.as_mut() {
            Some(t) => Ok((&mut self.link, t)),
            None => Err(WorkflowError::Config("this stage needs a tracker".into())),
        }
    }

    fn scanner(&mut self) -> Result<(&mut EkiLink, &mut Instrument), WorkflowError> {
        match self.scanner.as_mut() {
            Some(t) => Ok((&mut self.link, t)),
            None => Err(WorkflowError::Config("this stage needs a scanner".into())),
        }
    }

    /// The link, the scanner and the tracker.
    fn both(&mut self) -> Result<(&mut EkiLink, &mut Instrument, &mut Instrument), WorkflowError> {
        match (self.scanner.as_mut(), self.tracker.as_mut()) {
            (Some(s), Some(t)) => Ok((&mut self.link, s, t)),
            _ => Err(WorkflowError::Config(
                "this stage needs a tracker and a scanner".into(),
            )),
        }
    }
}

/// Options shared by every stage.
#[derive(Debug, Clone)]
pub struct StageOptions {
    /// The cell file (hashed into the provenance).
    pub cell_file: PathBuf,
    /// Discard a journal an interrupted run left.
    pub fresh: bool,
}

/// Where the journal of stage `stage` for result `result` lives while it runs.
pub fn journal_path(result: &Path, stage: &str) -> PathBuf {
    sibling(result, &format!("{stage}.journal.jsonl"))
}

/// Where the journal goes once the stage succeeded.
pub fn measurements_path(result: &Path, stage: &str) -> PathBuf {
    sibling(result, &format!("{stage}.measurements.jsonl"))
}

fn sibling(result: &Path, suffix: &str) -> PathBuf {
    let stem = result
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "result".into());
    result.with_file_name(format!("{stem}.{suffix}"))
}

fn open_journal(result: &Path, stage: &str, run: &str, fresh: bool) -> Result<Journal, Error> {
    let p = journal_path(result, stage);
    if fresh {
        Journal::create(&p, run)
    } else {
        Journal::open(&p, run)
    }
}

fn retire(result: &Path, stage: &str) -> Result<(), Error> {
    let from = journal_path(result, stage);
    let to = measurements_path(result, stage);
    std::fs::rename(&from, &to).map_err(|e| Error::io(format!("renaming {}", from.display()), e))
}

/// A fingerprint of a run: what it does and the SHA-256 of every input.
fn run_id(kind: &str, provenance: &Provenance, extra: &str) -> String {
    let mut s = format!("{kind};{extra}");
    for i in &provenance.inputs {
        s.push(';');
        s.push_str(&i.sha256);
    }
    format!("{kind} {}", &sha256_hex(s.as_bytes())[..16])
}

fn ensure_dir(p: &Path) -> Result<(), Error> {
    match p.parent() {
        Some(d) if !d.as_os_str().is_empty() => std::fs::create_dir_all(d)
            .map_err(|e| Error::io(format!("creating {}", d.display()), e)),
        _ => Ok(()),
    }
}

/// The validation holes of a station: `n` seeded work holes reachable through B_T_P.
pub fn station_validation_holes(
    cell: &Cell,
    arm: &Arm,
    station: &StationFile,
    station_path: &Path,
    n: usize,
    seed: u64,
) -> Result<Vec<Hole>, WorkflowError> {
    let holes = read_holes(&cell.resolve(&cell.compensation.work_holes))?;
    let b_t_p = station.product_in_base(station_path)?;
    validation_holes(arm, &holes, &b_t_p, n, seed)
}

/// The arm configuration a station's accuracy was validated in against the one the cell
/// plans and drills in now (the Status of `calibration.home`, [`Arm::status`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub struct Configuration {
    /// KUKA Status of the cell's home pose: every Cartesian target of the workflow, and
    /// every hole of a drilling program (`PTP XHOME`, then LINs keep it).
    pub status: u8,
    /// station.json's `validation.arm_status` (`None`: not recorded, an older file, or no
    /// validation).
    pub validated: Option<u8>,
}

/// Check that `station` was validated in the configuration the cell plans and drills in:
/// refused when station.json records another one (the validation errors, the rehearsal
/// and the predicted radius then describe an arm configuration the programs do not
/// drill in); a station without the record passes, and the result says so.
pub fn check_configuration(
    station: &StationFile,
    station_path: &Path,
    arm: &Arm,
) -> Result<Configuration, WorkflowError> {
    let c = Configuration {
        status: arm.status(),
        validated: station.validation.as_ref().and_then(|v| v.arm_status),
    };
    match c.validated {
        Some(v) if v != c.status => Err(WorkflowError::Config(format!(
            "{} was validated in arm configuration Status {v}, but the cell's home pose {:?} has Status {}, which every target and every drilling program keeps: its accuracy and predicted error do not apply; restore `calibration.home` or calibrate again",
            station_path.display(),
            arm.home,
            c.status
        ))),
        _ => Ok(c),
    }
}

pub use super::sequence::{STAGE_HOLES, STAGE_REHEARSAL};

/// Calibrate, validate at `poses` poses (0: none), rehearse the compensation (scan the
/// reference holes: with a scanner in `dev`, when `poses` > 0 or the cell's
/// `compensation.method` needs it) and write station.json to `station_path`. Method
/// `tracked` also reads the reflector at the TCP at each rehearsal scan pose and every
/// reference hole through a hole adapter, and stores the measured holes and the scanner's
/// hand-eye offset ([`super::tracked`]). A method that needs the rehearsal without a
/// scanner is refused before anything moves.
pub async fn run_calibrate(
    cell: &Cell,
    opts: &StageOptions,
    station_path: &Path,
    poses: usize,
    seed: u64,
    dev: &mut Devices,
    progress: &dyn Progress,
) -> Result<StationFile, WorkflowError> {
    let arm = Arm::of_cell(cell)?;
    let method = cell.compensation.method;
    if method.needs_rehearsal() && dev.scanner.is_none() {
        return Err(WorkflowError::Config(format!(
            "compensation.method = \"{method}\" calibrates with the rehearsal scans of the reference holes: connect the scanner (no --no-rehearsal), or set compensation.method = \"cad\""
        )));
    }
    // The rehearsal needs the scanner, and the eq. 22 error vectors unless the method
    // needs the scans themselves.
    let rehearse = dev.scanner.is_some() && (poses > 0 || method.needs_rehearsal());
    let (features, reference, provenance) = calibrate_inputs(cell, opts, rehearse)?;
    dev.ensure_tool(cell, &arm).await?;
    ensure_dir(station_path)?;
    let stage = "calibrate";
    let run = run_id(stage, &provenance, &format!("{poses};{seed};{method}"));
    let mut journal = open_journal(station_path, stage, &run, opts.fresh)?;
    let (link, tracker) = dev.tracker()?;
    let input = CalibrateInput {
        cell,
        arm: &arm,
        features: &features,
        provenance,
    };
    let mut station = calibrate(input, link, tracker, &mut journal, progress).await?;
    let b_t_p = station.product_in_base(station_path)?;
    let mut cal = CalibrateRun {
        cell,
        arm: &arm,
        station_path,
        b_t_p,
        journal: &mut journal,
        progress,
    };
    let validation = if poses > 0 {
        cal.validate(&mut station, poses, seed, dev).await?
    } else {
        Vec::new()
    };
    if rehearse {
        cal.rehearse(&mut station, &reference, validation, dev)
            .await?;
    }
    journal.check_all_matched()?;
    station.save(station_path)?;
    drop(journal);
    retire(station_path, stage)?;
    Ok(station)
}

/// Read the calibration's inputs: the features, the reference holes when it rehearses,
/// and the provenance of the files read (the cell, features, work holes and, when it
/// rehearses, the reference holes).
fn calibrate_inputs(
    cell: &Cell,
    opts: &StageOptions,
    rehearse: bool,
) -> Result<(PointSet, Vec<Hole>, Provenance), WorkflowError> {
    let features_path = cell.resolve(&cell.calibration.features);
    let work_path = cell.resolve(&cell.compensation.work_holes);
    let features = read_points(&features_path)?;
    let ref_path = cell.resolve(&cell.compensation.reference_holes);
    let mut inputs = vec![
        ("cell", opts.cell_file.as_path()),
        ("features", features_path.as_path()),
        ("work_holes", work_path.as_path()),
    ];
    if rehearse {
        inputs.push(("reference_holes", ref_path.as_path()));
    }
    let reference = match rehearse {
        true => read_holes(&ref_path)?,
        false => Vec::new(),
    };
    let provenance = Provenance::now(&inputs)?;
    Ok((features, reference, provenance))
}

/// The calibration stage after its sweeps: the cell, the product in base, the journal.
struct CalibrateRun<'a> {
    cell: &'a Cell,
    arm: &'a Arm,
    station_path: &'a Path,
    b_t_p: Transform,
    journal: &'a mut Journal,
    progress: &'a dyn Progress,
}

impl CalibrateRun<'_> {
    /// Validate at `poses` poses: store the validation in `station` and return its error
    /// vectors (eq. 22) per hole.
    async fn validate(
        &mut self,
        station: &mut StationFile,
        poses: usize,
        seed: u64,
        dev: &mut Devices,
    ) -> Result<Vec<ErrorVector>, WorkflowError> {
        let (cell, arm, station_path) = (self.cell, self.arm, self.station_path);
        let holes = station_validation_holes(cell, arm, station, station_path, poses, seed)?;
        let input = ValidateInput {
            cell,
            arm,
            product_in_tracker: station.product_in_tracker(station_path)?,
            product_in_base: self.b_t_p,
            correction: None,
            holes: &holes,
            stage: super::sequence::STAGE_VALIDATE,
        };
        let (link, tracker) = dev.tracker()?;
        let vectors = validate_vectors(input, link, tracker, self.journal, self.progress).await?;
        station.validation = Some(validation_of(&vectors, arm.status()));
        Ok(holes
            .iter()
            .zip(&vectors)
            .map(|(h, e)| ErrorVector {
                name: h.name.clone(),
                p: [h.p.x, h.p.y, h.p.z],
                error_mm: [e.x, e.y, e.z],
            })
            .collect())
    }

    /// Rehearse the compensation: scan the `reference` holes, store the scans with the
    /// `validation` vectors in `station`, and with method `tracked` read every reference
    /// hole through a hole adapter too; set the station's method.
    async fn rehearse(
        &mut self,
        station: &mut StationFile,
        reference: &[Hole],
        validation: Vec<ErrorVector>,
        dev: &mut Devices,
    ) -> Result<(), WorkflowError> {
        let (cell, arm) = (self.cell, self.arm);
        let method = cell.compensation.method;
        let track = method == CompensationMethod::Tracked;
        let (link, scanner, tracker) = dev.both()?;
        let job = ScanJob {
            b_t_p: &self.b_t_p,
            holes: reference,
            stage: STAGE_REHEARSAL,
        };
        let rig = Rig {
            link,
            tracker: track.then_some(&mut *tracker),
            scanner: Some(scanner),
        };
        let scans = scan_holes(cell, arm, job, rig, self.journal, self.progress).await?;
        station.rehearsal = Some(Rehearsal {
            scans: reference
                .iter()
                .zip(scans.measured.iter().zip(&scans.poses))
                .map(|(h, (q, pose))| RehearsalScan {
                    name: h.name.clone(),
                    q: [q.x, q.y, q.z],
                    pose: Some(*pose),
                })
                .collect(),
            validation,
        });
        if track {
            let m_t_b = station.base_in_tracker(self.station_path)?;
            station.tracked = Some(
                track_holes(
                    cell,
                    reference,
                    &scans,
                    &m_t_b,
                    Rig {
                        link,
                        tracker: Some(tracker),
                        scanner: None,
                    },
                    self.journal,
                    self.progress,
                )
                .await?,
            );
        }
        station.method = method;
        Ok(())
    }
}

/// Method `tracked` at the calibration, after the rehearsal `scans` (with the tracker's
/// TCP readings): the tracker reads every reference hole through a hole adapter (journal
/// stage [`STAGE_HOLES`]); with the scans that gives the hand-eye offset.
async fn track_holes(
    cell: &Cell,
    holes: &[Hole],
    scans: &super::compensate::Scans,
    m_t_b: &Transform,
    rig: Rig<'_>,
    journal: &mut Journal,
    progress: &dyn Progress,
) -> Result<TrackedCalibration, WorkflowError> {
    let plan = hole_adapter_plan(STAGE_HOLES, holes);
    let arm = Arm::of_cell(cell)?;
    let records = drive(&plan, cell, &arm, rig, journal, progress).await?;
    let measured: Vec<MeasuredHole> = holes
        .iter()
        .zip(finish_points(&plan, &records)?)
        .map(|(h, r)| MeasuredHole {
            name: h.name.clone(),
            in_tracker: r.p,
            source: HoleSource::HoleAdapter,
            sigma_mm: r.sigma_mm,
        })
        .collect();
    let b_t_m = m_t_b.inverse();
    let samples: Vec<HandEyeSample> = measured
        .iter()
        .zip(scans.measured.iter().zip(&scans.poses))
        .zip(&scans.tcp_in_tracker)
        .map(|((m, (q, pose)), t)| {
            let reported = pose.to_transform();
            HandEyeSample {
                rotation: reported.rotation,
                tcp: reported.translation.vector,
                q: *q,
                tcp_measured: hole_in_base(&b_t_m, t),
                hole: hole_in_base(&b_t_m, &Vector3::from(m.in_tracker)),
            }
        })
        .collect();
    let he = hand_eye_offset(&samples).ok_or_else(|| {
        WorkflowError::Config("no rehearsal scan to calibrate the hand-eye offset with".into())
    })?;
    Ok(TrackedCalibration {
        holes: measured,
        hand_eye: HandEyeJson {
            offset_mm: he.offset_mm.into(),
            rms_mm: he.rms_mm,
            scans: he.scans,
        },
    })
}

/// Which frames a validation commands.
#[derive(Debug, Clone)]
pub enum Frames {
    /// B_T_P of station.json as it is (the initial figure, or "uncompensated" after a
    /// re-entry).
    Station,
    /// ΔT·B_T_P of this reentry.json; its `validation` is filled in and the file rewritten.
    Compensated(PathBuf),
    /// ΔT·B_T_P of a ΔT held in memory (a comparison, e.g. another fit of the same scans);
    /// nothing is written but the journal, next to station.json.
    Correction(Transform),
}

/// What one validation measures: which frames, under which journal label, at which of
/// the station's work holes.
#[derive(Debug, Clone, Copy)]
pub struct ValidateRun<'a> {
    /// The frames validated.
    pub frames: &'a Frames,
    /// Names the journal (`validate-{label}`, e.g. `validate-uncompensated`).
    pub label: &'a str,
    /// Number of validation holes (paper: 50).
    pub poses: usize,
    /// Seed of the validation holes' choice.
    pub seed: u64,
}

/// Validate (paper eq. 22/23) at the station's validation holes; returns the errors.
pub async fn run_validate(
    cell: &Cell,
    opts: &StageOptions,
    station_path: &Path,
    what: &ValidateRun<'_>,
    dev: &mut Devices,
    progress: &dyn Progress,
) -> Result<Validation, WorkflowError> {
    let ValidateRun {
        frames,
        label,
        poses,
        seed,
    } = *what;
    let arm = Arm::of_cell(cell)?;
    let station = StationFile::load(station_path)?;
    station.check_cell(station_path, &cell.name)?;
    let mut inputs = vec![
        ("cell", opts.cell_file.clone()),
        ("station", station_path.to_path_buf()),
    ];
    let (correction, result_path) = match frames {
        Frames::Station => (None, station_path.to_path_buf()),
        Frames::Compensated(p) => {
            inputs.push(("correction", p.clone()));
            (Some(ReentryFile::load(p)?.correction(p)?), p.clone())
        }
        Frames::Correction(t) => (Some(*t), station_path.to_path_buf()),
    };
    let refs: Vec<(&str, &Path)> = inputs.iter().map(|(r, p)| (*r, p.as_path())).collect();
    let provenance = Provenance::now(&refs)?;
    check_configuration(&station, station_path, &arm)?;
    dev.ensure_tool(cell, &arm).await?;
    let stage = format!("validate-{label}");
    let held = match frames {
        Frames::Correction(t) => format!(";{:?}", t.to_homogeneous().as_slice()),
        _ => String::new(),
    };
    let run = run_id(&stage, &provenance, &format!("{poses};{seed}{held}"));
    let mut journal = open_journal(&result_path, &stage, &run, opts.fresh)?;
    let holes = station_validation_holes(cell, &arm, &station, station_path, poses, seed)?;
    let input = ValidateInput {
        cell,
        arm: &arm,
        product_in_tracker: station.product_in_tracker(station_path)?,
        product_in_base: station.product_in_base(station_path)?,
        correction,
        holes: &holes,
        stage: &stage,
    };
    let (link, tracker) = dev.tracker()?;
    let v = validate(input, link, tracker, &mut journal, progress).await?;
    journal.check_all_matched()?;
    if let Frames::Compensated(p) = frames {
        let mut r = ReentryFile::load(p)?;
        r.validation = Some(v.clone());
        r.save(p)?;
    }
    drop(journal);
    retire(&result_path, &stage)?;
    Ok(v)
}

/// Scans older than this are not resumed: the platform may have moved since.
pub const MAX_SCAN_RESUME_AGE: std::time::Duration = std::time::Duration::from_secs(3600);

/// Reference-hole scans belong to one parking of the platform, which no input file
/// fingerprints: an interrupted compensation resumes only within
/// [`MAX_SCAN_RESUME_AGE`] of its last scan.
fn refuse_stale_scans(journal: &Path, fresh: bool) -> Result<(), WorkflowError> {
    if fresh {
        return Ok(());
    }
    let Ok(meta) = std::fs::metadata(journal) else {
        return Ok(());
    };
    let age = meta
        .modified()
        .ok()
        .and_then(|t| t.elapsed().ok())
        .unwrap_or_default();
    if age > MAX_SCAN_RESUME_AGE {
        return Err(WorkflowError::Config(format!(
            "{} holds scans {} min old: the platform may have moved since; start fresh",
            journal.display(),
            age.as_secs() / 60
        )));
    }
    Ok(())
}

/// What `compensate` does with a correction its plausibility check (or the rehearsal's
/// consistency check) refuses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Plausibility {
    /// Refuse it (the default).
    #[default]
    Enforce,
    /// Write it, marked `forced` in reentry.json (`compensate --force`).
    Override,
}

impl Plausibility {
    /// [`Self::Override`] when `force` (a `--force` flag), else [`Self::Enforce`].
    pub fn overridden_if(force: bool) -> Self {
        match force {
            true => Self::Override,
            false => Self::Enforce,
        }
    }
}

/// Compensate a re-entry and write reentry.json to `out`. An interrupted run resumes
/// from its journal only within [`MAX_SCAN_RESUME_AGE`].
pub async fn run_compensate(
    cell: &Cell,
    opts: &StageOptions,
    station_path: &Path,
    out: &Path,
    plausibility: Plausibility,
    dev: &mut Devices,
    progress: &dyn Progress,
) -> Result<Compensation, WorkflowError> {
    let arm = Arm::of_cell(cell)?;
    let station = StationFile::load(station_path)?;
    station.check_cell(station_path, &cell.name)?;
    let ref_path = cell.resolve(&cell.compensation.reference_holes);
    let work_path = cell.resolve(&cell.compensation.work_holes);
    let reference = read_holes(&ref_path)?;
    let work = read_holes(&work_path)?;
    let provenance = Provenance::now(&[
        ("cell", opts.cell_file.as_path()),
        ("station", station_path),
        ("reference_holes", ref_path.as_path()),
        ("work_holes", work_path.as_path()),
    ])?;
    let configuration = check_configuration(&station, station_path, &arm)?;
    if configuration.validated.is_none() {
        tracing::warn!(
            status = configuration.status,
            "{} does not record the validation's arm configuration: scanning in Status {}",
            station_path.display(),
            configuration.status
        );
    }
    dev.ensure_tool(cell, &arm).await?;
    ensure_dir(out)?;
    let stage = "compensate";
    let run = run_id(stage, &provenance, "");
    refuse_stale_scans(&journal_path(out, stage), opts.fresh)?;
    let mut journal = open_journal(out, stage, &run, opts.fresh)?;
    let input = CompensateInput {
        cell,
        arm: &arm,
        product_in_base: station.product_in_base(station_path)?,
        reference_holes: &reference,
        work_holes: &work,
        rehearsal: station.rehearsal.as_ref(),
        method: station.method,
        tracked: station.tracked.as_ref(),
        base_in_tracker: station.base_in_tracker(station_path)?,
        product_fit: (
            nalgebra::Matrix6::from_fn(|i, j| station.covariance[i][j]),
            station.product_in_tracker(station_path)?,
        ),
        force: plausibility == Plausibility::Override,
        provenance,
    };
    let (link, scanner) = dev.scanner()?;
    let c = compensate(input, link, scanner, &mut journal, progress).await?;
    journal.check_all_matched()?;
    c.file.save(out)?;
    drop(journal);
    retire(out, stage)?;
    Ok(c)
}
