//! `reentry demo [--seed N] [--out DIR] [--json]`: the whole station workflow against the
//! built-in mock cell, in-process on loopback sockets: calibrate (with the initial
//! validation, paper eq. 22) → platform re-entry → validation without compensation →
//! compensate → validation with compensation (eq. 23). Writes the built-in cell's files,
//! station.json, reentry.json, the journals, two SVG plots (like the paper's Fig. 3 and
//! Fig. 5) and the KRL drilling programs (`DIR/krl`) into DIR, and prints a table of three
//! columns — the paper's published figures, the paper's method on this run (its plain SVD
//! fit of the same scans, validated at the same poses) and ours (the cell's
//! `compensation.method`, default `tracked`) — and the error of the estimated ΔT against
//! the simulation's truth. Then it runs
//! its own drilling programs (mode `base` with the set-base program, and mode `points`)
//! in the KRL interpreter on the simulated true arm (`reentry_fixtures::krl_host`) and
//! reports where the true TCP drilled against the true holes (`krl_executed_error_mm`),
//! beside the bound the compensation promises: the station's measured accuracy (eq. 22
//! max) plus the predicted 95 % error of ΔT at the work holes.
//!
//! `--seed` seeds the simulated cell (its kinematic errors, placements and noise) and the
//! re-entry; the validation poses are the cell's (`calibration.validation_seed`).

use super::calibrate::{Bars, runtime};
use anyhow::Context;
use krl::render::{self, Mode};
use reentry_fixtures::demo::{Sequence, reentry_seed, station_sequence};
use reentry_fixtures::krl_host::{DrillOptions, DrillReport, MeanMax, run_drilling, sources_of};
use reentry_fixtures::mock::{EkiEndpoint, MockOptions};
use reentry_fixtures::panel;
use reentry_fixtures::truth::{SimConfig, Truth};
use reentry_history::Record;
use reentry_history::capture::Context as HistoryContext;
use reentry_kinematics::frames::Transform;
use reentry_metrology::points::read_holes;
use reentry_station::cell::{Cell, CompensationMethod};
use reentry_station::plot::{PALETTE, Plot, RefLine, Series};
use reentry_station::station::{Prediction, ReentryFile, Stats, Validation};
use reentry_station::workflow::run::ToolReport;
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

/// The paper's figures (Shi, Li, Tian 2022).
const PAPER_INITIAL: Stats = Stats {
    mean: 0.2779,
    max: 0.3905,
};
const PAPER_UNCOMPENSATED_MAX: f64 = 2.4154;
const PAPER_COMPENSATED: Stats = Stats {
    mean: 0.3326,
    max: 0.4366,
};

/// Arguments of `demo`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The cell file to run on (its data and its `[sim]` budget); else the built-in cell,
    /// written into DIR/cell.
    #[arg(long)]
    pub cell: Option<PathBuf>,
    /// Seed of the simulated cell and of the re-entry.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Output directory.
    #[arg(long, default_value = "out/demo")]
    pub out: PathBuf,
    /// Print the figures as JSON on stdout.
    #[arg(long)]
    pub json: bool,
    /// The mock's EKI endpoint: `krl` runs the generated KRL command server
    /// (`reentry controller-files`) in the interpreter, as the real controller would;
    /// `rust` is the hand-written server (the one fault-injection tests use).
    #[arg(long, value_enum, default_value_t = Endpoint::Krl)]
    pub eki: Endpoint,
    /// Station history (`--db`, `--no-history`; default DIR/history.sqlite).
    #[command(flatten)]
    pub history: crate::history_hook::HistoryArgs,
}

/// Which EKI server the demo's mock runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Endpoint {
    /// The generated KRL server program, interpreted.
    Krl,
    /// The hand-written Rust server.
    Rust,
}

/// Error of the estimated ΔT against the truth.
#[derive(Debug, Clone, Copy, Serialize)]
struct CorrectionError {
    translation_mm: f64,
    rotation_deg: f64,
}

/// The demo's own drilling programs executed on the simulated cell: true TCP against
/// true hole over the work holes, per mode.
#[derive(Debug, Clone, Copy, Serialize)]
struct KrlExecuted {
    base: MeanMax,
    points: MeanMax,
}

