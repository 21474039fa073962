"""Normal form, zero dynamics (eqs 14–20, 26), their poles two ways, the verdict, `recepfl zerodyn`."""

import json

import numpy as np
import pytest
from click.testing import CliRunner

from recepfl import modal, store
from recepfl.cli import main
from recepfl.errors import DataError
from recepfl.modal import modal_from_mck, natural_frequency_damping
from recepfl.nonlinear import GapDescribingFunction, default_amplitudes, nonlinear_receptance
from recepfl.zerodyn import (
    analyse_zero_dynamics,
    check_actuated,
    exact_zero_dynamics_poles,
    invariant_zeros,
    normal_form,
    normal_form_order,
    rational_fraction_fit,
    real_within_roundoff,
    state_space,
    stability_verdict,
    zero_dynamics_receptance,
)

from conftest import PIPELINES, assert_poles_close

GAP = 3.5e-5
# DESIGN.md, reference rig: zero dynamics (DOF 1 clamped), gaps open / closed
OPEN_HZ = np.array([10.45, 15.28])
CLOSED_HZ = np.array([12.27, 15.51])


def dynamic_stiffness(rig, freq, nl=None, X=None):
    omega = 2 * np.pi * np.asarray(freq)[:, None, None]
    Z = rig.K[None] - omega**2 * rig.M[None] + 1j * omega * rig.C[None]
    if nl is not None:
        Z[:, nl.dof, nl.dof] += nl.describing_function(X, 1.0)
    return Z


def clamped_poles(rig, free, nl=None, X=0.0, iterations=60):
    """Independent reference from M, C, K: eigenvalues of the clamped subsystem (rows/columns
    ``free``) with N_K and the damper h/ω at the nonlinear DOF, each pole self-consistent in ω."""
    free = np.asarray(free)
    M, C, K = (A[np.ix_(free, free)].copy() for A in (rig.M, rig.C, rig.K))
    p = free.size
    local = None if nl is None or nl.dof not in free else int(np.flatnonzero(free == nl.dof)[0])

    def eig(c):
        Cc, Kc = C.copy(), K.copy()
        if local is not None:
            Kc[local, local] += nl.stiffness.describing_function(X)
            Cc[local, local] += c
        A = np.block([[np.zeros((p, p)), np.eye(p)], [-np.linalg.solve(M, Kc), -np.linalg.solve(M, Cc)]])
        lam = np.linalg.eigvals(A)
        return lam[lam.imag > 0]

    poles = np.sort_complex(eig(0.0))
    for k in range(poles.size):
        lam = poles[k]
        for _ in range(iterations if local is not None else 1):
            c = nl.friction.equivalent_damping(X, lam.imag) if local is not None else 0.0
            cand = eig(c)
            lam = cand[np.argmin(np.abs(cand - lam))]
        poles[k] = lam
    return poles


@pytest.fixture(scope="module")
def nl(rig):
    return GapDescribingFunction.from_rig(rig.nonlinearity)


def test_normal_form_is_a_permutation_with_actuated_first():
    order = normal_form_order(4, [2, 0])
    np.testing.assert_array_equal(order, [2, 0, 1, 3])
    H = np.arange(16.0).reshape(4, 4)
    T = np.eye(4)[order]                       # z = T x, eq (17) for collocated inputs
    np.testing.assert_array_equal(normal_form(H, [2, 0]), T @ H @ T.T)


def test_schur_complement_is_the_clamped_receptance(rig, exact_modal, nl):
    """Eq (26) = ((H̃⁻¹)22)⁻¹ = receptance of DOFs 2, 3 with DOF 1 clamped, on every line."""
    freq = np.linspace(3, 25, 400)
    for X in (0.5 * GAP, 1.7 * GAP, 12 * GAP):
        H_nl = nonlinear_receptance(exact_modal, freq, nl, [X])[0]
        H_zd = zero_dynamics_receptance(H_nl, [0])
        clamped = np.linalg.inv(dynamic_stiffness(rig, freq, nl, X)[:, 1:, 1:])
        np.testing.assert_allclose(H_zd, clamped, rtol=1e-8)
        np.testing.assert_allclose(H_zd, np.linalg.inv(np.linalg.inv(H_nl)[:, 1:, 1:]), rtol=1e-8)
    # MIMO: DOFs 1 and 3 actuated leave DOF 2
    H_zd = zero_dynamics_receptance(H_nl, [0, 2])
    np.testing.assert_allclose(H_zd, np.linalg.inv(dynamic_stiffness(rig, freq, nl, X)[:, 1:2, 1:2]), rtol=1e-8)


