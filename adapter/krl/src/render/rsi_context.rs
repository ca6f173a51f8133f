//! The RSI context `RSI_CREATE` loads: which RSI objects the controller runs, their
//! parameters and how their signals are linked, per RSI generation
//! ([`RsiGeneration`], the cell's `controller.rsi`).
//!
//! The context the adapter needs is small: the Ethernet object (its `ConfigFile` is the
//! RSI Ethernet config, its `Timeout` the late packets in a row after which the controller
//! stops), the Cartesian correction `POSCORR` fed by the `RKorr` values of the config's
//! RECEIVE list, the axis correction `AXISCORR` fed by `AK`, a monitor for each of them
//! (`POSCORRMON`, `AXISCORRMON`) and `STOP` fed by `Stop`. Channel `n` of a RECEIVE
//! element (`INDX="n"`) is output `n` of the Ethernet object.
//!
//! Files written (from the RSI 3/4 facts in public controller set-ups, not copied):
//! - RSI 3: `NAME.rsi.xml` (root `RSIObjects`, `RSIObject ObjType ObjTypeID ObjID`,
//!   inputs and parameter indices from 1) is what the controller runs; `NAME.rsi` is the
//!   same model for RSI Visual (`rSIModel`, ports named `CorrX`/`Out1`…), `NAME.rsi.diagram`
//!   its drawing (one shape per object, one connector per link).
//! - RSI 4 and 5: one `NAME.rsix` (root `RsiContext` in namespace `RsiContext`, objects in
//!   `RsiObjects`, `ObjTypeId`/`ObjId`, indices from 0). RSI Visual adds its blueprint
//!   collection when it saves; the controller needs only the objects.
//!
//! Parameter values: POSCORR `LowerLim`/`UpperLim` X Y Z = ∓`rsi.max_translation_mm`
//! (the adapter's own per-value limit); AXISCORR `LowerLimAi`/`UpperLimAi` =
//! ∓`rsi.max_axis_deg`; the rotation limit `MaxRotAngle` is a total angle, and a rotation
//! whose A, B, C are each within ±`rsi.max_rotation_deg` turns by at most their sum, so it
//! is 3·`max_rotation_deg`; POSCORRMON `MaxTrans` (a Euclidean length) is
//! √3·`max_translation_mm`, the length of a correction at the limit on all three axes;
//! AXISCORRMON `MaxAi` = `max_axis_deg`. The monitors are thus a backstop behind the
//! correction objects and the adapter's own limits, never tighter than either.
//!
//! Uncertain and stated: the object type ids of POSCORR (27), POSCORRMON (81) and STOP (18)
//! come from RSI Visual blueprints in public `.rsix` files; RSI 3 parameter indices of
//! POSCORR/POSCORRMON are not in any public RSI 3 context and follow the RSI 4 order
//! (from 1). An integrator opening the context in RSI Visual sees and can fix them.

use super::{KrlError, setting};
use protocols::rsi::config::{ConfigElement, Index, RsiConfig};
use quick_xml::Reader;
use quick_xml::events::{BytesStart, Event};
use reentry_station::cell::{Cell, RsiGeneration};
use std::fmt::Write as _;

/// Name of the context (the file names and `RSI_CREATE`'s argument derive from it).
pub const CONTEXT_NAME: &str = "ReEntry";

/// Kinds of RSI object the context uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ObjKind {
    /// `ETHERNET`: the UDP exchange, outputs = RECEIVE channels.
    Ethernet,
    /// `POSCORR`: Cartesian correction (inputs CorrX..CorrC).
    PosCorr,
    /// `POSCORRMON`: stops when the Cartesian correction exceeds its maxima.
    PosCorrMon,
    /// `AXISCORR`: axis correction (inputs CorrA1..CorrA6).
    AxisCorr,
    /// `AXISCORRMON`: stops when an axis correction exceeds its maximum.
    AxisCorrMon,
    /// `STOP`: ends the RSI motion when its input is not 0.
    Stop,
}

impl ObjKind {
    const ALL: [ObjKind; 6] = [
        Self::Ethernet,
        Self::PosCorr,
        Self::PosCorrMon,
        Self::AxisCorr,
        Self::AxisCorrMon,
        Self::Stop,
    ];

    /// The object type id (the same in every generation).
    pub fn type_id(self) -> u32 {
        match self {
            Self::Ethernet => 64,
            Self::PosCorr => 27,
            Self::PosCorrMon => 81,
            Self::AxisCorr => 33,
            Self::AxisCorrMon => 82,
            Self::Stop => 18,
        }
    }

    /// `ObjType` as the generation writes it (`POSCORR` / `PosCorr`).
    pub fn type_name(self, g: RsiGeneration) -> &'static str {
        let (old, new) = match self {
            Self::Ethernet => ("ETHERNET", "Ethernet"),
            Self::PosCorr => ("POSCORR", "PosCorr"),
            Self::PosCorrMon => ("POSCORRMON", "PosCorrMon"),
            Self::AxisCorr => ("AXISCORR", "AxisCorr"),
            Self::AxisCorrMon => ("AXISCORRMON", "AxisCorrMon"),
            Self::Stop => ("STOP", "Stop"),
        };
        if g.uses_rsix() { new } else { old }
    }

    /// The object id the generated context gives it (`POSCORR1` / `PosCorr_1`).
    pub fn object_id(self, g: RsiGeneration) -> String {
        let t = self.type_name(g);
        if g.uses_rsix() {
            format!("{t}_1")
        } else {
            format!("{t}1")
        }
    }

    fn from_type_name(s: &str) -> Option<Self> {
        Self::ALL
            .into_iter()
            .find(|k| k.type_name(RsiGeneration::Rsi3).eq_ignore_ascii_case(s))
    }

    /// Names of the input ports (RSI Visual), in input order.
    fn in_ports(self) -> Vec<String> {
        match self {
            Self::PosCorr => ["X", "Y", "Z", "A", "B", "C"]
                .iter()
                .map(|c| format!("Corr{c}"))
                .collect(),
            Self::AxisCorr => (1..=6).map(|i| format!("CorrA{i}")).collect(),
            Self::Stop => vec!["In1".into()],
            _ => vec![],
        }
    }
}

