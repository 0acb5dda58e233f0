//! The LM paths of a fit and where each stands while they run window by window: a path's
//! start, its windows, its pulse multi-start and the screen's alternative start
//! ([`Path`]); its state between windows ([`PathRun`]: this window's starts, the best of
//! their LM results); what it ends with ([`PathOut`]).

use super::FitOptions;
use crate::fit::lm::{LeastSquaresProblem, LmResult};
use crate::fit::problem::RecordProblem;
use crate::fit::screen::{frequency_errors, screen, Near, ScreenStats};
use crate::model::Model;
use crate::observe::{Obs, Trace};

/// One LM path: a start, the windows (sample counts) it runs on, the θ_b multi-start on its
/// first window, and the screen's alternative start.
#[derive(Clone)]
pub(super) struct Path {
    pub(super) x: Vec<f64>,
    pub(super) windows: Vec<usize>,
    pub(super) multi_start: Option<usize>,
    /// The multi-start's (θ_b, κ_b) pairs (internal values).
    pub(super) pulse_starts: Vec<(f64, f64)>,
    /// Windows of the path run before these (its part up to the common window): the
    /// screen's angles belong to the path's second and third windows, not each part's.
    pub(super) windows_before: usize,
    /// The window before the first of these (samples) and the frequency errors its fit
    /// left ([`crate::fit::screen::frequency_errors`]): the screen of the first one.
    pub(super) prev: Option<(usize, Option<(f64, f64)>)>,
    pub(super) alt: Option<(Vec<f64>, String)>,
    pub(super) label: String,
}

/// What a path ends with: its point, its last window's LM result (cost infinite where the
/// path stopped early), its iterations and screen statistics.
pub(super) struct PathOut {
    pub(super) x: Vec<f64>,
    pub(super) last: LmResult,
    pub(super) iterations: usize,
    pub(super) stats: ScreenStats,
    pub(super) label: String,
    /// Decimation factor of the last window (1: full rate).
    pub(super) factor: usize,
}

/// Where one path stands while the paths run window by window ([`super::lockstep::run_paths`]).
pub(super) struct PathRun {
    pub(super) path: Path,
    pub(super) x: Vec<f64>,
    pub(super) start: String,
    pub(super) iterations: usize,
    pub(super) last: Option<LmResult>,
    pub(super) stats: ScreenStats,
    /// Every start of a window stopped in the race: a worse basin than another path's on
    /// the same samples. The path ends there.
    pub(super) dropped: bool,
    /// Decimation factor of the last window run (1: full rate).
    pub(super) factor: usize,
}

impl PathRun {
    pub(super) fn new(p: Path) -> PathRun {
        PathRun {
            x: p.x.clone(),
            start: p.label.clone(),
            path: p,
            iterations: 0,
            last: None,
            stats: ScreenStats::default(),
            dropped: false,
            factor: 1,
        }
    }

    /// The path's end: a path that stopped early has an infinite cost.
    pub(super) fn out(self) -> PathOut {
        let mut last = self.last.expect("every path runs at least one window");
        if self.dropped {
            last.cost = f64::INFINITY;
        }
        PathOut {
            x: self.x,
            last,
            iterations: self.iterations,
            stats: self.stats,
            label: self.start,
            factor: self.factor,
        }
    }

