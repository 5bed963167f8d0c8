//! The DPRAM cyclic mode against sim-umac over loopback TCP (port 0): the
//! set-up checks the DPRAM's presence and base (I24, I4904, Y:$3F) and
//! downloads the M-variables and PLC 0; the blocks sit in user space and
//! touch no firmware area; each cycle's SETMEM reaches the DAC registers
//! and the GETMEM block matches the registers; a stale block (PLC 0 did
//! not scan) and a torn one (the read straddled a scan) are missed
//! samples, counted; a sequence that misses its deadline is continued,
//! never mismatched; the PLC's watchdog zeroes the outputs when the host
//! goes silent for its trip time (on the servo counter), keeps them zero
//! when it returns (the latch), and gives them back only after the re-arm;
//! a cycle allocates nothing; an RTI slower than the loop is reported at
//! set-up (and kept for `status`), never changed.

#[path = "support/counting_alloc.rs"]
mod counting_alloc;

use std::net::SocketAddr;
use std::time::{Duration, Instant};

use hcm_gateway::config::{Config, CyclicMode, DpramConfig};
use hcm_gateway::link::watchdog::TripLimit;
use hcm_gateway::link::{
    establish_paced, Connection, CycleOutcome, LinkCycle, LinkError, LinkOutputs, LinkSupervisor,
    Pacing, RawFeedback,
};
use sim_umac::{SimConfig, SimHandle, TimingMode};

fn sim(mode: TimingMode) -> SimHandle {
    sim_with(mode, |_| {})
}

fn sim_with(mode: TimingMode, adjust: impl FnOnce(&mut SimConfig)) -> SimHandle {
    let mut c = SimConfig::shipped();
    c.file.server.listen = "127.0.0.1:0".parse().unwrap();
    c.file.timing.mode = mode;
    c.file.plant.initial_position = [0.01, -0.02, 0.03, -0.04, 0.5, 0.6, 0.1, 0.2];
    adjust(&mut c);
    sim_umac::spawn(c).unwrap()
}

fn config_for(sim: &SimHandle) -> Config {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("config/hcm-gateway.toml");
    let mut c = Config::load(&path).unwrap();
    c.umac.address = sim.local_addr().to_string();
    c.umac.cyclic_mode = CyclicMode::Dpram;
    c
}

fn link(config: &Config, pacing: Pacing) -> LinkCycle {
    let link = LinkCycle::new(establish_paced(&config.umac, &config.axes, pacing).unwrap());
    assert_eq!(link.mode(), CyclicMode::Dpram);
    link
}

/// A DPRAM link stepping sim-umac's servo clock one control period per
/// exchange.
fn lockstep_link(config: &Config) -> LinkCycle {
    let pacing = Pacing::Lockstep {
        period: config.period(),
    };
    link(config, pacing)
}

/// The next fresh sample. In lockstep every exchange has one; in realtime
/// PLC 0 scans at the RTI (every I8+1 = 3 servo cycles of the Turbo task
/// model), so an exchange sooner than that finds the block stale: the
/// next one 1 ms later is fresh.
fn fresh(link: &mut LinkCycle, out: &LinkOutputs) -> RawFeedback {
    for _ in 0..3 {
        match link
            .exchange(out, Instant::now() + Duration::from_secs(2))
            .unwrap()
        {
            CycleOutcome::Fresh(fb) => return fb,
            CycleOutcome::Missed { .. } if !link.is_lockstep() => {
                std::thread::sleep(Duration::from_millis(1));
            }
            other => panic!("expected feedback, got {other:?}"),
        }
    }
    panic!("no fresh DPRAM sample in three exchanges a millisecond apart")
}

fn exchange(link: &mut LinkCycle, out: &LinkOutputs) -> CycleOutcome {
    link.exchange(out, Instant::now() + Duration::from_secs(2))
        .unwrap()
}

