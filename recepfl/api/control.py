"""``recepfl.design``: a :class:`~recepfl.api.modal.ModalFit` in, a :class:`Controller` out (eqs 22–25)."""

from __future__ import annotations

import dataclasses
import json

import numpy as np

from .base import axes, dof_position


def _loop_overrides(loop) -> dict:
    """``loop`` (None, a dict of [loop] keys, or a :class:`recepfl.control.LoopConfig`) as overrides of a rig's [loop]."""
    from ..control import LoopConfig

    if loop is None:
        return {}
    if isinstance(loop, LoopConfig):
        return {f.name: getattr(loop, f.name) for f in dataclasses.fields(loop) if f.name != "shaker"}
    if isinstance(loop, dict):
        from ..errors import ConfigError

        known = sorted(f.name for f in dataclasses.fields(LoopConfig) if f.name != "shaker")
        unknown = sorted(str(k) for k in loop if k not in known)
        if unknown:       # a typo ("filtr") would leave the loop as the rig's without a word
            raise ConfigError(f"loop setting(s) {', '.join(map(repr, unknown))} unknown: the loop's settings are "
                              f"{', '.join(known)}")
        from ..control.loop import _LOOP_KEYS

        for key, value in loop.items():
            try:
                if value is not None and key in _LOOP_KEYS:
                    _LOOP_KEYS[key](value)
            except (TypeError, ValueError):
                raise ConfigError(f"loop {key} = {value!r} is not valid") from None
        return dict(loop)
    raise TypeError(f"loop is a dict of [loop] settings or a LoopConfig, not {type(loop).__name__}")


