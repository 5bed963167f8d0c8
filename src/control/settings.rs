//! The controller settings of the eight-axis HCM: which law runs, every law's
//! gains (the paper's eqs. 46–48 by default) and the options shared by the
//! laws. This one type is the daemon's `[controller]` section, what
//! `gains.get` / `gains.set` read and replace, and what `simulate` builds its
//! controllers from (`AxisControllers::from_settings`).

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use super::gains::{
    absmc_ndo2_default, absmc_ndo_paper, absmc_paper, bc_paper, ndo_paper, single_joint,
    AbsmcNdo2Gains, AbsmcNdoGains, AlphaDot, BcGains, ControllerConfig, ControllerGains, GainError,
    Law, NdoGains, PerJoint, ResistiveTerm, SlidingGains,
};

/// Joints of the 6-DOF law (axes 1–6: sliders l1..l4, wheels φ1, φ2).
pub const JOINTS: usize = 6;

/// The `[controller]` section. Unknown keys are rejected; every key has the
/// default of today's (the paper's) behaviour.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControllerSettings {
    /// The law on axes 1–6 (the travel axes 7, 8 run the same law).
    #[serde(default = "default_kind")]
    pub kind: Law,
    /// The voltage law's resistive feed-forward (`damped` or `paper`).
    #[serde(default)]
    pub resistive_term: ResistiveTerm,
    /// How `α̇2` is obtained (`model` or `command-filter`).
    #[serde(default)]
    pub alpha_dot: AlphaDot,
    /// Freeze `δ̂` on a joint whose voltage is clamped.
    #[serde(default = "default_true")]
    pub anti_windup: bool,
    /// Add the zero-order hold's half-period rise to the held voltage.
    #[serde(default = "default_true")]
    pub hold_compensation: bool,
    /// ABSMC+NDO, eq. (48).
    #[serde(default = "default_absmc_ndo")]
    pub absmc_ndo: AbsmcNdoGains<JOINTS>,
    /// ABSMC+NDO2: eq. (48)'s gains, the second-order observer.
    #[serde(default = "absmc_ndo2_default")]
    pub absmc_ndo2: AbsmcNdo2Gains<JOINTS>,
    /// ABSMC, eq. (47).
    #[serde(default = "absmc_paper")]
    pub absmc: SlidingGains<JOINTS>,
    /// BC, eq. (46).
    #[serde(default = "bc_paper")]
    pub bc: BcGains<JOINTS>,
}

fn default_kind() -> Law {
    Law::AbsmcNdo2
}

fn default_true() -> bool {
    true
}

fn default_absmc_ndo() -> AbsmcNdoGains<JOINTS> {
    AbsmcNdoGains {
        sliding: absmc_ndo_paper(),
        observer: ndo_paper(),
    }
}

impl Default for ControllerSettings {
    /// ABSMC+NDO with the paper's gains for every law and the default options.
    fn default() -> Self {
        let base = ControllerConfig::new(ControllerGains::Bc(bc_paper()), PerJoint::splat(1.0));
        Self {
            kind: default_kind(),
            resistive_term: base.resistive_term,
            alpha_dot: base.alpha_dot,
            anti_windup: base.anti_windup,
            hold_compensation: base.hold_compensation,
            absmc_ndo: default_absmc_ndo(),
            absmc_ndo2: absmc_ndo2_default(),
            absmc: absmc_paper(),
            bc: bc_paper(),
        }
    }
}

/// A broken rule in the settings: the key relative to the section (e.g.
/// `absmc_ndo.sliding.c1[3]`) and the rule with the value.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SettingError {
    pub key: String,
    pub rule: String,
}

impl SettingError {
    fn at(prefix: &str, e: &GainError) -> Self {
        let key = e.key();
        Self {
            key: if prefix.is_empty() {
                key
            } else {
                format!("{prefix}.{key}")
            },
            rule: e.rule(),
        }
    }
}

impl std::fmt::Display for SettingError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "key `{}`: {}", self.key, self.rule)
    }
}

