//! The eight drives' controllers as one unit: the 6-DOF law on the
//! lifting-turnover joints (axes 1–6) and the same law with `N = 1` on each
//! travel axis (axes 7, 8), stepped together on the eight-axis measurement
//! and trajectory. Used by `simulate` and by the daemon's real-time loop.

use hcm_model::{DesiredState, HcmDynamics, TravelAxis, Vector, AXES};

use super::gains::Law;
use super::settings::ControllerSettings;
use super::{
    BacksteppingController, Controller, ControllerConfig, Desired, GainError, Measurement, Output,
    ResistiveTerm,
};

fn split_desired(all: &DesiredState) -> (Desired<6>, [Desired<1>; 2]) {
    let six = Desired {
        position: all.q.fixed_rows::<6>(0).into_owned(),
        velocity: all.qd.fixed_rows::<6>(0).into_owned(),
        acceleration: all.qdd.fixed_rows::<6>(0).into_owned(),
        jerk: all.qddd.fixed_rows::<6>(0).into_owned(),
    };
    let one = |k: usize| Desired {
        position: Vector::<1>::new(all.q[k]),
        velocity: Vector::<1>::new(all.qd[k]),
        acceleration: Vector::<1>::new(all.qdd[k]),
        jerk: Vector::<1>::new(all.qddd[k]),
    };
    (six, [one(6), one(7)])
}

fn split_measurement(all: &Measurement<AXES>) -> (Measurement<6>, [Measurement<1>; 2]) {
    let six = Measurement {
        position: all.position.fixed_rows::<6>(0).into_owned(),
        velocity: all.velocity.fixed_rows::<6>(0).into_owned(),
        current: all.current.fixed_rows::<6>(0).into_owned(),
    };
    let one = |k: usize| Measurement {
        position: Vector::<1>::new(all.position[k]),
        velocity: Vector::<1>::new(all.velocity[k]),
        current: Vector::<1>::new(all.current[k]),
    };
    (six, [one(6), one(7)])
}

/// The eight-axis controller set the simulator (and the daemon) runs.
pub struct AxisControllers {
    /// Axes 1–6.
    pub hcm: BacksteppingController<HcmDynamics, 6>,
    /// Axes 7 and 8.
    pub travel: [BacksteppingController<TravelAxis, 1>; 2],
}

impl AxisControllers {
    /// Controllers on the nominal models with the given configurations (the
    /// travel configuration is used for both travel axes).
    pub fn new(
        hcm: HcmDynamics,
        travel: [TravelAxis; 2],
        hcm_config: ControllerConfig<6>,
        travel_config: ControllerConfig<1>,
    ) -> Result<Self, GainError> {
        let [left, right] = travel;
        Ok(Self {
            // φ1, φ2: the tie rod's torsion in α2 at the desired twist.
            hcm: BacksteppingController::new(hcm, hcm_config)?
                .with_spring_at_desired([false, false, false, false, true, true]),
            travel: [
                BacksteppingController::new(left, travel_config)?,
                BacksteppingController::new(right, travel_config)?,
            ],
        })
    }

    /// The selected law of `settings` with its gains and options on the
    /// nominal models; the travel axes take the first slider's gains.
    pub fn from_settings(
        settings: &ControllerSettings,
        hcm: HcmDynamics,
        travel: [TravelAxis; 2],
        voltage_limit: f64,
    ) -> Result<Self, GainError> {
        let (six, one) = settings.configs(voltage_limit);
        Self::new(hcm, travel, six, one)
    }

    /// The paper's gains for `law` on the nominal models, default options
    /// but for the resistive term.
    pub fn paper(
        law: Law,
        hcm: HcmDynamics,
        travel: [TravelAxis; 2],
        voltage_limit: f64,
        resistive_term: ResistiveTerm,
    ) -> Result<Self, GainError> {
        let settings = ControllerSettings {
            kind: law,
            resistive_term,
            ..ControllerSettings::default()
        };
        Self::from_settings(&settings, hcm, travel, voltage_limit)
    }

    /// Tells every controller the link's output delay (periods), what
    /// ABSMC+NDO2's `output_delay_periods = "link"` stands for.
    pub fn set_link_output_delay(&mut self, periods: f64) -> Result<(), GainError> {
        self.hcm.set_link_output_delay(periods)?;
        for travel in &mut self.travel {
            travel.set_link_output_delay(periods)?;
        }
        Ok(())
    }

    /// Steps all three controllers; returns the eight voltages and outputs.
    pub fn step(
        &mut self,
        measured: &Measurement<AXES>,
        desired: &DesiredState,
        dt: f64,
    ) -> ([f64; AXES], Output<6>, [Output<1>; 2]) {
        self.step_after(measured, desired, dt, dt)
    }

    /// [`step`](Self::step) on a sample taken `elapsed` after the previous
    /// one, the output to be held for `period`
    /// ([`BacksteppingController::step_after`]).
    pub fn step_after(
        &mut self,
        measured: &Measurement<AXES>,
        desired: &DesiredState,
        elapsed: f64,
        period: f64,
    ) -> ([f64; AXES], Output<6>, [Output<1>; 2]) {
        let (m6, [m7, m8]) = split_measurement(measured);
        let (d6, [d7, d8]) = split_desired(desired);
        let o6 = self.hcm.step_after(&m6, &d6, elapsed, period);
        let o7 = self.travel[0].step_after(&m7, &d7, elapsed, period);
        let o8 = self.travel[1].step_after(&m8, &d8, elapsed, period);
        let mut u = [0.0; AXES];
        u[..6].copy_from_slice(o6.voltage.as_slice());
        u[6] = o7.voltage[0];
        u[7] = o8.voltage[0];
        (u, o6, [o7, o8])
    }

    /// Tells the controllers which voltages the DAC really produced.
    pub fn applied(&mut self, u: &[f64; AXES]) {
        self.hcm
            .applied_voltage(&Vector::<6>::from_column_slice(&u[..6]));
        self.travel[0].applied_voltage(&Vector::<1>::new(u[6]));
        self.travel[1].applied_voltage(&Vector::<1>::new(u[7]));
    }
}
