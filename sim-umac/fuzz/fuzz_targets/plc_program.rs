//! Fuzz the PLC compiler and scanner: the input is a PLC buffer's body
//! (see `sim_umac::fuzzing::plc_bytes`).
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| sim_umac::fuzzing::plc_bytes(data));
