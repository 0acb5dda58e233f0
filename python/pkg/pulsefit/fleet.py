"""Refit a fleet's records on a dask.distributed cluster, one Parquet row per record.

>>> from dask.distributed import Client, LocalCluster
>>> from pulsefit import fleet
>>> with LocalCluster(n_workers=2, threads_per_worker=1) as c, Client(c) as client:
...     table = fleet.refit(paths, client=client, out="fleet.parquet", reference="healthy.json")

What happens:

- one task per record path (``client.map``); each worker loads its record from the path
  (the paths must be readable on the workers: shared or copied storage), fits it with the
  same engine as the CLI and returns a flat row;
- a record that cannot be loaded or fitted (corrupt file, missing metadata, …) becomes a
  row with ``error`` set (the CLI's message) and no parameters: the other records are never
  lost;
- a worker that dies (killed, out of memory) loses its tasks; the scheduler reruns them on
  the other workers (up to ``distributed.scheduler.allowed-failures``, default 3, per task)
  and ``retries=`` reruns a task that raised a transient, non-engine error (I/O on a network
  file system, …). A task that exhausts both becomes an error row too;
- a reference fit (healthy record of the same pump) is sent to the workers once
  (``client.scatter(..., broadcast=True)``), not once per task;
- ``backend="auto"`` is resolved in each worker process: a worker that sees a hardware GPU
  adapter runs the batch screen there, the others on their CPU (the ``backend`` column says
  which). Levenberg–Marquardt runs on the CPU in float64 everywhere, so the numbers do not
  depend on where a record ran;
- rows come back in the order of ``paths`` and are written as Parquet (pyarrow): ``path``,
  ``record``, ``model``, ``rel_error``, ``j`` (Pa²), ``bic``, ``n_samples``, ``fs`` (Hz),
  ``backend``, ``converged``, ``iterations``, one column per parameter (SI) and one
  ``<name>_stderr``, ``warnings`` (list of strings), ``error`` (None when fitted),
  ``seconds`` and ``worker`` (run details, not results).

Without a client, ``refit`` runs the same rows one after the other in this process (the
serial reference the tests compare the cluster's rows with).
"""

from __future__ import annotations

import os
import socket
import time
from typing import Any, Callable, Dict, List, Mapping, Optional, Sequence, Union

from . import NOMINAL, FitResult, PulsefitError, fit

PathLike = Union[str, "os.PathLike[str]"]

#: Columns every row has, before the parameter columns.
BASE_COLUMNS = ["path", "record", "model", "rel_error", "j", "bic", "n_samples", "fs", "backend",
                "converged", "iterations", "warnings", "error", "seconds", "worker"]
#: Columns that describe the run, not the result (they differ between runs).
RUN_COLUMNS = ("seconds", "worker", "backend")


def _row(path: str, res: Optional[FitResult], error: Optional[str], seconds: float) -> Dict[str, Any]:
    row: Dict[str, Any] = {k: None for k in BASE_COLUMNS}
    row.update(path=path, error=error, seconds=seconds, warnings=[],
               worker=f"{socket.gethostname()}:{os.getpid()}")
    if res is not None:
        d = res.to_dict()
        row.update(record=d["record"], model=",".join(d["model"]), rel_error=d["rel_error"], j=d["j"],
                   bic=d["bic"], n_samples=d["n_samples"], fs=d["fs"], backend=d["backend"],
                   converged=d["converged"], iterations=d["iterations"], warnings=list(d["warnings"]))
        for k, v in d["params"].items():
            row[k] = v
            row[k + "_stderr"] = d["stderr"].get(k)
    return row


def fit_row(path: str, reference: Optional[Mapping[str, Any]] = None, options: Optional[Mapping[str, Any]] = None) -> Dict[str, Any]:
    """Fit one record path into a row. Engine errors (bad record, missing metadata, a model
    that does not apply) are part of the row; anything else raises, so that dask can retry it.
    """
    t0 = time.perf_counter()
    try:
        res = fit(path, reference=reference, **dict(options or {}))
    except PulsefitError as e:
        return _row(path, None, f"{type(e).__name__}: {e}", time.perf_counter() - t0)
    return _row(path, res, None, time.perf_counter() - t0)


def _options(model: str, backend: str, fit_options: Mapping[str, Any]) -> Dict[str, Any]:
    o = dict(fit_options)
    o.setdefault("model", model)
    o.setdefault("backend", backend)
    return o


