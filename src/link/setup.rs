//! The link's set-up, run on every (re)connect because the controller may
//! have been power-cycled: connect with a timeout, FLUSH, read and restore
//! the global `I3=2 I4=0 I6=1` (`framing`: another client may have changed
//! them),
//! identify (`VER`, `CID`, refusing an unknown card), read the servo period
//! (I10) the watchdog's trip time is converted with, survey every slot it
//! would write (`survey`: refusing, before any write, to overwrite what is
//! not its own), in dpram mode with realtime pacing read I8 and warn of an
//! RTI slower than the loop (`rti`), in lockstep pacing check that the controller steps its
//! servo clock on `SIM STEP`; then claim its P block (the marker), check
//! the canary a previous set-up left (a controller that lost it
//! restarted) and write a new one, define each axis's M-variables and take
//! its channel over (motor servo off, DAC zero, amplifier off), stop the
//! other mode's PLC if it is the gateway's, download the cyclic mode's PLC
//! (the ascii mode's heartbeat watchdog, or the dpram mode's block mover
//! with its watchdog, after checking the DPRAM is where `[umac.dpram]`
//! says), set its I5 bit if I5 lacks it and enable it. Every write is
//! listed in docs/operator.md.

use std::net::SocketAddr;
use std::time::Duration;

use super::conn::Connection;
use super::cyclic::CycleOutcome;
use super::lockstep::{self, Pacing, ServoSteps};
use super::mvars::AxisVars;
use super::rti::RtiTiming;
use super::slots::{PVar, Slots, MARKER};
use super::survey::{self, Plan};
use super::watchdog::{self, TripLimit};
use super::LinkError;
use crate::config::{AxisConfig, CyclicMode, UmacConfig};
use crate::safety::RestartSign;

/// Longest set-up command line sent (well inside the controller's buffer).
const SETUP_LINE: usize = 240;

/// Who answered: `CID`, `TYPE`, `VERSION`, `DATE`.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct Identity {
    pub cid: u32,
    /// `TYPE` (`TURBO2` …), or what the controller answered instead.
    pub card_type: String,
    pub version: String,
    /// `DATE`: the firmware's release date.
    pub date: String,
}

impl std::fmt::Display for Identity {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "CID {} (TYPE {}, VERSION {}, DATE {})",
            self.cid, self.card_type, self.version, self.date
        )
    }
}

/// Connects to `address` (`IP:port`) within `timeout`.
pub fn connect(address: &str, timeout: Duration) -> Result<(SocketAddr, Connection), LinkError> {
    let addr: SocketAddr = address
        .parse()
        .map_err(|_| LinkError::Address(address.to_string()))?;
    Ok((addr, Connection::connect(addr, timeout)?))
}

/// Reads `VER`, `CID`, `TYPE` and `DATE` (writes nothing). A `TYPE` or
/// `DATE` the firmware refuses is recorded as its error: they only
/// describe the controller.
pub fn identify(conn: &mut Connection, timeout: Duration) -> Result<Identity, LinkError> {
    let version = conn.command("VER", timeout)?.trim().to_string();
    let cid_text = conn.command("CID", timeout)?;
    let cid: u32 = cid_text
        .trim()
        .parse()
        .map_err(|_| LinkError::UnexpectedReply {
            request: "CID".into(),
            detail: format!("{cid_text:?} is not a card ID"),
        })?;
    let mut describe = |command: &str| match conn.command(command, timeout) {
        Ok(text) => Ok(text.trim().to_string()),
        Err(LinkError::Controller { error, .. }) => Ok(format!("refused: {error}")),
        Err(e) => Err(e),
    };
    let card_type = describe("TYPE")?;
    let date = describe("DATE")?;
    Ok(Identity {
        cid,
        card_type,
        version,
        date,
    })
}

/// Whether `umac.accepted_cids` accepts `identity`.
pub fn check_identity(identity: &Identity, accepted: &[u32]) -> Result<(), LinkError> {
    if accepted.contains(&identity.cid) {
        return Ok(());
    }
    Err(LinkError::UnknownController {
        identity: identity.to_string(),
        cid: identity.cid,
        accepted: accepted.to_vec(),
    })
}

