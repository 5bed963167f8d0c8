//! The daemon's configuration: TOML read with serde (unknown keys rejected),
//! then validated as a whole. Every error names the file, the key path and the
//! rule broken.

mod dpram;
mod opcua;
mod schema;
mod slots;
mod validate;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;
use std::time::Duration;

use hcm_model::located;
use hcm_model::{HcmConfig, Scaling};
use serde::{Deserialize, Serialize};

/// The `[controller]` section: the law, every law's gains and the options
/// (one definition, shared with the controllers and `simulate`).
pub use crate::control::settings::{ControllerSettings, JOINTS};
/// The estimator options the `[estimator]` section resolves to.
pub use crate::control::EstimatorConfig;
/// The `[safety.gain_limits]` section.
pub use crate::control::GainLimits;
/// The laws by the name the configuration and the operator socket use.
pub use crate::control::Law as ControllerKind;
pub use dpram::DpramConfig;
pub use opcua::{OpcuaConfig, OpcuaSecurityMode, OpcuaSecurityPolicy};
pub use schema::{Location, SchemaError};
pub use slots::SlotsConfig;
pub use validate::{Violation, MAX_RATE_HZ, MIN_RATE_HZ};

/// Number of servo axes the gateway drives.
pub const AXES: usize = 8;

/// Why a configuration could not be used.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("{file}: cannot read the configuration: {source}")]
    Read {
        file: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{file}:{line}:{column}: TOML syntax error: {message}")]
    Syntax {
        file: PathBuf,
        line: usize,
        column: usize,
        message: String,
    },
    /// Keys the schema refuses (unknown, wrong type, missing), every one
    /// found, each with its line and column.
    #[error("{}", validate::list_schema(file, .errors))]
    Schema {
        file: PathBuf,
        errors: Vec<SchemaError>,
    },
    #[error("{}", validate::list(file, .violations))]
    Invalid {
        file: PathBuf,
        violations: Vec<Violation>,
    },
}

/// The whole configuration file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    #[serde(default)]
    pub umac: UmacConfig,
    #[serde(default)]
    pub rt: RtConfig,
    /// Exactly eight: axes 1–4 sliders l1..l4, 5–6 wheels φ1, φ2, 7–8 travel.
    pub axes: Vec<AxisConfig>,
    #[serde(default)]
    pub safety: SafetyConfig,
    #[serde(default)]
    pub operator: OperatorConfig,
    /// Trajectory name → file (relative paths are relative to the
    /// configuration file's directory).
    #[serde(default)]
    pub trajectories: BTreeMap<String, PathBuf>,
    #[serde(default)]
    pub controller: ControllerSettings,
    #[serde(default)]
    pub estimator: EstimatorSection,
    #[serde(default)]
    pub model: ModelConfig,
    /// The OPC UA server (off by default).
    #[serde(default)]
    pub opcua: OpcuaConfig,
    /// The mechanism read from `model.mechanism` by [`Config::load`].
    #[serde(skip)]
    loaded_mechanism: Option<HcmConfig>,
}

/// The `[estimator]` section: the velocity estimator between the encoders
/// and the controller (`control::StateEstimator`, one bandwidth for every
/// axis).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EstimatorSection {
    /// Tracking-filter bandwidth ω (rad/s), below π·`rt.rate_hz`; absent:
    /// [`EstimatorConfig::DEFAULT_BANDWIDTH`] (400 rad/s).
    pub bandwidth: Option<f64>,
}

/// The `[model]` section: the mechanism the controllers, the trajectories
/// and the encoder scaling are computed from.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelConfig {
    /// The mechanism parameter file (`hcm-model` format, like
    /// `config/hcm.toml`), relative to the configuration's directory;
    /// absent: the shipped `config/hcm.toml` (embedded at build time).
    #[serde(default)]
    pub mechanism: Option<PathBuf>,
}

/// The shipped mechanism, parsed once.
fn shipped_mechanism() -> &'static HcmConfig {
    static SHIPPED: OnceLock<HcmConfig> = OnceLock::new();
    SHIPPED.get_or_init(HcmConfig::shipped)
}

/// How the cyclic data travels each control cycle.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum CyclicMode {
    /// One GETRESPONSE per cycle writing the DACs and reading the feedback.
    Ascii,
    /// SETMEM/GETMEM of fixed DPRAM blocks, moved by a PLC on the UMAC.
    Dpram,
}

