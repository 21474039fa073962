"""One DOF convention: the labels of /frf/out_dofs at every boundary (recepfl/dofs.py).

A model of the reference rig whose DOFs are labelled [1, 3, 5] (``--dof-map 1:3=1,2:3=3,3:3=5``)
and one of two DOFs [1, 3]: the nonlinearity at "DOF 3" must act on the second array position,
the labels must come back in the files, and a label the model does not have is refused.
"""

import numpy as np
import pytest
from click.testing import CliRunner

from recepfl import modal, store
from recepfl.cli import main
from recepfl.modal import modal_from_mck
from recepfl.nonlinear import nonlinear_receptance, nonlinearity_from_settings

FREQ = np.linspace(2.0, 30.0, 400)


def _labelled(rig, dofs):
    exact = modal_from_mck(rig.M, rig.C, rig.K)
    keep = [0, 2] if len(dofs) == 2 else [0, 1, 2]
    res = exact.residues[:, keep][:, :, keep]
    return modal.ModalModel(exact.poles, res, np.asarray(dofs))


@pytest.fixture(params=[(1, 3, 5), (1, 3)], ids=["dofs135", "dofs13"])
def labelled(request, tmp_path, rig):
    model = _labelled(rig, request.param)
    path = store.write(tmp_path / "modal.h5", "modal", modal.to_datasets(model, FREQ))
    return request.param, model, path


def _run(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


def test_sweep_nl_dof_is_a_label(tmp_path, rig, labelled):
    dofs, model, path = labelled
    out = tmp_path / "sweep.h5"
    result = _run("sweep", path, "-o", out, "--nl-dof", 3, "--gap", 3.5e-5, "--k2", 1722.6, "--eps", 0.3,
                  "--amplitudes", "1e-4")
    assert result.exit_code == 0, result.output
    data = store.read(out, "sweep")
    assert data.group_attrs("sweep")["nl_dof"] == 3
    np.testing.assert_array_equal(data["modal/dofs"], dofs)
    # independently: eq (13) at array position 1 (label 3), never at the position "3 - 1 = 2"
    law = nonlinearity_from_settings(dof=3, gap=3.5e-5, k2=1722.6, eps=0.3, dofs=dofs)
    assert law.index == 1
    expected = nonlinear_receptance(model, FREQ, law, np.array([1e-4]))
    np.testing.assert_allclose(data["sweep/H"], expected, rtol=1e-12)
    if len(dofs) == 3:     # the old reading (position = label - 1 = 2, i.e. DOF 5) gives another answer
        wrong = nonlinear_receptance(model, FREQ, nonlinearity_from_settings(
            dof=3, gap=3.5e-5, k2=1722.6, eps=0.3, n=3), np.array([1e-4]))
        assert np.abs(wrong - expected).max() > 1e-3 * np.abs(expected).max()


@pytest.mark.parametrize("label", [2, 4])
def test_a_label_the_model_lacks_is_refused(tmp_path, labelled, label):
    dofs, _, path = labelled
    out = tmp_path / "sweep.h5"
    result = _run("sweep", path, "-o", out, "--nl-dof", label, "--gap", 3.5e-5, "--k2", 1722.6)
    assert result.exit_code == 1
    assert result.stderr.strip().splitlines()[-1].endswith(
        f"nonlinear DOF {label} is not one of the model's DOFs {list(dofs)} (DOFs are numbered as in /frf/out_dofs)")
    assert not out.exists()


def test_rig_file_dof_is_a_label_too(tmp_path, labelled):
    """The rig/study TOML ``dof = 3`` lands on DOF 3 (position 1), not on the third DOF (label 5)."""
    dofs, _, path = labelled
    config = tmp_path / "nl.toml"
    config.write_text("[nonlinearity]\ndof = 3\ngap = 3.5e-5\nk2 = 1722.6\neps = 0.3\n")
    out = tmp_path / "sweep.h5"
    assert _run("sweep", path, "-o", out, "--config", config, "--amplitudes", "1e-4").exit_code == 0
    assert store.read(out, "sweep").group_attrs("sweep")["nl_dof"] == 3


def test_zerodyn_actuated_dofs_are_labels(tmp_path, labelled):
    dofs, _, path = labelled
    sweep = tmp_path / "sweep.h5"
    assert _run("sweep", path, "-o", sweep, "--nl-dof", 3, "--gap", 3.5e-5, "--k2", 1722.6,
                "--amplitudes", "1e-5,1e-4").exit_code == 0
    out = tmp_path / "zerodyn.h5"
    result = _run("zerodyn", sweep, "-o", out, "--actuated-dofs", 1, "--method", "exact")
    assert result.exit_code == 0, result.output
    attrs = store.read(out, "zerodyn").group_attrs("zerodyn")
    assert list(np.atleast_1d(attrs["actuated_dofs"])) == [1]
    assert list(np.atleast_1d(attrs["model_dofs"])) == list(dofs)
    np.testing.assert_array_equal(store.read(out, "zerodyn")["zerodyn/dofs"], dofs[1:])
    bad = _run("zerodyn", sweep, "-o", tmp_path / "z2.h5", "--actuated-dofs", 2)
    assert bad.exit_code == 1 and "actuated DOF 2 is not one of the model's DOFs" in bad.stderr


def test_actuated_dofs_not_given_name_the_option(tmp_path, rig):
    """A model labelled [2, 3, 4]: the actuated DOF 1 that the user never gave (the option's
    default, or the rig file's [loop] table) is refused in one line that names --actuated-dofs
    and where the 1 came from; before, the line read as if the user had typed it."""
    from conftest import PIPELINES

    model = _labelled(rig, (2, 3, 4))
    path = store.write(tmp_path / "modal.h5", "modal", modal.to_datasets(model, FREQ))
    sweep = tmp_path / "sweep.h5"
    assert _run("sweep", path, "-o", sweep, "--nl-dof", 3, "--gap", 3.5e-5, "--k2", 1722.6,
                "--amplitudes", "1e-5,1e-4").exit_code == 0
    default = "actuated DOF 1 (the default of --actuated-dofs) is not one of the model's DOFs [2, 3, 4]: give --actuated-dofs"
    for args in (("zerodyn", sweep, "-o", tmp_path / "z.h5"),
                 ("export", path, "--fn", 16, "--zeta", 0.1, "-o", tmp_path / "ctl")):
        result = _run(*args)
        assert result.exit_code == 1 and default in result.stderr, result.output
        assert not (tmp_path / "z.h5").exists() and not (tmp_path / "ctl").exists()
    rig_file = PIPELINES / "gap_rig.toml"
    result = _run("simulate", rig_file, "--controller", path, "--fn", 16, "--zeta", 0.1, "-o", tmp_path / "s.h5")
    assert result.exit_code == 1, result.output
    assert "actuated DOF 1 (" in result.stderr and "is not one of the model's DOFs [2, 3, 4]: give --actuated-dofs" in result.stderr
    given = _run("zerodyn", sweep, "-o", tmp_path / "z.h5", "--actuated-dofs", 1)
    assert given.exit_code == 1 and "actuated DOF 1 is not one of the model's DOFs [2, 3, 4]: check --actuated-dofs" in given.stderr
