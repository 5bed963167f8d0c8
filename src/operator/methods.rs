//! The operator methods: names, their params (unknown keys rejected), and
//! the typed call each one becomes.

use serde::de::DeserializeOwned;
use serde::Deserialize;
use serde_json::{Map, Value};

use super::core::Call;
use super::rpc::{RpcError, METHOD_NOT_FOUND};
use crate::config::ControllerKind;
use crate::control::settings::gains_from_json;

/// Longest raw command passed to the UMAC (its command line buffer).
pub const MAX_PMAC_COMMAND: usize = 255;

/// Every method the socket answers, for `METHOD_NOT_FOUND` messages and docs.
pub const METHODS: [&str; 16] = [
    "status",
    "enable",
    "disable",
    "approach",
    "run",
    "stop",
    "estop",
    "reset",
    "controller.set",
    "gains.get",
    "gains.set",
    "stats",
    "pmac.command",
    "subscribe",
    "unsubscribe",
    "methods",
];

/// What a request asks for.
#[derive(Debug, Clone, PartialEq)]
pub enum Method {
    /// Handled by the core.
    Core(Call),
    /// Telemetry notifications at `rate_hz`.
    Subscribe {
        rate_hz: f64,
    },
    Unsubscribe {
        subscription: u64,
    },
    /// The list of methods.
    Methods,
}

fn params<T: DeserializeOwned>(method: &str, p: Map<String, Value>) -> Result<T, RpcError> {
    serde_path_to_error::deserialize(Value::Object(p)).map_err(|e| {
        let path = e.path().to_string();
        let at = if path == "." {
            String::new()
        } else {
            format!(" at `{path}`")
        };
        RpcError::invalid_params(format!(
            "invalid params for {method}{at}: {}",
            e.into_inner()
        ))
    })
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct NoParams {}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RunParams {
    trajectory: String,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ControllerParams {
    controller: ControllerKind,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct GainsGetParams {
    #[serde(default)]
    controller: Option<ControllerKind>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct GainsSetParams {
    controller: ControllerKind,
    gains: Value,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct PmacParams {
    command: String,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SubscribeParams {
    rate_hz: f64,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct UnsubscribeParams {
    subscription: u64,
}

/// Maps a method name and its params to what must be done.
pub fn parse(method: &str, p: Map<String, Value>) -> Result<Method, RpcError> {
    let simple = |call: Call, p: Map<String, Value>| -> Result<Method, RpcError> {
        params::<NoParams>(method, p)?;
        Ok(Method::Core(call))
    };
    match method {
        "status" => simple(Call::Status, p),
        "enable" => simple(Call::Enable, p),
        "disable" => simple(Call::Disable, p),
        "stop" => simple(Call::Stop, p),
        "estop" => simple(Call::EStop, p),
        "reset" => simple(Call::Reset, p),
        "stats" => simple(Call::Stats, p),
        "methods" => {
            params::<NoParams>(method, p)?;
            Ok(Method::Methods)
        }
        "run" => {
            let RunParams { trajectory } = params(method, p)?;
            Ok(Method::Core(Call::Run { trajectory }))
        }
        "approach" => {
            let RunParams { trajectory } = params(method, p)?;
            Ok(Method::Core(Call::Approach { trajectory }))
        }
        "controller.set" => {
            let ControllerParams { controller } = params(method, p)?;
            Ok(Method::Core(Call::ControllerSet { controller }))
        }
        "gains.get" => {
            let GainsGetParams { controller } = params(method, p)?;
            Ok(Method::Core(Call::GainsGet { controller }))
        }
        "gains.set" => {
            let GainsSetParams { controller, gains } = params(method, p)?;
            let gains = gains_from_json(controller, gains).map_err(|e| {
                RpcError::invalid_params(format!("invalid gains for {controller}: {e}"))
            })?;
            Ok(Method::Core(Call::GainsSet {
                gains: Box::new(gains),
            }))
        }
        "pmac.command" => {
            let PmacParams { command } = params(method, p)?;
            check_pmac_command(&command)?;
            Ok(Method::Core(Call::PmacCommand { command }))
        }
        "subscribe" => {
            let SubscribeParams { rate_hz } = params(method, p)?;
            Ok(Method::Subscribe { rate_hz })
        }
        "unsubscribe" => {
            let UnsubscribeParams { subscription } = params(method, p)?;
            Ok(Method::Unsubscribe { subscription })
        }
        other => Err(RpcError::new(
            METHOD_NOT_FOUND,
            format!(
                "method not found: {other:?}; methods: {}",
                METHODS.join(", ")
            ),
        )),
    }
}

fn check_pmac_command(command: &str) -> Result<(), RpcError> {
    if command.trim().is_empty() {
        return Err(RpcError::invalid_params(
            "invalid params for pmac.command: `command` is empty",
        ));
    }
    if command.len() > MAX_PMAC_COMMAND {
        return Err(RpcError::invalid_params(format!(
            "invalid params for pmac.command: `command` is {} bytes, the UMAC accepts at most {MAX_PMAC_COMMAND}",
            command.len()
        )));
    }
    if let Some((i, c)) = command
        .char_indices()
        .find(|(_, c)| !(c.is_ascii_graphic() || *c == ' '))
    {
        return Err(RpcError::invalid_params(format!(
            "invalid params for pmac.command: `command` has {c:?} at byte {i}; only printable ASCII is sent (one command line, no control characters)"
        )));
    }
    Ok(())
}