/// A command over a connection of its own.
fn query(addr: SocketAddr, command: &str) -> String {
    let mut conn = Connection::connect(addr, Duration::from_secs(1)).unwrap();
    conn.command(&format!("I3=2 I6=1 {command}"), Duration::from_secs(1))
        .unwrap_or_else(|e| panic!("{command}: {e}"))
}

/// Whether axis 1's DAC register holds 1000 with its amplifier enabled
/// (`true`), or both are zeroed (`false`; anything else panics).
fn axis1_driven(sim: &SimHandle) -> bool {
    match registers(sim) {
        (dacs, enables) if dacs[0] == 1000 && enables[0] => true,
        (dacs, enables) if dacs[0] == 0 && !enables[0] => false,
        other => panic!("axis 1 neither driven nor zeroed: {other:?}"),
    }
}

fn registers(sim: &SimHandle) -> ([i16; 8], [bool; 8]) {
    let m = sim.machine();
    let m = m.lock().unwrap();
    let mem = &m.controller.core.mem;
    (
        std::array::from_fn(|i| mem.dac(i + 1)),
        std::array::from_fn(|i| mem.amp_enable(i + 1)),
    )
}

#[test]
fn the_blocks_carry_outputs_to_the_dacs_and_registers_back_in_lockstep() {
    let sim = sim(TimingMode::Lockstep);
    let config = config_for(&sim);
    let mut link = lockstep_link(&config);
    assert!(link.is_lockstep());
    let plc: String = query(sim.local_addr(), "LIST PLC 0")
        .chars()
        .filter(|c| !c.is_whitespace())
        .collect();
    assert!(plc.contains("M102=M160"), "output copy missing: {plc}");
    assert!(plc.contains("M162=M101"), "feedback copy missing: {plc}");

    let idle = LinkOutputs::default();
    let before = fresh(&mut link, &idle);
    // The block shows what the registers hold (ascii queries of the same).
    let text = query(
        sim.local_addr(),
        "M101 M201 M301 M401 M501 M601 M701 M801 M700 M705",
    );
    let values: Vec<i64> = text.lines().map(|l| l.trim().parse().unwrap()).collect();
    for (axis, (count, value)) in before.encoder.iter().zip(&values).enumerate() {
        assert_eq!(i64::from(*count), *value, "axis {axis}");
    }
    assert_eq!(i64::from(before.flags[6]), values[8]);
    assert_eq!(i64::from(before.adc[6]), values[9]);
    assert_ne!(before.encoder[4], 0, "wheel φ1 stands at 0.5 rad");

    let mut out = LinkOutputs::default();
    out.dac[6] = config.scaling().axes[6].dac_count(4.0);
    out.amp_enable[6] = true;
    fresh(&mut link, &out);
    let (dacs, enables) = registers(&sim);
    assert_eq!(dacs[6], config.scaling().axes[6].dac_count(4.0));
    assert!(enables[6] && !enables[5]);
    let mut after = before;
    for _ in 0..300 {
        after = fresh(&mut link, &out);
    }
    assert!(
        after.encoder[6] > before.encoder[6] + 100,
        "+4 V moves travel 1"
    );
    assert_eq!(after.encoder[0], before.encoder[0], "l1 stays");
    assert!(after.adc[6] != 0, "travel 1 draws current");

    // Flags travel through the block too.
    query(sim.local_addr(), "SIM FAULT LIMIT 3 PLUS SIM FAULT AMP 5");
    let flagged = fresh(&mut link, &idle);
    assert!(flagged.limit_plus().contains(2), "{:x?}", flagged.flags);
    assert!(flagged.amp_fault().contains(4), "{:x?}", flagged.flags);
    sim.shutdown();
}

