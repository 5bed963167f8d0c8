//! The UMAC-side heartbeat watchdog: PLC statements downloaded at link
//! set-up that zero every DAC and amplifier enable once the host's
//! heartbeat has not changed for `umac.watchdog.trip_ms` of the
//! controller's own time, measured on its servo counter (`X:$000000`, +1
//! every servo cycle, 24 bits), so the trip time is the same whether the
//! statements run at the real-time interrupt (dpram mode, PLC 0) or in
//! background (ascii mode, PLC 1): the scan rate only adds up to one scan
//! interval. It covers a daemon that dies (SIGKILL, a crash) or a link that
//! stalls: the host cannot stop anything then, the controller can. A trip
//! that finds an amplifier enabled **latches** (`PVar::Latch`): the outputs
//! stay zero, whatever heartbeats come later, until the daemon re-arms it
//! (`Slots::rearm`, sent only after an operator `reset`). The cyclic
//! exchange writes a new heartbeat value every cycle: `PVar::Heartbeat` in
//! ascii mode (the watchdog PLC, this module's [`program`]), a DPRAM word
//! in dpram mode (the block mover, built by `link::dpram` around
//! [`statements`]); it reads the latch and the set-up's canary
//! (`PVar::Canary`, which a restarted controller no longer holds). Every
//! number is `link::slots`'.

use super::mvars::AxisVars;
use super::slots::{GlobalM, PVar, Slots};

/// Most scans the counter counts before it wraps to 1.
pub const SCANS_WRAP: u32 = 8_000_000;
/// Largest canary value (1..=this; also the register check's bound).
pub const CANARY_MAX: u32 = 8_000_000;
/// While the drives are powered the watchdog must be seen scanning at
/// least once in this long (realtime; in lockstep every exchange runs at
/// least one servo cycle, so two fresh readings without a scan are the
/// limit), or `watchdog_not_running` latches.
pub const ALIVE_LIMIT_MS: u64 = 20;
/// The servo counter's modulus (24 bits).
const CLOCK_WRAP: u32 = 1 << 24;
/// I10 is the servo period in units of 1/8388608 ms.
pub(crate) const I10_PER_MS: f64 = 8_388_608.0;

/// The watchdog's trip limit on one controller: `trip_ms` converted to
/// whole servo cycles of its servo period (I10, read at set-up).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TripLimit {
    /// Servo cycles without a new heartbeat after which the outputs are
    /// zeroed (the first scan that sees more trips).
    pub servo_cycles: u32,
    /// The servo period (ms).
    pub servo_period_ms: f64,
}

impl TripLimit {
    /// `trip_ms` on a controller whose I10 is `i10`, rounded up to a whole
    /// servo cycle (at least one).
    pub fn new(trip_ms: u64, i10: u32) -> Self {
        let servo_period_ms = f64::from(i10.max(1)) / I10_PER_MS;
        let cycles = (trip_ms as f64 / servo_period_ms).ceil();
        Self {
            servo_cycles: (cycles as u32).clamp(1, CLOCK_WRAP / 2),
            servo_period_ms,
        }
    }

    /// The trip time this limit gives (ms), at most one servo cycle more
    /// than asked for (plus one scan interval of the PLC that measures it).
    pub fn trip_ms(&self) -> f64 {
        f64::from(self.servo_cycles) * self.servo_period_ms
    }
}

/// The definition of the servo counter's M-variable.
pub fn definitions(slots: &Slots) -> Vec<String> {
    vec![format!("{}->X:$000000,0,24,U", slots.m(GlobalM::Clock))]
}

/// The watchdog's PLC statements for a heartbeat held in `heartbeat` and a
/// trip after `limit` (the P-variables by their `PVar` names): `LastSeen`
/// holds the last heartbeat seen and `ChangedAt` the servo counter then;
/// `Since` the servo cycles since (a 24-bit difference, so the counter's
/// wrap does not matter); `Stale` is 1 from the trip until the heartbeat
/// changes again (so a stale heartbeat stays stale however long the
/// counter runs); `Latch` is set by a trip that finds an amplifier enabled
/// (`Enabled` counts them). While stale or latched every output is zeroed,
/// else `while_fresh` runs (the dpram mode's copy of the host's outputs
/// into the registers; nothing in ascii mode).
pub fn statements(
    vars: &[AxisVars],
    slots: &Slots,
    heartbeat: &str,
    limit: TripLimit,
    while_fresh: &[String],
) -> Vec<String> {
    let p = |v| slots.p(v);
    let (seen, at, since, stale, enabled, latch) = (
        p(PVar::LastSeen),
        p(PVar::ChangedAt),
        p(PVar::Since),
        p(PVar::Stale),
        p(PVar::Enabled),
        p(PVar::Latch),
    );
    let clock = slots.m(GlobalM::Clock);
    let mut zero = String::new();
    for v in vars {
        zero.push_str(&format!("{}=0 {}=0 ", v.dac, v.amp_enable));
    }
    let mut sum = format!("{enabled} = 0");
    for v in vars {
        sum.push_str(&format!(" + {}", v.amp_enable));
    }
    let mut lines = vec![
        format!("IF ({heartbeat} != {seen})"),
        format!("{seen} = {heartbeat} {at} = {clock} {stale} = 0"),
        "ENDIF".into(),
        format!("{since} = {clock} - {at}"),
        format!("IF ({since} < 0) {since} = {since} + {CLOCK_WRAP} ENDIF"),
        format!("IF ({since} > {}) {stale} = 1 ENDIF", limit.servo_cycles),
        sum,
        format!("IF ({stale} = 1 AND {enabled} > 0) {latch} = 1 ENDIF"),
        format!("IF ({stale} = 1 OR {latch} = 1)"),
        zero.trim_end().to_string(),
    ];
    if !while_fresh.is_empty() {
        lines.push("ELSE".into());
        lines.extend(while_fresh.iter().cloned());
    }
    lines.push("ENDIF".into());
    lines
}

/// The online commands that download the ascii-mode watchdog into its PLC
/// (`OPEN PLC n CLEAR` … `CLOSE`; the set-up enables it): the signature,
/// the scan counter (wrapping after [`SCANS_WRAP`]; the cyclic exchange
/// reads it, so the daemon sees the watchdog run), the watchdog.
pub fn program(vars: &[AxisVars], slots: &Slots, limit: TripLimit) -> Vec<String> {
    let scans = slots.p(PVar::Scans);
    let mut lines = vec![
        format!("OPEN PLC {} CLEAR", slots.watchdog_plc),
        slots.signature(),
        format!("{scans} = {scans} % {SCANS_WRAP} + 1"),
    ];
    lines.extend(statements(
        vars,
        slots,
        &slots.p(PVar::Heartbeat),
        limit,
        &[],
    ));
    lines.push("CLOSE".into());
    lines
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_trip_limit_is_whole_servo_cycles_of_the_controllers_period() {
        // The UMAC's default I10 = 3713992: 0.44274 ms a servo cycle.
        let l = TripLimit::new(45, 3_713_992);
        assert_eq!(l.servo_cycles, 102);
        assert!((l.trip_ms() - 45.16).abs() < 0.01, "{}", l.trip_ms());
        // Twice the servo rate: twice the cycles, the same time.
        let fast = TripLimit::new(45, 3_713_992 / 2);
        assert_eq!(fast.servo_cycles, 204);
        assert!((fast.trip_ms() - l.trip_ms()).abs() < 0.01);
    }
}
