//! `controller-files`: the EthernetKRL config declares every tag the adapter sends (and the
//! server answers with), the KRL server reads and writes exactly the protocol's tags, Op
//! names and codes, the RSI config is the layout the adapter parses and writes, every KRL
//! file passes the checker, the RSI program and context of each RSI generation agree with
//! the config and the stream, and golden files of the default cell per generation
//! (`golden/controller/rsi3|rsi4|rsi5`; regenerate with
//! `UPDATE_GOLDEN=1 cargo test -p reentry-krl --test controller_files`).
#![allow(clippy::field_reassign_with_default)]

use krl::render::controller::{EKI_CHANNEL, EKI_PROGRAM, RSI_CONFIG_FILE, RSI_PROGRAM, eki_config};
use krl::render::lint::check_files;

#[path = "support/load.rs"]
mod load;
use krl::render::rsi_context::{self, RsiContext};
use krl::render::{KrlFile, render_controller_files, rsi_config, write_files};
use protocols::Cartesian;
use protocols::eki::config::{ACK_TAGS, CMD_TAGS, EkiConfig, EkiType};
use protocols::eki::message::{Ack, Cmd, Op, Pose, Status, code, emitted_tags};
use protocols::rsi::config::RsiConfig;
use protocols::rsi::reply::SenLayout;
use protocols::rsi::state::RobLayout;
use reentry_station::cell::{Cell, RsiGeneration};
use std::collections::BTreeSet;
use std::path::Path;

type R<T = ()> = anyhow::Result<T>;

const ADAPTER_IP: &str = "192.168.1.20";

fn files() -> R<(Cell, Vec<KrlFile>)> {
    let mut cell = Cell::default();
    cell.name = "golden".into();
    cell.controller.eki = "192.168.1.10:54600".into();
    let files = render_controller_files(&cell, Some(ADAPTER_IP))?;
    Ok((cell, files))
}

fn file<'a>(files: &'a [KrlFile], name: &str) -> R<&'a str> {
    files
        .iter()
        .find(|f| f.name == name)
        .map(|f| f.contents.as_str())
        .ok_or_else(|| anyhow::anyhow!("no {name}"))
}

fn every_cmd() -> Vec<Cmd> {
    let pos = Cartesian::from_array([1000.0, -20.5, 800.0, 10.0, 80.0, -170.0]);
    let ops = vec![
        Op::PtpAxis {
            axes: [0.0, -90.0, 90.0, 0.0, 90.0, 0.0],
            vel: 30.0,
        },
        Op::Ptp {
            pos: Pose {
                cart: pos,
                s: Some(2),
                t: Some(35),
            },
            vel: 20.0,
            base: 1,
            tool: 1,
        },
        Op::Ptp {
            pos: Pose {
                cart: pos,
                s: None,
                t: None,
            },
            vel: 20.0,
            base: 0,
            tool: 0,
        },
        Op::Lin {
            pos,
            vel: 10.0,
            base: 1,
            tool: 1,
        },
        Op::GetPose { base: 1, tool: 1 },
        Op::SetBase {
            base: 3,
            frame: pos,
        },
        Op::SetTool {
            tool: 2,
            frame: pos,
        },
        Op::Last,
        Op::Ping,
    ];
    ops.into_iter()
        .enumerate()
        .map(|(i, op)| Cmd {
            id: i as u32 + 1,
            op,
        })
        .collect()
}

