"""The receptance-based feedback-linearising controller, eqs (22)–(25), and its sampled-data analysis.

Control law (DESIGN.md point 7)
-------------------------------
Sign convention: M ẍ + C ẋ + K x + f_nl = f_ext + B u, with the actuated DOFs (index set A,
collocated with the measured outputs, so T = I in eqs 17–20) and the others U.
The controller never sees M, C, K: it uses the dynamic-stiffness fit of the actuated rows of
the *measured* receptance, Z(s) = H(s)⁻¹ ≈ m s² + c s + k per entry (Fig. 6,
``/modal/dynamic_stiffness/{m,c,k}`` of modal.h5).

Eq (22) in the mass-normalised displacement-and-velocity form. Eq (22) reads
u = B₁⁻¹[ũ + (H̃⁻¹)₁₁ z₁ + (H̃⁻¹)₁₂ z₂ − diag(s²) z₁]. With (H̃⁻¹)₁₁ ≈ m_AA s² + c_AA s + k_AA
and (H̃⁻¹)₁₂ ≈ c_AU s + k_AU (the off-diagonal masses of a lumped rig vanish, and the
experiment fed back displacements and velocities only), the acceleration terms are kept
out of u by scaling the artificial input with the fitted mass: ũ = m_AA ũ′, and the
s² z₁ of eq (22) multiplied by m_AA cancels m_AA s² z₁. What is left is

    u = c_A: ẋ + k_A: x − m_AA (F ẋ_A + G x_A)  (+ f_nl when the nonlinearity is on a DOF of A)

which turns the actuated rows into m_AA (s² + F s + G) z₁ = f_ext,A, i.e. eq (23) with the pole
placement of eq (24) ũ′ = −(F s + G) z₁ and, eq (25), F = diag(f̄_k), G = diag(ḡ_k),
f̄_k = −(μ_k + μ_k*) = 2ζ_kω_k, ḡ_k = μ_k μ_k* = ω_k². The closed-loop receptance of the
actuated DOF is then 1 / (m (s² + 2ζω s + ω²)): a single mode at the assigned f_n, ζ.

The loop as built (DESIGN.md point 8, Fig. 3)
---------------------------------------------
Displacements are sampled at ``rate`` (10 kHz), velocities are backward differences of them,
a Butterworth low-pass (21 Hz; order and place configurable) may filter the velocities, all
sensor signals or the command, a transport/computation delay of ``delay_samples`` samples
follows the control law, then the saturator (force limit) and the actuator: ideal (the
command is the force) or a shaker force-controlled by an inner PD loop (with feed-forward)
around a second-order shaker model. Each piece is a discrete linear block
(:class:`LoopBlocks`) used both by the simulation (:mod:`recepfl.closedloop`) and by the
sampled-data prediction :func:`predict`, which closes those blocks around the plant
discretised exactly (zero-order hold) at the controller rate with the gaps open.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import NamedTuple

import numpy as np
import scipy.linalg
import scipy.signal

from .errors import ConfigError, ContractError, DataError, UnstableError
from .modal import natural_frequency_damping

FILTER_KINDS = ("none", "butter")
FILTER_PLACES = ("velocity", "sensors", "command")
ACTUATORS = ("ideal", "shaker")


# ---------------------------------------------------------------------------------------------
# gains: eqs (22)–(25)
# ---------------------------------------------------------------------------------------------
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


# ---------------------------------------------------------------------------------------------
# the loop as built
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ShakerModel:
    """Force-controlled shaker (Fig. 3): inner PD loop with feed-forward around a shaker model.

    The shaker force f follows f̈ + 2ζ_a ω_a ḟ + ω_a² f = ω_a² g_a v(t) from the amplifier
    voltage v (held over each sample); the inner loop, sampled at the controller rate with the
    load-cell force f_k, sets v_k = u_k/g_a + k_p e_k + k_d (e_k − e_{k−1})/dt, e = u − f.
    The force on the structure over a sample is the mean of f over it (the armature does not
    feel the structure: a force source).
    """

    fn: float = 120.0      # Hz
    zeta: float = 0.3
    gain: float = 10.0     # N/V
    kp: float = 0.2        # V/N
    kd: float = 0.0        # V s/N
    feedforward: bool = True


@dataclass(frozen=True)
class LoopConfig:
    """How the loop is built ([loop] table of the rig file, CLI options override)."""

    rate: float = 10_000.0
    continuous: bool = False
    filter: str = "none"
    filter_order: int = 1
    filter_cutoff: float = 21.0
    filter_place: str = "velocity"
    delay_samples: int = 0
    force_limit: float | None = None
    actuator: str = "ideal"
    shaker: ShakerModel = field(default_factory=ShakerModel)

    @property
    def dt(self) -> float:
        return 1.0 / self.rate

    def validated(self, where: str = "loop") -> "LoopConfig":
        if not np.isfinite(self.rate) or self.rate <= 0:
            raise ConfigError(f"{where}: the controller rate must be a positive number of Hz, got {self.rate}")
        if self.filter not in FILTER_KINDS:
            raise ConfigError(f"{where}: filter must be one of {', '.join(FILTER_KINDS)}, got {self.filter!r}")
        if self.filter_place not in FILTER_PLACES:
            raise ConfigError(f"{where}: filter_place must be one of {', '.join(FILTER_PLACES)}, got {self.filter_place!r}")
        if self.actuator not in ACTUATORS:
            raise ConfigError(f"{where}: actuator must be one of {', '.join(ACTUATORS)}, got {self.actuator!r}")
        if self.filter == "butter" and not (0 < self.filter_cutoff < self.rate / 2):
            raise ConfigError(f"{where}: the filter cut-off {self.filter_cutoff} Hz must lie below half the rate")
        if self.filter_order < 1 or self.filter_order > 8:
            raise ConfigError(f"{where}: filter_order must be 1..8, got {self.filter_order}")
        if self.delay_samples < 0:
            raise ConfigError(f"{where}: delay_samples must be ≥ 0, got {self.delay_samples}")
        if self.force_limit is not None and not self.force_limit > 0:
            raise ConfigError(f"{where}: the force limit must be > 0 N, got {self.force_limit}")
        s = self.shaker
        if s.fn <= 0 or s.zeta <= 0 or s.gain <= 0:
            raise ConfigError(f"{where}: shaker_fn, shaker_zeta and shaker_gain must be > 0")
        return self


_LOOP_KEYS = {"rate": float, "filter": str, "filter_order": int, "filter_cutoff": float,
              "filter_place": str, "delay_samples": int, "force_limit": float, "actuator": str}
_SHAKER_KEYS = {"shaker_fn": "fn", "shaker_zeta": "zeta", "shaker_gain": "gain", "pd_kp": "kp",
                "pd_kd": "kd", "feedforward": "feedforward"}


def loop_from_table(table: dict, where: str = "[loop]", **overrides) -> LoopConfig:
    """A :class:`LoopConfig` from the rig file's [loop] table; ``overrides`` (not None) win."""
    values = {}
    shaker = {}
    for key, value in table.items():
        try:
            if key in _LOOP_KEYS:
                values[key] = _LOOP_KEYS[key](value) if value is not None else None
            elif key in _SHAKER_KEYS:
                shaker[_SHAKER_KEYS[key]] = bool(value) if key == "feedforward" else float(value)
            else:
                raise ConfigError(f"{where}: unknown key {key!r} in [loop]")
        except (TypeError, ValueError):
            raise ConfigError(f"{where}: [loop] {key} = {value!r} is not valid") from None
    values.update({k: v for k, v in overrides.items() if v is not None})
    if values.get("force_limit") == 0:  # 0 = none, in the table and as an override (--force-limit 0)
        values["force_limit"] = None
    return LoopConfig(**values, shaker=ShakerModel(**shaker)).validated(where)


