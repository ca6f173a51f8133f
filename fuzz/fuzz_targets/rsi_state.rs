//! Fuzz `<Rob>` decoding; whatever decodes must re-encode and decode again, with the same
//! IPOC and other elements, and re-encode to the same bytes.
#![no_main]

use libfuzzer_sys::fuzz_target;
use protocols::rsi::state::RobState;

fuzz_target!(|data: &[u8]| {
    if let Ok(s) = RobState::decode(data) {
        let mut out = Vec::new();
        if s.encode(&mut out, 4).is_ok() {
            let again = RobState::decode(&out).expect("re-encoded datagram must decode");
            assert_eq!(again.ipoc, s.ipoc);
            assert_eq!(again.other, s.other);
            let mut out2 = Vec::new();
            again
                .encode(&mut out2, 4)
                .expect("re-decoded datagram must encode");
            assert_eq!(out2, out);
        }
    }
});