def test_state_space_reproduces_the_modal_receptance(exact_modal):
    A, B, C, D = state_space(exact_modal)
    s = 2j * np.pi * np.array([3.0, 11.0, 17.7]) - 0.3
    H = np.array([C @ np.linalg.solve(z * np.eye(A.shape[0]) - A, B) + D for z in s])
    np.testing.assert_allclose(H, exact_modal.receptance_s(s), rtol=1e-10)


def test_below_the_gap_the_zero_dynamics_are_the_clamped_subsystem(rig, exact_modal, nl):
    X = np.array([0.2, 0.7, 1.0]) * GAP
    poles = exact_zero_dynamics_poles(exact_modal, nl, X, [0])
    fn, _ = natural_frequency_damping(poles)
    np.testing.assert_allclose(fn, np.broadcast_to(OPEN_HZ, fn.shape), rtol=1e-3)
    for row in poles:
        assert_poles_close(row, clamped_poles(rig, [1, 2]), rtol=1e-9)


def test_exact_poles_equal_the_self_consistent_clamped_eigenvalues(rig, exact_modal, nl):
    X = default_amplitudes(GAP, 40)
    poles = exact_zero_dynamics_poles(exact_modal, nl, X, [0])
    for x, row in zip(X, poles):
        assert_poles_close(row, clamped_poles(rig, [1, 2], nl, x), rtol=1e-8)


def test_large_amplitudes_approach_the_gap_closed_values_with_friction_damping(rig, exact_modal, nl):
    X = np.array([0.5, 20.0, 1e5]) * GAP
    poles = exact_zero_dynamics_poles(exact_modal, nl, X, [0])
    fn, zeta = natural_frequency_damping(poles)
    assert np.all(fn[1] > OPEN_HZ) and np.all(fn[1] < CLOSED_HZ * 1.001)
    # the friction damper (h → 2εk2/π) shifts |λ| by < 0.2 % from the undamped closed values
    np.testing.assert_allclose(fn[2], CLOSED_HZ, rtol=2e-3)
    assert np.all(zeta[1:] > zeta[0])          # friction adds damping
    frictionless = GapDescribingFunction(nl.gap, nl.k2, 0.0, nl.dof)
    fn0, _ = natural_frequency_damping(exact_zero_dynamics_poles(exact_modal, frictionless, X[2:], [0]))
    np.testing.assert_allclose(fn0[0], CLOSED_HZ, rtol=1e-3)


def test_friction_raises_zero_dynamics_damping(rig, exact_modal, nl):
    X = np.array([0.5, 1.05, 1.5, 3.0, 10.0]) * GAP
    frictionless = GapDescribingFunction(nl.gap, nl.k2, 0.0, nl.dof)
    _, zeta = natural_frequency_damping(exact_zero_dynamics_poles(exact_modal, nl, X, [0]))
    _, zeta0 = natural_frequency_damping(exact_zero_dynamics_poles(exact_modal, frictionless, X, [0]))
    np.testing.assert_allclose(zeta[0], zeta0[0], rtol=1e-12)
    assert np.all(zeta[1:] > zeta0[1:])
    assert np.all(zeta[1:, 0] > 1.01 * zeta0[1:, 0])
    assert zeta[3, 0] > 2 * zeta0[3, 0]        # the mode that moves with DOF 3 gains most


def test_the_papers_friction_sign_would_destabilise_the_zero_dynamics(exact_modal, nl):
    """With −i (eqs 9, 12, 38 as printed) the friction is a negative damper: a zero crosses over."""
    realisation = state_space(exact_modal)
    X = 3 * GAP
    k = nl.stiffness.describing_function(X)
    c = nl.friction.equivalent_damping(X, 2 * np.pi * 11.4)
    assert invariant_zeros(realisation, [0], nl.dof, k, +c).real.max() < 0
    assert invariant_zeros(realisation, [0], nl.dof, k, -c).real.max() > 0


def test_nonlinearity_on_an_actuated_dof_leaves_linear_zero_dynamics(rig, exact_modal, nl):
    X = np.array([0.5, 3.0, 20.0]) * GAP
    poles = exact_zero_dynamics_poles(exact_modal, nl, X, [2])
    for row in poles:
        assert_poles_close(row, clamped_poles(rig, [0, 1]), rtol=1e-9)


