"""``recepfl.simulate``: a rig and a :class:`~recepfl.api.control.Controller` in, a
:class:`ClosedLoopResult` out (virtual closed-loop hammer tests, sim.h5)."""

from __future__ import annotations

import numpy as np

from .base import StageResult, draw_spec_panel, in_memory


class ClosedLoopResult(StageResult):
    """Closed-loop virtual hammer tests of the gap rig: sim.h5.

    Attributes
    ----------
    summary : dict of (C,) ndarray
        Per case: ``fn_assigned``, ``zeta_assigned``, ``fn_identified``, ``zeta_identified``
        (from the closed-loop H11), ``fn_predicted``, ``zeta_predicted`` (sampled-data analysis
        of the loop as built), ``saturated``, ``diverged``, ``max_abs_u`` …
    cases : int
        Number of cases.

    Made by :func:`recepfl.simulate` (an example there).
    """

    KIND = "sim"

    def __init__(self, file, results=None, setup=None):
        super().__init__(file)
        self.results = results  #: per-case dicts of :func:`recepfl.closedloop.run_case`, when run in this session
        self.setup = setup      #: the :class:`recepfl.closedloop.SimSetup`, when run in this session

    @property
    def summary(self) -> dict:
        return {k.split("/")[-1]: v for k, v in self.file.datasets.items() if k.startswith("sim/summary/")}

    @property
    def cases(self) -> int:
        return int(self.file["sim/summary/fn_assigned"].size)

    def case(self, index: int) -> dict:
        """The datasets of case ``index`` (``freq``, ``H11``, ``H13``, ``t``, ``x``, ``u`` … as loaded)."""
        prefix = f"sim/cases/{int(index)}/"
        return {k[len(prefix):]: v for k, v in self.file.datasets.items() if k.startswith(prefix)}

    def __repr__(self) -> str:
        from ..report.figures_closedloop import loop_settings

        s = self.summary
        sat = int(np.sum(s["saturated"]))
        div = int(np.sum(s.get("diverged", 0)))
        text = f"ClosedLoopResult: {self.cases} case(s), {loop_settings(self.file)}"
        if self.cases == 1 and not np.isfinite(s["fn_identified"][0]):   # said "identified f_n nan Hz / ζ nan %"
            why = "diverged" if np.any(s.get("diverged", False)) else "no oscillating mode to identify"
            text += (f"; nothing identified ({why}) for assigned {s['fn_assigned'][0]:g} Hz / "
                     f"{100 * s['zeta_assigned'][0]:g} %")
        elif self.cases == 1:
            text += (f"; identified f_n {s['fn_identified'][0]:.1f} Hz / ζ {100 * s['zeta_identified'][0]:.1f} % for "
                     f"assigned {s['fn_assigned'][0]:g} Hz / {100 * s['zeta_assigned'][0]:g} %")
        else:
            with np.errstate(invalid="ignore", divide="ignore"):
                err = np.abs(s["zeta_identified"] / s["zeta_assigned"] - 1)
            text += f"; identified ζ within {100 * np.nanmax(err):.1f} % of the assigned" if np.isfinite(err).any() else ""
        return text + f"; {sat} saturated, {div} diverged"

    def plot(self, ax=None, quantity: str = "H11") -> list:
        """The report's Figure 11 panel (``quantity="H11"``; ``"H13"``: Figs 16–17) of the f_n group of
        the first case: the closed-loop H1 estimates, one curve per ζ, and the open loop (dashed).

        Returns
        -------
        list of matplotlib Line2D
        """
        from ..report.figures_closedloop import figure_closed_loop_frf, figure_internal_dynamics

        figures = {"H11": figure_closed_loop_frf, "H13": figure_internal_dynamics}
        if quantity not in figures:
            raise ValueError(f"quantity is one of {', '.join(figures)}, not {quantity!r}")
        return draw_spec_panel(figures[quantity](self._study()), 0, ax)


