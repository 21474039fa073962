"""Plausible contract files (frf, modal, sweep, zerodyn, sim .h5) of the exact reference rig.

The report is built against the contract (DESIGN.md), not against the other stages' code: these
writers make every file from the rig's M, C, K with closed forms of their own, small enough to
run in a test in well under a second:

- frf.h5: the exact receptance column 1 (DOF 1 hammer) with 0.5 % seeded noise;
- modal.h5: the exact modal model, its dynamic-stiffness fit and an invented stabilisation diagram;
- sweep.h5: eq (13) with the describing function of eqs (5)–(12) (friction sign +i, DESIGN.md 3),
  and a stepped-sine check (``/sweep/stepped_sine``, the layout of ``recepfl sweep --stepped-sine``):
  the DF column at the peak of |H33| with invented "measured" deviations of ±0.4–1.3 %;
- zerodyn.h5: the Schur complement via (H⁻¹)22⁻¹ and the poles of the clamped rig with the
  describing function as a complex stiffness;
- sim.h5: each case the assigned single-mode receptance 1/(m(s² + 2ζω s + ω²)) with the
  linear internal dynamics x3/x1 for H13, and decaying-sine time histories.

Nothing here is a reference for the physics stages; it only has to be shaped like their output.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy import linalg

from recepfl import store
from recepfl.modal import fit_dynamic_stiffness, natural_frequency_damping, to_datasets

KINDS = ("frf", "modal", "sweep", "zerodyn", "sim", "sim_loop", "sim_comp", "nl")  # sim_loop, sim_comp: the loop as built, the compensated design
FREQ = np.round(np.arange(1.0, 30.0 + 1e-9, 0.05), 6)  # Hz
BAND = (3.0, 25.0)
AMPLITUDES = np.geomspace(1e-5, 1e-3, 16)  # m, below and above the 35 µm gap
FN_GROUPS = (13.5, 16.0, 19.0)
ZETAS = (0.025, 0.1, 0.3)
#: amplitudes of the stepped-sine check: two of the sweep's grid (above the gap) and 8 g off the grid
STEPPED_SINE_AMPLITUDES = np.array([AMPLITUDES[6], AMPLITUDES[9], 8 * 35e-6])
#: the invented relative magnitude deviation of each "measured" column from the DF receptance
STEPPED_SINE_DEVIATION = np.array([0.0128, -0.0100, 0.0041])


def _describing_function(X, gap, k2, eps):
    """N(X) of eqs (5)–(12), friction as +i(2εk2/π)(1−χ)² (DESIGN.md point 3); 0 for X ≤ g."""
    X = np.asarray(X, float)
    chi = np.clip(gap / X, -1.0, 1.0)
    alpha = (2 / np.pi) * (np.arcsin(chi) + chi * np.sqrt(1 - chi**2))
    N = k2 * (1 - alpha) + 1j * (2 * eps * k2 / np.pi) * (1 - chi) ** 2
    return np.where(X > gap, N, 0.0)


def frf_datasets(rig, seed=0):
    rng = np.random.default_rng(seed)
    H = rig.receptance(FREQ)[:, :, :1]
    H = H * (1 + 0.005 * (rng.standard_normal(H.shape) + 1j * rng.standard_normal(H.shape)))
    return {"frf/freq": FREQ, "frf/H": H, "frf/out_dofs": np.array([1, 2, 3]), "frf/in_dofs": np.array([1]),
            "frf/coherence": np.full(H.shape, 0.99)}


def modal_datasets(rig, model, seed=1):
    rng = np.random.default_rng(seed)
    mck = fit_dynamic_stiffness(FREQ, rig.receptance(FREQ), BAND, rows=[0])
    data = to_datasets(model, FREQ, mck)
    orders = np.arange(2, 25, 2)
    pmax = int(orders.max())
    poles = np.full((orders.size, pmax), np.nan + 0j)
    status = np.zeros((orders.size, pmax), np.int8)
    for row, order in enumerate(orders):
        found = model.poles[: min(model.poles.size, order // 2)]
        noise = 0.02 / order
        poles[row, : found.size] = found * (1 + noise * rng.standard_normal(found.size))
        status[row, : found.size] = np.clip(order // 4, 0, 3)
        n_spurious = order // 3
        spurious = 2 * np.pi * rng.uniform(*BAND, n_spurious) * (-0.08 + 1j)
        poles[row, found.size: found.size + n_spurious] = spurious
    data.update({
        "modal/stabilisation/orders": orders,
        "modal/stabilisation/poles": poles,
        "modal/stabilisation/status": status,
        "modal/fit_error": np.array([[0.004], [0.006], [0.009]]),
        "modal/out_dofs": np.array([1, 2, 3]),
        "modal/in_dofs": np.array([1]),
    })
    group_attrs = {"modal": {"band": list(BAND), "window_decay": 0.0, "warnings": "[]"},
                   "modal/dynamic_stiffness": {"band": list(BAND)}}
    return data, group_attrs


def sweep_H(rig, model, freq=FREQ, amplitudes=AMPLITUDES):
    """Eq (13) over amplitude: (A, F, n, n)."""
    nl = rig.nonlinearity
    d = nl.dof - 1
    H = model.receptance(freq)
    N = _describing_function(amplitudes, nl.gap, nl.k2, nl.eps)[:, None, None, None]
    col = H[:, :, d:d + 1][None]
    row = H[:, d:d + 1, :][None]
    return H[None] - N * col * row / (1 + N * H[None, :, d:d + 1, d:d + 1])


def stepped_sine_datasets(rig, model, amplitudes=STEPPED_SINE_AMPLITUDES, deviation=STEPPED_SINE_DEVIATION):
    """``/sweep/stepped_sine/*`` as ``recepfl sweep --stepped-sine`` writes them (force at the gap DOF).

    The frequency of each amplitude is the peak of the DF |H33| on a 1 mHz grid in 10–14 Hz (the
    nonlinear mode, between its gap-open 11.2 Hz and gap-closed frequency); the "measured" column is
    the DF column scaled by 1 + deviation·(1, 0.5, 1) with a small phase shift.
    """
    d = rig.nonlinearity.dof - 1
    fine = np.linspace(10.0, 14.0, 4001)
    H_fine = sweep_H(rig, model, freq=fine, amplitudes=amplitudes)[:, :, d, d]
    freq = fine[np.argmax(np.abs(H_fine), axis=1)]
    H_df = np.array([sweep_H(rig, model, freq=[f], amplitudes=[x])[0, 0, :, d] for x, f in zip(amplitudes, freq)])
    scale = 1 + deviation[:, None] * np.array([1.0, 0.5, 1.0])[None, :]
    H = H_df * scale * np.exp(0.01j * deviation[:, None])
    return {"sweep/stepped_sine/amplitude": np.asarray(amplitudes, float), "sweep/stepped_sine/freq": freq,
            "sweep/stepped_sine/force": amplitudes / np.abs(H_df[:, d]), "sweep/stepped_sine/H": H,
            "sweep/stepped_sine/H_df": H_df,
            "sweep/stepped_sine/magnitude_error": np.max(np.abs(np.abs(H) / np.abs(H_df) - 1), axis=1),
            "sweep/stepped_sine/sticks": np.zeros(len(amplitudes), int)}


def zerodyn_poles(rig, amplitudes=AMPLITUDES):
    """Poles (A, 2) of the rig with DOF 1 clamped and N(X) at DOF 3 as a complex stiffness."""
    nl = rig.nonlinearity
    M, C, K = rig.M[1:, 1:], rig.C[1:, 1:], rig.K[1:, 1:]
    out = []
    for N in _describing_function(amplitudes, nl.gap, nl.k2, nl.eps):
        Kx = K.astype(complex)
        Kx[-1, -1] += N
        A = np.block([[np.zeros((2, 2)), np.eye(2)], [-np.linalg.solve(M, Kx), -np.linalg.solve(M, C)]])
        lam = linalg.eigvals(A)
        lam = np.sort_complex(lam[lam.imag > 0])
        out.append(lam[np.argsort(np.abs(lam))])
    return np.array(out)


def write_study(folder, rig, model, kinds=KINDS, zetas=ZETAS, fn_groups=FN_GROUPS, rate=1000.0, duration=2.0,
                stepped_sine=True):
    """Write the chosen contract files into ``folder``; returns {kind: path}.

    ``stepped_sine=False`` leaves ``/sweep/stepped_sine`` out of sweep.h5 (a sweep run without the check).
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    paths = {}
    modal_data, modal_attrs = modal_datasets(rig, model)
    nl = rig.nonlinearity
    if "frf" in kinds:
        paths["frf"] = store.write(folder / "frf.h5", "frf", frf_datasets(rig), command="fixture frf")
    if "modal" in kinds:
        paths["modal"] = store.write(folder / "modal.h5", "modal", modal_data, group_attrs=modal_attrs,
                                     command="fixture modal")
    if "sweep" in kinds:
        data = dict(modal_data)
        data.update({"sweep/amplitude": AMPLITUDES, "sweep/freq": FREQ, "sweep/H": sweep_H(rig, model)})
        attrs = {**modal_attrs, "sweep": {"nl_dof": nl.dof, "k2": nl.k2, "eps": nl.eps, "gap": nl.gap}}
        if stepped_sine:
            data.update(stepped_sine_datasets(rig, model))
            attrs["sweep/stepped_sine"] = {"force_dof": nl.dof, "rig": "pipelines/gap_rig.toml"}
        paths["sweep"] = store.write(folder / "sweep.h5", "sweep", data, group_attrs=attrs, command="fixture sweep")
    if "zerodyn" in kinds:
        Z = np.linalg.inv(sweep_H(rig, model))
        H_zd = np.linalg.inv(Z[:, :, 1:, 1:])
        poles = zerodyn_poles(rig)
        rfp = poles * (1 + 1e-4 * np.random.default_rng(2).standard_normal(poles.shape))
        worst = int(np.argmax(poles.real.max(axis=1)))
        _, zeta = natural_frequency_damping(poles)
        paths["zerodyn"] = store.write(folder / "zerodyn.h5", "zerodyn", {
            "zerodyn/amplitude": AMPLITUDES, "zerodyn/poles": poles, "zerodyn/poles_rfp": rfp,
            "zerodyn/freq": FREQ, "zerodyn/H": H_zd, "zerodyn/dofs": np.array([2, 3])},
            group_attrs={"zerodyn": {"stable": bool(poles.real.max() < 0), "max_real_part": float(poles.real.max()),
                                     "worst_amplitude": float(AMPLITUDES[worst]), "actuated_dofs": [1],
                                     "min_damping_ratio": float(zeta.min()), "method": "both"}},
            command="fixture zerodyn")
    if "sim" in kinds:
        paths["sim"] = _write_sim(folder / "sim.h5", rig, model, modal_data, zetas, fn_groups, rate, duration)
    if "sim_loop" in kinds:
        paths["sim_loop"] = _write_sim(folder / "sim_loop.h5", rig, model, modal_data, zetas, fn_groups, rate,
                                       duration, as_built=True)
    if "sim_comp" in kinds:
        paths["sim_comp"] = _write_sim(folder / "sim_comp.h5", rig, model, modal_data, zetas, fn_groups, rate,
                                       duration, compensated=True)
    if "nl" in kinds:
        paths["nl"] = _write_nl(folder / "nl.h5", rig, model)
    return paths


def _write_nl(path, rig, model):
    """nl.h5 of ``recepfl identify`` on steps made by eq (13) from the rig's describing function
    (amplitude-controlled, noise-free, no harmonics), compared with the rig's values."""
    from recepfl import nlident
    from recepfl.nonlinear import GapDescribingFunction, sherman_morrison_update
    from recepfl.steppeddata import SteppedSineData

    nl = rig.nonlinearity
    d = nl.dof - 1
    X = nl.gap * np.repeat(np.geomspace(0.4, 10.0, 12), 5)
    f = np.tile(np.linspace(9.5, 14.5, 5), 12)
    N = GapDescribingFunction.from_rig(nl).describing_function(X)
    H_nl = sherman_morrison_update(rig.receptance(f), N[None, :], d)[0]
    F = X / np.abs(H_nl[:, d, d])
    data = SteppedSineData(f, F, H_nl[:, :, d] * F[:, None], [1, 2, 3], nl.dof, np.ones(X.size, int))
    result = nlident.identify(model, data, nl.dof, bootstrap=20, harmonics=())
    datasets, attrs = nlident.to_datasets(result)
    attrs["nl"].update({"reference": "pipelines/gap_rig.toml", "reference_gap": nl.gap, "reference_k2": nl.k2,
                        "reference_eps": nl.eps})
    return store.write(path, "nl", datasets, group_attrs=attrs, command="fixture nl")


def _write_sim(path, rig, model, modal_data, zetas, fn_groups, rate, duration, as_built=False, compensated=False):
    """sim.h5 of single-mode cases; ``as_built``: the loop as built (sim_loop.h5) — saturated at
    ζ < 5 % for f_n ≥ 16 Hz, diverged (nothing identified) at 16 Hz, ζ < 5 %, and the identified ζ
    short by ζ/2 (relative: −1.25 % at 2.5 %, −15 % at 30 %), f_n 2 % high. ``compensated``
    (sim_comp.h5): the compensated design — predicted = assigned, below-gap hits within 0.1 % / 1 %,
    the gap-closing hits 0.2 % low in f_n and 2 % high in ζ, 16 Hz ζ 2.5 % predicted unstable."""
    m11 = float(modal_data["modal/dynamic_stiffness/m"][0, 0])
    freq = np.arange(0.1, 40.0, 0.1)
    s = 2j * np.pi * freq
    Z_lin = np.linalg.inv(model.receptance(freq))
    x3_over_x1 = -np.linalg.solve(Z_lin[:, 1:, 1:], Z_lin[:, 1:, :1])[:, 1, 0]  # DOF 1 prescribed
    t = np.arange(0.0, duration, 1 / rate)
    datasets, attrs = {}, {}
    summary = {k: [] for k in ("fn_assigned", "zeta_assigned", "fn_identified", "zeta_identified", "saturated",
                               "max_abs_u", "fn_predicted", "zeta_predicted", "zeta_logdec", "diverged")}
    rng = np.random.default_rng(3)
    k = 0
    for fn in fn_groups:
        for zeta in zetas:
            omega = 2 * np.pi * fn
            H11 = 1 / (m11 * (s**2 + 2 * zeta * omega * s + omega**2))
            wd = omega * np.sqrt(1 - zeta**2)
            x1 = 2e-4 * np.exp(-zeta * omega * t) * np.sin(wd * t)
            x2 = 0.3 * x1 + 2e-5 * np.exp(-0.3 * t) * np.sin(2 * np.pi * 7.6 * t)
            x3 = 0.1 * x1 + 4e-5 * np.exp(-0.3 * t) * np.sin(2 * np.pi * 17.7 * t)
            saturated = (fn > 15 if as_built else fn > 18) and zeta < 0.05
            diverged = as_built and 15 < fn < 17 and zeta < 0.05
            name = f"sim/cases/{k}"
            datasets.update({
                f"{name}/t": t, f"{name}/x": np.column_stack([x1, x2, x3]), f"{name}/u": -50 * x1 / 2e-4,
                f"{name}/f_ext": np.where(t < 0.002, 40 * np.sin(np.pi * t / 0.002), 0.0),
                f"{name}/freq": freq, f"{name}/H11": H11, f"{name}/H13": H11 * x3_over_x1,
                f"{name}/coherence11": np.full(freq.size, 0.98)})
            attrs[name] = {"fn_assigned": fn, "zeta_assigned": zeta}
            summary["fn_assigned"].append(fn)
            summary["zeta_assigned"].append(zeta)
            if compensated:
                unstable = 15 < fn < 17 and zeta < 0.03
                saturated = diverged = False
                summary.setdefault("design_stable", []).append(not unstable)
                summary.setdefault("stable_predicted", []).append(not unstable)
                summary.setdefault("fn_below_gap", []).append(np.nan if unstable else fn * 1.001)
                summary.setdefault("zeta_below_gap", []).append(np.nan if unstable else zeta * 1.01)
                summary["fn_identified"].append(np.nan if unstable else fn * 0.998)
                summary["zeta_identified"].append(np.nan if unstable else zeta * 1.02)
                omega = 2 * np.pi * fn
                datasets[f"{name}/poles_model"] = np.array([complex(-zeta * omega, omega * np.sqrt(1 - zeta**2))])
            elif as_built:
                summary["fn_identified"].append(np.nan if diverged else fn * 1.02)
                summary["zeta_identified"].append(np.nan if diverged else zeta * (1 - zeta / 2))
            else:
                summary["fn_identified"].append(fn * (1 + 0.005 * rng.standard_normal()))
                summary["zeta_identified"].append(np.nan if zeta > 0.45 else zeta * (1 + 0.05 * rng.standard_normal()))
            summary["fn_predicted"].append(fn * 1.001)
            summary["zeta_predicted"].append(zeta * 0.99)
            summary["zeta_logdec"].append(zeta * 1.02)
            summary["saturated"].append(saturated)
            summary["max_abs_u"].append(20.0 if saturated else 8.0)
            summary["diverged"].append(diverged)
            k += 1
    for key, value in summary.items():
        boolean = key in ("saturated", "diverged", "design_stable", "stable_predicted")
        datasets[f"sim/summary/{key}"] = np.asarray(value, dtype=bool if boolean else float)
    H_open = model.receptance(freq)
    datasets.update({"sim/open_loop/t": t, "sim/open_loop/x": np.zeros((t.size, 3)), "sim/open_loop/f_ext": 0 * t,
                     "sim/open_loop/freq": freq, "sim/open_loop/H11": H_open[:, 0, 0], "sim/open_loop/H13": H_open[:, 2, 0]})
    attrs["sim"] = {"rate": rate, "actuator": "shaker", "filter": "butter2:21", "force_limit": 20.0,
                    "zerodyn_stable": True}
    if as_built or compensated:
        attrs["sim"].update({"actuator": "ideal", "filter": "butter1@21Hz", "filter_place": "velocity",
                             "filter_order": 1, "filter_cutoff": 21.0, "force_limit": 3.0 if as_built else 0.0,
                             "design": "compensated" if compensated else "paper"})
    return store.write(path, "sim", datasets, group_attrs=attrs, command=f"fixture {path.stem}")