def test_two_actuated_dofs(rig, exact_modal, nl):
    X = np.array([0.5, 2.0, 8.0]) * GAP
    poles = exact_zero_dynamics_poles(exact_modal, nl, X, [0, 1])
    assert poles.shape == (3, 1)
    for x, row in zip(X, poles):
        assert_poles_close(row, clamped_poles(rig, [2], nl, x), rtol=1e-8)


def test_rational_fraction_fit_recovers_a_mimo_rational_model():
    M, K = np.diag([1.2, 0.9]), np.array([[4500.0, -1500.0], [-1500.0, 4300.0]])
    model = modal_from_mck(M, 3e-4 * K + 0.05 * M, K)
    freq = np.linspace(2, 30, 1500)
    fit = rational_fraction_fit(freq, model.receptance(freq), 2)
    assert_poles_close(fit.poles, model.poles, rtol=1e-8)
    assert fit.error < 1e-8
    np.testing.assert_allclose(fit(2j * np.pi * freq), model.receptance(freq), rtol=1e-6)
    siso = rational_fraction_fit(freq, model.receptance(freq)[:, 0, 0], 2)
    assert_poles_close(siso.poles, model.poles, rtol=1e-8)


def test_fit_and_exact_poles_agree_over_amplitude(rig, exact_modal, nl):
    """The paper's way (RFP fit of eq 26) against the invariant zeros: 0.5 % in frequency (issue 4)."""
    freq = np.linspace(2, 30, 2000)
    X = default_amplitudes(GAP, 30)
    H_nl = nonlinear_receptance(exact_modal, freq, nl, X)
    result = analyse_zero_dynamics(exact_modal, nl, freq, H_nl, X, [1], method="both")
    assert result.rfp_frequency_difference < 5e-3
    assert result.rfp_damping_difference < 1e-3
    below = X <= GAP
    np.testing.assert_allclose(result.poles_rfp[below], result.poles[below], rtol=1e-8)   # rational there


def test_verdict():
    X = np.array([1.0, 2.0, 3.0])
    poles = np.array([[-1 + 60j, -2 + 90j], [-0.5 + 61j, np.nan], [-0.8 + 62j, 0.3 + 91j]])
    v = stability_verdict(X, poles)
    assert not v["stable"] and v["max_real_part"] == 0.3 and v["worst_amplitude"] == 3.0
    v = stability_verdict(X[:2], poles[:2])
    assert v["stable"] and v["max_real_part"] == -0.5 and v["worst_amplitude"] == 2.0
    assert v["min_damping_ratio"] == pytest.approx(0.5 / abs(-0.5 + 61j))
    with pytest.raises(DataError):
        stability_verdict(X, np.full((3, 2), np.nan + 0j))
    # equal poles at every amplitude (nonlinearity on an actuated DOF): the smallest amplitude is named
    same = np.tile([-1 + 60j, -2 + 90j], (3, 1))
    v = stability_verdict(np.array([3.0, 1.0, 2.0]), same * (1 + 1e-14 * np.array([[1], [-1], [2]])))
    assert v["worst_amplitude"] == 1.0 and v["min_damping_amplitude"] == 1.0


@pytest.mark.parametrize("dofs", [[4], [0], [1, 1], [1, 2, 3]])
def test_bad_actuated_dofs(dofs):
    with pytest.raises(DataError):
        check_actuated(dofs, 3)


# ---------------------------------------------------------------- CLI


def _sweep_file(tmp_path, rig, C=None, amplitudes="1e-5,3.5e-5,5e-5,1e-4,3e-4,7e-4"):
    model = modal_from_mck(rig.M, rig.C if C is None else C, rig.K)
    modal_path = tmp_path / "modal.h5"
    store.write(modal_path, "modal", modal.to_datasets(model, np.linspace(2, 30, 1500)))
    sweep_path = tmp_path / "sweep.h5"
    result = CliRunner().invoke(main, ["sweep", str(modal_path), "-o", str(sweep_path), "--config",
                                       str(PIPELINES / "gap_rig.toml"), "--amplitudes", amplitudes])
    assert result.exit_code == 0, result.output
    return sweep_path


