"""The control law of eqs (22)–(25): the pole-placement gains, the assigned poles and the
:class:`Controller` designed from a dynamic-stiffness fit (package docstring)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from ..errors import ConfigError, ContractError, DataError

if TYPE_CHECKING:
    from .loop import LoopConfig


def pole_assignment_gains(fn, zeta) -> tuple[np.ndarray, np.ndarray]:
    """Gains f̄, ḡ of eq (25) for the assigned poles μ = −ζω + iω√(1−ζ²), ω = 2π f_n.

    f̄ = −(μ + μ*) = 2ζω and ḡ = μ μ* = ω² (written in this form they also hold for ζ ≥ 1,
    where the pair of eq (24) becomes two real poles).

    Parameters
    ----------
    fn : (na,) Hz, assigned natural frequencies (> 0)
    zeta : (na,) assigned damping ratios (≥ 0)

    Returns
    -------
    fbar : (na,) 1/s, gbar : (na,) 1/s²
    """
    fn = np.atleast_1d(np.asarray(fn, dtype=float))
    zeta = np.atleast_1d(np.asarray(zeta, dtype=float))
    if not np.all(np.isfinite(fn)) or np.any(fn <= 0):
        raise ConfigError(f"the assigned natural frequency must be > 0 Hz, got {fn.tolist()}")
    if not np.all(np.isfinite(zeta)) or np.any(zeta < 0):
        raise ConfigError(f"the assigned damping ratio must be ≥ 0, got {zeta.tolist()}")
    omega = 2 * np.pi * fn
    return 2 * zeta * omega, omega**2


def assigned_poles(fn, zeta) -> np.ndarray:
    """μ_k of eq (24) with Im ≥ 0 (for ζ ≥ 1 the slower real pole)."""
    fn = np.atleast_1d(np.asarray(fn, dtype=float))
    zeta = np.atleast_1d(np.asarray(zeta, dtype=float))
    omega = 2 * np.pi * fn
    return -zeta * omega + omega * np.sqrt(np.asarray(zeta**2 - 1, dtype=complex))


def assigned_reference(fn, zeta) -> tuple[np.ndarray, np.ndarray]:
    """(f, ζ) that a pole of the loop is compared with: |μ|/2π and ζ of the assigned pole μ of
    eq (24) — f_n and ζ for ζ < 1; for ζ ≥ 1 the slower real pole, |μ| = ω(ζ − √(ζ² − 1)), ζ = 1."""
    zeta = np.asarray(zeta, dtype=float)
    return np.abs(assigned_poles(fn, zeta)) / (2 * np.pi), np.minimum(zeta, 1.0)


@dataclass(frozen=True)
class Controller:
    """Gains of the control law and what a target needs to run it (stable fields: exported).

    u = Kx x + Kv v (+ f_nl at ``cancel_row``), the rows of u belong to the actuated DOFs;
    x are the measured displacements and v the velocities as the loop forms them (backward
    differences of x, filtered when ``loop`` says so), both sampled at ``loop.rate``.

    Attributes
    ----------
    actuated : (na,) int, actuated DOFs, from 0 (DOF label − 1 on the reference rig)
    Kx : (na, n) N/m, displacement gains. Paper's design: k_A: − m_AA G on the actuated
        columns; compensated design: the actuated entry solved from the sampled
        characteristic equation, the coupling entries k_1j kept
    Kv : (na, n) N s/m, velocity gains (paper: c_A: − m_AA F on the actuated columns)
    mass : (na, na) kg, fitted m_AA
    fn, zeta : (na,) assigned natural frequency (Hz) and damping ratio
    cancel_row : row of u that cancels the known nonlinear force, or −1
    nonlinearity : the known nonlinear force law (a :class:`~recepfl.rig.GapNonlinearity`) or None
    design : "paper" (eqs 22–25, continuous-time cancellation) or "compensated"
        (:func:`recepfl.compensated.design_compensated`: the loop's blocks in the sampled
        characteristic equation)
    loop : the :class:`LoopConfig` the gains are meant for (rate, filter, delay, actuator), or
        None when no loop was given (a continuous-time design)
    predicted_poles : (P,) complex rad/s, Im ≥ 0, every closed-loop pole (gaps open) of the
        loop closed around the *controller's own* plant model (measured receptances, never the
        rig's M, C, K), s = ln z / dt; empty when not predicted
    margin : 1/s, stability margin −max Re s over ``predicted_poles`` (the decay rate of the
        slowest pole; > 0 stable, ≤ 0 unstable); NaN when not predicted
    """

    actuated: np.ndarray
    Kx: np.ndarray
    Kv: np.ndarray
    mass: np.ndarray
    fn: np.ndarray
    zeta: np.ndarray
    cancel_row: int = -1
    nonlinearity: object | None = None
    design: str = "paper"
    loop: "LoopConfig | None" = None
    predicted_poles: np.ndarray = field(default_factory=lambda: np.zeros(0, complex))
    margin: float = float("nan")

    @property
    def n(self) -> int:
        return self.Kx.shape[1]

    @property
    def rate(self) -> float:
        """Controller sampling rate, Hz (``inf`` for a continuous loop, NaN without a loop)."""
        if self.loop is None:
            return float("nan")
        return float("inf") if self.loop.continuous else float(self.loop.rate)

    @property
    def stable_predicted(self) -> bool | None:
        """Stable on the controller's own model (None when not predicted)."""
        return None if not np.isfinite(self.margin) else bool(self.margin > 0)

    @property
    def poles(self) -> np.ndarray:
        """Assigned poles μ_k (rad/s)."""
        return assigned_poles(self.fn, self.zeta)

    def input_matrix(self) -> np.ndarray:
        """B (n, na): unit force at each actuated DOF."""
        B = np.zeros((self.n, self.actuated.size))
        B[self.actuated, np.arange(self.actuated.size)] = 1.0
        return B

    def feedback_matrices(self) -> tuple[np.ndarray, np.ndarray]:
        """(Gx, Gv) (n, n): the force vector B u = Gx q + Gv q̇ of the linear part of the law."""
        B = self.input_matrix()
        return B @ self.Kx, B @ self.Kv


