//! The cycle's clocks: the slot of the deadline grid a cycle woke in, whole
//! periods between two slots, and the time the controller's state stands
//! at (the request slot of the reading it last stepped on).

use std::time::Duration;

use crate::rt::CycleContext;

/// The slot of the loop's deadline grid a cycle woke in: its deadline, plus
/// the whole periods it woke late. A wake-up late by less than a period
/// stays in its deadline's slot (jitter is not time between samples); a
/// loop held off 20.3 ms in its sleep at 1 kHz wakes 20 slots on, and the
/// runner's next deadline (it skips the missed periods) is the slot after.
pub fn grid_slot(ctx: &CycleContext) -> Duration {
    let late = ctx.now.saturating_sub(ctx.deadline);
    let whole = late.as_nanos() / ctx.period.as_nanos().max(1);
    ctx.deadline + ctx.period * u32::try_from(whole).unwrap_or(u32::MAX)
}

/// `gap` in whole control periods, rounded to the nearest and at least one
/// (the gap between two grid slots is a whole number already).
pub fn whole_periods(gap: Duration, period: Duration) -> u32 {
    let period = period.as_nanos().max(1);
    let n = (gap.as_nanos() + period / 2) / period;
    u32::try_from(n).unwrap_or(u32::MAX).max(1)
}

/// The time the controller's state stands at: the grid slot of the request
/// of the reading it last stepped on, plus a period for each cycle stepped
/// without a fresh one. Empty until the first reading after a reset.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SampleClock(Option<Duration>);

impl SampleClock {
    /// Whole periods from the last reading to this cycle's (`fresh`: its
    /// request's grid slot), by the slots their requests went out in: more than one
    /// after the loop was held off, wherever in the cycle that happened;
    /// one for a cycle without a fresh reading (as a late reply's cycle
    /// always was). Moves the clock on by as much.
    pub fn advance(&mut self, fresh: Option<Duration>, period: Duration) -> u32 {
        let n = match (self.0, fresh) {
            (Some(clock), Some(read_after)) => {
                whole_periods(read_after.saturating_sub(clock), period)
            }
            _ => 1,
        };
        self.0 = match self.0 {
            Some(clock) => Some(clock + period * n),
            None => fresh,
        };
        n
    }
}

#[cfg(test)]
mod tests {
    use std::time::Instant;

    use super::*;

    #[test]
    fn a_late_wake_stays_in_its_deadlines_slot_a_held_off_one_moves_on() {
        let us = Duration::from_micros;
        let ctx = |deadline: u64, now: u64| CycleContext {
            cycle: 0,
            deadline: us(deadline),
            now: us(now),
            period: us(1000),
            overrun_streak: 0,
            woke: Instant::now(),
            lockstep: false,
        };
        assert_eq!(grid_slot(&ctx(5_300, 5_300)), us(5_300));
        assert_eq!(grid_slot(&ctx(5_300, 6_290)), us(5_300));
        // Held off 20.3 ms in the sleep: 20 slots on; the runner's next
        // deadline is 21 periods after this one's.
        assert_eq!(grid_slot(&ctx(5_300, 25_600)), us(25_300));
        assert_eq!(whole_periods(us(26_300) - us(25_300), us(1000)), 1);
    }

    #[test]
    fn the_sample_clock_counts_the_periods_between_the_readings_requests() {
        let ms = Duration::from_millis;
        let t = ms(1);
        let mut clock = SampleClock::default();
        // On time, with wake-up jitter under half a period.
        assert_eq!(clock.advance(Some(ms(100)), t), 1);
        assert_eq!(clock.advance(Some(ms(101) + t / 3), t), 1);
        assert_eq!(clock.advance(Some(ms(102)), t), 1);
        // Held off 20 ms before the next request: 21 periods.
        assert_eq!(clock.advance(Some(ms(123)), t), 21);
        // A late reply: a cycle on the previous reading, then the late one
        // (its request went out a period after the last), then on time.
        assert_eq!(clock.advance(None, t), 1);
        assert_eq!(clock.advance(Some(ms(124)), t), 1);
        assert_eq!(clock.advance(Some(ms(126)), t), 1);
        assert_eq!(clock.advance(Some(ms(127)), t), 1);
        assert_eq!(whole_periods(ms(0), t), 1);
        assert_eq!(whole_periods(ms(30) + t / 2, t), 31);
    }
}
