"""The setup of a closed-loop virtual hammer test: the [hammer] and [sensors] tables, the
half-sine hits, :class:`SimSetup` and the inputs of ``recepfl simulate`` (rig, test matrix).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .. import control
from ..errors import ConfigError, DataError

#: |q| beyond this (m) means the loop diverged (the rig's gaps are tens of µm, a hit moves it ≲ 1 mm)
DIVERGENCE_BOUND = 0.05


# ---------------------------------------------------------------------------------------------
# configuration: [hammer], [sensors]
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class HammerConfig:
    """Virtual impact hammer ([hammer] table).

    dof : hit DOF, from 0 (files and TOML: from 1)
    peak_forces : (hits,) N, peak of each half-sine hit (the five averages)
    duration : s, pulse duration
    record : s, record length from the moment of impact
    fmax : Hz, highest stored frequency line of the H1 estimates
    band : (fmin, fmax) Hz, band of the identification fit of H11
    """

    dof: int = 0
    peak_forces: tuple = (10.0, 12.5, 15.0, 17.5, 20.0)
    duration: float = 2.0e-3
    record: float = 10.0
    fmax: float = 50.0
    band: tuple = (2.0, 40.0)


@dataclass(frozen=True)
class SensorConfig:
    """Displacement sensors ([sensors] table): white noise of ``noise_rms`` m on every DOF."""

    noise_rms: float = 0.0
    seed: int = 0


def hammer_from_table(table: dict, n: int, where: str = "[hammer]") -> HammerConfig:
    """:class:`HammerConfig` from the rig file's [hammer] table (defaults close the gaps)."""
    known = {"dof", "peak_forces", "duration", "record", "fmax", "band"}
    unknown = set(table) - known
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {', '.join(sorted(unknown))}")
    try:
        dof = int(table.get("dof", 1))
        peaks = tuple(float(p) for p in table.get("peak_forces", HammerConfig.peak_forces))
        duration = float(table.get("duration", HammerConfig.duration))
        record = float(table.get("record", HammerConfig.record))
        fmax = float(table.get("fmax", HammerConfig.fmax))
        band = tuple(float(b) for b in table.get("band", HammerConfig.band))
    except (TypeError, ValueError):
        raise ConfigError(f"{where}: dof, peak_forces, duration, record, fmax, band must be numbers") from None
    if not 1 <= dof <= n:
        raise ConfigError(f"{where}: dof = {dof} is outside the rig's DOFs 1..{n}")
    if not peaks or any(p <= 0 for p in peaks):
        raise ConfigError(f"{where}: peak_forces must be a non-empty list of positive forces (N)")
    if duration <= 0 or record <= duration or fmax <= 0:
        raise ConfigError(f"{where}: need duration > 0, record > duration and fmax > 0")
    if len(band) != 2 or not 0 <= band[0] < band[1] <= fmax:
        raise ConfigError(f"{where}: band must be [fmin, fmax] inside 0..fmax")
    return HammerConfig(dof - 1, peaks, duration, record, fmax, band)


def sensors_from_table(table: dict, where: str = "[sensors]") -> SensorConfig:
    """:class:`SensorConfig` from the rig file's [sensors] table."""
    unknown = set(table) - {"noise_rms", "seed"}
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {', '.join(sorted(unknown))}")
    try:
        cfg = SensorConfig(float(table.get("noise_rms", 0.0)), int(table.get("seed", 0)))
    except (TypeError, ValueError):
        raise ConfigError(f"{where}: noise_rms and seed must be numbers") from None
    if cfg.noise_rms < 0:
        raise ConfigError(f"{where}: noise_rms must be ≥ 0")
    return cfg


def half_sine_force(peak: float, duration: float, dt: float, samples: int) -> np.ndarray:
    """A half-sine hit as held samples: the exact mean of F sin(πt/τ) over each sample.

    Returns
    -------
    f : (samples,) N; its sum times dt is the pulse impulse 2Fτ/π exactly.
    """
    t0 = np.arange(samples) * dt
    a = np.minimum(t0, duration)
    b = np.minimum(t0 + dt, duration)
    return peak * duration / (math.pi * dt) * (np.cos(math.pi * a / duration) - np.cos(math.pi * b / duration))