/// Set-up in realtime pacing reads I8: the factory RTI (every 3 servo
/// cycles, 752.9 Hz) is slower than the 1 kHz loop and the session says so,
/// naming I8 and the value that would do, having written no I8; a UMAC
/// commissioned with I8 = 0 gets no warning; at 500 Hz the factory RTI is
/// fast enough.
#[test]
fn an_rti_slower_than_the_loop_is_reported_and_left_alone() {
    let warning_at = |sim: &SimHandle, period: Duration| {
        let config = config_for(sim);
        establish_paced(&config.umac, &config.axes, Pacing::Realtime { period })
            .unwrap()
            .warning
    };
    let sim = sim(TimingMode::Realtime);
    let warning = warning_at(&sim, Duration::from_millis(1)).expect("752.9 Hz RTI against 1 kHz");
    assert!(
        warning.contains("every I8 + 1 = 3 servo cycles"),
        "{warning}"
    );
    assert!(warning.contains("set I8 ≤ 1 on the UMAC"), "{warning}");
    assert_eq!(query(sim.local_addr(), "I8").trim(), "2");
    assert_eq!(warning_at(&sim, Duration::from_millis(2)), None);
    sim.shutdown();

    let commissioned = sim_with(TimingMode::Realtime, |c| c.file.timing.i8 = Some(0));
    assert_eq!(warning_at(&commissioned, Duration::from_millis(1)), None);
    commissioned.shutdown();
}

/// The supervisor keeps the set-up's warning for `status.link_warning`
/// (the operator core shows it while the link is up).
#[test]
fn the_supervisor_keeps_the_rti_warning_for_status() {
    let sim = sim(TimingMode::Realtime);
    let config = config_for(&sim);
    let (supervisor, mut port) =
        LinkSupervisor::spawn(config.umac.clone(), config.axes.clone(), config.period()).unwrap();
    let waited = Instant::now();
    let link = loop {
        if let Some(link) = port.take() {
            break link;
        }
        assert!(
            waited.elapsed() < Duration::from_secs(10),
            "no link: {:?}",
            supervisor.stats().last_error()
        );
        std::thread::sleep(Duration::from_millis(5));
    };
    let warning = supervisor.stats().warning().expect("the factory RTI");
    assert!(warning.contains("set I8 ≤ 1 on the UMAC"), "{warning}");
    port.give_back(link);
    supervisor.stop();
    sim.shutdown();
}

#[test]
fn a_late_sequence_is_continued_not_mismatched() {
    let sim = sim(TimingMode::Realtime);
    let config = config_for(&sim);
    let mut link = link(
        &config,
        Pacing::Realtime {
            period: config.period(),
        },
    );
    let mut out = LinkOutputs::default();
    out.dac[0] = 1000;
    out.amp_enable[0] = true;
    fresh(&mut link, &out);

    // Replies delayed 30 ms against a 5 ms deadline: missed (the reply
    // cannot come sooner than its delay, whatever the load), the request
    // stays in flight; the next cycle continues the same sequence.
    query(sim.local_addr(), "SIM FAULT DELAY 30");
    let outcome = link
        .exchange(&out, Instant::now() + Duration::from_millis(5))
        .unwrap();
    assert_eq!(outcome, CycleOutcome::Missed { consecutive: 1 });
    query(sim.local_addr(), "SIM FAULT DELAY 0");
    fresh(&mut link, &out);
    assert_eq!(link.missed(), 0);
    assert!(axis1_driven(&sim));
    sim.shutdown();
}

