//! The simulator's configuration (`config/sim-umac.toml`): server address,
//! timing, which mechanism parameters to simulate and how, the axes' switch
//! positions, and faults active from the start. Unknown keys are refused;
//! every error names the file and the key.

use hcm_model::config::read_file;
use hcm_model::located::{self, KeyError};
pub use hcm_model::ConfigError;
use hcm_model::{D2Reading, HcmConfig, AXES};
use serde::Deserialize;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};

/// The shipped configuration, embedded at build time.
pub const SHIPPED_SIM_TOML: &str = include_str!("../../config/sim-umac.toml");

/// How simulated time advances.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TimingMode {
    /// The servo clock runs against wall time on its own thread.
    Realtime,
    /// Time advances only on `SIM STEP n`.
    Lockstep,
}

impl std::str::FromStr for TimingMode {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "realtime" => Ok(Self::Realtime),
            "lockstep" => Ok(Self::Lockstep),
            other => Err(format!(
                "unknown timing mode {other:?} (expected realtime or lockstep)"
            )),
        }
    }
}

/// `[server]`
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ServerConfig {
    /// Address to listen on.
    #[serde(default = "default_listen")]
    pub listen: SocketAddr,
    /// What IPADDRESS reports.
    #[serde(default = "default_ip")]
    pub ip_address: [u8; 4],
    /// Most connections served at once.
    #[serde(default = "default_max_connections")]
    pub max_connections: usize,
}

fn default_listen() -> SocketAddr {
    SocketAddr::from(([127, 0, 0, 1], 1025))
}
fn default_ip() -> [u8; 4] {
    [192, 168, 0, 200]
}
fn default_max_connections() -> usize {
    16
}

impl Default for ServerConfig {
    fn default() -> Self {
        Self {
            listen: default_listen(),
            ip_address: default_ip(),
            max_connections: default_max_connections(),
        }
    }
}

/// How the controller's tasks share its time in realtime timing.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TaskModel {
    /// The Turbo PMAC's priorities: servo every cycle, PLC 0 at the RTI
    /// (every I8+1 servo cycles), PLC 1–31 and host command lines in the
    /// background time left over, each command costing time.
    Turbo,
    /// Every PLC every servo cycle, host lines answered at once (the
    /// idealised controller; what lockstep always does).
    Ideal,
}

/// `[timing.turbo]`: the costs of the Turbo task model, in µs of
/// controller time (docs/sim-umac.md says where each default comes from
/// and how measured values are entered).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TurboTiming {
    /// Servo-interrupt work per servo cycle (all motors).
    #[serde(default = "default_servo_task_us")]
    pub servo_task_us: f64,
    /// Real-time-interrupt work per RTI besides PLC 0's statements.
    #[serde(default = "default_rti_task_us")]
    pub rti_task_us: f64,
    /// One PLC statement (PLC 0 at the RTI, PLC 1–31 in background).
    #[serde(default = "default_plc_statement_us")]
    pub plc_statement_us: f64,
    /// Housekeeping between background PLC programs.
    #[serde(default = "default_housekeeping_us")]
    pub housekeeping_us: f64,
    /// Taking up one host command line.
    #[serde(default = "default_line_us")]
    pub line_us: f64,
    /// Each command of a host line.
    #[serde(default = "default_command_us")]
    pub command_us: f64,
    /// Fraction (0–0.95) of the background time other background work
    /// takes (other ports, compiled PLCs this simulator does not run).
    #[serde(default)]
    pub background_load: f64,
    /// How long the Ethernet processor waits for a GETRESPONSE line's
    /// reply to complete before it sends what is ready as a short,
    /// unterminated packet (the rest by READREADY / GETBUFFER).
    #[serde(default = "default_response_wait_us")]
    pub response_wait_us: f64,
}

fn default_response_wait_us() -> f64 {
    // Not in the manuals found (docs/sim-umac.md: unverified placeholder).
    1000.0
}