#[test]
fn eki_config_declares_every_tag_the_adapter_sends() -> R {
    let (cell, files) = files()?;
    let cfg = EkiConfig::from_xml(file(&files, &format!("{EKI_CHANNEL}.xml"))?)?;
    assert_eq!(cfg, eki_config(&cell)?);
    assert!(cfg.check().is_empty(), "{:?}", cfg.check());
    assert_eq!(cfg.internal.port, Some(54600));
    assert_eq!(cfg.internal.ip.as_deref(), Some("192.168.1.10"));
    let mut seen = BTreeSet::new();
    for cmd in every_cmd() {
        let tags = emitted_tags(&cmd.to_bytes()?)?;
        assert!(cfg.undeclared(&tags, true).is_empty(), "{cmd:?}: {tags:?}");
        seen.extend(tags);
    }
    // The commands above use every RECEIVE tag but the message element itself.
    let declared: BTreeSet<String> = CMD_TAGS.iter().map(|(t, _)| t.to_string()).collect();
    assert_eq!(seen, declared);
    // And the Acks the server sends use only SEND tags.
    let mut full = Ack::done(7);
    full.last = Some(6);
    full.pos = Some(Pose {
        cart: Cartesian::from_array([1.0; 6]),
        s: Some(2),
        t: Some(3),
    });
    full.axis = Some([0.0; 6]);
    full.msg = Some("x".into());
    for ack in [full, Ack::error(0, code::MALFORMED, "m")] {
        let tags = emitted_tags(&ack.to_bytes()?)?;
        assert!(cfg.undeclared(&tags, false).is_empty(), "{tags:?}");
    }
    Ok(())
}

/// `(function, tag)` of every `EKI_xxx("ReEntry", "tag", …)` call in the text.
fn eki_calls(text: &str, prefix: &str) -> Vec<(String, String)> {
    let mut out = Vec::new();
    let needle = format!("(\"{EKI_CHANNEL}\", \"");
    for line in text.lines() {
        let Some(i) = line.find(&needle) else {
            continue;
        };
        let head = &line[..i];
        let Some(f) = head.rsplit([' ', '=']).next() else {
            continue;
        };
        if !f.starts_with(prefix) {
            continue;
        }
        let rest = &line[i + needle.len()..];
        let Some(tag) = rest.split('"').next() else {
            continue;
        };
        out.push((f.to_string(), tag.to_string()));
    }
    out
}

#[test]
fn the_krl_server_speaks_exactly_the_protocol() -> R {
    let (_, files) = files()?;
    let src = file(&files, &format!("{EKI_PROGRAM}.src"))?;
    // Reads: every Cmd tag, once, with the getter of its type.
    let gets = eki_calls(src, "EKI_Get");
    assert_eq!(gets.len(), CMD_TAGS.len());
    for ((f, tag), (want, ty)) in gets.iter().zip(CMD_TAGS) {
        assert_eq!(tag, want);
        let getter = match ty {
            EkiType::Int => "EKI_GetInt",
            EkiType::Real => "EKI_GetReal",
            EkiType::String => "EKI_GetString",
            EkiType::Bool => "EKI_GetBool",
        };
        assert_eq!(f, getter, "{tag}");
    }
    // Presence checks for the same tags.
    let checks = eki_calls(src, "EKI_CheckBuffer");
    assert_eq!(
        checks.iter().map(|c| c.1.as_str()).collect::<Vec<_>>(),
        CMD_TAGS.map(|c| c.0)
    );
    // Writes: exactly the Ack tags.
    let sets: BTreeSet<String> = eki_calls(src, "EKI_Set").into_iter().map(|c| c.1).collect();
    let acks: BTreeSet<String> = ACK_TAGS.iter().map(|t| t.to_string()).collect();
    assert_eq!(sets, acks);
    assert!(src.contains(&format!("EKI_Send(\"{EKI_CHANNEL}\", \"Ack\")")));
    // Op names and status words of the protocol.
    for (i, name) in Op::NAMES.iter().enumerate() {
        let line = format!(
            "IF StrComp(OP_TXT[], \"{name}\", #CASE_SENS) THEN\r\n    OP_NO = {}\r\n",
            i + 1
        );
        assert!(src.contains(&line), "{name}");
    }
    for s in [Status::Done, Status::Error] {
        assert!(src.contains(&format!("\"{}\")", s.as_str())));
    }
    // Codes: every CODE the server sets is a protocol code.
    let known = [
        code::OK,
        code::MALFORMED,
        code::UNKNOWN_OP,
        code::OUT_OF_RANGE,
        code::UNREACHABLE,
        code::STALE_ID,
    ];
    let mut used = BTreeSet::new();
    for l in src.lines() {
        if let Some(v) = l.trim().strip_prefix("CODE = ") {
            used.insert(v.trim().parse::<u32>()?);
        }
    }
    assert_eq!(used, known.into_iter().collect());
    // LAST reports LAST_ID, which only completed state-changing commands advance.
    assert!(src.contains("IF (CODE == 0) AND CHANGES THEN\r\n  LAST_ID = CMD_ID\r\n"));
    assert!(src.contains("IF CHANGES AND (CMD_ID <= LAST_ID) THEN\r\n    CODE = 6\r\n"));
    Ok(())
}

