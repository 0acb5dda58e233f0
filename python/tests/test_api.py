"""The Python binding against the CLI: same numbers, zero-copy input, clear errors, GIL released."""

import json
import threading
import time

import numpy as np
import pytest

import pulsefit

# run details, not results: they differ between any two runs
TIMING = ("seconds", "screen_seconds")


def untimed(d: dict) -> dict:
    """The fit object without its run times (also the global search's own)."""
    out = {k: v for k, v in d.items() if k not in TIMING}
    if isinstance(out.get("global_search"), dict):
        out["global_search"] = {k: v for k, v in out["global_search"].items() if k not in TIMING}
    return out


# Floats agree to this relative difference. A fit from a numpy array has differed from the
# CLI's fit of the same file in the last bit or two (1e-16 relative, 2026-12-17; cause not
# found, the suspect is a SIMD path chosen by the samples' alignment); everything else is equal.
ULP_REL = 1e-12


def close(a, b) -> bool:
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(close(a[k], b[k]) for k in a)
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(close(x, y) for x, y in zip(a, b))
    if isinstance(a, float) and isinstance(b, float):
        return a == b or abs(a - b) <= ULP_REL * max(abs(a), abs(b))
    return a == b


def same_as_cli(py: dict, cli_json: dict):
    a = untimed(py)
    b = untimed(cli_json)
    assert a.keys() == b.keys()
    for k in a:
        assert close(a[k], b[k]), f"{k}: python {a[k]!r} != cli {b[k]!r}"


def cli_fit(cli, tmp_path, *args):
    out = tmp_path / f"cli{len(list(tmp_path.iterdir()))}.json"
    cli("fit", *args, "--json", out)
    return json.loads(out.read_text())


def test_fit_equals_cli_on_shipped_healthy_and_wear(cli, data, tmp_path):
    healthy = cli_fit(cli, tmp_path, data / "healthy.npy")
    # from the path (the CLI's loader) and from the array (numpy buffer, the sidecar's metadata)
    by_path = pulsefit.fit(data / "healthy.npy")
    rec = pulsefit.load(data / "healthy.npy")
    by_array = pulsefit.fit(rec.samples, **rec.options())
    same_as_cli(by_path.to_dict(), healthy)
    same_as_cli(by_array.to_dict(), healthy)
    assert 0.0037 < by_array.rel_error < 0.0039  # the record's noise floor, README: 0.378 %
    assert abs(by_array.params["f_r"] - 17.5) < 1e-4

    # the worn record against the healthy reference: CLI file vs Python FitResult
    ref = tmp_path / "healthy.json"
    ref.write_text(json.dumps(healthy))
    model = "rotation,mesh,mesh_am,mesh_fm"
    wear = cli_fit(cli, tmp_path, data / "wear.npy", "--model", model, "--add", "clearance_gain", "--reference", ref)
    w = pulsefit.fit(data / "wear.npy", model=model, add="clearance_gain", reference=by_array)
    same_as_cli(w.to_dict(), wear)
    assert abs(w.params["g_d"] - 1.35) < 1e-3  # truth 1.35


def test_fit_equals_cli_on_short_breakage(cli, short_records, tmp_path):
    spec = "rotation,mesh,mesh_am,mesh_fm,breakage_shift,breakage_pulse"
    p = short_records["breakage"]
    c = cli_fit(cli, tmp_path, p, "--model", spec)
    y, meta = pulsefit.load(p)
    r = pulsefit.fit(y, meta["fs"], rpm=meta["rpm"], teeth=meta["teeth"], name=p.name, model=spec)
    same_as_cli(r.to_dict(), c)
    truth = meta["truth"]["params"]
    assert abs(r.params["k_m"] - truth["k_m"]) < 5 * r.stderr["k_m"] + 1e-3


def test_float64_is_read_in_place_float32_converted(short_records):
    rec = pulsefit.load(short_records["healthy"])
    y = rec.samples
    assert y.dtype == np.float64 and y.flags.c_contiguous
    r64 = pulsefit.fit(y, **rec.options())
    # the engine read numpy's own buffer
    assert r64._input_address == y.ctypes.data
    assert pulsefit._native._input_address(y) == y.ctypes.data

    y32 = y.astype(np.float32)
    r32 = pulsefit.fit(y32, **rec.options())
    assert r32._input_address != y32.ctypes.data  # a float64 copy
    # float32 rounds the samples by ~1e-7 relative: the same fit within far less than the noise
    assert abs(r32.rel_error - r64.rel_error) < 1e-4 * r64.rel_error
    assert abs(r32.params["f_r"] - r64.params["f_r"]) < 1e-3 * r64.stderr["f_r"] + 1e-9

    # a strided view is copied (the engine needs contiguous samples), not refused
    v = np.repeat(y, 2)[::2]
    assert not v.flags.c_contiguous
    rv = pulsefit.fit(v, **rec.options())
    assert rv._input_address != v.ctypes.data
    assert rv.to_dict()["params"] == r64.to_dict()["params"]


