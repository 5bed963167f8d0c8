//! The cycle's read step: the exchange with the UMAC (sending the outputs
//! queued by the last write step), and its result as this cycle's reading
//! in axis units, with the window in which it was taken. Link events found
//! here (up, lost) go to the safety machine as events; the check itself is
//! the update step's.

use std::time::{Duration, Instant};

use super::clock::{grid_slot, whole_periods};
use super::interface::{Ack, Measured};
use super::GatewayCycle;
use crate::config::AXES;
use crate::link::{CycleOutcome, LinkCycle, LinkOutputs, LinkPort, RawProgress};
use crate::rt::CycleContext;
use crate::safety::{Event, FaultCause, Feedback, State};
use hcm_model::Scaling;

/// The link to the UMAC, as the read and write steps share it.
pub(super) struct LinkSide {
    pub(super) port: LinkPort,
    pub(super) link: Option<Box<LinkCycle>>,
    /// How long an exchange may wait for its reply.
    pub(super) exchange_deadline: Duration,
    /// Consecutive missed exchanges after which the link is out of step.
    pub(super) missed_limit: u32,
    pub(super) losses: u64,
    /// DPRAM samples not fed on, of the links lost so far: (stale, torn).
    pub(super) unfed_before: (u64, u64),
    /// Feedback has been read on the present link.
    pub(super) fed_since_up: bool,
    /// The outputs for the next exchange (the write step's).
    pub(super) outputs: LinkOutputs,
    /// The last exchange answered carried outputs all off (DAC 0,
    /// amplifiers off) to the controller.
    pub(super) written_off: bool,
    /// Whether the UMAC's watchdog PLC is seen scanning.
    pub(super) alive: AliveWatch,
    /// Where the re-arm of the UMAC watchdog's latch stands.
    pub(super) rearm: Rearm,
    /// The latest fresh reading showed the UMAC watchdog's latch set.
    pub(super) umac_tripped: bool,
    /// The `reset` call answered once the re-arm is confirmed (its id and
    /// the state before it).
    pub(super) rearm_ack: Option<(u64, State)>,
}

/// The re-arm of the UMAC watchdog's latch (`Slots::rearm`), sent only
/// on the way from an operator `reset`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Rearm {
    /// A latch read set is a fault.
    Armed,
    /// `reset` was accepted: the next exchange slot sends the re-arm.
    Pending,
    /// The re-arm was answered; until a reading shows the latch clear (in
    /// dpram mode PLC 0 copies it into the block at its next scan) a set
    /// latch is the old one, and `enable` is refused. Counts the fresh
    /// readings that still showed it set.
    Confirming(u32),
}

/// Fresh readings after the re-arm that may still show the old latch (a
/// DPRAM block written before PLC 0's next scan); one more is a latch that
/// did not clear, and a fault.
const REARM_READINGS: u32 = 100;

/// The watchdog PLC's scan counter across fresh readings: how many in a
/// row showed it unchanged, and the limit of that while powered.
pub(super) struct AliveWatch {
    last: Option<u32>,
    pub(super) stale: u32,
    pub(super) limit: u32,
}

impl AliveWatch {
    /// `limit` fresh readings in a row without a scan latch the fault.
    pub(super) fn new(limit: u32) -> Self {
        Self {
            last: None,
            stale: 0,
            limit,
        }
    }

    fn observe(&mut self, scans: u32) {
        if self.last == Some(scans) {
            self.stale = self.stale.saturating_add(1);
        } else {
            self.stale = 0;
        }
        self.last = Some(scans);
    }

    fn reset(&mut self) {
        self.last = None;
        self.stale = 0;
    }
}