/// One input link: input `input` of the object is fed by output `output` of `from`
/// (both counted from 0 here, whatever the file's base).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Link {
    /// Input index of the object that holds the link, from 0.
    pub input: usize,
    /// Object id of the source.
    pub from: String,
    /// Output index of the source, from 0.
    pub output: usize,
}

/// One parameter as written.
#[derive(Debug, Clone, PartialEq)]
pub struct Param {
    /// `Name`.
    pub name: String,
    /// `ParamID`/`ParamId` as the file writes it.
    pub index: u32,
    /// `ParamValue`.
    pub value: String,
    /// `IsRuntime`, when written.
    pub runtime: Option<bool>,
}

/// One RSI object.
#[derive(Debug, Clone, PartialEq)]
pub struct RsiObject {
    /// What it is.
    pub kind: ObjKind,
    /// `ObjID`/`ObjId`.
    pub id: String,
    /// Its input links.
    pub inputs: Vec<Link>,
    /// Its parameters.
    pub params: Vec<Param>,
}

impl RsiObject {
    /// A parameter's value (name compared ignoring case).
    pub fn param(&self, name: &str) -> Option<&str> {
        self.params
            .iter()
            .find(|p| p.name.eq_ignore_ascii_case(name))
            .map(|p| p.value.as_str())
    }
}

/// A whole context.
#[derive(Debug, Clone, PartialEq)]
pub struct RsiContext {
    /// The generation whose file format it is in.
    pub generation: RsiGeneration,
    /// Its objects.
    pub objects: Vec<RsiObject>,
}

/// Why a context file was refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{file}: {reason}")]
pub struct ContextError {
    /// The file.
    pub file: String,
    /// What is wrong.
    pub reason: String,
}

/// What a context makes the controller do with the RSI exchange: the rules a controller
/// (or the mock) enforces. Missing limits are `f64::INFINITY`; an unwired input is `None`.
#[derive(Debug, Clone, PartialEq)]
pub struct ContextRules {
    /// The Ethernet object's `ConfigFile`.
    pub config_file: String,
    /// The Ethernet object's `Timeout`: late packets in a row before the controller stops.
    pub timeout: u32,
    /// Ethernet output (= RECEIVE channel − 1) feeding POSCORR CorrX..CorrC.
    pub rkorr: [Option<usize>; 6],
    /// Ethernet output feeding AXISCORR CorrA1..CorrA6.
    pub ak: [Option<usize>; 6],
    /// Ethernet output feeding STOP.
    pub stop: Option<usize>,
    /// POSCORR `LowerLimX..Z`, mm.
    pub pos_lower: [f64; 3],
    /// POSCORR `UpperLimX..Z`, mm.
    pub pos_upper: [f64; 3],
    /// Smallest of POSCORR's and POSCORRMON's `MaxRotAngle`, degrees (total angle).
    pub max_rot_deg: f64,
    /// POSCORRMON `MaxTrans`, mm (length of the translation).
    pub max_trans_mm: f64,
    /// AXISCORR `LowerLimA1..A6`, degrees.
    pub ax_lower: [f64; 6],
    /// AXISCORR `UpperLimA1..A6`, degrees.
    pub ax_upper: [f64; 6],
    /// AXISCORRMON `MaxA1..A6`, degrees.
    pub ax_max: [f64; 6],
}

/// The files the context is made of, for a generation.
pub fn context_files(g: RsiGeneration) -> Vec<String> {
    if g.uses_rsix() {
        vec![format!("{CONTEXT_NAME}.rsix")]
    } else {
        ["rsi", "rsi.xml", "rsi.diagram"]
            .iter()
            .map(|e| format!("{CONTEXT_NAME}.{e}"))
            .collect()
    }
}

/// The file of the context the controller executes (`.rsi.xml` or `.rsix`).
pub fn runtime_file(g: RsiGeneration) -> String {
    if g.uses_rsix() {
        format!("{CONTEXT_NAME}.rsix")
    } else {
        format!("{CONTEXT_NAME}.rsi.xml")
    }
}

/// `RSI_CREATE`'s first argument: `NAME.rsi` for RSI 3, `NAME` for RSI 4/5.
pub fn create_argument(g: RsiGeneration) -> String {
    if g.uses_rsix() {
        CONTEXT_NAME.into()
    } else {
        format!("{CONTEXT_NAME}.rsi")
    }
}

fn num(v: f64) -> String {
    // Three decimals, as every number the adapter writes for the controller.
    let s = format!("{v:.3}");
    if s == "-0.000" { "0.000".into() } else { s }
}

