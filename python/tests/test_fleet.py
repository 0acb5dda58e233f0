"""Fleet refits on a dask LocalCluster: 52 short records, one corrupt, one worker killed while
the map runs. Every good row equals the serial run's; the corrupt row carries its error."""

import os
import shutil
import signal

import numpy as np
import pandas as pd
import pytest

import pulsefit
from pulsefit import fleet

N_GOOD = 51


@pytest.fixture(scope="module")
def records(tmp_path_factory):
    d = tmp_path_factory.mktemp("fleet")
    paths = []
    for i in range(N_GOOD):
        p = d / f"run{i:03d}.npy"
        # 0.75 s healthy and worn records, every seed different (breakage records take 10x
        # longer to fit with the nominal model; the API tests cover them)
        pulsefit.synth(("healthy", "wear")[i % 2], p, seed=100 + i, duration=0.75)
        paths.append(str(p))
    bad = d / "run_corrupt.npy"
    bad.write_bytes(b"\x93NUMPY\x01\x00garbage, not an npy header")
    shutil.copy(d / "run000.toml", d / "run_corrupt.toml")
    paths.insert(17, str(bad))
    return paths


def comparable(df: pd.DataFrame) -> pd.DataFrame:
    return df.drop(columns=list(fleet.RUN_COLUMNS)).reset_index(drop=True)


def assert_same_rows(a: pd.DataFrame, b: pd.DataFrame):
    """Cell by cell, exactly (floats bit for bit; missing equals missing)."""
    a, b = comparable(a), comparable(b)
    assert list(a.columns) == list(b.columns)
    assert len(a) == len(b)
    for ra, rb in zip(a.to_dict("records"), b.to_dict("records")):
        for c in a.columns:
            x, y = ra[c], rb[c]
            if isinstance(x, float) and isinstance(y, float) and x != x and y != y:
                continue
            if x is None and isinstance(y, float) and y != y or y is None and isinstance(x, float) and x != x:
                continue
            assert x == y, f"{ra['path']} {c}: {x!r} != {y!r}"


def test_fleet_on_local_cluster_survives_a_killed_worker(records, tmp_path):
    from dask.distributed import Client, LocalCluster

    serial = fleet.refit(records, backend="cpu")
    out = tmp_path / "fleet.parquet"
    killed = {}

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster, \
            Client(cluster) as client:
        pids = client.run(os.getpid)  # worker address -> pid

        def progress(done, total, row):
            # kill one worker (SIGKILL: no clean shutdown) once a fifth of the rows are in;
            # its running and queued tasks are lost and must be rerun elsewhere
            if done == 10 and not killed:
                addr, pid = sorted(pids.items())[0]
                killed["pid"] = pid
                os.kill(pid, signal.SIGKILL)

        table = fleet.refit(records, client=client, out=out, backend="cpu", retries=2, progress=progress)
        # tasks the scheduler took back from a worker before they finished (the lost worker's)
        rerun = {t[0] for t in cluster.scheduler.transition_log
                 if t[1] == "processing" and t[2] in ("released", "waiting", "no-worker")}

    assert killed, "the worker was not killed"
    assert rerun, "no task of the killed worker was taken back and rerun"
    print(f"killed worker pid {killed['pid']}; tasks rerun elsewhere: {len(rerun)}")
    assert len(table) == len(records) == 52
    back = fleet.read_parquet(out)
    assert list(back["path"]) == records

    # one row per record, the corrupt one with its error and no numbers
    bad = back[back["path"].str.endswith("run_corrupt.npy")]
    assert len(bad) == 1
    assert "run_corrupt.npy: npy" in bad["error"].iloc[0]
    assert np.isnan(bad["rel_error"].iloc[0])
    good = back[back["error"].isna()]
    assert len(good) == N_GOOD

    # every good row identical to the serial run (run details aside)
    assert_same_rows(back[back["error"].isna()], serial[serial["error"].isna()])
    assert (good["rel_error"] > 0).all() and (good["rel_error"] < 0.5).all()
    # the parameters and their standard errors are columns
    assert {"f_r", "f_r_stderr", "a_h1", "a_h1_stderr", "a_l1", "a_l1_stderr", "phi"} <= set(back.columns)
    assert abs(good["f_r"] - 17.5).max() < 1e-2

    # the killed worker did work before it died, and the rows after came from the others
    workers = set(back["worker"].dropna())
    assert any(w.endswith(f":{killed['pid']}") for w in workers)
    assert len(workers) >= 2


def test_fleet_reference_is_broadcast(records, tmp_path):
    """A healthy reference fit, scattered once: the worn records' g_d against it, as the
    serial run gives it."""
    from dask.distributed import Client, LocalCluster

    wear = [p for p in records if not p.endswith("corrupt.npy")][1:12:2]  # odd i: wear
    ref = pulsefit.fit(records[0])
    opts = dict(model="rotation,mesh,mesh_am,mesh_fm", add="clearance_gain", backend="cpu")
    serial = fleet.refit(wear, reference=ref, **opts)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster, \
            Client(cluster) as client:
        table = fleet.refit(wear, client=client, reference=ref, **opts)
    assert table["error"].isna().all()
    assert_same_rows(table, serial)
    assert (abs(table["g_d"] - 1.35) < 0.05).all()