fn default_servo_task_us() -> f64 {
    // User Manual, "Servo Update Tasks": ~1 % of the CPU per motor at the
    // default 2.25 kHz (≈ 4.4 µs per motor), eight motors.
    35.0
}
fn default_rti_task_us() -> f64 {
    10.0
}
fn default_plc_statement_us() -> f64 {
    2.0
}
fn default_housekeeping_us() -> f64 {
    20.0
}
fn default_line_us() -> f64 {
    60.0
}
fn default_command_us() -> f64 {
    8.0
}

impl Default for TurboTiming {
    fn default() -> Self {
        Self {
            servo_task_us: default_servo_task_us(),
            rti_task_us: default_rti_task_us(),
            plc_statement_us: default_plc_statement_us(),
            housekeeping_us: default_housekeeping_us(),
            line_us: default_line_us(),
            command_us: default_command_us(),
            background_load: 0.0,
            response_wait_us: default_response_wait_us(),
        }
    }
}

/// `[timing]`
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TimingConfig {
    /// Realtime or lockstep.
    #[serde(default = "default_mode")]
    pub mode: TimingMode,
    /// Servo clock (Hz); absent: from I10 (2258.7 Hz by default). Setting it
    /// also sets I10 = 8 388 608 / kHz.
    #[serde(default)]
    pub servo_hz: Option<f64>,
    /// I8 at power-on: the real-time interrupt every I8 + 1 servo cycles
    /// (PLC 0's rate under the Turbo task model); absent: the firmware's
    /// default, 2. An installation sets it; the host may read it.
    #[serde(default)]
    pub i8: Option<u32>,
    /// SCHED_FIFO priority (1..=99) for the server and servo-clock threads
    /// in realtime timing; absent: normal priority. A real UMAC's servo
    /// clock is hardware: on a host shared with other work this keeps the
    /// simulated controller from being starved by it.
    #[serde(default)]
    pub fifo_priority: Option<u8>,
    /// Realtime timing's task model (lockstep is always ideal).
    #[serde(default = "default_task_model")]
    pub model: TaskModel,
    /// The Turbo task model's costs.
    #[serde(default)]
    pub turbo: TurboTiming,
}

fn default_task_model() -> TaskModel {
    TaskModel::Turbo
}

fn default_mode() -> TimingMode {
    TimingMode::Realtime
}

impl Default for TimingConfig {
    fn default() -> Self {
        Self {
            mode: default_mode(),
            servo_hz: None,
            i8: None,
            fifo_priority: None,
            model: default_task_model(),
            turbo: TurboTiming::default(),
        }
    }
}

/// `[identity]`: what `CID`, `TYPE`, `CPU`, `VERSION` and `DATE` answer. The
/// default is a UMAC's 3U Turbo PMAC2 CPU (docs/sim-umac.md names the
/// sources); other models by configuration.
#[derive(Debug, Clone, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IdentityConfig {
    /// Card ID (`CID`): 603382 3U Turbo PMAC2 (UMAC), 602413 Turbo PMAC2-VME.
    #[serde(default = "default_cid")]
    pub cid: u32,
    /// `TYPE` reply.
    #[serde(default = "default_type", rename = "type")]
    pub card_type: String,
    /// `CPU` reply.
    #[serde(default = "default_cpu")]
    pub cpu: String,
    /// `VERSION` reply (the firmware prints two trailing spaces).
    #[serde(default = "default_version")]
    pub version: String,
    /// `DATE` reply: the firmware's release date, mm/dd/yyyy.
    #[serde(default = "default_date")]
    pub date: String,
}

fn default_cid() -> u32 {
    603_382
}
fn default_type() -> String {
    "TURBO2".into()
}
fn default_cpu() -> String {
    "DSP56321".into()
}
fn default_version() -> String {
    "1.947  ".into()
}
fn default_date() -> String {
    "04/07/2011".into()
}

impl Default for IdentityConfig {
    fn default() -> Self {
        Self {
            cid: default_cid(),
            card_type: default_type(),
            cpu: default_cpu(),
            version: default_version(),
            date: default_date(),
        }
    }
}

