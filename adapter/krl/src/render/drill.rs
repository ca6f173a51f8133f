//! The drilling program: the tool frame of each hole, the split into modules, the
//! identifiers, and the askama templates `krl/program.src`, `krl/data.dat` and
//! `krl/set_base.src` filled with them.
//!
//! Files of a program named `drill` (the cell's `krl.program`):
//! - `drill.src`/`.dat`: INI fold, `BAS`, tool/base, speeds, PTP to the home axes, then
//!   the holes (or, above `krl.holes_per_module` holes, calls of the modules), PTP home.
//! - `drill_m001.src`/`.dat` …: one module per `holes_per_module` holes.
//! - `drill_base.src`/`.dat` (mode `base` only): sets `BASE_DATA[n]` to the product frame
//!   in the current robot base.
//!
//! Every `.src` with holes carries a local `DRILL_CYCLE` subprogram: wait for the end
//! effector idle, `$OUT` on, wait for `$IN` with a `$TIMER` timeout, `$OUT` off; `HALT` at
//! the hole on a timeout.

use super::names::{FastMap, MAX_IDENT, Registry, check_ident, printable, sanitize};
use super::num::Fixed3;
use super::{KrlError, KrlFile, Mode, render, setting};
use askama::Template;
use nalgebra::{Matrix3, Rotation3, Vector3};
use rayon::prelude::*;
use reentry_kinematics::frames::{Kuka, Transform, abc_from_rotation};
use reentry_metrology::points::Hole;
use reentry_station::cell::Cell;
use reentry_station::workflow::targets::hole_rotation;

/// Name of the local drilling-cycle subprogram.
const CYCLE: &str = "DRILL_CYCLE";
/// Name of the home point.
const HOME: &str = "XHOME";
/// Name of the product-frame point of the set-base program.
const BASE_POINT: &str = "XBASE";
/// Prefixes of a hole's approach and target points.
const APPROACH_PREFIX: &str = "XA_";
const TARGET_PREFIX: &str = "XP_";

/// A hole's roll error as the KRL error it is here.
fn rotation(hole: &Hole, reference: &Vector3<f64>) -> Result<Matrix3<f64>, KrlError> {
    hole_rotation(hole, reference).map_err(|e| KrlError::Roll {
        hole: e.hole,
        line: e.line,
        deg: e.deg,
    })
}

/// One hole's lines in a `.src`: its points are `XA_label` and `XP_label`.
struct HoleRef<'a> {
    label: &'a str,
    line: usize,
}

/// A `FRAME` declaration of a `.dat`, named `prefix` + `label`.
pub(super) struct FrameDecl<'a> {
    prefix: &'static str,
    label: &'a str,
    v: [Fixed3; 6],
}

/// Settings of the main program.
struct MainPart {
    tool: u32,
    base_stmt: String,
    vel_ptp: Fixed3,
    vel_cp: Fixed3,
}

/// Settings of the drilling cycle.
struct Cycle {
    out: u32,
    done: u32,
    timer: u32,
    timeout_ms: u64,
    timeout_s: Fixed3,
}

#[derive(Template)]
#[template(path = "krl/program.src", escape = "none")]
struct ProgramSrc<'a> {
    name: &'a str,
    comments: &'a [String],
    main: Option<&'a MainPart>,
    holes: &'a [HoleRef<'a>],
    calls: &'a [String],
    pa: &'a str,
    pp: &'a str,
    cycle_name: &'a str,
    cycle: &'a Cycle,
}

/// A `.dat` data list: the home pose and frame declarations, when any (the RSI
/// program's has neither).
#[derive(Template)]
#[template(path = "krl/data.dat", escape = "none")]
pub(super) struct DataDat<'a> {
    pub(super) name: &'a str,
    pub(super) comments: &'a [String],
    pub(super) home: Option<&'a [Fixed3; 6]>,
    pub(super) frames: &'a [FrameDecl<'a>],
}

#[derive(Template)]
#[template(path = "krl/set_base.src", escape = "none")]
struct SetBaseSrc<'a> {
    name: &'a str,
    comments: &'a [String],
    base: u32,
    point: &'a str,
}

fn fx(v: f64, what: impl FnOnce() -> String) -> Result<Fixed3, KrlError> {
    Fixed3::new(v, what)
}