def design_controller(m, c, k, actuated, fn, zeta, nonlinearity=None) -> Controller:
    """The controller of eqs (22)–(25) from a dynamic-stiffness fit (module docstring).

    Parameters
    ----------
    m, c, k : (n, n) fitted dynamic stiffness Z(s) ≈ m s² + c s + k (only the actuated rows are used)
    actuated : actuated DOFs, from 0
    fn, zeta : assigned natural frequency (Hz) and damping ratio, scalars or (na,)
    nonlinearity : known nonlinear force law with a ``dof`` (from 1); cancelled by u when that
        DOF is actuated
    """
    actuated = np.atleast_1d(np.asarray(actuated, dtype=int))
    m = np.asarray(m, dtype=float)
    c = np.asarray(c, dtype=float)
    k = np.asarray(k, dtype=float)
    na = actuated.size
    fn = np.broadcast_to(np.asarray(fn, dtype=float), (na,)).copy()
    zeta = np.broadcast_to(np.asarray(zeta, dtype=float), (na,)).copy()
    fbar, gbar = pole_assignment_gains(fn, zeta)  # eq (25)
    rows = [m[actuated], c[actuated], k[actuated]]
    if not all(np.all(np.isfinite(r)) for r in rows):
        raise DataError("the dynamic-stiffness fit has no finite values on the actuated rows "
                        f"(DOFs {(actuated + 1).tolist()})")
    mass = m[np.ix_(actuated, actuated)]
    if np.any(np.diag(mass) <= 0):
        raise DataError(f"the fitted mass of the actuated DOFs is not positive: {np.diag(mass).tolist()}")
    Kx = k[actuated].copy()
    Kv = c[actuated].copy()
    Kx[:, actuated] -= mass @ np.diag(gbar)  # − m_AA G x_A
    Kv[:, actuated] -= mass @ np.diag(fbar)  # − m_AA F ẋ_A
    cancel_row = -1
    if nonlinearity is not None and (nonlinearity.dof - 1) in actuated.tolist():
        cancel_row = int(np.flatnonzero(actuated == nonlinearity.dof - 1)[0])
    return Controller(actuated, Kx, Kv, mass, fn, zeta, cancel_row, nonlinearity)


def dynamic_stiffness_from_stored(stored, n: int | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(m, c, k) (n, n) of ``/modal/dynamic_stiffness`` of a read modal.h5, with a clear error if absent."""
    where = getattr(stored, "path", "controller file")
    missing = [name for name in "mck" if f"modal/dynamic_stiffness/{name}" not in stored]
    if missing:
        raise ContractError(
            f"{where}: no dynamic-stiffness fit (/modal/dynamic_stiffness/{{m,c,k}}); "
            "the controller gains come from it — refit with a recepfl fit that writes it")
    m, c, k = (np.asarray(stored[f"modal/dynamic_stiffness/{name}"], dtype=float) for name in "mck")
    dofs = np.asarray(stored["modal/dofs"]).astype(int)
    if n is not None and (m.shape != (n, n) or not np.array_equal(dofs, np.arange(1, n + 1))):
        raise DataError(f"{where}: the modal model covers DOFs {dofs.tolist()}, the rig has DOFs 1..{n}")
    return m, c, k
