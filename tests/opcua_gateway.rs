//! The OPC UA server of a real daemon (`hcm-gateway run --opcua URL`, a
//! child process in lockstep against sim-umac), seen by async-opcua's own
//! client over the loopback: the node tree browsed, values read, a write
//! refused, data-change notifications while a trajectory runs (the move
//! held at a sim-umac breakpoint, so the run is the same at any load),
//! `EStop` with `allow_stop` and neither without it, a client whose certificate is not in the
//! trust list refused and logged, and the server gone once the daemon has
//! shut down cleanly. Certificates are made in scratch directories.

#[path = "support/fault_run.rs"]
mod fault_run;
#[path = "support/faults.rs"]
mod faults;
#[path = "support/opcua_client.rs"]
mod opcua_client;
#[path = "support/socket_client.rs"]
mod socket_client;

use std::path::Path;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use faults::{Daemon, DaemonSettings};
use hcm_gateway::opcua::NAMESPACE_URI;
use opcua::client::{IdentityToken, Session};
use opcua::crypto::SecurityPolicy;
use opcua::types::{
    AttributeId, CallMethodRequest, DataValue, MessageSecurityMode, NodeId, TimestampsToReturn,
    Variant, WriteValue,
};
use opcua_client::{children, connect, connect_as, monitor, refused, subscribe_10hz, value_of};
use serde_json::json;
use socket_client::Client;

/// A wall-clock backstop for "this never happened"; nothing asserted
/// depends on how long anything takes.
const PATIENCE: Duration = Duration::from_secs(30);

/// A free loopback port (bound, then released for the daemon).
fn free_port() -> u16 {
    let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    l.local_addr().unwrap().port()
}

/// sim-umac in lockstep and a daemon with `opcua` appended to its
/// configuration and `args` after `run`.
fn start(dir: &Path, opcua: &str, args: &[&str]) -> (sim_umac::SimHandle, Daemon) {
    let sim = faults::lockstep_sim_at_start(faults::start_of(faults::SHORT));
    let (config, socket) = faults::write_config(dir, sim.local_addr(), &DaemonSettings::lockstep());
    let mut text = std::fs::read_to_string(&config).unwrap();
    // The shipped `[opcua]` is the last section: the test's replaces it.
    text.truncate(text.find("\n[opcua]").expect("the shipped [opcua] section"));
    text.push_str(opcua);
    std::fs::write(&config, text).unwrap();
    let daemon = Daemon::start_with(
        Path::new(env!("CARGO_BIN_EXE_hcm-gateway")),
        &config,
        &socket,
        args,
    );
    (sim, daemon)
}

/// The client's runtime: multi-threaded, so a wait on sim-umac's
/// breakpoint does not stop the session's event loop.
fn runtime() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .expect("tokio runtime")
}

fn id(ns: u16, path: &str) -> NodeId {
    NodeId::new(ns, path.to_string())
}

async fn read(session: &Session, node: &NodeId) -> DataValue {
    let mut values = session
        .read(&[value_of(node.clone())], TimestampsToReturn::Both, 0.0)
        .await
        .expect("read");
    values.remove(0)
}

/// The browse names of `node`'s children.
async fn names(session: &Session, node: &NodeId) -> Vec<String> {
    children(session, node)
        .await
        .iter()
        .map(|r| r.browse_name.name.to_string())
        .collect()
}

fn f64_of(v: &DataValue) -> f64 {
    match v.value {
        Some(Variant::Double(x)) => x,
        ref other => panic!("not a Double: {other:?}"),
    }
}

fn string_of(v: &DataValue) -> String {
    match &v.value {
        Some(Variant::String(s)) => s.to_string(),
        other => panic!("not a String: {other:?}"),
    }
}