/// Rounded up to the three decimals written, so a limit never ends up tighter.
fn num_up(v: f64) -> String {
    num((v * 1000.0).ceil() / 1000.0)
}

fn xyz() -> [&'static str; 3] {
    ["X", "Y", "Z"]
}

impl RsiContext {
    /// The context for the cell: limits from `[rsi]`, Timeout from
    /// `controller.rsi_timeout`, links from the RECEIVE list of `config`, whose file name
    /// is `config_file`. Refuses a config that lacks an `RKorr`, `AK` or `Stop` channel.
    pub fn for_cell(cell: &Cell, config: &RsiConfig, config_file: &str) -> Result<Self, KrlError> {
        let g = cell.controller.rsi;
        let links = ReceiveLinks::from_config(g, config)?;
        let (t, r, ax) = (
            cell.rsi.max_translation_mm,
            cell.rsi.max_rotation_deg,
            cell.rsi.max_axis_deg,
        );
        let objects = vec![
            object(
                g,
                ObjKind::Ethernet,
                vec![],
                ethernet_params(g, cell, config_file),
            ),
            object(g, ObjKind::PosCorr, links.pos, {
                let mut v = indexed(g, ObjKind::PosCorr, pos_corr_limits(t, r));
                // The correction is in the base frame (enumeration value 1).
                v.push(Param {
                    name: "RefCorrSys".into(),
                    index: u32::from(!g.uses_rsix()),
                    value: "1".into(),
                    runtime: Some(false),
                });
                v
            }),
            object(
                g,
                ObjKind::PosCorrMon,
                vec![],
                indexed(
                    g,
                    ObjKind::PosCorrMon,
                    vec![
                        ("MaxTrans".into(), num_up(3f64.sqrt() * t)),
                        ("MaxRotAngle".into(), num_up(3.0 * r)),
                    ],
                ),
            ),
            object(
                g,
                ObjKind::AxisCorr,
                links.ax,
                indexed(g, ObjKind::AxisCorr, axis_corr_limits(ax)),
            ),
            object(
                g,
                ObjKind::AxisCorrMon,
                vec![],
                indexed(g, ObjKind::AxisCorrMon, axis_mon_limits(ax)),
            ),
            object(g, ObjKind::Stop, links.stop, vec![]),
        ];
        Ok(Self {
            generation: g,
            objects,
        })
    }

    /// The first object of a kind.
    pub fn object(&self, kind: ObjKind) -> Option<&RsiObject> {
        self.objects.iter().find(|o| o.kind == kind)
    }
}

/// The input links of POSCORR (`RKorr`), AXISCORR (`AK`) and STOP (`Stop`).
struct ReceiveLinks {
    pos: Vec<Link>,
    ax: Vec<Link>,
    stop: Vec<Link>,
}

impl ReceiveLinks {
    /// The links to the Ethernet object's outputs, from the RECEIVE list of `config`.
    fn from_config(g: RsiGeneration, config: &RsiConfig) -> Result<Self, KrlError> {
        let channel = |tag: &str| {
            config
                .receive
                .iter()
                .find(|e| e.tag == tag)
                .and_then(|e| match e.index {
                    Index::Channel(n) if n >= 1 => Some(n as usize - 1),
                    _ => None,
                })
                .ok_or_else(|| {
                    setting(
                        "RSI config",
                        format!("RECEIVE has no channel element `{tag}` the context links"),
                    )
                })
        };
        let eth = ObjKind::Ethernet.object_id(g);
        let link = |input: usize, tag: &str| -> Result<Link, KrlError> {
            Ok(Link {
                input,
                from: eth.clone(),
                output: channel(tag)?,
            })
        };
        let mut pos_in = Vec::new();
        for (i, c) in protocols::Cartesian::NAMES.iter().enumerate() {
            pos_in.push(link(i, &format!("RKorr.{c}"))?);
        }
        let mut ax_in = Vec::new();
        for (i, a) in protocols::AXIS_NAMES.iter().enumerate() {
            ax_in.push(link(i, &format!("AK.{a}"))?);
        }
        let stop_in = vec![link(0, "Stop")?];
        Ok(Self {
            pos: pos_in,
            ax: ax_in,
            stop: stop_in,
        })
    }
}

/// POSCORR's limits: ∓`t` on X Y Z, the total rotation angle 3·`r`.
fn pos_corr_limits(t: f64, r: f64) -> Vec<(String, String)> {
    let mut pos = Vec::new();
    for c in xyz() {
        pos.push((format!("LowerLim{c}"), num(-t)));
    }
    for c in xyz() {
        pos.push((format!("UpperLim{c}"), num(t)));
    }
    pos.push(("MaxRotAngle".into(), num_up(3.0 * r)));
    pos
}

/// AXISCORR's limits: ∓`ax` on every axis.
fn axis_corr_limits(ax: f64) -> Vec<(String, String)> {
    let mut axp = Vec::new();
    for a in protocols::AXIS_NAMES {
        axp.push((format!("LowerLim{a}"), num(-ax)));
    }
    for a in protocols::AXIS_NAMES {
        axp.push((format!("UpperLim{a}"), num(ax)));
    }
    axp
}

/// AXISCORRMON's maxima: `ax` on every axis and every external axis.
fn axis_mon_limits(ax: f64) -> Vec<(String, String)> {
    let mut axmon: Vec<_> = protocols::AXIS_NAMES
        .iter()
        .map(|a| (format!("Max{a}"), num(ax)))
        .collect();
    axmon.extend((1..=6).map(|e| (format!("MaxE{e}"), num(ax))));
    axmon
}

