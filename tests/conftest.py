"""Shared fixtures: the reference rig and its exact modal model."""

import contextlib
import threading
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
PIPELINES = ROOT / "pipelines"
SAMPLE_DATA = ROOT / "sample_data"
SHARED = ROOT.parent / "shared"
REAL_UFF = SHARED / "real_uff"


@contextlib.contextmanager
def thread_running(name: str):
    """A thread named ``name`` alive (blocked on an Event) for the duration of the block, as a
    Dask client's or a user's thread would be; joined on leaving."""
    release = threading.Event()
    holder = threading.Thread(target=release.wait, name=name)
    holder.start()
    try:
        yield holder
    finally:
        release.set()
        holder.join()


@pytest.fixture(scope="session")
def rig():
    from recepfl.rig import load_rig

    return load_rig(PIPELINES / "gap_rig.toml")


@pytest.fixture(scope="session")
def exact_modal(rig):
    from recepfl.modal import modal_from_mck

    return modal_from_mck(rig.M, rig.C, rig.K)


def assert_poles_close(actual, expected, rtol):
    """Poles equal within ``rtol`` relative (|Δλ| ≤ rtol |λ|), matched by nearest neighbour."""
    actual = np.asarray(actual, dtype=complex)
    expected = np.asarray(expected, dtype=complex)
    assert actual.shape == expected.shape, (actual, expected)
    for lam in expected:
        nearest = actual[np.argmin(np.abs(actual - lam))]
        assert abs(nearest - lam) <= rtol * abs(lam), f"pole {lam} not matched: nearest {nearest}"
