//! The simulated UMAC with its machine: the controller, the true plant of
//! all eight axes behind the servo IC registers, the faults, and simulated
//! time. One [`Machine::servo_cycle`] advances everything by one servo period.
//!
//! Each cycle: DAC counts (±32767 ↔ ±`drive.dac_full_scale_volts`, the
//! mechanism's [`Scaling`]) × amplifier gain drive each motor whose AENA
//! output is on and whose amplifier is not faulted; the plant advances by
//! the servo period holding those voltages; the registers then
//! show the new encoder counts (unless frozen), motor currents on the ADCs,
//! limit, home and fault flags; then the controller's servo cycle runs
//! (motors, PLC 0, background PLCs). A disabled amplifier is an open
//! circuit: no current, and with `brakes` its axis is held where it stopped.
//!
//! For embedding (the gateway's `paper` command) the plant can be restarted
//! with other options, its clock counting from that moment
//! ([`Machine::restart_plant`]), and every servo cycle's true state and
//! disturbances recorded ([`Machine::record_plant`]).

use std::time::Instant;

use crate::command::{Reply, Target};
use crate::config::{SimConfig, TaskModel, TurboTiming};
use crate::error::{PmacError, ERR_RUNNING};
use crate::expr::Cursor;
use crate::faults::{FaultCommand, Faults};
use crate::memory::{flag, Memory};
use crate::pmac::Controller;
use hcm_model::seeded::GaussianNoise;
use hcm_model::{HcmConfig, Plant, PlantOptions, Scaling, Vector, AXES};

/// Most servo cycles one `SIM STEP` may ask for (it holds the server).
pub const MAX_STEP: u32 = 1_000_000;

/// The true plant after one servo cycle (a [`Machine::record_plant`] entry).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlantRecord {
    /// Plant time (s since the last [`Machine::restart_plant`], else since power-on).
    pub t: f64,
    /// Servo cycles since power-on.
    pub servo_cycle: u64,
    /// True positions (m or rad).
    pub q: [f64; AXES],
    /// True velocities.
    pub qd: [f64; AXES],
    /// True currents (A).
    pub i: [f64; AXES],
    /// Motor voltages applied over the cycle after amplifier saturation (V).
    pub u: [f64; AXES],
    /// Lumped mechanical disturbance seen by the nominal model (N or N·m).
    pub d1: [f64; AXES],
    /// Lumped electrical disturbance seen by the nominal model (V).
    pub d2: [f64; AXES],
}

/// The background of the Turbo task model: the controller time the
/// servo and RTI tasks leave over, spent on PLC 1–31 scans with
/// housekeeping between them and on host command lines.
#[derive(Debug, Clone)]
pub struct Background {
    /// The costs.
    pub costs: TurboTiming,
    /// Background time available now (µs).
    credit_us: f64,
    /// The background PLC whose scan comes next (1–31).
    next_plc: usize,
    /// A host line holds the background (PLC scans wait).
    host_busy: bool,
    /// Background PLC scans run since power-on.
    pub plc_scans: u64,
}

impl Background {
    fn new(costs: TurboTiming) -> Self {
        Self {
            costs,
            credit_us: 0.0,
            next_plc: 1,
            host_busy: false,
            plc_scans: 0,
        }
    }
}

/// The controller, its plant and the faults.
#[derive(Debug, Clone)]
pub struct Machine {
    /// The controller.
    pub controller: Controller,
    /// Faults switched on.
    pub faults: Faults,
    plant: Plant,
    scaling: Scaling,
    lower: [f64; AXES],
    upper: [f64; AXES],
    home: [f64; AXES],
    home_band: [f64; AXES],
    /// Per axis, the flag bits wired active low (`[axes]`).
    inverted: [u32; AXES],
    brakes: bool,
    held: [Option<f64>; AXES],
    frozen_count: [Option<i64>; AXES],
    /// Noise added to every current before the ADC (`[plant.current_noise]`).
    current_noise: Option<GaussianNoise>,
    lockstep: bool,
    dt: f64,
    hcm: HcmConfig,
    /// Machine time at which the plant's clock reads 0.
    plant_origin: f64,
    plant_record: Option<Vec<PlantRecord>>,
    /// A restart due at the end of this servo cycle (count since power-on).
    scheduled_restart: Option<(u64, PlantOptions)>,
    /// Faults due at the end of a servo cycle (`SIM FAULT AT n …`).
    scheduled_faults: Vec<(u64, FaultCommand)>,
    /// A scheduled `CLOSE` fired: every connection closes, the one whose
    /// `SIM STEP` ran the cycle included (taken by the server).
    scheduled_close: bool,
    /// The Turbo task model's background (realtime timing with
    /// `timing.model = "turbo"`; `None`: ideal tasks).
    background: Option<Background>,
    /// Realtime Turbo timing: how long a GETMEM reads, per 32-bit word (µs),
    /// if it may straddle a servo update (`dpram.getmem_straddles`).
    straddle_word_us: Option<f64>,
    /// GETMEM replies served straddling a servo update.
    pub straddled_reads: u64,
}