fn pose6(
    p: &Vector3<f64>,
    abc: (f64, f64, f64),
    what: &dyn Fn() -> String,
) -> Result<[Fixed3; 6], KrlError> {
    let vals = [p.x, p.y, p.z, abc.0, abc.1, abc.2];
    let mut out = [Fixed3::default(); 6];
    for (o, v) in out.iter_mut().zip(vals) {
        *o = fx(v, what)?;
    }
    Ok(out)
}

/// A derived name (program + suffix), in the case style of the program name.
fn derived(program: &str, suffix: &str) -> String {
    if program.bytes().any(|b| b.is_ascii_lowercase()) {
        format!("{program}{}", suffix.to_ascii_lowercase())
    } else {
        format!("{program}{}", suffix.to_ascii_uppercase())
    }
}

/// Name of the program that sets `BASE_DATA[n]` (mode `base`) for a drilling program.
pub fn set_base_program(program: &str) -> String {
    derived(program, "_BASE")
}

/// The checked settings of a drilling program: the roll reference (unit), the cycle, the
/// main program's settings and the home axes.
struct Settings {
    reference: Vector3<f64>,
    cycle: Cycle,
    main: MainPart,
    home: [Fixed3; 6],
}

impl Settings {
    /// The cell's `[krl]` and controller settings, checked against their ranges.
    fn check(cell: &Cell, holes: &[Hole], mode: Mode) -> Result<Self, KrlError> {
        let k = &cell.krl;
        let reference = check_ranges(cell, holes, mode)?;
        let cycle = Cycle {
            out: k.drill_out,
            done: k.done_in,
            timer: k.drill_timer,
            timeout_ms: (k.drill_timeout_s * 1000.0).round() as u64,
            timeout_s: fx(k.drill_timeout_s, || "krl.drill_timeout_s".into())?,
        };
        let base_no = cell.controller.base;
        let main_part = MainPart {
            tool: u32::from(cell.controller.tool),
            base_stmt: match mode {
                Mode::Base => format!("$BASE = BASE_DATA[{base_no}]"),
                Mode::Points => "$BASE = $NULLFRAME".into(),
            },
            vel_ptp: fx(k.vel_ptp_pct, || "krl.vel_ptp_pct".into())?,
            vel_cp: fx(k.vel_cp_m_s, || "krl.vel_cp_m_s".into())?,
        };
        if !(main_part.vel_ptp.value() > 0.0 && main_part.vel_ptp.value() <= 100.0) {
            return Err(setting("krl.vel_ptp_pct", "must be in (0, 100] %"));
        }
        if !(main_part.vel_cp.value() > 0.0 && main_part.vel_cp.value() <= 3.0) {
            return Err(setting("krl.vel_cp_m_s", "must be in (0, 3] m/s"));
        }
        let home_j = cell.calibration.home;
        let mut home = [Fixed3::default(); 6];
        for (i, (h, v)) in home.iter_mut().zip(home_j).enumerate() {
            *h = fx(v, || format!("calibration.home[A{}]", i + 1))?;
        }
        Ok(Self {
            reference,
            cycle,
            main: main_part,
            home,
        })
    }
}

/// The program name, the holes and the numbers before any is written: returns the roll
/// reference as a unit vector.
fn check_ranges(cell: &Cell, holes: &[Hole], mode: Mode) -> Result<Vector3<f64>, KrlError> {
    let k = &cell.krl;
    check_ident("krl.program", k.program.as_str())?;
    if holes.is_empty() {
        return Err(setting("holes", "no holes to drill"));
    }
    if k.holes_per_module == 0 {
        return Err(setting("krl.holes_per_module", "must be ≥ 1"));
    }
    for (field, v, max) in [
        ("krl.drill_out", k.drill_out, 4096),
        ("krl.done_in", k.done_in, 4096),
        ("krl.drill_timer", k.drill_timer, 64),
    ] {
        if !(1..=max).contains(&v) {
            return Err(setting(field, format!("{v} is not in 1..={max}")));
        }
    }
    let (tool_no, base_no) = (cell.controller.tool, cell.controller.base);
    if tool_no == 0 || tool_no > 16 {
        return Err(setting(
            "controller.tool",
            format!("{tool_no} is not in 1..=16"),
        ));
    }
    if mode == Mode::Base && (base_no == 0 || base_no > 32) {
        return Err(setting(
            "controller.base",
            format!("{base_no} is not in 1..=32"),
        ));
    }
    let reference = Vector3::from(k.roll_reference);
    let rn = reference.norm();
    if !(rn.is_finite() && rn > 1e-9) {
        return Err(setting(
            "krl.roll_reference",
            "must be a non-zero finite vector",
        ));
    }
    let reference = reference / rn;
    if !(k.drill_timeout_s.is_finite() && k.drill_timeout_s > 0.0 && k.drill_timeout_s <= 3600.0) {
        return Err(setting("krl.drill_timeout_s", "must be in (0, 3600] s"));
    }
    if !(k.approach_mm.is_finite() && k.approach_mm >= 0.0) {
        return Err(setting("krl.approach_mm", "must be ≥ 0"));
    }
    Ok(reference)
}

