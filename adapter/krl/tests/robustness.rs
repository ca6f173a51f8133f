//! Text from a file never panics the loader or the interpreter: random token soups and
//! random edits of a valid program end in Ok or a located error.
#![allow(clippy::unwrap_used)]

use krl::sim::NominalHost;
use krl::{Interpreter, Program, RunOptions, Source};
use proptest::prelude::*;

const VALID: &str = "&ACCESS RVP\r\nDEF ROB( )\r\nDECL INT i, n\r\nDECL E6POS p\r\nDECL CHAR s[8]\r\nBAS(#INITMOV, 0)\r\nn = 0\r\nFOR i = 1 TO 4 STEP 2\r\n  n = n + i * 2 / 1\r\n  IF (n > 3) AND NOT $IN[1] THEN\r\n    $OUT[n] = TRUE\r\n  ELSE\r\n    WAIT SEC 0.1\r\n  ENDIF\r\nENDFOR\r\np = {X 1500.0, Y 0.0, Z 1800.0, A 0.0, B 90.0, C 0.0}\r\nPTP XHOME\r\nLIN p C_DIS\r\ns[] = \"ab\"\r\nSWITCH n\r\nCASE 4\r\n  n = StrLen(s[])\r\nDEFAULT\r\nENDSWITCH\r\nEND\r\n";

const WORDS: &[&str] = &[
    "DEF",
    "END",
    "DEFDAT",
    "ENDDAT",
    "DECL",
    "INT",
    "REAL",
    "FRAME",
    "E6POS",
    "IF",
    "THEN",
    "ELSE",
    "ENDIF",
    "FOR",
    "TO",
    "STEP",
    "ENDFOR",
    "LOOP",
    "ENDLOOP",
    "EXIT",
    "WAIT",
    "FOR",
    "SEC",
    "PTP",
    "LIN",
    "X",
    "A1",
    "$OUT",
    "$IN",
    "[",
    "]",
    "{",
    "}",
    "(",
    ")",
    ",",
    ":",
    ".",
    "=",
    "==",
    "<>",
    "+",
    "-",
    "*",
    "/",
    "AND",
    "NOT",
    "1",
    "2.5",
    "'H1F'",
    "#BASE",
    "\"s\"",
    "\r\n",
    "\n",
    ";FOLD",
    "&REL 1\n",
    "GLOBAL",
    "DEFFCT",
    "RETURN",
    "ENDFCT",
    "SWITCH",
    "CASE",
    "DEFAULT",
    "ENDSWITCH",
    "BAS",
    "STRUC",
    "ENUM",
    "\u{e9}",
    "'B",
];

fn run(text: &str) {
    if let Ok(p) = Program::load(&[Source::new("rob.src", text)]) {
        let mut h = NominalHost::new();
        let opts = RunOptions {
            max_statements: 10_000,
            wait_limit_s: 1.0,
            ..RunOptions::default()
        };
        let mut it = Interpreter::with_options(&p, opts);
        for r in p.entry_points() {
            let _ = it.run(&mut h, &r);
        }
    }
}

#[test]
fn the_valid_program_runs() {
    let p = Program::load(&[Source::new("rob.src", VALID)]).unwrap();
    let mut h = NominalHost::new();
    Interpreter::new(&p).run(&mut h, "ROB").unwrap();
    assert_eq!(h.motions.len(), 2);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]

    #[test]
    fn token_soup_never_panics(words in proptest::collection::vec(0..WORDS.len(), 0..60)) {
        let mut text = String::from("DEF ROB()\n");
        for w in words {
            text.push_str(WORDS[w]);
            text.push(' ');
        }
        run(&text);
    }

    #[test]
    fn edits_of_a_valid_program_never_panic(cut in 0..VALID.len(), len in 0usize..12, ins in 0..WORDS.len()) {
        let mut t = VALID.as_bytes().to_vec();
        let end = (cut + len).min(t.len());
        t.splice(cut..end, WORDS[ins].bytes());
        run(&String::from_utf8_lossy(&t));
    }
}