def test_bad_arrays_raise_clear_errors(short_records):
    rec = pulsefit.load(short_records["healthy"])
    opts = rec.options()
    y = rec.samples.copy()
    y[5] = np.nan
    with pytest.raises(pulsefit.PulsefitError, match=r"healthy.npy: non-finite sample NaN at index 5"):
        pulsefit.fit(y, **opts)
    with pytest.raises(TypeError, match=r"dtype int64"):
        pulsefit.fit(np.arange(1000, dtype=np.int64), **opts)
    with pytest.raises(TypeError, match=r"dtype complex128"):
        pulsefit.fit(rec.samples.astype(np.complex128), **opts)
    with pytest.raises(ValueError, match=r"1-D array .*2 dimensions, shape \[2, 20480\]"):
        pulsefit.fit(rec.samples[: 2 * 20480].reshape(2, -1), **opts)
    with pytest.raises(TypeError, match=r"numpy array"):
        pulsefit.fit({"y": 1}, **opts)
    with pytest.raises(pulsefit.PulsefitError, match=r"record too short: 1 sample"):
        pulsefit.fit(np.zeros(1), **opts)
    with pytest.raises(pulsefit.PulsefitError, match=r"sampling rate unknown"):
        pulsefit.fit(rec.samples, rpm=1050, teeth=12)
    with pytest.raises(pulsefit.PulsefitError, match=r"unknown backend 'tpu'"):
        pulsefit.fit(rec.samples, backend="tpu", **opts)


def test_no_nameplate_is_read_from_the_record(short_records):
    """Without rpm/teeth the fit reads them from the record, as the CLI does; the detection
    (what was found, how sure, the runner-up, what was given) is the result's ``nameplate``.
    The record: the rig's healthy preset, 1050 rpm (f_r = 17.5 Hz), z = 12."""
    rec = pulsefit.load(short_records["healthy"])
    given = pulsefit.fit(rec.samples, **rec.options())
    assert given.nameplate is None and "nameplate" not in given.to_dict()

    r = pulsefit.fit(rec.samples, 20480.0)
    np_ = r.nameplate
    assert np_["teeth"] == 12 and r["teeth"] == 12
    assert np_["f_r_from"] == "record" and np_["teeth_from"] == "record"
    assert np_["sure"] and np_["margin"] >= np_["sure_margin"]
    assert abs(np_["f_r"] - 17.5) <= 4 * np_["f_r_stderr"]
    assert np_["runner_up"]["why"]
    assert abs(r.params["f_r"] - 17.5) <= 4 * r.stderr["f_r"]
    assert any(w.startswith("no nameplate: ") for w in r.warnings)

    # z given, the speed read from the record
    t = pulsefit.fit(rec.samples, 20480.0, teeth=12)
    assert t.nameplate["teeth_from"] == "given" and t.nameplate["f_r_from"] == "record"
    assert abs(t.params["f_r"] - 17.5) <= 4 * t.stderr["f_r"]

    # pure noise tells nothing: refused with the CLI's message
    noise = np.random.default_rng(5).normal(0.0, 1000.0, 40960)
    with pytest.raises(pulsefit.PulsefitError, match=r"shaft speed and tooth count unknown, and the record does not (show|tell) it"):
        pulsefit.fit(noise, 20480.0)
    with pytest.raises(pulsefit.PulsefitError, match=r"shaft speed unknown"):
        pulsefit.fit(noise, 20480.0, teeth=12)


def test_errors_carry_the_cli_message(cli, tmp_path):
    import subprocess

    from conftest import cli_binary

    missing = tmp_path / "nope.npy"
    p = subprocess.run([str(cli_binary()), "fit", str(missing)], capture_output=True, text=True)
    # a missing file is bad input: exit 2 (INTERFACE.md)
    assert p.returncode == 2
    line = [l for l in p.stderr.splitlines() if l.startswith("error: ")][-1]
    with pytest.raises(pulsefit.PulsefitError) as e:
        pulsefit.fit(missing)
    assert "error: " + str(e.value) == line
    with pytest.raises(pulsefit.PulsefitError) as e:
        pulsefit.load(missing)
    assert "error: " + str(e.value) == line


def test_gil_is_released_during_a_fit(short_records):
    """Proof by interleaving, not by timing: a Python thread that stamps the clock in a loop
    gets stamps strictly inside the engine's work span. With the GIL held during the span no
    Python code could run there. And two fits in two threads overlap in time."""
    rec = pulsefit.load(short_records["healthy"])
    stamps = []
    stop = threading.Event()

    def count():
        while not stop.is_set():
            stamps.append(time.time())
            time.sleep(0.001)

    t = threading.Thread(target=count)
    t.start()
    try:
        r = pulsefit.fit(rec.samples, **rec.options())
    finally:
        stop.set()
        t.join()
    t0, t1 = r._span
    inside = [s for s in stamps if t0 < s < t1]
    assert t1 > t0
    assert len(inside) >= 2, f"{len(inside)} Python stamps inside the fit's {t1 - t0:.3f} s"

    barrier = threading.Barrier(2)
    res = {}

    def one(k, p):
        barrier.wait()
        res[k] = pulsefit.fit(p)

    th = [threading.Thread(target=one, args=(k, short_records[k])) for k in ("healthy", "wear")]
    for x in th:
        x.start()
    for x in th:
        x.join()
    (a0, a1), (b0, b1) = res["healthy"]._span, res["wear"]._span
    assert a0 < b1 and b0 < a1, "the two fits' engine spans do not overlap"
    # and threads do not change the numbers
    assert res["healthy"].to_dict()["params"] == pulsefit.fit(short_records["healthy"]).to_dict()["params"]


