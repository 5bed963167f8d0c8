//! Plotting needs no system font library: the lock file holds none of the
//! crates plotters' `ttf` feature pulls in (font-kit and the FreeType /
//! fontconfig bindings), and the embedded font renders text on its own.

use hcm_gateway::plots::{self, FigureOptions, Signal, Trace};

#[test]
fn no_font_library_is_in_the_dependency_graph() {
    let lock = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/Cargo.lock"))
        .expect("the workspace's Cargo.lock");
    let packages: Vec<&str> = lock
        .lines()
        .filter_map(|l| l.strip_prefix("name = \""))
        .filter_map(|l| l.strip_suffix('"'))
        .collect();
    assert!(packages.contains(&"plotters") && packages.contains(&"ab_glyph"));
    for banned in [
        "font-kit",
        "freetype",
        "freetype-sys",
        "yeslogic-fontconfig-sys",
        "servo-fontconfig",
        "servo-fontconfig-sys",
        "core-text",
        "dwrote",
    ] {
        assert!(!packages.contains(&banned), "{banned} is in Cargo.lock");
    }
}

#[test]
fn text_is_rendered_from_the_embedded_font() {
    // A figure with one flat line: the only antialiased greys come from text.
    let dir = tempfile::tempdir().unwrap();
    let mut run = Trace::new("flat", vec![0.0, 1.0]);
    run.insert(Signal::TrackingError, 0, vec![0.0, 0.0])
        .unwrap();
    let mut options = FigureOptions::named("Fonts", "fonts");
    options.joints.truncate(1);
    let written = plots::write_overview(&[run], &options, dir.path()).unwrap();
    let decoder = png::Decoder::new(std::io::Cursor::new(std::fs::read(&written.png).unwrap()));
    let mut reader = decoder.read_info().unwrap();
    let mut rgb = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut rgb).unwrap();
    rgb.truncate(info.buffer_size());
    let greys = rgb
        .chunks(3)
        .filter(|p| p[0] == p[1] && p[1] == p[2] && p[0] > 40 && p[0] < 200)
        .count();
    assert!(greys > 200, "only {greys} antialiased text pixels");
}
