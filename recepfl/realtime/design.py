"""The controller for a target: gains, loop, predicted closed loop and margins, provenance.

:func:`design_target` reads modal.h5, designs the controller of eqs (22)–(25)
(:func:`recepfl.control.design_controller`) and predicts the sampled closed loop as built
(:func:`recepfl.control.predict`, gaps open). The plant of that prediction is the *measured*
model — the dynamic-stiffness fit m s² + c s + k of modal.h5 (Fig. 6), the same receptances the
gains come from — since a real structure has no lumped model; on the reference rig it gives the
poles of the rig's M, C, K to about 10⁻⁵ (docs/export.md).

Margins (:func:`margins_of`) of the predicted loop, for the person who switches it on:
the spectral radius max |z| of the sampled closed loop, the slowest decay max Re s and the
least damping ratio of its poles, the gain margin (the range of a common factor on the
command, e.g. a mis-set amplifier gain, for which the loop stays stable) and the delay margin
(whole samples of extra computation delay the loop tolerates).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from .. import control, store
from ..dofs import index_of
from ..errors import ConfigError, DataError
from ..modal import natural_frequency_damping

#: designs ``recepfl export --design`` knows: the paper's eqs (22)–(25); "compensated" is issue 15's
DESIGNS = ("paper", "compensated")

#: the gain-margin search covers command factors from 1/GAIN_SPAN to GAIN_SPAN
GAIN_SPAN = 100.0
#: the delay-margin search adds up to this many samples
MAX_EXTRA_DELAY = 32


@dataclass(frozen=True)
class Margins:
    """Stability margins of the predicted sampled loop (gaps open).

    spectral_radius : max |z| of the closed-loop map over one sample (< 1: stable)
    max_real_part : rad/s, max Re s of the closed-loop poles (the slowest decay, < 0: stable)
    min_damping_ratio : least damping ratio of the complex closed-loop poles
    gain_lower, gain_upper : the loop stays stable for a common factor κ on the command with
        gain_lower < κ < gain_upper; None where it stays stable to 1/GAIN_SPAN (lower) or
        GAIN_SPAN (upper)
    delay_margin : whole samples of extra delay the loop tolerates; None: ≥ MAX_EXTRA_DELAY
    """

    spectral_radius: float
    max_real_part: float
    min_damping_ratio: float
    gain_lower: float | None
    gain_upper: float | None
    delay_margin: int | None


#: a loop whose command may not be scaled by this factor (6 dB) either way is thin for a real rig:
#: amplifier gains, shaker force constants and sensor sensitivities are rarely known better
GAIN_MARGIN_MIN = 2.0


def margin_doubts(gain_lower, gain_upper, delay_margin, delay_samples: int = 0) -> list[str]:
    """One line per thin margin of a predicted-stable loop: a delay margin of 0 samples, a gain
    margin below :data:`GAIN_MARGIN_MIN` (6 dB) up or down. None for a margin means "beyond the
    search span" (fine)."""
    doubts = []
    if delay_margin == 0:
        doubts.append("one more sample of computation delay makes this loop unstable (delay margin 0): the target "
                      f"must apply u within the sample it measured x in, or export with --delay {delay_samples + 1} "
                      "and a design that tolerates it")
    if gain_upper is not None and gain_upper < GAIN_MARGIN_MIN:
        doubts.append(f"a command {100 * (gain_upper - 1):.3g} % stronger than designed (amplifier gain, shaker force "
                      f"constant) makes this loop unstable (gain margin {gain_upper:.4g}, less than "
                      f"{GAIN_MARGIN_MIN:g}); calibrate the actuator path or choose a design with more margin")
    if gain_lower is not None and gain_lower > 1 / GAIN_MARGIN_MIN:
        doubts.append(f"a command {100 * (1 - gain_lower):.3g} % weaker than designed makes this loop unstable "
                      f"(lower gain margin {gain_lower:.4g}, above {1 / GAIN_MARGIN_MIN:g})")
    return doubts