/// The program's fixed identifiers: the module split, the derived names, and every fixed
/// name with what it is.
struct Names {
    modular: bool,
    n_modules: usize,
    module_names: Vec<String>,
    base_name: String,
    fixed: Vec<(String, &'static str)>,
}

impl Names {
    /// The fixed names of `program` for `n_holes` holes, checked and unique ignoring case.
    fn new(
        program: &str,
        n_holes: usize,
        holes_per_module: usize,
        mode: Mode,
    ) -> Result<Self, KrlError> {
        let modular = n_holes > holes_per_module;
        let n_modules = n_holes.div_ceil(holes_per_module);
        let width = n_modules.to_string().len().max(3);
        let module_names: Vec<String> = if modular {
            (1..=n_modules)
                .map(|i| derived(program, &format!("_M{i:0width$}")))
                .collect()
        } else {
            Vec::new()
        };
        let base_name = set_base_program(program);
        let mut owners: Vec<&str> = Vec::with_capacity(n_modules + 6);
        let mut reg = Registry::with_capacity(n_modules + 6);
        let take = |reg: &mut Registry,
                    owners: &mut Vec<&str>,
                    ident: &str,
                    tag: usize|
         -> Result<(), KrlError> {
            reg.take(ident, tag).map_err(|first| KrlError::Collision {
                ident: ident.to_string(),
                first: owners[first].to_string(),
                second: owners[tag].to_string(),
            })
        };
        let fixed: Vec<(String, &'static str)> = {
            let mut v = vec![
                (program.to_string(), "the program name (krl.program)"),
                (CYCLE.to_string(), "the drilling-cycle subprogram"),
                (HOME.to_string(), "the home point"),
            ];
            if mode == Mode::Base {
                v.push((base_name.clone(), "the set-base program"));
                v.push((BASE_POINT.to_string(), "the product-frame point"));
            }
            for m in &module_names {
                v.push((m.clone(), "a module name"));
            }
            v
        };
        for (ident, what) in &fixed {
            check_ident(&format!("{what} (derived from krl.program)"), ident)?;
            owners.push(what);
            let tag = owners.len() - 1;
            take(&mut reg, &mut owners, ident, tag)?;
        }
        Ok(Self {
            modular,
            n_modules,
            module_names,
            base_name,
            fixed,
        })
    }
}

/// A hole as error messages name it.
fn hole_what(h: &Hole) -> String {
    format!("hole `{}` (line {})", printable(&h.name), h.line)
}

/// One label per hole (its two points share it), each checked for length and emptiness
/// and unique ignoring case; with the index of each upper-cased label's hole.
fn hole_labels(holes: &[Hole]) -> Result<(Vec<String>, FastMap<String, usize>), KrlError> {
    let mut labels: Vec<String> = Vec::with_capacity(holes.len());
    let mut by_label: FastMap<String, usize> =
        FastMap::with_capacity_and_hasher(holes.len(), Default::default());
    for (i, h) in holes.iter().enumerate() {
        let label = sanitize(&h.name);
        let longest = APPROACH_PREFIX.len().max(TARGET_PREFIX.len()) + label.len();
        if longest > MAX_IDENT {
            return Err(KrlError::Name {
                what: format!("{} gives the point name", hole_what(h)),
                name: format!("{APPROACH_PREFIX}{label}"),
                reason: format!(
                    "has {longest} characters (KRL allows at most {MAX_IDENT}); hole names may have at most {} characters",
                    MAX_IDENT - APPROACH_PREFIX.len()
                ),
            });
        }
        if label.is_empty() {
            return Err(KrlError::Name {
                what: hole_what(h),
                name: String::new(),
                reason: "is empty".into(),
            });
        }
        match by_label.entry(label.to_ascii_uppercase()) {
            std::collections::hash_map::Entry::Occupied(e) => {
                return Err(KrlError::Collision {
                    ident: format!("{APPROACH_PREFIX}{label}"),
                    first: hole_what(&holes[*e.get()]),
                    second: hole_what(h),
                });
            }
            std::collections::hash_map::Entry::Vacant(v) => {
                v.insert(i);
            }
        }
        labels.push(label);
    }
    Ok((labels, by_label))
}

/// A fixed name that reads like a hole's point collides with it.
fn check_fixed_against_holes(
    fixed: &[(String, &str)],
    by_label: &FastMap<String, usize>,
    holes: &[Hole],
) -> Result<(), KrlError> {
    for (ident, what) in fixed {
        for prefix in [APPROACH_PREFIX, TARGET_PREFIX] {
            let n = prefix.len();
            let hole = (ident.len() > n && ident[..n].eq_ignore_ascii_case(prefix))
                .then(|| by_label.get(&ident[n..].to_ascii_uppercase()))
                .flatten();
            if let Some(&j) = hole {
                return Err(KrlError::Collision {
                    ident: ident.clone(),
                    first: hole_what(&holes[j]),
                    second: (*what).to_string(),
                });
            }
        }
    }
    Ok(())
}

/// How hole coordinates in {P} become the written ones: the rotation and translation
/// applied (the identity in mode `base`, the product frame in mode `points`).
struct Placement {
    r_b: Matrix3<f64>,
    t_b: Vector3<f64>,
}

/// Each hole's lines and its two points (approach `approach_mm` out along the axis, and
/// the hole), with the tool frame rolled by `reference`.
fn hole_frames<'a>(
    holes: &[Hole],
    labels: &'a [String],
    placement: &Placement,
    reference: &Vector3<f64>,
    approach_mm: f64,
) -> Result<(Vec<HoleRef<'a>>, Vec<FrameDecl<'a>>), KrlError> {
    let Placement { r_b, t_b } = *placement;
    let mut refs = Vec::with_capacity(holes.len());
    let mut frames = Vec::with_capacity(2 * holes.len());
    for (h, label) in holes.iter().zip(labels) {
        let what = || hole_what(h);
        let r = r_b * rotation(h, reference)?;
        let abc = abc_from_rotation(&Rotation3::from_matrix_unchecked(r));
        let p = r_b * h.p + t_b;
        let a = r_b * (h.p + h.axis.into_inner() * approach_mm) + t_b;
        frames.push(FrameDecl {
            prefix: APPROACH_PREFIX,
            label,
            v: pose6(&a, abc, &what)?,
        });
        frames.push(FrameDecl {
            prefix: TARGET_PREFIX,
            label,
            v: pose6(&p, abc, &what)?,
        });
        refs.push(HoleRef {
            label,
            line: h.line,
        });
    }
    Ok((refs, frames))
}

