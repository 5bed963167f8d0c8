//! Controller selection and the controllers' gains as configured.
//!
//! The defaults are the paper's eqs. 46–48 (six joints: sliders l1..l4, then
//! wheels φ1, φ2). These structs are the configuration's view of the gains;
//! the controllers convert them into their own types.

use serde::{Deserialize, Serialize};

use super::validate::Violations;

/// Number of joints the ABSMC/BC controllers act on (axes 1–6).
pub const JOINTS: usize = 6;

/// A diagonal gain matrix, one entry per joint.
pub type Diag = [f64; JOINTS];

/// Which controller closes the loop on axes 1–6.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum ControllerKind {
    /// Adaptive backstepping sliding-mode control with the disturbance observer.
    #[serde(rename = "absmc-ndo")]
    AbsmcNdo,
    /// Adaptive backstepping sliding-mode control, no observer.
    #[serde(rename = "absmc")]
    Absmc,
    /// Plain backstepping control.
    #[serde(rename = "bc")]
    Bc,
}

impl ControllerKind {
    /// Every controller, in the order they are documented.
    pub const ALL: [ControllerKind; 3] = [Self::AbsmcNdo, Self::Absmc, Self::Bc];

    /// The name used in the configuration and on the operator socket.
    pub fn name(self) -> &'static str {
        match self {
            Self::AbsmcNdo => "absmc-ndo",
            Self::Absmc => "absmc",
            Self::Bc => "bc",
        }
    }

    /// Parses the configuration / operator name.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|k| k.name() == name)
    }

    /// The TOML table holding this controller's gains.
    pub fn table(self) -> &'static str {
        match self {
            Self::AbsmcNdo => "absmc_ndo",
            Self::Absmc => "absmc",
            Self::Bc => "bc",
        }
    }
}

impl std::fmt::Display for ControllerKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Backstepping control gains (eq. 46).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BcGains {
    pub c1: Diag,
    pub c2: Diag,
    pub c3: Diag,
}

impl Default for BcGains {
    fn default() -> Self {
        Self {
            c1: [10.0, 10.0, 10.0, 10.0, 8.0, 8.0],
            c2: [10.0, 10.0, 10.0, 10.0, 8.0, 8.0],
            c3: [15.0, 15.0, 15.0, 15.0, 10.0, 10.0],
        }
    }
}

/// Adaptive backstepping sliding-mode gains (eq. 47).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AbsmcGains {
    /// Adaptation rate of the switching gain δ̂.
    pub lambda: f64,
    pub c1: Diag,
    pub c2: Diag,
    pub k: Diag,
    pub h: Diag,
}

impl Default for AbsmcGains {
    fn default() -> Self {
        Self {
            lambda: 5.0,
            c1: [7.0, 7.0, 7.0, 7.0, 4.0, 4.0],
            c2: [7.0, 7.0, 7.0, 7.0, 4.0, 4.0],
            k: [6.0, 6.0, 6.0, 6.0, 4.0, 4.0],
            h: [5.0, 5.0, 5.0, 5.0, 3.0, 3.0],
        }
    }
}

/// ABSMC with the nonlinear disturbance observer (eq. 48).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AbsmcNdoGains {
    pub lambda: f64,
    pub c1: Diag,
    pub c2: Diag,
    pub k: Diag,
    pub h: Diag,
    /// Observer gain of the mechanical (mismatched) disturbance.
    pub p2: Diag,
    /// Observer gain of the electrical (matched) disturbance.
    pub p3: Diag,
}

impl Default for AbsmcNdoGains {
    fn default() -> Self {
        Self {
            lambda: 5.0,
            c1: [4.8, 4.8, 4.8, 4.8, 3.0, 3.0],
            c2: [4.8, 4.8, 4.8, 4.8, 3.0, 3.0],
            k: [4.0, 4.0, 4.0, 4.0, 3.0, 3.0],
            h: [3.0, 3.0, 3.0, 3.0, 2.0, 2.0],
            p2: [600.0, 600.0, 600.0, 600.0, 400.0, 400.0],
            p3: [150.0, 150.0, 150.0, 150.0, 120.0, 120.0],
        }
    }
}

/// The gains of one controller, tagged by which.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Gains {
    AbsmcNdo(AbsmcNdoGains),
    Absmc(AbsmcGains),
    Bc(BcGains),
}

impl Gains {
    /// Which controller these gains are for.
    pub fn kind(&self) -> ControllerKind {
        match self {
            Self::AbsmcNdo(_) => ControllerKind::AbsmcNdo,
            Self::Absmc(_) => ControllerKind::Absmc,
            Self::Bc(_) => ControllerKind::Bc,
        }
    }

