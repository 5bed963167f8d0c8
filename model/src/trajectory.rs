//! The desired trajectory as data (`config/trajectory-dip.toml`): task-space
//! moves built from septic (C³) blends, mapped to the eight joints with
//! their velocity, acceleration and jerk by the inverse kinematics.

use std::path::Path;

use serde::Deserialize;

use crate::config::{read_file, ConfigError, HcmConfig, AXES};
use crate::dynamics::Vector;
use crate::kinematics::{Jet, LiftGeometry, SIDE_JOINTS};
use crate::located::{self, KeyError};

/// The shipped trajectory, embedded so tests and the demo need no files.
pub const SHIPPED_TRAJECTORY_TOML: &str = include_str!("../../config/trajectory-dip.toml");
/// The name reported in errors about the embedded trajectory.
pub const SHIPPED_TRAJECTORY_ORIGIN: &str = "config/trajectory-dip.toml (embedded)";

/// A task-space coordinate shared by both sides.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Coordinate {
    /// Apex position along the slider rail (m).
    Centre,
    /// Apex depth below the slider rail (m, positive down).
    Depth,
    /// Turnover angle (rad).
    Turnover,
    /// Travel position along the line (m).
    Travel,
}

impl Coordinate {
    const ALL: [Coordinate; 4] = [
        Coordinate::Centre,
        Coordinate::Depth,
        Coordinate::Turnover,
        Coordinate::Travel,
    ];

    fn index(self) -> usize {
        self as usize
    }
}

impl Coordinate {
    /// The key of this coordinate's start value.
    fn start_key(self) -> &'static str {
        match self {
            Coordinate::Centre => "start.centre",
            Coordinate::Depth => "start.depth",
            Coordinate::Turnover => "start.turnover",
            Coordinate::Travel => "start.travel",
        }
    }
}

/// The task coordinates joint `axis` follows: the sliders the apex (centre
/// and depth), the wheels the turnover, the travel axes the travel.
fn joint_coordinates(axis: usize) -> &'static [Coordinate] {
    match axis {
        0..=3 => &[Coordinate::Depth, Coordinate::Centre],
        4 | 5 => &[Coordinate::Turnover],
        _ => &[Coordinate::Travel],
    }
}

/// The key to blame for where `coordinates` are at `t`: the move of one of
/// them under way then, or else the last one to end before `t` (its `to`),
/// or else the first coordinate's start value.
fn responsible_key(config: &TrajectoryConfig, coordinates: &[Coordinate], t: f64) -> String {
    let ours = || {
        config
            .moves
            .iter()
            .enumerate()
            .filter(|(_, m)| coordinates.contains(&m.coordinate))
    };
    if let Some((k, _)) = ours().find(|(_, m)| m.start < t && t <= m.end) {
        return format!("move[{k}]");
    }
    ours()
        .filter(|(_, m)| m.end <= t)
        .max_by(|(_, a), (_, b)| a.end.total_cmp(&b.end))
        .map(|(k, _)| format!("move[{k}].to"))
        .unwrap_or_else(|| coordinates[0].start_key().to_string())
}

/// The task values at t = 0.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StartConfig {
    /// Apex position along the rail (m).
    pub centre: f64,
    /// Apex depth (m).
    pub depth: f64,
    /// Turnover angle (rad).
    pub turnover: f64,
    /// Travel position (m).
    pub travel: f64,
}

/// One septic move of one coordinate.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MoveConfig {
    /// Which coordinate moves.
    pub coordinate: Coordinate,
    /// Start time (s).
    pub start: f64,
    /// End time (s).
    pub end: f64,
    /// Value reached at `end`.
    pub to: f64,
}

/// The trajectory file.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrajectoryConfig {
    /// A name for logs and plots.
    pub name: String,
    /// Total length (s).
    pub duration: f64,
    /// Values at t = 0.
    pub start: StartConfig,
    /// The moves.
    #[serde(rename = "move", default)]
    pub moves: Vec<MoveConfig>,
}

