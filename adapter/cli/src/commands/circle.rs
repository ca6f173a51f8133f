//! `reentry circle POINTS.csv [--sigma MM] [--max-center-sd MM] [--max-normal-sd DEG]
//! [--json]`: the 3D circle through a points file — centre, unit normal (right-hand rule
//! of the file order), radius, rms, arc span and their standard deviations (docs/contracts.md,
//! CLI). Refusals (exit 1): fewer than 4 points, NaN, collinear points, an arc too short
//! for the stated accuracy.

use super::fit::num;
use anyhow::Context;
use reentry_metrology::geometry::circle::{Circle, CircleOptions, fit_circle};
use reentry_metrology::points::read_points;
use serde_json::{Value, json};
use std::io::Write as _;
use std::path::PathBuf;
use std::process::ExitCode;

/// Arguments of `circle`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The points (CSV `name,x,y,z`).
    pub points: PathBuf,
    /// Known measurement sd per coordinate, mm (default: estimated).
    #[arg(long, value_name = "MM")]
    pub sigma: Option<f64>,
    /// Refuse when the centre's predicted sd exceeds this, mm.
    #[arg(long, value_name = "MM", default_value_t = CircleOptions::default().max_center_sd_mm)]
    pub max_center_sd: f64,
    /// Refuse when the normal's predicted sd exceeds this, degrees.
    #[arg(long, value_name = "DEG", default_value_t = CircleOptions::default().max_normal_sd_deg)]
    pub max_normal_sd: f64,
    /// Print the result as one JSON object on stdout.
    #[arg(long)]
    pub json: bool,
}

/// A circle as JSON (with per-point residuals under the given names).
pub(crate) fn circle_json(c: &Circle, names: &[String]) -> Value {
    let v3 = |v: &nalgebra::Vector3<f64>| [v.x, v.y, v.z];
    let residuals: Vec<Value> = names
        .iter()
        .zip(c.residuals.iter().zip(&c.outlier))
        .map(|(n, (r, o))| json!({"name": n, "residual_mm": r, "outlier": o}))
        .collect();
    json!({
        "center": v3(&c.center),
        "normal": v3(&c.normal),
        "radius": c.radius,
        "rms_mm": c.rms_mm,
        "max_residual_mm": c.max_residual_mm,
        "arc_deg": c.arc_deg,
        "center_sd_mm": v3(&c.center_sd_mm),
        "normal_sd_deg": c.normal_sd_deg,
        "radius_sd_mm": c.radius_sd_mm,
        "sigma_mm": c.sigma_mm,
        "sigma_estimated": c.sigma_estimated,
        "residuals": residuals,
    })
}

/// Print a circle's JSON as a few lines.
pub(crate) fn print_circle(label: &str, v: &Value) {
    let a = |k: &str, i: usize| num(&v[k][i]);
    println!(
        "{label}centre [{:.4}, {:.4}, {:.4}] ± [{:.4}, {:.4}, {:.4}] mm",
        a("center", 0),
        a("center", 1),
        a("center", 2),
        a("center_sd_mm", 0),
        a("center_sd_mm", 1),
        a("center_sd_mm", 2)
    );
    println!(
        "{label}normal [{:.7}, {:.7}, {:.7}] ± {:.5}°",
        a("normal", 0),
        a("normal", 1),
        a("normal", 2),
        num(&v["normal_sd_deg"])
    );
    println!(
        "{label}radius {:.4} ± {:.4} mm  arc {:.2}°  rms {:.4} mm  max {:.4} mm",
        num(&v["radius"]),
        num(&v["radius_sd_mm"]),
        num(&v["arc_deg"]),
        num(&v["rms_mm"]),
        num(&v["max_residual_mm"])
    );
    if let Some(rs) = v["residuals"].as_array() {
        let out: Vec<&str> = rs
            .iter()
            .filter(|r| r["outlier"].as_bool() == Some(true))
            .filter_map(|r| r["name"].as_str())
            .collect();
        if !out.is_empty() {
            println!("{label}outliers: {}", out.join(", "));
        }
    }
}

