//! The compensation's predicted error against the mock cell over real loopback sockets:
//! with the calibration's rehearsal it covers the compensated validation errors as a 95 %
//! figure should; readings that changed since the rehearsal are refused (naming the hole)
//! unless forced; a station.json without a rehearsal (older files) still compensates, with
//! the fit-only prediction and saying so.

use anyhow::{Context, Result};
use reentry_fixtures::demo::{reentry_seed, start_against};
use reentry_fixtures::mock::MockOptions;
use reentry_fixtures::panel;
use reentry_fixtures::truth::SimConfig;
use reentry_station::advisor::MAX_CHANGE_FACTOR;
use reentry_station::station::{Prediction, ReentryFile, StationFile};
use reentry_station::workflow::run::{
    Frames, Plausibility, StageOptions, ValidateRun, run_calibrate, run_compensate, run_validate,
};
use reentry_station::workflow::{Silent, WorkflowError};
use std::path::Path;

/// Makes variants of a station.json; returns their paths.
type StationVariants = dyn Fn(&Path) -> Result<Vec<std::path::PathBuf>>;

/// One simulated station like `reentry demo --seed SEED`: calibrate (eq. 22, rehearsal),
/// re-enter, compensate, validate with the compensation. Returns reentry.json and the
/// compensated errors; with `extra`, also runs it on the station before the mock stops.
async fn station_run(
    seed: u64,
    dir: &Path,
    extra: Option<&StationVariants>,
) -> Result<(
    ReentryFile,
    Vec<f64>,
    Vec<Result<ReentryFile, WorkflowError>>,
)> {
    let mut cell = panel::builtin_cell()?;
    let file = cell.dir.join("cell.toml");
    // The ideal profile (the kinematic-only cell this test's bound was derived for), with
    // the workflow's default method (`tracked`; the ideal profile has no hand-eye error);
    // in the paper profile the prediction covers less (docs/accuracy.md).
    let sim = SimConfig::ideal(seed);
    let (mock, mut dev) = start_against(&mut cell, &sim, MockOptions::default()).await?;
    let opts = StageOptions {
        cell_file: file,
        fresh: true,
    };
    let (poses, vseed) = (
        cell.calibration.validation_poses,
        cell.calibration.validation_seed,
    );
    let station = dir.join("station.json");
    let reentry = dir.join("reentry.json");
    let s = run_calibrate(&cell, &opts, &station, poses, vseed, &mut dev, &Silent).await?;
    let r = s.rehearsal.context("the calibration ran no rehearsal")?;
    assert_eq!(r.scans.len(), 6);
    assert_eq!(r.validation.len(), poses);
    mock.reenter(reentry_seed(seed));
    let comp = run_compensate(
        &cell,
        &opts,
        &station,
        &reentry,
        Plausibility::Enforce,
        &mut dev,
        &Silent,
    )
    .await?;
    let after = run_validate(
        &cell,
        &opts,
        &station,
        &ValidateRun {
            frames: &Frames::Compensated(reentry.clone()),
            label: "compensated",
            poses,
            seed: vseed,
        },
        &mut dev,
        &Silent,
    )
    .await?;
    let mut others = Vec::new();
    if let Some(f) = extra {
        for (i, st) in f(&station)?.iter().enumerate() {
            let out = dir.join(format!("reentry_{i}.json"));
            let force = i == 2;
            others.push(
                run_compensate(
                    &cell,
                    &opts,
                    st,
                    &out,
                    Plausibility::overridden_if(force),
                    &mut dev,
                    &Silent,
                )
                .await
                .map(|c| c.file),
            );
        }
    }
    drop(dev);
    mock.shutdown().await;
    Ok((comp.file, after.errors_mm, others))
}

/// Variants of station.json: without the rehearsal (as older files are: nor `method`,
/// which then loads as `cad`, nor `tracked`), and with the rehearsal reading of `R3` moved
/// 2 mm (twice: refused, then forced).
fn variants(station: &Path) -> Result<Vec<std::path::PathBuf>> {
    let text = std::fs::read_to_string(station)?;
    let mut old: serde_json::Value = serde_json::from_str(&text)?;
    let o = old.as_object_mut().context("station.json is an object")?;
    for key in ["rehearsal", "method", "tracked"] {
        o.remove(key);
    }
    let old_path = station.with_file_name("station_old.json");
    std::fs::write(&old_path, serde_json::to_string_pretty(&old)?)?;
    let mut moved = StationFile::load(station)?;
    let r = moved.rehearsal.as_mut().context("rehearsal")?;
    let scan = r
        .scans
        .iter_mut()
        .find(|s| s.name == "R3")
        .context("R3 in the rehearsal")?;
    scan.q[2] += 2.0;
    let moved_path = station.with_file_name("station_moved.json");
    moved.save(&moved_path)?;
    Ok(vec![old_path, moved_path.clone(), moved_path])
}

