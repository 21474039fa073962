"""recepfl fit (global RFP + stabilisation + LSFD) against sdypy-EMA (LSCF poles + LSFD constants).

Same noisy data for both: the reference rig's exact receptance column (DOF 1 driven, 0–30 Hz,
1201 lines) with (a) 2 % relative complex noise per line, (b) additive noise of 1 % of each
FRF's peak (H1-like); 8 seeds each. Errors against the rig's exact modal model; time of one
complete fit (poles, choice, constants), best of 5, interleaved. BLAS is pinned to one thread
for both (set before numpy is imported) — the machine is shared.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import contextlib  # noqa: E402
import io  # noqa: E402
import sys  # noqa: E402
import warnings  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent))

from timing import ratio  # noqa: E402

FREQ = np.linspace(0.0, 30.0, 1201)
BAND = (1.0, 30.0)
SEEDS = range(8)


def _noisy(H, seed, kind):
    rng = np.random.default_rng(seed)
    w = (rng.normal(size=H.shape) + 1j * rng.normal(size=H.shape)) / np.sqrt(2)
    if kind == "relative":
        return H * (1 + 0.02 * w)
    return H + 0.01 * np.abs(H).max(axis=0, keepdims=True) * w


def _recepfl(H):
    from recepfl.fit import fit_frf

    result = fit_frf(FREQ, H, [1, 2, 3], [1], band=BAND)
    return result.fn, result.zeta


def _sdypy(H, approx):
    from sdypy import EMA

    with warnings.catch_warnings(), contextlib.redirect_stderr(io.StringIO()):
        warnings.simplefilter("ignore")
        model = EMA.Model(frf=H[:, :, 0].T, freq=FREQ, lower=BAND[0], upper=BAND[1], pol_order_high=30,
                          frf_form="receptance")
        model.get_poles("lscf", show_progress=False)
        model.select_closest_poles(list(approx), f_window=5)
        model.get_constants(upper_r=False, lower_r=False)
    return np.asarray(model.nat_freq), np.asarray(model.nat_xi)


def main() -> str:
    from recepfl.modal import modal_from_mck
    from recepfl.rig import load_rig

    rig = load_rig(HERE.parent / "pipelines" / "gap_rig.toml")
    exact = modal_from_mck(rig.M, rig.C, rig.K)
    H = rig.receptance(FREQ)[:, :, :1]
    approx = np.round(exact.fn, 1)
    lines = ["## fit: recepfl RFP vs sdypy-EMA LSCF+LSFD", "",
             "Reference rig, receptance column at DOF 1, 1201 lines 0–30 Hz, band 1–30 Hz, 8 noise seeds; "
             "errors against the exact modal model (RMS over seeds, per mode 1/2/3, in %). "
             "sdypy-EMA: `pol_order_high=30`, `select_closest_poles` at the rounded true f_n (it is told "
             "where the modes are); recepfl: defaults, automatic pole choice.", "",
             "| noise | tool | f_n error % (modes 1/2/3) | ζ error % (modes 1/2/3) |", "| --- | --- | --- | --- |"]
    verdict = []
    for kind, label in (("relative", "2 % relative"), ("additive", "1 % of peak, additive")):
        errors = {"recepfl": [], "sdypy-EMA": []}
        for seed in SEEDS:
            Hn = _noisy(H, seed, kind)
            for name, (fn, zeta) in (("recepfl", _recepfl(Hn)), ("sdypy-EMA", _sdypy(Hn, approx))):
                errors[name].append(np.r_[fn / exact.fn - 1, zeta / exact.zeta - 1])
        rms = {}
        for name, e in errors.items():
            e = np.asarray(e)
            per_mode = np.sqrt(np.mean(e**2, axis=0)) * 100
            rms[name] = (np.sqrt(np.mean(e[:, :3] ** 2)) * 100, np.sqrt(np.mean(e[:, 3:] ** 2)) * 100)
            lines.append(f"| {label} | {name} | {' / '.join(f'{v:.4f}' for v in per_mode[:3])} | "
                         f"{' / '.join(f'{v:.3f}' for v in per_mode[3:])} |")
        verdict.append(f"{label}: overall RMS f_n {rms['recepfl'][0]:.4f} % vs {rms['sdypy-EMA'][0]:.4f} %, "
                       f"ζ {rms['recepfl'][1]:.3f} % vs {rms['sdypy-EMA'][1]:.3f} % (recepfl vs sdypy-EMA)")
    Hn = _noisy(H, 0, "additive")
    t_ours, t_theirs, r = ratio(lambda: _recepfl(Hn), lambda: _sdypy(Hn, approx), repeat=5)
    lines += ["", *[f"- {v}" for v in verdict],
              f"- time of one fit: recepfl {1e3 * t_ours:.1f} ms, sdypy-EMA {1e3 * t_theirs:.1f} ms, "
              f"**ratio recepfl/sdypy-EMA = {r:.2f}** (aim ≤ 1)"]
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    print(main())
