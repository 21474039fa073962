"""recepfl fit on real measured data and on a 74-point roving test, against sdypy-EMA (issue 9).

Real data (../shared/real_frf): the free beam (accelerance, 1 × 3, 1–1000 Hz) and the five
hammer hits (H1 of the time records). recepfl runs at its defaults (automatic band, automatic
pole choice); sdypy-EMA (LSCF + LSFD) gets the band recepfl chose, ``pol_order_high`` 60 and is
told where the modes are (``select_closest_poles`` at the README's frequencies). Errors are
against the README's independent LSCF + LSFD values.

74-point roving test (synthetic, like the aircraft of issue 9): 3 accelerometers × 74 hammer
points (222 FRFs), 1,600 lines 0.125–200 Hz, 13 modes in 13–180 Hz with two pairs 0.3 % apart,
3 modes above the band, 1 % relative noise. Both tools see the same receptances; sdypy-EMA
again is told the modes. The same fit is run at 1 and at 2 BLAS threads (threadpoolctl): the
modes must be identical.

Times: one complete fit each, best of REPEAT interleaved repeats, BLAS pinned to one thread.
"""

from __future__ import annotations

import pinned  # noqa: F401  (first: BLAS on one thread; tests/ and the repository importable)

import numpy as np  # noqa: E402
from pinned import HERE  # noqa: E402

from peer_fit import sdypy_lscf  # noqa: E402
from timing import ratio  # noqa: E402

REAL = HERE.parent.parent / "shared" / "real_frf"
BEAM_FN = [51.52, 142.18, 278.66, 460.40, 687.16, 958.52]
HITS_FN = [810.25, 900.06, 2640.2, 3668.7, 4127.7, 4391.6]
REPEAT = 3


def roving_test(seed: int = 3):
    """(freq, H (F, 3, 74), fn, zeta) of the synthetic 74-point roving test (module docstring)."""
    from recepfl.modal import poles_from_fn_zeta, synthesise

    rng = np.random.default_rng(seed)
    fn = np.array([13.2, 21.7, 30.4, 44.1, 60.0, 60.18, 78.5, 96.3, 118.0, 118.354, 139.7, 158.2, 176.5,
                   215.0, 240.0, 275.0])
    zeta = rng.uniform(0.006, 0.02, fn.size)
    psi = rng.normal(size=(fn.size, 74))
    lam = poles_from_fn_zeta(fn, zeta)
    R = psi[:, :, None] * psi[:, None, :] / (2j * lam.imag)[:, None, None]
    freq = 0.125 * np.arange(1, 1601)
    H = synthesise(lam, R, freq=freq)[:, [0, 29, 59], :]
    H = H * (1 + 0.01 * (rng.normal(size=H.shape) + 1j * rng.normal(size=H.shape)) / np.sqrt(2))
    return freq, H, fn[:13], zeta[:13]


def _errors(found, reference):
    found = np.asarray(found)
    return np.array([abs(found[np.argmin(abs(found - f))] / f - 1) for f in reference]) * 100


def main() -> str:
    from threadpoolctl import threadpool_limits

    from recepfl import io as frf_io
    from recepfl.fit import fit_frf

    lines = ["## fit on real data and a 74-point roving test: recepfl vs sdypy-EMA", "",
             "recepfl at its defaults (automatic band and pole choice); sdypy-EMA LSCF + LSFD with "
             "`pol_order_high=60` on recepfl's band, told where the modes are. Errors in % against the "
             "independent values of `../shared/real_frf/README.md` (real data) or the modes the data were "
             "made from (roving test).", "",
             "| data | FRFs × lines | recepfl band Hz | recepfl modes | recepfl max f_n error % | "
             "sdypy-EMA max f_n error % | recepfl s | sdypy-EMA s | time ratio (aim ≤ 1) |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    cases = []
    for name, path, reference in (("beam_accelerance.uff", REAL / "beam_accelerance.uff", BEAM_FN),
                                  ("pyfrf_hits_time.uff (H1)", REAL / "pyfrf_hits_time.uff", HITS_FN)):
        if not path.exists():
            continue
        frf = frf_io.import_files([path])
        args = (frf.freq, frf.H, frf.out_dofs, frf.in_dofs)
        kwargs = dict(window_quantity=frf.quantity, coherence=frf.coherence, force_spectrum=frf.force_spectrum)
        cases.append((name, args, kwargs, None, reference))
    freq, H, fn, zeta = roving_test()
    cases.append(("74-point roving, 3 × 74, synthetic", (freq, H, [1, 30, 60], np.arange(1, 75)),
                  dict(window_quantity="receptance"), zeta, fn))
    same_at_two = None
    with threadpool_limits(limits=1):
        for name, args, kwargs, true_zeta, reference in cases:
            result = fit_frf(*args, **kwargs)
            band = result.band

            def ours(args=args, kwargs=kwargs):
                return fit_frf(*args, **kwargs)

            def theirs(args=args, band=band, reference=reference):
                return sdypy_lscf(args[0], args[1], reference, band, order=60)

            fn_theirs, _ = theirs()
            t_ours, t_theirs, r = ratio(ours, theirs, repeat=REPEAT)
            e_ours, e_theirs = _errors(result.fn, reference), _errors(fn_theirs, reference)
            lines.append(f"| {name} | {int(np.prod(args[1].shape[1:]))} × {args[0].size} | {band[0]:g}–{band[1]:g} | "
                         f"{result.fn.size} | {e_ours.max():.4f} | {e_theirs.max():.4f} | {t_ours:.2f} | "
                         f"{t_theirs:.2f} | **{r:.2f}** |")
            if true_zeta is not None:
                index = [int(np.argmin(abs(result.fn - f))) for f in reference]
                z_err = np.abs(result.zeta[index] / true_zeta - 1).max() * 100
                lines.append(f"| (roving test ζ) | | | | max ζ error {z_err:.2f} % | | | | |")
                with threadpool_limits(limits=2):
                    two = fit_frf(*args, **kwargs)
                same_at_two = (two.fn.size == result.fn.size
                               and np.array_equal(two.model.poles, result.model.poles))
    lines += ["", f"74-point roving test at 1 and 2 BLAS threads: "
              f"{'the same modes, bit for bit' if same_at_two else 'DIFFERENT modes'}."]
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    print(main())