impl Machine {
    /// A machine powered on with `config`; `lockstep` allows `SIM STEP`.
    pub fn new(config: &SimConfig, lockstep: bool) -> Self {
        let hcm = &config.hcm;
        let file = &config.file;
        let mut options = PlantOptions::from_config(hcm);
        options.disturbance_on_at = file.plant.disturbance_on_at;
        options.deviation_on_at = file.plant.deviation_on_at;
        options.friction_always_on = file.plant.friction_always_on;
        options.hard_stops = file.plant.hard_stops;
        options.d2_reading = file.plant.d2_reading;
        if let Some(d) = file.plant.deviation {
            options.deviation = d;
        }
        let mut plant = Plant::new(hcm, options);
        let q0 = Vector::<AXES>::from_column_slice(&file.plant.initial_position);
        let mut state = *plant.state();
        state.q = q0;
        plant.set_state(state);
        let mut controller = Controller::new();
        controller.identity = file.identity.clone();
        let turbo = !lockstep && file.timing.model == TaskModel::Turbo;
        controller.turbo_tasks = turbo;
        if let Some(hz) = config.servo_hz() {
            controller.core.ivars[10] = (8_388_608.0 / (hz / 1000.0)).round();
        }
        if let Some(i8) = file.timing.i8 {
            controller.core.ivars[8] = f64::from(i8);
        }
        // The DPRAM the firmware found at power-on: I24 its base (0: none),
        // I4904 bits 16-23 the UBUS ICs, Y:$3F its end (Memory::with_dpram).
        let dpram = file.dpram.layout();
        controller.core.mem = Memory::with_dpram(dpram);
        controller.core.ivars[24] = dpram.map_or(0.0, |d| f64::from(d.base));
        controller.core.ivars[4904] = dpram
            .and_then(|d| d.i4904_bit())
            .map_or(0.0, |bit| f64::from(1u32 << bit));
        controller.save();
        let dt = controller.servo_period();
        let scaling = Scaling::from_config(hcm);
        let mut machine = Self {
            controller,
            faults: Faults::from_config(&file.faults),
            plant,
            scaling,
            lower: hcm.limits.lower,
            upper: hcm.limits.upper,
            home: file.axes.home_position,
            home_band: file.axes.home_band,
            inverted: std::array::from_fn(|k| {
                let mut bits = 0;
                if file.axes.limit_active_low.contains(&(k + 1)) {
                    bits |= flag::PLUS_LIMIT | flag::MINUS_LIMIT;
                }
                if file.axes.amp_fault_active_low.contains(&(k + 1)) {
                    bits |= flag::FAULT;
                }
                bits
            }),
            brakes: file.plant.brakes,
            held: file.plant.initial_position.map(Some),
            frozen_count: [None; AXES],
            current_noise: file
                .plant
                .current_noise
                .map(|n| GaussianNoise::new(n.sigma, n.seed)),
            lockstep,
            dt,
            hcm: hcm.clone(),
            plant_origin: 0.0,
            plant_record: None,
            scheduled_restart: None,
            scheduled_faults: Vec::new(),
            scheduled_close: false,
            background: turbo.then(|| Background::new(file.timing.turbo.clone())),
            straddle_word_us: (turbo && file.dpram.getmem_straddles)
                .then_some(file.dpram.getmem_word_us),
            straddled_reads: 0,
        };
        machine.update_registers();
        for n in 1..=AXES {
            let counter = machine.controller.core.mem.encoder(n);
            machine.controller.motors[n - 1].reset(counter);
        }
        machine.controller.update_status_words();
        machine
    }

    /// The servo period (s).
    pub fn servo_period(&self) -> f64 {
        self.dt
    }

    /// Simulated time since power-on (s).
    pub fn time(&self) -> f64 {
        self.controller.cycles() as f64 * self.dt
    }

    /// Whether time advances only on `SIM STEP`.
    pub fn is_lockstep(&self) -> bool {
        self.lockstep
    }

    /// The true plant.
    pub fn plant(&self) -> &Plant {
        &self.plant
    }

    /// The conversions between the registers' counts and the plant's units.
    pub fn scaling(&self) -> &Scaling {
        &self.scaling
    }

    /// The plant's clock (s): machine time since the last restart.
    pub fn plant_time(&self) -> f64 {
        self.time() - self.plant_origin
    }

    /// Replaces the true plant by a fresh one with `options` in the current
    /// state (positions, velocities, currents), its clock starting at 0 now:
    /// the disturbances' and the deviation's switch-on times and the phase
    /// of the sinusoidal disturbances count from this moment.
    /// A plant record being kept starts afresh with the restart.
    pub fn restart_plant(&mut self, options: PlantOptions) {
        let state = *self.plant.state();
        self.plant = Plant::new(&self.hcm, options);
        self.plant.set_state(state);
        self.plant_origin = self.time();
        if let Some(record) = self.plant_record.as_mut() {
            record.clear();
        }
        self.push_plant_record();
    }

    /// Replaces the ADC current noise (`None`: none), its stream starting
    /// anew from its seed.
    pub fn set_current_noise(&mut self, noise: Option<GaussianNoise>) {
        self.current_noise = noise;
    }

    /// [`Machine::restart_plant`] at the end of servo cycle `cycle` (counted
    /// from power-on, as `SIM CYCLES`), so that the feedback read after that
    /// cycle is the restarted plant's state at its time 0 (replaces an
    /// earlier schedule; a cycle already past never comes).
    pub fn schedule_plant_restart(&mut self, cycle: u64, options: PlantOptions) {
        self.scheduled_restart = Some((cycle, options));
    }

