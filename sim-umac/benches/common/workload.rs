//! The lockstep speed workload shared by the criterion bench and the
//! `lockstep_rate` example: a 10 kHz simulated UMAC with all eight
//! amplifiers on (host-side DACs through M-variables) and a heartbeat
//! watchdog PLC scanning every cycle.

use sim_umac::command::{execute, Session};
use sim_umac::machine::Machine;
use sim_umac::SimConfig;

/// Motor voltages of the workload's DAC values, for the bare-plant baseline.
pub const BASELINE_VOLTS: [f64; 8] = [0.15, 0.15, 0.15, 0.15, 0.15, 0.15, 6.1, 6.1];

/// The workload machine (servo clock 10 kHz, lockstep).
pub fn machine_10khz() -> (SimConfig, Machine) {
    let mut config = SimConfig::default();
    config.file.timing.servo_hz = Some(10_000.0);
    let mut m = Machine::new(&config, true);
    let mut s = Session::new(&mut m.controller);
    let mut setup = String::from("I3=2 I5=3 M1000->DP:$060450 ");
    for n in 1..=8u32 {
        let base = if n <= 4 {
            0x078200 + 8 * (n - 1)
        } else {
            0x078300 + 8 * (n - 5)
        };
        setup.push_str(&format!(
            "I{n}00=0 M{n}02->Y:${:06X},8,16,S M{n}14->X:${:06X},14 M{n}14=1 M{n}02={} ",
            base + 2,
            base + 5,
            if n <= 6 { 50 } else { 2000 },
        ));
    }
    execute(&mut m, &mut s, &setup);
    let plc = "OPEN PLC 1 CLEAR\rIF (M1000 = P1001)\rP1002 = P1002 + 1\rELSE\r\
               P1002 = 0 P1001 = M1000\rENDIF\rIF (P1002 > 100000000)\r\
               M102=0 M202=0 M302=0 M402=0 M502=0 M602=0 M702=0 M802=0\rENDIF\rCLOSE\r\
               ENABLE PLC 1\r";
    let reply = execute(&mut m, &mut s, plc);
    assert!(!reply.contains('\u{7}'), "{reply:?}");
    (config, m)
}
