//! `<Cmd>`/`<Ack>`: exact wire form per operation, decode of what we encode, typed errors,
//! and the check that every tag the encoders can emit is declared in the generated
//! EthernetKRL config.

use protocols::Cartesian;
use protocols::EncodeError;
use protocols::eki::config::{ACK_TAGS, CMD_TAGS, EkiConfig};
use protocols::eki::deframe::Deframer;
use protocols::eki::message::{Ack, Cmd, MessageError, Op, Pose, Status, code, emitted_tags};

fn cart() -> Cartesian {
    Cartesian::from_array([1500.25, -20.5, 1200.0, 180.0, -0.000_000_1, 90.125])
}

/// One command of each operation, with every optional field set.
fn all_ops() -> Vec<Cmd> {
    let ops = vec![
        Op::PtpAxis {
            axes: [0.0, -90.0, 90.0, 0.0, 90.0, 0.0],
            vel: 20.0,
        },
        Op::Ptp {
            pos: Pose {
                cart: cart(),
                s: Some(2),
                t: Some(35),
            },
            vel: 50.0,
            base: 3,
            tool: 1,
        },
        Op::Lin {
            pos: cart(),
            vel: 5.0,
            base: 0,
            tool: 16,
        },
        Op::GetPose { base: 32, tool: 0 },
        Op::SetBase {
            base: 1,
            frame: cart(),
        },
        Op::SetTool {
            tool: 2,
            frame: cart(),
        },
        Op::Last,
        Op::Ping,
    ];
    ops.into_iter()
        .enumerate()
        .map(|(i, op)| Cmd {
            id: i as u32 + 40,
            op,
        })
        .collect()
}

fn full_ack() -> Ack {
    Ack {
        id: 42,
        status: Status::Error,
        code: code::UNREACHABLE,
        last: Some(41),
        pos: Some(Pose {
            cart: cart(),
            s: Some(6),
            t: Some(0),
        }),
        axis: Some([1.0, 2.0, 3.0, 4.0, 5.0, 6.0]),
        msg: Some("target <out> of reach & \"more\"".into()),
    }
}

#[test]
fn wire_form_of_each_operation() {
    let wire: Vec<String> = all_ops()
        .iter()
        .map(|c| String::from_utf8(c.to_bytes().unwrap()).unwrap())
        .collect();
    let p = "X=\"1500.250000\" Y=\"-20.500000\" Z=\"1200.000000\" A=\"180.000000\" \
             B=\"0.000000\" C=\"90.125000\"";
    assert_eq!(
        wire,
        vec![
            "<Cmd Id=\"40\" Op=\"PTP_AXIS\" Vel=\"20.000000\"><Axis A1=\"0.000000\" \
             A2=\"-90.000000\" A3=\"90.000000\" A4=\"0.000000\" A5=\"90.000000\" \
             A6=\"0.000000\"/></Cmd>"
                .to_string(),
            format!(
                "<Cmd Id=\"41\" Op=\"PTP\" Vel=\"50.000000\" Base=\"3\" Tool=\"1\"><Pos {p} \
                 S=\"2\" T=\"35\"/></Cmd>"
            ),
            format!(
                "<Cmd Id=\"42\" Op=\"LIN\" Vel=\"5.000000\" Base=\"0\" Tool=\"16\"><Pos {p}/></Cmd>"
            ),
            "<Cmd Id=\"43\" Op=\"GET_POSE\" Base=\"32\" Tool=\"0\"></Cmd>".to_string(),
            format!("<Cmd Id=\"44\" Op=\"SET_BASE\" Base=\"1\"><Pos {p}/></Cmd>"),
            format!("<Cmd Id=\"45\" Op=\"SET_TOOL\" Tool=\"2\"><Pos {p}/></Cmd>"),
            "<Cmd Id=\"46\" Op=\"LAST\"></Cmd>".to_string(),
            "<Cmd Id=\"47\" Op=\"PING\"></Cmd>".to_string(),
        ]
    );
    assert_eq!(
        String::from_utf8(full_ack().to_bytes().unwrap()).unwrap(),
        format!(
            "<Ack Id=\"42\" Status=\"ERROR\" Code=\"4\" Last=\"41\"><Pos {p} S=\"6\" T=\"0\"/>\
             <Axis A1=\"1.000000\" A2=\"2.000000\" A3=\"3.000000\" A4=\"4.000000\" \
             A5=\"5.000000\" A6=\"6.000000\"/><Msg>target &lt;out&gt; of reach &amp; \
             &quot;more&quot;</Msg></Ack>"
        )
    );
    assert_eq!(
        Ack::done(7).to_bytes().unwrap(),
        b"<Ack Id=\"7\" Status=\"DONE\" Code=\"0\"></Ack>"
    );
}

