//! The figures are written as decodable, non-blank PNGs of the documented
//! size and as SVGs carrying the title, axis labels and legend; missing data
//! skips a figure; bad input and an unwritable directory give typed errors.
//! Synthetic runs keep this fast; one test plots a real short simulation.

use std::collections::HashSet;
use std::path::Path;

use hcm_gateway::commands::simulate::{execute, CaseArg, ResistiveArg, SimulateArgs};
use hcm_gateway::plots::{self, Figure, FigureOptions, PlotError, Signal, Trace};
use hcm_gateway::simulate::Case;

/// A synthetic run of `seconds` at 1 kHz: sinusoidal errors of `amplitude`
/// (m, rad), chattering voltages, disturbances and, optionally, estimates.
fn synthetic(label: &str, seconds: f64, amplitude: f64, estimates: bool) -> Trace {
    let n = (seconds * 1000.0) as usize;
    let time: Vec<f64> = (0..n).map(|k| k as f64 * 1e-3).collect();
    let mut trace = Trace::new(label, time.clone());
    for axis in 0..8 {
        let wave = |f: f64, a: f64| time.iter().map(|t| a * (f * t).sin()).collect::<Vec<_>>();
        trace
            .insert(Signal::TrackingError, axis, wave(3.0, amplitude))
            .unwrap();
        let chatter: Vec<f64> = time
            .iter()
            .enumerate()
            .map(|(k, t)| 5.0 * (0.5 * t).sin() + if k % 2 == 0 { 0.3 } else { -0.3 })
            .collect();
        trace.insert(Signal::Voltage, axis, chatter).unwrap();
        trace
            .insert(
                Signal::JointDisturbance,
                axis,
                wave(std::f64::consts::PI, 100.0),
            )
            .unwrap();
        trace
            .insert(
                Signal::MotorDisturbance,
                axis,
                wave(std::f64::consts::PI, 2.0),
            )
            .unwrap();
        if estimates {
            trace
                .insert(Signal::JointDisturbanceEstimate, axis, wave(3.1, 98.0))
                .unwrap();
            trace
                .insert(Signal::MotorDisturbanceEstimate, axis, wave(3.1, 1.9))
                .unwrap();
        }
    }
    trace
}

struct Png {
    width: u32,
    height: u32,
    rgb: Vec<u8>,
}

fn decode_png(path: &Path) -> Png {
    let bytes = std::fs::read(path).unwrap();
    assert_eq!(
        &bytes[..8],
        b"\x89PNG\r\n\x1a\n",
        "{}: PNG signature",
        path.display()
    );
    let decoder = png::Decoder::new(std::io::Cursor::new(bytes));
    let mut reader = decoder.read_info().unwrap();
    let mut rgb = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut rgb).unwrap();
    assert_eq!(info.color_type, png::ColorType::Rgb);
    rgb.truncate(info.buffer_size());
    Png {
        width: info.width,
        height: info.height,
        rgb,
    }
}

fn colours(png: &Png) -> HashSet<[u8; 3]> {
    png.rgb.chunks(3).map(|p| [p[0], p[1], p[2]]).collect()
}

fn has_colour(png: &Png, colour: [u8; 3]) -> bool {
    png.rgb.chunks(3).any(|p| p == colour)
}

fn assert_drawn(png: &Png) {
    let distinct = colours(png).len();
    assert!(distinct > 20, "only {distinct} colours: blank figure?");
    let ink = png.rgb.chunks(3).filter(|p| p != &[255, 255, 255]).count();
    let total = (png.width * png.height) as usize;
    assert!(ink * 100 > total, "{ink} of {total} pixels drawn");
}

/// The text of every `<text>` element.
fn svg_texts(svg: &str) -> Vec<String> {
    svg.split("<text")
        .skip(1)
        .filter_map(|t| {
            let body = &t[t.find('>')? + 1..];
            Some(body[..body.find("</text>")?].trim().to_string())
        })
        .collect()
}

fn assert_texts(svg_path: &Path, expected: &[&str]) {
    let svg = std::fs::read_to_string(svg_path).unwrap();
    assert!(svg.starts_with("<svg"), "{}", svg_path.display());
    let texts = svg_texts(&svg);
    for text in expected {
        assert!(
            texts.iter().any(|t| t == text),
            "{} lacks the text {text:?}; has {texts:?}",
            svg_path.display()
        );
    }
}

const BC_RED: [u8; 3] = [214, 39, 40];
const NDO_BLUE: [u8; 3] = [31, 119, 180];

