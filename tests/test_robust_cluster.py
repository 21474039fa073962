"""recepfl robust on real Dask clusters, and the coverage of its intervals (all slow).

- local process clusters of 1 and 2 workers give the same table as this process;
- a scheduler started as its own process on 127.0.0.1 (``python -m distributed.cli.dask_scheduler``)
  with two workers of their own gives the same robust.h5 as the local cluster, apart from the
  provenance (the root attributes);
- a worker killed mid-run: its tasks are rerun, the result is complete and identical;
- coverage: on synthetic FRFs with a known truth, the 90 % interval of f_n and ζ covers the true
  value in ≈ 90 % of 200 repeated experiments.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from conftest import PIPELINES
from recepfl.uncertainty import build_problem
from recepfl.uncertainty.engine import local_cluster, run, run_serial
from test_robust import BAND, small, synthetic_frf  # noqa: F401  (the fixture)

pytestmark = pytest.mark.slow

SAMPLES = 8


def _same(a: dict, b: dict):
    for name in a:
        if name != "seconds":
            assert np.array_equal(a[name], b[name], equal_nan=a[name].dtype.kind in "fc"), name


def test_local_clusters_of_one_and_two_workers_give_the_serial_table(small):
    problem, _ = small
    serial = run_serial(problem, SAMPLES)
    for workers in (1, 2):
        table, info = run(problem, SAMPLES, workers=workers, batch=3, progress=False)
        assert info.workers == workers and info.tasks == 3
        _same(serial, table)


def _h5_contents(path) -> dict:
    """Every dataset and every group attribute except the root's (the provenance)."""
    import h5py

    out = {}
    with h5py.File(path, "r") as h5:
        def visit(name, obj):
            if isinstance(obj, h5py.Dataset):
                out[name] = obj[()]
            for key, value in obj.attrs.items():
                out[f"{name}@{key}"] = value
        h5.visititems(visit)
    return out


