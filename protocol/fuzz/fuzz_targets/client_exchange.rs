//! Fuzz the client-side reply decoding (one exchange): byte 0 picks the
//! request, byte 1 seeds the split, the rest is the reply
//! (see `pmac_protocol::fuzzing::client_exchange`).
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| pmac_protocol::fuzzing::client_exchange(data));
