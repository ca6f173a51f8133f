//! `reentry base-frame --a1 A1.csv --a2 A2.csv --a2-height MM [--sigma MM] [--json]`: the
//! robot base frame in tracker coordinates (M_T_B) from an A1 sweep and an A2 sweep, each
//! a points file with the commanded joint `angle` (degrees) of every point (paper §1.1;
//! docs/contracts.md, CLI). Prints the same fields as `fit` (residuals are the sweep points'
//! distances from their circles) plus both circles. Refusals (exit 1): a sweep point
//! without an angle, and [`reentry_metrology::geometry::FitError`]'s (too few points, collinear
//! sweeps, arcs too short, angles that do not match the measured rotation, axes not
//! perpendicular).

use super::circle::{circle_json, print_circle};
use super::fit::{matrix6_rows, num, print_fit};
use anyhow::{Context, bail};
use reentry_kinematics::frames::{FrameJson, Kuka};
use reentry_metrology::geometry::base::{BaseOptions, base_frame_with};
use reentry_metrology::geometry::circle::CircleOptions;
use reentry_metrology::points::{PointSet, read_points};
use serde_json::{Value, json};
use std::io::Write as _;
use std::path::PathBuf;
use std::process::ExitCode;

/// Arguments of `base-frame`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The A1 sweep (CSV `name,x,y,z,angle`, tracker coordinates, A1 in degrees).
    #[arg(long)]
    pub a1: PathBuf,
    /// The A2 sweep (CSV `name,x,y,z,angle`, A2 in degrees).
    #[arg(long)]
    pub a2: PathBuf,
    /// Height of the A2 axis above the base (floor) plane in the robot model, mm
    /// (1045 for the KR 500 R2830).
    #[arg(long, value_name = "MM")]
    pub a2_height: f64,
    /// Known tracker sd per coordinate, mm (default: estimated per sweep).
    #[arg(long, value_name = "MM")]
    pub sigma: Option<f64>,
    /// Print the result as one JSON object on stdout.
    #[arg(long)]
    pub json: bool,
}

/// The (point, angle) pairs of a sweep file; every point needs an angle.
fn sweep(set: &PointSet) -> anyhow::Result<Vec<(nalgebra::Vector3<f64>, f64)>> {
    set.points
        .iter()
        .map(|p| match p.angle {
            Some(a) => Ok((p.p, a)),
            None => bail!(
                "{}:{}: point `{}` has no angle (a sweep file needs an `angle` column)",
                set.source,
                p.line,
                p.name
            ),
        })
        .collect()
}

/// The sweep (1 or 2) a point's name says it belongs to: `A1_…` or `A2_…` (the names the
/// workflow's journal gives its sweep stops), case-insensitive; `None` for other names.
fn named_sweep(name: &str) -> Option<u8> {
    let b = name.as_bytes();
    match (b.first().map(u8::to_ascii_uppercase), b.get(1), b.get(2)) {
        (Some(b'A'), Some(b'1'), Some(b'_')) => Some(1),
        (Some(b'A'), Some(b'2'), Some(b'_')) => Some(2),
        _ => None,
    }
}

/// Refuses sweep files whose point names belong to the other sweep: A1's axis is the
/// robot's vertical, A2's is horizontal, and swapping them gives a wrong frame that fits.
fn check_not_swapped(s1: &PointSet, s2: &PointSet) -> anyhow::Result<()> {
    let foreign = |s: &PointSet, other: u8| {
        s.points
            .iter()
            .find(|p| named_sweep(&p.name) == Some(other))
            .map(|p| (p.line, p.name.clone()))
    };
    let (f1, f2) = (foreign(s1, 2), foreign(s2, 1));
    let all = |s: &PointSet, k: u8| s.points.iter().all(|p| named_sweep(&p.name) == Some(k));
    if f1.is_some() && f2.is_some() && all(s1, 2) && all(s2, 1) {
        bail!(
            "--a1 {} holds A2 sweep points and --a2 {} A1 sweep points: the files are swapped (A1 is the robot's vertical axis, A2 its horizontal one); give --a1 {} --a2 {}",
            s1.source,
            s2.source,
            s2.source,
            s1.source
        );
    }
    for (set, flag, found, other) in [(s1, "--a1", f1, 2), (s2, "--a2", f2, 1)] {
        if let Some((line, name)) = found {
            bail!(
                "{}:{line}: point `{name}` is an A{other} sweep point in the {flag} file: the sweeps are mixed or swapped",
                set.source
            );
        }
    }
    Ok(())
}

