//! The control loop runner: sleeps to absolute deadlines, takes operator
//! commands at the cycle boundary, runs the plugged-in `Cycle` (exchange,
//! then compute), records timing, publishes a snapshot and telemetry, counts
//! overruns and skips whole periods. Nothing here allocates per cycle.
//!
//! Under a lockstep pacer a cycle that reports itself quiescent (nothing to
//! do until a command or a link arrives) is not run: the loop waits
//! [`LOCKSTEP_IDLE_POLL`] of wall time instead, so simulated time stands
//! still while an operator thinks, and two runs given the same commands
//! run the same cycles. A lockstep loop given a command point
//! ([`LoopRunner::with_command_point`]) waits there the same way until a
//! command arrives, so that command is applied at the same simulated
//! instant in every run.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, OnceLock};
use std::time::Duration;

use super::pacer::{monotonic_now, Pacer};
use super::stats::{TimingStats, TimingSummary};
use super::thread::{self, RtReport, RtSettings};

/// How often a quiescent lockstep loop looks for a command (wall time).
pub const LOCKSTEP_IDLE_POLL: Duration = Duration::from_millis(1);

/// What a cycle knows about its timing.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CycleContext {
    /// Cycle number, from 0.
    pub cycle: u64,
    /// The deadline this cycle woke for.
    pub deadline: Duration,
    /// The time it woke.
    pub now: Duration,
    pub period: Duration,
    /// Consecutive cycles, up to the previous one, that overran.
    pub overrun_streak: u32,
    /// The wall-clock instant that corresponds to `now`: `now` plus the
    /// time elapsed since is "now" on the cycle's clock later in the cycle
    /// ([`CycleContext::clock_now`]), except in lockstep.
    pub woke: std::time::Instant,
    /// The loop is paced in lockstep: its clock moves only between wakes.
    pub lockstep: bool,
}

impl CycleContext {
    /// "Now" on the cycle's clock later in the cycle: `now` plus the wall
    /// time since the wake; in lockstep `now` itself, since the wall time a
    /// cycle's work takes there (a break held, a loaded machine) is no
    /// simulated time.
    pub fn clock_now(&self) -> Duration {
        if self.lockstep {
            self.now
        } else {
            self.now + self.woke.elapsed()
        }
    }
}

/// The work done each cycle: the link exchange and the controller plug in
/// here. Implementations must not allocate or block on locks in these methods.
pub trait Cycle: Send {
    /// An operator command, moved into the loop through an SPSC ring.
    type Command: Send;
    /// A telemetry sample, moved out through an SPSC ring.
    type Sample: Send;
    /// The cycle's part of the published snapshot.
    type Snapshot: Clone + Send;

    /// Applies one command at the cycle boundary, before the exchange.
    fn command(&mut self, command: Self::Command, ctx: &CycleContext);
    /// Writes the previous outputs and reads this cycle's feedback.
    fn exchange(&mut self, ctx: &CycleContext);
    /// Estimates, controls and checks safety; prepares the next outputs.
    fn compute(&mut self, ctx: &CycleContext);
    /// Overwrites `out` with the current state (a reused buffer).
    fn snapshot(&self, ctx: &CycleContext, out: &mut Self::Snapshot);
    /// A telemetry sample, when one is due.
    fn sample(&mut self, ctx: &CycleContext) -> Option<Self::Sample>;
    /// Whether a cycle now would do nothing but let time pass (no command
    /// pending aside). Consulted only under a lockstep pacer; default never.
    fn quiescent(&self) -> bool {
        false
    }
}

/// What the rest of the daemon sees of the loop, through a triple buffer.
#[derive(Debug, Clone, PartialEq)]
pub struct LoopSnapshot<S> {
    pub cycle: u64,
    pub time: Duration,
    pub overrun_streak: u32,
    /// Refreshed every `LoopConfig::summary_every` cycles.
    pub timing: TimingSummary,
    pub state: S,
}

/// Sizes and periods of the loop.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LoopConfig {
    pub period: Duration,
    /// Most commands taken in one cycle (the rest wait for the next).
    pub commands_per_cycle: usize,
    pub command_capacity: usize,
    pub telemetry_capacity: usize,
    /// Cycles between refreshes of the published timing summary.
    pub summary_every: u64,
}

impl LoopConfig {
    pub fn new(period: Duration) -> Self {
        let per_second = (Duration::from_secs(1).as_nanos() / period.as_nanos().max(1)) as u64;
        Self {
            period,
            commands_per_cycle: 8,
            command_capacity: 64,
            telemetry_capacity: 4096,
            summary_every: (per_second / 10).max(1),
        }
    }
}

/// Flags and counters shared with other threads, all atomic.
#[derive(Debug, Default)]
pub struct LoopShared {
    heartbeat: AtomicU64,
    stop: AtomicBool,
    waiting_for_command: AtomicBool,
    report: OnceLock<RtReport>,
}

