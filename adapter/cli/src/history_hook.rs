//! The station-history hook of the recording commands (`calibrate`, `compensate`,
//! `validate`, `krl`, `controller-files`, `stream`, `demo`): open the registry before
//! anything moves (an unreachable database is an error then, not after the work), and
//! record the stage once it succeeded, in one transaction. A stage that fails records
//! nothing. `--no-history` opts out.
//!
//! The database: `--db URL`, else the environment's `REENTRY_DB`, else
//! `sqlite://history.sqlite` next to the stage's station.json (see each command).
//!
//! The stage's result files are written by the stage itself before it is recorded; when
//! recording fails (a full disk, a lost server) the command exits 1 saying so, and the
//! result files stay written, whole (each is written atomically): see docs/history.md.

use anyhow::Context as _;
use reentry_history::capture::Context;
use reentry_history::{DbUrl, Record, Registry};
use reentry_station::cell::Cell;
use std::path::{Path, PathBuf};

/// The history flags of a recording command.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct HistoryArgs {
    /// Station history database: `sqlite://PATH` or `postgres://…` (a local socket:
    /// `?host=/socket/dir`). Default: env REENTRY_DB, else history.sqlite next to
    /// station.json.
    #[arg(long, value_name = "URL")]
    pub db: Option<String>,
    /// Record nothing in the station history.
    #[arg(long, conflicts_with = "db")]
    pub no_history: bool,
}

/// The database URL of `--db`, else `REENTRY_DB`, else `history.sqlite` in `dir`.
pub fn resolve_url(db: Option<&str>, dir: &Path) -> anyhow::Result<DbUrl> {
    let env = std::env::var("REENTRY_DB").ok().filter(|s| !s.is_empty());
    Ok(match db.map(str::to_string).or(env) {
        Some(u) => DbUrl::parse(&u)?,
        None => DbUrl::sqlite(dir.join("history.sqlite")),
    })
}

/// Open an existing history to read it: a missing SQLite file is an error (reading never
/// creates one).
pub fn open_to_read(url: &DbUrl) -> anyhow::Result<Box<dyn Registry>> {
    if let DbUrl::Sqlite { path, .. } = url
        && !path.is_file()
    {
        anyhow::bail!(
            "no station history at {} (--db URL to read another)",
            path.display()
        );
    }
    reentry_history::open(url).context("opening the station history")
}

/// The directory of `file` (`.` for a bare name).
pub fn dir_of(file: &Path) -> PathBuf {
    match file.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    }
}

/// An open history (or the opt-out).
pub struct History {
    open: Option<(Box<dyn Registry>, Context)>,
}

impl History {
    /// Open the history of the stage on `cell_path`, defaulting to history.sqlite next to
    /// `beside` (a file, usually station.json).
    pub fn open(args: &HistoryArgs, beside: &Path, cell_path: &Path) -> anyhow::Result<Self> {
        if args.no_history {
            return Ok(Self { open: None });
        }
        let cell = Cell::load(cell_path)?;
        let url = resolve_url(args.db.as_deref(), &dir_of(beside))?;
        let reg = reentry_history::open(&url)
            .context("opening the station history (--no-history to run without)")?;
        let ctx = Context::of_cell(&cell, cell_path, env!("CARGO_PKG_VERSION"))?;
        Ok(Self {
            open: Some((reg, ctx)),
        })
    }

    /// Record what `build` makes of the finished stage, in one transaction.
    pub fn record(
        &mut self,
        build: impl FnOnce(&Context) -> reentry_history::Result<Vec<Record>>,
    ) -> anyhow::Result<()> {
        let Some((reg, ctx)) = self.open.as_mut() else {
            return Ok(());
        };
        let records = build(ctx)?;
        reg.insert(&records).with_context(|| {
            format!(
                "the stage succeeded and its result files are written, but it is not recorded in {}",
                reg.describe()
            )
        })?;
        Ok(())
    }
}
