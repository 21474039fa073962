"""Describing functions (eqs 5–12), the Sherman–Morrison update (eq 13) and `recepfl sweep`."""

import json

import h5py
import numpy as np
import pytest
from click.testing import CliRunner
from scipy.integrate import quad

from recepfl import modal, store
from recepfl.cli import main
from recepfl.errors import ConfigError, DataError
from recepfl.nonlinear import (
    GapDescribingFunction,
    GapFriction,
    GapStiffness,
    check_amplitudes,
    default_amplitudes,
    describing_function_gap,
    nonlinear_receptance,
    nonlinearity_from_settings,
    sherman_morrison_update,
)

from conftest import PIPELINES

# reference rig, DESIGN.md "The reference rig (assumed)"
GAP, K2, EPS = 3.5e-5, 1722.6, 0.3954
RATIOS = [1.0 + 1e-6, 1.001, 1.05, 1.5, 2.0, 3.7, 10.0, 20.0, 1e4]


def fourier_coefficient(force, X, omega=2 * np.pi * 12.0):
    """(1/(πX)) ∫₀^{2π} f(X sin ψ, ωX cos ψ)(sin ψ + i cos ψ) dψ by adaptive quadrature split at the
    switching angles (gap closes at ψ₁, velocity reverses at π/2, gap opens at π − ψ₁, …)."""
    psi1 = np.arcsin(min(GAP / X, 1.0))
    breaks = np.array([0, psi1, np.pi / 2, np.pi - psi1, np.pi + psi1, 1.5 * np.pi, 2 * np.pi - psi1, 2 * np.pi])

    def part(weight):
        total = 0.0
        for a, b in zip(breaks[:-1], breaks[1:]):
            if b > a:
                total += quad(lambda p: force(X * np.sin(p), omega * X * np.cos(p)) * weight(p), a, b,
                              epsabs=1e-15 * K2 * X, epsrel=1e-12, limit=200)[0]
        return total

    return (part(np.sin) + 1j * part(np.cos)) / (np.pi * X)


@pytest.mark.parametrize("ratio", RATIOS)
def test_stiffness_df_is_first_fourier_coefficient(ratio):
    spring = GapStiffness(GAP, K2)
    X = ratio * GAP
    reference = fourier_coefficient(lambda x, v: spring(x), X)
    assert abs(reference.imag) <= 1e-12 * K2
    assert spring.describing_function(X) == pytest.approx(reference.real, rel=1e-6, abs=1e-9 * K2)


@pytest.mark.parametrize("ratio", RATIOS)
def test_friction_df_is_first_fourier_coefficient_with_dissipative_sign(ratio):
    friction = GapFriction(GAP, K2, EPS)
    X = ratio * GAP
    reference = fourier_coefficient(friction, X)
    value = friction.describing_function(X, omega=1.0)
    assert abs(reference.real) <= 1e-10 * K2          # eq (34): no in-phase part
    assert value.real == 0.0
    assert value.imag == pytest.approx(reference.imag, rel=1e-6, abs=1e-12 * K2)
    # the dissipative sign: +i (2 eps k2/pi)(1 - g/X)^2, not the paper's -i (eqs 9, 38)
    assert value.imag == pytest.approx(2 * EPS * K2 / np.pi * (1 - 1 / ratio) ** 2, rel=1e-12)
    assert reference.imag >= 0


@pytest.mark.parametrize("ratio", [1.2, 3.0, 15.0])
def test_friction_dissipates_the_energy_the_df_predicts(ratio):
    """Energy dissipated per cycle, ∮ f dx = ∫ f ẋ dt, equals π X² Im N (> 0: positive damping)."""
    friction = GapFriction(GAP, K2, EPS)
    X, omega = ratio * GAP, 2 * np.pi * 11.0
    psi1 = np.arcsin(GAP / X)
    breaks = [psi1, np.pi / 2, np.pi - psi1, np.pi + psi1, 1.5 * np.pi, 2 * np.pi - psi1]
    work = sum(quad(lambda p: friction(X * np.sin(p), omega * X * np.cos(p)) * X * np.cos(p), a, b,
                    epsrel=1e-12)[0] for a, b in zip(breaks[:-1], breaks[1:]))
    assert work > 0
    assert work == pytest.approx(np.pi * X**2 * friction.describing_function(X, omega).imag, rel=1e-9)


