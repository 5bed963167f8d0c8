//! The desired dip: length, C³ continuity at every segment joint, analytic
//! derivatives, synchronised sides, case 1's switch-on falling mid-motion,
//! and voltages within the drive's range to follow it on the true machine.

use hcm_model::kinematics::SIDE_JOINTS;
use hcm_model::trajectory::SHIPPED_TRAJECTORY_TOML;
use hcm_model::{
    ConfigError, DeviationPattern, Disturbances, HcmConfig, HcmDynamics, JointDynamics, Trajectory,
    TravelAxis, Vector, AXES, AXIS_NAMES,
};

/// Segment boundaries of the shipped trajectory, read from its moves.
fn boundaries() -> Vec<f64> {
    let value: toml::Value = toml::from_str(SHIPPED_TRAJECTORY_TOML).unwrap();
    let mut times = Vec::new();
    for m in value["move"].as_array().unwrap() {
        times.push(m["start"].as_float().unwrap());
        times.push(m["end"].as_float().unwrap());
    }
    times
}

#[test]
fn dip_lasts_at_least_twenty_seconds_and_does_what_it_says() {
    let t = Trajectory::shipped();
    assert!(t.duration() >= 20.0);
    let start = t.task(0.0);
    let mid = t.task(10.0);
    let end = t.task(t.duration());
    assert!(mid.depth[0] > start.depth[0] + 0.1, "lowered into the tank");
    assert!(
        (end.turnover[0] - std::f64::consts::PI).abs() < 1e-12,
        "turned over 180°"
    );
    assert!(
        (end.depth[0] - start.depth[0]).abs() < 1e-12,
        "lifted out again"
    );
    // Case 1 switches the disturbances on at 12 s: the body is turning then.
    let at12 = t.eval(12.0);
    assert!(
        at12.qd[4].abs() > 0.1,
        "turnover speed at 12 s: {}",
        at12.qd[4]
    );
}

#[test]
fn both_sides_and_both_travel_axes_are_synchronised() {
    let t = Trajectory::shipped();
    for k in 0..=2200 {
        let d = t.eval(k as f64 * 0.01);
        for v in [d.q, d.qd, d.qdd, d.qddd] {
            let [(a0, b0, w0), (a1, b1, w1)] = SIDE_JOINTS;
            assert_eq!(v[a0], v[a1]);
            assert_eq!(v[b0], v[b1]);
            assert_eq!(v[w0], v[w1]);
            assert_eq!(v[6], v[7]);
        }
    }
}

#[test]
fn trajectory_is_c3_at_every_segment_joint() {
    let t = Trajectory::shipped();
    let eps = 1e-7;
    for tb in boundaries() {
        let before = t.eval(tb - eps);
        let after = t.eval(tb + eps);
        for (order, (b, a)) in [
            (before.q, after.q),
            (before.qd, after.qd),
            (before.qdd, after.qdd),
            (before.qddd, after.qddd),
        ]
        .into_iter()
        .enumerate()
        {
            let jump = (a - b).abs().max();
            // A jump in any derivative up to the third would be ≥ 1e-2 here
            // (a quintic's jerk jumps by ≈ 0.2 at these amplitudes).
            assert!(
                jump < 1e-5,
                "derivative {order} jumps by {jump} at t = {tb}"
            );
        }
    }
}

#[test]
fn derivatives_match_finite_differences() {
    let t = Trajectory::shipped();
    let h = 1e-5;
    for k in 0..400 {
        let time = 0.055 * k as f64;
        let d = t.eval(time);
        let p = t.eval(time + h);
        let m = t.eval(time - h);
        for (value, plus, minus, name) in [
            (d.qd, p.q, m.q, "velocity"),
            (d.qdd, p.qd, m.qd, "acceleration"),
            (d.qddd, p.qdd, m.qdd, "jerk"),
        ] {
            let numeric = (plus - minus) / (2.0 * h);
            let error = (numeric - value).abs().max();
            assert!(
                error < 1e-5 * (1.0 + value.abs().max()),
                "{name} at t = {time}: error {error}"
            );
        }
    }
}

