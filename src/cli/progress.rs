//! The CLI's observer: indicatif bars on stderr for the library's long jobs, notes as
//! `stderr` lines. Bars only when stderr is a terminal; nothing but warnings with `--quiet`.
//! The library's trace on stderr under PULSEFIT_TRACE (the fit's stages and a diagnosis'
//! refits) or PULSEFIT_DEBUG (a diagnosis' refits alone), `--quiet` or not.

use std::io::IsTerminal;
use std::sync::Mutex;

use indicatif::{ProgressBar, ProgressStyle};
use pulsefit::observe::{Obs, Observer, Trace};

pub struct Bars {
    quiet: bool,
    draw: bool,
    bar: Mutex<Option<ProgressBar>>,
    /// The finest trace wanted (None: no trace).
    trace: Option<Trace>,
}

impl Bars {
    /// The observer for this run: bars when stderr is a terminal and not `quiet`.
    pub fn obs(quiet: bool) -> Obs {
        Obs::new(Bars {
            quiet,
            draw: !quiet && std::io::stderr().is_terminal(),
            bar: Mutex::new(None),
            trace: if std::env::var_os("PULSEFIT_TRACE").is_some() {
                Some(Trace::Fit)
            } else if std::env::var_os("PULSEFIT_DEBUG").is_some() {
                Some(Trace::Diagnosis)
            } else {
                None
            },
        })
    }

    /// One line on stderr, above the bar when there is one.
    fn line(&self, text: &str) {
        self.with(|b| match b {
            Some(b) => b.suspend(|| eprintln!("{text}")),
            None => eprintln!("{text}"),
        });
    }

    fn with<R>(&self, f: impl FnOnce(&mut Option<ProgressBar>) -> R) -> R {
        let mut g = self.bar.lock().unwrap_or_else(|p| p.into_inner());
        f(&mut g)
    }
}

impl Observer for Bars {
    fn message(&self, text: &str) {
        if !self.quiet {
            self.line(text);
        }
    }

    fn begin(&self, job: &str, total: u64) {
        if !self.draw {
            return;
        }
        let b = if total > 0 {
            let b = ProgressBar::new(total);
            if let Ok(s) = ProgressStyle::with_template("{msg} {bar:40} {pos}/{len}, eta {eta}") {
                b.set_style(s);
            }
            b
        } else {
            let b = ProgressBar::new_spinner();
            b.enable_steady_tick(std::time::Duration::from_millis(120));
            b
        };
        b.set_message(job.to_string());
        self.with(|old| {
            if let Some(o) = old.replace(b) {
                o.finish_and_clear();
            }
        });
    }

    fn progress(&self, done: u64) {
        self.with(|b| {
            if let Some(b) = b {
                b.set_position(done);
            }
        });
    }

    fn end(&self) {
        self.with(|b| {
            if let Some(b) = b.take() {
                b.finish_and_clear();
            }
        });
    }

    fn tracing(&self, level: Trace) -> bool {
        match self.trace {
            Some(Trace::Fit) => true,
            Some(Trace::Diagnosis) => level == Trace::Diagnosis,
            None => false,
        }
    }

    fn trace(&self, _level: Trace, line: &str) {
        self.line(line);
    }
}