#[test]
fn the_watchdog_zeroes_the_outputs_of_a_silent_host_and_latches() {
    // sim-umac in lockstep: servo cycles run only when stepped (each
    // exchange steps one control period, `SIM STEP` more), so the
    // watchdog's count of them is exact.
    let sim = sim(TimingMode::Lockstep);
    let config = config_for(&sim);
    let mut link = lockstep_link(&config);
    let mut out = LinkOutputs::default();
    out.dac[0] = 1000;
    out.amp_enable[0] = true;
    fresh(&mut link, &out);
    assert!(axis1_driven(&sim));

    // The host goes silent: the PLC measures the servo cycles since the
    // heartbeat last changed on the servo counter (M195 -> X:$0, P1002 its
    // value then); up to the trip limit (45 ms = 102 cycles at 2.26 kHz)
    // hold the outputs, the next one zeroes the DAC and the enable
    // although the block still asks for them.
    let limit = TripLimit::new(config.umac.watchdog.trip_ms, 3_713_992).servo_cycles;
    assert_eq!(limit, 102);
    let read = |q: &str| -> i64 { query(sim.local_addr(), q).trim().parse().unwrap() };
    let elapsed = read("M195") - read("P1002");
    assert!(
        (0..i64::from(limit)).contains(&elapsed),
        "{elapsed} servo cycles since the heartbeat"
    );
    query(
        sim.local_addr(),
        &format!("SIM STEP {}", i64::from(limit) - elapsed),
    );
    assert!(axis1_driven(&sim), "held");
    query(sim.local_addr(), "SIM STEP 1");
    assert!(!axis1_driven(&sim), "zeroed");
    query(sim.local_addr(), "SIM STEP 500");
    assert!(!axis1_driven(&sim), "stays zeroed");

    // It tripped with the amplifier on: latched. New heartbeats do not
    // hand the outputs back, and the exchange reports the latch.
    for _ in 0..20 {
        assert!(fresh(&mut link, &out).tripped);
        assert!(!axis1_driven(&sim), "re-energised by a heartbeat");
    }
    // The daemon's re-arm (after an operator's reset) gives them back.
    let mut rearm = [0u8; 16];
    let rearm = link.slots().rearm(&mut rearm).to_vec();
    query(sim.local_addr(), std::str::from_utf8(&rearm).unwrap());
    fresh(&mut link, &out);
    let fb = fresh(&mut link, &out);
    assert!(!fb.tripped);
    assert!(axis1_driven(&sim));
    sim.shutdown();
}

/// A silent host with every amplifier off: the watchdog zeroes (nothing to
/// zero) but does not latch; the next heartbeat is served as before.
#[test]
fn a_trip_with_the_drives_off_does_not_latch() {
    let sim = sim(TimingMode::Lockstep);
    let config = config_for(&sim);
    let mut link = lockstep_link(&config);
    let off = LinkOutputs::default();
    fresh(&mut link, &off);
    query(sim.local_addr(), "SIM STEP 1000");
    assert_eq!(query(sim.local_addr(), "P1008").trim(), "1", "stale");
    let mut on = LinkOutputs::default();
    on.dac[0] = 1000;
    on.amp_enable[0] = true;
    assert!(!fresh(&mut link, &on).tripped);
    fresh(&mut link, &on);
    assert!(axis1_driven(&sim));
    sim.shutdown();
}

#[test]
fn a_dpram_cycle_allocates_nothing() {
    let sim = sim(TimingMode::Lockstep);
    let config = config_for(&sim);
    let mut link = lockstep_link(&config);
    let mut out = LinkOutputs::default();
    out.dac[3] = -300;
    out.amp_enable[3] = true;
    fresh(&mut link, &out);
    let n = counting_alloc::allocations_in(|| {
        for _ in 0..200 {
            fresh(&mut link, &out);
        }
    });
    assert_eq!(n, 0, "200 DPRAM cycles allocated {n} times");
    counting_alloc::assert_counter_works();
    sim.shutdown();
}

#[test]
fn the_blocks_sit_in_user_space_and_touch_no_firmware_area() {
    let sim = sim(TimingMode::Lockstep);
    let config = config_for(&sim);
    assert_eq!(config.umac.dpram, DpramConfig::default());
    let mut link = lockstep_link(&config);
    let mut out = LinkOutputs::default();
    out.dac[2] = 500;
    out.amp_enable[2] = true;
    for _ in 0..50 {
        fresh(&mut link, &out);
    }
    assert_eq!(registers(&sim).0[2], 500);
    let m = sim.machine();
    let writes = m.lock().unwrap().controller.core.mem.firmware_writes();
    assert_eq!(writes, [0; 9], "writes into the firmware's areas");
    drop(m);
    sim.shutdown();
}

/// The set-up's refusal by the DPRAM check, as text.
fn dpram_refusal(config: &Config) -> String {
    let pacing = Pacing::Lockstep {
        period: config.period(),
    };
    match establish_paced(&config.umac, &config.axes, pacing) {
        Err(e @ LinkError::Dpram(_)) => e.to_string(),
        other => panic!("expected the DPRAM check to refuse, got {other:?}"),
    }
}

