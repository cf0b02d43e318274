//! Any bytes as a datagram: the decoder and the link's accounting must hold their properties
//! (`scolio_studio::rig::link::check_datagram`): no panic, every datagram counted once and by
//! what became of it, accepted messages re-encode stably.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Err(property) = scolio_studio::rig::link::check_datagram(data) {
        panic!("{property}: {data:02x?}");
    }
});