#[test]
fn decode_what_we_encode() {
    for c in all_ops() {
        let back = Cmd::decode(&c.to_bytes().unwrap()).unwrap();
        // -0.0000001 is written as 0.000000.
        let mut expect = c.clone();
        let fix = |k: &mut Cartesian| k.b = 0.0;
        match &mut expect.op {
            Op::Ptp { pos, .. } => fix(&mut pos.cart),
            Op::Lin { pos, .. } => fix(pos),
            Op::SetBase { frame, .. } | Op::SetTool { frame, .. } => fix(frame),
            _ => {}
        }
        assert_eq!(back, expect);
        assert_eq!(Cmd::peek_id(&c.to_bytes().unwrap()), Some(c.id));
    }
    let a = full_ack();
    let mut back = Ack::decode(&a.to_bytes().unwrap()).unwrap();
    back.pos.as_mut().unwrap().cart.b = a.pos.unwrap().cart.b;
    assert_eq!(back, a);
    assert_eq!(
        Ack::decode(&Ack::done(3).to_bytes().unwrap()).unwrap(),
        Ack::done(3)
    );
}

#[test]
fn decode_is_tolerant_of_layout_and_strict_on_content() {
    // What a KRL EKI_Send may produce: other attribute order, whitespace, extra children.
    let krl = b"<Ack Code=\"0\" Status=\"DONE\" Id=\"9\">\r\n  <Axis A6=\"6\" A5=\"5\" A4=\"4\" \
                A3=\"3\" A2=\"2\" A1=\"1\"/>\n  <Extra/>\n</Ack>";
    let a = Ack::decode(krl).unwrap();
    assert_eq!((a.id, a.status, a.code), (9, Status::Done, 0));
    assert_eq!(a.axis, Some([1.0, 2.0, 3.0, 4.0, 5.0, 6.0]));
    assert_eq!(a.pos, None);

    // Declared but unset elements of a KRL EKI_Send come with empty values: absent.
    let unset = b"<Ack Id=\"3\" Status=\"DONE\" Code=\"0\" Last=\"\"><Pos X=\"\" Y=\"\" Z=\"\" \
                  A=\"\" B=\"\" C=\"\" S=\"\" T=\"\"/><Axis A1=\"\"/><Msg></Msg></Ack>";
    assert_eq!(Ack::decode(unset).unwrap(), Ack::done(3));
    assert!(Ack::decode(b"<Ack Id=\"3\" Status=\"DONE\" Code=\"0\"><Pos X=\"1\"/></Ack>").is_err());

    let err = |s: &str| Cmd::decode(s.as_bytes()).unwrap_err();
    assert_eq!(err("<Cmd Op=\"PING\"/>"), MessageError::Missing("Cmd/@Id"));
    assert_eq!(
        err("<Cmd Id=\"1\" Op=\"JUMP\"/>"),
        MessageError::UnknownOp("JUMP".into())
    );
    assert_eq!(err("<Cmd Id=\"1\" Op=\"JUMP\"/>").code(), code::UNKNOWN_OP);
    assert_eq!(
        err("<Cmd Id=\"1\" Op=\"LIN\" Vel=\"5\" Base=\"0\" Tool=\"1\"/>"),
        MessageError::Missing("Cmd/Pos")
    );
    assert!(matches!(
        err(
            "<Cmd Id=\"1\" Op=\"PTP_AXIS\" Vel=\"NaN\"><Axis A1=\"0\" A2=\"0\" A3=\"0\" A4=\"0\" \
             A5=\"0\" A6=\"0\"/></Cmd>"
        ),
        MessageError::Invalid {
            field: "Cmd/@Vel",
            ..
        }
    ));
    assert_eq!(
        err(
            "<Cmd Id=\"1\" Op=\"PTP_AXIS\" Vel=\"1\"><Axis A1=\"0\" A2=\"0\" A3=\"0\" A4=\"0\" \
             A5=\"0\"/></Cmd>"
        ),
        MessageError::Missing("Cmd/Axis/@A6")
    );
    assert!(matches!(
        err("<Cmd Id=\"99999999999\" Op=\"PING\"/>"),
        MessageError::Invalid {
            field: "Cmd/@Id",
            ..
        }
    ));
    assert!(matches!(
        err("<Ack Id=\"1\"/>"),
        MessageError::WrongRoot { .. }
    ));
    assert!(matches!(
        err("<Cmd Id=\"1\" Op=\"PING\">"),
        MessageError::NotXml(_)
    ));
    assert_eq!(Cmd::peek_id(b"<Cmd Id=\"5\" Op=\"JUMP\"/>"), Some(5));
    assert!(matches!(
        Ack::decode(b"<Ack Id=\"1\" Status=\"MAYBE\" Code=\"0\"/>"),
        Err(MessageError::Invalid {
            field: "Ack/@Status",
            ..
        })
    ));
}