@dataclass(frozen=True)
class TargetController:
    """A controller ready for a target: what :func:`recepfl.realtime.export` writes.

    Attributes
    ----------
    controller : the gains (:class:`~recepfl.control.Controller`; rows of u: actuated DOFs)
    loop : how the loop is built (rate, filter, delay, force limit, actuator assumed)
    dofs : (n,) DOF labels of the measured displacements (``/modal/dofs``), in the order of
        the columns of the gains and of ``x_measured`` in ``controller_step``
    design : "paper" (eqs 22–25) or "compensated"
    plant : (m, c, k) (n, n), the measured model the prediction closes the loop around
    prediction : :class:`~recepfl.control.Prediction` of the sampled loop as built
    margins : :class:`Margins`
    source : provenance of the modal file: path, sha256, created, dynamic_stiffness_band
    design_model : the compensated design's plant model (the modal model of modal.h5, a
        :class:`~recepfl.modal.ModalModel`), None for the paper's design
    """

    controller: control.Controller
    loop: control.LoopConfig
    dofs: tuple
    design: str
    plant: tuple
    prediction: control.Prediction
    margins: Margins
    source: dict = field(default_factory=dict)
    design_model: object = None

    @property
    def actuated_dofs(self) -> list[int]:
        """Labels of the actuated DOFs (rows of u)."""
        return [int(self.dofs[i]) for i in self.controller.actuated]

    @property
    def blocks(self) -> control.LoopBlocks:
        """The discrete blocks that controller.c executes (and the simulator runs)."""
        return control.loop_blocks(self.controller, self.loop)


def _actuated_index(dofs, labels, where: str) -> np.ndarray:
    """Positions of the actuated DOF ``labels`` (:func:`recepfl.dofs.index_of`), distinct."""
    out = index_of(labels, dofs, "DOF", f"{where}: ", error=ConfigError)
    if len(set(out.tolist())) != out.size:
        raise ConfigError(f"{where}: the actuated DOFs must be distinct, got {list(map(int, np.atleast_1d(labels)))}")
    return out


def check_plant(m, c, k, where: str) -> None:
    """The measured model must be complete, finite and of positive mass to predict the loop."""
    if not all(np.all(np.isfinite(a)) for a in (m, c, k)):
        raise DataError(f"{where}: the dynamic-stiffness fit is not finite on every entry; the closed loop "
                        "cannot be predicted — refit every row (recepfl fit on a full FRF matrix)")
    masses = np.linalg.eigvalsh(0.5 * (m + m.T))
    if np.any(masses <= 0):
        raise DataError(f"{where}: the fitted mass matrix is not positive definite (eigenvalues "
                        f"{np.round(masses, 6).tolist()} kg); the closed loop cannot be predicted")


def _radius(Acl) -> float:
    eig = np.linalg.eigvals(Acl)
    return float(np.max(np.abs(eig))) if eig.size else 0.0


def _gain_edge(unstable, factors) -> float | None:
    """The first factor along ``factors`` (from 1 outwards) for which ``unstable(factor)``,
    refined by bisection (to 10⁻⁶ relative) between it and the last stable one; None when the
    loop stays stable over all of them."""
    last = 1.0
    for f in factors:
        if unstable(f):
            lo, hi = last, f
            while abs(np.log(hi / lo)) > 1e-6:
                mid = np.sqrt(lo * hi)
                lo, hi = (lo, mid) if unstable(mid) else (mid, hi)
            return float(np.sqrt(lo * hi))
        last = f
    return None


