//! The UMAC link against sim-umac over loopback TCP (port 0): set-up and
//! identification (CID, TYPE, VERSION, DATE), the ASCII cyclic exchange moving an axis, flags, an
//! unknown controller refused, missed cycles that never mismatch replies
//! (late replies on the wall clock, and in lockstep in simulated time), a
//! vanished controller, and a cycle that allocates nothing.

#[path = "support/counting_alloc.rs"]
mod counting_alloc;

use std::time::{Duration, Instant};

use hcm_gateway::config::Config;
use hcm_gateway::link::{
    establish, establish_paced, AsciiCycle, CycleOutcome, LinkError, LinkOutputs, Pacing,
    RawProgress,
};
use sim_umac::{SimConfig, SimHandle, TimingMode};

fn sim(lockstep: bool) -> SimHandle {
    let mut c = SimConfig::shipped();
    c.file.server.listen = "127.0.0.1:0".parse().unwrap();
    c.file.timing.mode = if lockstep {
        TimingMode::Lockstep
    } else {
        TimingMode::Realtime
    };
    sim_umac::spawn(c).unwrap()
}

fn config_for(sim: &SimHandle) -> Config {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("config/hcm-gateway.toml");
    let mut c = Config::load(&path).unwrap();
    c.umac.address = sim.local_addr().to_string();
    c.umac.connect_timeout_ms = 2000;
    c
}

fn soon() -> Instant {
    Instant::now() + Duration::from_secs(2)
}

fn fresh(link: &mut AsciiCycle, out: &LinkOutputs) -> hcm_gateway::link::RawFeedback {
    match link.exchange(out, soon()).unwrap() {
        CycleOutcome::Fresh(fb) => fb,
        other => panic!("expected a reply, got {other:?}"),
    }
}

#[test]
fn setup_identifies_the_controller_and_the_cycle_moves_an_axis() {
    let sim = sim(true);
    let config = config_for(&sim);
    let session = establish(&config.umac, &config.axes, config.period()).unwrap();
    assert_eq!(session.identity.cid, 603382);
    assert_eq!(session.identity.version, "1.947");
    assert_eq!(session.identity.card_type, "TURBO2");
    assert_eq!(session.identity.date, "04/07/2011");
    assert_eq!(session.axes[0].encoder, "M101");
    assert_eq!(session.axes[7].dac, "M802");
    let mut link = AsciiCycle::new(session);

    // The take-over left every output off.
    let conn = link.connection();
    let timeout = Duration::from_secs(1);
    assert_eq!(conn.command("M102 M114 I100", timeout).unwrap(), "0\n0\n0");

    let idle = LinkOutputs::default();
    let before = fresh(&mut link, &idle);
    let mut out = LinkOutputs::default();
    out.dac[6] = config.scaling().axes[6].dac_count(4.0);
    out.amp_enable[6] = true;
    fresh(&mut link, &out);
    assert_eq!(
        link.connection().command("M702 M714", timeout).unwrap(),
        format!("{}\n1", config.scaling().axes[6].dac_count(4.0))
    );
    link.connection().command("SIM STEP 500", timeout).unwrap();
    let after = fresh(&mut link, &out);
    let moved = after.encoder[6] - before.encoder[6];
    assert!(
        moved > 0,
        "+4 V moves travel axis 1 forward: {moved} counts"
    );
    for axis in [0, 1, 2, 3, 4, 5, 7] {
        assert_eq!(
            after.encoder[axis], before.encoder[axis],
            "axis {axis} stays"
        );
    }
    assert!(after.limit_plus().is_empty() && after.amp_fault().is_empty());

    // Flags: a tripped limit switch and an amplifier fault.
    link.connection()
        .command("SIM FAULT LIMIT 3 PLUS SIM FAULT AMP 5", timeout)
        .unwrap();
    link.connection().command("SIM STEP 1", timeout).unwrap();
    let flagged = fresh(&mut link, &idle);
    assert!(flagged.limit_plus().contains(2), "{:x?}", flagged.flags);
    assert!(!flagged.limit_minus().contains(2));
    assert!(flagged.amp_fault().contains(4), "{:x?}", flagged.flags);
    sim.shutdown();
}

