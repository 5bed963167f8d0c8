//! The link supervisor against sim-umac: a link handed to the loop, the
//! controller killed (reported at once), retries with backoff that leak no
//! sockets while it is absent, and a new link when it returns on the same
//! port.

use std::net::SocketAddr;
use std::time::{Duration, Instant};

use hcm_gateway::config::Config;
use hcm_gateway::link::{CycleOutcome, LinkCycle, LinkOutputs, LinkPort, LinkSupervisor};
use sim_umac::{SimConfig, SimHandle, TimingMode};

fn sim_at(addr: SocketAddr) -> SimHandle {
    let mut c = SimConfig::shipped();
    c.file.server.listen = addr;
    c.file.timing.mode = TimingMode::Lockstep;
    sim_umac::spawn(c).unwrap()
}

fn open_fds() -> usize {
    std::fs::read_dir("/proc/self/fd").unwrap().count()
}

/// The fewest descriptors open at any of 20 looks over 100 ms: a connect
/// attempt in flight holds a socket for a moment (one look at the wrong
/// instant counted it: "fds grew from 8 to 9"), a leaked one stays. Sound
/// on a loaded host: an attempt against the closed port is refused within
/// its one `connect` call, so a socket in flight at every look would mean
/// the supervisor thread held one, runnable and unscheduled, for the
/// whole 100 ms (the fair scheduler runs every runnable thread within a
/// few of its ms-long slices, however many hogs share the 2 cores, and a
/// SCHED_FIFO loop beside it sleeps most of its period); only a leak is
/// there at all 20 looks.
fn settled_fds() -> usize {
    (0..20)
        .map(|_| {
            std::thread::sleep(Duration::from_millis(5));
            open_fds()
        })
        .min()
        .unwrap()
}

fn wait_for_link(port: &mut LinkPort) -> Box<LinkCycle> {
    let end = Instant::now() + Duration::from_secs(5);
    loop {
        if let Some(link) = port.take() {
            return link;
        }
        assert!(Instant::now() < end, "no link handed over within 5 s");
        std::thread::sleep(Duration::from_millis(2));
    }
}

#[test]
fn reconnects_with_backoff_without_leaking_sockets() {
    let sim = sim_at("127.0.0.1:0".parse().unwrap());
    let addr = sim.local_addr();
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("config/hcm-gateway.toml");
    let mut config = Config::load(&path).unwrap();
    config.umac.address = addr.to_string();
    config.umac.reconnect_backoff_initial_ms = 10;
    config.umac.reconnect_backoff_max_ms = 20;
    config.umac.connect_timeout_ms = 200;

    let (supervisor, mut port) =
        LinkSupervisor::spawn(config.umac.clone(), config.axes.clone(), config.period()).unwrap();
    let mut link = wait_for_link(&mut port);
    let out = LinkOutputs::default();
    let deadline = || Instant::now() + Duration::from_millis(50);
    assert!(matches!(
        link.exchange(&out, deadline()),
        Ok(CycleOutcome::Fresh(_))
    ));

    // Kill the controller mid-run: the loop sees it within three cycles.
    sim.shutdown();
    let mut cycles = 0;
    let failed = loop {
        cycles += 1;
        match link.exchange(&out, deadline()) {
            Err(e) => break e,
            Ok(CycleOutcome::Missed { consecutive })
                if consecutive >= config.umac.missed_cycle_limit =>
            {
                panic!("missed {consecutive} cycles instead of seeing the closed connection")
            }
            Ok(_) => {}
        }
        assert!(cycles <= 3);
    };
    assert!(cycles <= 3, "{failed}");
    port.give_back(link);

    // While it is absent the supervisor keeps trying; sockets do not pile up.
    let attempts = |s: &LinkSupervisor| {
        s.stats()
            .attempts
            .load(std::sync::atomic::Ordering::Relaxed)
    };
    let first = attempts(&supervisor);
    std::thread::sleep(Duration::from_millis(200));
    let fds_then = settled_fds();
    let mid = attempts(&supervisor);
    std::thread::sleep(Duration::from_millis(300));
    let fds_now = settled_fds();
    let last = attempts(&supervisor);
    // 300 ms of 10-20 ms backoffs: about 15 attempts; 5 needs only every
    // third of the supervisor's wake-ups.
    assert!(
        mid > first && last >= mid + 5,
        "attempts {first} → {mid} → {last}"
    );
    assert!(
        fds_now <= fds_then,
        "fds grew from {fds_then} to {fds_now} over {} attempts",
        last - mid
    );
    assert!(
        port.take().is_none(),
        "no link while the controller is down"
    );

    // The controller returns on the same port: a new, set-up link arrives.
    let sim = sim_at(addr);
    let mut link = wait_for_link(&mut port);
    assert!(matches!(
        link.exchange(&out, deadline()),
        Ok(CycleOutcome::Fresh(_))
    ));
    assert_eq!(
        supervisor
            .stats()
            .connections
            .load(std::sync::atomic::Ordering::Relaxed),
        2
    );
    port.give_back(link);
    supervisor.stop();
    sim.shutdown();
}

#[test]
fn backoff_doubles_up_to_its_cap_and_resets() {
    let mut b =
        hcm_gateway::link::Backoff::new(Duration::from_millis(100), Duration::from_millis(500));
    let got: Vec<u64> = (0..5).map(|_| b.next_delay().as_millis() as u64).collect();
    assert_eq!(got, [100, 200, 400, 500, 500]);
    b.reset();
    assert_eq!(b.next_delay(), Duration::from_millis(100));
}
