//! KRL identifier rules: at most 24 characters of `[A-Za-z0-9_]`, not starting with a digit,
//! not a keyword or predefined name, unique ignoring case (KRL is case-insensitive).
//!
//! [`sanitize`] maps a free-text name (a hole name) onto the identifier alphabet;
//! [`Registry`] hands out identifiers and refuses a second one that equals an earlier one
//! after sanitising, naming both sources. Nothing here shortens or renames silently.

use super::KrlError;
use std::collections::{HashMap, HashSet};
use std::sync::LazyLock;

/// Longest KRL identifier.
pub const MAX_IDENT: usize = 24;

/// Predefined names a generated identifier must not take besides the loader's keywords
/// ([`crate::parser::KEYWORDS`]), upper case: types and global routines, because a
/// declaration named like them is refused by the controller or shadows them.
pub const PREDEFINED: &[&str] = &[
    "AXIS",
    "BAS",
    "BOOL",
    "BRAKE_F",
    "CAST_FROM",
    "CAST_TO",
    "CHAR",
    "CONST_VEL",
    "DIGIN",
    "DISTANCE",
    "E6AXIS",
    "E6POS",
    "FDAT",
    "FRAME",
    "INT",
    "IR_STOPM",
    "IS",
    "LDAT",
    "LOAD",
    "MAXIMUM",
    "MINIMUM",
    "OFF",
    "ON",
    "ONSTART",
    "PATH",
    "PDAT",
    "POS",
    "REAL",
    "SEC",
    "TIME_BLOCK",
    "TOOL_DATA",
    "BASE_DATA",
    "LOAD_DATA",
];

/// [`PREDEFINED`] as a set (identifiers are checked by the hundred thousand).
static PREDEFINED_SET: LazyLock<HashSet<&'static str>> =
    LazyLock::new(|| PREDEFINED.iter().copied().collect());

/// Why a string is not a KRL identifier, or `None` when it is one.
pub fn ident_problem(s: &str) -> Option<String> {
    if s.is_empty() {
        return Some("is empty".into());
    }
    if s.len() > MAX_IDENT {
        return Some(format!(
            "has {} characters (KRL allows at most {MAX_IDENT})",
            s.len()
        ));
    }
    if let Some(c) = s
        .chars()
        .find(|c| !(c.is_ascii_alphanumeric() || *c == '_'))
    {
        return Some(format!(
            "contains `{}` (allowed: A-Z a-z 0-9 _)",
            c.escape_default()
        ));
    }
    if s.as_bytes()[0].is_ascii_digit() {
        return Some("starts with a digit".into());
    }
    let mut buf = [0u8; MAX_IDENT];
    for (d, b) in buf.iter_mut().zip(s.bytes()) {
        *d = b.to_ascii_uppercase();
    }
    let up = std::str::from_utf8(&buf[..s.len()]).unwrap_or("");
    if crate::parser::is_keyword(up) || PREDEFINED_SET.contains(up) {
        return Some("is a KRL keyword or predefined name".into());
    }
    None
}

/// Check an identifier, naming `what` it is in the error.
pub fn check_ident(what: &str, s: &str) -> Result<(), KrlError> {
    match ident_problem(s) {
        None => Ok(()),
        Some(reason) => Err(KrlError::Name {
            what: what.to_string(),
            name: printable(s),
            reason,
        }),
    }
}

/// Map every character outside `[A-Za-z0-9_]` to `_` (the case is kept).
pub fn sanitize(name: &str) -> String {
    if name.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'_') {
        return name.to_string();
    }
    name.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '_' {
                c
            } else {
                '_'
            }
        })
        .collect()
}

pub use reentry_metrology::points::printable;

/// FNV-1a: a fast hasher for the identifier maps (the keys are our own identifiers, so
/// hash flooding is not a concern; SipHash dominated the time of a 100 000-hole program).
#[derive(Debug, Clone, Copy)]
pub struct Fnv(u64);

impl Default for Fnv {
    fn default() -> Self {
        Self(0xcbf2_9ce4_8422_2325)
    }
}

impl std::hash::Hasher for Fnv {
    fn finish(&self) -> u64 {
        self.0
    }

    fn write(&mut self, bytes: &[u8]) {
        for b in bytes {
            self.0 = (self.0 ^ u64::from(*b)).wrapping_mul(0x0100_0000_01b3);
        }
    }
}

/// A hash map with the [`Fnv`] hasher.
pub type FastMap<K, V> = HashMap<K, V, std::hash::BuildHasherDefault<Fnv>>;

/// The identifiers of one generated program, unique ignoring case. Each is taken with a
/// caller-chosen tag (e.g. a hole index) so that a collision can name both sources without
/// building a description for every identifier up front.
#[derive(Debug, Default)]
pub struct Registry {
    taken: FastMap<String, usize>,
}

impl Registry {
    /// An empty registry.
    pub fn new() -> Self {
        Self::default()
    }

    /// An empty registry with room for `n` identifiers.
    pub fn with_capacity(n: usize) -> Self {
        Self {
            taken: FastMap::with_capacity_and_hasher(n, Default::default()),
        }
    }

    /// Take `ident` (already checked with [`check_ident`]) for `tag`; on a clash (equal
    /// ignoring case) returns the tag of the earlier owner.
    pub fn take(&mut self, ident: &str, tag: usize) -> Result<(), usize> {
        match self.taken.entry(ident.to_ascii_uppercase()) {
            std::collections::hash_map::Entry::Occupied(e) => Err(*e.get()),
            std::collections::hash_map::Entry::Vacant(v) => {
                v.insert(tag);
                Ok(())
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn point_prefixes_never_make_a_keyword() {
        assert!(
            PREDEFINED
                .iter()
                .chain(crate::parser::KEYWORDS)
                .all(|r| !r.starts_with("XA_") && !r.starts_with("XP_"))
        );
    }

    #[test]
    fn identifier_rules() {
        assert_eq!(ident_problem("XP_H1"), None);
        assert_eq!(ident_problem("_a1"), None);
        assert!(ident_problem("").is_some());
        assert!(ident_problem("1abc").is_some());
        assert!(ident_problem("a-b").is_some());
        assert!(ident_problem("héllo").is_some());
        assert!(ident_problem("end").is_some());
        assert!(ident_problem("Frame").is_some());
        assert_eq!(ident_problem(&"A".repeat(24)), None);
        assert!(ident_problem(&"A".repeat(25)).is_some());
        // Every word the loader reserves, and every predefined name, in any case.
        for w in crate::parser::KEYWORDS.iter().chain(PREDEFINED) {
            assert!(ident_problem(w).is_some(), "{w}");
            assert!(ident_problem(&w.to_lowercase()).is_some(), "{w}");
        }
    }

    #[test]
    fn sanitising_and_collisions() {
        assert_eq!(sanitize("H-1.2 a"), "H_1_2_a");
        assert_eq!(sanitize("trou°5"), "trou_5");
        let mut r = Registry::new();
        assert_eq!(r.take("XP_H_1", 1), Ok(()));
        assert_eq!(r.take("XP_H_2", 2), Ok(()));
        assert_eq!(r.take("xp_h_1", 3), Err(1));
    }
}