@pytest.mark.parametrize("ratio", [1.01, 1.3, 2.0, 5.0, 20.0])
def test_stiffness_df_matches_python_control(ratio):
    import control  # a test extra (pyproject.toml): missing is a broken install, not a skip
    spring = GapStiffness(GAP, K2)
    X = ratio * GAP
    # python-control integrates numerically (rectangle rule); 1e5 points reach 1e-6 here
    reference = control.describing_function(spring, X, num_points=100_000, try_method=False)
    assert spring.describing_function(X) == pytest.approx(reference.real, rel=1e-6)


def test_df_vanishes_below_the_gap_and_tends_to_k2():
    nl = GapDescribingFunction(GAP, K2, EPS)
    X = np.array([0.0, 0.3 * GAP, GAP])
    np.testing.assert_array_equal(nl.describing_function(X, 1.0), 0)
    big = nl.describing_function(1e6 * GAP, 1.0)
    assert big.real == pytest.approx(K2, rel=1e-5)
    assert big.imag == pytest.approx(2 * EPS * K2 / np.pi, rel=1e-5)


def test_laplace_form_equals_the_df_on_the_imaginary_axis():
    """Eq (12): N_K + s c_eq with c_eq = h/|ω| equals eq (11) at s = iω (both signs of ω)."""
    nl = GapDescribingFunction(GAP, K2, EPS)
    X = 2.5 * GAP
    for omega in (70.0, -70.0):
        assert nl.laplace(X, 1j * omega, omega) == pytest.approx(nl.describing_function(X, omega), rel=1e-14)
    assert describing_function_gap(X, GAP, K2, EPS) == pytest.approx(nl.describing_function(X))


def test_force_law_is_eqs_7_and_8_written_out():
    """f_K, f_C at chosen points against eqs (7)–(8) evaluated by hand (g1 = 20 µm, g2 = 35 µm)."""
    from recepfl.nonlinear import gap_friction_force, gap_stiffness_force

    g1, g2, k2, eps = 20e-6, 35e-6, 1000.0, 0.4
    x = np.array([-50e-6, -20e-6, 0.0, 34e-6, 35e-6, 45e-6])
    np.testing.assert_allclose(gap_stiffness_force(x, g1, g2, k2), [-0.03, 0, 0, 0, 0, 0.01], atol=1e-15)
    v = np.array([1.0, -1.0, 1.0, 1.0, 0.0, -2.0])
    np.testing.assert_allclose(gap_friction_force(x, v, g1, g2, k2, eps), [0.012, 0, 0, 0, 0, -0.004], atol=1e-15)


def test_compiled_force_law_is_the_force_law():
    """The numba copy in the sampled loop (closedloop.compiled._gap_force, a documented speed
    specialisation) equals gap_stiffness_force + gap_friction_force, at and around the gap edges."""
    from recepfl.closedloop.compiled import _gap_force
    from recepfl.nonlinear import gap_friction_force, gap_stiffness_force
    from recepfl.rig import GapNonlinearity

    g1, g2, k2, eps = 20e-6, 35e-6, 1722.6, 0.3954
    rng = np.random.default_rng(7)
    x = np.concatenate([rng.uniform(-1e-4, 1e-4, 400), [-g1, g2, -g1 - 1e-12, g2 + 1e-12, 0.0]])
    v = np.concatenate([rng.normal(size=400), [0.0, 0.0, 1.0, -1.0, 0.0]])
    expected = gap_stiffness_force(x, g1, g2, k2) + gap_friction_force(x, v, g1, g2, k2, eps)
    compiled = np.array([_gap_force(a, b, g1, g2, k2, eps) for a, b in zip(x, v)])
    np.testing.assert_allclose(compiled, expected, rtol=1e-15, atol=0)
    law = GapNonlinearity(3, g1, g2, k2, eps)  # the rig's law is the same function
    np.testing.assert_array_equal(law.stiffness_force(x) + law.friction_force(x, v), expected)


