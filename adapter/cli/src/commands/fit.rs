//! `reentry fit FROM.csv TO.csv [--robust] [--sigma MM] [--json]`: the best-fit rigid
//! transform TO ≈ R·FROM + t between two points files matched by name, with residuals,
//! outlier flags and the 6×6 covariance (docs/contracts.md, CLI).
//!
//! Weights: with `sigma` columns each pair gets 1/(σ_from² + σ_to²) and σ at unit weight
//! is 1 (so `--sigma` is refused as a contradiction); with `weight` columns the pair's
//! weight is the product of both files' weights (a missing one counts 1) and σ comes from
//! `--sigma` or is estimated; otherwise all pairs weigh the same. Refusals (exit 1) are
//! [`reentry_metrology::geometry::FitError`]'s and the points files'.

use anyhow::{Context, bail};
use reentry_kinematics::frames::{FrameJson, Kuka};
use reentry_metrology::geometry::fit::{FitOptions, RigidFit, rigid_fit};
use reentry_metrology::points::{NamedPoint, match_by_name, read_points};
use serde_json::{Value, json};
use std::io::Write as _;
use std::path::PathBuf;
use std::process::ExitCode;

/// Arguments of `fit`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Points in the FROM frame (CSV `name,x,y,z[,weight|sigma]`).
    pub from: PathBuf,
    /// The same points, by name, in the TO frame.
    pub to: PathBuf,
    /// Remove gross outliers (leave-one-out test, worst first) and report them.
    #[arg(long)]
    pub robust: bool,
    /// Known measurement sd per coordinate at unit weight, mm (default: estimated).
    #[arg(long, value_name = "MM")]
    pub sigma: Option<f64>,
    /// Print the result as one JSON object on stdout.
    #[arg(long)]
    pub json: bool,
}

/// Per-pair weights and the σ at unit weight from the files' columns and `--sigma`.
pub(crate) fn pair_weights(
    pairs: &[(NamedPoint, NamedPoint)],
    sigma: Option<f64>,
) -> anyhow::Result<(Option<Vec<f64>>, Option<f64>)> {
    let any_sigma = pairs
        .iter()
        .any(|(a, b)| a.sigma.is_some() || b.sigma.is_some());
    if any_sigma {
        if sigma.is_some() {
            bail!("--sigma contradicts the files' sigma columns (their weights are absolute)");
        }
        let mut w = Vec::with_capacity(pairs.len());
        for (a, b) in pairs {
            let var = a.sigma.unwrap_or(0.0).powi(2) + b.sigma.unwrap_or(0.0).powi(2);
            if !(var.is_finite() && var > 0.0) {
                bail!(
                    "point `{}` has no positive sigma in either file although a sigma column is present",
                    a.name
                );
            }
            w.push(1.0 / var);
        }
        return Ok((Some(w), Some(1.0)));
    }
    let any_weight = pairs
        .iter()
        .any(|(a, b)| a.weight.is_some() || b.weight.is_some());
    let w = any_weight.then(|| {
        pairs
            .iter()
            .map(|(a, b)| a.weight.unwrap_or(1.0) * b.weight.unwrap_or(1.0))
            .collect()
    });
    Ok((w, sigma))
}

/// The 3×3 rotation (rows), translation, frame and statistics of a fit as JSON fields.
pub(crate) fn fit_json(fit: &RigidFit, names: &[String]) -> serde_json::Map<String, Value> {
    let r = fit.transform.rotation.to_rotation_matrix();
    let m = r.matrix();
    let rows: Vec<[f64; 3]> = (0..3).map(|i| [m[(i, 0)], m[(i, 1)], m[(i, 2)]]).collect();
    let t = fit.transform.translation.vector;
    let residuals: Vec<Value> = names
        .iter()
        .zip(fit.residuals.iter().zip(&fit.outlier))
        .map(|(n, (r, o))| json!({"name": n, "residual_mm": r, "outlier": o}))
        .collect();
    let removed: Vec<&String> = fit.removed.iter().map(|&i| &names[i]).collect();
    let v = json!({
        "rotation": rows,
        "translation": [t.x, t.y, t.z],
        "frame": Kuka::from_transform(&fit.transform),
        "matrix": FrameJson::from_transform(&fit.transform).matrix,
        "rms_mm": fit.rms_mm,
        "max_residual_mm": fit.max_residual_mm,
        "sigma_mm": fit.sigma_mm,
        "sigma_estimated": fit.sigma_estimated,
        "dof": fit.dof,
        "residuals": residuals,
        "removed": removed,
        "weak_rotation_sd_deg": fit.weak_rotation_sd_deg,
        "covariance": matrix6_rows(&fit.covariance),
    });
    match v {
        Value::Object(o) => o,
        _ => serde_json::Map::new(),
    }
}

