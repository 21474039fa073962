"""Sherman–Morrison sweep (eq 13) against per-line matrix inverses.

200 amplitudes × 4000 lines × a 3×3 receptance (the reference rig, DOF 3 nonlinear):
``recepfl.nonlinear.sherman_morrison_update`` against (a) the per-line loop
``numpy.linalg.inv(Z[f] + N[a, f] e eᵀ)`` with the dynamic stiffness Z = H⁻¹ formed once per line,
and (b) one batched ``numpy.linalg.inv`` over the whole (A, F) stack. Both baselines give the
same matrices (checked).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from timing import best_of  # noqa: E402

from recepfl.modal import modal_from_mck  # noqa: E402
from recepfl.nonlinear import GapDescribingFunction, default_amplitudes, sherman_morrison_update  # noqa: E402
from recepfl.rig import load_rig  # noqa: E402

A_COUNT, F_COUNT = 200, 4000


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
    ])


if __name__ == "__main__":
    print(main())