/// The main program's comments, and the product frame in the current base as written.
fn main_comments(
    cell: &Cell,
    n_holes: usize,
    product_in_base: &Transform,
    mode: Mode,
    names: &Names,
) -> Result<(Vec<String>, [Fixed3; 6]), KrlError> {
    let k = &cell.krl;
    let (tool_no, base_no) = (cell.controller.tool, cell.controller.base);
    let (modular, n_modules, base_name) = (names.modular, names.n_modules, &names.base_name);
    let station = printable(&cell.name);
    let version = env!("CARGO_PKG_VERSION");
    let tool = Kuka::from_transform(&cell.tool.to_transform());
    let tool_text = format!(
        "{{X {},Y {},Z {},A {},B {},C {}}}",
        fx(tool.x, || "tool.x".into())?,
        fx(tool.y, || "tool.y".into())?,
        fx(tool.z, || "tool.z".into())?,
        fx(tool.a, || "tool.a".into())?,
        fx(tool.b, || "tool.b".into())?,
        fx(tool.c, || "tool.c".into())?
    );
    let frame_of = |t: &Transform| -> Result<[Fixed3; 6], KrlError> {
        let kk = Kuka::from_transform(t);
        pose6(&Vector3::new(kk.x, kk.y, kk.z), (kk.a, kk.b, kk.c), &|| {
            "product frame".to_string()
        })
    };
    let pb = frame_of(product_in_base)?;
    let pb_text = format!(
        "{{X {},Y {},Z {},A {},B {},C {}}}",
        pb[0], pb[1], pb[2], pb[3], pb[4], pb[5]
    );
    let mut main_comments = vec![
        format!("reentry {version}: drilling program for station {station}"),
        format!(
            "{} holes{}, approach {} mm, tool TOOL_DATA[{tool_no}] (expected {tool_text})",
            n_holes,
            if modular {
                format!(" in {n_modules} modules of up to {}", k.holes_per_module)
            } else {
                String::new()
            },
            fx(k.approach_mm, || "krl.approach_mm".into())?
        ),
    ];
    match mode {
        Mode::Base => {
            main_comments.push(format!(
                "mode base: hole coordinates in the product frame under BASE_DATA[{base_no}]"
            ));
            main_comments.push(format!(
                "after every re-entry run {base_name} first (it sets BASE_DATA[{base_no}])"
            ));
        }
        Mode::Points => {
            main_comments.push(
                "mode points: coordinates baked in the robot base ($BASE = $NULLFRAME)".into(),
            );
            main_comments.push(format!(
                "product frame used {pb_text}; regenerate after every re-entry"
            ));
        }
    }
    Ok((main_comments, pb))
}