def margins_of(plant, controller: control.Controller, loop: control.LoopConfig,
               prediction: control.Prediction) -> Margins:
    """:class:`Margins` of a sampled loop (module docstring) around the (m, c, k) ``plant``.

    The gain margin scales the law [Kx Kv] by a common factor κ (the plant is discretised
    once); the delay margin adds whole samples to the computation delay.
    """
    s = np.asarray(prediction.poles, complex)
    s = s[np.isfinite(s)]
    _, zeta = natural_frequency_damping(s[s.imag > 1e-9])
    least = float(np.min(zeta)) if zeta.size else np.nan
    if not prediction.stable:
        return Margins(prediction.spectral_radius, float(np.max(s.real)), least, None, None, None)
    Phi, Gam = control.plant_discrete(*plant, loop.dt)
    B = controller.input_matrix()
    blk = control.loop_blocks(controller, loop)

    def unstable(factor):
        return _radius(control.sampled_closed_loop(Phi, Gam, B, blk._replace(law=blk.law * factor))) >= 1.0

    upper = _gain_edge(unstable, np.geomspace(1.0, GAIN_SPAN, 25)[1:])
    lower = _gain_edge(unstable, np.geomspace(1.0, 1.0 / GAIN_SPAN, 25)[1:])
    delay = None
    for extra in range(1, MAX_EXTRA_DELAY + 1):
        longer = control.loop_blocks(controller, replace(loop, delay_samples=loop.delay_samples + extra))
        if _radius(control.sampled_closed_loop(Phi, Gam, B, longer)) >= 1.0:
            delay = extra - 1
            break
    return Margins(prediction.spectral_radius, float(np.max(s.real)), least, lower, upper, delay)


def _source(modal, path) -> dict:
    attrs = getattr(modal, "attrs", {}) or {}
    band = modal.group_attrs("modal/dynamic_stiffness").get("band") if hasattr(modal, "group_attrs") else None
    out = {"path": str(path) if path is not None else None,
           "sha256": store.sha256_of(path) if path is not None and Path(path).is_file() else None,
           "kind": "modal", "created": attrs.get("created"), "recepfl_version": attrs.get("recepfl_version")}
    if band is not None:
        out["dynamic_stiffness_band_hz"] = [float(b) for b in np.atleast_1d(band)]
    return out


