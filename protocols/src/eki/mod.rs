//! EthernetKRL (EKI) over TCP: our `<Cmd>`/`<Ack>` protocol, sans-IO.
//!
//! The contract (transport, framing, every `Op` and `Code`, the Id and `LAST` rules, the
//! EthernetKRL config) is stated once, in `docs/contracts.md` §1; the adapter, the KRL
//! server program and the mock controller all implement it. This crate holds:
//!
//! - [`message`]: the message types with `encode`/`decode`.
//! - [`deframe`]: splitting the TCP byte stream into messages (size cap, resync).
//! - [`config`]: the EthernetKRL config XML (read/write), the generator of ours
//!   ([`config::EkiConfig::reentry`]), and the check that a config declares every tag the
//!   encoders can emit ([`config::EkiConfig::check`]).
//!
//! Nothing here opens a socket; the link (tokio) lives in `reentry-station`.

pub mod config;
pub mod deframe;
pub mod message;