#[test]
fn all_figures_are_written_as_png_and_svg() {
    let dir = tempfile::tempdir().unwrap();
    let runs = [
        synthetic("BC", 20.0, 5e-3, false),
        synthetic("ABSMC+NDO", 20.0, 2e-4, true),
    ];
    let written = plots::write_all(&runs, &FigureOptions::for_case(Case::One), dir.path()).unwrap();
    let names: Vec<String> = written
        .iter()
        .map(|w| w.png.file_name().unwrap().to_string_lossy().into_owned())
        .collect();
    assert_eq!(
        names,
        [
            "case1-tracking-error.png",
            "case1-voltage.png",
            "case1-joint-disturbance.png",
            "case1-motor-disturbance.png",
            "case1-overview.png",
        ]
    );
    for w in &written {
        assert_eq!(w.svg, w.png.with_extension("svg"));
        let png = decode_png(&w.png);
        let expected = match w.figure {
            Figure::Overview => (1560, 484),
            _ => (1200, 954),
        };
        assert_eq!((png.width, png.height), expected, "{}", w.png.display());
        assert_drawn(&png);
    }

    let tracking = decode_png(&written[0].png);
    assert!(has_colour(&tracking, BC_RED), "BC's line is drawn");
    assert!(has_colour(&tracking, NDO_BLUE), "ABSMC+NDO's line is drawn");

    assert_texts(
        &written[0].svg,
        &[
            "Case 1: joint position tracking error (cf. paper Fig. 3)",
            "First slider (l1)",
            "Second slider (l2)",
            "Active wheel (φ1)",
            "e (mm)",
            "e (mrad)",
            "t (s)",
            "BC",
            "ABSMC+NDO",
            "disturbances on (12 s)",
        ],
    );
    assert_texts(
        &written[1].svg,
        &[
            "Case 1: control input (voltage) of each motor (cf. paper Fig. 5)",
            "u (V)",
        ],
    );
    assert_texts(
        &written[2].svg,
        &[
            "Case 1: estimated vs true disturbance of each joint (cf. paper Fig. 6)",
            "d₁ (N)",
            "d₁ (N·m)",
            "d₁ estimated, ABSMC+NDO",
            "d₁ true",
        ],
    );
    assert_texts(
        &written[3].svg,
        &["d₂ (V)", "d₂ estimated, ABSMC+NDO", "d₂ true"],
    );
}

#[test]
fn the_switch_on_marker_only_when_inside_the_run() {
    let dir = tempfile::tempdir().unwrap();
    let runs = [synthetic("ABSMC", 2.0, 1e-3, false)];
    let case2 =
        plots::write_overview(&runs, &FigureOptions::for_case(Case::Two), dir.path()).unwrap();
    let svg = std::fs::read_to_string(&case2.svg).unwrap();
    assert!(svg.contains("cf. paper Fig. 4") && !svg.contains("disturbances on"));
    // Case 1's switch-on at 12 s lies after this 2 s run: no marker either.
    let case1 =
        plots::write_overview(&runs, &FigureOptions::for_case(Case::One), dir.path()).unwrap();
    let svg = std::fs::read_to_string(&case1.svg).unwrap();
    assert!(svg.contains("cf. paper Fig. 3") && !svg.contains("disturbances on"));
}

#[test]
fn figures_without_data_are_skipped() {
    let dir = tempfile::tempdir().unwrap();
    let time: Vec<f64> = (0..500).map(|k| k as f64 * 1e-3).collect();
    let mut run = Trace::new("over the wire", time.clone());
    for axis in [0, 1, 4] {
        run.insert(
            Signal::TrackingError,
            axis,
            time.iter().map(|t| 1e-4 * t).collect(),
        )
        .unwrap();
    }
    let options = FigureOptions::named("Demo", "demo");
    let written = plots::write_paper_figures(&[run.clone()], &options, dir.path()).unwrap();
    assert_eq!(written.len(), 1);
    assert_eq!(written[0].figure, Figure::TrackingError);
    assert!(written[0].png.ends_with("demo-tracking-error.png"));
    assert_drawn(&decode_png(&written[0].png));
    let svg = std::fs::read_to_string(&written[0].svg).unwrap();
    assert!(svg.contains("Demo: joint position tracking error") && !svg.contains("paper"));
    // Errors peaking at 50 µm are labelled in µm (µrad), not 0.05 mm.
    assert_texts(&written[0].svg, &["e (µm)", "e (µrad)", "t (s)"]);
    assert!(
        plots::write_figure(Figure::Voltage, &[run], &options, dir.path())
            .unwrap()
            .is_none()
    );
    assert!(!dir.path().join("demo-voltage.png").exists());
}