def test_cli_zerodyn_both_methods(tmp_path, rig):
    sweep = _sweep_file(tmp_path, rig)
    out = tmp_path / "zerodyn.h5"
    result = CliRunner().invoke(main, ["zerodyn", str(sweep), "-o", str(out), "--actuated-dofs", "1", "--json"])
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout)
    assert summary["stable"] is True and summary["max_real_part"] < 0
    assert summary["rfp_frequency_difference"] < 5e-3
    data = store.read(out, "zerodyn")
    attrs = data.group_attrs("zerodyn")
    assert attrs["stable"] and list(np.atleast_1d(attrs["actuated_dofs"])) == [1] and attrs["method"] == "both"
    np.testing.assert_array_equal(data["zerodyn/dofs"], [2, 3])
    assert data["zerodyn/H"].shape == (6, 1500, 2, 2) and data["zerodyn/poles"].shape == (6, 2)
    assert data["zerodyn/poles_rfp"].shape == (6, 2)
    fn = np.abs(data["zerodyn/poles"][0]) / (2 * np.pi)
    np.testing.assert_allclose(fn, OPEN_HZ, rtol=1e-3)
    text = CliRunner().invoke(main, ["zerodyn", str(sweep), "-o", str(tmp_path / "z2.h5"), "--method", "exact"])
    assert text.exit_code == 0 and "STABLE for all amplitudes" in text.stdout


def test_cli_zerodyn_unstable_is_a_result_and_fail_unstable_exits_3(tmp_path, rig):
    sweep = _sweep_file(tmp_path, rig, C=-rig.C, amplitudes="1e-5,1e-4")    # negative damping: unstable
    out = tmp_path / "zerodyn.h5"
    result = CliRunner().invoke(main, ["zerodyn", str(sweep), "-o", str(out), "--method", "exact"])
    assert result.exit_code == 0, result.output
    assert "UNSTABLE" in result.stdout
    assert not store.read(out, "zerodyn").group_attrs("zerodyn")["stable"]
    result = CliRunner().invoke(main, ["zerodyn", str(sweep), "-o", str(out), "--method", "rfp", "--fail-unstable"])
    assert result.exit_code == 3
    assert out.exists()


@pytest.mark.parametrize("dofs, code, message", [("4", 1, "not one of the model's DOFs"), ("0", 2, "start at 1"),
                                                 ("1,2,3", 1, "no zero dynamics"), ("x", 2, "not a DOF number")])
def test_cli_zerodyn_bad_actuated_dofs(tmp_path, rig, dofs, code, message):
    sweep = _sweep_file(tmp_path, rig, amplitudes="1e-5")
    out = tmp_path / "zerodyn.h5"
    result = CliRunner().invoke(main, ["zerodyn", str(sweep), "-o", str(out), "--actuated-dofs", dofs])
    assert result.exit_code == code
    lines = result.stderr.strip().splitlines()
    assert message in result.stderr and (code == 2 or len(lines) == 1 and lines[0].startswith("error: ")), lines
    assert not out.exists()


def test_cli_zerodyn_wrong_file_kind(tmp_path, rig):
    modal_path = tmp_path / "modal.h5"
    store.write(modal_path, "modal", modal.to_datasets(modal_from_mck(rig.M, rig.C, rig.K), np.linspace(2, 30, 30)))
    result = CliRunner().invoke(main, ["zerodyn", str(modal_path), "-o", str(tmp_path / "z.h5")])
    assert result.exit_code == 1 and "expected a sweep file" in result.stderr


def test_invariant_zeros_null_the_actuated_receptance_with_residual_terms(exact_modal, nl):
    """With upper (D) and lower (L/s²) residuals and N = k + s c fed back, every zero z makes the
    actuated receptance H_nl,11(z) of eq (13), evaluated directly from eq (2), vanish."""
    model = modal.ModalModel(exact_modal.poles, exact_modal.residues, exact_modal.dofs,
                             lower=np.diag([2.0, 1.0, 3.0]) * 1e-2, upper=np.full((3, 3), 2e-6) + np.eye(3) * 1e-6)
    k, c = 900.0, 1.5
    zeros = invariant_zeros(state_space(model), [0], nl.dof, k, c)
    zeros = zeros[zeros.imag > 0]            # (the lower residual adds decoupling zeros at s = 0)
    assert zeros.size >= 2
    scale = np.abs(model.receptance_s(2j * np.pi * np.array([9.0]))[0, 0, 0])
    for z in zeros:
        H = model.receptance_s(np.array([z]))[0]
        H_nl = H - (k + z * c) * np.outer(H[:, nl.dof], H[nl.dof, :]) / (1 + (k + z * c) * H[nl.dof, nl.dof])
        assert abs(H_nl[0, 0]) < 1e-7 * scale, (z, abs(H_nl[0, 0]) / scale)


