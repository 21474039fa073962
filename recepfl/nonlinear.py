"""Describing functions of the gap spring with friction (eqs 5–12) and the receptances over
amplitude by the Sherman–Morrison update (eq 13).

Each nonlinearity is a small class in the python-control habit (``control/descfcn.py``):
``__call__`` evaluates the time-domain force law, ``describing_function(X, …)`` its first
harmonic gain for a sinusoidal displacement x = X sin ψ at the nonlinear DOF.

Convention (DESIGN.md point 3). With x = X sin ωt = Im(X e^{iωt}), the first harmonic of a
force f(ψ) is a₁ sin ψ + b₁ cos ψ = Im((a₁ + i b₁) e^{iψ}), a₁ = (1/π)∫f sin ψ dψ,
b₁ = (1/π)∫f cos ψ dψ, so the describing function is

    N(X, ω) = (a₁ + i b₁) / X.

A force that acts on the rig *as a spring/damper* (it is subtracted on the right-hand side,
M ẍ + C ẋ + K x + f_nl = f) enters the dynamic stiffness additively:

    H_nl(X, iω)⁻¹ = H(iω)⁻¹ + N(X, ω) e_d e_dᵀ .

**The sign of the friction term.** For eq (7), f_C = ε|f_K| sign(ẋ), on the quarter cycle
ψ ∈ [ψ₁, π/2] (ψ₁ = asin χ, χ = g/X) f_K = k2(X sin ψ − g) > 0 and ẋ > 0, so f_C cos ψ ≥ 0, and
by symmetry the other three contact quarters contribute the same positive amount:

    b₁ = (4/π) ∫_{ψ₁}^{π/2} ε k2 (X sin ψ − g) cos ψ dψ = (2 ε k2 X / π)(1 − χ)²,   a₁ = 0,

    N_C(X, ω) = +i sign(ω) (2 ε k2 / π)(1 − χ)²     (eqs 9–10 with the dissipative sign).

A positive imaginary dynamic stiffness is a damper (i ω c with c > 0): it dissipates energy.
The paper prints a minus sign (eqs 9, 12, 38). Its Appendix writes eq (29) as
−(1/πA)∫_{2π}^{0} f cos ψ dψ, which is +(1/πA)∫_0^{2π} f cos ψ dψ, but continues with
−(1/πA)∫_0^{2π}: reversing the limits loses the sign, and eqs (37)–(39) inherit it. Taken
literally, −i(2εk2/π)(1−χ)² would feed energy *into* the rig (negative damping). The tests check the sign
against a numerical Fourier coefficient of the force law and against the energy dissipated
per cycle. The friction term is hysteretic (frequency independent), so in the Laplace domain
(eq 12) it is s · c_eq with c_eq = (2 ε k2 / (π |ω|))(1 − χ)², ω the oscillation frequency.
"""

from __future__ import annotations

import numpy as np

from .errors import ConfigError, DataError

__all__ = [
    "GapStiffness",
    "GapFriction",
    "GapDescribingFunction",
    "gap_stiffness_force",
    "gap_friction_force",
    "sliding_regions",
    "alpha",
    "beta",
    "describing_function_gap",
    "sherman_morrison_update",
    "default_amplitudes",
    "check_amplitudes",
    "nonlinear_receptance",
    "nonlinearity_from_settings",
]


def alpha(chi):
    """α(χ) of eq (6): −1 for χ < −1, (2/π)(asin χ + χ√(1−χ²)) for |χ| ≤ 1, 1 for χ > 1."""
    chi = np.clip(np.asarray(chi, dtype=float), -1.0, 1.0)
    return (2 / np.pi) * (np.arcsin(chi) + chi * np.sqrt(1 - chi**2))


def beta(chi):
    """β(χ) of eq (10): χ clipped to [−1, 1]."""
    return np.clip(np.asarray(chi, dtype=float), -1.0, 1.0)


