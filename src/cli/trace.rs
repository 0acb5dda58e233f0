//! The library's trace on stderr: pulsefit's `log` records (the fit's windows and search at
//! trace level under PULSEFIT_TRACE, the diagnosis' refits at debug level under
//! PULSEFIT_DEBUG); the drivers' own records stay out (PULSEFIT_VERBOSE is theirs).

struct Trace;

impl log::Log for Trace {
    fn enabled(&self, m: &log::Metadata) -> bool {
        m.target().starts_with("pulsefit")
    }
    fn log(&self, r: &log::Record) {
        if self.enabled(r.metadata()) {
            eprintln!("{}", r.args());
        }
    }
    fn flush(&self) {}
}

static TRACE: Trace = Trace;

/// Install the trace when PULSEFIT_TRACE (everything) or PULSEFIT_DEBUG (the diagnosis'
/// refits) is set; nothing otherwise.
pub fn install() {
    let level = if std::env::var_os("PULSEFIT_TRACE").is_some() {
        log::LevelFilter::Trace
    } else if std::env::var_os("PULSEFIT_DEBUG").is_some() {
        log::LevelFilter::Debug
    } else {
        return;
    };
    if log::set_logger(&TRACE).is_ok() {
        log::set_max_level(level);
    }
}