fn object(g: RsiGeneration, kind: ObjKind, inputs: Vec<Link>, params: Vec<Param>) -> RsiObject {
    RsiObject {
        kind,
        id: kind.object_id(g),
        inputs,
        params,
    }
}

fn ethernet_params(g: RsiGeneration, cell: &Cell, config_file: &str) -> Vec<Param> {
    // RSI 3 indices as in public RSI 3 contexts (ConfigFile and Timeout share 1); RSI 4
    // from 0.
    let base = if g.uses_rsix() { 0 } else { 1 };
    vec![
        Param {
            name: "ConfigFile".into(),
            index: base,
            value: config_file.into(),
            runtime: Some(false),
        },
        Param {
            name: "Timeout".into(),
            index: base,
            value: cell.controller.rsi_timeout.to_string(),
            runtime: None,
        },
        Param {
            name: "Flag".into(),
            index: base + 3,
            value: "-1".into(),
            runtime: None,
        },
        Param {
            name: "Precision".into(),
            index: base + 7,
            value: "4".into(),
            runtime: None,
        },
    ]
}

/// Parameter indices: RSI 4 counts from 0 in writing order; RSI 3's AXISCORR leaves
/// 7..12 to the external axes' lower limits (as public RSI 3 contexts do), others count
/// from 1.
fn indexed(g: RsiGeneration, kind: ObjKind, params: Vec<(String, String)>) -> Vec<Param> {
    params
        .into_iter()
        .enumerate()
        .map(|(i, (name, value))| {
            let i = i as u32;
            let index = match (g.uses_rsix(), kind) {
                (true, _) => i,
                (false, ObjKind::AxisCorr) if i >= 6 => i + 7,
                (false, _) => i + 1,
            };
            Param {
                name,
                index,
                value,
                runtime: None,
            }
        })
        .collect()
}

// ---------------------------------------------------------------- writing

fn attr_escape(s: &str) -> String {
    quick_xml::escape::escape(s).into_owned()
}

impl RsiContext {
    /// The runtime file: `.rsi.xml` for RSI 3, `.rsix` for RSI 4/5 (LF line endings).
    pub fn to_runtime_xml(&self) -> String {
        let g = self.generation;
        let new = g.uses_rsix();
        let base = usize::from(!new);
        let (obj, typeid, objid, outobj, pid) = if new {
            ("RsiObject", "ObjTypeId", "ObjId", "OutObjId", "ParamId")
        } else {
            ("RSIObject", "ObjTypeID", "ObjID", "OutObjID", "ParamID")
        };
        let mut s = String::from("<?xml version=\"1.0\" encoding=\"utf-8\"?>\n");
        if new {
            let _ = writeln!(
                s,
                "<!-- reentry: RSI {} context {CONTEXT_NAME} -->",
                g.as_str()
            );
            s.push_str("<RsiContext xsi:schemaLocation=\"RsiContext RsiContext.xsd\" SchemaVersion=\"2.0.0\" xmlns:xsi=\"http://www.w3.org/2001/XMLSchema-instance\" xmlns=\"RsiContext\">\n   <RsiObjects xmlns=\"RsiDriver\">\n");
        } else {
            s.push_str("<RSIObjects xsi:noNamespaceSchemaLocation=\"/Roboter/Config/System/Common/Schemes/RSIContext.xsd\" xmlns:xsi=\"http://www.w3.org/2001/XMLSchema-instance\">\n");
        }
        let ind = if new { "      " } else { "  " };
        for o in &self.objects {
            let _ = writeln!(
                s,
                "{ind}<{obj} {typeid}=\"{}\" ObjType=\"{}\" {objid}=\"{}\">",
                o.kind.type_id(),
                o.kind.type_name(g),
                attr_escape(&o.id)
            );
            if !o.inputs.is_empty() {
                let _ = writeln!(s, "{ind}   <Inputs>");
                for l in &o.inputs {
                    let _ = writeln!(
                        s,
                        "{ind}      <Input InIdx=\"{}\" {outobj}=\"{}\" OutIdx=\"{}\" />",
                        l.input + base,
                        attr_escape(&l.from),
                        l.output + base
                    );
                }
                let _ = writeln!(s, "{ind}   </Inputs>");
            }
            if !o.params.is_empty() {
                let _ = writeln!(s, "{ind}   <Parameters>");
                for p in &o.params {
                    let rt = match p.runtime {
                        Some(r) => format!(" IsRuntime=\"{r}\""),
                        None => String::new(),
                    };
                    let _ = writeln!(
                        s,
                        "{ind}      <Parameter Name=\"{}\" {pid}=\"{}\" ParamValue=\"{}\"{rt} />",
                        attr_escape(&p.name),
                        p.index,
                        attr_escape(&p.value)
                    );
                }
                let _ = writeln!(s, "{ind}   </Parameters>");
            }
            let _ = writeln!(s, "{ind}</{obj}>");
        }
        if new {
            s.push_str("   </RsiObjects>\n</RsiContext>\n");
        } else {
            s.push_str("</RSIObjects>\n");
        }
        s
    }