/// The paper's five figures for one method (the study's `methods` keys).
#[derive(Debug, Clone, Copy, Serialize)]
struct MethodFigures {
    initial_mean_mm: f64,
    initial_max_mm: f64,
    uncompensated_max_mm: f64,
    compensated_mean_mm: f64,
    compensated_max_mm: f64,
}

/// The published figures (Shi, Li, Tian 2022).
const PAPER_PUBLISHED: MethodFigures = MethodFigures {
    initial_mean_mm: PAPER_INITIAL.mean,
    initial_max_mm: PAPER_INITIAL.max,
    uncompensated_max_mm: PAPER_UNCOMPENSATED_MAX,
    compensated_mean_mm: PAPER_COMPENSATED.mean,
    compensated_max_mm: PAPER_COMPENSATED.max,
};

/// What `--json` prints.
#[derive(Debug, Serialize)]
struct Summary {
    seed: u64,
    /// The method of this run (the station's, `compensation.method`; default `tracked`):
    /// the `compensated_error_mm` below are its.
    ours: reentry_station::cell::CompensationMethod,
    /// The published figures.
    paper_published: MethodFigures,
    /// This run's figures per method: `paper` (the paper's plain SVD fit of the same
    /// scans, validated at the same poses; absent when it refused) and `ours`' name.
    methods: std::collections::BTreeMap<String, MethodFigures>,
    initial_error_mm: Stats,
    uncompensated_error_mm: Stats,
    compensated_error_mm: Stats,
    correction_error: CorrectionError,
    correction_error_vs_station: CorrectionError,
    /// Largest predicted 95 % error of a drilled hole over the work holes (reentry.json).
    predicted_max_error_95_mm: f64,
    /// What it stands on: `rehearsal` (the honest figure) or `fit_only`.
    prediction: Prediction,
    krl_executed_error_mm: KrlExecuted,
    /// The accuracy the compensation promises for a drilled hole: the station's measured
    /// absolute accuracy (eq. 22 max) plus the 95 % error of ΔT at the work holes.
    krl_executed_bound_mm: f64,
    /// The report page (`reentry report`).
    report: String,
    validation_poses: usize,
    /// The controller's tool against the cell's: checked (the mock has the cell's tool),
    /// never written.
    tool: Option<ToolReport>,
    wall_time_s: f64,
    out: String,
}

/// Run `demo`.
pub fn run(a: Args) -> anyhow::Result<ExitCode> {
    let (summary, truth) = execute(&a)?;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&summary)?);
    } else {
        print_table(&summary, &truth.correction());
    }
    Ok(ExitCode::SUCCESS)
}

