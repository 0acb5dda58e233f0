//! The fitted parameters with their units: value and standard error in the same display
//! unit (kPa, kPa/Hz², rad, Hz, …).

use std::path::Path;

use super::context::Ctx;
use super::html::esc;
use super::units::{param_scale, sig};
use super::{Out, ReportError};

pub(crate) fn section(c: &Ctx, _dir: &Path, _out: &mut Out) -> Result<String, ReportError> {
    let r = &c.inp.fit.result;
    let mut h = String::from("<h2>Parameters</h2>\n<p class=note>Value and standard error in the same unit.</p>\n<table id=params><tr><th class=l>name</th><th>value</th><th>± std. error</th><th class=l>unit</th></tr>\n");
    for (k, v) in &r.params {
        let se = r.stderr.get(k).copied().unwrap_or(f64::NAN);
        let s = param_scale(c.param_unit(k), *v);
        h.push_str(&format!(
            "<tr><td class=l>{}</td><td>{}</td><td>{}</td><td class=l>{}</td></tr>\n",
            esc(k),
            sig(s.show(*v), 7),
            sig(s.show(se), 3),
            esc(&s.unit)
        ));
    }
    h.push_str("</table>\n");
    Ok(h)
}
