//! `reentry compensate --cell FILE --station station.json [--out reentry.json] [--force]
//! [--fresh] [--json]`: after a re-entry, scan the reference holes, solve ΔT with its
//! covariance and outlier report → reentry.json. A ΔT beyond the cell's plausibility limits
//! is refused (exit 1) unless `--force`, and so are readings that changed since the
//! calibration's rehearsal by more than noise (the hole that changed most is named). The
//! predicted error comes from the rehearsal (`prediction: "rehearsal"`) or, for a station
//! without one, from the fit alone (`"fit_only"`, optimistic).

use super::calibrate::{Bars, check_result_path, kuka, note_resume, print_tool, runtime};
use reentry_station::cell::Cell;
use reentry_station::station::{Prediction, ReentryFile, StationFile};
use reentry_station::workflow::run::{
    Devices, Instruments, Plausibility, StageOptions, journal_path, run_compensate,
};
use serde_json::json;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// Arguments of `compensate`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The cell file (TOML).
    #[arg(long)]
    pub cell: PathBuf,
    /// station.json of the initial calibration.
    #[arg(long)]
    pub station: PathBuf,
    /// Where to write reentry.json.
    #[arg(long, default_value = "reentry.json")]
    pub out: PathBuf,
    /// Accept a correction beyond the plausibility limits.
    #[arg(long)]
    pub force: bool,
    /// Discard the journal of an interrupted run instead of resuming it (pass it whenever
    /// the platform moved since; journals older than an hour are refused anyway).
    #[arg(long)]
    pub fresh: bool,
    /// Print the result as JSON on stdout.
    #[arg(long)]
    pub json: bool,
    /// Station history (`--db`, `--no-history`).
    #[command(flatten)]
    pub history: crate::history_hook::HistoryArgs,
}

/// Run `compensate`.
pub fn run(a: Args) -> anyhow::Result<ExitCode> {
    let cell = Cell::load(&a.cell)?;
    let opts = StageOptions {
        cell_file: a.cell.clone(),
        fresh: a.fresh,
    };
    // Checked before anything moves: the station belongs to this cell, and the result
    // can be written where asked.
    StationFile::load(&a.station)?.check_cell(&a.station, &cell.name)?;
    check_result_path(&a.out, "--out")?;
    // Opened after the checks: a refused stage creates no database file either.
    let mut history = crate::history_hook::History::open(&a.history, &a.station, &a.cell)?;
    note_resume(&journal_path(&a.out, "compensate"), a.fresh);
    let bars = Bars::new(a.json);
    let (c, tool) = runtime()?.block_on(async {
        let mut dev = Devices::connect(&cell, Instruments::SCANNER).await?;
        let c = run_compensate(
            &cell,
            &opts,
            &a.station,
            &a.out,
            Plausibility::overridden_if(a.force),
            &mut dev,
            &bars,
        )
        .await?;
        anyhow::Ok((c, dev.tool_report().cloned()))
    })?;
    history.record(|h| Ok(vec![h.compensation(&c.file, &a.out)?]))?;
    if a.json {
        let mut out = reentry_json(&c.file, &a.out);
        out["tool"] = serde_json::to_value(&tool)?;
        println!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        print_reentry(&c.file, &a.out);
        print_tool(tool.as_ref());
    }
    Ok(ExitCode::SUCCESS)
}

/// The summary of a compensation as JSON.
pub(crate) fn reentry_json(r: &ReentryFile, path: &Path) -> serde_json::Value {
    json!({
        "reentry": path.display().to_string(),
        "method": r.method,
        "correction": r.correction.kuka,
        "product_in_base": r.product_in_base.kuka,
        "rms_mm": r.rms_mm,
        "max_residual_mm": r.max_residual_mm,
        "sigma_mm": r.sigma_mm,
        "residuals": r.residuals,
        "removed": r.removed,
        "predicted_max_error_95_mm": r.predicted_max_error_95_mm,
        "prediction": r.prediction,
        "rehearsal_change_sigma_mm": r.rehearsal_change_sigma_mm,
        "forced": r.forced,
        "covariance": r.covariance,
        "validation": r.validation,
    })
}

/// The summary table of a compensation.
pub(crate) fn print_reentry(r: &ReentryFile, path: &Path) {
    println!("reentry.json        {}", path.display());
    println!("correction ΔT       {}", kuka(&r.correction.kuka));
    println!("product in base     {}", kuka(&r.product_in_base.kuka));
    println!(
        "fit                 method {}, rms {:.4} mm, max {:.4} mm, σ {:.4} mm",
        r.method, r.rms_mm, r.max_residual_mm, r.sigma_mm
    );
    for res in &r.residuals {
        println!(
            "  {:<17} {:.4} mm{}",
            res.name,
            res.residual_mm,
            if r.removed.contains(&res.name) {
                "  removed"
            } else if res.outlier {
                "  outlier"
            } else {
                ""
            }
        );
    }
    println!(
        "predicted error     ≤ {:.4} mm (95 %, worst work hole; {})",
        r.predicted_max_error_95_mm,
        match r.prediction {
            Prediction::Rehearsal => "from the rehearsal",
            Prediction::FitOnly =>
                "fit only: station.json has no rehearsal, the arm's error is not included",
        }
    );
    if let Some(s) = r.rehearsal_change_sigma_mm {
        println!("change since rehearsal σ {s:.4} mm per coordinate");
    }
    if r.forced {
        println!(
            "FORCED              past a refusal (plausibility limits or change since the rehearsal)"
        );
    }
}