@dataclass
class SimSetup:
    """Everything a case needs that does not depend on the assigned f_n, ζ."""

    rig: object
    dyn_stiffness: tuple
    loop: control.LoopConfig
    hammer: HammerConfig = field(default_factory=HammerConfig)
    sensors: SensorConfig = field(default_factory=SensorConfig)
    actuated: np.ndarray = field(default_factory=lambda: np.array([0]))
    plant: object = None
    design: str = "paper"
    model: object = None
    below_gap: float = 0.0

    @property
    def internal_index(self) -> int:
        """The DOF (index) of the stored internal response "H13": the nonlinear DOF (DOF 3 of the
        paper's rig), or the last DOF when that is the hit DOF or there is none."""
        nl = self.rig.nonlinearity
        if nl is not None and nl.dof - 1 != self.hammer.dof:
            return nl.dof - 1
        return max(i for i in range(self.rig.n) if i != self.hammer.dof) if self.rig.n > 1 else 0

    def controller(self, fn: float, zeta: float) -> control.Controller:
        """The case's controller: design ``design`` ("paper" or "compensated",
        :func:`recepfl.compensated.design_for_loop`) for this loop, its prediction made on the
        controller's own plant model (``model``, a ModalModel; default the dynamic stiffness)."""
        from ..compensated import design_for_loop

        model = self.model if self.model is not None else self.dyn_stiffness
        return design_for_loop(self.design, self.dyn_stiffness, model, self.actuated, fn, zeta, self.loop,
                               self.rig.nonlinearity)
    #: what the cases of this setup share and need not compute again in this process, each entry
    #: keyed by everything it depends on (:mod:`recepfl.closedloop.hits`: the hits' force spectra,
    #: the internal modes, the work arrays of the hits); ``dataclasses.replace`` shares it, so
    #: give a changed setup its own (``scratch={}``)
    scratch: dict = field(default_factory=dict, repr=False, compare=False)

    @property
    def samples(self) -> int:
        return int(round(self.hammer.record * self.loop.rate))

    def forces(self, scale: float = 1.0) -> np.ndarray:
        """(hits, T) N, the held hammer force of every hit (peak forces × ``scale``)."""
        T = self.samples
        pulse = min(T, int(math.ceil(self.hammer.duration / self.loop.dt)) + 1)
        out = np.zeros((len(self.hammer.peak_forces), T))
        for h, peak in enumerate(self.hammer.peak_forces):
            out[h, :pulse] = half_sine_force(peak * scale, self.hammer.duration, self.loop.dt, pulse)
        return out


def load_matrix(path) -> list[tuple[float, float]]:
    """The (f_n, ζ) cases of a test-matrix TOML file ([matrix] fn = [...] Hz, zeta = [...]):
    every f_n with every ζ, f_n-major (``pipelines/test_matrix.toml``)."""
    from .. import tomlfile

    table = tomlfile.load(path, "test-matrix").get("matrix")
    if not isinstance(table, dict) or "fn" not in table or "zeta" not in table:
        raise ConfigError(f"{path}: needs a [matrix] table with lists fn (Hz) and zeta")
    try:
        fns = [float(v) for v in np.atleast_1d(table["fn"])]
        zetas = [float(v) for v in np.atleast_1d(table["zeta"])]
    except (TypeError, ValueError):
        raise ConfigError(f"{path}: [matrix] fn and zeta must be lists of numbers") from None
    twice = sorted({v for v in fns if fns.count(v) > 1}) + sorted({v for v in zetas if zetas.count(v) > 1})
    if twice:
        import warnings

        from ..errors import RecepflWarning

        warnings.warn(f"{path}: [matrix] lists {', '.join(f'{v:g}' for v in twice)} more than once: those cases are "
                      "simulated more than once", RecepflWarning, stacklevel=2)
    cases = [(fn, z) for fn in fns for z in zetas]
    for fn, z in cases:
        try:
            control.pole_assignment_gains(fn, z)
        except ConfigError as exc:
            raise ConfigError(f"{path}: {exc}") from None
    return cases


