"""``recepfl.uncertainty.robust(...)``, the engine of the API's ``recepfl.robust``: how sure is the
verdict? (issue 13, docs/robust.md)

From one frf.h5, a population of plausible modal models — the coherence noise model of the
H1 estimate for FRF files, or the bootstrap over hits for time records
(:mod:`.population`) — and, for each, the fit of eq (2), the zero-dynamics poles of eq (26)
over amplitude with the describing function of eqs (11)–(12) fed back, the gains of eqs
(22)–(25) for the assigned cases and, with a rig, the sampled-data prediction of the closed
loop (:mod:`.evaluate`), run on Dask (:mod:`.engine`). The result holds every sample, the
quantiles and the probability that the zero dynamics are unstable at some amplitude with its
Clopper–Pearson interval (:mod:`.summary`).
"""

from __future__ import annotations

import json
import os
import sys
from dataclasses import dataclass, replace

import numpy as np

from .. import limits, store
from ..errors import ConfigError, DataError, FitError
from ..fit import fit_frf
from ..nonlinear import check_amplitudes, default_amplitudes
from ..zerodyn import check_actuated
from . import engine
from .evaluate import TIMES, FitSettings, Problem, evaluate_sample, fields
from .population import coherence_noise_of, hit_bootstrap_of
from .summary import CONFIDENCE, INTERVAL_LEVEL, INTERVAL_METHOD, LEVELS, Probability, interval, quantiles

METHODS = ("auto", "coherence", "bootstrap")
#: default amplitude grid of the zero dynamics, points (dense above the gap, as ``sweep``)
DEFAULT_AMPLITUDES = 24
#: warn when more than this share of the samples could not be fitted
FAILED_SHARE = 0.05


