"""Records per second: the CLI's multi-record `fit` against pulsefit.fleet on a dask
LocalCluster with 1 and 2 worker processes (and the serial in-process loop), same records,
same machine. Prints a Markdown table for BENCHMARKS.md.

    .venv/bin/python benches/fleet.py [--records 40] [--duration 2] [--cli target/release/pulsefit]

Records: synthetic healthy/worn rig records (20480 Hz, 1050 rpm, z = 12), `duration` s each,
fitted with the nominal model and the CPU screen (`--backend cpu`; LM is CPU f64 anyway).
Cluster start-up is timed apart from the map (a fleet pays it once per session).
"""

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pulsefit
from pulsefit import fleet

ROOT = Path(__file__).resolve().parents[1]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--records", type=int, default=40)
    ap.add_argument("--duration", type=float, default=2.0)
    ap.add_argument("--cli", default=os.environ.get("PULSEFIT_BIN")
                    or str(Path(os.environ.get("CARGO_TARGET_DIR", ROOT / "target")) / "release" / "pulsefit"))
    a = ap.parse_args()

    from dask.distributed import Client, LocalCluster

    tmp = Path(tempfile.mkdtemp(prefix="pulsefit-fleet-bench-"))
    paths = []
    for i in range(a.records):
        p = tmp / f"run{i:03d}.npy"
        pulsefit.synth(("healthy", "wear")[i % 2], p, seed=1000 + i, duration=a.duration)
        paths.append(str(p))
    n = len(paths)
    rows = []

    def load():
        return os.getloadavg()[0]

    # the CLI: one process, records in parallel on its rayon pool, one shared screen backend
    l0 = load()
    t = time.perf_counter()
    subprocess.run([a.cli, "fit", *paths, "--backend", "cpu", "--json", str(tmp / "cli.json")],
                   check=True, capture_output=True)
    dt = time.perf_counter() - t
    cli_rows = json.loads((tmp / "cli.json").read_text())
    assert len(cli_rows) == n
    rows.append(("CLI `pulsefit fit FILES… --backend cpu` (rayon, records in parallel)", "–", dt, n / dt, l0))

    l0 = load()
    t = time.perf_counter()
    serial = fleet.refit(paths, backend="cpu")
    dt = time.perf_counter() - t
    rows.append(("`fleet.refit(paths)` without a cluster (one after the other, in-process)", "–", dt, n / dt, l0))

    results = {}
    for workers, env in ((1, None), (2, None), (2, {"RAYON_NUM_THREADS": "1"})):
        t = time.perf_counter()
        kw = {"env": env} if env else {}
        with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                          dashboard_address=None, **kw) as c, Client(c) as client:
            client.wait_for_workers(workers)
            start = time.perf_counter() - t
            l0 = load()
            t = time.perf_counter()
            table = fleet.refit(paths, client=client, backend="cpu")
            dt = time.perf_counter() - t
        assert table["error"].isna().all()
        # same numbers as the serial run
        assert list(table["rel_error"]) == list(serial["rel_error"])
        label = f"`fleet.refit` on LocalCluster, {workers} worker process(es) × 1 thread"
        if env:
            label += ", RAYON_NUM_THREADS=1 per worker"
        rows.append((label, f"{start:.1f}", dt, n / dt, l0))
        results[(workers, bool(env))] = n / dt

    print(f"{n} records × {a.duration:g} s (20480 Hz, {int(a.duration * 20480)} samples each), nominal model, CPU screen")
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}")
    print()
    print("| path | cluster start s | wall s | records/s | load avg at start |")
    print("|---|---:|---:|---:|---:|")
    for label, start, dt, rps, l0 in rows:
        print(f"| {label} | {start} | {dt:.2f} | {rps:.2f} | {l0:.1f} |")
    one, two = results[(1, False)], results[(2, False)]
    print()
    print(f"second worker: {two / one:.2f}× the records/s of one worker")


if __name__ == "__main__":
    sys.exit(main())