class Controller:
    """The receptance-based feedback-linearising controller of eqs (22)–(25).

    Its gains come from the dynamic-stiffness fit of the measured receptances (``ModalFit``),
    never from M, C, K.

    Attributes
    ----------
    modal : ModalFit
        Where the gains come from (the controller file of ``recepfl simulate --controller``).
    actuated_dofs : (na,) ndarray of int
        Actuated DOF numbers.
    fn, zeta : (na,) ndarray
        Assigned natural frequency (Hz) and damping ratio.
    loop : dict
        How the loop is built (``rate``, ``filter``, ``filter_cutoff``, ``force_limit``,
        ``actuator`` …); what it leaves out comes from the rig's ``[loop]`` table at :func:`recepfl.simulate`.
    kind : str
        ``"paper"`` (eqs 22–25) or ``"compensated"`` (:func:`recepfl.compensated.design_compensated`: the
        gains on the actuated DOF solved from the sampled characteristic equation of the loop as
        built; computed per case at :func:`recepfl.simulate`, where the rig's [loop] completes
        ``loop``, and stored in sim.h5 ``/sim/cases/<k>/{Kx, Kv}``).
    gains : recepfl.control.Controller
        Kx, Kv (na, n) of the paper's law, the fitted mass m_AA and the assigned poles.

    Made by :func:`recepfl.design` (an example there).
    """

    def __init__(self, modal, actuated_dofs, fn, zeta, loop=None, kind: str = "paper"):
        from ..control import design_controller, dynamic_stiffness_from_stored
        from ..compensated import DESIGNS
        from ..errors import ConfigError

        if kind not in DESIGNS:
            raise ConfigError(f"the design is one of {', '.join(DESIGNS)}, not {kind!r}")
        self.kind = kind

        self.modal = modal
        index = [dof_position(modal.dofs, d, "actuated DOF") for d in np.atleast_1d(actuated_dofs)]   # 1.5 was DOF 1
        self.actuated_dofs = np.asarray(modal.dofs)[index].astype(int)
        if len(set(index)) != len(index):     # [1, 1]: one DOF designed twice, two rows of one shaker
            raise ConfigError(f"actuated DOFs {self.actuated_dofs.tolist()} repeat a DOF")
        from ..modal import require_controller_data

        require_controller_data(modal.file, "design")
        stiffness = dynamic_stiffness_from_stored(modal.file)
        for name, value in (("fn", fn), ("zeta", zeta)):
            if np.size(value) not in (1, len(index)):
                raise ConfigError(f"{np.size(value)} values of {name} for {len(index)} actuated DOF(s) "
                                  f"{self.actuated_dofs.tolist()}: give one, or one per actuated DOF")
        self.gains = design_controller(*stiffness, index, fn, zeta)
        self.fn, self.zeta = self.gains.fn, self.gains.zeta
        warn_assignment(modal.band, self.fn, self.zeta)
        self.loop = _loop_overrides(loop)  # checked with the rig's [loop] table at simulate

    @property
    def poles(self) -> np.ndarray:
        """The assigned poles μ_k, rad/s (eq 24)."""
        return self.gains.poles

    def __repr__(self) -> str:
        def join(values, fmt):
            return ", ".join(format(v, fmt) for v in values)

        dofs = self.actuated_dofs
        mass = "m" + "".join(f"{d}{d}" for d in dofs) if dofs.size == 1 else "diag m_AA"
        loop = ", ".join(f"{k} = {v}" for k, v in self.loop.items() if v is not None) or "the rig's [loop]"
        kind = "" if self.kind == "paper" else f" ({self.kind} design)"
        return (f"Controller{kind}: DOF {join(dofs, 'd')} assigned f_n = {join(self.fn, '.4g')} Hz, "
                f"ζ = {join(100 * self.zeta, '.3g')} %, {mass} = {join(np.diag(self.gains.mass), '.3g')} kg; "
                f"loop: {loop}")

    def receptance(self, freq) -> np.ndarray:
        """The assigned receptance of each actuated DOF, 1/(m (s² + 2ζω_n s + ω_n²)) (eqs 23–25): (F, na)."""
        s = 2j * np.pi * np.asarray(freq, float)[:, None]
        omega = 2 * np.pi * self.fn
        return 1.0 / (np.diag(self.gains.mass) * (s**2 + 2 * self.zeta * omega * s + omega**2))

    def plot(self, ax=None, freq=None) -> list:
        """The report's Figure 12 curve: the assigned |H| of the first actuated DOF, with the
        open-loop synthesis of the fitted model (dashed) for comparison.

        Returns
        -------
        list of matplotlib Line2D
        """
        ax = axes(ax)
        freq = np.linspace(0.5, 2.5 * float(np.max(self.fn)), 1000) if freq is None else np.asarray(freq, float)
        d = int(self.actuated_dofs[0])
        i = dof_position(self.modal.dofs, d)
        (open_line,) = ax.semilogy(freq, np.abs(self.modal.receptance(freq)[:, i, i]), color="0.5", ls="--", lw=1.0,
                                   label="open loop (fitted model)")
        open_line.set_gid(f"open_loop_{d}{d}")
        (line,) = ax.semilogy(freq, np.abs(self.receptance(freq)[:, 0]), color="C0", lw=1.2,
                              label=f"assigned f_n = {self.fn[0]:g} Hz, ζ = {100 * self.zeta[0]:.3g} %")
        line.set_gid(f"assigned_{d}{d}")
        ax.axvline(self.fn[0], color="0.7", lw=0.8, ls="-.", zorder=0)
        ax.set_xlabel("frequency (Hz)")
        ax.set_ylabel(f"|H{d}{d}| (m/N)")
        ax.grid(True, lw=0.3, alpha=0.6)
        ax.legend(fontsize=7)
        return [open_line, line]

    def to_h5(self, path, inputs=(), command=None):
        """The controller file: the modal.h5 its gains come from, with a ``/controller`` group
        (assigned f_n, ζ, actuated DOFs, loop settings) that :meth:`from_h5` reads back."""
        group = {"fn": [float(f) for f in self.fn], "zeta": [float(z) for z in self.zeta],
                 "actuated_dofs": [int(d) for d in self.actuated_dofs], "loop": json.dumps(self.loop),
                 "design": self.kind}
        groups = {**self.modal._written_groups(), "controller": group}
        from .. import store

        return store.write(path, "modal", self.modal.file.datasets, group_attrs=groups, inputs=inputs,
                           command=command or "recepfl (python API) Controller.to_h5")

    @classmethod
    def from_h5(cls, path) -> "Controller":
        """A controller file written by :meth:`to_h5` (a modal.h5 with a ``/controller`` group)."""
        from ..errors import ContractError
        from .modal import ModalFit

        modal = ModalFit.from_h5(path)
        group = modal.file.group_attrs("controller")
        if not group:
            raise ContractError(f"{path}: a modal file without a /controller group: use recepfl.design(ModalFit"
                                f".from_h5({str(path)!r}), fn=…, zeta=…)")
        return cls(modal, group["actuated_dofs"], group["fn"], group["zeta"], json.loads(group.get("loop", "{}")),
                   kind=group.get("design", "paper"))