def gap_stiffness_force(x, gap_left, gap_right, k2):
    """f_K(x) of eq (8), N: k2 (x − g2) for x ≥ g2, k2 (x + g1) for x ≤ −g1, zero in the gap.

    The one force law of the setting spring (``GapStiffness``, ``rig.GapNonlinearity`` and the
    describing functions' references call it; ``closedloop.compiled._gap_force`` is its numba
    copy for the sampled loop, held equal to it by ``tests/test_nonlinear.py``).

    Parameters
    ----------
    x : array_like
        Displacement at the nonlinear DOF, m.
    gap_left, gap_right : float
        g1, g2, m (equal for the describing function).
    k2 : float
        N/m.
    """
    x = np.asarray(x, dtype=float)
    return k2 * (np.maximum(x - gap_right, 0.0) + np.minimum(x + gap_left, 0.0))


def gap_friction_force(x, v, gap_left, gap_right, k2, eps):
    """f_C(x, ẋ) = ε |f_K(x)| sign(ẋ) of eq (7), N: Coulomb friction while a gap is closed."""
    return eps * np.abs(gap_stiffness_force(x, gap_left, gap_right, k2)) * np.sign(v)


def sliding_regions(k2, eps, gap_left, gap_right) -> dict:
    """Eqs (7)–(8) piecewise linear while the mass slides: (side, sign of ẋ) → (k_eff, x0) with
    f_K + f_C = k_eff (x − x0); side 0 the gap open, +1 in contact beyond g2, −1 beyond −g1.

    The region form the event-driven integrators use (:mod:`recepfl.simulation`,
    :mod:`recepfl.steppedsine`), held equal to :func:`gap_stiffness_force` +
    :func:`gap_friction_force` by ``tests/test_nonlinear.py``.
    """
    return {(0, 1.0): (0.0, 0.0), (0, -1.0): (0.0, 0.0),
            (1, 1.0): (k2 * (1 + eps), gap_right), (1, -1.0): (k2 * (1 - eps), gap_right),
            (-1, 1.0): (k2 * (1 - eps), -gap_left), (-1, -1.0): (k2 * (1 + eps), -gap_left)}


def _chi(X, gap):
    X = np.asarray(X, dtype=float)
    with np.errstate(divide="ignore"):
        return np.where(X > 0, gap / np.where(X > 0, X, 1.0), np.inf)


class GapStiffness:
    """Dead-zone spring of eq (8): k2 (x − g) beyond +g, k2 (x + g) beyond −g, zero in the gap.

    Parameters
    ----------
    gap : g in m (g1 = g2, as the describing function assumes)
    k2 : setting-spring stiffness in N/m
    """

    def __init__(self, gap: float, k2: float):
        self.gap = float(gap)
        self.k2 = float(k2)

    def __call__(self, x):
        """f_K(x) of eq (8), N (:func:`gap_stiffness_force`)."""
        return gap_stiffness_force(x, self.gap, self.gap, self.k2)

    def describing_function(self, X):
        """N_K(X) = k2 [1 − α(g/X)] of eqs (5)–(6), N/m; 0 for X ≤ g.

        Parameters
        ----------
        X : (…) displacement amplitude at the nonlinear DOF, m

        Returns
        -------
        N_K : (…) real, N/m
        """
        return self.k2 * (1.0 - alpha(_chi(X, self.gap)))


class GapFriction:
    """Coulomb friction of eq (7) while a gap is closed: f_C = ε |f_K(x)| sign(ẋ).

    The describing function carries the dissipative sign (module docstring): the paper's
    eqs (9), (12), (38) print −i, which is negative damping.
    """

    def __init__(self, gap: float, k2: float, eps: float):
        self.stiffness = GapStiffness(gap, k2)
        self.eps = float(eps)

    @property
    def gap(self) -> float:
        return self.stiffness.gap

    @property
    def k2(self) -> float:
        return self.stiffness.k2

    def __call__(self, x, v):
        """f_C(x, ẋ) of eq (7), N (:func:`gap_friction_force`)."""
        return gap_friction_force(x, v, self.gap, self.gap, self.k2, self.eps)

    def hysteretic_stiffness(self, X):
        """h(X) = (2 ε k2 / π)(1 − β(g/X))² of eqs (9)–(10) (dissipative sign), N/m; 0 for X ≤ g."""
        return (2 * self.eps * self.k2 / np.pi) * (1.0 - beta(_chi(X, self.gap))) ** 2

    def describing_function(self, X, omega=1.0):
        """N_C(X, ω) = +i sign(ω) h(X), eqs (9)–(10) with the dissipative sign.

        Parameters
        ----------
        X : (…) amplitude, m
        omega : (…) frequency, rad/s (only its sign matters: the term is hysteretic)

        Returns
        -------
        N_C : (…) complex, N/m
        """
        return 1j * np.sign(omega) * self.hysteretic_stiffness(X)

    def equivalent_damping(self, X, omega):
        """c_eq(X, ω) = h(X)/|ω| of eq (12), N·s/m: the viscous damper equal to N_C at ω."""
        return self.hysteretic_stiffness(X) / np.abs(np.asarray(omega, dtype=float))


