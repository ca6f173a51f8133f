//! KRL data types: the simple types, arrays, the built-in structures (`FRAME`, `POS`,
//! `E6POS`, `AXIS`, `E6AXIS`, `PDAT`, `LDAT`, `FDAT`, the `$VEL`/`$ACC`/`$APO` types,
//! `EKI_STATUS`) and enumerations, plus user `STRUC`/`ENUM` types.
//!
//! This module knows shapes and names only; assignment compatibility is decided by the
//! checker.

use std::collections::HashMap;

/// A KRL type.
#[derive(Debug, Clone, PartialEq)]
pub enum Type {
    /// `INT` (32-bit).
    Int,
    /// `REAL` (held as f64 here; the controller uses 32-bit floats).
    Real,
    /// `BOOL`.
    Bool,
    /// `CHAR`.
    Char,
    /// An enumeration (index into the type table).
    Enum(usize),
    /// A structure (index into the type table).
    Struct(usize),
    /// An array of an element type with 1..=3 dimensions (0: any length, parameters only).
    Array(Box<Type>, Vec<usize>),
    /// A string literal of n characters (assignable to CHAR arrays).
    Str(usize),
    /// An enum literal `#NAME` whose type the context decides.
    EnumLit(String),
}

/// A structure type.
#[derive(Debug, Clone, PartialEq)]
pub struct StructDef {
    /// Upper-case name.
    pub name: String,
    /// Components in order.
    pub fields: Vec<(String, Type)>,
}

impl StructDef {
    /// Index of a component.
    pub fn field(&self, name: &str) -> Option<usize> {
        self.fields.iter().position(|(n, _)| n == name)
    }
}

/// An enumeration type.
#[derive(Debug, Clone, PartialEq)]
pub struct EnumDef {
    /// Upper-case name.
    pub name: String,
    /// Values (upper-case, without `#`).
    pub values: Vec<String>,
    /// Any `#NAME` is accepted (system enumerations whose value list is not modelled).
    pub open: bool,
}

/// Index of `FRAME` in the type table.
pub const FRAME: usize = 0;
/// Index of `POS`.
pub const POS: usize = 1;
/// Index of `E6POS`.
pub const E6POS: usize = 2;
/// Index of `AXIS`.
pub const AXIS: usize = 3;
/// Index of `E6AXIS`.
pub const E6AXIS: usize = 4;

/// All types known to a program.
#[derive(Debug, Clone)]
pub struct TypeTable {
    /// Structures.
    pub structs: Vec<StructDef>,
    /// Enumerations.
    pub enums: Vec<EnumDef>,
    names: HashMap<String, Type>,
}

fn fields(list: &[(&str, Type)]) -> Vec<(String, Type)> {
    list.iter()
        .map(|(n, t)| (n.to_string(), t.clone()))
        .collect()
}

