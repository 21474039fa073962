"""Global RFP, stabilisation, modal constants and the dynamic-stiffness fit (issue 3).

References: the reference rig's exact modal model (``exact_modal``: eigen-solution of M, C, K,
independent of the fit), its M, C, K matrices (``rig``), and the peer library sdypy-EMA
(LSCF poles + LSFD constants) on the same noisy data.
"""


import numpy as np
import pytest

from recepfl.errors import FitError
from recepfl.fit import fit_frf, inverse_receptances
from recepfl.lsfd import measured_layout, modal_constants, residue_matrices
from recepfl.modal import synthesise
from recepfl.ratfit import denominator_roots, forsythe_basis
from recepfl.rfp import OrderPoles, global_rfp
from recepfl.stabilisation import DAMPING, FREQUENCY, NEW, RESIDUE, Tolerances, build_diagram, choose_poles

from conftest import assert_poles_close
from peer_fit import noisy, sdypy_lscf

FREQ = np.linspace(0.0, 30.0, 1201)  # 0.025 Hz lines, as a 40 s record
BAND = (1.0, 30.0)
DOFS = np.array([1, 2, 3])


def column(rig, freq=FREQ, q=0):
    return rig.receptance(freq)[:, :, q : q + 1]


# ---------------------------------------------------------------- building blocks


def test_forsythe_basis_is_orthonormal_and_recurrence_holds():
    omega = 2 * np.pi * np.linspace(1, 30, 400)
    basis = forsythe_basis(omega, 20)
    Q = basis.stacked
    np.testing.assert_allclose(Q.T @ Q, np.eye(21), atol=1e-12)
    # s/ω_max φ_i = Σ_j recurrence[j, i] φ_j, real coefficients
    s = 1j * omega / basis.omega_max
    lhs = s[:, None] * basis.phi[:, :20]
    np.testing.assert_allclose(lhs, basis.phi @ basis.recurrence, atol=1e-10)
    assert basis.recurrence.dtype.kind == "f"


def test_forsythe_basis_evaluated_off_its_lines():
    # ForsytheBasis.evaluate (the recurrence at any s) gives φ back on the lines and, elsewhere,
    # the polynomials themselves: Σ d_i φ_i(s) of a least-squares expansion of a known cubic
    omega = 2 * np.pi * np.linspace(1, 30, 300)
    basis = forsythe_basis(omega, 5)
    np.testing.assert_allclose(basis.evaluate(1j * omega), basis.phi, atol=1e-12)
    s = 1j * omega
    cubic = (s + 3.0) * (s**2 + 2.0 * s + 4.0e4)
    d = np.linalg.lstsq(basis.stacked[:, :4], np.concatenate([cubic.real, cubic.imag]), rcond=None)[0]
    elsewhere = np.array([-7.0 + 0.0j, 5.0 + 20.0j, 1j * 2 * np.pi * 45.0])
    np.testing.assert_allclose(basis.evaluate(elsewhere)[:, :4] @ d,
                               (elsewhere + 3.0) * (elsewhere**2 + 2.0 * elsewhere + 4.0e4), rtol=1e-9)


def test_denominator_roots_of_a_known_polynomial():
    # D(s) = (s − λ)(s − λ*)(s − μ)(s − μ*) expanded in the basis by least squares: its roots back
    omega = 2 * np.pi * np.linspace(1, 30, 300)
    basis = forsythe_basis(omega, 4)
    lam, mu = -1 + 50j, -3 + 120j
    s = 1j * omega
    D = (s - lam) * (s - lam.conjugate()) * (s - mu) * (s - mu.conjugate())
    d = np.linalg.lstsq(basis.stacked, np.concatenate([D.real, D.imag]), rcond=None)[0]
    roots = denominator_roots(basis, d)
    assert_poles_close(roots[roots.imag > 0], [lam, mu], rtol=1e-10)


