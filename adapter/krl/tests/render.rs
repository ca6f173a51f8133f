//! KRL drilling programs: golden files of a small cell (regenerate with
//! `UPDATE_GOLDEN=1 cargo test -p reentry-krl --test render`), the formatting lint and the
//! KRL loader on everything generated and on broken variants, the geometry read back from
//! the text, the refusals, and 100 000 holes.
#![allow(clippy::field_reassign_with_default)]

use krl::render::lint::check_files;

#[path = "support/load.rs"]
mod load;
use krl::render::{KrlFile, Mode, render_drilling, write_files};
use nalgebra::{Unit, Vector3};
use proptest::prelude::*;
use reentry_kinematics::frames::{Kuka, Transform, rotation_from_abc};
use reentry_metrology::points::Hole;
use reentry_station::cell::Cell;
use std::collections::HashMap;
use std::path::{Path, PathBuf};

#[path = "support/golden.rs"]
mod golden;

type R<T = ()> = anyhow::Result<T>;

fn hole(name: &str, p: [f64; 3], axis: [f64; 3], line: usize) -> Hole {
    Hole {
        name: name.into(),
        p: Vector3::from(p),
        axis: Unit::new_normalize(Vector3::from(axis)),
        diameter: None,
        depth: None,
        line,
    }
}

fn golden_dir(mode: Mode) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/golden/krl")
        .join(mode.to_string())
}

#[test]
fn golden_files() -> R {
    let (cell, holes, pb) = golden::cell()?;
    let update = std::env::var_os("UPDATE_GOLDEN").is_some();
    for mode in [Mode::Base, Mode::Points] {
        let files = render_drilling(&cell, &holes, &pb, mode)?;
        let dir = golden_dir(mode);
        if update {
            if dir.exists() {
                std::fs::remove_dir_all(&dir)?;
            }
            write_files(&dir, &files)?;
            continue;
        }
        let mut on_disk: Vec<String> = std::fs::read_dir(&dir)?
            .map(|e| Ok(e?.file_name().to_string_lossy().into_owned()))
            .collect::<std::io::Result<_>>()?;
        on_disk.sort();
        let mut names: Vec<String> = files.iter().map(|f| f.name.clone()).collect();
        names.sort();
        assert_eq!(
            on_disk, names,
            "{mode}: set of files (UPDATE_GOLDEN=1 regenerates)"
        );
        for f in &files {
            let want = std::fs::read_to_string(dir.join(&f.name))?;
            assert!(
                want == f.contents,
                "{mode}/{} differs from the golden file (UPDATE_GOLDEN=1 regenerates)",
                f.name
            );
        }
    }
    Ok(())
}

#[test]
fn golden_set_has_the_expected_shape() -> R {
    let (cell, holes, pb) = golden::cell()?;
    let base = render_drilling(&cell, &holes, &pb, Mode::Base)?;
    let names: Vec<&str> = base.iter().map(|f| f.name.as_str()).collect();
    assert_eq!(
        names,
        [
            "drill.src",
            "drill.dat",
            "drill_m001.src",
            "drill_m001.dat",
            "drill_m002.src",
            "drill_m002.dat",
            "drill_m003.src",
            "drill_m003.dat",
            "drill_base.src",
            "drill_base.dat"
        ]
    );
    let main = &base[0].contents;
    assert!(main.contains("\r\nDEF drill ( )\r\n"));
    assert!(main.contains("BAS (#INITMOV,0 )"));
    assert!(main.contains("BAS (#TOOL,2)\r\n$BASE = BASE_DATA[3]\r\n"));
    assert!(main.contains("$VEL.CP = 0.200\r\n"));
    // PTP home comes before the first module call and ends the program.
    let home = main.find("PTP XHOME").unwrap_or(usize::MAX);
    let call = main.find("drill_m001 ( )").unwrap_or(0);
    assert!(home < call);
    assert!(main.ends_with("PTP XHOME\r\nEND\r\n"));
    let setbase = &base[8].contents;
    assert!(setbase.contains("BASE_DATA[3] = XBASE\r\n"));
    let points = render_drilling(&cell, &holes, &pb, Mode::Points)?;
    assert_eq!(points.len(), 8);
    assert!(points[0].contents.contains("$BASE = $NULLFRAME\r\n"));
    // The holes in the module keep their order: approach, hole, cycle, approach.
    let m1 = &base[2].contents;
    let seq: Vec<&str> = m1
        .lines()
        .map(str::trim_end)
        .filter(|l| l.starts_with("LIN") || l.starts_with("DRILL_CYCLE"))
        .collect();
    assert_eq!(
        seq,
        [
            "LIN XA_H_001",
            "LIN XP_H_001",
            "DRILL_CYCLE ( )",
            "LIN XA_H_001",
            "LIN XA_H_002",
            "LIN XP_H_002",
            "DRILL_CYCLE ( )",
            "LIN XA_H_002"
        ]
    );
    Ok(())
}