/// A connection that is set up and ready for the cyclic exchange.
#[derive(Debug)]
pub struct Session {
    pub conn: Connection,
    pub identity: Identity,
    pub axes: Vec<AxisVars>,
    /// In lockstep pacing: the servo cycles each exchange runs.
    pub steps: Option<ServoSteps>,
    /// The cyclic mode the controller was set up for.
    pub mode: CyclicMode,
    /// Where the dpram mode's blocks are (`[umac.dpram]`).
    pub dpram: crate::config::DpramConfig,
    /// The watchdog's trip limit on this controller.
    pub trip: TripLimit,
    /// The canary written to `PVar::Canary`.
    pub canary: u32,
    /// The controller had restarted since the set-up that wrote
    /// `previous_canary` ([`establish_after`]): what it held instead.
    pub restarted: Option<RestartSign>,
    /// The handshake I-variables set-up found (and restored).
    pub handshake: super::framing::Restore,
    /// The PLC, P- and M-variable numbers the link uses.
    pub slots: Slots,
    /// What set-up found wrong with the controller's settings for this
    /// loop, though the link runs: dpram mode's RTI slower than the loop
    /// ([`super::rti`]); logged as a warning at set-up.
    pub warning: Option<String>,
}

/// Connects and sets up the controller for realtime pacing of a loop with
/// `period`. Every step has `connect_timeout_ms`.
pub fn establish(
    umac: &UmacConfig,
    axes: &[AxisConfig],
    period: Duration,
) -> Result<Session, LinkError> {
    establish_paced(umac, axes, Pacing::Realtime { period })
}

/// Connects and sets up the controller; in lockstep pacing a controller
/// that cannot step its servo clock is refused (`LinkError::Lockstep`).
pub fn establish_paced(
    umac: &UmacConfig,
    axes: &[AxisConfig],
    pacing: Pacing,
) -> Result<Session, LinkError> {
    establish_after(umac, axes, pacing, None)
}

