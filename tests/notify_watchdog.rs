//! systemd notifications received on a real NOTIFY_SOCKET datagram socket:
//! READY=1 and STATUS=, periodic WATCHDOG=1 fed by the real loop's
//! heartbeat, and the pings stopping while the loop stalls.

use std::os::unix::net::UnixDatagram;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use hcm_gateway::notify::{feed_watchdog, Notifier, NotifyTarget, StatusReporter};
use hcm_gateway::rt::{Cycle, CycleContext, LoopConfig, LoopRunner, MonotonicPacer, RtSettings};

/// A cycle that blocks while `stall` is set, as a hung exchange would.
struct Stallable {
    stall: Arc<AtomicBool>,
}

impl Cycle for Stallable {
    type Command = ();
    type Sample = ();
    type Snapshot = ();
    fn command(&mut self, _: (), _: &CycleContext) {}
    fn exchange(&mut self, _: &CycleContext) {
        while self.stall.load(Ordering::Acquire) {
            std::thread::sleep(Duration::from_millis(1));
        }
    }
    fn compute(&mut self, _: &CycleContext) {}
    fn snapshot(&self, _: &CycleContext, _: &mut ()) {}
    fn sample(&mut self, _: &CycleContext) -> Option<()> {
        None
    }
}

fn receiver() -> (tempfile::TempDir, UnixDatagram, std::path::PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("notify.sock");
    let socket = UnixDatagram::bind(&path).unwrap();
    socket
        .set_read_timeout(Some(Duration::from_millis(20)))
        .unwrap();
    (dir, socket, path)
}

/// Every datagram received within `window`.
fn drain(socket: &UnixDatagram, window: Duration) -> Vec<String> {
    let end = Instant::now() + window;
    let mut out = vec![];
    let mut buf = [0u8; 512];
    while Instant::now() < end {
        if let Ok(n) = socket.recv(&mut buf) {
            out.push(String::from_utf8_lossy(&buf[..n]).into_owned());
        }
    }
    out
}

#[test]
fn ready_status_and_watchdog_follow_the_loop() {
    let (_dir, socket, path) = receiver();
    let notifier = Arc::new(Notifier::to(NotifyTarget::Path(path)));
    assert!(notifier.is_enabled());

    notifier.ready("operator socket listening; state disconnected");
    let got = drain(&socket, Duration::from_millis(50));
    assert_eq!(
        got,
        ["READY=1\nSTATUS=operator socket listening; state disconnected\n"]
    );

    let mut status = StatusReporter::default();
    assert!(status.update(&notifier, "state idle"));
    assert!(
        !status.update(&notifier, "state idle"),
        "unchanged: not sent"
    );
    assert!(status.update(&notifier, "state enabled"));
    let got = drain(&socket, Duration::from_millis(50));
    assert_eq!(got, ["STATUS=state idle\n", "STATUS=state enabled\n"]);

    // The real loop runner at 1 kHz feeds the heartbeat.
    let stall = Arc::new(AtomicBool::new(false));
    let (runner, ends) = LoopRunner::new(
        LoopConfig::new(Duration::from_millis(1)),
        Stallable {
            stall: stall.clone(),
        },
        MonotonicPacer::new(),
        (),
    );
    let settings = RtSettings {
        core: None,
        priority: None,
        mlockall: false,
    };
    let thread = runner.spawn("rt-watchdog-test", settings).unwrap();

    let runtime = tokio::runtime::Runtime::new().unwrap();
    let feeder = runtime.spawn(feed_watchdog(
        notifier.clone(),
        ends.shared.clone(),
        Duration::from_millis(20),
    ));

    let alive = drain(&socket, Duration::from_millis(300));
    assert!(
        alive.len() >= 8,
        "periodic pings while the loop runs: {alive:?}"
    );
    assert!(alive.iter().all(|m| m == "WATCHDOG=1\n"));

    // Stall the loop: after at most one interval in flight, the pings stop.
    stall.store(true, Ordering::Release);
    std::thread::sleep(Duration::from_millis(100));
    // A ping for beats made before the stall may have been sent (a tick
    // late under load) and queued during the sleep: it is not one of the
    // stalled loop's.
    drain(&socket, Duration::from_millis(5));
    let beats = ends.shared.heartbeat();
    let stalled = drain(&socket, Duration::from_millis(300));
    assert_eq!(ends.shared.heartbeat(), beats, "the loop is really stalled");
    assert!(
        stalled.is_empty(),
        "no pings while the loop is stalled: {stalled:?}"
    );

    // The loop recovers: pings resume.
    stall.store(false, Ordering::Release);
    let resumed = drain(&socket, Duration::from_millis(200));
    assert!(resumed.len() >= 3, "pings resume: {resumed:?}");

    feeder.abort();
    thread.stop().unwrap();
}

#[test]
fn notify_socket_values_are_parsed() {
    use std::ffi::OsStr;
    assert_eq!(
        NotifyTarget::parse(OsStr::new("/run/systemd/notify")),
        Some(NotifyTarget::Path("/run/systemd/notify".into()))
    );
    assert_eq!(
        NotifyTarget::parse(OsStr::new("@/org/freedesktop/systemd1/notify/1")),
        Some(NotifyTarget::Abstract(
            b"/org/freedesktop/systemd1/notify/1".to_vec()
        ))
    );
    assert_eq!(NotifyTarget::parse(OsStr::new("relative")), None);
    assert_eq!(NotifyTarget::parse(OsStr::new("")), None);
}

#[test]
fn abstract_socket_target_receives() {
    let name = format!("hcm-gateway-test-{}", std::process::id());
    use std::os::linux::net::SocketAddrExt;
    let addr = std::os::unix::net::SocketAddr::from_abstract_name(name.as_bytes()).unwrap();
    let socket = UnixDatagram::bind_addr(&addr).unwrap();
    socket
        .set_read_timeout(Some(Duration::from_secs(2)))
        .unwrap();
    let notifier = Notifier::to(NotifyTarget::Abstract(name.into_bytes()));
    notifier.stopping();
    let mut buf = [0u8; 64];
    let n = socket.recv(&mut buf).unwrap();
    assert_eq!(&buf[..n], b"STOPPING=1\n");
    // A disabled notifier sends nothing and reports success.
    assert!(Notifier::disabled().watchdog().is_ok());
}
