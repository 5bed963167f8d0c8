//! The telemetry frame sent to subscribers: the loop's latest state in axis
//! units, converted from its samples outside the real-time thread.

use serde::Serialize;

use crate::config::AXES;

/// One telemetry sample as subscribers receive it.
#[derive(Debug, Clone, PartialEq, Serialize, Default)]
pub struct TelemetryFrame {
    /// Loop cycle the sample was taken in.
    pub cycle: u64,
    /// Loop time, seconds.
    pub time_s: f64,
    /// Safety state name.
    pub state: String,
    /// Measured positions, axis units.
    pub position: [f64; AXES],
    /// Reference positions.
    pub desired: [f64; AXES],
    /// Output voltages after the safety verdict.
    pub voltage: [f64; AXES],
}