#[test]
fn rsi_config_is_the_layout_the_adapter_uses() -> R {
    let (cell, files) = files()?;
    let text = file(&files, RSI_CONFIG_FILE)?;
    let parsed = RsiConfig::from_xml(text)?;
    let model = rsi_config(&cell, Some(ADAPTER_IP))?;
    assert_eq!(parsed, model);
    assert_eq!(parsed.ip_number, ADAPTER_IP);
    assert_eq!(parsed.port, 49152);
    assert_eq!(
        RobLayout::from_config(&parsed),
        RobLayout::from_config(&model)
    );
    assert_eq!(
        SenLayout::from_config(&parsed),
        SenLayout::from_config(&model)
    );
    // A cell naming its own RSI config: that file is what both sides use.
    let dir = tempfile::tempdir()?;
    let mut custom = model.clone();
    custom.sentype = "Custom".into();
    custom.port = 50000;
    std::fs::write(dir.path().join("rsi.xml"), custom.to_xml())?;
    let mut c2 = cell.clone();
    c2.dir = dir.path().to_path_buf();
    c2.controller.rsi_config = Some("rsi.xml".into());
    let f2 = render_controller_files(&c2, None)?;
    assert_eq!(RsiConfig::from_xml(file(&f2, RSI_CONFIG_FILE)?)?, custom);
    Ok(())
}

fn files_for(g: RsiGeneration) -> R<(Cell, Vec<KrlFile>)> {
    let (mut cell, _) = files()?;
    cell.controller.rsi = g;
    let files = render_controller_files(&cell, Some(ADAPTER_IP))?;
    Ok((cell, files))
}

const GENERATIONS: [RsiGeneration; 3] = [
    RsiGeneration::Rsi3,
    RsiGeneration::Rsi4,
    RsiGeneration::Rsi5,
];

#[test]
fn rsi_program_uses_the_generations_types_and_calls() -> R {
    for g in GENERATIONS {
        let (_, files) = files_for(g)?;
        let rsi = file(&files, &format!("{RSI_PROGRAM}.src"))?;
        let (create, on) = match g {
            RsiGeneration::Rsi3 => ("\"ReEntry.rsi\"", "RSI_ON(#ABSOLUTE)\r\n"),
            _ => ("\"ReEntry\"", "RSI_ON(#ABSOLUTE, #IPO_FAST)\r\n"),
        };
        for want in [
            "DECL INT RET\r\n",
            &format!("RET = RSI_CREATE({create}, CONT_ID, TRUE)"),
            "IF RET <> RSIOK THEN",
            on,
            "\r\ndrill ( )\r\nRET = RSI_OFF()\r\nRET = RSI_DELETE(CONT_ID)\r\n",
        ] {
            assert!(rsi.contains(want), "RSI {}: {want}", g.as_str());
        }
        for never in ["RSIERR", "#RSIOK", "ST_", "RSI_SETPUBLICPAR"] {
            assert!(!rsi.contains(never), "RSI {}: {never}", g.as_str());
        }
        let mut names: Vec<&str> = files.iter().map(|f| f.name.as_str()).collect();
        names.retain(|n| n.starts_with("ReEntry.rsi"));
        assert_eq!(names, rsi_context::context_files(g), "RSI {}", g.as_str());
    }
    // 12 ms cycle: #IPO on RSI 4.
    let (mut cell, _) = files()?;
    cell.controller.rsi_cycle_ms = 12;
    let f = render_controller_files(&cell, Some(ADAPTER_IP))?;
    assert!(file(&f, &format!("{RSI_PROGRAM}.src"))?.contains("RSI_ON(#ABSOLUTE, #IPO)\r\n"));
    Ok(())
}

