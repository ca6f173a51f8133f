//! The KRL loader's verdict on generated files, as `reentry krl` and `controller-files`
//! take it before writing (`krl::render::load`), as a message.

use krl::render::KrlFile;

/// Load the KRL files of `files` as one program; `linked` names the global procedures
/// without parameters that other programs on the controller provide.
pub fn load(files: &[KrlFile], linked: &[&str]) -> Result<(), String> {
    krl::render::load::check_program(&files.iter().collect::<Vec<_>>(), linked)
        .map_err(|e| e.to_string())
}
