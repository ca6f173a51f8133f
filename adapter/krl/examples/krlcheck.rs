//! Load and check KRL files: `cargo run -p reentry-krl --example krlcheck FILE...`
//! prints `ok` or the first error (`file:line: message`).

use std::process::ExitCode;

fn main() -> ExitCode {
    let files: Vec<String> = std::env::args().skip(1).collect();
    match krl::Program::load_files(&files) {
        Ok(p) => {
            println!("ok: {}", p.entry_points().join(", "));
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("{e}");
            ExitCode::FAILURE
        }
    }
}
