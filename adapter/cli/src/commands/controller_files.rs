//! `reentry controller-files --cell FILE --out DIR [--adapter-ip IP] [--json]`: write the
//! files the controller needs — the EthernetKRL config and the KRL EKI server program, the
//! RSI Ethernet config and the KRL program that runs the drilling program under RSI.
//!
//! `--adapter-ip` is the adapter's address as the controller sees it (the RSI datagrams go
//! there); without it the host of the cell's `controller.rsi_listen` is used, which must
//! then be a concrete address.
//!
//! Refused before anything is written, as `stream` would refuse it: an RSI config that
//! cannot carry a correction and a `Stop` (no `RKorr.X..C`/`AK.A1..A6`, no `Stop`,
//! `ONLYSEND`), `PORT` 0 or no concrete `IP_NUMBER` (the cell's own values, such as an
//! EKI `BUFFSIZE` below the largest message, are refused when the cell is read). Without
//! `controller.rsi_controller` in the cell it suggests the line that names the
//! controller's address, so that `stream` answers only it.

use anyhow::Context;
use krl::render::{render_controller_files, rsi_config, write_files};
use reentry_station::cell::Cell;
use std::path::PathBuf;
use std::process::ExitCode;

/// Arguments of `controller-files`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The cell file (TOML).
    #[arg(long)]
    pub cell: PathBuf,
    /// Output directory (created if missing).
    #[arg(long)]
    pub out: PathBuf,
    /// The adapter's IP address as seen from the controller (RSI IP_NUMBER).
    #[arg(long)]
    pub adapter_ip: Option<String>,
    /// Print the result as JSON.
    #[arg(long)]
    pub json: bool,
    /// Station history (`--db`, `--no-history`; default history.sqlite next to the cell
    /// file).
    #[command(flatten)]
    pub history: crate::history_hook::HistoryArgs,
}

/// Run `controller-files`.
pub fn run(a: Args) -> anyhow::Result<ExitCode> {
    let cell = Cell::load(&a.cell)?;
    rsi_config(&cell, a.adapter_ip.as_deref())?
        .check_for_controller()
        .with_context(|| {
            let which = cell.controller.rsi_config.as_ref().map_or_else(
                || "the generated RSI config".to_string(),
                |p| cell.resolve(p).display().to_string(),
            );
            format!("{which}: refused (stream could not run it)")
        })?;
    let files = render_controller_files(&cell, a.adapter_ip.as_deref())?;
    // The RSI program calls the drilling program (`reentry krl`), linked on the controller.
    krl::render::load::check_each_program(&files, &[cell.krl.program.as_str()])?;
    let mut history = crate::history_hook::History::open(&a.history, &a.cell, &a.cell)?;
    write_files(&a.out, &files)?;
    history.record(|h| {
        let outputs: Vec<(&str, &[u8])> = files
            .iter()
            .map(|f| (f.name.as_str(), f.contents.as_bytes()))
            .collect();
        let kind = reentry_history::Kind::ControllerFiles;
        let detail = serde_json::json!({"adapter_ip": a.adapter_ip});
        Ok(vec![h.generated(
            kind,
            &[("cell", a.cell.as_path())],
            &outputs,
            None,
            detail,
        )?])
    })?;
    let names: Vec<&str> = files.iter().map(|f| f.name.as_str()).collect();
    let suggest = suggested_rsi_controller(&cell);
    if a.json {
        let mut v = serde_json::json!({ "out": a.out.display().to_string(), "files": names });
        if let Some(ip) = &suggest {
            v["suggested_cell"] = serde_json::json!({ "controller": { "rsi_controller": ip } });
        }
        println!("{}", serde_json::to_string_pretty(&v)?);
    } else {
        println!("{} files in {}:", files.len(), a.out.display());
        for n in names {
            println!("  {n}");
        }
        let context = krl::render::rsi_context::runtime_file(cell.controller.rsi);
        println!(
            "EthernetKRL config -> C:\\KRC\\ROBOTER\\Config\\User\\Common\\EthernetKRL\\; RSI config next to the context {context}; .src/.dat -> KRC:\\R1\\Program"
        );
        if let Some(ip) = &suggest {
            println!(
                "suggested cell lines (stream then answers only the controller's RSI datagrams):\n  [controller]\n  rsi_controller = \"{ip}\""
            );
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// Without `controller.rsi_controller`: the controller's IP (the host of
/// `controller.eki`, where its RSI datagrams come from; any source port).
fn suggested_rsi_controller(cell: &Cell) -> Option<String> {
    if cell.controller.rsi_controller.is_some() {
        return None;
    }
    let a = cell.controller.eki.parse::<std::net::SocketAddr>().ok()?;
    Some(a.ip().to_string())
}
