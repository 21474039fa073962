"""Shared fixtures: the reference rig and its exact modal model."""

import contextlib
import threading
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
PIPELINES = ROOT / "pipelines"
SAMPLE_DATA = ROOT / "sample_data"


def _shared_folder() -> Path:
    """The project's ``shared/`` folder (the paper, the real measurements): ``RECEPFL_SHARED``
    when set, else ``../shared`` beside this checkout (or beside its parent: a git worktree one
    level deeper), else beside the repository it was cloned from (a ``git clone`` into /tmp keeps its origin); the tests that read it fail when none holds it."""
    import os
    import subprocess

    if os.environ.get("RECEPFL_SHARED"):
        return Path(os.environ["RECEPFL_SHARED"])
    beside = ROOT.parent / "shared"
    for folder in (beside, ROOT.parent.parent / "shared"):   # a git worktree one level deeper (wt/<name>)
        if folder.is_dir():
            return folder
    try:
        origin = subprocess.run(["git", "-C", str(ROOT), "remote", "get-url", "origin"], capture_output=True,
                                text=True, timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        origin = ""
    if origin and Path(origin).is_dir() and (Path(origin).resolve().parent / "shared").is_dir():
        return Path(origin).resolve().parent / "shared"
    return beside


SHARED = _shared_folder()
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
