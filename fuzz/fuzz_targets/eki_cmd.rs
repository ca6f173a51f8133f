//! Fuzz `<Cmd>` decoding; valid commands re-encode to a command with the same Id that
//! re-encodes to the same bytes (values are rounded to `EKI_DECIMALS`, so the decoded
//! command itself need not be equal).
#![no_main]

use libfuzzer_sys::fuzz_target;
use protocols::eki::message::Cmd;

fuzz_target!(|data: &[u8]| {
    let _ = Cmd::peek_id(data);
    if let Ok(c) = Cmd::decode(data)
        && let Ok(bytes) = c.to_bytes()
    {
        let again = Cmd::decode(&bytes).expect("re-encoded command must decode");
        assert_eq!(again.id, c.id);
        assert_eq!(
            again.to_bytes().expect("re-decoded command must encode"),
            bytes
        );
    }
});
