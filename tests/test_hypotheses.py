"""Scoring a simulated matrix against the paper's Figure 13 observations (recepfl.hypotheses)."""

import numpy as np

from recepfl import hypotheses

ZETA = np.array([0.025, 0.035, 0.05, 0.075, 0.10, 0.15, 0.20, 0.25, 0.30, 0.35, 0.40, 0.45, 0.50])


def _summary(saturated_below, short):
    """A matrix built to the paper's description: saturation below the given ζ per f_n, ζ
    accurate up to 25 % at 13.5 Hz, ``short`` (relative) at 16 and 19 Hz, f_n within 1 %."""
    cols = {k: [] for k in ("fn_assigned", "zeta_assigned", "fn_identified", "zeta_identified",
                            "saturated", "diverged", "stable_predicted")}
    for fn in (13.5, 16.0, 19.0):
        for z in ZETA:
            if fn == 13.5:
                zi = z * (1.0 if z <= 0.25 else 0.8)
            else:
                zi = z * (1 + short[fn])
            cols["fn_assigned"].append(fn)
            cols["zeta_assigned"].append(z)
            cols["fn_identified"].append(fn * 1.01)
            cols["zeta_identified"].append(zi)
            cols["saturated"].append(z < saturated_below[fn] - 1e-9)
            cols["diverged"].append(False)
            cols["stable_predicted"].append(True)
    return {k: np.asarray(v) for k, v in cols.items()}


def test_the_papers_own_description_is_consistent():
    s = _summary({13.5: 0.0, 16.0: 0.035, 19.0: 0.075}, {16.0: -0.1, 19.0: -0.3})
    scores = hypotheses.score(s)
    assert [x.key for x in scores] == ["O1", "O2", "O3", "O4", "O5", "O6"]
    assert all(x.consistent for x in scores), scores
    assert hypotheses.verdict(scores) == "consistent"


def test_each_observation_can_rule_a_hypothesis_out():
    # no saturation at 19 Hz (the filter hypothesis of docs/control.md) fails O5; ζ on target
    # at 19 Hz fails O6; a 16 Hz case predicted unstable counts as not workable
    s = _summary({13.5: 0.0, 16.0: 0.035, 19.0: 0.0}, {16.0: -0.1, 19.0: 0.0})
    scores = {x.key: x for x in hypotheses.score(s)}
    assert scores["O5"].consistent is False and "lowest workable 2.5 %" in scores["O5"].evidence
    assert scores["O6"].consistent is False
    assert hypotheses.verdict(list(scores.values())) == "ruled out by O5, O6"
    s["stable_predicted"][np.isclose(s["fn_assigned"], 16.0) & np.isclose(s["zeta_assigned"], 0.035)] = False
    assert {x.key: x for x in hypotheses.score(s)}["O3"].consistent is False
