//! `pulsefit._native`: the Rust side of the Python package. Every function runs the same
//! library code as the CLI (`pulsefit::app`), with the GIL released while it works. Results
//! cross as JSON text made by the same serde types the CLI writes, so `to_dict()` equals the
//! CLI's `--json` output; the Python package (`pkg/pulsefit`) wraps them in objects.

use std::path::PathBuf;
use std::sync::Mutex;

use numpy::{IntoPyArray, PyArray1, PyArrayMethods, PyUntypedArray, PyUntypedArrayMethods};
use pyo3::conversion::FromPyObjectOwned;
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use pulsefit::app::{self, FitRequest, Orders, SynthRequest};
use pulsefit::backend::SharedBatch;
use pulsefit::batch::BackendKind;
use pulsefit::fit::driver::FitResult;
use pulsefit::records::{self, LoadOptions, Record, Unit};

pyo3::create_exception!(
    _native,
    PulsefitError,
    PyValueError,
    "An error of the pulsefit engine; the message is the CLI's (one line, naming the record)."
);

/// One line, as the CLI's `error:` line (main.rs `one_line`): the error and its first cause.
fn one_line(e: &pulsefit::Error) -> String {
    let mut s = e.to_string();
    if let Some(c) = std::error::Error::source(e) {
        if !s.contains(&c.to_string()) {
            s = format!("{s}: {c}");
        }
    }
    s.replace('\n', " ")
}

fn err(e: pulsefit::Error) -> PyErr {
    PulsefitError::new_err(one_line(&e))
}

fn json_err(e: serde_json::Error) -> PyErr {
    PulsefitError::new_err(format!("JSON: {e}"))
}

/// Record options (the CLI's record flags), passed by the Python wrapper as a dict.
#[derive(Default, Clone)]
struct RecOpts {
    fs: Option<f64>,
    rpm: Option<f64>,
    teeth: Option<u32>,
    unit: Option<String>,
    column: Option<usize>,
    tach_column: Option<usize>,
    tach_ppr: Option<u32>,
    scale: Option<f64>,
    /// Name of an in-memory record in messages and in the result's `record`.
    name: Option<String>,
}

fn item<'py, T: FromPyObjectOwned<'py>>(d: &Bound<'py, PyDict>, k: &str) -> PyResult<Option<T>> {
    match d.get_item(k)? {
        Some(v) if !v.is_none() => v.extract::<T>().map(Some).map_err(|e| {
            let e: PyErr = e.into();
            PyTypeError::new_err(format!("{k}: {e}"))
        }),
        _ => Ok(None),
    }
}

impl<'a, 'py> FromPyObject<'a, 'py> for RecOpts {
    type Error = PyErr;
    fn extract(ob: Borrowed<'a, 'py, PyAny>) -> PyResult<Self> {
        let d = ob.cast::<PyDict>()?;
        let d: &Bound<'py, PyDict> = &d;
        Ok(RecOpts {
            fs: item(d, "fs")?,
            rpm: item(d, "rpm")?,
            teeth: item(d, "teeth")?,
            unit: item(d, "unit")?,
            column: item(d, "column")?,
            tach_column: item(d, "tach_column")?,
            tach_ppr: item(d, "tach_ppr")?,
            scale: item(d, "scale")?,
            name: item(d, "name")?,
        })
    }
}

impl RecOpts {
    fn load_options(&self) -> LoadOptions {
        LoadOptions {
            fs: self.fs,
            rpm: self.rpm,
            teeth: self.teeth,
            unit: self.unit.clone(),
            column: self.column,
            tach_column: self.tach_column,
            tach_ppr: self.tach_ppr,
            scale: self.scale,
            // the expanded-input cap: the CLI's default (PULSEFIT_MAX_INPUT_MIB or 1 GiB)
            ..Default::default()
        }
    }
}