def test_whitened_solve_is_solve_triangular_bit_for_bit():
    # ratfit calls LAPACK's trtrs as scipy.linalg.solve_triangular does, without its wrapper: the
    # same numbers bit for bit on the Cholesky factor (C order) and on the QR fallback's (Fortran
    # order, when B is not positive definite), and non-finite moments refused as solve_triangular does
    from scipy.linalg import solve_triangular

    from recepfl.ratfit import _whitened

    rng = np.random.default_rng(3)
    Qw = rng.standard_normal((40, 5))
    C = rng.standard_normal((3, 2, 5))   # (n+1, K, m+1): B is (m+1, m+1)
    rhs = C.reshape(-1, 5).T
    B = Qw.T @ Qw
    expected = solve_triangular(np.linalg.cholesky(B), rhs, lower=True).T.reshape(C.shape)
    assert np.array_equal(_whitened(B, C, lambda: Qw), expected)
    indefinite = B - 2 * np.linalg.eigvalsh(B).max() * np.eye(5)
    lower = np.linalg.qr(Qw, mode="r").T
    assert lower.flags.f_contiguous
    expected = solve_triangular(lower, rhs, lower=True).T.reshape(C.shape)
    assert np.array_equal(_whitened(indefinite, C, lambda: Qw), expected)
    with pytest.raises(ValueError, match="infs or NaNs"):
        _whitened(B, np.where(C > 1.0, np.nan, C), lambda: Qw)


def test_global_rfp_exact_order_recovers_poles(rig, exact_modal):
    sel = (FREQ >= BAND[0]) & (FREQ <= BAND[1])
    orders = global_rfp(FREQ[sel], column(rig)[sel, :, 0], [3])
    # the reduced normal equations limit the raw RFP poles to ~1e-9 on exact data (refined later)
    assert_poles_close(orders.poles[0], exact_modal.poles, rtol=1e-8)


def _stacked_rfp_poles(freq, H, n_modes, weight):
    """Brute-force linearised RFP: numerators and monic denominator in monomials of s/ω_max, one dense lstsq.

    Independent of the Forsythe basis and of the eliminated normal equations of ``global_rfp``.
    Rows: weight · [Re; Im] of N_k(s) − H_k(s) D(s) for every line and FRF; D monic of degree 2N.
    """
    omega = 2 * np.pi * freq
    s = 1j * omega / omega.max()
    n, K = 2 * n_modes, H.shape[1]
    powers = s[:, None] ** np.arange(n + 1)[None, :]          # (F, n + 1)
    blocks = []
    for k in range(K):
        numerator = np.zeros((freq.size, K * n), complex)
        numerator[:, k * n:(k + 1) * n] = powers[:, :n]       # degree 2N − 1
        blocks.append((np.hstack([numerator, -H[:, k:k + 1] * powers[:, :n]]), H[:, k] * powers[:, n]))
    A = np.vstack([b[0] for b in blocks]) * np.tile(weight, K)[:, None]
    rhs = np.concatenate([b[1] for b in blocks]) * np.tile(weight, K)
    coef = np.linalg.lstsq(np.vstack([A.real, A.imag]), np.concatenate([rhs.real, rhs.imag]), rcond=None)[0]
    d = np.append(coef[K * n:], 1.0)
    roots = np.roots(d[::-1]) * omega.max()   # roots in s/ω_max → s
    return np.sort_complex(roots[roots.imag > 0]), d, powers


@pytest.mark.parametrize("start_weight,iterations", [("unit", 1), ("data", 1), ("data", 2)])
def test_global_rfp_equals_the_stacked_least_squares(rig, start_weight, iterations):
    # 9 noisy FRFs (the full matrix) at the exact order 3: the moment-based normal equations of
    # global_rfp (Gram summed over FRFs, numerators eliminated, Sanathanan–Koerner re-weighting)
    # must give the poles of the plain stacked least squares
    sel = (FREQ >= BAND[0]) & (FREQ <= BAND[1])
    H = noisy(rig.receptance(FREQ)[sel], 3, "additive").reshape(sel.sum(), -1)
    Hn = H / np.sqrt(np.mean(np.abs(H) ** 2, axis=0))
    weight = np.ones(sel.sum()) if start_weight == "unit" else np.sqrt(np.mean(np.abs(Hn) ** 2, axis=1))
    expected, d, powers = _stacked_rfp_poles(FREQ[sel], Hn, 3, weight)
    for _ in range(iterations - 1):
        expected, d, powers = _stacked_rfp_poles(FREQ[sel], Hn, 3, 1.0 / np.abs(powers @ d))
    got = global_rfp(FREQ[sel], H, [3], iterations=iterations, start_weight=start_weight).poles[0]
    assert_poles_close(got, expected, rtol=1e-8)


