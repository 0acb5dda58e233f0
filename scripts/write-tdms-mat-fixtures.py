#!/usr/bin/env python3
"""Write the TDMS and MATLAB .mat fixtures of tests/records_tdms_mat.rs with independent
writers (npTDMS, scipy.io.savemat), so that the tests need no Python.

    python3 -m venv /tmp/v && /tmp/v/bin/pip install npTDMS scipy numpy
    /tmp/v/bin/python scripts/write-tdms-mat-fixtures.py tests/data

Every record is 0.25 s of a 17.5-Hz shaft (z = 12) at 2048 Hz: c0 + a rotation line + a
mesh line, in Pa, with the exact values in tests/records_tdms_mat.rs.
"""
import sys
from pathlib import Path

import numpy as np
import scipy.io
from nptdms import ChannelObject, GroupObject, RootObject, TdmsWriter

FS = 2048.0
N = 512
F_R = 17.5
Z = 12


def signal():
    t = np.arange(N) / FS
    return 1.0e5 + 800.0 * np.cos(2 * np.pi * F_R * t + 0.3) + 400.0 * np.cos(2 * np.pi * Z * F_R * t - 1.1)


def main(out: Path):
    out.mkdir(parents=True, exist_ok=True)
    y = signal()
    tach = np.where((np.arange(N) * F_R / FS) % 1.0 < 0.05, 5.0, 0.0)
    # TDMS: one group, two channels; the pressure with its sampling step (wf_increment)
    with TdmsWriter(str(out / "rig.tdms")) as w:
        w.write_segment([
            RootObject(properties={"name": "pulsefit fixture"}),
            GroupObject("rig", properties={}),
            ChannelObject("rig", "pressure", y, properties={"wf_increment": 1.0 / FS, "unit_string": "Pa"}),
            ChannelObject("rig", "tach", tach.astype(np.float32), properties={"wf_increment": 1.0 / FS}),
        ])
    # two segments, int16 data, no wf_increment (f_s from the sidecar or --fs)
    yi = np.round((y - 1.0e5) / 4.0).astype(np.int16)
    with TdmsWriter(str(out / "rig_int16_nofs.tdms")) as w:
        w.write_segment([GroupObject("g"), ChannelObject("g", "p", yi[: N // 2])])
        w.write_segment([ChannelObject("g", "p", yi[N // 2:])])
    # a NaN in the data
    yn = y.copy()
    yn[100] = np.nan
    with TdmsWriter(str(out / "rig_nan.tdms")) as w:
        w.write_segment([GroupObject("rig"), ChannelObject("rig", "pressure", yn, properties={"wf_increment": 1.0 / FS})])
    # MATLAB v5: a column vector, a row vector, fs as a scalar variable
    scipy.io.savemat(str(out / "rig.mat"), {"p": y.reshape(-1, 1), "tach": tach.reshape(1, -1), "fs": np.array([[FS]])})
    scipy.io.savemat(str(out / "rig_compressed.mat"), {"pressure": y.astype(np.float32), "fs": FS}, do_compression=True)
    scipy.io.savemat(str(out / "rig_nan.mat"), {"p": yn, "fs": FS})
    scipy.io.savemat(str(out / "rig_2d.mat"), {"p": np.ones((4, 3)), "fs": FS})
    data = (out / "rig.tdms").read_bytes()
    (out / "rig_truncated.tdms").write_bytes(data[: len(data) // 2])
    data = (out / "rig.mat").read_bytes()
    (out / "rig_truncated.mat").write_bytes(data[: len(data) - 300])


if __name__ == "__main__":
    main(Path(sys.argv[1] if len(sys.argv) > 1 else "tests/data"))