impl CyclicMode {
    /// The configuration's spelling (`umac.cyclic_mode`).
    pub fn name(self) -> &'static str {
        match self {
            Self::Ascii => "ascii",
            Self::Dpram => "dpram",
        }
    }
}

/// The `[umac]` section: the link to the motion controller.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct UmacConfig {
    /// `IP:port` of the UMAC (or sim-umac).
    pub address: String,
    pub connect_timeout_ms: u64,
    pub cyclic_mode: CyclicMode,
    /// How long one cyclic exchange may take inside a cycle.
    pub exchange_deadline_us: u64,
    /// Consecutive missed exchanges that make a link fault.
    pub missed_cycle_limit: u32,
    pub reconnect_backoff_initial_ms: u64,
    pub reconnect_backoff_max_ms: u64,
    /// Card IDs (`CID`) the gateway accepts; anything else is refused.
    pub accepted_cids: Vec<u32>,
    /// `[umac.dpram]`: the dpram mode's blocks and the DPRAM it expects.
    pub dpram: DpramConfig,
    /// The UMAC-side heartbeat watchdog (`[umac.watchdog]`).
    pub watchdog: WatchdogConfig,
    /// `[umac.slots]`: the PLC, P- and global M-variable numbers the
    /// gateway takes on the controller.
    pub slots: SlotsConfig,
}

/// The `[umac.watchdog]` table: the PLC watchdog the set-up downloads.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WatchdogConfig {
    /// Controller time without a new heartbeat after which the watchdog
    /// zeroes every output (ms; converted at set-up to servo cycles of the
    /// controller's I10, rounded up).
    pub trip_ms: u64,
}

impl Default for WatchdogConfig {
    fn default() -> Self {
        Self { trip_ms: 45 }
    }
}

impl Default for UmacConfig {
    fn default() -> Self {
        Self {
            address: "127.0.0.1:1025".into(),
            connect_timeout_ms: 2000,
            cyclic_mode: CyclicMode::Ascii,
            exchange_deadline_us: 600,
            missed_cycle_limit: 3,
            reconnect_backoff_initial_ms: 100,
            reconnect_backoff_max_ms: 5000,
            accepted_cids: vec![603382],
            dpram: DpramConfig::default(),
            watchdog: WatchdogConfig::default(),
            slots: SlotsConfig::default(),
        }
    }
}

/// How the loop is paced.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Timing {
    /// Absolute-deadline sleeps on CLOCK_MONOTONIC.
    Realtime,
    /// No sleep: each cycle steps an external (simulated) clock.
    Lockstep,
}

impl Timing {
    /// The configuration's spelling (`rt.timing`).
    pub fn name(self) -> &'static str {
        match self {
            Self::Realtime => "realtime",
            Self::Lockstep => "lockstep",
        }
    }
}

/// The `[rt]` section: the control loop thread.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RtConfig {
    pub rate_hz: u32,
    /// CPU core to pin the loop thread to; absent: not pinned.
    pub core: Option<usize>,
    /// SCHED_FIFO priority (1–99).
    pub priority: u8,
    pub mlockall: bool,
    pub timing: Timing,
}

impl Default for RtConfig {
    fn default() -> Self {
        Self {
            rate_hz: 1000,
            core: None,
            priority: 80,
            mlockall: true,
            timing: Timing::Realtime,
        }
    }
}

impl RtConfig {
    /// The control period.
    pub fn period(&self) -> Duration {
        Duration::from_nanos(1_000_000_000 / u64::from(self.rate_hz.max(1)))
    }
}

/// What an axis moves.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum AxisKind {
    /// Ball-screw slider (units: m).
    Slider,
    /// Active turnover wheel (units: rad).
    Wheel,
    /// Travelling-mechanism carriage (units: m).
    Travel,
}

impl AxisKind {
    /// The kind each of the eight axes must have, in order.
    pub const LAYOUT: [AxisKind; AXES] = [
        Self::Slider,
        Self::Slider,
        Self::Slider,
        Self::Slider,
        Self::Wheel,
        Self::Wheel,
        Self::Travel,
        Self::Travel,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Self::Slider => "slider",
            Self::Wheel => "wheel",
            Self::Travel => "travel",
        }
    }
}

