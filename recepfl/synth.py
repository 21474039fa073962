"""A virtual hammer test of the linear rig (setting springs removed, as in the paper).

Roving hammer over the ``hammer_dofs``, accelerometers on the ``sensor_dofs``, ``hits`` hits
per DOF of different strengths (half-sine force pulses of a few ms), sensor noise, a fixed
seed. The acquisition is an ideal linear-phase anti-alias filter G (flat to ``passband``,
raised-cosine roll-off to zero at the Nyquist frequency) followed by sampling at
``sample_rate``.

The response is exact: the filtered force and acceleration are band-limited (G = 0 from
Nyquist on), so their samples follow from the spectra on a DFT grid with no aliasing,

    f_k = IDFT[G(ω) F(ω)],   a_k = IDFT[G(ω) (−ω²) H(iω) F(ω)],

with F the closed-form Fourier transform of the half-sine pulse and H = (K − ω²M + iωC)⁻¹ the
exact receptance of the linear rig; the grid is ``pad`` times the record long, so that the
periodic wrap-around of the decaying response is below 1e-12 of its peak. Every hit and
channel is one vectorised FFT.

The H1 accelerance FRFs with coherence are made by :func:`recepfl.io.h1_estimate` with a force
window and an exponential window e^{−σ_w t}, σ_w = −ln(``exp_window_end``)/T (DESIGN.md
point 1: every pole of the windowed FRFs is shifted by −σ_w; σ_w is written into each FRF set's
id2 line, ``sigma_w=…``, and into ``synth.json``).

Files written (``write_outputs``): ``time_ascii.uff`` and ``time_bin.uff`` (UFF58 function
type 1: force, ordinate 13, N; acceleration, ordinate 12, m/s²; node = DOF, direction +3;
load case = hit number 1…D·h, version = hit number at that DOF), ``frf_ascii.uff`` and
``frf_bin.uff`` (function type 4 accelerance, ordinate 12 / denominator 13, response node =
output DOF, reference node = hammer DOF; function type 6 coherence), ``frf.csv`` (layout in
docs/import.md) and ``synth.json`` (the settings, σ_w, the seed).
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from . import io, uff
from .errors import ConfigError
from .rig import Rig
from .tomlfile import dataclass_from_table


@dataclass
class SynthConfig:
    """Settings of the virtual hammer test (the ``[synth]`` table of the rig file)."""

    sample_rate: float = 128.0          #: Hz, after the anti-alias filter
    record_length: float = 32.0         #: s per hit
    pretrigger: float = 0.25            #: s before the hit in each record
    passband: float = 50.0              #: Hz, anti-alias filter flat up to here
    hammer_dofs: list = field(default_factory=lambda: [1, 2, 3])
    sensor_dofs: list = field(default_factory=lambda: [1, 2, 3])
    hits: int = 5
    peak_force: float = 100.0           #: N, the middle hit; the others from 0.6× to 1.4×
    pulse_duration: float = 0.003       #: s, half-sine contact time (harder hits a little shorter)
    noise: float = 3e-6                 #: sensor noise std / peak of the channel's noise-free signal (~110 dB)
    force_noise: float = 3e-6           #: force channel noise std / its peak
    exp_window_end: float = 0.05        #: exponential window value at the record end (1 = none)
    seed: int = 1
    pad: int = 4                        #: DFT grid length / record length

    @property
    def n_samples(self) -> int:
        return int(round(self.record_length * self.sample_rate))

    @property
    def window_decay(self) -> float:
        """σ_w = −ln(w_end)/T (1/s), DESIGN.md point 1."""
        return -math.log(self.exp_window_end) / self.record_length if self.exp_window_end < 1 else 0.0

    @classmethod
    def from_table(cls, table: dict, where: str = "[synth]") -> "SynthConfig":
        config = dataclass_from_table(cls, table, where)
        config.validate(where)
        return config

    def validate(self, where: str = "[synth]", n_dofs: int | None = None):
        checks = [
            (self.sample_rate > 0, "sample_rate must be positive"),
            (self.record_length > 0, "record_length must be positive"),
            (0 <= self.pretrigger < self.record_length / 2, "pretrigger must lie in [0, record_length/2)"),
            (0 < self.passband < self.sample_rate / 2, "passband must lie below the Nyquist frequency"),
            (int(self.hits) >= 1, "hits must be at least 1"),
            (self.peak_force > 0, "peak_force must be positive"),
            (0 < self.pulse_duration < self.record_length / 10, "pulse_duration must be positive and short"),
            (self.noise >= 0 and self.force_noise >= 0, "noise levels must not be negative"),
            (0 < self.exp_window_end <= 1, "exp_window_end must lie in (0, 1]"),
            (int(self.pad) >= 2, "pad must be at least 2"),
            (len(self.hammer_dofs) > 0 and len(self.sensor_dofs) > 0, "hammer_dofs and sensor_dofs must not be empty"),
        ]
        for ok, message in checks:
            if not ok:
                raise ConfigError(f"{where}: {message}")
        if n_dofs is not None:
            for d in list(self.hammer_dofs) + list(self.sensor_dofs):
                if not 1 <= int(d) <= n_dofs:
                    raise ConfigError(f"{where}: DOF {d} is outside the rig's DOFs 1..{n_dofs}")


@dataclass
class HammerTest:
    """The simulated records.

    t : (N,) s; force : (D, h, N) N; accel : (D, h, c, N) m/s² (noisy); clean_force, clean_accel
    the noise-free ones; strengths : (D, h) peak forces; durations : (D, h) s.
    """

    config: SynthConfig
    t: np.ndarray
    force: np.ndarray
    accel: np.ndarray
    clean_force: np.ndarray
    clean_accel: np.ndarray
    strengths: np.ndarray
    durations: np.ndarray
    hit_times: np.ndarray


def half_sine_spectrum(omega, peak, duration, delay=0.0):
    """Fourier transform ∫ f(t) e^{−iωt} dt of f = peak·sin(πt/τ) on [0, τ], delayed by ``delay``.

    F(ω) = peak (π/τ)(1 + e^{−iωτ}) / ((π/τ)² − ω²), with the limit −i peak τ/2 at ω = π/τ.
    omega : (...) rad/s; peak, duration, delay broadcast against it.
    """
    omega = np.asarray(omega, dtype=float)
    a = np.pi / np.asarray(duration, dtype=float)
    denominator = a ** 2 - omega ** 2
    singular = np.abs(denominator) < 1e-9 * a ** 2
    safe = np.where(singular, 1.0, denominator)
    spectrum = np.where(singular, -0.5j * duration, a * (1 + np.exp(-1j * omega * duration)) / safe)
    return peak * spectrum * np.exp(-1j * omega * delay)


def antialias_gain(freq, passband, nyquist):
    """Zero-phase anti-alias filter: 1 to ``passband``, raised cosine to 0 at ``nyquist`` and above."""
    freq = np.abs(np.asarray(freq, dtype=float))
    x = np.clip((freq - passband) / (nyquist - passband), 0.0, 1.0)
    return 0.5 * (1 + np.cos(np.pi * x))


def response_to_pulses(rig: Rig, fs: float, n_samples: int, hammer_dofs, sensor_dofs, strengths, durations,
                       hit_times, quantity: str = "acceleration", gain=None, pad: int = 4):
    """Exact sampled responses of the linear rig to half-sine hits (module docstring).

    strengths, durations, hit_times : (D, h), one row per hammer DOF. ``gain`` is the filter
    G(f) (callable) or None for none. Returns force (D, h, N) and response (D, h, c, N) in N
    and m, m/s or m/s² (``quantity`` displacement, velocity, acceleration).
    """
    L = pad * n_samples
    dt = 1.0 / fs
    freq = np.fft.rfftfreq(L, dt)
    omega = 2 * np.pi * freq
    G = np.ones_like(freq) if gain is None else gain(freq)
    F = half_sine_spectrum(omega, np.asarray(strengths)[..., None], np.asarray(durations)[..., None],
                           np.asarray(hit_times)[..., None]) * G              # (D, h, Fl)
    H = rig.receptance(freq)                                                   # (Fl, n, n)
    power = {"displacement": 0, "velocity": 1, "acceleration": 2}[quantity]
    H_q = H * ((1j * omega) ** power)[:, None, None]
    sensors = np.asarray(sensor_dofs) - 1
    hammers = np.asarray(hammer_dofs) - 1
    columns = np.transpose(H_q[:, sensors][:, :, hammers], (2, 1, 0))         # (D, c, Fl)
    R = columns[:, None, :, :] * F[:, :, None, :]                              # (D, h, c, Fl)
    force = np.fft.irfft(F / dt, n=L, axis=-1)[..., :n_samples]
    response = np.fft.irfft(R / dt, n=L, axis=-1)[..., :n_samples]
    return force, response


def warn_doubts(rig: Rig, config: SynthConfig, where: str = "[synth]") -> None:
    """One-line :class:`~recepfl.errors.RecepflWarning` s on settings that are valid but would not
    show the rig's modes (usually a value in the wrong unit): an anti-alias ``passband`` below the
    highest mode, a hammer pulse so long that its spectrum (a half-sine of duration τ: first zero
    at 1.5/τ, :func:`half_sine_spectrum`) vanishes below the highest mode (ms given as s), a noise
    level of 10 % of the channel's peak or more (a percentage given as a ratio)."""
    import warnings

    from .errors import RecepflWarning
    from .modal import modal_from_mck

    top = float(np.max(modal_from_mck(rig.M, rig.C, rig.K).fn))
    doubts = []
    if config.passband < top:
        doubts.append(f"passband = {config.passband:g} Hz lies below the rig's highest mode ({top:.4g} Hz): the "
                      "FRFs will not show it; raise sample_rate and passband")
    zero = 1.5 / (1.2 * config.pulse_duration)       # the longest hits are 1.1 × τ (+3 % scatter)
    if zero < top:
        doubts.append(f"pulse_duration = {config.pulse_duration:g} s: the hammer's force spectrum falls to zero at "
                      f"{zero:.3g} Hz, below the rig's highest mode ({top:.4g} Hz); the duration is in s (3 ms = 0.003)")
    for name in ("noise", "force_noise"):
        if getattr(config, name) >= 0.1:
            doubts.append(f"{name} = {getattr(config, name):g}: noise of {100 * getattr(config, name):.3g} % of the "
                          "channel's peak; it is a ratio (3e-6 for 110 dB)")
    for doubt in doubts:
        warnings.warn(f"{where}: {doubt}", RecepflWarning, stacklevel=3)


