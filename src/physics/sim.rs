//! The lumped-parameter simulator: one outlet control volume (Eq. 1 with fixed V_out, the
//! outlet balance of Eq. 6) fed by the kinematic flow, drained by the leakage and a load
//! orifice to tank,
//!
//!   dp/dt = B/V_out · ( Q_kin(θ) − Q_leak(θ, p − p_in) − Q_load(p) ),
//!   Q_load = C_d A sqrt(2 (p − p_t)/ρ)  (laminar below 1 kPa, regularising p → p_t),
//!
//! integrated with classical RK4 at `substeps` steps per output sample (the outlet time
//! constant V/(B G) is ~0.5 ms for the shipped pump; the step is checked against the RK4
//! stability limit). Flow integrals use the same RK4 weights as the pressure update, so the
//! discrete mass balance is exact up to V/B (p_end − p_start). The shaft speed is constant.

use rand::rngs::StdRng;
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};

use super::kinematics::{self, Kinematics};
use super::leakage::{LeakCoeffs, LeakageModel};
use super::spec::PumpSpec;
use super::PhysicsError;
use std::f64::consts::PI;

/// Below this pressure drop the orifice is taken laminar (linear), Pa.
const P_LAMINAR: f64 = 1e3;

/// Simulation options.
#[derive(Debug, Clone, PartialEq)]
pub struct SimOptions {
    /// Sample rate, Hz.
    pub fs: f64,
    /// Record length, s.
    pub duration: f64,
    /// Side clearance override, m (None: the spec's d_gap).
    pub d_gap: Option<f64>,
    /// Fraction (0..1) of one driving tooth's addendum lost.
    pub breakage: f64,
    /// Index of the broken driving tooth (its contact passes the pitch point at θ = k 2π/z).
    pub broken_tooth: usize,
    /// Additive white Gaussian sensor noise, Pa (std).
    pub noise_pa: f64,
    /// Quantisation step of the recorded pressure, Pa.
    pub quantization_pa: Option<f64>,
    /// Noise seed.
    pub seed: u64,
    /// RK4 steps per output sample.
    pub substeps: usize,
    /// Simulated and discarded before t = 0 to reach the periodic steady state, s.
    pub warmup: f64,
    /// Shaft angle at t = 0, rad.
    pub theta_start: f64,
}

impl Default for SimOptions {
    fn default() -> Self {
        SimOptions {
            fs: 20480.0,
            duration: 1.0,
            d_gap: None,
            breakage: 0.0,
            broken_tooth: 0,
            noise_pa: 0.0,
            quantization_pa: None,
            seed: 0,
            substeps: 8,
            warmup: 0.05,
            theta_start: 0.0,
        }
    }
}

/// Simulation output: the record and the physical truth behind it.
#[derive(Debug, Clone)]
pub struct SimResult {
    /// Outlet pressure at fs (noise and quantisation applied), Pa gauge.
    pub pressure: Vec<f64>,
    /// The same without noise and quantisation, Pa gauge.
    pub pressure_clean: Vec<f64>,
    pub fs: f64,
    /// Rotational and mesh frequencies, Hz.
    pub f_r: f64,
    pub f_z: f64,
    pub teeth: usize,
    /// Shaft angle at t = 0 (θ(t) = theta_start + 2π f_r t), rad.
    pub theta_start: f64,
    /// Shaft angle at which the broken tooth's contact passes the pitch point, rad.
    pub broken_tooth_mesh_angle: f64,
    /// Shaft-angle window in which the broken tooth's tip land is under the casing bore, rad.
    pub broken_tooth_seal_arc: (f64, f64),
    pub d_gap: f64,
    pub breakage: f64,
    /// Mean of the clean pressure, Pa.
    pub mean_pressure: f64,
    /// Time means over the record (RK4-weighted), m³/s: kinematic flow, flow through the load
    /// (the delivered flow), total leakage, and its sealing-arc and Eq. 3 radial parts.
    pub mean_flow: f64,
    pub q_kinematic_mean: f64,
    pub leakage_mean: f64,
    pub leakage_series_mean: f64,
    pub leakage_radial_mean: f64,
    /// Geometric displacement × speed, m³/s.
    pub ideal_flow: f64,
    /// V/B (p_end − p_start)/T: the storage term left in the mass balance, m³/s.
    pub storage_flow: f64,
    /// The load orifice coefficient K (Q = K sqrt(Δp)), m³/(s Pa^0.5).
    pub orifice_k: f64,
    /// Largest |λ| h seen (RK4 is stable for < 2.78).
    pub max_lambda_h: f64,
    /// True if the broken tooth's early contact end left no pair in contact somewhere.
    pub contact_loss: bool,
}