/// One `[[axes]]` entry: a servo drive and its UMAC channel.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AxisConfig {
    pub name: String,
    pub kind: AxisKind,
    /// UMAC servo channel 1–8 (1–4 on servo IC 2, 5–8 on servo IC 3).
    pub channel: u8,
    /// First M-variable of this channel's block (M{base+1} encoder,
    /// M{base+2} DAC, …); defaults to 100 × channel.
    #[serde(default)]
    pub mvar_base: Option<u32>,
    /// Encoder counts per unit (m or rad); negative reverses the direction.
    /// Absent: derived from the mechanism (the motor's encoder counts per
    /// revolution × its gear ratio `n` / 2π); present: checked against it.
    #[serde(default)]
    pub counts_per_unit: Option<f64>,
    pub position_min: f64,
    pub position_max: f64,
    /// Physical speed limit, units/s.
    pub max_speed: f64,
    /// Fatal following error, units.
    pub following_error_limit: f64,
    /// Output clamp, DAC volts (at most the mechanism's
    /// `drive.dac_full_scale_volts`).
    pub voltage_clamp: f64,
    /// How long the output may sit at its clamp before it is a fault.
    pub clamp_time_limit_ms: u64,
    /// Peak speed of an `approach` move, units/s; default max_speed / 4.
    #[serde(default)]
    pub approach_speed: Option<f64>,
    /// Peak acceleration of an `approach` move, units/s²; default twice
    /// the approach speed per second.
    #[serde(default)]
    pub approach_acceleration: Option<f64>,
    /// Whether the channel's limit inputs (flag word bits 17, 18) read 1
    /// (`"high"`, the default) or 0 (`"low"`) when a limit is hit: it
    /// depends on the switches' wiring and the channel's Ixx24.
    #[serde(default)]
    pub limit_polarity: Polarity,
    /// The same for the amplifier-fault input (flag word bit 15).
    #[serde(default)]
    pub amp_fault_polarity: Polarity,
}

/// Which level of a flag input means "active".
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Polarity {
    /// The bit reads 1 while the input is active.
    #[default]
    High,
    /// The bit reads 0 while the input is active.
    Low,
}

impl AxisConfig {
    /// The first M-variable of the channel's block.
    pub fn mvar_base(&self) -> u32 {
        self.mvar_base.unwrap_or(u32::from(self.channel) * 100)
    }

    /// Peak speed of an `approach` move.
    pub fn approach_speed(&self) -> f64 {
        self.approach_speed.unwrap_or(self.max_speed / 4.0)
    }

    /// Peak acceleration of an `approach` move.
    pub fn approach_acceleration(&self) -> f64 {
        self.approach_acceleration
            .unwrap_or(2.0 * self.approach_speed())
    }
}

/// The `[safety]` section.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SafetyConfig {
    /// Time a controlled stop takes to bring the trajectory to rest.
    pub stop_ramp_ms: u64,
    /// Consecutive overrun cycles that make a fault.
    pub overrun_streak_limit: u32,
    /// An encoder step larger than this × max_speed × the time between the
    /// readings is a fault.
    pub encoder_jump_factor: f64,
    /// Effort without motion: a commanded |voltage| at or above the axis
    /// kind's stall voltage …
    pub stall_voltage: StallVoltage,
    /// … for this long while the encoder does not move a count is a fault
    /// (a frozen encoder or a blocked axis).
    pub stall_time_ms: u64,
    /// A gap between two cycles longer than this while the amplifiers are
    /// on latches `loop_stalled` (well under `umac.watchdog.trip_ms`, so
    /// a stall the watchdog met never ends in re-energised drives).
    pub loop_stall_limit_ms: u64,
    /// What `gains.set` may set while the daemon runs, relative to the
    /// `[controller]` gains.
    pub gain_limits: GainLimits,
}

/// `[safety.stall_voltage]`: per axis kind, the commanded |voltage| (V)
/// above what holding and moving need (the sliders hold the body's weight,
/// the wheels the payload's eccentric torque, the carriages only friction).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct StallVoltage {
    pub slider: f64,
    pub wheel: f64,
    pub travel: f64,
}

impl Default for StallVoltage {
    fn default() -> Self {
        Self {
            slider: 3.0,
            wheel: 2.0,
            travel: 1.5,
        }
    }
}

