//! Issue 12: `gains.set` accepted c1 = k = 1e300 while enabled (about
//! 20 ms of ±10 V bang-bang, then an `encoder_jump` fault blaming "encoder
//! or cabling"). Against the daemon (`hcm-gateway run`, lockstep, sim-umac):
//! gains outside `safety.gain_limits` around the configured ones are
//! refused naming every key and the bound, the machine keeps holding on
//! its gains; an accepted change is followed by a fault that says how long
//! after the change it came.

#[path = "support/fault_run.rs"]
mod fault_run;
#[path = "support/faults.rs"]
mod faults;
#[path = "support/socket_client.rs"]
mod socket_client;

use std::time::Duration;

use serde_json::json;
use socket_client::Client;

#[test]
fn out_of_range_gains_are_refused_and_a_fault_after_a_change_names_it() {
    let _serial = fault_run::SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let rig = fault_run::Rig::start(&faults::DaemonSettings::lockstep());
    let rt = fault_run::runtime();
    let mut c = rt.block_on(Client::connect(&rig.daemon.socket));
    rt.block_on(async {
        fault_run::status_until(&mut c, Duration::from_secs(20), |s| {
            s["state"] == "idle" && s["link_up"] == true
        })
        .await;
        // The paper's law, whose gain limits this test knows (the shipped
        // default is ABSMC+NDO2).
        c.ok("controller.set", json!({ "controller": "absmc-ndo" }))
            .await;
        assert_eq!(c.ok("enable", json!({})).await["state"], "enabled");
        let shipped = c
            .ok("gains.get", json!({ "controller": "absmc-ndo" }))
            .await["gains"]
            .clone();

        let mut absurd = shipped.clone();
        absurd["sliding"]["c1"][0] = json!(1e300);
        absurd["sliding"]["k"][0] = json!(1e300);
        absurd["sliding"]["delta_initial"] = json!(1e6);
        let (code, msg) = c
            .err(
                "gains.set",
                json!({ "controller": "absmc-ndo", "gains": absurd }),
            )
            .await;
        assert_eq!(code, -32602, "{msg}");
        for want in [
            "invalid gains for absmc-ndo: key `sliding.c1[0]`: 1e300 is outside 1.2..=19.2: within a factor of 4.0 (safety.gain_limits.factor) of the configured 4.8",
            "key `sliding.k[0]`: 1e300 is outside 1.0..=16.0",
            "key `sliding.delta_initial`: 1000000.0 A/s is above 50.0 A/s (safety.gain_limits.delta_initial_max)",
        ] {
            assert!(msg.contains(want), "{msg}\nlacks {want}");
        }
        println!("GAINS | c1 = k = 1e300, delta_initial = 1e6 while enabled: {code} `{msg}` |");
        // Another law's gains are checked the same way.
        let mut bc = c.ok("gains.get", json!({ "controller": "bc" })).await["gains"].clone();
        bc["c3"][5] = json!(0.001);
        let (code, msg) = c
            .err("gains.set", json!({ "controller": "bc", "gains": bc }))
            .await;
        assert_eq!(code, -32602, "{msg}");
        assert!(msg.contains("key `c3[5]`: 0.001 is outside 2.5..=40.0"), "{msg}");
        // Refused: nothing changed, the machine holds on its gains.
        let s = c.ok("status", json!({})).await;
        assert_eq!(s["state"], "enabled", "{s}");
        assert!(s["fault"].is_null(), "{s}");
        assert_eq!(
            c.ok("gains.get", json!({ "controller": "absmc-ndo" }))
                .await["gains"],
            shipped
        );

        // Within the bounds (c1 of l1 doubled), while idle: accepted.
        assert_eq!(c.ok("disable", json!({})).await["state"], "idle");
        let mut doubled = shipped.clone();
        doubled["sliding"]["c1"][0] = json!(9.6);
        let r = c
            .ok(
                "gains.set",
                json!({ "controller": "absmc-ndo", "gains": doubled }),
            )
            .await;
        assert_eq!(r["gains"]["sliding"]["c1"][0], 9.6);
    });

    // A fault 0.7 s (simulated) into a move after the change: its text and
    // `status` say how long after the change it came.
    fault_run::start_moving(&rt, &mut c, &rig, Some("SIM FAULT AMP 1 ON"));
    rig.sim.clear_break();
    rt.block_on(async {
        let s = fault_run::status_until(&mut c, Duration::from_secs(20), |s| s["state"] == "fault")
            .await;
        let fault = &s["fault"];
        assert_eq!(fault["code"], "amplifier_fault", "{s}");
        let since = fault["after_gains_change_ms"]
            .as_f64()
            .expect("the change is named");
        assert!((700.0..720.0).contains(&since), "{since} ms: {s}");
        let text = hcm_gateway::operator::wire_fault_text(fault).unwrap();
        assert!(
            text.ends_with("after a controller or gains change: suspect the new gains)"),
            "{text}"
        );
        println!("GAINS | amplifier fault 0.7 s into a move after a gains change: `{text}` |");
    });
}