/// The read step's state: the latest reading and its timing.
pub(super) struct Reading {
    /// Encoder counts to axis units, per axis.
    pub(super) scaling: Scaling,
    pub(super) unwrap: EncoderUnwrap,
    /// The latest reading, as the controller sees it.
    pub(super) measured: Measured,
    /// The latest reading, as the safety check sees it.
    pub(super) feedback: Feedback,
    /// This cycle's reading is fresh.
    pub(super) fresh: bool,
    /// The link missed its limit of exchanges in this cycle: it is dropped
    /// once the check has latched the fault.
    pub(super) out_of_step: bool,
    /// When the cyclic request in flight was sent (cycle clock).
    request_sent: Duration,
    /// The grid slot of that request ([`grid_slot`]), and of the request
    /// whose reading is the latest.
    request_slot: Duration,
    pub(super) reading_slot: Duration,
    /// The grid slot the previous cycle woke in.
    last_wake: Option<Duration>,
}

impl Reading {
    pub(super) fn new(scaling: Scaling) -> Self {
        Self {
            scaling,
            unwrap: EncoderUnwrap::default(),
            measured: Measured::default(),
            feedback: Feedback::default(),
            fresh: false,
            out_of_step: false,
            request_sent: Duration::ZERO,
            request_slot: Duration::ZERO,
            reading_slot: Duration::ZERO,
            last_wake: None,
        }
    }
}

