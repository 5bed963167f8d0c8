//! The UMAC-side heartbeat watchdog: a PLC downloaded at link set-up that
//! zeroes every DAC and amplifier enable once the host's heartbeat
//! P-variable has not changed for [`TRIP_SERVO_CYCLES`] servo cycles. It
//! covers a daemon that dies (SIGKILL, a crash) or a link that stalls: the
//! host cannot stop anything then, the controller can. The cyclic exchange
//! writes a new heartbeat value every cycle.

use super::mvars::AxisVars;

/// The P-variable the host bumps every cycle.
pub const HEARTBEAT: &str = "P1000";
/// The PLC program number.
pub const PLC: u8 = 1;
/// Servo cycles without a new heartbeat before the outputs are zeroed
/// (100 cycles = 44 ms at the UMAC's default 2.26 kHz).
pub const TRIP_SERVO_CYCLES: u32 = 100;

/// The online commands that download and start the watchdog (P1001 holds
/// the last heartbeat seen, P1002 the servo cycles since it changed).
pub fn program(vars: &[AxisVars]) -> Vec<String> {
    let mut zero = String::new();
    for v in vars {
        zero.push_str(&format!("{}=0 {}=0 ", v.dac, v.amp_enable));
    }
    vec![
        format!("OPEN PLC {PLC} CLEAR"),
        format!("IF ({HEARTBEAT} = P1001)"),
        "P1002 = P1002 + 1".into(),
        "ELSE".into(),
        format!("P1002 = 0 P1001 = {HEARTBEAT}"),
        "ENDIF".into(),
        format!("IF (P1002 > {TRIP_SERVO_CYCLES})"),
        format!("{zero}P1002 = {}", TRIP_SERVO_CYCLES + 1),
        "ENDIF".into(),
        "CLOSE".into(),
        // Background PLCs run only with I5 bit 1 set.
        format!("I5=3 ENABLE PLC {PLC}"),
    ]
}