/// The first broken gain of `gains`, keyed as in its JSON / TOML form.
fn gains_error(gains: &ControllerGains<JOINTS>, prefix: &str) -> Option<SettingError> {
    let within = |part: &str| {
        if prefix.is_empty() {
            part.to_string()
        } else {
            format!("{prefix}.{part}")
        }
    };
    // The observer laws' two parts, each error under its own key.
    let sliding_and_observer = |sliding: &SlidingGains<JOINTS>, observer: &NdoGains<JOINTS>| {
        sliding
            .validate()
            .map_err(|e| SettingError::at(&within("sliding"), &e))
            .and_then(|()| {
                observer
                    .validate()
                    .map_err(|e| SettingError::at(&within("observer"), &e))
            })
    };
    let result = match gains {
        ControllerGains::Bc(g) => g.validate().map_err(|e| SettingError::at(prefix, &e)),
        ControllerGains::Absmc(g) => g.validate().map_err(|e| SettingError::at(prefix, &e)),
        ControllerGains::AbsmcNdo(g) => sliding_and_observer(&g.sliding, &g.observer),
        ControllerGains::AbsmcNdo2(g) => sliding_and_observer(&g.sliding, &g.observer)
            .and_then(|()| g.validate().map_err(|e| SettingError::at(prefix, &e))),
    };
    result.err()
}

impl ControllerSettings {
    /// The gains of `law`.
    pub fn gains(&self, law: Law) -> ControllerGains<JOINTS> {
        match law {
            Law::AbsmcNdo => ControllerGains::AbsmcNdo(self.absmc_ndo),
            Law::AbsmcNdo2 => ControllerGains::AbsmcNdo2(self.absmc_ndo2),
            Law::Absmc => ControllerGains::Absmc(self.absmc),
            Law::Bc => ControllerGains::Bc(self.bc),
        }
    }

    /// Replaces the gains of the law they are for.
    pub fn set_gains(&mut self, gains: ControllerGains<JOINTS>) {
        match gains {
            ControllerGains::AbsmcNdo(g) => self.absmc_ndo = g,
            ControllerGains::AbsmcNdo2(g) => self.absmc_ndo2 = g,
            ControllerGains::Absmc(g) => self.absmc = g,
            ControllerGains::Bc(g) => self.bc = g,
        }
    }

    /// The sliding-mode gains of `law` (`None` for BC), for the options
    /// they carry: switching function, adaptive law, `δ̂(0)`.
    pub fn sliding_mut(&mut self, law: Law) -> Option<&mut SlidingGains<JOINTS>> {
        match law {
            Law::AbsmcNdo => Some(&mut self.absmc_ndo.sliding),
            Law::AbsmcNdo2 => Some(&mut self.absmc_ndo2.sliding),
            Law::Absmc => Some(&mut self.absmc),
            Law::Bc => None,
        }
    }

    /// The controller configurations of the selected law: axes 1–6, and the
    /// travel axes (the first slider's gains: the paper gives none).
    pub fn configs(&self, voltage_limit: f64) -> (ControllerConfig<JOINTS>, ControllerConfig<1>) {
        let gains = self.gains(self.kind);
        (
            self.config(gains, voltage_limit),
            self.config(single_joint(&gains, 0), voltage_limit),
        )
    }

    fn config<const N: usize>(
        &self,
        gains: ControllerGains<N>,
        voltage_limit: f64,
    ) -> ControllerConfig<N> {
        ControllerConfig {
            gains,
            voltage_limit: PerJoint::splat(voltage_limit),
            alpha_dot: self.alpha_dot,
            anti_windup: self.anti_windup,
            resistive_term: self.resistive_term,
            hold_compensation: self.hold_compensation,
        }
    }

    /// Every broken rule (at most one per law's gains), keyed relative to
    /// the section.
    pub fn errors(&self) -> Vec<SettingError> {
        let mut out: Vec<SettingError> = Law::ALL
            .into_iter()
            .filter_map(|law| gains_error(&self.gains(law), law.table()))
            .collect();
        if let Err(e) = self.alpha_dot.validate() {
            out.push(SettingError::at("", &e));
        }
        out
    }
}

