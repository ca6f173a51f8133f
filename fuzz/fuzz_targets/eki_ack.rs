//! Fuzz `<Ack>` decoding; decoded acks re-encode, decode again with the same Id and
//! re-encode to the same bytes.
#![no_main]

use libfuzzer_sys::fuzz_target;
use protocols::eki::message::Ack;

fuzz_target!(|data: &[u8]| {
    if let Ok(a) = Ack::decode(data)
        && let Ok(bytes) = a.to_bytes()
    {
        let again = Ack::decode(&bytes).expect("re-encoded ack must decode");
        assert_eq!(again.id, a.id);
        assert_eq!(again.to_bytes().expect("re-decoded ack must encode"), bytes);
    }
});