/// The voltage the true (adversely deviated) machine needs to follow the
/// dip exactly under the case-2 disturbances: i from the inverse dynamics,
/// u = L di/dt + R i + Kb q̇ − d2. Returns the largest |u| per axis.
fn required_voltage(config: &HcmConfig) -> [f64; AXES] {
    let truth = config.deviated(config.plant.deviation, DeviationPattern::Adverse);
    let hcm = HcmDynamics::from_config(&truth);
    let travel = [0, 1].map(|side| TravelAxis::from_config(&truth, side));
    let trajectory = Trajectory::shipped_for(config);
    let disturbances = Disturbances::from_config(config, 0.0, true);
    let geometry = *hcm.geometry();
    let current = |time: f64| -> Vector<AXES> {
        let d = trajectory.eval(time);
        let q: Vector<6> = d.q.fixed_rows::<6>(0).into_owned();
        let qd: Vector<6> = d.qd.fixed_rows::<6>(0).into_owned();
        let qdd: Vector<6> = d.qdd.fixed_rows::<6>(0).into_owned();
        let fluid = geometry.fluid_joint_force(&q, &disturbances.fluid_force(time));
        let force = hcm.inverse_dynamics(&q, &qd, &qdd);
        let gain = hcm.motors().torque_gain;
        Vector::<AXES>::from_fn(|k, _| {
            if k < 6 {
                let external = disturbances.friction(k, qd[k], time) + fluid[k];
                (force[k] - external) / gain[k]
            } else {
                let axis = &travel[k - 6];
                let f = axis.effective_mass() * d.qdd[k] - disturbances.friction(k, d.qd[k], time);
                f / axis.motors().torque_gain[0]
            }
        })
    };
    let mut worst = [0.0_f64; AXES];
    let h = 1e-4;
    let steps = (trajectory.duration() / 1e-3) as usize;
    for n in 1..steps {
        let time = n as f64 * 1e-3;
        let i = current(time);
        // di/dt by a central difference: i is C¹ because the dip is C³.
        let di = (current(time + h) - current(time - h)) / (2.0 * h);
        let qd = trajectory.eval(time).qd;
        for k in 0..AXES {
            let (l, r, kb) = if k < 6 {
                let m = hcm.motors();
                (m.inductance[k], m.resistance[k], m.back_emf[k])
            } else {
                let m = travel[k - 6].motors();
                (m.inductance[0], m.resistance[0], m.back_emf[0])
            };
            let u = l * di[k] + r * i[k] + kb * qd[k] - disturbances.voltage(time);
            worst[k] = worst[k].max(u.abs());
        }
    }
    worst
}

#[test]
fn following_the_dip_needs_at_most_half_the_drive_voltage() {
    let config = HcmConfig::shipped();
    let worst = required_voltage(&config);
    for (k, u) in worst.iter().enumerate() {
        eprintln!("{:8} needs up to {u:6.2} V", AXIS_NAMES[k]);
        assert!(
            *u < 0.5 * config.drive.voltage_limit,
            "{} needs {u} V, more than half the drive's ±{} V",
            AXIS_NAMES[k],
            config.drive.voltage_limit
        );
        assert!(*u > 1.0, "{} barely moves: {u} V", AXIS_NAMES[k]);
    }
}

fn load(text: &str) -> Result<Trajectory, ConfigError> {
    Trajectory::from_toml_str(text, "test-trajectory.toml", &HcmConfig::shipped())
}

const HEADER: &str = "name = \"t\"\nduration = 10.0\n[start]\ncentre = 0.0\ndepth = 0.3\nturnover = 0.0\ntravel = 0.0\n";

#[test]
fn errors_name_the_file_and_the_key() {
    let unknown = format!(
        "{HEADER}[[move]]\ncoordinate = \"depth\"\nstart = 1.0\nend = 2.0\nto = 0.4\nspeed = 3.0\n"
    );
    match load(&unknown) {
        Err(ConfigError::Located { file, errors }) => {
            assert_eq!(file, "test-trajectory.toml");
            assert_eq!(errors.len(), 1, "{errors:?}");
            assert_eq!(errors[0].key, "move[0].speed");
            assert!(errors[0].message.contains("speed"), "{errors:?}");
            let at = errors[0].at.expect("a position");
            assert_eq!(
                at.line,
                unknown
                    .lines()
                    .position(|l| l.starts_with("speed"))
                    .unwrap()
                    + 1
            );
        }
        other => panic!("expected a located parse error, got {other:?}"),
    }
    let bad_coordinate =
        format!("{HEADER}[[move]]\ncoordinate = \"height\"\nstart = 1.0\nend = 2.0\nto = 0.4\n");
    match load(&bad_coordinate) {
        Err(ConfigError::Located { errors, .. }) => {
            assert_eq!(errors[0].key, "move[0].coordinate", "{errors:?}")
        }
        other => panic!("expected a located parse error, got {other:?}"),
    }
    let overlap = format!(
        "{HEADER}[[move]]\ncoordinate = \"depth\"\nstart = 1.0\nend = 3.0\nto = 0.4\n\
         [[move]]\ncoordinate = \"depth\"\nstart = 2.0\nend = 4.0\nto = 0.3\n"
    );
    match load(&overlap) {
        Err(ConfigError::Located { errors, .. }) => {
            assert_eq!(errors.len(), 1, "{errors:?}");
            assert_eq!(errors[0].key, "move[1].start");
        }
        other => panic!("expected an overlap error, got {other:?}"),
    }
    let too_deep =
        format!("{HEADER}[[move]]\ncoordinate = \"depth\"\nstart = 1.0\nend = 3.0\nto = 0.49\n");
    match load(&too_deep) {
        Err(ConfigError::Located { errors, .. }) => {
            assert!(
                errors
                    .iter()
                    .all(|e| e.message.contains("limit") && e.key == "move[0]"),
                "{errors:?}"
            )
        }
        other => panic!("expected a limit error, got {other:?}"),
    }
    let missing = Trajectory::from_file("/nonexistent/dip.toml", &HcmConfig::shipped());
    assert!(
        matches!(missing, Err(ConfigError::Read { ref file, .. }) if file == "/nonexistent/dip.toml")
    );
}

