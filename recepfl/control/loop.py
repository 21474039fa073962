"""The loop as built (Fig. 3): :class:`LoopConfig` ([loop] table), its discrete linear blocks
(:func:`loop_blocks`: differentiation, Butterworth filter, delay, shaker with its PD loop) and the
controller-rate checks."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import NamedTuple

import numpy as np
import scipy.linalg

from ..errors import ConfigError
from .butterworth import lowpass_sections, section_state_space
from .law import Controller

FILTER_KINDS = ("none", "butter")
FILTER_PLACES = ("velocity", "sensors", "command")
ACTUATORS = ("ideal", "shaker")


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


def series_block(first, second):
    """Discrete state space ``second ∘ first``: y = G2(G1(u)), state [x1, x2]."""
    A1, B1, C1, D1 = first
    A2, B2, C2, D2 = second
    n1, n2 = A1.shape[0], A2.shape[0]
    B2C1 = B2 @ C1
    A = np.zeros((n1 + n2, n1 + n2), np.result_type(A1, B2C1, A2, float))   # [[A1, 0], [B2 C1, A2]]
    A[:n1, :n1], A[n1:, :n1], A[n1:, n1:] = A1, B2C1, A2
    B = np.concatenate([B1, B2 @ D1])
    C = np.concatenate([D2 @ C1, C2], axis=1)
    D = D2 @ D1
    return A, B, C, D


def _diagonal(block, copies: int):
    """``copies`` independent channels of a SISO block."""
    A, B, C, D = (np.asarray(a, dtype=float) for a in block)
    eye = np.eye(copies)
    return np.kron(eye, A), np.kron(eye, B), np.kron(eye, C), np.kron(eye, D)


def butterworth_block(loop: LoopConfig):
    """The discrete Butterworth low-pass (bilinear, at the controller rate) as SISO (A, B, C, D).

    The state space of each z-domain section (:mod:`recepfl.control.butterworth`; z⁻¹ is one
    sample) in cascade.
    """
    sos = lowpass_sections(loop.filter_order, loop.filter_cutoff, loop.rate)
    block = _empty_gain(1)
    for section in sos:  # cascade of second-order sections: well conditioned near z = 1
        block = series_block(block, section_state_space(section))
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
            pre = series_block(pre, _block_diag(_empty_gain(n), _diagonal(lp, n)))
        elif loop.filter_place == "sensors":
            pre = series_block(pre, _diagonal(lp, 2 * n))
        else:
            post = series_block(post, _diagonal(lp, na))
    if loop.delay_samples:
        d = loop.delay_samples
        shift = np.eye(d, k=-1)
        first = np.zeros((d, 1))
        first[0, 0] = 1.0
        last = np.zeros((1, d))
        last[0, -1] = 1.0
        post = series_block(post, _diagonal((shift, first, last, np.zeros((1, 1))), na))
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

