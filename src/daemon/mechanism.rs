//! The mechanism's controller as the gateway cycle runs it (the state
//! estimator and the paper's eight-axis backstepping family,
//! `control::AxisControllers`, on the nominal `hcm-model`), with the
//! conversions between the link's units (DAC volts, ADC counts) and the
//! controllers' (motor volts, amperes) by the mechanism's axis scaling; and
//! `hcm-model` trajectories as the cycle's trajectories.

use hcm_model::{DesiredState, HcmConfig, HcmDynamics, Scaling, TravelAxis, Vector, AXES};

use super::core::ControllerFactory;
use super::cycle::{LoopController, Measured, Reference, Trajectory};
use super::record::Estimates;
use crate::config::Config;
use crate::control::{
    AxisControllers, Controller, ControllerSettings, EstimatorConfig, GainError, StateEstimator,
};
use crate::simulate::gather;

/// ABSMC+NDO (or ABSMC+NDO2, ABSMC, BC) on axes 1–6 and the travel law on 7–8.
pub struct MechanismController {
    controllers: AxisControllers,
    estimator: StateEstimator<AXES>,
    /// ADC counts to amperes, DAC volts to and from motor volts.
    scaling: Scaling,
    /// ABSMC+NDO, ABSMC+NDO2: the observer's estimates of the last step.
    estimates: Option<Estimates>,
}

impl MechanismController {
    /// The selected controller with its configured gains and options on the
    /// nominal model of `hcm`; the travel axes take the first slider's gains.
    /// `estimator` is the daemon's (`Config::estimator`); `link_delay` the
    /// link's output delay in periods (`Config::link_output_delay`), what
    /// ABSMC+NDO2's `output_delay_periods = "link"` stands for.
    pub fn new(
        settings: &ControllerSettings,
        hcm: &HcmConfig,
        estimator: EstimatorConfig,
        link_delay: f64,
    ) -> Result<Self, GainError> {
        estimator.validate()?;
        let mut controllers = AxisControllers::from_settings(
            settings,
            HcmDynamics::from_config(hcm),
            [
                TravelAxis::from_config(hcm, 0),
                TravelAxis::from_config(hcm, 1),
            ],
            hcm.drive.voltage_limit,
        )?;
        controllers.set_link_output_delay(link_delay)?;
        Ok(Self {
            controllers,
            estimator: StateEstimator::new(estimator),
            scaling: Scaling::from_config(hcm),
            estimates: settings.kind.has_observer().then(Estimates::default),
        })
    }
}

impl MechanismController {
    /// The controller `config` describes: its `[controller]` on its
    /// mechanism, with its estimator and its link's output delay.
    pub fn configured(config: &Config) -> Result<Self, GainError> {
        Self::new(
            &config.controller,
            config.mechanism(),
            config.estimator(),
            config.link_output_delay(),
        )
    }

    /// [`MechanismController::factory`] for `config`'s mechanism, estimator
    /// and link delay.
    pub fn configured_factory(config: &Config) -> ControllerFactory {
        Self::factory(
            config.mechanism().clone(),
            config.estimator(),
            config.link_output_delay(),
        )
    }

    /// Builds the controller again for `controller.set` / `gains.set`, on
    /// the same mechanism, estimator and link delay.
    pub fn factory(
        hcm: HcmConfig,
        estimator: EstimatorConfig,
        link_delay: f64,
    ) -> ControllerFactory {
        Box::new(move |settings| {
            MechanismController::new(settings, &hcm, estimator, link_delay)
                .map(|c| Box::new(c) as Box<dyn LoopController>)
                .map_err(|e| e.to_string())
        })
    }
}

impl LoopController for MechanismController {
    fn step(&mut self, m: &Measured, r: &Reference, elapsed: f64, period: f64) -> [f64; AXES] {
        let position = Vector::<AXES>::from_column_slice(&m.position);
        let mut current = Vector::<AXES>::zeros();
        for axis in 0..AXES {
            current[axis] = self.scaling.axes[axis].current(m.adc[axis]);
        }
        let measured = self.estimator.update(&position, &current, elapsed);
        let desired = DesiredState {
            q: Vector::<AXES>::from_column_slice(&r.position),
            qd: Vector::<AXES>::from_column_slice(&r.velocity),
            qdd: Vector::<AXES>::from_column_slice(&r.acceleration),
            qddd: Vector::<AXES>::from_column_slice(&r.jerk),
        };
        let (motor_volts, o6, o1) = self
            .controllers
            .step_after(&measured, &desired, elapsed, period);
        if let Some(e) = self.estimates.as_mut() {
            e.d1_hat = gather(&o6, &o1, |d| d.d1_hat, |d| d.d1_hat);
            e.d2_hat = gather(&o6, &o1, |d| d.d2_hat, |d| d.d2_hat);
            e.delta_hat = gather(&o6, &o1, |d| d.delta_hat, |d| d.delta_hat);
        }
        std::array::from_fn(|axis| self.scaling.axes[axis].dac_volts_for(motor_volts[axis]))
    }

    fn applied(&mut self, dac_volts: &[f64; AXES]) {
        let motor: [f64; AXES] =
            std::array::from_fn(|axis| self.scaling.axes[axis].motor_volts(dac_volts[axis]));
        self.controllers.applied(&motor);
    }

    fn estimates(&self) -> Option<Estimates> {
        self.estimates
    }

    fn reset(&mut self) {
        if let Some(e) = self.estimates.as_mut() {
            *e = Estimates::default();
        }
        self.estimator.reset();
        self.controllers.hcm.reset();
        for t in &mut self.controllers.travel {
            t.reset();
        }
    }
}

/// An `hcm-model` trajectory as the cycle's trajectory.
pub struct ModelTrajectory(pub hcm_model::Trajectory);

impl Trajectory for ModelTrajectory {
    fn duration(&self) -> f64 {
        self.0.duration()
    }
    fn sample(&self, t: f64) -> Reference {
        let d = self.0.eval(t);
        let mut r = Reference::default();
        for axis in 0..AXES {
            r.position[axis] = d.q[axis];
            r.velocity[axis] = d.qd[axis];
            r.acceleration[axis] = d.qdd[axis];
            r.jerk[axis] = d.qddd[axis];
        }
        r
    }
}