/// The demo's work: everything but the printing. Returns the figures and the truth as it
/// stands after the re-entry.
fn execute(a: &Args) -> anyhow::Result<(Summary, Truth)> {
    let t0 = Instant::now();
    let out = a.out.clone();
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    let cell_path = match &a.cell {
        Some(p) => p.clone(),
        None => write_cell(&out.join("cell"))?,
    };
    let mut cell = Cell::load(&cell_path)?;
    let station_path = out.join("station.json");
    let mut history = crate::history_hook::History::open(&a.history, &station_path, &cell_path)?;
    let mut sim = SimConfig::from_cell(&cell).context("the built-in cell's [sim] table")?;
    sim.seed = a.seed;
    let reentry_path = out.join("reentry.json");
    let poses = cell.calibration.validation_poses;
    let bars = Bars::new(a.json);
    let rt = runtime()?;
    let options = mock_options(a.eki);
    let seq = Sequence::of_demo(&cell, &cell_path, &station_path, &reentry_path, a.seed);
    let run = rt.block_on(station_sequence(&mut cell, &sim, options, &seq, &bars))?;
    let initial = run
        .station
        .validation
        .context("the calibration ran no validation")?;
    let (before, after, comp, truth) = (
        run.uncompensated,
        run.compensated,
        run.compensation,
        run.truth,
    );
    let ours = comp.file.method;
    let methods = methods_of(ours, &initial, &before, &after, run.paper.as_ref());
    let dt = comp.correction;
    let b_t_p = b_t_p_of(&station_path)?;
    // What this calibration needs: the true product in the current base, relative to the
    // calibrated B_T_P (ΔT also absorbs the calibration's own error).
    let needed = truth.product_in_current_base() * b_t_p.inverse();
    let correction_error = error_of(&dt, &truth.correction());
    let needed_error = error_of(&dt, &needed);
    write_plots(&out, &initial, &before, &after)?;
    let report = super::report::demo_report(&out, &cell_path, a.seed, &before)?;
    let product_in_base = dt * b_t_p;
    let krl_files = write_krl(&cell, &out, &product_in_base)?;
    let records = DemoRecords {
        seed: a.seed,
        cell_path: &cell_path,
        station_path: &station_path,
        reentry_path: &reentry_path,
        before: &before,
        after: &after,
        reentry: &comp.file,
        krl_files: &krl_files,
    };
    history.record(|h| records.build(h))?;
    let krl_executed = KrlExecuted {
        base: execute_krl(&cell, &truth, &product_in_base, Mode::Base)?.error_mm,
        points: execute_krl(&cell, &truth, &product_in_base, Mode::Points)?.error_mm,
    };
    let summary = Summary {
        seed: a.seed,
        ours,
        paper_published: PAPER_PUBLISHED,
        methods,
        initial_error_mm: initial.error_mm,
        uncompensated_error_mm: before.error_mm,
        compensated_error_mm: after.error_mm,
        correction_error,
        correction_error_vs_station: needed_error,
        predicted_max_error_95_mm: comp.file.predicted_max_error_95_mm,
        prediction: comp.file.prediction,
        krl_executed_error_mm: krl_executed,
        krl_executed_bound_mm: initial.error_mm.max + comp.fit_max_error_95_mm,
        report: report.display().to_string(),
        validation_poses: poses,
        tool: run.tool,
        wall_time_s: t0.elapsed().as_secs_f64(),
        out: out.display().to_string(),
    };
    Ok((summary, truth))
}

/// The mock's options for the chosen EKI endpoint.
fn mock_options(eki: Endpoint) -> MockOptions {
    MockOptions {
        eki_endpoint: match eki {
            Endpoint::Krl => EkiEndpoint::Krl,
            Endpoint::Rust => EkiEndpoint::Rust,
        },
        ..MockOptions::default()
    }
}

/// This run's figures per method: `ours` (validated `after`) and, when it did not refuse,
/// the paper's plain fit (validated as `paper` holds).
fn methods_of(
    ours: CompensationMethod,
    initial: &Validation,
    before: &Validation,
    after: &Validation,
    paper: Option<&(Transform, Validation)>,
) -> BTreeMap<String, MethodFigures> {
    let figures = |v: &Validation| MethodFigures {
        initial_mean_mm: initial.error_mm.mean,
        initial_max_mm: initial.error_mm.max,
        uncompensated_max_mm: before.error_mm.max,
        compensated_mean_mm: v.error_mm.mean,
        compensated_max_mm: v.error_mm.max,
    };
    let mut methods = BTreeMap::new();
    methods.insert(ours.as_str().to_string(), figures(after));
    if let Some((_, v)) = paper {
        methods.insert("paper".to_string(), figures(v));
    }
    methods
}

/// What the demo records in the station history.
struct DemoRecords<'a> {
    seed: u64,
    cell_path: &'a Path,
    station_path: &'a Path,
    reentry_path: &'a Path,
    before: &'a Validation,
    after: &'a Validation,
    reentry: &'a ReentryFile,
    krl_files: &'a [render::KrlFile],
}

