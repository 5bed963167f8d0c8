//! Lockstep pacing of sim-umac's servo clock: at link set-up the gateway
//! checks that the controller runs `SIM STEP` (sim-umac in lockstep timing;
//! a real UMAC, or sim-umac on its wall clock, refuses it) and reads its
//! servo period from I10; each cyclic exchange then advances the servo clock
//! by the whole number of servo cycles that keeps the simulated time of the
//! k-th exchange at k control periods, rounded to the nearest servo cycle.
//!
//! The servo rate (2258.65 Hz at the default I10 = 3713992) is not a multiple
//! of the control rate, so the count alternates (2, 2, 3, … at 1 kHz); it is
//! computed in exact integer arithmetic from I10 and the control period in
//! nanoseconds, so the error never accumulates (at most half a servo period
//! at any exchange) and two runs step identically. Periods the loop skips
//! (it was held off; [`ServoSteps::skip`]) are run by the next exchange, the
//! outputs held meanwhile as a UMAC holds its DACs, so the plant's time
//! stays the loop's.
//!
//! A link fault in lockstep (sim-umac's `SIM FAULT DELAY`/`DROP`) is played
//! in simulated time: the step runs, but its reply is `SIM PENDING`
//! ([`is_pending`]) until the delay has passed in servo cycles (never, for
//! a dropped reply). The link counts each such cycle as missed, exactly as
//! a reply past its deadline in realtime, and keeps stepping with
//! `SIM STEP n` alone (no new outputs, no heartbeat: as in realtime, no
//! request is sent while one is in flight) until the late reply comes or
//! `umac.missed_cycle_limit` drops the link. No wall-clock wait decides it;
//! the exchange deadline in lockstep is only a backstop for a dead peer.

use std::time::Duration;

use pmac_protocol::ascii::{BatchError, CommandLine};
use pmac_protocol::text::{TextReply, SIM_PENDING};

use super::conn::Connection;
use super::LinkError;

/// I10 is the servo period in units of 1/8388608 ms.
const I10_PER_MS: u128 = 8_388_608;
const NS_PER_MS: u128 = 1_000_000;

/// Which pacing the cyclic exchange runs under.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Pacing {
    /// The controller's servo clock runs on its own (a real UMAC, or
    /// sim-umac in realtime timing).
    Realtime {
        /// The control period (dpram mode's set-up compares the RTI with it).
        period: Duration,
    },
    /// Each exchange advances sim-umac's servo clock by one control period
    /// (`rt.timing = "lockstep"`).
    Lockstep {
        /// The control period.
        period: Duration,
    },
}

/// The servo cycles each lockstep exchange runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ServoSteps {
    /// Control period × 8388608 (ns).
    num: u128,
    /// I10 × 10⁶.
    den: u128,
    /// Control periods since the first exchange (exchanges and skips).
    periods: u64,
    stepped: u64,
}

impl ServoSteps {
    /// For a controller with servo period `i10` (I10 units) and the
    /// control period `period`; `None` when either is zero.
    pub fn new(i10: u32, period: Duration) -> Option<Self> {
        let ns = period.as_nanos();
        (i10 > 0 && ns > 0).then_some(Self {
            num: ns * I10_PER_MS,
            den: u128::from(i10) * NS_PER_MS,
            periods: 0,
            stepped: 0,
        })
    }

    /// Servo cycles per control cycle, on average (e.g. 2.2587 at 1 kHz).
    pub fn ratio(&self) -> f64 {
        self.num as f64 / self.den as f64
    }

    /// Control periods that pass without an exchange (the loop skipped
    /// them): the next exchange runs their servo cycles as well.
    pub fn skip(&mut self, periods: u64) {
        self.periods = self.periods.saturating_add(periods);
    }

    /// The servo cycles the next exchange must run: round(k·r) − round(j·r)
    /// for an exchange k control periods after the start whose previous one
    /// was at j, r = control period / servo period.
    pub fn next_count(&mut self) -> u32 {
        self.periods = self.periods.saturating_add(1);
        self.step_to_periods()
    }

    /// The servo cycles of the periods skipped since the last exchange
    /// ([`skip`](Self::skip)), taken out of the next exchange's count so
    /// that they can run before its outputs are written (0 when none).
    pub fn take_skipped(&mut self) -> u32 {
        self.step_to_periods()
    }

    /// Steps the servo cycles up to `periods` control periods.
    fn step_to_periods(&mut self) -> u32 {
        let k = u128::from(self.periods);
        let target = (2 * k * self.num + self.den) / (2 * self.den);
        let target = u64::try_from(target).unwrap_or(u64::MAX);
        let n = target.saturating_sub(self.stepped);
        self.stepped = target;
        u32::try_from(n).unwrap_or(u32::MAX)
    }

    /// Servo cycles run so far through this link.
    pub fn stepped(&self) -> u64 {
        self.stepped
    }
}

/// Appends `SIM STEP n` with the servo cycles of the next control period.
pub(crate) fn push_step(
    line: &mut CommandLine<'_>,
    steps: &mut ServoSteps,
) -> Result<(), LinkError> {
    push_count(line, steps.next_count())
}

