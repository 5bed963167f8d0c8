//! hcm-gateway: the host-PC daemon of the hybrid conveying mechanism (HCM).
//!
//! It speaks the PMAC Ethernet protocol to a UMAC motion controller, closes
//! the loop over eight servo drives with the paper's ABSMC+NDO family of
//! controllers (shipped: ABSMC+NDO2) in a pinned real-time thread, and
//! serves operators over a local Unix socket.

pub mod commands;
pub mod config;
pub mod control;
pub mod ctl;
pub mod daemon;
pub mod harness;
pub mod link;
pub mod logging;
pub mod notify;
pub mod opcua;
pub mod operator;
pub mod plots;
pub mod rt;
pub mod safety;
pub mod simulate;