def test_region_form_is_the_force_law():
    """sliding_regions (the form the event-driven integrators use) equals f_K + f_C in every region."""
    from recepfl.nonlinear import gap_friction_force, gap_stiffness_force, sliding_regions

    g1, g2, k2, eps = 20e-6, 35e-6, 1722.6, 0.3954
    regions = sliding_regions(k2, eps, g1, g2)
    points = {0: np.linspace(-g1, g2, 7)[1:-1], 1: np.linspace(g2, 3 * g2, 5), -1: np.linspace(-3 * g1, -g1, 5)}
    for (side, sign), (k_eff, x0) in regions.items():
        x = points[side]
        np.testing.assert_allclose(k_eff * (x - x0), gap_stiffness_force(x, g1, g2, k2)
                                   + gap_friction_force(x, sign, g1, g2, k2, eps), atol=1e-15)
    assert len(regions) == 6


def test_sherman_morrison_equals_brute_force_inverse_on_every_line(exact_modal):
    freq = np.linspace(1, 30, 600)
    H = exact_modal.receptance(freq)
    X = default_amplitudes(GAP, 40)
    nl = GapDescribingFunction(GAP, K2, EPS)
    N = nl.describing_function(X[:, None], 2 * np.pi * freq[None, :])
    for dof in range(3):
        fast = sherman_morrison_update(H, N, dof)
        e = np.eye(3)[:, dof]
        brute = np.linalg.inv(np.linalg.inv(H)[None] + N[:, :, None, None] * np.outer(e, e))
        error = np.linalg.norm(fast - brute, axis=(2, 3)) / np.linalg.norm(brute, axis=(2, 3))
        assert error.max() < 1e-9, (dof, error.max())


def test_sweep_equals_the_exact_receptance_with_the_spring_added(rig, exact_modal):
    """Far above the gap (N → k2 + i 2εk2/π) H_nl is the rig with k2 and a hysteretic damper at DOF 3."""
    freq = np.linspace(5, 20, 50)
    nl = GapDescribingFunction.from_rig(rig.nonlinearity)
    X = 1e7 * GAP
    H_nl = nonlinear_receptance(exact_modal, freq, nl, [X])[0]
    N = nl.describing_function(X, 1.0)
    omega = 2 * np.pi * freq
    Z = rig.K[None] - omega[:, None, None] ** 2 * rig.M[None] + 1j * omega[:, None, None] * rig.C[None]
    Z[:, 2, 2] += N
    np.testing.assert_allclose(H_nl, np.linalg.inv(Z), rtol=1e-8, atol=1e-14)


def test_default_amplitude_grid_resolves_the_gap():
    X = default_amplitudes(GAP)
    assert X.size == 200
    assert np.all(np.diff(X) > 0)
    assert X.min() < GAP and X.max() == pytest.approx(20 * GAP)
    assert np.any(np.isclose(X, GAP))
    assert np.sum((X > GAP) & (X < 1.1 * GAP)) >= 20       # dense just above the gap
    assert np.sum((X > 4 * GAP)) >= 50                       # and out to 20 g


@pytest.mark.parametrize("bad", [[1e-5, -1e-5], [np.nan], [], [np.inf]])
def test_bad_amplitudes_are_data_errors(bad):
    with pytest.raises(DataError):
        check_amplitudes(bad)