/// `[dpram]`: the dual-ported RAM the firmware finds at power-on, and
/// how GETMEM meets the servo update (docs/sim-umac.md, "Memory").
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DpramConfig {
    /// Whether the controller has a DPRAM (false: I24 = 0, Y:$3F = 0,
    /// GETMEM reads zeros and SETMEM writes nothing).
    #[serde(default = "yes")]
    pub present: bool,
    /// Its base address: $060000 (main bus) or a UBUS IC's ($06C000,
    /// $06D000, $06E000, $06F000, $074000, $075000, $076000, $077000).
    #[serde(default = "default_dpram_base")]
    pub base: u32,
    /// Its size in words: 4096 (8k × 16) or 16384 (32k × 16; main bus only).
    #[serde(default = "default_dpram_words")]
    pub words: u32,
    /// Realtime Turbo timing: a GETMEM may straddle the servo update that
    /// completed while it read (lockstep: only by `SIM FAULT TEAR`).
    #[serde(default = "yes")]
    pub getmem_straddles: bool,
    /// Time the Ethernet processor takes to read one 32-bit DPRAM word
    /// (µs): how long a GETMEM is exposed to the servo update.
    #[serde(default = "default_getmem_word_us")]
    pub getmem_word_us: f64,
}

fn default_dpram_base() -> u32 {
    crate::memory::DPRAM_BASE
}
fn default_dpram_words() -> u32 {
    0x4000
}
fn default_getmem_word_us() -> f64 {
    0.2
}

impl Default for DpramConfig {
    fn default() -> Self {
        Self {
            present: true,
            base: default_dpram_base(),
            words: default_dpram_words(),
            getmem_straddles: true,
            getmem_word_us: default_getmem_word_us(),
        }
    }
}

impl DpramConfig {
    /// The layout the memory is built with (`None`: no DPRAM).
    pub fn layout(&self) -> Option<crate::memory::DpramLayout> {
        self.present.then_some(crate::memory::DpramLayout {
            base: self.base,
            words: self.words,
        })
    }
}

/// `[plant]`
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlantSection {
    /// Mechanism parameter file (relative to this file); absent: the shipped one.
    #[serde(default)]
    pub hcm_config: Option<PathBuf>,
    /// Time from which the paper's disturbances act (s); a large value: never.
    #[serde(default)]
    pub disturbance_on_at: f64,
    /// Override of the parameter deviation of the true plant (fraction).
    #[serde(default)]
    pub deviation: Option<f64>,
    /// Time from which the plant is the deviated one (s); before it, the
    /// nominal model (the paper's case 1 switches both at 12 s).
    #[serde(default)]
    pub deviation_on_at: f64,
    /// Friction acts from t = 0 whatever `disturbance_on_at` says.
    #[serde(default)]
    pub friction_always_on: bool,
    /// Spring-damper hard stops beyond the limit switches.
    #[serde(default = "yes")]
    pub hard_stops: bool,
    /// A disabled amplifier's axis is held by its holding brake.
    #[serde(default = "yes")]
    pub brakes: bool,
    /// Joint positions at power-on (m or rad), axes 1–8.
    #[serde(default)]
    pub initial_position: [f64; AXES],
    /// Eq. (43)'s `d2`: `"volts"` (default) or `"amps-per-second"`.
    #[serde(default)]
    pub d2_reading: D2Reading,
    /// White Gaussian noise on every ADC current sample (absent: none).
    #[serde(default)]
    pub current_noise: Option<CurrentNoise>,
}

/// `[plant.current_noise]`: ADC current noise, reproducible from its seed.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CurrentNoise {
    /// Standard deviation (A).
    pub sigma: f64,
    /// The generator's seed.
    pub seed: u64,
}

fn yes() -> bool {
    true
}

impl Default for PlantSection {
    fn default() -> Self {
        Self {
            hcm_config: None,
            disturbance_on_at: 0.0,
            deviation: None,
            deviation_on_at: 0.0,
            friction_always_on: false,
            hard_stops: true,
            brakes: true,
            initial_position: [0.0; AXES],
            d2_reading: D2Reading::Volts,
            current_noise: None,
        }
    }
}