struct Rhs<'a> {
    kin: &'a Kinematics,
    leak: &'a LeakageModel,
    gain: f64,
    p_in: f64,
    p_t: f64,
    k: f64,
}

#[derive(Clone, Copy)]
struct At {
    qk: f64,
    lc: LeakCoeffs,
}

impl Rhs<'_> {
    #[inline]
    fn at(&self, theta: f64) -> At {
        At {
            qk: self.kin.flow(theta),
            lc: self.leak.eval(theta),
        }
    }
    #[inline]
    fn load(&self, p: f64) -> f64 {
        let dp = p - self.p_t;
        if dp.abs() >= P_LAMINAR {
            self.k * dp.signum() * dp.abs().sqrt()
        } else {
            self.k * dp / P_LAMINAR.sqrt()
        }
    }
    #[inline]
    fn dload(&self, p: f64) -> f64 {
        let dp = (p - self.p_t).abs().max(P_LAMINAR);
        0.5 * self.k / dp.sqrt()
    }
    /// (dp/dt, Q_load, Q_series, Q_radial)
    #[inline]
    fn f(&self, p: f64, a: &At) -> (f64, f64, f64, f64) {
        let dp = p - self.p_in;
        let qs = a.lc.a_series * dp + a.lc.c_series;
        let qr = a.lc.a_radial * dp;
        let ql = self.load(p);
        (self.gain * (a.qk - qs - qr - ql), ql, qs, qr)
    }
}

fn bad(msg: String) -> PhysicsError {
    PhysicsError::BadOptions(msg)
}

/// The options checked against the spec; the clearance the run uses (the option's or the
/// spec's).
fn check_options(spec: &PumpSpec, opts: &SimOptions) -> Result<f64, PhysicsError> {
    if !(opts.fs.is_finite() && opts.fs > 0.0) {
        return Err(bad(format!("fs = {} must be > 0", opts.fs)));
    }
    if !(opts.duration.is_finite() && opts.duration > 0.0) {
        return Err(bad(format!("duration = {} must be > 0", opts.duration)));
    }
    if opts.substeps == 0 {
        return Err(bad("substeps must be >= 1".into()));
    }
    if !(0.0..=1.0).contains(&opts.breakage) {
        return Err(bad(format!(
            "breakage = {} must lie in [0, 1]",
            opts.breakage
        )));
    }
    let z = spec.gear.teeth;
    if opts.broken_tooth >= z {
        return Err(bad(format!(
            "broken_tooth = {} must be < z = {z}",
            opts.broken_tooth
        )));
    }
    let d_gap = opts.d_gap.unwrap_or(spec.clearance.d_gap);
    if !(d_gap.is_finite() && d_gap > 0.0 && d_gap < 1e-3) {
        return Err(bad(format!("d_gap = {d_gap} m must lie in (0, 1 mm)")));
    }
    if !(opts.noise_pa.is_finite() && opts.noise_pa >= 0.0) {
        return Err(bad(format!("noise_pa = {} must be >= 0", opts.noise_pa)));
    }
    if let Some(q) = opts.quantization_pa {
        if !(q.is_finite() && q > 0.0) {
            return Err(bad(format!("quantization_pa = {q} must be > 0")));
        }
    }
    if !(opts.warmup.is_finite() && opts.warmup >= 0.0) {
        return Err(bad(format!("warmup = {} must be >= 0", opts.warmup)));
    }
    Ok(d_gap)
}

