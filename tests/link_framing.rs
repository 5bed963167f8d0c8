//! The ASCII link's framing against sim-umac, deterministic (lockstep):
//! a reply that comes as a short unterminated packet (`SIM FAULT SPLIT`,
//! as a slow reply does on the firmware) is continued with READREADY /
//! GETBUFFER within the cycle, not missed; PLC messages (STX lines) that
//! end a reply's first segment do not end the reply; and another client
//! changing the global I3/I4/I6 is repaired while the link runs (realtime:
//! two missed cycles, no reconnect) or named and repaired by the next
//! set-up (lockstep, where the stalled step drops the link).

use std::net::SocketAddr;
use std::time::{Duration, Instant};

use hcm_gateway::config::Config;
use hcm_gateway::link::{
    establish_paced, AsciiCycle, Connection, CycleOutcome, LinkCycle, LinkOutputs, LinkPort,
    LinkSupervisor, Pacing,
};
use pmac_protocol::{Completed, Request};
use sim_umac::{SimConfig, SimHandle, TimingMode};

fn sim() -> SimHandle {
    let mut c = SimConfig::shipped();
    c.file.server.listen = "127.0.0.1:0".parse().unwrap();
    c.file.timing.mode = TimingMode::Lockstep;
    sim_umac::spawn(c).unwrap()
}

fn config_for(sim: &SimHandle) -> Config {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("config/hcm-gateway.toml");
    let mut c = Config::load(&path).unwrap();
    c.umac.address = sim.local_addr().to_string();
    c.umac.connect_timeout_ms = 2000;
    c
}

const LOCKSTEP: Pacing = Pacing::Lockstep {
    period: Duration::from_millis(1),
};

/// A second client on the controller (as PEWIN would be).
fn other_client(addr: SocketAddr) -> Connection {
    Connection::connect(addr, Duration::from_secs(2)).unwrap()
}

fn soon() -> Instant {
    Instant::now() + Duration::from_secs(2)
}

fn is_fresh(outcome: CycleOutcome) -> bool {
    matches!(outcome, CycleOutcome::Fresh(_))
}

#[test]
fn a_reply_split_into_a_short_packet_is_continued_not_missed() {
    let sim = sim();
    let config = config_for(&sim);
    let session = establish_paced(&config.umac, &config.axes, LOCKSTEP).unwrap();
    let mut link = AsciiCycle::new(session);
    let out = LinkOutputs::default();
    assert!(is_fresh(link.exchange(&out, soon()).unwrap()));
    // The next three cyclic replies (25 values at rest, about 51 bytes)
    // are cut at byte 1, 20 and 45 (inside the first value, mid-reply,
    // and near the end).
    let mut other = other_client(sim.local_addr());
    for at in [1, 20, 45] {
        other
            .command(&format!("SIM FAULT SPLIT {at}"), Duration::from_secs(2))
            .unwrap();
        let before = link.exchange(&out, soon()).unwrap();
        assert!(is_fresh(before), "split at {at}: {before:?}");
        assert_eq!(link.missed(), 0);
        assert_eq!(
            sim.machine().lock().unwrap().faults.split,
            0,
            "the reply split at {at} was taken"
        );
    }
    // The feedback read through a split is the same as without one.
    let CycleOutcome::Fresh(whole) = link.exchange(&out, soon()).unwrap() else {
        panic!("no reply");
    };
    other
        .command("SIM FAULT SPLIT 30", Duration::from_secs(2))
        .unwrap();
    let CycleOutcome::Fresh(split) = link.exchange(&out, soon()).unwrap() else {
        panic!("no reply through the split");
    };
    assert_eq!(whole.encoder, split.encoder, "the axes rest");
    assert_eq!(whole.flags, split.flags);
}

#[test]
fn plc_messages_that_end_a_segment_do_not_end_the_reply() {
    let sim = sim();
    let config = config_for(&sim);
    let session = establish_paced(&config.umac, &config.axes, LOCKSTEP).unwrap();
    let mut link = AsciiCycle::new(session);
    let out = LinkOutputs::default();
    assert!(is_fresh(link.exchange(&out, soon()).unwrap()));
    // Another program on the controller sends a message (STX line) now and
    // then: each leads the next cyclic reply as a segment of its own.
    let mut other = other_client(sim.local_addr());
    other
        .command(
            "I64=1 OPEN PLC 7 CLEAR IF (P1 = 1) SEND\"HELLO\" P1 = 0 ENDIF CLOSE ENABLE PLC 7",
            Duration::from_secs(2),
        )
        .unwrap();
    for _ in 0..3 {
        other.command("P1=1", Duration::from_secs(2)).unwrap();
        // The step that runs the PLC, then the reply the message leads.
        for _ in 0..2 {
            let outcome = link.exchange(&out, soon()).unwrap();
            assert!(is_fresh(outcome), "{outcome:?}");
        }
        assert_eq!(
            sim.machine().lock().unwrap().controller.take_unsolicited(),
            "",
            "the message was delivered with a cyclic reply"
        );
    }
}

