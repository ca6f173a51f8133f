//! `reentry`: the command-line tool. Parses arguments (clap derive: one source for flags
//! and their docs), wires the core and, for the demo, the mock, and prints results as a
//! table or as `--json`. The only crate that uses `anyhow`.
//!
//! Exit codes: 0 success, 1 a refused input (one-line reason on stderr), 2 bad usage.
#![forbid(unsafe_code)]

mod commands;
mod history_hook;

use clap::Parser;
use std::process::ExitCode;

/// mimalloc instead of the system allocator: loading a 100 000-hole program set builds
/// millions of small syntax-tree nodes on two threads, where glibc's per-thread arenas
/// spent ≈ 20 % of `reentry krl` growing their heaps (`sysmalloc`, `mprotect`) and
/// another ≈ 12 % in `malloc`/`free` (`docs/performance.md`, KRL).
#[global_allocator]
static ALLOC: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() -> ExitCode {
    let cli = commands::Cli::parse();
    commands::init_logging(cli.verbose);
    match commands::run(cli) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {}", one_line(&e));
            ExitCode::from(1)
        }
    }
}

/// The error and its causes on one line.
fn one_line(e: &anyhow::Error) -> String {
    let mut s = e.to_string();
    for cause in e.chain().skip(1) {
        let c = cause.to_string();
        if !s.contains(&c) {
            s.push_str(": ");
            s.push_str(&c);
        }
    }
    s.replace('\n', " ")
}