/// The top-level keys of a trajectory file, and those it must have.
const TRAJECTORY_KEYS: [&str; 4] = ["name", "duration", "start", "move"];
const TRAJECTORY_REQUIRED: [&str; 3] = ["name", "duration", "start"];

/// Reads one top-level key of a trajectory file for
/// [`located::every_error`]; each `[[move]]` on its own.
fn read_trajectory_key(
    reader: &mut located::Reader<'_>,
    name: &str,
    value: &located::SectionValue<'_>,
) {
    match name {
        "name" => reader.section::<String>(name, value),
        "duration" => reader.section::<f64>(name, value),
        "start" => reader.section::<StartConfig>(name, value),
        "move" => match value.get_ref() {
            toml::de::DeValue::Array(moves) => {
                for (i, m) in moves.iter().enumerate() {
                    reader.section::<MoveConfig>(&format!("move[{i}]"), m);
                }
            }
            _ => reader.section::<Vec<MoveConfig>>(name, value),
        },
        _ => {}
    }
}

/// The largest `dσ/dτ` of [`septic`] (at τ = ½): 35/16.
pub const SEPTIC_PEAK_RATE: f64 = 35.0 / 16.0;
/// The largest `|d²σ/dτ²|` of [`septic`] (at τ = (5 ∓ √5)/10): 84/(5√5).
pub const SEPTIC_PEAK_ACCELERATION: f64 = 7.513_188_404_399_293;

/// A move resolved to its start value.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Blend {
    coordinate: Coordinate,
    start: f64,
    end: f64,
    change: f64,
}

/// The septic blend `σ(τ) = 35τ⁴ − 84τ⁵ + 70τ⁶ − 20τ⁷` and its first three
/// derivatives with respect to τ ∈ [0, 1] (0 before, 1 after). Its peak
/// rate is [`SEPTIC_PEAK_RATE`], its peak acceleration
/// [`SEPTIC_PEAK_ACCELERATION`].
pub fn septic(tau: f64) -> Jet {
    if tau <= 0.0 {
        return [0.0; 4];
    }
    if tau >= 1.0 {
        return [1.0, 0.0, 0.0, 0.0];
    }
    let t = tau;
    let t2 = t * t;
    let t3 = t2 * t;
    let t4 = t3 * t;
    [
        t4 * (35.0 + t * (-84.0 + t * (70.0 - 20.0 * t))),
        140.0 * t3 * (1.0 - t).powi(3),
        t2 * (420.0 + t * (-1680.0 + t * (2100.0 - 840.0 * t))),
        t * (840.0 + t * (-5040.0 + t * (8400.0 - 4200.0 * t))),
    ]
}

/// The desired joint state at one instant (all eight axes).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct DesiredState {
    /// Positions (m or rad).
    pub q: Vector<AXES>,
    /// Velocities.
    pub qd: Vector<AXES>,
    /// Accelerations.
    pub qdd: Vector<AXES>,
    /// Jerks.
    pub qddd: Vector<AXES>,
}

/// The desired task-space values at one instant, each with three derivatives.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TaskState {
    /// Apex position along the rail.
    pub centre: Jet,
    /// Apex depth.
    pub depth: Jet,
    /// Turnover angle.
    pub turnover: Jet,
    /// Travel position.
    pub travel: Jet,
}

/// A loaded, validated trajectory.
#[derive(Debug, Clone, PartialEq)]
pub struct Trajectory {
    name: String,
    duration: f64,
    start: [f64; 4],
    blends: Vec<Blend>,
    geometry: LiftGeometry,
}

impl Trajectory {
    /// Reads a trajectory file for the machine `hcm`.
    pub fn from_file(path: impl AsRef<Path>, hcm: &HcmConfig) -> Result<Self, ConfigError> {
        let path = path.as_ref();
        let text = read_file(path)?;
        Self::from_toml_str(&text, &path.display().to_string(), hcm)
    }

