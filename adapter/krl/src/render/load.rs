//! Every KRL file `reentry krl` and `controller-files` write is first loaded by the KRL
//! loader (`krl`: the lexer, parser and checker that `krl-check` and the interpreter use),
//! strictly: a system name it does not model is an error, and a warning refuses the set.
//! Non-KRL files (XML, the RSI context) are not KRL's to check.

use super::KrlFile;

/// The KRL loader refused a generated set: its first error or warning, naming the file and
/// line.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("generated KRL refused by the KRL loader: {0}")]
pub struct Refused(pub String);

/// Whether `name` is a KRL module file (`.src`, `.dat`, `.sub`).
fn is_krl(name: &str) -> bool {
    let l = name.to_ascii_lowercase();
    l.ends_with(".src") || l.ends_with(".dat") || l.ends_with(".sub")
}

/// Load the KRL files of `files` as one program (a drilling set: `drill.src` and its
/// modules); the first problem as an error naming the file and line. `linked` names the
/// global procedures without parameters that other programs on the controller provide
/// (the RSI program calls the drilling program's main routine).
pub fn check_program(files: &[&KrlFile], linked: &[&str]) -> Result<(), Refused> {
    // Borrowed: the rendered texts (28 MB for 100 000 holes) are not copied.
    let set: Vec<(&str, &str)> = files
        .iter()
        .filter(|f| is_krl(&f.name))
        .map(|f| (f.name.as_str(), f.contents.as_str()))
        .collect();
    if set.is_empty() {
        return Ok(());
    }
    let opts = crate::LoadOptions { strict: true };
    let mut externals = crate::kuka_externals();
    externals.extend(
        linked
            .iter()
            .map(|n| crate::Signature::new(n, &[], 0, None)),
    );
    // Checked as loaded, without keeping the executable program (nothing runs it here).
    let warnings =
        crate::Program::check_texts(&set, &externals, opts).map_err(|e| Refused(e.to_string()))?;
    match warnings.first() {
        Some(w) => Err(Refused(w.to_string())),
        None => Ok(()),
    }
}

/// Load each program of `files` on its own: `NAME.src` with `NAME.dat` (the controller
/// files: the EKI server and the RSI program are separate programs), with `linked` as in
/// [`check_program`].
pub fn check_each_program(files: &[KrlFile], linked: &[&str]) -> Result<(), Refused> {
    let stem = |n: &str| {
        n.rsplit_once('.')
            .map_or(n, |(s, _)| s)
            .to_ascii_lowercase()
    };
    let mut stems: Vec<String> = files
        .iter()
        .filter(|f| is_krl(&f.name))
        .map(|f| stem(&f.name))
        .collect();
    stems.sort();
    stems.dedup();
    for s in stems {
        let set: Vec<&KrlFile> = files.iter().filter(|f| stem(&f.name) == s).collect();
        check_program(&set, linked)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    fn golden(dir: &str) -> Vec<KrlFile> {
        let d = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("tests/golden")
            .join(dir);
        let mut v: Vec<KrlFile> = std::fs::read_dir(&d)
            .into_iter()
            .flatten()
            .flatten()
            .map(|e| KrlFile {
                name: e.file_name().to_string_lossy().into_owned(),
                contents: std::fs::read_to_string(e.path()).unwrap_or_default(),
            })
            .collect();
        v.sort_by(|a, b| a.name.cmp(&b.name));
        assert!(v.len() > 3, "{}", d.display());
        v
    }

    #[test]
    fn the_golden_sets_load_and_a_broken_one_is_refused_by_file_and_line() {
        for d in ["krl/base", "krl/points"] {
            let files = golden(d);
            check_program(&files.iter().collect::<Vec<_>>(), &[]).unwrap();
        }
        for d in ["controller/rsi3", "controller/rsi4", "controller/rsi5"] {
            check_each_program(&golden(d), &["drill"]).unwrap();
            // Without the drilling program linked, the RSI program's call is refused.
            let e = check_each_program(&golden(d), &[]).unwrap_err().to_string();
            assert!(e.contains("reentry_rsi.src:") && e.contains("DRILL"), "{e}");
        }
        let mut files = golden("krl/points");
        let main = files.iter_mut().find(|f| f.name == "drill.src").unwrap();
        main.contents = main
            .contents
            .replacen("\r\nEND", "\r\nNOT_THERE()\r\nEND", 1);
        let e = check_program(&files.iter().collect::<Vec<_>>(), &[])
            .unwrap_err()
            .to_string();
        assert!(e.contains("drill.src:") && e.contains("NOT_THERE"), "{e}");
    }
}