/// Parses one law's gains from JSON (the operator socket's form: the law's
/// table, as `gains_to_json` writes it), unknown keys rejected, then
/// validated. Errors name the key, e.g. ``key `sliding.c1[3]`: …``.
pub fn gains_from_json(
    law: Law,
    value: serde_json::Value,
) -> Result<ControllerGains<JOINTS>, String> {
    fn parse<T: DeserializeOwned>(v: serde_json::Value) -> Result<T, String> {
        serde_path_to_error::deserialize(v).map_err(|e| {
            let path = e.path().to_string();
            if path == "." {
                e.inner().to_string()
            } else {
                format!("key `{path}`: {}", e.inner())
            }
        })
    }
    let gains = match law {
        Law::AbsmcNdo => ControllerGains::AbsmcNdo(parse(value)?),
        Law::AbsmcNdo2 => ControllerGains::AbsmcNdo2(parse(value)?),
        Law::Absmc => ControllerGains::Absmc(parse(value)?),
        Law::Bc => ControllerGains::Bc(parse(value)?),
    };
    match gains_error(&gains, "") {
        None => Ok(gains),
        Some(e) => Err(e.to_string()),
    }
}

/// One law's gains as JSON, without the law's tag: the shape
/// `gains_from_json` accepts and `[controller.<law>]` holds.
pub fn gains_to_json(gains: &ControllerGains<JOINTS>) -> serde_json::Value {
    let value = match gains {
        ControllerGains::AbsmcNdo(g) => serde_json::to_value(g),
        ControllerGains::AbsmcNdo2(g) => serde_json::to_value(g),
        ControllerGains::Absmc(g) => serde_json::to_value(g),
        ControllerGains::Bc(g) => serde_json::to_value(g),
    };
    // Plain structs of floats and tags serialise; a non-finite float
    // (refused by validation) would serialise as null.
    value.unwrap_or(serde_json::Value::Null)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::gains::paper_hcm;

    #[test]
    fn defaults_are_the_papers_gains_and_todays_options() {
        let s = ControllerSettings::default();
        for law in Law::ALL {
            assert_eq!(s.gains(law), paper_hcm(law));
        }
        let (six, travel) = s.configs(48.0);
        // The default law is ABSMC+NDO2 (since 2026-12-25).
        assert_eq!(s.kind, Law::AbsmcNdo2);
        let reference = ControllerConfig::new(paper_hcm(Law::AbsmcNdo2), PerJoint::splat(48.0));
        assert_eq!(six, reference);
        assert_eq!(travel.gains, single_joint(&paper_hcm(Law::AbsmcNdo2), 0));
        assert!(s.errors().is_empty());
    }

    #[test]
    fn json_round_trips_and_errors_name_the_key() {
        let s = ControllerSettings::default();
        for law in Law::ALL {
            let g = s.gains(law);
            assert_eq!(gains_from_json(law, gains_to_json(&g)), Ok(g));
        }
        let mut bad = gains_to_json(&s.gains(Law::AbsmcNdo));
        bad["observer"]["p3"][1] = serde_json::json!(-1.0);
        let e = gains_from_json(Law::AbsmcNdo, bad).unwrap_err();
        assert!(e.starts_with("key `observer.p3[1]`"), "{e}");
        let mut bad = gains_to_json(&s.gains(Law::AbsmcNdo2));
        bad["observer"]["p2"][4] = serde_json::json!(0.0);
        let e = gains_from_json(Law::AbsmcNdo2, bad).unwrap_err();
        assert!(e.starts_with("key `observer.p2[4]`"), "{e}");
        let mut bad = gains_to_json(&s.gains(Law::AbsmcNdo2));
        bad["output_delay_periods"] = serde_json::json!(-1.0);
        let e = gains_from_json(Law::AbsmcNdo2, bad).unwrap_err();
        assert!(e.starts_with("key `output_delay_periods`"), "{e}");
        let mut unknown = gains_to_json(&s.gains(Law::Bc));
        unknown["c4"] = serde_json::json!([1.0, 1.0, 1.0, 1.0, 1.0, 1.0]);
        let e = gains_from_json(Law::Bc, unknown).unwrap_err();
        assert!(e.contains("unknown field `c4`"), "{e}");
    }
}
