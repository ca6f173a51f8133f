//! Bad input and faults around files (issue 13, items 1, 2, 4, 5, 7, 8, 10, 11, 12, 19):
//! each case runs the built `reentry` binary (or, for the journal, the library) and
//! asserts the exit code, the one-line message naming the file, line or field, and that
//! no output file changed (byte for byte).
//!
//! The binary is built once per run of this file (`cargo build -p reentry` into this
//! target folder and profile), so the cases always run the current code;
//! `REENTRY_BIN=path/to/reentry` runs the CLI cases against another build (e.g. an older
//! one, to see them fail).

use nalgebra::Point3;
use reentry_kinematics::frames::{FrameJson, Kuka, Transform};
use reentry_kinematics::robot::{HOME, RobotModel};
use reentry_station::station::{CircleSummary, Provenance, ReentryFile, StationFile, rfc3339};
use reentry_station::workflow::journal::{Device, Journal, Record};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;

type R<T = ()> = anyhow::Result<T>;

/// The `reentry` binary of this target folder and profile, built on first use.
fn reentry_bin() -> &'static Path {
    static BIN: OnceLock<PathBuf> = OnceLock::new();
    BIN.get_or_init(|| {
        if let Some(bin) = std::env::var_os("REENTRY_BIN") {
            return PathBuf::from(bin);
        }
        let exe = std::env::current_exe().expect("the test executable's path");
        // target/<profile>/deps/hardening_files-… → target/<profile>
        let profile_dir = exe
            .parent()
            .and_then(Path::parent)
            .expect("target/<profile>/deps")
            .to_path_buf();
        let profile = match profile_dir.file_name().and_then(|n| n.to_str()) {
            Some("debug") | None => "dev".to_string(),
            Some(p) => p.to_string(),
        };
        let target = profile_dir.parent().expect("target folder");
        let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
        let status = Command::new(cargo)
            .args([
                "build",
                "-q",
                "-p",
                "reentry",
                "--bin",
                "reentry",
                "--profile",
            ])
            .arg(&profile)
            .arg("--manifest-path")
            .arg(concat!(env!("CARGO_MANIFEST_DIR"), "/../Cargo.toml"))
            .arg("--target-dir")
            .arg(target)
            .status()
            .expect("running cargo build");
        assert!(status.success(), "cargo build -p reentry failed");
        profile_dir.join(format!("reentry{}", std::env::consts::EXE_SUFFIX))
    })
}