def test_diagnose_and_grid_equal_cli(cli, short_records, tmp_path):
    p = short_records["breakage"]
    d_cli = tmp_path / "d.json"
    cli("diagnose", p, "--json", d_cli)
    d = pulsefit.diagnose(p)
    c = json.loads(d_cli.read_text())
    assert d["suggestions"][0]["effect"] == c["suggestions"][0]["effect"]
    assert [s["delta_bic"] for s in d["suggestions"]] == [s["delta_bic"] for s in c["suggestions"]]
    assert d["rel_error"] == c["rel_error"]
    # the nominal model misses the breakage: its error is above the noise floor (on 1 s the
    # global search lets f_r absorb most of √K_m/z, so it is not several times the floor)
    assert d["rel_error"] > d["noise_floor_rel"] > 0

    spec = "rotation,mesh,mesh_am,mesh_fm,breakage_shift,breakage_pulse"
    start = pulsefit.fit(p, model=spec)
    start.save(tmp_path / "b.json")
    g_cli = tmp_path / "g.json"
    vary = "k_m=0.02:0.06:5"
    cli("grid", p, "--model", spec, "--from", tmp_path / "b.json", "--vary", vary, "--backend", "cpu",
        "--json", g_cli, "--csv", tmp_path / "g.csv", "--plot", tmp_path / "g.svg")
    g = pulsefit.grid(p, model=spec, start=start, vary=vary, backend="cpu",
                      csv=tmp_path / "g2.csv", plot=tmp_path / "g2.svg")
    gc = json.loads(g_cli.read_text())
    assert g["candidates"] == gc["candidates"] == 5
    assert g["best"] == gc["best"]
    assert g["refined"]["params"] == gc["refined"]["params"]
    assert (tmp_path / "g2.csv").read_text() == (tmp_path / "g.csv").read_text()


def test_compare_writes_the_report(short_records, tmp_path):
    out = pulsefit.compare(short_records["breakage"], report=tmp_path / "rep")
    assert (tmp_path / "rep" / "index.html").exists()
    assert out["report"]["index"].endswith("index.html")
    # the nominal model on a 1-s breakage record: a residual above the noise (f_r absorbs
    # most of the shift on 1 s, see test_diagnose_and_grid_equal_cli)
    assert out["report"]["budget"]["over_noise"] > 1
    assert out["fit"]["rel_error"] > 0.0039  # the noise floor of this record is 0.0038
    assert out["report"]["ledger_steps"] == 1


def test_synth_and_simulate_write_records(data, tmp_path):
    n = pulsefit.synth("wear", tmp_path / "w.npy", seed=3, duration=0.5, fs=10240.0)
    assert n == 5120
    y, meta = pulsefit.load(tmp_path / "w.npy")
    assert y.shape == (5120,) and meta["fs"] == 10240.0 and meta["teeth"] == 12
    assert meta["truth"]["params"]["g_d"] == pytest.approx(1.35)
    s = pulsefit.simulate(data / "pumps" / "cbw10.toml", tmp_path / "s.npy", duration=0.2, d_gap=50e-6)
    assert s["n_samples"] == round(0.2 * 20480)
    assert s["d_gap"] == pytest.approx(50e-6)
    ys, ms = pulsefit.load(tmp_path / "s.npy")
    assert ys.size == s["n_samples"] and np.isfinite(ys).all()
    with pytest.raises(pulsefit.PulsefitError, match="unknown preset 'worn'"):
        pulsefit.synth("worn", tmp_path / "x.npy")


def test_readme_example_runs():
    """The README's five-line example, as written, from the repository root."""
    import os
    import re
    import subprocess
    import sys

    from conftest import ROOT

    text = (ROOT / "README.md").read_text()
    code = re.search(r"```python\n(.*?)```", text, re.S).group(1)
    lines = code.strip().splitlines()
    statements = [l for l in lines if not l.startswith("#")]
    assert len(statements) == 5, statements
    # the README shows what each print prints as the comment after it
    shown = [l[2:] for l in lines if l.startswith("# ")]
    p = subprocess.run([sys.executable, "-c", code + "\nprint('g_d', w.params['g_d'])"], cwd=ROOT,
                       capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    out = p.stdout.splitlines()
    assert out[:len(shown)] == shown, (out, shown)
    assert out[0].startswith("0.378 %  f_r = 17.500")
    assert abs(float(out[-1].split()[1]) - 1.35) < 1e-3