/// Every `DECL FRAME name={X ..,Y ..,Z ..,A ..,B ..,C ..}` of a set of files.
fn frames(files: &[KrlFile]) -> R<HashMap<String, Kuka>> {
    let mut out = HashMap::new();
    for f in files.iter().filter(|f| f.name.ends_with(".dat")) {
        for l in f.contents.lines() {
            let Some(rest) = l.strip_prefix("DECL FRAME ") else {
                continue;
            };
            let (name, agg) = rest.split_once('=').ok_or_else(|| anyhow::anyhow!("{l}"))?;
            let inner = agg.trim_end().trim_start_matches('{').trim_end_matches('}');
            let mut v = [0.0; 6];
            for (slot, part) in v.iter_mut().zip(inner.split(',')) {
                let (_, num) = part.split_once(' ').ok_or_else(|| anyhow::anyhow!("{l}"))?;
                *slot = num.parse()?;
            }
            out.insert(
                name.to_string(),
                Kuka::new(v[0], v[1], v[2], v[3], v[4], v[5]),
            );
        }
    }
    Ok(out)
}

/// Largest difference of positions (mm) and of rotations (rad) of two transforms.
fn diff(a: &Transform, b: &Transform) -> (f64, f64) {
    (
        (a.translation.vector - b.translation.vector).norm(),
        (a.rotation.inverse() * b.rotation).angle(),
    )
}

/// Rounding to 3 decimals moves a position by ≤ √3·0.0005 mm and a rotation by
/// ≤ √3·0.0005° (three angles, each off by at most half a thousandth of a degree).
const POS_ROUND: f64 = 0.000_866;
const ROT_ROUND: f64 = 0.000_866 * std::f64::consts::PI / 180.0;

/// Checks the poses written for `holes` against the conventions.
fn check_geometry(cell: &Cell, holes: &[Hole], pb: &Transform) -> R {
    let base = render_drilling(cell, holes, pb, Mode::Base)?;
    let points = render_drilling(cell, holes, pb, Mode::Points)?;
    let fb = frames(&base)?;
    let fp = frames(&points)?;
    let bd = fb["XBASE"].to_transform();
    let (dp, dr) = diff(&bd, pb);
    assert!(dp <= POS_ROUND && dr <= ROT_ROUND, "BASE_DATA {dp} {dr}");
    let reference = Vector3::from(cell.krl.roll_reference).normalize();
    for h in holes {
        let s = krl::render::names::sanitize(&h.name);
        let nominal = fb[&format!("XP_{s}")].to_transform();
        let baked = fp[&format!("XP_{s}")].to_transform();
        let approach = fp[&format!("XA_{s}")].to_transform();
        // Mode points is exactly the base program seen through BASE_DATA.
        let through_base = bd * nominal;
        let lever = h.p.norm() + cell.krl.approach_mm;
        let (dp, dr) = diff(&through_base, &baked);
        assert!(
            dp <= 2.0 * POS_ROUND + 2.0 * ROT_ROUND * lever && dr <= 3.0 * ROT_ROUND,
            "{}: base vs points {dp} mm {dr} rad",
            h.name
        );
        // TCP at the surface point, X into the material, Z from the roll reference.
        let (p, r) = (baked.translation.vector, baked.rotation);
        let want_p = pb * nalgebra::Point3::from(h.p);
        assert!((p - want_p.coords).norm() <= POS_ROUND, "{}", h.name);
        let x = r * Vector3::x();
        let z = r * Vector3::z();
        let axis = pb.rotation * h.axis.into_inner();
        assert!((x + axis).norm() <= 2.0 * ROT_ROUND, "{}: x {x:?}", h.name);
        let rz = pb.rotation * reference;
        let want_z = (rz - axis * rz.dot(&axis)).normalize();
        assert!((z - want_z).norm() <= 2.0 * ROT_ROUND + 1e-12, "{}", h.name);
        // Approach point out along the hole axis, same orientation.
        let out = approach.translation.vector - p;
        assert!(
            (out - axis * cell.krl.approach_mm).norm() <= 2.0 * POS_ROUND,
            "{}: approach {out:?}",
            h.name
        );
        assert!((approach.rotation.inverse() * r).angle() <= 2.0 * ROT_ROUND);
        // The KUKA angles read back with R = Rz(A)·Ry(B)·Rx(C).
        let k = fp[&format!("XP_{s}")];
        let rr = rotation_from_abc(k.a, k.b, k.c);
        assert!((rr.matrix() - r.to_rotation_matrix().matrix()).abs().max() < 1e-12);
    }
    Ok(())
}