/// What the program's and modules' files are rendered from.
struct Parts<'a> {
    program: &'a str,
    mode: Mode,
    settings: &'a Settings,
    names: &'a Names,
    holes_per_module: usize,
    refs: &'a [HoleRef<'a>],
    frames: &'a [FrameDecl<'a>],
    comments: &'a [String],
}

impl Parts<'_> {
    /// The main program's `.src` and `.dat`: the holes, or the calls of the modules.
    fn main_files(&self) -> Result<[KrlFile; 2], KrlError> {
        let program = self.program;
        let modular = self.names.modular;
        let empty: [String; 0] = [];
        let calls: &[String] = if modular {
            &self.names.module_names
        } else {
            &empty
        };
        let (main_holes, main_frames): (&[HoleRef], &[FrameDecl]) = if modular {
            (&[], &[])
        } else {
            (self.refs, self.frames)
        };
        let src = render(
            &format!("{program}.src"),
            &ProgramSrc {
                name: program,
                comments: self.comments,
                main: Some(&self.settings.main),
                holes: main_holes,
                calls,
                pa: APPROACH_PREFIX,
                pp: TARGET_PREFIX,
                cycle_name: CYCLE,
                cycle: &self.settings.cycle,
            },
        )?;
        let dat = render(
            &format!("{program}.dat"),
            &DataDat {
                name: program,
                comments: &self.comments[..1],
                home: Some(&self.settings.home),
                frames: main_frames,
            },
        )?;
        Ok([src, dat])
    }

    /// Every module's `.src` and `.dat`, in module order.
    fn module_files(&self) -> Result<Vec<KrlFile>, KrlError> {
        let (program, mode) = (self.program, self.mode);
        let holes_per_module = self.holes_per_module;
        let n_holes = self.refs.len();
        let n_modules = self.names.n_modules;
        let (refs, frames, cycle) = (self.refs, self.frames, &self.settings.cycle);
        let version = env!("CARGO_PKG_VERSION");
        // Modules are independent: rendered on rayon's pool, kept in module order.
        let module = |(i, name): (usize, &String)| -> Result<[KrlFile; 2], KrlError> {
            let lo = i * holes_per_module;
            let hi = (lo + holes_per_module).min(n_holes);
            let comments = [format!(
                "reentry {version}: module {} of {n_modules} of {program}, holes {} to {} ({} mode)",
                i + 1,
                lo + 1,
                hi,
                mode
            )];
            let src = render(
                &format!("{name}.src"),
                &ProgramSrc {
                    name,
                    comments: &comments,
                    main: None,
                    holes: &refs[lo..hi],
                    calls: &[],
                    pa: APPROACH_PREFIX,
                    pp: TARGET_PREFIX,
                    cycle_name: CYCLE,
                    cycle,
                },
            )?;
            let dat = render(
                &format!("{name}.dat"),
                &DataDat {
                    name,
                    comments: &comments,
                    home: None,
                    frames: &frames[2 * lo..2 * hi],
                },
            )?;
            Ok([src, dat])
        };
        let rendered: Vec<[KrlFile; 2]> = self
            .names
            .module_names
            .par_iter()
            .enumerate()
            .map(module)
            .collect::<Result<_, _>>()?;
        Ok(rendered.into_iter().flatten().collect())
    }
}