def test_refinement_reaches_the_full_nonlinear_least_squares_optimum(rig, exact_modal):
    # refine_poles (variable projection, own Levenberg–Marquardt) against scipy least_squares on the
    # full eq (2) problem, poles and residues all free, finite-difference Jacobian
    from scipy.optimize import least_squares

    from recepfl.fit import refine_poles

    sel = (FREQ >= BAND[0]) & (FREQ <= BAND[1])
    freq = FREQ[sel]
    H = noisy(column(rig)[sel], 5, "additive")[:, :, 0]
    Hn = H / np.sqrt(np.mean(np.abs(H) ** 2, axis=0))   # refine_poles weighs every FRF by its RMS
    start = exact_modal.poles * (1 + 0.003 * np.array([1, -1, 1]))
    refined, rejected = refine_poles(freq, H, start)
    assert not rejected.any()

    s = 2j * np.pi * freq
    P, K = start.size, H.shape[1]

    def residual(x):
        lam = x[:P] + 1j * x[P:2 * P]
        R = (x[2 * P:2 * P + P * K] + 1j * x[2 * P + P * K:]).reshape(P, K)
        model = (1 / (s[:, None] - lam[None]) @ R) + (1 / (s[:, None] - lam.conj()[None]) @ R.conj())
        e = (model - Hn).ravel()
        return np.concatenate([e.real, e.imag])

    R0 = modal_constants(freq, Hn, start).residues
    x0 = np.concatenate([start.real, start.imag, R0.real.ravel(), R0.imag.ravel()])
    sol = least_squares(residual, x0, x_scale="jac", xtol=1e-14, ftol=1e-14, gtol=1e-14)
    assert_poles_close(refined, sol.x[:P] + 1j * sol.x[P:2 * P], rtol=1e-7)
    # and it moved the poles well beyond that tolerance from the start
    assert np.min(np.abs(refined - start) / np.abs(start)) > 1e-4


def test_lsfd_constants_with_exact_poles(rig, exact_modal):
    H = column(rig)[:, :, 0]
    constants = modal_constants(FREQ[1:], H[1:], exact_modal.poles)
    np.testing.assert_allclose(constants.residues, exact_modal.residues[:, :, 0], rtol=1e-9)
    # rank-one expansion R_j = r rᵀ / r_q is the exact symmetric R_j (eq 2, reciprocity)
    layout = measured_layout(DOFS, [1])
    R = residue_matrices(constants.residues[:, :, None], layout)
    np.testing.assert_allclose(R, exact_modal.residues, rtol=1e-8, atol=1e-12 * np.abs(R).max())


def test_stabilisation_status_codes():
    # hand-made orders around one true pole λ (the FRF is its eq (2) term): status by the tolerances
    lam = -0.5 + 2j * np.pi * 10.0
    freq = np.linspace(5, 15, 400)
    H = synthesise([lam], np.array([[[1e-3j]]]), freq=freq)[:, :, 0]
    shifted_f = lam.real + 1j * lam.imag * 1.02           # 2 % in frequency
    shifted_z = 1.2 * lam.real + 1j * lam.imag            # 20 % in damping only
    orders = OrderPoles(orders=np.array([1, 2, 3, 4, 5]), poles=[
        np.array([lam]), np.array([lam * (1 + 1e-4)]), np.array([lam * (1 + 2e-4)]), np.array([shifted_z]),
        np.array([shifted_f])])
    diagram = build_diagram(freq, H, orders, (5, 15), Tolerances())
    assert list(diagram.status[:, 0]) == [NEW, RESIDUE, RESIDUE, FREQUENCY, NEW]
    poles, chosen, _ = choose_poles(diagram, Tolerances(min_stable=2))
    np.testing.assert_allclose(poles, [lam * (1 + 2e-4)])
    np.testing.assert_array_equal(chosen, [[2, 0]])  # the highest order of the stable cluster
    with pytest.raises(FitError, match="no mode in the band"):
        choose_poles(diagram, Tolerances(min_stable=3))
    # a residue tolerance below the residue change between orders demotes them to DAMPING
    strict = build_diagram(freq, H, orders, (5, 15), Tolerances(residue=1e-12))
    assert list(strict.status[1:3, 0]) == [DAMPING, DAMPING]
    # a pole outside the band is dropped
    assert build_diagram(freq, H, orders, (5, 9.5), Tolerances()).status.max() < 0


