//! Fuzz `<Sen>` decoding with the adapter's RECEIVE layout; decoded replies re-encode, decode
//! again with the same IPOC and re-encode to the same bytes. The layout is tried under the
//! adapter's `Type` and under `KROSHU`, the `Type` of the KUKA SDK replies in
//! `rsi_packets.txt` that seed this target (under the adapter's `Type` alone no seed
//! decodes, and the round trip is never reached).
#![no_main]

use libfuzzer_sys::fuzz_target;
use protocols::rsi::config::RsiConfig;
use protocols::rsi::reply::SenLayout;

fuzz_target!(|data: &[u8]| {
    let config = RsiConfig::adapter_default("127.0.0.1", 49152);
    for layout in [
        SenLayout::from_config(&config),
        SenLayout::new("KROSHU", &config.receive),
    ] {
        if let Ok(r) = layout.decode(data) {
            let mut out = Vec::new();
            if layout.encode(&r, &mut out).is_ok() {
                let again = layout.decode(&out).expect("re-encoded reply must decode");
                assert_eq!(again.ipoc, r.ipoc);
                let mut out2 = Vec::new();
                layout
                    .encode(&again, &mut out2)
                    .expect("re-decoded reply must encode");
                assert_eq!(out2, out);
            }
        }
    }
});