#[test]
fn another_client_changing_i3_is_restored_while_the_link_runs() {
    let mut c = SimConfig::shipped();
    c.file.server.listen = "127.0.0.1:0".parse().unwrap();
    c.file.timing.mode = TimingMode::Realtime;
    let sim = sim_umac::spawn(c).unwrap();
    let config = config_for(&sim);
    let session =
        hcm_gateway::link::establish(&config.umac, &config.axes, config.period()).unwrap();
    let mut link = AsciiCycle::new(session);
    let out = LinkOutputs::default();
    let deadline = || Instant::now() + Duration::from_millis(300);
    assert!(is_fresh(link.exchange(&out, deadline()).unwrap()));
    let mut other = other_client(sim.local_addr());
    let request = Request::send_line(&b"I3=1 I4=0 I6=0"[..]).unwrap();
    assert!(matches!(
        other.transact(&request, Duration::from_secs(2)).unwrap(),
        Completed::Byte(_)
    ));
    // The reply framed by I3=1 never ends in ACK: READREADY says nothing
    // more comes, so the cycle is missed and the handshake restored.
    assert_eq!(
        link.exchange(&out, deadline()).unwrap(),
        CycleOutcome::Missed { consecutive: 1 }
    );
    assert_eq!(
        link.exchange(&out, deadline()).unwrap(),
        CycleOutcome::Missed { consecutive: 2 }
    );
    assert_eq!(link.handshake_restores(), 1);
    assert!(is_fresh(link.exchange(&out, deadline()).unwrap()));
    assert_eq!(link.missed(), 0);
    let m = sim.machine();
    let m = m.lock().unwrap();
    let iv = &m.controller.core.ivars;
    assert_eq!((iv[3], iv[4], iv[6]), (2.0, 0.0, 1.0));
}

fn wait_for_link(port: &mut LinkPort) -> Box<LinkCycle> {
    let end = Instant::now() + Duration::from_secs(10);
    loop {
        if let Some(link) = port.take() {
            return link;
        }
        assert!(Instant::now() < end, "no link handed over within 10 s");
        std::thread::sleep(Duration::from_millis(2));
    }
}

#[test]
fn another_client_changing_i3_i4_i6_is_named_and_restored_by_one_reconnect() {
    let sim = sim();
    let mut config = config_for(&sim);
    config.umac.reconnect_backoff_initial_ms = 10;
    config.umac.reconnect_backoff_max_ms = 20;
    let (supervisor, mut port) =
        LinkSupervisor::spawn_paced(config.umac.clone(), config.axes.clone(), LOCKSTEP).unwrap();
    let mut link = wait_for_link(&mut port);
    let out = LinkOutputs::default();
    let deadline = || Instant::now() + Duration::from_millis(200);
    assert!(is_fresh(link.exchange(&out, deadline()).unwrap()));
    let stats = supervisor.shared_stats();
    assert_eq!(
        stats
            .handshake_restores
            .load(std::sync::atomic::Ordering::Relaxed),
        0,
        "the first set-up's I3=1 (power-on) is not another client's"
    );

    // PEWIN sets its own framing (SENDLINE: acknowledged whatever I3 is).
    let mut other = other_client(sim.local_addr());
    let request = Request::send_line(&b"I3=1 I6=0"[..]).unwrap();
    assert!(matches!(
        other.transact(&request, Duration::from_secs(2)).unwrap(),
        Completed::Byte(_)
    ));
    // The gateway's reply no longer ends in ACK: it never completes.
    let failed = link.exchange(&out, deadline());
    assert!(failed.is_err(), "{failed:?}");
    port.give_back(link);

    // One reconnect: set-up finds the changed values, restores them, says so.
    let mut link = wait_for_link(&mut port);
    assert!(is_fresh(link.exchange(&out, deadline()).unwrap()));
    assert!(is_fresh(link.exchange(&out, deadline()).unwrap()));
    assert_eq!(
        stats
            .handshake_restores
            .load(std::sync::atomic::Ordering::Relaxed),
        1
    );
    assert_eq!(
        stats.connections.load(std::sync::atomic::Ordering::Relaxed),
        2
    );
    let m = sim.machine();
    let m = m.lock().unwrap();
    let iv = &m.controller.core.ivars;
    assert_eq!((iv[3], iv[4], iv[6]), (2.0, 0.0, 1.0));
    drop(m);
    supervisor.stop();
}