class GapDescribingFunction:
    """The complete describing function N(X, s) = N_K(X) + N_C(X, s) of eqs (11)–(12).

    Parameters
    ----------
    gap : g in m
    k2 : N/m
    eps : ε of eq (7), in [0, 1)
    index : position (from 0) of the nonlinear DOF in the model's arrays (``dof`` is its old name)
    label : the DOF number as the user knows it (``/modal/dofs[index]``), for messages and files;
        default ``index + 1``
    """

    def __init__(self, gap: float, k2: float, eps: float = 0.0, index: int = 0, *, label: int | None = None):
        gap, k2, eps = float(gap), float(k2), float(eps)
        if not np.isfinite(gap) or gap <= 0:
            raise ConfigError(f"the gap must be positive, got {gap} m")
        if not np.isfinite(k2) or k2 < 0:
            raise ConfigError(f"k2 must be a non-negative number, got {k2} N/m")
        if not np.isfinite(eps) or not 0 <= eps < 1:
            raise ConfigError(f"eps must lie in [0, 1), got {eps}")
        self.stiffness = GapStiffness(gap, k2)
        self.friction = GapFriction(gap, k2, eps)
        self.index = int(index)
        self.label = self.index + 1 if label is None else int(label)

    #: the old name of :attr:`index` (a position, not a DOF label)
    dof = property(lambda self: self.index)

    @classmethod
    def from_rig(cls, nonlinearity) -> "GapDescribingFunction":
        """From a :class:`recepfl.rig.GapNonlinearity` (the rig's DOF ``d`` is at index ``d - 1``)."""
        return cls(nonlinearity.gap, nonlinearity.k2, nonlinearity.eps, nonlinearity.dof - 1, label=nonlinearity.dof)

    gap = property(lambda self: self.stiffness.gap)
    k2 = property(lambda self: self.stiffness.k2)
    eps = property(lambda self: self.friction.eps)

    def __call__(self, x, v):
        """The total force f_K + f_C of eqs (7)–(8), N."""
        return self.stiffness(x) + self.friction(x, v)

    def describing_function(self, X, omega=1.0):
        """N(X, ω) of eq (11) with the dissipative friction sign, N/m.

        ``X`` (A,) and ``omega`` (F,) broadcast as given (pass ``X[:, None]`` for (A, F)).
        """
        return self.stiffness.describing_function(X) + self.friction.describing_function(X, omega)

    def laplace(self, X, s, omega):
        """N(X, s) = N_K(X) + s c_eq(X, ω) of eq (12) (dissipative sign), ω the oscillation frequency."""
        return self.stiffness.describing_function(X) + s * self.friction.equivalent_damping(X, omega)


def describing_function_gap(X, gap, k2, eps, omega=1.0):
    """N(X, ω) of eqs (5)–(11) for a symmetric gap ``gap`` with spring ``k2`` and friction ``eps``."""
    return GapDescribingFunction(gap, k2, eps).describing_function(X, omega)