impl StallVoltage {
    /// The stall voltage of an axis of `kind`.
    pub fn of(&self, kind: AxisKind) -> f64 {
        match kind {
            AxisKind::Slider => self.slider,
            AxisKind::Wheel => self.wheel,
            AxisKind::Travel => self.travel,
        }
    }
}

impl Default for SafetyConfig {
    fn default() -> Self {
        Self {
            stop_ramp_ms: 500,
            overrun_streak_limit: 5,
            encoder_jump_factor: 3.0,
            stall_voltage: StallVoltage::default(),
            stall_time_ms: 20,
            loop_stall_limit_ms: 25,
            gain_limits: GainLimits::default(),
        }
    }
}

/// The `[operator]` section: the local control socket.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OperatorConfig {
    pub socket_path: PathBuf,
    pub max_line_bytes: usize,
    pub max_clients: usize,
    /// Connections accepted beyond `max_clients` that answer only the
    /// safe methods (`status`, `stats`, `gains.get`, `stop`, `disable`,
    /// `estop`), so an emergency stop gets through a full server.
    pub reserved_clients: usize,
    /// A connection that has sent no request and read no reply or
    /// notification for this long is closed.
    pub idle_timeout_ms: u64,
    /// Highest telemetry rate a subscriber may ask for.
    pub telemetry_max_hz: f64,
}

impl Default for OperatorConfig {
    fn default() -> Self {
        Self {
            socket_path: PathBuf::from("/run/hcm-gateway/hcm-gateway.sock"),
            max_line_bytes: 65536,
            max_clients: 16,
            reserved_clients: 2,
            idle_timeout_ms: 60_000,
            telemetry_max_hz: 200.0,
        }
    }
}