def test_fitted_residues_with_noise_do_not_add_spurious_zero_dynamics_poles(rig, exact_modal, nl):
    """A fitted residue is rank one plus noise (σ₂/σ₁ ≈ 1e-4 on the sample hammer test, wt-fit):
    the realisation must stay minimal, or decoupling zeros at the modal poles pass for zero-dynamics
    poles (found running the sample pipeline)."""
    rng = np.random.default_rng(3)
    noise = rng.normal(size=exact_modal.residues.shape) + 1j * rng.normal(size=exact_modal.residues.shape)
    noise = 0.5 * (noise + noise.transpose(0, 2, 1))
    scale = np.abs(exact_modal.residues).max(axis=(1, 2))[:, None, None]
    noisy = modal.ModalModel(exact_modal.poles, exact_modal.residues + 3e-4 * scale * noise, exact_modal.dofs)
    X = np.array([0.5, 3.0, 20.0]) * GAP
    poles = exact_zero_dynamics_poles(noisy, nl, X, [0])
    assert poles.shape == (3, 2)
    for x, row in zip(X, poles):
        assert_poles_close(row, clamped_poles(rig, [1, 2], nl, x), rtol=2e-3)
    freq = np.linspace(2, 30, 1500)
    result = analyse_zero_dynamics(noisy, nl, freq, nonlinear_receptance(noisy, freq, nl, X), X, [1])
    assert result.rfp_frequency_difference < 5e-3
    assert 1e-4 < result.residue_rank_defect < 1e-2


def test_branches_do_not_depend_on_the_order_of_the_amplitude_grid(exact_modal, nl):
    X = default_amplitudes(GAP, 24)
    shuffled = np.random.default_rng(0).permutation(X.size)
    np.testing.assert_allclose(exact_zero_dynamics_poles(exact_modal, nl, X[shuffled], [0]),
                               exact_zero_dynamics_poles(exact_modal, nl, X, [0])[shuffled], rtol=1e-12)


def test_cli_zerodyn_rfp_only_and_band(tmp_path, rig):
    sweep = _sweep_file(tmp_path, rig, amplitudes="1e-5,1e-4")
    out = tmp_path / "zerodyn.h5"
    result = CliRunner().invoke(main, ["zerodyn", str(sweep), "-o", str(out), "--method", "rfp", "--band", "8", "20"])
    assert result.exit_code == 0, result.output
    data = store.read(out, "zerodyn")
    assert data.group_attrs("zerodyn")["method"] == "rfp"
    np.testing.assert_allclose(np.abs(data["zerodyn/poles"][0]) / (2 * np.pi), OPEN_HZ, rtol=1e-3)
    for band, code in ((["20", "8"], 2), (["x", "8"], 2), (["8:20"], 2), (["40", "50"], 1)):
        bad = tmp_path / "bad.h5"
        result = CliRunner().invoke(main, ["zerodyn", str(sweep), "-o", str(bad), "--method", "rfp", "--band", *band])
        assert result.exit_code == code, (band, result.output)
        assert code == 2 or result.stderr.startswith("error: ") and len(result.stderr.strip().splitlines()) == 1
        assert not bad.exists()