fn reentry(args: &[&dyn AsRef<std::ffi::OsStr>]) -> R<Output> {
    let mut c = Command::new(reentry_bin());
    for a in args {
        c.arg(a);
    }
    Ok(c.output()?)
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// A refusal: exit code 1 and one `error:` line on stderr containing every `want`.
fn assert_refused(o: &Output, want: &[&str]) {
    let e = stderr(o);
    assert_eq!(o.status.code(), Some(1), "exit code; stderr: {e}");
    let line = e
        .lines()
        .find(|l| l.starts_with("error: "))
        .unwrap_or_else(|| panic!("no `error:` line in {e:?}"));
    assert_eq!(
        e.lines().filter(|l| l.starts_with("error: ")).count(),
        1,
        "{e}"
    );
    for w in want {
        assert!(line.contains(w), "`{w}` not in {line:?}");
    }
}

/// Every file under `dir` (recursively) with its bytes.
fn snapshot(dir: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    let mut out = BTreeMap::new();
    let Ok(rd) = std::fs::read_dir(dir) else {
        return out;
    };
    for e in rd.flatten() {
        let p = e.path();
        if p.is_dir() {
            out.extend(snapshot(&p));
        } else if let Ok(b) = std::fs::read(&p) {
            out.insert(p, b);
        }
    }
    out
}

fn names(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .map(|rd| {
            rd.flatten()
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .collect()
        })
        .unwrap_or_default();
    v.sort();
    v
}

fn circle() -> CircleSummary {
    CircleSummary {
        center: [0.0; 3],
        normal: [0.0, 0.0, 1.0],
        radius: 1.0,
        rms_mm: 0.0,
        arc_deg: 90.0,
    }
}

fn provenance(created_utc: String) -> Provenance {
    Provenance {
        tool_version: "test".into(),
        created_utc,
        inputs: Vec::new(),
    }
}

fn station_of(cell: &str, bp: &Transform) -> StationFile {
    StationFile {
        cell: cell.into(),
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
        provenance: provenance(reentry_station::station::utc_now_rfc3339()),
    }
}

fn reentry_of(cell: &str, dt: &Transform, bp: &Transform, created_utc: String) -> ReentryFile {
    ReentryFile {
        cell: cell.into(),
        method: reentry_station::cell::CompensationMethod::Cad,
        correction: FrameJson::from_transform(dt),
        product_in_base: FrameJson::from_transform(&(dt * bp)),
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
        provenance: provenance(created_utc),
    }
}

const CELL: &str =
    "name = \"t\"\n[controller]\nrsi_listen = \"127.0.0.1:49152\"\n[krl]\nholes_per_module = 2\n";
const HOLES: &str =
    "name,x,y,z,i,j,k\nA1,100,0,0,-1,0,0\nA2,100,50,0,-1,0,0\nA3,100,100,10,-1,0,0\n";

/// A cell `t` with three holes (two modules), its station.json and a fresh reentry.json.
struct Setup {
    dir: tempfile::TempDir,
}

impl Setup {
    fn new() -> R<Self> {
        let dir = tempfile::tempdir()?;
        let d = dir.path();
        std::fs::write(d.join("cell.toml"), CELL)?;
        std::fs::write(d.join("holes.csv"), HOLES)?;
        std::fs::write(d.join("one.csv"), "name,x,y,z,i,j,k\nA1,100,0,0,-1,0,0\n")?;
        let bp = Kuka::new(2000.0, 100.0, 300.0, 10.0, 0.5, -0.3).to_transform();
        let dt = Kuka::new(2.5, -1.2, 0.4, 0.1, -0.05, 0.02).to_transform();
        station_of("t", &bp).save(&d.join("station.json"))?;
        station_of("other", &bp).save(&d.join("station_other.json"))?;
        let now = reentry_station::station::utc_now_rfc3339();
        reentry_of("t", &dt, &bp, now.clone()).save(&d.join("reentry.json"))?;
        reentry_of("other", &dt, &bp, now.clone()).save(&d.join("reentry_other.json"))?;
        let mut forced = reentry_of("t", &dt, &bp, now);
        forced.forced = true;
        forced.save(&d.join("reentry_forced.json"))?;
        reentry_of("t", &dt, &bp, "2099-01-01T00:00:00Z".into())
            .save(&d.join("reentry_future.json"))?;
        reentry_of("t", &dt, &bp, "2025-02-31T00:00:00Z".into())
            .save(&d.join("reentry_feb31.json"))?;
        Ok(Self { dir })
    }

    fn p(&self, name: &str) -> PathBuf {
        self.dir.path().join(name)
    }

    /// `reentry krl` of this setup into `out` with extra arguments.
    fn krl(&self, out: &Path, extra: &[&str]) -> R<Output> {
        let mut c = Command::new(reentry_bin());
        c.arg("krl")
            .arg("--cell")
            .arg(self.p("cell.toml"))
            .arg("--out")
            .arg(out);
        if !extra.contains(&"--station") {
            c.arg("--station").arg(self.p("station.json"));
        }
        let mut it = extra.iter();
        while let Some(a) = it.next() {
            match *a {
                "--holes" | "--correction" | "--station" => {
                    c.arg(a);
                    if let Some(f) = it.next() {
                        c.arg(self.p(f));
                    }
                }
                _ => {
                    c.arg(a);
                }
            }
        }
        Ok(c.output()?)
    }
}

fn assert_ok(o: &Output) {
    assert!(o.status.success(), "{}", stderr(o));
}

// ---------------------------------------------------------------- item 1

#[test]
fn item01_a_second_krl_into_a_locked_out_folder_is_refused() -> R {
    let s = Setup::new()?;
    let out = s.p("krl");
    assert_ok(&s.krl(&out, &[])?);
    let before = snapshot(&out);
    // Another writer holds the folder (as a running `krl` does while it writes).
    let held = std::fs::File::open(&out)?;
    held.lock()?;
    let o = s.krl(&out, &["--mode", "points", "--holes", "one.csv"])?;
    assert_refused(
        &o,
        &[
            &out.display().to_string(),
            "being written by another reentry process",
        ],
    );
    assert_eq!(snapshot(&out), before, "no file changed");
    drop(held);
    assert_ok(&s.krl(&out, &["--mode", "points", "--holes", "one.csv"])?);
    Ok(())
}

#[test]
fn item01_a_live_journal_is_not_taken_for_an_interrupted_run() -> R {
    let dir = tempfile::tempdir()?;
    let p = dir.path().join("station.calibrate.journal.jsonl");
    let mut live = Journal::open(&p, "calibrate 1")?;
    live.append(rec("a1", "A1_00"))?;
    let before = std::fs::read(&p)?;
    let e = Journal::open(&p, "calibrate 1")
        .err()
        .map(|e| e.to_string())
        .unwrap_or_default();
    assert!(
        e.contains(&p.display().to_string())
            && e.contains("in use by another running reentry process")
            && e.contains("not an interrupted run"),
        "{e:?}"
    );
    let e = Journal::create(&p, "calibrate 1")
        .err()
        .map(|e| e.to_string())
        .unwrap_or_default();
    assert!(e.contains("in use by another running"), "{e:?}");
    assert_eq!(std::fs::read(&p)?, before, "the live journal is untouched");
    drop(live);
    assert_eq!(Journal::open(&p, "calibrate 1")?.resumed(), 1);
    Ok(())
}

// ---------------------------------------------------------------- item 2

#[test]
fn item02_after_krl_the_folder_holds_exactly_that_runs_set() -> R {
    let s = Setup::new()?;
    let out = s.p("krl");
    std::fs::create_dir_all(&out)?;
    std::fs::write(out.join("other.src"), "DEF other()\r\nEND\r\n")?;
    std::fs::write(out.join("notes.txt"), "keep")?;
    std::fs::write(out.join("drilling.src"), "another program")?;
    // Base mode, three holes in modules of two: drill, drill_m1/m2, drill_base.
    assert_ok(&s.krl(&out, &[])?);
    assert!(names(&out).contains(&"drill_m002.src".to_string()));
    assert!(names(&out).contains(&"drill_base.src".to_string()));
    // Points mode, one hole: only drill.src/.dat; the others' files stay as they were.
    assert_ok(&s.krl(&out, &["--mode", "points", "--holes", "one.csv"])?);
    assert_eq!(
        names(&out),
        [
            "drill.dat",
            "drill.src",
            "drilling.src",
            "notes.txt",
            "other.src"
        ]
    );
    assert_eq!(
        std::fs::read(out.join("other.src"))?,
        b"DEF other()\r\nEND\r\n"
    );
    assert_eq!(std::fs::read(out.join("notes.txt"))?, b"keep");
    assert_eq!(std::fs::read(out.join("drilling.src"))?, b"another program");
    let src = std::fs::read_to_string(out.join("drill.src"))?;
    assert!(!src.to_ascii_lowercase().contains("drill_m001"), "{src}");
    Ok(())
}

// ---------------------------------------------------------------- item 4

#[test]
fn item04_krl_refuses_a_station_of_another_cell() -> R {
    let s = Setup::new()?;
    let out = s.p("krl");
    let o = s.krl(&out, &["--station", "station_other.json"])?;
    assert_refused(
        &o,
        &[
            "station_other.json: field `cell`",
            "calibrated for cell `other`, not for this cell `t`",
        ],
    );
    assert!(!out.exists(), "nothing written");
    Ok(())
}

#[test]
fn item04_compensate_refuses_a_station_of_another_cell_before_connecting() -> R {
    let s = Setup::new()?;
    let out = s.p("r.json");
    let o = reentry(&[
        &"compensate",
        &"--cell",
        &s.p("cell.toml"),
        &"--station",
        &s.p("station_other.json"),
        &"--out",
        &out,
    ])?;
    assert_refused(
        &o,
        &[
            "station_other.json: field `cell`",
            "calibrated for cell `other`",
        ],
    );
    assert!(!out.exists());
    Ok(())
}

#[test]
fn item04_validate_refuses_a_foreign_forced_or_stale_correction() -> R {
    let s = Setup::new()?;
    let before = snapshot(s.dir.path());
    for (file, want) in [
        ("reentry_other.json", "computed for cell `other`"),
        ("reentry_forced.json", "--accept-forced"),
        ("reentry_future.json", "in the future"),
    ] {
        let o = reentry(&[
            &"validate",
            &"--cell",
            &s.p("cell.toml"),
            &"--station",
            &s.p("station.json"),
            &"--correction",
            &s.p(file),
            &"--poses",
            &"2",
        ])?;
        assert_refused(&o, &[file, want]);
    }
    let o = reentry(&[
        &"validate",
        &"--cell",
        &s.p("cell.toml"),
        &"--station",
        &s.p("station_other.json"),
        &"--poses",
        &"2",
    ])?;
    assert_refused(&o, &["station_other.json: field `cell`"]);
    assert_eq!(snapshot(s.dir.path()), before, "no file changed");
    Ok(())
}

// ---------------------------------------------------------------- item 5

#[test]
fn item05_future_and_impossible_dates_are_refused() -> R {
    let s = Setup::new()?;
    let out = s.p("krl");
    for (file, want) in [
        ("reentry_future.json", "in the future"),
        (
            "reentry_feb31.json",
            "\"2025-02-31T00:00:00Z\" is not a UTC time",
        ),
    ] {
        // Even with both overrides: a date in the future never goes stale.
        let o = s.krl(
            &out,
            &["--correction", file, "--accept-stale", "--accept-forced"],
        )?;
        assert_refused(&o, &[file, "field `provenance.created_utc`", want]);
        assert!(!out.exists(), "nothing written");
    }
    // A date a minute ahead (clock skew) is accepted.
    let bp = Kuka::new(2000.0, 100.0, 300.0, 10.0, 0.5, -0.3).to_transform();
    let dt = Kuka::new(2.5, -1.2, 0.4, 0.1, -0.05, 0.02).to_transform();
    let soon = rfc3339(reentry_station::station::unix_now() + 60);
    reentry_of("t", &dt, &bp, soon).save(&s.p("reentry_soon.json"))?;
    assert_ok(&s.krl(&out, &["--correction", "reentry_soon.json"])?);
    Ok(())
}

// ---------------------------------------------------------------- item 7

fn rec(stage: &str, name: &str) -> Record {
    Record {
        stage: stage.into(),
        name: name.into(),
        device: Device::Tracker,
        p: [1.0, 2.0, 3.0],
        sigma_mm: Some(0.01),
        angle_deg: Some(-40.0),
        pose: None,
        failures: 0,
    }
}

#[test]
fn item07_a_duplicated_journal_record_is_refused_by_name_and_line() -> R {
    let dir = tempfile::tempdir()?;
    let p = dir.path().join("j.jsonl");
    {
        let mut j = Journal::open(&p, "calibrate 1")?;
        for n in ["A1_00", "A1_01", "A1_02", "A1_03"] {
            j.append(rec("a1", n))?;
        }
    }
    let mut text = std::fs::read_to_string(&p)?;
    let dup = text.lines().nth(4).unwrap_or_default().to_string();
    assert!(dup.contains("A1_03"), "{dup}");
    text.push_str(&dup);
    text.push('\n');
    std::fs::write(&p, &text)?;
    let e = Journal::open(&p, "calibrate 1")
        .err()
        .map(|e| e.to_string())
        .unwrap_or_default();
    assert!(
        e.contains("j.jsonl:6") && e.contains("`A1_03`") && e.contains("recorded twice"),
        "{e:?}"
    );
    assert_eq!(std::fs::read_to_string(&p)?, text, "journal unchanged");
    Ok(())
}

#[test]
fn item07_a_record_of_no_planned_point_is_refused() -> R {
    let dir = tempfile::tempdir()?;
    let p = dir.path().join("j.jsonl");
    {
        let mut j = Journal::open(&p, "calibrate 1")?;
        j.append(rec("a1", "A1_00"))?;
        j.append(rec("a1", "A1_99"))?;
        j.append(rec("a1", "A1_01"))?;
    }
    let j = Journal::open(&p, "calibrate 1")?;
    // The run plans A1_00 and A1_01 and looks both up.
    assert!(j.find("a1", "A1_00").is_some() && j.find("a1", "A1_01").is_some());
    let e = j
        .check_all_matched()
        .err()
        .map(|e| e.to_string())
        .unwrap_or_default();
    assert!(
        e.contains("j.jsonl:3")
            && e.contains("`A1_99`")
            && e.contains("not a point this run plans"),
        "{e:?}"
    );
    drop(j);
    let j = Journal::open(&p, "calibrate 1")?;
    for n in ["A1_00", "A1_99", "A1_01"] {
        assert!(j.find("a1", n).is_some());
    }
    j.check_all_matched()?;
    Ok(())
}

// ---------------------------------------------------------------- item 8

/// A sweep file of the nominal robot seen by a tracker at `m_t_b`: points `A{joint}_kk`.
fn sweep_csv(m_t_b: &Transform, joint: usize, offsets: &[f64]) -> String {
    let robot = RobotModel::kr500_r2830();
    let tool = Kuka::new(150.0, 20.0, -40.0, 0.0, 0.0, 0.0).to_transform();
    let mut s = String::from("name,x,y,z,angle\n");
    for (k, o) in offsets.iter().enumerate() {
        let mut q = HOME;
        q[joint - 1] += o;
        let p = m_t_b * Point3::from(robot.fk_tcp(&q, &tool).translation.vector);
        s += &format!(
            "A{joint}_{k:02},{:.9},{:.9},{:.9},{}\n",
            p.x,
            p.y,
            p.z,
            q[joint - 1]
        );
    }
    s
}

fn sweeps(dir: &Path) -> R<(PathBuf, PathBuf)> {
    let m_t_b = Kuka::new(4200.0, -1800.0, -650.0, 33.0, 1.2, -0.8).to_transform();
    let a1: Vec<f64> = (0..17).map(|k| -40.0 + 5.0 * f64::from(k)).collect();
    let a2: Vec<f64> = (0..11).map(|k| -20.0 + 5.0 * f64::from(k)).collect();
    let (p1, p2) = (dir.join("a1.csv"), dir.join("a2.csv"));
    std::fs::write(&p1, sweep_csv(&m_t_b, 1, &a1))?;
    std::fs::write(&p2, sweep_csv(&m_t_b, 2, &a2))?;
    Ok((p1, p2))
}

#[test]
fn item08_swapped_sweeps_are_refused() -> R {
    let dir = tempfile::tempdir()?;
    let (p1, p2) = sweeps(dir.path())?;
    let ok = reentry(&[
        &"base-frame",
        &"--a1",
        &p1,
        &"--a2",
        &p2,
        &"--a2-height",
        &"1045",
        &"--json",
    ])?;
    assert_ok(&ok);
    let o = reentry(&[
        &"base-frame",
        &"--a1",
        &p2,
        &"--a2",
        &p1,
        &"--a2-height",
        &"1045",
    ])?;
    assert_refused(
        &o,
        &["swapped", "A1 is the robot's vertical axis", "a2.csv"],
    );
    assert!(o.stdout.is_empty(), "no frame printed");
    Ok(())
}

// ---------------------------------------------------------------- item 10

#[test]
fn item10_pose_counts_are_checked_before_anything_moves() -> R {
    let dir = tempfile::tempdir()?;
    let cell = reentry_fixtures::panel::write_cell_files(&dir.path().join("cell"))?;
    let holes = reentry_fixtures::panel::builtin_work_holes()?.len();
    let station = dir.path().join("out/station.json");
    let t0 = std::time::Instant::now();
    let o = reentry(&[
        &"calibrate",
        &"--cell",
        &cell,
        &"--station",
        &station,
        &"--poses",
        &"4294967295",
    ])?;
    let range = format!("must be 0 to {holes}");
    assert_refused(&o, &["--poses 4294967295", &range, "holes.csv"]);
    let o = reentry(&[
        &"validate",
        &"--cell",
        &cell,
        &"--station",
        &station,
        &"--poses",
        &"4294967295",
    ])?;
    let range = format!("must be 1 to {holes}");
    assert_refused(&o, &["--poses 4294967295", &range]);
    // Refused without waiting for a controller (none runs here).
    assert!(t0.elapsed().as_secs() < 20, "{:?}", t0.elapsed());
    assert!(!dir.path().join("out").exists(), "nothing written");
    Ok(())
}

// ---------------------------------------------------------------- item 11

#[test]
fn item11_study_threads_are_capped_at_the_cpu_count() -> R {
    let dir = tempfile::tempdir()?;
    let out = dir.path().join("study");
    let o = reentry(&[
        &"study",
        &"--trials",
        &"1",
        &"--threads",
        &"100000",
        &"--out",
        &out,
        &"--json",
    ])?;
    assert_ok(&o);
    let cpus = std::thread::available_parallelism()?.get();
    let e = stderr(&o);
    assert!(
        e.contains(&format!("--threads 100000: this machine has {cpus} CPUs")),
        "{e}"
    );
    assert!(out.join("study.csv").exists());
    Ok(())
}

// ---------------------------------------------------------------- item 12

#[test]
fn item12_fit_of_dev_zero_is_refused_at_once() -> R {
    let dir = tempfile::tempdir()?;
    let b = dir.path().join("x.csv");
    std::fs::write(&b, "name,x,y,z\nA,0,0,0\n")?;
    let t0 = std::time::Instant::now();
    let o = reentry(&[&"fit", &"/dev/zero", &b])?;
    assert_refused(&o, &["/dev/zero:1", "NUL byte"]);
    assert!(t0.elapsed().as_secs() < 10, "{:?}", t0.elapsed());
    Ok(())
}

#[test]
fn item12_a_file_past_the_cap_is_refused_without_reading_it() -> R {
    let dir = tempfile::tempdir()?;
    let big = dir.path().join("big.csv");
    // Sparse: 1 GiB + 1 byte on the file system's say, no blocks written.
    std::fs::File::create(&big)?.set_len(reentry_station::fsutil::MAX_TEXT_BYTES + 1)?;
    let b = dir.path().join("x.csv");
    std::fs::write(&b, "name,x,y,z\nA,0,0,0\n")?;
    let t0 = std::time::Instant::now();
    let o = reentry(&[&"fit", &big, &b])?;
    assert_refused(&o, &["big.csv", "larger than 1024 MiB"]);
    assert!(t0.elapsed().as_secs() < 10, "{:?}", t0.elapsed());
    Ok(())
}

// ---------------------------------------------------------------- item 19

const FROM: &str = "name,x,y,z\nA,0,0,0\nB,100,0,0\nC,0,100,0\nD,0,0,100\n";
const TO: &str = "name,x,y,z\nA,10,0,0\nB,110,0,0\nC,10,100,0\nD,10,0,100\n";

#[test]
fn item19_a_byte_order_mark_is_stripped() -> R {
    let dir = tempfile::tempdir()?;
    let (a, b) = (dir.path().join("a.csv"), dir.path().join("b.csv"));
    std::fs::write(&a, format!("\u{feff}{FROM}"))?;
    std::fs::write(&b, TO)?;
    let o = reentry(&[&"fit", &a, &b, &"--json"])?;
    assert_ok(&o);
    let v: serde_json::Value = serde_json::from_slice(&o.stdout)?;
    let x = v["frame"]["x"].as_f64().unwrap_or(f64::NAN);
    assert!((x - 10.0).abs() < 1e-9, "{v}");
    // And in a JSON file.
    let s = Setup::new()?;
    let text = std::fs::read(s.p("station.json"))?;
    let mut bom = b"\xEF\xBB\xBF".to_vec();
    bom.extend(text);
    std::fs::write(s.p("station.json"), bom)?;
    assert_ok(&s.krl(&s.p("krl"), &[])?);
    Ok(())
}

#[test]
fn item19_invalid_utf8_names_the_line() -> R {
    let dir = tempfile::tempdir()?;
    let (a, b) = (dir.path().join("a.csv"), dir.path().join("b.csv"));
    std::fs::write(&a, b"name,x,y,z\nA,0,0,0\nB\xff,100,0,0\n")?;
    std::fs::write(&b, TO)?;
    let o = reentry(&[&"fit", &a, &b])?;
    assert_refused(&o, &["a.csv:3", "invalid UTF-8"]);
    Ok(())
}

#[test]
fn item19_a_cell_key_error_is_the_cell_files() -> R {
    let s = Setup::new()?;
    std::fs::write(s.p("cell.toml"), format!("{CELL}drill_timeout_s = 0\n"))?;
    let out = s.p("krl");
    let o = s.krl(&out, &[])?;
    assert_refused(&o, &["cell.toml", "krl.drill_timeout_s"]);
    assert!(!stderr(&o).contains("holes of"), "{}", stderr(&o));
    assert!(!out.exists());
    Ok(())
}

#[test]
fn item19_base_frame_table_prints_no_nan() -> R {
    let dir = tempfile::tempdir()?;
    let (p1, p2) = sweeps(dir.path())?;
    let o = reentry(&[
        &"base-frame",
        &"--a1",
        &p1,
        &"--a2",
        &p2,
        &"--a2-height",
        &"1045",
    ])?;
    assert_ok(&o);
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.contains("rms "), "{text}");
    assert!(!text.contains("NaN"), "{text}");
    Ok(())
}

