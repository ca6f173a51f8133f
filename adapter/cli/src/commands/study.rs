//! `reentry study [--cell FILE] [--trials N] [--seed S] [--threads T] [--out DIR] [--json]`:
//! the accuracy study of `reentry_fixtures::study` — N simulated re-entries of a cell (the
//! built-in one, or FILE with its data and its `[sim]` error budget; no `[sim]` is the
//! `paper` profile) run in-process (no sockets), each validated at 50 poses (eq. 22/23),
//! for no compensation, the paper's fit and the methods of `study::Method`, with and
//! without a gross scanner outlier, with 3/4/6/10 reference holes. Prints the paper's
//! table beside each method's (or JSON), writes `study.csv` (one line per trial and
//! variant) and two SVG plots into DIR.

use anyhow::Context;
use reentry_fixtures::study::{
    self, Method, MethodSummary, OURS, Row, Setup, Spread, StudyConfig, paper_figures,
};
use reentry_fixtures::truth::SimConfig;
use reentry_station::cell::Cell;
use reentry_station::fsutil::write_atomic;
use serde_json::{Value, json};
use std::path::PathBuf;
use std::process::ExitCode;

/// Arguments of `study`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The cell file (its data files and its `[sim]` budget); the built-in cell if absent.
    #[arg(long)]
    pub cell: Option<PathBuf>,
    /// Number of simulated re-entries (each a new station: arm, placements, calibration).
    #[arg(long, default_value_t = 1000)]
    pub trials: usize,
    /// Study seed (the same seed gives the same study).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Worker threads (the result does not depend on it).
    #[arg(long, default_value_t = 2)]
    pub threads: usize,
    /// Directory for study.csv and the SVG plots.
    #[arg(long, default_value = "study-out")]
    pub out: PathBuf,
    /// Print the result as JSON on stdout.
    #[arg(long)]
    pub json: bool,
}

fn spread_json(s: &Spread) -> Value {
    json!({"mean": s.mean, "p95": s.p95, "max": s.max})
}

fn row_json(r: &Row) -> Value {
    json!({
        "method": r.variant.method.name(),
        "holes": r.variant.holes,
        "outlier": r.variant.outlier,
        "mean_error_mm": spread_json(&r.mean_error_mm),
        "max_error_mm": spread_json(&r.max_error_mm),
        "refused": r.refused,
        "coverage_95": r.coverage.map(|c| c.fraction()),
        "coverage_95_new_holes": r.coverage_new_holes.map(|c| c.fraction()),
    })
}

/// The paper's figure to print beside a row, if it has one.
fn paper_beside(r: &Row) -> &'static str {
    match (r.variant.method, r.variant.holes, r.variant.outlier) {
        (Method::None, _, _) => "max 2.4154",
        (_, 6, false) => "mean 0.3326, max 0.4366",
        _ => "",
    }
}

/// `--threads` capped at the machine's CPU count (at least 1); a cap is reported on stderr.
fn capped_threads(asked: usize) -> usize {
    let cpus = std::thread::available_parallelism().map_or(1, std::num::NonZeroUsize::get);
    if asked > cpus {
        eprintln!("--threads {asked}: this machine has {cpus} CPUs, using {cpus} threads");
    }
    asked.clamp(1, cpus)
}

fn summary_json(s: &MethodSummary) -> Value {
    json!({
        "method": s.method.name(),
        "initial_mean_mm": s.initial_mean_mm,
        "initial_max_mm": s.initial_max_mm,
        "uncompensated_max_mm": s.uncompensated_max_mm,
        "compensated_mean_mm": s.compensated_mean_mm,
        "compensated_max_mm": s.compensated_max_mm,
        "refused": s.refused,
        "coverage_95_new_holes": s.coverage_new_holes.map(|c| c.fraction()),
    })
}

/// The per-method figures: `paper`, `ours` (the default method) and every other.
fn methods_json(s: &study::Tables) -> Value {
    let mut m = serde_json::Map::new();
    m.insert("paper".into(), summary_json(&s.summary(Method::Paper)));
    m.insert("ours".into(), summary_json(&s.summary(OURS)));
    for k in Method::COMPENSATING {
        if k != Method::Paper {
            m.insert(k.name().into(), summary_json(&s.summary(k)));
        }
    }
    Value::Object(m)
}