/// What a fit needs besides the record (the CLI's fit flags).
#[derive(FromPyObject, Clone)]
#[pyo3(from_item_all)]
struct ReqOpts {
    model: String,
    #[pyo3(default)]
    add: Vec<String>,
    /// A fit JSON file, or the JSON text of a fit (`reference_json`).
    #[pyo3(default)]
    reference_path: Option<PathBuf>,
    #[pyo3(default)]
    reference_json: Option<String>,
    #[pyo3(default)]
    from_path: Option<PathBuf>,
    #[pyo3(default)]
    from_json: Option<String>,
    #[pyo3(default)]
    hold: std::collections::BTreeMap<String, f64>,
    #[pyo3(default)]
    backend: Option<String>,
    nl: usize,
    m: usize,
    m_high: usize,
}

fn fit_from(path: &Option<PathBuf>, text: &Option<String>) -> PyResult<Option<FitResult>> {
    if let Some(p) = path {
        return app::read_fit_json(p).map(Some).map_err(err);
    }
    match text {
        None => Ok(None),
        Some(t) => {
            // as read_fit_json: one object, or the first of an array
            let v: serde_json::Value = serde_json::from_str(t)
                .map_err(|e| PulsefitError::new_err(format!("not a fit JSON: {e}")))?;
            let v = match v {
                serde_json::Value::Array(mut a) if !a.is_empty() => a.remove(0),
                v => v,
            };
            serde_json::from_value(v)
                .map(Some)
                .map_err(|e| PulsefitError::new_err(format!("not a fit JSON: {e}")))
        }
    }
}

fn parse_backend(s: &str) -> PyResult<BackendKind> {
    BackendKind::parse(s)
        .ok_or_else(|| PulsefitError::new_err(format!("unknown backend '{s}' (auto, gpu, cpu)")))
}

/// One shared screen backend per kind and process: a GPU device is opened once, not per fit
/// (the CLI opens one per invocation and shares it between its records the same way).
static SCREENS: Mutex<Vec<(&'static str, SharedBatch, String)>> = Mutex::new(Vec::new());

fn screen_for(kind: &str) -> PyResult<(SharedBatch, String)> {
    let k = parse_backend(kind)?;
    let key: &'static str = match k {
        BackendKind::Auto => "auto",
        BackendKind::Gpu => "gpu",
        BackendKind::Cpu => "cpu",
    };
    let mut s = SCREENS.lock().unwrap_or_else(|p| p.into_inner());
    if let Some((_, b, why)) = s.iter().find(|(n, _, _)| *n == key) {
        return Ok((b.clone(), why.clone()));
    }
    let (b, why) =
        SharedBatch::select(k).map_err(|e| PulsefitError::new_err(format!("fit: {e}")))?;
    s.push((key, b.clone(), why.clone()));
    Ok((b, why))
}

fn request(r: &ReqOpts, screen: Option<SharedBatch>) -> PyResult<FitRequest> {
    // the CLI's builder: `add` appended as the CLI's `--add` (an effect already there once)
    let orders = Orders {
        nl: r.nl,
        m: r.m,
        m_high: r.m_high,
    };
    Ok(FitRequest {
        reference: fit_from(&r.reference_path, &r.reference_json)?,
        from: fit_from(&r.from_path, &r.from_json)?,
        hold: r.hold.clone(),
        screen,
        ..FitRequest::new(&r.model, &r.add, orders)
    })
}

/// Samples of an in-memory record: numpy's own buffer when it is float64 and contiguous,
/// else a converted copy (float32, strided views).
enum Samples<'py> {
    Borrowed(numpy::PyReadonlyArray1<'py, f64>),
    Owned(Vec<f64>),
}

impl Samples<'_> {
    fn slice(&self) -> &[f64] {
        match self {
            Samples::Borrowed(a) => a.as_slice().expect("checked contiguous"),
            Samples::Owned(v) => v,
        }
    }
}