def sherman_morrison_update(H, N, dof: int, out=None):
    """Receptance with the describing function at one DOF, eq (13), vectorised over (A, F).

        H_nl = H − N H e eᵀ H / (1 + N eᵀ H e)  =  (H⁻¹ + N e eᵀ)⁻¹

    Parameters
    ----------
    H : (F, n, n) complex, underlying linear receptance in m/N
    N : (A, F) or (A, 1) or (A,) complex, describing function in N/m (broadcast against F)
    dof : index (from 0) of the nonlinear DOF
    out : optional (A, F, n, n) complex array to write the result into (no temporaries of the
        output's size: the update is formed in ``out`` and subtracted from H in place)

    Returns
    -------
    H_nl : (A, F, n, n) complex, receptance in m/N
    """
    H = np.asarray(H, dtype=complex)
    N = np.asarray(N, dtype=complex)
    if N.ndim == 1:
        N = N[:, None]
    column = H[:, :, dof]                      # (F, n)  H e
    row = H[:, dof, :]                         # (F, n)  eᵀ H
    gain = N / (1.0 + N * H[None, :, dof, dof])  # (A, F)
    outer = column[:, :, None] * row[:, None, :]   # (F, n, n)
    if out is None:
        out = np.empty((gain.shape[0], H.shape[0]) + H.shape[1:], dtype=complex)
    np.multiply(gain[:, :, None, None], outer[None], out=out)
    return np.subtract(H[None], out, out=out)


#: bytes of one block of amplitudes of a streamed sweep (:func:`nonlinear_receptance_blocks`)
BLOCK_BYTES = 1 << 26