#[test]
fn an_unwritable_directory_is_named_in_the_error() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("not-a-directory");
    std::fs::write(&file, b"x").unwrap();
    let target = file.join("figures");
    let runs = [synthetic("BC", 0.5, 1e-3, false)];
    let err = plots::write_all(&runs, &FigureOptions::for_case(Case::Two), &target).unwrap_err();
    match &err {
        PlotError::Io { path, .. } => assert_eq!(path, &target),
        other => panic!("expected an I/O error, got {other:?}"),
    }
    assert!(
        err.to_string().contains(&*target.to_string_lossy()),
        "{err}"
    );
}

#[test]
fn bad_input_is_a_typed_error() {
    let mut run = Trace::new("short", vec![0.0, 1e-3, 2e-3]);
    let err = run.insert(Signal::Voltage, 4, vec![1.0, 2.0]).unwrap_err();
    assert!(matches!(
        err,
        PlotError::LengthMismatch {
            axis: 4,
            values: 2,
            times: 3,
            ..
        }
    ));
    assert!(err.to_string().contains("short"), "{err}");
    let dir = tempfile::tempdir().unwrap();
    let options = FigureOptions::for_case(Case::Two);
    assert!(matches!(
        plots::write_all(&[], &options, dir.path()),
        Err(PlotError::NoData(_))
    ));
    let empty = Trace::new("empty", Vec::new());
    let err = plots::write_all(&[empty], &options, dir.path()).unwrap_err();
    assert!(matches!(err, PlotError::NoData(_)) && err.to_string().contains("empty"));
}

#[test]
fn simulate_out_writes_the_figures_beside_the_csv() {
    let dir = tempfile::tempdir().unwrap();
    let args = SimulateArgs {
        case: CaseArg::Two,
        controller: None,
        out: Some(dir.path().to_path_buf()),
        json: true,
        config: None,
        trajectory: None,
        duration: Some(0.3),
        estimator_bandwidth: None,
        resistive_term: ResistiveArg::Damped,
        delta_initial: 0.0,
        boundary_layer: None,
        deviation_seed: None,
        current_noise: None,
        noise_seed: 1,
        link_delay: 0.0,
        d2_reading: hcm_gateway::commands::simulate::D2Arg::Volts,
        lead_in: None,
        gateway_config: None,
    };
    execute(&args).unwrap();
    for name in ["case2-absmc.csv", "case2-absmc-ndo.csv"] {
        assert!(dir.path().join(name).exists(), "{name}");
    }
    for stem in [
        "tracking-error",
        "voltage",
        "joint-disturbance",
        "motor-disturbance",
        "overview",
    ] {
        let png = decode_png(&dir.path().join(format!("case2-{stem}.png")));
        assert_drawn(&png);
        let svg = std::fs::read_to_string(dir.path().join(format!("case2-{stem}.svg"))).unwrap();
        assert!(svg.contains("Case 2: "), "{stem}");
    }
    assert_texts(
        &dir.path().join("case2-tracking-error.svg"),
        &["ABSMC", "ABSMC+NDO", "e (mm)"],
    );
    // Only ABSMC+NDO has an observer: its estimate, nobody else's.
    let path = dir.path().join("case2-motor-disturbance.svg");
    assert_texts(&path, &["d₂ estimated, ABSMC+NDO", "d₂ true"]);
    let texts = svg_texts(&std::fs::read_to_string(&path).unwrap());
    assert!(
        !texts.iter().any(|t| t == "d₂ estimated, ABSMC"),
        "{texts:?}"
    );
}

#[test]
fn traces_from_samples_keep_what_the_source_has() {
    struct Wire {
        t: f64,
        error: f64,
    }
    impl plots::PlotSample for Wire {
        fn time(&self) -> f64 {
            self.t
        }
        fn value(&self, signal: Signal, axis: usize) -> Option<f64> {
            (signal == Signal::TrackingError && axis == 0).then_some(self.error)
        }
    }
    let samples: Vec<Wire> = (0..10)
        .map(|k| Wire {
            t: k as f64,
            error: k as f64 * 0.5,
        })
        .collect();
    let trace = Trace::from_samples("wire", &samples);
    assert_eq!(trace.len(), 10);
    assert_eq!(trace.series(Signal::TrackingError, 0).unwrap()[4], 2.0);
    assert!(trace.series(Signal::TrackingError, 1).is_none());
    assert!(trace.series(Signal::Voltage, 0).is_none());
}
