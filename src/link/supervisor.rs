//! Keeps a link available to the control loop: connects and sets up the
//! controller off the real-time thread, retrying with exponential backoff
//! while it is absent, hands each ready link to the loop through an SPSC
//! ring, and takes back (and closes) the links the loop gives up on. The
//! loop never connects, allocates or frees a link itself.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;

use super::lockstep::Pacing;
use super::mode::LinkCycle;
use super::setup::establish_after;
use crate::config::{AxisConfig, UmacConfig};

/// Exponential backoff between connection attempts.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Backoff {
    initial: Duration,
    max: Duration,
    next: Duration,
}

impl Backoff {
    pub fn new(initial: Duration, max: Duration) -> Self {
        Self {
            initial,
            max,
            next: initial,
        }
    }
    /// The wait before the next attempt; doubles up to the maximum.
    pub fn next_delay(&mut self) -> Duration {
        let d = self.next;
        self.next = (self.next * 2).min(self.max);
        d
    }
    pub fn reset(&mut self) {
        self.next = self.initial;
    }
}

/// The loop's end: new links arrive here, dead ones go back.
pub struct LinkPort {
    incoming: rtrb::Consumer<Box<LinkCycle>>,
    returned: rtrb::Producer<Box<LinkCycle>>,
}

impl LinkPort {
    /// Whether a newly set-up link is waiting to be taken.
    pub fn has_link(&self) -> bool {
        !self.incoming.is_empty()
    }

    /// A newly set-up link, if one is waiting. Allocation-free.
    pub fn take(&mut self) -> Option<Box<LinkCycle>> {
        self.incoming.pop().ok()
    }
    /// Hands a failed link back to be closed off the real-time thread.
    pub fn give_back(&mut self, link: Box<LinkCycle>) {
        // The ring holds one link and the supervisor sends a new one only
        // after taking the old one back, so there is always room.
        let _ = self.returned.push(link);
    }
}

/// Counters for status and tests, and why the last attempt failed (shared
/// by the supervisor and the operator core only, never the loop).
#[derive(Debug, Default)]
pub struct LinkStats {
    pub attempts: AtomicU64,
    pub connections: AtomicU64,
    pub returned: AtomicU64,
    /// Set-ups after the first that found I3/I4/I6 changed (another client
    /// on the controller) and restored them.
    pub handshake_restores: AtomicU64,
    last_error: Note,
    /// What the last set-up found wrong with the controller's settings
    /// for this loop, though the link runs (`Session::warning`).
    warning: Note,
}

/// A sentence the supervisor leaves for the operator core.
#[derive(Debug, Default)]
struct Note(std::sync::Mutex<Option<String>>);

impl Note {
    fn get(&self) -> Option<String> {
        self.0.lock().unwrap_or_else(|e| e.into_inner()).clone()
    }

    fn set(&self, text: Option<String>) {
        *self.0.lock().unwrap_or_else(|e| e.into_inner()) = text;
    }
}

impl LinkStats {
    /// Why the last connection attempt failed; `None` once a link is set up.
    pub fn last_error(&self) -> Option<String> {
        self.last_error.get()
    }

    /// The last set-up's warning about the controller's settings, if any.
    pub fn warning(&self) -> Option<String> {
        self.warning.get()
    }
}