def nonlinear_receptance_blocks(model, freq, nonlinearity: GapDescribingFunction, amplitudes,
                                max_bytes: int | None = None):
    """:func:`nonlinear_receptance` in blocks of amplitudes, for a sweep streamed to its file.

    Yields (slice of the amplitudes, H_nl block (a, F, n, n)); each block at most ``max_bytes``
    (64 MiB; one amplitude per block when one alone is larger), computed into one of two reused
    buffers in turn — so that a sweep of any size needs two blocks and the model receptance in
    memory, and one block can be written while the next is computed (:class:`recepfl.store.Blocks`
    with ``buffers=2``). A block is overwritten by the one after next: write it out before then.
    """
    freq = np.asarray(freq, dtype=float)
    X = check_amplitudes(amplitudes)
    H = model.receptance(freq)
    if not 0 <= nonlinearity.index < H.shape[1]:
        raise DataError(f"the nonlinear DOF {nonlinearity.label} (index {nonlinearity.index}) is outside the "
                        f"model's {H.shape[1]} DOFs")
    per_amplitude = H.size * 16
    block = max(1, min(X.size, (max_bytes or BLOCK_BYTES) // max(per_amplitude, 1)))
    buffers = [np.empty((block,) + H.shape, dtype=complex) for _ in range(min(2, -(-X.size // block)))]
    omega = 2 * np.pi * freq[None, :]
    for count, start in enumerate(range(0, X.size, block)):
        part = slice(start, min(start + block, X.size))
        a = part.stop - part.start
        N = nonlinearity.describing_function(X[part, None], omega)
        yield part, sherman_morrison_update(H, N, nonlinearity.index, out=buffers[count % len(buffers)][:a])


def default_amplitudes(gap: float, count: int = 200) -> np.ndarray:
    """Default amplitude grid (A,) in m: resolves the change just above the gap.

    N_K grows like (X − g)^{3/2} and h like (X − g)² just above g, so the grid is dense there:
    5 % of the points from 0.2 g up to g, 65 % from g to 4 g clustered quadratically at g, and
    the rest geometric from 4 g to 20 g.
    """
    below = max(count // 20, 2)
    near = int(round(0.65 * count))
    far = count - below - near
    t = np.linspace(0.0, 1.0, near + 1)[1:]
    grid = np.concatenate([
        np.linspace(0.2, 1.0, below),
        1.0 + 3.0 * t**2,
        np.geomspace(4.0, 20.0, far + 1)[1:],
    ])
    return gap * grid


def check_amplitudes(amplitudes, where: str = "amplitudes") -> np.ndarray:
    """(A,) float array of amplitudes; a DataError for an empty grid, NaN, ∞ or negative values."""
    try:
        X = np.atleast_1d(np.asarray(amplitudes, dtype=float))
    except (TypeError, ValueError):
        raise DataError(f"{where}: not a list of numbers") from None
    if X.ndim != 1 or X.size == 0:
        raise DataError(f"{where}: need a non-empty list of amplitudes")
    if not np.all(np.isfinite(X)):
        raise DataError(f"{where}: amplitudes must be finite numbers (found NaN or infinity)")
    if np.any(X < 0):
        raise DataError(f"{where}: amplitudes must not be negative (smallest {X.min():g} m)")
    return X


def nonlinear_receptance(model, freq, nonlinearity: GapDescribingFunction, amplitudes):
    """The amplitude-dependent receptances H_nl(X, iω) of eqs (11)–(13) from a modal model.

    Parameters
    ----------
    model : :class:`recepfl.modal.ModalModel` (eq 2)
    freq : (F,) Hz
    nonlinearity : the describing function, with its ``index`` (position) inside ``model``
    amplitudes : (A,) m

    Returns
    -------
    H_nl : (A, F, n, n) complex, receptance in m/N, filled block by block
    (:func:`nonlinear_receptance_blocks`): the output and one block at most in memory.
    """
    X = check_amplitudes(amplitudes)
    out = None
    for part, block in nonlinear_receptance_blocks(model, freq, nonlinearity, X):
        if out is None:
            out = np.empty((X.size,) + block.shape[1:], dtype=complex)
        out[part] = block
    return out


def nonlinearity_from_settings(table=None, *, dof=None, gap=None, k2=None, eps=None, n=None, dofs=None,
                               where="the nonlinearity") -> GapDescribingFunction:
    """The describing function from a ``[nonlinearity]`` TOML table and explicit overrides.

    ``table`` holds ``dof`` (a DOF label, as in ``/modal/dofs``), ``gap`` (or equal
    ``gap_left``/``gap_right``), ``k2``, ``eps`` as in ``pipelines/gap_rig.toml``; a keyword that
    is not None replaces the table's value. ``dofs`` are the labels of the model's DOFs in array
    order (default 1..``n``); the result's ``index`` is the position of ``dof`` among them.
    Every value must be a number of the right kind (a string or a boolean is refused).
    """
    table = dict(table or {})
    if gap is None and "gap" not in table and ("gap_left" in table or "gap_right" in table):
        left, right = table.get("gap_left"), table.get("gap_right")
        if left is None or right is None or not np.isclose(float(left), float(right), rtol=1e-12):
            raise ConfigError(f"{where}: the describing function needs a symmetric gap "
                              f"(gap_left = {left}, gap_right = {right})")
        table["gap"] = left
    values = {"dof": dof, "gap": gap, "k2": k2, "eps": eps}
    for key in values:
        if values[key] is None:
            values[key] = table.get(key)
    if values["eps"] is None:
        values["eps"] = 0.0
    missing = [key for key in ("dof", "gap", "k2") if values[key] is None]
    if missing:
        raise ConfigError(f"{where}: no {', '.join(missing)} for the nonlinearity "
                          f"(give --config FILE with a [nonlinearity] table, or --nl-dof, --gap, --k2)")
    number = values["dof"]
    if isinstance(number, (bool, np.bool_)) or not isinstance(number, (int, np.integer)):
        if not (isinstance(number, (float, np.floating)) and float(number).is_integer()):
            raise ConfigError(f"{where}: dof = {number!r} is not a DOF number (a whole number, e.g. dof = 3)")
    number = int(number)
    numbers = {}
    for key in ("gap", "k2", "eps"):
        value = values[key]
        if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
            raise ConfigError(f"{where}: {key} = {value!r} is not a number")
        numbers[key] = float(value)
    if dofs is None and n is not None:
        dofs = np.arange(1, n + 1)
    index = number - 1
    if dofs is not None:
        from .dofs import index_of

        try:
            index = int(index_of(number, dofs, "nonlinear DOF")[0])
        except DataError as exc:
            raise ConfigError(f"{where}: {exc}") from None
    try:
        return GapDescribingFunction(numbers["gap"], numbers["k2"], numbers["eps"], index, label=number)
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}") from None