    /// Parses trajectory text for the machine `hcm`; `origin` names it in
    /// errors. Every error is reported at once, each with its line and
    /// column ([`ConfigError::Located`]): every schema error (every key,
    /// every `[[move]]`), or else every broken rule.
    pub fn from_toml_str(text: &str, origin: &str, hcm: &HcmConfig) -> Result<Self, ConfigError> {
        let located = |errors| ConfigError::Located {
            file: origin.to_string(),
            errors,
        };
        let config: TrajectoryConfig = located::deserialize(
            text,
            &TRAJECTORY_KEYS,
            &TRAJECTORY_REQUIRED,
            read_trajectory_key,
        )
        .map_err(located)?;
        Self::checked(&config, hcm).map_err(|mut errors| {
            located::locate(text, &mut errors);
            located(errors)
        })
    }

    /// The shipped dip for the shipped machine.
    pub fn shipped() -> Self {
        Self::shipped_for(&HcmConfig::shipped())
    }

    /// The shipped dip for the machine `hcm`. Panics only if the embedded file
    /// does not suit `hcm` (its depth or joint limits), which is a defect.
    pub fn shipped_for(hcm: &HcmConfig) -> Self {
        match Self::from_toml_str(SHIPPED_TRAJECTORY_TOML, SHIPPED_TRAJECTORY_ORIGIN, hcm) {
            Ok(t) => t,
            Err(e) => panic!("the embedded trajectory does not suit this machine: {e}"),
        }
    }

    /// Validates a parsed trajectory against the machine: every broken rule
    /// at once ([`ConfigError::Located`], without positions: the text is not
    /// known here).
    pub fn from_config(
        config: &TrajectoryConfig,
        origin: &str,
        hcm: &HcmConfig,
    ) -> Result<Self, ConfigError> {
        Self::checked(config, hcm).map_err(|errors| ConfigError::Located {
            file: origin.to_string(),
            errors,
        })
    }

    /// The trajectory, or every rule it breaks, each naming its key: the
    /// numbers and the moves' order first; when those hold, where the path
    /// leaves the reachable depths or a joint's limit switches (the first
    /// time for each, naming the move that takes it there).
    fn checked(config: &TrajectoryConfig, hcm: &HcmConfig) -> Result<Self, Vec<KeyError>> {
        let mut errors = Vec::new();
        if !(config.duration.is_finite() && config.duration > 0.0) {
            errors.push(KeyError::new(
                "duration",
                format!(
                    "must be a positive number of seconds, got {}",
                    config.duration
                ),
            ));
        }
        let s = &config.start;
        for (key, v) in [
            ("start.centre", s.centre),
            ("start.depth", s.depth),
            ("start.turnover", s.turnover),
            ("start.travel", s.travel),
        ] {
            if !v.is_finite() {
                errors.push(KeyError::new(
                    key,
                    format!("must be a finite number, got {v}"),
                ));
            }
        }
        let mut value = [s.centre, s.depth, s.turnover, s.travel];
        let mut busy_until = [0.0_f64; 4];
        let mut blends = Vec::with_capacity(config.moves.len());
        let mut order: Vec<usize> = (0..config.moves.len()).collect();
        order.sort_by(|&a, &b| config.moves[a].start.total_cmp(&config.moves[b].start));
        for k in order {
            let m = &config.moves[k];
            let c = m.coordinate.index();
            if !(m.start.is_finite() && m.end.is_finite() && m.to.is_finite()) {
                errors.push(KeyError::new(
                    format!("move[{k}]"),
                    "start, end and to must be finite",
                ));
                continue;
            }
            if !(m.start >= 0.0 && m.end > m.start && m.end <= config.duration) {
                errors.push(KeyError::new(
                    format!("move[{k}].end"),
                    format!(
                        "a move needs 0 <= start < end <= duration ({}), got start {} end {}",
                        config.duration, m.start, m.end
                    ),
                ));
            }
            if m.start < busy_until[c] {
                errors.push(KeyError::new(
                    format!("move[{k}].start"),
                    format!(
                        "{:?} is still moving until {} s; moves of one coordinate must not overlap",
                        m.coordinate, busy_until[c]
                    ),
                ));
            }
            busy_until[c] = busy_until[c].max(m.end);
            blends.push(Blend {
                coordinate: m.coordinate,
                start: m.start,
                end: m.end,
                change: m.to - value[c],
            });
            value[c] = m.to;
        }
        if !errors.is_empty() {
            return Err(errors);
        }
        let trajectory = Self {
            name: config.name.clone(),
            duration: config.duration,
            start: [s.centre, s.depth, s.turnover, s.travel],
            blends,
            geometry: LiftGeometry::from_config(hcm),
        };
        let errors = trajectory.unreachable(config, hcm);
        if errors.is_empty() {
            Ok(trajectory)
        } else {
            Err(errors)
        }
    }

