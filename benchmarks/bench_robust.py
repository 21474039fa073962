"""recepfl robust on Dask: samples per second on 1 and 2 workers, and the cost of a task.

The sample data (frf_bin.uff imported, band 3–25 Hz, 3 modes, 24 amplitudes of the gap rig's
zero dynamics, coherence noise model with n = 5). Baseline: the same samples evaluated in this
process without Dask (``run_serial``), timed in the same run. Cluster start-up is timed apart
(it is paid once per command). Task overhead = 1 − (compute time measured inside the tasks) /
(workers × wall time of the run): scheduling, scatter, pickling and idle tails together.
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

SAMPLES = 48


def _problem(folder: Path):
    from recepfl import io, store
    from recepfl.cli.sweep import read_nonlinearity_table
    from recepfl.nonlinear import nonlinearity_from_settings
    from recepfl.uncertainty import build_problem

    matrix = io.import_files([ROOT / "sample_data" / "frf_bin.uff"])
    path = store.write(folder / "frf.h5", "frf", matrix.datasets(), group_attrs=matrix.group_attrs(), command="bench")
    nl = nonlinearity_from_settings(read_nonlinearity_table(ROOT / "pipelines" / "gap_rig.toml"))
    return build_problem(path, band=(3.0, 25.0), modes=3, nonlinearity=nl, averages=5)[0]


def main() -> str:
    from distributed import Client

    from recepfl.uncertainty.engine import batch_size, local_cluster, run, run_serial

    load_before = os.getloadavg()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        problem = _problem(Path(tmp))
        run_serial(problem, 2)                       # warm caches
        start = time.perf_counter()
        serial = run_serial(problem, SAMPLES)
        t_serial = time.perf_counter() - start
        per_sample = t_serial / SAMPLES
        for workers, batch in ((1, None), (1, 1), (2, None)):
            start = time.perf_counter()
            with local_cluster(workers) as cluster, Client(cluster) as client:
                client.run(lambda: __import__("recepfl.uncertainty.analysis") and None)
                startup = time.perf_counter() - start
                run(problem, 2 * workers, batch=1, progress=False, client=client)   # warm the workers
                table, info = run(problem, SAMPLES, batch=batch, seconds_per_sample=per_sample, progress=False,
                                  client=client)
            for name in ("fn", "zd_margin"):
                assert (serial[name] == table[name]).all(), name
            overhead = 1 - info.task_seconds / (info.workers * info.wall_seconds)
            rows.append((workers, info.batch, info.tasks, startup, SAMPLES / info.wall_seconds, t_serial / info.wall_seconds,
                         overhead))
    load_after = os.getloadavg()
    lines = [
        "## robust: samples per second on Dask",
        "",
        f"Sample data (frf_bin.uff, 3–25 Hz, 3 modes, 24 amplitudes), {SAMPLES} samples of the coherence noise "
        "model; baseline the same samples in this process without Dask "
        f"({SAMPLES / t_serial:.2f} samples/s, {1000 * per_sample:.0f} ms per sample). Every Dask table equals the "
        "serial one bit for bit (checked). Cluster start-up (processes spawned, recepfl imported) is paid once per "
        "command and is not in the rates.",
        "",
        "| workers | samples/task | tasks | start-up s | samples/s | ratio to serial (aim: ≈ workers) | task overhead (aim < 10 %) |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for workers, batch, tasks, startup, rate, ratio, overhead in rows:
        lines.append(f"| {workers} | {batch} | {tasks} | {startup:.1f} | {rate:.2f} | **{ratio:.2f}** | "
                     f"**{100 * overhead:.1f} %** |")
    lines += ["", f"Load average (1/5/15 min) before {load_before[0]:.1f}/{load_before[1]:.1f}/{load_before[2]:.1f}, "
              f"after {load_after[0]:.1f}/{load_after[1]:.1f}/{load_after[2]:.1f} on {os.cpu_count()} cores "
              "(the machine is shared: with a load above the core count the 2-worker ratio cannot reach 2).",
              f"Default batch for 200 samples on 2 workers at this speed: {batch_size(200, 2, per_sample)} samples/task."]
    return "\n".join(lines)


if __name__ == "__main__":
    print(main())
