//! hcm-model: the mechanism model of the hybrid conveying mechanism (HCM),
//! shared by the controllers in `hcm-gateway` and the plant in `sim-umac`.
//!
//! Sans-IO and clock-free: time is always passed in.

pub mod dynamics;

pub use dynamics::{JointDynamics, Matrix, MotorSet, Vector};