impl LoopShared {
    /// Completed cycles; the watchdog feeds systemd only while it advances.
    pub fn heartbeat(&self) -> u64 {
        self.heartbeat.load(Ordering::Acquire)
    }
    /// Asks the loop to end after the current cycle.
    pub fn request_stop(&self) {
        self.stop.store(true, Ordering::Release);
    }
    pub fn stop_requested(&self) -> bool {
        self.stop.load(Ordering::Acquire)
    }
    /// A lockstep loop stands at its command point: the next command is
    /// applied at that instant of simulated time.
    pub fn waiting_for_command(&self) -> bool {
        self.waiting_for_command.load(Ordering::Acquire)
    }
    /// The real-time setup's outcome, once the loop thread has applied it.
    pub fn rt_report(&self) -> Option<&RtReport> {
        self.report.get()
    }
}

/// The non-real-time ends of the loop's lock-free channels.
pub struct LoopEnds<C: Cycle> {
    pub commands: rtrb::Producer<C::Command>,
    pub telemetry: rtrb::Consumer<C::Sample>,
    pub snapshot: triple_buffer::Output<LoopSnapshot<C::Snapshot>>,
    pub shared: Arc<LoopShared>,
}

/// What one step did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StepOutcome {
    /// The cycle finished after the next deadline.
    pub overran: bool,
    /// Whole periods skipped to get back on the grid.
    pub skipped: u64,
}

/// Owns the cycle, the pacer and the RT ends of the channels.
pub struct LoopRunner<C: Cycle, P: Pacer> {
    config: LoopConfig,
    cycle: C,
    pacer: P,
    stats: Box<TimingStats>,
    summary: TimingSummary,
    commands: rtrb::Consumer<C::Command>,
    telemetry: rtrb::Producer<C::Sample>,
    snapshot: triple_buffer::Input<LoopSnapshot<C::Snapshot>>,
    shared: Arc<LoopShared>,
    next_deadline: Duration,
    count: u64,
    overrun_streak: u32,
    last_wake: Option<Duration>,
    command_point: Option<Duration>,
}

impl<C: Cycle, P: Pacer> LoopRunner<C, P> {
    /// Builds the runner and its channels; the first deadline is one period
    /// from the pacer's current time. `initial` seeds the snapshot buffers.
    pub fn new(
        config: LoopConfig,
        cycle: C,
        pacer: P,
        initial: C::Snapshot,
    ) -> (Self, LoopEnds<C>) {
        let (cmd_tx, cmd_rx) = rtrb::RingBuffer::new(config.command_capacity.max(1));
        let (tel_tx, tel_rx) = rtrb::RingBuffer::new(config.telemetry_capacity.max(1));
        let seed = LoopSnapshot {
            cycle: 0,
            time: Duration::ZERO,
            overrun_streak: 0,
            timing: TimingSummary::default(),
            state: initial,
        };
        let (snap_in, snap_out) = triple_buffer::triple_buffer(&seed);
        let shared = Arc::new(LoopShared::default());
        let next_deadline = pacer.now() + config.period;
        let runner = Self {
            config,
            cycle,
            pacer,
            stats: TimingStats::boxed(),
            summary: TimingSummary::default(),
            commands: cmd_rx,
            telemetry: tel_tx,
            snapshot: snap_in,
            shared: shared.clone(),
            next_deadline,
            count: 0,
            overrun_streak: 0,
            last_wake: None,
            command_point: None,
        };
        let ends = LoopEnds {
            commands: cmd_tx,
            telemetry: tel_rx,
            snapshot: snap_out,
            shared,
        };
        (runner, ends)
    }

    /// Lockstep only: at the first deadline at or after `at` (loop time)
    /// the loop runs no cycle until a command is waiting, and takes it in
    /// that cycle (once; `None`: never).
    pub fn with_command_point(mut self, at: Option<Duration>) -> Self {
        self.command_point = at;
        self
    }