def test_settings_from_table_and_overrides():
    table = {"dof": 3, "gap": GAP, "k2": K2, "eps": EPS}
    nl = nonlinearity_from_settings(table, n=3)
    assert (nl.dof, nl.gap, nl.k2, nl.eps) == (2, GAP, K2, EPS)
    nl = nonlinearity_from_settings(table, dof=2, eps=0.0, n=3)
    assert (nl.dof, nl.eps) == (1, 0.0)
    with pytest.raises(ConfigError, match="not one of the model's DOFs"):
        nonlinearity_from_settings(table, dof=4, n=3)
    # DOF labels, not positions: a model of DOFs [1, 3, 5] (--dof-map 1:3=1,2:3=3,3:3=5)
    nl = nonlinearity_from_settings(table, dofs=[1, 3, 5])
    assert (nl.index, nl.label) == (1, 3)
    with pytest.raises(ConfigError, match=r"DOF 2 is not one of the model's DOFs \[1, 3, 5\]"):
        nonlinearity_from_settings(table, dof=2, dofs=[1, 3, 5])
    for bad in ("3", 3.5, True):
        with pytest.raises(ConfigError, match="not a DOF number"):
            nonlinearity_from_settings(table, dof=bad, n=3)
    with pytest.raises(ConfigError, match="not a number"):
        nonlinearity_from_settings({**table, "gap": "3.5e-5"}, n=3)
    with pytest.raises(ConfigError, match="gap"):
        nonlinearity_from_settings(table, gap=0.0, n=3)
    with pytest.raises(ConfigError, match="eps"):
        nonlinearity_from_settings(table, eps=1.0, n=3)
    with pytest.raises(ConfigError, match="symmetric"):
        nonlinearity_from_settings({"dof": 3, "gap_left": 1e-5, "gap_right": 2e-5, "k2": 1.0}, n=3)
    with pytest.raises(ConfigError, match="k2"):
        nonlinearity_from_settings({"dof": 3, "gap": GAP}, n=3)


# ---------------------------------------------------------------- CLI


@pytest.fixture()
def modal_file(tmp_path, exact_modal):
    path = tmp_path / "modal.h5"
    store.write(path, "modal", modal.to_datasets(exact_modal, np.linspace(2, 30, 300)))
    return path


def test_cli_sweep_writes_the_contract_file(tmp_path, modal_file, exact_modal):
    out = tmp_path / "sweep.h5"
    result = CliRunner().invoke(main, ["sweep", str(modal_file), "-o", str(out), "--config",
                                       str(PIPELINES / "gap_rig.toml"), "--amplitudes", "1e-5,3.5e-5,7e-5,7e-4",
                                       "--freq", "5:20:151", "--json"])
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout)
    assert summary["amplitudes"] == 4 and summary["lines"] == 151 and summary["nl_dof"] == 3
    data = store.read(out, "sweep")
    assert data["sweep/H"].shape == (4, 151, 3, 3)
    attrs = data.group_attrs("sweep")
    assert (attrs["nl_dof"], attrs["gap"], attrs["k2"], attrs["eps"]) == (3, GAP, K2, EPS)
    np.testing.assert_array_equal(data["modal/residues"], exact_modal.residues)   # the /modal copy
    freq = np.linspace(5, 20, 151)
    linear = exact_modal.receptance(freq)
    np.testing.assert_allclose(data["sweep/H"][0], linear, rtol=1e-12)     # X < g
    np.testing.assert_allclose(data["sweep/H"][1], linear, rtol=1e-12)     # X = g
    assert not np.allclose(data["sweep/H"][3], linear)


def test_sweep_streamed_in_blocks_equals_the_sweep_in_memory(tmp_path, modal_file, monkeypatch):
    """write_sweep (the command's path: two buffers in turn, one block stored while the next is
    computed) in blocks of 3 amplitudes (the last one short) against one block in memory."""
    from recepfl import api, nonlinear
    from recepfl.api.sweep import write_sweep

    fit = api.ModalFit.from_h5(modal_file)
    law = api.GapFriction(dof=3, gap=GAP, k2=K2, eps=EPS)
    X = np.geomspace(0.5 * GAP, 30 * GAP, 11)
    freq = np.linspace(3, 25, 4000)
    whole = api.sweep(fit, law, amplitudes=X, freq=freq).H.copy()
    monkeypatch.setattr(nonlinear, "BLOCK_BYTES", 3 * freq.size * 9 * 16)
    monkeypatch.setattr(store, "FLUSH_BYTES", 1)
    write_sweep(tmp_path / "sweep.h5", fit, law, amplitudes=X, freq=freq)
    np.testing.assert_array_equal(store.read(tmp_path / "sweep.h5", "sweep")["sweep/H"], whole)
    direct = nonlinear.sherman_morrison_update(fit.model.receptance(freq),
                                               law.law(fit.dofs).describing_function(X[:, None], 2 * np.pi * freq), 2)
    np.testing.assert_array_equal(whole, direct)


