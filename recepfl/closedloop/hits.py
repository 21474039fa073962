"""One closed-loop virtual hammer test: the hits through the compiled kernels, the H1 estimate
and the identification of the assigned mode (:func:`run_case`), the open-loop hits.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import scipy.fft

from .. import control
from ..control.prediction import Predictor
from ..errors import FitError
from ..simulation import build_plant, forced_dofs, region_of, size_tokens
from .config import DIVERGENCE_BOUND, SimSetup
from .identify import fit_order, h1_estimate, identification_agrees, identify_assigned_mode, log_decrement_damping
from .compiled import _channel_blocks, _filtered_kernel, _is_differentiation, _static_kernel, kernels


def _build_plant(rig, dt, feedback=None):
    return build_plant(rig, dt, feedback=feedback)


def _region(plant, y):
    return region_of(plant, y)


def prepare(setup: SimSetup) -> SimSetup:
    """Build the gap-open plant of a sampled loop once and compile the kernels."""
    if not setup.loop.continuous and setup.plant is None:
        setup.plant = _build_plant(setup.rig, setup.loop.dt)
    kernels()
    return setup


def warm_up(setup: SimSetup, fn: float, zeta: float) -> None:
    """Compile (or load from numba's cache) the kernel the cases of ``setup`` will use, on a
    record of a few samples of the case (f_n, ζ): called before the matrix forks its workers,
    so that they inherit the compiled code instead of each compiling or loading it again; and
    what every case of ``setup`` shares (the hits' forces and their spectra, t, the internal
    modes, the discretised plant of the prediction: ``setup.scratch``), so that they inherit it too instead of each making it again."""
    short = replace(setup, hammer=replace(setup.hammer, record=8 * setup.loop.dt), scratch={})
    simulate_hits(short, setup.controller(fn, zeta))
    for scale in {1.0, setup.below_gap} - {0.0}:
        _force_spectrum(setup, _forces(setup, scale), scale)
    _histories(setup)
    _predictor(setup)
    try:
        _internal_modes(setup)
    except FitError:
        pass    # each case meets it again (run_case: no leak-aware identification)


def _used_states(A, C) -> np.ndarray:
    """Indices of the states of a block (A, C) that reach its output: a state whose column of A
    and of C is exactly zero (either sign) never enters an output or another state, nor do the
    states that feed only such states (found by repetition)."""
    keep = np.ones(A.shape[0], bool)
    while True:
        used = np.any(C[:, keep] != 0, axis=0) | np.any(A[np.ix_(keep, keep)] != 0, axis=0)
        if used.all():
            return np.flatnonzero(keep)
        keep[np.flatnonzero(keep)[~used]] = False


def _pre_without_unused_states(blocks):
    """``blocks`` with the pre block's unused states removed (:func:`_used_states`; the 1st-order
    velocity filter's pre block carries 3 of its 9 that nothing reads). The kernel's sums skip
    only exact zero terms then, in the same order: the same results bit for bit (a sum that
    starts at +0 and gains ±0 terms keeps its value), with fewer products a step."""
    Ap, Bp, Cp, Dp = blocks[:4]
    keep = _used_states(Ap, Cp)
    if keep.size == Ap.shape[0]:
        return blocks
    reduced = (np.ascontiguousarray(Ap[np.ix_(keep, keep)]), np.ascontiguousarray(Bp[keep]),
               np.ascontiguousarray(Cp[:, keep]), Dp)
    return blocks._replace(**dict(zip(blocks._fields[:4], reduced)))


def record_stats(x, u, dof: int) -> np.ndarray:
    """What a hit's records are reduced to, (4 + 2n,): max and min of x (T, n) at ``dof``
    (0-based) and of u (T,), the peak |x_i| of each DOF over the first and over the last tenth
    of the record. The sampled kernels compute it while they run (their ``stats``); this is it
    for the other loops' records."""
    tenth = max(x.shape[0] // 10, 1)

    def peak(part):  # max |x| per DOF, one strided row at a time: numpy's reduction over the
        # first axis of (T/10, n) took longer
        return [np.max(np.abs(part[:, i])) for i in range(part.shape[1])]

    return np.array([np.max(x[:, dof]), np.min(x[:, dof]), np.max(u), np.min(u), *peak(x[:tenth]), *peak(x[-tenth:])])


def _grows(stats, n: int) -> bool:
    """A response that ends larger than it started: the loop is unstable even if bounded.
    ``stats`` (hits, 4 + 2n) of :func:`record_stats`: any hit and DOF whose largest |x| in the
    last tenth of the record exceeds that in the first tenth."""
    return bool(np.any(stats[:, 4 + n:] > stats[:, 4:4 + n]))


def _work_arrays(setup: SimSetup, hits: int, T: int, n: int) -> tuple[np.ndarray, np.ndarray]:
    """The (x, u) arrays the hits of every case of ``setup`` are written into, made once per
    process: a fresh 16 MB pair per case cost its page faults again (≈ 5 % of the kernel time)."""
    key = ("work", hits, T, n)
    if key not in setup.scratch:
        setup.scratch[key] = (np.zeros((hits, T, n)), np.zeros((hits, T)))
    return setup.scratch[key]


def simulate_hits(setup: SimSetup, controller: control.Controller | None, scale: float = 1.0,
                  reuse: bool = False) -> dict:
    """Five (``peak_forces``) hits of the loop (or the open rig with ``controller=None``).

    ``reuse``: the sampled loop writes x and u into arrays of ``setup`` that the next call with
    ``reuse`` overwrites (:func:`run_case`, which copies what it keeps), and f_ext is the
    setup's read-only copy (:func:`_forces`); otherwise new arrays.

    Returns
    -------
    dict with x (hits, T, n) m, u (hits, T) N (applied actuator force), f_ext (hits, T) N,
    saturated (bool), max_abs_u (N, peak applied force), max_demand (N, peak commanded force
    before the saturator), diverged (bool), steps (hits,) steps completed, gap_closed (bool:
    the nonlinear DOF moved beyond its gap in some hit); ``scale`` multiplies the peak forces
    """
    loop = setup.loop
    n = setup.rig.n
    T = setup.samples
    forces = _forces(setup, scale) if reuse else setup.forces(scale)
    # the kernels always read the forces through a read-only view: a writable array is another
    # numba type, and a second compiled copy of each kernel (≈ 4 s CPU in every simulate stage
    # after the warm-up, which calls without ``reuse``)
    kernel_forces = forces.view()
    kernel_forces.setflags(write=False)
    hits = forces.shape[0]
    sampled_kernel, continuous_kernel = kernels()
    tokens = size_tokens(n)  # the rig size as compile-time constants of the kernels
    sampled = controller is not None and not loop.continuous
    x, u = _work_arrays(setup, hits, T, n) if reuse and sampled else (np.zeros((hits, T, n)), np.zeros((hits, T)))
    steps = np.zeros(hits, dtype=int)
    stats = np.zeros((hits, 4 + 2 * n))     # record_stats of each hit
    nl = setup.rig.nonlinearity
    dof = nl.dof - 1 if nl is not None else 0
    saturated = False
    demand = 0.0
    if controller is None or loop.continuous:
        if controller is None:
            plant = setup.plant if setup.plant is not None and not loop.continuous else _build_plant(setup.rig, loop.dt)
            gains = None
        else:
            rig = control.continuous_rig(setup.rig) if controller.cancel_row >= 0 else setup.rig
            plant = _build_plant(rig, loop.dt, feedback=controller.feedback_matrices())
            gains = controller
        for h in range(hits):
            y = np.zeros((T, 2 * n))
            region = _region(plant, np.zeros(2 * n))
            steps[h] = continuous_kernel(plant, region, kernel_forces[h], setup.hammer.dof, loop.dt, DIVERGENCE_BOUND, y,
                                         forced_dofs(setup.hammer.dof), *tokens)
            x[h] = y[:, :n]
            if gains is not None:
                uu = y @ np.hstack([gains.Kx, gains.Kv]).T
                if gains.cancel_row >= 0:
                    nl = gains.nonlinearity
                    d = nl.dof - 1
                    uu[:, gains.cancel_row] += nl.stiffness_force(y[:, d]) + nl.friction_force(y[:, d], y[:, n + d])
                u[h] = uu[:, 0]
                demand = max(demand, float(np.max(np.abs(uu))))
            stats[h] = record_stats(x[h], u[h], dof)
        if gains is not None and loop.force_limit is not None:
            saturated = demand > loop.force_limit   # flagged only: a continuous loop has no saturator
    else:
        blocks = _pre_without_unused_states(control.loop_blocks(controller, loop))
        nl_params = (np.array([nl.dof - 1, nl.gap_left, nl.gap_right, nl.k2, nl.eps], dtype=float)
                     if nl is not None else np.zeros(5))
        limit = loop.force_limit if loop.force_limit is not None else -1.0
        rng = np.random.default_rng(setup.sensors.seed)
        actuated = controller.actuated.astype(np.int64)
        # no filter in the pre block, no command filter, delay or shaker: the flat kernel
        static_tail = blocks.Aq.shape[0] == 0 and blocks.As.shape[0] == 0
        static = _is_differentiation(blocks, n) and static_tail
        # a filter on each sensor channel, static post and actuator blocks: the filtered kernel
        channels = _channel_blocks(blocks, n) if static_tail and not static else None
        for h in range(hits):
            noise = (rng.normal(0.0, setup.sensors.noise_rms, (T, n)) if setup.sensors.noise_rms > 0
                     else np.zeros((1, n)))
            region = _region(setup.plant, np.zeros(2 * n))
            common = (setup.plant, region, kernel_forces[h], setup.hammer.dof, actuated)
            tail = (controller.cancel_row, nl_params, limit, noise, loop.dt, DIVERGENCE_BOUND, x[h], u[h],
                    forced_dofs(setup.hammer.dof, actuated), *tokens, (0,) * actuated.size, stats[h])
            if static:
                steps[h], sat, dem = _static_kernel(*common, blocks.Cp, blocks.Dp, blocks.law, blocks.Dq,
                                                    blocks.Ds, *tail)
            elif channels is not None:
                steps[h], sat, dem = _filtered_kernel(*common, channels[0], blocks.law, blocks.Dq, blocks.Ds, *tail,
                                                      (0,) * channels[1])
            else:
                steps[h], sat, dem = sampled_kernel(*common, *blocks, *tail)
            saturated |= bool(sat)
            demand = max(demand, float(dem))
            x[h, steps[h]:] = 0.0  # a diverged hit stops early: the rest as in new arrays
            u[h, steps[h]:] = 0.0
    # from each hit's record_stats (the sampled kernels': the samples recorded; a diverged hit's
    # zero tail changes none of the answers: x starts at 0, and max(max u, −min u) ≥ 0)
    diverged = bool(np.any(steps < T)) or _grows(stats, n)
    gap_closed = bool(nl is not None and (np.max(stats[:, 0]) > nl.gap_right or np.min(stats[:, 1]) < -nl.gap_left))
    return {"x": x, "u": u, "f_ext": forces, "saturated": bool(saturated), "gap_closed": gap_closed,
            "max_abs_u": (float(np.maximum(np.max(stats[:, 2]), -np.min(stats[:, 3]))) if controller is not None
                          else 0.0),
            "max_demand": demand, "diverged": diverged, "steps": steps, "scale": scale}


def run_case(setup: SimSetup, fn: float, zeta: float, controller: control.Controller | None = None) -> dict:
    """A virtual closed-loop hammer test for one assigned (f_n, ζ): gains, prediction, hits, H1, fit.

    Returns a dict of the per-case datasets (t, x, u, f_ext of the strongest hit; freq, H11,
    H13, coherence11; Kx, Kv, poles_model) and the summary row (fn/zeta assigned, predicted,
    identified, one-mode, log-decrement, saturated, max_abs_u, diverged, stable_predicted,
    design_stable, design_margin, gap_closed, identification_agrees, and with
    ``setup.below_gap`` the pole identified from hits that keep the gaps open).
    """
    controller = controller if controller is not None else setup.controller(fn, zeta)
    pred = _predictor(setup)(controller)
    run = simulate_hits(setup, controller, reuse=True)
    result = _analyse(setup, run, fn, zeta, pred)
    stable_model = controller.stable_predicted
    result.update(Kx=controller.Kx, Kv=controller.Kv, poles_model=controller.predicted_poles,
                  design_margin=controller.margin,
                  design_stable=pred.stable if stable_model is None else stable_model)
    below = {"fn_identified": np.nan, "zeta_identified": np.nan, "gap_closed": False}
    if setup.below_gap > 0:
        below = _analyse(setup, simulate_hits(setup, controller, setup.below_gap, reuse=True), fn, zeta, pred,
                         records=False)   # its pole and gap_closed only
    result.update(fn_below_gap=below["fn_identified"], zeta_below_gap=below["zeta_identified"],
                  below_gap_closed=bool(below["gap_closed"]))
    return result


def _analyse(setup, run, fn, zeta, pred=None, records: bool = True) -> dict:
    """H1, identification and summary of one series of hits; with ``records`` also the strongest
    hit's t, x, u, f_ext (up to the first divergence) that sim.h5 stores."""
    hammer = setup.hammer
    dt = setup.loop.dt
    d = hammer.dof
    strongest = int(np.argmax(hammer.peak_forces))
    T = setup.samples
    x = run["x"]
    result = {
        "saturated": run["saturated"], "max_abs_u": run["max_abs_u"], "max_demand": run["max_demand"],
        "diverged": run["diverged"], "fn_assigned": fn, "zeta_assigned": zeta, "gap_closed": run["gap_closed"],
    }
    if records:  # x, u copies, not views: a stored hit must not keep all the hits of the run alive;
        # t and f_ext read-only views of the setup's (the same in every case: 1.6 MB a case less)
        last = int(np.min(run["steps"])) if run["diverged"] else T
        t, f_ext = _histories(setup, run["scale"])
        result.update(t=t[:last], x=x[strongest, :last].copy(), u=run["u"][strongest, :last].copy(),
                      f_ext=f_ext[:last])
    n = setup.rig.n
    third = setup.internal_index     # "H13": the nonlinear DOF (DOF 3 of the paper's rig), never the hit DOF
    kept = sorted({d, third})  # only the stored responses are transformed (the FFTs are the work)
    if run["diverged"]:
        freq = np.zeros(0)
        H = np.zeros((0, len(kept)), complex)
        coh = np.zeros((0, len(kept)))
    else:
        freq, H, coh = h1_estimate(x, run["f_ext"], dt, hammer.fmax,
                                   _force_spectrum(setup, run["f_ext"], run["scale"]), channels=kept)
    i_d, i_third = kept.index(d), kept.index(third)
    result.update(freq=freq, H11=H[:, i_d], H13=H[:, i_third], coherence11=coh[:, i_d])
    ident = {"fn": np.nan, "zeta": np.nan, "fn_onemode": np.nan, "zeta_onemode": np.nan}
    logdec = np.nan
    if fn is not None and not run["diverged"]:
        n_internal = n - setup.actuated.size
        try:
            internal = _internal_modes(setup)
            if internal.size != n_internal:  # a fit of the actuated rows only: nearest-μ rule
                internal = ()
            target = pred.assigned[0] if pred is not None and np.isfinite(pred.assigned[0]) else None
            order = fit_order(pred.poles, hammer.band[1]) if pred is not None else None
            ident = identify_assigned_mode(freq, H[:, i_d], fn, zeta, n_internal, hammer.band, internal,
                                           target=target, order=order)
        except FitError:
            pass
        pulse_end = int(math.ceil(hammer.duration / dt))
        logdec = log_decrement_damping(x[strongest, :, d], dt, start=pulse_end)
    if pred is not None and not pred.stable:  # no ζ for a loop predicted unstable: there is none to claim
        ident = dict.fromkeys(ident, np.nan)
    result.update(fn_identified=ident["fn"], zeta_identified=ident["zeta"],
                  fn_onemode=ident["fn_onemode"], zeta_onemode=ident["zeta_onemode"], zeta_logdec=logdec)
    result["identification_agrees"] = identification_agrees(result)
    if pred is not None:
        result.update(fn_predicted=float(pred.fn[0]), zeta_predicted=float(pred.zeta[0]),
                      stable_predicted=pred.stable, poles_predicted=pred.poles)
    return result


def _forces(setup: SimSetup, scale: float = 1.0) -> np.ndarray:
    """``setup.forces(scale)`` (hits, T), made once per setup and process for each hammer, rate
    and force scale and kept read-only in ``setup.scratch``: 4 MB of fresh pages a case at
    T = 10⁵ otherwise, the kernel's first reads of them page faults."""
    key = ("forces", setup.hammer, setup.loop.rate, setup.loop.dt, float(scale))
    cached = setup.scratch.get(key)
    if cached is None or cached.shape[1] != setup.samples:
        cached = setup.scratch[key] = setup.forces(scale)
        cached.setflags(write=False)
    return cached


def _force_spectrum(setup: SimSetup, f_ext, scale: float) -> np.ndarray:
    """rfft of the hits' force (hits, T//2 + 1): the same in every case, computed once per
    setup and process for each hammer, rate and force scale (a quarter of the FFT work of an H1
    estimate); kept in ``setup.scratch`` by those, ``f_ext`` being ``setup.forces(scale)``."""
    key = ("force spectrum", setup.hammer, setup.loop.rate, setup.loop.dt, float(scale))
    cached = setup.scratch.get(key)
    if cached is None or cached.shape[0] != f_ext.shape[0] or cached.shape[1] != f_ext.shape[1] // 2 + 1:
        cached = setup.scratch[key] = scipy.fft.rfft(f_ext, axis=1)
    return cached


def _predictor(setup: SimSetup) -> Predictor:
    """:func:`recepfl.control.predict` on the rig and loop of ``setup`` for every case
    (:class:`recepfl.control.prediction.Predictor`: the plant discretised once, the same bits):
    made once per setup and process, in ``setup.scratch``."""
    cached = setup.scratch.get("predictor")
    if cached is None or cached.loop is not setup.loop or cached.M is not setup.rig.M:
        rig = setup.rig
        cached = setup.scratch["predictor"] = Predictor(rig.M, rig.C, rig.K, setup.loop)
    return cached


def _internal_modes(setup: SimSetup) -> np.ndarray:
    """The zero dynamics of the controller's receptance model (rad/s,
    :func:`recepfl.control.zero_dynamics_poles`): the same in every case, computed once per setup."""
    cached = setup.scratch.get("internal modes")
    if cached is None or cached[0] is not setup.dyn_stiffness or not np.array_equal(cached[1], setup.actuated):
        poles = control.zero_dynamics_poles(*setup.dyn_stiffness, setup.actuated)
        cached = setup.scratch["internal modes"] = (setup.dyn_stiffness, np.array(setup.actuated), poles)
    return cached[2]


def _histories(setup: SimSetup, scale: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """(t (T,), f_ext (T,)) of the stored (strongest) hit, the same for every case: read-only
    arrays of ``setup.scratch`` (:func:`_forces`), made once per setup and process."""
    strongest = int(np.argmax(setup.hammer.peak_forces))
    key = ("times", setup.samples, setup.loop.dt)
    t = setup.scratch.get(key)
    if t is None:
        t = setup.scratch[key] = np.arange(setup.samples) * setup.loop.dt
        t.setflags(write=False)
    return t, _forces(setup, scale)[strongest]


def run_open_loop(setup: SimSetup) -> dict:
    """The same five hits on the rig with the controller off (t, x, f_ext, freq, H11, H13)."""
    with _one_blas_thread():
        return _analyse(setup, simulate_hits(setup, None), None, None)


def _one_blas_thread():
    """:func:`recepfl.limits.one_blas_thread` (the fits of the identification: ~25× slower with a
    multi-threaded BLAS on a busy machine)."""
    from ..limits import one_blas_thread

    return one_blas_thread()
