//! `reentry advise-holes --cell FILE --candidates holes.csv -k 6 [--sigma-mm X]
//! [--trials N] [--seed S] [--out DIR] [--json]`: choose k reference holes among the
//! candidates that minimise the predicted worst-case error over the cell's work holes
//! (`reentry_station::advisor`: TRE formula, greedy + exchange or exhaustive), print the
//! predicted error map (text, and `advise_map.svg` in DIR), and check the choice by
//! simulation against a paper-like layout and random choices.
//!
//! The error model: with `--sigma-mm` the sd per coordinate of a reference-hole reading
//! and of the arm's positioning at a work hole (isotropic); without it, both come from a
//! simulated calibration of the cell (its `[sim]` table): Σ_r from the eq. 22 residual
//! vectors, σ = √(tr Σ_r/3 + σ_scanner²). Candidates whose scan pose the nominal arm cannot
//! reach (with that calibration's B_T_P) are dropped with a note.
//!
//! The simulation: `--trials` stations drawn from the cell's `[sim]` table (seeds from
//! `--seed`), each calibrated (in-process, `reentry_fixtures::study`), re-entered, its
//! chosen, paper-like and one fresh random k-subset of holes scanned and fitted (ours:
//! robust, weighted), and every work hole drilled with each correction; the figure of a
//! choice is the mean over the trials of the largest true drilling error over the work
//! holes.

use anyhow::{Context, bail};
use nalgebra::Vector3;
use rand::SeedableRng;
use rand::seq::index::sample;
use rand_chacha::ChaCha8Rng;
use reentry_fixtures::study::{self, Setup, Station};
use reentry_fixtures::truth::{SimConfig, Truth};
use reentry_metrology::geometry::fit::{FitOptions, rigid_fit};
use reentry_metrology::points::{Hole, read_holes, read_points};
use reentry_station::advisor::{self, ErrorModel};
use reentry_station::cell::Cell;
use reentry_station::fsutil::write_atomic;
use reentry_station::workflow::Arm;
use reentry_station::workflow::targets::{reach, scan_pose};
use serde_json::json;
use std::path::PathBuf;
use std::process::ExitCode;

/// Arguments of `advise-holes`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The cell file (TOML): work holes, tool, scan stand-off, `[sim]`.
    #[arg(long)]
    pub cell: PathBuf,
    /// Candidate reference holes (holes CSV, in {P}).
    #[arg(long)]
    pub candidates: PathBuf,
    /// Number of reference holes to choose (≥ 3).
    #[arg(short = 'k', long = "holes", default_value_t = 6)]
    pub k: usize,
    /// sd per coordinate of a reference reading and of the arm's positioning, mm
    /// (default: from a simulated calibration of the cell).
    #[arg(long, value_name = "MM")]
    pub sigma_mm: Option<f64>,
    /// Simulated re-entries for the comparison.
    #[arg(long, default_value_t = 100)]
    pub trials: usize,
    /// Seed of the simulation.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Directory for advise_map.svg.
    #[arg(long, default_value = "advise-out")]
    pub out: PathBuf,
    /// Print the result as JSON on stdout.
    #[arg(long)]
    pub json: bool,
}

/// The simulated cell for a trial.
fn truth_for(cell: &Cell, seed: u64) -> anyhow::Result<Truth> {
    let mut c = SimConfig::from_cell(cell)?;
    c.seed = seed;
    Ok(Truth::new(&c)?)
}

fn calibrated(
    setup: &Setup,
    truth: &Truth,
    trial: usize,
    seed: u64,
) -> anyhow::Result<(Station, ChaCha8Rng)> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x00ad_715e);
    let station = study::calibrate(truth, setup, trial, seed, 50, &mut rng)?;
    Ok((station, rng))
}

/// Mean and max over the trials of (per-trial max error, per-trial mean error).
#[derive(Debug, Default, Clone)]
struct Tally {
    maxes: Vec<f64>,
    means: Vec<f64>,
    refused: usize,
}

