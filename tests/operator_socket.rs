//! The operator socket end to end over a real Unix socket: every method,
//! every error class, bounded lines, several clients, telemetry, and
//! survival of 10 000 malformed lines, overlong lines and abrupt disconnects.

#[path = "support/operator_fake_core.rs"]
mod fake_core;
#[path = "support/socket_client.rs"]
mod socket_client;

use std::os::unix::fs::{FileTypeExt, PermissionsExt};
use std::path::PathBuf;
use std::time::Duration;

use fake_core::{frame, test_config, FakeCore};
use hcm_gateway::operator::{spawn_core, OperatorError, OperatorServer, ServerSettings};
use serde_json::{json, Value};
use socket_client::Client;
use tokio::io::{AsyncBufReadExt, AsyncWriteExt, BufReader};
use tokio::net::UnixStream;
use tokio::sync::{oneshot, watch};

struct Running {
    path: PathBuf,
    telemetry: watch::Sender<hcm_gateway::operator::TelemetryFrame>,
    stop: Option<oneshot::Sender<()>>,
    task: tokio::task::JoinHandle<()>,
    _dir: tempfile::TempDir,
}

async fn start(edit: impl FnOnce(&mut ServerSettings)) -> Running {
    let dir = tempfile::tempdir().unwrap();
    // A directory that does not exist yet: the server creates it.
    let path = dir.path().join("run/hcm-gateway.sock");
    let config = test_config(&path);
    let mut settings = ServerSettings::from(&config.operator);
    settings.max_line_bytes = 4096;
    edit(&mut settings);
    let core = spawn_core(FakeCore::new(&config)).unwrap();
    let (telemetry, rx) = watch::channel(frame(0));
    let server = OperatorServer::bind(settings, core, rx).unwrap();
    let (stop_tx, stop_rx) = oneshot::channel();
    let task = tokio::spawn(server.serve(async {
        let _ = stop_rx.await;
    }));
    Running {
        path,
        telemetry,
        stop: Some(stop_tx),
        task,
        _dir: dir,
    }
}

impl Running {
    async fn shutdown(mut self) {
        self.stop.take().unwrap().send(()).unwrap();
        self.task.await.unwrap();
        assert!(
            !self.path.exists(),
            "the socket file is removed at shutdown"
        );
    }
}

