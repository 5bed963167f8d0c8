//! Fuzz sim-umac's PLC parser and scans: the input is the program text
//! between `OPEN PLC 1 CLEAR` and `CLOSE`
//! (see `hcm_gateway_fuzz::sim::plc_program`).
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| hcm_gateway_fuzz::sim::plc_program(data));
