//! A KRL EKI server runs against the EthernetKRL model (krl::eki) configured with the
//! adapter's EKI config (protocols::eki::config::EkiConfig::reentry): Cmds the adapter's
//! encoder writes are read field by field through EKI_CheckBuffer/EKI_Get*, the motion
//! runs on the nominal model, and the Ack that EKI_Set*/EKI_Send build decodes with the
//! adapter's decoder.
#![allow(clippy::unwrap_used)]

use krl::eki::EkiChannel;
use krl::sim::NominalHost;
use krl::{ErrorKind, Interpreter, Program, Source};
use protocols::eki::config::EkiConfig;
use protocols::eki::message::{Ack, Cmd, Op, Status};
use std::collections::VecDeque;
use std::sync::{Arc, Mutex};

const SERVER: &str = r#"DEF SRV ( )
DECL EKI_STATUS RET
DECL INT ID, LAST_ID
DECL REAL V
DECL BOOL OK
DECL CHAR OP[16]
DECL E6AXIS TGT
DECL E6AXIS ACT
LAST_ID = 0
RET = EKI_Init("ReEntry")
RET = EKI_Open("ReEntry")
LOOP
  WAIT FOR $FLAG[2]
  WAIT FOR $FLAG[1] OR NOT $FLAG[2]
  IF $FLAG[1] THEN
    $FLAG[1] = FALSE
    OK = StrClear(OP[])
    RET = EKI_GetInt("ReEntry", "Cmd/@Id", ID)
    RET = EKI_GetString("ReEntry", "Cmd/@Op", OP[])
    RET = EKI_SetInt("ReEntry", "Ack/@Id", ID)
    RET = EKI_SetInt("ReEntry", "Ack/@Code", 0)
    RET = EKI_SetString("ReEntry", "Ack/@Status", "DONE")
    IF StrComp(OP[], "PTP_AXIS", #CASE_SENS) THEN
      RET = EKI_GetReal("ReEntry", "Cmd/@Vel", V)
      RET = EKI_GetReal("ReEntry", "Cmd/Axis/@A1", TGT.A1)
      RET = EKI_GetReal("ReEntry", "Cmd/Axis/@A2", TGT.A2)
      RET = EKI_GetReal("ReEntry", "Cmd/Axis/@A3", TGT.A3)
      RET = EKI_GetReal("ReEntry", "Cmd/Axis/@A4", TGT.A4)
      RET = EKI_GetReal("ReEntry", "Cmd/Axis/@A5", TGT.A5)
      RET = EKI_GetReal("ReEntry", "Cmd/Axis/@A6", TGT.A6)
      BAS (#VEL_PTP, V)
      PTP {A1 TGT.A1, A2 TGT.A2, A3 TGT.A3, A4 TGT.A4, A5 TGT.A5, A6 TGT.A6}
      LAST_ID = ID
      ACT = $AXIS_ACT
      RET = EKI_SetReal("ReEntry", "Ack/Axis/@A1", ACT.A1)
      RET = EKI_SetReal("ReEntry", "Ack/Axis/@A2", ACT.A2)
      RET = EKI_SetReal("ReEntry", "Ack/Axis/@A3", ACT.A3)
      RET = EKI_SetReal("ReEntry", "Ack/Axis/@A4", ACT.A4)
      RET = EKI_SetReal("ReEntry", "Ack/Axis/@A5", ACT.A5)
      RET = EKI_SetReal("ReEntry", "Ack/Axis/@A6", ACT.A6)
    ELSE
      IF StrComp(OP[], "LAST", #CASE_SENS) THEN
        RET = EKI_SetInt("ReEntry", "Ack/@Last", LAST_ID)
      ELSE
        IF NOT StrComp(OP[], "PING", #CASE_SENS) THEN
          RET = EKI_SetString("ReEntry", "Ack/@Status", "ERROR")
          RET = EKI_SetInt("ReEntry", "Ack/@Code", 2)
          RET = EKI_SetString("ReEntry", "Ack/Msg", "unknown Op")
        ENDIF
      ENDIF
    ENDIF
    RET = EKI_ClearBuffer("ReEntry", "Cmd")
    RET = EKI_Send("ReEntry", "Ack")
  ENDIF
ENDLOOP
END
"#;

#[test]
fn krl_eki_server_answers_the_adapters_commands() {
    let prog = Program::load(&[Source::new("srv.src", SERVER)]).unwrap();
    let mut h = NominalHost::new();
    h.eki.push(EkiChannel::new(
        "ReEntry",
        EkiConfig::reentry("127.0.0.1", 54600),
    ));
    let target = [10.0, -80.0, 85.0, 5.0, 60.0, -20.0];
    let cmds = [
        Cmd {
            id: 1,
            op: Op::Ping,
        },
        Cmd {
            id: 2,
            op: Op::PtpAxis {
                axes: target,
                vel: 40.0,
            },
        },
        Cmd {
            id: 3,
            op: Op::Last,
        },
    ];
    let mut script: VecDeque<Vec<u8>> = cmds.iter().map(|c| c.to_bytes().unwrap()).collect();
    // An Op the adapter's encoder cannot write: sent raw.
    script.push_back(br#"<Cmd Id="4" Op="DANCE"/>"#.to_vec());
    let acks: Arc<Mutex<Vec<Vec<u8>>>> = Arc::default();
    let seen = acks.clone();
    let mut waiting = false;
    h.on_idle(Box::new(move |_t, chans| {
        let ch = &mut chans[0];
        if !ch.is_open() {
            return Ok(());
        }
        ch.connect(true);
        if let Some(a) = ch.take_sent() {
            seen.lock().unwrap().push(a);
            waiting = false;
        }
        if !waiting {
            match script.pop_front() {
                Some(m) => {
                    ch.receive(&m)
                        .map_err(|e| krl::HostError::new(e.to_string()))?;
                    waiting = true;
                }
                None => return Err(krl::HostError::new("client done")),
            }
        }
        Ok(())
    }));
    let mut it = Interpreter::new(&prog);
    let e = it.run(&mut h, "SRV").unwrap_err();
    assert_eq!(
        (e.kind, e.message.as_str()),
        (ErrorKind::Host, "client done"),
        "{e}"
    );
    let acks: Vec<Ack> = acks
        .lock()
        .unwrap()
        .iter()
        .map(|a| Ack::decode(a).unwrap_or_else(|e| panic!("{e}: {}", String::from_utf8_lossy(a))))
        .collect();
    assert_eq!(acks.len(), 4);
    assert_eq!((acks[0].id, acks[0].status), (1, Status::Done));
    assert_eq!((acks[1].id, acks[1].status), (2, Status::Done));
    assert_eq!(acks[1].axis, Some(target));
    assert_eq!(h.joints, target);
    assert_eq!((acks[2].id, acks[2].last), (3, Some(2)));
    assert_eq!(
        (acks[3].id, acks[3].status, acks[3].code),
        (4, Status::Error, 2)
    );
    assert_eq!(acks[3].msg.as_deref(), Some("unknown Op"));
}

#[test]
fn eki_buffers_flags_and_refusals() {
    let mut ch = EkiChannel::new("ReEntry", EkiConfig::reentry("127.0.0.1", 54600));
    assert!(
        ch.receive(b"<Cmd Id=\"1\" Op=\"PING\"/>").is_err(),
        "closed channel"
    );
    let call =
        |ch: &mut EkiChannel, f: &str, args: &mut [krl::Value]| ch.call(f, args).unwrap().unwrap();
    let s = |t: &str| krl::Value::Str(t.into());
    call(&mut ch, "EKI_INIT", &mut [s("ReEntry")]);
    call(&mut ch, "EKI_OPEN", &mut [s("reentry")]);
    ch.connect(true);
    assert_eq!(ch.take_flags(), vec![(2, false), (2, true)]);
    ch.receive(b"<Cmd Id=\"7\" Op=\"PING\"/>").unwrap();
    ch.receive(b"<Cmd Id=\"8\" Op=\"PING\"/>").unwrap();
    assert_eq!(ch.take_flags(), vec![(1, true), (1, true)]);
    let st = call(
        &mut ch,
        "EKI_CHECKBUFFER",
        &mut [s("ReEntry"), s("Cmd/@Id")],
    );
    assert_eq!(st.field(0), Some(&krl::Value::Int(2)));
    let mut args = [s("ReEntry"), s("Cmd/@Id"), krl::Value::Unset];
    let st = call(&mut ch, "EKI_GETINT", &mut args);
    assert_eq!(
        (args[2].clone(), st.field(0).cloned()),
        (krl::Value::Int(7), Some(krl::Value::Int(1)))
    );
    call(&mut ch, "EKI_CLEARBUFFER", &mut [s("ReEntry"), s("Cmd")]);
    let mut args = [s("ReEntry"), s("Cmd/@Id"), krl::Value::Int(-5)];
    let st = call(&mut ch, "EKI_GETINT", &mut args);
    // Nothing left: Msg_No 1 and the variable unchanged.
    assert_eq!(
        (args[2].clone(), st.field(2).cloned()),
        (krl::Value::Int(-5), Some(krl::Value::Int(1)))
    );
    // Undeclared SEND tag: refused in the status, not sent.
    let st = call(
        &mut ch,
        "EKI_SETINT",
        &mut [s("ReEntry"), s("Ack/@Nope"), krl::Value::Int(1)],
    );
    assert_eq!(st.field(2), Some(&krl::Value::Int(3)));
    // Another channel's name is not this channel's business.
    assert!(ch.call("EKI_INIT", &mut [s("Other")]).is_none());
    assert!(ch.call("STRLEN", &mut [s("ReEntry")]).is_none());
    for _ in 0..16 {
        ch.receive(b"<Cmd Id=\"9\"/>").unwrap();
    }
    assert!(
        ch.receive(b"<Cmd Id=\"10\"/>").is_err(),
        "BUFFERING Limit 16"
    );
}
