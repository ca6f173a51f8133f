//! The KRL corpus: small programs in `tests/corpus/` with their expected results
//! (`;EXPECT expr` lines, each must evaluate to TRUE after the run; `;MOTIONS n`) or their
//! expected error (`;ERROR kind line text`). A case is a directory (every `.src`/`.dat`
//! in it is loaded; the entry routine is named like the directory) or a single `.src`
//! file. `;WIRE out in delay` wires `$OUT[out]` to `$IN[in]` in the host. The main file
//! is `NAME.src`, or `NAME.sub` for a submit program (`;CYCLES n`: its LOOP runs n
//! cycles). `;WARNING line text`: the load warns at that line of a case file (with
//! `;STRICT` the load is strict). `;WORDS PTP LIN ...`: the motion statements' words.

#![allow(clippy::unwrap_used)]

use krl::check::LoadOptions;
use krl::sim::NominalHost;
use krl::{ErrorKind, Interpreter, Program, RunOptions, Source, Value, kuka_externals};
use std::path::{Path, PathBuf};

struct Case {
    name: String,
    sources: Vec<Source>,
    expects: Vec<String>,
    error: Option<(ErrorKind, u32, String)>,
    wires: Vec<(usize, usize, f64)>,
    motions: Option<usize>,
    warnings: Vec<(u32, String)>,
    strict: bool,
    cycles: Option<u64>,
    words: Option<Vec<String>>,
    main_file: String,
}

fn kind(s: &str) -> ErrorKind {
    match s {
        "syntax" => ErrorKind::Syntax,
        "check" => ErrorKind::Check,
        "runtime" => ErrorKind::Runtime,
        "host" => ErrorKind::Host,
        other => panic!("unknown error kind {other}"),
    }
}

fn load_case(path: &Path) -> Case {
    let files: Vec<PathBuf> = if path.is_dir() {
        let mut v: Vec<PathBuf> = std::fs::read_dir(path)
            .unwrap()
            .map(|e| e.unwrap().path())
            .collect();
        v.sort();
        v
    } else {
        vec![path.to_path_buf()]
    };
    let name = path.file_stem().unwrap().to_string_lossy().to_string();
    let mut case = Case {
        name: name.clone(),
        sources: vec![],
        expects: vec![],
        error: None,
        wires: vec![],
        motions: None,
        warnings: vec![],
        strict: false,
        cycles: None,
        words: None,
        main_file: format!("{name}.src"),
    };
    for f in files {
        let text = std::fs::read_to_string(&f).unwrap();
        let fname = f.file_name().unwrap().to_string_lossy().to_string();
        let is_sub = fname.eq_ignore_ascii_case(&format!("{name}.sub"));
        if is_sub {
            case.main_file = fname.clone();
        }
        if fname.eq_ignore_ascii_case(&format!("{name}.src")) || is_sub {
            for line in text.trim_start_matches('\u{feff}').lines() {
                if let Some(e) = line.strip_prefix(";WARNING ") {
                    let (l, t) = e.split_once(' ').unwrap();
                    case.warnings.push((l.parse().unwrap(), t.to_string()));
                } else if line.trim() == ";STRICT" {
                    case.strict = true;
                } else if let Some(e) = line.strip_prefix(";CYCLES ") {
                    case.cycles = Some(e.trim().parse().unwrap());
                } else if let Some(e) = line.strip_prefix(";WORDS ") {
                    case.words = Some(e.split_whitespace().map(str::to_string).collect());
                }
                if let Some(e) = line.strip_prefix(";EXPECT ") {
                    case.expects.push(e.to_string());
                } else if let Some(e) = line.strip_prefix(";ERROR ") {
                    let mut it = e.splitn(3, ' ');
                    let k = kind(it.next().unwrap());
                    let l: u32 = it.next().unwrap().parse().unwrap();
                    case.error = Some((k, l, it.next().unwrap_or("").to_string()));
                } else if let Some(e) = line.strip_prefix(";WIRE ") {
                    let v: Vec<&str> = e.split(' ').collect();
                    case.wires.push((
                        v[0].parse().unwrap(),
                        v[1].parse().unwrap(),
                        v[2].parse().unwrap(),
                    ));
                } else if let Some(e) = line.strip_prefix(";MOTIONS ") {
                    case.motions = Some(e.trim().parse().unwrap());
                }
            }
        }
        case.sources.push(Source::new(fname, text));
    }
    case
}