fn samples<'py>(y: &Bound<'py, PyAny>) -> PyResult<Samples<'py>> {
    let Ok(u) = y.cast::<PyUntypedArray>() else {
        return Err(PyTypeError::new_err(format!(
            "y must be a 1-D numpy array of float64 or float32 (got {})",
            y.get_type().name()?
        )));
    };
    if u.ndim() != 1 {
        return Err(PyValueError::new_err(format!(
            "y must be a 1-D array of samples (got {} dimensions, shape {:?}); pass one channel, e.g. y[:, 0]",
            u.ndim(),
            u.shape()
        )));
    }
    if let Ok(a) = y.cast::<PyArray1<f64>>() {
        let ro = a
            .try_readonly()
            .map_err(|e| PyValueError::new_err(format!("y: {e}")))?;
        return Ok(if ro.as_slice().is_ok() {
            Samples::Borrowed(ro)
        } else {
            Samples::Owned(ro.as_array().to_vec())
        });
    }
    if let Ok(a) = y.cast::<PyArray1<f32>>() {
        let ro = a
            .try_readonly()
            .map_err(|e| PyValueError::new_err(format!("y: {e}")))?;
        return Ok(Samples::Owned(
            ro.as_array().iter().map(|&v| v as f64).collect(),
        ));
    }
    Err(PyTypeError::new_err(format!(
        "y must be float64 or float32 samples (got dtype {}); convert with y.astype(numpy.float64)",
        u.dtype().str()?
    )))
}

/// A record around in-memory samples: the loader's checks (length, finiteness, clipping) and
/// unit conversion to Pa, with `name` in the messages. The samples stay in `Samples`; the
/// `Record` carries only the metadata (its `samples` is empty unless `full`).
fn array_record(y: &mut Samples<'_>, o: &RecOpts, full: bool) -> PyResult<Record> {
    let path = PathBuf::from(o.name.clone().unwrap_or_else(|| "<array>".into()));
    let unit = match &o.unit {
        Some(u) => {
            Unit::parse(u).map_err(|e| PulsefitError::new_err(e.with_path(&path).to_string()))?
        }
        None => Unit::Pa,
    };
    let fs = o.fs.ok_or_else(|| {
        PulsefitError::new_err(format!(
            "{}: sampling rate unknown: pass fs=",
            path.display()
        ))
    })?;
    if !(fs.is_finite() && fs > 0.0) {
        return Err(PulsefitError::new_err(format!(
            "{}: invalid sampling rate: {fs} Hz (must be positive)",
            path.display()
        )));
    }
    let x = y.slice();
    records::check_len(&path, x.len()).map_err(|e| PulsefitError::new_err(e.to_string()))?;
    records::check_finite(&path, x, None).map_err(|e| PulsefitError::new_err(e.to_string()))?;
    let warnings = records::clipping_warnings(&path, x, unit, None, None);
    // kPa, bar, … to Pa as the loader does: this needs a copy of the samples
    let k = unit.to_si_factor();
    if k != 1.0 {
        *y = Samples::Owned(x.iter().map(|v| v * k).collect());
    }
    Ok(Record {
        path,
        samples: if full { y.slice().to_vec() } else { Vec::new() },
        fs,
        unit: unit.si(),
        rpm: o.rpm,
        teeth: o.teeth,
        tach: None,
        truth: None,
        warnings,
        nameplate: None,
    })
}

/// A record source: a path (loaded as the CLI loads it) or an array.
enum Source<'py> {
    File(Record),
    Array(Record, Samples<'py>),
}

fn source<'py>(
    py: Python<'py>,
    src: &Bound<'py, PyAny>,
    o: &RecOpts,
    full: bool,
) -> PyResult<Source<'py>> {
    if let Ok(p) = src.extract::<PathBuf>() {
        let opts = o.load_options();
        let r = py.detach(|| app::load_record(&p, &opts)).map_err(err)?;
        return Ok(Source::File(r));
    }
    let mut s = samples(src)?;
    let r = array_record(&mut s, o, full)?;
    Ok(Source::Array(r, s))
}

impl Source<'_> {
    fn record(&self) -> &Record {
        match self {
            Source::File(r) | Source::Array(r, _) => r,
        }
    }
    fn slice(&self) -> &[f64] {
        match self {
            Source::File(r) => &r.samples,
            Source::Array(_, s) => s.slice(),
        }
    }
}

