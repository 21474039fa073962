"""The first rule downstream of the fit: a careless user's inputs and structures unlike the
three-mass gap rig (other DOF counts, labels, nonlinear and actuated DOFs) get a refusal or a
warning, never a silent answer (docs/errors.md)."""

import warnings

import numpy as np
import pytest

from recepfl import store
from recepfl.modal import fit_dynamic_stiffness, modal_from_mck, to_datasets

from conftest import PIPELINES

FREQ = np.linspace(0.5, 40.0, 400)


@pytest.fixture(scope="module")
def short_rig(tmp_path_factory):
    """The gap rig with 2 s hammer records, and its exact modal model with the dynamic stiffness."""
    from recepfl.rig import load_rig

    folder = tmp_path_factory.mktemp("misuse")
    path = folder / "rig.toml"
    path.write_text((PIPELINES / "gap_rig.toml").read_text().replace("record = 10.0", "record = 2.0"))
    rig = load_rig(path)
    modal = folder / "modal.h5"
    store.write(modal, "modal", to_datasets(modal_from_mck(rig.M, rig.C, rig.K), FREQ,
                                            fit_dynamic_stiffness(FREQ, rig.receptance(FREQ))))
    return path, modal


def test_the_library_s_simulate_warns_of_a_design_that_does_not_hold(short_rig):
    # the paper design with the 21 Hz filter misses ζ = 5 % at 16 Hz by far (docs/control.md): the
    # CLI said so, a notebook's recepfl.simulate did not
    import recepfl
    from recepfl.api.simulate import write_simulation
    from recepfl.errors import RecepflWarning

    rig, modal = short_rig
    filtered = {"filter": "butter", "filter_cutoff": 21.0}
    ctl = recepfl.design(recepfl.ModalFit.from_h5(modal), fn=16, zeta=0.2, loop=filtered)
    with pytest.warns(RecepflWarning, match="does not hold in this loop") as caught:
        res = recepfl.simulate(rig, ctl, open_loop=False)
    zp = res.summary["zeta_predicted"][0]
    assert abs(zp / 0.2 - 1) > 0.2 and any(f"{100 * (zp / 0.2 - 1):+.0f} % in ζ" in str(w.message) for w in caught)
    unstable = recepfl.design(recepfl.ModalFit.from_h5(modal), fn=16, zeta=0.05, loop=filtered)
    with pytest.warns(RecepflWarning) as caught:
        run = write_simulation(modal.parent / "sim.h5", rig, unstable, open_loop=False)
    assert not run["summary"]["stable_predicted"][0] and run["summary"]["diverged"][0]
    said = " ".join(str(w.message) for w in caught)
    assert "1 of 1 case(s) diverged" in said and "predicted unstable" in said
    good = recepfl.design(recepfl.ModalFit.from_h5(modal), fn=16, zeta=0.1)
    with warnings.catch_warnings():
        warnings.simplefilter("error", RecepflWarning)        # a design that holds: no word
        recepfl.simulate(rig, good, open_loop=False)