def test_cli_sweep_defaults_to_the_modal_grid_and_amplitudes(tmp_path, modal_file):
    out = tmp_path / "sweep.h5"
    result = CliRunner().invoke(main, ["sweep", str(modal_file), "-o", str(out),
                                       "--nl-dof", "3", "--gap", str(GAP), "--k2", str(K2)])
    assert result.exit_code == 0, result.output
    data = store.read(out, "sweep")
    assert data["sweep/amplitude"].size == 200 and data["sweep/freq"].size == 300
    assert data.group_attrs("sweep")["eps"] == 0.0


def _modal_without_residues(tmp_path, exact_modal):
    path = tmp_path / "nores.h5"
    data = modal.to_datasets(exact_modal, np.linspace(2, 30, 30))
    del data["modal/residues"]
    store.write(path, "modal", data, validate=False)
    return path


@pytest.mark.parametrize("extra, code, message", [
    (["--amplitudes", "1e-5,-2e-5"], 2, "at least 0"),
    (["--amplitudes", "1e-5,nan"], 2, "finite"),
    (["--nl-dof", "4"], 1, "not one of the model's DOFs"),
    (["--nl-dof", "0"], 2, "--nl-dof"),
    (["--gap", "0"], 2, "--gap"),
    (["--gap", "-1e-5"], 2, "--gap"),
    (["--eps", "1"], 2, "--eps"),
    (["--eps", "-0.1"], 2, "--eps"),
    (["--freq", "20:5:10"], 2, "STOP must be above START"),
])
def test_cli_sweep_bad_input_is_one_line_error(tmp_path, modal_file, extra, code, message):
    out = tmp_path / "sweep.h5"
    result = CliRunner().invoke(main, ["sweep", str(modal_file), "-o", str(out), "--config",
                                       str(PIPELINES / "gap_rig.toml"), *extra])
    assert result.exit_code == code, result.output
    lines = result.stderr.strip().splitlines()
    assert message in result.stderr, lines
    if code == 1:
        assert len(lines) == 1 and lines[0].startswith("error: "), lines
    assert not out.exists()
    assert not list(tmp_path.glob(".sweep.h5.*"))


def test_cli_sweep_modal_without_residues_is_an_error(tmp_path, exact_modal):
    path = _modal_without_residues(tmp_path, exact_modal)
    with h5py.File(path) as h5:
        assert "modal/residues" not in h5
    out = tmp_path / "sweep.h5"
    result = CliRunner().invoke(main, ["sweep", str(path), "-o", str(out), "--config", str(PIPELINES / "gap_rig.toml")])
    assert result.exit_code == 1
    # /modal/residues is optional since issue 9 (a poles-only fit): refused by sweep in one line
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"error: {path}: ") and "no residue matrices" in lines[0], lines
    assert not out.exists()


def test_cli_sweep_without_nonlinearity_is_an_error(tmp_path, modal_file, monkeypatch):
    monkeypatch.chdir(tmp_path)                      # no pipelines/gap_rig.toml here
    out = tmp_path / "sweep.h5"
    result = CliRunner().invoke(main, ["sweep", str(modal_file), "-o", str(out)])
    assert result.exit_code == 1
    assert "--config" in result.stderr and not out.exists()


def test_cli_sweep_reads_pipelines_gap_rig_by_default(tmp_path, modal_file, monkeypatch):
    monkeypatch.chdir(PIPELINES.parent)              # the repository root, as `make report` runs
    out = tmp_path / "sweep.h5"
    result = CliRunner().invoke(main, ["sweep", str(modal_file), "-o", str(out), "--amplitudes", "1e-4"])
    assert result.exit_code == 0, result.output
    attrs = store.read(out, "sweep").group_attrs("sweep")
    assert (attrs["nl_dof"], attrs["gap"], attrs["k2"], attrs["eps"]) == (3, GAP, K2, EPS)
