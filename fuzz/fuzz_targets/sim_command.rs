//! Fuzz sim-umac's online command interpreter: the input is one
//! GETRESPONSE payload for a fresh lockstep machine
//! (see `hcm_gateway_fuzz::sim::command_line`).
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| hcm_gateway_fuzz::sim::command_line(data));
