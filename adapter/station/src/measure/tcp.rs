//! The JSON-lines client of [`super::wire`] over a tokio TCP stream, framed by
//! tokio-util's `LinesCodec` with a maximum line length. One request in flight; every
//! response must carry the id of the request; a reply that does not parse, or a silent
//! device, is a peer error (after [`REPLY_TIMEOUT`]).

use super::wire::{MAX_LINE, Op, Request, Response};
use super::{MeasureError, Measurement};
use futures_util::{SinkExt, StreamExt};
use nalgebra::Vector3;
use reentry_metrology::error::{Error, Result};
use std::time::Duration;
use tokio::net::TcpStream;
use tokio_util::codec::{Framed, LinesCodec};

/// How long a device may take to answer one request.
pub const REPLY_TIMEOUT: Duration = Duration::from_secs(10);

/// A connected measurement device.
#[derive(Debug)]
pub struct JsonLinesClient {
    framed: Framed<TcpStream, LinesCodec>,
    peer: String,
    next_id: u64,
    /// What the device said it is on `hello`.
    pub device: String,
}

impl JsonLinesClient {
    /// Connect and say hello; `role` (`tracker`/`scanner`) names the device in errors.
    pub async fn connect(addr: &str, role: &str) -> Result<Self> {
        let peer = format!("{role} {addr}");
        let stream = tokio::time::timeout(REPLY_TIMEOUT, TcpStream::connect(addr))
            .await
            .map_err(|_| Error::Peer {
                peer: peer.clone(),
                reason: "connect timed out".into(),
            })?
            .map_err(|e| Error::io(format!("connecting to {peer}"), e))?;
        let _ = stream.set_nodelay(true);
        let mut c = Self {
            framed: Framed::new(stream, LinesCodec::new_with_max_length(MAX_LINE)),
            peer,
            next_id: 1,
            device: String::new(),
        };
        let r = c.request(Op::Hello).await?;
        if !r.ok {
            return Err(c.peer_error(format!("refused hello: {}", r.error.unwrap_or_default())));
        }
        c.device = r.device.unwrap_or_else(|| role.to_string());
        Ok(c)
    }

    fn peer_error(&self, reason: impl Into<String>) -> Error {
        Error::Peer {
            peer: self.peer.clone(),
            reason: reason.into(),
        }
    }

    async fn request(&mut self, op: Op) -> Result<Response> {
        let id = self.next_id;
        self.next_id += 1;
        let line = serde_json::to_string(&Request { id, op })
            .map_err(|e| self.peer_error(format!("encoding request: {e}")))?;
        self.framed
            .send(line)
            .await
            .map_err(|e| self.peer_error(format!("sending: {e}")))?;
        let next = tokio::time::timeout(REPLY_TIMEOUT, self.framed.next())
            .await
            .map_err(|_| self.peer_error(format!("no reply within {REPLY_TIMEOUT:?}")))?;
        let line = match next {
            None => return Err(self.peer_error("closed the connection")),
            Some(Err(e)) => return Err(self.peer_error(format!("reading: {e}"))),
            Some(Ok(l)) => l,
        };
        let r: Response = serde_json::from_str(&line)
            .map_err(|e| self.peer_error(format!("bad reply `{line}`: {e}")))?;
        if r.id != id {
            return Err(self.peer_error(format!("reply id {} to request {id}", r.id)));
        }
        Ok(r)
    }

    /// Take one measurement labelled `name`.
    pub async fn measure(&mut self, name: &str) -> Result<Measurement, MeasureError> {
        self.read(Op::Measure { name: name.into() }, name).await
    }

    /// Take one hole-adapter reading of the hole `name` (a tracker's `measure_hole`).
    pub async fn measure_hole(&mut self, name: &str) -> Result<Measurement, MeasureError> {
        self.read(Op::MeasureHole { name: name.into() }, name).await
    }