# ---------------------------------------------------------------- noise-free rig


@pytest.mark.parametrize("q", [0, 2])
def test_noise_free_column(rig, exact_modal, q):
    result = fit_frf(FREQ, column(rig, q=q), DOFS, [q + 1], band=BAND)
    np.testing.assert_allclose(result.fn, exact_modal.fn, rtol=1e-6)
    np.testing.assert_allclose(result.zeta, exact_modal.zeta, rtol=1e-6)
    scale = np.abs(exact_modal.residues).max(axis=(1, 2), keepdims=True)
    assert np.all(np.abs(result.model.residues - exact_modal.residues) <= 1e-5 * scale)
    # dynamic stiffness of the synthesised matrix: row 1 of M, C, K (DESIGN.md point 7)
    m, c, k = result.dynamic_stiffness
    np.testing.assert_allclose(m[0], rig.M[0], atol=1e-4 * rig.M[0, 0])
    np.testing.assert_allclose(c[0], rig.C[0], atol=1e-4 * rig.C[0, 0])
    np.testing.assert_allclose(k[0], rig.K[0], atol=1e-4 * rig.K[0, 0])
    assert result.fit_error.max() < 1e-8 and not result.warnings
    assert np.all(result.diagram.status[result.chosen[:, 0], result.chosen[:, 1]] == RESIDUE)


def test_noise_free_row_and_matrix(rig, exact_modal):
    H = rig.receptance(FREQ)
    row = fit_frf(FREQ, H[:, :1, :], [1], DOFS, band=BAND)
    np.testing.assert_allclose(row.model.poles, exact_modal.poles, rtol=1e-8)
    np.testing.assert_allclose(row.model.residues, exact_modal.residues, rtol=1e-6, atol=1e-9 * np.abs(
        exact_modal.residues).max())
    # the full matrix with its inputs listed in another order
    full = fit_frf(FREQ, H[:, :, [2, 0, 1]], DOFS, [3, 1, 2], band=BAND)
    np.testing.assert_allclose(full.model.residues, exact_modal.residues, rtol=1e-6, atol=1e-9 * np.abs(
        exact_modal.residues).max())
    # mode shapes normalised from the driving point: ψ ψᵀ = R_j
    psi = full.mode_shapes
    np.testing.assert_allclose(psi[:, :, None] * psi[:, None, :], full.model.residues, atol=1e-12)


def test_window_decay_is_corrected(rig, exact_modal):
    # an exponential window e^(−σ_w t) on the response: H_w(s) = H(s + σ_w), every pole moved by −σ_w
    sigma_w = 0.8
    H_w = synthesise(exact_modal.poles - sigma_w, exact_modal.residues, freq=FREQ)[:, :, :1]
    plain = fit_frf(FREQ, H_w, DOFS, [1], band=BAND)
    assert np.all(plain.zeta > 1.5 * exact_modal.zeta)  # the window makes the rig look more damped
    corrected = fit_frf(FREQ, H_w, DOFS, [1], band=BAND, window_decay=sigma_w)
    np.testing.assert_allclose(corrected.model.poles, exact_modal.poles, rtol=1e-9)
    assert corrected.window_decay == sigma_w