#[test]
fn set_up_refuses_a_controller_without_a_dpram() {
    let sim = sim_with(TimingMode::Lockstep, |c| c.file.dpram.present = false);
    let text = dpram_refusal(&config_for(&sim));
    assert!(
        text.contains("read I24 = $000000, I4904 = $000000, Y:$3F = $000000")
            && text.contains("found no DPRAM IC"),
        "{text}"
    );
    sim.shutdown();
}

#[test]
fn set_up_refuses_a_dpram_elsewhere_and_runs_there_when_configured() {
    let sim = sim_with(TimingMode::Lockstep, |c| {
        c.file.dpram.base = 0x06_C000;
        c.file.dpram.words = 0x1000;
    });
    let mut config = config_for(&sim);
    let text = dpram_refusal(&config);
    assert!(
        text.contains("read I24 = $06C000") && text.contains("expected umac.dpram.base = $060000"),
        "{text}"
    );
    config.umac.dpram = DpramConfig {
        base: 0x06_C000,
        output_block: 0x06_C450,
        feedback_block: 0x06_C460,
    };
    let mut link = lockstep_link(&config);
    let mut out = LinkOutputs::default();
    out.dac[0] = 1000;
    out.amp_enable[0] = true;
    let fb = fresh(&mut link, &out);
    assert_ne!(fb.encoder[4], 0, "wheel φ1 stands at 0.5 rad");
    fresh(&mut link, &out);
    assert!(axis1_driven(&sim));
    sim.shutdown();
}

#[test]
fn a_stale_block_is_a_missed_sample_counted_and_a_run_of_them_reaches_the_limit() {
    let sim = sim(TimingMode::Lockstep);
    let config = config_for(&sim);
    let mut link = lockstep_link(&config);
    let out = LinkOutputs::default();
    let first = fresh(&mut link, &out);
    // An exchange steps 2 or 3 servo cycles (1 kHz against 2.26 kHz):
    // PLC 0 missing 3 scans leaves exactly one exchange without a scan.
    query(sim.local_addr(), "SIM FAULT SKIP 3");
    assert_eq!(
        exchange(&mut link, &out),
        CycleOutcome::Missed { consecutive: 1 }
    );
    assert_eq!(link.unfed_samples(), (1, 0));
    let next = fresh(&mut link, &out);
    assert!(next.scans > first.scans);
    // PLC 0 stops scanning: every block is stale, the misses run up to
    // the limit that makes the daemon's link_missed_cycles fault.
    query(sim.local_addr(), "SIM FAULT SKIP 100000");
    let limit = config.umac.missed_cycle_limit;
    for n in 1..=limit {
        assert_eq!(
            exchange(&mut link, &out),
            CycleOutcome::Missed { consecutive: n }
        );
    }
    assert_eq!(link.unfed_samples(), (1 + u64::from(limit), 0));
    query(sim.local_addr(), "SIM FAULT CLEAR");
    fresh(&mut link, &out);
    assert_eq!(link.missed(), 0);
    sim.shutdown();
}

#[test]
fn a_torn_block_is_a_missed_sample_counted() {
    let sim = sim(TimingMode::Lockstep);
    let config = config_for(&sim);
    let mut link = lockstep_link(&config);
    let out = LinkOutputs::default();
    fresh(&mut link, &out);
    // The next GETMEM straddles the update of the exchange's last servo
    // cycle: its first half holds the previous scan's words.
    query(sim.local_addr(), "SIM FAULT TEAR");
    assert_eq!(
        exchange(&mut link, &out),
        CycleOutcome::Missed { consecutive: 1 }
    );
    assert_eq!(link.unfed_samples(), (0, 1));
    assert_eq!(sim.machine().lock().unwrap().straddled_reads, 1);
    fresh(&mut link, &out);
    assert_eq!(link.unfed_samples(), (0, 1));
    sim.shutdown();
}