def setup_from_rig(rig, modal_stored, actuated_dofs=None, design: str = "paper", below_gap: float = 0.0,
                   peak_forces=None, **loop_overrides) -> SimSetup:
    """A :class:`SimSetup` from the rig (its [hammer], [sensors], [loop] tables) and a read modal.h5.

    ``actuated_dofs`` : DOF labels (default the rig's [loop] actuated_dofs, else [1]); the
    controller file's DOFs (``/modal/dofs``) must be the rig's own, 1..n. ``loop_overrides``
    (rate, continuous, filter, force_limit, actuator, …; None = keep the rig file's value) win
    over [loop]. ``design`` is "paper" or "compensated" (the plant model of the compensated
    design and of every prediction the controller makes is the file's modal model);
    ``below_gap`` > 0 adds a second series of hits scaled by it that should keep the gaps open;
    ``peak_forces`` (N) overrides [hammer]. Raises a clear error when the controller file has no
    dynamic-stiffness fit or the rate is below the rig's Nyquist rate.
    """
    from ..compensated import DESIGNS
    from ..dofs import index_of
    from ..modal import from_stored

    if design not in DESIGNS:
        raise ConfigError(f"the design must be one of {', '.join(DESIGNS)}, got {design!r}")
    if not (np.isfinite(below_gap) and 0 <= below_gap < 1):
        raise ConfigError(f"the below-gap scale of the hits must lie in [0, 1), got {below_gap}")
    where = str(rig.path) if rig.path else "rig"
    table = rig.section("loop")
    from_table = table.pop("actuated_dofs", [1])
    labels = np.atleast_1d(from_table if actuated_dofs is None else actuated_dofs)
    if labels.dtype.kind not in "iu" or labels.size == 0 or np.unique(labels).size != labels.size:
        raise ConfigError(f"{where}: [loop] actuated_dofs = {from_table!r} must be distinct whole DOF numbers")
    model_dofs = [int(d) for d in np.atleast_1d(modal_stored["modal/dofs"])]
    if model_dofs != list(range(1, rig.n + 1)):
        raise ConfigError(f"{getattr(modal_stored, 'path', 'the controller file')}: the controller's DOFs {model_dofs} are not the rig's 1..{rig.n} "
                          f"({where}): the simulated plant needs a controller fitted on its own DOFs")
    try:
        actuated = index_of(labels, model_dofs, "actuated DOF")
    except DataError as exc:
        raise ConfigError(f"{where}: {exc}") from None
    loop = control.loop_from_table(table, where=f"{where} [loop]", **loop_overrides)
    dyn = control.dynamic_stiffness_from_stored(modal_stored, rig.n)
    hammer_table = rig.section("hammer")
    if peak_forces is not None:
        hammer_table = {**hammer_table, "peak_forces": list(peak_forces)}
    hammer = hammer_from_table(hammer_table, rig.n, where=f"{where} [hammer]")
    if hammer.dof not in actuated.tolist():     # H_dd of an un-linearised DOF: its modes are not the assignment
        named = ",".join(str(model_dofs[i]) for i in actuated)
        raise ConfigError(f"{where}: [hammer] dof = {model_dofs[hammer.dof]} is not an actuated DOF ({named}): the "
                          "closed-loop hammer tests identify the linearised receptance at the actuated DOF; set "
                          f"[hammer] dof = {model_dofs[actuated[0]]} (or actuate DOF {model_dofs[hammer.dof]})")
    sensors = sensors_from_table(rig.section("sensors"), where=f"{where} [sensors]")
    return SimSetup(rig, dyn, loop, hammer, sensors, actuated, design=design, model=from_stored(modal_stored),
                    below_gap=float(below_gap))


def rig_modes_hz(rig) -> np.ndarray:
    """Natural frequencies (Hz) of the rig with the gaps open and closed (for the Nyquist check)."""
    from ..modal import modal_from_mck

    out = [modal_from_mck(rig.M, rig.C, rig.K).fn]
    if rig.nonlinearity is not None:
        out.append(modal_from_mck(rig.M, rig.C, rig.closed_stiffness()).fn)
    return np.concatenate(out)