/// The study's setup and error budget: the cell file's, or the built-in cell's.
fn setup_of(cell: Option<&PathBuf>) -> anyhow::Result<(Setup, SimConfig)> {
    let (cell, name) = match cell {
        Some(path) => (Cell::load(path)?, path.display().to_string()),
        None => (
            reentry_fixtures::panel::builtin_cell()?,
            "the built-in cell".to_string(),
        ),
    };
    let sim = SimConfig::from_cell(&cell).with_context(|| format!("{name}: [sim]"))?;
    Ok((Setup::of_cell(cell)?, sim))
}

/// Run `study`.
pub fn run(a: Args) -> anyhow::Result<ExitCode> {
    if a.trials == 0 {
        anyhow::bail!("--trials must be at least 1");
    }
    let (setup, sim) = setup_of(a.cell.as_ref())?;
    let config = StudyConfig {
        trials: a.trials,
        seed: a.seed,
        threads: capped_threads(a.threads),
        sim,
        ..StudyConfig::default()
    };
    let started = std::time::Instant::now();
    let s = study::run_on(&setup, &config)?;
    let elapsed = started.elapsed().as_secs_f64();
    std::fs::create_dir_all(&a.out)?;
    write_atomic(&a.out.join("study.csv"), s.to_csv().as_bytes())?;
    for (name, svg) in s.plots() {
        write_atomic(&a.out.join(name), svg.as_bytes())?;
    }
    let tables = s.tables();
    if a.json {
        let v = study_json(&tables, &config, elapsed);
        println!("{}", serde_json::to_string_pretty(&v)?);
        return Ok(ExitCode::SUCCESS);
    }
    println!(
        "reentry study: {} trials (seed {}), profile {}, 50 validation poses each, {:.1} s; mm; per-trial mean and max error, their mean / p95 / max over the trials",
        a.trials,
        a.seed,
        sim.profile.name(),
        elapsed
    );
    print_paper_table(&tables);
    print_rows(&tables);
    print_coverage(&tables);
    println!(
        "wrote {}/study.csv, errors_trial1.svg, max_error_by_trial.svg",
        a.out.display()
    );
    Ok(ExitCode::SUCCESS)
}

/// The study as `--json` prints it.
fn study_json(s: &study::Tables, config: &StudyConfig, elapsed: f64) -> Value {
    let rows = &s.rows;
    let (cal_mean, cal_max) = s.calibration;
    let cov = s.coverage();
    let cov_new = s.coverage_new_holes();
    json!({
        "profile": config.sim.profile.name(),
        "ours": OURS.name(),
        "methods": methods_json(s),
        "trials": config.trials,
        "seed": config.seed,
        "validation_poses": config.validation_poses,
        "coverage_95": cov.fraction(),
        "coverage": {"covered": cov.covered, "points": cov.n, "binomial_sd": cov.binomial_sd(0.95)},
        "coverage_95_new_holes": cov_new.fraction(),
        "coverage_new_holes": {"covered": cov_new.covered, "points": cov_new.n, "binomial_sd": cov_new.binomial_sd(0.95)},
        "calibration": {"mean_error_mm": spread_json(&cal_mean), "max_error_mm": spread_json(&cal_max)},
        "paper": {
            "calibration_mean_mm": paper_figures::CALIBRATION_MEAN,
            "calibration_max_mm": paper_figures::CALIBRATION_MAX,
            "before_max_mm": paper_figures::BEFORE_MAX,
            "after_mean_mm": paper_figures::AFTER_MEAN,
            "after_max_mm": paper_figures::AFTER_MAX,
        },
        "rows": rows.iter().map(row_json).collect::<Vec<_>>(),
        "seconds": elapsed,
    })
}