    /// Starts (`true`, discarding any earlier record) or stops recording
    /// the plant after every servo cycle.
    pub fn record_plant(&mut self, on: bool) {
        self.plant_record = on.then(Vec::new);
        self.push_plant_record();
    }

    /// The plant record so far; recording continues into an empty record.
    pub fn take_plant_record(&mut self) -> Vec<PlantRecord> {
        self.plant_record
            .as_mut()
            .map(std::mem::take)
            .unwrap_or_default()
    }

    fn push_plant_record(&mut self) {
        let t = self.plant_time();
        let Some(record) = self.plant_record.as_mut() else {
            return;
        };
        let s = self.plant.state();
        let d = self.plant.applied_disturbances();
        record.push(PlantRecord {
            t,
            servo_cycle: self.controller.cycles(),
            q: s.q.into(),
            qd: s.qd.into(),
            i: s.i.into(),
            u: d.u_applied.into(),
            d1: d.d1_lumped.into(),
            d2: d.d2_lumped.into(),
        });
    }

    /// The motor voltages the amplifiers deliver now (V).
    pub fn motor_voltages(&self) -> [f64; AXES] {
        let mem = &self.controller.core.mem;
        std::array::from_fn(|k| {
            let n = k + 1;
            if mem.amp_enable(n) && !self.faults.amp_fault[k] {
                self.scaling.axes[k].motor_volts_of_dac(mem.dac(n))
            } else {
                0.0
            }
        })
    }

    /// One servo period: plant, registers, controller (the DPRAM words it
    /// changes keep their old values for a GETMEM that straddles it).
    pub fn servo_cycle(&mut self) {
        self.controller.core.mem.begin_update();
        self.servo_update();
        self.controller.core.mem.end_update();
    }

    /// What a GETMEM of `len` bytes at byte `offset` answers. It straddles
    /// the last servo cycle's DPRAM update (its first words read before
    /// it) when a `SIM FAULT TEAR` is pending, or in realtime Turbo timing
    /// when that update came `since_update_us` ago, less than the read
    /// takes (`dpram.getmem_word_us` per word).
    pub fn get_mem(&mut self, offset: usize, len: usize, since_update_us: Option<f64>) -> Vec<u8> {
        let mem = &self.controller.core.mem;
        let words = len.div_ceil(4);
        let mut straddle = None;
        if mem.updated_dpram() {
            if self.faults.tear > 0 {
                self.faults.tear -= 1;
                straddle = Some(4 * (words / 2));
            } else if let (Some(w), Some(since)) = (self.straddle_word_us, since_update_us) {
                let read_us = words as f64 * w;
                if since < read_us && w > 0.0 {
                    let before = ((read_us - since) / w).floor() as usize;
                    straddle = (before > 0).then_some(4 * before.min(words));
                }
            }
        }
        if straddle.is_some() {
            self.straddled_reads += 1;
        }
        self.controller.core.mem.get_mem(offset, len, straddle)
    }

    fn servo_update(&mut self) {
        let u = self.motor_voltages();
        let t = self.plant_time();
        self.plant.advance(&u, t, self.dt);
        let mut state = *self.plant.state();
        let mut changed = false;
        let mem = &self.controller.core.mem;
        for k in 0..AXES {
            let driven = mem.amp_enable(k + 1) && !self.faults.amp_fault[k];
            if driven {
                self.held[k] = None;
                continue;
            }
            state.i[k] = 0.0;
            if self.brakes {
                let q = *self.held[k].get_or_insert(state.q[k]);
                state.q[k] = q;
                state.qd[k] = 0.0;
            }
            changed = true;
        }
        if changed {
            self.plant.set_state(state);
        }
        if !self.scheduled_faults.is_empty() {
            self.fire_scheduled_faults(self.controller.cycles() + 1);
        }
        self.update_registers();
        let cycle = self.controller.cycles();
        // The controller takes the PLC 0 scans to miss one by one.
        self.controller.skip_plc0 = self.faults.skip_plc0;
        self.controller.servo_cycle();
        self.faults.skip_plc0 = self.controller.skip_plc0;
        if self.background.is_some() {
            self.run_background(cycle);
        }
        self.push_plant_record();
        if let Some((cycle, options)) = self.scheduled_restart {
            if self.controller.cycles() == cycle {
                self.scheduled_restart = None;
                self.restart_plant(options);
            }
        }
    }

    /// The Turbo task model's background, if it is on.
    pub fn background(&self) -> Option<&Background> {
        self.background.as_ref()
    }

