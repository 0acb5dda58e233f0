"""pulsefit from Python: fit the Eq. 12 gear-pump model to outlet-pressure records.

The same engine as the ``pulsefit`` command line (Rust, linked in ``pulsefit._native``):

>>> import pulsefit
>>> y, meta = pulsefit.load("data/healthy.npy")          # Pa, and the sidecar's fs/rpm/teeth
>>> r = pulsefit.fit(y, meta["fs"], rpm=meta["rpm"], teeth=meta["teeth"])
>>> r.rel_error, r.params["f_r"], r.stderr["f_r"]          # 1, Hz, Hz
>>> r.to_dict()                                             # the CLI's ``fit --json`` object

Units are SI inside and out (Pa, Hz, rad, Hz² for k_m); a record in kPa/bar/psi is converted
to Pa as the CLI does. Arrays: a contiguous float64 1-D array is read in place (no copy);
float32 and strided arrays are converted to a float64 copy. The GIL is released while the
engine works, so Python threads (and a dask worker's other threads) keep running. Engine
errors raise :class:`PulsefitError` (a ``ValueError``) with the CLI's one-line message.
"""

from __future__ import annotations

import json
import os
from typing import Any, Dict, Iterable, Iterator, List, Mapping, Optional, Sequence, Tuple, Union

import numpy as np

from . import _native
from ._native import PulsefitError

__all__ = [
    "PulsefitError",
    "Record",
    "FitResult",
    "NOMINAL",
    "load",
    "fit",
    "diagnose",
    "compare",
    "grid",
    "simulate",
    "synth",
    "expand_inputs",
    "backend_info",
]

__version__: str = _native.__version__

#: The nominal model of a healthy pump (the CLI's default ``--model``).
NOMINAL: str = _native.NOMINAL

PathLike = Union[str, "os.PathLike[str]"]
Samples = Union[np.ndarray, PathLike]
FitLike = Union["FitResult", Mapping[str, Any], PathLike]

_RECORD_KEYS = ("fs", "rpm", "teeth", "unit", "column", "tach_column", "tach_ppr", "scale", "name")


class Record(tuple):
    """A loaded record: unpacks as ``(samples, meta)``.

    ``samples`` is a float64 array in SI units (Pa for pressure records); ``meta`` a dict with
    ``path``, ``fs`` (Hz), ``n_samples``, ``duration_s``, ``unit``, ``rpm`` (rev/min),
    ``teeth``, ``tach_f_r`` (Hz, from a tachometer channel), ``warnings`` and ``truth``
    (the sidecar's true parameters of a synthetic record, else None).
    """

    def __new__(cls, samples: np.ndarray, meta: Dict[str, Any]) -> "Record":
        return super().__new__(cls, (samples, meta))

    @property
    def samples(self) -> np.ndarray:
        return self[0]

    @property
    def meta(self) -> Dict[str, Any]:
        return self[1]

    def options(self) -> Dict[str, Any]:
        """Keywords that make :func:`fit` of ``samples`` see what the CLI sees for the file:
        fs, rpm, teeth and the file name."""
        m = self[1]
        return {"fs": m["fs"], "rpm": m["rpm"], "teeth": m["teeth"], "name": os.path.basename(m["path"])}


