//! A tokio-util codec for the EKI stream: decoding wraps the protocols crate's
//! [`FrameScanner`] (message boundaries, the size cap) and [`Ack::decode`]; encoding is
//! [`Cmd::encode`]. The codec holds no session state (Ids, retries): that is the link's.

use bytes::BytesMut;
use protocols::EncodeError;
use protocols::eki::deframe::{FrameError, FrameScanner};
use protocols::eki::message::{Ack, Cmd, MessageError};
use tokio_util::codec::{Decoder, Encoder};

/// Why the codec failed.
#[derive(Debug, thiserror::Error)]
pub enum CodecError {
    /// The socket failed.
    #[error("i/o: {0}")]
    Io(#[from] std::io::Error),
    /// The byte stream broke the framing (oversize or malformed message).
    #[error("framing: {0}")]
    Frame(#[from] FrameError),
    /// A framed message is not a valid `<Ack>`.
    #[error("bad Ack: {0}")]
    Message(#[from] MessageError),
    /// A command could not be encoded (a value out of range or not finite).
    #[error("cannot encode command: {0}")]
    Encode(#[from] EncodeError),
}

/// Decodes `<Ack>` messages, encodes `<Cmd>` messages.
#[derive(Debug, Clone)]
pub struct EkiCodec {
    scanner: FrameScanner,
    scratch: Vec<u8>,
}

impl EkiCodec {
    /// A codec refusing messages longer than `max_message` bytes (EKI BUFFSIZE).
    pub fn new(max_message: usize) -> Self {
        Self {
            scanner: FrameScanner::new(max_message),
            scratch: Vec::with_capacity(512),
        }
    }
}

impl Decoder for EkiCodec {
    type Item = Ack;
    type Error = CodecError;

    fn decode(&mut self, src: &mut BytesMut) -> Result<Option<Ack>, CodecError> {
        match self.scanner.decode(src)? {
            Some(msg) => Ok(Some(Ack::decode(&msg)?)),
            None => Ok(None),
        }
    }

    fn decode_eof(&mut self, src: &mut BytesMut) -> Result<Option<Ack>, CodecError> {
        // A message cut off by the close is not an Ack: the link treats the close as a
        // drop and recovers with LAST.
        let r = self.decode(src)?;
        if r.is_none() {
            src.clear();
        }
        Ok(r)
    }
}

impl Encoder<Cmd> for EkiCodec {
    type Error = CodecError;

    fn encode(&mut self, cmd: Cmd, dst: &mut BytesMut) -> Result<(), CodecError> {
        self.scratch.clear();
        cmd.encode(&mut self.scratch)?;
        dst.extend_from_slice(&self.scratch);
        dst.extend_from_slice(b"\r\n");
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use protocols::eki::message::{Op, Status};

    #[test]
    fn decodes_split_and_joined_acks_and_skips_junk() {
        let mut c = EkiCodec::new(16384);
        let a1 = Ack::done(1).to_bytes().unwrap();
        let mut a2 = Ack::error(2, 4, "unreachable").to_bytes().unwrap();
        let mut buf = BytesMut::new();
        buf.extend_from_slice(b"\r\n junk ");
        buf.extend_from_slice(&a1[..5]);
        assert!(c.decode(&mut buf).unwrap().is_none());
        buf.extend_from_slice(&a1[5..]);
        buf.extend_from_slice(b"\n");
        buf.extend_from_slice(&a2);
        let got = c.decode(&mut buf).unwrap().unwrap();
        assert_eq!((got.id, got.status), (1, Status::Done));
        let got = c.decode(&mut buf).unwrap().unwrap();
        assert_eq!((got.id, got.status, got.code), (2, Status::Error, 4));
        assert_eq!(got.msg.as_deref(), Some("unreachable"));
        assert!(c.decode(&mut buf).unwrap().is_none());
        // A truncated message at EOF is dropped, not an error.
        a2.truncate(10);
        buf.extend_from_slice(&a2);
        assert!(c.decode_eof(&mut buf).unwrap().is_none());
        assert!(buf.is_empty());
    }

    #[test]
    fn oversize_and_non_ack_are_errors() {
        let mut c = EkiCodec::new(64);
        let mut buf = BytesMut::new();
        buf.extend_from_slice(
            format!("<Ack Id=\"1\"><Msg>{}</Msg></Ack>", "x".repeat(100)).as_bytes(),
        );
        assert!(matches!(
            c.decode(&mut buf),
            Err(CodecError::Frame(FrameError::Oversize { .. }))
        ));
        let mut c = EkiCodec::new(16384);
        let mut buf = BytesMut::from(&b"<Cmd Id=\"1\" Op=\"PING\"/>"[..]);
        assert!(matches!(c.decode(&mut buf), Err(CodecError::Message(_))));
    }

    #[test]
    fn encodes_a_command_the_protocol_decodes() {
        let mut c = EkiCodec::new(16384);
        let mut buf = BytesMut::new();
        let cmd = Cmd {
            id: 7,
            op: Op::PtpAxis {
                axes: [0.0, -90.0, 90.0, 0.0, 90.0, 0.0],
                vel: 30.0,
            },
        };
        c.encode(cmd.clone(), &mut buf).unwrap();
        let text = std::str::from_utf8(&buf).unwrap();
        assert!(text.ends_with("\r\n"));
        assert_eq!(Cmd::decode(text.trim_end().as_bytes()).unwrap(), cmd);
        let bad = Cmd {
            id: 8,
            op: Op::PtpAxis {
                axes: [f64::NAN, 0.0, 0.0, 0.0, 0.0, 0.0],
                vel: 30.0,
            },
        };
        let before = buf.len();
        assert!(c.encode(bad, &mut buf).is_err());
        assert_eq!(buf.len(), before, "nothing written");
    }
}
