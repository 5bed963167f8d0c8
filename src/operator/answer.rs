//! What the daemon core answers to a call, typed: in-process callers (`run`,
//! `demo`, `paper`, the tests) read these values; only the socket turns them
//! into JSON ([`Answer::to_json`], the wire format of docs/operator.md).

use std::fmt;
use std::time::Duration;

use serde_json::{json, Value};

use crate::config::{ControllerKind, AXES, JOINTS};
use crate::control::settings::gains_to_json;
use crate::control::ControllerGains;
use crate::rt::TimingSummary;
use crate::safety::{FaultCause, State};

/// The loop's hold-off shortly before a fault (`status.fault.loop_held_off`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HoldOffView {
    /// How long the loop was held off.
    pub length: Duration,
    /// How long before the fault the hold-off ended.
    pub before_fault: Duration,
}

/// The latched fault as `status` reports it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FaultView {
    pub cause: FaultCause,
    pub loop_held_off: Option<HoldOffView>,
    /// How long after a controller or gains change the fault came, when
    /// within `safety::GAINS_CHANGE_HORIZON`.
    pub after_gains_change: Option<Duration>,
}

impl FaultView {
    /// The fault's code (`FaultCause::code`).
    pub fn code(&self) -> &'static str {
        self.cause.code()
    }
}

/// The words after a fault's reason when the loop was held off before it.
fn held_off_words(h: HoldOffView) -> String {
    format!(
        " ({:.1} ms after the loop was held off {:.1} ms)",
        h.before_fault.as_secs_f64() * 1e3,
        h.length.as_secs_f64() * 1e3
    )
}

/// The words after a fault's reason when it came soon after a controller
/// or gains change.
fn gains_change_words(since: Duration) -> String {
    format!(
        " ({:.1} ms after a controller or gains change: suspect the new gains)",
        since.as_secs_f64() * 1e3
    )
}

impl fmt::Display for FaultView {
    /// The reason, and the loop's hold-off before it when there was one:
    /// the one wording of a fault for the journal, `demo` and `paper`.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.cause)?;
        if let Some(h) = self.loop_held_off {
            f.write_str(&held_off_words(h))?;
        }
        if let Some(since) = self.after_gains_change {
            f.write_str(&gains_change_words(since))?;
        }
        Ok(())
    }
}

/// A `status` reply's `fault` object in the same words as [`FaultView`]'s
/// `Display`, for socket clients (the soak); `None` without a fault.
pub fn wire_fault_text(fault: &Value) -> Option<String> {
    let reason = fault["reason"].as_str()?;
    let held_off = &fault["loop_held_off"];
    let ms = |key: &str| {
        held_off[key]
            .as_f64()
            .map(|v| Duration::from_secs_f64(v / 1e3))
    };
    let mut text = reason.to_string();
    if let Some(length) = ms("length_ms") {
        let h = HoldOffView {
            length,
            before_fault: ms("ended_ms_before").unwrap_or_default(),
        };
        text.push_str(&held_off_words(h));
    }
    if let Some(since) = fault["after_gains_change_ms"].as_f64() {
        text.push_str(&gains_change_words(Duration::from_secs_f64(since / 1e3)));
    }
    Some(text)
}

/// What `status` answers.
#[derive(Debug, Clone, PartialEq)]
pub struct StatusView {
    pub state: State,
    pub link_up: bool,
    pub fault: Option<FaultView>,
    pub controller: ControllerKind,
    /// The trajectory running, stopping or being approached.
    pub trajectory: Option<String>,
    /// The motion is the approach to `trajectory`'s start.
    pub approaching: bool,
    /// The loop's cycle count at the snapshot.
    pub cycle: u64,
    pub missed_cycles: u32,
    pub link_losses: u64,
    /// DPRAM samples not fed on since start (stale: PLC 0 had not scanned;
    /// torn: the read straddled a scan).
    pub stale_samples: u64,
    pub torn_samples: u64,
    /// Why the link is down (the supervisor's last error), while it is.
    pub link_error: Option<String>,
    /// What the last set-up found wrong with the controller's settings for
    /// this loop, though the link runs (dpram mode's RTI slower than the
    /// loop).
    pub link_warning: Option<String>,
    /// Measured positions (m or rad).
    pub position: [f64; AXES],
}

impl StatusView {
    /// Amplifiers on and a trajectory (or its controlled stop) under way.
    pub fn in_motion(&self) -> bool {
        matches!(self.state, State::Running | State::Stopping)
    }

    /// The journal's one-line status: state, link and fault.
    pub fn line(&self) -> String {
        let link = if self.link_up { "link up" } else { "link down" };
        match &self.fault {
            Some(fault) => format!("{}, {link}: {fault}", self.state),
            None => format!("{}, {link}", self.state),
        }
    }

    fn to_json(&self) -> Value {
        json!({
            "state": self.state.name(),
            "link_up": self.link_up,
            "fault": self.fault.as_ref().map(|f| json!({
                "code": f.code(),
                "reason": f.cause.to_string(),
                "loop_held_off": f.loop_held_off.map(|h| json!({
                    "length_ms": h.length.as_secs_f64() * 1e3,
                    "ended_ms_before": h.before_fault.as_secs_f64() * 1e3,
                })),
                "after_gains_change_ms": f.after_gains_change.map(|d| d.as_secs_f64() * 1e3),
            })),
            "controller": self.controller.name(),
            "trajectory": self.trajectory,
            "approaching": self.approaching,
            "cycle": self.cycle,
            "missed_cycles": self.missed_cycles,
            "link_losses": self.link_losses,
            "stale_samples": self.stale_samples,
            "torn_samples": self.torn_samples,
            "link_error": self.link_error,
            "link_warning": self.link_warning,
            "position": self.position,
        })
    }
}