/// The record with its nameplate completed from the samples `y` when the speed or the tooth
/// count is missing, as every CLI command does (`app::fill_nameplate_samples`: a gear train
/// in `spec` gives z, and only the speed is searched); a record that does not tell them
/// surely is refused naming the candidates. Borrowed as it is when both are given.
fn with_nameplate<'a>(
    r: &'a Record,
    y: &[f64],
    spec: &str,
) -> pulsefit::Result<std::borrow::Cow<'a, Record>> {
    if r.teeth.is_some() && app::speed_hint(r).is_ok() {
        return Ok(std::borrow::Cow::Borrowed(r));
    }
    let mut c = r.clone();
    app::fill_nameplate_samples(&mut c, y, None, Some(spec))?;
    Ok(std::borrow::Cow::Owned(c))
}

/// Load a record file as the CLI does; returns (samples, metadata JSON).
#[pyfunction]
#[pyo3(signature = (path, opts))]
fn load<'py>(
    py: Python<'py>,
    path: PathBuf,
    opts: RecOpts,
) -> PyResult<(Bound<'py, PyArray1<f64>>, String)> {
    let lo = opts.load_options();
    let r = py.detach(|| app::load_record(&path, &lo)).map_err(err)?;
    let meta = serde_json::json!({
        "path": r.path.display().to_string(),
        "fs": r.fs,
        "n_samples": r.samples.len(),
        "duration_s": r.samples.len() as f64 / r.fs,
        "unit": r.unit.label(),
        "rpm": r.rpm,
        "teeth": r.teeth,
        "tach_f_r": r.tach.as_ref().map(|t| t.f_r),
        "tach_drift_hz_per_s": r.tach.as_ref().map(|t| t.drift_hz_per_s),
        "warnings": r.warnings,
        "truth": r.truth.as_ref().map(|t| serde_json::json!({
            "model": t.model, "params": t.params, "noise_pa": t.noise_pa, "seed": t.seed })),
    });
    // the Vec becomes the array's buffer (moved, not copied)
    Ok((r.samples.into_pyarray(py), meta.to_string()))
}

/// Fit one record (path or array). Returns (fit JSON, address of the samples the fit read,
/// the screen backend and why it was chosen, the (start, end) of the work without the GIL in
/// seconds since the Unix epoch — the clock of Python's `time.time()`).
#[pyfunction]
#[pyo3(signature = (src, rec, req))]
fn fit<'py>(
    py: Python<'py>,
    src: &Bound<'py, PyAny>,
    rec: RecOpts,
    req: ReqOpts,
) -> PyResult<(String, usize, String, (f64, f64))> {
    let (screen, why) = screen_for(req.backend.as_deref().unwrap_or("auto"))?;
    let request = request(&req, Some(screen))?;
    let s = source(py, src, &rec, false)?;
    let (r, y) = (s.record(), s.slice());
    let ptr = y.as_ptr() as usize;
    let (res, span) = py.detach(|| {
        let t0 = unix_s();
        let res = with_nameplate(r, y, &request.spec)
            .and_then(|r| app::fit_record_samples(&r, y, &request));
        (res, (t0, unix_s()))
    });
    let res = res.map_err(err)?;
    let text = serde_json::to_string(&res.1.result).map_err(json_err)?;
    Ok((text, ptr, why, span))
}

fn unix_s() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs_f64())
        .unwrap_or(0.0)
}

/// Address of the samples the engine would read for `y` (numpy's buffer when borrowed).
#[pyfunction]
fn _input_address(y: &Bound<'_, PyAny>) -> PyResult<usize> {
    Ok(samples(y)?.slice().as_ptr() as usize)
}

