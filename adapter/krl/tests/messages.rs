//! `SET_KRLMSG`/`EXISTS_KRLMSG`/`CLEAR_KRLMSG` with the message types: the message the
//! program issues, its parameters substituted, cleared by its handle.
#![allow(clippy::unwrap_used)]

use krl::sim::NominalHost;
use krl::{Interpreter, Program, Source, Value};

const SRC: &str = "DEF MSGS()
  DECL KRLMSG_T MSG
  DECL KRLMSGPAR_T PAR[3]
  DECL KRLMSGOPT_T OPT
  DECL INT H1, H2
  MSG = {MODUL[] \"DRILL\", NR 12, MSG_TXT[] \"Hole %1 of %2 done%3\"}
  PAR[1] = {PAR_TYPE #VALUE, PAR_INT 7}
  PAR[2] = {PAR_TYPE #VALUE, PAR_TXT[] \"forty\"}
  PAR[3] = {PAR_TYPE #EMPTY}
  OPT = {VL_STOP TRUE, CLEAR_P_RESET TRUE, CLEAR_P_SAW FALSE, LOG_TO_DB FALSE}
  H1 = SET_KRLMSG(#QUIT, MSG, PAR[], OPT)
  H2 = SET_KRLMSG(#NOTIFY, MSG, PAR[], OPT)
  G_BOTH = EXISTS_KRLMSG(H1) AND EXISTS_KRLMSG(H2)
  G_CLEARED = CLEAR_KRLMSG(H1)
  G_GONE = NOT EXISTS_KRLMSG(H1)
  G_AGAIN = CLEAR_KRLMSG(H1)
END
";

const DAT: &str = "DEFDAT MSGS PUBLIC
DECL GLOBAL BOOL G_BOTH=FALSE
DECL GLOBAL BOOL G_CLEARED=FALSE
DECL GLOBAL BOOL G_GONE=FALSE
DECL GLOBAL BOOL G_AGAIN=TRUE
ENDDAT
";

#[test]
fn a_message_is_issued_with_its_parameters_and_cleared_by_handle() {
    let prog =
        Program::load(&[Source::new("msgs.src", SRC), Source::new("msgs.dat", DAT)]).unwrap();
    let mut host = NominalHost::new();
    let mut it = Interpreter::new(&prog);
    it.run(&mut host, "MSGS").unwrap();
    for (e, want) in [
        ("G_BOTH", true),
        ("G_CLEARED", true),
        ("G_GONE", true),
        ("G_AGAIN", false),
    ] {
        assert_eq!(it.eval(&mut host, e).unwrap(), Value::Bool(want), "{e}");
    }
    let m = it.messages();
    assert_eq!(m.len(), 1, "{m:?}");
    assert_eq!(m[0].kind, "NOTIFY");
    assert_eq!(m[0].module, "DRILL");
    assert_eq!(m[0].number, 12);
    assert_eq!(m[0].text, "Hole 7 of forty done");
}