#[test]
fn encoder_refuses_out_of_range_and_non_finite() {
    let cmd = |id, op| Cmd { id, op };
    let mut out = b"x".to_vec();
    let bad = [
        cmd(0, Op::Ping),
        cmd(
            1,
            Op::PtpAxis {
                axes: [0.0; 6],
                vel: 0.0,
            },
        ),
        cmd(
            1,
            Op::PtpAxis {
                axes: [0.0; 6],
                vel: 100.5,
            },
        ),
        cmd(1, Op::GetPose { base: 33, tool: 0 }),
        cmd(
            1,
            Op::SetBase {
                base: 0,
                frame: cart(),
            },
        ),
        cmd(
            1,
            Op::SetTool {
                tool: 17,
                frame: cart(),
            },
        ),
        cmd(
            1,
            Op::Ptp {
                pos: Pose {
                    cart: cart(),
                    s: Some(8),
                    t: None,
                },
                vel: 1.0,
                base: 0,
                tool: 0,
            },
        ),
    ];
    for c in bad {
        assert!(
            matches!(c.encode(&mut out), Err(EncodeError::OutOfRange { .. })),
            "{c:?}"
        );
        assert_eq!(out, b"x");
    }
    let nan = cmd(
        1,
        Op::Lin {
            pos: Cartesian {
                y: f64::INFINITY,
                ..cart()
            },
            vel: 1.0,
            base: 0,
            tool: 0,
        },
    );
    assert_eq!(
        nan.encode(&mut out),
        Err(EncodeError::NonFinite {
            field: "Cmd/Pos/@Y".into()
        })
    );
    assert_eq!(out, b"x");
    let mut a = full_ack();
    a.axis = Some([f64::NAN; 6]);
    assert_eq!(
        a.encode(&mut out),
        Err(EncodeError::NonFinite {
            field: "Ack/Axis/@A1".into()
        })
    );
    a = full_ack();
    a.msg = Some("m".repeat(20_000));
    assert!(matches!(
        a.encode(&mut out),
        Err(EncodeError::OutOfRange { .. })
    ));
    assert_eq!(out, b"x");
}

#[test]
fn every_emitted_tag_is_declared_in_the_generated_config() {
    let cfg = EkiConfig::reentry("10.1.1.1", 54600);
    let mut seen_cmd = std::collections::BTreeSet::new();
    for c in all_ops() {
        let tags = emitted_tags(&c.to_bytes().unwrap()).unwrap();
        assert_eq!(cfg.undeclared(&tags, true), Vec::<&str>::new(), "{c:?}");
        seen_cmd.extend(tags);
    }
    let tags = emitted_tags(&full_ack().to_bytes().unwrap()).unwrap();
    assert_eq!(cfg.undeclared(&tags, false), Vec::<&str>::new());
    // The static lists are exactly what the encoders can emit: nothing declared in vain.
    let cmd_list: std::collections::BTreeSet<String> =
        CMD_TAGS.iter().map(|(t, _)| t.to_string()).collect();
    assert_eq!(seen_cmd, cmd_list);
    let ack_list: std::collections::BTreeSet<String> =
        ACK_TAGS.iter().map(|t| t.to_string()).collect();
    assert_eq!(
        tags.into_iter().collect::<std::collections::BTreeSet<_>>(),
        ack_list
    );
    // And the check notices a config that lacks one.
    let mut short = cfg.clone();
    short.receive.retain(|e| e.tag != "Cmd/Pos/@T");
    let t = emitted_tags(&all_ops()[1].to_bytes().unwrap()).unwrap();
    assert_eq!(short.undeclared(&t, true), vec!["Cmd/Pos/@T"]);
    assert!(!short.check().is_empty());
}

#[test]
fn messages_survive_the_deframer() {
    let mut stream = Vec::new();
    for c in all_ops() {
        c.encode(&mut stream).unwrap();
        stream.extend_from_slice(b"\r\n");
    }
    let mut d = Deframer::new();
    let mut got = Vec::new();
    for chunk in stream.chunks(7) {
        d.push(chunk);
        while let Some(m) = d.next_message() {
            got.push(Cmd::decode(&m.unwrap()).unwrap().id);
        }
    }
    assert_eq!(got, (40..48).collect::<Vec<_>>());
}
