"""``recepfl import`` + ``recepfl fit`` on the committed noisy virtual hammer test (sample_data/, wt-io).

sample_data/frf_bin.uff: roving hammer over DOFs 1–3, accelerometers on 1–3, exponential window
σ_w = ln(20)/32 s (sample_data/synth.json); sample_data/time_bin.uff: the same test as time
records, imported as H1 with the same exponential window. True values: the rig's exact modal
model and M, C, K.
"""

import json

import numpy as np
import pytest
from click.testing import CliRunner

from conftest import SAMPLE_DATA
from recepfl import store
from recepfl.cli import main

SOURCES = {"frf_bin.uff": [], "time_bin.uff": ["--exp-window", "0.0936"]}


@pytest.fixture(scope="module", params=sorted(SOURCES))
def fitted(request, tmp_path_factory):
    folder = tmp_path_factory.mktemp("sample")
    runner = CliRunner()
    frf = folder / "frf.h5"
    result = runner.invoke(main, ["import", str(SAMPLE_DATA / request.param), "-o", str(frf),
                                  *SOURCES[request.param]])
    assert result.exit_code == 0, result.output
    modal = folder / "modal.h5"
    result = runner.invoke(main, ["fit", str(frf), "-o", str(modal), "--band", "2", "30", "--json"])
    assert result.exit_code == 0, result.output
    return store.read(frf, "frf"), store.read(modal, "modal"), json.loads(result.stdout)


def test_sample_data_modes(fitted, exact_modal):
    frf, modal, summary = fitted
    # issue 3: f_n within 0.2 %, ζ within 10 % of the true values (measured: ~1e-7 and ~2e-5)
    np.testing.assert_allclose(modal["modal/fn"], exact_modal.fn, rtol=2e-3)
    np.testing.assert_allclose(modal["modal/zeta"], exact_modal.zeta, rtol=0.10)
    assert modal.group_attrs("modal")["window_decay"] == pytest.approx(frf.group_attrs("frf")["window_decay"])
    assert summary["warnings"] == []


def test_sample_data_synthesis_at_resonances(fitted, exact_modal):
    frf, modal, _ = fitted
    freq, H_fit = modal["modal/freq"], modal["modal/H_fit"]
    H = frf["frf/H"][np.isin(frf["frf/freq"], freq)]
    lines = np.searchsorted(freq, modal["modal/fn"])
    measured, synthesised = H[lines], H_fit[lines]
    visible = np.abs(measured) >= 0.1 * np.abs(H).max(axis=0)[None]
    assert np.abs(synthesised - measured)[visible].max() / np.abs(measured)[visible].min() < 0.05
    assert modal["modal/fit_error"].max() < 0.01


def test_sample_data_dynamic_stiffness_row_1(fitted, rig):
    _, modal, _ = fitted
    m, c, k = (modal[f"modal/dynamic_stiffness/{x}"][0] for x in "mck")
    np.testing.assert_allclose(m, rig.M[0], atol=1e-3 * rig.M[0, 0])
    np.testing.assert_allclose(k, rig.K[0], atol=1e-3 * rig.K[0, 0])
    np.testing.assert_allclose(c, rig.C[0], atol=0.02 * rig.C[0, 0])


@pytest.mark.parametrize("which, needle", [(0, "not positive definite"), (1, "negative eigenvalue")])
def test_an_indefinite_fitted_mass_or_damping_matrix_is_caught(monkeypatch, which, needle):
    # positive diagonals but an indefinite mass (no controller data) or damping (a warning):
    # the m s² + c s + k fit replaced by one that returns such a matrix
    import importlib

    import recepfl

    fit_module = importlib.import_module("recepfl.fit")     # recepfl.fit is the API function

    honest = fit_module.fit_dynamic_stiffness

    def indefinite(freq, H):
        matrices = [np.array(a, float) for a in honest(freq, H)]
        d = np.diag(matrices[which])
        matrices[which][0, 1] = matrices[which][1, 0] = 2.0 * np.sqrt(d[0] * d[1])   # det < 0
        return tuple(matrices)

    monkeypatch.setattr(fit_module, "fit_dynamic_stiffness", indefinite)
    modal = recepfl.fit(recepfl.read_frf(SAMPLE_DATA / "frf_bin.uff"), band=(3, 25), modes=3)
    notes = " ".join(modal.warnings)
    assert needle in notes, notes
    assert (modal.dynamic_stiffness is None) == (which == 0)
