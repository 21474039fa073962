"""recepfl.synth: the virtual hammer test of the linear rig."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner
from scipy.integrate import quad, solve_ivp

from recepfl import synth
from recepfl.cli import main
from recepfl.errors import ConfigError

from conftest import PIPELINES

RIG_TOML = PIPELINES / "gap_rig.toml"


@pytest.mark.parametrize("omega", [0.0, 10.0, 400.0, np.pi / 0.003, 2500.0])
def test_half_sine_spectrum_against_quadrature(omega):
    peak, tau, delay = 80.0, 0.003, 0.2
    f = lambda t: peak * np.sin(np.pi * t / tau)  # noqa: E731
    re = quad(lambda t: f(t) * np.cos(omega * (t + delay)), 0, tau, epsabs=1e-14)[0]
    im = -quad(lambda t: f(t) * np.sin(omega * (t + delay)), 0, tau, epsabs=1e-14)[0]
    value = synth.half_sine_spectrum(omega, peak, tau, delay)
    assert value == pytest.approx(re + 1j * im, rel=1e-9, abs=1e-12)


def test_response_matches_time_integration(rig):
    """Displacement of the linear rig to one half-sine hit at DOF 2: the spectral synthesis
    against a tight solve_ivp of M ẍ + C ẋ + K x = f(t) (independent reference)."""
    fs, T, pad = 2048.0, 4.0, 16
    N = int(fs * T)
    peak, tau, t0 = 100.0, 0.004, 0.1
    force, x = synth.response_to_pulses(rig, fs, N, [2], [1, 2, 3], [[peak]], [[tau]], [[t0]],
                                        quantity="displacement", gain=None, pad=pad)
    n = rig.n
    Minv = np.linalg.inv(rig.M)

    def rhs(t, y):
        f = np.zeros(n)
        if t0 <= t <= t0 + tau:
            f[1] = peak * np.sin(np.pi * (t - t0) / tau)
        return np.concatenate([y[n:], Minv @ (f - rig.C @ y[n:] - rig.K @ y[:n])])

    t = np.arange(N) / fs
    during = t <= t0 + tau
    first = solve_ivp(rhs, (0, t0 + tau), np.zeros(2 * n), rtol=1e-10, atol=1e-14, method="DOP853",
                      max_step=tau / 20, dense_output=True)
    after = solve_ivp(rhs, (t0 + tau, t[-1]), first.y[:, -1], t_eval=t[~during], rtol=1e-10, atol=1e-14,
                      method="DOP853")
    reference = np.concatenate([first.sol(t[during])[:n], after.y[:n]], axis=1)          # (n, N)
    scale = np.abs(reference).max()
    # what is left is the aliasing of the unfiltered pulse above 1 kHz (displacement falls as 1/ω²)
    assert np.max(np.abs(x[0, 0] - reference)) < 2e-4 * scale
    # the sampled force carries the pulse's impulse 2 P τ / π
    assert np.sum(force[0, 0]) / fs == pytest.approx(2 * peak * tau / np.pi, rel=1e-4)


def test_antialias_gain():
    f = np.array([0.0, 30.0, 50.0, 57.0, 64.0, 80.0])
    g = synth.antialias_gain(f, 50.0, 64.0)
    np.testing.assert_allclose(g[[0, 1, 2]], 1.0)
    np.testing.assert_allclose(g[[4, 5]], 0.0)
    assert g[3] == pytest.approx(0.5 * (1 + np.cos(np.pi * 7 / 14)))


def test_hammer_test_hits_noise_and_seed(rig):
    config = synth.SynthConfig(noise=1e-3, force_noise=1e-3, seed=7)
    test = synth.hammer_test(rig, config)
    D, h, c, N = test.accel.shape
    assert (D, h, c, N) == (3, 5, 3, config.n_samples)
    assert np.all(np.diff(test.strengths, axis=1) > 0)          # five hits of different strengths
    assert np.all((test.durations > 0.002) & (test.durations < 0.004))
    peaks = np.abs(test.clean_accel).max(axis=-1)
    measured = (test.accel - test.clean_accel).std(axis=-1) / peaks
    np.testing.assert_allclose(measured, 1e-3, rtol=0.05)        # 4096 samples: std within 5 %
    again = synth.hammer_test(rig, synth.SynthConfig(noise=1e-3, force_noise=1e-3, seed=7))
    np.testing.assert_array_equal(again.accel, test.accel)
    other = synth.hammer_test(rig, synth.SynthConfig(noise=1e-3, force_noise=1e-3, seed=8))
    assert not np.array_equal(other.accel, test.accel)
    # the response has decayed by the end of the record (ζ1 ≈ 0.48 %, 32 s)
    tail = np.abs(test.clean_accel[..., -N // 20:]).max(axis=-1) / peaks
    assert tail.max() < 2e-3


def test_noise_free_h1_is_the_exact_accelerance(rig):
    """No noise, no exponential window: H1 equals −ω² H(iω) of the rig to 0.2 % over 2–40 Hz
    (what is left is the 7e-4 tail beyond the 32 s record)."""
    config = synth.SynthConfig(noise=0.0, force_noise=0.0, exp_window_end=1.0)
    assert config.window_decay == 0.0
    test = synth.hammer_test(rig, config)
    freq, A, coherence = synth.frfs_of(test)
    band = (freq >= 2) & (freq <= 40)
    A_exact = -(2 * np.pi * freq)[:, None, None] ** 2 * rig.receptance(freq)
    # direct FRFs: no anti-resonance crosses zero there
    for j in range(3):
        rel = np.abs(A[band, j, j] - A_exact[band, j, j]) / np.abs(A_exact[band, j, j])
        assert rel.max() < 0.02
        assert np.median(rel) < 1e-3
    np.testing.assert_allclose(coherence[band], 1.0, atol=1e-4)   # hits differ only in their tiny tails


def test_window_decay_of_the_config():
    config = synth.SynthConfig(record_length=32.0, exp_window_end=0.05)
    assert config.window_decay == pytest.approx(np.log(20) / 32)


def test_config_errors():
    with pytest.raises(ConfigError, match="unknown key"):
        synth.SynthConfig.from_table({"sampel_rate": 100})
    with pytest.raises(ConfigError, match="passband"):
        synth.SynthConfig.from_table({"passband": 80.0})
    with pytest.raises(ConfigError, match="exp_window_end"):
        synth.SynthConfig.from_table({"exp_window_end": 0.0})


def test_cli_writes_files_that_pyuff_reads(tmp_path):
    import pyuff

    out = tmp_path / "data"
    result = CliRunner().invoke(main, ["synth", str(RIG_TOML), "-o", str(out), "--hits", "2", "--seed", "3",
                                       "--json"])
    assert result.exit_code == 0, result.output
    summary = json.loads(result.output[result.output.index("{"):])
    assert summary["hits_per_dof"] == 2 and summary["seed"] == 3
    names = sorted(p.name for p in out.iterdir())
    assert names == ["frf.csv", "frf_ascii.uff", "frf_bin.uff", "synth.json", "time_ascii.uff", "time_bin.uff"]
    for name, binary in [("time_ascii.uff", 0), ("time_bin.uff", 1)]:
        sets = pyuff.UFF(str(out / name)).read_sets()
        assert len(sets) == 3 * 2 * 4                              # DOFs × hits × (force + 3 accelerometers)
        assert all(s["func_type"] == 1 and s["binary"] == binary for s in sets)
        assert [s["ordinate_spec_data_type"] for s in sets[:4]] == [13, 12, 12, 12]
        assert [s["rsp_node"] for s in sets[4:8]] == [1, 1, 2, 3]      # hit 2 at DOF 1: force at node 1
        assert all(s["rsp_dir"] == 3 and s["abscissa_spec_data_type"] == 17 for s in sets)
        assert sets[0]["abscissa_inc"] == pytest.approx(1 / 128.0)
    for name in ("frf_ascii.uff", "frf_bin.uff"):
        sets = pyuff.UFF(str(out / name)).read_sets()
        frfs = [s for s in sets if s["func_type"] == 4]
        coherences = [s for s in sets if s["func_type"] == 6]
        assert len(frfs) == len(coherences) == 9
        assert all((s["ordinate_spec_data_type"], s["orddenom_spec_data_type"]) == (12, 13) for s in frfs)
        assert {(s["rsp_node"], s["ref_node"]) for s in frfs} == {(o, i) for o in (1, 2, 3) for i in (1, 2, 3)}
        assert all("sigma_w=" in s["id2"] for s in frfs)
        assert all(np.all((s["data"] >= 0) & (s["data"] <= 1)) for s in coherences)
    info = json.loads((out / "synth.json").read_text())
    assert info["window_decay"] == pytest.approx(np.log(20) / 32)
    assert not list(tmp_path.glob(".data.*"))                    # the temporary folder is gone


def test_cli_bad_config_leaves_nothing(tmp_path):
    rig_file = tmp_path / "rig.toml"
    rig_file.write_text(RIG_TOML.read_text().replace("sample_rate = 128.0", "sample_rate = -1.0"))
    out = tmp_path / "data"
    result = CliRunner().invoke(main, ["synth", str(rig_file), "-o", str(out)])
    assert result.exit_code == 1
    errors = [line for line in result.output.splitlines() if line.startswith("error:")]
    assert len(errors) == 1 and str(rig_file) in errors[0] and "sample_rate" in errors[0]
    assert not out.exists()
    result = CliRunner().invoke(main, ["synth", str(tmp_path / "none.toml"), "-o", str(out)])
    assert result.exit_code == 1 and "no such rig file" in result.output


@pytest.mark.parametrize("change, needle", [
    ({"pulse_duration": 3.0}, "falls to zero at 0.417 Hz"),          # 3 ms given as 3 (s)
    ({"sample_rate": 32.0, "passband": 12.0}, "passband = 12 Hz lies below the rig's highest mode (17.73 Hz)"),
    ({"noise": 3.0}, "noise of 300 %"),                              # 3e-6 given as a percentage
])
def test_settings_that_would_hide_the_modes_are_warned_of(rig, change, needle):
    """A [synth] pulse_duration of 3 (ms meant), a passband under mode 3, noise of 300 % were
    synthesised with exit 0 and no word; the pipeline's own settings give no warning."""
    import warnings
    from dataclasses import replace

    from recepfl.errors import RecepflWarning

    base = synth.SynthConfig.from_table(dict(rig.section("synth")))
    top = np.max(np.sqrt(np.linalg.eigvals(np.linalg.solve(rig.M, rig.K)).real)) / (2 * np.pi)   # the reference
    assert top == pytest.approx(17.73, abs=0.01)
    tau = 1.2 * 3.0   # the longest hit: the first zero 1.5/τ of its half-sine spectrum (quadrature test above)
    assert abs(synth.half_sine_spectrum(2 * np.pi * 1.5 / tau, 1.0, tau)) < 1e-12
    with pytest.warns(RecepflWarning, match=needle.replace("(", r"\(").replace(")", r"\)")):
        synth.warn_doubts(rig, replace(base, **change))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        synth.warn_doubts(rig, base)