/// Run a case; Err describes how it failed its expectations.
fn run_case(case: &Case) -> Result<(), String> {
    let opts = RunOptions {
        wait_limit_s: 60.0,
        max_statements: 1_000_000,
        submit_cycles: case.cycles,
        ..RunOptions::default()
    };
    let load = LoadOptions {
        strict: case.strict,
    };
    let outcome =
        Program::load_with_options(&case.sources, &kuka_externals(), load).and_then(|prog| {
            let mut failed = vec![];
            for (l, t) in &case.warnings {
                let found = prog
                    .warnings()
                    .iter()
                    .any(|w| w.location.line == *l && w.message.contains(t.as_str()));
                if !found {
                    failed.push(format!(
                        "no warning at line {l} with `{t}` (have {:?})",
                        prog.warnings()
                    ));
                }
            }
            if case.warnings.is_empty() && !prog.warnings().is_empty() {
                failed.push(format!("unexpected warnings {:?}", prog.warnings()));
            }
            let mut host = NominalHost::new();
            for &(o, i, d) in &case.wires {
                host.wire(o, i, d);
            }
            let mut it = Interpreter::with_options(&prog, opts);
            // The file's main routine, as the controller selects it (named like the file or not).
            let main = prog
                .main_routine(&case.main_file)
                .unwrap_or_else(|| case.name.clone());
            it.run(&mut host, &main)?;
            for e in &case.expects {
                match it.eval(&mut host, e) {
                    Ok(Value::Bool(true)) => {}
                    other => failed.push(format!("EXPECT {e}: {other:?}")),
                }
            }
            if let Some(w) = &case.words {
                let got: Vec<&str> = host.motions.iter().map(|m| m.word).collect();
                if got != *w {
                    failed.push(format!("motion words {got:?}, expected {w:?}"));
                }
            }
            if let Some(n) = case.motions
                && host.motions.len() != n
            {
                failed.push(format!("{} motions, expected {n}", host.motions.len()));
            }
            Ok(failed)
        });
    match (&case.error, outcome) {
        (None, Ok(failed)) if failed.is_empty() => Ok(()),
        (None, Ok(failed)) => Err(failed.join("; ")),
        (None, Err(e)) => Err(format!("unexpected error: {e}")),
        (Some(want), Ok(_)) => Err(format!("ran, but expected error {want:?}")),
        (Some((k, l, text)), Err(e)) => {
            let f = e.location.file.to_ascii_lowercase();
            let file_ok = f.ends_with(".src") || f.ends_with(".dat") || f.ends_with(".sub");
            if e.kind == *k
                && e.location.line == *l
                && e.to_string().contains(text.as_str())
                && file_ok
            {
                Ok(())
            } else {
                Err(format!(
                    "expected {k:?} at line {l} containing `{text}`, got {:?}: {e}",
                    e.kind
                ))
            }
        }
    }
}

#[test]
fn corpus() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/corpus");
    let mut entries: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    entries.sort();
    let mut failures = vec![];
    let (mut ok, mut errors) = (0, 0);
    for p in entries {
        let case = load_case(&p);
        assert!(
            case.error.is_some() || !case.expects.is_empty(),
            "{}: no expectations",
            case.name
        );
        if case.error.is_some() {
            errors += 1;
        } else {
            ok += 1;
        }
        if let Err(e) = run_case(&case) {
            failures.push(format!("{}: {e}", case.name));
        }
    }
    assert!(
        failures.is_empty(),
        "{} failing case(s):\n{}",
        failures.len(),
        failures.join("\n")
    );
    assert!(
        ok >= 30 && errors >= 47,
        "corpus shrank: {ok} result cases, {errors} error cases"
    );
}