/// The running supervisor thread.
pub struct LinkSupervisor {
    stop: Arc<AtomicBool>,
    stats: Arc<LinkStats>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl LinkSupervisor {
    /// Starts the supervisor for realtime pacing of a loop with `period`;
    /// returns it and the loop's port.
    pub fn spawn(
        umac: UmacConfig,
        axes: Vec<AxisConfig>,
        period: Duration,
    ) -> std::io::Result<(Self, LinkPort)> {
        Self::spawn_paced(umac, axes, Pacing::Realtime { period })
    }

    /// Starts the supervisor; every link it sets up is paced by `pacing`.
    pub fn spawn_paced(
        umac: UmacConfig,
        axes: Vec<AxisConfig>,
        pacing: Pacing,
    ) -> std::io::Result<(Self, LinkPort)> {
        let (to_loop, incoming) = rtrb::RingBuffer::new(1);
        let (returned, from_loop) = rtrb::RingBuffer::new(1);
        let stop = Arc::new(AtomicBool::new(false));
        let stats = Arc::new(LinkStats::default());
        let thread = {
            let stop = stop.clone();
            let stats = stats.clone();
            std::thread::Builder::new()
                .name("umac-link".into())
                .spawn(move || supervise(&umac, &axes, pacing, to_loop, from_loop, &stop, &stats))?
        };
        Ok((
            Self {
                stop,
                stats,
                thread: Some(thread),
            },
            LinkPort { incoming, returned },
        ))
    }

    pub fn stats(&self) -> &LinkStats {
        &self.stats
    }

    /// The counters, to be read from another thread.
    pub fn shared_stats(&self) -> Arc<LinkStats> {
        self.stats.clone()
    }

    /// Stops the thread (closing any link it holds) and waits for it.
    pub fn stop(mut self) {
        self.shutdown();
    }

    fn shutdown(&mut self) {
        self.stop.store(true, Ordering::Release);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl Drop for LinkSupervisor {
    fn drop(&mut self) {
        self.shutdown();
    }
}

/// Sleeps up to `d`, waking early when asked to stop.
fn nap(d: Duration, stop: &AtomicBool) {
    let step = Duration::from_millis(5);
    let mut left = d;
    while !left.is_zero() && !stop.load(Ordering::Acquire) {
        let s = left.min(step);
        std::thread::sleep(s);
        left -= s;
    }
}

fn supervise(
    umac: &UmacConfig,
    axes: &[AxisConfig],
    pacing: Pacing,
    mut to_loop: rtrb::Producer<Box<LinkCycle>>,
    mut from_loop: rtrb::Consumer<Box<LinkCycle>>,
    stop: &AtomicBool,
    stats: &LinkStats,
) {
    let mut backoff = Backoff::new(
        Duration::from_millis(umac.reconnect_backoff_initial_ms),
        Duration::from_millis(umac.reconnect_backoff_max_ms),
    );
    // Whether the loop holds (or has been sent) a link.
    let mut loop_has_link = false;
    let mut last_error = String::new();
    // The canary the last set-up wrote: a controller that no longer holds
    // it at the next set-up restarted meanwhile.
    let mut canary = None;
    while !stop.load(Ordering::Acquire) {
        if let Ok(dead) = from_loop.pop() {
            drop(dead); // closes the socket here, off the real-time thread
            stats.returned.fetch_add(1, Ordering::Relaxed);
            loop_has_link = false;
            tracing::warn!("UMAC link lost; reconnecting");
        }
        if loop_has_link {
            nap(Duration::from_millis(10), stop);
            continue;
        }
        stats.attempts.fetch_add(1, Ordering::Relaxed);
        match establish_after(umac, axes, pacing, canary) {
            Ok(session) => {
                canary = Some(session.canary);
                let found = session.handshake.found;
                if session.handshake.changed() && stats.connections.load(Ordering::Relaxed) > 0 {
                    stats.handshake_restores.fetch_add(1, Ordering::Relaxed);
                    tracing::warn!(
                        %found,
                        restored = %super::framing::WANTED,
                        "UMAC handshake I-variables were changed since the last set-up \
                         (another client on the controller?); restored"
                    );
                }
                stats.warning.set(session.warning.clone());
                stats.connections.fetch_add(1, Ordering::Relaxed);
                backoff.reset();
                last_error.clear();
                stats.last_error.set(None);
                if to_loop.push(Box::new(LinkCycle::new(session))).is_ok() {
                    loop_has_link = true;
                }
            }
            Err(e) => {
                let message = e.to_string();
                stats.last_error.set(Some(message.clone()));
                if message != last_error {
                    if matches!(e, super::LinkError::Lockstep { .. }) {
                        // A configuration mismatch, not an absent controller.
                        tracing::error!("UMAC link refused: {message}; retrying with backoff");
                    } else {
                        tracing::warn!("UMAC not available: {message}; retrying with backoff");
                    }
                    last_error = message;
                }
                nap(backoff.next_delay(), stop);
            }
        }
    }
}