/// Read both sweeps and solve: the JSON result.
pub(crate) fn compute(a: &Args) -> anyhow::Result<Value> {
    let s1 = read_points(&a.a1)?;
    let s2 = read_points(&a.a2)?;
    check_not_swapped(&s1, &s2)?;
    let opts = BaseOptions {
        circle: CircleOptions {
            sigma_mm: a.sigma,
            ..CircleOptions::default()
        },
        ..BaseOptions::default()
    };
    let b = base_frame_with(&sweep(&s1)?, &sweep(&s2)?, a.a2_height, &opts)
        .with_context(|| format!("base frame from {} and {}", a.a1.display(), a.a2.display()))?;
    let t = &b.base_in_tracker;
    let m = t.rotation.to_rotation_matrix();
    let rows: Vec<[f64; 3]> = (0..3).map(|i| [m[(i, 0)], m[(i, 1)], m[(i, 2)]]).collect();
    let names = |s: &PointSet| -> Vec<String> { s.points.iter().map(|p| p.name.clone()).collect() };
    let mut residuals = Vec::new();
    for (label, set, c) in [("A1", &s1, &b.circles[0]), ("A2", &s2, &b.circles[1])] {
        for ((p, r), o) in set.points.iter().zip(&c.residuals).zip(&c.outlier) {
            residuals.push(json!({"name": p.name, "sweep": label, "residual_mm": r, "outlier": o}));
        }
    }
    let tr = t.translation.vector;
    Ok(json!({
        "a1": a.a1.display().to_string(),
        "a2": a.a2.display().to_string(),
        "a2_height_mm": a.a2_height,
        "rotation": rows,
        "translation": [tr.x, tr.y, tr.z],
        "frame": Kuka::from_transform(t),
        "matrix": FrameJson::from_transform(t).matrix,
        "base_in_tracker": FrameJson::from_transform(t),
        "rms_mm": b.rms_mm(),
        "max_residual_mm": b.max_residual_mm(),
        "residuals": residuals,
        "covariance": matrix6_rows(&b.covariance),
        "axis_angle_deg": b.axis_angle_deg,
        "rates": b.rates,
        "a1_circle": circle_json(&b.circles[0], &names(&s1)),
        "a2_circle": circle_json(&b.circles[1], &names(&s2)),
    }))
}

/// Run `base-frame`.
pub fn run(a: Args) -> anyhow::Result<ExitCode> {
    let v = compute(&a)?;
    if a.json {
        // A closed pipe (`| head`) is an error, not a panic.
        writeln!(std::io::stdout().lock(), "{}", serde_json::to_string(&v)?)?;
    } else {
        println!(
            "M_T_B (base in tracker) from {} and {}",
            a.a1.display(),
            a.a2.display()
        );
        print_fit(&v);
        println!("A1–A2 axis angle {:.5}°", num(&v["axis_angle_deg"]));
        print_circle("A1 ", &v["a1_circle"]);
        print_circle("A2 ", &v["a2_circle"]);
    }
    Ok(ExitCode::SUCCESS)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Point3;
    use reentry_kinematics::robot::{HOME, RobotModel};

    /// Sweep files of the nominal robot seen by a tracker at M_T_B = `m_t_b`.
    fn sweep_csv(
        m_t_b: &reentry_kinematics::frames::Transform,
        joint: usize,
        offsets: &[f64],
    ) -> String {
        let robot = RobotModel::kr500_r2830();
        let tool = Kuka::new(150.0, 20.0, -40.0, 0.0, 0.0, 0.0).to_transform();
        let mut s = String::from("name,x,y,z,angle\n");
        for (k, o) in offsets.iter().enumerate() {
            let mut q = HOME;
            q[joint] += o;
            let p = m_t_b * Point3::from(robot.fk_tcp(&q, &tool).translation.vector);
            let p = p.coords;
            s += &format!("S{k},{:.9},{:.9},{:.9},{}\n", p.x, p.y, p.z, q[joint]);
        }
        s
    }

    #[test]
    fn recovers_the_base_frame_from_sweep_files() {
        let d = tempfile::tempdir().unwrap();
        let m_t_b = Kuka::new(4200.0, -1800.0, -650.0, 33.0, 1.2, -0.8).to_transform();
        let a1: Vec<f64> = (0..17).map(|k| -40.0 + 5.0 * k as f64).collect();
        let a2: Vec<f64> = (0..11).map(|k| -20.0 + 5.0 * k as f64).collect();
        let p1 = d.path().join("a1.csv");
        let p2 = d.path().join("a2.csv");
        std::fs::write(&p1, sweep_csv(&m_t_b, 0, &a1)).unwrap();
        std::fs::write(&p2, sweep_csv(&m_t_b, 1, &a2)).unwrap();
        let args = Args {
            a1: p1.clone(),
            a2: p2.clone(),
            a2_height: 1045.0,
            sigma: None,
            json: true,
        };
        let v = compute(&args).unwrap();
        let f = &v["frame"];
        for (k, want) in [
            ("x", 4200.0),
            ("y", -1800.0),
            ("z", -650.0),
            ("a", 33.0),
            ("b", 1.2),
            ("c", -0.8),
        ] {
            assert!((num(&f[k]) - want).abs() < 1e-5, "{k}: {}", f[k]);
        }
        assert_eq!(v["residuals"].as_array().unwrap().len(), 28);
        assert!(v["a2_circle"]["radius"].as_f64().is_some());
        // A sweep file without angles is refused with file and line.
        let bare = std::fs::read_to_string(&p1)
            .unwrap()
            .lines()
            .map(|l| l.rsplit_once(',').map_or(l, |(a, _)| a).to_string())
            .collect::<Vec<_>>()
            .join("\n");
        std::fs::write(&p1, bare).unwrap();
        let e = format!("{:#}", compute(&args).unwrap_err());
        assert!(e.contains("has no angle"), "{e}");
    }

    #[test]
    fn parses_the_command_line() {
        use crate::commands::{Cli, Command};
        use clap::Parser;
        let cli = Cli::try_parse_from([
            "reentry",
            "base-frame",
            "--a1",
            "x.csv",
            "--a2",
            "y.csv",
            "--a2-height",
            "1045",
            "--json",
        ])
        .unwrap();
        let Command::BaseFrame(a) = cli.command else {
            panic!("not base-frame")
        };
        assert_eq!(a.a2_height, 1045.0);
        assert!(a.json);
        // --a2-height is required.
        let e = Cli::try_parse_from(["reentry", "base-frame", "--a1", "x.csv", "--a2", "y.csv"])
            .unwrap_err();
        assert_eq!(e.exit_code(), 2);
    }
}