impl GatewayCycle {
    /// Exchanges with the UMAC and takes this cycle's reading.
    pub(super) fn read(&mut self, ctx: &CycleContext) {
        let reading = &mut self.reading;
        reading.fresh = false;
        reading.out_of_step = false;
        reading.feedback.overrun_streak = ctx.overrun_streak;
        let slot = grid_slot(ctx);
        // Whole periods since the previous cycle's: 1, or more after the
        // loop was held off.
        let periods_since = reading.last_wake.map_or(1, |last| {
            whole_periods(slot.saturating_sub(last), ctx.period)
        });
        reading.last_wake = Some(slot);
        if let Some(link) = self.link.link.as_mut() {
            // Periods the loop was held off: in lockstep the plant runs
            // them in this exchange with the last outputs held.
            link.skip_periods(u64::from(periods_since - 1));
        }
        if self.link.link.is_none() {
            if let Some(mut link) = self.link.port.take() {
                let restarted = link.take_restarted();
                self.link.link = Some(link);
                self.link.fed_since_up = false;
                self.link.alive.reset();
                self.reading.unwrap.reset();
                let _ = self.control.safety.handle(Event::LinkUp, ctx.now);
                if let Some(sign) = restarted {
                    // Found by the set-up: the link fault that came first
                    // was its symptom.
                    self.control
                        .safety
                        .latch_root_cause(FaultCause::UmacRestarted { sign }, ctx.now);
                }
            } else {
                self.reading.feedback.missed_cycles = 0;
                return;
            }
        }
        // The re-arm after `reset`, then a raw command, take this cycle's
        // slot (only while idle: the outputs are zero and the feedback is
        // not needed for control).
        if self.rearm_step(ctx) || self.raw_step(ctx) {
            return;
        }
        // Woken after a stall longer than `safety.loop_stall_limit_ms` with
        // the amplifiers on: the check latches `loop_stalled`, and the
        // outputs held from before the stall are not sent again (the UMAC's
        // watchdog may have cut them meanwhile).
        if self.control.safety.stalled_at(ctx.now) {
            self.link.outputs = LinkOutputs::default();
        }
        let Some(link) = self.link.link.as_mut() else {
            return;
        };
        let reading = &mut self.reading;
        // A new request goes out now unless the last one is still in
        // flight: its reading is taken no earlier than it was sent.
        if link.missed() == 0 {
            reading.request_sent = ctx.now;
            reading.request_slot = grid_slot(ctx);
        }
        let began = Instant::now();
        let deadline = began + self.link.exchange_deadline;
        match link.exchange(&self.link.outputs, deadline) {
            Ok(CycleOutcome::Fresh(raw)) => {
                reading.fresh = true;
                self.link.written_off = self.link.outputs == LinkOutputs::default();
                reading.feedback.read_after = reading.request_sent;
                // On the cycle's clock: from its wake, not from the
                // exchange's start (a hold-off in between would otherwise
                // shrink the window the reading is judged in).
                reading.feedback.read_by = ctx.clock_now();
                // A reply more than a period after its request: the host
                // was held off in between, and the reading is taken to be
                // as late as the reply, the slot of its arrival (the
                // longer interval; docs/notes.md, "Late replies"). In
                // lockstep the reply's wall time is no plant time.
                let late = reading
                    .feedback
                    .read_by
                    .saturating_sub(reading.request_sent);
                reading.reading_slot = if late > ctx.period && !link.is_lockstep() {
                    let slot = late.as_nanos() / ctx.period.as_nanos().max(1);
                    reading.request_slot + ctx.period * u32::try_from(slot).unwrap_or(u32::MAX)
                } else {
                    reading.request_slot
                };
                let counts = reading.unwrap.update(&raw.encoder);
                reading.measured.position = reading.scaling.positions(&counts);
                reading.measured.adc = raw.adc;
                reading.feedback.position = reading.measured.position;
                reading.feedback.limit_plus = raw.limit_plus();
                reading.feedback.limit_minus = raw.limit_minus();
                reading.feedback.amp_fault = raw.amp_fault();
                reading.feedback.missed_cycles = 0;
                self.link.fed_since_up = true;
                self.link.alive.observe(raw.scans);
                self.link.umac_tripped = raw.tripped;
                match (self.link.rearm, raw.tripped) {
                    // The UMAC cut the drives on its own and holds them
                    // off: whatever the daemon thinks, they are off.
                    (Rearm::Armed, true) => self
                        .control
                        .safety
                        .latch_feedback_fault(FaultCause::UmacWatchdogTripped, ctx.now),
                    (Rearm::Confirming(_), false) => self.rearm_done(ctx),
                    (Rearm::Confirming(n), true) if n >= REARM_READINGS => {
                        self.rearm_done(ctx);
                        self.control
                            .safety
                            .latch_feedback_fault(FaultCause::UmacWatchdogTripped, ctx.now);
                    }
                    (Rearm::Confirming(n), true) => self.link.rearm = Rearm::Confirming(n + 1),
                    // Before the re-arm went out: the old latch.
                    (Rearm::Pending, true) | (Rearm::Armed | Rearm::Pending, false) => {}
                }
                // Powered (or just enabled) with a watchdog that does not
                // scan: nothing would cut the outputs if the host died.
                if self.control.safety.powered() && self.link.alive.stale >= self.link.alive.limit {
                    self.control.safety.latch_feedback_fault(
                        FaultCause::WatchdogNotRunning {
                            cycles: self.link.alive.stale,
                            limit: self.link.alive.limit,
                        },
                        ctx.now,
                    );
                }
            }
            Ok(CycleOutcome::Missed { consecutive }) => {
                reading.feedback.missed_cycles = consecutive;
                // Out of step: the check latches the missed-cycle fault
                // first, then the write step drops the link.
                reading.out_of_step = consecutive >= self.link.missed_limit;
            }
            Ok(CycleOutcome::Restarted(sign)) => {
                // Nothing in the reply is the controller the link set up:
                // no reading, a fault, and the set-up again.
                reading.feedback.missed_cycles = 0;
                self.control
                    .safety
                    .latch_feedback_fault(FaultCause::UmacRestarted { sign }, ctx.now);
                self.lose_link(ctx);
            }
            Ok(CycleOutcome::Bad { axis, field, value }) => {
                // The exchange answered, but what it says cannot be
                // trusted: no reading this cycle, and a fault.
                reading.feedback.missed_cycles = 0;
                self.control
                    .safety
                    .latch_feedback_fault(FaultCause::BadFeedback { axis, field, value }, ctx.now);
            }
            Err(_) => self.lose_link(ctx),
        }
    }