#[test]
fn item19_out_naming_a_file_is_refused_readably() -> R {
    let s = Setup::new()?;
    let f = s.p("afile");
    std::fs::write(&f, "mine")?;
    let o = s.krl(&f, &[])?;
    assert_refused(&o, &["--out", "afile", "is a file, not a folder"]);
    assert!(!stderr(&o).contains("File exists"), "{}", stderr(&o));
    assert_eq!(std::fs::read(&f)?, b"mine");
    Ok(())
}

#[test]
fn item19_mock_run_of_a_missing_program_says_so() -> R {
    let s = Setup::new()?;
    let missing = s.p("nonexist.src");
    let o = reentry(&[&"mock", &"--cell", &s.p("cell.toml"), &"--run", &missing])?;
    assert_refused(&o, &["nonexist.src", "no such file"]);
    Ok(())
}

#[test]
fn item19_compensate_checks_its_out_path_before_connecting() -> R {
    let s = Setup::new()?;
    let before = snapshot(s.dir.path());
    let o = reentry(&[
        &"compensate",
        &"--cell",
        &s.p("cell.toml"),
        &"--station",
        &s.p("station.json"),
        &"--out",
        &s.dir.path(),
    ])?;
    assert_refused(&o, &["--out", "is a folder"]);
    assert_eq!(snapshot(s.dir.path()), before, "no file changed");
    Ok(())
}

