//! The link to the UMAC: a blocking connection with one request in flight
//! (`conn`), the M-variable map of the eight axes (`mvars`), the set-up
//! handshake (`setup`: FLUSH, I3/I4/I6 read and restored by `framing`,
//! identify, the survey of every slot before any write (`survey`, the
//! numbers from `slots`), definitions, take-over) and
//! the cyclic exchange of either mode behind one enum (`mode`): ASCII
//! (`cyclic`: one GETRESPONSE per cycle writing the DACs and reading
//! encoders, currents and flags) or DPRAM (`dpram`: SETMEM / GETMEM of fixed
//! blocks moved by a PLC, whose real-time interrupt `rti` checks against
//! the loop); lockstep pacing of sim-umac (`lockstep`); the
//! raw passthrough's guard (`guard`).

pub mod conn;
pub mod cyclic;
pub mod dpram;
pub mod dpram_presence;
pub mod framing;
pub mod guard;
pub mod lockstep;
pub mod mode;
pub mod mvars;
pub mod rti;
pub mod setup;
pub mod slots;
pub mod supervisor;
pub mod survey;
pub mod watchdog;

use std::net::SocketAddr;
use std::time::Duration;

pub use crate::safety::RestartSign;
pub use conn::{Connection, Progress};
pub use cyclic::{AsciiCycle, CycleOutcome, LinkOutputs, RawFeedback, RawProgress, RawReply};
pub use dpram::DpramCycle;
pub use dpram_presence::{DpramAbsent, DpramBus, DpramPresence};
pub use lockstep::{Pacing, ServoSteps};
pub use mode::LinkCycle;
pub use mvars::AxisVars;
pub use rti::{RtiTiming, SlowRti};
pub use setup::{
    check_identity, establish, establish_after, establish_paced, identify, Identity, Session,
};
pub use slots::Slots;
pub use supervisor::{Backoff, LinkPort, LinkStats, LinkSupervisor};

/// What went wrong on the link. Any of these means the connection is out of
/// step or gone: drop it and reconnect.
#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    #[error("cannot connect to the UMAC at {addr}: {source}")]
    Connect {
        addr: SocketAddr,
        #[source]
        source: std::io::Error,
    },
    #[error("no answer from the UMAC at {addr} within {timeout:?} (connect)")]
    ConnectTimeout { addr: SocketAddr, timeout: Duration },
    #[error("UMAC link: cannot {action}: {source}")]
    Io {
        action: &'static str,
        #[source]
        source: std::io::Error,
    },
    #[error("UMAC closed the connection after {received} bytes of the {request} reply")]
    Closed { request: String, received: usize },
    #[error("UMAC link protocol: {0}")]
    Protocol(String),
    #[error("UMAC link: {in_flight} is still in flight (one request at a time)")]
    Busy { in_flight: String },
    #[error("UMAC did not answer {request} within {waited:?}")]
    Timeout { request: String, waited: Duration },
    #[error("UMAC refused {command:?}: {error}")]
    Controller { command: String, error: String },
    #[error("UMAC answered {request:?} unexpectedly: {detail}")]
    UnexpectedReply { request: String, detail: String },
    #[error("the controller identifies as {identity}: card ID {cid} is not one this gateway accepts (umac.accepted_cids = {accepted:?}); to accept it, add {cid} to umac.accepted_cids in the configuration")]
    UnknownController {
        identity: String,
        cid: u32,
        accepted: Vec<u32>,
    },
    #[error("rt.timing = \"lockstep\" refused: {reason}; use rt.timing = \"realtime\" with this controller")]
    Lockstep { reason: String },
    #[error("sim-umac did not answer a lockstep exchange by its deadline (umac.connect_timeout_ms); simulated time cannot advance without it")]
    LockstepStalled,
    #[error("set-up refused to overwrite {slot} on the controller: it holds {holds}, which is not this gateway's (free it on the controller, or give the gateway another slot with {key})")]
    SlotTaken {
        slot: String,
        holds: String,
        key: String,
    },
    #[error("DPRAM check at set-up: {0}")]
    Dpram(String),
    #[error("UMAC address {0:?} is not IP:port")]
    Address(String),
}
