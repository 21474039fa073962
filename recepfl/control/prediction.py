"""The sampled-data prediction: the plant discretised exactly (zero-order hold), the loop's
blocks closed around it, the closed-loop poles and the pole that realises each assigned one."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from ..modal import natural_frequency_damping
from .law import Controller
from .loop import LoopBlocks, LoopConfig, loop_blocks, series_block


def plant_state_space(M, C, K):
    """ẏ = A y + Bf f for y = [q, q̇] (gaps open): A (2n, 2n), Bf (2n, n)."""
    n = M.shape[0]
    Minv = np.linalg.inv(M)
    A = np.block([[np.zeros((n, n)), np.eye(n)], [-Minv @ K, -Minv @ C]])
    Bf = np.vstack([np.zeros((n, n)), Minv])
    return A, Bf


def plant_discrete(M, C, K, dt):
    """The plant discretised exactly with zero-order hold: y_{k+1} = Φ y_k + Γ f_k."""
    A, Bf = plant_state_space(M, C, K)
    N, n = A.shape[0], Bf.shape[1]
    big = np.zeros((N + n, N + n))
    big[:N, :N] = A
    big[:N, N:] = Bf
    E = scipy.linalg.expm(big * dt)
    return E[:N, :N], E[:N, N:]


@dataclass(frozen=True)
class Prediction:
    """Predicted closed-loop dynamics (gaps open).

    poles : (P,) complex rad/s, every closed-loop pole with Im ≥ 0 (z = e^{s dt} mapped back
        for a sampled loop; z = 0 delay states dropped)
    assigned : (na,) complex, the pole nearest each assigned μ_k
    fn, zeta : (na,) its natural frequency (Hz) and damping ratio
    stable : all poles in the open left half plane (|z| < 1)
    spectral_radius : max |z| (sampled) or max Re s (continuous)
    """

    poles: np.ndarray
    assigned: np.ndarray
    fn: np.ndarray
    zeta: np.ndarray
    stable: bool
    spectral_radius: float


def closed_loop_matrix(M, C, K, controller: Controller, loop: LoopConfig) -> np.ndarray:
    """The state matrix of the linear closed loop (gaps open, no saturation).

    Continuous: A + Bf Gx/Gv folded in (2n, 2n). Sampled: the discrete map over one sample of
    the state [y, pre, post, actuator] with y_{k+1} = Φ y_k + Γ B f_k.
    """
    B = controller.input_matrix()
    if loop.continuous:
        A, Bf = plant_state_space(M, C, K)
        Gx, Gv = controller.feedback_matrices()
        return A + Bf @ np.hstack([Gx, Gv])
    Phi, Gam = plant_discrete(M, C, K, loop.dt)
    return sampled_closed_loop(Phi, Gam, B, loop_blocks(controller, loop))


def _chain(blk: LoopBlocks, n: int):
    """pre → law → post → actuator of the blocks ``blk`` for n measured displacements."""
    law = (np.zeros((0, 0)), np.zeros((0, 2 * n)), np.zeros((blk.law.shape[0], 0)), blk.law)
    return series_block(series_block(series_block((blk.Ap, blk.Bp, blk.Cp, blk.Dp), law),
                           (blk.Aq, blk.Bq, blk.Cq, blk.Dq)), (blk.As, blk.Bs, blk.Cs, blk.Ds))


def sampled_closed_loop(Phi, Gam, B, blk: LoopBlocks, Cy=None) -> np.ndarray:
    """The discrete closed-loop map of :func:`closed_loop_matrix` from a plant discretised
    already: y_{k+1} = Φ y_k + Γ B f_k (f the actuator forces, held over the sample), measured
    displacements x_k = C_y y_k (default [I 0], y = [q, q̇] of :func:`plant_discrete`), and the
    loop blocks. B (n_f, na) maps the actuator forces to Γ's inputs (the identity when Γ already
    has one column per actuator, as for :class:`recepfl.compensated.PlantModel`)."""
    n = B.shape[0] if Cy is None else Cy.shape[0]
    if Cy is None:
        Cy = np.hstack([np.eye(n), np.zeros((n, n))])
    Ac, Bc, Cc, Dc = _chain(blk, n)
    GamB = Gam @ B
    N = Phi.shape[0]
    nc = Ac.shape[0]
    top = np.hstack([Phi + GamB @ Dc @ Cy, GamB @ Cc])
    bottom = np.hstack([Bc @ Cy, Ac]) if nc else np.zeros((0, N))
    return np.vstack([top, bottom])


def poles_of(Acl, loop: LoopConfig) -> tuple[np.ndarray, float, bool]:
    """(s poles with Im ≥ 0 sorted by |s|, spectral radius, stable) of a closed-loop state
    matrix: its eigenvalues (continuous) or s = ln z / dt (sampled; z = 0 delay states dropped)."""
    eig = np.linalg.eigvals(Acl)
    if loop.continuous:
        s = eig
        radius = float(np.max(s.real))
        stable = radius < 0
    else:
        radius = float(np.max(np.abs(eig))) if eig.size else 0.0
        stable = radius < 1
        eig = eig[np.abs(eig) > 1e-12]
        s = np.log(eig.astype(complex)) / loop.dt
    s = s[s.imag >= -1e-9]
    return s[np.argsort(np.abs(s))], radius, bool(stable)


def predict(M, C, K, controller: Controller, loop: LoopConfig) -> Prediction:
    """Closed-loop poles of the loop as built, gaps open (sampled-data analysis, issue 5 item 6).

    The plant is the rig's true M, C, K (the controller saw only receptances); for a sampled
    loop it is discretised exactly at the controller rate and closed with the differentiation,
    filter, delay and actuator blocks of :func:`loop_blocks`; the discrete eigenvalues z are
    mapped to s = ln(z)/dt. Many controllers of one rig and loop: :class:`Predictor`.
    """
    return Predictor(M, C, K, loop)(controller)


class Predictor:
    """:func:`predict` for many controllers of one rig and loop (the cases of a test matrix).

    What depends on the rig and the loop only — the plant discretised with zero-order hold
    (:func:`plant_discrete`) and the rig's zero-dynamics poles per set of actuated DOFs
    (:func:`zero_dynamics_poles`) — is computed once; ``predictor(controller)`` is
    ``predict(M, C, K, controller, loop)`` operation for operation (the same bits).
    """

    def __init__(self, M, C, K, loop: LoopConfig):
        self.M, self.C, self.K, self.loop = M, C, K, loop
        self._plant = None if loop.continuous else plant_discrete(M, C, K, loop.dt)
        self._internal = {}

    def closed_loop_matrix(self, controller: Controller) -> np.ndarray:
        """:func:`closed_loop_matrix` of ``controller`` on this rig and loop."""
        if self._plant is None:
            return closed_loop_matrix(self.M, self.C, self.K, controller, self.loop)
        return sampled_closed_loop(*self._plant, controller.input_matrix(), loop_blocks(controller, self.loop))

    def internal(self, actuated) -> np.ndarray:
        """:func:`zero_dynamics_poles` of the rig with ``actuated`` clamped."""
        key = tuple(int(a) for a in np.atleast_1d(actuated))
        if key not in self._internal:
            self._internal[key] = zero_dynamics_poles(self.M, self.C, self.K, actuated)
        return self._internal[key]

    def __call__(self, controller: Controller) -> Prediction:
        s, radius, stable = poles_of(self.closed_loop_matrix(controller), self.loop)
        nearest = assigned_mode_of(s, controller.poles, self.internal(controller.actuated))
        fn, zeta = natural_frequency_damping(nearest)
        return Prediction(poles=s, assigned=nearest, fn=fn, zeta=zeta, stable=bool(stable), spectral_radius=radius)


def zero_dynamics_poles(m, c, k, actuated) -> np.ndarray:
    """Poles (Im > 0, rad/s) of the rig with the actuated DOFs clamped: the zero dynamics of
    eq (26) with the gaps open, the roots of det(m_UU s² + c_UU s + k_UU) (empty when the
    un-actuated block is not finite, e.g. a fit of the actuated rows only)."""
    n = np.asarray(m).shape[0]
    free = np.setdiff1d(np.arange(n), np.atleast_1d(actuated))
    if free.size == 0:
        return np.zeros(0, complex)
    mu, cu, ku = (np.asarray(a, dtype=float)[np.ix_(free, free)] for a in (m, c, k))
    if not (np.all(np.isfinite(mu)) and np.all(np.isfinite(cu)) and np.all(np.isfinite(ku))):
        return np.zeros(0, complex)
    A, _ = plant_state_space(mu, cu, ku)
    lam = np.linalg.eigvals(A)
    lam = lam[lam.imag > 0]
    return lam[np.argsort(np.abs(lam))]


def assigned_mode_of(poles, targets, internal=(), tolerance: float = 0.03) -> np.ndarray:
    """The pole that realises each assigned μ_k among closed-loop ``poles``.

    The internal modes (entries of ``internal``, e.g. :func:`zero_dynamics_poles`) are
    matched first, each to its nearest pole if that lies within ``tolerance`` |λ|, and set
    aside: a filter can move the assigned mode farther from μ than a lightly damped internal
    mode sits. Of the rest, the pole nearest μ in the s-plane (Im > 0 unless μ is real).
    """
    poles = np.asarray(poles, dtype=complex)
    taken = np.zeros(poles.size, bool)
    for lam in np.atleast_1d(internal):
        free = np.flatnonzero(~taken)
        if free.size <= 1:
            break
        best = free[np.argmin(np.abs(poles[free] - lam))]
        if abs(poles[best] - lam) <= tolerance * abs(lam):
            taken[best] = True
    out = []
    for mu in np.atleast_1d(targets):
        pool = poles[~taken]
        if abs(mu.imag) > 0 and np.any(pool.imag > 1e-9):
            pool = pool[pool.imag > 1e-9]
        out.append(pool[np.argmin(np.abs(pool - mu))] if pool.size else np.nan + 0j)
    return np.array(out)