class LoopBlocks(NamedTuple):
    """The discrete linear blocks of the loop (state-space A, B, C, D each), one sample per step.

    pre : n measured displacements → 2n signals [x̂, v̂] (differentiation, sensor/velocity filter)
    law : (na, 2n) matrix [Kx Kv] acting on [x̂, v̂]
    post : na → na, command filter and delay
    act : na → na, actuator (command → mean force over the sample)
    """

    Ap: np.ndarray
    Bp: np.ndarray
    Cp: np.ndarray
    Dp: np.ndarray
    law: np.ndarray
    Aq: np.ndarray
    Bq: np.ndarray
    Cq: np.ndarray
    Dq: np.ndarray
    As: np.ndarray
    Bs: np.ndarray
    Cs: np.ndarray
    Ds: np.ndarray


def _empty(nin: int, nout: int):
    return (np.zeros((0, 0)), np.zeros((0, nin)), np.zeros((nout, 0)), np.zeros((nout, nin)))


def _series(first, second):
    """Discrete state space ``second ∘ first``: y = G2(G1(u)), state [x1, x2]."""
    A1, B1, C1, D1 = first
    A2, B2, C2, D2 = second
    n1, n2 = A1.shape[0], A2.shape[0]
    A = np.block([[A1, np.zeros((n1, n2))], [B2 @ C1, A2]]) if n1 + n2 else np.zeros((0, 0))
    B = np.vstack([B1, B2 @ D1])
    C = np.hstack([D2 @ C1, C2])
    D = D2 @ D1
    return A, B, C, D