impl Tally {
    fn add(&mut self, errors: Option<Vec<f64>>) {
        match errors {
            Some(e) if !e.is_empty() => {
                self.maxes.push(e.iter().copied().fold(0.0, f64::max));
                self.means.push(e.iter().sum::<f64>() / e.len() as f64);
            }
            _ => self.refused += 1,
        }
    }

    fn mean_max(&self) -> f64 {
        self.maxes.iter().sum::<f64>() / self.maxes.len().max(1) as f64
    }

    fn mean_mean(&self) -> f64 {
        self.means.iter().sum::<f64>() / self.means.len().max(1) as f64
    }

    /// Standard error over the trials of the per-trial max: sd/√n (NaN below 2 trials).
    fn se_max(&self) -> f64 {
        paired(&self.maxes, &vec![0.0; self.maxes.len()]).1
    }
}

/// The trial-to-trial noise of a comparison: the mean over the trials of the per-trial
/// difference a − b (the same station, re-entry and noise stream for both layouts) and its
/// standard error sd/√n. NaN when fewer than 2 trials pair up (a refused fit leaves its
/// trial out of its tally, so unequal tallies do not pair: NaN).
fn paired(a: &[f64], b: &[f64]) -> (f64, f64) {
    if a.len() != b.len() || a.len() < 2 {
        return (f64::NAN, f64::NAN);
    }
    let n = a.len() as f64;
    let d: Vec<f64> = a.iter().zip(b).map(|(x, y)| x - y).collect();
    let m = d.iter().sum::<f64>() / n;
    let var = d.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0);
    (m, (var / n).sqrt())
}

/// Scan `holes`, fit (ours), drill every work hole: the true errors, or `None` when the fit
/// refuses.
fn simulate(
    truth: &Truth,
    setup: &Setup,
    station: &Station,
    holes: &[Hole],
    trial: usize,
    rng: &mut ChaCha8Rng,
) -> anyhow::Result<Option<Vec<f64>>> {
    let scans = study::scan(truth, setup, station, holes, trial, rng)?;
    let (p, q): (Vec<Vector3<f64>>, Vec<Vector3<f64>>) = scans.iter().map(|s| (s.p, s.q)).unzip();
    let opts = FitOptions {
        robust: true,
        ..FitOptions::default()
    };
    let Ok(fit) = rigid_fit(&p, &q, None, &opts) else {
        return Ok(None);
    };
    Ok(Some(study::drill_errors_at(
        truth,
        setup,
        station,
        &fit.transform,
        &setup.work_holes,
        rng,
    )?))
}

/// A coarse text map: the work holes binned in their principal directions, each cell the
/// largest predicted error in it (mm), `*` where a chosen hole lies.
fn text_map(work: &[Vector3<f64>], values: &[f64], chosen: &[Vector3<f64>]) -> String {
    const COLS: usize = 8;
    const ROWS: usize = 4;
    let (c, u, v) = advisor::principal_axes(work);
    let proj = |x: &Vector3<f64>| ((x - c).dot(&u), (x - c).dot(&v));
    let pts: Vec<(f64, f64)> = work.iter().map(proj).collect();
    let (umin, umax) = pts.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |a, p| {
        (a.0.min(p.0), a.1.max(p.0))
    });
    let (vmin, vmax) = pts.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |a, p| {
        (a.0.min(p.1), a.1.max(p.1))
    });
    let cell_of = |(a, b): (f64, f64)| {
        let i = (((a - umin) / (umax - umin).max(1e-9)) * COLS as f64)
            .floor()
            .clamp(0.0, (COLS - 1) as f64) as usize;
        let j = (((b - vmin) / (vmax - vmin).max(1e-9)) * ROWS as f64)
            .floor()
            .clamp(0.0, (ROWS - 1) as f64) as usize;
        (i, j)
    };
    let mut grid = [[f64::NAN; COLS]; ROWS];
    for (p, val) in pts.iter().zip(values) {
        let (i, j) = cell_of(*p);
        if grid[j][i].is_nan() || *val > grid[j][i] {
            grid[j][i] = *val;
        }
    }
    let mut mark = [[false; COLS]; ROWS];
    for x in chosen {
        let (i, j) = cell_of(proj(x));
        mark[j][i] = true;
    }
    let mut s = String::new();
    for j in (0..ROWS).rev() {
        for i in 0..COLS {
            let v = grid[j][i];
            let m = if mark[j][i] { '*' } else { ' ' };
            if v.is_nan() {
                s.push_str("   -   ");
            } else {
                s.push_str(&format!(" {v:.3}{m}"));
            }
        }
        s.push('\n');
    }
    s
}