def test_window_on_accelerance_is_divided_out(rig, exact_modal):
    # the window acts on the measured accelerance: A_w(iω) = A(iω + σ_w), A(s) = s² H(s); the import
    # then gives H_meas = A_w / (iω)² = ((iω + σ_w)/iω)² H(iω + σ_w) (not H(iω + σ_w) alone)
    sigma_w = 0.1
    freq = FREQ[1:]
    s = 2j * np.pi * freq
    H_shift = synthesise(exact_modal.poles - sigma_w, exact_modal.residues, s=s)[:, :, :1]
    H_meas = ((s + sigma_w) / s)[:, None, None] ** 2 * H_shift
    result = fit_frf(freq, H_meas, DOFS, [1], band=BAND, window_decay=sigma_w, window_quantity="accelerance")
    np.testing.assert_allclose(result.model.poles, exact_modal.poles, rtol=1e-9)
    scale = np.abs(exact_modal.residues).max(axis=(1, 2), keepdims=True)
    assert np.all(np.abs(result.model.residues - exact_modal.residues) <= 1e-6 * scale)
    np.testing.assert_allclose(result.dynamic_stiffness[1][0], rig.C[0], atol=1e-4 * rig.C[0, 0])
    assert result.fit_error.max() < 1e-8  # H_fit carries the window factor: comparable with the data
    # treated as a windowed receptance, the residues tilt by ≈ 2σ_w/ω_j and c11 is far off
    naive = fit_frf(freq, H_meas, DOFS, [1], band=BAND, window_decay=sigma_w)
    assert abs(naive.dynamic_stiffness[1][0, 0] - rig.C[0, 0]) > 0.2 * rig.C[0, 0]


def test_residuals_for_a_band_without_mode_3(rig, exact_modal):
    band = (4.0, 14.0)
    result = fit_frf(FREQ, column(rig), DOFS, [1], band=band, residuals=True, modes=2)
    np.testing.assert_allclose(result.fn, exact_modal.fn[:2], rtol=1e-5)
    np.testing.assert_allclose(result.zeta, exact_modal.zeta[:2], rtol=1e-3)
    assert result.model.lower is not None and result.model.upper is not None
    without = fit_frf(FREQ, column(rig), DOFS, [1], band=band, residuals=False, modes=2)
    assert result.fit_error.max() < without.fit_error.max()


def test_modes_and_near_choices(rig, exact_modal):
    result = fit_frf(FREQ, column(rig), DOFS, [1], band=BAND, near=[7.0, 11.5, 18.0])
    np.testing.assert_allclose(result.fn, exact_modal.fn, rtol=1e-8)
    # one mode in a narrow band with residuals for the others
    result = fit_frf(FREQ, column(rig), DOFS, [1], band=(9.5, 13.0), near=[11.0], residuals=True)
    np.testing.assert_allclose(result.fn, exact_modal.fn[1:2], rtol=1e-4)  # residuals only approximate mode 1
    # one mode alone cannot give an invertible 3×3 receptance: no dynamic stiffness, and a warning says so
    with pytest.raises(FitError, match="fit error above"):       # two modes missing: refused (issue 9)
        fit_frf(FREQ, column(rig), DOFS, [1], band=BAND, near=[11.0])
    result = fit_frf(FREQ, column(rig), DOFS, [1], band=BAND, near=[11.0], max_error=2.0)
    assert result.dynamic_stiffness is None
    assert any("dynamic stiffness" in w for w in result.warnings)
    result = fit_frf(FREQ, column(rig), DOFS, [1], band=BAND, modes=2, max_error=2.0)
    assert result.fn.size == 2
    with pytest.raises(FitError, match="only 3 stable mode"):
        fit_frf(FREQ, column(rig), DOFS, [1], band=BAND, modes=4, max_order=6)


def test_inverse_receptances_of_figure_6(rig):
    result = fit_frf(FREQ, column(rig), DOFS, [1], band=BAND)
    Z_measured, Z_synth = inverse_receptances(column(rig)[40:], result.model, FREQ[40:], result.layout)
    omega = 2 * np.pi * FREQ[40:]
    Z_exact = rig.K[None] - omega[:, None, None] ** 2 * rig.M[None] + 1j * omega[:, None, None] * rig.C[None]
    np.testing.assert_allclose(Z_synth, Z_exact, rtol=1e-6, atol=1e-6 * np.abs(Z_exact).max())
    np.testing.assert_allclose(Z_measured, Z_exact, rtol=1e-6, atol=1e-6 * np.abs(Z_exact).max())


# ---------------------------------------------------------------- noisy data