def _diagonal(block, copies: int):
    """``copies`` independent channels of a SISO block."""
    A, B, C, D = (np.asarray(a, dtype=float) for a in block)
    eye = np.eye(copies)
    return np.kron(eye, A), np.kron(eye, B), np.kron(eye, C), np.kron(eye, D)


def butterworth_block(loop: LoopConfig):
    """The discrete Butterworth low-pass (bilinear, at the controller rate) as SISO (A, B, C, D).

    tf2ss of z-domain coefficients gives the discrete state space (z⁻¹ is one sample).
    """
    sos = scipy.signal.butter(loop.filter_order, loop.filter_cutoff, btype="low", output="sos", fs=loop.rate)
    block = _empty_gain(1)
    for section in sos:  # cascade of second-order sections: well conditioned near z = 1
        A, B, C, D = scipy.signal.tf2ss(section[:3], section[3:])
        block = _series(block, (A, B, C, D))
    return block


def shaker_block(loop: LoopConfig):
    """Inner PD force loop + shaker (:class:`ShakerModel`), discretised exactly (ZOH voltage).

    Input the commanded force u_k, output the mean shaker force over sample k; state
    [f, ḟ, e_{k−1}]. The continuous shaker ż = A z + b v is discretised with
    Φ = e^{A dt}, Γ = ∫e^{Aτ}dτ b, and the sample mean of f uses ∫₀^dt e^{Aτ}dτ and
    ∫₀^dt (dt − τ) e^{Aτ}dτ from one block exponential.
    """
    s = loop.shaker
    dt = loop.dt
    wa = 2 * np.pi * s.fn
    A = np.array([[0.0, 1.0], [-wa**2, -2 * s.zeta * wa]])
    b = np.array([[0.0], [wa**2 * s.gain]])
    big = np.zeros((6, 6))
    big[:2, :2] = A
    big[:2, 2:4] = np.eye(2)
    big[2:4, 4:6] = np.eye(2)
    E = scipy.linalg.expm(big * dt)
    Phi, I1, I2 = E[:2, :2], E[:2, 2:4], E[:2, 4:6]
    Gam = I1 @ b
    mean_x = I1 / dt            # mean state over the sample from z_k
    mean_v = (I2 @ b) / dt      # … and from the held voltage
    # v_k = a_u u_k + a_f f_k + a_e e_{k-1},  e_k = u_k − f_k
    a_u = (1.0 / s.gain if s.feedforward else 0.0) + s.kp + s.kd / dt
    a_f = -(s.kp + s.kd / dt)
    a_e = -s.kd / dt
    cf = np.array([[1.0, 0.0]])
    # state w = [f, ḟ, e_prev]
    v_w = np.hstack([a_f * cf, [[a_e]]])             # (1, 3): v from state
    v_u = np.array([[a_u]])                          # (1, 1): v from input
    Aw = np.zeros((3, 3))
    Aw[:2, :] = np.hstack([Phi, np.zeros((2, 1))]) + Gam @ v_w
    Aw[2, :] = np.hstack([-cf, [[0.0]]])
    Bw = np.vstack([Gam @ v_u, [[1.0]]])
    Cw = cf @ (np.hstack([mean_x, np.zeros((2, 1))]) + mean_v @ v_w)
    Dw = cf @ mean_v @ v_u
    return Aw, Bw, Cw, Dw