impl DemoRecords<'_> {
    /// The records: the calibration, the validation without compensation, the
    /// compensation, the validation with it, the KRL programs.
    fn build(&self, h: &HistoryContext) -> reentry_history::Result<Vec<Record>> {
        let (cell_path, station_path, reentry_path) =
            (self.cell_path, self.station_path, self.reentry_path);
        let station = reentry_station::station::StationFile::load(station_path)?;
        let rf = reentry_station::station::ReentryFile::load(reentry_path)?;
        let inputs = [("cell", cell_path), ("station", station_path)];
        let outputs: Vec<(&str, &[u8])> = self
            .krl_files
            .iter()
            .map(|f| (f.name.as_str(), f.contents.as_bytes()))
            .collect();
        let detail = serde_json::json!({"mode": "base", "demo_seed": self.seed});
        let krl_kind = reentry_history::Kind::Krl;
        Ok(vec![
            h.calibration(&station, station_path)?,
            h.validation(self.before, "uncompensated", None, &inputs, None)?,
            h.compensation(self.reentry, reentry_path)?,
            h.validation(
                self.after,
                "compensated",
                Some(&rf),
                &inputs,
                Some(reentry_path),
            )?,
            h.generated(krl_kind, &inputs, &outputs, Some(&rf), detail)?,
        ])
    }
}

/// Render the drilling program of the work holes for `product_in_base` in `mode` and run
/// it (with its set-base program in mode `base`) on the simulated cell of `truth`.
fn execute_krl(
    cell: &Cell,
    truth: &Truth,
    product_in_base: &Transform,
    mode: Mode,
) -> anyhow::Result<DrillReport> {
    let holes = read_holes(&cell.resolve(&cell.compensation.work_holes))?;
    let files = render::render_drilling(cell, &holes, product_in_base, mode)
        .map_err(reentry_metrology::Error::from)?;
    Ok(run_drilling(
        &sources_of(&files),
        &cell.krl.program,
        cell,
        truth,
        &holes,
        &DrillOptions::default(),
    )?)
}

/// Difference of two corrections: of the translation vectors (mm) and the angle of the
/// relative rotation (degrees).
fn error_of(est: &Transform, truth: &Transform) -> CorrectionError {
    CorrectionError {
        translation_mm: (est.translation.vector - truth.translation.vector).norm(),
        rotation_deg: (est.rotation * truth.rotation.inverse())
            .angle()
            .to_degrees(),
    }
}

/// Write the built-in cell's files into `dir`; returns the cell file's path.
fn write_cell(dir: &Path) -> anyhow::Result<PathBuf> {
    Ok(panel::write_cell_files(dir)?)
}

fn write_plots(
    out: &Path,
    initial: &Validation,
    before: &Validation,
    after: &Validation,
) -> anyhow::Result<()> {
    let line = |label: &str, value: f64, colour: &str| RefLine {
        label: label.into(),
        value,
        colour: colour.into(),
    };
    let fig3 = Plot {
        title: "Initial calibration: error per validation pose (eq. 22)".into(),
        x_label: "validation pose".into(),
        y_label: "error (mm)".into(),
        series: vec![Series {
            label: format!(
                "ours (mean {:.3}, max {:.3})",
                initial.error_mm.mean, initial.error_mm.max
            ),
            values: initial.errors_mm.clone(),
            colour: PALETTE[0].into(),
        }],
        lines: vec![
            line("paper mean 0.2779", PAPER_INITIAL.mean, "#888888"),
            line("paper max 0.3905", PAPER_INITIAL.max, "#444444"),
        ],
    };
    let fig5 = Plot {
        title: "After re-entry: error per validation pose (eq. 23)".into(),
        x_label: "validation pose".into(),
        y_label: "error (mm)".into(),
        series: vec![
            Series {
                label: format!("before compensation (max {:.3})", before.error_mm.max),
                values: before.errors_mm.clone(),
                colour: PALETTE[1].into(),
            },
            Series {
                label: format!("after compensation (max {:.3})", after.error_mm.max),
                values: after.errors_mm.clone(),
                colour: PALETTE[0].into(),
            },
        ],
        lines: vec![
            line(
                "paper before max 2.4154",
                PAPER_UNCOMPENSATED_MAX,
                "#d69a9a",
            ),
            line("paper after max 0.4366", PAPER_COMPENSATED.max, "#444444"),
        ],
    };
    reentry_station::fsutil::write_atomic(&out.join("fig3_initial.svg"), fig3.to_svg().as_bytes())?;
    reentry_station::fsutil::write_atomic(
        &out.join("fig5_compensation.svg"),
        fig5.to_svg().as_bytes(),
    )?;
    Ok(())
}