#[test]
fn shipped_file_on_disk_matches_the_embedded_one() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../config/trajectory-dip.toml");
    let from_disk = Trajectory::from_file(path, &HcmConfig::shipped()).unwrap();
    assert_eq!(from_disk, Trajectory::shipped());
}

/// Every broken rule of a file is reported at once, each at its own line:
/// an overlap, a move past the duration and a non-positive duration's
/// neighbour do not hide one another.
#[test]
fn every_broken_rule_is_reported_at_its_line() {
    let text = format!(
        "{HEADER}[[move]]\ncoordinate = \"depth\"\nstart = 1.0\nend = 3.0\nto = 0.4\n\
         [[move]]\ncoordinate = \"depth\"\nstart = 2.0\nend = 4.0\nto = 0.3\n\
         [[move]]\ncoordinate = \"travel\"\nstart = 5.0\nend = 99.0\nto = 1.0\n\
         [[move]]\ncoordinate = \"turnover\"\nstart = 1.0\nend = 2.0\nto = 0.5\n\
         [[move]]\ncoordinate = \"turnover\"\nstart = 1.5\nend = 2.5\nto = 0.0\n"
    );
    let Err(ConfigError::Located { errors, .. }) = load(&text) else {
        panic!("expected every broken rule");
    };
    let keys: Vec<&str> = errors.iter().map(|e| e.key.as_str()).collect();
    assert_eq!(keys.len(), 3, "{errors:?}");
    for key in ["move[1].start", "move[2].end", "move[4].start"] {
        assert!(keys.contains(&key), "{key} missing from {errors:?}");
    }
    // Each at the line of its own `[[move]]` element.
    let move_lines: Vec<usize> = text
        .lines()
        .enumerate()
        .filter(|(_, l)| l.starts_with("[[move]]"))
        .map(|(n, _)| n + 1)
        .collect();
    for e in &errors {
        let at = e.at.unwrap_or_else(|| panic!("{e:?} has no position"));
        let k: usize = e.key[5..6].parse().unwrap();
        assert!(
            at.line > move_lines[k] && move_lines.get(k + 1).is_none_or(|&next| at.line < next),
            "{e:?} not inside move {k} (lines {move_lines:?})"
        );
    }
}

/// Where the path leaves the machine, each joint's first violation is
/// reported once, naming the move that takes it there.
#[test]
fn every_joint_past_its_limits_is_reported_once() {
    let text = format!(
        "{HEADER}[[move]]\ncoordinate = \"travel\"\nstart = 1.0\nend = 3.0\nto = 1.0e3\n\
         [[move]]\ncoordinate = \"turnover\"\nstart = 4.0\nend = 6.0\nto = 1.0e3\n"
    );
    let Err(ConfigError::Located { errors, .. }) = load(&text) else {
        panic!("expected the limit errors");
    };
    let joints: Vec<&str> = errors
        .iter()
        .map(|e| e.message.split_whitespace().nth(1).unwrap())
        .collect();
    assert_eq!(joints, ["travel1", "travel2", "phi1", "phi2"], "{errors:?}");
    assert_eq!(errors[0].key, "move[0]");
    assert_eq!(errors[2].key, "move[1]");
    assert!(errors.iter().all(|e| e.at.is_some()), "{errors:?}");
}