def test_a_real_artefact_zero_far_out_is_real_and_does_not_flip_the_verdict(exact_modal, nl):
    """A fitted residue with a phase error (here −0.01 rad on mode 2) makes Σ R_j + R_j* ≠ 0, so
    H11 falls off as 1/s instead of 1/s² and has one more zero: real and far out (+5.3·10⁴ rad/s).
    QZ returns it with an imaginary part of round-off size and either sign; with Im > 0 it passed
    for a zero-dynamics pole and turned the verdict to unstable (seen on noisy fits in robust)."""
    R = exact_modal.residues.copy()
    R[1] = R[1] * np.exp(-0.01j)
    model = modal.ModalModel(exact_modal.poles, R, exact_modal.dofs)
    zeros = invariant_zeros(state_space(model), [0])
    far = zeros[np.abs(zeros) > 1e4]
    # independent reference: the roots of the numerator of H11 = Σ r_k / (s − p_k) over all 2P poles
    p = np.concatenate([model.poles, model.poles.conj()])
    r = np.concatenate([R[:, 0, 0], R[:, 0, 0].conj()])
    numerator = sum(r[k] * np.poly(np.delete(p, k)) for k in range(p.size))
    roots = np.roots(numerator)
    reference = roots[np.argmax(np.abs(roots))]
    assert far.size == 1 and far[0].imag == 0.0
    assert far[0].real == pytest.approx(reference.real, rel=1e-6) and far[0].real > 5e4
    X = default_amplitudes(GAP, 24)
    poles = exact_zero_dynamics_poles(model, nl, X, [0])
    assert poles.shape == (24, 2) and np.nanmax(np.abs(poles)) < 2 * np.pi * 30
    verdict = stability_verdict(X, poles)
    assert verdict["stable"] and -0.5 < verdict["max_real_part"] < -0.4


def test_real_within_roundoff_snaps_only_imaginary_parts_inside_the_error_bound():
    from recepfl.zerodyn import real_within_roundoff

    # a diagonal pencil: each zero's condition number is 1, its error bound u·10·3·(‖P0‖ + |z|) ≈ 7e-14
    zeros = np.array([5.0 + 1e-14j, 3.0 + 1e-6j, 3.0 - 1e-6j])
    P0, P1 = np.diag(zeros), np.eye(3, dtype=complex)
    out = real_within_roundoff(zeros, P0, P1)
    assert out[0] == 5.0 and out[0].imag == 0.0                 # round-off: real
    np.testing.assert_array_equal(out[1:], zeros[1:])           # a genuine (well conditioned) pair stays
    lone = real_within_roundoff(np.array([3.0 + 1e-6j]), np.diag([3.0 + 1e-6j]), np.eye(1, dtype=complex))
    assert lone[0].imag == 1e-6                                 # no mirror, but far outside its bound: kept


def _reference_pencil_zeros(realisation, actuated, nl_dof, k, c):
    """Independent reference of the invariant zeros: the Rosenbrock pencil of the docstring of
    ``invariant_zeros`` written entry by entry, its u_a and y_d columns balanced, scipy.linalg.eig,
    and the round-off test with both spectral norms computed (the code before ZeroPencil)."""
    import scipy.linalg

    A, B, C, D = realisation
    N, n = A.shape[0], B.shape[1]
    a = np.asarray(actuated)
    m, size = a.size, N + a.size + 1
    Ea, ed = np.eye(n)[:, a], np.eye(n)[:, nl_dof]
    Bd, Dd = B @ ed, D @ ed
    M0, M1 = np.zeros((size, size), complex), np.zeros((size, size), complex)
    M0[:N, :N], M0[:N, N:N + m], M0[:N, -1] = A, B @ Ea, -k * Bd
    M0[N, :N], M0[N, N:N + m], M0[N, -1] = C[nl_dof], D[nl_dof] @ Ea, -k * Dd[nl_dof] - 1.0
    M0[N + 1:, :N], M0[N + 1:, N:N + m], M0[N + 1:, -1] = C[a], D[a] @ Ea, -k * Dd[a]
    M1[:N, :N], M1[:N, -1], M1[N, -1], M1[N + 1:, -1] = -np.eye(N), -c * Bd, -c * Dd[nl_dof], -c * Dd[a]
    scale = np.ones(size)
    for j in range(N, size):
        column = np.abs(np.concatenate([M0[:, j], M1[:, j]])).max()
        scale[j] = 1.0 / column if column > 0 else 1.0
    M0, M1 = M0 * scale, M1 * scale
    alpha, beta = scipy.linalg.eig(M0, -M1, right=False, homogeneous_eigvals=True)
    finite = np.abs(beta) > 1e-9 * np.hypot(np.abs(alpha), np.abs(beta))
    zeros = alpha[finite] / beta[finite]
    zeros = zeros[np.abs(zeros) < 1e3 * max(np.abs(np.diag(A)).max(), 1.0)]
    return _reference_real_within_roundoff(zeros, M0, -M1)