/// Read and fit: the JSON result.
pub(crate) fn compute(a: &Args) -> anyhow::Result<Value> {
    let set = read_points(&a.points)?;
    let pts: Vec<_> = set.points.iter().map(|p| p.p).collect();
    let names: Vec<String> = set.points.iter().map(|p| p.name.clone()).collect();
    let opts = CircleOptions {
        sigma_mm: a.sigma,
        max_center_sd_mm: a.max_center_sd,
        max_normal_sd_deg: a.max_normal_sd,
        ..CircleOptions::default()
    };
    let c = fit_circle(&pts, &opts).with_context(|| format!("circle {}", a.points.display()))?;
    let mut v = circle_json(&c, &names);
    v["points"] = json!(a.points.display().to_string());
    Ok(v)
}

/// Run `circle`.
pub fn run(a: Args) -> anyhow::Result<ExitCode> {
    let v = compute(&a)?;
    if a.json {
        // A closed pipe (`| head`) is an error, not a panic.
        writeln!(std::io::stdout().lock(), "{}", serde_json::to_string(&v)?)?;
    } else {
        println!("{}", a.points.display());
        print_circle("", &v);
    }
    Ok(ExitCode::SUCCESS)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args(points: PathBuf) -> Args {
        Args {
            points,
            sigma: None,
            max_center_sd: 1.0,
            max_normal_sd: 0.05,
            json: true,
        }
    }

    fn circle_csv(span_deg: f64, n: usize) -> String {
        let mut s = String::from("name,x,y,z\n");
        for k in 0..n {
            let a = (span_deg * k as f64 / (n - 1) as f64).to_radians();
            // Radius 750 about (100, 200, 300) in the plane x = 100 (normal +x by order).
            s += &format!(
                "P{k},100,{:.9},{:.9}\n",
                200.0 + 750.0 * a.cos(),
                300.0 + 750.0 * a.sin()
            );
        }
        s
    }

    #[test]
    fn fits_a_circle_file() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("c.csv");
        std::fs::write(&p, circle_csv(120.0, 13)).unwrap();
        let v = compute(&args(p)).unwrap();
        assert!((num(&v["radius"]) - 750.0).abs() < 1e-6);
        assert!((num(&v["center"][1]) - 200.0).abs() < 1e-6);
        assert!((num(&v["normal"][0]) - 1.0).abs() < 1e-9);
        assert!((num(&v["arc_deg"]) - 120.0).abs() < 1e-6);
        assert!(v["center_sd_mm"].as_array().is_some_and(|a| a.len() == 3));
    }

    #[test]
    fn refuses_too_few_and_collinear_points() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("few.csv");
        std::fs::write(&p, "name,x,y,z\nA,0,0,0\nB,1,0,1\nC,0,1,2\n").unwrap();
        let e = format!("{:#}", compute(&args(p)).unwrap_err());
        assert!(e.contains("at least 4"), "{e}");
        let p = d.path().join("line.csv");
        std::fs::write(&p, "name,x,y,z\nA,0,0,0\nB,1,1,1\nC,2,2,2\nD,3,3,3\n").unwrap();
        let e = format!("{:#}", compute(&args(p)).unwrap_err());
        assert!(e.contains("collinear"), "{e}");
    }

    #[test]
    fn parses_the_command_line() {
        use crate::commands::{Cli, Command};
        use clap::Parser;
        let cli =
            Cli::try_parse_from(["reentry", "circle", "p.csv", "--max-center-sd", "0.3"]).unwrap();
        let Command::Circle(a) = cli.command else {
            panic!("not circle")
        };
        assert_eq!(a.max_center_sd, 0.3);
        assert_eq!(a.max_normal_sd, CircleOptions::default().max_normal_sd_deg);
        assert!(!a.json && a.sigma.is_none());
        assert_eq!(
            Cli::try_parse_from(["reentry", "circle"])
                .unwrap_err()
                .exit_code(),
            2
        );
    }
}
