//! What an effect tells the searches about itself beyond its terms: the contexts of the
//! [`super::Effect`] hint methods (the spectral start of `fit/start.rs`, the axes of the
//! batch screen in `fit/screen.rs`, diagnose's eligibility and trial starts, the fault
//! parameters `sensitivity` profiles). They are plain data and one trait in the model's
//! vocabulary: the layers above fill them, the model imports none of those layers.

/// Writes a public parameter value into a start (names the model lacks, or holds, are
/// ignored by the caller).
pub type SetPublic<'a> = dyn FnMut(&str, f64) + 'a;

/// One mesh order's first sidebands at the spectral start (fit/start.rs), rotated into the
/// carrier's frame and by the modulation phase: w = u_m e^{−iζ_m} e^{−iφ}, u_m the upper
/// sideband m f_z + f_r. With u_m = e^{iφ}(a_m − i A_m β_m)/2 (Eq. 12, first order):
/// a_m = 2 Re w, β_m = −2 Im w / A_m.
#[derive(Debug, Clone, Copy)]
pub struct Sideband {
    /// Mesh order m.
    pub m: usize,
    /// Measured amplitude of the carrier line m f_z (g_d·A_mH).
    pub carrier: f64,
    pub re: f64,
    pub im: f64,
}

/// The sideband start: φ = arg Σ u_m conj(l_m) / 2 and each order's rotated upper sideband.
#[derive(Debug, Clone)]
pub struct SidebandStart {
    pub phi: f64,
    pub orders: Vec<Sideband>,
}

/// A direction of the batch screen whose basins do not narrow with the window (fit/screen.rs):
/// the screen lays its own grid on it, the effect names the parameters.
#[derive(Debug, Clone, PartialEq)]
pub enum ScreenAxis {
    /// An angle stepped around the circle.
    Circle(String),
    /// A once-per-revolution pulse: its angle around the circle × its width on a grid ×
    /// the sign of its amplitudes.
    Pulse {
        theta: String,
        kappa: String,
        amps: Vec<String>,
    },
}

/// What diagnose knows when it decides which absent catalog effects are candidates.
#[derive(Debug, Clone, Copy)]
pub struct DiagnoseContext {
    /// The model has the mesh carriers.
    pub has_mesh: bool,
    /// A reference fit was given (an effect that needs one is identifiable).
    pub has_reference: bool,
}

/// The estimates diagnose can make from the record and the current fit for an added
/// effect's trial start (implemented in `diagnose/`; the effect picks the one it needs and
/// names its parameters).
pub trait TrialRecord {
    /// The residual folded on the shaft revolution θ_rot: the angle (rad) of its largest
    /// deviation, the signed deviation, and a von Mises width κ from its half width.
    fn revolution_pulse(&self) -> Option<(f64, f64, f64)>;
    /// The residual demodulated at each mesh order m ≤ M's carrier and folded on θ: from the
    /// strongest order, the pulse angle (rad, wrapped to (−π, π]) and width κ, and every
    /// order's projection on that mean-free pulse shape, as (m, projection).
    fn carrier_pulse(&self) -> Option<(f64, f64, Vec<(usize, f64)>)>;
    /// A linear speed drift from the strongest mesh line's frequency in the record's two
    /// halves: (drift Hz/s, f_r at t = 0 Hz), when finite.
    fn mesh_line_drift(&self) -> Option<(f64, f64)>;
    /// Evidence of displaced mesh lines: the offset s0 = f_mesh − z f_r (Hz) of the record's
    /// mesh line against the speed of its rotational lines.
    fn mesh_shift(&self) -> Option<f64>;
    /// A parameter's public value in the current fit (None: the current model lacks it).
    fn current(&self, name: &str) -> Option<f64>;
}
