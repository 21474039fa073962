"""One plausible measurement → fit, zero dynamics over amplitude, gains, closed-loop prediction.

:func:`evaluate_batch` is the unit of work a Dask task runs: a pure function of the
:class:`Problem` (the data, the noise model and every setting) and the sample indices, the
seed of each sample being derived from the root seed and its index
(:func:`recepfl.uncertainty.population.sample_seed`). BLAS is pinned to one thread inside it, so a
sample gives the same bits on any worker, with any number of workers.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import numpy as np

from ..errors import RecepflError
from ..fit import fit_frf
from ..stabilisation import Tolerances
from ..zerodyn import exact_zero_dynamics_poles, in_band_branches, real_zeros_in_band

#: a sample whose mode moved farther than this (relative f_n) from the nominal one lost that mode
MODE_TOLERANCE = 0.05


@dataclass(frozen=True)
class FitSettings:
    """The options of ``recepfl fit`` that a sample's fit uses (``near`` = the nominal f_n)."""

    band: tuple | None = None
    modes: int | None = None
    near: tuple | None = None
    max_order: int | None = None
    refine: bool = True
    residuals: bool = False
    tolerances: Tolerances = field(default_factory=Tolerances)


@dataclass(frozen=True)
class Problem:
    """Everything a sample needs (picklable, shipped once to every worker).

    source : :class:`~recepfl.uncertainty.population.CoherenceNoise` or ``HitBootstrap``
    out_dofs, in_dofs : DOF numbers of the FRF matrix; window_decay, quantity : of frf.h5
    fit : :class:`FitSettings`
    nonlinearity : :class:`~recepfl.nonlinear.GapDescribingFunction` (dof from 0) or None
    amplitudes : (A,) m; actuated : (na,) indices from 0
    cases : ((f_n Hz, ζ), ...) assigned cases of the gains; setup : a
        :class:`~recepfl.closedloop.SimSetup` for the closed-loop prediction (None: no prediction);
    simulate : also run the virtual closed-loop hammer tests of each case
    seed : root entropy of the seeds; n_zero : zero-dynamics branches kept per sample
    """

    source: object
    out_dofs: np.ndarray
    in_dofs: np.ndarray
    window_decay: float
    quantity: str
    fit: FitSettings
    nonlinearity: object
    amplitudes: np.ndarray
    actuated: np.ndarray
    cases: tuple = ()
    setup: object = None
    simulate: bool = False
    seed: int = 0
    n_modes: int = 0
    n_zero: int = 0


#: fields that time a sample (how it ran, not what it computed: never compared, not in robust.h5)
TIMES = ("seconds", "cpu_seconds")


#: per-sample fields: name → (shape after the sample axis as a function of the problem, dtype)
def fields(problem: Problem) -> dict:
    n = int(max(problem.out_dofs.max(), problem.in_dofs.max()))
    P, A, Z, C, na = problem.n_modes, problem.amplitudes.size, problem.n_zero, len(problem.cases), problem.actuated.size
    out = {
        "ok": ((), bool), "fn": ((P,), float), "zeta": ((P,), float), "poles": ((P,), complex),
        "fit_error": ((), float), "m": ((n, n), float), "c": ((n, n), float), "k": ((n, n), float),
        "zd_poles": ((A, Z), complex), "zd_margin": ((A,), float), "zd_zeta_min": ((A,), float),
        "zd_stable": ((), bool), "zd_dropped": ((), int), "Kx": ((C, na, n), float), "Kv": ((C, na, n), float), "seconds": ((), float),
        "cpu_seconds": ((), float),
    }
    if problem.setup is not None:
        out.update({"cl_pole": ((C,), complex), "cl_fn": ((C,), float), "cl_zeta": ((C,), float),
                    "cl_stable": ((C,), bool), "cl_radius": ((C,), float)})
    if problem.simulate:
        out.update({"sim_fn": ((C,), float), "sim_zeta": ((C,), float), "sim_diverged": ((C,), bool)})
    return out


def _empty(problem: Problem) -> dict:
    fill = {float: np.nan, complex: np.nan + 0j, bool: False, int: -1}
    return {name: np.full(shape, fill[dtype], dtype=dtype) for name, (shape, dtype) in fields(problem).items()}


def evaluate_sample(problem: Problem, index: int, H=None) -> tuple[dict, str]:
    """Sample ``index`` (``H`` given: that FRF, e.g. the nominal one). Returns (values, error text).

    A sample whose fit or analysis fails on its data (a :class:`RecepflError`: no stable
    pole, a lost mode, a singular dynamic stiffness) is returned with ``ok = False`` and the
    message; any other exception is a bug and propagates.
    """
    start, cpu = time.perf_counter(), time.thread_time()
    out = _empty(problem)
    try:
        if H is None:
            H = problem.source.draw(problem.seed, index)
        _evaluate(problem, H, out)
        out["ok"] = np.array(True)
        error = ""
    except RecepflError as exc:
        out = _empty(problem)
        error = str(exc)
    out["seconds"] = np.array(time.perf_counter() - start)
    out["cpu_seconds"] = np.array(time.thread_time() - cpu)
    return out, error


