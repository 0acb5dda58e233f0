//! Plot plumbing shared by every figure of the crate: the bundled font (no system fonts),
//! and the output format chosen by a path's extension (`.svg` or `.png`).

use std::path::Path;
use std::sync::Once;

use plotters::style::FontStyle;

static FONT: Once = Once::new();

/// Register the bundled DejaVu Sans for PNG text (idempotent).
pub fn register_font() {
    FONT.call_once(|| {
        let _ = plotters::style::register_font(
            "sans-serif",
            FontStyle::Normal,
            include_bytes!("../assets/DejaVuSans.ttf"),
        );
    });
}

/// The lowercase extension of a plot path ("" when it has none).
pub fn extension(path: &Path) -> String {
    path.extension()
        .and_then(|e| e.to_str())
        .unwrap_or("")
        .to_ascii_lowercase()
}

/// Draw into `$path` as SVG or PNG by its extension: `$draw` runs with `$area` bound to the
/// drawing area of that backend and its value is returned in `Some`; `None` for any other
/// extension (the caller says which error). Registers the font first.
macro_rules! draw_by_extension {
    ($path:expr, $size:expr, |$area:ident| $draw:expr) => {{
        let path: &std::path::Path = $path;
        $crate::plotting::register_font();
        match $crate::plotting::extension(path).as_str() {
            "svg" => {
                let $area = plotters::prelude::IntoDrawingArea::into_drawing_area(
                    plotters::prelude::SVGBackend::new(path, $size),
                );
                Some($draw)
            }
            "png" => {
                let $area = plotters::prelude::IntoDrawingArea::into_drawing_area(
                    plotters::prelude::BitMapBackend::new(path, $size),
                );
                Some($draw)
            }
            _ => None,
        }
    }};
}
pub(crate) use draw_by_extension;