/// Appends `SIM STEP n` with the servo cycles of the control periods the
/// loop skipped since the last exchange, if any (nothing otherwise).
pub(crate) fn push_skipped(
    line: &mut CommandLine<'_>,
    steps: &mut ServoSteps,
) -> Result<(), LinkError> {
    match steps.take_skipped() {
        0 => Ok(()),
        n => push_count(line, n),
    }
}

fn push_count(line: &mut CommandLine<'_>, n: u32) -> Result<(), LinkError> {
    let batch = |e: BatchError| LinkError::Protocol(e.to_string());
    let mut digits = [0u8; 10];
    line.command("SIM").map_err(batch)?;
    line.command("STEP").map_err(batch)?;
    line.command(super::cyclic::decimal(n, &mut digits))
        .map_err(batch)
}

/// Whether a step's reply is sim-umac's `SIM PENDING`: the exchange's
/// reply is late (a link fault in simulated time), this cycle is missed.
pub fn is_pending(text: &TextReply<'_>) -> bool {
    let mut lines = text.lines();
    text.error().is_none() && lines.next() == Some(SIM_PENDING.as_bytes()) && lines.next().is_none()
}

/// Refuses lockstep against a controller that cannot step its clock, and
/// takes its servo period `i10` ([`read_i10`]). `SIM STEP 0` is a no-op for
/// sim-umac in lockstep timing; sim-umac in realtime timing answers ERR001,
/// a real UMAC ERR003. (`SIM CYCLES` on the same line: a set-up line, not
/// an exchange, which sim-umac's lockstep link faults spare.)
pub fn check(
    conn: &mut Connection,
    period: Duration,
    i10: u32,
    timeout: Duration,
) -> Result<ServoSteps, LinkError> {
    let refused = |reason: String| LinkError::Lockstep { reason };
    match conn.command("SIM STEP 0 SIM CYCLES", timeout) {
        Ok(_) => {}
        Err(LinkError::Controller { error, .. }) => {
            let why = if error.contains("ERR001") {
                "it is sim-umac with its servo clock on wall time; start it with `--timing lockstep`"
            } else {
                "it does not know the sim-only SIM commands: a real UMAC cannot be stepped"
            };
            return Err(refused(format!(
                "the controller answered `SIM STEP 0` with {error}: {why}"
            )));
        }
        Err(e) => return Err(e),
    }
    ServoSteps::new(i10, period)
        .ok_or_else(|| refused(format!("control period {period:?} cannot be stepped")))
}

/// The controller's servo period I10 (units of 1/8388608 ms), a positive
/// integer.
pub fn read_i10(conn: &mut Connection, timeout: Duration) -> Result<u32, LinkError> {
    conn.query_integer(
        "I10",
        1..=u32::MAX,
        "a servo period (a positive integer)",
        timeout,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_default_servo_clock_averages_exactly_one_control_period() {
        // I10 = 3713992: 2258.65 Hz against a 1 kHz loop.
        let mut s = ServoSteps::new(3_713_992, Duration::from_millis(1)).unwrap();
        let counts: Vec<u32> = (0..8).map(|_| s.next_count()).collect();
        assert_eq!(counts, [2, 3, 2, 2, 2, 3, 2, 2]);
        for _ in 8..1_000_000 {
            s.next_count();
        }
        // 10⁶ control periods = 1000 s = 2 258 650.6… servo cycles.
        let exact: f64 = 1e6 * 8_388_608.0 / 3_713_992.0;
        assert_eq!(s.stepped(), exact.round() as u64);
        assert!((s.ratio() - 2.258_65).abs() < 1e-5);
    }

    #[test]
    fn a_servo_rate_below_the_control_rate_skips_steps() {
        // 5 kHz control against 2.26 kHz servo: some exchanges run no cycle.
        let mut s = ServoSteps::new(3_713_992, Duration::from_micros(200)).unwrap();
        let counts: Vec<u32> = (0..10).map(|_| s.next_count()).collect();
        assert!(counts.contains(&0) && counts.iter().all(|&n| n <= 1));
        assert_eq!(counts.iter().sum::<u32>(), 5); // round(10 × 0.4517)
        assert!(ServoSteps::new(0, Duration::from_millis(1)).is_none());
    }

    #[test]
    fn skipped_periods_are_run_by_the_next_exchange() {
        let period = Duration::from_millis(1);
        let (mut skipping, mut every) = (
            ServoSteps::new(3_713_992, period).unwrap(),
            ServoSteps::new(3_713_992, period).unwrap(),
        );
        for _ in 0..5 {
            skipping.next_count();
        }
        skipping.skip(20);
        let after = skipping.next_count();
        let cycles: u32 = (0..26).map(|_| every.next_count()).sum();
        assert_eq!(skipping.stepped(), u64::from(cycles));
        // 21 periods' worth of servo cycles (2.2587 each) in one exchange.
        assert!((47..=48).contains(&after), "{after}");
    }
}