/// Diagnose: fit (or take `from`), then the residual lines, signatures and candidate refits.
/// Returns the diagnosis JSON (the CLI's `diagnose --json`), with a report written when asked.
#[pyfunction]
#[pyo3(signature = (src, rec, req, report=None))]
fn diagnose<'py>(
    py: Python<'py>,
    src: &Bound<'py, PyAny>,
    rec: RecOpts,
    req: ReqOpts,
    report: Option<PathBuf>,
) -> PyResult<String> {
    let request = request(&req, None)?;
    let s = source(py, src, &rec, true)?;
    let (r, y) = (s.record(), s.slice());
    py.detach(|| -> pulsefit::Result<String> {
        let r = with_nameplate(r, y, &request.spec)?;
        let r = &*r;
        let (m, fit, fresh) = app::fit_or_from(r, &request)?;
        let spec = if request.from.is_some() {
            fit.result.model.join(",")
        } else {
            request.spec.clone()
        };
        let d = app::diagnose_fit(r, &spec, &m, &fit, request.reference.as_ref())?;
        let mut v = serde_json::to_value(&d)?;
        if let Some(dir) = report {
            let sum = app::report_fit(r, &spec, &m, &fit, &dir, fresh, Some(&d), None)?;
            v["report"] = serde_json::json!(sum.index.display().to_string());
        }
        Ok(v.to_string())
    })
    .map_err(err)
}

/// Compare: fit (or take `from`) and write the report (overlays, spectra, folded residual,
/// error budget, ledger) into `report`. Returns the fit and the report summary as JSON.
#[pyfunction]
#[pyo3(signature = (src, rec, req, report, time_range=None))]
fn compare<'py>(
    py: Python<'py>,
    src: &Bound<'py, PyAny>,
    rec: RecOpts,
    req: ReqOpts,
    report: PathBuf,
    time_range: Option<(f64, f64)>,
) -> PyResult<String> {
    let request = request(&req, None)?;
    if let Some((a, b)) = time_range {
        if !(b > a && a >= 0.0) {
            return Err(PulsefitError::new_err(format!(
                "time_range ({a}, {b}): expected START < END in seconds, START ≥ 0"
            )));
        }
    }
    let s = source(py, src, &rec, true)?;
    let (r, y) = (s.record(), s.slice());
    py.detach(|| -> pulsefit::Result<String> {
        let r = with_nameplate(r, y, &request.spec)?;
        let r = &*r;
        let (m, fit, fresh) = app::fit_or_from(r, &request)?;
        let spec = if request.from.is_some() {
            fit.result.model.join(",")
        } else {
            request.spec.clone()
        };
        let sum = app::report_fit(r, &spec, &m, &fit, &report, fresh, None, time_range)?;
        Ok(serde_json::json!({ "fit": fit.result, "report": sum }).to_string())
    })
    .map_err(err)
}

/// Grid search: evaluate every cell on the batch backend, refine the best with LM; returns
/// the CLI's `grid --json` object.
#[pyfunction]
#[pyo3(signature = (src, rec, req, vary, refine, surface, csv, plot))]
#[allow(clippy::too_many_arguments)]
fn grid<'py>(
    py: Python<'py>,
    src: &Bound<'py, PyAny>,
    rec: RecOpts,
    req: ReqOpts,
    vary: Vec<String>,
    refine: usize,
    surface: String,
    csv: Option<PathBuf>,
    plot: Option<PathBuf>,
) -> PyResult<String> {
    let backend = parse_backend(req.backend.as_deref().unwrap_or("auto"))?;
    let axes = vary
        .iter()
        .map(|v| pulsefit::grid::Axis::parse(v))
        .collect::<pulsefit::Result<Vec<_>>>()
        .map_err(err)?;
    let surface = pulsefit::grid::Surface::parse(&surface).ok_or_else(|| {
        PyValueError::new_err(format!("unknown surface '{surface}' (profile, slice)"))
    })?;
    let fit = request(&req, None)?;
    let s = source(py, src, &rec, true)?;
    let r = s.record();
    let stem = || -> PathBuf {
        match &s {
            Source::File(r) => r.path.clone(),
            Source::Array(..) => std::env::temp_dir().join("pulsefit-array"),
        }
    };
    let g = app::GridRequest {
        fit,
        axes,
        refine,
        surface,
        backend,
        samples: pulsefit::grid::engine::Samples::Auto,
        csv: csv.unwrap_or_else(|| stem().with_extension("grid.csv")),
        plot: plot.unwrap_or_else(|| stem().with_extension("grid.svg")),
    };
    let y = s.slice();
    py.detach(|| with_nameplate(r, y, &g.fit.spec).and_then(|r| app::grid_record(&r, &g)))
        .map_err(err)
        .and_then(|o| serde_json::to_string(&o.json).map_err(json_err))
}

