//! `hcm-gateway simulate`'s outputs: the JSON object's keys, the CSV of
//! every cycle, and the table's form (short runs, so the test stays fast).

use hcm_gateway::commands::simulate::{
    execute, CaseArg, D2Arg, LawArg, ResistiveArg, SimulateArgs,
};

fn args(case: CaseArg) -> SimulateArgs {
    SimulateArgs {
        case,
        controller: None,
        out: None,
        json: false,
        config: None,
        trajectory: None,
        duration: Some(0.5),
        estimator_bandwidth: None,
        resistive_term: ResistiveArg::Damped,
        delta_initial: 0.0,
        boundary_layer: None,
        deviation_seed: None,
        current_noise: None,
        noise_seed: 1,
        link_delay: 0.0,
        d2_reading: D2Arg::Volts,
        lead_in: None,
        gateway_config: None,
    }
}

#[test]
fn json_has_case_controller_rmse_and_the_baseline() {
    let text = execute(&SimulateArgs {
        json: true,
        ..args(CaseArg::Two)
    })
    .unwrap();
    let value: serde_json::Value = serde_json::from_str(&text).unwrap();
    assert_eq!(value["case"], 2);
    assert_eq!(value["controller"], "absmc-ndo");
    let rmse = value["rmse"].as_object().unwrap();
    for axis in ["l1", "l2", "l3", "l4", "phi1", "phi2", "travel1", "travel2"] {
        let v = rmse[axis].as_f64().unwrap();
        assert!(v.is_finite() && v >= 0.0, "{axis}: {v}");
        assert!(value["chattering"][axis]["total_variation_v_per_s"].is_number());
    }
    assert_eq!(value["baseline"]["controller"], "absmc");
    assert_eq!(value["paper_rmse"]["l1"], 3.4e-5);
}

