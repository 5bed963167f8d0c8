//! The operator socket's request handling, line by line, without the socket:
//! `rpc::parse`, `methods::parse` and a core, glued as the server's
//! connection loop glues them (whitespace-only lines skipped, a reply only
//! for requests with an id and for malformed lines). The core is a stand-in
//! for the daemon's loop core: the socket tests' `FakeCore` (the real safety
//! state machine, the shipped gains, a `dip` trajectory, a scripted UMAC).

use std::sync::OnceLock;

use hcm_gateway::config::Config;
use hcm_gateway::control::settings::{gains_from_json, gains_to_json};
use hcm_gateway::operator::methods::{self, Method};
use hcm_gateway::operator::rpc::{self, RpcError};
use hcm_gateway::operator::{Call, Core};
use hcm_gateway::safety::State;
use serde_json::{json, Map, Value};

/// Lines of one input handled in order (one connection's requests).
pub const MAX_LINES: usize = 16;

/// The JSON-RPC error codes `docs/operator.md` documents (its table has no
/// −32603 internal error: the socket must never send one).
const DOCUMENTED_CODES: [i64; 10] = [
    rpc::PARSE_ERROR,
    rpc::INVALID_REQUEST,
    rpc::METHOD_NOT_FOUND,
    rpc::INVALID_PARAMS,
    rpc::REFUSED_IN_STATE,
    rpc::TOO_MANY_CLIENTS,
    rpc::UNKNOWN_TRAJECTORY,
    rpc::LINK_ERROR,
    rpc::CORE_UNAVAILABLE,
    rpc::TOO_MANY_SUBSCRIPTIONS,
];

/// The daemon's socket tests' core: the real safety state machine, the
/// configured controllers and trajectories, a scripted UMAC for
/// `pmac.command` (shared with `tests/`, not copied).
#[allow(dead_code)] // `test_config` and `frame` serve the socket tests only.
#[path = "../../tests/support/operator_fake_core.rs"]
mod fake_core;

pub use fake_core::FakeCore;

/// The fake core on the shipped configuration with a `dip` trajectory: Idle.
/// (The configuration is parsed once: parsing costs more than a request.)
pub fn stand_in_core() -> FakeCore {
    static CONFIG: OnceLock<Config> = OnceLock::new();
    let config = CONFIG.get_or_init(|| {
        let text = include_str!("../../config/hcm-gateway.toml");
        let mut config = Config::parse(text, "config/hcm-gateway.toml".as_ref())
            .unwrap_or_else(|e| panic!("the shipped configuration does not parse: {e}"));
        config.trajectories.insert("dip".into(), "dip.toml".into());
        config
    });
    let core = FakeCore::new(config);
    assert_eq!(core.safety.state(), State::Idle);
    core
}

/// What the connection loop would do with one line: the reply line, if any.
/// Subscriptions need the connection's tasks: for `subscribe` and
/// `unsubscribe` only the parse is exercised and no reply is produced.
pub fn handle_line(core: &mut impl Core, line: &[u8]) -> Option<String> {
    let line = line.strip_suffix(b"\r").unwrap_or(line);
    if line.iter().all(u8::is_ascii_whitespace) {
        return None;
    }
    let request = match rpc::parse(line) {
        Err(m) => return Some(rpc::error(&m.id, &m.error)),
        Ok(request) => request,
    };
    let outcome: Result<Value, RpcError> = match methods::parse(&request.method, request.params) {
        Err(e) => Err(e),
        Ok(Method::Core(call)) => {
            check_call(&call);
            core.call(call).map_err(|e| e.to_rpc())
        }
        Ok(Method::Methods) => Ok(json!(methods::METHODS)),
        Ok(Method::Subscribe { .. } | Method::Unsubscribe { .. }) => return None,
    };
    request.id.map(|id| match outcome {
        Ok(result) => rpc::result(&id, result),
        Err(e) => rpc::error(&id, &e),
    })
}

/// What a parsed call must satisfy whatever the line was.
fn check_call(call: &Call) {
    match call {
        Call::GainsSet { gains } => {
            let again = gains_from_json(gains.law(), gains_to_json(gains));
            assert_eq!(
                again.as_ref(),
                Ok(&**gains),
                "accepted gains do not round-trip through their JSON form"
            );
        }
        Call::PmacCommand { command } => {
            assert!(!command.trim().is_empty() && command.len() <= methods::MAX_PMAC_COMMAND);
            assert!(
                command.bytes().all(|b| b == b' ' || b.is_ascii_graphic()),
                "pmac.command passed {command:?}"
            );
        }
        _ => {}
    }
}