#[test]
fn context_config_and_stream_layout_agree() -> R {
    for g in GENERATIONS {
        let (cell, files) = files_for(g)?;
        let runtime = rsi_context::runtime_file(g);
        let ctx = RsiContext::parse(&runtime, file(&files, &runtime)?)?;
        assert_eq!(ctx.generation.uses_rsix(), g.uses_rsix());
        let rules = ctx.rules().map_err(anyhow::Error::msg)?;
        let config = RsiConfig::from_xml(file(&files, RSI_CONFIG_FILE)?)?;
        assert_eq!(
            rules.disagreements(&config, RSI_CONFIG_FILE),
            Vec::<String>::new()
        );
        assert_eq!(rules.timeout, cell.controller.rsi_timeout);
        // The corrections the stream writes reach POSCORR/AXISCORR in order.
        let rk = [1.0, 2.0, 3.0, 0.1, 0.2, 0.3];
        let ak = [0.5, 0.6, 0.7, 0.8, 0.9, 1.0];
        let sen = SenLayout::from_config(&config);
        let _ = sen;
        assert_eq!(rules.route(&config.receive, &rk, &ak), (rk, ak));
        assert!(rules.stop_wired(&config.receive));
        // Limits: the cell's, the monitors never tighter.
        let t = cell.rsi.max_translation_mm;
        assert_eq!(rules.pos_upper, [t; 3]);
        assert_eq!(rules.pos_lower, [-t; 3]);
        assert_eq!(rules.ax_upper, [cell.rsi.max_axis_deg; 6]);
        assert!(rules.check(&[t, t, t, 0.99, 0.99, 0.99], &[2.0; 6]).is_ok());
        assert!(
            rules
                .check(&[t + 0.01, 0.0, 0.0, 0.0, 0.0, 0.0], &[0.0; 6])
                .is_err()
        );
        assert!(
            rules
                .check(&[0.0; 6], &[0.0, 0.0, -2.01, 0.0, 0.0, 0.0])
                .is_err()
        );
        // RSI 3 ships the RSI Visual model and diagram: well-formed, same objects.
        if !g.uses_rsix() {
            let model = file(&files, "ReEntry.rsi")?;
            let diagram = file(&files, "ReEntry.rsi.diagram")?;
            for o in &ctx.objects {
                assert!(
                    model.contains(&format!("<rSIElement name=\"{}\"", o.id)),
                    "{}",
                    o.id
                );
                assert!(
                    diagram.contains(&format!("name=\"//{}\"", o.id)),
                    "{}",
                    o.id
                );
            }
            assert_eq!(diagram.matches("<rSISignalConnector").count(), 13);
        }
        // A config whose channels moved disagrees with the context.
        let mut moved = config.clone();
        for e in &mut moved.receive {
            if e.tag == "RKorr.X" {
                e.tag = "RKorr.Y".into();
            } else if e.tag == "RKorr.Y" {
                e.tag = "RKorr.X".into();
            }
        }
        let d = rules.disagreements(&moved, RSI_CONFIG_FILE);
        assert_eq!(d.len(), 2, "{d:?}");
        assert!(!rules.disagreements(&config, "Other.xml").is_empty());
    }
    Ok(())
}