/// `[axes]`: home switches (limit switch positions come from the mechanism file).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AxesConfig {
    /// Home switch centre per axis (m or rad).
    #[serde(default)]
    pub home_position: [f64; AXES],
    /// Home switch half-width per axis (m or rad).
    #[serde(default = "default_home_band")]
    pub home_band: [f64; AXES],
    /// Axes (1–8) whose limit switches are wired active low: their flag
    /// word's limit bits read 0 while a limit is hit, 1 otherwise.
    #[serde(default)]
    pub limit_active_low: Vec<usize>,
    /// Axes (1–8) whose amplifier-fault input is active low.
    #[serde(default)]
    pub amp_fault_active_low: Vec<usize>,
}

fn default_home_band() -> [f64; AXES] {
    [0.002, 0.002, 0.002, 0.002, 0.01, 0.01, 0.002, 0.002]
}

impl Default for AxesConfig {
    fn default() -> Self {
        Self {
            home_position: [0.0; AXES],
            home_band: default_home_band(),
            limit_active_low: Vec::new(),
            amp_fault_active_low: Vec::new(),
        }
    }
}

/// `[faults]`: faults active from power-on (the same as `SIM FAULT …`).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FaultsConfig {
    /// Delay every reply by this many milliseconds.
    #[serde(default)]
    pub delay_ms: u64,
    /// Drop this many replies (the first ones).
    #[serde(default)]
    pub drop_replies: u32,
    /// Corrupt one byte of this many replies.
    #[serde(default)]
    pub corrupt_replies: u32,
    /// Answer this many GETRESPONSE requests with `BELL ERRnnn CR` …
    #[serde(default)]
    pub error_replies: u32,
    /// … with this error number.
    #[serde(default = "default_error_code")]
    pub error_code: u8,
    /// Encoders (axes 1–8) frozen at their power-on count.
    #[serde(default)]
    pub frozen_encoders: Vec<usize>,
    /// Axes whose + limit switch is tripped.
    #[serde(default)]
    pub plus_limit_tripped: Vec<usize>,
    /// Axes whose − limit switch is tripped.
    #[serde(default)]
    pub minus_limit_tripped: Vec<usize>,
    /// Axes whose amplifier reports a fault.
    #[serde(default)]
    pub amp_faults: Vec<usize>,
}

fn default_error_code() -> u8 {
    3
}

impl Default for FaultsConfig {
    fn default() -> Self {
        Self {
            delay_ms: 0,
            drop_replies: 0,
            corrupt_replies: 0,
            error_replies: 0,
            error_code: default_error_code(),
            frozen_encoders: Vec::new(),
            plus_limit_tripped: Vec::new(),
            minus_limit_tripped: Vec::new(),
            amp_faults: Vec::new(),
        }
    }
}

/// The whole configuration, as read (paths not yet resolved).
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimConfigFile {
    /// `[server]`
    #[serde(default)]
    pub server: ServerConfig,
    /// `[timing]`
    #[serde(default)]
    pub timing: TimingConfig,
    /// `[identity]`
    #[serde(default)]
    pub identity: IdentityConfig,
    /// `[dpram]`
    #[serde(default)]
    pub dpram: DpramConfig,
    /// `[plant]`
    #[serde(default)]
    pub plant: PlantSection,
    /// `[axes]`
    #[serde(default)]
    pub axes: AxesConfig,
    /// `[faults]`
    #[serde(default)]
    pub faults: FaultsConfig,
}

/// A validated configuration with the mechanism parameters loaded.
#[derive(Debug, Clone, PartialEq)]
pub struct SimConfig {
    /// The file's sections.
    pub file: SimConfigFile,
    /// The mechanism parameters.
    pub hcm: HcmConfig,
}

impl Default for SimConfig {
    fn default() -> Self {
        Self {
            file: SimConfigFile::default(),
            hcm: HcmConfig::shipped(),
        }
    }
}