class FitResult:
    """A fit's result. ``params`` and ``stderr`` map MODEL.md names to SI values (stderr None
    where the Jacobian is singular); ``rel_error`` is Eq. 14's relative error (1, not %).
    ``to_dict()`` is the CLI's ``fit --json`` object, key for key."""

    __slots__ = ("_d", "screen", "_input_address", "_span")

    def __init__(self, d: Dict[str, Any], screen: str = "", input_address: int = 0,
                 span: Tuple[float, float] = (0.0, 0.0)) -> None:
        self._d = d
        #: which screen backend the fit used and why (the CLI's "fit: batch screen on …")
        self.screen = screen
        # address of the samples the engine read, and when it worked without the GIL
        # (time.time() seconds): what the tests check zero-copy and GIL release with
        self._input_address = input_address
        self._span = span

    @property
    def params(self) -> Dict[str, float]:
        return dict(self._d["params"])

    @property
    def stderr(self) -> Dict[str, Optional[float]]:
        return dict(self._d["stderr"])

    @property
    def rel_error(self) -> float:
        return self._d["rel_error"]

    @property
    def warnings(self) -> List[str]:
        return list(self._d.get("warnings", []))

    @property
    def model(self) -> List[str]:
        return list(self._d["model"])

    @property
    def nameplate(self) -> Optional[Dict[str, Any]]:
        """The nameplate read from the record when the speed and/or the tooth count were not
        given (the fit JSON's ``nameplate``): ``f_r`` and ``f_r_stderr`` (Hz, the detection
        the fit started from), ``teeth``, ``score``, ``margin`` and ``sure`` (lines of
        evidence), ``runner_up`` (with ``why`` it lost), ``f_r_from`` / ``teeth_from``
        (``"record"``, ``"given"``, ``"tachometer"``, ``"train"``). None when both were given."""
        nameplate = self._d.get("nameplate")
        return dict(nameplate) if nameplate is not None else None

    @property
    def record(self) -> str:
        return self._d["record"]

    @property
    def j(self) -> float:
        """Eq. 14's J, in the record's unit squared (Pa²)."""
        return self._d["j"]

    @property
    def bic(self) -> float:
        return self._d["bic"]

    @property
    def backend(self) -> str:
        """What ran the batch screen: ``"cpu"`` or ``"gpu"`` (fit JSON schema 2)."""
        return self._d["backend"]

    @property
    def backend_detail(self) -> str:
        """The backend's own description: threads and SIMD, or the adapter and why."""
        return self._d.get("backend_detail", self._d["backend"])

    def to_dict(self) -> Dict[str, Any]:
        """The CLI's fit JSON object (a deep copy)."""
        return json.loads(json.dumps(self._d))

    def to_json(self, indent: Optional[int] = 2) -> str:
        return json.dumps(self._d, indent=indent)

    def save(self, path: PathLike) -> None:
        """Write the fit JSON (usable as the CLI's ``--reference`` / ``--from``)."""
        with open(path, "w") as f:
            f.write(self.to_json())

    def __getitem__(self, key: str) -> Any:
        return self._d[key]

    def __repr__(self) -> str:
        return (
            f"FitResult(record={self.record!r}, model={','.join(self.model)!r}, "
            f"rel_error={100 * self.rel_error:.4f} %, f_r={self._d['params'].get('f_r', float('nan')):.6f} Hz, "
            f"{len(self._d['params'])} parameters)"
        )


def _is_path(x: Any) -> bool:
    return isinstance(x, (str, os.PathLike))


def _rec(kw: Dict[str, Any]) -> Dict[str, Any]:
    bad = set(kw) - set(_RECORD_KEYS)
    if bad:
        raise TypeError(f"unknown record option(s): {', '.join(sorted(bad))} (known: {', '.join(_RECORD_KEYS)})")
    return {k: v for k, v in kw.items() if v is not None}


def _fit_arg(prefix: str, v: Optional[FitLike], req: Dict[str, Any]) -> None:
    if v is None:
        return
    if isinstance(v, FitResult):
        req[prefix + "_json"] = json.dumps(v._d)
    elif isinstance(v, Mapping):
        req[prefix + "_json"] = json.dumps(dict(v))
    elif _is_path(v):
        req[prefix + "_path"] = os.fspath(v)
    else:
        raise TypeError(f"{prefix}: expected a FitResult, a fit dict or a fit JSON path (got {type(v).__name__})")


def _req(model: str, add: Union[str, Sequence[str], None], reference: Optional[FitLike], start: Optional[FitLike],
         hold: Optional[Mapping[str, float]], backend: Optional[str], nl: int, m: int, m_high: int) -> Dict[str, Any]:
    if isinstance(add, str):
        add = [add]
    req: Dict[str, Any] = {"model": model, "add": list(add or []), "hold": dict(hold or {}),
                           "backend": backend, "nl": nl, "m": m, "m_high": m_high}
    _fit_arg("reference", reference, req)
    _fit_arg("from", start, req)
    return req


def _src(y: Samples) -> Any:
    if _is_path(y):
        return os.fspath(y)
    if isinstance(y, (list, tuple)):
        return np.asarray(y, dtype=np.float64)
    return y


