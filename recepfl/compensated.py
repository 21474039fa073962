"""Compensated design: the receptance method with the loop as built in the characteristic equation.

The paper's law (eqs 22–25, :func:`recepfl.control.design_controller`) cancels the measured
dynamic stiffness of the actuated row and assigns μ in *continuous* time. The loop that runs it
is sampled (zero-order hold on the force, backward-difference velocities), may filter the
velocities (the experiment's 21 Hz Butterworth), may delay the command and drives the
structure through a force-controlled shaker: its poles are not where the law assigned them.

This module keeps the paper's coupling terms (k_1j x_j + c_1j v_j, j ≠ 1, from the measured
dynamic stiffness) and solves for the two gains that act on the actuated DOF — the
displacement gain g_x = Kx[a] and the velocity gain g_v = Kv[a] — so that the assigned pole
pair μ, μ* is a root of the characteristic equation of the *sampled* loop. This is the
receptance method of Ram and Mottershead with sampled receptances: for one actuated input the
loop closes as f = Q(z) K P(z) H_d(z) b f, so, by the matrix-determinant lemma,

    det(zI − A_cl) = det(zI − A_ol) · (1 − K g(z)),   g(z) = Q(z) P(z) H_d(z) b  (2n,)

with H_d(z) the plant's receptance seen through a zero-order hold and sampled, P(z) the
measurement chain (displacements and filtered backward differences), Q(z) the command chain
(delay, command filter, shaker inner loop) and K = [Kx Kv]. The condition 1 − K g(z*) = 0 at
z* = e^{μ dt} is *linear* in the gains: one complex equation, two real unknowns,

    g_x Re g_a + g_v Re g_{n+a} = Re r,   g_x Im g_a + g_v Im g_{n+a} = Im r,
    r = 1 − Σ_{i ∉ {a, n+a}} K_i g_i(z*),

(for ζ > 1 the two real poles give two real equations). The plant model is what the
controller may know: the measured modal model (poles and residues of eq 2) or the
dynamic-stiffness fit m s² + c s + k — never the rig's M, C, K. The other closed-loop poles
(the internal, zero-dynamics modes; filter, delay and shaker states) are not assigned: they are
computed on the same model and reported with the stability margin −max Re s. A case whose other
poles are unstable, or whose 2 × 2 system is singular (μ not reachable from the actuated DOF),
is named before any simulation.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import scipy.linalg

from . import control
from .control import Controller, LoopConfig
from .errors import ConfigError, DataError
from .modal import ModalModel

DESIGNS = ("paper", "compensated")

#: 2 × 2 systems worse conditioned than this cannot place μ: the pole is not reachable
_CONDITION_LIMIT = 1e12


class UnreachableError(ConfigError):
    """The assigned pole cannot be placed from the actuated DOF in this loop."""


@dataclass(frozen=True)
class PlantModel:
    """The controller's own plant model for the actuated inputs, real continuous state space.

    ẏ = A y + B f (f: forces at the actuated DOFs, (na,)), x = C y (all n displacements).

    Attributes
    ----------
    A : (N, N), B : (N, na), C : (n, N)
    source : "modal model" or "dynamic stiffness"
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    source: str

    def discrete(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """(Φ, Γ): exact zero-order-hold discretisation over one sample, y_{k+1} = Φ y_k + Γ f_k."""
        N, na = self.B.shape
        big = np.zeros((N + na, N + na))
        big[:N, :N] = self.A
        big[:N, N:] = self.B
        E = scipy.linalg.expm(big * dt)
        return E[:N, :N], E[:N, N:]


#: an upper residual (feed-through) at most this fraction of the modes' static compliance on the
#: actuated columns is left out of the plant model (8e-10 m/N, 2·10⁻⁶ of it, on a fit of the
#: sample test at its automatic band, whose residual terms are on by default)
UPPER_NEGLIGIBLE = 1e-3


def _check_upper_negligible(model, actuated) -> None:
    """Refuse an upper residual that is not negligible (:data:`UPPER_NEGLIGIBLE`): sampled, a
    direct feed-through is not a causal plant."""
    poles = np.asarray(model.poles, complex)
    R = np.asarray(model.residues, complex)[:, :, actuated]
    static = np.abs(np.sum(2 * (-R / poles[:, None, None]).real, axis=0)).max()     # |H(0)| of the modes
    upper = np.abs(np.asarray(model.upper)[:, actuated]).max()
    if not upper <= UPPER_NEGLIGIBLE * static:
        raise DataError(f"the modal model has an upper residual (a direct feed-through, {upper:.3g} m/N, "
                        f"{upper / static:.2g} of the modes' static compliance) that no sampled plant can hold: "
                        "refit with --no-residuals (or a --band that holds every mode)")


def plant_model(model, actuated) -> PlantModel:
    """The plant as the controller knows it: from a :class:`~recepfl.modal.ModalModel` or a
    dynamic-stiffness estimate ``(m, c, k)``.

    Modal model (eq 2): each mode λ = σ + iω with residue column r = R[:, a] is the state
    q̇ = λ q + f, x = r q + r* q*, written in real form (Re q, Im q); a lower residual L/s²
    adds a double integrator. An upper residual (a constant, direct feed-through) is left out
    when negligible (:data:`UPPER_NEGLIGIBLE`), refused otherwise: sampled, it is not a causal plant. Dynamic stiffness: y = [x, ẋ], m ẍ + c ẋ + k x = B f.

    Parameters
    ----------
    model : ModalModel or (m, c, k) each (n, n)
    actuated : (na,) int, actuated DOFs from 0
    """
    actuated = np.atleast_1d(np.asarray(actuated, dtype=int))
    if isinstance(model, ModalModel):
        if model.upper is not None and np.any(np.asarray(model.upper) != 0):
            _check_upper_negligible(model, actuated)
        poles = np.asarray(model.poles, complex)
        R = np.asarray(model.residues, complex)[:, :, actuated]          # (P, n, na)
        if not (np.all(np.isfinite(poles)) and np.all(np.isfinite(R))) or np.any(poles.real >= 0):
            raise DataError("the modal model has non-finite or unstable poles; it cannot be a plant model")
        P, n, na = R.shape
        A = np.zeros((2 * P, 2 * P))
        B = np.zeros((2 * P, na))
        C = np.zeros((n, 2 * P))
        for j, lam in enumerate(poles):
            i = 2 * j
            A[i:i + 2, i:i + 2] = [[lam.real, -lam.imag], [lam.imag, lam.real]]
        # one modal state per mode and input: the residue column r of input a
        A = np.kron(np.eye(na), A)
        B = np.kron(np.eye(na), np.tile([[1.0], [0.0]], (P, 1)))
        C = np.hstack([np.column_stack([2 * R[j, :, q].real if h == 0 else -2 * R[j, :, q].imag
                                        for j in range(P) for h in (0, 1)]) for q in range(na)])
        if model.lower is not None and np.any(np.asarray(model.lower) != 0):
            L = np.asarray(model.lower).real[:, actuated]                 # (n, na)
            A = scipy.linalg.block_diag(A, np.kron(np.eye(na), [[0.0, 1.0], [0.0, 0.0]]))
            B = np.vstack([B, np.kron(np.eye(na), [[0.0], [1.0]])])
            C = np.hstack([C, np.column_stack([L[:, q] if h == 0 else np.zeros(n)
                                               for q in range(na) for h in (0, 1)])])
        return PlantModel(A, B, C, "modal model")
    m, c, k = (np.asarray(a, dtype=float) for a in model)
    if not all(np.all(np.isfinite(a)) for a in (m, c, k)):
        raise DataError("the dynamic-stiffness estimate is not finite on every DOF: design from the modal model")
    A, Bf = control.plant_state_space(m, c, k)
    n = m.shape[0]
    return PlantModel(A, Bf[:, actuated], np.hstack([np.eye(n), np.zeros((n, n))]), "dynamic stiffness")


def _transfer(block, z) -> np.ndarray:
    """C (zI − A)⁻¹ B + D of a state-space block at one complex point."""
    A, B, C, D = block
    if A.shape[0] == 0:
        return np.asarray(D, dtype=complex)
    return C @ np.linalg.solve(z * np.eye(A.shape[0]) - A, B) + D


def _pre_chain(controller: Controller, loop: LoopConfig):
    blk = control.loop_blocks(controller, loop)
    return (blk.Ap, blk.Bp, blk.Cp, blk.Dp)


def _post_chain(controller: Controller, loop: LoopConfig):
    blk = control.loop_blocks(controller, loop)
    return control.series_block((blk.Aq, blk.Bq, blk.Cq, blk.Dq), (blk.As, blk.Bs, blk.Cs, blk.Ds))


def loop_receptance(plant: PlantModel, controller: Controller, loop: LoopConfig, z) -> np.ndarray:
    """g(z) (2n,) complex: from the command of the (single) actuated input, around the loop as
    built, to the signals [x̂, v̂] the law multiplies (module docstring). ``z`` is the discrete
    variable (sampled loop) or s (continuous loop, where P = [I; sI] and Q = 1)."""
    if loop.continuous:
        H = plant.C @ np.linalg.solve(z * np.eye(plant.A.shape[0]) - plant.A, plant.B)   # (n, 1)
        return np.concatenate([H[:, 0], z * H[:, 0]])
    Phi, Gam = plant.discrete(loop.dt)
    Hd = plant.C @ np.linalg.solve(z * np.eye(Phi.shape[0]) - Phi, Gam)                 # (n, 1)
    P = _transfer(_pre_chain(controller, loop), z)                                       # (2n, n)
    Q = _transfer(_post_chain(controller, loop), z)                                      # (1, 1)
    return (P @ Hd)[:, 0] * Q[0, 0]


def predict_on_model(plant: PlantModel, controller: Controller, loop: LoopConfig) -> tuple[np.ndarray, float]:
    """(poles (P,) complex rad/s with Im ≥ 0, margin −max Re s in 1/s) of the loop as built closed
    around the controller's plant model (gaps open)."""
    if loop.continuous:
        K = np.hstack([controller.Kx, controller.Kv])                   # (na, 2n)
        out = np.vstack([plant.C, plant.C @ plant.A])                     # [x; ẋ] from y
        Acl = plant.A + plant.B @ K @ out
    else:
        Phi, Gam = plant.discrete(loop.dt)
        Acl = control.sampled_closed_loop(Phi, Gam, np.eye(Gam.shape[1]), control.loop_blocks(controller, loop),
                                          Cy=plant.C)
    s, _, _ = control.poles_of(Acl, loop)
    margin = float(-np.max(s.real)) if s.size else float("inf")
    return s, margin


def with_prediction(controller: Controller, plant: PlantModel, loop: LoopConfig, design: str | None = None) -> Controller:
    """The controller with ``loop``, ``predicted_poles`` and ``margin`` filled in (on ``plant``)."""
    poles, margin = predict_on_model(plant, controller, loop)
    return replace(controller, loop=loop, predicted_poles=poles, margin=margin,
                   design=design or controller.design)


def _targets(fn: float, zeta: float, loop: LoopConfig) -> list[complex]:
    """The points where 1 − K g = 0 must hold: z* = e^{μ dt} (or s = μ) for the complex pair,
    both real poles for ζ > 1 (ζ = 1 exactly: the two poles a hair apart)."""
    omega = 2 * np.pi * fn
    if zeta < 1:
        mus = [complex(-zeta * omega, omega * np.sqrt(1 - zeta**2))]
    else:
        root = omega * np.sqrt(max(zeta**2 - 1, 1e-12))
        mus = [complex(-zeta * omega + root), complex(-zeta * omega - root)]
    return [mu if loop.continuous else complex(np.exp(mu * loop.dt)) for mu in mus]


def design_compensated(model, actuated, fn, zeta, loop: LoopConfig, stiffness=None,
                       nonlinearity=None) -> Controller:
    """Gains that put the assigned pole exactly at μ in the loop as built (module docstring).

    Parameters
    ----------
    model : ModalModel or (m, c, k) — the plant as measured (:func:`plant_model`)
    actuated : the actuated DOF, from 0 (one DOF: the sampled characteristic equation is linear
        in its two gains only for a single input)
    fn, zeta : assigned natural frequency (Hz, > 0) and damping ratio (≥ 0)
    loop : the loop as built (rate, filter, delay, actuator; a continuous loop gives the paper's
        gains up to round-off)
    stiffness : (m, c, k) dynamic-stiffness fit for the coupling terms and the fitted mass
        (default: ``model`` when it is one)
    nonlinearity : known nonlinear force law, cancelled when it sits on the actuated DOF

    Returns
    -------
    Controller with design "compensated", loop, predicted_poles and margin (on ``model``)

    Raises
    ------
    ConfigError : more than one actuated DOF, bad f_n or ζ; UnreachableError : μ cannot be placed
    """
    actuated = np.atleast_1d(np.asarray(actuated, dtype=int))
    if actuated.size != 1:
        raise ConfigError(f"the compensated design takes one actuated DOF, got DOFs {(actuated + 1).tolist()} "
                          "(use the paper's design for several)")
    if stiffness is None:
        if isinstance(model, ModalModel):
            raise ConfigError("the compensated design needs the dynamic-stiffness fit (m, c, k) for the coupling terms")
        stiffness = model
    fn_ = float(np.atleast_1d(fn)[0])
    zeta_ = float(np.atleast_1d(zeta)[0])
    paper = control.design_controller(*stiffness, actuated, fn_, zeta_, nonlinearity)   # eqs 22–25
    plant = plant_model(model, actuated)
    a = int(actuated[0])
    n = paper.n
    K = np.concatenate([paper.Kx[0], paper.Kv[0]])
    free = np.array([a, n + a])
    rows, rhs = [], []
    for z in _targets(fn_, zeta_, loop):
        g = loop_receptance(plant, paper, loop, z)
        rest = 1.0 - (K @ g - K[free] @ g[free])
        if abs(z.imag) > 0:
            rows += [g[free].real, g[free].imag]
            rhs += [rest.real, rest.imag]
        else:
            rows.append(g[free].real)
            rhs.append(rest.real)
    M = np.array(rows)
    if not np.all(np.isfinite(M)) or np.linalg.cond(M) > _CONDITION_LIMIT:
        raise UnreachableError(f"f_n = {fn_:g} Hz, ζ = {zeta_:g}: the assigned pole cannot be placed from DOF "
                               f"{a + 1} in this loop (the sampled characteristic equation is singular there)")
    gx, gv = np.linalg.solve(M, np.array(rhs))
    Kx = paper.Kx.copy()
    Kv = paper.Kv.copy()
    Kx[0, a], Kv[0, a] = gx, gv
    ctl = replace(paper, Kx=Kx, Kv=Kv, design="compensated")
    return with_prediction(ctl, plant, loop)


def design_for_loop(kind: str, stiffness, model, actuated, fn, zeta, loop: LoopConfig,
                    nonlinearity=None) -> Controller:
    """The controller of design ``kind`` ("paper" or "compensated") for ``loop``, with its
    prediction on the controller's own plant model (``model``: ModalModel or (m, c, k))."""
    if kind not in DESIGNS:
        raise ConfigError(f"the design must be one of {', '.join(DESIGNS)}, got {kind!r}")
    if kind == "compensated":
        return design_compensated(model, actuated, fn, zeta, loop, stiffness=stiffness, nonlinearity=nonlinearity)
    paper = control.design_controller(*stiffness, actuated, fn, zeta, nonlinearity)
    if np.atleast_1d(actuated).size != 1 and isinstance(model, ModalModel):
        return replace(paper, loop=loop)
    return with_prediction(paper, plant_model(model, actuated), loop)


def assigned_error(controller: Controller) -> tuple[float, float]:
    """Relative errors (f_n, ζ) of the predicted pole nearest μ against the assignment (on the
    controller's model; NaN when not predicted)."""
    if controller.predicted_poles.size == 0:
        return float("nan"), float("nan")
    from .modal import natural_frequency_damping

    mu = controller.poles[0]
    nearest = controller.predicted_poles[np.argmin(np.abs(controller.predicted_poles - mu))]
    fn, zeta = natural_frequency_damping(nearest)
    return float(fn / controller.fn[0] - 1), float(zeta / controller.zeta[0] - 1) if controller.zeta[0] > 0 else float("nan")


__all__ = ["DESIGNS", "PlantModel", "UnreachableError", "assigned_error", "design_compensated",
           "design_for_loop", "loop_receptance", "plant_model", "predict_on_model", "with_prediction"]