    /// Output port names of an object (RSI Visual), given how many the links use.
    fn out_ports(&self, o: &RsiObject) -> Vec<String> {
        match o.kind {
            ObjKind::Ethernet => {
                let n = self
                    .objects
                    .iter()
                    .flat_map(|x| &x.inputs)
                    .filter(|l| l.from == o.id)
                    .map(|l| l.output + 1)
                    .max()
                    .unwrap_or(1);
                (1..=n).map(|i| format!("Out{i}")).collect()
            }
            ObjKind::PosCorr | ObjKind::AxisCorr => {
                let mut v = vec!["Stat".to_string()];
                if o.kind == ObjKind::PosCorr {
                    v.extend(protocols::Cartesian::NAMES.iter().map(|c| c.to_string()));
                } else {
                    v.extend(protocols::AXIS_NAMES.iter().map(|a| a.to_string()));
                }
                v
            }
            ObjKind::PosCorrMon => vec!["Stat".into()],
            ObjKind::AxisCorrMon => (1..=6)
                .map(|i| format!("A{i}"))
                .chain((1..=6).map(|i| format!("E{i}")))
                .collect(),
            ObjKind::Stop => vec![],
        }
    }

    /// RSI 3's `NAME.rsi`: the same objects as RSI Visual's model.
    pub fn to_rsi_model(&self) -> String {
        let g = self.generation;
        let mut s = String::from(
            "<?xml version=\"1.0\" encoding=\"utf-8\"?>\n<rSIModel dslVersion=\"1.0.0.0\" name=\"\" xmlns=\"http://schemas.microsoft.com/dsltools/RSIVisual\">\n  <rSIObjects>\n",
        );
        for o in &self.objects {
            let _ = writeln!(
                s,
                "    <rSIElement name=\"{}\" objType=\"{}\" objTypeID=\"{}\" maxInputs=\"{}\" maxOutputs=\"{}\">",
                o.id,
                o.kind.type_name(g),
                o.kind.type_id(),
                if o.kind == ObjKind::Ethernet { 64 } else { 0 },
                if o.kind == ObjKind::Ethernet { 64 } else { 0 }
            );
            let ports = o.kind.in_ports();
            if !ports.is_empty() {
                s.push_str("      <rSIInPorts>\n");
                for (i, port) in ports.iter().enumerate() {
                    match o.inputs.iter().find(|l| l.input == i) {
                        Some(l) => {
                            let _ = writeln!(
                                s,
                                "        <rSIInPort name=\"{port}\" mandatory=\"false\">\n          <source>\n            <rSIOutPortMoniker name=\"//{}/Out{}\" />\n          </source>\n        </rSIInPort>",
                                l.from,
                                l.output + 1
                            );
                        }
                        None => {
                            let _ = writeln!(
                                s,
                                "        <rSIInPort name=\"{port}\" mandatory=\"false\" />"
                            );
                        }
                    }
                }
                s.push_str("      </rSIInPorts>\n");
            }
            let outs = self.out_ports(o);
            if !outs.is_empty() {
                s.push_str("      <rSIOutPorts>\n");
                for p in outs {
                    let _ = writeln!(s, "        <rSIOutPort name=\"{p}\" />");
                }
                s.push_str("      </rSIOutPorts>\n");
            }
            if !o.params.is_empty() {
                s.push_str("      <rSIParameters>\n");
                for p in &o.params {
                    let ty = match p.name.as_str() {
                        "ConfigFile" => "System.FileName",
                        "Timeout" | "Flag" | "Precision" => "System.Int32",
                        _ => "System.Double",
                    };
                    let _ = writeln!(
                        s,
                        "        <rSIParameter name=\"{}\" value=\"{}\" paramType=\"{ty}\" isEnum=\"false\" index=\"{}\" />",
                        p.name,
                        attr_escape(&p.value),
                        p.index
                    );
                }
                s.push_str("      </rSIParameters>\n");
            }
            s.push_str("    </rSIElement>\n");
        }
        s.push_str("  </rSIObjects>\n</rSIModel>\n");
        s
    }