#[test]
fn context_parser_refuses_what_it_cannot_model() {
    let bad = [
        (
            "<RSIObjects><RSIObject ObjType=\"PID\" ObjTypeID=\"9\" ObjID=\"PID1\"/></RSIObjects>",
            "PID",
        ),
        (
            "<RSIObjects><RSIObject ObjType=\"ETHERNET\" ObjID=\"E\"><Inputs><Input InIdx=\"0\" OutObjID=\"E\" OutIdx=\"1\"/></Inputs></RSIObject></RSIObjects>",
            "below 1",
        ),
        ("<nope/>", "root"),
        ("<RSIObjects><RSIObject", "XML"),
    ];
    for (text, why) in bad {
        let e = RsiContext::parse("c.rsi.xml", text)
            .map(|_| ())
            .map_err(|e| e.to_string());
        assert!(
            e.as_ref()
                .is_err_and(|m| m.starts_with("c.rsi.xml: ") && m.contains(why)),
            "{why}: {e:?}"
        );
    }
    // No Timeout, a link from another object: refused by the rules.
    let no_timeout = RsiContext::parse(
        "c.rsix",
        "<RsiContext><RsiObjects><RsiObject ObjType=\"Ethernet\" ObjId=\"E\"/></RsiObjects></RsiContext>",
    );
    assert!(no_timeout.is_ok_and(|c| c.rules().is_err_and(|m| m.contains("Timeout"))));
}

#[test]
fn every_krl_file_passes_the_checker_and_refusals() -> R {
    let (cell, files) = files()?;
    check_files(&files)?;
    let each = |files: &[KrlFile], linked: &[&str]| -> Result<(), String> {
        for stem in [EKI_PROGRAM, RSI_PROGRAM] {
            let set: Vec<KrlFile> = files
                .iter()
                .filter(|f| f.name.starts_with(&format!("{stem}.")))
                .cloned()
                .collect();
            load::load(&set, linked)?;
        }
        Ok(())
    };
    each(&files, &[&cell.krl.program]).map_err(anyhow::Error::msg)?;
    // Without the drilling program the RSI program's call is unresolved.
    assert!(each(&files, &[]).is_err_and(|e| e.to_ascii_lowercase().contains("drill")));
    // RSI 3+ returns INT: an RSI 2 `DECL RSIERR` in the RSI program is refused.
    let mut rsi2 = files.clone();
    for f in rsi2.iter_mut().filter(|f| f.name == "reentry_rsi.src") {
        f.contents = f.contents.replacen("DECL INT RET", "DECL RSIERR RET", 1);
        assert!(f.contents.contains("DECL RSIERR RET"), "{}", f.contents);
    }
    assert!(
        each(&rsi2, &[&cell.krl.program]).is_err_and(|e| e.contains("RSIERR")),
        "{:?}",
        each(&rsi2, &[&cell.krl.program])
    );
    for f in &files {
        assert!(
            f.contents.is_ascii() && f.contents.ends_with("\r\n"),
            "{}",
            f.name
        );
        assert!(!f.contents.replace("\r\n", "").contains('\n'), "{}", f.name);
    }
    // The controller needs a real address of the adapter.
    let e = render_controller_files(&cell, None)
        .map(|_| ())
        .map_err(|e| e.to_string());
    assert!(e.is_err_and(|e| e.contains("rsi_listen")));
    let mut bad = cell.clone();
    bad.controller.eki = "nowhere".into();
    assert!(render_controller_files(&bad, Some(ADAPTER_IP)).is_err());
    Ok(())
}

#[test]
fn golden_controller_files() -> R {
    for g in GENERATIONS {
        golden_for(g)?;
    }
    Ok(())
}

fn golden_for(g: RsiGeneration) -> R {
    let (_, files) = files_for(g)?;
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/golden/controller")
        .join(format!("rsi{}", g.as_str()));
    if std::env::var_os("UPDATE_GOLDEN").is_some() {
        if dir.exists() {
            std::fs::remove_dir_all(&dir)?;
        }
        write_files(&dir, &files)?;
        return Ok(());
    }
    let mut on_disk: Vec<String> = std::fs::read_dir(&dir)?
        .map(|e| Ok(e?.file_name().to_string_lossy().into_owned()))
        .collect::<std::io::Result<_>>()?;
    on_disk.sort();
    let mut names: Vec<String> = files.iter().map(|f| f.name.clone()).collect();
    names.sort();
    assert_eq!(on_disk, names, "UPDATE_GOLDEN=1 regenerates");
    for f in &files {
        let want = std::fs::read_to_string(dir.join(&f.name))?;
        assert!(
            want == f.contents,
            "{} differs (UPDATE_GOLDEN=1 regenerates)",
            f.name
        );
    }
    Ok(())
}
