//! systemd notifications: READY=1 once the operator socket listens,
//! STATUS= when the machine's state changes, and WATCHDOG=1 only while the
//! control loop's heartbeat advances, so a stalled loop lets systemd's
//! watchdog restart the service. Messages are formatted by `sd-notify`;
//! they are sent to an explicit socket (from NOTIFY_SOCKET or given), which
//! lets tests receive them.

use std::os::linux::net::SocketAddrExt;
use std::os::unix::net::{SocketAddr, UnixDatagram};
use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;

pub use sd_notify::NotifyState;

use crate::rt::LoopShared;

/// Where notifications go.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum NotifyTarget {
    /// A socket file.
    Path(PathBuf),
    /// A Linux abstract socket (NOTIFY_SOCKET starting with `@`).
    Abstract(Vec<u8>),
}

impl NotifyTarget {
    /// Parses a NOTIFY_SOCKET value.
    pub fn parse(value: &std::ffi::OsStr) -> Option<Self> {
        use std::os::unix::ffi::OsStrExt;
        let bytes = value.as_bytes();
        match bytes.first()? {
            b'@' => Some(Self::Abstract(bytes[1..].to_vec())),
            b'/' => Some(Self::Path(PathBuf::from(value))),
            _ => None,
        }
    }

    fn address(&self) -> std::io::Result<SocketAddr> {
        match self {
            Self::Path(p) => SocketAddr::from_pathname(p),
            Self::Abstract(name) => SocketAddr::from_abstract_name(name),
        }
    }
}

/// Sends notifications to the service manager, or nowhere when not run by
/// systemd. Sending failures are logged once per kind and never fatal.
#[derive(Debug)]
pub struct Notifier {
    target: Option<(NotifyTarget, UnixDatagram)>,
}

impl Notifier {
    /// From the NOTIFY_SOCKET environment variable (absent: disabled).
    pub fn from_env() -> Self {
        match std::env::var_os("NOTIFY_SOCKET").and_then(|v| NotifyTarget::parse(&v)) {
            Some(target) => Self::to(target),
            None => Self::disabled(),
        }
    }

    /// To an explicit target.
    pub fn to(target: NotifyTarget) -> Self {
        match UnixDatagram::unbound() {
            Ok(socket) => Self {
                target: Some((target, socket)),
            },
            Err(e) => {
                tracing::warn!("cannot create the systemd notification socket: {e}");
                Self::disabled()
            }
        }
    }

    pub fn disabled() -> Self {
        Self { target: None }
    }

    pub fn is_enabled(&self) -> bool {
        self.target.is_some()
    }

    /// Sends one datagram with every state, one per line.
    pub fn notify(&self, states: &[NotifyState<'_>]) -> std::io::Result<()> {
        let Some((target, socket)) = &self.target else {
            return Ok(());
        };
        let mut message = String::new();
        for s in states {
            message.push_str(&s.to_string());
            message.push('\n');
        }
        socket.send_to_addr(message.as_bytes(), &target.address()?)?;
        Ok(())
    }

    fn send_logged(&self, what: &str, states: &[NotifyState<'_>]) {
        if let Err(e) = self.notify(states) {
            tracing::warn!("systemd notification {what} failed: {e}");
        }
    }

    /// READY=1 with a status line.
    pub fn ready(&self, status: &str) {
        self.send_logged("READY", &[NotifyState::Ready, NotifyState::Status(status)]);
    }

    /// STATUS=…
    pub fn status(&self, status: &str) {
        self.send_logged("STATUS", &[NotifyState::Status(status)]);
    }

    /// STOPPING=1
    pub fn stopping(&self) {
        self.send_logged("STOPPING", &[NotifyState::Stopping]);
    }

    /// WATCHDOG=1
    pub fn watchdog(&self) -> std::io::Result<()> {
        self.notify(&[NotifyState::Watchdog])
    }
}

/// Sends STATUS= only when the text changes.
#[derive(Debug, Default)]
pub struct StatusReporter {
    last: String,
}

impl StatusReporter {
    /// Sends `status` if it differs from the last one sent; returns whether it did.
    pub fn update(&mut self, notifier: &Notifier, status: &str) -> bool {
        if self.last == status {
            return false;
        }
        self.last.clear();
        self.last.push_str(status);
        notifier.status(status);
        true
    }
}

/// Something that counts the control loop's completed cycles.
pub trait Heartbeat: Send + Sync + 'static {
    fn beats(&self) -> u64;
}

impl Heartbeat for LoopShared {
    fn beats(&self) -> u64 {
        self.heartbeat()
    }
}

impl Heartbeat for AtomicU64 {
    fn beats(&self) -> u64 {
        self.load(Ordering::Acquire)
    }
}

/// The interval to feed the watchdog at: half of WATCHDOG_USEC, if systemd
/// set one for this process.
pub fn watchdog_interval_from_env() -> Option<Duration> {
    sd_notify::watchdog_enabled().map(|d| d / 2)
}

/// Feeds the watchdog every `interval` while the heartbeat advances. When
/// it stops advancing, pings stop (and an error is logged once) so systemd
/// restarts the service; they resume if the loop recovers. Runs until the
/// task is dropped.
pub async fn feed_watchdog<H: Heartbeat + ?Sized>(
    notifier: Arc<Notifier>,
    heartbeat: Arc<H>,
    interval: Duration,
) {
    let mut ticks = tokio::time::interval(interval);
    ticks.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    // The first tick is immediate; judge the loop one interval from now.
    ticks.tick().await;
    let mut last = heartbeat.beats();
    let mut stalled = false;
    loop {
        ticks.tick().await;
        let now = heartbeat.beats();
        if now != last {
            last = now;
            if stalled {
                tracing::warn!("control loop running again; feeding the systemd watchdog");
                stalled = false;
            }
            if let Err(e) = notifier.watchdog() {
                tracing::warn!("systemd watchdog notification failed: {e}");
            }
        } else if !stalled {
            stalled = true;
            tracing::error!(
                "control loop stalled (no cycle in {interval:?}); no longer feeding the systemd watchdog"
            );
        }
    }
}