@dataclass
class RobustResult:
    """A population of samples and its statistics (``to_datasets`` gives robust.h5).

    table : per-sample arrays (S, ...) ordered by sample index (names of
        :func:`recepfl.uncertainty.evaluate.fields`, plus ``index`` and ``error``)
    nominal : the same fields for the measured FRF itself (no perturbation)
    problem : the :class:`~recepfl.uncertainty.evaluate.Problem` every sample was computed from
    info : :class:`~recepfl.uncertainty.engine.RunInfo` (how it ran; provenance, not results)
    """

    table: dict
    nominal: dict
    problem: Problem
    info: engine.RunInfo | None = None

    @property
    def ok(self) -> np.ndarray:
        return np.asarray(self.table["ok"], bool)

    @property
    def samples(self) -> int:
        return int(self.table["index"].size)

    @property
    def unstable(self) -> Probability:
        """P(zero dynamics unstable at some amplitude of the grid), over the fitted samples."""
        return Probability.of(~np.asarray(self.table["zd_stable"], bool), self.ok)

    def closed_loop_unstable(self) -> list[Probability]:
        """P(predicted closed loop unstable), one per case (empty without a closed loop)."""
        if "cl_stable" not in self.table:
            return []
        return [Probability.of(~self.table["cl_stable"][:, c], self.ok) for c in range(len(self.problem.cases))]

    @property
    def warnings(self) -> list[str]:
        failed = int(np.count_nonzero(~self.ok))
        out = [self.problem.source.assumed] if getattr(self.problem.source, "assumed", "") else []
        if failed > FAILED_SHARE * self.samples:
            first = next(e for e in self.table["error"] if e)
            out.append(f"{failed} of {self.samples} samples could not be fitted (first: {first}); "
                       "the probabilities are over the others and may be biased")
        return out

    def to_datasets(self) -> tuple[dict, dict]:
        """(datasets, group attributes) of robust.h5 (docs/robust.md)."""
        t, p = self.table, self.problem
        ok = self.ok
        d = {
            "robust/samples/index": t["index"], "robust/samples/ok": ok,
            "robust/samples/error": np.array([str(e) for e in t["error"]], dtype=str),
            "robust/modal/fn": t["fn"], "robust/modal/zeta": t["zeta"], "robust/modal/poles": t["poles"],
            "robust/modal/fit_error": t["fit_error"],
            "robust/modal/nominal_fn": self.nominal["fn"], "robust/modal/nominal_zeta": self.nominal["zeta"],
            "robust/dynamic_stiffness/m": t["m"], "robust/dynamic_stiffness/c": t["c"],
            "robust/dynamic_stiffness/k": t["k"],
            "robust/zerodyn/amplitude": p.amplitudes, "robust/zerodyn/poles": t["zd_poles"],
            "robust/zerodyn/margin": t["zd_margin"], "robust/zerodyn/zeta_min": t["zd_zeta_min"],
            "robust/zerodyn/stable": t["zd_stable"], "robust/zerodyn/zeros_dropped": t["zd_dropped"], "robust/zerodyn/nominal_margin": self.nominal["zd_margin"],
            "robust/summary/levels": np.asarray(LEVELS),
            "robust/summary/fn": quantiles(t["fn"], ok), "robust/summary/zeta": quantiles(t["zeta"], ok),
            "robust/summary/fn_interval": interval(t["fn"], ok, self.nominal["fn"]),
            "robust/summary/zeta_interval": interval(t["zeta"], ok, self.nominal["zeta"]),
            "robust/summary/margin": quantiles(t["zd_margin"], ok),
            "robust/summary/zeta_min": quantiles(t["zd_zeta_min"], ok),
        }
        if p.cases:
            d.update({"robust/control/fn_assigned": np.array([c[0] for c in p.cases]),
                      "robust/control/zeta_assigned": np.array([c[1] for c in p.cases]),
                      "robust/control/Kx": t["Kx"], "robust/control/Kv": t["Kv"]})
        if "cl_stable" in t:
            probs = self.closed_loop_unstable()
            d.update({"robust/closed_loop/pole": t["cl_pole"], "robust/closed_loop/fn": t["cl_fn"],
                      "robust/closed_loop/zeta": t["cl_zeta"], "robust/closed_loop/stable": t["cl_stable"],
                      "robust/closed_loop/spectral_radius": t["cl_radius"],
                      "robust/closed_loop/nominal_fn": self.nominal["cl_fn"],
                      "robust/closed_loop/nominal_zeta": self.nominal["cl_zeta"],
                      "robust/closed_loop/p_unstable": np.array([q.value for q in probs]),
                      "robust/closed_loop/p_unstable_interval": np.array([[q.low, q.high] for q in probs]),
                      "robust/summary/cl_fn": quantiles(t["cl_fn"], ok),
                      "robust/summary/cl_zeta": quantiles(t["cl_zeta"], ok)})
        if "sim_fn" in t:
            d.update({"robust/simulation/fn": t["sim_fn"], "robust/simulation/zeta": t["sim_zeta"],
                      "robust/simulation/diverged": t["sim_diverged"],
                      "robust/summary/sim_zeta": quantiles(t["sim_zeta"], ok)})
        u = self.unstable
        nl = p.nonlinearity
        attrs = {
            "method": p.source.method, "samples": self.samples, "seed": int(p.seed),
            "rng": "numpy PCG64 seeded by SeedSequence(seed, spawn_key=(index,)) (+ (index, dof) per DOF "
                   "for the bootstrap)",
            "valid": u.n, "failed": int(np.count_nonzero(~ok)),
            "p_unstable": u.value, "p_unstable_low": u.low, "p_unstable_high": u.high, "n_unstable": u.k,
            "confidence": CONFIDENCE, "interval": "Clopper-Pearson (exact binomial)",
            "interval_level": INTERVAL_LEVEL, "interval_method": INTERVAL_METHOD,
            "nominal_stable": bool(self.nominal["zd_stable"]),
            "actuated_dofs": [int(v) for v in np.asarray(self._dofs())[p.actuated]],
            "fit": json.dumps({"band": p.fit.band, "near": p.fit.near, "max_order": p.fit.max_order,
                               "refine": p.fit.refine, "residuals": p.fit.residuals}),
        }
        if nl is not None:
            attrs.update({"nl_dof": int(nl.label), "gap": nl.gap, "k2": nl.k2, "eps": nl.eps})
        if p.source.method == "coherence":
            attrs["averages"] = int(p.source.averages)
        else:
            attrs["hits"] = json.dumps({str(k): v for k, v in p.source.hits.items()})
        return d, {"robust": attrs}

    def _dofs(self) -> np.ndarray:
        return np.union1d(self.problem.out_dofs, self.problem.in_dofs)

    def summary(self) -> dict:
        """The ``--json`` summary."""
        t, ok = self.table, self.ok
        q_fn, q_zeta = quantiles(t["fn"], ok), quantiles(t["zeta"], ok)
        i_fn, i_zeta = interval(t["fn"], ok, self.nominal["fn"]), interval(t["zeta"], ok, self.nominal["zeta"])
        u = self.unstable
        out = {"method": self.problem.source.method, "samples": self.samples, "valid": u.n, "seed": self.problem.seed,
               "p_unstable": u.value, "p_unstable_interval": [u.low, u.high], "confidence": CONFIDENCE,
               "nominal_stable": bool(self.nominal["zd_stable"]),
               "interval_level": INTERVAL_LEVEL,
               "modes": [{"fn": float(self.nominal["fn"][j]), "fn_5_95": [q_fn[0, j], q_fn[-1, j]],
                          "fn_interval": [float(i_fn[0, j]), float(i_fn[1, j])],
                          "zeta": float(self.nominal["zeta"][j]), "zeta_5_95": [q_zeta[0, j], q_zeta[-1, j]],
                          "zeta_interval": [float(i_zeta[0, j]), float(i_zeta[1, j])]}
                         for j in range(q_fn.shape[1])],
               "min_margin_5": float(np.nanmin(quantiles(t["zd_margin"], ok)[0])),
               "warnings": self.warnings}
        if self.closed_loop_unstable():
            out["closed_loop_p_unstable"] = [q.value for q in self.closed_loop_unstable()]
        if self.info is not None:
            out["run"] = self.info.as_dict()
        return out


