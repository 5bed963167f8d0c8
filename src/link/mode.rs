//! The cyclic exchange of whichever mode the link was set up for
//! (`umac.cyclic_mode`): the control loop and the supervisor hold a
//! [`LinkCycle`] and do not care which. Both modes keep the same rules: one
//! request in flight, a per-exchange deadline, a late sequence continued in
//! the next cycle, no allocation per cycle.

use std::time::Instant;

use super::cyclic::{AsciiCycle, CycleOutcome, LinkOutputs, RawProgress};
use super::dpram::DpramCycle;
use super::setup::Session;
use super::LinkError;
use crate::config::{CyclicMode, Timing};

/// Control periods from a sample to the start of the hold of the output
/// computed from it, as the exchange of `mode` under `timing` delivers it:
/// the realtime ASCII exchange sends a cycle's outputs with the next
/// cycle's request (one period, plus the request's transit and the UMAC's
/// next servo tick), dpram posts them in the cycle's own write step (the
/// `SETMEM`'s transit and the PLC's next scan: a fraction of a period,
/// left uncompensated, docs/control.md "State prediction across the output
/// delay"), and in lockstep the plant is stepped with them before the next
/// sample. Measured against sim-umac; unverified on a real UMAC.
pub fn output_delay_periods(mode: CyclicMode, timing: Timing) -> f64 {
    match (timing, mode) {
        (Timing::Lockstep, _) | (Timing::Realtime, CyclicMode::Dpram) => 0.0,
        (Timing::Realtime, CyclicMode::Ascii) => 1.0,
    }
}

/// A set-up link's cyclic exchange.
// Always boxed (built by the supervisor, handed over through a ring): the
// size difference costs nothing, and boxing a variant would add a pointer
// chase per cycle.
#[allow(clippy::large_enum_variant)]
#[derive(Debug)]
pub enum LinkCycle {
    /// One GETRESPONSE per cycle.
    Ascii(AsciiCycle),
    /// SETMEM and GETMEM of fixed DPRAM blocks, moved by PLC 0.
    Dpram(DpramCycle),
}

impl LinkCycle {
    /// The exchange for the mode `session` was set up for.
    pub fn new(session: Session) -> Self {
        match session.mode {
            CyclicMode::Ascii => Self::Ascii(AsciiCycle::new(session)),
            CyclicMode::Dpram => Self::Dpram(DpramCycle::new(session)),
        }
    }

    pub fn mode(&self) -> CyclicMode {
        match self {
            Self::Ascii(_) => CyclicMode::Ascii,
            Self::Dpram(_) => CyclicMode::Dpram,
        }
    }

    /// One cycle: writes `outputs`, reads the feedback, within `deadline`.
    pub fn exchange(
        &mut self,
        outputs: &LinkOutputs,
        deadline: Instant,
    ) -> Result<CycleOutcome, LinkError> {
        match self {
            Self::Ascii(c) => c.exchange(outputs, deadline),
            Self::Dpram(c) => c.exchange(outputs, deadline),
        }
    }

    /// Hands the outputs to the link as soon as they are computed: the dpram
    /// mode sends its SETMEM now (the next exchange takes the reply); the
    /// ascii mode writes them with the next exchange's GETRESPONSE.
    pub fn post(&mut self, outputs: &LinkOutputs) -> Result<(), LinkError> {
        match self {
            Self::Ascii(_) => Ok(()),
            Self::Dpram(c) => c.post(outputs),
        }
    }

    /// The PLC and variable numbers this link uses.
    pub fn slots(&self) -> super::slots::Slots {
        match self {
            Self::Ascii(c) => c.slots(),
            Self::Dpram(c) => c.slots(),
        }
    }

    /// The re-arm of the UMAC watchdog's latch (`Slots::rearm`) in a cycle
    /// of its own, like [`raw`](Self::raw). Allocation-free.
    pub fn rearm(&mut self, deadline: Instant) -> Result<RawProgress, LinkError> {
        let mut line = [0u8; 16];
        let slots = self.slots();
        self.raw(slots.rearm(&mut line), deadline)
    }

    /// A raw command line in a cycle of its own.
    pub fn raw(&mut self, command: &[u8], deadline: Instant) -> Result<RawProgress, LinkError> {
        match self {
            Self::Ascii(c) => c.raw(command, deadline),
            Self::Dpram(c) => c.raw(command, deadline),
        }
    }

    /// Handshakes (I3, I4, I6) the link found changed by another client and
    /// restored while it ran (ascii mode; the dpram mode reads no text).
    pub fn handshake_restores(&self) -> u32 {
        match self {
            Self::Ascii(c) => c.handshake_restores(),
            Self::Dpram(_) => 0,
        }
    }

    /// Consecutive missed cycles so far.
    pub fn missed(&self) -> u32 {
        match self {
            Self::Ascii(c) => c.missed(),
            Self::Dpram(c) => c.missed(),
        }
    }

    /// Control periods the loop skipped (lockstep: the next exchange steps
    /// over them; realtime: nothing to do, the servo clock ran on).
    pub fn skip_periods(&mut self, periods: u64) {
        match self {
            Self::Ascii(c) => c.skip_periods(periods),
            Self::Dpram(c) => c.skip_periods(periods),
        }
    }

    /// Samples not fed on so far: (stale, torn). The dpram mode's blocks
    /// whose sequence number had not changed, or whose two sequence words
    /// differed; the ascii mode reads each sample once and has neither.
    pub fn unfed_samples(&self) -> (u64, u64) {
        match self {
            Self::Ascii(_) => (0, 0),
            Self::Dpram(c) => (c.stale_samples(), c.torn_samples()),
        }
    }

    /// Whether the set-up found the controller restarted since the one
    /// before (answered once).
    pub fn take_restarted(&mut self) -> Option<crate::safety::RestartSign> {
        match self {
            Self::Ascii(c) => c.take_restarted(),
            Self::Dpram(c) => c.take_restarted(),
        }
    }

    /// Whether each exchange steps sim-umac's servo clock.
    pub fn is_lockstep(&self) -> bool {
        match self {
            Self::Ascii(c) => c.is_lockstep(),
            Self::Dpram(c) => c.is_lockstep(),
        }
    }
}