/// What the integration gives: the recorded samples, the pressure at the record's start
/// and end, the flows integrated over the record (kinematic, load, series and radial
/// leakage), the largest |λ| h, and whether contact was lost.
struct Run {
    pressure: Vec<f64>,
    p_start: f64,
    p_end: f64,
    ik: f64,
    il: f64,
    is: f64,
    ir: f64,
    max_lh: f64,
    contact_loss: bool,
}

/// RK4 on dp/dt from the quasi-static start `p`, `n_warm_sub` warm-up substeps then `n`
/// samples of `substeps` each (step h), the flows integrated by Simpson's rule over the
/// record.
fn integrate(
    rhs: &Rhs,
    opts: &SimOptions,
    omega: f64,
    mut p: f64,
    (n, n_warm_sub, h): (usize, usize, f64),
) -> Result<Run, PhysicsError> {
    let (kin, gain) = (rhs.kin, rhs.gain);
    let lam = |p: f64, lc: &LeakCoeffs| gain * (lc.a_series + lc.a_radial + rhs.dload(p));
    let t0 = -(n_warm_sub as f64) * h;
    let theta_at = |i: usize| opts.theta_start + omega * (t0 + i as f64 * h);
    let total_sub = n_warm_sub + n * opts.substeps;
    let mut pressure = Vec::with_capacity(n);
    let mut a0 = rhs.at(theta_at(0));
    let (mut ik, mut il, mut is, mut ir) = (0.0, 0.0, 0.0, 0.0);
    let mut max_lh: f64 = 0.0;
    let mut p_start = p;
    let mut contact_loss = false;
    for i in 0..total_sub {
        let rec = i >= n_warm_sub;
        if rec && (i - n_warm_sub).is_multiple_of(opts.substeps) {
            if i == n_warm_sub {
                p_start = p;
            }
            pressure.push(p);
        }
        let am = rhs.at(theta_at(i) + 0.5 * omega * h);
        let a1 = rhs.at(theta_at(i + 1));
        let (k1, l1, s1, r1) = rhs.f(p, &a0);
        let (k2, l2, s2, r2) = rhs.f(p + 0.5 * h * k1, &am);
        let (k3, l3, s3, r3) = rhs.f(p + 0.5 * h * k2, &am);
        let (k4, l4, s4, r4) = rhs.f(p + h * k3, &a1);
        if rec {
            let w = h / 6.0;
            ik += w * (a0.qk + 4.0 * am.qk + a1.qk);
            il += w * (l1 + 2.0 * l2 + 2.0 * l3 + l4);
            is += w * (s1 + 2.0 * s2 + 2.0 * s3 + s4);
            ir += w * (r1 + 2.0 * r2 + 2.0 * r3 + r4);
            if i % 64 == 0 {
                max_lh = max_lh.max(lam(p, &a0.lc) * h);
            }
            if kin.broken.is_some() && !contact_loss {
                contact_loss = kin.contact(theta_at(i)).1;
            }
        } else if i % 64 == 0 {
            max_lh = max_lh.max(lam(p, &a0.lc) * h);
        }
        p += h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4);
        if !p.is_finite() || max_lh > 2.5 {
            return Err(PhysicsError::Unstable(format!(
                "RK4 step h = {h:.3e} s is too large for the outlet time constant (|lambda| h = {max_lh:.2}); raise substeps"
            )));
        }
        a0 = a1;
    }
    Ok(Run {
        pressure,
        p_start,
        p_end: p,
        ik,
        il,
        is,
        ir,
        max_lh,
        contact_loss,
    })
}

