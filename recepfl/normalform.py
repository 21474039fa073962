"""The normal form and the invariant zeros of a modal model (eqs 14–20).

The actuated DOFs are the measured outputs (collocated, eqs 14–16), so the normal-form
transformation z = T x of eqs (17)–(18) is a permutation putting the actuated DOFs first, and
H̃ = T H Tᵀ (eq 20). The zero dynamics are the receptance of the un-actuated DOFs with the actuated
ones clamped; their poles are the invariant zeros of a state-space realisation of the modal model
(eq 2), with a describing function fed back at the nonlinear DOF where one is given.
:mod:`recepfl.zerodyn` tracks them over amplitude and judges their stability.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg

from .errors import DataError

__all__ = [
    "check_actuated",
    "normal_form_order",
    "normal_form",
    "zero_dynamics_receptance",
    "state_space",
    "residue_rank_defect",
    "RESIDUE_RANK_RTOL",
    "invariant_zeros",
    "ZeroPencil",
    "real_within_roundoff",
]


def check_actuated(actuated_dofs, n: int, dofs=None) -> np.ndarray:
    """Indices (from 0) of the actuated DOFs given as DOF labels (``dofs``, default 1..n)."""
    from .dofs import index_of

    dofs = np.arange(1, n + 1) if dofs is None else np.asarray(dofs, dtype=int)
    numbers = [int(d) for d in np.atleast_1d(actuated_dofs)]
    if not numbers:
        raise DataError("need at least one actuated DOF")
    if len(set(numbers)) != len(numbers):
        raise DataError(f"actuated DOFs {numbers} repeat a DOF")
    index = index_of(numbers, dofs, "actuated DOF")
    if len(index) >= n:
        raise DataError(f"actuating all {n} DOFs leaves no zero dynamics")
    return index


def normal_form_order(n: int, actuated) -> np.ndarray:
    """The permutation of eqs (17)–(18) for collocated inputs: actuated DOFs first, then the rest."""
    actuated = list(actuated)
    return np.asarray(actuated + [i for i in range(n) if i not in actuated])


def normal_form(H, actuated):
    """H̃ = T H Tᵀ of eq (20) with T the permutation of :func:`normal_form_order`.

    Parameters
    ----------
    H : (…, n, n) complex receptance
    actuated : indices (from 0) of the actuated DOFs (m of them)

    Returns
    -------
    H_tilde : (…, n, n), the first m rows/columns the actuated DOFs (block 11)
    """
    order = normal_form_order(np.shape(H)[-1], actuated)
    return np.asarray(H)[..., order[:, None], order[None, :]]


def zero_dynamics_receptance(H, actuated):
    """The zero-dynamics receptance of eq (26): H̃22 − H̃21 H̃11⁻¹ H̃12, vectorised.

    Parameters
    ----------
    H : (…, n, n) complex receptance (e.g. (A, F, n, n) from the sweep)
    actuated : indices (from 0) of the m actuated DOFs

    Returns
    -------
    H_zd : (…, p, p) complex, p = n − m, ordered as the un-actuated DOFs ascending
    """
    m = len(actuated)
    Ht = normal_form(H, actuated)
    H11, H12 = Ht[..., :m, :m], Ht[..., :m, m:]
    H21, H22 = Ht[..., m:, :m], Ht[..., m:, m:]
    if m == 1:
        return H22 - H21 * (H12 / H11)
    return H22 - H21 @ np.linalg.solve(H11, H12)


# ------------------------------------------------------------------ exact: invariant zeros


#: singular values of a residue below this fraction of its largest are dropped (fit noise):
#: eq (2) has R_j = ψ_j ψ_jᵀ / a_j, rank one, and a fitted residue is rank one plus noise
#: (σ₂/σ₁ ≈ 1e-4 for the sample hammer test). Keeping the noise would make the realisation
#: non-minimal, and its decoupling zeros (at the modal poles) would pass for zero-dynamics poles.
RESIDUE_RANK_RTOL = 1e-2


def residue_rank_defect(model, rtol: float = RESIDUE_RANK_RTOL) -> float:
    """Largest dropped singular value of a residue relative to its largest one (0 for rank one)."""
    worst = 0.0
    for R in model.residues:
        S = np.linalg.svd(R, compute_uv=False)
        dropped = S[S <= rtol * S[0]]
        if dropped.size and S[0] > 0:
            worst = max(worst, float(dropped.max() / S[0]))
    return worst


def _rank_factor(R, rtol=RESIDUE_RANK_RTOL):
    """R ≈ c b with c (n, r), b (r, n) from the SVD, r the rank at ``rtol``."""
    U, S, Vh = np.linalg.svd(R)
    r = int(np.sum(S > rtol * max(S[0], np.finfo(float).tiny))) if S.size else 0
    root = np.sqrt(S[:r])
    return U[:, :r] * root, root[:, None] * Vh[:r]


def state_space(model, rank_rtol: float = RESIDUE_RANK_RTOL):
    """A complex state-space realisation (A, B, C, D) of the modal model of eq (2).

    Each residue R_j = c_j b_j (rank factor at ``rank_rtol``: one column for a rank-one
    R_j = ψψᵀ/a_j) gives the states ξ̇ = λ_j ξ + b_j f and its conjugate; the upper residual
    is D, the lower residual L/s² a double integrator. Input: the n forces; output: the n
    displacements.

    Returns
    -------
    A : (N, N) complex, B : (N, n), C : (n, N), D : (n, n)
    """
    blocks_a, blocks_b, blocks_c = [], [], []
    n = model.residues.shape[1]
    for lam, R in zip(model.poles, model.residues):
        for value, residue in ((lam, R), (np.conj(lam), np.conj(R))):
            c, b = _rank_factor(residue, rank_rtol)
            blocks_a.append(value * np.eye(c.shape[1]))
            blocks_b.append(b)
            blocks_c.append(c)
    if model.lower is not None and np.any(model.lower):
        c, b = _rank_factor(np.asarray(model.lower, complex), 1e-9)
        r = c.shape[1]
        blocks_a.append(np.block([[np.zeros((r, r)), np.eye(r)], [np.zeros((r, r)), np.zeros((r, r))]]))
        blocks_b.append(np.vstack([np.zeros((r, n)), b]))
        blocks_c.append(np.hstack([c, np.zeros((n, r))]))
    A = scipy.linalg.block_diag(*blocks_a).astype(complex)
    B = np.vstack(blocks_b).astype(complex)
    C = np.hstack(blocks_c).astype(complex)
    D = np.zeros((n, n), complex) if model.upper is None else np.asarray(model.upper, complex)
    return A, B, C, D


class ZeroPencil:
    """The Rosenbrock pencil of :func:`invariant_zeros` for one realisation, set of actuated DOFs
    and nonlinear DOF, built once: :meth:`zeros` fills in N(s) = k + s c and solves it.

    The zero-dynamics poles over amplitude (:func:`recepfl.zerodyn.exact_zero_dynamics_poles`)
    solve the same pencil a few hundred times per model with only the column of y_d changing;
    the parts that do not depend on (k, c) are assembled here once, and QZ is called through
    LAPACK's zggev directly (scipy.linalg.eig's checks and workspace query done once). The
    pencil, its column balancing and the QZ call are those of :func:`invariant_zeros` operation
    for operation: the zeros are the same to the last bit (tests/test_zerodyn.py compares them
    with scipy.linalg.eig on the pencil assembled entry by entry).
    """

    def __init__(self, realisation, actuated, nl_dof=None):
        from scipy.linalg import get_lapack_funcs

        A, B, C, D = realisation
        N, n = A.shape[0], B.shape[1]
        actuated = np.asarray(actuated)
        m = actuated.size
        Ea = np.eye(n)[:, actuated]
        d = 0 if nl_dof is None else int(nl_dof)
        self.linear = nl_dof is None
        ed = np.eye(n)[:, d]
        Bd, Dd = B @ ed, D @ ed
        size = N + m + 1
        self.size, self.N = size, N
        M0 = np.zeros((size, size), complex)
        M1 = np.zeros((size, size), complex)
        M0[:N, :N] = A
        M0[:N, N:N + m] = B @ Ea
        M0[N, :N] = C[d]
        M0[N, N:N + m] = D[d] @ Ea
        M0[N + 1:, :N] = C[actuated]
        M0[N + 1:, N:N + m] = D[actuated] @ Ea
        M1[:N, :N] = -np.eye(N)
        self._Bd, self._Ddd, self._Dda = Bd, Dd[d], Dd[actuated]   # the y_d column: times −k and −c
        self.bound = 1e3 * max(np.abs(np.diag(A)).max(), 1.0)
        self._ggev, = get_lapack_funcs(("ggev",), (M0, M1))
        self._lwork = int(self._ggev(M0, M1, lwork=-1)[-2][0].real)    # as scipy.linalg.eig queries it
        # the balancing of the u_a columns does not depend on (k, c): those columns scaled once
        column = np.maximum(np.abs(M0[:, N:-1]).max(axis=0, initial=0.0), np.abs(M1[:, N:-1]).max(axis=0, initial=0.0))
        scale = np.ones(size)
        scale[N:-1] = np.where(column > 0, 1.0 / np.where(column > 0, column, 1.0), 1.0)
        self._P0, self._P1 = M0 * scale, -(M1 * scale)

    def matrices(self, stiffness=0.0, damping=0.0):
        """(P0, P1) of the balanced pencil P0 − s P1 with N(s) = stiffness + s damping at y_d.

        The columns of u_a and y_d are scaled by the inverse of their largest entry in either
        matrix (balanced against the state columns: the residues are ~1e-3)."""
        if self.linear:
            stiffness = damping = 0.0
        N = self.N
        v0 = np.empty(self.size, complex)
        v1 = np.empty(self.size, complex)
        v0[:N] = -stiffness * self._Bd
        v0[N] = -stiffness * self._Ddd - 1.0
        v0[N + 1:] = -stiffness * self._Dda
        v1[:N] = -damping * self._Bd
        v1[N] = -damping * self._Ddd
        v1[N + 1:] = -damping * self._Dda
        column = max(np.abs(v0).max(), np.abs(v1).max())
        scale = 1.0 / column if column > 0 else 1.0
        P0, P1 = self._P0.copy(), self._P1.copy()
        P0[:, -1] = v0 * scale
        P1[:, -1] = -(v1 * scale)
        return P0, P1

    def zeros(self, stiffness=0.0, damping=0.0):
        """All finite invariant zeros (rad/s) with N(s) = stiffness + s damping fed back
        (:func:`invariant_zeros`)."""
        P0, P1 = self.matrices(stiffness, damping)
        if not (np.isfinite(P0).all() and np.isfinite(P1).all()):
            raise ValueError("array must not contain infs or NaNs")
        alpha, beta, _, _, _, info = self._ggev(P0, P1, 0, 0, self._lwork, 0, 0)
        if info != 0:
            raise np.linalg.LinAlgError(f"generalized eig algorithm (ggev) did not converge (LAPACK info={info})")
        finite = np.abs(beta) > 1e-9 * np.hypot(np.abs(alpha), np.abs(beta))
        zeros = alpha[finite] / beta[finite]
        zeros = zeros[np.abs(zeros) < self.bound]
        return real_within_roundoff(zeros, P0, P1)


def invariant_zeros(realisation, actuated, nl_dof=None, stiffness=0.0, damping=0.0):
    """Invariant zeros of the actuated channels with N(s) = k + s c fed back at ``nl_dof``.

    With f = E_a u_a − (k + s c) e_d y_d (the describing function as a spring and damper at the
    nonlinear DOF, H_nl⁻¹ = H⁻¹ + N e eᵀ) the zeros are the finite generalised eigenvalues of
    the Rosenbrock pencil in (ξ, u_a, y_d):

        (A − s I) ξ + B E_a u_a − (k + s c) B e_d y_d = 0
        C_d ξ + D_d E_a u_a − ((k + s c) D_dd + 1) y_d = 0
        C_a ξ + D_a E_a u_a − (k + s c) D_ad y_d   = 0      (outputs y_a = 0)

    The columns of u_a and y_d are balanced against the state columns, QZ (LAPACK zggev) gives the
    generalised eigenvalues, and :func:`real_within_roundoff` makes the real ones exactly real.
    Many (k, c) of one realisation: :class:`ZeroPencil` (the same numbers, built once).

    Returns
    -------
    zeros : (Z,) complex, rad/s, all finite zeros (both halves of the plane)
    """
    return ZeroPencil(realisation, actuated, nl_dof).zeros(stiffness, damping)


#: backward error of the QZ algorithm, in units of the machine epsilon times the pencil norm
#: (LAPACK's bound is a modest multiple of the size; 10 × size is a safe multiple of it)
QZ_BACKWARD_FACTOR = 10.0


def real_within_roundoff(zeros, P0, P1):
    """The zeros whose imaginary part is round-off, made exactly real (Im = 0).

    The pencil P0 − s P1 is that of a real system (H(s*) = H(s)*; the complex realisation of
    eq (2) holds every mode with its conjugate), so its zeros are real or come in conjugate
    pairs. QZ returns a real zero with an imaginary part of round-off size and either sign; with
    Im > 0 it would pass for a zero-dynamics pole (an artefact zero at +5·10⁴ rad/s of a fit
    whose residues do not sum to zero flips the verdict to unstable). A zero z is taken as real
    when both hold:

    * it is a candidate: nearer its own mirror than the mirror of any other zero (2 |Im z| less
      than the distance to every other zero's conjugate: a zero of a conjugate pair has its
      partner's mirror within round-off, a single real zero has none), or so near the axis that
      it may be a multiple real zero split by round-off (|Im z| ≤ u^(1/3) (|z| + ‖P0‖/‖P1‖), the
      split of a zero of multiplicity ≤ 3). This only spares the cost of the bound for the
      zeros plainly off the axis; the decision is the next test;
    * |Im z| is within its first-order error bound,
      u · QZ_BACKWARD_FACTOR · size · (‖P0‖₂ + |z| ‖P1‖₂) / |yᴴ P1 x|,
      with x, y the unit right and left null vectors of P0 − z P1 (the condition number of a
      simple generalised eigenvalue, Stewart & Sun, *Matrix Perturbation Theory*, VI.2; the
      bound grows without limit for a multiple zero, whose split by round-off is then real).

    Parameters
    ----------
    zeros : (Z,) complex, rad/s
    P0, P1 : (N, N) complex, the pencil (zeros are the finite s with det(P0 − s P1) = 0)

    Returns
    -------
    zeros : (Z,) complex, the same values with Im = 0 exactly where the zero is real
    """
    zeros = np.array(zeros, dtype=complex)
    if zeros.size == 0:
        return zeros
    mirrors = np.abs(zeros[:, None] - zeros.conj()[None, :])
    mirrors.flat[::zeros.size + 1] = np.inf
    norms = _SpectralNorms(P0, P1)
    off = np.abs(zeros.imag)
    candidates = 2.0 * off < mirrors.min(axis=1)
    undecided = ~candidates & (off != 0)
    if undecided.any():
        # near_axis = |Im z| ≤ u^(1/3) (|z| + ‖P0‖/‖P1‖), settled on the bounds of the norms where they can
        (lo0, lo1), (hi0, hi1) = norms.bounds()
        size = np.abs(zeros)
        surely = off <= _CBRT_EPS * (size + lo0 / max(hi1, _TINY))
        maybe = off <= _CBRT_EPS * (size + hi0 / max(lo1, _TINY))
        if (undecided & maybe & ~surely).any():
            n0, n1 = norms.exact()
            surely = off <= _CBRT_EPS * (size + n0 / max(n1, _TINY))
        candidates |= surely
    u = _EPS * QZ_BACKWARD_FACTOR * P0.shape[0]
    for i in np.flatnonzero(candidates & (off != 0)):
        z = zeros[i]
        U, _, Vh = np.linalg.svd(P0 - z * P1)
        y, x = U[:, -1], Vh[-1].conj()
        gap = abs(y.conj() @ P1 @ x)
        if gap > 0:        # |Im z| within u (‖P0‖₂ + |z| ‖P1‖₂) / gap, on the bounds where they settle it
            (lo0, lo1), (hi0, hi1) = norms.bounds()
            if abs(z.imag) <= u * (lo0 + abs(z) * lo1) / gap:
                real = True
            elif abs(z.imag) > u * (hi0 + abs(z) * hi1) / gap:
                real = False
            else:
                n0, n1 = norms.exact()
                real = abs(z.imag) <= u * (n0 + abs(z) * n1) / gap
        else:
            real = True                   # an infinite bound
        if real:
            zeros[i] = complex(z.real, 0.0)
    return zeros


_EPS, _TINY = float(np.finfo(float).eps), float(np.finfo(float).tiny)
_CBRT_EPS = float(np.cbrt(_EPS))


class _SpectralNorms:
    """‖P0‖₂, ‖P1‖₂ for :func:`real_within_roundoff`, computed (two SVDs) only when a decision needs
    them exactly. Bounds first: max |p_ij| ≤ ‖P‖₂ ≤ ‖P‖_F, widened by 10⁻⁹ of themselves for the
    round-off of both sides. Every test of ``real_within_roundoff`` is monotone in the norms (the
    floating-point sums and products of non-negative numbers are), so a decision that holds at
    both ends of the bounds is the decision at the SVD's values: the zeros are the same to the bit
    as with the norms computed every time (the test compares the two on pencils of robust's
    samples and on constructed near-ties)."""

    WIDEN = 1e-9

    def __init__(self, P0, P1):
        self._P = (P0, P1)
        self._bounds = self._exact = None

    def bounds(self):
        """(low, high): each a pair (for P0, P1), low ≤ the SVD's ‖P‖₂ ≤ high."""
        if self._exact is not None:
            return self._exact, self._exact
        if self._bounds is None:
            low, high = [], []
            for P in self._P:
                a = np.abs(P)
                top = float(a.max(initial=0.0))
                if top != 0 and not 1e-100 < top < 1e100:      # squares that could under/overflow
                    return self.exact(), self.exact()
                low.append(top * (1 - self.WIDEN))
                high.append(float(np.sqrt(np.vdot(a, a))) * (1 + self.WIDEN))
            self._bounds = (tuple(low), tuple(high))
        return self._bounds

    def exact(self):
        if self._exact is None:
            self._exact = tuple(np.linalg.norm(P, 2) for P in self._P)
        return self._exact
