//! `reentry krl --cell FILE --station station.json [--correction reentry.json]
//! [--holes holes.csv] --out DIR [--mode base|points] [--json]`: render the drilling
//! program for the holes (default: the cell's `compensation.work_holes`) and write it.
//!
//! The product frame is `product_in_base` of reentry.json (ΔT·B_T_P) when a correction is
//! given — refused unless it equals its `correction` times station.json's B_T_P, was
//! computed for this cell, and (without `--accept-forced` / `--accept-stale`) was not
//! forced past its plausibility check and is not older than `compensation.max_age_h` —
//! and station.json's B_T_P otherwise. Every file passes `krl::check` before any is written.
//!
//! The programs drill in the arm configuration (Status) of `calibration.home` (`PTP XHOME`,
//! then every LIN keeps it); a station.json whose validation records another is refused,
//! one that records none is reported as such.

use anyhow::{Context, bail};
use krl::render::lint::check_files;
use krl::render::{Mode, render_drilling, set_base_program, write_files};
use reentry_kinematics::frames::Transform;
use reentry_metrology::points::read_holes;
use reentry_station::cell::Cell;
use reentry_station::station::{Accept, ReentryFile, StationFile, unix_now};
use reentry_station::workflow::Arm;
use reentry_station::workflow::run::check_configuration;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// How hole coordinates are written.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ModeArg {
    /// Nominal product coordinates under BASE_DATA[n], plus a program that sets BASE_DATA[n].
    Base,
    /// Every coordinate baked in the current robot base.
    Points,
}

/// Arguments of `krl`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The cell file (TOML).
    #[arg(long)]
    pub cell: PathBuf,
    /// station.json of the initial calibration (B_T_P).
    #[arg(long)]
    pub station: PathBuf,
    /// reentry.json of a compensation (ΔT·B_T_P); without it the calibrated B_T_P is used.
    #[arg(long)]
    pub correction: Option<PathBuf>,
    /// Holes CSV (name,x,y,z,i,j,k in {P}); default: the cell's compensation.work_holes.
    #[arg(long)]
    pub holes: Option<PathBuf>,
    /// Output directory (created if missing).
    #[arg(long)]
    pub out: PathBuf,
    /// base: {P} coordinates under BASE_DATA[n]; points: coordinates in the current base.
    #[arg(long, value_enum, default_value = "base")]
    pub mode: ModeArg,
    /// Use a compensation that `compensate --force` wrote past its plausibility check
    /// (reentry.json `forced`); refused without this flag.
    #[arg(long)]
    pub accept_forced: bool,
    /// Use a compensation older than the cell's `compensation.max_age_h`.
    #[arg(long)]
    pub accept_stale: bool,
    /// Print the result as JSON.
    #[arg(long)]
    pub json: bool,
    /// Station history (`--db`, `--no-history`).
    #[command(flatten)]
    pub history: crate::history_hook::HistoryArgs,
}

/// Positions differing by more than this (mm) or rotations by more than this (rad) mean
/// reentry.json was not computed from this station.json (the files carry ~1e-12).
const CONSISTENT_MM: f64 = 1e-6;
const CONSISTENT_RAD: f64 = 1e-9;

/// The product frame in the current base from the station (and correction) files.
pub fn product_in_base(station: &Path, correction: Option<&Path>) -> anyhow::Result<Transform> {
    let s = StationFile::load(station)?;
    let b_t_p = s.product_in_base(station)?;
    let Some(c) = correction else {
        return Ok(b_t_p);
    };
    let r = ReentryFile::load(c)?;
    let dt = r.correction(c)?;
    let given = r.product_in_base(c)?;
    let expect = dt * b_t_p;
    let dp = (given.translation.vector - expect.translation.vector).norm();
    let dr = (given.rotation.inverse() * expect.rotation).angle();
    if dp > CONSISTENT_MM || dr > CONSISTENT_RAD {
        bail!(
            "{}: product_in_base is not correction · product_in_base of {} (off by {dp:.3e} mm, {dr:.3e} rad): the files belong to different stations",
            c.display(),
            station.display()
        );
    }
    Ok(given)
}

/// Whether `file` is one of the files `krl` writes for `program` (case-insensitive, as
/// KRL names): `program.src|dat`, its `_base` and its `_mNNN` modules.
fn belongs_to(file: &str, program: &str) -> bool {
    let lower = file.to_ascii_lowercase();
    let Some(stem) = lower
        .strip_suffix(".src")
        .or_else(|| lower.strip_suffix(".dat"))
    else {
        return false;
    };
    let Some(rest) = stem.strip_prefix(&program.to_ascii_lowercase()) else {
        return false;
    };
    rest.is_empty()
        || rest == "_base"
        || rest
            .strip_prefix("_m")
            .is_some_and(|d| !d.is_empty() && d.bytes().all(|b| b.is_ascii_digit()))
}

/// A temporary file of an interrupted `krl` run for `program` (`.NAME.tmpPID`).
fn is_left_temp(file: &str, program: &str) -> bool {
    file.strip_prefix('.')
        .and_then(|f| f.rsplit_once(".tmp"))
        .is_some_and(|(name, pid)| {
            !pid.is_empty() && pid.bytes().all(|b| b.is_ascii_digit()) && belongs_to(name, program)
        })
}