def _check_size(setup, n_cases: int, open_loop: bool, in_flight: int | None = None) -> None:
    """Refuse before any simulation when the records or the loop's state matrices would not fit in
    memory: every run held (in memory), or ``in_flight`` runs at a time (streamed to the file:
    one per worker and the one being stored)."""
    from ..limits import check_memory

    loop, n, na = setup.loop, setup.rig.n, setup.actuated.size
    rate = 1e4 if loop.continuous else loop.rate
    samples = rate * setup.hammer.record * len(setup.hammer.peak_forces)
    runs = n_cases + (1 if open_loop else 0) if in_flight is None else min(in_flight, n_cases + 1)
    check_memory(f"{runs} run(s) of {samples:.3g} samples at {rate:g} Hz", runs * samples * (3 * n + 6) * 8.0,
                 "the rate (--rate) or the [hammer] record length")
    states = 2 * n + loop.delay_samples * na + 2 * loop.filter_order * n + 4
    check_memory(f"the loop's state matrices ({states} states with --delay {loop.delay_samples})",
                 6.0 * states * states * 8, "the delay (--delay)")


def _zero_dynamics(zerodyn):
    """``zerodyn`` as a :class:`~recepfl.api.zerodyn.ZeroDynamics`: one, or the path of a zerodyn.h5
    (a path raised AttributeError, a Sweep KeyError 'actuated_dofs')."""
    import os

    from .zerodyn import ZeroDynamics

    if isinstance(zerodyn, (str, os.PathLike)):
        return ZeroDynamics.from_h5(zerodyn)
    if not isinstance(zerodyn, ZeroDynamics):
        raise TypeError(f"zerodyn is a ZeroDynamics (recepfl.zero_dynamics) or the path of a zerodyn.h5, "
                        f"not {type(zerodyn).__name__}")
    return zerodyn


def _check_zerodyn(zerodyn, modal, actuated: list[int], fingerprint: str) -> None:
    """Refuse zero dynamics made for other actuated DOFs or from another modal model than the
    controller's (``modal``, whose :func:`recepfl.store.model_fingerprint` is ``fingerprint``)."""
    from ..errors import DataError

    attrs = zerodyn.attrs                      # `stable` is checked to be a boolean when the file is read
    path = getattr(zerodyn.file, "path", "the zero dynamics")
    made_for = [int(d) for d in np.atleast_1d(attrs["actuated_dofs"])]
    if made_for != actuated:
        raise DataError(f"{path}: made for actuated DOFs {made_for}, the simulation actuates {actuated}; "
                        "run zerodyn with --actuated-dofs " + ",".join(map(str, actuated)))
    recorded = attrs.get("model_fingerprint")
    if recorded is None:
        raise DataError(f"{path}: records no model fingerprint (made by an older recepfl); re-run zerodyn")
    if recorded != fingerprint:
        raise DataError(f"{path}: made from another modal model than the controller {modal.path}; "
                        "re-run sweep and zerodyn on this modal.h5")


#: a zerodyn.h5's gap or k2 this far (relative) or its ε this far (absolute) from the rig's is another nonlinearity
NL_OFF = 0.1


def _warn_other_nonlinearity(zerodyn, rig) -> None:
    """A :class:`~recepfl.errors.RecepflWarning` when the zero dynamics were computed for another
    nonlinearity than the simulated rig's (another DOF, or gap, k2 more than NL_OFF apart, ε more than
    NL_OFF): their verdict, stored beside the results as ``zerodyn_stable``, is not this rig's. An
    identified law (gap, k2, ε within a few per cent) is no word."""
    import warnings

    from ..errors import RecepflWarning

    attrs, nl = zerodyn.attrs, rig.nonlinearity
    if "nl_dof" not in attrs:          # written before the zero dynamics named their nonlinearity
        return
    made = (int(attrs["nl_dof"]), float(attrs["gap"]), float(attrs["k2"]), float(attrs["eps"]))
    path = getattr(zerodyn.file, "path", "the zero dynamics")
    text = f"a gap of {made[1]:.4g} m at DOF {made[0]} (k2 {made[2]:.5g} N/m, eps {made[3]:.4g})"
    if nl is None:
        other = "the rig has none"
    else:
        ours = (int(nl.dof), float(nl.gap_right), float(nl.k2), float(nl.eps))
        off = (made[0] != ours[0] or abs(made[1] / ours[1] - 1) > NL_OFF
               or (ours[2] > 0 and abs(made[2] / ours[2] - 1) > NL_OFF) or abs(made[3] - ours[3]) > NL_OFF)
        if not off:
            return
        other = f"the rig's is {ours[1]:.4g} m at DOF {ours[0]} (k2 {ours[2]:.5g} N/m, eps {ours[3]:.4g})"
    warnings.warn(f"{path}: its verdict is for {text}, {other}: the stored zerodyn_stable is not this rig's; "
                  f"rerun sweep --config {rig.path or 'RIG.toml'} and zerodyn", RecepflWarning, stacklevel=4)


