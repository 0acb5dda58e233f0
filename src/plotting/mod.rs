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
            include_bytes!("../../assets/DejaVuSans.ttf"),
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
/// drawing area of that backend and its value (a `Result`) is returned in `Some`; `None` for
/// any other extension (the caller says which error). Registers the font first. The figure
/// is drawn into a temporary file next to `$path` and renamed onto it only when `$draw`
/// succeeded: a failed or interrupted plot leaves the old file, never a partial one.
macro_rules! draw_by_extension {
    ($path:expr, $size:expr, |$area:ident| $draw:expr) => {{
        let path: &std::path::Path = $path;
        $crate::plotting::register_font();
        let tmp = $crate::records::temp_path(path);
        let out = match $crate::plotting::extension(path).as_str() {
            "svg" => {
                let $area = plotters::prelude::IntoDrawingArea::into_drawing_area(
                    plotters::prelude::SVGBackend::new(&tmp, $size),
                );
                Some($draw)
            }
            "png" => {
                let $area = plotters::prelude::IntoDrawingArea::into_drawing_area(
                    plotters::prelude::BitMapBackend::new(&tmp, $size),
                );
                Some($draw)
            }
            _ => None,
        };
        // the backend has written the file when its area was dropped above
        if out.as_ref().is_some_and(|r| r.is_ok()) {
            if std::fs::rename(&tmp, path).is_err() {
                let _ = std::fs::remove_file(&tmp);
            }
        } else {
            let _ = std::fs::remove_file(&tmp);
        }
        out
    }};
}
pub(crate) use draw_by_extension;
