//! Reading an input text file into a string, the one way every input file is read: the
//! errors name the file (and the line of invalid UTF-8), it stops at a size cap, refuses a
//! NUL byte (a binary file or a device such as `/dev/zero`) and drops a UTF-8 byte-order
//! mark. Parsing is the job of the module that owns the format; writing files is not done
//! here (`reentry_station::fsutil` has the atomic writes and re-exports these functions).

use crate::error::{Error, Location, Result};
use std::io::Read;
use std::path::Path;

/// The largest input file [`read_text`] reads: 1 GiB.
pub const MAX_TEXT_BYTES: u64 = 1 << 30;

/// The UTF-8 byte-order mark some editors put at the start of a file.
const BOM: &[u8] = b"\xEF\xBB\xBF";

/// The whole file as UTF-8 text (without a leading byte-order mark), at most
/// [`MAX_TEXT_BYTES`]; the error names the file.
pub fn read_text(path: &Path) -> Result<String> {
    read_text_capped(path, MAX_TEXT_BYTES)
}

/// [`read_text`] with a cap of `cap` bytes for one kind of file.
pub fn read_text_capped(path: &Path, cap: u64) -> Result<String> {
    let too_big = || {
        Error::input(
            Location::file(path),
            format!("larger than {} MiB, the cap on this input", cap >> 20),
        )
    };
    let ctx = || format!("reading {}", path.display());
    let mut f = std::fs::File::open(path).map_err(|e| Error::io(ctx(), e))?;
    let meta = f.metadata().map_err(|e| Error::io(ctx(), e))?;
    if meta.is_dir() {
        return Err(Error::input(
            Location::file(path),
            "is a directory, not a file",
        ));
    }
    if meta.len() > cap {
        return Err(too_big());
    }
    read_text_from(&mut f, path, cap)
}

/// [`read_text_capped`] of an open file (e.g. one holding a lock); `path` names it.
pub fn read_text_from(f: &mut impl Read, path: &Path, cap: u64) -> Result<String> {
    let too_big = || {
        Error::input(
            Location::file(path),
            format!("larger than {} MiB, the cap on this input", cap >> 20),
        )
    };
    let ctx = || format!("reading {}", path.display());
    let mut buf = Vec::new();
    let mut r = f.take(cap + 1);
    let mut chunk = vec![0u8; 1 << 16];
    loop {
        let n = match r.read(&mut chunk) {
            Ok(0) => break,
            Ok(n) => n,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
            Err(e) => return Err(Error::io(ctx(), e)),
        };
        let part = &chunk[..n];
        if let Some(i) = part.iter().position(|&b| b == 0) {
            let line = line_at(&buf, part, i);
            return Err(Error::input(
                Location::file(path).at_line(line),
                "a NUL byte: not a text file",
            ));
        }
        buf.extend_from_slice(part);
        if buf.len() as u64 > cap {
            return Err(too_big());
        }
    }
    if buf.starts_with(BOM) {
        buf.drain(..BOM.len());
    }
    String::from_utf8(buf).map_err(|e| {
        let bytes = e.as_bytes();
        let at = e.utf8_error().valid_up_to();
        let line = bytes[..at].iter().filter(|&&b| b == b'\n').count() + 1;
        Error::input(Location::file(path).at_line(line), "invalid UTF-8")
    })
}

/// The 1-based line of byte `i` of `part`, which follows `before`.
fn line_at(before: &[u8], part: &[u8], i: usize) -> usize {
    let newlines = |b: &[u8]| b.iter().filter(|&&c| c == b'\n').count();
    newlines(before) + newlines(&part[..i]) + 1
}
