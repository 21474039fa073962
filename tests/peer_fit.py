"""What the fit test and the fit benchmark share, so that both compare the same thing:
the noise models of the noisy-data cases and the non-interactive sdypy-EMA run (LSCF poles +
LSFD constants) that recepfl is compared against (issue 3, peer comparison)."""

from __future__ import annotations

import contextlib
import inspect
import io
import warnings

import numpy as np


def noisy(H, seed, kind):
    """Relative complex noise of 2 % per line, or additive (H1-type) noise of 1 % of each FRF's peak."""
    rng = np.random.default_rng(seed)
    w = (rng.normal(size=H.shape) + 1j * rng.normal(size=H.shape)) / np.sqrt(2)
    if kind == "relative":
        return H * (1 + 0.02 * w)
    return H + 0.01 * np.abs(H).max(axis=0, keepdims=True) * w


def sdypy_lscf(freq, H, approx, band, order=30, form="receptance"):
    """sdypy-EMA LSCF poles + LSFD constants, driven non-interactively (no GUI, no progress bars).

    ``H`` is (F, …) receptance (or the ``form`` given), every FRF along the trailing axes; ``approx``
    the f_n (Hz) that ``select_closest_poles`` picks near (sdypy-EMA is told where the modes are);
    ``order`` its ``pol_order_high``. Returns f_n (Hz), ζ.
    """
    from sdypy import EMA

    with warnings.catch_warnings(), contextlib.redirect_stderr(io.StringIO()):
        warnings.simplefilter("ignore")
        key = "frf_form" if "frf_form" in inspect.signature(EMA.Model).parameters else "frf_type"  # ≥ / < 0.31
        model = EMA.Model(frf=np.reshape(H, (np.shape(H)[0], -1)).T, freq=freq, lower=band[0], upper=band[1],
                          pol_order_high=order, **{key: form})
        model.get_poles("lscf", show_progress=False)
        model.select_closest_poles(list(approx), f_window=5)
        model.get_constants(upper_r=False, lower_r=False)
    return np.asarray(model.nat_freq), np.asarray(model.nat_xi)
