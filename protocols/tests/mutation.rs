//! Mutation test: at least 10 000 mutated copies of the real datagrams and messages per run
//! (bit flips, insertions of XML-significant bytes and tokens, deletions, duplications,
//! truncations) go through every parser. Each must return `Ok` or a typed error — never
//! panic — and whatever decodes must re-encode to something that decodes again.

mod common;

use protocols::eki::config::EkiConfig;
use protocols::eki::deframe::Deframer;
use protocols::eki::message::{Ack, Cmd, Op, Pose};
use protocols::rsi::config::{ConfigElement, DataType, RsiConfig};
use protocols::rsi::reply::{SenLayout, SenReply};
use protocols::rsi::state::RobState;
use protocols::{Cartesian, DatagramError};

/// SplitMix64: a small deterministic generator (fixed seed: the run is reproducible).
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }
}

const TOKENS: &[&[u8]] = &[
    b"<",
    b">",
    b"/>",
    b"\"",
    b"'",
    b"=",
    b"&",
    b"&amp;",
    b"&#0;",
    b"&#x110000;",
    b"&bogus;",
    b"NaN",
    b"inf",
    b"-",
    b"1e309",
    b"-0",
    b"99999999999999999999999",
    b" ",
    b"\n",
    b"\t",
    b"<!--",
    b"-->",
    b"<![CDATA[",
    b"]]>",
    b"<?xml version=\"1.0\"?>",
    b"</Rob>",
    b"<Rob>",
    b"<IPOC>",
    b"</IPOC>",
    b"<Sen Type=\"KROSHU\">",
    b"<RIst/>",
    b"<X><Y/></X>",
    b"\xff",
    b"\xc3",
    b"\0",
    b"<Delay D=\"1\"/>",
];

fn mutate(rng: &mut Rng, src: &[u8]) -> Vec<u8> {
    let mut v = src.to_vec();
    for _ in 0..1 + rng.below(4) {
        let len = v.len();
        let at = rng.below(len + 1);
        match rng.below(7) {
            0 if len > 0 => {
                let i = rng.below(len);
                v[i] ^= 1 << rng.below(8);
            }
            1 => {
                let t = TOKENS[rng.below(TOKENS.len())];
                v.splice(at..at, t.iter().copied());
            }
            2 if len > 0 => {
                let n = 1 + rng.below(8.min(len - at.min(len - 1)));
                let at = at.min(len - 1);
                v.drain(at..(at + n).min(len));
            }
            3 => v.truncate(at),
            4 if len > 0 => {
                let a = rng.below(len);
                let b = (a + 1 + rng.below(40)).min(len);
                let piece = v[a..b].to_vec();
                v.splice(at..at, piece);
            }
            5 => v.insert(at, rng.next() as u8),
            _ => {
                // Replace a digit run's neighbour: numbers become non-numbers and back.
                if let Some(i) = v.iter().position(|c| c.is_ascii_digit()) {
                    let j = (i + rng.below(len - i)).min(len - 1);
                    v[j] = b"0123456789.-+eE x"[rng.below(17)];
                }
            }
        }
    }
    v
}

fn sdk_layout() -> SenLayout {
    let mut rx = vec![ConfigElement::channel("Stop", DataType::Bool, 1, None)];
    for a in ["A1", "A2", "A3", "A4", "A5", "A6"] {
        rx.push(ConfigElement::channel(
            &format!("AK.{a}"),
            DataType::Double,
            2,
            None,
        ));
    }
    SenLayout::new("KROSHU", &rx)
}