#[test]
fn geometry_of_the_small_cell() -> R {
    let (cell, holes, pb) = golden::cell()?;
    check_geometry(&cell, &holes, &pb)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]
    #[test]
    fn geometry_of_random_holes(
        pts in proptest::collection::vec(
            (-2000.0..2000.0f64, -2000.0..2000.0f64, -500.0..500.0f64,
             -1.0..1.0f64, -1.0..1.0f64, -1.0..-0.2f64), 1..12),
        per in 1usize..5,
        frame in (-3000.0..3000.0f64, -3000.0..3000.0f64, 0.0..1500.0f64,
                  -180.0..180.0f64, -5.0..5.0f64, -5.0..5.0f64),
    ) {
        let mut cell = Cell::default();
        cell.krl.holes_per_module = per;
        cell.krl.roll_reference = [0.0, 1.0, 0.2];
        let holes: Vec<Hole> = pts.iter().enumerate().map(|(i, &(x, y, z, a, _b, c))| {
            hole(&format!("P{i}"), [x, y, z], [a, c * 0.3, c], i + 2)
        }).filter(|h| {
            let r = Vector3::new(0.0, 1.0, 0.2).normalize();
            (r - h.axis.into_inner() * r.dot(&h.axis)).norm() >= 0.06
        }).collect();
        prop_assume!(!holes.is_empty());
        let pb = Kuka::new(frame.0, frame.1, frame.2, frame.3, frame.4, frame.5).to_transform();
        check_geometry(&cell, &holes, &pb).map_err(|e| TestCaseError::fail(e.to_string()))?;
    }
}

fn refused(cell: &Cell, holes: &[Hole]) -> String {
    match render_drilling(cell, holes, &Transform::identity(), Mode::Base) {
        Ok(_) => String::from("accepted"),
        Err(e) => e.to_string(),
    }
}

