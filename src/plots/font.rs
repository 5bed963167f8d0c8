//! The one font the figures use: DejaVu Sans, shipped in `assets/fonts/`
//! (its licence beside it) and compiled into the binary, registered with
//! plotters' `ab_glyph` text renderer. No system font or font library is
//! looked up, so plotting works on a machine with only the Rust toolchain.

use std::sync::OnceLock;

use plotters::style::FontStyle;

use super::PlotError;

/// The family name the figures ask for; the embedded font is registered
/// under it.
pub const FAMILY: &str = "sans-serif";

static DEJAVU_SANS: &[u8] = include_bytes!("../../assets/fonts/DejaVuSans.ttf");

/// Registers the embedded font once per process; later calls return the
/// first outcome.
pub fn ensure_registered() -> Result<(), PlotError> {
    static REGISTERED: OnceLock<bool> = OnceLock::new();
    let ok = *REGISTERED.get_or_init(|| {
        plotters::style::register_font(FAMILY, FontStyle::Normal, DEJAVU_SANS).is_ok()
    });
    if ok {
        Ok(())
    } else {
        Err(PlotError::Font)
    }
}
