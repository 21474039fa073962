"""The far step of the plant (recepfl.plantstep.fixed_step with the bounds of
recepfl.simulation.far_bounds): the bound against the exact trajectory of each region (scipy's
matrix exponential on a fine grid of the step, not the eigendecomposition the bound is built
from), and a far step against the step with every event value (the same bits).
"""

import dataclasses

import numpy as np
import pytest
import scipy.linalg

from recepfl import plantstep
from recepfl import simulation as sim

DT = 1e-4
GAP = 3.5e-5


def _trajectory_events(mats, r, k, y0, f, h, points=257):
    """max over t ∈ [0, h] of |h_k(t) − h_k(0)|, from expm of the augmented system per t."""
    A, B, c = mats["A"][r], mats["B"][r], mats["c"][r]
    N = A.shape[0]
    aug = np.zeros((N + 1, N + 1))
    aug[:N, :N] = A
    aug[:N, N] = B @ f + c
    ev = mats["ev"][r, k, :N]
    z0 = np.append(y0, 1.0)
    change = [ev @ (scipy.linalg.expm(aug * t) @ z0)[:N] - ev @ y0 for t in np.linspace(0.0, h, points)]
    return float(np.max(np.abs(change)))


def _bound(mats, r, k, y0, f):
    far = mats["far"][r, k]
    N, n = y0.size, f.size
    return float(far[:N] @ np.abs(y0) + far[N:N + n] @ np.abs(f) + far[N + n])


@pytest.mark.parametrize("which", ["reference", "dof 2, unequal gaps, heavy damping"])
def test_bound_holds_over_the_step_in_every_region(rig, which):
    if which != "reference":
        nl = dataclasses.replace(rig.nonlinearity, dof=2, gap_left=2e-5, gap_right=6e-5)
        rig = dataclasses.replace(rig, C=rig.C * 40.0, nonlinearity=nl)
    plant = sim.build_plant(rig, DT)
    mats = sim.plant_matrices(plant)
    n = rig.n
    rng = np.random.default_rng(7)
    ratios = []
    for r in range(sim.N_REGIONS):
        for _ in range(12):
            # states at the gaps' scale: positions ~ gap, velocities ~ gap × 2π·40 Hz, forces ~ 20 N
            y0 = np.concatenate([rng.normal(0, 3 * GAP, n), rng.normal(0, 3 * GAP * 250, n)])
            f = rng.normal(0, 20.0, n)
            for k in range(2):
                bound = _bound(mats, r, k, y0, f)
                if r in (sim.STUCK_RIGHT, sim.STUCK_LEFT):
                    assert bound == np.inf
                    continue
                exact = _trajectory_events(mats, r, k, y0, f, plant.h)
                assert exact <= bound, (r, k, exact, bound)
                if exact > 0:
                    ratios.append(bound / exact)
    # and tight enough to be of use: most steps of a hit are far only if it is a small factor
    assert np.median(ratios) < 20, np.median(ratios)


def test_a_far_step_is_the_checked_step_bit_for_bit(rig):
    plant = sim.build_plant(rig, DT)
    n, N = rig.n, 2 * rig.n
    rng = np.random.default_rng(3)
    far_steps = 0
    for _ in range(400):
        y0 = np.concatenate([rng.normal(0, GAP / 3, n), rng.normal(0, GAP * 10, n)])
        f = np.zeros(n)
        f[0] = rng.normal(0, 5.0)
        r = sim.region_of(plant, y0, f)
        out = np.zeros(plant.aff.shape[2])
        y_far, y_checked = y0.copy(), y0.copy()
        far = plantstep.fixed_step(plant.aff, plant.nonlinear, r, y_far, f, out, N, n, (0,))
        checked = plantstep.checked_step(plant.aff, plant.nonlinear, r, y_checked, f, out, N, n, (0,))
        if far:
            far_steps += 1
            # far is a claim that no event happens in the step: the checked step finds none
            # either, or flags only a turning point of an event function that stays positive
            if checked:
                assert np.array_equal(y_far, y_checked)
            else:
                ev = sim.plant_matrices(plant)["ev"][r]
                z = np.concatenate([y0, f, [1.0]])
                assert (ev @ z > 0).all()
        else:
            assert np.array_equal(y_far, y0)     # y left as it was
    assert 100 < far_steps < 400


def test_linear_plant_is_always_far(rig):
    linear = dataclasses.replace(rig, nonlinearity=None)
    plant = sim.build_plant(linear, DT)
    n, N = rig.n, 2 * rig.n
    y0 = np.full(N, 1e-3)
    y_far, y_checked = y0.copy(), y0.copy()
    f = np.ones(n)
    out = np.zeros(plant.aff.shape[2])
    assert plantstep.fixed_step(plant.aff, plant.nonlinear, 0, y_far, f, out, N, n, tuple(range(n)))
    assert plantstep.checked_step(plant.aff, plant.nonlinear, 0, y_checked, f, out, N, n, tuple(range(n)))
    assert np.array_equal(y_far, y_checked)