/// Run `advise-holes`.
pub fn run(a: Args) -> anyhow::Result<ExitCode> {
    let cell = Cell::load(&a.cell)?;
    let arm = Arm::of_cell(&cell)?;
    let work_holes = read_holes(&cell.resolve(&cell.compensation.work_holes))?;
    let candidates_all = read_holes(&a.candidates)?;
    let features = read_points(&cell.resolve(&cell.calibration.features))?;
    if a.trials == 0 {
        bail!("--trials must be at least 1");
    }
    let mut setup = Setup {
        cell: cell.clone(),
        arm,
        feature_names: features.points.iter().map(|p| p.name.clone()).collect(),
        features: features.coords(),
        feature_points: features,
        reference_holes: Vec::new(),
        reference_count: 0,
        work_holes: work_holes.clone(),
    };
    // A first simulated calibration: the error model (unless given) and the reach check.
    let first_seed = study::trial_seed(a.seed, 0);
    let truth0 = truth_for(&cell, first_seed)?;
    let (station0, _) = calibrated(&setup, &truth0, 0, first_seed)?;
    let (candidates, unreachable) = reachable(&setup, &station0, candidates_all);
    if !unreachable.is_empty() && !a.json {
        eprintln!(
            "note: {} candidate(s) dropped, their scan pose is out of reach: {}",
            unreachable.len(),
            unreachable
                .iter()
                .map(|h| h.name.as_str())
                .take(10)
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    let model = error_model(a.sigma_mm, &cell, &station0)?;
    let cand_p: Vec<Vector3<f64>> = candidates.iter().map(|h| h.p).collect();
    let work_p: Vec<Vector3<f64>> = work_holes.iter().map(|h| h.p).collect();
    let advice = advisor::advise(&cand_p, &work_p, a.k, &model)?;
    let paper = advisor::paper_like(&cand_p, &work_p, a.k);
    let pick = |idx: &[usize]| idx.iter().map(|&i| candidates[i].clone()).collect();
    let layouts = Layouts {
        chosen: pick(&advice.chosen),
        paper: pick(&paper),
        paper_predicted: predicted_max(&cand_p, &paper, &work_p, &model),
    };
    let sim = simulate_trials(&a, &mut setup, &candidates, &layouts, |idx| {
        predicted_max(&cand_p, idx, &work_p, &model)
    })?;
    let map = advisor::error_map(
        &advice.chosen.iter().map(|&i| cand_p[i]).collect::<Vec<_>>(),
        &work_p,
        &model,
    )
    .context("the chosen holes determine no fit")?;
    std::fs::create_dir_all(&a.out)?;
    let marked: Vec<(String, Vector3<f64>)> = layouts
        .chosen
        .iter()
        .map(|h| (h.name.clone(), h.p))
        .collect();
    let svg = advisor::error_map_svg(
        &format!(
            "Predicted 95 % error over the work holes, {} chosen reference holes",
            a.k
        ),
        &work_p,
        &map,
        &marked,
    );
    let svg_path = a.out.join("advise_map.svg");
    write_atomic(&svg_path, svg.as_bytes())?;
    let report = Report {
        a: &a,
        candidates: &candidates,
        unreachable: &unreachable,
        work_holes: &work_holes,
        advice: &advice,
        model: &model,
        layouts: &layouts,
        sim: &sim,
        svg_path: &svg_path,
    };
    if a.json {
        println!("{}", serde_json::to_string_pretty(&report.json())?);
    } else {
        report.print_text(&work_p, &map, &marked);
    }
    Ok(ExitCode::SUCCESS)
}

/// The candidates whose scan pose the nominal arm reaches in the home configuration
/// (planned with the first simulated station), and the others.
fn reachable(setup: &Setup, station0: &Station, all: Vec<Hole>) -> (Vec<Hole>, Vec<Hole>) {
    let standoff = setup.cell.compensation.scan_standoff_mm;
    all.into_iter().partition(|h| {
        scan_pose(h, &setup.arm.roll, standoff)
            .ok()
            .and_then(|t| {
                reach(
                    &setup.arm.robot,
                    &setup.arm.tool,
                    &(station0.product_in_base * t),
                    &setup.arm.home,
                    &h.name,
                )
                .ok()
            })
            .is_some()
    })
}

/// The advisor's error model: isotropic `--sigma-mm`, or the positioning covariance of the
/// first simulated station's validation plus the scanner's noise.
fn error_model(
    sigma_mm: Option<f64>,
    cell: &Cell,
    station0: &Station,
) -> anyhow::Result<ErrorModel> {
    if let Some(s) = sigma_mm {
        if !(s.is_finite() && s > 0.0) {
            bail!("--sigma-mm must be a finite number > 0, got {s}");
        }
        return Ok(ErrorModel::isotropic(s, s));
    }
    let nominal: Vec<Vector3<f64>> = station0.validation.iter().map(|h| h.p).collect();
    let measured: Vec<Vector3<f64>> = nominal
        .iter()
        .zip(&station0.calibration_errors)
        .map(|(p, e)| p + e)
        .collect();
    let (positioning, _) = advisor::positioning_covariance(&nominal, &measured)
        .context("the simulated calibration's validation gives no positioning covariance")?;
    Ok(ErrorModel {
        reference_sigma_mm: (positioning.trace() / 3.0 + cell.scanner.sigma_mm.powi(2)).sqrt(),
        positioning,
    })
}

/// The predicted worst-case 95 % error over the work holes of the candidates `idx`.
fn predicted_max(
    cand_p: &[Vector3<f64>],
    idx: &[usize],
    work_p: &[Vector3<f64>],
    model: &ErrorModel,
) -> f64 {
    let refs: Vec<Vector3<f64>> = idx.iter().map(|&i| cand_p[i]).collect();
    advisor::worst_case(&refs, work_p, model).map_or(f64::INFINITY, |w| w.0)
}

/// The advised and the paper-like reference holes.
struct Layouts {
    chosen: Vec<Hole>,
    paper: Vec<Hole>,
    paper_predicted: f64,
}

/// What the simulated re-entries gave for each layout.
struct Simulated {
    chosen: Tally,
    paper: Tally,
    random: Tally,
    random_pred_median: f64,
    random_count: usize,
}

/// `--trials` simulated stations, each re-entered and compensated with the chosen, the
/// paper-like and a random layout (`predicted` gives a random layout's prediction).
fn simulate_trials(
    a: &Args,
    setup: &mut Setup,
    candidates: &[Hole],
    layouts: &Layouts,
    predicted: impl Fn(&[usize]) -> f64,
) -> anyhow::Result<Simulated> {
    let (mut t_chosen, mut t_paper, mut t_random) =
        (Tally::default(), Tally::default(), Tally::default());
    let mut random_predicted = Vec::new();
    for trial in 0..a.trials {
        let seed = study::trial_seed(a.seed, trial);
        let mut truth = truth_for(&setup.cell, seed)?;
        let (station, mut rng) = calibrated(setup, &truth, trial, seed)?;
        truth.reenter(&mut rng);
        let pick: Vec<usize> = sample(&mut rng, candidates.len(), a.k).into_vec();
        random_predicted.push(predicted(&pick));
        let random_holes: Vec<Hole> = pick.iter().map(|&i| candidates[i].clone()).collect();
        setup.reference_holes.clear();
        for (t, holes) in [
            (&mut t_chosen, &layouts.chosen),
            (&mut t_paper, &layouts.paper),
            (&mut t_random, &random_holes),
        ] {
            t.add(simulate(&truth, setup, &station, holes, trial, &mut rng)?);
        }
    }
    random_predicted.sort_by(f64::total_cmp);
    Ok(Simulated {
        chosen: t_chosen,
        paper: t_paper,
        random: t_random,
        random_pred_median: random_predicted[random_predicted.len() / 2],
        random_count: random_predicted.len(),
    })
}

/// Everything `advise-holes` prints.
struct Report<'a> {
    a: &'a Args,
    candidates: &'a [Hole],
    unreachable: &'a [Hole],
    work_holes: &'a [Hole],
    advice: &'a advisor::Advice,
    model: &'a ErrorModel,
    layouts: &'a Layouts,
    sim: &'a Simulated,
    svg_path: &'a std::path::Path,
}

fn names(h: &[Hole]) -> Vec<String> {
    h.iter().map(|h| h.name.clone()).collect()
}

impl Report<'_> {
    fn search(&self) -> &'static str {
        match self.advice.search {
            advisor::Search::Exhaustive => "exhaustive",
            advisor::Search::GreedyExchange => "greedy+exchange",
        }
    }

    fn json(&self) -> serde_json::Value {
        let (advice, l, sim) = (self.advice, self.layouts, self.sim);
        let (t_chosen, t_paper, t_random) = (&sim.chosen, &sim.paper, &sim.random);
        let vs_paper = paired(&t_chosen.maxes, &t_paper.maxes);
        let vs_random = paired(&t_chosen.maxes, &t_random.maxes);
        json!({
            "chosen": names(&l.chosen),
            "predicted_max_error_mm": advice.predicted_max_error_mm,
            "chosen_max_error_mm": t_chosen.mean_max(),
            "random_max_error_mm": t_random.mean_max(),
            "paper_like_max_error_mm": t_paper.mean_max(),
            "paper_like": names(&l.paper),
            "paper_like_predicted_max_error_mm": l.paper_predicted,
            "random_predicted_max_error_mm_median": sim.random_pred_median,
            "greedy": advice.greedy.iter().map(|&i| self.candidates[i].name.clone()).collect::<Vec<_>>(),
            "greedy_predicted_max_error_mm": advice.greedy_max_error_mm,
            "exchanges": advice.exchanges,
            "search": self.search(),
            "reference_sigma_mm": self.model.reference_sigma_mm,
            "candidates": self.candidates.len(),
            "unreachable": names(self.unreachable),
            "trials": self.a.trials,
            "refused": {"chosen": t_chosen.refused, "paper_like": t_paper.refused, "random": t_random.refused},
            "mean_error_mm": {"chosen": t_chosen.mean_mean(), "paper_like": t_paper.mean_mean(), "random": t_random.mean_mean()},
            "map_svg": self.svg_path.display().to_string(),
            "max_error_se_mm": {"chosen": t_chosen.se_max(), "paper_like": t_paper.se_max(), "random": t_random.se_max()},
            "chosen_minus_paper_like_max_mm": {"mean": vs_paper.0, "se": vs_paper.1},
            "chosen_minus_random_max_mm": {"mean": vs_random.0, "se": vs_random.1},
        })
    }

    fn print_text(&self, work_p: &[Vector3<f64>], map: &[f64], marked: &[(String, Vector3<f64>)]) {
        let (a, advice, l, sim) = (self.a, self.advice, self.layouts, self.sim);
        println!(
            "{} reference holes among {} candidates for {} work holes ({}; σ = {:.3} mm per coordinate):",
            a.k,
            self.candidates.len(),
            self.work_holes.len(),
            self.search(),
            self.model.reference_sigma_mm
        );
        println!("  chosen:     {}", names(&l.chosen).join(", "));
        println!(
            "  greedy:     {} (predicted {:.4} mm; {} exchange(s) after it)",
            advice
                .greedy
                .iter()
                .map(|&i| self.candidates[i].name.as_str())
                .collect::<Vec<_>>()
                .join(", "),
            advice.greedy_max_error_mm,
            advice.exchanges
        );
        println!("  paper-like: {}", names(&l.paper).join(", "));
        println!("predicted worst-case 95 % error over the work holes (Σ_r + TRE):");
        println!(
            "  chosen {:.4} mm (at {}), paper-like {:.4} mm, random (median of {}) {:.4} mm",
            advice.predicted_max_error_mm,
            self.work_holes[advice.worst_work_hole].name,
            l.paper_predicted,
            sim.random_count,
            sim.random_pred_median
        );
        println!("predicted 95 % error map (largest per cell, mm; * = a chosen hole):");
        print!(
            "{}",
            text_map(work_p, map, &marked.iter().map(|m| m.1).collect::<Vec<_>>())
        );
        println!(
            "simulation, {} re-entries (each a new simulated station), largest true drilling error over the {} work holes, mean over re-entries:",
            a.trials,
            self.work_holes.len()
        );
        for (name, t) in [
            ("chosen", &sim.chosen),
            ("paper-like", &sim.paper),
            ("random", &sim.random),
        ] {
            println!(
                "  {name:<11} max {:.4} ± {:.4} mm (standard error)   mean {:.4} mm   refused {}",
                t.mean_max(),
                t.se_max(),
                t.mean_mean(),
                t.refused
            );
        }
        let vs_paper = paired(&sim.chosen.maxes, &sim.paper.maxes);
        let vs_random = paired(&sim.chosen.maxes, &sim.random.maxes);
        println!(
            "  chosen − paper-like: {:+.4} ± {:.4} mm; chosen − random: {:+.4} ± {:.4} mm (per-trial max, paired: mean ± standard error)",
            vs_paper.0, vs_paper.1, vs_random.0, vs_random.1
        );
        println!("wrote {}", self.svg_path.display());
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[test]
    fn parses_k_and_defaults() {
        let cli = crate::commands::Cli::try_parse_from([
            "reentry",
            "advise-holes",
            "--cell",
            "c.toml",
            "--candidates",
            "h.csv",
            "-k",
            "4",
        ]);
        match cli.map(|c| c.command) {
            Ok(crate::commands::Command::AdviseHoles(a)) => {
                assert_eq!((a.k, a.trials, a.sigma_mm, a.json), (4, 100, None, false));
            }
            other => panic!("{other:?}"),
        }
    }

    /// The paired difference's mean and standard error sd/√n, by hand: differences
    /// 1, 2, 3, 6 → mean 3, sample sd √(14/3), se √(14/3)/2; unequal tallies do not pair.
    #[test]
    fn paired_difference_and_its_standard_error() {
        let (m, se) = paired(&[2.0, 4.0, 6.0, 10.0], &[1.0, 2.0, 3.0, 4.0]);
        assert!((m - 3.0).abs() < 1e-12, "{m}");
        assert!((se - (14.0f64 / 3.0).sqrt() / 2.0).abs() < 1e-12, "{se}");
        assert!(paired(&[1.0, 2.0], &[1.0]).0.is_nan());
        assert!(paired(&[1.0], &[1.0]).1.is_nan());
    }

    #[test]
    fn text_map_marks_the_chosen_cells() {
        let work: Vec<Vector3<f64>> = (0..80)
            .map(|i| Vector3::new(f64::from(i % 16) * 100.0, f64::from(i / 16) * 100.0, 0.0))
            .collect();
        let values: Vec<f64> = work.iter().map(|p| p.x / 1000.0).collect();
        let m = text_map(&work, &values, &[work[0]]);
        assert_eq!(m.lines().count(), 4);
        assert_eq!(m.matches('*').count(), 1);
        assert!(m.contains("1.500"), "{m}");
    }
}
