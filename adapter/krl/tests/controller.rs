//! The controller-side files `reentry controller-files` renders
//! (krl::render::render_controller_files) run in the interpreter:
//! - the KRL EKI server, served through the EthernetKRL model with the generated
//!   EthernetKRL config, answers Cmds written by the adapter's encoder with Acks the
//!   adapter's decoder reads: motions land where they should, LAST survives a reconnect,
//!   stale Ids, unknown Ops, ranges and soft limits are refused with the protocol's codes;
//! - the RSI program switches RSI on around the generated drilling program, which drills
//!   every hole with RSI on.
#![allow(clippy::unwrap_used, clippy::field_reassign_with_default)]

#[path = "support/golden.rs"]
mod golden;

use krl::eki::EkiChannel;
use krl::render::controller::{EKI_CHANNEL, EKI_PROGRAM, RSI_PROGRAM};
use krl::render::rsi_context::runtime_file;
use krl::render::{KrlFile, Mode, render_controller_files, render_drilling};
use krl::rsi::RsiState;
use krl::sim::NominalHost;
use krl::{ErrorKind, Interpreter, Program, Source};
use protocols::common::Cartesian;
use protocols::eki::config::EkiConfig;
use protocols::eki::message::{Ack, Cmd, Op, Pose, Status, code};
use reentry_kinematics::frames::Kuka;
use reentry_station::cell::Cell;
use reentry_station::cell::RsiGeneration;
use std::collections::VecDeque;
use std::sync::{Arc, Mutex};

fn sources(files: &[KrlFile], ext: &[&str]) -> Vec<Source> {
    files
        .iter()
        .filter(|f| ext.iter().any(|e| f.name.ends_with(e)))
        .map(|f| Source::new(f.name.clone(), f.contents.clone()))
        .collect()
}

/// What the scripted client does at an idle step.
enum Step {
    Send(Vec<u8>),
    Disconnect,
}

/// Run the EKI server against `script`; returns the Acks and the host.
fn serve(script: Vec<Step>) -> (Vec<Ack>, NominalHost) {
    let cell = Cell::default();
    let files = render_controller_files(&cell, Some("192.168.1.20")).unwrap();
    let prog = Program::load(&sources(
        &files,
        &[&format!("{EKI_PROGRAM}.src"), &format!("{EKI_PROGRAM}.dat")],
    ))
    .unwrap();
    let xml = files
        .iter()
        .find(|f| f.name == format!("{EKI_CHANNEL}.xml"))
        .unwrap();
    let config = EkiConfig::from_xml(&xml.contents).unwrap();
    let mut h = NominalHost::new();
    h.eki.push(EkiChannel::new(EKI_CHANNEL, config));
    let mut script: VecDeque<Step> = script.into();
    let acks: Arc<Mutex<Vec<Vec<u8>>>> = Arc::default();
    let seen = acks.clone();
    let mut waiting = false;
    h.on_idle(Box::new(move |_t, chans| {
        let ch = &mut chans[0];
        if !ch.is_open() {
            return Ok(());
        }
        if let Some(a) = ch.take_sent() {
            seen.lock().unwrap().push(a);
            waiting = false;
        }
        if waiting {
            return Ok(());
        }
        match script.pop_front() {
            Some(Step::Send(m)) => {
                ch.connect(true);
                ch.receive(&m)
                    .map_err(|e| krl::HostError::new(e.to_string()))?;
                waiting = true;
            }
            Some(Step::Disconnect) => ch.connect(false),
            None => return Err(krl::HostError::new("client done")),
        }
        Ok(())
    }));
    let mut it = Interpreter::new(&prog);
    let e = it.run(&mut h, EKI_PROGRAM).unwrap_err();
    assert_eq!(
        (e.kind, e.message.as_str()),
        (ErrorKind::Host, "client done"),
        "{e}"
    );
    let acks = acks
        .lock()
        .unwrap()
        .iter()
        .map(|a| Ack::decode(a).unwrap_or_else(|e| panic!("{e}: {}", String::from_utf8_lossy(a))))
        .collect();
    (acks, h)
}

fn cmd(id: u32, op: Op) -> Step {
    Step::Send(Cmd { id, op }.to_bytes().unwrap())
}