def build_problem(frf, *, method: str = "auto", averages: int | None = None, time_records=None,
                  dof_map: str | None = None, band=None, modes: int | None = None, near=None,
                  max_order: int | None = None, refine: bool = True, nonlinearity=None, amplitudes=None,
                  actuated_dofs=(1,), cases=(), rig=None, setup=None, simulate: bool = False, seed: int = 0):
    """The :class:`Problem` and the nominal row (the measured FRF's own fit and analysis).

    ``frf`` is a path or a read frf.h5. The nominal fit takes ``band``/``modes``/``near``/
    ``max_order`` as ``recepfl fit`` does; every sample then picks the stable poles nearest the
    nominal f_n (so mode j is the same mode in every sample). ``rig`` (a
    :class:`~recepfl.rig.Rig`, its [loop] table) sets up the closed-loop prediction of the
    ``cases`` around the nominal fit (or give a ready ``setup``). See :func:`robust` for the rest.
    """
    data = frf if isinstance(frf, store.StoredFile) else store.read(frf, "frf")
    where = f"{data.path}: "
    if method not in METHODS:
        raise DataError(f"method must be one of {', '.join(METHODS)}, got {method!r}")
    attrs = data.group_attrs("frf")
    if method == "auto":
        method = "bootstrap" if (attrs.get("estimator") == "H1" or time_records) else "coherence"
    source = hit_bootstrap_of(data, time_records, dof_map) if method == "bootstrap" else coherence_noise_of(data, averages)
    out_dofs, in_dofs = (np.asarray(data[k]).astype(int) for k in ("frf/out_dofs", "frf/in_dofs"))
    dofs = np.union1d(out_dofs, in_dofs)
    actuated = check_actuated(list(actuated_dofs), dofs.size, dofs)
    if nonlinearity is not None and not 0 <= nonlinearity.dof < dofs.size:
        raise DataError(f"{where}the nonlinear DOF {nonlinearity.label} is outside the FRF matrix's DOFs "
                        f"{dofs.tolist()}")
    window_decay = float(attrs.get("window_decay", 0.0))
    quantity = str(attrs.get("quantity_measured", "receptance"))
    settings = FitSettings(band=None if band is None else (float(band[0]), float(band[1])), modes=modes,
                           near=None if near is None else tuple(float(f) for f in near), max_order=max_order,
                           refine=refine)
    H0 = source.nominal()
    nominal_fit = fit_frf(source.freq, H0, out_dofs, in_dofs, band=settings.band, max_order=max_order, modes=modes,
                          near=settings.near, tolerances=settings.tolerances, window_decay=window_decay,
                          window_quantity=quantity, refine=refine, where=where)
    if nominal_fit.dynamic_stiffness is None:
        raise FitError(f"{where}the nominal fit has no dynamic stiffness (fit more modes)")
    if rig is not None and setup is None:
        from .. import closedloop, control

        if not cases:
            raise DataError("the closed-loop prediction needs assigned cases (f_n, ζ)")
        setup = closedloop.setup_from_rig(rig, nominal_fit.datasets()[0])
        control.check_rate(setup.loop, closedloop.rig_modes_hz(rig), max(fn for fn, _ in cases))
        if simulate:
            closedloop.prepare(setup)
    X = (default_amplitudes(nonlinearity.gap, DEFAULT_AMPLITUDES) if amplitudes is None and nonlinearity is not None
         else check_amplitudes(amplitudes if amplitudes is not None else [0.0], "amplitudes"))
    problem = Problem(source=source, out_dofs=out_dofs, in_dofs=in_dofs, window_decay=window_decay, quantity=quantity,
                      fit=replace(settings, near=tuple(float(f) for f in nominal_fit.model.fn), modes=None),
                      nonlinearity=nonlinearity, amplitudes=X, actuated=actuated, cases=tuple(cases), setup=setup,
                      simulate=bool(simulate), seed=int(seed), n_modes=int(nominal_fit.model.poles.size),
                      n_zero=2 * int(nominal_fit.model.poles.size))
    nominal, error = evaluate_sample(problem, -1, H=H0)
    if error:
        raise FitError(f"{where}the measured FRF itself fails the analysis: {error}")
    # the branches stored per sample: as many as the measured FRF's model has (a sample with more
    # keeps its first, by |λ|; its margin still counts all). Only zd_poles depends on n_zero, and
    # its first n_zero columns are those of the wider row.
    problem = replace(problem, n_zero=max(int(np.isfinite(nominal["zd_poles"]).any(axis=0).sum()), 1))
    nominal["zd_poles"] = nominal["zd_poles"][:, :problem.n_zero]
    again, _ = evaluate_sample(problem, -1, H=H0)   # warm: the time of a sample, for the batch size
    for name, value in again.items():                # (and the row at the final n_zero: the same numbers)
        if name not in TIMES and not np.array_equal(value, nominal[name], equal_nan=np.asarray(value).dtype.kind in "fc"):
            raise AssertionError(f"the nominal row changed with n_zero: {name}")
    nominal["seconds"], nominal["cpu_seconds"] = again["seconds"], again["cpu_seconds"]
    return problem, nominal