impl TypeTable {
    /// The simple types, the built-in structures and the system enumerations.
    pub fn system() -> Self {
        let mut t = Self {
            structs: vec![],
            enums: vec![],
            names: HashMap::new(),
        };
        for (n, ty) in [
            ("INT", Type::Int),
            ("REAL", Type::Real),
            ("BOOL", Type::Bool),
            ("CHAR", Type::Char),
        ] {
            t.names.insert(n.into(), ty);
        }
        let r = Type::Real;
        let i = Type::Int;
        let xyzabc = [
            ("X", r.clone()),
            ("Y", r.clone()),
            ("Z", r.clone()),
            ("A", r.clone()),
            ("B", r.clone()),
            ("C", r.clone()),
        ];
        let ext: Vec<(&str, Type)> = ["E1", "E2", "E3", "E4", "E5", "E6"]
            .into_iter()
            .map(|n| (n, r.clone()))
            .collect();
        let axes: Vec<(&str, Type)> = ["A1", "A2", "A3", "A4", "A5", "A6"]
            .into_iter()
            .map(|n| (n, r.clone()))
            .collect();
        t.add_struct("FRAME", fields(&xyzabc));
        let mut pos = xyzabc.to_vec();
        pos.push(("S", i.clone()));
        pos.push(("T", i.clone()));
        t.add_struct("POS", fields(&pos));
        let mut e6pos = pos.clone();
        e6pos.extend(ext.iter().cloned());
        t.add_struct("E6POS", fields(&e6pos));
        t.add_struct("AXIS", fields(&axes));
        let mut e6axis = axes.clone();
        e6axis.extend(ext.iter().cloned());
        t.add_struct("E6AXIS", fields(&e6axis));
        let ipo = t.add_enum("IPO_MODE", &["BASE", "TCP"], false);
        let ori = t.add_enum("ORI_TYPE", &["VAR", "CONSTANT", "JOINT"], false);
        let circ = t.add_enum("CIRC_TYPE", &["BASE", "PATH"], false);
        let apo = t.add_enum("APO_MODE_T", &["CDIS", "CPTP"], false);
        t.add_enum("BAS_COMMAND", &[], true);
        t.add_enum("RSIMODE", &["ABSOLUTE", "RELATIVE"], false);
        t.add_enum("RSIIPO", &["IPO_FAST", "IPO"], false);
        t.add_enum("CASE_SENS_T", &["CASE_SENS", "NOT_CASE_SENS"], false);
        t.add_enum("MODE_OP", &["T1", "T2", "AUT", "EX", "INVALID"], false);
        t.add_struct(
            "PDAT",
            fields(&[
                ("VEL", r.clone()),
                ("ACC", r.clone()),
                ("APO_DIST", r.clone()),
                ("APO_MODE", Type::Enum(apo)),
                ("GEAR_JERK", r.clone()),
                ("EXAX_IGN", i.clone()),
            ]),
        );
        t.add_struct(
            "LDAT",
            fields(&[
                ("VEL", r.clone()),
                ("ACC", r.clone()),
                ("APO_DIST", r.clone()),
                ("APO_FAC", r.clone()),
                ("AXIS_VEL", r.clone()),
                ("AXIS_ACC", r.clone()),
                ("ORI_TYP", Type::Enum(ori)),
                ("CIRC_TYP", Type::Enum(circ)),
                ("JERK_FAC", r.clone()),
                ("GEAR_JERK", r.clone()),
                ("EXAX_IGN", i.clone()),
            ]),
        );
        t.add_struct(
            "FDAT",
            fields(&[
                ("TOOL_NO", i.clone()),
                ("BASE_NO", i.clone()),
                ("IPO_FRAME", Type::Enum(ipo)),
                ("POINT2", Type::Array(Box::new(Type::Char), vec![24])),
                ("TQ_STATE", Type::Bool),
            ]),
        );
        t.add_struct(
            "INERTIA",
            fields(&[("X", r.clone()), ("Y", r.clone()), ("Z", r.clone())]),
        );
        let frame = t.named("FRAME").cloned().unwrap_or(Type::Real);
        let inertia = t.named("INERTIA").cloned().unwrap_or(Type::Real);
        t.add_struct(
            "LOAD",
            fields(&[("M", r.clone()), ("CM", frame), ("J", inertia)]),
        );
        t.add_struct(
            "VEL_STRUC",
            fields(&[("CP", r.clone()), ("ORI1", r.clone()), ("ORI2", r.clone())]),
        );
        t.add_struct(
            "APO_STRUC",
            fields(&[
                ("CVEL", r.clone()),
                ("CPTP", r.clone()),
                ("CDIS", r.clone()),
                ("CORI", r.clone()),
            ]),
        );
        t.add_struct(
            "EKI_STATUS",
            fields(&[
                ("BUFF", i.clone()),
                ("READ", i.clone()),
                ("MSG_NO", i.clone()),
                ("CONNECTED", Type::Bool),
                ("COUNTER", i.clone()),
            ]),
        );
        t.add_enum("VAR_STATE", &["DECLARED", "INITIALIZED", "UNKNOWN"], false);
        let ret_c = t.add_enum(
            "RET_C_TYPE",
            &[
                "CMD_OK",
                "CMD_STAT",
                "DATA_OK",
                "DATA_BLK",
                "DATA_END",
                "CMD_ABORT",
                "CMD_TIMEOUT",
                "CMD_REJ",
                "CMD_SYN",
                "FMT_ERR",
            ],
            false,
        );
        t.add_struct(
            "STATE_T",
            fields(&[
                ("RET1", Type::Enum(ret_c)),
                ("HITS", i.clone()),
                ("LENGTH", i.clone()),
            ]),
        );
        t.add_enum("MODUS_T", &["SYNC", "ASYNC", "ABS", "COND", "SEQ"], false);
        let chars = |n: usize| Type::Array(Box::new(Type::Char), vec![n]);
        t.add_struct(
            "KRLMSG_T",
            fields(&[
                ("MODUL", chars(24)),
                ("NR", i.clone()),
                ("MSG_TXT", chars(80)),
            ]),
        );
        let par_type = t.add_enum("KRLMSGPARTYPE_T", &["VALUE", "KEY", "EMPTY"], false);
        t.add_struct(
            "KRLMSGPAR_T",
            fields(&[
                ("PAR_TYPE", Type::Enum(par_type)),
                ("PAR_TXT", chars(26)),
                ("PAR_INT", i.clone()),
                ("PAR_REAL", r.clone()),
                ("PAR_BOOL", Type::Bool),
            ]),
        );
        t.add_struct(
            "KRLMSGOPT_T",
            fields(&[
                ("VL_STOP", Type::Bool),
                ("CLEAR_P_RESET", Type::Bool),
                ("CLEAR_P_SAW", Type::Bool),
                ("LOG_TO_DB", Type::Bool),
            ]),
        );
        t.add_enum(
            "EKRLMSGTYPE",
            &["NOTIFY", "STATE", "QUIT", "WAITING"],
            false,
        );
        // Types a KSS 8.x `$config.dat` declares its variables with (system types on the
        // controller). Component and value names are those the `$config.dat` aggregates
        // use; `CB_PNT_MODE`/`CB_PNT_T` are this interpreter's names for the types of
        // CIRC_MODE's components.
        let e6axis = t.named("E6AXIS").cloned().unwrap_or(Type::Real);
        t.add_struct(
            "JERK_STRUC",
            fields(&[("CP", r.clone()), ("ORI", r.clone()), ("AX", e6axis)]),
        );
        let cb = t.add_enum(
            "CB_PNT_T",
            &["CONSIDER", "INTERPOLATE", "EXTRAPOLATE", "IGNORE"],
            false,
        );
        let cb_fields: Vec<(&str, Type)> = ["ORI", "E1", "E2", "E3", "E4", "E5", "E6"]
            .iter()
            .map(|n| (*n, Type::Enum(cb)))
            .collect();
        let cb_pnt = t.add_struct("CB_PNT_MODE", fields(&cb_fields));
        t.add_struct(
            "CIRC_MODE",
            fields(&[
                ("AUX_PT", Type::Struct(cb_pnt)),
                ("TARGET_PT", Type::Struct(cb_pnt)),
            ]),
        );
        // Mechanism types of the cell definition (MACHINE_DEF_T.MECH_TYPE): the values
        // the sample's `$config.dat` files use; any other is refused.
        t.add_enum("ESYS", &["NONE", "ROBOT"], false);
        // The message buffer GET_MSG_BUFFER fills: declared by `$config.dat`, opaque here
        // (no component can be read: GET_MSG_BUFFER is not modelled).
        t.add_struct("MSGBUF_T", vec![]);
        t
    }

