//! Fitting a model to a record: the fit's pipeline of stages ([`driver`]), the global search
//! over the nonlinear parameters ([`global`]), the batch screen ([`screen`]), start values
//! ([`start`]), the decimated windows ([`decimate`]), uncertainty ([`curvature`], [`result`]);
//! the Levenberg–Marquardt solver ([`lm`]) is generic (it sees only a
//! [`lm::LeastSquaresProblem`]; [`problem`] is the record's).

pub mod curvature;
pub mod decimate;
pub mod driver;
pub mod global;
pub mod lm;
pub mod problem;
pub mod result;
pub mod screen;
pub mod start;
