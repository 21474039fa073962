"""recepfl robust on Dask: samples per second on 1 and 2 workers, and the cost of a task.

The sample data (frf_bin.uff imported, band 3–25 Hz, 3 modes, 24 amplitudes of the gap rig's
zero dynamics, coherence noise model with n = 5). Baseline: the same samples evaluated in this
process without Dask (``run_serial``), timed in the same run, wall and CPU. Cluster start-up is
timed apart (it is paid once per command). For each run:

- speed-up = serial wall / run wall (aim ≈ workers on an idle machine);
- task overhead = 1 − (wall time measured inside the tasks) / (workers × run wall): scheduling,
  scatter, pickling and idle tails together (aim < 10 %);
- CPU overhead = (CPU of this process and every worker and nanny process during the run) /
  (CPU of the serial baseline) − 1: what Dask costs beyond the samples themselves, whatever the
  load of the machine (a per-worker slowdown, e.g. BLAS threads oversubscribed, shows here too);
  split into the samples' own CPU in the workers against the serial run (the compute thread's
  CPU time inside the tasks) and the rest (scheduler, client, the workers' event loops: Dask);
- on idle cores = workers × (1 − task overhead) / (1 + CPU overhead): the speed-up over the serial
  run that this CPU accounting gives when every worker has a core of its own (a shared machine,
  load above the core count, does not give them one, and the measured wall-clock speed-up falls
  with the share of a core each process gets).

The last row is the 2-worker run with Dask's stock self-monitoring (profiler every 10 ms, event-loop
tick 20 ms, memory monitor 100 ms, system monitor 500 ms) instead of ``engine.QUIET``.
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

SAMPLES = 64


def _problem(folder: Path):
    from recepfl import io, store
    from recepfl.cli.sweep import read_nonlinearity_table
    from recepfl.nonlinear import nonlinearity_from_settings
    from recepfl.uncertainty import build_problem

    matrix = io.import_files([ROOT / "sample_data" / "frf_bin.uff"])
    path = store.write(folder / "frf.h5", "frf", matrix.datasets(), group_attrs=matrix.group_attrs(), command="bench")
    nl = nonlinearity_from_settings(read_nonlinearity_table(ROOT / "pipelines" / "gap_rig.toml"))
    return build_problem(path, band=(3.0, 25.0), modes=3, nonlinearity=nl, averages=5)[0]


def _cpu_of_tree() -> float:
    """User + system CPU seconds of this process and all its live descendants."""
    import psutil

    me = psutil.Process()
    total = 0.0
    for proc in [me] + me.children(recursive=True):
        try:
            t = proc.cpu_times()
            total += t.user + t.system
        except psutil.NoSuchProcess:
            pass
    return total


def _cluster(workers: int, stock: bool):
    import logging

    from distributed import LocalCluster

    from recepfl.uncertainty.engine import local_cluster

    if not stock:
        return local_cluster(workers)
    return LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1", scheduler_port=0,
                        dashboard_address=None, silence_logs=logging.ERROR,
                        scheduler_kwargs={"dashboard_address": "127.0.0.1:0"})


def main() -> str:
    from distributed import Client

    from recepfl.uncertainty.engine import batch_size, run, run_serial

    load_before = os.getloadavg()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        problem = _problem(Path(tmp))
        run_serial(problem, 2)                       # warm caches
        start, cpu = time.perf_counter(), time.process_time()
        serial = run_serial(problem, SAMPLES)
        t_serial, c_serial = time.perf_counter() - start, time.process_time() - cpu
        per_sample = t_serial / SAMPLES
        for workers, stock in ((1, False), (2, False), (2, True)):
            start = time.perf_counter()
            with _cluster(workers, stock) as cluster, Client(cluster) as client:
                client.run(lambda: __import__("recepfl.uncertainty.analysis") and None)
                startup = time.perf_counter() - start
                run(problem, 2 * workers, batch=1, progress=False, client=client)   # warm the workers
                load = os.getloadavg()[0]
                cpu = _cpu_of_tree()
                table, info = run(problem, SAMPLES, seconds_per_sample=per_sample, progress=False, client=client)
                c_run = _cpu_of_tree() - cpu
            for name in ("fn", "zd_margin"):
                assert (serial[name] == table[name]).all(), name
            overhead = 1 - info.task_seconds / (info.workers * info.wall_seconds)
            rows.append((workers, "Dask stock" if stock else "engine.QUIET", info.batch, info.tasks, startup,
                         SAMPLES / info.wall_seconds, t_serial / info.wall_seconds, overhead, c_run / c_serial - 1,
                         info.wall_seconds, (load + os.getloadavg()[0]) / 2, info.task_cpu_seconds / c_serial - 1,
                         (c_run - info.task_cpu_seconds) / c_serial))
    load_after = os.getloadavg()
    speedup = rows[0][9] / rows[1][9]
    lines = [
        "## robust: samples per second on Dask",
        "",
        f"Sample data (frf_bin.uff, 3–25 Hz, 3 modes, 24 amplitudes), {SAMPLES} samples of the coherence noise "
        "model; baseline the same samples in this process without Dask "
        f"({SAMPLES / t_serial:.2f} samples/s wall, {1000 * per_sample:.0f} ms wall and {1000 * c_serial / SAMPLES:.0f} ms "
        "CPU per sample). Every Dask table equals the serial one bit for bit (checked). Cluster start-up (processes "
        "spawned, recepfl imported) is paid once per command and is not in the rates.",
        "",
        "| workers | Dask monitoring | samples/task | tasks | start-up s | samples/s | speed-up vs serial, measured "
        "| task overhead (aim < 10 %) | CPU overhead: samples in workers + Dask | speed-up on idle cores (aim ≈ workers) "
        "| load (1 min) |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for workers, kind, batch, tasks, startup, rate, ratio, overhead, cpu_over, _, load, in_task, dask in rows:
        idle = workers * (1 - overhead) / (1 + cpu_over)
        lines.append(f"| {workers} | {kind} | {batch} | {tasks} | {startup:.1f} | {rate:.2f} | {ratio:.2f} | "
                     f"**{100 * overhead:.1f} %** | {100 * cpu_over:+.1f} % = {100 * in_task:+.1f} % + {100 * dask:.1f} % | "
                     f"**{idle:.2f}** | {load:.1f} |")
    idle_ratio = (2 * (1 - rows[1][7]) / (1 + rows[1][8])) / ((1 - rows[0][7]) / (1 + rows[0][8]))
    lines += ["", f"2 workers against 1: **{speedup:.2f}×** measured at the load beside each row, **{idle_ratio:.2f}×** on idle "
              "cores by the CPU accounting (aim ≥ 1.6). "
              f"Load average (1/5/15 min) before {load_before[0]:.1f}/{load_before[1]:.1f}/{load_before[2]:.1f}, "
              f"after {load_after[0]:.1f}/{load_after[1]:.1f}/{load_after[2]:.1f} on {os.cpu_count()} cores: with other "
              "work on the machine (load above the core count) a worker gets a share of a core, and the wall-clock "
              "ratios fall with it; the CPU overhead does not depend on the load.",
              f"Default batch for 200 samples on 2 workers at this speed: {batch_size(200, 2, per_sample)} samples/task."]
    return "\n".join(lines)


if __name__ == "__main__":
    print(main())
