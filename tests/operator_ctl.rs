//! `hcm-gateway ctl` against the real socket server: readable output,
//! `--json` output, and exit codes for success, refusal and no daemon.

#[path = "support/operator_fake_core.rs"]
mod fake_core;

use std::path::Path;
use std::process::{Command, Output};

use fake_core::{frame, test_config, FakeCore};
use hcm_gateway::operator::{spawn_core, OperatorServer, ServerSettings};
use serde_json::{json, Value};

fn ctl(socket: &Path, args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_hcm-gateway"))
        .arg("ctl")
        .arg("--socket")
        .arg(socket)
        .args(args)
        .output()
        .unwrap()
}

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}
fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn ctl_talks_to_the_socket_server() {
    let runtime = tokio::runtime::Runtime::new().unwrap();
    let dir = tempfile::tempdir().unwrap();
    let socket = dir.path().join("gw.sock");
    let config = test_config(&socket);
    let (telemetry_tx, server) = runtime.block_on(async {
        let core = spawn_core(FakeCore::new(&config)).unwrap();
        let (tx, rx) = tokio::sync::watch::channel(frame(42));
        let server =
            OperatorServer::bind(ServerSettings::from(&config.operator), core, rx).unwrap();
        (tx, server)
    });
    runtime.spawn(server.serve(std::future::pending()));

    let o = ctl(&socket, &["status"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = stdout(&o);
    assert!(text.contains("state: idle"), "{text}");
    assert!(text.contains("fault: none"), "{text}");

    let o = ctl(&socket, &["status", "--json"]);
    let v: Value = serde_json::from_str(&stdout(&o)).unwrap();
    assert_eq!(v["state"], "idle");
    assert_eq!(v["link_up"], true);

    // `approach NAME` is refused the same way before `enable`, and names
    // the configured trajectories for an unknown one.
    let o = ctl(&socket, &["approach", "dip"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("send `enable` first"), "{}", stderr(&o));
    let o = ctl(&socket, &["--json", "approach", "nope"]);
    assert_eq!(o.status.code(), Some(1));
    let e: Value = serde_json::from_str(&stdout(&o)).unwrap();
    assert_eq!(e["code"], -32002, "{e}");
    assert_eq!(e["data"]["available"], json!(["dip"]), "{e}");

    // A refusal: exit code 1, the reason on stderr.
    let o = ctl(&socket, &["run", "dip"]);
    assert_eq!(o.status.code(), Some(1));
    let err = stderr(&o);
    assert!(err.contains("-32000 (refused in this state)"), "{err}");
    assert!(err.contains("send `enable` first"), "{err}");
    let o = ctl(&socket, &["--json", "run", "dip"]);
    assert_eq!(o.status.code(), Some(1));
    let e: Value = serde_json::from_str(&stdout(&o)).unwrap();
    assert_eq!(e["code"], -32000);
    assert_eq!(e["data"]["state"], "idle");

    assert!(ctl(&socket, &["enable"]).status.success());
    let o = ctl(&socket, &["run", "dip"]);
    assert!(stdout(&o).contains("state: running"), "{}", stdout(&o));
    let o = ctl(&socket, &["gains.get"]);
    assert!(
        stdout(&o).contains("p3: [150.0000 150.0000"),
        "{}",
        stdout(&o)
    );
    assert!(ctl(&socket, &["estop"]).status.success());
    assert!(ctl(&socket, &["reset"]).status.success());
    let o = ctl(&socket, &["controller.set", "absmc"]);
    assert!(stdout(&o).contains("controller: absmc"), "{}", stdout(&o));
    let gains_file = dir.path().join("gains.json");
    std::fs::write(
        &gains_file,
        r#"{"lambda":2.0,"c1":[1,1,1,1,1,1],"c2":[1,1,1,1,1,1],"k":[1,1,1,1,1,1],"h":[1,1,1,1,1,1]}"#,
    )
    .unwrap();
    let arg = format!("@{}", gains_file.display());
    let o = ctl(&socket, &["gains.set", "--controller", "absmc", &arg]);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = ctl(
        &socket,
        &["gains.set", "--controller", "absmc", r#"{"lambda":1}"#],
    );
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("missing field `c1`"), "{}", stderr(&o));
    let o = ctl(&socket, &["pmac.command", "I10"]);
    assert!(stdout(&o).contains("reply: 3713992"), "{}", stdout(&o));
    let o = ctl(&socket, &["stats"]);
    let text = stdout(&o);
    assert!(text.contains("period:\n"), "{text}");
    assert!(text.contains("  p999: 0.0 µs"), "{text}");
    assert!(text.contains("overruns: 0"), "{text}");
    let o = ctl(&socket, &["call", "fly"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("-32601 (method not found)"));

    telemetry_tx.send(frame(7)).unwrap();
    let o = ctl(
        &socket,
        &["subscribe", "--rate", "100", "--count", "3", "--json"],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let lines: Vec<Value> = stdout(&o)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 3);
    assert_eq!(lines[2]["seq"], 2);
    assert_eq!(lines[2]["sample"]["cycle"], 7);

    // No daemon: exit code 2 and a hint.
    let o = ctl(&dir.path().join("absent.sock"), &["status"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("is hcm-gateway running?"),
        "{}",
        stderr(&o)
    );
    drop(runtime);
}
