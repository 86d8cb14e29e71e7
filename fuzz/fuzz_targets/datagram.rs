//! The camera hosts' datagrams as `ballrig serve` decodes them; whatever
//! decodes must encode back to the same bytes.
#![no_main]
use libfuzzer_sys::fuzz_target;
use rig::datagram::Datagram;

fuzz_target!(|data: &[u8]| {
    if let Ok(d) = Datagram::decode(data) {
        let again = d.encode();
        assert_eq!(&again[..], data, "decode/encode round trip");
    }
});