#[tokio::test]
async fn socket_is_created_with_mode_0660_and_every_method_works() {
    let server = start(|_| {}).await;
    let meta = std::fs::metadata(&server.path).unwrap();
    assert!(meta.file_type().is_socket());
    assert_eq!(meta.permissions().mode() & 0o777, 0o660);

    let mut c = Client::connect(&server.path).await;
    assert_eq!(c.ok("status", json!({})).await["state"], "idle");
    let (code, msg) = c.err("run", json!({ "trajectory": "dip" })).await;
    assert_eq!(code, -32000);
    assert!(msg.contains("enable"), "{msg}");
    assert_eq!(c.ok("enable", json!({})).await["state"], "enabled");
    let (code, msg) = c.err("run", json!({ "trajectory": "nope" })).await;
    assert_eq!(code, -32002);
    assert!(msg.contains("available: dip"), "{msg}");
    assert_eq!(
        c.ok("run", json!({ "trajectory": "dip" })).await["state"],
        "running"
    );
    let gains = c.ok("gains.get", json!({})).await;
    assert_eq!(gains["controller"], "absmc-ndo2");
    assert_eq!(gains["gains"]["observer"]["p2"][0], 150.0);
    let (code, msg) = c
        .err(
            "gains.set",
            json!({ "controller": "absmc-ndo2", "gains": gains["gains"] }),
        )
        .await;
    assert_eq!(code, -32000, "{msg}");
    assert!(msg.starts_with("refused while running"), "{msg}");
    let (code, _) = c.err("controller.set", json!({ "controller": "bc" })).await;
    assert_eq!(code, -32000);
    let (code, _) = c.err("pmac.command", json!({ "command": "I10" })).await;
    assert_eq!(code, -32000);
    assert_eq!(c.ok("stop", json!({})).await["state"], "stopping");
    let (code, _) = c.err("disable", json!({})).await;
    assert_eq!(code, -32000);
    assert_eq!(c.ok("estop", json!({})).await["state"], "fault");
    let status = c.ok("status", json!({})).await;
    assert_eq!(status["fault"]["code"], "emergency_stop");
    assert_eq!(
        status["fault"]["reason"],
        "emergency stop requested by an operator"
    );
    let (code, msg) = c.err("enable", json!({})).await;
    assert_eq!(code, -32000);
    assert!(msg.contains("reset"), "{msg}");
    assert_eq!(c.ok("reset", json!({})).await["state"], "idle");
    assert_eq!(
        c.ok("controller.set", json!({ "controller": "absmc-ndo2" }))
            .await["controller"],
        "absmc-ndo2"
    );
    let ndo2 = c.ok("gains.get", json!({})).await;
    assert_eq!(ndo2["controller"], "absmc-ndo2");
    assert_eq!(ndo2["gains"]["output_delay_periods"], "link");
    let mut bad = ndo2["gains"].clone();
    bad["output_delay_periods"] = json!(-1.0);
    let (code, msg) = c
        .err(
            "gains.set",
            json!({ "controller": "absmc-ndo2", "gains": bad }),
        )
        .await;
    assert_eq!(code, -32602);
    assert!(msg.contains("key `output_delay_periods`"), "{msg}");
    assert_eq!(
        c.ok("controller.set", json!({ "controller": "bc" })).await["controller"],
        "bc"
    );
    let bc = c.ok("gains.get", json!({})).await;
    assert_eq!(bc["controller"], "bc");
    let mut new = bc["gains"].clone();
    new["c3"][0] = json!(20.0);
    let set = c
        .ok("gains.set", json!({ "controller": "bc", "gains": new }))
        .await;
    assert_eq!(set["gains"]["c3"][0], 20.0);
    assert_eq!(
        c.ok("gains.get", json!({ "controller": "bc" })).await["gains"]["c3"][0],
        20.0
    );
    let mut bad = new.clone();
    bad["c1"][3] = json!(-1.0);
    let (code, msg) = c
        .err("gains.set", json!({ "controller": "bc", "gains": bad }))
        .await;
    assert_eq!(code, -32602);
    assert!(msg.contains("key `c1[3]`"), "{msg}");
    assert_eq!(
        c.ok("pmac.command", json!({ "command": "I10" })).await["reply"],
        "3713992"
    );
    let (code, msg) = c.err("pmac.command", json!({ "command": "FOO" })).await;
    assert_eq!(code, -32003);
    assert!(msg.contains("ERR003"), "{msg}");
    let (code, msg) = c
        .err("pmac.command", json!({ "command": "I10\r#1J+" }))
        .await;
    assert_eq!(code, -32602);
    assert!(msg.contains("control characters"), "{msg}");
    let stats = c.ok("stats", json!({})).await;
    assert!(stats["period"]["p99_ns"].is_u64());
    assert_eq!(
        stats["notifications_dropped"],
        json!({ "all_clients": 0, "this_connection": 0 })
    );
    let methods = c.ok("methods", json!({})).await;
    assert_eq!(methods.as_array().unwrap().len(), 16);
    assert!(methods.as_array().unwrap().contains(&json!("approach")));
    server.shutdown().await;
}