def simulate(rig, controller, matrix=None, *, workers: int | None = 1, open_loop: bool = True, zerodyn=None,
             on_done=None, below_gap: float = 0.0, on_designed=None) -> ClosedLoopResult:
    """Closed-loop virtual hammer tests of the rig with the controller (``recepfl simulate``).

    Five hits at the rig's hammer DOF per case, the H1 estimate of the closed loop, the
    identified f_n and ζ against the assigned ones and against the sampled-data prediction.
    Every case is held in memory; :func:`write_simulation` streams them to sim.h5 instead.

    Parameters
    ----------
    rig : str, path or recepfl.rig.Rig
        The plant: a rig TOML file (``pipelines/gap_rig.toml``) with its ``[loop]``, ``[hammer]``,
        ``[sensors]`` tables; the controller never sees its M, C, K.
    controller : Controller
        From :func:`recepfl.design`; its ``loop`` settings override the rig's ``[loop]``.
    matrix : str, path or list of (fn, zeta), optional
        A test matrix (TOML ``[matrix]`` file, or the cases) run with the controller's model and
        loop instead of its single (f_n, ζ).
    workers : int or None
        Cases in parallel (None: the available cores).
    open_loop : bool
        Also run the same hits with the controller off (``/sim/open_loop``).
    zerodyn : ZeroDynamics, optional
        Its verdict is stored beside the results (``zerodyn_stable``); refused unless made for the
        controller's actuated DOFs and from its modal model (``model_fingerprint``).
    on_done : callable(done, total), optional
        Called as cases finish.
    below_gap : float
        > 0: a second series of the hits with the peak forces scaled by it, to keep the gaps open
        (``fn_below_gap``, ``zeta_below_gap``: the linear loop's pole).
    on_designed : callable(list of recepfl.control.Controller), optional
        Called with every case's gains (design ``controller.kind``, predicted poles, margin)
        before any hit: e.g. to name the cases the design cannot stabilise.

    Returns
    -------
    ClosedLoopResult

    Examples
    --------
    >>> import recepfl
    >>> modal = recepfl.fit(recepfl.read_frf("sample_data/frf_bin.uff"), band=(3, 25), modes=3)
    >>> res = recepfl.simulate("pipelines/gap_rig.toml", recepfl.design(modal, fn=16, zeta=0.1), open_loop=False)
    >>> res
    ClosedLoopResult: 1 case(s), 10000 Hz sampled, ideal actuator, no filter, no force limit; identified f_n 16.1 Hz / ζ 10.0 % for assigned 16 Hz / 10 %; 0 saturated, 0 diverged
    >>> bool(abs(res.summary["fn_identified"][0] / 16 - 1) < 0.01)
    True
    """
    from .. import closedloop

    setup, cases, gains, workers, attrs = _prepared(rig, controller, matrix, workers, open_loop, zerodyn, below_gap,
                                                    on_designed)
    results = closedloop.run_matrix(setup, cases, workers=workers, on_done=on_done, controllers=gains)
    open_run = closedloop.run_open_loop(setup) if open_loop else None
    datasets, case_attrs = closedloop.sim_datasets(results, open_run)
    warn_outcome({k.split("/")[-1]: v for k, v in datasets.items() if k.startswith("sim/summary/")}, setup.design)
    return ClosedLoopResult(in_memory("sim", datasets, {**case_attrs, **attrs}), results=results, setup=setup)