def robust(frf, *, samples: int = 200, workers: int = 1, scheduler: str | None = None, batch: int | None = None,
           client=None, serial: bool | None = None, progress: bool = False, **settings) -> RobustResult:
    """How sure is the verdict: a population of plausible modal models of one hammer test.

    Parameters
    ----------
    frf : path of frf.h5 (or a read one)
    samples : population size S
    workers : processes of the local Dask cluster (ignored with ``scheduler`` or ``client``)
    scheduler : ``tcp://HOST:PORT`` of an existing Dask scheduler
    batch : samples per Dask task (default: enough work per task for < 10 % overhead)
    client : an existing :class:`distributed.Client` to use
    serial : True: compute in this process, without Dask (the same numbers); False: on Dask; None
        (default): in this process when the work (the nominal sample's time × ``samples``) ends
        before a local cluster of ``workers`` would have started and done it
        (:func:`~recepfl.uncertainty.engine.in_process_is_faster`), unless ``scheduler``,
        ``client`` or ``batch`` ask for Dask; with ``progress``, one line on stderr says so
    progress : Dask's progress bar on stderr
    **settings : of :func:`build_problem` — ``method`` ("auto": bootstrap for H1 of time
        records, else coherence), ``averages``, ``time_records``, ``dof_map``, ``band``,
        ``modes``, ``near``, ``max_order``, ``refine``, ``nonlinearity``
        (:class:`~recepfl.nonlinear.GapDescribingFunction`), ``amplitudes`` (m),
        ``actuated_dofs`` (DOF numbers), ``cases`` ((f_n, ζ) pairs), ``rig`` (the plant of the
        closed-loop prediction, with its [loop]) or ``setup`` (a ready
        :class:`~recepfl.closedloop.SimSetup`), ``simulate``,
        ``seed``
    """
    if samples < 1:
        raise DataError(f"samples must be at least 1, got {samples}")
    problem, nominal = build_problem(frf, **settings)
    _check_size(problem, samples, float(nominal["seconds"]))
    seconds = float(nominal["seconds"])
    if serial is None and scheduler is None and client is None and batch is None:
        cpu = float(nominal["cpu_seconds"])    # the CPU time: the wall time of a loaded machine says little
        serial = engine.in_process_is_faster(samples, workers, cpu)
        if serial and progress:
            print(f"robust: {samples} samples × {cpu:.2g} s ≈ {samples * cpu:.2g} s of work, done before a local Dask "
                  f"cluster of {workers} would be: computed in this process (the same numbers; --scheduler or --batch "
                  "for Dask)", file=sys.stderr)
    if serial:
        table, info = engine.run_in_process(problem, samples)
        return RobustResult(table, nominal, problem, info)
    table, info = engine.run(problem, samples, workers=workers, scheduler=scheduler, batch=batch,
                             seconds_per_sample=seconds, progress=progress, client=client)
    return RobustResult(table, nominal, problem, info)


