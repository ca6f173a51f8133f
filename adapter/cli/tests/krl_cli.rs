//! `reentry krl` and `reentry controller-files` end to end: files from station.json /
//! reentry.json, the corrected frame in the output, refusals with exit code 1.

use reentry_kinematics::frames::{FrameJson, Kuka, Transform};
use reentry_station::station::{CircleSummary, Provenance, ReentryFile, StationFile};
use std::path::Path;
use std::process::Command;

type R<T = ()> = anyhow::Result<T>;

fn circle() -> CircleSummary {
    CircleSummary {
        center: [0.0; 3],
        normal: [0.0, 0.0, 1.0],
        radius: 1.0,
        rms_mm: 0.0,
        arc_deg: 90.0,
    }
}

fn provenance() -> Provenance {
    Provenance {
        tool_version: "test".into(),
        created_utc: reentry_station::station::utc_now_rfc3339(),
        inputs: Vec::new(),
    }
}

fn station(bp: &Transform) -> StationFile {
    StationFile {
        cell: "t".into(),
        base_in_tracker: FrameJson::from_transform(&Transform::identity()),
        product_in_tracker: FrameJson::from_transform(bp),
        product_in_base: FrameJson::from_transform(bp),
        a1_circle: circle(),
        a2_circle: circle(),
        product_residuals: Vec::new(),
        product_rms_mm: 0.0,
        covariance: [[0.0; 6]; 6],
        validation: None,
        rehearsal: None,
        method: reentry_station::cell::CompensationMethod::Cad,
        tracked: None,
        provenance: provenance(),
    }
}

fn reentry(dt: &Transform, pib: &Transform) -> ReentryFile {
    ReentryFile {
        cell: "t".into(),
        method: reentry_station::cell::CompensationMethod::Cad,
        correction: FrameJson::from_transform(dt),
        product_in_base: FrameJson::from_transform(pib),
        covariance: [[0.0; 6]; 6],
        residuals: Vec::new(),
        rms_mm: 0.0,
        max_residual_mm: 0.0,
        sigma_mm: 0.01,
        removed: Vec::new(),
        predicted_max_error_95_mm: 0.0,
        prediction: Default::default(),
        rehearsal_change_sigma_mm: None,
        forced: false,
        validation: None,
        provenance: provenance(),
    }
}

fn reentry_bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_reentry"))
}

fn setup(dir: &Path) -> R<(Transform, Transform)> {
    std::fs::write(
        dir.join("cell.toml"),
        "name = \"t\"\n[controller]\nrsi_listen = \"127.0.0.1:49152\"\n[krl]\nholes_per_module = 2\n",
    )?;
    std::fs::write(
        dir.join("holes.csv"),
        "name,x,y,z,i,j,k\nA1,100,0,0,-1,0,0\nA2,100,50,0,-1,0,0\nA3,100,100,10,-1,0,0\n",
    )?;
    let bp = Kuka::new(2000.0, 100.0, 300.0, 10.0, 0.5, -0.3).to_transform();
    let dt = Kuka::new(2.5, -1.2, 0.4, 0.1, -0.05, 0.02).to_transform();
    station(&bp).save(&dir.join("station.json"))?;
    reentry(&dt, &(dt * bp)).save(&dir.join("reentry.json"))?;
    reentry(&dt, &bp).save(&dir.join("wrong.json"))?;
    Ok((bp, dt))
}

#[test]
fn krl_writes_the_corrected_program() -> R {
    let tmp = tempfile::tempdir()?;
    let d = tmp.path();
    let (bp, dt) = setup(d)?;
    let out = d.join("krl");
    let o = reentry_bin()
        .args(["krl", "--cell"])
        .arg(d.join("cell.toml"))
        .arg("--station")
        .arg(d.join("station.json"))
        .arg("--correction")
        .arg(d.join("reentry.json"))
        .arg("--holes")
        .arg(d.join("holes.csv"))
        .arg("--out")
        .arg(&out)
        .args(["--mode", "points", "--json"])
        .output()?;
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout)?;
    assert_eq!(v["holes"], 3);
    let dat = std::fs::read_to_string(out.join("drill_m001.dat"))?;
    // XP_A1 = ΔT·B_T_P·(100, 0, 0), to the 3 decimals written.
    let want = dt * bp * nalgebra::Point3::new(100.0, 0.0, 0.0);
    let line = dat
        .lines()
        .find(|l| l.starts_with("DECL FRAME XP_A1="))
        .ok_or_else(|| anyhow::anyhow!("no XP_A1"))?;
    let x: f64 = line
        .split("X ")
        .nth(1)
        .and_then(|s| s.split(',').next())
        .ok_or_else(|| anyhow::anyhow!("{line}"))?
        .parse()?;
    assert!((x - want.x).abs() <= 0.0005, "{x} vs {}", want.x);
    // Base mode (default) without a correction: BASE_DATA from station.json.
    let out2 = d.join("krl_base");
    let o = reentry_bin()
        .args(["krl", "--cell"])
        .arg(d.join("cell.toml"))
        .arg("--station")
        .arg(d.join("station.json"))
        .arg("--holes")
        .arg(d.join("holes.csv"))
        .arg("--out")
        .arg(&out2)
        .output()?;
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let set_base = std::fs::read_to_string(out2.join("drill_base.dat"))?;
    assert!(
        set_base.contains(
            "DECL FRAME XBASE={X 2000.000,Y 100.000,Z 300.000,A 10.000,B 0.500,C -0.300}"
        )
    );
    Ok(())
}