/// A 6×6 matrix as rows.
pub(crate) fn matrix6_rows(m: &nalgebra::Matrix6<f64>) -> Vec<[f64; 6]> {
    (0..6).map(|i| std::array::from_fn(|j| m[(i, j)])).collect()
}

/// Read, match, fit: the JSON result.
pub(crate) fn compute(a: &Args) -> anyhow::Result<Value> {
    let from = read_points(&a.from)?;
    let to = read_points(&a.to)?;
    let pairs = match_by_name(&from, &to)?;
    let (weights, sigma_mm) = pair_weights(&pairs, a.sigma)?;
    let p: Vec<_> = pairs.iter().map(|(f, _)| f.p).collect();
    let q: Vec<_> = pairs.iter().map(|(_, t)| t.p).collect();
    let names: Vec<String> = pairs.iter().map(|(f, _)| f.name.clone()).collect();
    let opts = FitOptions {
        sigma_mm,
        robust: a.robust,
        ..FitOptions::default()
    };
    let fit = rigid_fit(&p, &q, weights.as_deref(), &opts)
        .with_context(|| format!("fit {} → {}", a.from.display(), a.to.display()))?;
    let mut o = serde_json::Map::new();
    o.insert("from".into(), json!(a.from.display().to_string()));
    o.insert("to".into(), json!(a.to.display().to_string()));
    o.extend(fit_json(&fit, &names));
    Ok(Value::Object(o))
}

/// Human-readable lines of the fit fields of a result.
pub(crate) fn print_fit(v: &Value) {
    let f = &v["frame"];
    println!(
        "frame  X {:.4}  Y {:.4}  Z {:.4}  A {:.5}  B {:.5}  C {:.5}",
        num(&f["x"]),
        num(&f["y"]),
        num(&f["z"]),
        num(&f["a"]),
        num(&f["b"]),
        num(&f["c"])
    );
    // A result without a field (base-frame has no single σ) prints without it, never NaN.
    let mut line = format!(
        "rms {:.4} mm  max {:.4} mm",
        num(&v["rms_mm"]),
        num(&v["max_residual_mm"])
    );
    if let Some(sigma) = v["sigma_mm"].as_f64() {
        let how = if v["sigma_estimated"].as_bool() == Some(true) {
            "estimated"
        } else {
            "given"
        };
        line += &format!("  sigma {sigma:.4} mm ({how})");
    }
    if let Some(sd) = v["weak_rotation_sd_deg"].as_f64() {
        line += &format!("  weakest rotation sd {sd:.5}°");
    }
    println!("{line}");
    if let Some(rs) = v["residuals"].as_array() {
        println!("{:<16} {:>12}", "name", "residual mm");
        for r in rs {
            let flag = if r["outlier"].as_bool() == Some(true) {
                "  OUTLIER"
            } else {
                ""
            };
            println!(
                "{:<16} {:>12.4}{flag}",
                r["name"].as_str().unwrap_or("?"),
                num(&r["residual_mm"])
            );
        }
    }
    if let Some(rm) = v["removed"].as_array().filter(|r| !r.is_empty()) {
        let names: Vec<&str> = rm.iter().filter_map(|n| n.as_str()).collect();
        println!("removed: {}", names.join(", "));
    }
}

/// A JSON number (NaN when absent).
pub(crate) fn num(v: &Value) -> f64 {
    v.as_f64().unwrap_or(f64::NAN)
}

