//! Inputs cargo-fuzz found (minimized), kept as regression tests. Each one once decoded
//! but did not survive our own encode → decode; now it is refused with a typed error.

use protocols::error::DatagramError;
use protocols::rsi::config::RsiConfig;
use protocols::rsi::reply::SenLayout;
use protocols::rsi::state::RobState;

/// `rsi_state` target, 2026-12-15: quick-xml (the fallback parser) reads `<\t/>` as an
/// element named "", which re-encodes as `</>`.
#[test]
fn an_element_without_a_name_is_refused() {
    for d in [
        &b"<Rob><\t/><IPOC>0</IPOC></Rob>"[..],
        b"<Rob><\t>x</\t><IPOC>0</IPOC></Rob>",
        b"<Rob><1A/><IPOC>0</IPOC></Rob>",
    ] {
        match RobState::decode(d) {
            Err(DatagramError::NotXml(m)) => assert!(m.contains("XML name"), "{m}"),
            other => panic!("{:?}: {other:?}", String::from_utf8_lossy(d)),
        }
    }
    let sen = SenLayout::from_config(&RsiConfig::adapter_default("h", 1));
    assert!(
        sen.decode(b"<Sen Type=\"x\"><\t/><IPOC>1</IPOC></Sen>")
            .is_err()
    );
    // Names XML allows still decode, and round-trip.
    let ok = RobState::decode(b"<Rob><_a.b-1 x=\"1\"/><a:b/><IPOC>5</IPOC></Rob>").unwrap();
    let mut out = Vec::new();
    ok.encode(&mut out, 4).unwrap();
    assert_eq!(RobState::decode(&out).unwrap().other, ok.other);
}
