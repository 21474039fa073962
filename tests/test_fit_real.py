"""``recepfl fit`` on real measured data and on synthetic cases made to be hard (issue 9).

References: the LSCF + LSFD fit of the same files in ../shared/real_frf/README.md (an independent
tool, pol order 40–60); for the synthetic cases the modal parameters they were built from
(closed form, eq 2) and the exact modal model of a chain of masses (`modal_from_mck`).
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner

from recepfl import store
from recepfl.cli import main
from recepfl.fit import fit_frf
from recepfl.modal import modal_from_mck, poles_from_fn_zeta, synthesise

from conftest import SHARED

REAL = SHARED / "real_frf"
BEAM_FN = [51.52, 142.18, 278.66, 460.40, 687.16, 958.52]            # README of real_frf
HITS_FN = [810.25, 900.06, 2640.2, 3668.7, 4127.7, 4391.6]


def run(*args):
    result = CliRunner().invoke(main, [str(a) for a in args])
    return result


def assert_one_error_line(result, out, *needles):
    assert result.exit_code == 1, result.output
    lines = [line for line in result.stderr.splitlines() if line.startswith("error:")]
    assert len(lines) == 1 and "Traceback" not in result.output, result.output
    for needle in needles:
        assert needle in lines[0], (needle, lines[0])
    assert not out.exists()


def matched(found, reference, rtol):
    """Each reference frequency has a fitted mode within ``rtol``: the relative errors."""
    found = np.asarray(found)
    errors = [abs(found[np.argmin(abs(found - f))] / f - 1) for f in reference]
    assert max(errors) <= rtol, dict(zip(reference, errors))
    return errors


@pytest.fixture(scope="module")
def beam_frf(tmp_path_factory):
    out = tmp_path_factory.mktemp("beam") / "beam.h5"
    result = run("import", REAL / "beam_accelerance.uff", "-o", out)
    assert result.exit_code == 0, result.output
    return out


def test_beam_six_modes_at_the_defaults(beam_frf, tmp_path):
    out = tmp_path / "modal.h5"
    result = run("fit", beam_frf, "-o", out, "--json")
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout)
    fn = [m["fn"] for m in summary["modes"]]
    assert len(fn) == 6, fn
    matched(fn, BEAM_FN, 1e-3)
    assert "chosen from the data" in summary["band_note"] and summary["quantity"] == "accelerance"
    # its "driving point" H1,1 has Im H > 0 at some resonances: modes only, no controller data, said so
    assert not summary["controller_ready"]
    assert any("negative modal mass" in w for w in summary["warnings"])
    stored = store.read(out, "modal")
    assert "modal/dynamic_stiffness/m" not in stored
    assert stored.group_attrs("modal")["controller_ready"] in (False, 0)
    result = run("sweep", out, "-o", tmp_path / "sweep.h5", "--nl-dof", 1, "--gap", 1e-4, "--k2", 1000, "--eps", 0.1)
    assert result.exit_code != 0 and not (tmp_path / "sweep.h5").exists()


def test_beam_independent_of_blas_threads(beam_frf):
    from threadpoolctl import threadpool_limits

    data = store.read(beam_frf, "frf")
    args = (data["frf/freq"], data["frf/H"], data["frf/out_dofs"], data["frf/in_dofs"])
    with threadpool_limits(limits=1):
        one = fit_frf(*args, window_quantity="accelerance")
    with threadpool_limits(limits=2):
        two = fit_frf(*args, window_quantity="accelerance")
    np.testing.assert_array_equal(one.model.poles, two.model.poles)


@pytest.mark.slow
def test_five_hits_h1_and_its_modes(tmp_path):
    frf = tmp_path / "hits.h5"
    result = run("import", REAL / "pyfrf_hits_time.uff", "-o", frf)
    assert result.exit_code == 0, result.output
    stored = store.read(frf, "frf")
    assert stored.group_attrs("frf")["estimator"] == "H1" and "frf/force_spectrum" in stored
    out = tmp_path / "modal.h5"
    result = run("fit", frf, "-o", out, "--json")
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout)
    low, high = summary["band"]
    assert 100 <= low <= 810 and 4400 <= high <= 8000, summary["band"]     # automatic, stated band
    matched([m["fn"] for m in summary["modes"]], HITS_FN, 1e-3)


def dense_structure(n=22, seed=1):
    """n modes over 20–200 Hz, two pairs 0.3 % apart, ζ 0.5–1.5 %, random real shapes, unit modal masses."""
    rng = np.random.default_rng(seed)
    fn = np.linspace(20, 200, n - 2)
    fn = np.sort(np.r_[fn, fn[5] * 1.003, fn[13] * 1.003])
    zeta = rng.uniform(0.005, 0.015, n)
    psi = rng.normal(size=(n, n))
    lam = poles_from_fn_zeta(fn, zeta)
    R = psi[:, :, None] * psi[:, None, :] / (2j * lam.imag)[:, None, None]    # ψψᵀ/(2iω_d), eq (2)
    return fn, zeta, lam, R


@pytest.mark.slow
def test_dense_modes_with_close_pairs_and_noise():
    fn, zeta, lam, R = dense_structure()
    freq = np.arange(1, 2301) * 0.1
    H = synthesise(lam, R, freq=freq)[:, :, :1]
    rng = np.random.default_rng(7)
    noisy = H * (1 + 0.01 * (rng.normal(size=H.shape) + 1j * rng.normal(size=H.shape)) / np.sqrt(2))
    result = fit_frf(freq, noisy, np.arange(1, 23), [1])                     # defaults, no --near
    assert result.fn.size == fn.size
    index = [int(np.argmin(abs(result.fn - f))) for f in fn]
    assert len(set(index)) == fn.size                                        # the pairs are two modes each
    np.testing.assert_allclose(result.fn[index], fn, rtol=5e-4)
    np.testing.assert_allclose(result.zeta[index], zeta, rtol=0.05)


def chain(n=12):
    """A free–fixed chain of n masses (closed-form M, C, K; C stiffness-proportional)."""
    m = np.linspace(1.0, 2.0, n)
    k = np.linspace(4e4, 2e4, n)
    K = np.diag(k + np.r_[k[1:], 0.0]) - np.diag(k[1:], 1) - np.diag(k[1:], -1)
    return np.diag(m), 2e-4 * K, K


def test_rows_by_columns_multi_reference():
    # roving hammer over 12 DOFs, accelerometers at DOFs 1, 5 and 9: a 3 × 12 block of rows
    M, C, K = chain()
    exact = modal_from_mck(M, C, K)
    freq = np.linspace(0.5, 60, 1200)
    H = exact.receptance(freq)[:, [0, 4, 8], :]
    result = fit_frf(freq, H, [1, 5, 9], np.arange(1, 13), band=(0.5, 60))
    assert result.layout.kind == "row"
    np.testing.assert_allclose(result.fn, exact.fn, rtol=1e-6)
    np.testing.assert_allclose(result.model.residues, exact.residues, rtol=1e-4, atol=1e-6 * np.abs(exact.residues).max())
    m, c, k = result.dynamic_stiffness
    np.testing.assert_allclose(np.diag(m), np.diag(M), rtol=1e-3)


def test_transfer_only_gives_poles_and_sweep_refuses(tmp_path):
    M, C, K = chain()
    exact = modal_from_mck(M, C, K)
    freq = np.linspace(0.5, 60, 1200)
    H = exact.receptance(freq)[:, [0, 4, 8], :][:, :, [1, 2, 3, 5, 6, 7]]      # no driving point
    path = store.write(tmp_path / "frf.h5", "frf", {"frf/freq": freq, "frf/H": H, "frf/out_dofs": np.array([1, 5, 9]),
                                                     "frf/in_dofs": np.array([2, 3, 4, 6, 7, 8])})
    out = tmp_path / "modal.h5"
    result = run("fit", path, "-o", out, "--band", 0.5, 60, "--json")
    assert result.exit_code == 0, result.output
    np.testing.assert_allclose([m["fn"] for m in json.loads(result.stdout)["modes"]], exact.fn, rtol=1e-6)
    stored = store.read(out, "modal")
    assert "modal/residues" not in stored and stored["modal/measured_residues"].shape == (12, 3, 6)
    sweep = tmp_path / "sweep.h5"
    assert_one_error_line(run("sweep", out, "-o", sweep, "--nl-dof", 1, "--gap", 1e-4, "--k2", 1e3, "--eps", 0.1),
                          sweep, "poles", "driving point")


def test_inverted_polarity_is_refused(tmp_path, rig):
    freq = np.linspace(0, 30, 1201)
    H = -rig.receptance(freq)[:, :, :1]                                      # the hammer sign inverted
    path = store.write(tmp_path / "frf.h5", "frf", {"frf/freq": freq, "frf/H": H, "frf/out_dofs": np.array([1, 2, 3]),
                                                     "frf/in_dofs": np.array([1])})
    out = tmp_path / "modal.h5"
    assert_one_error_line(run("fit", path, "-o", out, "--band", 1, 30), out, "H1,1", "not passive", "quantity", "--flip-force")


def test_a_band_with_no_mode_is_refused(tmp_path, rig):
    freq = np.linspace(0, 30, 1201)
    path = store.write(tmp_path / "frf.h5", "frf", {"frf/freq": freq, "frf/H": rig.receptance(freq)[:, :, :1],
                                                     "frf/out_dofs": np.array([1, 2, 3]), "frf/in_dofs": np.array([1])})
    out = tmp_path / "modal.h5"
    assert_one_error_line(run("fit", path, "-o", out, "--band", 21, 29), out, "no mode in the band", "--band")


def test_near_window_scales_to_the_neighbours():
    from recepfl.stabilisation import _near_windows

    np.testing.assert_allclose(_near_windows([100.0, 100.3, 200.0]), [0.15, 0.15, 20.0])


def test_lscf_poles_and_the_refined_fit_on_the_rig(rig, exact_modal):
    from recepfl.lscf import lscf_poles

    # the z-domain model approximates a continuous one: order-3 poles near the exact ones, and the
    # refinement (variable projection of eq 2) makes them exact
    freq = np.linspace(1, 30, 1161)
    poles = lscf_poles(freq, rig.receptance(freq)[:, :, 0], [3]).poles[0]
    np.testing.assert_allclose(np.sort_complex(poles), np.sort_complex(exact_modal.poles), rtol=2e-3)
    result = fit_frf(freq, rig.receptance(freq)[:, :, :1], [1, 2, 3], [1], band=(1, 30))
    np.testing.assert_allclose(result.model.poles, exact_modal.poles, rtol=1e-9)


def test_automatic_band_starts_where_the_coherence_comes_up():
    # 2-DOF chain (closed form, modes 7.45 and 24.0 Hz) measured in accelerance with junk below
    # ~5 Hz that has peaks of its own; the coherence is the H1 one of that noise. Without the
    # coherence the "first resonance" is a noise peak and the band starts near 0.5 Hz
    from recepfl.band import automatic_band

    rng = np.random.default_rng(3)
    m, k = np.diag([1.0, 2.0]), np.array([[2e4, -1e4], [-1e4, 1e4]])
    freq = np.arange(0.5, 60, 0.25)
    omega = 2 * np.pi * freq
    H = np.linalg.inv(k[None] - omega[:, None, None] ** 2 * m[None] + 1j * omega[:, None, None] * 0.002 * k[None])
    A = -(omega**2)[:, None, None] * H
    junk = 5 * np.abs(A).max() * np.exp(-freq / 1.5)[:, None, None]
    noise = junk * (rng.normal(size=A.shape) + 1j * rng.normal(size=A.shape))
    measured = (A + noise) / -(omega**2)[:, None, None]
    coherence = np.abs(A) ** 2 / (np.abs(A) ** 2 + 2 * junk**2)
    crossing = freq[np.flatnonzero(np.median(coherence.reshape(freq.size, -1), axis=1) >= 0.8)[0]]
    chosen = automatic_band(freq, measured, coherence=coherence)
    assert 2.0 < crossing < 7.0, crossing
    assert crossing <= chosen.band[0] < 7.45 and chosen.band[1] >= 24.0 * 1.5, (chosen, crossing)
    blind = automatic_band(freq, measured)
    assert blind.band[0] < crossing - 1.0      # the noise misleads the band without the coherence