#[test]
fn mutated_rsi_datagrams_never_panic() {
    let mut rng = Rng(0x5EED_2026);
    let packets = common::packets();
    let robs: Vec<&[u8]> = packets[..2].iter().map(|p| p.as_bytes()).collect();
    let sens: Vec<&[u8]> = packets[2..].iter().map(|p| p.as_bytes()).collect();
    let sen = sdk_layout();
    let adapter = SenLayout::from_config(&RsiConfig::adapter_default("h", 1));
    let mut adapter_reply = Vec::new();
    adapter
        .encode(
            &SenReply {
                ipoc: 77,
                rkorr: Some(Cartesian::from_array([1.0, -2.0, 3.5, 0.1, -0.2, 0.3])),
                estr: Some("text & more".into()),
                ..SenReply::default()
            },
            &mut adapter_reply,
        )
        .unwrap();
    let (mut ok, mut err) = (0usize, 0usize);
    let mut state = RobState::default();
    for i in 0..12_000 {
        let base = robs[i % robs.len()];
        let m = mutate(&mut rng, base);
        match RobState::decode(&m) {
            Ok(s) => {
                ok += 1;
                let mut out = Vec::new();
                s.encode(&mut out, 4).unwrap();
                let again = RobState::decode(&out).unwrap_or_else(|e| {
                    panic!("re-decode of {:?}: {e}", String::from_utf8_lossy(&out))
                });
                assert_eq!(again.ipoc, s.ipoc);
                assert_eq!(again.other, s.other);
                // Encoding is a fixed point after one round trip.
                let mut out2 = Vec::new();
                again.encode(&mut out2, 4).unwrap();
                assert_eq!(out2, out);
            }
            Err(e) => {
                err += 1;
                // Errors render (Display) without panicking.
                assert!(!e.to_string().is_empty());
            }
        }
        // The reusing decoder agrees with the fresh one, value for value (nothing of the
        // previous datagram survives in the reused state).
        assert_eq!(
            state.decode_into(&m).map(|()| state.clone()).ok(),
            RobState::decode(&m).ok()
        );

        let (layout, base) = if i % 3 == 0 {
            (&adapter, adapter_reply.as_slice())
        } else {
            (&sen, sens[i % sens.len()])
        };
        let m = mutate(&mut rng, base);
        if let Ok(r) = layout.decode(&m) {
            let mut out = Vec::new();
            layout.encode(&r, &mut out).unwrap();
            let again = layout.decode(&out).unwrap();
            assert_eq!(again.ipoc, r.ipoc);
            let mut out2 = Vec::new();
            layout.encode(&again, &mut out2).unwrap();
            assert_eq!(out2, out);
        }
    }
    // The mutations exercise both outcomes substantially.
    assert!(ok > 500 && err > 5_000, "ok {ok}, err {err}");
    let big = vec![b' '; 70_000];
    assert!(matches!(
        RobState::decode(&big),
        Err(DatagramError::TooLarge { .. })
    ));
}

#[test]
fn mutated_eki_messages_and_configs_never_panic() {
    let mut rng = Rng(0xEC1_2026);
    let cmds: Vec<Vec<u8>> = [
        Op::Ptp {
            pos: Pose {
                cart: Cartesian::from_array([1.0, 2.0, 3.0, 4.0, 5.0, 6.0]),
                s: Some(2),
                t: Some(3),
            },
            vel: 10.0,
            base: 1,
            tool: 2,
        },
        Op::PtpAxis {
            axes: [0.0, -90.0, 90.0, 0.0, 90.0, 0.0],
            vel: 5.0,
        },
        Op::Last,
    ]
    .into_iter()
    .enumerate()
    .map(|(i, op)| {
        Cmd {
            id: i as u32 + 1,
            op,
        }
        .to_bytes()
        .unwrap()
    })
    .collect();
    let mut ack = Ack::error(9, 4, "unreachable <target>");
    ack.axis = Some([1.0; 6]);
    let ack = ack.to_bytes().unwrap();
    let eki_cfg = EkiConfig::reentry("1.2.3.4", 54600).to_xml();
    let rsi_cfg = RsiConfig::adapter_default("1.2.3.4", 49152).to_xml();
    let mut d = Deframer::with_limit(512);
    let mut frames = 0;
    for i in 0..4_000 {
        let m = mutate(&mut rng, &cmds[i % cmds.len()]);
        if let Ok(c) = Cmd::decode(&m) {
            // Whatever decodes and validates re-encodes.
            if c.validate().is_ok() {
                assert_eq!(Cmd::decode(&c.to_bytes().unwrap()).unwrap(), c);
            }
        }
        let _ = Cmd::peek_id(&m);
        d.push(&m);
        let m = mutate(&mut rng, &ack);
        if let Ok(a) = Ack::decode(&m)
            && let Ok(bytes) = a.to_bytes()
        {
            // Whatever decodes and encodes decodes again, to the same bytes.
            let again = Ack::decode(&bytes).unwrap();
            assert_eq!(again.id, a.id);
            assert_eq!(again.to_bytes().unwrap(), bytes);
        }
        d.push(&m);
        while let Some(f) = d.next_message() {
            if let Ok(f) = f {
                frames += 1;
                assert!(f.len() <= 512);
                let _ = Cmd::decode(&f);
            }
        }
        if i % 4 == 0 {
            let m = mutate(&mut rng, eki_cfg.as_bytes());
            if let Ok(s) = std::str::from_utf8(&m)
                && let Ok(c) = EkiConfig::from_xml(s)
            {
                assert_eq!(EkiConfig::from_xml(&c.to_xml()).unwrap(), c);
            }
            let m = mutate(&mut rng, rsi_cfg.as_bytes());
            if let Ok(s) = std::str::from_utf8(&m)
                && let Ok(c) = RsiConfig::from_xml(s)
            {
                assert_eq!(RsiConfig::from_xml(&c.to_xml()).unwrap(), c);
            }
        }
    }
    assert!(frames > 1_000, "frames {frames}");
}