def _reference_dict(reference: Any) -> Optional[Dict[str, Any]]:
    import json

    if reference is None:
        return None
    if isinstance(reference, FitResult):
        return reference.to_dict()
    if isinstance(reference, Mapping):
        return dict(reference)
    with open(reference) as f:
        v = json.load(f)
    return v[0] if isinstance(v, list) else v


def refit(
    paths: Sequence[PathLike],
    *,
    client: Any = None,
    out: Optional[PathLike] = None,
    model: str = NOMINAL,
    reference: Any = None,
    backend: str = "auto",
    retries: int = 2,
    progress: Optional[Callable[[int, int, Dict[str, Any]], None]] = None,
    **fit_options: Any,
):
    """Fit every record of ``paths`` (on ``client``'s cluster, or serially here without one)
    and return a pandas DataFrame, one row per path in the order given; with ``out`` also
    write it as Parquet. ``reference``: FitResult, dict or fit JSON path, broadcast once.
    ``fit_options``: keywords of :func:`pulsefit.fit` (``add``, ``rpm``, ``teeth``, …).
    ``progress(done, total, row)`` is called here as each row arrives."""
    paths = [os.fspath(p) for p in paths]
    ref = _reference_dict(reference)
    opts = _options(model, backend, fit_options)
    rows: List[Optional[Dict[str, Any]]] = [None] * len(paths)
    if client is None:
        for i, p in enumerate(paths):
            rows[i] = fit_row(p, ref, opts)
            if progress:
                progress(i + 1, len(paths), rows[i])  # type: ignore[arg-type]
    else:
        from dask.distributed import as_completed

        ref_f = client.scatter(ref, broadcast=True) if ref is not None else None
        futures = client.map(fit_row, paths, reference=ref_f, options=opts, retries=retries, pure=False)
        index = {f.key: i for i, f in enumerate(futures)}
        done = 0
        for f in as_completed(futures):
            i = index[f.key]
            if f.status == "error":
                # out of retries / lost with too many workers: still one row for the record
                e = f.exception()
                rows[i] = _row(paths[i], None, f"{type(e).__name__}: {e}", 0.0)
            else:
                rows[i] = f.result()
            done += 1
            if progress:
                progress(done, len(paths), rows[i])  # type: ignore[arg-type]
    table = to_frame([r for r in rows if r is not None])
    if out is not None:
        write_parquet(table, out)
    return table


def to_frame(rows: Sequence[Mapping[str, Any]]):
    """Rows to a DataFrame: the base columns, then the parameters in order of appearance
    (each followed by its ``_stderr``)."""
    import pandas as pd

    cols = list(BASE_COLUMNS)
    for r in rows:
        for k in r:
            if k not in cols:
                cols.append(k)
    return pd.DataFrame([{c: r.get(c) for c in cols} for r in rows], columns=cols)


def write_parquet(table, out: PathLike) -> None:
    """Write the table with explicit types (float64 parameters even when a column is all
    missing, list<string> warnings), atomically (a temp file renamed)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    fields = []
    for c in table.columns:
        if c in ("path", "record", "model", "backend", "error", "worker"):
            t = pa.string()
        elif c == "warnings":
            t = pa.list_(pa.string())
        elif c in ("n_samples", "iterations"):
            t = pa.int64()
        elif c == "converged":
            t = pa.bool_()
        else:
            t = pa.float64()
        fields.append(pa.field(c, t))
    schema = pa.schema(fields)
    def cell(c: str, v: Any) -> Any:
        if _missing(v):
            return None
        return int(v) if c in ("n_samples", "iterations") else v

    data = {c: [cell(c, v) for v in table[c].tolist()] for c in table.columns}
    t = pa.Table.from_pydict(data, schema=schema)
    tmp = f"{os.fspath(out)}.tmp{os.getpid()}"
    pq.write_table(t, tmp)
    os.replace(tmp, out)


def _missing(v: Any) -> bool:
    return v is None or (isinstance(v, float) and v != v)


def read_parquet(path: PathLike):
    """The table written by :func:`refit` (pandas DataFrame)."""
    import pandas as pd
    import pyarrow.parquet as pq

    df = pq.read_table(path).to_pandas()
    # list<string> comes back as numpy arrays: lists, as refit returns them
    # (a Series of objects: a plain list of empty lists would become a 2-D array)
    w = [list(w) if w is not None else [] for w in df["warnings"]]
    df["warnings"] = pd.Series(w, index=df.index, dtype=object)
    return df