#[test]
fn an_unknown_controller_is_refused() {
    let sim = sim(true);
    let mut config = config_for(&sim);
    config.umac.accepted_cids = vec![602413];
    match establish(&config.umac, &config.axes, config.period()) {
        Err(e @ LinkError::UnknownController { cid: 603382, .. }) => {
            // Which identity was seen, and how to accept it.
            assert_eq!(
                e.to_string(),
                "the controller identifies as CID 603382 (TYPE TURBO2, VERSION 1.947, DATE 04/07/2011): \
                 card ID 603382 is not one this gateway accepts (umac.accepted_cids = [602413]); \
                 to accept it, add 603382 to umac.accepted_cids in the configuration"
            );
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn an_absent_controller_is_a_connect_error() {
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap();
    let mut config = config_for(&sim(true));
    config.umac.address = port.to_string();
    let started = Instant::now();
    match establish(&config.umac, &config.axes, config.period()) {
        Err(e @ LinkError::Connect { .. }) => assert!(e.to_string().contains(&port.to_string())),
        other => panic!("{other:?}"),
    }
    // A refused loopback connect fails in microseconds; a hang would wait
    // out the 2 s connect timeout.
    assert!(started.elapsed() < Duration::from_secs(2));
}

#[test]
fn a_late_reply_is_missed_cycles_then_read_for_its_own_request() {
    // Wall-clock delays: sim-umac in realtime timing.
    let sim = sim(false);
    let config = config_for(&sim);
    let mut link = AsciiCycle::new(establish(&config.umac, &config.axes, config.period()).unwrap());
    let timeout = Duration::from_secs(1);
    link.connection()
        .command("SIM FAULT DELAY 40", timeout)
        .unwrap();
    let out = LinkOutputs::default();
    let mut missed = vec![];
    let sent = Instant::now();
    let got = loop {
        match link
            .exchange(&out, Instant::now() + Duration::from_millis(5))
            .unwrap()
        {
            CycleOutcome::Missed { consecutive } => missed.push(consecutive),
            CycleOutcome::Fresh(fb) => break fb,
            bad @ (CycleOutcome::Bad { .. } | CycleOutcome::Restarted(_)) => panic!("{bad:?}"),
        }
        // Each miss waits out its 5 ms deadline: 100 of them would be a
        // reply 500 ms late, not 40 ms.
        assert!(missed.len() < 100);
    };
    // The reply came only after the injected delay, as missed cycles until then.
    assert!(sent.elapsed() >= Duration::from_millis(40));
    assert!(!missed.is_empty(), "{missed:?}");
    assert_eq!(missed, (1..=missed.len() as u32).collect::<Vec<_>>());
    assert_eq!(link.missed(), 0, "a reply resets the count");
    assert_eq!(got.flags.len(), 8);
    cleared_then_dropped(&mut link, 3, Duration::from_millis(5));
}

/// `SIM FAULT CLEAR` (the next request gets its own reply at once), then
/// one reply dropped: the request stays in flight and misses pile up, the
/// first `n` counted (the caller declares a link fault at
/// umac.missed_cycle_limit); each exchange waits up to `wait`.
fn cleared_then_dropped(link: &mut AsciiCycle, n: u32, wait: Duration) {
    let out = LinkOutputs::default();
    let timeout = Duration::from_secs(1);
    link.connection()
        .command("SIM FAULT CLEAR", timeout)
        .unwrap();
    fresh(link, &out);
    link.connection()
        .command("SIM FAULT DROP 1", timeout)
        .unwrap();
    for k in 1..=n {
        let o = link.exchange(&out, Instant::now() + wait).unwrap();
        assert_eq!(o, CycleOutcome::Missed { consecutive: k });
    }
}

#[test]
fn a_vanished_controller_is_an_error_not_a_hang() {
    let sim = sim(true);
    let config = config_for(&sim);
    let mut link = AsciiCycle::new(establish(&config.umac, &config.axes, config.period()).unwrap());
    fresh(&mut link, &LinkOutputs::default());
    sim.shutdown();
    let started = Instant::now();
    let mut outcome = Ok(CycleOutcome::Missed { consecutive: 0 });
    for _ in 0..10 {
        outcome = link.exchange(
            &LinkOutputs::default(),
            Instant::now() + Duration::from_millis(20),
        );
        if outcome.is_err() {
            break;
        }
    }
    let e = outcome.expect_err("a closed connection is reported");
    assert!(
        matches!(e, LinkError::Closed { .. } | LinkError::Io { .. }),
        "{e}"
    );
    // Ten exchanges of at most 20 ms each, had every one missed: 200 ms;
    // a hang would be the 2 s connect timeout of a blocking read.
    assert!(started.elapsed() < Duration::from_secs(1));
}

#[test]
fn a_cyclic_exchange_allocates_nothing() {
    // In lockstep (never stepped here) the reply is a matter of the
    // exchange only, never of the simulator's servo thread keeping up:
    // every exchange gets its reply, however loaded the host.
    let sim = sim(true);
    let config = config_for(&sim);
    let mut link = AsciiCycle::new(establish(&config.umac, &config.axes, config.period()).unwrap());
    let mut out = LinkOutputs::default();
    fresh(&mut link, &out);
    let mut fresh_cycles = 0;
    let n = counting_alloc::allocations_in(|| {
        for i in 0..200 {
            out.dac[0] = (i % 7) as i16;
            if let Ok(CycleOutcome::Fresh(_)) = link.exchange(&out, soon()) {
                fresh_cycles += 1;
            }
        }
    });
    assert_eq!(n, 0, "200 cyclic exchanges allocated {n} times");
    counting_alloc::assert_counter_works();
    assert_eq!(fresh_cycles, 200);
}

/// In lockstep a late reply is counted in simulated time: sim-umac answers
/// the exchange `SIM PENDING` until the delay has passed in servo cycles,
/// each such cycle is missed, and the link steps on with `SIM STEP n`
/// alone; however long the host takes, the counts are the same.
#[test]
fn in_lockstep_a_late_reply_is_missed_cycles_in_simulated_time() {
    let sim = sim(true);
    let config = config_for(&sim);
    let pacing = Pacing::Lockstep {
        period: Duration::from_millis(1),
    };
    let session = establish_paced(&config.umac, &config.axes, pacing).unwrap();
    let mut link = AsciiCycle::new(session);
    let out = LinkOutputs::default();
    fresh(&mut link, &out);
    let timeout = Duration::from_secs(1);
    let cycles = || sim.machine().lock().unwrap().controller.cycles();

    // 2 ms = 5 servo cycles from the end of the exchange's step. The
    // exchanges step 2, 3, 2, 2, 2, … servo cycles (`ServoSteps`): the
    // second steps 3 and is held; the third and fourth step 2 each (4 of
    // the 5 cycles) and are missed too; the fifth reaches the due cycle.
    link.connection()
        .command("SIM FAULT DELAY 2", timeout)
        .unwrap();
    let mut outcomes = vec![];
    let start = cycles();
    let got = loop {
        match link.exchange(&out, soon()).unwrap() {
            CycleOutcome::Missed { consecutive } => outcomes.push(consecutive),
            CycleOutcome::Fresh(fb) => break fb,
            bad @ (CycleOutcome::Bad { .. } | CycleOutcome::Restarted(_)) => panic!("{bad:?}"),
        }
        assert!(outcomes.len() < 10, "{outcomes:?}");
    };
    assert_eq!(outcomes, [1, 2, 3]);
    assert_eq!(cycles() - start, 3 + 2 + 2 + 2, "simulated time ran on");
    assert_eq!(link.missed(), 0);
    assert_eq!(got.flags.len(), 8);

    // A raw command while a reply is late steps on until it is in (and
    // drops it), then gets its own answer.
    link.connection()
        .command("SIM FAULT DELAY 2", timeout)
        .unwrap();
    assert!(matches!(
        link.exchange(&out, soon()).unwrap(),
        CycleOutcome::Missed { consecutive: 1 }
    ));
    link.connection()
        .command("SIM FAULT DELAY 0", timeout)
        .unwrap();
    let mut polls = 0;
    let reply = loop {
        match link.raw(b"I10", soon()).unwrap() {
            RawProgress::Pending => polls += 1,
            RawProgress::Done(reply) => break reply,
        }
        assert!(polls < 10);
    };
    assert!(polls >= 1, "the late reply was still held");
    assert!(reply.ok && reply.text() == "3713992", "{}", reply.text());

    // Dropped: `SIM PENDING` on every step, however long each waits.
    cleared_then_dropped(&mut link, 5, Duration::from_secs(2));
}

/// A controller that restarts under the link (sim-umac's `SIM FAULT
/// RESTART`, as a power cycle or `$$$`): the next exchange is `Restarted`
/// (the canary the set-up wrote is gone), never a reading of the
/// restarted controller's counters; a new set-up finds it restarted too.
#[test]
fn a_restarted_controller_is_reported_not_read() {
    let sim = sim(true);
    let machine = sim.machine();
    {
        // A controller whose saved configuration has the host's framing
        // (else a restart ends as a framing timeout: the set-up after it
        // finds the restart, below).
        let mut m = machine.lock().unwrap();
        m.controller.core.ivars[3] = 2.0;
        m.controller.save();
    }
    let config = config_for(&sim);
    let pacing = Pacing::Lockstep {
        period: config.period(),
    };
    let session = establish_paced(&config.umac, &config.axes, pacing).unwrap();
    let canary = session.canary;
    assert!(session.restarted.is_none());
    let mut link = AsciiCycle::new(session);
    let out = LinkOutputs::default();
    fresh(&mut link, &out);
    machine.lock().unwrap().controller.reset();
    match link.exchange(&out, soon()) {
        Ok(CycleOutcome::Restarted(sign)) => {
            assert_eq!(
                sign,
                hcm_gateway::safety::RestartSign::Canary {
                    expected: canary,
                    seen: 0.0
                }
            );
        }
        other => panic!("expected Restarted, got {other:?}"),
    }
    drop(link);
    let again =
        hcm_gateway::link::establish_after(&config.umac, &config.axes, pacing, Some(canary))
            .unwrap();
    assert!(again.restarted.is_some(), "the set-up sees it too");
    assert_ne!(again.canary, canary);
}