    async fn read(&mut self, op: Op, name: &str) -> Result<Measurement, MeasureError> {
        let r = self.request(op).await?;
        if !r.ok {
            return Err(MeasureError::Failed {
                device: self.peer.clone(),
                name: name.into(),
                reason: r.error.unwrap_or_else(|| "no reason given".into()),
            });
        }
        match (r.x, r.y, r.z) {
            (Some(x), Some(y), Some(z)) if x.is_finite() && y.is_finite() && z.is_finite() => {
                Ok(Measurement {
                    p: Vector3::new(x, y, z),
                    sigma_mm: r.sigma_mm.filter(|s| s.is_finite() && *s > 0.0),
                })
            }
            _ => Err(self
                .peer_error(format!("reading of `{name}` lacks finite x, y, z"))
                .into()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tokio::io::{AsyncBufReadExt, AsyncWriteExt, BufReader};
    use tokio::net::TcpListener;

    /// A scripted device: answers hello, then replies with the given lines in turn.
    async fn device(replies: Vec<String>) -> String {
        let l = TcpListener::bind("127.0.0.1:0").await.unwrap();
        let addr = l.local_addr().unwrap().to_string();
        tokio::spawn(async move {
            let (s, _) = l.accept().await.unwrap();
            let (r, mut w) = s.into_split();
            let mut lines = BufReader::new(r).lines();
            let mut replies = replies.into_iter();
            while let Ok(Some(line)) = lines.next_line().await {
                let req: Request = serde_json::from_str(&line).unwrap();
                let out = match req.op {
                    Op::Hello => {
                        serde_json::to_string(&Response::hello(req.id, "tracker", "t")).unwrap()
                    }
                    Op::Measure { .. } | Op::MeasureHole { .. } => match replies.next() {
                        Some(r) => r.replace("ID", &req.id.to_string()),
                        None => return,
                    },
                };
                w.write_all(format!("{out}\n").as_bytes()).await.unwrap();
            }
        });
        addr
    }

    #[tokio::test]
    async fn measures_retries_failures_and_refuses_bad_replies() {
        let addr = device(vec![
            r#"{"id":ID,"ok":false,"error":"beam break"}"#.into(),
            r#"{"id":ID,"ok":true,"x":1.5,"y":2,"z":-3,"sigma_mm":0.01}"#.into(),
            r#"{"id":ID,"ok":true,"x":1.5,"y":2}"#.into(),
            r#"{"id":999,"ok":true,"x":1,"y":2,"z":3}"#.into(),
        ])
        .await;
        let mut c = super::super::Instrument::new(
            super::super::Source::Tcp(JsonLinesClient::connect(&addr, "tracker").await.unwrap()),
            "tracker",
        );
        let (m, failures) = c.measure_retrying("P1", 3).await.unwrap();
        assert_eq!(failures, 1);
        assert_eq!(m.p, Vector3::new(1.5, 2.0, -3.0));
        assert_eq!(m.sigma_mm, Some(0.01));
        let e = c.measure("P2").await.unwrap_err().to_string();
        assert!(e.contains("lacks finite x, y, z"), "{e}");
        let e = c.measure("P3").await.unwrap_err().to_string();
        assert!(e.contains("reply id 999"), "{e}");
    }

    /// A reading beyond the instrument's range is refused (not retried), naming the point
    /// and the value; one just inside passes.
    #[tokio::test]
    async fn readings_beyond_the_range_are_refused() {
        let addr = device(vec![
            r#"{"id":ID,"ok":true,"x":1e308,"y":0,"z":0}"#.into(),
            r#"{"id":ID,"ok":true,"x":79000,"y":0,"z":0}"#.into(),
            r#"{"id":ID,"ok":true,"x":0,"y":-81000,"z":0}"#.into(),
        ])
        .await;
        let mut c = super::super::Instrument::new(
            super::super::Source::Tcp(JsonLinesClient::connect(&addr, "tracker").await.unwrap()),
            "tracker",
        );
        let e = c.measure_retrying("A2_02", 3).await.unwrap_err();
        assert!(matches!(e, MeasureError::Other(_)), "not retried: {e}");
        let e = e.to_string();
        assert!(
            e.contains("`A2_02`") && e.contains("1.000e308") && e.len() < 300,
            "{e}"
        );
        assert!(c.measure("A2_03").await.is_ok());
        let e = c.measure("A2_04").await.unwrap_err().to_string();
        assert!(e.contains("A2_04") && e.contains("-81000"), "{e}");
        let addr = device(vec![r#"{"id":ID,"ok":true,"x":150,"y":2000,"z":0}"#.into()]).await;
        let mut s = super::super::Instrument::new(
            super::super::Source::Tcp(JsonLinesClient::connect(&addr, "scanner").await.unwrap()),
            "scanner",
        );
        let e = s.measure("R1").await.unwrap_err().to_string();
        assert!(e.contains("R1") && e.contains("scanner"), "{e}");
    }

    #[tokio::test]
    async fn gives_up_after_the_attempts() {
        let fail = r#"{"id":ID,"ok":false,"error":"beam break"}"#.to_string();
        let addr = device(vec![fail.clone(), fail.clone(), fail]).await;
        let mut c = super::super::Instrument::new(
            super::super::Source::Tcp(JsonLinesClient::connect(&addr, "tracker").await.unwrap()),
            "tracker",
        );
        let e = c.measure_retrying("P1", 3).await.unwrap_err();
        assert!(matches!(e, MeasureError::Failed { .. }), "{e}");
        assert!(e.to_string().contains("beam break"));
    }
}