#[test]
fn krl_refuses_a_correction_of_another_station() -> R {
    let tmp = tempfile::tempdir()?;
    let d = tmp.path();
    setup(d)?;
    let o = reentry_bin()
        .args(["krl", "--cell"])
        .arg(d.join("cell.toml"))
        .arg("--station")
        .arg(d.join("station.json"))
        .arg("--correction")
        .arg(d.join("wrong.json"))
        .arg("--holes")
        .arg(d.join("holes.csv"))
        .arg("--out")
        .arg(d.join("krl"))
        .output()?;
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains("different stations"));
    assert!(!d.join("krl").exists());
    Ok(())
}

#[test]
fn krl_refuses_a_correction_of_another_cell_a_forced_or_a_stale_one() -> R {
    let tmp = tempfile::tempdir()?;
    let d = tmp.path();
    let (bp, dt) = setup(d)?;
    let krl = |correction: &str, extra: &[&str]| -> R<std::process::Output> {
        Ok(reentry_bin()
            .args(["krl", "--cell"])
            .arg(d.join("cell.toml"))
            .arg("--station")
            .arg(d.join("station.json"))
            .arg("--correction")
            .arg(d.join(correction))
            .arg("--holes")
            .arg(d.join("holes.csv"))
            .arg("--out")
            .arg(d.join("krl"))
            .args(extra)
            .output()?)
    };
    let mut other = reentry(&dt, &(dt * bp));
    other.cell = "another".into();
    other.save(&d.join("other.json"))?;
    let o = krl("other.json", &[])?;
    assert_eq!(o.status.code(), Some(1));
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        e.contains("other.json") && e.contains("cell `another`"),
        "{e}"
    );
    let mut forced = reentry(&dt, &(dt * bp));
    forced.forced = true;
    forced.save(&d.join("forced.json"))?;
    let o = krl("forced.json", &[])?;
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains("--accept-forced"));
    assert!(!d.join("krl").exists());
    let o = krl("forced.json", &["--accept-forced"])?;
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(d.join("krl").join("drill.src").exists());
    // Older than the cell's compensation.max_age_h (default 24 h).
    let mut old = reentry(&dt, &(dt * bp));
    old.provenance.created_utc = "2026-01-01T00:00:00Z".into();
    old.save(&d.join("old.json"))?;
    std::fs::remove_dir_all(d.join("krl"))?;
    let o = krl("old.json", &[])?;
    assert_eq!(o.status.code(), Some(1));
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("h old") && e.contains("--accept-stale"), "{e}");
    assert!(!d.join("krl").exists());
    let o = krl("old.json", &["--accept-stale"])?;
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    Ok(())
}

#[test]
fn controller_files_are_written() -> R {
    let tmp = tempfile::tempdir()?;
    let d = tmp.path();
    setup(d)?;
    let out = d.join("ctrl");
    let o = reentry_bin()
        .args(["controller-files", "--cell"])
        .arg(d.join("cell.toml"))
        .arg("--out")
        .arg(&out)
        .output()?;
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for f in [
        "ReEntry.xml",
        "ReEntryRsi.xml",
        "reentry_eki.src",
        "reentry_eki.dat",
        "reentry_rsi.src",
        "reentry_rsi.dat",
    ] {
        assert!(out.join(f).is_file(), "{f}");
    }
    let rsi = std::fs::read_to_string(out.join("ReEntryRsi.xml"))?;
    assert!(rsi.contains("<IP_NUMBER>127.0.0.1</IP_NUMBER>"));
    // The install hint names the context file of the cell's RSI generation.
    let said = String::from_utf8_lossy(&o.stdout);
    assert!(said.contains("next to the context ReEntry.rsix;"), "{said}");
    let cell = std::fs::read_to_string(d.join("cell.toml"))?;
    std::fs::write(
        d.join("cell.toml"),
        cell.replace("[controller]\n", "[controller]\nrsi = \"3\"\n"),
    )?;
    let o = reentry_bin()
        .args(["controller-files", "--cell"])
        .arg(d.join("cell.toml"))
        .arg("--out")
        .arg(d.join("ctrl3"))
        .output()?;
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let said = String::from_utf8_lossy(&o.stdout);
    assert!(
        said.contains("next to the context ReEntry.rsi.xml;"),
        "{said}"
    );
    assert!(!said.contains("rsix"), "{said}");
    Ok(())
}