def _evaluate(problem: Problem, H, out: dict) -> None:
    s = problem.fit
    result = fit_frf(problem.source.freq, H, problem.out_dofs, problem.in_dofs, band=s.band,
                     max_order=s.max_order, modes=s.modes, near=s.near, tolerances=s.tolerances,
                     residuals=s.residuals, window_decay=problem.window_decay,
                     window_quantity=problem.quantity, refine=s.refine)
    model = result.model
    if problem.n_modes and model.poles.size != problem.n_modes:
        raise _SampleError(f"{model.poles.size} modes instead of {problem.n_modes}")
    if s.near is not None:
        moved = np.abs(model.fn / np.asarray(s.near) - 1)
        if np.any(moved > MODE_TOLERANCE):
            j = int(np.argmax(moved))
            raise _SampleError(f"mode {j + 1} lost (fitted {model.fn[j]:.4g} Hz, nominal {s.near[j]:.4g} Hz)")
    if result.dynamic_stiffness is None:
        raise _SampleError("no dynamic stiffness (singular synthesised receptance)")
    m, c, k = result.dynamic_stiffness
    out["fn"][:], out["zeta"][:], out["poles"][:] = model.fn, model.zeta, model.poles
    out["fit_error"] = np.array(float(np.max(result.fit_error)))
    out["m"][:], out["c"][:], out["k"][:] = m, c, k
    if problem.nonlinearity is not None or problem.n_zero:
        band = problem.fit.band or (problem.source.freq[0], problem.source.freq[-1])
        zd, dropped = in_band_branches(
            exact_zero_dynamics_poles(model, problem.nonlinearity, problem.amplitudes, problem.actuated), band)
        out["zd_dropped"] = np.array(dropped)
        Z = min(zd.shape[1], problem.n_zero)
        out["zd_poles"][:, :Z] = zd[:, :Z]
        # a real zero in the band is a non-oscillating zero-dynamics pole (ζ = ±1), judged too
        real_zero = real_zeros_in_band(model, problem.nonlinearity, problem.amplitudes, problem.actuated, band)
        found = np.isfinite(zd)
        with np.errstate(invalid="ignore", divide="ignore"):
            real = np.maximum(np.where(found, zd.real, -np.inf).max(axis=1), real_zero)
            zmin = np.where(found, -zd.real / np.abs(zd), np.inf).min(axis=1)
            zmin = np.where(np.isfinite(real_zero), np.minimum(zmin, -np.sign(real_zero)), zmin)
        found = found.any(axis=1) | np.isfinite(real_zero)
        out["zd_margin"][:] = np.where(found, -real, np.nan)
        out["zd_zeta_min"][:] = np.where(found, zmin, np.nan)
        if not found.any():
            raise _SampleError("no zero-dynamics pole found at any amplitude")
        out["zd_stable"] = np.array(bool(np.nanmax(-out["zd_margin"]) < 0))
    if not problem.cases:
        return
    from .. import control   # (scipy.signal: ≈ 1 s of import a worker without cases is spared)
    from ..control.prediction import Predictor

    nl_rig = None if problem.setup is None else problem.setup.rig.nonlinearity
    if problem.setup is not None:      # the plant's discretisation and zero dynamics: once for all cases
        rig = problem.setup.rig
        predict = Predictor(rig.M, rig.C, rig.K, problem.setup.loop)
    for ci, (fn, zeta) in enumerate(problem.cases):
        ctrl = control.design_controller(m, c, k, problem.actuated, fn, zeta, nl_rig)  # eqs (22)–(25)
        out["Kx"][ci], out["Kv"][ci] = ctrl.Kx, ctrl.Kv
        if problem.setup is not None:
            pred = predict(ctrl)
            out["cl_pole"][ci], out["cl_fn"][ci], out["cl_zeta"][ci] = pred.assigned[0], pred.fn[0], pred.zeta[0]
            out["cl_stable"][ci], out["cl_radius"][ci] = pred.stable, pred.spectral_radius
        if problem.simulate:
            from .. import closedloop

            run = closedloop.run_case(replace(problem.setup, dyn_stiffness=(m, c, k), model=model), fn, zeta)
            out["sim_fn"][ci], out["sim_zeta"][ci] = run["fn_identified"], run["zeta_identified"]
            out["sim_diverged"][ci] = bool(run["diverged"])


class _SampleError(RecepflError):
    """A sample whose model is not usable (counted as failed, not an error of the run)."""


def evaluate_batch(problem: Problem, indices) -> dict:
    """Samples ``indices`` (one Dask task): stacked values (B, ...) plus ``index`` and ``error``.

    BLAS is limited to one thread (bit-identical results on any worker; many small solves).
    Inside a Dask worker the limit is set for the whole worker process and never restored:
    a per-task ``with threadpool_limits(...)`` would race between the threads of a
    multi-threaded worker (one task's exit restores the old limit while another still
    computes), and the thread count changes the last bits of the LAPACK results.
    """
    indices = [int(i) for i in indices]
    rows, errors = [], []
    with _one_blas_thread():
        for i in indices:
            values, error = evaluate_sample(problem, i)
            rows.append(values)
            errors.append(error)
    batch = {name: np.stack([row[name] for row in rows]) for name in fields(problem)}
    batch["index"] = np.asarray(indices, dtype=np.int64)
    batch["error"] = np.asarray(errors, dtype=object)
    return batch


def _one_blas_thread():
    """Context in which BLAS runs on one thread (process-wide and lasting inside a Dask worker)."""
    import contextlib
    import sys

    from ..limits import one_blas_thread

    if "distributed" not in sys.modules:   # not a Dask worker (importing distributed to ask costs ~1 s)
        return one_blas_thread()
    try:
        from distributed import get_worker

        get_worker()
    except (ImportError, ValueError):
        return one_blas_thread()
    one_blas_thread()      # kept (never undone): every thread of the worker wants it
    return contextlib.nullcontext()


def concatenate(batches: list[dict]) -> dict:
    """Batches in any order → one table ordered by sample index."""
    if not batches:
        raise ValueError("no batch to concatenate")
    joined = {name: np.concatenate([b[name] for b in batches]) for name in batches[0]}
    order = np.argsort(joined["index"], kind="stable")
    return {name: value[order] for name, value in joined.items()}
