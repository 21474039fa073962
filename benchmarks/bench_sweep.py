"""Sherman–Morrison sweep (eq 13) against per-line matrix inverses.

200 amplitudes × 4000 lines × a 3×3 receptance (the reference rig, DOF 3 nonlinear):
``recepfl.nonlinear.sherman_morrison_update`` against (a) the per-line loop
``numpy.linalg.inv(Z[f] + N[a, f] e eᵀ)`` with the dynamic stiffness Z = H⁻¹ formed once per line,
and (b) one batched ``numpy.linalg.inv`` over the whole (A, F) stack. Both baselines give the
same matrices (checked).

Then ``recepfl sweep``'s own path at two sizes, 200 amplitudes × 5,000 and × 50,000 lines (1.44 GB
of output), each in a fresh process: H_nl streamed to sweep.h5 in blocks of amplitudes
(``api.sweep.write_sweep``, what the command does: two 64 MiB buffers, one block stored while the
next is computed, each block sent to disk and dropped from the page cache) against the in-memory
``api.sweep`` and ``Sweep.to_h5``: wall time (best of three fresh processes for the streamed
path, whose time on this virtual machine swings with the other users' I/O) and peak RSS.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from timing import best_of, load, peak_rss  # noqa: E402

from recepfl.modal import modal_from_mck  # noqa: E402
from recepfl.nonlinear import GapDescribingFunction, default_amplitudes, sherman_morrison_update  # noqa: E402
from recepfl.rig import load_rig  # noqa: E402

A_COUNT, F_COUNT = 200, 4000
ROOT = Path(__file__).resolve().parents[1]
_SETUP = """
import tempfile, os
import numpy as np
from recepfl import api
from recepfl.api.sweep import write_sweep
modal = api.ModalFit.from_h5({modal!r})
law = api.GapFriction(dof=3, gap=3.5e-5, k2=1722.6, eps=0.3954)
freq = np.linspace(3.0, 25.0, {lines})
tmp = tempfile.mkdtemp()
"""
STREAM = _SETUP + """
write_sweep(os.path.join(tmp, "sweep.h5"), modal, law, freq=freq, command="bench")
os.unlink(os.path.join(tmp, "sweep.h5"))
"""
IN_MEMORY = _SETUP + """
api.sweep(modal, law, freq=freq).to_h5(os.path.join(tmp, "sweep.h5"), command="bench")
os.unlink(os.path.join(tmp, "sweep.h5"))
"""


def _sample_modal(folder: Path) -> Path:
    """The sample study's modal.h5 (sample_data/ imported and fitted as pipelines/study.toml does),
    made here: the benchmark runs in a checkout without build/ (a fresh clone, CI)."""
    from recepfl import api

    frf = api.read_frf(ROOT / "sample_data" / "frf_bin.uff")
    api.fit(frf, band=(3.0, 25.0), max_order=12, modes=3).to_h5(folder / "modal.h5")
    return folder / "modal.h5"


def main() -> str:
    rig = load_rig(Path(__file__).resolve().parents[1] / "pipelines" / "gap_rig.toml")
    model = modal_from_mck(rig.M, rig.C, rig.K)
    freq = np.linspace(2, 30, F_COUNT)
    H = model.receptance(freq)
    nl = GapDescribingFunction.from_rig(rig.nonlinearity)
    X = default_amplitudes(nl.gap, A_COUNT)
    N = nl.describing_function(X[:, None], 2 * np.pi * freq[None, :])
    d = nl.dof
    E = np.zeros((3, 3))
    E[d, d] = 1.0

    def candidate():
        return sherman_morrison_update(H, N, d)

    def per_line():
        Z = np.linalg.inv(H)
        out = np.empty((A_COUNT, F_COUNT, 3, 3), complex)
        for a in range(A_COUNT):
            for f in range(F_COUNT):
                out[a, f] = np.linalg.inv(Z[f] + N[a, f] * E)
        return out

    def batched():
        Z = np.linalg.inv(H)[None] + N[:, :, None, None] * E
        return np.linalg.inv(Z)

    fast, slow, stack = candidate(), per_line(), batched()
    error = max(np.max(np.abs(fast - slow)) / np.max(np.abs(slow)), np.max(np.abs(fast - stack)) / np.max(np.abs(stack)))
    tc = best_of(candidate, repeat=5)
    tb = best_of(batched, repeat=3)
    tl = best_of(per_line, repeat=1)
    stream_rows = []
    scratch = tempfile.TemporaryDirectory(prefix="recepfl-bench-sweep-")
    modal_path = _sample_modal(Path(scratch.name))
    for lines in (5_000, 50_000):
        for label, code in (("streamed to sweep.h5 (`write_sweep`, the command)", STREAM),
                            ("in memory, then written (`sweep` + `to_h5`)", IN_MEMORY)):
            load_now = load()
            runs = [peak_rss(code.format(lines=lines, modal=str(modal_path)), cwd=ROOT)
                    for _ in range(3 if code is STREAM else 1)]
            wall, mb = min(r[0] for r in runs), max(r[1] for r in runs)
            out_mb = A_COUNT * lines * 9 * 16 / 1e6
            stream_rows.append(f"| {A_COUNT} × {lines:,} ({out_mb:.0f} MB) | {label} | {wall:.1f} s | "
                               f"**{mb:.0f} MB** | {load_now:.1f} |")
    return "\n".join([
        "## sweep: Sherman–Morrison update (eq 13)",
        "",
        f"{A_COUNT} amplitudes × {F_COUNT} lines × 3×3 receptance, nonlinearity at DOF {d + 1}; "
        f"max relative difference between the methods {error:.1e}.",
        "",
        "| method | time | ratio (baseline / Sherman–Morrison) |",
        "| --- | --- | --- |",
        f"| `sherman_morrison_update` (vectorised rank-one update) | {tc * 1e3:.0f} ms | 1 |",
        f"| per-line loop of `numpy.linalg.inv(Z + N e eᵀ)` | {tl:.2f} s | **{tl / tc:.0f}×** |",
        f"| one batched `numpy.linalg.inv` over (A, F) | {tb * 1e3:.0f} ms | {tb / tc:.1f}× |",
        "",
        "The sweep with its file, fresh process each (aim: 200 × 50,000 in ≤ 6 s and ≤ 1.6 GB peak; "
        "the wall time includes the imports and the write of the output, on a shared machine; "
        "streamed: best of 3 runs, peak RSS the largest):",
        "",
        "| size (output) | path | wall | peak RSS | load |",
        "| --- | --- | --- | --- | --- |",
        *stream_rows,
    ])


if __name__ == "__main__":
    print(main())
