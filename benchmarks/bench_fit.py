"""recepfl fit (global RFP + stabilisation + LSFD) against sdypy-EMA (LSCF poles + LSFD constants).

Same noisy data for both: the reference rig's exact receptance column (DOF 1 driven, 0–30 Hz,
1201 lines) with (a) 2 % relative complex noise per line, (b) additive noise of 1 % of each
FRF's peak (H1-like); 8 seeds each. Errors against the rig's exact modal model.

Time of one complete fit (poles, choice, constants; recepfl also refines the poles and fits the
dynamic stiffness), best of REPEAT, the two tools interleaved repeat by repeat, on both cases
of issue 3: that column (3 FRFs) and the 9 FRFs of sample_data/frf_bin.uff (bands 2–30 and
3–25 Hz). BLAS is pinned to one thread for both (environment before numpy is imported, and
threadpoolctl around the timing) — the machine is shared.
"""

from __future__ import annotations

import pinned  # noqa: F401  (first: BLAS on one thread; tests/ and the repository importable)

import numpy as np  # noqa: E402
from pinned import HERE  # noqa: E402

from peer_fit import noisy, sdypy_lscf  # noqa: E402
from timing import ratio  # noqa: E402

FREQ = np.linspace(0.0, 30.0, 1201)
BAND = (1.0, 30.0)
SEEDS = range(8)
REPEAT = 15
SAMPLE_BANDS = ((2.0, 30.0), (3.0, 25.0))


def _recepfl(H):
    from recepfl.fit import fit_frf

    result = fit_frf(FREQ, H, [1, 2, 3], [1], band=BAND)
    return result.fn, result.zeta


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
            Hn = noisy(H, seed, kind)
            for name, (fn, zeta) in (("recepfl", _recepfl(Hn)), ("sdypy-EMA", sdypy_lscf(FREQ, Hn, approx, BAND))):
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
    lines += ["", *[f"- {v}" for v in verdict]]
    Hn = noisy(H, 0, "additive")
    cases = [("reference rig column, 1–30 Hz, additive noise seed 0", 3, lambda: _recepfl(Hn),
              lambda: sdypy_lscf(FREQ, Hn, approx, BAND))]
    sample_rows, sample_cases = _sample_data(exact, approx)
    lines += sample_rows
    cases += sample_cases
    lines += ["", f"Time of one fit, best of {REPEAT} interleaved repeats, BLAS pinned to 1 thread for both:", "",
              "| case | FRFs | recepfl ms | sdypy-EMA ms | ratio recepfl/sdypy-EMA (aim ≤ 1) |",
              "| --- | --- | --- | --- | --- |"]
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1):
        for label, n_frf, ours, theirs in cases:
            ours(), theirs()  # warm-up (imports, caches)
            t_ours, t_theirs, r = ratio(ours, theirs, repeat=REPEAT)
            lines.append(f"| {label} | {n_frf} | {1e3 * t_ours:.1f} | {1e3 * t_theirs:.1f} | **{r:.2f}** |")
    return "\n".join(lines) + "\n"


def _sample_data(exact, approx) -> tuple[list[str], list]:
    """The committed virtual hammer test (sample_data/frf_bin.uff, 3×3, windowed accelerance).

    Returns the Markdown rows of the errors and the timing cases (label, FRFs, recepfl, sdypy-EMA).
    """
    from recepfl import io as frf_io
    from recepfl.fit import fit_frf
    from recepfl.modal import natural_frequency_damping, poles_from_fn_zeta

    path = HERE.parent / "sample_data" / "frf_bin.uff"
    if not path.exists():
        return [], []
    frf = frf_io.import_files([path])
    sigma = frf.window_decay
    n_frf = frf.H.shape[1] * frf.H.shape[2]
    # sdypy-EMA gets the same data with the window factor divided out; its poles get the same +σ_w
    s = 2j * np.pi * frf.freq
    power = {"receptance": 0, "mobility": 1, "accelerance": 2}[frf.quantity]
    H_shift = frf.H * ((s / (s + sigma)) ** power)[:, None, None]

    def tools(band):
        def ours():
            result = fit_frf(frf.freq, frf.H, frf.out_dofs, frf.in_dofs, band=band, window_decay=sigma,
                             window_quantity=frf.quantity)
            return result.fn, result.zeta

        def theirs():
            fn, zeta = sdypy_lscf(frf.freq, H_shift, approx, band)
            return natural_frequency_damping(poles_from_fn_zeta(fn, zeta) + sigma)

        return ours, theirs

    rows, cases = [], []
    for band in SAMPLE_BANDS:
        ours, theirs = tools(band)
        cases.append((f"sample_data/frf_bin.uff, {band[0]:g}–{band[1]:g} Hz", n_frf, ours, theirs))
        for name, func in (("recepfl", ours), ("sdypy-EMA", theirs)):
            fn, zeta = func()
            rows.append(f"| sample_data (3×3, σ_w = {sigma:.4f} 1/s), {band[0]:g}–{band[1]:g} Hz | {name} | "
                        f"{' / '.join(f'{v:.5f}' for v in 100 * np.abs(fn / exact.fn - 1))} | "
                        f"{' / '.join(f'{v:.4f}' for v in 100 * np.abs(zeta / exact.zeta - 1))} |")
    return ["", f"sample_data/frf_bin.uff ({n_frf} FRFs; both tools see the window-corrected data and get "
            "the +σ_w pole correction):", "", "| data | tool | f_n error % | ζ error % |", "| --- | --- | --- | --- |",
            *rows], cases


if __name__ == "__main__":
    print(main())
