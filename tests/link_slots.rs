//! The customer's controller respected, against sim-umac over loopback
//! TCP: the set-up surveys every PLC, M- and P-variable slot it would
//! write before writing anything, and refuses (naming the slot, what it
//! holds and the key that moves the gateway) to overwrite what is not its
//! own, leaving the controller exactly as it was; a second set-up on its
//! own earlier state succeeds, in either mode and across a mode change;
//! slots moved in `[umac.slots]` move everywhere (a foreign PLC 1 then
//! stays untouched); I5 gets only the bit the mode needs; flag polarity
//! configured active low reads a sim wired active low correctly.

use std::net::SocketAddr;
use std::time::{Duration, Instant};

use hcm_gateway::config::{Config, CyclicMode, Polarity};
use hcm_gateway::link::{
    establish, establish_paced, Connection, CycleOutcome, LinkCycle, LinkError, LinkOutputs,
    Pacing, RawFeedback,
};
use sim_umac::{SimConfig, SimHandle, TimingMode};

fn sim_with(adjust: impl FnOnce(&mut SimConfig)) -> SimHandle {
    let mut c = SimConfig::shipped();
    c.file.server.listen = "127.0.0.1:0".parse().unwrap();
    c.file.timing.mode = TimingMode::Lockstep;
    adjust(&mut c);
    sim_umac::spawn(c).unwrap()
}

fn sim() -> SimHandle {
    sim_with(|_| {})
}

fn config_for(sim: &SimHandle, mode: CyclicMode) -> Config {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("config/hcm-gateway.toml");
    let mut c = Config::load(&path).unwrap();
    c.umac.address = sim.local_addr().to_string();
    c.umac.cyclic_mode = mode;
    c
}

/// A command over a connection of its own (the framing the gateway
/// restores anyway, so that its restore changes nothing).
fn query(addr: SocketAddr, command: &str) -> String {
    let mut conn = Connection::connect(addr, Duration::from_secs(1)).unwrap();
    conn.command(&format!("I3=2 I4=0 I6=1 {command}"), Duration::from_secs(1))
        .unwrap_or_else(|e| panic!("{command}: {e}"))
}

fn snapshot(sim: &SimHandle) -> sim_umac::pmac::Snapshot {
    sim.machine().lock().unwrap().controller.snapshot()
}

fn lockstep(config: &Config) -> Pacing {
    Pacing::Lockstep {
        period: config.period(),
    }
}

/// Set-up refuses `slot`, names what it holds and `key`, and the
/// controller is as it was before.
fn refused(preload: &str, mode: CyclicMode, slot: &str, holds: &str, key: &str) {
    let sim = sim();
    query(sim.local_addr(), preload);
    let before = snapshot(&sim);
    let config = config_for(&sim, mode);
    // Realtime pacing: no SIM STEP moves the lockstep sim's clock.
    match establish(&config.umac, &config.axes, config.period()) {
        Err(e @ LinkError::SlotTaken { .. }) => {
            let text = e.to_string();
            assert!(
                text.contains(&format!("overwrite {slot} ")),
                "{preload}: {text}"
            );
            assert!(text.contains(holds), "{preload}: {text}");
            assert!(text.contains(key), "{preload}: {text}");
        }
        other => panic!("{preload}: expected a refusal, got {other:?}"),
    }
    assert!(before == snapshot(&sim), "{preload}: the set-up wrote");
    sim.shutdown();
}

#[test]
fn a_foreign_plc_is_refused_and_nothing_written() {
    refused(
        "OPEN PLC 1 CLEAR P1=P1+1 CLOSE",
        CyclicMode::Ascii,
        "PLC 1",
        "P1=",
        "umac.slots.watchdog_plc",
    );
}

#[test]
fn a_foreign_m_variable_definition_is_refused_and_nothing_written() {
    refused(
        "M190->X:$000010,0,8",
        CyclicMode::Dpram,
        "M190",
        "X:$000010",
        "umac.slots.global_mvar_base",
    );
    refused(
        "M305->Y:$000020,0,16,S",
        CyclicMode::Ascii,
        "M305",
        "Y:$000020",
        "axes[2].mvar_base",
    );
}

#[test]
fn a_foreign_p_variable_is_refused_and_nothing_written() {
    refused(
        "P1000=5",
        CyclicMode::Ascii,
        "P1000",
        "holds 5",
        "umac.slots.p_base",
    );
}

/// The next fresh sample (in lockstep the dpram mode's PLC 0 scans at
/// the RTI, every I8+1 servo cycles: an exchange may find it stale).
fn fresh(link: &mut LinkCycle) -> RawFeedback {
    for _ in 0..5 {
        match link
            .exchange(
                &LinkOutputs::default(),
                Instant::now() + Duration::from_secs(2),
            )
            .unwrap()
        {
            CycleOutcome::Fresh(fb) => return fb,
            CycleOutcome::Missed { .. } => {}
            other => panic!("expected feedback, got {other:?}"),
        }
    }
    panic!("no fresh sample in five exchanges")
}

