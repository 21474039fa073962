"""Eq (2) synthesis and the exact modal model of an M, C, K system."""

import numpy as np

from recepfl.modal import modal_from_mck, natural_frequency_damping, poles_from_fn_zeta, synthesise
from recepfl.rig import receptance_mck


def test_single_dof_closed_form():
    # m x'' + c x' + k x = f: H = 1/(m s² + c s + k); residue 1/(2 i m ω_d) at λ = −ζω + iω_d
    m, c, k = 2.0, 3.0, 8000.0
    model = modal_from_mck([[m]], [[c]], [[k]])
    wn = np.sqrt(k / m)
    zeta = c / (2 * np.sqrt(k * m))
    wd = wn * np.sqrt(1 - zeta**2)
    np.testing.assert_allclose(model.poles, [-zeta * wn + 1j * wd], rtol=1e-12)
    np.testing.assert_allclose(model.residues[0, 0, 0], 1 / (2j * m * wd), rtol=1e-10)
    s = 1j * np.linspace(1, 200, 7)
    np.testing.assert_allclose(model.receptance_s(s)[:, 0, 0], 1 / (m * s**2 + c * s + k), rtol=1e-10)


def test_fn_zeta_round_trip():
    poles = poles_from_fn_zeta([7.59, 11.16], [0.0048, 0.5])
    fn, zeta = natural_frequency_damping(poles)
    np.testing.assert_allclose(fn, [7.59, 11.16], rtol=1e-13)
    np.testing.assert_allclose(zeta, [0.0048, 0.5], rtol=1e-12)


def test_nonproportional_damping_synthesis_matches_inverse():
    rng = np.random.default_rng(1)
    A = rng.normal(size=(4, 4))
    M = np.diag([1.0, 2.0, 1.5, 0.7])
    K = 1e4 * (A @ A.T + 4 * np.eye(4))
    B = rng.normal(size=(4, 4))
    C = 0.5 * (B @ B.T + np.eye(4))
    model = modal_from_mck(M, C, K)
    s = 1j * 2 * np.pi * np.linspace(0.5, 60, 200)
    np.testing.assert_allclose(model.receptance_s(s), receptance_mck(M, C, K, s), rtol=1e-8, atol=1e-14)
    # reciprocity: every residue matrix symmetric
    np.testing.assert_allclose(model.residues, np.swapaxes(model.residues, 1, 2), atol=1e-12 * np.abs(model.residues).max())


def test_residual_terms():
    poles = np.array([-1 + 50j])
    residues = np.zeros((1, 1, 1), complex)
    H = synthesise(poles, residues, freq=[1.0, 2.0], lower=np.array([[2.0]]), upper=np.array([[3.0]]))
    w = 2 * np.pi * np.array([1.0, 2.0])
    np.testing.assert_allclose(H[:, 0, 0], -2.0 / w**2 + 3.0)


def test_dynamic_stiffness_fit_returns_mck(rig):
    from recepfl.modal import fit_dynamic_stiffness

    freq = np.linspace(2, 40, 300)
    m, c, k = fit_dynamic_stiffness(freq, rig.receptance(freq), band=(2, 40))
    np.testing.assert_allclose(m, rig.M, atol=1e-9)
    np.testing.assert_allclose(k, rig.K, rtol=1e-9, atol=1e-6)
    np.testing.assert_allclose(c, rig.C, rtol=1e-9, atol=1e-9)
    m1, _, _ = fit_dynamic_stiffness(freq, rig.receptance(freq), rows=[0])
    assert np.isnan(m1[1:]).all() and np.isfinite(m1[0]).all()


def test_modal_datasets_round_trip(tmp_path, exact_modal):
    from recepfl import store
    from recepfl.modal import from_stored, to_datasets

    freq = np.linspace(1, 40, 20)
    path = store.write(tmp_path / "modal.h5", "modal", to_datasets(exact_modal, freq, (np.eye(3),) * 3),
                       group_attrs={"modal/dynamic_stiffness": {"band": [2.0, 40.0]}})
    back = from_stored(store.read(path, "modal"))
    np.testing.assert_array_equal(back.poles, exact_modal.poles)
    np.testing.assert_allclose(back.receptance(freq), exact_modal.receptance(freq))