    /// Samples the trajectory: the first time each joint leaves its limit
    /// switches, up to the first time the depth leaves the reachable range
    /// (which ends the check), each keyed by the move of its coordinates
    /// under way then (or the last one before it), else by the start value.
    fn unreachable(&self, config: &TrajectoryConfig, hcm: &HcmConfig) -> Vec<KeyError> {
        const SAMPLES: usize = 4000;
        let names = crate::AXIS_NAMES;
        let mut errors = Vec::new();
        let mut joint_reported = [false; AXES];
        for n in 0..=SAMPLES {
            let t = self.duration * n as f64 / SAMPLES as f64;
            let task = self.task(t);
            if !(task.depth[0] > 0.0 && task.depth[0] < hcm.mechanism.L1) {
                errors.push(KeyError::new(
                    responsible_key(config, &[Coordinate::Depth], t),
                    format!(
                        "depth {:.4} m at t = {t:.3} s is outside the reachable range (0, L1 = {} m)",
                        task.depth[0], hcm.mechanism.L1
                    ),
                ));
                // Joint positions are meaningless past an unreachable depth.
                break;
            }
            let q = self.eval(t).q;
            for k in 0..AXES {
                if !joint_reported[k] && (q[k] < hcm.limits.lower[k] || q[k] > hcm.limits.upper[k])
                {
                    joint_reported[k] = true;
                    errors.push(KeyError::new(
                        responsible_key(config, joint_coordinates(k), t),
                        format!(
                            "joint {} reaches {:.4} at t = {t:.3} s, outside its limit switches [{}, {}] (hcm limits.lower/upper)",
                            names[k], q[k], hcm.limits.lower[k], hcm.limits.upper[k]
                        ),
                    ));
                }
            }
        }
        errors
    }

    /// The trajectory's name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Total length (s).
    pub fn duration(&self) -> f64 {
        self.duration
    }

    /// The task-space values at `t` (held before 0 and after the end).
    pub fn task(&self, t: f64) -> TaskState {
        let mut jets = Coordinate::ALL.map(|c| [self.start[c.index()], 0.0, 0.0, 0.0]);
        for blend in &self.blends {
            if t <= blend.start {
                continue;
            }
            let span = blend.end - blend.start;
            let sigma = septic((t - blend.start) / span);
            let jet = &mut jets[blend.coordinate.index()];
            let mut scale = blend.change;
            for (k, s) in sigma.iter().enumerate() {
                jet[k] += scale * s;
                scale /= span;
            }
        }
        TaskState {
            centre: jets[0],
            depth: jets[1],
            turnover: jets[2],
            travel: jets[3],
        }
    }

    /// The desired joint state of all eight axes at `t`.
    pub fn eval(&self, t: f64) -> DesiredState {
        let task = self.task(t);
        let mut out = DesiredState::default();
        let mut put = |axis: usize, jet: &Jet| {
            out.q[axis] = jet[0];
            out.qd[axis] = jet[1];
            out.qdd[axis] = jet[2];
            out.qddd[axis] = jet[3];
        };
        // Reachability was checked at load; the fallback holds the home pose.
        let (la, lb) = self
            .geometry
            .sliders_of_jet(&task.centre, &task.depth)
            .unwrap_or(([0.0; 4], [0.0; 4]));
        for (ia, ib, iw) in SIDE_JOINTS {
            put(ia, &la);
            put(ib, &lb);
            put(iw, &task.turnover);
        }
        put(6, &task.travel);
        put(7, &task.travel);
        out
    }
}