    /// This window's LM starts: the current point, the screen's pick when it found a lower
    /// J (LM runs from both and the lower cost after LM wins: J before LM ranks basins only
    /// roughly), and on a pulse path's first window the θ_b, κ_b multi-start.
    pub(super) fn starts(
        &mut self,
        model: &Model,
        win: (&[f64], f64),
        fs: f64,
        wi: usize,
        opts: &FitOptions,
    ) -> Vec<(Vec<f64>, Option<usize>)> {
        let windows = &self.path.windows;
        let n = windows[wi];
        let mut starts = vec![(self.x.clone(), None)];
        if let Some(b) = &opts.screen {
            let others = match &self.path.alt {
                Some((xs, _)) if wi == 0 => std::slice::from_ref(xs),
                _ => &[],
            };
            let mut xs = self.x.clone();
            // the angles on the path's second and third windows, the frequencies on every one
            // where the previous window's fit does not pin them
            // (on a part's first window, the window before it and its fit's errors)
            let prev = match wi {
                0 => self.path.prev,
                _ => Some((
                    windows[wi - 1],
                    self.last.as_ref().and_then(|r| frequency_errors(model, r)),
                )),
            };
            let near = prev.map(|(n_prev, se)| Near {
                t_prev: n_prev as f64 / fs,
                angles: self.path.windows_before + wi <= 2,
                se,
            });
            if let Some(k) = screen(
                model,
                &mut xs,
                near,
                others,
                win.0,
                win.1,
                b,
                &mut self.stats,
            ) {
                starts.push((xs, Some(k)));
            }
            opts.obs.trace_with(Trace::Fit, || {
                format!(
                    "\n  window {:.1} s screen: {} candidates so far ({:.2} s), {}",
                    n as f64 / fs,
                    self.stats.candidates,
                    self.stats.seconds,
                    if starts.len() > 1 {
                        "a candidate beat the current point"
                    } else {
                        "kept the current point"
                    }
                )
            });
        }
        // The path's own start again where it beats the point the shorter windows left: a
        // short window sets the parameters it barely determines by its noise, and LM from a
        // good start (a previous fit) can leave the basin there (a pulse's angle on the
        // 0.1-s window ended 1.4 rad off and stayed there); the longer window decides.
        if wi > 0 && self.path.x != self.x {
            let prob = RecordProblem::new(model, win.0, win.1);
            if prob.cost(&self.path.x) < prob.cost(&self.x) {
                opts.obs.trace_with(Trace::Fit, || {
                    format!(
                        "\n  window {:.1} s: the path's start beats the shorter windows' point: LM from both",
                        n as f64 / fs
                    )
                });
                starts.push((self.path.x.clone(), None));
            }
        }
        if let (0, Some(it)) = (wi, self.path.multi_start) {
            // The pulse angle is not in the spectrum's start: multi-start over θ_b, κ_b.
            let ik = model.params.idx("kappa_b");
            let kb_free = !model.params.specs[ik].fixed;
            let angles = &self.path.pulse_starts;
            starts = starts
                .iter()
                .flat_map(|(xs, k)| {
                    angles.iter().map(move |&(tb, kb)| {
                        let mut xs = xs.clone();
                        xs[it] = tb;
                        if kb_free {
                            xs[ik] = kb;
                        }
                        (xs, *k)
                    })
                })
                .collect();
        }
        starts
    }

    /// Take the best of this window's LM results.
    pub(super) fn finish(
        &mut self,
        results: Vec<(LmResult, Option<usize>, bool)>,
        n: usize,
        fs: f64,
        seconds: f64,
        factor: usize,
        obs: &Obs,
    ) {
        let count = results.len();
        let each: Vec<usize> = results.iter().map(|(r, _, _)| r.iterations).collect();
        self.dropped = results.iter().all(|(_, _, stopped)| *stopped);
        let (r, k, _) = results
            .into_iter()
            .min_by(|a, b| a.0.cost.total_cmp(&b.0.cost))
            .unwrap();
        if let Some(k) = k {
            self.stats.moves += 1;
            if k > 0 {
                let label = self.path.alt.as_ref().map_or("", |a| a.1.as_str());
                self.start = format!("{label} (the batch screen preferred it to: {})", self.start);
            }
        }
        self.iterations += r.iterations;
        self.x = r.x.clone();
        obs.trace_with(Trace::Fit, || {
            format!(
                "\n  [{}] window {:.1} s{}: {} start(s), best {} iterations (each: {:?}), {:.2} s, rel cost {:.4e} ({}){}{}",
                self.start.chars().take(40).collect::<String>(),
                n as f64 / fs,
                if factor > 1 { format!(" (decimated by {factor})") } else { String::new() },
                count,
                r.iterations,
                each,
                seconds,
                r.cost,
                r.reason,
                if k.is_some() { ", from the screen's candidate" } else { "" },
                if self.dropped { "; stopped: another path's basin is better here" } else { "" }
            )
        });
        self.last = Some(r);
    }
}
