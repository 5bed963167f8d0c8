//! hcm-model: the mechanism model of the hybrid conveying mechanism (HCM),
//! shared by the controllers in `hcm-gateway` and the plant in `sim-umac`.
//!
//! Sans-IO and clock-free: time is always passed in. Axis order everywhere:
//! l1, l2, l3, l4 (sliders), φ1, φ2 (turnover wheels), travel1, travel2.
//! docs/model.md derives the model and lists every assumption.

pub mod config;
pub mod disturbance;
pub mod dynamics;
pub mod hcm;
pub mod kinematics;
pub mod plant;
pub mod seeded;
pub mod sensors;
pub mod trajectory;
pub mod travel;

pub use config::{ConfigError, DeviationPattern, HcmConfig, AXES};
pub use disturbance::Disturbances;
pub use dynamics::{JointDynamics, Matrix, MotorSet, Vector};
pub use hcm::HcmDynamics;
pub use kinematics::{LiftGeometry, SidePose};
pub use plant::{AppliedDisturbances, Plant, PlantOptions, PlantState};
pub use sensors::Sensors;
pub use trajectory::{DesiredState, TaskState, Trajectory};
pub use travel::TravelAxis;

/// Short names of the eight axes, in order (for logs, CSV headers, JSON).
pub const AXIS_NAMES: [&str; AXES] = ["l1", "l2", "l3", "l4", "phi1", "phi2", "travel1", "travel2"];
