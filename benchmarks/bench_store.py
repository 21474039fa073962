"""Stage files: writing and reading sim.h5-sized data, by codec, against no compression.

The datasets of a 39-case sim.h5 (per case x (100 000, 3), u, and the frequency data; t and
f_ext shared) written with h5py directly: no compression (what ``recepfl.store`` does),
lzf (h5py's built-in fast codec) and gzip level 1 (what the store did before), each with the
same ~1 MiB chunks; then ``store.write`` / ``store.read`` of the same datasets, the axes
shared by hard links. blosc (hdf5plugin) was not measured: it would be a new dependency, and
float data of a simulation compress by a few per cent at best (the gzip column says how much).
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
sys.path.insert(0, str(HERE))

from timing import load  # noqa: E402

CASES, T = 39, 100_000


def _datasets():
    rng = np.random.default_rng(0)
    t = np.arange(T) * 1e-4
    f_ext = np.zeros(T)
    f_ext[:21] = 10.0
    data = {}
    for k in range(CASES):   # a decaying response: realistic mantissas, not compressible noise
        decay = np.exp(-t * (1 + k % 5))[:, None]
        data[f"sim/cases/{k}/t"] = t
        data[f"sim/cases/{k}/f_ext"] = f_ext
        data[f"sim/cases/{k}/x"] = 1e-4 * decay * np.sin(2 * np.pi * (7 + k % 3) * t[:, None] + rng.random(3))
        data[f"sim/cases/{k}/u"] = -3.0 * decay[:, 0] * np.cos(2 * np.pi * 16 * t)
    return data


def main() -> str:
    import h5py

    from recepfl import store

    data = _datasets()
    summary = {f"sim/summary/{k}": np.zeros(CASES) for k in ("fn_assigned", "zeta_assigned", "fn_identified",
                                                               "zeta_identified", "max_abs_u")}
    summary["sim/summary/saturated"] = np.zeros(CASES, bool)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        sizes = {}
        for codec in (None, "lzf", "gzip"):
            path = Path(tmp) / f"{codec}.h5"
            load_now = load()
            start = time.perf_counter()
            with h5py.File(path, "w") as h5:
                for name, arr in data.items():
                    h5.create_dataset(name, data=arr, chunks=store._chunks(arr), compression=codec,
                                      compression_opts=1 if codec == "gzip" else None)
            t_write = time.perf_counter() - start
            start = time.perf_counter()
            with h5py.File(path, "r") as h5:
                for name in data:
                    h5[name][()]
            t_read = time.perf_counter() - start
            sizes[codec] = path.stat().st_size
            rows.append((codec or "none (recepfl.store)", sizes[codec], t_write, t_read, load_now))
            path.unlink()
        base_w, base_r = rows[0][2], rows[0][3]
        table = [f"| {name} | {size / 1e6:.0f} MB ({size / sizes[None]:.2f}) | {tw:.2f} s ({tw / base_w:.1f}×) | "
                 f"{tr:.2f} s ({tr / base_r:.1f}×) | {ld:.1f} |" for name, size, tw, tr, ld in rows]
        shared = dict(summary)
        t, f_ext = data["sim/cases/0/t"], data["sim/cases/0/f_ext"]
        shared.update({k: (t if k.endswith("/t") else f_ext if k.endswith("/f_ext") else v) for k, v in data.items()})
        path = Path(tmp) / "sim.h5"
        load_now = load()
        start = time.perf_counter()
        store.write(path, "sim", shared, group_attrs={f"sim/cases/{k}": {"fn_assigned": 1.0, "zeta_assigned": 0.1}
                                                     for k in range(CASES)}, command="bench")
        t_store = time.perf_counter() - start
        start = time.perf_counter()
        back = store.read(path, "sim")
        t_back = time.perf_counter() - start
        assert np.array_equal(back["sim/cases/7/x"], data["sim/cases/7/x"])
        size = path.stat().st_size
    return "\n".join([
        "## store: stage files by codec (sim.h5-sized data)", "",
        f"{CASES} cases × x (100 000, 3) + u + t + f_ext, float64, ~1 MiB chunks; h5py directly, "
        "wall time, the load average beside each row (the machine is shared).", "",
        "| codec | file size (vs none) | write (vs none) | read (vs none) | load |",
        "| --- | --- | --- | --- | --- |",
        *table, "",
        f"`store.write` with t and f_ext stored once (hard links): {size / 1e6:.0f} MB in {t_store:.2f} s, "
        f"`store.read` of every case {t_back:.2f} s (load {load_now:.1f}). Decision: no compression.",
    ])


if __name__ == "__main__":
    print(main())