fn b_t_p_of(station: &Path) -> anyhow::Result<Transform> {
    let s = reentry_station::station::StationFile::load(station)?;
    Ok(s.product_in_base(station)?)
}

/// The drilling programs for the current base in `DIR/krl` (mode `base`: the holes stay
/// in {P}, `drill_base.src` sets BASE_DATA to ΔT·B_T_P).
fn write_krl(
    cell: &Cell,
    out: &Path,
    product_in_base: &Transform,
) -> anyhow::Result<Vec<render::KrlFile>> {
    let holes = read_holes(&cell.resolve(&cell.compensation.work_holes))?;
    let files = render::render_drilling(cell, &holes, product_in_base, Mode::Base)
        .map_err(reentry_metrology::Error::from)?;
    render::write_files(&out.join("krl"), &files)?;
    Ok(files)
}

/// The demo's table: the three columns per method, this run's own figures, then where
/// its results are.
fn print_table(s: &Summary, truth_dt: &Transform) {
    print_methods(s);
    println!();
    print_run(s);
    print_footer(s, truth_dt);
}

/// The paper's five figures: published, the paper's method on this run, and ours.
fn print_methods(s: &Summary) {
    let ours = s.ours.as_str();
    let paper_here = s.methods.get("paper");
    let ours_here = s.methods.get(ours);
    let cell = |v: Option<f64>| v.map_or_else(|| "—".to_string(), |v| format!("{v:.4}"));
    let row3 = |what: &str, f: &dyn Fn(&MethodFigures) -> f64| {
        println!(
            "{what:<42} {:>10} {:>16} {:>16}",
            cell(Some(f(&PAPER_PUBLISHED))),
            cell(paper_here.map(f)),
            cell(ours_here.map(f))
        );
    };
    println!(
        "{:<42} {:>10} {:>16} {:>16}",
        format!("seed {} (mm)", s.seed),
        "paper",
        "paper's method",
        format!("ours ({ours})")
    );
    row3("initial calibration error mean", &|m| m.initial_mean_mm);
    row3("initial calibration error max", &|m| m.initial_max_mm);
    row3("before compensation max", &|m| m.uncompensated_max_mm);
    row3("after compensation mean", &|m| m.compensated_mean_mm);
    row3("after compensation max", &|m| m.compensated_max_mm);
}

/// Ours on this run: the prediction, the executed KRL and the error of ΔT.
fn print_run(s: &Summary) {
    let ours = s.ours.as_str();
    let row = |what: &str, paper: Option<f64>, ours: f64| {
        let p = paper.map_or_else(|| "—".to_string(), |v| format!("{v:.4}"));
        println!("{what:<42} {p:>10} {ours:>12.4}");
    };
    println!(
        "{:<42} {:>10} {:>12}",
        format!("ours ({ours})"),
        "paper",
        "this run"
    );
    row(
        "before compensation mean (mm)",
        None,
        s.uncompensated_error_mm.mean,
    );
    row(
        match s.prediction {
            Prediction::Rehearsal => "predicted max 95 % error, rehearsal (mm)",
            Prediction::FitOnly => "predicted max 95 % error, fit only (mm)",
        },
        None,
        s.predicted_max_error_95_mm,
    );
    for (mode, m) in [
        ("base", &s.krl_executed_error_mm.base),
        ("points", &s.krl_executed_error_mm.points),
    ] {
        row(
            &format!("KRL executed ({mode} mode) mean (mm)"),
            None,
            m.mean,
        );
        row(&format!("KRL executed ({mode} mode) max (mm)"), None, m.max);
    }
    row(
        "KRL bound: eq. 22 max + predicted (mm)",
        None,
        s.krl_executed_bound_mm,
    );
    row(
        "ΔT error vs truth, translation (mm)",
        None,
        s.correction_error.translation_mm,
    );
    row(
        "ΔT error vs truth, rotation (deg)",
        None,
        s.correction_error.rotation_deg,
    );
    row(
        "ΔT error vs station's need, transl. (mm)",
        None,
        s.correction_error_vs_station.translation_mm,
    );
    row(
        "ΔT error vs station's need, rot. (deg)",
        None,
        s.correction_error_vs_station.rotation_deg,
    );
}