    /// Turbo tasks: what servo cycle `cycle` leaves to the background, then
    /// the background PLC scans that fit (none while a host line holds it).
    fn run_background(&mut self, cycle: u64) {
        let rti = self.controller.is_rti(cycle);
        let plc0 = self.controller.plc0_ran;
        let period_us = self.dt * 1e6;
        let Some(bg) = self.background.as_mut() else {
            return;
        };
        let c = &bg.costs;
        let mut foreground = c.servo_task_us;
        if rti {
            foreground += c.rti_task_us + plc0 as f64 * c.plc_statement_us;
        }
        let available = (period_us - foreground).max(0.0) * (1.0 - c.background_load);
        bg.credit_us += available;
        if bg.host_busy {
            return;
        }
        let mut scanned = 0;
        while scanned < crate::plc::PLC_COUNT {
            let bg = self.background.as_mut().expect("checked above");
            let first = bg.next_plc;
            let next = (0..crate::plc::PLC_COUNT - 1)
                .map(|k| 1 + (first - 1 + k) % (crate::plc::PLC_COUNT - 1))
                .find_map(|n| self.controller.background_plc_len(n).map(|len| (n, len)));
            let bg = self.background.as_mut().expect("checked above");
            let Some((n, len)) = next else {
                // Idle: background time is not banked.
                bg.credit_us = bg.credit_us.min(available);
                return;
            };
            let cost = bg.costs.housekeeping_us + len as f64 * bg.costs.plc_statement_us;
            if bg.credit_us < cost {
                return;
            }
            bg.credit_us -= cost;
            bg.next_plc = if n + 1 < crate::plc::PLC_COUNT {
                n + 1
            } else {
                1
            };
            bg.plc_scans += 1;
            self.controller.scan_background_plc(n);
            scanned += 1;
        }
    }

    /// Turbo tasks: a host line takes the background (`true`) or gives it
    /// back; PLC 1–31 scans wait while it is held.
    pub fn hold_background(&mut self, held: bool) {
        if let Some(bg) = self.background.as_mut() {
            bg.host_busy = held;
        }
    }

    /// Turbo tasks: spend `cost_us` of background time if that much has
    /// accrued (`false`: the caller must let the next servo cycle run
    /// first). Always `true` with ideal tasks.
    pub fn take_background(&mut self, cost_us: f64) -> bool {
        match self.background.as_mut() {
            None => true,
            Some(bg) if bg.credit_us >= cost_us => {
                bg.credit_us -= cost_us;
                true
            }
            Some(_) => false,
        }
    }

    /// Schedules `command` for servo cycle `cycle` (counted from power-on,
    /// as `SIM CYCLES`; applied before that cycle updates the registers):
    /// the registers read after that cycle show it, and a link fault takes
    /// the reply of the request whose `SIM STEP` ran that cycle (or, in
    /// realtime timing, the next reply). Refused for a cycle already run.
    pub fn schedule_fault(&mut self, cycle: u64, command: FaultCommand) -> Result<(), u64> {
        let now = self.controller.cycles();
        if cycle <= now {
            return Err(now);
        }
        self.scheduled_faults.push((cycle, command));
        Ok(())
    }

    /// Applies the faults scheduled for servo cycle `now` or before.
    fn fire_scheduled_faults(&mut self, now: u64) {
        let mut k = 0;
        while k < self.scheduled_faults.len() {
            if self.scheduled_faults[k].0 <= now {
                let (_, command) = self.scheduled_faults.remove(k);
                tracing::info!(cycle = now, ?command, "scheduled fault");
                self.apply_fault(&command);
                if command == FaultCommand::Close {
                    self.scheduled_close = true;
                }
            } else {
                k += 1;
            }
        }
    }

    /// Applies a fault command; `RESTART` restarts the controller.
    fn apply_fault(&mut self, command: &FaultCommand) {
        if *command == FaultCommand::Restart {
            tracing::info!(cycle = self.controller.cycles(), "controller restart");
            self.controller.reset();
        }
        self.faults.apply(command);
    }

    /// Whether a scheduled `CLOSE` fired since the last call (the server
    /// then closes every connection, the stepping one included).
    pub fn take_scheduled_close(&mut self) -> bool {
        std::mem::take(&mut self.scheduled_close)
    }

    /// Show the plant's state in the servo IC registers.
    fn update_registers(&mut self) {
        let state = self.plant.state();
        let q: [f64; AXES] = state.q.into();
        let mut i: [f64; AXES] = state.i.into();
        if let Some(noise) = &mut self.current_noise {
            for current in &mut i {
                *current += noise.sample();
            }
        }
        let counts = self.scaling.encoder_counts(&q);
        let adc = self.scaling.adc_counts(&i);
        let mem = &mut self.controller.core.mem;
        for k in 0..AXES {
            let n = k + 1;
            let count = if self.faults.frozen_encoder[k] {
                *self.frozen_count[k].get_or_insert(counts[k])
            } else {
                self.frozen_count[k] = None;
                counts[k]
            };
            mem.set_encoder(n, count);
            mem.set_adc(n, adc[k]);
            let mut inputs = 0;
            if q[k] >= self.upper[k] || self.faults.plus_limit[k] {
                inputs |= flag::PLUS_LIMIT;
            }
            if q[k] <= self.lower[k] || self.faults.minus_limit[k] {
                inputs |= flag::MINUS_LIMIT;
            }
            if (q[k] - self.home[k]).abs() <= self.home_band[k] {
                inputs |= flag::HOME;
            }
            if self.faults.amp_fault[k] {
                inputs |= flag::FAULT;
            }
            // The wiring: an active-low input reads 0 while active.
            let inputs = inputs ^ self.inverted[k];
            let all = flag::PLUS_LIMIT | flag::MINUS_LIMIT | flag::HOME | flag::FAULT;
            mem.set_flags(n, all, false);
            mem.set_flags(n, inputs, true);
        }
    }