def hammer_test(rig: Rig, config: SynthConfig) -> HammerTest:
    """Simulate the hammer test of the linear rig (module docstring)."""
    config.validate(n_dofs=rig.n)
    warn_doubts(rig, config, f"{rig.path}: [synth]" if rig.path is not None else "[synth]")
    rng = np.random.default_rng(config.seed)
    D, h = len(config.hammer_dofs), int(config.hits)
    levels = np.linspace(0.6, 1.4, h) if h > 1 else np.ones(1)
    strengths = config.peak_force * levels[None, :] * (1 + 0.05 * rng.standard_normal((D, h)))
    durations = config.pulse_duration * (1.1 - 0.2 * (levels[None, :] - 0.6) / 0.8) \
        * (1 + 0.03 * rng.standard_normal((D, h)))
    hit_times = config.pretrigger + 0.01 * rng.random((D, h))
    fs, N = config.sample_rate, config.n_samples
    gain = lambda f: antialias_gain(f, config.passband, fs / 2)  # noqa: E731
    force, accel = response_to_pulses(rig, fs, N, config.hammer_dofs, config.sensor_dofs, strengths, durations,
                                      hit_times, "acceleration", gain, config.pad)
    force_peak = np.max(np.abs(force), axis=-1, keepdims=True)
    accel_peak = np.max(np.abs(accel), axis=-1, keepdims=True)
    noisy_force = force + config.force_noise * force_peak * rng.standard_normal(force.shape)
    noisy_accel = accel + config.noise * accel_peak * rng.standard_normal(accel.shape)
    return HammerTest(config, np.arange(N) / fs, noisy_force, noisy_accel, force, accel, strengths, durations,
                      hit_times)