    /// RSI 3's `NAME.rsi.diagram`: a column of shapes per object, one connector per link.
    /// Shape ids are derived from the monikers, so the file is reproducible.
    pub fn to_rsi_diagram(&self) -> String {
        let mut s = String::new();
        let _ = writeln!(
            s,
            "<?xml version=\"1.0\" encoding=\"utf-8\"?>\n<rSIObjectDiagram dslVersion=\"1.0.0.0\" absoluteBounds=\"0, 0, 16, 12\" name=\"{CONTEXT_NAME}\">\n  <rSIModelMoniker name=\"/\" />\n  <nestedChildShapes>"
        );
        let mut connectors = String::new();
        for (col, o) in self.objects.iter().enumerate() {
            let x = 0.5 + 2.5 * col as f64;
            let ins = o.kind.in_ports();
            let outs = self.out_ports(o);
            let h = 0.5 + 0.4 * ins.len().max(outs.len()).max(1) as f64;
            let _ = writeln!(
                s,
                "    <rSIElementShape Id=\"{}\" absoluteBounds=\"{x}, 0.5, 1.5, {h}\" fillColor=\"BlanchedAlmond\">\n      <rSIElementMoniker name=\"//{}\" />\n      <relativeChildShapes>",
                shape_id(&format!("//{}", o.id)),
                o.id
            );
            for (i, p) in ins.iter().enumerate() {
                let m = format!("//{}/{p}", o.id);
                let _ = writeln!(
                    s,
                    "        <rSIInPortShape Id=\"{}\" absoluteBounds=\"{}, {}, 0.4, 0.075\" fillColor=\"White\">\n          <rSIInPortMoniker name=\"{m}\" />\n          <relativeChildShapes />\n        </rSIInPortShape>",
                    shape_id(&m),
                    x - 0.4,
                    0.75 + 0.4 * i as f64
                );
                if let Some(l) = o.inputs.iter().find(|l| l.input == i) {
                    let from = format!("//{}/Out{}", l.from, l.output + 1);
                    let _ = writeln!(
                        connectors,
                        "    <rSISignalConnector manuallyRouted=\"false\" fixedFrom=\"NotFixed\" fixedTo=\"NotFixed\">\n      <nodes>\n        <rSIInPortShapeMoniker Id=\"{}\" />\n        <rSIOutPortShapeMoniker Id=\"{}\" />\n      </nodes>\n    </rSISignalConnector>",
                        shape_id(&m),
                        shape_id(&from)
                    );
                }
            }
            for (i, p) in outs.iter().enumerate() {
                let m = format!("//{}/{p}", o.id);
                let _ = writeln!(
                    s,
                    "        <rSIOutPortShape Id=\"{}\" absoluteBounds=\"{}, {}, 0.4, 0.075\" fillColor=\"White\">\n          <rSIOutPortMoniker name=\"{m}\" />\n          <relativeChildShapes />\n        </rSIOutPortShape>",
                    shape_id(&m),
                    x + 1.5,
                    0.75 + 0.4 * i as f64
                );
            }
            s.push_str("      </relativeChildShapes>\n    </rSIElementShape>\n");
        }
        s.push_str(&connectors);
        s.push_str("  </nestedChildShapes>\n</rSIObjectDiagram>\n");
        s
    }
}

/// A GUID-shaped id from a moniker (FNV-1a, two rounds): stable across runs.
fn shape_id(moniker: &str) -> String {
    let fnv = |seed: u64| {
        moniker.bytes().fold(seed, |h, b| {
            (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3)
        })
    };
    let (a, b) = (fnv(0xcbf2_9ce4_8422_2325), fnv(0x8422_2325_cbf2_9ce4));
    format!(
        "{:08x}-{:04x}-{:04x}-{:04x}-{:012x}",
        a >> 32,
        (a >> 16) & 0xffff,
        a & 0xffff,
        b >> 48,
        b & 0xffff_ffff_ffff
    )
}

// ---------------------------------------------------------------- reading

fn attr(e: &BytesStart<'_>, names: &[&str]) -> Option<String> {
    e.attributes().flatten().find_map(|a| {
        let key = a.key.local_name();
        if names.iter().any(|n| n.eq_ignore_ascii_case(key.as_ref())) {
            a.normalized_value(quick_xml::XmlVersion::Implicit1_0)
                .ok()
                .map(|v| v.into_owned())
        } else {
            None
        }
    })
}

impl RsiContext {
    /// Read a runtime context file (`.rsi.xml`: RSI 3; `.rsix`: RSI 4, reported as
    /// [`RsiGeneration::Rsi4`]). Objects of kinds this module does not know are refused by
    /// name, so a context cannot do something the rules do not state.
    pub fn parse(file: &str, text: &str) -> Result<Self, ContextError> {
        let bad = |reason: String| ContextError {
            file: file.to_string(),
            reason,
        };
        let text = text.strip_prefix('\u{feff}').unwrap_or(text);
        let mut r = Reader::from_str(text);
        let mut generation = None;
        let mut objects: Vec<RsiObject> = Vec::new();
        loop {
            let ev = r.read_event().map_err(|e| bad(format!("not XML: {e}")))?;
            let (e, empty) = match &ev {
                Event::Start(e) => (e, false),
                Event::Empty(e) => (e, true),
                Event::Eof => break,
                _ => continue,
            };
            let name = e.local_name().as_ref().to_string();
            match name.as_str() {
                "RSIObjects" => generation = Some(RsiGeneration::Rsi3),
                "RsiContext" => generation = Some(RsiGeneration::Rsi4),
                "RSIObject" | "RsiObject" => {
                    let ty = attr(e, &["ObjType"]).unwrap_or_default();
                    let kind = ObjKind::from_type_name(&ty)
                        .ok_or_else(|| bad(format!("object type `{ty}` is not modelled")))?;
                    let id = attr(e, &["ObjID", "ObjId"])
                        .ok_or_else(|| bad(format!("a {ty} object has no ObjId")))?;
                    objects.push(RsiObject {
                        kind,
                        id,
                        inputs: vec![],
                        params: vec![],
                    });
                    let _ = empty;
                }
                "Input" | "Parameter" => {
                    let g =
                        generation.ok_or_else(|| bad("no RSIObjects/RsiContext root".into()))?;
                    let o = objects
                        .last_mut()
                        .ok_or_else(|| bad(format!("<{name}> outside an object")))?;
                    read_child(g, &name, e, o).map_err(bad)?;
                }
                _ => {}
            }
        }
        let generation = generation.ok_or_else(|| bad("no RSIObjects/RsiContext root".into()))?;
        Ok(Self {
            generation,
            objects,
        })
    }
}