def write_simulation(path, rig, controller, matrix=None, *, workers: int | None = 1, open_loop: bool = True,
                     zerodyn=None, on_done=None, below_gap: float = 0.0, on_designed=None, inputs=(),
                     command=None) -> dict:
    """:func:`simulate` streamed to the file ``path`` (what ``recepfl simulate`` does): each case
    is stored as it finishes and dropped (:class:`recepfl.closedloop.simfile.SimFileWriter`), so
    the memory does not grow with the number of cases; the summary is written last. A failed,
    interrupted or terminated run leaves no file (:func:`recepfl.store.writing`). Arguments as
    :func:`simulate`, plus the provenance (``inputs``, ``command``) of the file.

    Returns
    -------
    dict
        ``summary``: the summary table (column → (C,) array, as ``/sim/summary``); ``setup``: the
        :class:`recepfl.closedloop.SimSetup`; ``attrs``: the ``/sim`` attributes.
    """
    from .. import closedloop, store
    from ..closedloop.simfile import SimFileWriter

    setup, cases, gains, workers, attrs = _prepared(rig, controller, matrix, workers, open_loop, zerodyn, below_gap,
                                                    on_designed, streamed=True)
    with store.writing(path, "sim", inputs=inputs, command=command or "recepfl (python API) write_simulation") as out:
        sim = SimFileWriter(out)
        closedloop.run_matrix(setup, cases, workers=workers, on_done=on_done, controllers=gains,
                              on_case=sim.add_case)   # each case stored as it finishes, none kept
        if open_loop:
            sim.add_open_loop(closedloop.run_open_loop(setup))
        table = sim.finish(len(cases), attrs)
    warn_outcome(table, setup.design)
    return {"summary": table, "setup": setup, "attrs": attrs["sim"]}


#: a predicted pole this far off the assignment (relative ζ, relative f_n) is said in a warning
ZETA_OFF, FN_OFF = 0.2, 0.02


def off_assignment(table) -> tuple | None:
    """(count, worst Δζ/ζ %, worst Δf_n/f_n %) of the stable predicted cases whose pole misses the
    assignment by more than ZETA_OFF / FN_OFF; None when none does."""
    from ..control import assigned_reference

    zp, fp = np.asarray(table["zeta_predicted"], float), np.asarray(table["fn_predicted"], float)
    # ζ ≥ 1: the predicted pole is the slower real one of the assignment (|μ|, ζ = 1), not f_n
    fa, za = assigned_reference(np.asarray(table["fn_assigned"], float), np.asarray(table["zeta_assigned"], float))
    with np.errstate(divide="ignore", invalid="ignore"):
        dz, df = np.where(za > 0, zp / za - 1, 0.0), fp / fa - 1
    off = np.asarray(table["stable_predicted"], bool) & ((np.abs(dz) > ZETA_OFF) | (np.abs(df) > FN_OFF))
    if not off.any():
        return None
    return int(off.sum()), 100 * dz[off][np.argmax(np.abs(dz[off]))], 100 * df[off][np.argmax(np.abs(df[off]))]


def warn_outcome(table, design: str = "paper") -> None:
    """One-line :class:`~recepfl.errors.RecepflWarning` s on a finished test matrix (``table``: the
    ``/sim/summary`` columns): cases that diverged, cases the sampled-data analysis predicts unstable
    (gaps open), and stable cases whose predicted pole misses the assignment by more than ZETA_OFF
    in ζ or FN_OFF in f_n (the ``design`` does not hold in the loop as built)."""
    import warnings

    from ..errors import RecepflWarning

    n_cases = len(np.atleast_1d(table["fn_assigned"]))
    n_div = int(np.sum(table["diverged"]))
    n_unstable = int(np.sum(~np.asarray(table["stable_predicted"], bool)))
    if n_div:
        warnings.warn(f"{n_div} of {n_cases} case(s) diverged (flagged in /sim/summary/diverged)", RecepflWarning,
                      stacklevel=3)
    if n_unstable:
        warnings.warn(f"{n_unstable} case(s) are predicted unstable by the sampled-data analysis (gaps open)",
                      RecepflWarning, stacklevel=3)
    off = off_assignment(table)
    if off:
        hint = ("--design compensated places the pole of the loop as built" if design == "paper"
                else "check the loop settings against the design's")
        warnings.warn(f"{off[0]} of {n_cases} case(s): the sampled-data prediction puts the pole more than "
                      f"{100 * ZETA_OFF:g} % off the assigned ζ or {100 * FN_OFF:g} % off f_n (up to {off[1]:+.0f} % "
                      f"in ζ, {off[2]:+.1f} % in f_n): the {design} design does not hold in this loop; {hint}",
                      RecepflWarning, stacklevel=3)


