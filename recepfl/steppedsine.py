"""Time-domain check of the describing-function model: amplitude-controlled stepped sine.

The paper's alternative to the analytical describing function (Introduction: "a series of
slow-sweep amplitude-controlled sine-excitation tests") done on the simulated open-loop rig

    M ẍ + C ẋ + K x + e_d (f_K(x_d) + f_C(x_d, ẋ_d)) = e_j F sin ωt          (eqs 7–8)

At each frequency the force amplitude F is adjusted, period by period, until the first
harmonic of the displacement at the nonlinear DOF has the target amplitude X; the measured
receptance column is then P_k / F, P_k = a_k + i b_k the first harmonic x_k ≈ a_k sin ωt +
b_k cos ωt (the phasor convention of :mod:`recepfl.nonlinear`), to be compared with
H_nl(X, iω)[:, j] of eq (13).

Between gap events the rig is linear (gap open, or closed on the left or right with the
friction sign of ẋ_d), ẏ = A y + c + b F sin ωt with y = [x, ẋ], so each region is solved in
closed form: y(t) = y_c + Im(Y e^{iωt}) + V e^{Λ(t − t₀)} q₀ with A = V Λ V⁻¹ (once per region),
A y_c + c = 0 and (iω − A) Y = b F. The events x_d = ±g and, in contact, ẋ_d = 0 are
bracketed on a grid of :data:`EVENT_GRID` points per period (the crossings in the direction
that changes the region, as ``solve_ivp``'s terminal events) and located by Brent's method
on the closed form; the Fourier integrals ∫x sin ωt and ∫x cos ωt of each piece are closed
forms too. Against ``solve_ivp`` (DOP853) at rtol 10⁻¹² the phasors of a period agree within
≈ 10⁻¹⁰, where DOP853 at the 10⁻⁹ it was run at here before was off by ≈ 10⁻⁶, at a quarter of
the time (tests/test_steppedsine.py). A graze shorter than a grid step (a contact entered and
left between two points) is not seen, as ``solve_ivp`` does not see one within a step.
Sticking (Filippov sliding at a velocity reversal in contact) is detected and counted, not
modelled: the describing function assumes it does not happen.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from .errors import DataError, UnstableError
from .nonlinear import GapDescribingFunction, nonlinear_receptance, sherman_morrison_update, sliding_regions
from .rig import receptance_mck

__all__ = ["SteppedSineResult", "stored_check", "GapRigSine", "df_receptance", "df_resonance", "stepped_sine",
           "nonlinear_mode_band", "default_check_amplitudes", "check_describing_function"]

_OPEN, _RIGHT, _LEFT = 0, 1, 2
#: points per period on which the gap events of :meth:`GapRigSine.period` are bracketed
EVENT_GRID = 64


@dataclass
class SteppedSineResult:
    """Amplitude-controlled stepped-sine receptances: the one stepped-sine result type (the
    simulation's, :func:`stepped_sine`, and the check stored in sweep.h5 that the report reads).

    Attributes
    ----------
    amplitude : (A,) target first-harmonic amplitude at the nonlinear DOF, m
    freq : (A,) excitation frequency, Hz
    force : (A,) force amplitude reached by the amplitude control, N
    H : (A, n) complex, measured receptance column of the driven DOF, m/N
    sticks : (A,) number of velocity reversals in contact where friction would stick
    force_dof : driven DOF, its index (from 0) in ``dofs``
    achieved : (A,) first-harmonic amplitude reached at the nonlinear DOF, m (None when read from a file)
    settling : (A,) relative change of that amplitude over the measuring periods (None when read)
    H_df : (A, n) complex or None, the describing-function column H_nl(X, iω)[:, force_dof] there (eq 13)
    magnitude_error : (A,) or None, max over the column of | |H| / |H_df| − 1 |
    dofs : (n,) int or None, the DOF numbers (labels) of the columns; default 1..n
    rig : the rig file the check ran on, or None
    """

    amplitude: np.ndarray
    freq: np.ndarray
    force: np.ndarray
    H: np.ndarray
    achieved: np.ndarray | None
    settling: np.ndarray | None
    sticks: np.ndarray
    force_dof: int
    H_df: np.ndarray | None = None
    magnitude_error: np.ndarray | None = None
    dofs: np.ndarray | None = None
    rig: str | None = None

    def __post_init__(self):
        if self.dofs is None:
            self.dofs = np.arange(1, self.H.shape[-1] + 1)

    @property
    def column(self) -> int:
        """The index of the driven DOF (the column of the receptance matrix that ``H`` is)."""
        return int(self.force_dof)

    @property
    def force_label(self) -> int:
        """The driven DOF as the user numbers it."""
        return int(np.asarray(self.dofs)[self.force_dof])


class GapRigSine:
    """The open-loop gap rig under a sine force at one DOF, integrated region by region.

    Parameters
    ----------
    M, C, K : (n, n) the underlying linear rig
    nonlinearity : GapDescribingFunction (its ``dof`` from 0, its force laws eqs 7–8)
    force_dof : driven DOF, from 0
    """

    def __init__(self, M, C, K, nonlinearity: GapDescribingFunction, force_dof: int):
        self.M, self.C, self.K = (np.asarray(a, dtype=float) for a in (M, C, K))
        self.n = self.M.shape[0]
        self.nl = nonlinearity
        self.d = nonlinearity.dof
        self.j = int(force_dof)
        if not (0 <= self.d < self.n and 0 <= self.j < self.n):
            raise DataError(f"the nonlinear DOF {self.d + 1} and the driven DOF {self.j + 1} must lie in 1..{self.n}")
        self.Minv = np.linalg.inv(self.M)
        self.sticks = 0
        self._regions = {}

    def _system(self, region: int, sign: float):
        """Linear RHS of one region: f_nl = k_eff x_d + offset at DOF d."""
        side = {_OPEN: 0, _RIGHT: 1, _LEFT: -1}[region]
        k_eff, x0 = sliding_regions(self.nl.k2, self.nl.eps, self.nl.gap, self.nl.gap)[side, 1.0 if sign > 0 else -1.0]
        offset = -k_eff * x0                    # f_K + f_C = k_eff (x − x0), eqs (7)–(8)
        K = self.K.copy()
        K[self.d, self.d] += k_eff
        stiff = self.Minv @ K
        damp = self.Minv @ self.C
        push = self.Minv[:, self.d] * offset
        load = self.Minv[:, self.j]
        return stiff, damp, push, load

    def _acceleration(self, x, v, t, omega, force, region, sign):
        stiff, damp, push, load = self._system(region, sign)
        return -stiff @ x - damp @ v - push + load * force * np.sin(omega * t)

    def _next_sign(self, x, v, t, omega, force, region):
        """Friction sign after a velocity reversal in contact (counts a stick when none is consistent)."""
        for sign in (1.0, -1.0):
            if np.sign(self._acceleration(x, v, t, omega, force, region, sign)[self.d]) == sign:
                return sign
        self.sticks += 1
        return -1.0 if region == _RIGHT else 1.0

    def _region(self, region: int, sign: float):
        """(Λ, V, V⁻¹, y_c, b) of one region: A = V Λ V⁻¹, A y_c + c = 0, b the unit force's column."""
        key = (region, sign)
        if key not in self._regions:
            stiff, damp, push, load = self._system(region, sign)
            n = self.n
            A = np.block([[np.zeros((n, n)), np.eye(n)], [-stiff, -damp]])
            lam, V = np.linalg.eig(A)
            c = np.concatenate([np.zeros(n), -push])
            self._regions[key] = (lam, V, np.linalg.inv(V), np.linalg.solve(A, -c), np.concatenate([np.zeros(n), load]))
        return self._regions[key]

    def period(self, y, t0, omega, force, max_segments: int = 200):
        """Integrate one period from state y = [x, v] at t0, region by region in closed form
        (module docstring).

        Returns
        -------
        y : (2n,) state at t0 + 2π/ω
        phasor : (n,) complex first harmonic a + i b of x over the period
        """
        from scipy.optimize import brentq   # here: scipy.optimize costs ≈ 0.3 s of import, and the zerodyn stage imports this module

        n, d, g = self.n, self.d, self.nl.gap
        T = 2 * np.pi / omega
        t_end = t0 + T
        t = t0
        y = np.array(y, dtype=float)
        J = np.zeros(n, complex)                  # ∫ x e^{iωt} dt = ∫ x cos ωt + i ∫ x sin ωt
        region = _RIGHT if y[d] > g else _LEFT if y[d] < -g else _OPEN
        sign = np.sign(y[n + d]) or 1.0
        w = 1j * omega
        tiny = 4 * np.finfo(float).eps
        for _ in range(max_segments):
            lam, V, Vinv, yc, b = self._region(region, sign)
            Y = V @ ((Vinv @ (b * force)) / (w - lam))                 # (iω − A) Y = b F
            q0 = Vinv @ (y - yc - (Y * np.exp(w * t)).imag)            # the free part at t
            # terminal events (row of y, offset, direction), those of the region's exits
            if region == _OPEN:
                events = [(d, -g, 1.0), (d, g, -1.0)]
            elif region == _RIGHT:
                events = [(d, -g, -1.0), (n + d, 0.0, -sign)]
            else:
                events = [(d, g, 1.0), (n + d, 0.0, -sign)]
            span = t_end - t
            taus = np.linspace(0.0, span, max(int(np.ceil(EVENT_GRID * span / T)), 1) + 1)
            first = None
            for e, (row, offset, direction) in enumerate(events):
                def value(tau, row=row, offset=offset):
                    return float(yc[row] + (Y[row] * np.exp(w * (t + tau))).imag
                                 + (V[row] @ (np.exp(lam * tau) * q0)).real + offset)

                grid = (yc[row] + (Y[row] * np.exp(w * (t + taus))).imag
                        + (np.exp(np.outer(taus, lam)) @ (V[row] * q0)).real + offset)
                crossing = ((grid[:-1] <= 0) & (grid[1:] >= 0)) if direction > 0 else ((grid[:-1] >= 0) & (grid[1:] <= 0))
                for k in np.flatnonzero(crossing):
                    if first is not None and taus[k] >= first[0]:
                        break
                    fa, fb = value(taus[k]), value(taus[k + 1])
                    if fa == 0 or fb == 0:
                        tau = taus[k] if fa == 0 else taus[k + 1]
                    elif (fa < 0) != (fb < 0):
                        tau = brentq(value, taus[k], taus[k + 1], xtol=tiny, rtol=tiny)
                    else:
                        continue                    # a sign change of the grid's round-off only
                    if first is None or tau < first[0]:
                        first = (tau, e)
                    break
            tau = span if first is None else first[0]
            # the Fourier integral of the piece: constant, forced and free parts
            e0, e1 = np.exp(w * t), np.exp(w * (t + tau))
            X, a = Y[:n], V[:n] * q0
            mu, mu_conj = lam + w, np.conj(lam) + w
            J = J + (yc[:n] * (e1 - e0) / w
                     + (X * (e1 * e1 - e0 * e0) / (2 * w) - np.conj(X) * tau) / 2j
                     + 0.5 * e0 * (a @ (np.expm1(mu * tau) / mu) + np.conj(a) @ (np.expm1(mu_conj * tau) / mu_conj)))
            y = yc + (Y * np.exp(w * (t + tau))).imag + (V @ (np.exp(lam * tau) * q0)).real
            t = t + tau
            if first is None:
                break
            fired = first[1]
            if region == _OPEN:
                region = _RIGHT if fired == 0 else _LEFT
                sign = 1.0 if region == _RIGHT else -1.0
            elif fired == 0:
                region = _OPEN
            else:
                sign = self._next_sign(y[:n], y[n:], t, omega, force, region)
        else:
            raise UnstableError("stepped-sine integration: too many gap events in one period (chattering)")
        phasor = (2 / T) * (J.imag + 1j * J.real)
        return y, phasor


def df_receptance(M, C, K, nonlinearity: GapDescribingFunction, amplitude, freq):
    """H_nl(X, iω) of eq (13) from the exact rig receptance: (F, n, n)."""
    freq = np.atleast_1d(np.asarray(freq, dtype=float))
    H = receptance_mck(M, C, K, 2j * np.pi * freq)
    N = nonlinearity.describing_function(np.asarray(amplitude, dtype=float), 2 * np.pi * freq)
    return sherman_morrison_update(H, np.atleast_1d(N)[None, :], nonlinearity.dof)[0]


def df_resonance(M, C, K, nonlinearity: GapDescribingFunction, amplitude, band, samples: int = 2001) -> float:
    """Frequency (Hz) of the peak of |H_nl(X, iω)_dd| in ``band`` (the nonlinear mode at amplitude X)."""
    from scipy.optimize import minimize_scalar   # here: the zerodyn and sweep stages import this module (≈ 0.2 s)

    grid = np.linspace(band[0], band[1], samples)
    mag = np.abs(df_receptance(M, C, K, nonlinearity, amplitude, grid)[:, nonlinearity.dof, nonlinearity.dof])
    k = int(np.argmax(mag))
    lo, hi = grid[max(k - 1, 0)], grid[min(k + 1, samples - 1)]
    best = minimize_scalar(
        lambda f: -abs(df_receptance(M, C, K, nonlinearity, amplitude, [f])[0, nonlinearity.dof, nonlinearity.dof]),
        bounds=(lo, hi), method="bounded", options={"xatol": 1e-9})
    return float(best.x)


def stepped_sine(M, C, K, nonlinearity: GapDescribingFunction, amplitudes, freqs, force_dof: int | None = None,
                 settle_periods: int = 200, measure_periods: int = 10, gain: float = 0.1,
                 progress=None) -> SteppedSineResult:
    """Amplitude-controlled stepped-sine test of the open-loop gap rig (the paper's alternative).

    For each (X, f) pair the run starts from the describing-function steady state, and after
    every period the force amplitude is corrected, F ← F (X / |P_d|)^gain, for
    ``settle_periods``; F is then frozen and the phasors are averaged over ``measure_periods``.

    Parameters
    ----------
    M, C, K : (n, n) the underlying linear rig
    nonlinearity : GapDescribingFunction
    amplitudes : (A,) target amplitudes at the nonlinear DOF, m
    freqs : (A,) Hz, one frequency per amplitude
    force_dof : driven DOF (from 0), default the nonlinear DOF

    Returns
    -------
    SteppedSineResult
    """
    amplitudes = np.atleast_1d(np.asarray(amplitudes, dtype=float))
    freqs = np.broadcast_to(np.asarray(freqs, dtype=float), amplitudes.shape)
    j = nonlinearity.dof if force_dof is None else int(force_dof)
    rig = GapRigSine(M, C, K, nonlinearity, j)
    n, d = rig.n, nonlinearity.dof
    A = amplitudes.size
    out = {k: np.zeros(A) for k in ("force", "achieved", "settling", "sticks")}
    H = np.zeros((A, n), complex)
    for a, (X, f) in enumerate(zip(amplitudes, freqs)):
        omega = 2 * np.pi * f
        column = df_receptance(M, C, K, nonlinearity, X, [f])[0, :, j]
        force = X / abs(column[d])
        phasor0 = column * force                      # x = Im(P e^{iωt}): x(0) = Im P, ẋ(0) = ω Re P
        y = np.concatenate([phasor0.imag, omega * phasor0.real])
        rig.sticks = 0
        t = 0.0
        for _ in range(settle_periods):
            y, phasor = rig.period(y, t, omega, force)
            t += 2 * np.pi / omega
            force *= (X / abs(phasor[d])) ** gain
        phasors = []
        for _ in range(measure_periods):
            y, phasor = rig.period(y, t, omega, force)
            t += 2 * np.pi / omega
            phasors.append(phasor)
        phasors = np.array(phasors)
        if not np.all(np.isfinite(phasors)) or not np.isfinite(force):
            # a region driven exactly at its undamped natural frequency has no bounded closed form
            raise UnstableError(f"stepped-sine check at X = {X:.4g} m, {f:.6g} Hz: the response is not finite "
                                "(a gap region driven at its undamped resonance?); check the rig's damping or "
                                "move the check off that frequency")
        mean = phasors.mean(axis=0)
        H[a] = mean / force
        out["force"][a] = force
        out["achieved"][a] = abs(mean[d])
        out["settling"][a] = float(np.ptp(np.abs(phasors[:, d])) / abs(mean[d]))
        out["sticks"][a] = rig.sticks
        if progress:
            progress(f"stepped sine: X = {X:.3g} m at {f:.4f} Hz, F = {force:.4g} N, |H_dd| = {abs(H[a, d]):.4g} m/N")
    return SteppedSineResult(amplitudes, np.asarray(freqs, float), out["force"], H, out["achieved"],
                             out["settling"], out["sticks"].astype(int), j)


def nonlinear_mode_band(M, K, nonlinearity: GapDescribingFunction, margin: float = 0.03):
    """(fmin, fmax) Hz around the mode the gap affects most: from its open to its closed frequency.

    The undamped frequencies of K and of K + k2 e_d e_dᵀ are compared mode by mode; the mode with
    the largest relative shift is the nonlinear mode (mode 2 of the reference rig).
    """
    closed = np.asarray(K, dtype=float).copy()
    closed[nonlinearity.dof, nonlinearity.dof] += nonlinearity.k2
    f_open = np.sqrt(scipy.linalg.eigvalsh(K, M)) / (2 * np.pi)
    f_closed = np.sqrt(scipy.linalg.eigvalsh(closed, M)) / (2 * np.pi)
    k = int(np.argmax(f_closed / f_open))
    return f_open[k] * (1 - margin), f_closed[k] * (1 + margin)


def default_check_amplitudes(gap: float) -> np.ndarray:
    """Amplitudes of the time-domain check: 1.5 g, 3 g and 8 g (near, above and far above the gap)."""
    return gap * np.array([1.5, 3.0, 8.0])


def check_describing_function(M, C, K, model, nonlinearity: GapDescribingFunction, amplitudes=None,
                              force_dof: int | None = None, progress=None) -> SteppedSineResult:
    """Stepped sine at the DF resonance of the nonlinear mode against the swept H_nl(X) (eq 13).

    The describing-function receptance is that of ``model`` (the modal model of the sweep);
    the simulation uses M, C, K with the force laws of ``nonlinearity``.

    Returns
    -------
    SteppedSineResult
        With ``H_df`` (S, n), the sweep's column at each (X, f), and ``magnitude_error`` (S,), the
        max over the column of | |H| / |H_df| − 1 |.
    """
    X = default_check_amplitudes(nonlinearity.gap) if amplitudes is None else np.asarray(amplitudes, float)
    band = nonlinear_mode_band(M, K, nonlinearity)
    freqs = np.array([df_resonance(M, C, K, nonlinearity, x, band) for x in X])
    result = stepped_sine(M, C, K, nonlinearity, X, freqs, force_dof, progress=progress)
    j = result.force_dof
    H_df = np.array([nonlinear_receptance(model, [f], nonlinearity, [x])[0, 0, :, j] for x, f in zip(X, freqs)])
    error = np.max(np.abs(np.abs(result.H) / np.abs(H_df) - 1), axis=1)
    return dataclasses.replace(result, H_df=H_df, magnitude_error=error, dofs=np.asarray(model.dofs).astype(int))


def stored_check(sweep_file) -> SteppedSineResult:
    """The check stored in ``/sweep/stepped_sine`` of a read sweep.h5 (``recepfl sweep --stepped-sine``).

    Raises ValueError when the sweep was run without it.
    """
    sw = sweep_file
    if "sweep/stepped_sine/H" not in sw:
        raise ValueError("sweep.h5 has no /sweep/stepped_sine group (run sweep --stepped-sine RIG.toml)")
    attrs = sw.group_attrs("sweep/stepped_sine")
    dofs = np.asarray(sw["modal/dofs"]).astype(int)
    force_dof = int(attrs.get("force_dof", sw.group_attrs("sweep").get("nl_dof")))
    key = "sweep/stepped_sine/"
    return SteppedSineResult(
        np.asarray(sw[key + "amplitude"], float), np.asarray(sw[key + "freq"], float),
        np.asarray(sw[key + "force"], float), np.asarray(sw[key + "H"], complex), None, None,
        np.asarray(sw[key + "sticks"]).astype(int), int(np.flatnonzero(dofs == force_dof)[0]),
        H_df=np.asarray(sw[key + "H_df"], complex), magnitude_error=np.asarray(sw[key + "magnitude_error"], float),
        dofs=dofs, rig=attrs.get("rig"))