/// Coverage of the honest prediction over three stations (seeds fixed beforehand, not
/// chosen): the figure is a per-hole 95 % radius (the study's model, ≈ 95 % coverage per
/// point over 1 000 trials), maximised over the work holes, so each compensated
/// validation error stays below it with probability ≥ 0.95. Over 3 × 50 points the
/// binomial sd of the covered fraction at 0.95 is 1.8 %: the bound is 0.95 − 3 sd. The
/// errors of one station are correlated (one arm), but Q is an order statistic of that
/// same station's rehearsed errors (rank 0.95·51 of 50), which keeps the count of
/// exceedances per station near 50 − 48.45 ≈ 1.6 rather than spreading it more than a
/// binomial. The max over 50 poses is NOT bounded by a per-hole 95 % figure (typically
/// one or two poses exceed it), so it is printed, not asserted. Like the study's 94.4 %,
/// this coverage is measured at the validation poses Q was estimated from (in-sample); at
/// other holes (the demo's executed drilling, true TCP against true hole) it is lower —
/// 815 of seed 1's 1 000 holes (docs/demo.md) — which this test does not check.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_rehearsed_prediction_covers_the_compensated_errors() -> Result<()> {
    let limit = MAX_CHANGE_FACTOR * panel::builtin_cell()?.scanner.sigma_mm;
    let (mut n, mut covered) = (0usize, 0usize);
    for seed in 1..=3u64 {
        let dir = tempfile::tempdir()?;
        let extra: Option<&StationVariants> = if seed == 1 { Some(&variants) } else { None };
        let (r, errors, others) = station_run(seed, dir.path(), extra).await?;
        assert_eq!(r.prediction, Prediction::Rehearsal);
        let sigma_n = r.rehearsal_change_sigma_mm.context("σ_n")?;
        // What changed since the rehearsal: scanner noise and repeatability, twice.
        assert!(sigma_n > 0.0 && sigma_n <= limit, "{sigma_n}");
        let p = r.predicted_max_error_95_mm;
        let max = errors.iter().cloned().fold(0.0, f64::max);
        eprintln!(
            "seed {seed}: predicted {p:.4} mm, compensated max {max:.4} mm, {} of {} above",
            errors.iter().filter(|e| **e > p).count(),
            errors.len()
        );
        n += errors.len();
        covered += errors.iter().filter(|e| **e <= p).count();
        if seed == 1 {
            let [old, refused, forced] = <[_; 3]>::try_from(others)
                .map_err(|_| anyhow::anyhow!("three extra compensations"))?;
            // An older station.json: the CAD fit with the fit-only figure, and it says so.
            let old = old?;
            assert_eq!(old.method, reentry_station::cell::CompensationMethod::Cad);
            assert_eq!(r.method, reentry_station::cell::CompensationMethod::Tracked);
            assert_eq!(old.prediction, Prediction::FitOnly);
            assert!(old.rehearsal_change_sigma_mm.is_none());
            assert!(
                old.predicted_max_error_95_mm.is_finite() && old.predicted_max_error_95_mm > 0.0
            );
            let json = serde_json::to_value(&old)?;
            assert_eq!(json["prediction"], "fit_only");
            // A rehearsal reading 2 mm off: refused, naming the hole; forced, accepted.
            match refused {
                Err(WorkflowError::ChangedSinceRehearsal { hole, .. }) => {
                    assert_eq!(hole, "R3")
                }
                other => anyhow::bail!("not refused: {other:?}"),
            }
            let forced = forced?;
            assert!(forced.forced);
            assert!(forced.rehearsal_change_sigma_mm.unwrap_or(0.0) > limit);
        }
    }
    let fraction = covered as f64 / n as f64;
    let sd = (0.95 * 0.05 / n as f64).sqrt();
    assert!(fraction >= 0.95 - 3.0 * sd, "{covered} of {n} covered");
    Ok(())
}
