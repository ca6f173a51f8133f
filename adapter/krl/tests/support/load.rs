//! The KRL loader's verdict on generated files, as `reentry krl` and `controller-files`
//! take it before writing: strict, and a warning refuses the set.

use krl::render::KrlFile;

/// Load the KRL files of `files` as one program; `linked` names the global procedures
/// without parameters that other programs on the controller provide. The loader's first
/// error or warning.
pub fn load(files: &[KrlFile], linked: &[&str]) -> Result<(), String> {
    let set: Vec<krl::Source> = files
        .iter()
        .filter(|f| {
            let l = f.name.to_ascii_lowercase();
            l.ends_with(".src") || l.ends_with(".dat") || l.ends_with(".sub")
        })
        .map(|f| krl::Source::new(f.name.clone(), f.contents.clone()))
        .collect();
    let mut externals = krl::kuka_externals();
    externals.extend(linked.iter().map(|n| krl::Signature::new(n, &[], 0, None)));
    let prog = krl::Program::load_with_options(&set, &externals, krl::LoadOptions { strict: true })
        .map_err(|e| e.to_string())?;
    match prog.warnings().first() {
        Some(w) => Err(w.to_string()),
        None => Ok(()),
    }
}