impl SimConfig {
    /// The shipped configuration (`config/sim-umac.toml`).
    pub fn shipped() -> Self {
        Self::from_toml_str(SHIPPED_SIM_TOML, "config/sim-umac.toml (embedded)", None)
            .unwrap_or_else(|e| panic!("the embedded sim-umac.toml is invalid: {e}"))
    }

    /// Read and validate a configuration file.
    pub fn from_file(path: impl AsRef<Path>) -> Result<Self, ConfigError> {
        let path = path.as_ref();
        let text = read_file(path)?;
        Self::from_toml_str(&text, &path.display().to_string(), path.parent())
    }

    /// Parse and validate configuration text; `origin` names it in errors and
    /// relative paths are taken from `dir`.
    pub fn from_toml_str(
        text: &str,
        origin: &str,
        dir: Option<&Path>,
    ) -> Result<Self, ConfigError> {
        let errors = |errors| ConfigError::Located {
            file: origin.to_string(),
            errors,
        };
        let file: SimConfigFile =
            located::deserialize(text, &SECTIONS, &[], read_section).map_err(errors)?;
        let mut found = Vec::new();
        let hcm = match &file.plant.hcm_config {
            Some(p) => {
                let p = match dir {
                    Some(d) if p.is_relative() => d.join(p),
                    _ => p.clone(),
                };
                match HcmConfig::from_file(&p) {
                    Ok(hcm) => Some(hcm),
                    Err(e) => {
                        // Each of the mechanism file's errors, located in it.
                        found.extend(e.lines().into_iter().map(|line| {
                            KeyError::new("plant.hcm_config", format!("mechanism file: {line}"))
                        }));
                        None
                    }
                }
            }
            None => Some(HcmConfig::shipped()),
        };
        found.extend(rules(&file, hcm.as_ref()));
        match hcm {
            Some(hcm) if found.is_empty() => Ok(Self { file, hcm }),
            _ => {
                located::locate(text, &mut found);
                Err(errors(found))
            }
        }
    }

    /// The servo frequency (Hz) this configuration asks for, if any.
    pub fn servo_hz(&self) -> Option<f64> {
        self.file.timing.servo_hz
    }
}

/// The file's sections, none required.
const SECTIONS: [&str; 7] = [
    "server", "timing", "identity", "dpram", "plant", "axes", "faults",
];

/// Reads one section for [`located::every_error`].
fn read_section(reader: &mut located::Reader<'_>, name: &str, value: &located::SectionValue<'_>) {
    match name {
        "server" => reader.section::<ServerConfig>(name, value),
        "timing" => reader.section::<TimingConfig>(name, value),
        "identity" => reader.section::<IdentityConfig>(name, value),
        "dpram" => reader.section::<DpramConfig>(name, value),
        "plant" => reader.section::<PlantSection>(name, value),
        "axes" => reader.section::<AxesConfig>(name, value),
        "faults" => reader.section::<FaultsConfig>(name, value),
        _ => {}
    }
}