#[tokio::test]
async fn every_error_class_has_its_code() {
    let server = start(|_| {}).await;
    let mut c = Client::connect(&server.path).await;
    let cases: &[(&[u8], i64, &str)] = &[
        (b"{not json", -32700, "parse error"),
        (b"\xff\xfe\x00garbage", -32700, "parse error"),
        (b"[1,2]", -32600, "batches are not supported"),
        (b"42", -32600, "expected a JSON object"),
        (
            br#"{"id":1,"method":"status"}"#,
            -32600,
            "\"jsonrpc\" must be \"2.0\"",
        ),
        (
            br#"{"jsonrpc":"2.0","id":2}"#,
            -32600,
            "\"method\" must be a string",
        ),
        (
            br#"{"jsonrpc":"2.0","id":[1],"method":"status"}"#,
            -32600,
            "\"id\" must be",
        ),
        (
            br#"{"jsonrpc":"2.0","id":3,"method":"status","params":5}"#,
            -32600,
            "\"params\" must be an object",
        ),
        (
            br#"{"jsonrpc":"2.0","id":4,"method":"status","extra":1}"#,
            -32600,
            "unknown member",
        ),
        (
            br#"{"jsonrpc":"2.0","id":12,"method":"status","method":"estop"}"#,
            -32600,
            "key \"method\" appears more than once",
        ),
        (
            br#"{"jsonrpc":"2.0","id":13,"method":"gains.set","params":{"controller":"bc","controller":"absmc"}}"#,
            -32600,
            "key \"params.controller\" appears more than once",
        ),
        (
            br#"{"jsonrpc":"2.0","id":5,"method":"fly"}"#,
            -32601,
            "method not found: \"fly\"",
        ),
        (
            br#"{"jsonrpc":"2.0","id":6,"method":"run","params":{}}"#,
            -32602,
            "missing field `trajectory`",
        ),
        (
            br#"{"jsonrpc":"2.0","id":7,"method":"status","params":{"x":1}}"#,
            -32602,
            "unknown field `x`",
        ),
        (
            br#"{"jsonrpc":"2.0","id":8,"method":"run","params":["dip"]}"#,
            -32602,
            "named fields",
        ),
        (
            br#"{"jsonrpc":"2.0","id":9,"method":"controller.set","params":{"controller":"pid"}}"#,
            -32602,
            "unknown variant `pid`",
        ),
        (
            br#"{"jsonrpc":"2.0","id":10,"method":"subscribe","params":{"rate_hz":1e6}}"#,
            -32602,
            "rate_hz",
        ),
        (
            br#"{"jsonrpc":"2.0","id":11,"method":"unsubscribe","params":{"subscription":99}}"#,
            -32602,
            "no subscription 99",
        ),
    ];
    for (line, code, text) in cases {
        c.send_line(line).await;
        let r = c.read().await;
        assert_eq!(
            r["error"]["code"],
            json!(code),
            "{}: {r}",
            String::from_utf8_lossy(line)
        );
        let msg = r["error"]["message"].as_str().unwrap();
        assert!(msg.contains(text), "{msg:?} lacks {text:?}");
    }
    // The duplicate `method` did not run `estop` (nor `status`).
    assert_eq!(c.ok("status", json!({})).await["state"], "idle");
    // The id is echoed whenever it could be read.
    c.send_line(br#"{"jsonrpc":"2.0","id":"abc","method":"fly"}"#)
        .await;
    assert_eq!(c.read().await["id"], "abc");
    // A notification (no id) gets no reply but is carried out.
    c.send_line(br#"{"jsonrpc":"2.0","method":"estop"}"#).await;
    c.send_line(br#"{"jsonrpc":"2.0","method":"no.such.method"}"#)
        .await;
    // Blank lines are ignored.
    c.send_line(b"   ").await;
    assert_eq!(c.ok("status", json!({})).await["state"], "fault");
    server.shutdown().await;
}

#[tokio::test]
async fn survives_ten_thousand_malformed_lines_overlong_lines_and_abrupt_disconnects() {
    let server = start(|s| s.max_line_bytes = 1024).await;
    // 10 000 malformed lines, written while the replies are read.
    let malformed: Vec<Vec<u8>> = (0..10_000)
        .map(|i| match i % 8 {
            0 => b"{".to_vec(),
            1 => vec![0xff, 0x00, 0x80, b'x'],
            2 => format!(r#"{{"jsonrpc":"1.0","id":{i},"method":"status"}}"#).into_bytes(),
            3 => format!(r#"{{"jsonrpc":"2.0","id":{i},"method":"x{i}"}}"#).into_bytes(),
            4 => format!(
                r#"{{"jsonrpc":"2.0","id":{i},"method":"run","params":{{"trajectory":{i}}}}}"#
            )
            .into_bytes(),
            5 => b"[]".to_vec(),
            6 => b"null".to_vec(),
            _ => format!(
                r#"{{"jsonrpc":"2.0","id":{i},"method":"pmac.command","params":{{"command":""}}}}"#
            )
            .into_bytes(),
        })
        .collect();
    let (r, mut w) = UnixStream::connect(&server.path)
        .await
        .unwrap()
        .into_split();
    let writer = tokio::spawn(async move {
        for line in &malformed {
            w.write_all(line).await.unwrap();
            w.write_all(b"\n").await.unwrap();
        }
        // Overlong lines: one of 1 MiB, and one split over many writes.
        w.write_all(&vec![b'a'; 1 << 20]).await.unwrap();
        w.write_all(b"\n").await.unwrap();
        for _ in 0..64 {
            w.write_all(&[b'{'; 100]).await.unwrap();
        }
        w.write_all(b"\n").await.unwrap();
        w.write_all(br#"{"jsonrpc":"2.0","id":"after","method":"status"}"#)
            .await
            .unwrap();
        w.write_all(b"\n").await.unwrap();
        w
    });
    let mut reader = BufReader::new(r);
    let mut errors = 0;
    let mut overlong = 0;
    let mut line = String::new();
    loop {
        line.clear();
        let n = tokio::time::timeout(Duration::from_secs(20), reader.read_line(&mut line))
            .await
            .expect("replies keep coming")
            .unwrap();
        assert!(n > 0);
        let v: Value = serde_json::from_str(&line).unwrap();
        if v["id"] == "after" {
            assert_eq!(v["result"]["state"], "idle");
            break;
        }
        let code = v["error"]["code"].as_i64().unwrap();
        assert!((-32700..=-32600).contains(&code), "{v}");
        if v["error"]["message"]
            .as_str()
            .unwrap()
            .contains("line longer than 1024 bytes")
        {
            overlong += 1;
        } else {
            errors += 1;
        }
    }
    assert_eq!(errors, 10_000, "one error reply per malformed line");
    assert_eq!(overlong, 2);
    drop(writer.await.unwrap());

    // Abrupt disconnects: mid-line, mid-overlong-line, right after a request.
    // (A write may fail when the server is momentarily full and has already
    // refused the connection; that is one more abrupt end.)
    for i in 0..50 {
        let mut s = UnixStream::connect(&server.path).await.unwrap();
        let bytes: Vec<u8> = match i % 3 {
            0 => br#"{"jsonrpc":"2.0","id":1,"meth"#.to_vec(),
            1 => vec![b'z'; 5000],
            _ => b"{\"jsonrpc\":\"2.0\",\"id\":1,\"method\":\"status\"}\n".to_vec(),
        };
        let _ = s.write_all(&bytes).await;
        drop(s);
    }
    // A client that subscribes and vanishes without reading.
    let mut s = UnixStream::connect(&server.path).await.unwrap();
    s.write_all(
        b"{\"jsonrpc\":\"2.0\",\"id\":1,\"method\":\"subscribe\",\"params\":{\"rate_hz\":200}}\n",
    )
    .await
    .unwrap();
    tokio::time::sleep(Duration::from_millis(50)).await;
    drop(s);

    // The server is still up: `status` answers (once the vanished
    // clients' places are freed, if they were all taken; a 60 s backstop).
    let end = std::time::Instant::now() + Duration::from_secs(60);
    loop {
        let mut c = Client::connect(&server.path).await;
        c.send_line(br#"{"jsonrpc":"2.0","id":1,"method":"status"}"#)
            .await;
        let r = c.read().await;
        if r["error"]["code"] == -32001 && std::time::Instant::now() < end {
            tokio::time::sleep(Duration::from_millis(20)).await;
            continue;
        }
        assert_eq!(r["result"]["state"], "idle", "{r}");
        break;
    }
    server.shutdown().await;
}

#[tokio::test]
async fn several_clients_up_to_the_limit() {
    let server = start(|s| {
        s.max_clients = 3;
        s.reserved_clients = 1;
    })
    .await;
    let mut clients = vec![];
    for _ in 0..3 {
        let mut c = Client::connect(&server.path).await;
        c.ok("status", json!({})).await;
        clients.push(c);
    }
    // One client's command is seen by the others.
    clients[0].ok("enable", json!({})).await;
    assert_eq!(clients[2].ok("status", json!({})).await["state"], "enabled");
    // The fourth holds the reserved place (safe calls only), the fifth is
    // refused.
    let mut fourth = Client::connect(&server.path).await;
    assert_eq!(fourth.ok("status", json!({})).await["state"], "enabled");
    let mut fifth = Client::connect(&server.path).await;
    let r = fifth.read().await;
    assert_eq!(r["error"]["code"], -32001);
    assert!(r["error"]["message"]
        .as_str()
        .unwrap()
        .contains("at most 3"));
    drop(fourth);
    drop(clients.pop());
    // The freed place is taken by a new client (a 60 s backstop: the
    // server frees it when it sees the connection close).
    let mut again = None;
    let end = std::time::Instant::now() + Duration::from_secs(60);
    while std::time::Instant::now() < end {
        let mut c = Client::connect(&server.path).await;
        c.send_line(br#"{"jsonrpc":"2.0","id":1,"method":"status"}"#)
            .await;
        let r = c.read().await;
        if r.get("result").is_some() {
            again = Some(c);
            break;
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    assert!(again.is_some(), "a place frees up when a client leaves");
    server.shutdown().await;
}

#[tokio::test]
async fn telemetry_subscriptions_are_paced_and_numbered() {
    let server = start(|_| {}).await;
    let mut c = Client::connect(&server.path).await;
    // Before the subscription's pacing starts: its ticks come no earlier.
    let start = std::time::Instant::now();
    let sub = c.ok("subscribe", json!({ "rate_hz": 50.0 })).await;
    let id = sub["subscription"].as_u64().unwrap();
    server.telemetry.send(frame(1234)).unwrap();
    let mut seqs = vec![];
    while seqs.len() < 10 {
        let n = c.read().await;
        assert_eq!(n["method"], "telemetry");
        assert!(n.get("id").is_none(), "notifications carry no id");
        assert_eq!(n["params"]["subscription"], id);
        seqs.push(n["params"]["seq"].as_u64().unwrap());
        if seqs.len() > 1 {
            assert_eq!(n["params"]["sample"]["cycle"], 1234);
            assert_eq!(
                n["params"]["sample"]["position"].as_array().unwrap().len(),
                8
            );
        }
    }
    let elapsed = start.elapsed();
    assert_eq!(seqs, (0..10).collect::<Vec<_>>());
    // 10 notifications at 50 Hz: the first is immediate, the others on a
    // 20 ms grid from it (a late tick is skipped, never made up early), so
    // the tenth comes 180 ms after `start` at the soonest, however loaded
    // the host.
    assert!(elapsed >= Duration::from_millis(180), "{elapsed:?}");
    let r = c.ok("unsubscribe", json!({ "subscription": id })).await;
    assert_eq!(r["subscription"], id);
    // After the reply, at most notifications already queued arrive; then quiet.
    tokio::time::sleep(Duration::from_millis(100)).await;
    let status = c.call("status", json!({})).await;
    let mut extra = 0;
    let mut reply = status;
    while reply.get("method").is_some() {
        extra += 1;
        reply = c.read().await;
    }
    assert!(reply["result"]["state"].is_string());
    assert!(extra <= 1, "{extra} notifications after unsubscribe");
    let subs = (0..4).map(|_| json!({ "rate_hz": 1.0 }));
    // Each new subscription's first notification is immediate and may
    // arrive before the next call's reply.
    for p in subs {
        let r = c.call_past_notifications("subscribe", p).await;
        assert!(r.get("error").is_none(), "{r}");
    }
    let r = c
        .call_past_notifications("subscribe", json!({ "rate_hz": 1.0 }))
        .await;
    assert_eq!(r["error"]["code"], -32005);
    server.shutdown().await;
}

#[tokio::test]
async fn stale_socket_is_replaced_but_a_live_one_or_a_file_is_not() {
    let server = start(|_| {}).await;
    let config = test_config(&server.path);
    let settings = ServerSettings::from(&config.operator);
    let core = spawn_core(FakeCore::new(&config)).unwrap();
    let (_tx, rx) = watch::channel(frame(0));
    match OperatorServer::bind(settings.clone(), core.clone(), rx.clone()) {
        Err(OperatorError::InUse { .. }) => {}
        Err(e) => panic!("{e}"),
        Ok(_) => panic!("bound over a live socket"),
    }
    server.shutdown().await;
    // A stale socket file: left behind by a listener that is gone.
    let dir = tempfile::tempdir().unwrap();
    let stale = dir.path().join("stale.sock");
    drop(std::os::unix::net::UnixListener::bind(&stale).unwrap());
    assert!(stale.exists());
    let mut s2 = settings.clone();
    s2.socket_path = stale.clone();
    let bound = OperatorServer::bind(s2, core.clone(), rx.clone()).unwrap();
    assert_eq!(bound.path(), stale);
    let file = dir.path().join("plain");
    std::fs::write(&file, "keep me").unwrap();
    let mut s3 = settings;
    s3.socket_path = file.clone();
    match OperatorServer::bind(s3, core, rx) {
        Err(e @ OperatorError::NotASocket { .. }) => {
            assert!(e.to_string().contains("not a socket"))
        }
        Err(e) => panic!("{e}"),
        Ok(_) => panic!("replaced a regular file"),
    }
    assert_eq!(std::fs::read_to_string(&file).unwrap(), "keep me");
}

/// Connects until a client gets a regular place (its `enable` is carried
/// out, not refused as on a reserved place); a 60 s backstop: the server
/// frees a place when the connection holding it has ended.
async fn regular_place(path: &std::path::Path) -> Client {
    let end = std::time::Instant::now() + Duration::from_secs(60);
    loop {
        let mut c = Client::connect(path).await;
        c.send_line(br#"{"jsonrpc":"2.0","id":1,"method":"disable"}"#)
            .await;
        let r = c.read().await;
        if r.get("result").is_some() {
            return c;
        }
        assert!(std::time::Instant::now() < end, "no place freed: {r}");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

/// Issue 12: 16 silent connections (max_clients) kept `estop` out. Now the
/// places beyond `max_clients` answer the safe calls, and `ctl` prints the
/// server's refusal when even those are taken.
#[tokio::test]
async fn estop_gets_through_when_every_place_is_held_by_a_silent_client() {
    let server = start(|s| {
        s.max_clients = 3;
        s.reserved_clients = 1;
    })
    .await;
    let mut c = Client::connect(&server.path).await;
    c.ok("enable", json!({})).await;
    // Two more regular clients that never send anything: all three places taken.
    let silent: Vec<UnixStream> = {
        let mut v = vec![];
        for _ in 0..2 {
            v.push(UnixStream::connect(&server.path).await.unwrap());
        }
        v
    };
    let mut reserved = Client::connect(&server.path).await;
    let (code, msg) = reserved.err("run", json!({ "trajectory": "dip" })).await;
    assert_eq!(code, -32001, "{msg}");
    assert!(msg.contains("reserved for stopping the machine"), "{msg}");
    assert!(
        msg.contains("status, stats, gains.get, stop, disable, estop"),
        "{msg}"
    );
    let (code, _) = reserved.err("subscribe", json!({ "rate_hz": 1.0 })).await;
    assert_eq!(code, -32001);
    assert_eq!(reserved.ok("status", json!({})).await["state"], "enabled");
    // The server's idle clock for this place starts no earlier than this.
    let quiet = std::time::Instant::now();
    assert_eq!(reserved.ok("estop", json!({})).await["state"], "fault");
    assert_eq!(
        c.ok("status", json!({})).await["fault"]["code"],
        "emergency_stop"
    );

    // Every place taken, the reserved one too: `ctl estop` gets the
    // server's error, not "Broken pipe".
    let path = server.path.clone();
    let out = tokio::task::spawn_blocking(move || {
        std::process::Command::new(env!("CARGO_BIN_EXE_hcm-gateway"))
            .arg("ctl")
            .arg("--socket")
            .arg(&path)
            .arg("estop")
            .output()
            .unwrap()
    })
    .await
    .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("-32001 (too many clients)"), "{stderr}");
    assert!(
        stderr.contains("place(s) reserved for stopping the machine are taken too"),
        "{stderr}"
    );
    assert!(!stderr.contains("Broken pipe"), "{stderr}");

    // A reserved place left silent is closed after 2 s (the regular idle
    // timeout here is 60 s): no silent client keeps it.
    let r = reserved.read().await;
    assert!(quiet.elapsed() >= Duration::from_secs(2));
    assert_eq!(r["error"]["code"], -32006, "{r}");
    let msg = r["error"]["message"].as_str().unwrap();
    assert!(msg.contains("at most 2000 on a reserved place"), "{msg}");
    drop(silent);
    server.shutdown().await;
}

/// A silent connection is closed after `operator.idle_timeout_ms` (with an
/// error line saying why) and its place is freed; a subscriber that never
/// reads stops being active once its socket buffer is full, and loses its
/// place too.
#[tokio::test]
async fn idle_connections_are_closed_and_their_places_freed() {
    let server = start(|s| {
        s.max_clients = 1;
        s.reserved_clients = 1;
        s.idle_timeout = Duration::from_millis(300);
    })
    .await;
    let start = std::time::Instant::now();
    let mut silent = Client::connect(&server.path).await;
    let r = silent.read().await;
    assert!(start.elapsed() >= Duration::from_millis(300));
    assert_eq!(r["error"]["code"], -32006, "{r}");
    assert!(r["id"].is_null());
    let msg = r["error"]["message"].as_str().unwrap();
    assert!(
        msg.contains("nothing read for 300 ms (operator.idle_timeout_ms)"),
        "{msg}"
    );
    let mut rest = String::new();
    let n = silent.reader.read_line(&mut rest).await.unwrap();
    assert_eq!(n, 0, "closed after the notice: {rest}");

    // The place is free again; a subscriber that never reads takes it.
    let mut c = regular_place(&server.path).await;
    c.send_line(br#"{"jsonrpc":"2.0","id":2,"method":"subscribe","params":{"rate_hz":200}}"#)
        .await;
    // ... and is closed once its buffers are full and the timeout passed:
    // the place frees up for the next client.
    let mut next = regular_place(&server.path).await;
    assert_eq!(next.ok("status", json!({})).await["state"], "idle");
    drop(c);

    server.shutdown().await;
}

/// A client that keeps reading its telemetry stays connected past the idle
/// timeout although it sends no request.
#[tokio::test]
async fn a_reading_subscriber_is_not_idle() {
    let server = start(|s| s.idle_timeout = Duration::from_millis(1500)).await;
    let mut c = Client::connect(&server.path).await;
    c.ok("subscribe", json!({ "rate_hz": 50.0 })).await;
    let start = std::time::Instant::now();
    while start.elapsed() < Duration::from_secs(3) {
        let n = c.read().await;
        assert_eq!(n["method"], "telemetry", "{n}");
    }
    let r = c.call_past_notifications("status", json!({})).await;
    assert_eq!(r["result"]["state"], "idle", "{r}");
    server.shutdown().await;
}