fn read_child(
    g: RsiGeneration,
    name: &str,
    e: &BytesStart<'_>,
    o: &mut RsiObject,
) -> Result<(), String> {
    let base = usize::from(!g.uses_rsix());
    let int = |keys: &[&str]| -> Result<usize, String> {
        let v = attr(e, keys).ok_or_else(|| format!("{}: <{name}> without {}", o.id, keys[0]))?;
        v.trim()
            .parse::<usize>()
            .map_err(|_| format!("{}: {} `{v}` is not an index", o.id, keys[0]))
    };
    if name == "Input" {
        let (i, out) = (int(&["InIdx"])?, int(&["OutIdx"])?);
        if i < base || out < base {
            return Err(format!("{}: an index below {base}", o.id));
        }
        let from = attr(e, &["OutObjID", "OutObjId"])
            .ok_or_else(|| format!("{}: Input without OutObjId", o.id))?;
        o.inputs.push(Link {
            input: i - base,
            from,
            output: out - base,
        });
    } else {
        let pname =
            attr(e, &["Name"]).ok_or_else(|| format!("{}: Parameter without Name", o.id))?;
        o.params.push(Param {
            index: u32::try_from(int(&["ParamID", "ParamId"])?).unwrap_or(u32::MAX),
            value: attr(e, &["ParamValue"]).unwrap_or_default(),
            runtime: attr(e, &["IsRuntime"]).map(|v| v.eq_ignore_ascii_case("true")),
            name: pname,
        });
    }
    Ok(())
}

// ---------------------------------------------------------------- rules

impl RsiContext {
    /// What the context makes the controller do. Refused: no Ethernet object, a link from
    /// an object that is not the Ethernet object, a number that does not parse, a limit
    /// that is negative.
    pub fn rules(&self) -> Result<ContextRules, String> {
        let eth = self.object(ObjKind::Ethernet).ok_or("no ETHERNET object")?;
        let f = |o: &RsiObject, name: &str| -> Result<f64, String> {
            match o.param(name) {
                None => Ok(f64::INFINITY),
                Some(v) => v
                    .trim()
                    .parse::<f64>()
                    .ok()
                    .filter(|x| x.is_finite())
                    .ok_or_else(|| format!("{}.{name} = `{v}` is not a number", o.id)),
            }
        };
        let timeout = eth
            .param("Timeout")
            .ok_or_else(|| format!("{}: no Timeout", eth.id))?;
        let timeout = timeout
            .trim()
            .parse::<u32>()
            .map_err(|_| format!("{}.Timeout = `{timeout}` is not a count", eth.id))?;
        let mut rules = ContextRules {
            config_file: eth.param("ConfigFile").unwrap_or_default().to_string(),
            timeout,
            rkorr: [None; 6],
            ak: [None; 6],
            stop: None,
            pos_lower: [f64::NEG_INFINITY; 3],
            pos_upper: [f64::INFINITY; 3],
            max_rot_deg: f64::INFINITY,
            max_trans_mm: f64::INFINITY,
            ax_lower: [f64::NEG_INFINITY; 6],
            ax_upper: [f64::INFINITY; 6],
            ax_max: [f64::INFINITY; 6],
        };
        for o in &self.objects {
            for l in &o.inputs {
                if l.from != eth.id {
                    return Err(format!(
                        "{}: input {} comes from `{}`, not from the Ethernet object {} (signal chains are not modelled)",
                        o.id,
                        l.input + 1,
                        l.from,
                        eth.id
                    ));
                }
                let slot = match o.kind {
                    ObjKind::PosCorr => rules.rkorr.get_mut(l.input),
                    ObjKind::AxisCorr => rules.ak.get_mut(l.input),
                    ObjKind::Stop if l.input == 0 => Some(&mut rules.stop),
                    _ => None,
                };
                let slot = slot.ok_or_else(|| format!("{}: no input {}", o.id, l.input + 1))?;
                *slot = Some(l.output);
            }
            match o.kind {
                ObjKind::PosCorr => {
                    for (i, c) in xyz().iter().enumerate() {
                        rules.pos_lower[i] = lower(f(o, &format!("LowerLim{c}"))?);
                        rules.pos_upper[i] = f(o, &format!("UpperLim{c}"))?;
                    }
                    rules.max_rot_deg = rules.max_rot_deg.min(f(o, "MaxRotAngle")?);
                    if let Some(v) = o.param("RefCorrSys").filter(|v| v.trim() != "1") {
                        return Err(format!(
                            "{}.RefCorrSys = {v}: only the base frame (1) is modelled",
                            o.id
                        ));
                    }
                }
                ObjKind::PosCorrMon => {
                    rules.max_trans_mm = f(o, "MaxTrans")?;
                    rules.max_rot_deg = rules.max_rot_deg.min(f(o, "MaxRotAngle")?);
                }
                ObjKind::AxisCorr => {
                    for (i, a) in protocols::AXIS_NAMES.iter().enumerate() {
                        rules.ax_lower[i] = lower(f(o, &format!("LowerLim{a}"))?);
                        rules.ax_upper[i] = f(o, &format!("UpperLim{a}"))?;
                    }
                }
                ObjKind::AxisCorrMon => {
                    for (i, a) in protocols::AXIS_NAMES.iter().enumerate() {
                        rules.ax_max[i] = f(o, &format!("Max{a}"))?;
                    }
                }
                ObjKind::Ethernet | ObjKind::Stop => {}
            }
        }
        Ok(rules)
    }
}

/// A lower limit read with [`f64::INFINITY`] for "absent": absent is −∞.
fn lower(v: f64) -> f64 {
    if v == f64::INFINITY {
        f64::NEG_INFINITY
    } else {
        v
    }
}

