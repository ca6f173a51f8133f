//! The measurement wire protocol: JSON lines over TCP (one JSON object per `\n`-terminated
//! line, UTF-8, at most [`MAX_LINE`] bytes). The client sends requests, the device answers
//! each with exactly one response carrying the same `id`, in order.
//!
//! ```text
//! → {"id":1,"op":"hello"}
//! ← {"id":1,"ok":true,"device":"tracker","model":"sim-AT960"}
//! → {"id":2,"op":"measure","name":"A1_03"}
//! ← {"id":2,"ok":true,"x":12034.512,"y":-803.221,"z":1502.004,"sigma_mm":0.012}
//! ← {"id":2,"ok":false,"error":"beam break"}          (a retryable failure)
//! → {"id":3,"op":"measure_hole","name":"R1"}
//! ← {"id":3,"ok":true,"x":11630.2,"y":-412.7,"z":905.1,"sigma_mm":0.014}
//! ```
//!
//! A tracker reports the reflector in its own frame {M}; a scanner reports the centre of
//! the hole in its view in the tool frame {T}, all in mm. `sigma_mm` is optional. A site
//! bridging a vendor SDK implements the device side: answer `hello`, and answer `measure`
//! with the current reading. `measure_hole` (trackers only) is a hole-adapter reading:
//! the reflector seated in a hole adapter in the product's hole `name` (the operator places
//! it), reported as the hole's centre at the product surface in {M} — the adapter's own
//! offset is the device's (or its software's) to apply, as SpatialAnalyzer does. A scanner
//! answers it with `ok:false`. This module holds only the message types (no I/O).

use serde::{Deserialize, Serialize};

/// Longest accepted line in bytes.
pub const MAX_LINE: usize = 4096;

/// A request to a device.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Request {
    /// Request id, echoed in the response.
    pub id: u64,
    /// The operation.
    #[serde(flatten)]
    pub op: Op,
}

/// Operations.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "op", rename_all = "snake_case")]
pub enum Op {
    /// Identify the device.
    Hello,
    /// Take one measurement, labelled `name`.
    Measure {
        /// Label of the measurement (point or hole name).
        name: String,
    },
    /// Take one hole-adapter reading of the product's hole `name` (trackers only).
    MeasureHole {
        /// The hole's name (as in the holes CSV).
        name: String,
    },
}

/// A device's answer.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Response {
    /// Id of the request answered.
    pub id: u64,
    /// Success.
    pub ok: bool,
    /// Device kind (`tracker` or `scanner`), on `hello`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub device: Option<String>,
    /// Device model, on `hello`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub model: Option<String>,
    /// X, mm, on a successful `measure`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub x: Option<f64>,
    /// Y, mm.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub y: Option<f64>,
    /// Z, mm.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub z: Option<f64>,
    /// 1-σ of the reading, mm.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sigma_mm: Option<f64>,
    /// Why it failed, when `ok` is false.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
}

impl Response {
    /// A successful reading.
    pub fn point(id: u64, p: [f64; 3], sigma_mm: Option<f64>) -> Self {
        Self {
            id,
            ok: true,
            device: None,
            model: None,
            x: Some(p[0]),
            y: Some(p[1]),
            z: Some(p[2]),
            sigma_mm,
            error: None,
        }
    }

    /// An answer to `hello`.
    pub fn hello(id: u64, device: &str, model: &str) -> Self {
        Self {
            device: Some(device.into()),
            model: Some(model.into()),
            ..Self::failure(id, "")
        }
        .ok()
    }

    /// A failure.
    pub fn failure(id: u64, reason: &str) -> Self {
        Self {
            id,
            ok: false,
            device: None,
            model: None,
            x: None,
            y: None,
            z: None,
            sigma_mm: None,
            error: Some(reason.into()),
        }
    }

    fn ok(mut self) -> Self {
        self.ok = true;
        self.error = None;
        self
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn request_and_response_lines_round_trip() {
        let r = Request {
            id: 2,
            op: Op::Measure {
                name: "A1_03".into(),
            },
        };
        let s = serde_json::to_string(&r).unwrap();
        assert_eq!(s, r#"{"id":2,"op":"measure","name":"A1_03"}"#);
        assert_eq!(serde_json::from_str::<Request>(&s).unwrap(), r);
        let r = Request {
            id: 3,
            op: Op::MeasureHole { name: "R1".into() },
        };
        let s = serde_json::to_string(&r).unwrap();
        assert_eq!(s, r#"{"id":3,"op":"measure_hole","name":"R1"}"#);
        assert_eq!(serde_json::from_str::<Request>(&s).unwrap(), r);
        let h = Response::hello(1, "tracker", "sim");
        let s = serde_json::to_string(&h).unwrap();
        assert_eq!(s, r#"{"id":1,"ok":true,"device":"tracker","model":"sim"}"#);
        let p = Response::point(3, [1.0, 2.5, -3.0], Some(0.01));
        let back: Response = serde_json::from_str(&serde_json::to_string(&p).unwrap()).unwrap();
        assert_eq!(back, p);
    }
}