def _check_size(problem: Problem, samples: int, seconds_per_sample: float) -> None:
    """Refuse, before any task starts, a population whose table would not fit the memory limit
    or whose work (the nominal sample's time × samples) exceeds ``RECEPFL_MAX_CORE_HOURS``
    (default 24 core-hours)."""
    per_sample = sum(int(np.prod(shape, dtype=np.int64)) * np.dtype(kind).itemsize
                     for shape, kind in fields(problem).values())
    limits.check_memory(f"the table of {samples} samples ({limits.format_size(per_sample)} each)",
                        2.0 * samples * per_sample, "--samples")
    text = os.environ.get("RECEPFL_MAX_CORE_HOURS", "24")
    try:
        hours = float(text)
    except ValueError:
        raise ConfigError(f"RECEPFL_MAX_CORE_HOURS = {text!r} is not a number") from None
    estimate = samples * max(seconds_per_sample, 0.0) / 3600.0
    if not np.isfinite(hours) or hours <= 0:
        raise ConfigError(f"RECEPFL_MAX_CORE_HOURS = {text!r} must be a positive number")
    if estimate > hours:
        raise DataError(f"{samples} samples need about {estimate:.3g} core-hours ({seconds_per_sample:.3g} s each), "
                        f"more than the limit of {hours:g}; lower --samples, or raise the limit with "
                        f"RECEPFL_MAX_CORE_HOURS")


def reproduce(problem: Problem, index: int) -> dict:
    """Sample ``index`` again, in this process (bit for bit what the run stored)."""
    values, error = evaluate_sample(problem, index)
    values["error"] = error
    return values


__all__ = ["METHODS", "RobustResult", "build_problem", "fields", "reproduce", "robust"]