#[test]
fn refusals_name_the_cause() {
    let cell = Cell::default();
    let ok = hole("H1", [0.0, 0.0, 0.0], [-1.0, 0.0, 0.0], 2);
    // Two names that meet after sanitising (and ignoring case).
    let e = refused(
        &cell,
        &[ok.clone(), hole("h1", [1.0, 0.0, 0.0], [-1.0, 0.0, 0.0], 3)],
    );
    assert!(
        e.contains("`H1` (line 2)") || e.contains("hole `H1`"),
        "{e}"
    );
    let e = refused(
        &cell,
        &[
            hole("A.1", [0.0; 3], [-1.0, 0.0, 0.0], 2),
            hole("a_1", [0.0; 3], [-1.0, 0.0, 0.0], 3),
        ],
    );
    assert!(
        e.to_ascii_uppercase().contains("XA_A_1") && e.contains("line 2") && e.contains("line 3"),
        "{e}"
    );
    // A name too long for a 24-character identifier.
    let e = refused(
        &cell,
        &[hole(&"N".repeat(22), [0.0; 3], [-1.0, 0.0, 0.0], 5)],
    );
    assert!(
        e.contains("25 characters") && e.contains("at most 21"),
        "{e}"
    );
    // Roll undefined: hole axis along the reference.
    let e = refused(&cell, &[hole("V", [0.0; 3], [0.0, 0.0, 1.0], 7)]);
    assert!(e.contains("roll_reference") && e.contains("line 7"), "{e}");
    // Program names.
    for bad in ["end", "1drill", "drill-x", "a_very_long_program_name_x"] {
        let mut c = cell.clone();
        c.krl.program = bad.into();
        let e = refused(&c, std::slice::from_ref(&ok));
        assert!(e.contains("krl.program"), "{bad}: {e}");
    }
    // A program name whose module names would be too long.
    let mut c = cell.clone();
    c.krl.program = "A".repeat(20);
    c.krl.holes_per_module = 1;
    let two = [ok.clone(), hole("H2", [0.0; 3], [-1.0, 0.0, 0.0], 3)];
    let e = refused(&c, &two);
    assert!(e.contains("derived from krl.program"), "{e}");
    // A program name equal to a point name.
    let mut c = cell.clone();
    c.krl.program = "XP_H1".into();
    let e = refused(&c, std::slice::from_ref(&ok));
    assert!(e.contains("program name") && e.contains("XP_H1"), "{e}");
    // Values KRL cannot hold with three decimals.
    let e = refused(&cell, &[hole("F", [2e5, 0.0, 0.0], [-1.0, 0.0, 0.0], 4)]);
    assert!(e.contains("hole `F` (line 4)"), "{e}");
    let mut c = cell.clone();
    c.krl.drill_out = 0;
    assert!(refused(&c, std::slice::from_ref(&ok)).contains("krl.drill_out"));
    assert!(refused(&cell, &[]).contains("no holes"));
    // Non-ASCII free text is made printable, never written raw.
    let mut c = cell.clone();
    c.name = "Halle Süd".into();
    let files = render_drilling(&c, &[ok], &Transform::identity(), Mode::Points);
    assert!(files.is_ok_and(|f| f[0].contents.contains("Halle S?d")));
}

/// Replace the first occurrence of `from` in file `name` and expect the formatting lint or
/// the KRL loader (what `reentry krl` runs before writing) to refuse with a message
/// containing `want`.
fn broken(files: &[KrlFile], name: &str, from: &str, to: &str, want: &str) {
    let mut v = files.to_vec();
    let f = v.iter_mut().find(|f| f.name == name);
    let Some(f) = f else {
        panic!("no {name}");
    };
    assert!(f.contents.contains(from), "{name} lacks {from:?}");
    f.contents = f.contents.replacen(from, to, 1);
    let verdict = check_files(&v)
        .map_err(|e| e.to_string())
        .and_then(|()| load::load(&v, &[]));
    match verdict {
        Ok(()) => panic!("accepted {name} with {from:?} -> {to:?}"),
        Err(e) => assert!(e.contains(want), "{from:?} -> {to:?}: {e}"),
    }
}