/// The table of every variant: the calibration, then one line per row with the paper's
/// figure beside it.
fn print_rows(s: &study::Tables) {
    let rows = &s.rows;
    let (cal_mean, cal_max) = s.calibration;
    println!(
        "{:<12} {:>5} {:>7} | {:>6} {:>6} {:>6} | {:>6} {:>6} {:>6} | {:>7} {:>8} | paper",
        "method",
        "holes",
        "outlier",
        "mean",
        "p95",
        "max",
        "mean",
        "p95",
        "max",
        "refused",
        "cover95"
    );
    println!(
        "{:<12} {:>5} {:>7} | {:^20} | {:^20} |",
        "", "", "", "per-trial mean", "per-trial max"
    );
    let line = |name: &str,
                holes: String,
                outlier: &str,
                m: &Spread,
                x: &Spread,
                refused: String,
                cov: String,
                paper: &str| {
        println!(
            "{name:<12} {holes:>5} {outlier:>7} | {:>6.3} {:>6.3} {:>6.3} | {:>6.3} {:>6.3} {:>6.3} | {refused:>7} {cov:>8} | {paper}",
            m.mean, m.p95, m.max, x.mean, x.p95, x.max
        )
    };
    line(
        "calibration",
        "-".into(),
        "-",
        &cal_mean,
        &cal_max,
        "-".into(),
        "".into(),
        "mean 0.2779, max 0.3905",
    );
    for r in rows {
        line(
            r.variant.method.name(),
            r.variant.holes.to_string(),
            if r.variant.outlier { "yes" } else { "no" },
            &r.mean_error_mm,
            &r.max_error_mm,
            r.refused.to_string(),
            r.coverage
                .map_or(String::new(), |c| format!("{:.1}%", 100.0 * c.fraction())),
            paper_beside(r),
        );
    }
}

/// The coverage of the predicted 95 % error, at the validation poses and at fresh holes.
fn print_coverage(s: &study::Tables) {
    let cov = s.coverage();
    let cov_new = s.coverage_new_holes();
    println!(
        "coverage of the predicted 95 % error (all 'ours' rows): {:.2} % of {} points (binomial sd {:.2} %)",
        100.0 * cov.fraction(),
        cov.n,
        100.0 * cov.binomial_sd(0.95)
    );
    println!(
        "  at the validation poses (in sample: their eq. 22 errors set the prediction); at {} fresh holes the calibration never measured (out of sample, true drilling error): {:.2} %",
        cov_new.n,
        100.0 * cov_new.fraction(),
    );
}

/// The paper's table beside the paper's method and ours in this budget (means over the
/// trials of the per-trial mean and max).
fn print_paper_table(s: &study::Tables) {
    let p = s.summary(Method::Paper);
    let o = s.summary(OURS);
    println!(
        "{:<28} {:>8} {:>14} {:>14}",
        "mm (means over trials)",
        "paper",
        "paper's method",
        format!("ours ({})", OURS.name())
    );
    let line = |what: &str, paper: f64, a: f64, b: f64| {
        println!("{what:<28} {paper:>8.4} {a:>14.4} {b:>14.4}");
    };
    line(
        "initial calibration mean",
        paper_figures::CALIBRATION_MEAN,
        p.initial_mean_mm,
        o.initial_mean_mm,
    );
    line(
        "initial calibration max",
        paper_figures::CALIBRATION_MAX,
        p.initial_max_mm,
        o.initial_max_mm,
    );
    line(
        "uncompensated max",
        paper_figures::BEFORE_MAX,
        p.uncompensated_max_mm,
        o.uncompensated_max_mm,
    );
    line(
        "compensated mean",
        paper_figures::AFTER_MEAN,
        p.compensated_mean_mm,
        o.compensated_mean_mm,
    );
    line(
        "compensated max",
        paper_figures::AFTER_MAX,
        p.compensated_max_mm,
        o.compensated_max_mm,
    );
    println!();
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[test]
    fn parses_with_defaults() {
        let cli = crate::commands::Cli::try_parse_from(["reentry", "study", "--json"]);
        match cli.map(|c| c.command) {
            Ok(crate::commands::Command::Study(a)) => {
                assert_eq!((a.trials, a.seed, a.threads, a.json), (1000, 1, 2, true));
            }
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn json_rows_carry_the_contract_keys() -> anyhow::Result<()> {
        let s = study::run(&StudyConfig {
            trials: 2,
            seed: 5,
            threads: 1,
            validation_poses: 50,
            sim: SimConfig::paper(1),
        })?;
        let rows: Vec<Value> = s.rows().iter().map(row_json).collect();
        assert_eq!(rows.len(), study::VARIANTS.len());
        for r in &rows {
            assert!(
                ["none", "paper", "cad", "differential", "tracked"]
                    .contains(&r["method"].as_str().unwrap_or(""))
            );
            assert!(r["holes"].is_u64() && r["outlier"].is_boolean());
            for k in ["mean_error_mm", "max_error_mm"] {
                for f in ["mean", "p95", "max"] {
                    assert!(r[k][f].is_f64(), "{r}");
                }
            }
        }
        assert_eq!(rows[0]["method"], "none");
        assert!(rows[3]["coverage_95"].is_f64());
        assert!(rows[1]["coverage_95"].is_null());
        Ok(())
    }
}