def design_target(modal, fn, zeta, *, loop: control.LoopConfig | None = None, actuated_dofs=(1,),
                  design: str = "paper", nonlinearity=None) -> TargetController:
    """The controller of eqs (22)–(25) for a target, with its predicted closed loop and margins.

    Parameters
    ----------
    modal : path of a modal.h5 with ``/modal/dynamic_stiffness`` (or a read one, ``store.read``;
        its SHA-256 is recorded when the file is on disk)
    fn, zeta : assigned natural frequency (Hz, > 0) and damping ratio (≥ 0), scalars or per
        actuated DOF
    loop : the loop as built (rate, filter, delay, force limit, actuator); default 10 kHz, no
        filter, no delay, no limit, ideal actuator
    actuated_dofs : DOF labels (``/modal/dofs``) of the actuated, measured-and-controlled DOFs
    design : "paper" (eqs 22–25) or "compensated" (:func:`design_gains`)
    nonlinearity : the rig's known nonlinear force law (with a ``dof`` label), if any: refused
        when it sits on an actuated DOF, whose law would cancel it (eq 22), since the export
        does not carry that cancellation

    Raises
    ------
    ConfigError : bad f_n, ζ, loop, DOF or design; a rate below the Nyquist rate of the model
    DataError, ContractError : a modal file without a usable dynamic-stiffness fit
    """
    if design not in DESIGNS:
        raise ConfigError(f"unknown design {design!r}; choose one of {', '.join(DESIGNS)}")
    if isinstance(modal, (str, Path)):
        modal = store.read(Path(modal), "modal")
    path = getattr(modal, "path", None)
    where = str(path or "modal file")
    loop = (loop or control.LoopConfig()).validated("loop")
    if loop.continuous:
        raise ConfigError("a continuous controller cannot be exported to a sampled target; give a --rate")
    from ..modal import require_controller_data

    require_controller_data(modal, "export")     # names why the fit wrote none (not passive, too few modes)
    m, c, k = control.dynamic_stiffness_from_stored(modal)
    dofs = tuple(int(d) for d in np.asarray(modal["modal/dofs"]).astype(int))
    actuated = _actuated_index(dofs, actuated_dofs, "--actuated-dofs")
    if nonlinearity is not None and int(nonlinearity.dof) in [dofs[i] for i in actuated]:
        raise ConfigError(f"the nonlinearity sits on the actuated DOF {int(nonlinearity.dof)}: its cancellation "
                          "(eq 22) is not exported; actuate another DOF or export without it in the rig file")
    if nonlinearity is not None and int(nonlinearity.dof) not in dofs:   # the rig's DOFs are not the model's
        import warnings

        from ..errors import RecepflWarning

        warnings.warn(f"the rig's nonlinearity at DOF {int(nonlinearity.dof)} is not one of the model's DOFs "
                      f"{list(dofs)} ({where}): whether it sits on an actuated DOF (whose cancellation the export "
                      "does not carry) is not checked; number the rig's DOFs as the model's", RecepflWarning,
                      stacklevel=2)
    check_plant(m, c, k, where)
    control.check_rate(loop, np.asarray(modal["modal/fn"], float), np.max(np.atleast_1d(fn)))
    from ..api.control import warn_assignment

    warn_assignment(modal.group_attrs("modal").get("band") if hasattr(modal, "group_attrs") else None, fn, zeta)
    model = modal_model(modal) if design == "compensated" else None
    controller = design_gains(design, (m, c, k), model, actuated, fn, zeta, loop)
    if not (np.all(np.isfinite(controller.Kx)) and np.all(np.isfinite(controller.Kv))):
        raise DataError(f"{where}: the gains are not finite")
    prediction = control.predict(m, c, k, controller, loop)
    margins = margins_of((m, c, k), controller, loop, prediction)
    return TargetController(controller, loop, dofs, design, (m, c, k), prediction, margins, _source(modal, path),
                            model)


def modal_model(modal):
    """The modal model (eq 2) of a read modal.h5: the compensated design's plant model."""
    from ..modal import from_stored

    return from_stored(modal)


def design_gains(design: str, stiffness, model, actuated, fn, zeta, loop: control.LoopConfig) -> control.Controller:
    """The gains of ``design``: "paper", eqs (22)–(25) from the dynamic stiffness; "compensated",
    :func:`recepfl.compensated.design_compensated` on the modal model ``model`` (issue 15: the
    loop as built in the sampled characteristic equation), the coupling terms from ``stiffness``."""
    if design == "paper":
        return control.design_controller(*stiffness, actuated, fn, zeta)
    try:
        from ..compensated import design_compensated
    except ImportError:  # until issue 15's design lands
        raise ConfigError("--design compensated is not available yet (issue 15, the compensated design); "
                          "use --design paper") from None
    return design_compensated(model, actuated, fn, zeta, loop, stiffness=stiffness)


def as_target(controller) -> TargetController:
    """A :class:`TargetController` from a target controller itself or from the public API's
    :class:`recepfl.api.control.Controller` (``recepfl.design(...)``: its modal fit, assigned
    f_n, ζ, actuated DOFs and loop settings, the rest of the loop at the defaults)."""
    if isinstance(controller, TargetController):
        return controller
    if hasattr(controller, "modal") and hasattr(controller, "gains") and hasattr(controller, "loop"):
        table = {k: v for k, v in dict(controller.loop).items() if v is not None and k != "continuous"}
        loop = control.loop_from_table(table, where="the controller's loop")
        return design_target(controller.modal.file, controller.fn, controller.zeta, loop=loop,
                             actuated_dofs=controller.actuated_dofs)
    raise TypeError(f"export takes a TargetController (recepfl.realtime.design_target) or a Controller "
                    f"(recepfl.design), not {type(controller).__name__}")