impl ContextRules {
    /// The value the RECEIVE element on Ethernet output `out` holds, given the RKorr and
    /// AK values of a reply (other elements carry no correction: 0).
    fn output_value(receive: &[ConfigElement], out: usize, rkorr: &[f64; 6], ak: &[f64; 6]) -> f64 {
        let Some(el) = receive
            .iter()
            .find(|e| e.index == Index::Channel(out as u32 + 1))
        else {
            return 0.0;
        };
        match el.split_tag() {
            ("RKorr", Some(c)) => protocols::Cartesian::NAMES
                .iter()
                .position(|n| *n == c)
                .map_or(0.0, |i| rkorr[i]),
            ("AK", Some(a)) => protocols::AXIS_NAMES
                .iter()
                .position(|n| *n == a)
                .map_or(0.0, |i| ak[i]),
            _ => 0.0,
        }
    }

    /// The correction POSCORR and AXISCORR receive when the RECEIVE elements of the
    /// config hold `rkorr` and `ak`: each input takes the element on its Ethernet output;
    /// an unwired input is 0.
    pub fn route(
        &self,
        receive: &[ConfigElement],
        rkorr: &[f64; 6],
        ak: &[f64; 6],
    ) -> ([f64; 6], [f64; 6]) {
        let pick = |w: &Option<usize>| w.map_or(0.0, |o| Self::output_value(receive, o, rkorr, ak));
        (
            self.rkorr.each_ref().map(pick),
            self.ak.each_ref().map(pick),
        )
    }

    /// Whether the `Stop` element of the RECEIVE list reaches the STOP object.
    pub fn stop_wired(&self, receive: &[ConfigElement]) -> bool {
        self.stop.is_some_and(|o| {
            receive
                .iter()
                .any(|e| e.tag == "Stop" && e.index == Index::Channel(o as u32 + 1))
        })
    }

    /// Checks a correction (RKorr X..C in mm/degrees, AK in degrees) against the context's
    /// correction limits and monitors; the first breach, by object parameter.
    pub fn check(&self, rkorr: &[f64; 6], ak: &[f64; 6]) -> Result<(), String> {
        for i in 0..3 {
            let v = rkorr[i];
            let n = ["X", "Y", "Z"][i];
            if !(self.pos_lower[i]..=self.pos_upper[i]).contains(&v) {
                return Err(format!(
                    "RKorr {n} = {v} outside POSCORR [{}, {}] mm",
                    self.pos_lower[i], self.pos_upper[i]
                ));
            }
        }
        let len = (rkorr[0] * rkorr[0] + rkorr[1] * rkorr[1] + rkorr[2] * rkorr[2]).sqrt();
        if len > self.max_trans_mm {
            return Err(format!(
                "correction length {len:.4} mm beyond POSCORRMON MaxTrans {}",
                self.max_trans_mm
            ));
        }
        let rot = reentry_kinematics::frames::rotation_from_abc(rkorr[3], rkorr[4], rkorr[5])
            .angle()
            .to_degrees();
        if rot > self.max_rot_deg {
            return Err(format!(
                "correction rotation {rot:.4}° beyond MaxRotAngle {}",
                self.max_rot_deg
            ));
        }
        for (i, v) in ak.iter().enumerate() {
            if !(self.ax_lower[i]..=self.ax_upper[i]).contains(v) || v.abs() > self.ax_max[i] {
                return Err(format!(
                    "AK A{} = {v} outside AXISCORR [{}, {}] / AXISCORRMON {}°",
                    i + 1,
                    self.ax_lower[i],
                    self.ax_upper[i],
                    self.ax_max[i]
                ));
            }
        }
        Ok(())
    }

    /// Where the context, the RSI Ethernet config (named `config_file`) and the stream's
    /// layout disagree: every RKorr/AK/Stop element of RECEIVE must reach its input of
    /// POSCORR/AXISCORR/STOP, and every wired input must carry its own element.
    pub fn disagreements(&self, config: &RsiConfig, config_file: &str) -> Vec<String> {
        let mut out = Vec::new();
        if !self.config_file.eq_ignore_ascii_case(config_file) {
            out.push(format!(
                "Ethernet ConfigFile is `{}`, the config is {config_file}",
                self.config_file
            ));
        }
        let tag_on = |o: usize| {
            config
                .receive
                .iter()
                .find(|e| e.index == Index::Channel(o as u32 + 1))
                .map(|e| e.tag.clone())
        };
        let mut want: Vec<(String, Option<usize>, &str)> = Vec::new();
        for (i, c) in protocols::Cartesian::NAMES.iter().enumerate() {
            want.push((format!("RKorr.{c}"), self.rkorr[i], "POSCORR"));
        }
        for (i, a) in protocols::AXIS_NAMES.iter().enumerate() {
            want.push((format!("AK.{a}"), self.ak[i], "AXISCORR"));
        }
        want.push(("Stop".into(), self.stop, "STOP"));
        for (tag, wired, obj) in want {
            let in_config = config.receive.iter().any(|e| e.tag == tag);
            match wired.map(tag_on) {
                None if in_config => out.push(format!("{tag} is sent but not wired to {obj}")),
                None => {}
                Some(t) if t.as_deref() != Some(tag.as_str()) => out.push(format!(
                    "{obj}'s input for {tag} is wired to {}",
                    t.unwrap_or_else(|| "an output the config does not have".into())
                )),
                Some(_) => {}
            }
        }
        out
    }
}