def _reference_real_within_roundoff(zeros, P0, P1):
    """real_within_roundoff with ‖P0‖₂ and ‖P1‖₂ computed every time (two SVDs)."""
    zeros = np.array(zeros, dtype=complex)
    if zeros.size == 0:
        return zeros
    eps, tiny = np.finfo(float).eps, np.finfo(float).tiny
    mirrors = np.abs(zeros[:, None] - np.conj(zeros)[None, :])
    np.fill_diagonal(mirrors, np.inf)
    n0, n1 = np.linalg.norm(P0, 2), np.linalg.norm(P1, 2)
    near_axis = np.abs(zeros.imag) <= np.cbrt(eps) * (np.abs(zeros) + n0 / max(n1, tiny))
    candidates = (2.0 * np.abs(zeros.imag) < mirrors.min(axis=1)) | near_axis
    u = eps * 10.0 * P0.shape[0]
    for i in np.flatnonzero(candidates & (zeros.imag != 0)):
        z = zeros[i]
        U, _, Vh = np.linalg.svd(P0 - z * P1)
        gap = abs(U[:, -1].conj() @ P1 @ Vh[-1].conj())
        if abs(z.imag) <= (u * (n0 + abs(z) * n1) / gap if gap > 0 else np.inf):
            zeros[i] = complex(z.real, 0.0)
    return zeros


def test_zero_pencil_gives_the_zeros_of_the_pencil_built_entry_by_entry_to_the_bit(exact_modal, nl):
    """ZeroPencil (built once, LAPACK zggev called directly, the norms of the round-off test only
    when a decision needs them) against the pencil written out and solved by scipy.linalg.eig: the
    same bits, for the exact model, a fitted-like model with the far real artefact zero (a residue
    phase error) and MIMO, over N_K and c_eq of the gap's range."""
    from recepfl.normalform import ZeroPencil

    R = exact_modal.residues.copy()
    R[1] = R[1] * np.exp(-0.01j)
    artefact = modal.ModalModel(exact_modal.poles, R, exact_modal.dofs)
    rng = np.random.default_rng(7)
    grid = [(0.0, 0.0), (1722.6, 0.0)] + [(rng.uniform(0, 1800), rng.uniform(0, 3)) for _ in range(15)]
    real_zeros = 0
    for model, actuated in ((exact_modal, [0]), (artefact, [0]), (exact_modal, [0, 1])):
        realisation = state_space(model)
        pencil = ZeroPencil(realisation, actuated, nl.dof)
        for k, c in grid:
            fast, reference = pencil.zeros(k, c), _reference_pencil_zeros(realisation, actuated, nl.dof, k, c)
            assert fast.tobytes() == reference.tobytes()
            assert invariant_zeros(realisation, actuated, nl.dof, k, c).tobytes() == reference.tobytes()
            real_zeros += int(np.count_nonzero(fast.imag == 0))
    assert real_zeros >= len(grid)          # the artefact's real zero, made real every time


def test_real_within_roundoff_decides_as_with_the_spectral_norms(monkeypatch):
    """The norm bounds (max |p_ij| ≤ ‖P‖₂ ≤ ‖P‖_F) settle a decision only where both ends agree;
    random pencils with zeros over 20 decades of |Im z| (many at the thresholds) decide exactly as
    with both 2-norms computed, and some of them needed the exact norms."""
    from recepfl.normalform import _SpectralNorms

    exact_calls = []
    original = _SpectralNorms.exact
    monkeypatch.setattr(_SpectralNorms, "exact", lambda self: exact_calls.append(1) or original(self))
    rng = np.random.default_rng(3)
    snapped = 0
    for _ in range(3000):
        size = int(rng.integers(1, 9))
        z = rng.normal(size=size) * 10 ** rng.uniform(-3, 5) + 1j * rng.choice([-1, 1], size) * 10 ** rng.uniform(-18, 2, size)
        Q = np.linalg.qr(rng.normal(size=(size, size)) + 1j * rng.normal(size=(size, size)))[0]
        P1 = np.diag(10 ** rng.uniform(-3, 3, size)) @ (np.eye(size) + 10 ** rng.uniform(-8, 0) * rng.normal(size=(size, size)))
        P0 = P1 @ Q @ np.diag(z) @ Q.conj().T
        fast = real_within_roundoff(z, P0, P1.astype(complex))
        assert fast.tobytes() == _reference_real_within_roundoff(z, P0, P1.astype(complex)).tobytes()
        snapped += int(np.count_nonzero((fast.imag == 0) & (z.imag != 0)))
    assert snapped > 1000 and 0 < len(exact_calls) < 1500