    /// One whole cycle: sleep to the deadline, commands, exchange, compute,
    /// telemetry, snapshot, heartbeat, next deadline.
    pub fn step(&mut self) -> StepOutcome {
        let deadline = self.next_deadline;
        if self.at_command_point() {
            self.command_point = None;
            self.shared
                .waiting_for_command
                .store(false, Ordering::Release);
        }
        let now = self.pacer.sleep_until(deadline);
        let woke = std::time::Instant::now();
        self.stats
            .wake_latency
            .record(now.saturating_sub(deadline).as_nanos() as u64);
        if let Some(last) = self.last_wake {
            self.stats
                .period
                .record(now.saturating_sub(last).as_nanos() as u64);
        }
        self.last_wake = Some(now);
        let ctx = CycleContext {
            cycle: self.count,
            deadline,
            now,
            period: self.config.period,
            overrun_streak: self.overrun_streak,
            woke,
            lockstep: self.pacer.is_lockstep(),
        };

        for _ in 0..self.config.commands_per_cycle {
            match self.commands.pop() {
                Ok(command) => self.cycle.command(command, &ctx),
                Err(_) => break,
            }
        }
        let t0 = monotonic_now();
        self.cycle.exchange(&ctx);
        let t1 = monotonic_now();
        self.cycle.compute(&ctx);
        let t2 = monotonic_now();
        self.stats.exchange.record((t1 - t0).as_nanos() as u64);
        self.stats.compute.record((t2 - t1).as_nanos() as u64);

        if let Some(sample) = self.cycle.sample(&ctx) {
            if self.telemetry.push(sample).is_err() {
                self.stats.telemetry_dropped += 1;
            }
        }

        // Next deadline on the fixed grid; a late cycle skips whole periods.
        let period = self.config.period;
        let mut next = deadline + period;
        let end = self.pacer.now();
        let mut outcome = StepOutcome {
            overran: false,
            skipped: 0,
        };
        if end >= next {
            let behind = (end - next).as_nanos() / period.as_nanos().max(1);
            let skipped = behind as u64 + 1;
            next += period * skipped as u32;
            self.stats.overruns += 1;
            self.stats.skipped_periods += skipped;
            self.overrun_streak = self.overrun_streak.saturating_add(1);
            outcome = StepOutcome {
                overran: true,
                skipped,
            };
        } else {
            self.overrun_streak = 0;
        }
        self.next_deadline = next;

        if self.count % self.config.summary_every == 0 {
            self.summary = self.stats.summary();
        }
        let buffer = self.snapshot.input_buffer_mut();
        buffer.cycle = self.count;
        buffer.time = now;
        buffer.overrun_streak = self.overrun_streak;
        buffer.timing = self.summary;
        self.cycle.snapshot(&ctx, &mut buffer.state);
        self.snapshot.publish();

        self.count += 1;
        self.shared.heartbeat.fetch_add(1, Ordering::AcqRel);
        outcome
    }

    /// Runs cycles until a stop is requested; returns the cycle.
    pub fn run(mut self) -> C {
        while !self.shared.stop_requested() {
            if self.idle_in_lockstep() {
                if self.at_command_point() {
                    self.shared
                        .waiting_for_command
                        .store(true, Ordering::Release);
                }
                std::thread::sleep(LOCKSTEP_IDLE_POLL);
                // Alive, though no cycle ran: the systemd watchdog goes on.
                self.shared.heartbeat.fetch_add(1, Ordering::AcqRel);
                continue;
            }
            self.step();
        }
        self.cycle
    }

    /// Lockstep with nothing to do: no command waiting, and the cycle
    /// quiescent or the loop at its command point.
    pub fn idle_in_lockstep(&self) -> bool {
        self.pacer.is_lockstep()
            && self.commands.is_empty()
            && (self.cycle.quiescent() || self.at_command_point())
    }

    /// The next deadline is at or past the command point.
    fn at_command_point(&self) -> bool {
        self.command_point
            .is_some_and(|at| self.next_deadline >= at)
    }

    /// Runs the loop in its own thread after the real-time setup.
    pub fn spawn(self, name: &str, settings: RtSettings) -> std::io::Result<LoopThread<C>>
    where
        C: 'static,
        P: 'static,
    {
        let shared = self.shared.clone();
        let handle = std::thread::Builder::new()
            .name(name.to_string())
            .spawn(move || {
                let report = thread::apply(&settings);
                let _ = self.shared.report.set(report);
                self.run()
            })?;
        Ok(LoopThread { handle, shared })
    }

    pub fn cycle(&self) -> &C {
        &self.cycle
    }
    pub fn cycle_mut(&mut self) -> &mut C {
        &mut self.cycle
    }
    pub fn stats(&self) -> &TimingStats {
        &self.stats
    }
    pub fn pacer(&self) -> &P {
        &self.pacer
    }
    /// The deadline the next step will wait for.
    pub fn next_deadline(&self) -> Duration {
        self.next_deadline
    }
    /// Cycles run so far.
    pub fn cycles(&self) -> u64 {
        self.count
    }
}

/// A running loop thread.
pub struct LoopThread<C> {
    handle: std::thread::JoinHandle<C>,
    shared: Arc<LoopShared>,
}

impl<C> LoopThread<C> {
    pub fn shared(&self) -> &Arc<LoopShared> {
        &self.shared
    }
    /// Stops the loop after its current cycle and returns the cycle.
    pub fn stop(self) -> std::thread::Result<C> {
        self.shared.request_stop();
        self.handle.join()
    }
}