def loop_blocks(controller: Controller, loop: LoopConfig) -> LoopBlocks:
    """The discrete blocks of the sampled loop as built (module docstring)."""
    n = controller.n
    na = controller.actuated.size
    dt = loop.dt
    # pre: state x_{k−1} (n); x̂ = x_k, v̂ = (x_k − x_{k−1})/dt
    I = np.eye(n)
    pre = (np.zeros((n, n)), I.copy(), np.vstack([np.zeros((n, n)), -I / dt]), np.vstack([I, I / dt]))
    post = _empty(na, na)
    post = (post[0], post[1], post[2], np.eye(na))
    if loop.filter == "butter":
        lp = butterworth_block(loop)
        if loop.filter_place == "velocity":
            pre = _series(pre, _block_diag(_empty_gain(n), _diagonal(lp, n)))
        elif loop.filter_place == "sensors":
            pre = _series(pre, _diagonal(lp, 2 * n))
        else:
            post = _series(post, _diagonal(lp, na))
    if loop.delay_samples:
        d = loop.delay_samples
        shift = np.eye(d, k=-1)
        first = np.zeros((d, 1))
        first[0, 0] = 1.0
        last = np.zeros((1, d))
        last[0, -1] = 1.0
        post = _series(post, _diagonal((shift, first, last, np.zeros((1, 1))), na))
    act = (np.zeros((0, 0)), np.zeros((0, na)), np.zeros((na, 0)), np.eye(na))
    if loop.actuator == "shaker":
        act = _diagonal(shaker_block(loop), na)
    law = np.hstack([controller.Kx, controller.Kv])
    arrays = [*pre, law, *post, *act]
    return LoopBlocks(*(np.ascontiguousarray(a, dtype=float) for a in arrays))


def _empty_gain(channels: int):
    return (np.zeros((0, 0)), np.zeros((0, channels)), np.zeros((channels, 0)), np.eye(channels))


def _block_diag(first, second):
    """Two blocks side by side (inputs and outputs stacked)."""
    A = scipy.linalg.block_diag(first[0], second[0])
    B = scipy.linalg.block_diag(first[1], second[1])
    C = scipy.linalg.block_diag(first[2], second[2])
    D = scipy.linalg.block_diag(first[3], second[3])
    return A, B, C, D


# ---------------------------------------------------------------------------------------------
# prediction
# ---------------------------------------------------------------------------------------------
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
    return _series(_series(_series((blk.Ap, blk.Bp, blk.Cp, blk.Dp), law),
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
    mapped to s = ln(z)/dt.
    """
    s, radius, stable = poles_of(closed_loop_matrix(M, C, K, controller, loop), loop)
    internal = zero_dynamics_poles(M, C, K, controller.actuated)
    nearest = assigned_mode_of(s, controller.poles, internal)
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


def nyquist_rate(rig_modal_fn, assigned_fn) -> float:
    """Twice the highest frequency of interest: the rig's modes and the assigned ones (Hz)."""
    return 2.0 * float(max(np.max(np.atleast_1d(rig_modal_fn)), np.max(np.atleast_1d(assigned_fn))))


def check_rate(loop: LoopConfig, rig_fn, assigned_fn, where: str = "--rate") -> None:
    """A sampled loop below the Nyquist rate of the rig cannot work: a clear error."""
    if loop.continuous:
        return
    need = nyquist_rate(rig_fn, assigned_fn)
    if loop.rate < need:
        raise ConfigError(f"{where}: a controller rate of {loop.rate:g} Hz is below the Nyquist rate "
                          f"{need:g} Hz of the rig (twice its highest mode or assigned frequency)")


def continuous_rig(rig):
    """The plant seen by a continuous loop: when u cancels the nonlinearity exactly (it sits
    on an actuated DOF), the closed loop has no nonlinear force left."""
    return replace(rig, nonlinearity=None)


__all__ = [
    "ACTUATORS", "FILTER_KINDS", "FILTER_PLACES", "Controller", "LoopBlocks", "LoopConfig",
    "Prediction", "ShakerModel", "UnstableError", "assigned_poles", "butterworth_block",
    "assigned_mode_of", "check_rate", "closed_loop_matrix", "poles_of", "zero_dynamics_poles", "continuous_rig", "design_controller",
    "dynamic_stiffness_from_stored", "loop_blocks", "loop_from_table", "nyquist_rate",
    "plant_discrete", "plant_state_space", "pole_assignment_gains", "predict", "sampled_closed_loop",
    "shaker_block",
]