/// The id a reply to `line` must carry, found independently of `rpc::parse`:
/// the request's `id` member when the line is a JSON object whose id is a
/// string, a number or null, else null.
fn expected_id(line: &[u8]) -> Value {
    match serde_json::from_slice::<Value>(line) {
        Ok(Value::Object(o)) => match o.get("id") {
            Some(id @ (Value::Null | Value::Number(_) | Value::String(_))) => id.clone(),
            _ => Value::Null,
        },
        _ => Value::Null,
    }
}

/// A reply line is one JSON-RPC 2.0 response object: `jsonrpc`, `id` and
/// exactly one of `result` and `error`; an error has a documented code and
/// a non-empty message.
fn check_reply(reply: &str, expected_id: &Value) {
    assert!(!reply.contains('\n'), "a reply spans lines: {reply:?}");
    let value: Value = serde_json::from_str(reply)
        .unwrap_or_else(|e| panic!("the reply is not JSON ({e}): {reply:?}"));
    let Value::Object(o) = value else {
        panic!("the reply is not an object: {reply}")
    };
    assert_eq!(o.get("jsonrpc"), Some(&json!("2.0")), "{reply}");
    let id = o.get("id").unwrap_or_else(|| panic!("no id: {reply}"));
    assert_eq!(id, expected_id, "the reply's id: {reply}");
    let members: Vec<&str> = o.keys().map(String::as_str).collect();
    match (o.get("result"), o.get("error")) {
        (Some(_), None) => assert_eq!(members.len(), 3, "{reply}"),
        (None, Some(Value::Object(e))) => {
            assert_eq!(members.len(), 3, "{reply}");
            check_error(e, reply);
        }
        _ => panic!("not exactly one of result and error: {reply}"),
    }
}

fn check_error(e: &Map<String, Value>, reply: &str) {
    let code = e.get("code").and_then(Value::as_i64);
    assert!(
        code.is_some_and(|c| DOCUMENTED_CODES.contains(&c)),
        "undocumented error code: {reply}"
    );
    assert!(
        e.get("message")
            .and_then(Value::as_str)
            .is_some_and(|m| !m.is_empty()),
        "error without a message: {reply}"
    );
    assert!(
        e.keys()
            .all(|k| matches!(k.as_str(), "code" | "message" | "data")),
        "{reply}"
    );
    // The documented `data` of the two errors that carry one.
    let data = e.get("data");
    match code {
        Some(rpc::REFUSED_IN_STATE) => assert!(
            data.and_then(|d| d.get("state"))
                .is_some_and(Value::is_string)
                && data
                    .and_then(|d| d.get("reason"))
                    .is_some_and(Value::is_string),
            "a refusal without data.state and data.reason: {reply}"
        ),
        Some(rpc::UNKNOWN_TRAJECTORY) => assert!(
            data.and_then(|d| d.get("available"))
                .is_some_and(Value::is_array),
            "an unknown trajectory without data.available: {reply}"
        ),
        _ => {}
    }
}

/// Handles each line of `data` (at most `MAX_LINES`) on one stand-in core.
/// Checks: no panic; a line that is not a well-formed request always gets an
/// error reply; every reply is one JSON-RPC 2.0 response with the request's
/// id (or null) and a documented error form; a well-formed notification gets
/// no reply; accepted gains round-trip; the core's state is always a named
/// safety state.
pub fn request_lines(data: &[u8]) {
    let mut core = stand_in_core();
    for raw in data.split(|&b| b == b'\n').take(MAX_LINES) {
        let line = raw.strip_suffix(b"\r").unwrap_or(raw);
        let reply = handle_line(&mut core, line);
        let blank = line.iter().all(u8::is_ascii_whitespace);
        let parsed = rpc::parse(line);
        match (&reply, &parsed) {
            (Some(r), _) => check_reply(r, &expected_id(line)),
            (None, Err(_)) => assert!(blank, "no reply to a malformed line {line:?}"),
            (None, Ok(request)) => {
                let subscription = matches!(request.method.as_str(), "subscribe" | "unsubscribe");
                assert!(
                    blank || subscription || request.id.is_none(),
                    "no reply to a request with an id: {line:?}"
                );
            }
        }
        if let (Some(r), Ok(request)) = (&reply, &parsed) {
            assert!(request.id.is_some(), "a reply to a notification: {r}");
        }
    }
    assert!(!core.safety.state().name().is_empty());
}
