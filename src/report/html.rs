//! The page around the sections: style, the vendored uPlot (MIT; `assets/README.md`) and the
//! report's script inlined so that `index.html` opens offline from the file.

const UPLOT_JS: &str = include_str!("assets/uPlot.iife.min.js");
const UPLOT_CSS: &str = include_str!("assets/uPlot.min.css");
const REPORT_JS: &str = include_str!("assets/report.js");

const STYLE: &str = "body{font-family:sans-serif;max-width:1400px;margin:1em auto;padding:0 1em}\
table{border-collapse:collapse;margin:0.5em 0}td,th{border:1px solid #bbb;padding:2px 8px;text-align:right}\
th{background:#eee}td.l,th.l{text-align:left}img{max-width:100%;border:1px solid #ddd}\
.note{color:#444;font-size:90%;max-width:1100px}.ctl label{margin-right:1em;white-space:nowrap}\
.ctl{margin:0.3em 0}.swatch{display:inline-block;width:12px;height:12px;margin-right:3px;vertical-align:middle}\
td.barcell{width:420px;text-align:left}.bar{display:inline-block;height:12px;background:#4670b4;vertical-align:middle}\
.bar.noise{background:#999}#selftest{background:#f4f4f4;padding:0.5em}";

/// Text escaped for HTML (&, <, >).
pub(crate) fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}

/// The whole page: head (style, uPlot), title, the sections' HTML, the report script.
pub(crate) fn page(record: &str, body: &str) -> String {
    let mut h = String::with_capacity(body.len() + UPLOT_JS.len() + 8192);
    h.push_str("<!DOCTYPE html>\n<html><head><meta charset=\"utf-8\"><title>pulsefit report: ");
    h.push_str(&esc(record));
    h.push_str("</title>\n<style>");
    h.push_str(STYLE);
    h.push_str("</style>\n<style>");
    h.push_str(UPLOT_CSS);
    h.push_str("</style>\n<script>");
    h.push_str(UPLOT_JS);
    h.push_str("</script>\n</head><body>\n");
    h.push_str(&format!("<h1>pulsefit: {}</h1>\n", esc(record)));
    h.push_str(body);
    h.push_str("<script>\n");
    h.push_str(REPORT_JS);
    h.push_str("</script>\n</body></html>\n");
    h
}
