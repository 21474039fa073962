"""The reference rig of DESIGN.md: M, C, K, eigenvalues and the exact receptance."""

import numpy as np
import pytest
import scipy.linalg

from recepfl.errors import ConfigError
from recepfl.modal import natural_frequency_damping
from recepfl.rig import chain_stiffness, rig_from_config


def test_stiffness_matrix_matches_design(rig):
    # DESIGN.md: K = [[kg1+k12, −k12, 0], [−k12, kg2+k12+k23, −k23], [0, −k23, kg3+k23]]
    expected = np.array([[8500.0, -6000.0, 0.0], [-6000.0, 10500.0, -1500.0], [0.0, -1500.0, 4300.0]])
    np.testing.assert_array_equal(rig.K, expected)
    np.testing.assert_allclose(rig.C, 2e-4 * expected)
    np.testing.assert_array_equal(np.diag(rig.M), [1.4, 1.2, 0.9])


def _undamped_hz(K, M):
    return np.sqrt(scipy.linalg.eigh(K, M, eigvals_only=True)) / (2 * np.pi)


def test_design_frequencies(rig):
    # DESIGN.md table: open-loop modes 7.59, 11.16, 17.73 Hz; gaps closed 7.81, 12.97, 17.77 Hz
    np.testing.assert_allclose(_undamped_hz(rig.K, rig.M), [7.59, 11.16, 17.73], atol=0.006)
    np.testing.assert_allclose(_undamped_hz(rig.closed_stiffness(), rig.M), [7.81, 12.97, 17.77], atol=0.006)
    # zero dynamics with DOF 1 clamped: 10.45, 15.28 Hz open, 12.27, 15.51 Hz closed
    np.testing.assert_allclose(_undamped_hz(rig.K[1:, 1:], rig.M[1:, 1:]), [10.45, 15.28], atol=0.006)
    np.testing.assert_allclose(_undamped_hz(rig.closed_stiffness()[1:, 1:], rig.M[1:, 1:]), [12.27, 15.51], atol=0.006)


def test_damping_ratios(rig, exact_modal):
    # stiffness-proportional damping: zeta_j = beta omega_j / 2 → 0.48, 0.70, 1.11 %
    fn, zeta = natural_frequency_damping(exact_modal.poles)
    np.testing.assert_allclose(zeta, 2e-4 * 2 * np.pi * fn / 2, rtol=1e-9)
    np.testing.assert_allclose(100 * zeta, [0.48, 0.70, 1.11], atol=0.006)


def test_exact_receptance_is_the_inverse_dynamic_stiffness(rig):
    freq = np.linspace(1, 40, 50)
    H = rig.receptance(freq)
    w = 2 * np.pi * freq
    for k in (0, 17, 49):
        Z = rig.K - w[k] ** 2 * rig.M + 1j * w[k] * rig.C
        np.testing.assert_allclose(H[k] @ Z, np.eye(3), atol=1e-12)


def test_gap_force_law(rig):
    nl = rig.nonlinearity
    x = np.array([-1e-4, -3.5e-5, 0.0, 3.4e-5, 1e-4])
    np.testing.assert_allclose(nl.stiffness_force(x), [1722.6 * (-1e-4 + 3.5e-5), 0, 0, 0, 1722.6 * 6.5e-5])
    np.testing.assert_allclose(nl.friction_force(x, -np.ones(5)), -0.3954 * np.abs(nl.stiffness_force(x)))


def test_chain_stiffness_requires_consistent_springs():
    with pytest.raises(ConfigError, match="connecting springs"):
        chain_stiffness([1, 2, 3], [1])


@pytest.mark.parametrize("nl, message", [
    ({"dof": 4, "gap": 1e-5, "k2": 1, "eps": 0.1}, "outside"),
    ({"dof": 1, "gap": 0.0, "k2": 1, "eps": 0.1}, "positive"),
    ({"dof": 1, "gap": 1e-5, "k2": 1, "eps": 1.0}, r"\[0, 1\)"),
    ({"dof": 1, "k2": 1, "eps": 0.1}, "gap"),
])
def test_bad_nonlinearity_is_a_config_error(nl, message):
    config = {"rig": {"masses": [1, 1, 1], "grounding_springs": [1, 1, 1], "connecting_springs": [1, 1]},
              "nonlinearity": nl}
    with pytest.raises(ConfigError, match=message):
        rig_from_config(config)


def test_modal_model_of_rig_reproduces_receptance(rig, exact_modal):
    freq = np.linspace(0.5, 40, 400)
    np.testing.assert_allclose(exact_modal.receptance(freq), rig.receptance(freq), rtol=1e-9, atol=1e-14)