    /// Parses a controller's gains from JSON (the operator socket's form),
    /// rejecting unknown keys, then validates them.
    pub fn from_json(kind: ControllerKind, value: serde_json::Value) -> Result<Self, String> {
        fn parse<T: serde::de::DeserializeOwned>(v: serde_json::Value) -> Result<T, String> {
            serde_path_to_error::deserialize(v).map_err(|e| {
                let path = e.path().to_string();
                if path == "." {
                    e.inner().to_string()
                } else {
                    format!("key `{path}`: {}", e.inner())
                }
            })
        }
        let gains = match kind {
            ControllerKind::AbsmcNdo => Self::AbsmcNdo(parse(value)?),
            ControllerKind::Absmc => Self::Absmc(parse(value)?),
            ControllerKind::Bc => Self::Bc(parse(value)?),
        };
        let mut violations = Violations::default();
        gains.validate("", &mut violations);
        match violations.into_vec().first() {
            None => Ok(gains),
            Some(v) => Err(format!("key `{}`: {}", v.key, v.rule)),
        }
    }

    /// These gains as JSON, the same shape `from_json` accepts.
    pub fn to_json(&self) -> serde_json::Value {
        let value = match self {
            Self::AbsmcNdo(g) => serde_json::to_value(g),
            Self::Absmc(g) => serde_json::to_value(g),
            Self::Bc(g) => serde_json::to_value(g),
        };
        // Serialising plain structs of floats cannot fail; a non-finite float
        // (refused by validation) would serialise as null.
        value.unwrap_or(serde_json::Value::Null)
    }

    /// Adds a violation for every gain that is not finite and positive.
    /// `prefix` is the key path of the table (empty on the socket).
    pub(crate) fn validate(&self, prefix: &str, out: &mut Violations) {
        let key = |name: &str| {
            if prefix.is_empty() {
                name.to_string()
            } else {
                format!("{prefix}.{name}")
            }
        };
        let mut diag = |name: &str, d: &Diag| {
            for (i, g) in d.iter().enumerate() {
                if !(g.is_finite() && *g > 0.0) {
                    out.push(
                        format!("{}[{i}]", key(name)),
                        format!("gain must be a finite number > 0, got {g}"),
                    );
                }
            }
        };
        let mut lambda_ok = None;
        match self {
            Self::Bc(g) => {
                diag("c1", &g.c1);
                diag("c2", &g.c2);
                diag("c3", &g.c3);
            }
            Self::Absmc(g) => {
                diag("c1", &g.c1);
                diag("c2", &g.c2);
                diag("k", &g.k);
                diag("h", &g.h);
                lambda_ok = Some(g.lambda);
            }
            Self::AbsmcNdo(g) => {
                diag("c1", &g.c1);
                diag("c2", &g.c2);
                diag("k", &g.k);
                diag("h", &g.h);
                diag("p2", &g.p2);
                diag("p3", &g.p3);
                lambda_ok = Some(g.lambda);
            }
        }
        if let Some(l) = lambda_ok {
            if !(l.is_finite() && l > 0.0) {
                out.push(
                    key("lambda"),
                    format!("adaptation rate must be a finite number > 0, got {l}"),
                );
            }
        }
    }
}

/// The `[controller]` section: which controller runs, and every controller's
/// gains (so the operator can switch while idle).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControllerConfig {
    #[serde(default = "default_kind")]
    pub kind: ControllerKind,
    #[serde(default)]
    pub absmc_ndo: AbsmcNdoGains,
    #[serde(default)]
    pub absmc: AbsmcGains,
    #[serde(default)]
    pub bc: BcGains,
}

fn default_kind() -> ControllerKind {
    ControllerKind::AbsmcNdo
}

impl Default for ControllerConfig {
    fn default() -> Self {
        Self {
            kind: default_kind(),
            absmc_ndo: AbsmcNdoGains::default(),
            absmc: AbsmcGains::default(),
            bc: BcGains::default(),
        }
    }
}

impl ControllerConfig {
    /// The configured gains of one controller.
    pub fn gains(&self, kind: ControllerKind) -> Gains {
        match kind {
            ControllerKind::AbsmcNdo => Gains::AbsmcNdo(self.absmc_ndo),
            ControllerKind::Absmc => Gains::Absmc(self.absmc),
            ControllerKind::Bc => Gains::Bc(self.bc),
        }
    }

    /// Replaces one controller's gains.
    pub fn set_gains(&mut self, gains: Gains) {
        match gains {
            Gains::AbsmcNdo(g) => self.absmc_ndo = g,
            Gains::Absmc(g) => self.absmc = g,
            Gains::Bc(g) => self.bc = g,
        }
    }

    pub(crate) fn validate(&self, out: &mut Violations) {
        for kind in ControllerKind::ALL {
            self.gains(kind)
                .validate(&format!("controller.{}", kind.table()), out);
        }
    }
}