/// Every broken rule of `f` (the limit switches' checks with `hcm`, when
/// the mechanism loaded), not yet located.
fn rules(f: &SimConfigFile, hcm: Option<&HcmConfig>) -> Vec<KeyError> {
    let mut errors = Vec::new();
    {
        let mut bad = |key: &str, message: String| errors.push(KeyError::new(key, message));
        if let Some(hz) = f.timing.servo_hz {
            if !(100.0..=100_000.0).contains(&hz) {
                bad(
                    "timing.servo_hz",
                    format!("{hz} Hz is outside 100 Hz to 100 kHz"),
                );
            }
        }
        if let Some(i8) = f.timing.i8 {
            if i8 > 8_388_607 {
                bad(
                    "timing.i8",
                    format!("{i8} is outside I8's range 0 to 8388607"),
                );
            }
        }
        if let Some(p) = f.timing.fifo_priority {
            if !(1..=99).contains(&p) {
                bad(
                    "timing.fifo_priority",
                    format!("{p} is outside the SCHED_FIFO priorities 1 to 99"),
                );
            }
        }
        let t = &f.timing.turbo;
        for (key, us) in [
            ("timing.turbo.servo_task_us", t.servo_task_us),
            ("timing.turbo.rti_task_us", t.rti_task_us),
            ("timing.turbo.plc_statement_us", t.plc_statement_us),
            ("timing.turbo.housekeeping_us", t.housekeeping_us),
            ("timing.turbo.line_us", t.line_us),
            ("timing.turbo.command_us", t.command_us),
            ("timing.turbo.response_wait_us", t.response_wait_us),
        ] {
            if !(0.0..=100_000.0).contains(&us) {
                bad(key, format!("{us} µs is outside 0 to 100000"));
            }
        }
        if !(0.0..=0.95).contains(&t.background_load) {
            bad(
                "timing.turbo.background_load",
                format!("{} is outside 0 to 0.95", t.background_load),
            );
        }
        if let Some(noise) = f.plant.current_noise {
            if !(noise.sigma.is_finite() && (0.0..=1.0).contains(&noise.sigma)) {
                bad(
                    "plant.current_noise.sigma",
                    format!("{} A is outside 0 to 1 A", noise.sigma),
                );
            }
        }
        if let Some(d) = f.plant.deviation {
            if !(0.0..=0.5).contains(&d) {
                bad("plant.deviation", format!("{d} is outside 0 to 0.5"));
            }
        }
        for (key, t) in [
            ("plant.disturbance_on_at", f.plant.disturbance_on_at),
            ("plant.deviation_on_at", f.plant.deviation_on_at),
        ] {
            if t.is_nan() || t < 0.0 {
                bad(key, "must be a time of 0 s or more (inf for never)".into());
            }
        }
        for k in 0..AXES {
            let q = f.plant.initial_position[k];
            if let Some(limits) = hcm
                .map(|h| &h.limits)
                .filter(|l| !(l.lower[k]..=l.upper[k]).contains(&q))
            {
                bad(
                    &format!("plant.initial_position[{k}]"),
                    format!(
                        "axis {} starts at {q}, outside its limit switches {}..{}",
                        k + 1,
                        limits.lower[k],
                        limits.upper[k]
                    ),
                );
            }
            if f.axes.home_band[k].is_nan() || f.axes.home_band[k] < 0.0 {
                bad(&format!("axes.home_band[{k}]"), "must be 0 or more".into());
            }
        }
        for (key, list) in [
            ("axes.limit_active_low", &f.axes.limit_active_low),
            ("axes.amp_fault_active_low", &f.axes.amp_fault_active_low),
        ] {
            if let Some(axis) = list.iter().find(|a| !(1..=AXES).contains(a)) {
                bad(key, format!("axis {axis} is not one of 1..={AXES}"));
            }
        }
        let id = &f.identity;
        if !(100_000..=999_999).contains(&id.cid) {
            bad(
                "identity.cid",
                format!("{} is not a six-digit Delta Tau card ID", id.cid),
            );
        }
        for (key, text) in [
            ("identity.type", &id.card_type),
            ("identity.cpu", &id.cpu),
            ("identity.version", &id.version),
            ("identity.date", &id.date),
        ] {
            if text.trim().is_empty() || !text.chars().all(|c| c.is_ascii_graphic() || c == ' ') {
                bad(
                    key,
                    format!("{text:?} must be printable ASCII and not empty"),
                );
            }
        }
        let d = &f.dpram;
        let ubus = crate::memory::UBUS_DPRAM_BASES.contains(&d.base);
        if d.base != crate::memory::DPRAM_BASE && !ubus {
            bad(
                "dpram.base",
                format!(
                    "${:06X} is not a DPRAM IC's base ($060000, or a UBUS IC's $06C000-$06F000, $074000-$077000 in steps of $1000)",
                    d.base
                ),
            );
        }
        if !crate::memory::DPRAM_SIZES.contains(&d.words) || (ubus && d.words != 0x1000) {
            bad(
                "dpram.words",
                format!(
                    "{} words: the DPRAM is 4096 (8k x 16) or, on the main bus, 16384 (32k x 16)",
                    d.words
                ),
            );
        }
        if !(0.0..=100.0).contains(&d.getmem_word_us) {
            bad(
                "dpram.getmem_word_us",
                format!("{} µs is outside 0 to 100", d.getmem_word_us),
            );
        }
        if f.server.max_connections == 0 {
            bad("server.max_connections", "must be at least 1".into());
        }
        if !(1..=22).contains(&f.faults.error_code) {
            bad(
                "faults.error_code",
                format!("{} is not a Turbo PMAC error (1-22)", f.faults.error_code),
            );
        }
        for (key, list) in [
            ("faults.frozen_encoders", &f.faults.frozen_encoders),
            ("faults.plus_limit_tripped", &f.faults.plus_limit_tripped),
            ("faults.minus_limit_tripped", &f.faults.minus_limit_tripped),
            ("faults.amp_faults", &f.faults.amp_faults),
        ] {
            for (i, axis) in list.iter().enumerate() {
                if !(1..=AXES).contains(axis) {
                    bad(
                        &format!("{key}[{i}]"),
                        format!("axis {axis} does not exist (1-{AXES})"),
                    );
                }
            }
        }
    }
    errors
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shipped_configuration_parses() {
        let c = SimConfig::shipped();
        assert_eq!(c.file.server.listen, default_listen());
        assert_eq!(c.file.timing.mode, TimingMode::Realtime);
    }

    #[test]
    fn empty_text_gives_defaults() {
        let c = SimConfig::from_toml_str("", "t.toml", None).unwrap();
        assert_eq!(c.file, SimConfigFile::default());
    }

    #[test]
    fn errors_name_file_and_key() {
        let err = SimConfig::from_toml_str("[timing]\nmode = \"fast\"\n", "t.toml", None)
            .unwrap_err()
            .to_string();
        assert!(err.starts_with("t.toml:2:8: key `timing.mode`"), "{err}");
        let err = SimConfig::from_toml_str("[plant]\nbogus = 1\n", "t.toml", None)
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("plant.bogus") || err.contains("bogus"),
            "{err}"
        );
        let err = SimConfig::from_toml_str("[timing]\nservo_hz = 5.0\n", "t.toml", None)
            .unwrap_err()
            .to_string();
        assert_eq!(
            err,
            "t.toml:2:1: key `timing.servo_hz`: 5 Hz is outside 100 Hz to 100 kHz"
        );
        let err = SimConfig::from_toml_str("[timing]\nfifo_priority = 0\n", "t.toml", None)
            .unwrap_err()
            .to_string();
        assert_eq!(
            err,
            "t.toml:2:1: key `timing.fifo_priority`: 0 is outside the SCHED_FIFO priorities 1 to 99"
        );
        let err = SimConfig::from_toml_str(
            "[plant]\ninitial_position = [0.5, 0, 0, 0, 0, 0, 0, 0]\n",
            "t.toml",
            None,
        )
        .unwrap_err()
        .to_string();
        assert!(err.contains("plant.initial_position[0]"), "{err}");
        let err = SimConfig::from_toml_str("[plant]\ndeviation_on_at = -1.0\n", "t.toml", None)
            .unwrap_err()
            .to_string();
        assert!(err.contains("plant.deviation_on_at"), "{err}");
        let ok =
            SimConfig::from_toml_str("[plant]\ndisturbance_on_at = inf\n", "t.toml", None).unwrap();
        assert!(ok.file.plant.disturbance_on_at.is_infinite());
        let err = SimConfig::from_toml_str("[faults]\namp_faults = [9]\n", "t.toml", None)
            .unwrap_err()
            .to_string();
        assert!(
            err.starts_with("t.toml:2:15: key `faults.amp_faults[0]`"),
            "{err}"
        );
        let err = SimConfig::from_toml_str("[dpram]\nbase = 0x061000\n", "t.toml", None)
            .unwrap_err()
            .to_string();
        assert!(
            err.starts_with("t.toml:2:1: key `dpram.base`: $061000"),
            "{err}"
        );
        let err =
            SimConfig::from_toml_str("[dpram]\nbase = 0x06C000\nwords = 16384\n", "t.toml", None)
                .unwrap_err()
                .to_string();
        assert!(err.contains("dpram.words"), "{err}");
        let ok =
            SimConfig::from_toml_str("[dpram]\nbase = 0x06D000\nwords = 4096\n", "t.toml", None)
                .unwrap();
        assert_eq!(ok.file.dpram.layout().unwrap().end(), 0x06_E000);
        let err = SimConfig::from_toml_str("[identity]\ncid = 42\n", "t.toml", None)
            .unwrap_err()
            .to_string();
        assert_eq!(
            err,
            "t.toml:2:1: key `identity.cid`: 42 is not a six-digit Delta Tau card ID"
        );
        let err = SimConfig::from_toml_str("[identity]\ntype = \"\"\n", "t.toml", None)
            .unwrap_err()
            .to_string();
        assert!(err.contains("identity.type"), "{err}");
        let err = SimConfig::from_file("/nonexistent/sim.toml")
            .unwrap_err()
            .to_string();
        assert!(
            err.starts_with("/nonexistent/sim.toml: cannot read"),
            "{err}"
        );
        let err = SimConfig::from_toml_str(
            "[plant]\nhcm_config = \"missing-hcm.toml\"\n",
            "t.toml",
            Some(Path::new("/nonexistent")),
        )
        .unwrap_err()
        .to_string();
        assert!(err.contains("/nonexistent/missing-hcm.toml"), "{err}");
    }

    /// Errors in several sections and array elements, all reported at
    /// once with their positions: schema errors first (the rules cannot be
    /// checked without a configuration), then, once the schema holds, every
    /// broken rule.
    #[test]
    fn every_error_is_reported_with_its_position() {
        let text = "[timing]\nmode = \"fast\"\nservo_hz = \"quick\"\n\n[plant]\ninitial_position = [0, \"x\", 0, 0, 0, 0, true, 0]\n\n[faults]\namp_faults = [1, -2]\nbogus = 1\n";
        let Err(ConfigError::Located { errors, .. }) =
            SimConfig::from_toml_str(text, "t.toml", None)
        else {
            panic!("expected located errors");
        };
        let found: Vec<(&str, usize, usize)> = errors
            .iter()
            .map(|e| {
                let at = e.at.expect("located");
                (e.key.as_str(), at.line, at.column)
            })
            .collect();
        assert_eq!(
            found,
            [
                ("timing.mode", 2, 8),
                ("timing.servo_hz", 3, 12),
                ("plant.initial_position[1]", 6, 24),
                ("plant.initial_position[6]", 6, 41),
                ("faults.amp_faults[1]", 9, 18),
                ("faults.bogus", 10, 1),
            ],
            "{errors:#?}"
        );
        let text = "[timing]\nservo_hz = 5.0\nfifo_priority = 0\n\n[faults]\namp_faults = [9, 2, 0]\n\n[axes]\nhome_band = [0.01, -1, 0.01, 0.01, 0.01, 0.01, 0.01, -2]\n";
        let err = SimConfig::from_toml_str(text, "t.toml", None)
            .unwrap_err()
            .to_string();
        for line in [
            "t.toml: 6 errors",
            "t.toml:2:1: key `timing.servo_hz`",
            "t.toml:3:1: key `timing.fifo_priority`",
            "t.toml:9:20: key `axes.home_band[1]`",
            "t.toml:9:54: key `axes.home_band[7]`",
            "t.toml:6:15: key `faults.amp_faults[0]`",
            "t.toml:6:21: key `faults.amp_faults[2]`",
        ] {
            assert!(err.contains(line), "{line} not in\n{err}");
        }
    }

    #[test]
    fn timing_mode_from_str() {
        assert_eq!("lockstep".parse::<TimingMode>(), Ok(TimingMode::Lockstep));
        assert!("x".parse::<TimingMode>().is_err());
    }
}