/// The core's answer to one call.
#[derive(Debug, Clone, PartialEq)]
pub enum Answer {
    /// A safety event, `run` or `approach`: the state after it.
    State(State),
    Status(Box<StatusView>),
    /// `controller.set`: the law now active.
    Controller(ControllerKind),
    /// `gains.get` / `gains.set`: a law's gains.
    Gains(Box<ControllerGains<JOINTS>>),
    Stats(Box<TimingSummary>),
    /// `pmac.command`: the controller's reply text.
    PmacReply(String),
}

impl Answer {
    /// The state, for an answer that is one.
    pub fn state(&self) -> Option<State> {
        match self {
            Self::State(s) => Some(*s),
            Self::Status(s) => Some(s.state),
            _ => None,
        }
    }

    /// The answer as the socket sends it (`result` of the JSON-RPC reply).
    pub fn to_json(&self) -> Value {
        match self {
            Self::State(s) => json!({ "state": s.name() }),
            Self::Status(s) => s.to_json(),
            Self::Controller(k) => json!({ "controller": k.name() }),
            Self::Gains(g) => json!({ "controller": g.name(), "gains": gains_to_json(g) }),
            Self::Stats(t) => serde_json::to_value(t).unwrap_or(Value::Null),
            Self::PmacReply(reply) => json!({ "reply": reply }),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn idle() -> StatusView {
        StatusView {
            state: State::Idle,
            link_up: true,
            fault: None,
            controller: ControllerKind::AbsmcNdo,
            trajectory: None,
            approaching: false,
            cycle: 7,
            missed_cycles: 0,
            link_losses: 0,
            stale_samples: 0,
            torn_samples: 0,
            link_error: None,
            link_warning: None,
            position: [0.0; AXES],
        }
    }

    #[test]
    fn the_status_line_names_the_fault_and_a_hold_off_before_it() {
        let mut s = idle();
        assert_eq!(s.line(), "idle, link up");
        s.state = State::Fault;
        s.fault = Some(FaultView {
            cause: FaultCause::EmergencyStop,
            loop_held_off: None,
            after_gains_change: None,
        });
        let reason = FaultCause::EmergencyStop.to_string();
        assert_eq!(s.line(), format!("fault, link up: {reason}"));
        s.fault.as_mut().unwrap().loop_held_off = Some(HoldOffView {
            length: Duration::from_micros(31_250),
            before_fault: Duration::from_millis(12),
        });
        assert_eq!(
            s.line(),
            format!("fault, link up: {reason} (12.0 ms after the loop was held off 31.2 ms)")
        );
        s.fault.as_mut().unwrap().after_gains_change = Some(Duration::from_millis(20));
        assert_eq!(
            s.line(),
            format!("fault, link up: {reason} (12.0 ms after the loop was held off 31.2 ms) (20.0 ms after a controller or gains change: suspect the new gains)")
        );
        let wire = Answer::Status(Box::new(s.clone())).to_json();
        assert_eq!(
            wire_fault_text(&wire["fault"]).as_deref(),
            Some(s.fault.unwrap().to_string().as_str()),
            "socket clients word a fault as the daemon does"
        );
        s.link_up = false;
        assert!(s.line().starts_with("fault, link down: "));
    }

    #[test]
    fn status_on_the_wire_keeps_its_documented_keys() {
        let mut s = idle();
        s.fault = Some(FaultView {
            cause: FaultCause::LinkLost,
            loop_held_off: Some(HoldOffView {
                length: Duration::from_millis(20),
                before_fault: Duration::from_millis(1),
            }),
            after_gains_change: None,
        });
        let v = Answer::Status(Box::new(s)).to_json();
        let mut keys: Vec<&str> = v.as_object().unwrap().keys().map(String::as_str).collect();
        keys.sort_unstable();
        assert_eq!(
            keys,
            [
                "approaching",
                "controller",
                "cycle",
                "fault",
                "link_error",
                "link_losses",
                "link_up",
                "link_warning",
                "missed_cycles",
                "position",
                "stale_samples",
                "state",
                "torn_samples",
                "trajectory"
            ]
        );
        assert_eq!(v["state"], "idle");
        assert_eq!(v["controller"], "absmc-ndo");
        assert_eq!(v["fault"]["code"], "link_lost");
        assert_eq!(v["fault"]["loop_held_off"]["length_ms"], 20.0);
        assert_eq!(v["position"].as_array().unwrap().len(), AXES);
    }

    #[test]
    fn a_state_answer_is_the_state_name() {
        assert_eq!(
            Answer::State(State::Enabled).to_json(),
            json!({ "state": "enabled" })
        );
        assert_eq!(Answer::State(State::Running).state(), Some(State::Running));
        assert_eq!(Answer::PmacReply("1".into()).state(), None);
    }
}