impl Config {
    /// Reads, parses and validates a configuration file. Trajectory and
    /// mechanism paths are resolved against the file's directory and must
    /// exist; the mechanism file is read and validated.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            file: path.to_path_buf(),
            source,
        })?;
        let mut config = Self::deserialize(&text, path)?;
        let base = path.parent().unwrap_or(Path::new("."));
        for file in config
            .trajectories
            .values_mut()
            .chain(config.model.mechanism.as_mut())
            .chain(config.opcua.users_file.as_mut())
            .chain(std::iter::once(&mut config.opcua.pki_dir))
        {
            if file.is_relative() {
                *file = base.join(&*file);
            }
        }
        let mut violations = validate::Violations::default();
        for (name, file) in &config.trajectories {
            if !file.is_file() {
                violations.push(
                    format!("trajectories.{name}"),
                    format!("file {} does not exist", file.display()),
                );
            }
        }
        if let Some(file) = &config.model.mechanism {
            if !file.is_file() {
                violations.push(
                    "model.mechanism",
                    format!("file {} does not exist", file.display()),
                );
            } else {
                match HcmConfig::from_file(file) {
                    Ok(mechanism) => config.loaded_mechanism = Some(mechanism),
                    // Every error of the mechanism file, each located in it.
                    Err(e) => {
                        for line in e.lines() {
                            violations
                                .push("model.mechanism", format!("invalid mechanism: {line}"));
                        }
                    }
                }
            }
        }
        validate::config(&config, &mut violations);
        violations.into_result(path).map_err(|e| locate(e, &text))?;
        Ok(config)
    }

    /// Parses and validates configuration text; `file` names it in errors.
    /// Does not touch the file system: a `model.mechanism` file is not read
    /// (validation then says so; use [`Config::load`]).
    pub fn parse(text: &str, file: &Path) -> Result<Self, ConfigError> {
        let config = Self::deserialize(text, file)?;
        config.validate_located(file, text)?;
        Ok(config)
    }

    /// Syntax and schema only; every schema error at once.
    fn deserialize(text: &str, file: &Path) -> Result<Self, ConfigError> {
        toml::Deserializer::parse(text).map_err(|e| syntax(text, file, &e))?;
        located::deserialize(
            text,
            &schema::SECTIONS,
            &schema::REQUIRED,
            schema::read_section,
        )
        .map_err(|errors| ConfigError::Schema {
            file: file.to_path_buf(),
            errors,
        })
    }

    /// The rules, with each broken one located in `text` (the file's).
    fn validate_located(&self, file: &Path, text: &str) -> Result<(), ConfigError> {
        self.validate(file).map_err(|e| locate(e, text))
    }

    /// Checks every rule and reports every broken one.
    pub fn validate(&self, file: &Path) -> Result<(), ConfigError> {
        let mut v = validate::Violations::default();
        validate::config(self, &mut v);
        v.into_result(file)
    }

    /// The control period.
    pub fn period(&self) -> Duration {
        self.rt.period()
    }

    /// The link's output delay in periods for this cyclic mode and timing
    /// (`link::output_delay_periods`).
    pub fn link_output_delay(&self) -> f64 {
        crate::link::mode::output_delay_periods(self.umac.cyclic_mode, self.rt.timing)
    }

    /// The estimator the daemon runs: `[estimator]`'s bandwidth, or the
    /// default.
    pub fn estimator(&self) -> EstimatorConfig {
        self.estimator
            .bandwidth
            .map_or_else(EstimatorConfig::default, |bandwidth| EstimatorConfig {
                bandwidth,
            })
    }

    /// The mechanism: the `model.mechanism` file as loaded, or the shipped one.
    pub fn mechanism(&self) -> &HcmConfig {
        self.loaded_mechanism
            .as_ref()
            .unwrap_or_else(|| shipped_mechanism())
    }

    /// Replaces the mechanism by one built in the process (a harness running
    /// a variant of the shipped machine); everything derived from the
    /// mechanism, [`Config::scaling`] included, follows it.
    pub fn set_mechanism(&mut self, mechanism: HcmConfig) {
        self.loaded_mechanism = Some(mechanism);
    }

    /// Whether `model.mechanism` names a file that was not read (a
    /// configuration from [`Config::parse`]).
    pub(crate) fn mechanism_missing(&self) -> bool {
        self.model.mechanism.is_some() && self.loaded_mechanism.is_none()
    }

    /// Encoder counts per unit that the mechanism implies for axis `axis`
    /// (0-based): counts per motor revolution × gear ratio `n` / 2π.
    pub fn mechanism_counts_per_unit(&self, axis: usize) -> f64 {
        Scaling::from_config(self.mechanism())
            .axes
            .get(axis)
            .map_or(f64::NAN, |a| a.counts_per_unit)
    }

    /// The axis scaling the daemon converts with (counts ↔ units, ADC ↔
    /// amperes, DAC counts ↔ DAC volts ↔ motor volts): the mechanism's, with
    /// an axis' configured `counts_per_unit` in place of the mechanism's.
    pub fn scaling(&self) -> Scaling {
        let mut scaling = Scaling::from_config(self.mechanism());
        for (axis, configured) in scaling.axes.iter_mut().zip(&self.axes) {
            if let Some(counts) = configured.counts_per_unit {
                axis.counts_per_unit = counts;
            }
        }
        scaling
    }

    /// Encoder counts per unit of axis `axis` (0-based): the configured
    /// value, else the mechanism's ([`Config::scaling`]).
    pub fn counts_per_unit(&self, axis: usize) -> f64 {
        self.scaling()
            .axes
            .get(axis)
            .map_or(f64::NAN, |a| a.counts_per_unit)
    }

    /// Names of the configured trajectories, sorted.
    pub fn trajectory_names(&self) -> impl Iterator<Item = &str> {
        self.trajectories.keys().map(String::as_str)
    }
}

fn syntax(text: &str, file: &Path, e: &toml::de::Error) -> ConfigError {
    let at = Location::of(text, e.span().map_or(0, |s| s.start));
    ConfigError::Syntax {
        file: file.to_path_buf(),
        line: at.line,
        column: at.column,
        message: e.message().trim().to_string(),
    }
}

/// Gives each violation of an `Invalid` error the location of its key (or
/// of the nearest table that is there) in `text`.
fn locate(e: ConfigError, text: &str) -> ConfigError {
    let ConfigError::Invalid {
        file,
        mut violations,
    } = e
    else {
        return e;
    };
    if let Some(doc) = located::spanned(text) {
        for v in &mut violations {
            if v.at.is_none() {
                v.at = located::span_of(&doc, &v.key).map(|s| Location::of(text, s.start));
            }
        }
    }
    ConfigError::Invalid { file, violations }
}