def load(path: PathLike, **record_options: Any) -> Record:
    """Load a record file (.npy, .csv, .wav, .txt/.dat, any of them .gz) as the CLI does:
    record options (fs, rpm, teeth, unit, column, tach_column, tach_ppr, scale) win over the
    sidecar TOML. Returns ``Record`` = ``(samples, meta)``; samples are float64, in Pa for
    pressure units. The array owns the loader's buffer (no copy)."""
    y, meta = _native.load(os.fspath(path), _rec(record_options))
    return Record(y, json.loads(meta))


def fit(
    y: Samples,
    fs: Optional[float] = None,
    *,
    model: str = NOMINAL,
    add: Union[str, Sequence[str], None] = None,
    rpm: Optional[float] = None,
    teeth: Optional[int] = None,
    reference: Optional[FitLike] = None,
    start: Optional[FitLike] = None,
    hold: Optional[Mapping[str, float]] = None,
    backend: str = "auto",
    nl: int = 6,
    m: int = 6,
    m_high: int = 10,
    **record_options: Any,
) -> FitResult:
    """Fit the model to one record, as ``pulsefit fit``.

    ``y``: a 1-D float64/float32 array of samples (``fs`` in Hz, ``rpm`` the nominal shaft
    speed in rev/min — a hint refined from the data —, ``teeth`` the tooth count z; ``unit``
    and ``name`` optional), or a record path (then fs/rpm/teeth/unit/… are the CLI's record
    flags over the sidecar). ``model``: comma list of effects or a model TOML; ``add``: effects
    appended; ``reference``: a healthy fit of the same pump (FitResult, dict or JSON path: its
    mesh amplitudes are held, g_d is identified); ``start``: start from a previous fit (the
    CLI's ``--from``); ``hold``: parameters held at given SI values; ``backend``: the batch
    screen's backend, ``auto`` (a hardware GPU adapter if there is one, else the CPU), ``gpu``
    or ``cpu``. Levenberg–Marquardt itself runs on the CPU in float64.

    Without ``rpm`` and/or ``teeth`` (and, for a path, none in its sidecar) the shaft speed
    and the tooth count are read from the record, as the CLI does (a gear-train model file
    gives z, and only the speed is read); what was found, how sure and the runner-up are
    :attr:`FitResult.nameplate`. A record that does not tell them surely (e.g. pure noise)
    raises :class:`PulsefitError` naming the candidates.
    """
    rec = _rec(dict(record_options, fs=fs, rpm=rpm, teeth=teeth))
    text, addr, why, span = _native.fit(_src(y), rec, _req(model, add, reference, start, hold, backend, nl, m, m_high))
    return FitResult(json.loads(text), why, addr, span)


def diagnose(
    y: Samples,
    fs: Optional[float] = None,
    *,
    model: str = NOMINAL,
    add: Union[str, Sequence[str], None] = None,
    rpm: Optional[float] = None,
    teeth: Optional[int] = None,
    reference: Optional[FitLike] = None,
    start: Optional[FitLike] = None,
    report: Optional[PathLike] = None,
    nl: int = 6,
    m: int = 6,
    m_high: int = 10,
    **record_options: Any,
) -> Dict[str, Any]:
    """Which effect is missing (``pulsefit diagnose``): fits (or takes ``start``), names the
    residual lines by their orders, tries the matching effects and ranks them by ΔBIC. Returns
    the CLI's ``diagnose --json`` dict (``summary``, ``suggestions``, ``unexplained``, …); with
    ``report`` also writes the report there (its index.html path under ``"report"``)."""
    rec = _rec(dict(record_options, fs=fs, rpm=rpm, teeth=teeth))
    req = _req(model, add, reference, start, None, None, nl, m, m_high)
    return json.loads(_native.diagnose(_src(y), rec, req, None if report is None else os.fspath(report)))


def compare(
    y: Samples,
    fs: Optional[float] = None,
    *,
    report: PathLike,
    model: str = NOMINAL,
    add: Union[str, Sequence[str], None] = None,
    rpm: Optional[float] = None,
    teeth: Optional[int] = None,
    reference: Optional[FitLike] = None,
    start: Optional[FitLike] = None,
    time_range: Optional[Tuple[float, float]] = None,
    nl: int = 6,
    m: int = 6,
    m_high: int = 10,
    **record_options: Any,
) -> Dict[str, Any]:
    """Where the model fails (``pulsefit compare``): writes the report directory ``report``
    (overlays, spectra, residual folded on shaft angle, error budget by band, ledger).
    Returns ``{"fit": fit dict, "report": summary}`` (summary: ``index``, ``files``,
    ``budget``, …). ``time_range``: overlay (start, end) in seconds."""
    rec = _rec(dict(record_options, fs=fs, rpm=rpm, teeth=teeth))
    req = _req(model, add, reference, start, None, None, nl, m, m_high)
    return json.loads(_native.compare(_src(y), rec, req, os.fspath(report), time_range))


