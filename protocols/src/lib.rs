//! KUKA RSI and EKI wire formats, sans-IO: this crate parses and writes bytes and holds
//! protocol state. It never touches sockets, an async runtime or the clock; where time
//! matters it is an argument.
//!
//! - [`rsi`]: RobotSensorInterface over UDP — `<Rob>` datagrams ([`rsi::state`]), `<Sen>`
//!   replies ([`rsi::reply`]), the RSI Ethernet config file ([`rsi::config`]). The IPOC,
//!   `Delay` and link bookkeeping of a stream is `reentry_stream::session`.
//! - [`eki`]: EthernetKRL over TCP — our `<Cmd>`/`<Ack>` protocol (the contract the KRL
//!   server program and the mock implement, documented there), the stream deframer, the
//!   EthernetKRL config file.
//!
//! One RSI cycle as the live stream runs it (state and buffer reused, nothing allocated):
//!
//! ```
//! use protocols::rsi::{config::RsiConfig, reply::{SenLayout, SenReply}, state::RobState};
//! let config = RsiConfig::adapter_default("192.168.1.10", 49152);
//! let layout = SenLayout::from_config(&config);
//! let (mut state, mut reply, mut out) = (RobState::default(), SenReply::default(), Vec::new());
//! let datagram = br#"<Rob Type="KUKA"><RIst X="1" Y="2" Z="3" A="0" B="90" C="0"/><IPOC>4</IPOC></Rob>"#;
//! state.decode_into(datagram)?;
//! reply.ipoc = state.ipoc;
//! reply.rkorr = Some(protocols::Cartesian { x: 0.25, ..Default::default() });
//! out.clear();
//! layout.encode(&reply, &mut out)?;
//! assert!(out.starts_with(br#"<Sen Type="ReEntry"><RKorr X="0.250000" Y="0.000000""#));
//! assert!(out.ends_with(b"<IPOC>4</IPOC></Sen>"));
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! An EKI exchange: encode a command, deframe the reply stream, decode the ack.
//!
//! ```
//! use protocols::eki::{deframe::Deframer, message::{Ack, Cmd, Op, Status}};
//! let wire = Cmd { id: 7, op: Op::Ping }.to_bytes()?;
//! assert_eq!(wire, br#"<Cmd Id="7" Op="PING"></Cmd>"#);
//! let mut d = Deframer::new();
//! d.push(b"\r\n<Ack Id=\"7\" Status=\"DONE\" Code=\"0\"></A");
//! assert!(d.next_message().is_none());
//! d.push(b"ck>");
//! let ack = Ack::decode(&d.next_message().expect("one message")?)?;
//! assert_eq!((ack.id, ack.status), (7, Status::Done));
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
#![forbid(unsafe_code)]

pub mod common;
pub mod eki;
pub mod error;
pub mod rsi;
mod xml;

pub use common::{AXIS_NAMES, Axes, Cartesian, EXT_AXIS_NAMES};
pub use error::{ConfigError, DatagramError, EncodeError};
