//! The controller's real-time interrupt against the control loop: dpram
//! mode's block mover is PLC 0, which a Turbo PMAC runs at the real-time
//! interrupt, every I8 + 1 servo cycles (Turbo PMAC/PMAC2 Software
//! Reference, I8). An RTI slower than the loop leaves some cycles without a
//! new feedback block (stale: a missed cycle) and the others with samples
//! of varying age, and the outputs wait up to an RTI period for the copy.
//! Set-up reads I8 and says so; it writes nothing (I8 is the installation's).

use std::time::Duration;

use super::conn::Connection;
use super::LinkError;

/// I8's largest value (a 24-bit non-negative integer).
const I8_MAX: u32 = 8_388_607;

/// The controller's servo period and real-time interrupt setting.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RtiTiming {
    /// I10: the servo period, in 1/8 388 608 ms.
    pub i10: u32,
    /// I8: the RTI comes every I8 + 1 servo cycles.
    pub i8: u32,
}

/// An RTI slower than the control loop, in dpram mode.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SlowRti {
    pub timing: RtiTiming,
    /// The RTI's rate (Hz).
    pub rti_hz: f64,
    /// The control loop's rate (Hz).
    pub loop_hz: f64,
    /// The largest I8 whose RTI is at least as fast as the loop (`None`:
    /// even every servo cycle is slower than the loop).
    pub largest_i8: Option<u32>,
}

impl RtiTiming {
    /// The servo rate (Hz).
    pub fn servo_hz(&self) -> f64 {
        super::watchdog::I10_PER_MS * 1000.0 / f64::from(self.i10.max(1))
    }

    /// The RTI's rate (Hz).
    pub fn rti_hz(&self) -> f64 {
        self.servo_hz() / (f64::from(self.i8) + 1.0)
    }

    /// `Some` if PLC 0 at this RTI scans less often than once per `period`.
    pub fn slower_than(&self, period: Duration) -> Option<SlowRti> {
        let loop_hz = 1.0 / period.as_secs_f64();
        let rti_hz = self.rti_hz();
        // A hair of tolerance: 1 kHz from I10 = 8 388 608 / 1 and I8 = 0.
        if rti_hz >= loop_hz * (1.0 - 1e-9) {
            return None;
        }
        let cycles = (self.servo_hz() / loop_hz * (1.0 + 1e-9)).floor();
        Some(SlowRti {
            timing: *self,
            rti_hz,
            loop_hz,
            largest_i8: (cycles >= 1.0).then(|| cycles as u32 - 1),
        })
    }
}

impl std::fmt::Display for SlowRti {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let t = &self.timing;
        write!(
            f,
            "PLC 0 moves the DPRAM blocks at the real-time interrupt, every I8 + 1 = {} servo \
             cycles ({:.1} Hz at I10 = {}), slower than the {:.1} Hz loop: some cycles will find \
             no new feedback block (stale, a missed cycle) and the outputs wait up to {:.2} ms \
             for the copy; ",
            u64::from(t.i8) + 1,
            self.rti_hz,
            t.i10,
            self.loop_hz,
            1000.0 / self.rti_hz,
        )?;
        match self.largest_i8 {
            Some(0) => write!(f, "set I8 = 0 on the UMAC"),
            Some(i8) => write!(f, "set I8 ≤ {i8} on the UMAC (0: the freshest samples)"),
            None => write!(
                f,
                "the servo clock itself is slower than the loop (raise it, or lower rt.rate_hz)"
            ),
        }?;
        write!(f, " (docs/operator.md, \"DPRAM cyclic mode\")")
    }
}

/// Reads I8 (the controller's; nothing is written).
pub fn read_i8(conn: &mut Connection, timeout: Duration) -> Result<u32, LinkError> {
    conn.query_integer(
        "I8",
        0..=I8_MAX,
        "a real-time interrupt period (0 to 8388607)",
        timeout,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    const DEFAULT_I10: u32 = 3_713_992;
    const MS: Duration = Duration::from_millis(1);

    #[test]
    fn the_factory_rti_is_slower_than_a_1_khz_loop() {
        let slow = RtiTiming {
            i10: DEFAULT_I10,
            i8: 2,
        }
        .slower_than(MS)
        .expect("752.9 Hz < 1 kHz");
        assert!((slow.rti_hz - 752.88).abs() < 0.01, "{}", slow.rti_hz);
        // 2258.65 Hz: every second servo cycle is 1129 Hz, still ≥ 1 kHz.
        assert_eq!(slow.largest_i8, Some(1));
        let text = slow.to_string();
        assert!(text.contains("every I8 + 1 = 3 servo cycles"), "{text}");
        assert!(text.contains("set I8 ≤ 1 on the UMAC"), "{text}");
    }

    #[test]
    fn an_rti_at_or_above_the_loop_rate_is_fine() {
        for i8 in [0, 1] {
            let t = RtiTiming {
                i10: DEFAULT_I10,
                i8,
            };
            assert_eq!(t.slower_than(MS), None, "I8 = {i8}");
        }
        // Exactly 1 kHz servo, every cycle: equal rates are enough.
        let exact = RtiTiming {
            i10: 8_388_608,
            i8: 0,
        };
        assert_eq!(exact.slower_than(MS), None);
        // At 500 Hz the factory RTI is fast enough.
        let t = RtiTiming {
            i10: DEFAULT_I10,
            i8: 2,
        };
        assert_eq!(t.slower_than(Duration::from_millis(2)), None);
    }

    #[test]
    fn a_servo_clock_slower_than_the_loop_cannot_be_fixed_by_i8() {
        // 500 Hz servo (I10 = 16 777 216) against a 1 kHz loop.
        let slow = RtiTiming {
            i10: 16_777_216,
            i8: 0,
        }
        .slower_than(MS)
        .expect("500 Hz < 1 kHz");
        assert_eq!(slow.largest_i8, None);
        assert!(slow.to_string().contains("servo clock itself"));
    }
}