@pytest.mark.parametrize("kind", ["relative", "additive"])
@pytest.mark.parametrize("seed", [1, 2])
def test_noisy_accuracy(rig, exact_modal, kind, seed):
    H = column(rig)
    Hn = noisy(H, seed, kind)
    result = fit_frf(FREQ, Hn, DOFS, [1], band=BAND)
    # issue 3: f_n within 0.2 %, ζ within 10 % of the rig's true values
    np.testing.assert_allclose(result.fn, exact_modal.fn, rtol=2e-3)
    np.testing.assert_allclose(result.zeta, exact_modal.zeta, rtol=0.10)
    # synthesised FRFs within 5 % of the measured ones at the resonances (lines nearest to f_n), on the
    # FRFs where the mode is visible (|H| at f_n at least 10 % of that FRF's peak)
    lines = np.searchsorted(result.freq, exact_modal.fn)
    measured = result.H[lines, :, 0]
    fitted = result.H_fit[lines, :, 0]
    visible = np.abs(measured) >= 0.1 * np.abs(result.H[:, :, 0]).max(axis=0)
    rel = np.abs(fitted - measured) / np.abs(measured)
    assert rel[visible].max() < 0.05, rel


@pytest.mark.parametrize("kind", ["relative", "additive"])
def test_no_worse_than_sdypy_ema(rig, exact_modal, kind):
    import sdypy.EMA  # noqa: F401  a test extra (pyproject.toml)
    ours, theirs = [], []
    for seed in range(4):
        Hn = noisy(column(rig), seed, kind)
        result = fit_frf(FREQ, Hn, DOFS, [1], band=BAND)
        ours.append(np.r_[result.fn / exact_modal.fn - 1, result.zeta / exact_modal.zeta - 1])
        fn, zeta = sdypy_lscf(FREQ, Hn[:, :, 0], np.round(exact_modal.fn, 1), BAND)
        theirs.append(np.r_[fn / exact_modal.fn - 1, zeta / exact_modal.zeta - 1])
    ours, theirs = np.abs(ours), np.abs(theirs)
    # RMS error over seeds and modes, f_n and ζ separately
    rms = lambda e: np.sqrt(np.mean(e**2))  # noqa: E731
    assert rms(ours[:, :3]) <= rms(theirs[:, :3])
    assert rms(ours[:, 3:]) <= rms(theirs[:, 3:])


# ---------------------------------------------------------------- bad input (library level)


def test_bad_inputs_raise_fit_error(rig):
    H = column(rig)
    with pytest.raises(FitError, match="outside the data"):
        fit_frf(FREQ, H, DOFS, [1], band=(40, 50))
    with pytest.raises(FitError, match="equations"):
        fit_frf(FREQ, H, DOFS, [1], band=(7.5, 7.51))
    with pytest.raises(FitError, match="--max-order 200"):
        fit_frf(FREQ, H, DOFS, [1], band=(5, 10), max_order=200)
    Hz = H.copy()
    Hz[:, 1] = 0
    with pytest.raises(FitError, match="H2,1 is zero"):
        fit_frf(FREQ, Hz, DOFS, [1])
    Hnan = H.copy()
    Hnan[10, 2] = np.nan
    with pytest.raises(FitError, match="H3,1 holds NaN"):
        fit_frf(FREQ, Hnan, DOFS, [1])
    with pytest.raises(FitError, match="no mode in the band"):
        fit_frf(FREQ, H, DOFS, [1], max_order=4, tolerances=Tolerances(min_stable=10))
    # transfer FRFs only (no driving point): poles, f_n and ζ, no residue matrices (issue 9)
    transfer = fit_frf(FREQ, H[:, 1:], [2, 3], [1], band=BAND)
    assert transfer.layout.kind == "transfer" and transfer.model.residues is None
    assert transfer.dynamic_stiffness is None and "no driving point" in transfer.controller_note
    with pytest.raises(FitError, match="0 Hz line"):
        fit_frf(FREQ, H, DOFS, [1], band=(0, 30), window_decay=0.1, window_quantity="accelerance")
    with pytest.raises(FitError, match="unknown measured quantity"):
        fit_frf(FREQ, H, DOFS, [1], window_decay=0.1, window_quantity="velocity")