/// [`establish_paced`] on a controller an earlier set-up of this daemon
/// left `previous_canary` on: a different value read back there is
/// reported in [`Session::restarted`] (the controller restarted meanwhile).
pub fn establish_after(
    umac: &UmacConfig,
    axes: &[AxisConfig],
    pacing: Pacing,
    previous_canary: Option<u32>,
) -> Result<Session, LinkError> {
    let timeout = Duration::from_millis(umac.connect_timeout_ms);
    let (addr, mut conn) = connect(&umac.address, timeout)?;

    super::framing::flush(&mut conn, timeout)?;
    let handshake = super::framing::restore(&mut conn, timeout)?;
    let identity = identify(&mut conn, timeout)?;
    tracing::info!(
        %addr,
        cid = identity.cid,
        card_type = %identity.card_type,
        version = %identity.version,
        date = %identity.date,
        "UMAC identified"
    );
    check_identity(&identity, &umac.accepted_cids)?;

    let i10 = lockstep::read_i10(&mut conn, timeout)?;
    let trip = TripLimit::new(umac.watchdog.trip_ms, i10);
    let slots = Slots::new(umac, axes);
    let vars: Vec<AxisVars> = axes.iter().map(AxisVars::new).collect();

    // Nothing is written before the survey has found every slot free or
    // the gateway's own.
    let plan = Plan::new(umac.cyclic_mode, &slots, axes, &vars, &umac.dpram, trip);
    let found = survey::survey(&mut conn, &plan, timeout)?;
    found.check()?;

    // dpram mode's block mover runs at the RTI: slower than the loop, the
    // link runs with stale cycles; said, not changed (I8 is the
    // installation's).
    let warning = match (umac.cyclic_mode, pacing) {
        (CyclicMode::Dpram, Pacing::Realtime { period }) => {
            let rti = RtiTiming {
                i10,
                i8: super::rti::read_i8(&mut conn, timeout)?,
            };
            rti.slower_than(period).map(|slow| {
                tracing::warn!(
                    %addr,
                    i8 = rti.i8,
                    i10,
                    rti_hz = slow.rti_hz,
                    loop_hz = slow.loop_hz,
                    "{slow}"
                );
                slow.to_string()
            })
        }
        _ => None,
    };

    let steps = match pacing {
        Pacing::Realtime { .. } => None,
        Pacing::Lockstep { period } => Some(lockstep::check(&mut conn, period, i10, timeout)?),
    };

    let held = found.p(PVar::Canary);
    let restarted =
        previous_canary.and_then(
            |expected| match super::cyclic::canary_check(expected, held) {
                Some(CycleOutcome::Restarted(sign)) => Some(sign),
                _ => None,
            },
        );
    let canary = new_canary(held.as_i64());
    // The first write claims the P block (an interrupted set-up leaves it
    // the gateway's).
    conn.command(
        &format!(
            "{}={MARKER} {}={canary}",
            slots.p(PVar::Marker),
            slots.p(PVar::Canary)
        ),
        timeout,
    )?;

    let mut words: Vec<String> = watchdog::definitions(&slots);
    for v in &vars {
        words.extend(v.definitions.iter().cloned());
    }
    for v in &vars {
        words.extend(v.take_over());
    }
    for line in join_lines(&words, SETUP_LINE) {
        conn.command(&line, timeout)?;
    }
    let (plc, other) = match umac.cyclic_mode {
        CyclicMode::Ascii => (slots.watchdog_plc, slots.dpram_plc),
        CyclicMode::Dpram => (slots.dpram_plc, slots.watchdog_plc),
    };
    // The other mode's PLC, when it is the gateway's, would fight this
    // one over the outputs: stopped. Somebody else's is left alone.
    if found.own_plc(other) {
        conn.command(&format!("DISABLE PLC {other}"), timeout)?;
    }
    let start = start_lines(plc, found.i5);
    match umac.cyclic_mode {
        CyclicMode::Ascii => {
            for line in watchdog::program(&vars, &slots, trip).iter().chain(&start) {
                conn.command(line, timeout)?;
            }
        }
        CyclicMode::Dpram => {
            super::dpram::set_up(
                &mut conn,
                axes,
                &vars,
                &umac.dpram,
                &slots,
                trip,
                steps.is_some(),
                &start,
                timeout,
            )?;
        }
    }
    tracing::info!(
        %addr,
        cid = identity.cid,
        i10,
        watchdog_trip_servo_cycles = trip.servo_cycles,
        watchdog_trip_ms = trip.trip_ms(),
        servo_cycles_per_exchange = steps.map(|s| s.ratio()),
        handshake_found = %handshake.found,
        i5_found = found.i5,
        slots_own = found.slots.iter().filter(|s| s.holding == survey::Holding::Own).count(),
        slots_free = found.slots.iter().filter(|s| s.holding == survey::Holding::Free).count(),
        "UMAC link set up"
    );
    if let Some(sign) = restarted {
        tracing::error!(%sign, "the UMAC restarted since the last set-up");
    }
    Ok(Session {
        conn,
        identity,
        axes: vars,
        steps,
        mode: umac.cyclic_mode,
        dpram: umac.dpram,
        trip,
        canary,
        restarted,
        handshake,
        slots,
        warning,
    })
}

/// The commands that start PLC `plc`: its I5 bit set if I5 (read as
/// `i5`) lacks it, leaving the other bit as found, and `ENABLE PLC`.
pub(crate) fn start_lines(plc: u8, i5: u32) -> Vec<String> {
    let bit = Slots::i5_bit(plc);
    let mut lines = Vec::new();
    if i5 & bit == 0 {
        lines.push(format!("I5={}", i5 | bit));
    }
    lines.push(format!("ENABLE PLC {plc}"));
    lines
}

/// A canary in 1..=`watchdog::CANARY_MAX` from the clock, different from
/// the value the controller holds now.
fn new_canary(held: Option<i64>) -> u32 {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos());
    let mixed = nanos ^ (u128::from(std::process::id()) << 20);
    let mut canary = (mixed % u128::from(watchdog::CANARY_MAX)) as u32 + 1;
    if held == Some(i64::from(canary)) {
        canary = canary % watchdog::CANARY_MAX + 1;
    }
    canary
}

/// Joins words with spaces into lines of at most `limit` bytes.
pub(crate) fn join_lines(words: &[String], limit: usize) -> Vec<String> {
    let mut lines = Vec::new();
    let mut line = String::new();
    for w in words {
        if !line.is_empty() && line.len() + 1 + w.len() > limit {
            lines.push(std::mem::take(&mut line));
        }
        if !line.is_empty() {
            line.push(' ');
        }
        line.push_str(w);
    }
    if !line.is_empty() {
        lines.push(line);
    }
    lines
}
