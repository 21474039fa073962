"""A virtual force-controlled stepped-sine test of the nonlinear rig (``recepfl synth --stepped-sine``).

The data that :mod:`recepfl.nlident` identifies the gap, k2 and ε from: a shaker at one DOF drives
the open-loop gap rig with F sin ωt at a few force levels; at every level the frequency is
stepped up through a band and back down (the state carries over from step to step, as on a real
rig, so the hardening mode shows its jump and its two branches). At each step the rig reaches its
periodic steady state: by shooting (Newton on the period map, from the previous step's state,
kept only when the orbit is stable), else — near a jump, where the branch ends — by settling in
time until the state repeats within ``settle_tol`` (at most ``max_settle_periods``; a step that
does not settle is dropped, as an analyser would). The first harmonics of the force and of the
displacements at the sensor DOFs are then taken over ``measure_periods``.

The plant is the exact piecewise-linear model of :mod:`recepfl.simulation` (eqs 7–8, gap events
and sticking located exactly), advanced in a compiled loop (:func:`_periods`; no Python loop per
time step). The force is held over each sample (zero-order hold) with ``samples_per_period``
samples per period, the sample rate chosen per step so that a period is a whole number of samples;
the held value is the sine at the middle of the sample. The first harmonic of that staircase force
is computed exactly, that of a displacement from its samples at the sample instants
(a DFT over whole periods; the aliased harmonics m ± 1 are negligible at m ≥ 64).

Phasors follow :mod:`recepfl.nonlinear`: x = a sin ωt + b cos ωt = Im(P e^{iωt}), P = a + i b.

Noise: sensor noise of standard deviation ``noise`` × the channel amplitude on every sample, white;
on a DFT over N samples it is complex Gaussian on the phasor with standard deviation
``noise`` · |P| · √(2/N) in each of the real and imaginary parts, which is how it is added here.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numba
import numpy as np
from scipy.linalg import lapack

from .errors import ConfigError
from .simulation import build_plant, fixed_step, forced_dofs, plant_step_called, region_of, size_tokens, stepper_arrays
from .tomlfile import dataclass_from_table

__all__ = ["SteppedSineConfig", "SteppedSineTest", "run_stepped_sine", "default_levels"]


@dataclass
class SteppedSineConfig:
    """The ``[stepped_sine]`` table of a rig file (every key optional).

    ``levels`` (N, force amplitudes) and ``band`` (Hz) default from the rig
    (:func:`default_levels`, :func:`default_band`).
    """

    force_dof: int | None = None            #: driven DOF (label from 1); default the nonlinear DOF
    sensor_dofs: list[int] | None = None    #: measured DOFs; default all
    levels: list[float] | None = None       #: N, force amplitudes, one up-and-down sweep each
    band: list[float] | None = None         #: [fmin, fmax] Hz
    steps: int = 41                         #: frequencies per sweep direction
    directions: list[str] = field(default_factory=lambda: ["up", "down"])
    samples_per_period: int = 64
    min_settle_periods: int = 10            #: settling in time (when shooting finds no stable orbit): at least
    max_settle_periods: int = 400           #: and at most (a step not settled by then is dropped)
    settle_tol: float = 1e-7                #: settled: the state repeats over a period within this (× gap)
    measure_periods: int = 4
    noise: float = 1e-2                     #: sensor noise std / channel amplitude, per sample
    force_noise: float = 1e-2               #: force channel noise std / its amplitude
    seed: int = 1

    @classmethod
    def from_table(cls, table: dict, where: str = "[stepped_sine]") -> "SteppedSineConfig":
        return dataclass_from_table(cls, table, where)

    def validate(self, n_dofs: int, where: str = "[stepped_sine]"):
        checks = [
            (self.levels is None or (len(self.levels) > 0 and all(np.isfinite(v) and v > 0 for v in self.levels)),
             "levels must be positive force amplitudes in N"),
            (self.band is None or (len(self.band) == 2 and 0 < self.band[0] < self.band[1]), "band must be [fmin, fmax] with 0 < fmin < fmax"),
            (int(self.steps) >= 2, "steps must be at least 2"),
            (len(self.directions) > 0 and all(d in ("up", "down") for d in self.directions),
             "directions must be a list of \"up\" and \"down\""),
            (int(self.samples_per_period) >= 16, "samples_per_period must be at least 16"),
            (1 <= int(self.min_settle_periods) <= int(self.max_settle_periods),
             "need 1 <= min_settle_periods <= max_settle_periods"),
            (int(self.measure_periods) >= 1, "measure_periods must be at least 1"),
            (0 < self.settle_tol < 1e-2, "settle_tol must lie in (0, 0.01)"),
            (self.noise >= 0 and self.force_noise >= 0, "noise levels must not be negative"),
        ]
        for ok, message in checks:
            if not ok:
                raise ConfigError(f"{where}: {message}")
        for d in ([self.force_dof] if self.force_dof is not None else []) + list(self.sensor_dofs or []):
            if not 1 <= int(d) <= n_dofs:
                raise ConfigError(f"{where}: DOF {d} is outside the rig's DOFs 1..{n_dofs}")


@dataclass
class SteppedSineTest:
    """The simulated test, one row per step in test order.

    freq (S,) Hz; force (S,) complex first harmonic of the force, N; response (S, m) complex first
    harmonics of the displacements at ``sensor_dofs``, m; clean_force, clean_response without noise;
    sweep (S,) int, the sweep number from 1; level (S,) N, the commanded amplitude; direction (S,)
    +1 up, −1 down; settling (S,) relative change of |P| at the force DOF over the measuring
    periods; stuck (S,) fraction of the measured samples with the nonlinear DOF stuck;
    settle_periods (S,) periods waited before measuring; dropped: steps left out because they did
    not settle within ``max_settle_periods`` (near a jump the response may not be periodic).
    """

    config: SteppedSineConfig
    force_dof: int
    sensor_dofs: list[int]
    freq: np.ndarray
    force: np.ndarray
    response: np.ndarray
    clean_force: np.ndarray
    clean_response: np.ndarray
    sweep: np.ndarray
    level: np.ndarray
    direction: np.ndarray
    settling: np.ndarray
    stuck: np.ndarray
    settle_periods: np.ndarray
    dropped: int = 0

    def info(self) -> dict:
        return {"config": asdict(self.config), "force_dof": self.force_dof, "sensor_dofs": self.sensor_dofs,
                "steps": int(self.freq.size), "max_settling": float(np.max(self.settling)),
                "max_stuck_fraction": float(np.max(self.stuck)), "dropped_steps": int(self.dropped),
                "settle_periods_mean": float(np.mean(self.settle_periods))}


@numba.njit(cache=True)
def _periods(p, y, r, amp, omega, m, count, j, tok):
    """Advance ``count`` periods of the stepped sine in compiled code; ``y`` is advanced in place.

    The force at DOF ``j`` is amp·sin(ω(t_k + dt/2)) held over [t_k, t_k + dt], dt = 2π/(ω m),
    t_k = k dt from the start of each period. Returns the region at the end, the per-period phasors
    (count, n) of the displacements, (2/m) Σ x_k (sin ωt_k + i cos ωt_k), and the number of samples
    spent with the nonlinear DOF stuck.

    The plant is stepped as the closed-loop kernels step it (:func:`~recepfl.plantstep.fixed_step`
    inlined, :func:`~recepfl.plantstep.plant_step_called` on a step with a possible event;
    ``tok`` = (forced, ytok, ftok) of :func:`_tokens`: the force DOF and the rig size): the
    same step as ``plant_step``, bit for bit, that links the plant code the warm-up compiled
    instead of compiling its own copy of it.
    """
    forced, ytok, ftok = tok
    N = len(ytok)
    n = len(ftok)
    dt = 2.0 * math.pi / (omega * m)
    f = np.zeros(n)
    aff, nonlinear, fast, out = stepper_arrays(p, dt)
    per = np.zeros((count, n), dtype=np.complex128)
    stuck = 0
    for period in range(count):
        for k in range(m):
            phase = 2.0 * math.pi * k / m
            e = complex(math.sin(phase), math.cos(phase)) * (2.0 / m)
            for i in range(n):
                per[period, i] += y[i] * e
            if r >= 5:
                stuck += 1
            f[j] = amp * math.sin(phase + math.pi / m)
            if not (fast and fixed_step(aff, nonlinear, r, y, f, out, N, n, forced)):
                r = plant_step_called(p, y, r, f, dt)
    return r, per, stuck


def _period_map(p, state, f0, amp, omega, m, j, tok):
    """The state one period of the stepped sine after ``state`` (a period start), by :func:`_periods`."""
    z = state.copy()
    _periods(p, z, region_of(p, z, f0), amp, omega, m, 1, j, tok)
    return z


def _monodromy(p, z, image, f0, amp, omega, m, j, step_scale, tok):
    """The monodromy matrix: the period map's Jacobian at ``z`` (image its value there) by forward
    differences of step 1e-6 × ``step_scale``."""
    n2 = z.size
    J = np.empty((n2, n2))
    for c in range(n2):
        dz = z.copy()
        h = 1e-6 * step_scale[c]
        dz[c] += h
        J[:, c] = (_period_map(p, dz, f0, amp, omega, m, j, tok) - image) / h
    return J


def _shoot(p, y, J, have_jacobian, amp, omega, m, j, step_scale, tol, tok):
    """Chord-Newton shooting for the periodic orbit (see :func:`_steady_state`).

    Each period map is a call of the compiled :func:`_periods` (64 samples, ~10 µs; a Jacobian
    2n + 1 of them); the at most 12 Newton iterations run here, with the LAPACK routines numba's
    ``np.linalg.solve`` and ``eigvals`` call (dgesv, zgeev of scipy's LAPACK: the same numbers).
    One compiled function instead of four and no compiled linear algebra: a fresh clone compiles
    the stepped sine in ~1 s instead of ~12 s (the plant's step comes from the warm-up's cache). Returns (state, Jacobian, status): status 1 a stable
    orbit, 0 none found, unstable, or a singular or non-finite Newton system.
    """
    n2 = y.size
    f0 = np.zeros(n2 // 2)
    f0[j] = amp * math.sin(math.pi / m)
    z = y.copy()
    eye = np.eye(n2)
    for iteration in range(12):
        image = _period_map(p, z, f0, amp, omega, m, j, tok)
        worst = float(np.max(np.abs(image - z) / step_scale))
        if worst < tol:
            if not have_jacobian:
                J = _monodromy(p, z, image, f0, amp, omega, m, j, step_scale, tok)
            if not np.all(np.isfinite(J)):
                return z, J, 0
            mu, _, _, info = lapack.zgeev(J.astype(np.complex128), compute_vl=0, compute_vr=0)
            if info == 0 and np.max(np.abs(mu)) < 1.0:
                return image, J, 1
            return z, J, 0
        if not have_jacobian or iteration == 3 or iteration == 7:
            J = _monodromy(p, z, image, f0, amp, omega, m, j, step_scale, tok)
            have_jacobian = True
        a, b = J - eye, image - z
        if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
            return z, J, 0
        _, _, dz, info = lapack.dgesv(a, b)
        if info != 0:   # singular: fall back to settling
            return z, J, 0
        z = z - dz
    return z, J, 0


def _tokens(plant, j) -> tuple:
    """(forced, ytok, ftok) of :func:`_periods`: the driven DOF ``j`` (the only non-zero force entry)
    and the rig size as compile-time constants (:func:`~recepfl.plantstep.size_tokens`)."""
    return (forced_dofs(j), *size_tokens(plant.n))


def _steady_state(plant, y, amp, omega, m, j, config, scale, jacobian=None):
    """The periodic response from ``y`` (the previous step's state): shooting, else settling in time.

    Newton on the period map y ↦ Φ(y) (a chord method: the Jacobian, the monodromy matrix, comes
    from finite differences, is carried over from the previous step and recomputed only when the
    iteration is slow); the orbit is kept only when it is stable (all Floquet multipliers inside
    the unit circle), because a rig cannot sit on an unstable one. Otherwise (near a jump, where
    the branch ends) the rig is left to settle in time for up to ``max_settle_periods``, as a real
    test would. Returns (state at a period start, settled periods in time, True when settled, the
    Jacobian for the next step).
    """
    n2 = y.size
    step_scale = np.concatenate([np.full(n2 // 2, scale), np.full(n2 // 2, scale * omega)])
    have = jacobian is not None
    J = jacobian if have else np.zeros((n2, n2))
    z, J, status = _shoot(plant, y, J, have, amp, omega, m, j, step_scale, float(config.settle_tol), _tokens(plant, j))
    if status == 1:
        return z, 0, True, J
    f0 = np.zeros(n2 // 2)
    f0[j] = amp * math.sin(math.pi / m)
    tol = config.settle_tol
    # no stable orbit near the previous one: settle in time
    z = y.copy()
    r = region_of(plant, z, f0)
    previous = None
    quiet = 0
    for period in range(1, int(config.max_settle_periods) + 1):
        r, per, _ = _periods(plant, z, r, amp, omega, m, 1, j, _tokens(plant, j))
        if previous is not None:
            change = np.max(np.abs(per[0] - previous)) / max(np.max(np.abs(per[0])), 1e-300)
            quiet = quiet + 1 if change < tol else 0
        previous = per[0]
        if quiet >= 3 and period >= int(config.min_settle_periods):
            return z, period, True, None
    return z, int(config.max_settle_periods), False, None


def warm_up(rig, m: int = 16) -> None:
    """Compile (or load from numba's cache) :func:`_periods` on ``rig``'s size: one period of a
    stepped sine at the nonlinear DOF (``python -m recepfl.closedloop.warmup``, beside the first
    stages of ``make report``). A rig without a nonlinearity has no stepped-sine test: nothing."""
    if rig.nonlinearity is None:
        return
    j = rig.nonlinearity.dof - 1
    omega = 2 * np.pi * default_band(rig)[0]
    plant = build_plant(rig, 2 * np.pi / (omega * m))
    y = np.zeros(2 * rig.n)
    _periods(plant, y, region_of(plant, y), 1e-3, float(omega), m, 1, j, _tokens(plant, j))


def staircase_phasor(amp: float, m: int) -> complex:
    """Exact first harmonic a + i b of the held force amp·sin(ω(t_k + dt/2)) on [t_k, t_k + dt].

    (2/T) ∫ f (sin ωt + i cos ωt) dt = (2/T) Σ F_k i e^{−iωt_k} (1 − e^{−iωdt})/(iω).
    """
    k = np.arange(m)
    phase = 2 * np.pi * k / m
    F = amp * np.sin(phase + np.pi / m)
    d = 2 * np.pi / m
    return complex((2.0 / m) * np.sum(F * np.exp(-1j * phase)) * (1 - np.exp(-1j * d)) / d)


def default_band(rig, margin: float = 0.12):
    """[fmin, fmax] Hz around the nonlinear mode: its open frequency −12 %, its closed frequency +12 %."""
    from .nonlinear import GapDescribingFunction
    from .steppedsine import nonlinear_mode_band

    nl = GapDescribingFunction.from_rig(rig.nonlinearity)
    lo, hi = nonlinear_mode_band(rig.M, rig.K, nl, margin=0.0)
    return [float(lo * (1 - margin)), float(hi * (1 + margin))]


def default_levels(rig, force_dof: int, band, count: int = 4) -> list[float]:
    """Force amplitudes (N): the lowest keeps the linear rig below 0.6 g over the band, the others ×4 each.

    The top level (×64) closes the gaps far beyond g on the resonant branch, so the data span
    the amplitudes from below the gap to many times the gap.
    """
    nl = rig.nonlinearity
    freq = np.linspace(band[0], band[1], 4001)
    H = rig.receptance(freq)[:, nl.dof - 1, force_dof - 1]
    low = 0.6 * nl.gap / float(np.max(np.abs(H)))
    return [float(low * 4.0 ** k) for k in range(count)]


def warn_doubts(rig, config: SteppedSineConfig, force_dof: int, band, levels, where: str = "[stepped_sine]") -> None:
    """One-line :class:`~recepfl.errors.RecepflWarning` s on a test that is valid but cannot identify
    the gap (usually a value in the wrong unit): a band that misses the nonlinear mode (from its
    open to its closed frequency, :func:`~recepfl.steppedsine.nonlinear_mode_band`), levels whose
    largest linear response max |H_dj| F over the band stays below the gap, noise of 10 % or more."""
    import warnings

    from .errors import RecepflWarning
    from .nonlinear import GapDescribingFunction
    from .steppedsine import nonlinear_mode_band

    nl = rig.nonlinearity
    lo, hi = nonlinear_mode_band(rig.M, rig.K, GapDescribingFunction.from_rig(nl), margin=0.0)
    doubts = []
    if band[1] < lo or band[0] > hi:
        doubts.append(f"band {band[0]:g}–{band[1]:g} Hz misses the nonlinear mode ({lo:.4g}–{hi:.4g} Hz, gaps open to "
                      "closed): the band is in Hz")
    freq = np.linspace(band[0], band[1], 2001)
    reach = float(np.max(np.abs(rig.receptance(freq)[:, nl.dof - 1, force_dof - 1]))) * max(levels)
    if reach < nl.gap:
        doubts.append(f"the largest level {max(levels):g} N drives the linear rig to {reach:.3g} m at most at DOF "
                      f"{nl.dof}, below the gap {nl.gap:g} m: no step will reach it (levels are in N)")
    doubts += [f"{name} = {getattr(config, name):g}: noise of {100 * getattr(config, name):.3g} % of the channel "
               "amplitude; it is a ratio (0.01 for 1 %)" for name in ("noise", "force_noise") if getattr(config, name) >= 0.1]
    for doubt in doubts:
        warnings.warn(f"{where}: {doubt}", RecepflWarning, stacklevel=3)


def run_stepped_sine(rig, config: SteppedSineConfig, progress=None) -> SteppedSineTest:
    """Simulate the stepped-sine test of the rig (module docstring).

    Parameters
    ----------
    rig : :class:`recepfl.rig.Rig` with a nonlinearity
    config : the ``[stepped_sine]`` settings

    Returns
    -------
    SteppedSineTest
    """
    if rig.nonlinearity is None:
        raise ConfigError("the stepped-sine test needs a rig with a [nonlinearity] table")
    config.validate(rig.n)
    force_dof = int(config.force_dof or rig.nonlinearity.dof)
    sensors = [int(d) for d in (config.sensor_dofs or range(1, rig.n + 1))]
    band = list(config.band) if config.band else default_band(rig)
    levels = list(config.levels) if config.levels else default_levels(rig, force_dof, band)
    warn_doubts(rig, config, force_dof, band, levels, f"{rig.path}: [stepped_sine]" if rig.path else "[stepped_sine]")
    m = int(config.samples_per_period)
    grid = np.linspace(band[0], band[1], int(config.steps))
    rows = []
    n = rig.n
    y = np.zeros(2 * n)

    sweep = 0
    dropped = 0
    jacobian = None
    for level in levels:
        for direction in config.directions:
            sweep += 1
            freqs = grid if direction == "up" else grid[::-1]
            for s, f in enumerate(freqs):
                omega = 2 * np.pi * f
                plant = build_plant(rig, 2 * np.pi / (omega * m))
                y, settled, ok, jacobian = _steady_state(plant, y, float(level), float(omega), m, force_dof - 1,
                                                         config, rig.nonlinearity.gap, jacobian)
                r = region_of(plant, y)
                r, per, stuck = _periods(plant, y, r, float(level), float(omega), m,
                                         int(config.measure_periods), force_dof - 1, _tokens(plant, force_dof - 1))
                if not ok:
                    dropped += 1
                    continue
                P = per.mean(axis=0)
                amp = np.abs(per[:, force_dof - 1])
                rows.append((f, staircase_phasor(level, m), P, sweep, level, 1 if direction == "up" else -1,
                             float(np.ptp(amp) / max(amp.mean(), 1e-300)),
                             stuck / (m * int(config.measure_periods)), settled))
            if progress:
                progress(f"stepped sine: sweep {sweep} ({direction}, {level:.4g} N) done")
    if not rows:
        raise ConfigError("stepped sine: no step settled (raise max_settle_periods or settle_tol)")
    freq = np.array([row[0] for row in rows])
    force = np.array([row[1] for row in rows])
    response = np.array([row[2] for row in rows])[:, np.asarray(sensors) - 1]
    N = m * int(config.measure_periods)
    rng = np.random.default_rng(config.seed)
    scale = math.sqrt(2.0 / N)

    def noisy(P, level):
        noise = rng.standard_normal(P.shape) + 1j * rng.standard_normal(P.shape)
        return P + level * scale * np.abs(P) * noise

    return SteppedSineTest(
        config=config, force_dof=force_dof, sensor_dofs=sensors, freq=freq,
        force=noisy(force, config.force_noise), response=noisy(response, config.noise),
        clean_force=force, clean_response=response,
        sweep=np.array([row[3] for row in rows]), level=np.array([row[4] for row in rows]),
        direction=np.array([row[5] for row in rows]), settling=np.array([row[6] for row in rows]),
        stuck=np.array([row[7] for row in rows]), settle_periods=np.array([row[8] for row in rows]),
        dropped=dropped)
