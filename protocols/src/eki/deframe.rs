//! Splits a TCP byte stream into EKI messages: one top-level XML element per message.
//!
//! [`FrameScanner`] works on a caller-owned [`BytesMut`] (the shape of a tokio-util
//! `Decoder::decode`), [`Deframer`] owns its buffer (`push` bytes, take `next_message`).
//! Both keep their lexer state between calls, so partial reads cost nothing extra and
//! several messages in one read come out one by one. Bytes between messages (whitespace,
//! junk, an XML declaration or comment) are dropped. A message longer than the limit
//! (EKI's BUFFSIZE, 16 384 bytes by default) yields [`FrameError::Oversize`] once; the rest
//! of it is discarded and scanning resumes with the next message. A `<` inside a tag
//! (e.g. a truncated message followed by a new one) yields [`FrameError::Malformed`] and
//! scanning resumes at that `<`.
//!
//! The scanner only finds boundaries (tags, quoted attribute values, comments, depth); it
//! does not check names or decode values — [`crate::eki::message`] does that.

use bytes::{Buf, Bytes, BytesMut};
use thiserror::Error;

/// EKI's default `BUFFSIZE` (bytes), the default message size limit.
pub const DEFAULT_BUFFSIZE: usize = 16384;

/// A problem in the byte stream. Scanning can continue after either.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum FrameError {
    /// A message exceeded the limit; it is discarded up to its end.
    #[error("message longer than {limit} bytes, discarded")]
    Oversize {
        /// The limit in bytes.
        limit: usize,
    },
    /// A message broke off (a `<` where it cannot be); scanning resumes at that `<`.
    #[error("malformed message ({0}), discarded")]
    Malformed(&'static str),
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Lex {
    /// Between messages, skipping junk.
    Idle,
    /// Between messages, `<` at offset 0.
    Lt,
    /// Between messages, in `<?…>` or `<!…>`.
    SkipMarkup,
    /// In a message, in text content.
    Content,
    /// In a message, after `<`.
    TagLt,
    /// In a start tag outside quotes.
    StartTag,
    /// In a quoted attribute value.
    Quote(u8),
    /// In an end tag.
    EndTag,
    /// After `<!`.
    Bang,
    /// After `<!-`.
    BangDash,
    /// In a comment; the count of `-` just seen.
    Comment(u8),
    /// In `<?…>` or `<!…>` (not a comment) inside a message.
    Markup,
}

fn is_name_start(b: u8) -> bool {
    b.is_ascii_alphabetic() || b == b'_' || b == b':' || b >= 0x80
}

/// Incremental message boundary scanner over a caller-owned buffer.
#[derive(Debug, Clone)]
pub struct FrameScanner {
    limit: usize,
    lex: Lex,
    /// Next unscanned offset in the buffer.
    pos: usize,
    depth: u32,
    slash: bool,
    discarding: bool,
}

impl Default for FrameScanner {
    fn default() -> Self {
        FrameScanner::new(DEFAULT_BUFFSIZE)
    }
}

impl FrameScanner {
    /// A scanner with a message size limit in bytes (at least 1).
    pub fn new(limit: usize) -> FrameScanner {
        FrameScanner {
            limit: limit.max(1),
            lex: Lex::Idle,
            pos: 0,
            depth: 0,
            slash: false,
            discarding: false,
        }
    }

    /// The size limit.
    pub fn limit(&self) -> usize {
        self.limit
    }

    /// True when between messages (nothing partial is pending).
    pub fn is_idle(&self) -> bool {
        self.lex == Lex::Idle && !self.discarding
    }

    fn reset(&mut self) {
        self.lex = Lex::Idle;
        self.pos = 0;
        self.depth = 0;
        self.slash = false;
    }

    /// Takes the next complete message off the front of `src`, dropping junk before it.
    /// `Ok(None)`: need more bytes (everything scanned stays in `src`, except dropped
    /// junk and discarded oversize bytes). Between calls the caller may only append to
    /// `src`. After an `Err`, call again to continue.
    pub fn decode(&mut self, src: &mut BytesMut) -> Result<Option<Bytes>, FrameError> {
        loop {
            if self.lex == Lex::Idle && !self.discarding {
                match src.iter().position(|&b| b == b'<') {
                    Some(i) => {
                        src.advance(i);
                        self.lex = Lex::Lt;
                        self.pos = 1;
                    }
                    None => {
                        src.clear();
                        self.pos = 0;
                        return Ok(None);
                    }
                }
            }
            if self.pos >= src.len() {
                if self.discarding {
                    src.clear();
                    self.pos = 0;
                }
                return Ok(None);
            }
            let b = src[self.pos];
            if self.lex == Lex::SkipMarkup && self.pos >= self.limit {
                // An endless `<!…`/`<?…` between messages: drop it as junk.
                src.advance(self.pos);
                self.reset();
                return Err(FrameError::Oversize { limit: self.limit });
            }
            let in_message = !matches!(self.lex, Lex::Idle | Lex::Lt | Lex::SkipMarkup);
            if in_message && !self.discarding && self.pos >= self.limit {
                // Drop what we have and keep lexing the rest of it without storing.
                src.advance(self.pos);
                self.pos = 0;
                self.discarding = true;
                return Err(FrameError::Oversize { limit: self.limit });
            }
            match self.step(b) {
                Step::Continue => self.pos += 1,
                Step::Junk => {
                    // The `<` at offset 0 did not start anything: drop it.
                    src.advance(1);
                    self.reset();
                }
                Step::DropThrough => {
                    src.advance(self.pos + 1);
                    self.reset();
                }
                Step::Complete => {
                    let end = self.pos + 1;
                    self.reset();
                    if self.discarding {
                        self.discarding = false;
                        src.advance(end);
                        continue;
                    }
                    return Ok(Some(src.split_to(end).freeze()));
                }
                Step::Malformed(why) => {
                    // Resume at this `<`.
                    src.advance(self.pos);
                    self.reset();
                    if self.discarding {
                        self.discarding = false;
                        continue;
                    }
                    return Err(FrameError::Malformed(why));
                }
            }
        }
    }

    /// Advances the lexer by one byte: what the scanner does with it.
    fn step(&mut self, b: u8) -> Step {
        match self.lex {
            Lex::Idle => Step::Continue,
            Lex::Lt => self.after_lt(b),
            Lex::SkipMarkup => match b {
                b'>' => Step::DropThrough,
                _ => Step::Continue,
            },
            Lex::Content => {
                if b == b'<' {
                    self.lex = Lex::TagLt;
                }
                Step::Continue
            }
            Lex::TagLt => self.after_tag_lt(b),
            Lex::StartTag => self.in_start_tag(b),
            Lex::Quote(q) => {
                if b == q {
                    self.lex = Lex::StartTag;
                    Step::Continue
                } else if b == b'<' {
                    Step::Malformed("'<' inside an attribute value")
                } else {
                    Step::Continue
                }
            }
            Lex::EndTag => self.in_end_tag(b),
            Lex::Bang => {
                self.lex = if b == b'-' {
                    Lex::BangDash
                } else {
                    Lex::Markup
                };
                Step::Continue
            }
            Lex::BangDash => {
                self.lex = if b == b'-' {
                    Lex::Comment(0)
                } else {
                    Lex::Markup
                };
                Step::Continue
            }
            Lex::Comment(n) => {
                self.lex = match b {
                    b'-' => Lex::Comment(n.saturating_add(1)),
                    b'>' if n >= 2 => Lex::Content,
                    _ => Lex::Comment(0),
                };
                Step::Continue
            }
            Lex::Markup => {
                if b == b'>' {
                    self.lex = Lex::Content;
                }
                Step::Continue
            }
        }
    }

    /// Between messages after a `<`: a start tag begins a message, `<?`/`<!` is
    /// skipped, anything else is junk.
    fn after_lt(&mut self, b: u8) -> Step {
        if is_name_start(b) {
            self.lex = Lex::StartTag;
            self.depth = 0;
            self.slash = false;
            Step::Continue
        } else if b == b'?' || b == b'!' {
            self.lex = Lex::SkipMarkup;
            Step::Continue
        } else {
            Step::Junk
        }
    }

    /// In a message after a `<`: an end tag, a comment or markup, or a start tag.
    fn after_tag_lt(&mut self, b: u8) -> Step {
        if b == b'/' {
            self.lex = Lex::EndTag;
            Step::Continue
        } else if b == b'!' {
            self.lex = Lex::Bang;
            Step::Continue
        } else if b == b'?' {
            self.lex = Lex::Markup;
            Step::Continue
        } else if is_name_start(b) {
            self.lex = Lex::StartTag;
            self.slash = false;
            Step::Continue
        } else if b == b'<' {
            Step::Malformed("'<' after '<'")
        } else {
            // `<` followed by junk inside content: not well-formed; the decoder
            // will refuse the message, the framing continues.
            self.lex = Lex::Content;
            Step::Continue
        }
    }

    /// In a start tag: quotes, an empty-element `/>`, or its `>` (one level deeper).
    fn in_start_tag(&mut self, b: u8) -> Step {
        match b {
            b'"' | b'\'' => {
                self.lex = Lex::Quote(b);
                self.slash = false;
                Step::Continue
            }
            b'/' => {
                self.slash = true;
                Step::Continue
            }
            b'>' => {
                self.lex = Lex::Content;
                if self.slash {
                    if self.depth == 0 {
                        Step::Complete
                    } else {
                        Step::Continue
                    }
                } else {
                    self.depth += 1;
                    Step::Continue
                }
            }
            b'<' => Step::Malformed("'<' inside a tag"),
            _ => {
                self.slash = false;
                Step::Continue
            }
        }
    }

    /// In an end tag: its `>` closes a level, the message's when at the top.
    fn in_end_tag(&mut self, b: u8) -> Step {
        match b {
            b'>' => {
                self.lex = Lex::Content;
                if self.depth <= 1 {
                    Step::Complete
                } else {
                    self.depth -= 1;
                    Step::Continue
                }
            }
            b'<' => Step::Malformed("'<' inside an end tag"),
            _ => Step::Continue,
        }
    }
}

enum Step {
    Continue,
    Junk,
    DropThrough,
    Complete,
    Malformed(&'static str),
}

/// A deframer that owns its buffer: [`Deframer::push`] what the socket read, then take
/// [`Deframer::next_message`] until it returns `None`.
#[derive(Debug, Clone, Default)]
pub struct Deframer {
    buf: BytesMut,
    scanner: FrameScanner,
}

impl Deframer {
    /// A deframer with the default limit ([`DEFAULT_BUFFSIZE`]).
    pub fn new() -> Deframer {
        Deframer::default()
    }

    /// A deframer with a message size limit in bytes.
    pub fn with_limit(limit: usize) -> Deframer {
        Deframer {
            buf: BytesMut::new(),
            scanner: FrameScanner::new(limit),
        }
    }

    /// Appends bytes read from the stream.
    pub fn push(&mut self, bytes: &[u8]) {
        self.buf.extend_from_slice(bytes);
    }

    /// The next complete message, an error about the stream (after which more messages
    /// may follow), or `None` when more bytes are needed.
    pub fn next_message(&mut self) -> Option<Result<Bytes, FrameError>> {
        self.scanner.decode(&mut self.buf).transpose()
    }

    /// Bytes held (a partial message).
    pub fn buffered(&self) -> usize {
        self.buf.len()
    }

    /// True when no partial message is pending.
    pub fn is_idle(&self) -> bool {
        self.scanner.is_idle() && self.buf.is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn all(d: &mut Deframer) -> Vec<Result<String, FrameError>> {
        let mut v = Vec::new();
        while let Some(m) = d.next_message() {
            v.push(m.map(|b| String::from_utf8(b.to_vec()).unwrap()));
        }
        v
    }

    #[test]
    fn several_messages_junk_and_whitespace() {
        let mut d = Deframer::new();
        d.push(
            b"  junk < 5 \n<?xml version=\"1.0\"?><!-- hi --><Ack Id=\"1\"/>\r\n<Cmd Id=\"2\" \
              Op=\"PING\"></Cmd>xx<Ack Id=\"3\" Msg=\"a>b/\"><Msg>x > y</Msg><!-- <a> --></Ack>",
        );
        assert_eq!(
            all(&mut d),
            vec![
                Ok("<Ack Id=\"1\"/>".to_string()),
                Ok("<Cmd Id=\"2\" Op=\"PING\"></Cmd>".to_string()),
                Ok("<Ack Id=\"3\" Msg=\"a>b/\"><Msg>x > y</Msg><!-- <a> --></Ack>".to_string()),
            ]
        );
        assert!(d.is_idle());
    }

    #[test]
    fn byte_by_byte_partial_reads() {
        let msg = b"<Cmd Id=\"7\" Op=\"LIN\"><Pos X=\"1\" Y=\"2\" Z=\"3\" A=\"0\" B=\"0\" C=\"0\"/></Cmd>";
        let mut d = Deframer::new();
        let mut got = Vec::new();
        for _ in 0..3 {
            for b in msg.iter() {
                d.push(&[*b]);
                while let Some(m) = d.next_message() {
                    got.push(m.unwrap());
                }
            }
            d.push(b"\n");
        }
        assert_eq!(got.len(), 3);
        assert!(got.iter().all(|m| m.as_ref() == msg));
    }

    #[test]
    fn oversize_errors_once_and_resynchronises() {
        let mut d = Deframer::with_limit(64);
        let big = format!("<Ack Id=\"1\"><Msg>{}</Msg></Ack>", "z".repeat(200));
        d.push(big.as_bytes());
        d.push(b"<Ack Id=\"2\"/>");
        assert_eq!(
            all(&mut d),
            vec![
                Err(FrameError::Oversize { limit: 64 }),
                Ok("<Ack Id=\"2\"/>".into())
            ]
        );
        // Oversize split over many reads.
        for chunk in big.as_bytes().chunks(10) {
            d.push(chunk);
            assert!(matches!(
                d.next_message(),
                None | Some(Err(FrameError::Oversize { .. }))
            ));
            assert!(d.buffered() <= 64);
        }
        d.push(b"<Ack Id=\"3\"/>");
        assert_eq!(all(&mut d), vec![Ok("<Ack Id=\"3\"/>".into())]);
        // Exactly the limit passes.
        let mut d = Deframer::with_limit(13);
        d.push(b"<Ack Id=\"4\"/><Ack Id=\"55\"/><Ack Id=\"6\"/>");
        assert_eq!(
            all(&mut d),
            vec![
                Ok("<Ack Id=\"4\"/>".into()),
                Err(FrameError::Oversize { limit: 13 }),
                Ok("<Ack Id=\"6\"/>".into())
            ]
        );
    }

    #[test]
    fn endless_markup_between_messages_is_bounded() {
        let mut d = Deframer::with_limit(32);
        d.push(b"<!");
        for _ in 0..100 {
            d.push(&[b'x'; 10]);
            while let Some(m) = d.next_message() {
                assert_eq!(m, Err(FrameError::Oversize { limit: 32 }));
            }
            assert!(d.buffered() <= 32);
        }
        d.push(b"> <Ack Id=\"1\"/>");
        assert_eq!(all(&mut d), vec![Ok("<Ack Id=\"1\"/>".into())]);
    }

    #[test]
    fn truncated_message_resyncs_at_next_start() {
        let mut d = Deframer::new();
        d.push(b"<Cmd Id=\"1\" Op=\"PI<Cmd Id=\"2\" Op=\"PING\"/><Cmd Id=\"3\"<Cmd Id=\"4\"/>");
        assert_eq!(
            all(&mut d),
            vec![
                Err(FrameError::Malformed("'<' inside an attribute value")),
                Ok("<Cmd Id=\"2\" Op=\"PING\"/>".into()),
                Err(FrameError::Malformed("'<' inside a tag")),
                Ok("<Cmd Id=\"4\"/>".into()),
            ]
        );
    }

    #[test]
    fn scanner_on_external_buffer() {
        let mut s = FrameScanner::default();
        let mut buf = BytesMut::from(&b"<A/><B"[..]);
        assert_eq!(s.decode(&mut buf).unwrap().unwrap().as_ref(), b"<A/>");
        assert_eq!(s.decode(&mut buf).unwrap(), None);
        buf.extend_from_slice(b">t</B>");
        assert_eq!(s.decode(&mut buf).unwrap().unwrap().as_ref(), b"<B>t</B>");
        assert!(buf.is_empty());
    }
}