    /// Run `n` servo cycles.
    pub fn step(&mut self, n: u64) {
        for _ in 0..n {
            self.servo_cycle();
        }
    }
}

/// A machine whose host lines pay for their background time (the Turbo
/// task model): before a line and before each of its commands it spends
/// the cost from the background, and while that has not accrued it lets
/// `advance` run the next servo cycle (the server: at its wall-clock
/// deadline). So a long line spans servo cycles, and each command reads
/// the machine as it is when the command runs.
pub struct Paced<'a, F: FnMut(&mut Machine)> {
    /// The machine.
    pub machine: &'a mut Machine,
    /// Runs at least one servo cycle.
    pub advance: F,
    /// When the Ethernet processor stops waiting for the reply
    /// (`timing.turbo.response_wait_us` after the request came): the bytes
    /// produced by then are what its short packet holds.
    pub response_due: Option<Instant>,
    /// The reply bytes produced when `response_due` passed, if the line
    /// was still running then.
    pub cut: Option<usize>,
    produced: usize,
}

impl<'a, F: FnMut(&mut Machine)> Paced<'a, F> {
    /// Paces host lines on `machine`, `advance` running servo cycles;
    /// `response_due` as the field says (`None`: the reply is never cut).
    pub fn new(machine: &'a mut Machine, advance: F, response_due: Option<Instant>) -> Self {
        Self {
            machine,
            advance,
            response_due,
            cut: None,
            produced: 0,
        }
    }

    fn wait(&mut self, cost_us: f64) {
        loop {
            if self.cut.is_none() && self.response_due.is_some_and(|due| Instant::now() >= due) {
                self.cut = Some(self.produced);
            }
            if self.machine.take_background(cost_us) {
                return;
            }
            let before = self.machine.controller.cycles();
            (self.advance)(self.machine);
            if self.machine.controller.cycles() == before {
                tracing::warn!("no servo cycle ran while a host line waited: not charged");
                return;
            }
        }
    }
}

impl<F: FnMut(&mut Machine)> Target for Paced<'_, F> {
    fn controller(&mut self) -> &mut Controller {
        &mut self.machine.controller
    }

    fn sim_command(&mut self, c: &mut Cursor<'_>, reply: &mut Reply<'_>) -> Result<(), PmacError> {
        self.machine.sim_command(c, reply)
    }

    fn before_line(&mut self) {
        let cost = self
            .machine
            .background
            .as_ref()
            .map_or(0.0, |b| b.costs.line_us);
        self.wait(cost);
    }

    fn before_command(&mut self, produced: usize) {
        self.produced = produced;
        let cost = self
            .machine
            .background
            .as_ref()
            .map_or(0.0, |b| b.costs.command_us);
        self.wait(cost);
    }
}

impl Target for Machine {
    fn controller(&mut self) -> &mut Controller {
        &mut self.controller
    }

