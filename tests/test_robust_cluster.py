"""recepfl robust on real Dask clusters, and the coverage of its intervals (all slow).

- local process clusters of 1 and 2 workers give the same table as this process;
- a scheduler started as its own process on 127.0.0.1 (``python -m distributed.cli.dask_scheduler``)
  with two workers of their own gives the same robust.h5 as the local cluster, apart from the
  provenance (the root attributes);
- a worker killed mid-run: its tasks are rerun, the result is complete and identical;
- coverage: on synthetic FRFs with a known truth, the 90 % interval of f_n and ζ covers the true
  value in 90 % of 200 repeated experiments (within the 99.9 % binomial band).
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
        if name not in ("seconds", "cpu_seconds"):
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


#: coverage test: repeated synthetic experiments, samples per experiment (α/2 (S + 1) = 1: the basic
#: interval at Weibull positions then covers with probability 0.9 exactly, recepfl.uncertainty.interval)
REPEATS, PER_REPEAT = 200, 19


def coverage_band(repeats: int, level: float = 0.9, confidence: float = 0.999) -> tuple[int, int]:
    """The two-sided ``confidence`` band [low, high] of the number of covering repeats
    K ~ Binomial(repeats, level) of a correct interval: each tail holds at most (1 − c)/2,
    low = binom.ppf((1 − c)/2) (the least k with P(K ≤ k) ≥ (1 − c)/2, so P(K < low) < (1 − c)/2) and
    high = binom.ppf((1 + c)/2) (P(K > high) ≤ (1 − c)/2). For 200 repeats at 0.9 and c = 0.999:
    [165, 192], coverage 0.825–0.96 (mean 180, sd √(200 · 0.9 · 0.1) = 4.24; P(K < 165) = 0.00039,
    P(K > 192) = 0.00048). A correct method fails one of the six quantities (f_n, ζ of 3 modes)
    with probability < 6 · 0.087 % ≈ 0.5 %."""
    from scipy.stats import binom

    return int(binom.ppf((1 - confidence) / 2, repeats, level)), int(binom.ppf((1 + confidence) / 2, repeats, level))


def test_coverage_band_is_the_binomial_999_band():
    from scipy.stats import binom

    low, high = coverage_band(200)
    assert (low, high) == (165, 192)
    assert binom.cdf(low - 1, 200, 0.9) < 0.0005 <= binom.cdf(low, 200, 0.9)      # lower tail
    assert binom.sf(high, 200, 0.9) <= 0.0005 < binom.sf(high - 1, 200, 0.9)       # upper tail


def test_the_90_percent_intervals_cover_the_truth_in_90_percent_of_experiments(tmp_path, rig):
    """200 synthetic hammer tests of the rig (exact receptance + H1 noise of γ² = 0.998, n = 5, the
    noise model itself): for each, 19 samples of the coherence noise model and the library's 90 %
    interval (basic bootstrap, recepfl.uncertainty.interval) of f_n and ζ of every mode. The truth is
    the rig's modal model (modal_from_mck). The number of experiments whose interval covers the
    truth must lie in the 99.9 % binomial band of a correct 90 % interval (coverage_band).
    The samples run on a local cluster of 2 processes while this process builds the next problems."""
    from distributed import Client

    from recepfl.modal import modal_from_mck
    from recepfl.uncertainty import interval
    from recepfl.uncertainty.evaluate import concatenate, evaluate_batch

    truth = modal_from_mck(rig.M, rig.C, rig.K)
    true = np.stack([truth.fn, truth.zeta])
    nominals, futures = [], []
    with local_cluster(2) as cluster, Client(cluster) as client:
        for r in range(REPEATS):
            path = synthetic_frf(tmp_path / f"frf{r}.h5", rig, coherence=0.998, seed=1000 + r,
                                 lines=np.arange(5.0, 21.0, 0.05))
            problem, nominal = build_problem(path, near=truth.fn, band=(5.0, 21.0), max_order=6, refine=True,
                                             seed=r, nonlinearity=None, amplitudes=[0.0])
            nominals.append(np.stack([nominal["fn"], nominal["zeta"]]))
            half = PER_REPEAT // 2
            futures.append([client.submit(evaluate_batch, problem, list(chunk), pure=False)
                            for chunk in (range(half), range(half, PER_REPEAT))])
        tables = [concatenate(client.gather(pair)) for pair in futures]
    covered = np.zeros((2, 3), int)
    for nominal, table in zip(nominals, tables):
        assert table["ok"].all()
        ok = table["ok"]
        low, high = interval(np.stack([table["fn"], table["zeta"]], axis=1), ok, nominal)
        covered += (low <= true) & (true <= high)
    low, high = coverage_band(REPEATS)
    print(f"covering repeats of {REPEATS} (rows f_n, ζ; columns modes 1-3): {covered.tolist()}, band [{low}, {high}]")
    # Measured 2026-12-15: f_n 186 / 185 / 186, ζ 180 / 174 / 176 of 200 (modes 1/2/3), 209 s at load 4–9.
    # The percentile interval of 60 samples at numpy's default positions gave ζ 179 / 165 / 167 here.
    assert np.all((covered >= low) & (covered <= high)), (covered, (low, high))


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