/// The true ΔT, the tool check, and where the results and the report are.
fn print_footer(s: &Summary, truth_dt: &Transform) {
    let t = truth_dt.translation.vector;
    println!(
        "true re-entry ΔT: {:.3} mm ({:.3}, {:.3}, {:.3}), {:.4}°",
        t.norm(),
        t.x,
        t.y,
        t.z,
        truth_dt.rotation.angle().to_degrees()
    );
    if let Some(t) = &s.tool {
        println!("{}", t.summary());
    }
    println!(
        "{} validation poses; wall time {:.1} s; results in {}",
        s.validation_poses, s.wall_time_s, s.out
    );
    println!("report: {}", s.report);
    println!(
        "executed KRL again: reentry mock --cell {out}/cell/cell.toml --seed {} --reenter {} --run {out}/krl/drill.src",
        s.seed,
        reentry_seed(s.seed),
        out = s.out
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The ideal profile (the kinematic cell of before the error model) with the CAD fit:
    /// seed 1's figures, pinned to 4 decimals (docs/demo.md), so that a change of the
    /// station sequence or of the mock's noise streams shows. (They moved when the
    /// validation started to reach each pose as the drill does, from its approach point:
    /// one more arrival per pose draws the mock's repeatability once more.)
    #[test]
    fn the_ideal_profile_with_the_cad_fit_gives_seed_1s_figures() -> anyhow::Result<()> {
        let dir = tempfile::tempdir()?;
        let cell = panel::write_cell_files(&dir.path().join("cell"))?;
        // The figures of before are those of the CAD fit (the workflow's method then): the
        // default `tracked` takes more tracker readings at the calibration, which moves the
        // mock's noise stream, so this test runs the CAD method.
        let text = std::fs::read_to_string(&cell)?
            .replace("profile = \"paper\"", "profile = \"ideal\"")
            .replace("method = \"tracked\"", "method = \"cad\"");
        assert!(text.contains("method = \"cad\"") && text.contains("profile = \"ideal\""));
        std::fs::write(&cell, text)?;
        let a = Args {
            cell: Some(cell),
            seed: 1,
            out: dir.path().join("out"),
            json: true,
            eki: Endpoint::Krl,
            history: Default::default(),
        };
        let (s, _) = execute(&a)?;
        assert_eq!(s.ours, reentry_station::cell::CompensationMethod::Cad);
        let close = |a: f64, b: f64| (a - b).abs() < 5e-5;
        assert!(
            close(s.initial_error_mm.mean, 0.1847),
            "{:?}",
            s.initial_error_mm
        );
        assert!(
            close(s.initial_error_mm.max, 0.4433),
            "{:?}",
            s.initial_error_mm
        );
        assert!(
            close(s.uncompensated_error_mm.max, 10.6868),
            "{:?}",
            s.uncompensated_error_mm
        );
        assert!(
            close(s.compensated_error_mm.mean, 0.0978),
            "{:?}",
            s.compensated_error_mm
        );
        assert!(
            close(s.compensated_error_mm.max, 0.1830),
            "{:?}",
            s.compensated_error_mm
        );
        Ok(())
    }

    #[test]
    fn demo_writes_its_files_and_the_json_keys() -> anyhow::Result<()> {
        let dir = tempfile::tempdir()?;
        let a = Args {
            cell: None,
            seed: 2,
            out: dir.path().to_path_buf(),
            json: true,
            eki: Endpoint::Krl,
            history: Default::default(),
        };
        let (s, _) = execute(&a)?;
        for f in [
            "station.json",
            "reentry.json",
            "fig3_initial.svg",
            "fig5_compensation.svg",
            "cell/cell.toml",
            "krl/drill.src",
            "krl/drill_base.src",
            "report.html",
            "validation_uncompensated.json",
        ] {
            assert!(dir.path().join(f).exists(), "{f}");
        }
        assert!(s.compensated_error_mm.max < s.uncompensated_error_mm.mean);
        // The report rebuilds the per-hole prediction in the station's method and finds
        // reentry.json's largest (a mismatch would add a note naming both figures).
        let page = std::fs::read_to_string(dir.path().join("report.html"))?;
        assert!(
            !page.contains("recomputed at the cell's work holes"),
            "{page}"
        );
        assert!(
            page.contains("Predicted 95 % error"),
            "the verdict's prediction"
        );
        let v = serde_json::to_value(&s)?;
        for k in [
            "initial_error_mm",
            "uncompensated_error_mm",
            "compensated_error_mm",
        ] {
            assert!(v[k]["mean"].is_f64() && v[k]["max"].is_f64(), "{k}");
        }
        assert_eq!(v["ours"], "tracked");
        for m in ["paper", "tracked"] {
            for k in [
                "initial_mean_mm",
                "initial_max_mm",
                "uncompensated_max_mm",
                "compensated_mean_mm",
                "compensated_max_mm",
            ] {
                assert!(v["methods"][m][k].is_f64(), "{m}.{k}");
                assert!(v["paper_published"][k].is_f64(), "{k}");
            }
        }
        assert_eq!(
            v["methods"]["tracked"]["compensated_max_mm"],
            v["compensated_error_mm"]["max"]
        );
        assert!(v["correction_error"]["translation_mm"].is_f64());
        assert!(v["correction_error"]["rotation_deg"].is_f64());
        for mode in ["base", "points"] {
            let m = &v["krl_executed_error_mm"][mode];
            assert!(m["mean"].is_f64() && m["max"].is_f64(), "{mode}");
        }
        // The executed programs drill within what the compensation promises.
        let k = s.krl_executed_error_mm;
        for (mode, m) in [("base", k.base), ("points", k.points)] {
            assert!(
                m.max <= s.krl_executed_bound_mm,
                "{mode}: executed max {} mm beyond the bound {} mm",
                m.max,
                s.krl_executed_bound_mm
            );
        }
        // Both modes drill the same holes: they differ only by the rounding of the
        // three-decimal program values (BASE_DATA's 0.0005° at ~3 m is 0.03 mm).
        assert!((k.base.mean - k.points.mean).abs() < 0.03, "{k:?}");
        Ok(())
    }

    #[test]
    fn an_uncorrected_program_misses_by_the_reentry_error() -> anyhow::Result<()> {
        let dir = tempfile::tempdir()?;
        let a = Args {
            cell: None,
            seed: 3,
            out: dir.path().to_path_buf(),
            json: true,
            eki: Endpoint::Rust,
            history: Default::default(),
        };
        let (s, truth) = execute(&a)?;
        let cell = Cell::load(&dir.path().join("cell/cell.toml"))?;
        let b_t_p = b_t_p_of(&dir.path().join("station.json"))?;
        // B_T_P without ΔT, coordinates baked in (points mode: rounding ≤ 0.0009 mm).
        let r = execute_krl(&cell, &truth, &b_t_p, Mode::Points)?;
        let holes = read_holes(&cell.resolve(&cell.compensation.work_holes))?;
        let by_name: std::collections::HashMap<_, _> =
            holes.iter().map(|h| (h.name.as_str(), h)).collect();
        let (then, now) = (truth.product_in_base(), truth.product_in_current_base());
        let mut reentry = vec![];
        for h in &r.holes {
            let p = nalgebra::Point3::from(by_name[h.name.as_str()].p);
            // How far the platform moved this hole in the robot's base …
            let moved = ((now * p) - (then * p)).norm();
            // … and what else separates the drilled point from it: the arm's error and
            // the calibration's error of B_T_P at this hole.
            let calibration = ((b_t_p * p) - (then * p)).norm();
            assert!(
                (h.error_mm - moved).abs() <= h.arm_error_mm + calibration + 1e-3,
                "{}: missed by {} mm, re-entry moved it {moved} mm",
                h.name,
                h.error_mm
            );
            reentry.push(moved);
        }
        let moved = MeanMax::of(reentry);
        assert!(moved.mean > 3.0 * s.krl_executed_bound_mm, "{moved:?}");
        assert!(r.error_mm.mean > 3.0 * s.krl_executed_error_mm.base.max);
        assert!((r.error_mm.mean - moved.mean).abs() < 0.5 * moved.mean);
        Ok(())
    }
}