def warn_assignment(band, fn, zeta=(), stacklevel: int = 3) -> None:
    """One-line :class:`~recepfl.errors.RecepflWarning` s on an assignment that is valid but doubtful:
    an assigned natural frequency outside the ``band`` (Hz) the modal model was fitted in (the gains
    then rest on receptances the measurement did not reach: the fitted m s² + c s + k extrapolated),
    and a damping ratio ζ ≥ 1 (an overdamped pair of real poles, eq 24: no oscillation at f_n is
    assigned; usually a ratio in percent)."""
    import warnings

    from ..errors import RecepflWarning

    fn = np.atleast_1d(np.asarray(fn, float))
    outside = fn[(fn < band[0]) | (fn > band[1])] if band is not None else fn[:0]
    if outside.size:
        warnings.warn(f"assigned f_n {', '.join(f'{f:g}' for f in np.unique(outside))} Hz outside the fitted band "
                      f"{band[0]:g}–{band[1]:g} Hz: the gains rest on the model extrapolated beyond the measured "
                      "receptances; fit a band that holds it", RecepflWarning, stacklevel=stacklevel)
    zeta = np.atleast_1d(np.asarray(zeta, float))
    if np.any(zeta == 0):
        warnings.warn("assigned damping ratio ζ = 0: an undamped pole on the stability boundary, which any "
                      "error of the model or the loop moves into the right half-plane", RecepflWarning,
                      stacklevel=stacklevel)
    over = zeta[zeta >= 1]
    if over.size:
        warnings.warn(f"assigned damping ratio ζ = {', '.join(f'{z:g}' for z in np.unique(over))} ≥ 1: two real "
                      "poles (overdamped), no mode at the assigned f_n (simulate identifies none); ζ is a ratio, not a percentage "
                      f"(10 % is ζ = 0.1)", RecepflWarning, stacklevel=stacklevel)


def design(modal, fn, zeta, loop=None, actuated=(1,), kind: str = "paper") -> Controller:
    """The controller of eqs (22)–(25) for an assigned natural frequency and damping ratio.

    Parameters
    ----------
    modal : ModalFit
        With its dynamic-stiffness fit m s² + c s + k (Fig. 6).
    fn : float or array_like
        Assigned natural frequency of each actuated DOF, Hz.
    zeta : float or array_like
        Assigned damping ratio.
    loop : dict or recepfl.control.LoopConfig, optional
        The loop as built: ``rate`` (Hz), ``continuous``, ``filter`` (``"none"``/``"butter"``),
        ``filter_order``, ``filter_cutoff``, ``filter_place``, ``delay_samples``, ``force_limit``
        (N), ``actuator`` (``"ideal"``/``"shaker"``); unset keys come from the rig at simulation.
    actuated : list of int
        Actuated DOF numbers (default DOF 1).
    kind : str
        ``"paper"`` (default, eqs 22–25) or ``"compensated"`` (the loop as built in the sampled
        characteristic equation, docs/control.md; one actuated DOF).

    Returns
    -------
    Controller

    Examples
    --------
    >>> import recepfl
    >>> modal = recepfl.fit(recepfl.read_frf("sample_data/frf_bin.uff"), band=(3, 25), modes=3)
    >>> ctl = recepfl.design(modal, fn=16, zeta=0.1)
    >>> ctl
    Controller: DOF 1 assigned f_n = 16 Hz, ζ = 10 %, m11 = 1.4 kg; loop: the rig's [loop]
    >>> ctl.gains.Kv.shape
    (1, 3)
    """
    from .modal import ModalFit

    if not isinstance(modal, ModalFit):
        raise TypeError(f"design() takes a ModalFit (recepfl.fit), not {type(modal).__name__}")
    return Controller(modal, actuated, fn, zeta, loop, kind=kind)

