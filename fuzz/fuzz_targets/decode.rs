//! Any bytes as a datagram: the decoder and the link's accounting must hold their properties
//! (`scolio_studio::rig::link::check_datagram_and_sealed`): no panic, every datagram counted once
//! and by what became of it, accepted messages re-encode stably; each input also with its CRC
//! recomputed, so mutations get past the CRC to the field checks.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Err(property) = scolio_studio::rig::link::check_datagram_and_sealed(data) {
        panic!("{property}: {data:02x?}");
    }
});