#[test]
fn generated_eki_server_speaks_the_adapters_protocol() {
    let tool = Cartesian::from_array([250.0, 0.0, 10.0, 0.0, 0.0, 0.0]);
    let base = Cartesian::from_array([1000.0, -200.0, 500.0, 30.0, 0.0, 0.0]);
    // The target in base 2: the TCP at axes near the PTP_AXIS target.
    let k = |c: &Cartesian| Kuka::new(c.x, c.y, c.z, c.a, c.b, c.c);
    let model = reentry_kinematics::robot::RobotModel::kr500_r2830();
    let in_robot = model.fk(&[12.0, -78.0, 83.0, 5.0, 62.0, -18.0]) * k(&tool).to_transform();
    let t = Kuka::from_transform(&(k(&base).to_transform().inverse() * in_robot));
    let target = Cartesian::from_array(t.to_array());
    let axes = [10.0, -80.0, 85.0, 5.0, 60.0, -20.0];
    let (acks, h) = serve(vec![
        cmd(1, Op::Ping),
        cmd(2, Op::PtpAxis { axes, vel: 40.0 }),
        cmd(3, Op::SetTool { tool: 1, frame: tool }),
        cmd(4, Op::SetBase { base: 2, frame: base }),
        cmd(5, Op::Lin { pos: target, vel: 10.0, base: 2, tool: 1 }),
        cmd(6, Op::GetPose { base: 2, tool: 1 }),
        cmd(5, Op::PtpAxis { axes, vel: 40.0 }),
        Step::Disconnect,
        cmd(7, Op::Last),
        Step::Send(br#"<Cmd Id="8" Op="DANCE"/>"#.to_vec()),
        Step::Send(br#"<Cmd Id="9" Op="PTP_AXIS" Vel="250"><Axis A1="0" A2="-90" A3="90" A4="0" A5="90" A6="0"/></Cmd>"#.to_vec()),
        cmd(10, Op::PtpAxis { axes: [0.0, -90.0, 90.0, 0.0, 130.0, 0.0], vel: 10.0 }),
        cmd(11, Op::Ptp { pos: Pose { cart: Cartesian::from_array([9000.0, 0.0, 0.0, 0.0, 0.0, 0.0]), s: None, t: None }, vel: 10.0, base: 0, tool: 0 }),
        // An Id out of range (like the Rust endpoint: the value is there) and none at all.
        Step::Send(br#"<Cmd Id="0" Op="PING"/>"#.to_vec()),
        Step::Send(br#"<Cmd Op="PING"/>"#.to_vec()),
    ]);
    let ids: Vec<u32> = acks.iter().map(|a| a.id).collect();
    assert_eq!(ids, [1, 2, 3, 4, 5, 6, 5, 7, 8, 9, 10, 11, 0, 0]);
    for a in &acks[..6] {
        assert_eq!((a.status, a.code), (Status::Done, code::OK), "{a:?}");
    }
    assert_eq!(acks[1].axis, Some(axes));
    // LIN in base 2 with tool 1: the Ack reports the target back, and the flange is at
    // BASE_DATA[2] · target · inv(TOOL_DATA[1]).
    let reported = acks[4].pos.as_ref().unwrap().cart;
    for (r, t) in reported.to_array().iter().zip(target.to_array()) {
        // The wire carries 6 decimals each way.
        assert!((r - t).abs() < 1e-5, "{reported:?} vs {target:?}");
    }
    let want =
        k(&base).to_transform() * k(&target).to_transform() * k(&tool).to_transform().inverse();
    let got = h.motions.last().unwrap().flange;
    let joints_after_lin = h.motions.last().unwrap().joints;
    // 6-decimal frames on the wire: 1e-6° over ~2 m is 4e-5 mm.
    assert!((got.to_homogeneous() - want.to_homogeneous()).abs().max() < 1e-4);
    assert_eq!(
        acks[5]
            .pos
            .as_ref()
            .unwrap()
            .cart
            .to_array()
            .map(|v| (v * 1e6).round()),
        target.to_array().map(|v| (v * 1e6).round())
    );
    // Id 5 again: stale, not executed (the arm stays).
    assert_eq!(
        (acks[6].status, acks[6].code),
        (Status::Error, code::STALE_ID)
    );
    assert_eq!(h.motions.len(), 3);
    assert_eq!(h.joints, joints_after_lin);
    // After the reconnect LAST still knows Id 5 (6 was GET_POSE, which changes nothing).
    assert_eq!(acks[7].last, Some(5));
    assert_eq!(acks[8].code, code::UNKNOWN_OP);
    assert_eq!(acks[9].code, code::OUT_OF_RANGE);
    assert_eq!(acks[10].code, code::UNREACHABLE);
    assert_eq!(acks[11].code, code::UNREACHABLE);
    assert_eq!(acks[12].code, code::OUT_OF_RANGE);
    assert_eq!(acks[13].code, code::MALFORMED);
    assert!(
        acks[8..]
            .iter()
            .all(|a| a.status == Status::Error && a.msg.is_some())
    );
}

#[test]
fn generated_rsi_program_drills_under_rsi() {
    for g in [
        RsiGeneration::Rsi3,
        RsiGeneration::Rsi4,
        RsiGeneration::Rsi5,
    ] {
        drills_under_rsi(g);
    }
}

/// The RSI program of generation `g` on a controller holding that generation's context
/// file; on one holding the other generation's file it halts before any motion.
fn drills_under_rsi(g: RsiGeneration) {
    // The golden cell of reentry-station's KRL tests (2 holes per module), its first 3 holes.
    let (mut cell, holes, pb) = golden::cell().unwrap();
    cell.controller.rsi = g;
    let holes = &holes[..3];
    let mut files = render_drilling(&cell, holes, &pb, Mode::Points).unwrap();
    files.extend(render_controller_files(&cell, Some("192.168.1.20")).unwrap());
    let mut src = sources(&files, &[".src", ".dat"]);
    src.retain(|s| !s.name.starts_with(EKI_PROGRAM));
    let prog = Program::load(&src).unwrap();
    let run = |held: &str| {
        let mut h = NominalHost::new();
        h.rsi = RsiState::new(&[held]);
        h.wire(cell.krl.drill_out as usize, cell.krl.done_in as usize, 1.0);
        let mut it = Interpreter::new(&prog);
        it.set_frame(
            &mut h,
            &format!("TOOL_DATA[{}]", cell.controller.tool),
            &cell.tool,
        )
        .unwrap();
        let r = it.run(&mut h, RSI_PROGRAM);
        (r, h)
    };
    let (r, h) = run(&runtime_file(g));
    r.unwrap();
    // The drilling program's motions (home, 3 per hole, home) ran with RSI on.
    let drilled: Vec<_> = h
        .motions
        .iter()
        .filter(|m| m.location.file.starts_with(&cell.krl.program))
        .collect();
    assert_eq!(drilled.len(), 2 + 3 * holes.len());
    assert!(drilled.iter().all(|m| m.rsi));
    assert_eq!(h.rsi.cycle_ms(), cell.controller.rsi_cycle_ms);
    assert!(
        h.rsi.active().is_none() && h.rsi.contexts().is_empty(),
        "RSI off and deleted at the end"
    );
    // The other generation's context file does not satisfy RSI_CREATE: HALT, no motion.
    let other = if g.uses_rsix() {
        RsiGeneration::Rsi3
    } else {
        RsiGeneration::Rsi4
    };
    let (r, h) = run(&runtime_file(other));
    assert!(
        r.is_err_and(|e| e.kind == ErrorKind::Host),
        "RSI {}",
        g.as_str()
    );
    assert!(h.motions.is_empty());
}

#[test]
fn a_lin_that_flips_a_turn_bit_is_not_refused() {
    // From A6 = +0.5° a LIN to the pose the arm has at A6 = −0.5° (all else equal) is a
    // 1° wrist turn, reachable; its Turn bit of A6 differs from the current one. Checked
    // with the current pose's S/T the target would need A6 = 359.5°, beyond the limit.
    let model = reentry_kinematics::robot::RobotModel::kr500_r2830();
    let from = [10.0, -80.0, 85.0, 5.0, 60.0, 0.5];
    let to = [10.0, -80.0, 85.0, 5.0, 60.0, -0.5];
    assert_ne!(model.status_turn(&from).1, model.status_turn(&to).1);
    let t = Kuka::from_transform(&model.fk(&to));
    let target = Cartesian::from_array(t.to_array());
    let (acks, h) = serve(vec![
        cmd(
            1,
            Op::PtpAxis {
                axes: from,
                vel: 40.0,
            },
        ),
        cmd(
            2,
            Op::Lin {
                pos: target,
                vel: 10.0,
                base: 0,
                tool: 0,
            },
        ),
    ]);
    assert_eq!(acks.len(), 2);
    for a in &acks {
        assert_eq!((a.status, a.code), (Status::Done, code::OK), "{a:?}");
    }
    let j = h.joints;
    for (a, b) in j.iter().zip(&to) {
        // The target crossed the wire with 6 decimals: 1e-6 mm/° moves the joints < 1e-4°.
        assert!((a - b).abs() < 1e-4, "{j:?} vs {to:?}");
    }
    assert_eq!(
        acks[1].pos.as_ref().and_then(|p| p.t),
        Some(model.status_turn(&to).1)
    );
}
