//! Fuzz the server-side request decoder: byte 0 seeds how the stream is
//! split, the rest is the stream (see `pmac_protocol::fuzzing::request_decoder`).
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| pmac_protocol::fuzzing::request_decoder(data));