    /// Sends the re-arm of the UMAC watchdog's latch in this cycle's slot
    /// when `reset` asked for it (and no raw command is under way); returns
    /// whether it took the slot.
    fn rearm_step(&mut self, ctx: &CycleContext) -> bool {
        if self.link.rearm != Rearm::Pending || self.raw.is_some() {
            return false;
        }
        let Some(link) = self.link.link.as_mut() else {
            return false;
        };
        let deadline = Instant::now() + self.link.exchange_deadline;
        match link.rearm(deadline) {
            Ok(RawProgress::Pending) => {}
            Ok(RawProgress::Done(reply)) if reply.ok => self.link.rearm = Rearm::Confirming(0),
            // Refused or lost: the set-up runs again, and `reset` after it
            // sends the re-arm again.
            Ok(RawProgress::Done(_)) | Err(_) => self.lose_link(ctx),
        }
        true
    }

    /// The re-arm is over (confirmed, or given up with the link): the
    /// latch counts again, and the `reset` waiting for it is answered.
    fn rearm_done(&mut self, ctx: &CycleContext) {
        self.link.rearm = Rearm::Armed;
        if let Some((id, before)) = self.link.rearm_ack.take() {
            let state = self.control.safety.state();
            self.ack(Ack {
                id,
                cycle: ctx.cycle,
                before,
                result: Ok(state),
                pmac: None,
            });
        }
    }

    /// Gives the link back to the supervisor (it reconnects), zeroes the
    /// outputs, and tells the safety machine.
    pub(super) fn lose_link(&mut self, ctx: &CycleContext) {
        let now = ctx.now;
        if self.link.rearm != Rearm::Armed {
            // The new link's set-up leaves the latch as it was: the next
            // `reset` re-arms it. The one waiting is answered now.
            self.rearm_done(ctx);
        }
        if let Some(link) = self.link.link.take() {
            let (stale, torn) = link.unfed_samples();
            self.link.unfed_before.0 += stale;
            self.link.unfed_before.1 += torn;
            self.link.port.give_back(link);
        }
        self.link.losses += 1;
        self.link.fed_since_up = false;
        self.link.outputs = LinkOutputs::default();
        let _ = self.control.safety.handle(Event::LinkDown, now);
        self.reading.unwrap.reset();
    }
}

/// 24-bit encoder counters to continuous counts.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct EncoderUnwrap {
    /// The unwrapped counts of the last reading.
    total: Option<[i64; AXES]>,
}

impl EncoderUnwrap {
    /// The unwrapped counts of this reading: the nearest to the last one
    /// ([`Scaling::unwrap_24`]); the first reading is taken as it stands.
    pub fn update(&mut self, raw: &[i32; AXES]) -> [i64; AXES] {
        let total = match self.total {
            Some(last) => std::array::from_fn(|axis| Scaling::unwrap_24(last[axis], raw[axis])),
            None => std::array::from_fn(|axis| i64::from(Scaling::wrap_24(i64::from(raw[axis])))),
        };
        self.total = Some(total);
        total
    }
    pub fn reset(&mut self) {
        *self = Self::default();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn encoder_unwrap_follows_the_24_bit_wrap_both_ways() {
        let mut u = EncoderUnwrap::default();
        let top = (1 << 23) - 1; // largest positive 24-bit count
        let mut raw = [0i32; AXES];
        raw[0] = top - 10;
        raw[1] = -(1 << 23) + 5;
        assert_eq!(u.update(&raw)[0], i64::from(top - 10));
        // Axis 1 counts up through the wrap, axis 2 down through it.
        raw[0] = -(1 << 23) + 9; // top + 20 after wrapping
        raw[1] = top - 4; // -(1 << 23) - 10 after wrapping
        let total = u.update(&raw);
        assert_eq!(total[0], i64::from(top) + 10);
        assert_eq!(total[1], -(1 << 23) + 5 - 10);
        u.reset();
        assert_eq!(u.update(&[7; AXES]), [7; AXES]);
    }
}
