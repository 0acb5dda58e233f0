//! The nameplate from the record (`detect_nameplate`): the shaft speed f_r and the tooth
//! count z read from the line structure alone, for records that come without `--rpm`,
//! `--teeth` or a sidecar.
//!
//! Method. The record's lines are the peaks of a 2×-padded 4-term Blackman–Harris power
//! spectrum (sidelobes −92 dB: a strong mesh line makes no spurious neighbours) that stand
//! above a threshold set by the number of independent bins (a noise peak passes with odds
//! ≈ e^−5 per record). Each hypothesis H = (f_r, carrier f_c, z = round(f_c / f_r)) predicts
//! a line set in the order of Eq. 12: the carriers m f_c (m = 1..M; with breakage f_c =
//! f_z + √K_m, so the carriers are taken as measured, not as z f_r), their sidebands
//! m f_c ± k f_r (k = 1..K: the f_r spacing survives a breakage shift) and the rotational
//! comb n f_r (n = 1..N). M, K and N are each chosen by H itself (the prefix that scores
//! best). The score counts every predicted line once: a line with power gains its SNR
//! (capped), a predicted line without power costs a penalty c (2c for a family's
//! fundamental, the first carrier or the shaft line: the strongest line of its family), a
//! line another family already took is free, and a carrier off z f_r (a breakage shift)
//! costs c once (one more parameter). f_r of each hypothesis is refined by weighted least
//! squares over its matched rotational orders (outside the carriers' sideband zones, where
//! a shifted carrier's sidebands sit next to the orders) and sidebands. This is a line-count BIC, and it settles the classic ambiguities by evidence:
//! - f_r/2 (z doubled) predicts the odd orders of f_r/2 and sidebands at ± f_r/2: each
//!   without power costs c ("its odd orders carry no power");
//! - 2 f_r (z halved) leaves the odd orders and the ± f_r sidebands unexplained;
//! - 2z (carrier 2 f_z) leaves the odd mesh orders unexplained; z/2 predicts empty carriers;
//! - a mesh line without rotational lines or sidebands gives no f_r at all: then every z
//!   scores the same and the answer is "not sure" (unless z or f_r is given).
//!
//! The confidence is the margin between the best and the runner-up (the best hypothesis
//! with another z or an f_r more than 1 % away), in units of c: the number of clean lines
//! that tell them apart. Sure: margin ≥ [`SURE_MARGIN`] and the best has evidence for f_r
//! (a rotational line or a sideband) unless z or f_r was given. The f_r of the winner is
//! refined by [`estimate_speed`] (joint exact-DTFT least squares), which also gives its
//! standard error.
//!
//! Files: `types` (the search ranges and the answer: [`Nameplate`], its candidates and
//! the JSON report), `peaks` (the record's lines: Blackman–Harris power spectrum and its
//! peaks), `score` (one hypothesis scored and its f_r refined; why a runner-up lost),
//! `detect` (the candidates, the race and the answer).

mod detect;
mod peaks;
mod score;
mod types;

pub use detect::detect_nameplate;
pub use types::{
    Nameplate, NameplateCandidate, NameplateReport, NameplateSearch, DEFAULT_F_R_RANGE,
    DEFAULT_Z_RANGE, FROM_GIVEN, FROM_RECORD, FROM_TACHOMETER, FROM_TRAIN, SURE_MARGIN,
};
