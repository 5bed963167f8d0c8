//! Fuzz the operator socket's JSON-RPC handling: each line of the
//! input is one request to a stand-in core
//! (see `hcm_gateway_fuzz::operator::request_lines`).
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| hcm_gateway_fuzz::operator::request_lines(data));