/// Write `files` into `out` as the program's whole set, one writer at a time: the folder
/// is locked (a second `krl` into it is refused while one runs), temporary files a killed
/// run left are removed, and after the set is in place the program's files of an earlier
/// run that are not in it (modules, `_base`) are removed. Other programs' files stay.
fn write_set(out: &Path, program: &str, files: &[krl::render::KrlFile]) -> anyhow::Result<()> {
    reentry_station::fsutil::create_out_dir(out)?;
    let _lock = reentry_station::fsutil::lock_dir(out)?;
    let listing = || -> anyhow::Result<Vec<String>> {
        let mut names = Vec::new();
        for e in std::fs::read_dir(out).with_context(|| format!("listing {}", out.display()))? {
            let e = e.with_context(|| format!("listing {}", out.display()))?;
            if e.file_type().is_ok_and(|t| t.is_file()) {
                names.push(e.file_name().to_string_lossy().into_owned());
            }
        }
        Ok(names)
    };
    for name in listing()? {
        if is_left_temp(&name, program) {
            let p = out.join(&name);
            std::fs::remove_file(&p).with_context(|| format!("removing {}", p.display()))?;
        }
    }
    write_files(out, files)?;
    let new: std::collections::HashSet<&str> = files.iter().map(|f| f.name.as_str()).collect();
    for name in listing()? {
        if belongs_to(&name, program) && !new.contains(name.as_str()) {
            let p = out.join(&name);
            std::fs::remove_file(&p)
                .with_context(|| format!("removing {} of an earlier run", p.display()))?;
        }
    }
    Ok(())
}

/// Run `krl`.
pub fn run(a: Args) -> anyhow::Result<ExitCode> {
    let cell = Cell::load(&a.cell)?;
    let holes_path = a
        .holes
        .clone()
        .unwrap_or_else(|| cell.resolve(&cell.compensation.work_holes));
    let holes = read_holes(&holes_path)?;
    StationFile::load(&a.station)?.check_cell(&a.station, &cell.name)?;
    if let Some(c) = &a.correction {
        let accept = Accept::new(cell.compensation.max_age_h, a.accept_forced, a.accept_stale);
        ReentryFile::load(c)?.check_usable(c, &cell.name, unix_now(), &accept)?;
    }
    let frame = product_in_base(&a.station, a.correction.as_deref())?;
    // The programs drill in the home pose's configuration (PTP XHOME, then LINs keep it):
    // refused when the station was validated in another.
    let configuration = check_configuration(
        &StationFile::load(&a.station)?,
        &a.station,
        &Arm::of_cell(&cell)?,
    )?;
    let mode = match a.mode {
        ModeArg::Base => Mode::Base,
        ModeArg::Points => Mode::Points,
    };
    // A hole's error is the holes file's; a setting's is the cell file's.
    let files = render_drilling(&cell, &holes, &frame, mode).map_err(|e| {
        let whose = match &e {
            krl::render::KrlError::Setting { field, .. } if field != "holes" => a.cell.display(),
            _ => holes_path.display(),
        };
        anyhow::anyhow!("{whose}: {e}")
    })?;
    // Defence in depth: the independent checker reads every file back before any is written.
    check_files(&files).context("generated KRL failed the structural check")?;
    krl::render::load::check_program(&files.iter().collect::<Vec<_>>(), &[])?;
    // Opened after the checks, before writing: a refused run creates no database file.
    let mut history = crate::history_hook::History::open(&a.history, &a.station, &a.cell)?;
    write_set(&a.out, &cell.krl.program, &files)?;
    history.record(|h| {
        let rf = a.correction.as_deref().map(ReentryFile::load).transpose()?;
        let mut inputs = vec![("cell", a.cell.as_path()), ("station", a.station.as_path())];
        inputs.extend(a.correction.as_deref().map(|c| ("correction", c)));
        inputs.push(("holes", holes_path.as_path()));
        let outputs: Vec<(&str, &[u8])> = files
            .iter()
            .map(|f| (f.name.as_str(), f.contents.as_bytes()))
            .collect();
        let detail = serde_json::json!({"mode": mode.to_string(), "holes": holes.len()});
        let kind = reentry_history::Kind::Krl;
        Ok(vec![h.generated(
            kind,
            &inputs,
            &outputs,
            rf.as_ref(),
            detail,
        )?])
    })?;
    let names: Vec<&str> = files.iter().map(|f| f.name.as_str()).collect();
    let bytes: usize = files.iter().map(|f| f.contents.len()).sum();
    if a.json {
        let v = serde_json::json!({
            "mode": mode.to_string(),
            "holes": holes.len(),
            "out": a.out.display().to_string(),
            "files": names,
            "bytes": bytes,
            "configuration": configuration,
        });
        println!("{}", serde_json::to_string_pretty(&v)?);
    } else {
        println!(
            "{} holes, mode {mode}: {} files ({bytes} bytes) in {}",
            holes.len(),
            files.len(),
            a.out.display()
        );
        match configuration.validated {
            Some(_) => println!(
                "arm configuration Status {} (the home pose's), as validated in {}",
                configuration.status,
                a.station.display()
            ),
            None => println!(
                "arm configuration Status {} (the home pose's); {} does not record the validation's: check it was measured in this one",
                configuration.status,
                a.station.display()
            ),
        }
        if mode == Mode::Base {
            println!(
                "after every re-entry run {} (sets BASE_DATA[{}]), then {}",
                set_base_program(&cell.krl.program),
                cell.controller.base,
                cell.krl.program
            );
        }
    }
    Ok(ExitCode::SUCCESS)
}
