"""Checks of an identification from stepped-sine data (:mod:`recepfl.nlident`): is the data's
linear part the modal model's, and is the nonlinearity at the DOF it was identified at?

Below the gap N = 0 and eq (13) gives H_nl = H: steps that "never reach the gap" must match the
linear receptance of the hammer test; when they do not, the likely cause (a sign, a unit, a
quantity, another structure) is named (:func:`linear_mismatch`). A law that misses the steps at
the DOF it was identified at is tried at the model's other DOFs (:func:`wrong_dof_hint`).
"""

from __future__ import annotations

import math

import numpy as np

from .errors import DataError

#: steps said to stay below the gap must match the linear model: median |H_nl − H|/|H| at most this
LINEAR_AGREEMENT = 0.1


def linear_mismatch(points, data, rows=None) -> str | None:
    """Why the measured steps (``rows``, a mask; default all) disagree with the model's linear
    receptance H_kj, or None when their median relative deviation is at most
    :data:`LINEAR_AGREEMENT` (as below the gap, N = 0)."""
    rows = slice(None) if rows is None else np.asarray(rows, bool)
    H = points.H_linear[:, points.index["k"], points.index["j"]][rows]
    Hm = data.receptance[rows]
    deviation = float(np.median(np.abs(Hm - H) / np.abs(H)))
    if deviation <= LINEAR_AGREEMENT:
        return None
    ratio = float(np.median(np.abs(Hm) / np.abs(H)))
    cosine = float(np.median(np.real(Hm * np.conj(H)) / np.abs(Hm * H)))
    omega = 2 * np.pi * data.freq[rows][:, None]
    names = {1: "velocities", 2: "accelerations", -1: "displacements read as velocities",
             -2: "displacements read as accelerations"}
    # measured/model ≈ (iω)^p: the modulus ω^p, the phase ±90° (p odd) or 180° (p even)
    power = next((p for p in names if 0.5 < np.median(np.abs(Hm) / (np.abs(H) * omega**p)) < 2
                  and (cosine < -0.5 if p % 2 == 0 else abs(cosine) < 0.5)), None)
    if power is not None:        # ratio ≈ ω^p: the responses are of another quantity than declared
        return (f"{data.source}: the measured receptances are about ω^{power} × the linear model's: the responses "
                f"are {names[power]}; declare their quantity ('# quantity = …' in CSV, the ordinate type in UFF)")
    hints = []
    if cosine < -0.5:
        hints.append("they are of opposite sign: the force or the response channels are inverted (a signed "
                     "direction, e.g. '# force = 3:-3' in CSV or -3 in UFF)")
    if not 1 / 3 < ratio < 3:
        hints.append(f"they are {ratio:.3g} × as large: the data are not in SI units (m and N; mm make it "
                     "1000 ×, kN 0.001 ×)")
    if not hints:
        hints.append("the modal model may lack modes near the steps or be of another structure, or the "
                     "channels be of other DOFs")
    return (f"{data.source}: the measured receptances differ from the linear model's by a median "
            f"{100 * deviation:.0f} % and no gap law explains them; {'; '.join(hints)}")


def wrong_dof_hint(model, data, nl_dof: int, law: str, rms: float) -> str:
    """'' or a hint naming the DOF of the model at which ``law`` (plain describing function, no
    harmonics) reproduces the steps best, when that is ten times better than ``rms`` at ``nl_dof``
    (``math.inf``: no law fitted there) and within the prediction tolerance."""
    from .nlident import DETECTION_SIGMAS, PREDICTION_TOLERANCE, df_points, fit_law, predicted_check

    best = (rms, nl_dof)
    for other in (int(d) for d in model.dofs if int(d) != int(nl_dof)):
        try:
            points = df_points(model, data, other)
            fit = fit_law(law, points.amplitude, points.N_step, math.sqrt(2.0) * points.sigma_step, bootstrap=0)
        except (DataError, ValueError, np.linalg.LinAlgError):
            continue
        # only a DOF where the law shows: a nonlinear force above the noise, on steps beyond its gap
        # (steps that never reach a gap are linear, and reproduced as well at every DOF)
        shows = np.any(np.abs(points.N_step) > DETECTION_SIGMAS * fit.point_std)
        if law in ("gap", "deadzone"):
            shows = shows and np.count_nonzero(points.amplitude > fit.params[0]) >= len(fit.params)
        if shows:
            best = min(best, (predicted_check(points, fit.law, fit.params, data)["rms"], other))
    if best[1] == int(nl_dof) or not best[0] < min(0.1 * rms, PREDICTION_TOLERANCE):
        return ""
    return f"; at DOF {best[1]} it reproduces them within {100 * best[0]:.2g} % rms (--nl-dof {best[1]}?)"