def frfs_of(test: HammerTest):
    """H1 accelerance and coherence of the test, windows as in the config.

    Returns freq (F,), A (F, c, D) complex in (m/s²)/N, coherence (F, c, D).
    """
    config = test.config
    dt = 1.0 / config.sample_rate
    columns, coherences = [], []
    for d in range(len(config.hammer_dofs)):
        freq, A, coh = io.h1_estimate(test.force[d], test.accel[d], dt, config.window_decay)
        columns.append(A)
        coherences.append(coh)
    return freq, np.stack(columns, axis=-1), np.stack(coherences, axis=-1)


def write_outputs(test: HammerTest, folder: str | Path, rig_path: str = "") -> list[Path]:
    """Write the UFF58 (ascii and binary), CSV and JSON files of the test into ``folder``."""
    folder = Path(folder)
    config = test.config
    dt = 1.0 / config.sample_rate
    time_sets = {False: [], True: []}
    case = 0
    for d, hammer in enumerate(config.hammer_dofs):
        for k in range(int(config.hits)):
            case += 1
            for binary in (False, True):
                common = dict(func_type=uff.FUNC_TIME, abscissa_min=0.0, abscissa_inc=dt, binary=binary,
                              load_case=case, version=k + 1, ref_node=int(hammer), ref_dir=3)
                time_sets[binary].append(uff.dataset_58(
                    data=test.force[d, k], rsp_node=int(hammer), rsp_dir=3, ordinate=uff.FORCE,
                    id1=f"hammer DOF {hammer} hit {k + 1}: force", func_id=case, **common))
                for c, sensor in enumerate(config.sensor_dofs):
                    time_sets[binary].append(uff.dataset_58(
                        data=test.accel[d, k, c], rsp_node=int(sensor), rsp_dir=3, ordinate=uff.ACCELERATION,
                        id1=f"hammer DOF {hammer} hit {k + 1}: acceleration DOF {sensor}", func_id=case, **common))
    freq, A, coherence = frfs_of(test)
    sigma = config.window_decay
    tag = f"recepfl synth H1, exponential window sigma_w={sigma:.10g} 1/s"
    frf_sets = {False: [], True: []}
    for binary in (False, True):
        for d, hammer in enumerate(config.hammer_dofs):
            for c, sensor in enumerate(config.sensor_dofs):
                common = dict(abscissa_min=float(freq[0]), abscissa_inc=float(freq[1] - freq[0]), binary=binary,
                              rsp_node=int(sensor), rsp_dir=3, ref_node=int(hammer), ref_dir=3, id2=tag)
                frf_sets[binary].append(uff.dataset_58(
                    func_type=uff.FUNC_FRF, data=A[:, c, d], ordinate=uff.ACCELERATION, denominator=uff.FORCE,
                    id1=f"H1 accelerance {sensor}:+3/{hammer}:+3", **common))
                frf_sets[binary].append(uff.dataset_58(
                    func_type=uff.FUNC_COHERENCE, data=coherence[:, c, d], ordinate=0,
                    id1=f"coherence {sensor}:+3/{hammer}:+3", **common))
    written = [
        uff.write(folder / "time_ascii.uff", time_sets[False]),
        uff.write(folder / "time_bin.uff", time_sets[True]),
        uff.write(folder / "frf_ascii.uff", frf_sets[False]),
        uff.write(folder / "frf_bin.uff", frf_sets[True]),
    ]
    keys = [(int(s), 3, int(hm), 3) for hm in config.hammer_dofs for s in config.sensor_dofs]
    frfs = {key: A[:, c, d] for d, _ in enumerate(config.hammer_dofs) for c, _ in enumerate(config.sensor_dofs)
            for key in [(int(config.sensor_dofs[c]), 3, int(config.hammer_dofs[d]), 3)]}
    cohs = {key: coherence[:, c, d] for d, _ in enumerate(config.hammer_dofs)
            for c, _ in enumerate(config.sensor_dofs)
            for key in [(int(config.sensor_dofs[c]), 3, int(config.hammer_dofs[d]), 3)]}
    assert set(frfs) == set(keys)
    written.append(io.write_csv(folder / "frf.csv", freq, frfs, cohs, quantity="accelerance", window_decay=sigma,
                                comment="recepfl synth: H1 accelerance (m/s2)/N and coherence"))
    info = {"rig": str(rig_path), "config": asdict(config), "window_decay": sigma,
            "n_samples": config.n_samples, "df": float(freq[1] - freq[0]),
            "strengths_N": test.strengths.tolist(), "pulse_durations_s": test.durations.tolist(),
            "hit_times_s": test.hit_times.tolist()}
    path = folder / "synth.json"
    path.write_text(json.dumps(info, indent=2) + "\n")
    written.append(path)
    return written