def _prepared(rig, controller, matrix, workers, open_loop, zerodyn, below_gap, on_designed, streamed=False):
    """What :func:`simulate` and :func:`write_simulation` check and design before any hit:
    (setup, cases, the controller of every case, workers, the ``/sim`` group attributes)."""
    from .. import closedloop
    from ..errors import ConfigError
    from ..rig import Rig, load_rig
    from .control import Controller

    if not isinstance(controller, Controller):
        raise TypeError(f"simulate() takes a Controller (recepfl.design), not {type(controller).__name__}")
    rig = rig if isinstance(rig, Rig) else load_rig(rig)
    setup = closedloop.setup_from_rig(rig, controller.modal.file, actuated_dofs=controller.actuated_dofs,
                                      design=controller.kind, below_gap=below_gap,
                                      **controller.loop)
    actuated = controller.modal.dofs[setup.actuated]
    if not np.array_equal(np.sort(actuated), np.sort(controller.actuated_dofs)):
        raise ConfigError(f"{rig.path or 'rig'}: [loop] actuates DOF(s) {actuated.tolist()}, the controller "
                          f"DOF(s) {controller.actuated_dofs.tolist()}")
    if matrix is None:
        if controller.fn.size != 1:
            raise ConfigError("simulate runs one assigned (f_n, ζ) per case: a controller of one actuated DOF")
        cases = [(float(controller.fn[0]), float(controller.zeta[0]))]
    elif isinstance(matrix, (list, tuple)):
        try:
            cases = [(float(f), float(z)) for f, z in matrix]
        except (TypeError, ValueError):
            raise ConfigError(f"matrix is a list of (f_n, ζ) pairs of numbers, e.g. [(16, 0.05), (16, 0.1)]; "
                              f"got {matrix!r:.80}") from None
        if not cases:
            raise ConfigError("matrix holds no (f_n, ζ) case")
    else:
        cases = closedloop.load_matrix(matrix)
    from .. import store

    # the controller's modal model: checked against a zerodyn.h5's, and stored in sim.h5 (the
    # report warns of a sim.h5 beside another modal.h5)
    fingerprint = store.model_fingerprint(controller.modal.file)
    if zerodyn is not None:
        zerodyn = _zero_dynamics(zerodyn)
        _check_zerodyn(zerodyn, controller.modal.file, [int(d) for d in actuated], fingerprint)
        _warn_other_nonlinearity(zerodyn, rig)
    workers = workers or closedloop.default_workers()
    _check_size(setup, len(cases), open_loop, in_flight=workers + 1 if streamed else None)
    closedloop.check_cases(setup, cases)
    if matrix is not None:
        from .control import warn_assignment

        warn_assignment(controller.modal.band, [fn for fn, _ in cases if fn not in controller.fn])  # its own: said
    gains = closedloop.design_cases(setup, cases)   # before any hit: an unreachable assignment fails here
    if on_designed is not None:
        on_designed(gains)
    attrs = {"sim": closedloop.loop_attrs(setup)}
    attrs["sim"]["model_fingerprint"] = fingerprint
    if zerodyn is not None:
        attrs["sim"]["zerodyn_stable"] = bool(zerodyn.stable)
    return setup, cases, gains, workers, attrs