    /// `SIM STEP n` (lockstep only), `SIM TIME`, `SIM CYCLES`,
    /// `SIM STATE axis` (true q, q̇, i), `SIM FAULT …`, `SIM FAULT AT n …`.
    fn sim_command(&mut self, c: &mut Cursor<'_>, reply: &mut Reply<'_>) -> Result<(), PmacError> {
        let at = c.offset();
        if c.eat_word("STEP") {
            let n = c.integer("a cycle count")?;
            if n > MAX_STEP {
                return Err(PmacError::new(
                    crate::error::ERR_DATA,
                    at,
                    format!("SIM STEP {n}: at most {MAX_STEP} cycles per command"),
                ));
            }
            if !self.lockstep {
                return Err(PmacError::new(
                    ERR_RUNNING,
                    at,
                    "SIM STEP needs --timing lockstep: the servo clock runs on wall time",
                ));
            }
            self.step(u64::from(n));
        } else if c.eat_word("TIME") {
            reply.number(self.time());
        } else if c.eat_word("CYCLES") {
            reply.line(&self.controller.cycles().to_string());
        } else if c.eat_word("STATE") {
            let axis_at = c.offset();
            let n = c.integer("an axis number")? as usize;
            if !(1..=AXES).contains(&n) {
                return Err(PmacError::new(
                    crate::error::ERR_DATA,
                    axis_at,
                    format!("axis {n} does not exist (1-{AXES})"),
                ));
            }
            let s = self.plant.state();
            for v in [s.q[n - 1], s.qd[n - 1], s.i[n - 1]] {
                reply.line(&format!("{v:e}"));
            }
        } else if c.eat_word("FAULT") {
            if c.eat_word("AT") {
                let cycle_at = c.offset();
                let cycle = u64::from(c.integer("a servo cycle")?);
                let command = FaultCommand::parse(c)?;
                self.schedule_fault(cycle, command).map_err(|now| {
                    PmacError::new(
                        crate::error::ERR_DATA,
                        cycle_at,
                        format!("servo cycle {cycle} has been run (now {now})"),
                    )
                })?;
            } else {
                let command = FaultCommand::parse(c)?;
                self.apply_fault(&command);
            }
        } else {
            return Err(c.error("expected STEP, TIME, CYCLES, STATE or FAULT after SIM"));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::command::{execute, Session};

    fn machine() -> (Machine, Session) {
        let mut m = Machine::new(&SimConfig::default(), true);
        let mut s = Session::new(&mut m.controller);
        execute(&mut m, &mut s, "I3=2 I6=1");
        (m, s)
    }

    #[test]
    fn a_scheduled_restart_restores_the_saved_controller() {
        let (mut m, mut s) = machine();
        execute(
            &mut m,
            &mut s,
            "P1008=77 OPEN PLC 1 CLEAR P1=P1+1 CLOSE I5=2 ENABLE PLC 1 SIM STEP 10",
        );
        let x0 = |m: &Machine| m.controller.core.mem.read(crate::memory::Space::X, 0);
        assert_eq!(x0(&m), 10);
        execute(&mut m, &mut s, "SIM FAULT AT 15 RESTART SIM STEP 10");
        // Applied before cycle 15 runs: cycles 15..=20 counted since.
        assert_eq!(x0(&m), 6, "counts again from the restart at cycle 15");
        // I3 and I5 are back at their defaults too (1: PLC 0 only).
        assert_eq!(
            execute(&mut m, &mut s, "I3=2 P1008 P1 I5"),
            "0\r0\r1\r\u{6}"
        );
        assert_eq!(m.controller.cycles(), 20, "simulated time runs on");
        execute(&mut m, &mut s, "SIM FAULT RESTART");
        assert_eq!(x0(&m), 0);
    }

    #[test]
    fn a_disabled_axis_does_not_move() {
        let (mut m, mut s) = machine();
        execute(&mut m, &mut s, "SIM STEP 100");
        assert_eq!(m.plant().state().q, Vector::<AXES>::zeros());
    }

    #[test]
    fn open_loop_output_moves_the_travel_axis_forward() {
        let (mut m, mut s) = machine();
        assert_eq!(execute(&mut m, &mut s, "#7O20 SIM STEP 500"), "\u{6}");
        let q = m.plant().state().q[6];
        assert!(q > 0.0, "{q}");
        let p: f64 = execute(&mut m, &mut s, "#7P")
            .trim_end_matches(['\r', '\u{6}'])
            .parse()
            .unwrap();
        let expected = (q * m.scaling().axes[6].counts_per_unit).round();
        assert!((p - expected).abs() <= 1.0, "{p} vs {expected}");
        let i: [f64; AXES] = m.plant().state().i.into();
        assert_eq!(m.controller.core.mem.adc(7), m.scaling().adc_counts(&i)[6]);
    }

    /// `[plant] current_noise`: the ADC reads the true current plus seeded
    /// noise of the configured σ, the same stream for the same seed.
    #[test]
    fn current_noise_reaches_the_adc_reproducibly() {
        let adc_run = |noise: Option<(f64, u64)>| {
            let (mut m, mut s) = machine();
            m.set_current_noise(noise.map(|(sigma, seed)| GaussianNoise::new(sigma, seed)));
            let mut errors = Vec::new();
            for _ in 0..400 {
                execute(&mut m, &mut s, "#7O20 SIM STEP 1");
                let i: [f64; AXES] = m.plant().state().i.into();
                let exact = m.scaling().adc_counts(&i)[6];
                let read = m.controller.core.mem.adc(7);
                errors.push(
                    f64::from(i32::from(read) - i32::from(exact))
                        * m.scaling().axes[6].amps_per_count(),
                );
            }
            errors
        };
        assert!(adc_run(None).iter().all(|e| *e == 0.0));
        let (a, b) = (adc_run(Some((0.05, 9))), adc_run(Some((0.05, 9))));
        assert_eq!(a, b);
        let sd = (a.iter().map(|e| e * e).sum::<f64>() / a.len() as f64).sqrt();
        assert!((0.035..0.065).contains(&sd), "σ read {sd} A");
        assert_ne!(a, adc_run(Some((0.05, 10))));
    }

    #[test]
    fn limit_switch_and_faults_show_in_flags() {
        let (mut m, mut s) = machine();
        execute(
            &mut m,
            &mut s,
            "SIM FAULT LIMIT 2 MINUS SIM FAULT AMP 3 SIM STEP 1",
        );
        let mem = &m.controller.core.mem;
        assert_ne!(mem.flags(2) & flag::MINUS_LIMIT, 0);
        assert_ne!(mem.flags(3) & flag::FAULT, 0);
        assert_ne!(
            mem.flags(1) & flag::HOME,
            0,
            "axis 1 starts on its home switch"
        );
        execute(&mut m, &mut s, "SIM FAULT CLEAR SIM STEP 1");
        let mem = &m.controller.core.mem;
        assert_eq!(mem.flags(2) & flag::MINUS_LIMIT, 0);
        assert_eq!(mem.flags(3) & flag::FAULT, 0);
    }

    #[test]
    fn frozen_encoder_holds_its_count() {
        let (mut m, mut s) = machine();
        execute(&mut m, &mut s, "#8O30 SIM STEP 50 SIM FAULT ENCODER 8");
        execute(&mut m, &mut s, "SIM STEP 1");
        let frozen = m.controller.core.mem.encoder(8);
        execute(&mut m, &mut s, "SIM STEP 200");
        assert_eq!(m.controller.core.mem.encoder(8), frozen);
        execute(&mut m, &mut s, "SIM FAULT ENCODER 8 OFF SIM STEP 1");
        assert_ne!(m.controller.core.mem.encoder(8), frozen);
    }

    /// `#nJ/` holds a slider against gravity and the disturbances once its
    /// derivative gain is raised; on the travel axis (6.95 M counts/m) the
    /// factory gains cannot hold the 2 V disturbance within Ixx11 (2000
    /// counts = 0.29 mm) and the fatal following error kills the motor.
    #[test]
    fn closed_loop_holds_or_trips_the_fatal_following_error() {
        let (mut m, mut s) = machine();
        let r = execute(&mut m, &mut s, "I131=12800 #1J/ SIM STEP 4000 #1F #1?");
        let lines: Vec<&str> = r.trim_end_matches('\u{6}').split('\r').collect();
        let fe: f64 = lines[0].parse().unwrap();
        assert!(fe.abs() < 1000.0, "{r:?}");
        assert_eq!(
            lines[1], "882000000000",
            "closed loop, amplifier on, not yet in position"
        );
        let r = execute(&mut m, &mut s, "#7J/ SIM STEP 4000 #7?");
        assert_eq!(r, "842000000004\r\u{6}", "killed on fatal following error");
        assert!(!m.controller.core.mem.amp_enable(7));
    }

    #[test]
    fn a_restarted_plant_counts_its_clock_from_the_restart_and_is_recorded() {
        let (mut m, mut s) = machine();
        let hcm = HcmConfig::shipped();
        let mut options = PlantOptions::from_config(&hcm);
        options.disturbance_on_at = f64::INFINITY;
        m.restart_plant(options);
        execute(&mut m, &mut s, "SIM STEP 10");
        assert!((m.plant_time() - m.time()).abs() < 1e-12);
        m.record_plant(true);
        execute(&mut m, &mut s, "SIM STEP 2");
        assert_eq!(m.take_plant_record().len(), 3);
        // The paper's 2 V sinusoid from the restart on, at the end of
        // servo cycle 15.
        m.schedule_plant_restart(15, PlantOptions::from_config(&hcm));
        execute(&mut m, &mut s, "SIM STEP 2");
        let before = m.take_plant_record();
        assert_eq!(before.len(), 2, "cycles 13 and 14 on the old plant");
        assert!(before[1].d2[0].abs() < 1e-9, "{:?}", before[1]);
        execute(&mut m, &mut s, "SIM STEP 4");
        assert!((m.plant_time() - 3.0 * m.servo_period()).abs() < 1e-12);
        let record = m.take_plant_record();
        // The restart's entry at time 0, then one per cycle.
        assert_eq!(record.len(), 4);
        let dt = m.servo_period();
        for (k, r) in record.iter().enumerate() {
            assert!((r.t - k as f64 * dt).abs() < 1e-12, "{r:?}");
            assert_eq!(r.servo_cycle, 15 + k as u64);
        }
        // Disabled amplifiers: d2 is the voltage disturbance as the nominal
        // model sees it through the deviated inductance.
        let d2 = record[3].d2[0];
        assert!((1.6..2.3).contains(&d2), "{d2}");
        assert!(m.take_plant_record().is_empty());
    }

    /// A realtime machine with the Turbo task model (the default), its
    /// servo cycles run by hand instead of by the wall clock.
    fn turbo(adjust: impl FnOnce(&mut SimConfig)) -> (Machine, Session) {
        let mut config = SimConfig::default();
        adjust(&mut config);
        let mut m = Machine::new(&config, false);
        let mut s = Session::new(&mut m.controller);
        execute(&mut m, &mut s, "I3=2 I6=1");
        (m, s)
    }

    fn paced(m: &mut Machine, s: &mut Session, text: &str) -> String {
        m.hold_background(true);
        let reply = execute(
            &mut Paced::new(&mut *m, |m: &mut Machine| m.servo_cycle(), None),
            s,
            text,
        );
        m.hold_background(false);
        reply
    }

    #[test]
    fn a_getmem_straddles_the_update_it_overlaps_in_turbo_timing() {
        // 26 words at 0.2 µs: the read is exposed to an update that
        // completed less than 5.2 µs before it was served.
        let (mut m, mut s) = turbo(|_| {});
        execute(
            &mut m,
            &mut s,
            "M10->DP:$060450 M11->DP:$060451 OPEN PLC 0 CLEAR P1=P1+1 M10=P1 M11=P1 CLOSE I5=3 ENABLE PLC 0",
        );
        // Up to the RTI that runs PLC 0 for the second time.
        while m.controller.core.pvars[1] < 2.0 {
            m.servo_cycle();
        }
        let offset = 4 * 0x450;
        let words = |b: &[u8]| -> (i32, i32) {
            let w = |i: usize| i32::from_le_bytes(b[4 * i..4 * i + 4].try_into().unwrap());
            (w(0), w(1))
        };
        // Long after the update: the block as the update left it.
        assert_eq!(words(&m.get_mem(offset, 104, Some(100.0))), (2, 2));
        // 1.1 µs after it: the first five words (1 µs) were read before it.
        assert_eq!(words(&m.get_mem(offset, 104, Some(4.1))), (1, 1));
        assert_eq!(words(&m.get_mem(offset, 8, Some(0.1))), (1, 2));
        assert_eq!(m.straddled_reads, 2);
        // A servo cycle that runs no PLC 0 leaves nothing to straddle.
        m.servo_cycle();
        assert_eq!(m.controller.plc0_ran, 0);
        assert_eq!(words(&m.get_mem(offset, 8, Some(0.1))), (2, 2));
        // Off by configuration: never straddled.
        let (mut m, _) = turbo(|c| c.file.dpram.getmem_straddles = false);
        m.servo_cycle();
        assert_eq!(m.get_mem(offset, 8, Some(0.0)).len(), 8);
        assert_eq!(m.straddled_reads, 0);
    }

    #[test]
    fn turbo_tasks_run_plc0_at_the_rti_and_plc1_in_background_time() {
        let (mut m, mut s) = turbo(|_| {});
        let r = execute(
            &mut m,
            &mut s,
            "OPEN PLC 0 CLEAR P1=P1+1 CLOSE OPEN PLC 1 CLEAR P2=P2+1 CLOSE I5=3 ENABLE PLC 0,1",
        );
        assert_eq!(r, "\u{6}");
        m.step(9);
        assert_eq!(
            execute(&mut m, &mut s, "P1"),
            "3\r\u{6}",
            "I8=2: every 3rd cycle"
        );
        execute(&mut m, &mut s, "I8=0 P1=0 P2=0");
        m.step(100);
        let scans = m.background().unwrap().plc_scans;
        let p2: u64 = execute(&mut m, &mut s, "P2")
            .trim_end_matches(['\r', '\u{6}'])
            .parse()
            .unwrap();
        assert_eq!(execute(&mut m, &mut s, "P1"), "100\r\u{6}");
        // 442.7 µs − 35 servo − 12 RTI ≈ 396 µs a cycle, 22 µs a scan.
        assert!((1700..=1900).contains(&p2), "{p2}");
        assert!(scans >= p2, "{scans} {p2}");
        // Half the background taken by other work: about half the scans.
        let (mut m, mut s) = turbo(|c| c.file.timing.turbo.background_load = 0.5);
        execute(
            &mut m,
            &mut s,
            "OPEN PLC 1 CLEAR P2=P2+1 CLOSE I5=3 ENABLE PLC 1",
        );
        m.step(100);
        let half: u64 = execute(&mut m, &mut s, "P2")
            .trim_end_matches(['\r', '\u{6}'])
            .parse()
            .unwrap();
        assert!((850..=950).contains(&half), "{half}");
    }

    /// A long line spans servo cycles: 200 commands at 8 µs after 60 µs
    /// for the line are 1676 µs of background time, about four cycles;
    /// each read shows the machine when it ran.
    #[test]
    fn a_long_line_spans_servo_cycles_and_reads_true_to_when_it_ran() {
        let (mut m, mut s) = turbo(|_| {});
        let filler = " P1".repeat(200);
        let r = paced(&mut m, &mut s, &format!("SIM CYCLES{filler} SIM CYCLES"));
        let lines: Vec<u64> = r
            .trim_end_matches('\u{6}')
            .split('\r')
            .filter(|l| *l != "0")
            .filter(|l| !l.is_empty())
            .map(|l| l.parse().unwrap())
            .collect();
        let spanned = lines[1] - lines[0];
        assert!((4..=5).contains(&spanned), "{lines:?}");
        // The travel axis moving open loop: the two reads of one line differ.
        paced(&mut m, &mut s, "#7O30");
        m.step(200);
        let r = paced(&mut m, &mut s, &format!("#7P{filler} #7P"));
        let p: Vec<f64> = r
            .trim_end_matches('\u{6}')
            .split('\r')
            .filter(|l| !l.is_empty())
            .map(|l| l.parse().unwrap())
            .collect();
        assert!(p[201] > p[0], "{} then {}", p[0], p[201]);
        // Ideal tasks (and lockstep): the whole line at one instant.
        let (mut m, mut s) = turbo(|c| c.file.timing.model = crate::config::TaskModel::Ideal);
        let r = paced(&mut m, &mut s, &format!("SIM CYCLES{filler} SIM CYCLES"));
        assert!(r.starts_with("0\r") && r.ends_with("0\r0\r\u{6}"), "{r:?}");
    }

    #[test]
    fn step_is_refused_in_realtime() {
        let mut m = Machine::new(&SimConfig::default(), false);
        let mut s = Session::new(&mut m.controller);
        execute(&mut m, &mut s, "I3=2");
        assert_eq!(execute(&mut m, &mut s, "SIM STEP 1"), "\u{7}ERR001\r");
        assert_eq!(execute(&mut m, &mut s, "SIM CYCLES"), "0\r\u{6}");
    }

    #[test]
    fn sim_state_reports_the_true_plant() {
        let (mut m, mut s) = machine();
        let r = execute(&mut m, &mut s, "SIM STATE 1 SIM TIME");
        assert_eq!(r, "0e0\r0e0\r0e0\r0\r\u{6}");
        assert_eq!(execute(&mut m, &mut s, "SIM STATE 9"), "\u{7}ERR003\r");
        assert_eq!(execute(&mut m, &mut s, "SIM STEP 1000001"), "\u{7}ERR003\r");
    }
}
