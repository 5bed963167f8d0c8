//! Fuzz the online command interpreter: the input is one GETRESPONSE payload
//! (see `sim_umac::fuzzing::command_bytes`).
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| sim_umac::fuzzing::command_bytes(data));