    /// The index of component `field` of the structure named `ty`.
    pub fn struct_field(&self, ty: &str, field: &str) -> Option<usize> {
        match self.names.get(ty) {
            Some(Type::Struct(k)) => self.structs[*k].field(field),
            _ => None,
        }
    }

    /// The names of every type in the table.
    pub fn names(&self) -> impl Iterator<Item = &str> {
        self.names.keys().map(String::as_str)
    }

    /// Add a structure; returns its index.
    pub fn add_struct(&mut self, name: &str, fields: Vec<(String, Type)>) -> usize {
        let id = self.structs.len();
        self.structs.push(StructDef {
            name: name.into(),
            fields,
        });
        self.names.insert(name.into(), Type::Struct(id));
        id
    }

    /// Add an enumeration; returns its index.
    pub fn add_enum(&mut self, name: &str, values: &[&str], open: bool) -> usize {
        let id = self.enums.len();
        self.enums.push(EnumDef {
            name: name.into(),
            values: values.iter().map(|s| s.to_string()).collect(),
            open,
        });
        self.names.insert(name.into(), Type::Enum(id));
        id
    }

    /// The type named `name` (upper-case).
    pub fn named(&self, name: &str) -> Option<&Type> {
        self.names.get(name)
    }

    /// A readable name of a type, for messages.
    pub fn display(&self, t: &Type) -> String {
        match t {
            Type::Int => "INT".into(),
            Type::Real => "REAL".into(),
            Type::Bool => "BOOL".into(),
            Type::Char => "CHAR".into(),
            Type::Enum(i) => self.enums[*i].name.clone(),
            Type::Struct(i) => self.structs[*i].name.clone(),
            Type::Array(e, d) => format!(
                "{}[{}]",
                self.display(e),
                d.iter()
                    .map(|n| if *n == 0 {
                        String::new()
                    } else {
                        n.to_string()
                    })
                    .collect::<Vec<_>>()
                    .join(",")
            ),
            Type::Str(n) => format!("a string of {n} characters"),
            Type::EnumLit(s) => format!("#{s}"),
        }
    }

    /// Is this a Cartesian structure (`FRAME`, `POS`, `E6POS`)?
    pub fn is_cartesian(t: &Type) -> bool {
        matches!(t, Type::Struct(FRAME | POS | E6POS))
    }

    /// Is this an axis structure (`AXIS`, `E6AXIS`)?
    pub fn is_axis(t: &Type) -> bool {
        matches!(t, Type::Struct(AXIS | E6AXIS))
    }
}

impl Type {
    /// INT or REAL.
    pub fn is_numeric(&self) -> bool {
        matches!(self, Type::Int | Type::Real)
    }

    /// Number of scalar elements of an array type (product of dimensions).
    pub fn array_len(dims: &[usize]) -> usize {
        dims.iter().product()
    }
}
