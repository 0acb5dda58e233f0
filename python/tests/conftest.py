"""Shared fixtures: the repository, the CLI binary (the reference the binding must match)."""

import os
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def cli_binary() -> Path:
    """The release CLI: $PULSEFIT_BIN, else $CARGO_TARGET_DIR or target/ (built if missing)."""
    if os.environ.get("PULSEFIT_BIN"):
        return Path(os.environ["PULSEFIT_BIN"])
    target = Path(os.environ.get("CARGO_TARGET_DIR", ROOT / "target"))
    exe = target / "release" / "pulsefit"
    if not exe.exists():
        subprocess.run(["cargo", "build", "--release", "--bin", "pulsefit"], cwd=ROOT, check=True)
    return exe


@pytest.fixture(scope="session")
def cli():
    exe = cli_binary()

    def run(*args, cwd=None):
        p = subprocess.run([str(exe), *map(str, args)], cwd=cwd, capture_output=True, text=True)
        if p.returncode != 0:
            raise AssertionError(f"pulsefit {' '.join(map(str, args))}: exit {p.returncode}\n{p.stderr}")
        return p

    return run


@pytest.fixture(scope="session")
def data():
    return ROOT / "data"


@pytest.fixture(scope="session")
def short_records(tmp_path_factory):
    """Short synthetic records (the rig's fs/rpm/teeth) with their sidecars: 2 s healthy and
    wear, 1 s breakage (its fits and diagnosis are the slow ones)."""
    import pulsefit

    d = tmp_path_factory.mktemp("short")
    out = {}
    for preset in ("healthy", "wear", "breakage"):
        p = d / f"{preset}.npy"
        pulsefit.synth(preset, p, seed=7, duration=1.0 if preset == "breakage" else 2.0)
        out[preset] = p
    return out
