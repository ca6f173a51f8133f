//! Value types shared by the RSI and EKI messages: a KUKA Cartesian pose `X Y Z A B C`
//! (millimetres, degrees) and six axis values. Plain data, no conversion to matrices here
//! (that lives in `reentry-station`'s `frames`).

/// A KUKA Cartesian frame or correction: position in mm, orientation A, B, C in degrees
/// with R = Rz(A)·Ry(B)·Rx(C).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Cartesian {
    /// X in mm.
    pub x: f64,
    /// Y in mm.
    pub y: f64,
    /// Z in mm.
    pub z: f64,
    /// A (rotation about z) in degrees.
    pub a: f64,
    /// B (rotation about y) in degrees.
    pub b: f64,
    /// C (rotation about x) in degrees.
    pub c: f64,
}

impl Cartesian {
    /// Attribute names in wire order.
    pub const NAMES: [&'static str; 6] = ["X", "Y", "Z", "A", "B", "C"];

    /// Builds from `[x, y, z, a, b, c]`.
    pub fn from_array(v: [f64; 6]) -> Self {
        Cartesian {
            x: v[0],
            y: v[1],
            z: v[2],
            a: v[3],
            b: v[4],
            c: v[5],
        }
    }

    /// `[x, y, z, a, b, c]`.
    pub fn to_array(&self) -> [f64; 6] {
        [self.x, self.y, self.z, self.a, self.b, self.c]
    }
}

/// Six axis values (A1..A6 or E1..E6), degrees for rotary axes, mm for linear ones.
pub type Axes = [f64; 6];

/// Attribute names of robot axes in wire order.
pub const AXIS_NAMES: [&str; 6] = ["A1", "A2", "A3", "A4", "A5", "A6"];

/// Attribute names of external axes in wire order.
pub const EXT_AXIS_NAMES: [&str; 6] = ["E1", "E2", "E3", "E4", "E5", "E6"];