fn i5(sim: &SimHandle) -> String {
    query(sim.local_addr(), "I5")
}

#[test]
fn a_second_set_up_on_its_own_state_succeeds_in_either_mode() {
    let sim = sim();
    // Factory default I5 = 1 (foreground only): the ascii watchdog needs
    // bit 1, and gets only that.
    assert_eq!(i5(&sim), "1");
    let ascii = config_for(&sim, CyclicMode::Ascii);
    let dpram = config_for(&sim, CyclicMode::Dpram);
    for (config, i5_after) in [(&ascii, "3"), (&ascii, "3"), (&dpram, "3"), (&ascii, "3")] {
        let session = establish_paced(&config.umac, &config.axes, lockstep(config))
            .unwrap_or_else(|e| panic!("{:?}: {e}", config.umac.cyclic_mode));
        let mut link = LinkCycle::new(session);
        fresh(&mut link);
        fresh(&mut link);
        assert_eq!(i5(&sim), i5_after);
        drop(link);
    }
    // The last set-up (ascii) stopped the dpram mode's PLC 0, its own.
    let m = sim.machine();
    let m = m.lock().unwrap();
    assert!(!m.controller.plcs[0].enabled);
    assert!(m.controller.plcs[1].enabled);
    drop(m);
    sim.shutdown();
}

#[test]
fn i5_keeps_the_bits_it_found() {
    let sim = sim();
    query(sim.local_addr(), "I5=2");
    let config = config_for(&sim, CyclicMode::Ascii);
    let mut link =
        LinkCycle::new(establish_paced(&config.umac, &config.axes, lockstep(&config)).unwrap());
    fresh(&mut link);
    // Bit 1 was there: I5 is not written.
    assert_eq!(i5(&sim), "2");
    sim.shutdown();
}

#[test]
fn moved_slots_move_everywhere_and_leave_the_customers_alone() {
    let sim = sim();
    query(
        sim.local_addr(),
        "OPEN PLC 1 CLEAR P1=P1+1 CLOSE P1000=7 M190->X:$000010,0,8",
    );
    let theirs = snapshot(&sim).plcs[1].clone();
    let mut config = config_for(&sim, CyclicMode::Ascii);
    config.umac.slots.watchdog_plc = 5;
    config.umac.slots.p_base = 2000;
    config.umac.slots.global_mvar_base = Some(980);
    config.validate(std::path::Path::new("moved.toml")).unwrap();
    let mut link =
        LinkCycle::new(establish_paced(&config.umac, &config.axes, lockstep(&config)).unwrap());
    let first = fresh(&mut link).scans;
    let second = fresh(&mut link).scans;
    assert_ne!(first, second, "the watchdog in PLC 5 scans");
    assert_eq!(
        query(sim.local_addr(), "P1000 M190-> M985-> P2010"),
        "7\nX:$000010,0,8,U\nX:$000000,0,24,U\n1407514"
    );
    let m = sim.machine();
    let m = m.lock().unwrap();
    assert_eq!(m.controller.snapshot().plcs[1], theirs);
    assert!(m.controller.plcs[5].enabled);
    drop(m);
    sim.shutdown();
}

#[test]
fn active_low_flags_read_as_configured() {
    let sim = sim_with(|c| {
        c.file.axes.limit_active_low = vec![3];
        c.file.axes.amp_fault_active_low = vec![5];
    });
    for mode in [CyclicMode::Ascii, CyclicMode::Dpram] {
        let mut config = config_for(&sim, mode);
        config.axes[2].limit_polarity = Polarity::Low;
        config.axes[4].amp_fault_polarity = Polarity::Low;
        let mut link =
            LinkCycle::new(establish_paced(&config.umac, &config.axes, lockstep(&config)).unwrap());
        let quiet = fresh(&mut link);
        assert!(quiet.limit_plus().is_empty(), "{mode:?} {:x?}", quiet.flags);
        assert!(
            quiet.limit_minus().is_empty(),
            "{mode:?} {:x?}",
            quiet.flags
        );
        assert!(quiet.amp_fault().is_empty(), "{mode:?} {:x?}", quiet.flags);
        query(sim.local_addr(), "SIM FAULT LIMIT 3 PLUS SIM FAULT AMP 5");
        fresh(&mut link);
        let flagged = fresh(&mut link);
        assert!(
            flagged.limit_plus().contains(2),
            "{mode:?} {:x?}",
            flagged.flags
        );
        assert!(!flagged.limit_minus().contains(2));
        assert!(
            flagged.amp_fault().contains(4),
            "{mode:?} {:x?}",
            flagged.flags
        );
        query(sim.local_addr(), "SIM FAULT CLEAR");
        drop(link);
    }
    sim.shutdown();
}
