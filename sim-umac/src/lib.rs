//! sim-umac: a fake Turbo PMAC / UMAC that answers the PMAC Ethernet
//! protocol from a physics simulation of the hybrid conveying mechanism.
//!
//! The controller side is sans-IO and clock-free: [`pmac::Controller`] holds
//! memory, variables, motors and PLCs and advances one servo cycle at a time;
//! [`command::execute`] runs one command payload for a [`command::Session`].

pub mod command;
pub mod config;
pub mod error;
pub mod expr;
pub mod faults;
pub mod format;
pub mod lex;
pub mod machine;
pub mod memory;
pub mod motor;
pub mod mvar;
pub mod plc;
pub mod pmac;
pub mod vars;
