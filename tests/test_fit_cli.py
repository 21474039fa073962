"""``recepfl fit frf.h5 -o modal.h5`` through the command line (issue 3)."""

import json
import subprocess
import sys

import numpy as np
import pytest
from click.testing import CliRunner

from recepfl import store
from recepfl.cli import main
from recepfl.modal import from_stored

FREQ = np.linspace(0.0, 30.0, 1201)


def write_frf(path, H, out_dofs=(1, 2, 3), in_dofs=(1,), window_decay=None, validate=True):
    attrs = {"frf": {"window_decay": window_decay}} if window_decay is not None else None
    return store.write(path, "frf", {"frf/freq": FREQ, "frf/H": H, "frf/out_dofs": np.array(out_dofs),
                                     "frf/in_dofs": np.array(in_dofs)}, group_attrs=attrs, validate=validate)


@pytest.fixture
def frf_path(tmp_path, rig):
    return write_frf(tmp_path / "frf.h5", rig.receptance(FREQ)[:, :, :1])


def run(*args):
    return CliRunner().invoke(main, ["fit", *map(str, args)])


def test_fit_writes_the_contract_file(frf_path, tmp_path, rig, exact_modal):
    out = tmp_path / "modal.h5"
    result = run(frf_path, "-o", out, "--band", 1, 30, "--json")
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout)
    np.testing.assert_allclose([m["fn"] for m in summary["modes"]], exact_modal.fn, rtol=1e-6)
    np.testing.assert_allclose([m["zeta"] for m in summary["modes"]], exact_modal.zeta, rtol=1e-6)
    assert all(m["fit_error"] < 1e-8 for m in summary["modes"])
    data = store.read(out, "modal")
    model = from_stored(data)
    np.testing.assert_allclose(model.poles, exact_modal.poles, rtol=1e-8)
    assert np.all(data["modal/poles"].imag > 0)
    np.testing.assert_allclose(data["modal/dynamic_stiffness/k"][0], rig.K[0], atol=1e-4 * rig.K[0, 0])
    np.testing.assert_allclose(data.group_attrs("modal/dynamic_stiffness")["band"], [1, 30])
    attrs = data.group_attrs("modal")
    np.testing.assert_allclose(attrs["band"], [1, 30])
    assert attrs["window_decay"] == 0 and json.loads(attrs["warnings"]) == []
    orders = data["modal/stabilisation/orders"]
    assert data["modal/stabilisation/poles"].shape[0] == orders.size == data["modal/stabilisation/status"].shape[0]
    assert data["modal/fit_error"].shape == (3, 1)
    assert list(data["modal/out_dofs"]) == [1, 2, 3] and list(data["modal/in_dofs"]) == [1]
    assert data.inputs[0]["path"] == str(frf_path)


def test_window_decay_attribute_is_applied_and_recorded(tmp_path, exact_modal):
    from recepfl.modal import synthesise

    sigma_w = 0.5
    H_w = synthesise(exact_modal.poles - sigma_w, exact_modal.residues, freq=FREQ)[:, :, :1]
    path = write_frf(tmp_path / "frf.h5", H_w, window_decay=sigma_w)
    out = tmp_path / "modal.h5"
    result = run(path, "-o", out, "--band", 1, 30)
    assert result.exit_code == 0, result.output
    data = store.read(out, "modal")
    np.testing.assert_allclose(data["modal/zeta"], exact_modal.zeta, rtol=1e-6)
    assert data.group_attrs("modal")["window_decay"] == sigma_w


def test_poor_fit_is_refused_naming_the_worst_frfs(tmp_path, rig):
    # issue 9: never exit 0 with a fit error above the threshold
    rng = np.random.default_rng(3)
    H = rig.receptance(FREQ)[:, :, :1]
    H = H * (1 + 0.02 * (rng.normal(size=H.shape) + 1j * rng.normal(size=H.shape)))
    path = write_frf(tmp_path / "frf.h5", H)
    out = tmp_path / "modal.h5"
    result = run(path, "-o", out, "--band", 1, 30, "--max-error", 0.001)
    assert result.exit_code == 1, result.output
    line = result.stderr.strip().splitlines()[-1]
    assert line.startswith("error: ") and "H3,1" in line and "--band" in line
    assert not out.exists()


@pytest.mark.parametrize("args, message", [
    (["--band", 40, 50], "lies outside the data"),
    (["--band", 7.5, 7.51], "equations"),
    (["--band", 5, 10, "--max-order", 200], "--max-order 200"),
    (["--max-order", 4, "--min-stable", 10], "no mode in the band"),
])
def test_bad_options_exit_1_without_output(frf_path, tmp_path, args, message):
    out = tmp_path / "modal.h5"
    result = run(frf_path, "-o", out, *args)
    assert result.exit_code == 1, result.output
    lines = result.stderr.strip().splitlines()
    assert lines[-1].startswith("error: ") and message in lines[-1], result.stderr
    assert not any(line.startswith("error") for line in lines[:-1])
    assert not out.exists() and not list(tmp_path.glob(".modal.h5.*"))


@pytest.mark.parametrize("damage, message", [
    ("zero", "the FRF H2,1 is zero on every line"),
    ("nan", "dataset /frf/H holds 1 NaN or Inf value(s) of 3603; it must be finite"),   # store.read refuses
])
def test_bad_frf_exit_1_without_output(tmp_path, rig, damage, message):
    H = rig.receptance(FREQ)[:, :, :1]
    if damage == "zero":
        H[:, 1] = 0
    else:
        H[100, 2] = np.nan
    path = write_frf(tmp_path / "frf.h5", H, validate=False)   # a file written by another program
    out = tmp_path / "modal.h5"
    proc = subprocess.run([sys.executable, "-m", "recepfl", "fit", str(path), "-o", str(out)],
                          capture_output=True, text=True)
    assert proc.returncode == 1
    assert proc.stderr.strip().splitlines()[-1].startswith(f"error: {path}: {message}")
    assert "Traceback" not in proc.stderr and not out.exists()


def test_usage_errors_exit_2(frf_path, tmp_path):
    assert run(frf_path, "-o", tmp_path / "m.h5", "--near", "a,b").exit_code == 2
    assert run(frf_path, "-o", tmp_path / "m.h5", "--band", 1).exit_code == 2


def test_near_and_dynamic_stiffness_band_options(frf_path, tmp_path, exact_modal):
    out = tmp_path / "modal.h5"
    result = run(frf_path, "-o", out, "--band", 1, 30, "--near", "7.5,11,17.5", "--dynamic-stiffness-band", 2, 25,
                 "--json")
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout)
    np.testing.assert_allclose([m["fn"] for m in summary["modes"]], exact_modal.fn, rtol=1e-3)
    data = store.read(out, "modal")
    np.testing.assert_allclose(data.group_attrs("modal/dynamic_stiffness")["band"], [2, 25])
    assert data["modal/residues"].shape == (3, 3, 3)
    # two modes on three DOFs: modes only, no dynamic stiffness (issue 9: no n×n synthesis when modes < DOFs)
    result = run(frf_path, "-o", out, "--band", 1, 30, "--near", "7.5,17.5", "--max-error", 1)
    assert result.exit_code == 0 and "no controller data" in result.output
    assert "modal/dynamic_stiffness/m" not in store.read(out, "modal")