#[test]
fn lint_and_loader_refuse_broken_files() -> R {
    let (cell, holes, pb) = golden::cell()?;
    let files = render_drilling(&cell, &holes, &pb, Mode::Base)?;
    check_files(&files)?;
    load::load(&files, &[]).map_err(anyhow::Error::msg)?;
    let m = "drill_m001.src";
    let d = "drill_m001.dat";
    broken(&files, m, "LIN XP_H_001\r\n", "LIN XP_H_001\n", "bare LF");
    broken(&files, m, "\r\nEND\r\n", "\r\nEND\r", "CRLF");
    broken(&files, m, "; reentry", "; r\u{e9}entry", "non-ASCII");
    broken(&files, m, "&ACCESS RVP", "&ACCES RVP", "header");
    broken(&files, m, "&REL 1\r\n", "", "&REL");
    broken(
        &files,
        m,
        "DEF drill_m001 ( )",
        "DEF drill_m01 ( )",
        "first routine",
    );
    broken(
        &files,
        d,
        "DEFDAT drill_m001",
        "DEFDAT drill_m01",
        "DEFDAT drill_m001",
    );
    broken(&files, m, "LIN XP_H_001", "LIN XP_H_009", "XP_H_009");
    broken(
        &files,
        m,
        "DRILL_CYCLE ( )\r\nLIN",
        "DRILL_CYC ( )\r\nLIN",
        "routine `DRILL_CYC`",
    );
    broken(&files, m, ";ENDFOLD\r\n", "", "FOLD");
    broken(&files, m, "ENDIF\r\n", "", "ENDIF missing before `END`");
    broken(&files, m, "\r\nEND\r\n", "\r\n", "unexpected `DEF`");
    broken(&files, d, "\r\nENDDAT\r\n", "\r\n", "ENDDAT missing");
    broken(
        &files,
        m,
        "WAIT SEC 0",
        "WAIT SEC 0\r\nDECL INT I",
        "declaration after the first statement",
    );
    broken(
        &files,
        m,
        "$OUT[17] = TRUE",
        "$OUTS[17] = TRUE",
        "system variable",
    );
    broken(&files, d, ",C ", ",C -0.000,Q ", "negative zero");
    broken(&files, d, "X ", "X 1.0E3,Q ", "exponent");
    broken(&files, d, "X ", "X 1.25,Q ", "three decimals");
    broken(&files, d, ",C ", ",Q ", "FRAME has no component `Q`");
    broken(
        &files,
        d,
        "DECL FRAME XA_H_001",
        "DECL FRAME XP_H_001",
        "declared twice",
    );
    broken(
        &files,
        d,
        "DECL FRAME XA_H_001",
        "DECL FRAME XA_H_001_TOO_LONG_NAME_XX",
        "at most 24",
    );
    broken(
        &files,
        d,
        "DECL FRAME XA_H_001",
        "DECL FRAME 1XA",
        "malformed number `1XA`",
    );
    broken(
        &files,
        d,
        "ENDDAT",
        "LIN XA_H_001\r\nENDDAT",
        "expected an expression, found `LIN`",
    );
    broken(
        &files,
        "drill.dat",
        "A6 0.000}",
        "A6 0.000,E1 0.000}",
        "AXIS has no component `E1`",
    );
    let dup = [files[2].clone(), files[2].clone()];
    assert!(check_files(&dup).is_err_and(|e| e.reason.contains("same module name")));
    Ok(())
}

#[test]
fn hundred_thousand_holes_render_and_check() -> R {
    let mut cell = Cell::default();
    cell.krl.roll_reference = [0.0, 0.0, 1.0];
    let holes: Vec<Hole> = (0..100_000)
        .map(|i| {
            let (u, v) = ((i % 400) as f64, (i / 400) as f64);
            hole(
                &format!("H{i}"),
                [1500.0 + 0.5 * v, 4.0 * u - 800.0, 10.0 * v],
                [-1.0, 0.0, 0.02],
                i + 2,
            )
        })
        .collect();
    let pb = Kuka::new(100.0, 200.0, 300.0, 1.0, 0.1, 0.05).to_transform();
    for mode in [Mode::Base, Mode::Points] {
        let files = render_drilling(&cell, &holes, &pb, mode)?;
        check_files(&files)?;
        let modules = files
            .iter()
            .filter(|f| f.name.starts_with("drill_m"))
            .count();
        assert_eq!(modules, 2 * 200, "{mode}");
        let calls = files[0].contents.matches(" ( )\r\n").count();
        assert_eq!(calls, 200 + 2, "{mode}: 200 module calls, DEF and IR_STOPM");
        let cycles: usize = files
            .iter()
            .map(|f| f.contents.matches("DRILL_CYCLE ( )\r\nLIN").count())
            .sum();
        assert_eq!(cycles, holes.len());
    }
    Ok(())
}

#[test]
fn writes_into_a_directory() -> R {
    let (cell, holes, pb) = golden::cell()?;
    let files = render_drilling(&cell, &holes, &pb, Mode::Points)?;
    let dir = tempfile::tempdir()?;
    let out = dir.path().join("krl");
    write_files(&out, &files)?;
    for f in &files {
        assert_eq!(std::fs::read(out.join(&f.name))?, f.contents.as_bytes());
    }
    Ok(())
}