#[test]
fn scada_browses_reads_subscribes_and_cannot_write() {
    let _serial = fault_run::SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let port = free_port();
    let url = format!("opc.tcp://127.0.0.1:{port}/");
    let pki = dir.path().join("pki-server");
    let section = format!(
        "\n[opcua]\nenabled = false\npki_dir = \"{}\"\nupdate_rate_hz = 10.0\nallow_stop = true\n",
        pki.display()
    );
    // `--opcua` enables the section's server on its endpoint.
    let (sim, mut daemon) = start(dir.path(), &section, &["--opcua", &url]);
    let rt = runtime();
    let mut c = rt.block_on(Client::connect(&daemon.socket));
    rt.block_on(async {
        let (session, event_loop) = connect(&url, &dir.path().join("pki-client"), PATIENCE).await;
        let ns = session
            .get_namespace_index(NAMESPACE_URI)
            .await
            .expect("the project's namespace");
        let root = id(ns, "HcmGateway");

        // Browse: the tree of docs/opcua.md.
        let objects = names(&session, &opcua::types::ObjectId::ObjectsFolder.into()).await;
        assert!(objects.contains(&"HcmGateway".to_string()), "{objects:?}");
        let top = names(&session, &root).await;
        for name in [
            "State",
            "FaultCause",
            "FaultText",
            "LinkUp",
            "Controller",
            "Trajectory",
            "TrajectoryProgress",
            "Axes",
            "Timing",
            "Stop",
            "EStop",
        ] {
            assert!(top.contains(&name.to_string()), "{name} missing in {top:?}");
        }
        let axes = names(&session, &id(ns, "HcmGateway.Axes")).await;
        assert_eq!(axes.len(), 8, "{axes:?}");
        let axis = names(&session, &id(ns, "HcmGateway.Axes.Axis7")).await;
        for name in [
            "Name",
            "MeasuredPosition",
            "DesiredPosition",
            "TrackingError",
            "Voltage",
            "PlusLimit",
            "MinusLimit",
            "AmplifierFault",
            "AmplifierEnabled",
        ] {
            assert!(
                axis.contains(&name.to_string()),
                "{name} missing in {axis:?}"
            );
        }
        let position = id(ns, "HcmGateway.Axes.Axis7.MeasuredPosition");
        assert_eq!(
            names(&session, &position).await,
            ["EngineeringUnits"],
            "every variable has its unit"
        );
        let eu = read(
            &session,
            &id(
                ns,
                "HcmGateway.Axes.Axis7.MeasuredPosition.EngineeringUnits",
            ),
        )
        .await;
        let Some(Variant::ExtensionObject(eu)) = eu.value else {
            panic!("EngineeringUnits is an EUInformation: {eu:?}");
        };
        let eu = eu
            .into_inner_as::<opcua::types::EUInformation>()
            .expect("EUInformation");
        assert_eq!(eu.display_name.text.as_ref(), "m");

        // Read: the values of the status path, at the configured rate.
        let name = read(&session, &id(ns, "HcmGateway.Axes.Axis7.Name")).await;
        assert_eq!(string_of(&name), "travel1");
        let end = Instant::now() + PATIENCE;
        loop {
            let state = read(&session, &id(ns, "HcmGateway.State")).await;
            let link = read(&session, &id(ns, "HcmGateway.LinkUp")).await;
            if string_of(&state) == "idle" && link.value == Some(Variant::Boolean(true)) {
                break;
            }
            assert!(
                Instant::now() < end,
                "never idle with the link up: {state:?}"
            );
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        let controller = read(&session, &id(ns, "HcmGateway.Controller")).await;
        let status = c.ok("status", json!({})).await;
        assert_eq!(
            string_of(&controller),
            status["controller"].as_str().unwrap()
        );

        // A write is refused: every variable is read-only.
        let refused = session
            .write(&[WriteValue {
                node_id: id(ns, "HcmGateway.Axes.Axis7.DesiredPosition"),
                attribute_id: AttributeId::Value as u32,
                value: DataValue::new_now(0.5f64),
                ..Default::default()
            }])
            .await
            .expect("the write request is answered");
        assert!(refused[0].is_bad(), "{refused:?}");
        println!("OPCUA | write to DesiredPosition: {} |", refused[0]);

        // Subscribe to the progress and the state, then run the short
        // move, held at a breakpoint 0.7 s into it.
        let seen: Arc<Mutex<Vec<(String, Variant)>>> = Arc::default();
        let log = seen.clone();
        let items = [
            "HcmGateway.State",
            "HcmGateway.TrajectoryTime",
            "HcmGateway.Axes.Axis7.DesiredPosition",
        ]
        .map(|p| monitor(id(ns, p), 100.0, 10));
        subscribe_10hz(&session, items.to_vec(), move |value, item| {
            let node = item.item_to_monitor().node_id.to_string();
            if let Some(v) = value.value {
                log.lock().unwrap().push((node, v));
            }
        })
        .await;
        let (r, _) = fault_run::settled(&mut c, "enable").await;
        assert_eq!(r["result"]["state"], "enabled", "{r}");
        let at = fault_run::cycles(&sim) + fault_run::servo_cycles(&sim, fault_run::INJECT_AFTER);
        sim.break_at(at);
        let r = c.call("run", json!({ "trajectory": "short" })).await;
        assert_eq!(r["result"]["state"], "running", "{r}");
        let hit = tokio::task::block_in_place(|| sim.wait_break(PATIENCE))
            .expect("the move reaches the break");
        let end = Instant::now() + PATIENCE;
        let progress_seen = |seen: &[(String, Variant)]| {
            let running = seen
                .iter()
                .any(|(n, v)| n.ends_with("HcmGateway.State") && *v == Variant::from("running"));
            let moving = seen.iter().any(|(n, v)| {
                n.ends_with("HcmGateway.TrajectoryTime")
                    && matches!(v, Variant::Double(t) if *t > 0.5)
            });
            running && moving
        };
        while !progress_seen(&seen.lock().unwrap()) {
            assert!(
                Instant::now() < end,
                "no notifications of the run: {:?}",
                seen.lock().unwrap()
            );
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        let progress = f64_of(&read(&session, &id(ns, "HcmGateway.TrajectoryProgress")).await);
        assert!(progress > 0.0 && progress < 100.0, "{progress}");
        println!(
            "OPCUA | notifications by the break at cycle {hit}: {}; progress {progress:.1} % |",
            seen.lock().unwrap().len()
        );
        sim.clear_break();
        fault_run::status_until(&mut c, PATIENCE, |s| s["state"] == "enabled").await;

        // EStop (allow_stop = true) through the core's estop.
        let r = session
            .call_one(CallMethodRequest {
                object_id: root.clone(),
                method_id: id(ns, "HcmGateway.EStop"),
                input_arguments: None,
            })
            .await
            .expect("the call is answered");
        assert!(r.status_code.is_good(), "{r:?}");
        let s = c.ok("status", json!({})).await;
        assert_eq!(s["state"], "fault", "{s}");

        // The daemon shuts down cleanly: the session's event loop ends
        // and the port is closed.
        daemon.signal(libc::SIGTERM);
        let ended = tokio::time::timeout(PATIENCE, event_loop).await;
        assert!(ended.is_ok(), "the session outlived the server");
    });
    let status = daemon.wait(PATIENCE).expect("the daemon exits");
    assert!(status.success(), "{status}: {}", daemon.log_text());
    assert!(
        std::net::TcpStream::connect(("127.0.0.1", port)).is_err(),
        "something still listens on the OPC UA port"
    );
    assert!(
        daemon.log_text().contains("OPC UA server stopped"),
        "{}",
        daemon.log_text()
    );
}

#[test]
fn a_client_outside_the_trust_list_is_refused_and_logged_then_trusted() {
    let _serial = fault_run::SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let port = free_port();
    let url = format!("opc.tcp://127.0.0.1:{port}/");
    let pki = dir.path().join("pki-server");
    let users = dir.path().join("users");
    std::fs::write(&users, "scada:correct-horse-battery\n").unwrap();
    let section = format!(
        "\n[opcua]\nenabled = true\nendpoint = \"{url}\"\nsecurity_policy = \"basic256sha256\"\nsecurity_mode = \"sign_and_encrypt\"\npki_dir = \"{}\"\nusers_file = \"{}\"\n",
        pki.display(),
        users.display()
    );
    let (_sim, mut daemon) = start(dir.path(), &section, &[]);
    let rt = runtime();
    let client_pki = dir.path().join("pki-client");
    let secured = (
        SecurityPolicy::Basic256Sha256,
        MessageSecurityMode::SignAndEncrypt,
    );
    let scada = || IdentityToken::UserName("scada".into(), "correct-horse-battery".into());
    let code = rt.block_on(refused(&url, &client_pki, secured, scada(), PATIENCE));
    assert!(code.is_bad(), "{code}");
    println!("OPCUA | untrusted client: {code} |");
    let rejected: Vec<_> = std::fs::read_dir(pki.join("rejected"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    assert_eq!(
        rejected.len(),
        1,
        "the refused certificate is kept for review"
    );
    let end = Instant::now() + PATIENCE;
    while !daemon.log_text().contains("untrusted") {
        assert!(
            Instant::now() < end,
            "no log of the refusal: {}",
            daemon.log_text()
        );
        std::thread::sleep(Duration::from_millis(10));
    }
    // Moved to the trust list, the same client connects with its account.
    let cert = &rejected[0];
    std::fs::rename(cert, pki.join("trusted").join(cert.file_name().unwrap())).unwrap();
    rt.block_on(async {
        let (session, task) = connect_as(&url, &client_pki, secured, scada(), PATIENCE).await;
        let ns = session.get_namespace_index(NAMESPACE_URI).await.unwrap();
        let state = read(&session, &id(ns, "HcmGateway.State")).await;
        assert!(!string_of(&state).is_empty());
        // Without `allow_stop` (the default) there is no Stop or EStop to
        // browse, and a call by their ids is refused without effect.
        let root = id(ns, "HcmGateway");
        let top = names(&session, &root).await;
        assert!(top.contains(&"State".to_string()), "{top:?}");
        for method in ["Stop", "EStop"] {
            assert!(!top.contains(&method.to_string()), "{method} in {top:?}");
            let r = session
                .call_one(CallMethodRequest {
                    object_id: root.clone(),
                    method_id: id(ns, &format!("HcmGateway.{method}")),
                    input_arguments: None,
                })
                .await;
            let code = match r {
                Ok(result) => result.status_code,
                Err(code) => code,
            };
            assert!(code.is_bad(), "{method}: {code}");
        }
        let after = string_of(&read(&session, &id(ns, "HcmGateway.State")).await);
        assert_ne!(after, "fault", "a refused call had an effect");
        let _ = session.disconnect().await;
        task.abort();
        let wrong = IdentityToken::UserName("scada".into(), "not-the-password".into());
        let code = refused(&url, &client_pki, secured, wrong, PATIENCE).await;
        assert!(code.is_bad(), "{code}");
        println!("OPCUA | trusted client, wrong password: {code} |");
    });
    daemon.signal(libc::SIGTERM);
    let status = daemon.wait(PATIENCE).expect("the daemon exits");
    assert!(status.success(), "{status}");
}