/// Simulate the lumped-parameter pump and write the record and its sidecar; returns a summary.
#[pyfunction]
#[pyo3(signature = (pump, out, d_gap=None, breakage=0.0, seed=1, duration=30.0, noise=1000.0, fs=20480.0))]
#[allow(clippy::too_many_arguments)]
fn simulate(
    py: Python<'_>,
    pump: PathBuf,
    out: PathBuf,
    d_gap: Option<f64>,
    breakage: f64,
    seed: u64,
    duration: f64,
    noise: f64,
    fs: f64,
) -> PyResult<String> {
    let opts = pulsefit::physics::SimOptions {
        d_gap,
        breakage,
        seed,
        duration,
        noise_pa: noise,
        fs,
        ..Default::default()
    };
    let r = py
        .detach(|| pulsefit::physics::maps::simulate_record(&pump, &opts, &out))
        .map_err(err)?;
    Ok(serde_json::json!({
        "path": out.display().to_string(), "n_samples": r.pressure.len(), "fs": r.fs,
        "d_gap": r.d_gap, "breakage": r.breakage, "mean_pressure": r.mean_pressure,
        "f_r": r.f_r, "f_z": r.f_z, "teeth": r.teeth,
    })
    .to_string())
}

/// Draw a record from Eq. 12 with noise and write it with its sidecar; returns the sample count.
#[pyfunction]
#[pyo3(signature = (preset, out, seed, duration, fs, rpm, teeth, noise, nl, m, m_high))]
#[allow(clippy::too_many_arguments)]
fn synth(
    py: Python<'_>,
    preset: &str,
    out: PathBuf,
    seed: u64,
    duration: f64,
    fs: f64,
    rpm: f64,
    teeth: u32,
    noise: f64,
    nl: usize,
    m: usize,
    m_high: usize,
) -> PyResult<usize> {
    let preset = pulsefit::synth::Preset::parse(preset).ok_or_else(|| {
        PulsefitError::new_err(format!(
            "unknown preset '{preset}' (healthy, wear, breakage)"
        ))
    })?;
    let req = SynthRequest {
        preset,
        out,
        seed,
        duration,
        fs,
        rpm,
        teeth,
        noise,
        orders: Orders { nl, m, m_high },
        add: vec![],
        set: vec![],
    };
    py.detach(|| app::synth_record(&req)).map_err(err)
}

/// Record files under the given paths (directories expanded, sorted), as `fit DIR` does.
#[pyfunction]
fn expand_inputs(paths: Vec<PathBuf>) -> PyResult<Vec<PathBuf>> {
    app::expand_inputs(&paths).map_err(err)
}

/// Screen backend `kind` resolves to in this process, and why (GPU adapter found or not).
#[pyfunction]
fn backend_info(kind: &str) -> PyResult<String> {
    Ok(screen_for(kind)?.1)
}

#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("PulsefitError", m.py().get_type::<PulsefitError>())?;
    m.add_function(wrap_pyfunction!(load, m)?)?;
    m.add_function(wrap_pyfunction!(fit, m)?)?;
    m.add_function(wrap_pyfunction!(_input_address, m)?)?;
    m.add_function(wrap_pyfunction!(diagnose, m)?)?;
    m.add_function(wrap_pyfunction!(compare, m)?)?;
    m.add_function(wrap_pyfunction!(grid, m)?)?;
    m.add_function(wrap_pyfunction!(simulate, m)?)?;
    m.add_function(wrap_pyfunction!(synth, m)?)?;
    m.add_function(wrap_pyfunction!(expand_inputs, m)?)?;
    m.add_function(wrap_pyfunction!(backend_info, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    // the library's one nominal list (pulsefit::model::NOMINAL), read by the package
    m.add("NOMINAL", pulsefit::model::NOMINAL)?;
    Ok(())
}