/// The recorded pressure with the options' white noise (seeded) and quantization.
fn measured(mut pressure: Vec<f64>, opts: &SimOptions) -> Result<Vec<f64>, PhysicsError> {
    if opts.noise_pa > 0.0 {
        let mut rng = StdRng::seed_from_u64(opts.seed);
        let nd = Normal::new(0.0, opts.noise_pa).map_err(|e| bad(e.to_string()))?;
        for x in pressure.iter_mut() {
            *x += nd.sample(&mut rng);
        }
    }
    if let Some(q) = opts.quantization_pa {
        for x in pressure.iter_mut() {
            *x = (*x / q).round() * q;
        }
    }
    Ok(pressure)
}

/// Simulate the outlet pressure record.
pub fn simulate(spec: &PumpSpec, opts: &SimOptions) -> Result<SimResult, PhysicsError> {
    spec.validate()?;
    let d_gap = check_options(spec, opts)?;
    let z = spec.gear.teeth;

    let kin = Kinematics::new(spec, opts.breakage, opts.broken_tooth);
    let leak = LeakageModel::new(spec, d_gap, opts.breakage, opts.broken_tooth);
    let gain = spec.oil.bulk_modulus / spec.circuit.outlet_volume;
    let rhs = Rhs {
        kin: &kin,
        leak: &leak,
        gain,
        p_in: spec.circuit.inlet_pressure,
        p_t: spec.circuit.tank_pressure,
        k: spec.orifice_k(),
    };
    let omega = spec.omega();
    let n = (opts.duration * opts.fs).round() as usize;
    if n == 0 {
        return Err(bad("duration * fs rounds to 0 samples".into()));
    }
    let h = 1.0 / (opts.fs * opts.substeps as f64);
    let n_warm_sub = (opts.warmup / h).round() as usize;

    // Initial state: quasi-static balance at the mean flow.
    let q_mean = kinematics::mean_flow(spec);
    let p = {
        let mut p = spec.circuit.target_mean_pressure;
        for _ in 0..60 {
            let lc = leak.eval(0.0);
            let r = q_mean - lc.total(p - rhs.p_in) - rhs.load(p);
            let d = -(lc.a_series + lc.a_radial) - rhs.dload(p);
            p -= r / d;
        }
        p
    };
    let run = integrate(&rhs, opts, omega, p, (n, n_warm_sub, h))?;
    let (ik, il, is, ir) = (run.ik, run.il, run.is, run.ir);
    let t_rec = n as f64 / opts.fs;
    let storage = (run.p_end - run.p_start) / gain / t_rec;

    let pressure_clean = run.pressure.clone();
    let mean_pressure = pressure_clean.iter().sum::<f64>() / n as f64;
    let pressure = measured(run.pressure, opts)?;
    let pitch = 2.0 * PI / z as f64;
    let geo = spec.geometry();
    let half = if opts.breakage > 0.0 {
        let ra = kinematics::broken_tip_radius(spec, opts.breakage);
        geo.tooth_thickness_at(ra) / (2.0 * ra)
    } else {
        geo.tip_land / (2.0 * geo.r_a)
    };
    let kb = opts.broken_tooth as f64 * pitch;
    Ok(SimResult {
        pressure,
        pressure_clean,
        fs: opts.fs,
        f_r: spec.f_r(),
        f_z: spec.f_z(),
        teeth: z,
        theta_start: opts.theta_start,
        broken_tooth_mesh_angle: kb,
        broken_tooth_seal_arc: (
            kb + spec.casing.seal_start_deg.to_radians() - half,
            kb + spec.casing.seal_end_deg.to_radians() + half,
        ),
        d_gap,
        breakage: opts.breakage,
        mean_pressure,
        mean_flow: il / t_rec,
        q_kinematic_mean: ik / t_rec,
        leakage_mean: (is + ir) / t_rec,
        leakage_series_mean: is / t_rec,
        leakage_radial_mean: ir / t_rec,
        ideal_flow: q_mean,
        storage_flow: storage,
        orifice_k: rhs.k,
        max_lambda_h: run.max_lh,
        contact_loss: run.contact_loss,
    })
}
