//! Fuzz the configuration loaders: byte 0 picks hcm-gateway.toml or
//! hcm.toml, the rest is the file's text
//! (see `hcm_gateway_fuzz::config::load`).
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| hcm_gateway_fuzz::config::load(data));