@pytest.fixture
def scheduler_process(tmp_path):
    """A Dask scheduler and two workers, each its own process, on 127.0.0.1; stopped afterwards."""
    from distributed import Client

    scheduler_file = tmp_path / "scheduler.json"
    procs = [subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1",
                               "--port", "0", "--no-dashboard", "--scheduler-file", str(scheduler_file)],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        deadline = time.time() + 60
        while not scheduler_file.exists() and time.time() < deadline:
            time.sleep(0.2)
        for _ in range(2):
            procs.append(subprocess.Popen(
                [sys.executable, "-m", "distributed.cli.dask_worker", "--scheduler-file", str(scheduler_file),
                 "--nthreads", "1", "--nworkers", "1", "--no-dashboard", "--host", "127.0.0.1"],
                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        with Client(scheduler_file=str(scheduler_file), timeout="30s") as client:
            client.wait_for_workers(2, timeout=120)
            address = client.scheduler.address
        yield address
    finally:
        for proc in reversed(procs):
            proc.terminate()
        for proc in procs:
            try:
                proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


def test_a_separate_scheduler_with_two_workers_writes_the_same_file(tmp_path, rig, scheduler_process):
    frf = synthetic_frf(tmp_path / "frf.h5", rig)
    common = [sys.executable, "-m", "recepfl", "robust", str(frf), "--config", str(PIPELINES / "gap_rig.toml"),
              "--samples", str(SAMPLES), "--band", *map(str, BAND), "--modes", "3", "--max-order", "8",
              "--amplitudes", "2e-5,4e-5,1e-4,1e-3", "--fn", "16", "--zeta", "0.1", "--closed-loop", "--batch", "3"]
    local = subprocess.run(common + ["-o", str(tmp_path / "local.h5"), "--workers", "2"], capture_output=True, text=True)
    assert local.returncode == 0, local.stderr
    remote = subprocess.run(common + ["-o", str(tmp_path / "remote.h5"), "--scheduler", scheduler_process],
                            capture_output=True, text=True)
    assert remote.returncode == 0, remote.stderr
    assert "P(unstable at some amplitude)" in remote.stdout
    a, b = _h5_contents(tmp_path / "local.h5"), _h5_contents(tmp_path / "remote.h5")
    assert a.keys() == b.keys() and "robust/closed_loop/zeta" in a
    for key in a:
        assert np.array_equal(np.asarray(a[key]), np.asarray(b[key])), key


def test_a_worker_killed_mid_run_loses_no_sample(small):
    """SIGKILL one of two worker processes once the first task is done: the nanny restarts it,
    the scheduler reruns what it held, and the table equals the serial one."""
    from distributed import Client

    problem, _ = small
    samples = 16
    serial = run_serial(problem, samples)
    with local_cluster(2) as cluster, Client(cluster) as client:
        pids = client.run(os.getpid)
        killed = {}

        def kill_one():
            deadline = time.time() + 120
            while time.time() < deadline:
                done = client.run_on_scheduler(
                    lambda dask_scheduler: sum(ts.state == "memory" and str(ts.key).startswith("robust-")
                                               for ts in dask_scheduler.tasks.values()))
                if done >= 1:
                    address, pid = sorted(pids.items())[0]
                    os.kill(pid, signal.SIGKILL)
                    killed["pid"], killed["at"] = pid, done
                    return
                time.sleep(0.05)

        thread = threading.Thread(target=kill_one)
        thread.start()
        table, info = run(problem, samples, batch=1, progress=False, client=client)
        thread.join()
        assert killed and killed["at"] < samples          # it died mid-run
        assert killed["pid"] not in client.run(os.getpid).values()
    _same(serial, table)


def test_the_90_percent_intervals_cover_the_truth_in_about_90_percent_of_experiments(tmp_path, rig):
    """200 synthetic hammer tests of the rig (exact receptance + H1 noise of γ² = 0.998, n = 5):
    for each, 60 samples of the coherence noise model and the 5–95 % interval of f_n and ζ of
    every mode. The truth is the rig's modal model (modal_from_mck)."""
    from recepfl.modal import modal_from_mck

    truth = modal_from_mck(rig.M, rig.C, rig.K)
    repeats, samples = 200, 60
    hits = np.zeros((2, 3))
    for r in range(repeats):
        path = synthetic_frf(tmp_path / "frf.h5", rig, coherence=0.998, seed=1000 + r,
                             lines=np.arange(5.0, 21.0, 0.05))
        problem, _ = build_problem(path, near=truth.fn, band=(5.0, 21.0), max_order=6, refine=True, seed=r,
                                   nonlinearity=None, amplitudes=[0.0])
        table = run_serial(problem, samples)
        ok = table["ok"]
        assert ok.mean() > 0.95
        for q, (name, true) in enumerate((("fn", truth.fn), ("zeta", truth.zeta))):
            low, high = np.quantile(table[name][ok], [0.05, 0.95], axis=0)
            hits[q] += (low <= true) & (true <= high)
    coverage = hits / repeats
    # Expected ≈ 0.885, not 0.90: the 5–95 % sample quantiles of 60 draws cover ≈ 0.885 of the
    # sampling distribution. Binomial sd over 200 repeats ≈ 0.022: ± 3 sd around 0.885 → [0.82, 0.95].
    # Measured 2026-12-15: f_n 0.86 / 0.88 / 0.92, ζ 0.895 / 0.825 / 0.835 (modes 1/2/3): the ζ
    # intervals of modes 2 and 3 run short by a few points (the percentile interval does not
    # correct the small bias of ζ under noise; docs/robust.md).
    assert np.all((coverage > 0.82) & (coverage < 0.95)), coverage


def test_simulated_closed_loop_of_each_sample_agrees_with_its_prediction(tmp_path, rig):
    """--simulate: the virtual closed-loop hammer tests (time domain, exact plant, identified by the
    closed-loop fit) of every sample land where that sample's sampled-data prediction says."""
    from recepfl.nonlinear import GapDescribingFunction

    path = synthetic_frf(tmp_path / "frf.h5", rig)
    problem, _ = build_problem(path, modes=3, band=BAND, max_order=8, amplitudes=[2e-5, 1e-3],
                               nonlinearity=GapDescribingFunction.from_rig(rig.nonlinearity),
                               cases=[(16.0, 0.1)], rig=rig, simulate=True, seed=3)
    table = run_serial(problem, 2)
    assert table["ok"].all() and not table["sim_diverged"].any()
    np.testing.assert_allclose(table["sim_fn"], table["cl_fn"], rtol=0.01)
    np.testing.assert_allclose(table["sim_zeta"], table["cl_zeta"], rtol=0.1)