#[test]
fn item19_a_write_error_names_the_target_not_the_temp_file() -> R {
    // /proc refuses new files, even to root: the first step (the temporary file) fails.
    let target = Path::new("/proc/reentry-hardening-test.json");
    let e = reentry_station::fsutil::write_atomic(target, b"{}")
        .err()
        .map(|e| e.to_string())
        .unwrap_or_default();
    assert!(
        e.contains("/proc/reentry-hardening-test.json") && !e.contains(".tmp"),
        "{e:?}"
    );
    assert!(!target.exists());
    Ok(())
}

#[test]
fn item19_krl_removes_temp_files_a_killed_run_left() -> R {
    let s = Setup::new()?;
    let out = s.p("krl");
    std::fs::create_dir_all(&out)?;
    for t in [".drill.src.tmp4242", ".drill_m001.dat.tmp77"] {
        std::fs::write(out.join(t), "half")?;
    }
    // Another program's temporary file (maybe a live writer's) stays.
    std::fs::write(out.join(".other.src.tmp5"), "theirs")?;
    assert_ok(&s.krl(&out, &[])?);
    let n = names(&out);
    assert!(
        !n.iter().any(|f| f.starts_with(".drill")),
        "left temp files: {n:?}"
    );
    assert_eq!(std::fs::read(out.join(".other.src.tmp5"))?, b"theirs");
    Ok(())
}