/// The set-base program's `.src` and `.dat` (mode `base`): `BASE_DATA[base_no]` = `pb`.
fn set_base_files(
    program: &str,
    base_name: &str,
    station: &str,
    base_no: u8,
    pb: [Fixed3; 6],
) -> Result<[KrlFile; 2], KrlError> {
    let version = env!("CARGO_PKG_VERSION");
    let comments = [
        format!("reentry {version}: product frame of station {station} in the current robot base"),
        format!("sets BASE_DATA[{base_no}] for {program}; run it after every re-entry"),
    ];
    let src = render(
        &format!("{base_name}.src"),
        &SetBaseSrc {
            name: base_name,
            comments: &comments,
            base: u32::from(base_no),
            point: BASE_POINT,
        },
    )?;
    let dat = render(
        &format!("{base_name}.dat"),
        &DataDat {
            name: base_name,
            comments: &comments[..1],
            home: None,
            frames: &[FrameDecl {
                prefix: "",
                label: BASE_POINT,
                v: pb,
            }],
        },
    )?;
    Ok([src, dat])
}

/// Render the drilling program for `holes` (in {P}).
///
/// `product_in_base` is the product frame in the current robot base: ΔT·B_T_P after a
/// re-entry (`reentry.json` `product_in_base`), or B_T_P (`station.json`) without one. In
/// mode `base` it becomes `BASE_DATA[controller.base]` (the set-base program) and the
/// holes stay in {P}; in mode `points` it is baked into every coordinate.
///
/// The rules are enforced while rendering (identifiers, numbers, ASCII, CRLF); the
/// formatting lint [`super::lint::check_files`] and the KRL loader ([`crate::Program`],
/// strict) verify the result (the tests run both on every rendered program; `reentry krl`
/// runs both before writing).
pub fn render_drilling(
    cell: &Cell,
    holes: &[Hole],
    product_in_base: &Transform,
    mode: Mode,
) -> Result<Vec<KrlFile>, KrlError> {
    let k = &cell.krl;
    let program = k.program.as_str();
    let settings = Settings::check(cell, holes, mode)?;

    // Identifiers: fixed names first, then two per hole.
    let names = Names::new(program, holes.len(), k.holes_per_module, mode)?;

    // Per hole: names, tool frame, the two points.
    let placement = match mode {
        Mode::Base => Placement {
            r_b: Matrix3::identity(),
            t_b: Vector3::zeros(),
        },
        Mode::Points => Placement {
            r_b: *product_in_base.rotation.to_rotation_matrix().matrix(),
            t_b: product_in_base.translation.vector,
        },
    };
    let (labels, by_label) = hole_labels(holes)?;
    check_fixed_against_holes(&names.fixed, &by_label, holes)?;
    let (refs, frames) = hole_frames(
        holes,
        &labels,
        &placement,
        &settings.reference,
        k.approach_mm,
    )?;

    let (comments, pb) = main_comments(cell, holes.len(), product_in_base, mode, &names)?;
    let parts = Parts {
        program,
        mode,
        settings: &settings,
        names: &names,
        holes_per_module: k.holes_per_module,
        refs: &refs,
        frames: &frames,
        comments: &comments,
    };
    let mut files = Vec::with_capacity(2 * names.n_modules + 4);
    files.extend(parts.main_files()?);
    if names.modular {
        files.extend(parts.module_files()?);
    }
    if mode == Mode::Base {
        let station = printable(&cell.name);
        files.extend(set_base_files(
            program,
            &names.base_name,
            &station,
            cell.controller.base,
            pb,
        )?);
    }
    Ok(files)
}
