//! `reentry validate --cell FILE --station station.json [--correction reentry.json]
//! [--poses N] [--seed N] [--fresh] [--json]`: visit the station's validation holes with
//! the TCP and measure it with the tracker (paper eq. 22/23). With `--correction` the TCP
//! goes to ΔT·B_T_P·P_p and the result is also stored in reentry.json; without, to
//! B_T_P·P_p (the calibration's figure, or the uncompensated one after a re-entry).

use super::calibrate::{Bars, checked_poses, note_resume, print_tool, runtime, stats};
use reentry_station::cell::Cell;
use reentry_station::station::{Accept, ReentryFile, StationFile, unix_now};
use reentry_station::workflow::run::{
    Devices, Frames, Instruments, StageOptions, ValidateRun, journal_path, run_validate,
};
use serde_json::json;
use std::path::PathBuf;
use std::process::ExitCode;

/// Arguments of `validate`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The cell file (TOML).
    #[arg(long)]
    pub cell: PathBuf,
    /// station.json of the initial calibration.
    #[arg(long)]
    pub station: PathBuf,
    /// reentry.json of a compensation to apply (and to store the result in).
    #[arg(long)]
    pub correction: Option<PathBuf>,
    /// Validation poses (default: the cell's `calibration.validation_poses`).
    #[arg(long)]
    pub poses: Option<usize>,
    /// Seed of the validation poses (default: the cell's `calibration.validation_seed`).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Discard the journal of an interrupted run instead of resuming it.
    #[arg(long)]
    pub fresh: bool,
    /// Validate a compensation that `compensate --force` wrote past its plausibility
    /// check (reentry.json `forced`); refused without this flag.
    #[arg(long)]
    pub accept_forced: bool,
    /// Validate a compensation older than the cell's `compensation.max_age_h`.
    #[arg(long)]
    pub accept_stale: bool,
    /// Print the result as JSON on stdout.
    #[arg(long)]
    pub json: bool,
    /// Station history (`--db`, `--no-history`).
    #[command(flatten)]
    pub history: crate::history_hook::HistoryArgs,
}

/// Run `validate`.
pub fn run(a: Args) -> anyhow::Result<ExitCode> {
    let cell = Cell::load(&a.cell)?;
    let poses = checked_poses(&cell, a.poses, false)?;
    // One rule for every stage: the station and the correction belong to this cell, and
    // the correction is neither forced nor stale unless told.
    StationFile::load(&a.station)?.check_cell(&a.station, &cell.name)?;
    if let Some(c) = &a.correction {
        let accept = Accept::new(cell.compensation.max_age_h, a.accept_forced, a.accept_stale);
        ReentryFile::load(c)?.check_usable(c, &cell.name, unix_now(), &accept)?;
    }
    let seed = a.seed.unwrap_or(cell.calibration.validation_seed);
    let mut history = crate::history_hook::History::open(&a.history, &a.station, &a.cell)?;
    let opts = StageOptions {
        cell_file: a.cell.clone(),
        fresh: a.fresh,
    };
    let (frames, label, result) = match &a.correction {
        Some(p) => (Frames::Compensated(p.clone()), "compensated", p.clone()),
        None => (Frames::Station, "station", a.station.clone()),
    };
    note_resume(
        &journal_path(&result, &format!("validate-{label}")),
        a.fresh,
    );
    let bars = Bars::new(a.json);
    let (v, tool) = runtime()?.block_on(async {
        let mut dev = Devices::connect(&cell, Instruments::TRACKER).await?;
        let v = run_validate(
            &cell,
            &opts,
            &a.station,
            &ValidateRun {
                frames: &frames,
                label,
                poses,
                seed,
            },
            &mut dev,
            &bars,
        )
        .await?;
        anyhow::Ok((v, dev.tool_report().cloned()))
    })?;
    history.record(|h| {
        let rf = a.correction.as_deref().map(ReentryFile::load).transpose()?;
        let inputs = [("cell", a.cell.as_path()), ("station", a.station.as_path())];
        let stored = a.correction.as_deref();
        Ok(vec![h.validation(
            &v,
            label,
            rf.as_ref(),
            &inputs,
            stored,
        )?])
    })?;
    if a.json {
        let out = json!({
            "frames": label,
            "error_mm": v.error_mm,
            "errors_mm": v.errors_mm,
            "tool": tool,
        });
        println!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        println!(
            "validation ({label}) {} over {} poses",
            stats(&v.error_mm),
            v.errors_mm.len()
        );
        print_tool(tool.as_ref());
    }
    Ok(ExitCode::SUCCESS)
}