def grid(
    y: Samples,
    fs: Optional[float] = None,
    *,
    vary: Union[str, Sequence[str]],
    model: str = NOMINAL + ",breakage_shift,breakage_pulse",
    add: Union[str, Sequence[str], None] = None,
    rpm: Optional[float] = None,
    teeth: Optional[int] = None,
    reference: Optional[FitLike] = None,
    start: Optional[FitLike] = None,
    refine: int = 4,
    backend: str = "auto",
    surface: str = "profile",
    csv: Optional[PathLike] = None,
    plot: Optional[PathLike] = None,
    nl: int = 6,
    m: int = 6,
    m_high: int = 10,
    **record_options: Any,
) -> Dict[str, Any]:
    """Grid search (``pulsefit grid``): every cell of ``vary`` (``"NAME=LO:HI:COUNT"`` in SI,
    one or several) scored as a ``surface`` (``"profile"``: the linear parameters re-solved per
    cell; ``"slice"``: held, on the batch backend), the ``refine`` best refined by LM. Writes
    the error surface CSV and picture (default next to the record, or in the temp directory
    for an array) and returns the CLI's ``grid --json`` dict."""
    if isinstance(vary, str):
        vary = [vary]
    rec = _rec(dict(record_options, fs=fs, rpm=rpm, teeth=teeth))
    req = _req(model, add, reference, start, None, backend, nl, m, m_high)
    return json.loads(_native.grid(_src(y), rec, req, list(vary), refine, surface,
                                   None if csv is None else os.fspath(csv),
                                   None if plot is None else os.fspath(plot)))


def simulate(
    pump: PathLike,
    out: PathLike,
    *,
    d_gap: Optional[float] = None,
    breakage: float = 0.0,
    seed: int = 1,
    duration: float = 30.0,
    noise: float = 1000.0,
    fs: float = 20480.0,
) -> Dict[str, Any]:
    """Simulate the lumped-parameter pump of ``pump`` (TOML; not Eq. 12) and write the record
    and its sidecar to ``out``. ``d_gap`` side clearance in m, ``breakage`` the fraction of a
    tooth's tip height lost (0..1), ``noise`` sensor noise std in Pa, ``duration`` s, ``fs`` Hz.
    Returns a summary (n_samples, f_r Hz, f_z Hz, mean_pressure Pa, …)."""
    return json.loads(_native.simulate(os.fspath(pump), os.fspath(out), d_gap, breakage, seed, duration, noise, fs))


def synth(
    preset: str,
    out: PathLike,
    *,
    seed: int = 1,
    duration: float = 30.0,
    fs: float = 20480.0,
    rpm: float = 1050.0,
    teeth: int = 12,
    noise: float = 1000.0,
    nl: int = 6,
    m: int = 6,
    m_high: int = 10,
) -> int:
    """Write a record drawn from Eq. 12 (preset ``healthy``, ``wear`` or ``breakage``) with
    white noise of std ``noise`` Pa, and its sidecar holding the true parameters; returns the
    number of samples. Defaults are the test rig's (``pulsefit synth``)."""
    return _native.synth(preset, os.fspath(out), seed, duration, fs, rpm, teeth, noise, nl, m, m_high)


def expand_inputs(paths: Union[PathLike, Iterable[PathLike]]) -> List[str]:
    """Record files under ``paths`` (directories expanded to their records, sorted)."""
    if _is_path(paths):
        paths = [paths]  # type: ignore[list-item]
    return [os.fspath(p) for p in _native.expand_inputs([os.fspath(p) for p in paths])]  # type: ignore[union-attr]


def backend_info(kind: str = "auto") -> str:
    """Which screen backend ``kind`` resolves to in this process, and why."""
    return _native.backend_info(kind)