/// Run `fit`.
pub fn run(a: Args) -> anyhow::Result<ExitCode> {
    let v = compute(&a)?;
    if a.json {
        // A closed pipe (`| head`) is an error, not a panic.
        writeln!(std::io::stdout().lock(), "{}", serde_json::to_string(&v)?)?;
    } else {
        println!("{} → {}", a.from.display(), a.to.display());
        print_fit(&v);
    }
    Ok(ExitCode::SUCCESS)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        p
    }

    fn args(from: PathBuf, to: PathBuf) -> Args {
        Args {
            from,
            to,
            robust: false,
            sigma: None,
            json: true,
        }
    }

    const FROM: &str = "name,x,y,z\nH1,0,0,0\nH2,1000,0,0\nH3,0,800,0\nH4,1000,800,50\nH5,500,400,300\nH6,200,700,20\n";

    /// TO = FROM shifted by (10, −5, 2), rows shuffled (matching is by name).
    const TO: &str = "# shifted\nname,x,y,z\nH3,10,795,2\nH1,10,-5,2\nH2,1010,-5,2\nH6,210,695,22\nH5,510,395,302\nH4,1010,795,52\n";

    #[test]
    fn fits_by_name_and_reports_json_fields() {
        let d = tempfile::tempdir().unwrap();
        let v = compute(&args(
            write(d.path(), "f.csv", FROM),
            write(d.path(), "t.csv", TO),
        ))
        .unwrap();
        let t = v["translation"].as_array().unwrap();
        assert!((num(&t[0]) - 10.0).abs() < 1e-9 && (num(&t[1]) + 5.0).abs() < 1e-9);
        assert!(num(&v["rms_mm"]) < 1e-9);
        assert_eq!(v["residuals"].as_array().unwrap().len(), 6);
        assert_eq!(v["residuals"][0]["name"], "H1");
        assert_eq!(v["covariance"].as_array().unwrap().len(), 6);
        assert!((num(&v["rotation"][0][0]) - 1.0).abs() < 1e-12);
        assert!((num(&v["frame"]["z"]) - 2.0).abs() < 1e-9);
    }

    #[test]
    fn robust_reports_the_removed_hole_by_name() {
        let d = tempfile::tempdir().unwrap();
        let to = TO.replace("H5,510,395,302", "H5,511.5,396,303");
        let mut a = args(
            write(d.path(), "f.csv", FROM),
            write(d.path(), "t.csv", &to),
        );
        a.robust = true;
        a.sigma = Some(0.01);
        let v = compute(&a).unwrap();
        assert_eq!(v["removed"], json!(["H5"]));
        assert_eq!(v["residuals"][4]["outlier"], true);
        assert_eq!(v["residuals"][0]["outlier"], false);
    }

    #[test]
    fn refusals_are_errors_with_the_reason() {
        let d = tempfile::tempdir().unwrap();
        let f = write(d.path(), "f.csv", FROM);
        let cases = [
            ("missing.csv", TO.replace("H6,210,695,22\n", ""), "H6"),
            (
                "metres.csv",
                "name,x,y,z\nH1,0,0,0\nH2,1,0,0\nH3,0,0.8,0\nH4,1,0.8,0.05\nH5,0.5,0.4,0.3\nH6,0.2,0.7,0.02\n".to_string(),
                "mm vs m",
            ),
            (
                "dup.csv",
                format!("{TO}H2,1010,-5,2\n"),
                "duplicated name `H2`",
            ),
            (
                "nan.csv",
                TO.replace("H4,1010,795,52", "H4,1010,NaN,52"),
                "not finite",
            ),
            (
                "line.csv",
                "name,x,y,z\nH1,0,0,0\nH2,1,0,0\nH3,2,0,0\n".to_string(),
                "H4",
            ),
        ];
        for (name, text, needle) in cases {
            let e = compute(&args(f.clone(), write(d.path(), name, &text))).unwrap_err();
            let msg = format!("{e:#}");
            assert!(msg.contains(needle), "{name}: {msg}");
        }
        let line = "name,x,y,z\nA,0,0,0\nB,100,0,0\nC,200,0,0\nD,300,0,0\n";
        let e = compute(&args(
            write(d.path(), "l1.csv", line),
            write(d.path(), "l2.csv", line),
        ))
        .unwrap_err();
        assert!(format!("{e:#}").contains("collinear"), "{e:#}");
    }

    #[test]
    fn sigma_columns_give_absolute_weights() {
        let d = tempfile::tempdir().unwrap();
        let with_sigma = TO
            .replace("name,x,y,z", "name,x,y,z,sigma")
            .lines()
            .map(|l| {
                if l.starts_with('H') {
                    format!("{l},0.02")
                } else {
                    l.to_string()
                }
            })
            .collect::<Vec<_>>()
            .join("\n");
        let mut a = args(
            write(d.path(), "f.csv", FROM),
            write(d.path(), "t.csv", &with_sigma),
        );
        let v = compute(&a).unwrap();
        assert_eq!(v["sigma_mm"], 1.0);
        assert_eq!(v["sigma_estimated"], false);
        a.sigma = Some(0.1);
        assert!(format!("{:#}", compute(&a).unwrap_err()).contains("contradicts"));
    }

    #[test]
    fn parses_the_command_line() {
        use crate::commands::{Cli, Command};
        use clap::Parser;
        let cli = Cli::try_parse_from([
            "reentry", "fit", "a.csv", "b.csv", "--robust", "--sigma", "0.02", "--json",
        ])
        .unwrap();
        let Command::Fit(a) = cli.command else {
            panic!("not fit")
        };
        assert!(a.robust && a.json && a.sigma == Some(0.02));
        assert_eq!(a.to, PathBuf::from("b.csv"));
        for bad in [
            &["reentry", "fit", "a.csv"][..],
            &["reentry", "fit", "a", "b", "--sigma", "x"],
        ] {
            let e = Cli::try_parse_from(bad).unwrap_err();
            assert_eq!(e.exit_code(), 2, "{bad:?}");
        }
    }
}