#[test]
fn one_controller_and_a_csv_of_every_cycle() {
    let dir = std::env::temp_dir().join(format!("hcm-simulate-test-{}", std::process::id()));
    let run = SimulateArgs {
        controller: Some(LawArg::Bc),
        out: Some(dir.clone()),
        json: true,
        ..args(CaseArg::One)
    };
    let value: serde_json::Value = serde_json::from_str(&execute(&run).unwrap()).unwrap();
    assert_eq!(value["controller"], "bc");
    assert!(value.get("baseline").is_none());
    let csv = std::fs::read_to_string(dir.join("case1-bc.csv")).unwrap();
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    for column in [
        "t",
        "q_desired_l1",
        "q_phi1",
        "i_travel2",
        "u_l4",
        "d1_l1",
        "d1_hat_l1",
        "d2_phi2",
        "d2_hat_phi2",
        "delta_hat_l1",
    ] {
        assert!(header.contains(&column), "missing {column}");
    }
    let rows: Vec<&str> = lines.collect();
    assert_eq!(rows.len(), 500, "one row per 1 ms cycle of 0.5 s");
    assert!(rows.iter().all(|r| r.split(',').count() == header.len()));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn table_has_the_paper_rows_and_all_axes() {
    let text = execute(&args(CaseArg::Two)).unwrap();
    for row in [
        "First slider",
        "Second slider",
        "Active wheel",
        "travel2",
        "Chattering",
        "(paper)",
    ] {
        assert!(text.contains(row), "missing {row} in\n{text}");
    }
}

/// Runs `run`, expects it refused with an error mentioning `needle`.
fn assert_refused(run: SimulateArgs, needle: &str) {
    let error = execute(&run).unwrap_err().to_string();
    assert!(error.contains(needle), "expected `{needle}` in: {error}");
}

#[test]
fn bad_options_are_refused_with_a_clear_error() {
    let config = Some("/nonexistent/hcm.toml".into());
    assert_refused(
        SimulateArgs {
            config,
            ..args(CaseArg::Two)
        },
        "/nonexistent/hcm.toml",
    );
    for duration in [-1.0, 0.0, f64::NAN] {
        assert_refused(
            SimulateArgs {
                duration: Some(duration),
                ..args(CaseArg::Two)
            },
            "duration",
        );
    }
    assert_refused(
        SimulateArgs {
            boundary_layer: Some(0.0),
            deviation_seed: None,
            current_noise: None,
            noise_seed: 1,
            link_delay: 0.0,
            d2_reading: D2Arg::Volts,
            lead_in: None,
            ..args(CaseArg::Two)
        },
        "switching.width",
    );
    assert_refused(
        SimulateArgs {
            delta_initial: -1.0,
            ..args(CaseArg::Two)
        },
        "delta_initial",
    );
    assert_refused(
        SimulateArgs {
            estimator_bandwidth: Some(0.0),
            ..args(CaseArg::Two)
        },
        "estimator.bandwidth",
    );
}

/// The configuration example in docs/control.md is valid and is the paper's
/// ABSMC+NDO.
#[test]
fn the_documented_controller_configuration_parses() {
    use hcm_gateway::control::gains::{paper_hcm, Law};
    use hcm_gateway::control::ControllerConfig;
    let doc =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/docs/control.md")).unwrap();
    let start = doc.find("```toml\n").expect("a toml block") + "```toml\n".len();
    let end = start + doc[start..].find("```").unwrap();
    let config: ControllerConfig<6> = toml::from_str(&doc[start..end]).unwrap();
    config.validate().unwrap();
    assert_eq!(config.gains, paper_hcm(Law::AbsmcNdo));
}

/// `--gateway-config` simulates a daemon configuration's [controller] (the
/// same `ControllerSettings` that `run` builds its controllers from).
#[test]
fn a_daemon_configurations_controller_section_is_simulated() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let shipped = root.join("config/hcm-gateway.toml");
    let run = |gateway_config: Option<std::path::PathBuf>| {
        execute(&SimulateArgs {
            controller: Some(LawArg::Absmc),
            json: true,
            gateway_config,
            ..args(CaseArg::Two)
        })
        .map(|text| serde_json::from_str::<serde_json::Value>(&text).unwrap())
    };
    // The shipped [controller] is the paper's: the same run to the bit.
    let paper = run(None).unwrap();
    assert_eq!(run(Some(shipped.clone())).unwrap()["rmse"], paper["rmse"]);

    // A boundary layer and δ̂(0) in the file: the same run as the flags.
    let dir = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(&shipped).unwrap().replace(
        "dip = \"trajectory-dip.toml\"",
        &format!(
            "dip = \"{}\"",
            root.join("config/trajectory-dip.toml").display()
        ),
    );
    let tuned = text.replacen(
        "h = [5.0, 5.0, 5.0, 5.0, 3.0, 3.0]\ndelta_initial = 0.0\nswitching = { kind = \"sign\" }",
        "h = [5.0, 5.0, 5.0, 5.0, 3.0, 3.0]\ndelta_initial = 15.0\nswitching = { kind = \"saturation\", width = 0.05 }",
        1,
    );
    assert_ne!(tuned, text);
    let file = dir.path().join("gw.toml");
    std::fs::write(&file, &tuned).unwrap();
    let value = run(Some(file.clone())).unwrap();
    assert_eq!(value["controller"], "absmc");
    assert_ne!(value["rmse"], paper["rmse"]);
    let flags = execute(&SimulateArgs {
        controller: Some(LawArg::Absmc),
        json: true,
        delta_initial: 15.0,
        boundary_layer: Some(0.05),
        deviation_seed: None,
        current_noise: None,
        noise_seed: 1,
        link_delay: 0.0,
        d2_reading: D2Arg::Volts,
        lead_in: None,
        ..args(CaseArg::Two)
    })
    .unwrap();
    let flags: serde_json::Value = serde_json::from_str(&flags).unwrap();
    assert_eq!(value["rmse"], flags["rmse"]);
    assert_eq!(value["chattering"], flags["chattering"]);

    // An invalid file is refused with its key.
    std::fs::write(&file, tuned.replace("width = 0.05", "width = 0.0")).unwrap();
    let e = run(Some(file)).unwrap_err().to_string();
    assert!(e.contains("key `controller.absmc.switching.width`"), "{e}");

    // The flags it replaces cannot be given with it.
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_hcm-gateway"))
        .args([
            "simulate",
            "--case",
            "2",
            "--delta-initial",
            "15",
            "--gateway-config",
        ])
        .arg(&shipped)
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("cannot be used with"), "{err}");
}
