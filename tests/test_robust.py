"""recepfl.uncertainty (recepfl robust): noise model, bootstrap, seeds, intervals, the per-sample pipeline (fast part).

The cluster tests (local process clusters, a scheduler started as its own process, a worker
killed mid-run) and the coverage of the intervals over 200 repeated experiments are in
tests/test_robust_cluster.py (slow).
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner

from conftest import PIPELINES, SAMPLE_DATA
from recepfl import store
from recepfl.uncertainty import build_problem, clopper_pearson
from recepfl.uncertainty.engine import batch_size, run_serial
from recepfl.uncertainty.population import CoherenceNoise, h1_standard_deviation, sample_seed

BAND = (3.0, 25.0)

def synthetic_frf(path, rig, coherence=0.9999, averages=5, seed=1, lines=np.arange(3.0, 25.0, 0.05)):
    """frf.h5 of the exact rig receptance plus H1 noise drawn from the coherence model itself."""
    H_true = rig.receptance(lines)
    sigma = h1_standard_deviation(H_true, np.full(H_true.shape, coherence), averages)
    z = np.random.default_rng(seed).standard_normal((2,) + H_true.shape)
    H = H_true + sigma * (z[0] + 1j * z[1])
    store.write(path, "frf", {"frf/freq": lines, "frf/H": H, "frf/out_dofs": np.arange(1, rig.n + 1),
                              "frf/in_dofs": np.arange(1, rig.n + 1), "frf/coherence": np.full(H.shape, coherence)},
                group_attrs={"frf": {"averages": averages, "window_decay": 0.0, "quantity_measured": "receptance",
                                     "estimator": "imported", "reciprocity_filled": "[]"}},
                command="test")
    return path

@pytest.fixture(scope="module")
def small(tmp_path_factory, rig):
    """A small problem: the rig's FRFs, 5 amplitudes of the zero dynamics, two assigned cases."""
    from recepfl.nonlinear import GapDescribingFunction

    path = synthetic_frf(tmp_path_factory.mktemp("robust") / "frf.h5", rig)
    nl = GapDescribingFunction.from_rig(rig.nonlinearity)
    return build_problem(path, modes=3, band=BAND, max_order=8, nonlinearity=nl,
                         amplitudes=[2e-5, 4e-5, 1e-4, 3e-4, 1e-3], cases=[(16.0, 0.05), (19.0, 0.2)], rig=rig, seed=7)

def test_h1_standard_deviation_matches_brute_force_h1_estimates():
    """Real and imaginary parts of H1 of n averages with output noise each have the variance
    (1 − γ²)/(2nγ²)|H|² (Bendat & Piersol 9.52/9.53); checked by 40 000 simulated H1 estimates."""
    rng = np.random.default_rng(3)
    H, n, trials, noise = 2.0 - 1.0j, 8, 40_000, 0.35
    F = rng.standard_normal((trials, n)) + 1j * rng.standard_normal((trials, n))
    X = H * F + noise * (rng.standard_normal((trials, n)) + 1j * rng.standard_normal((trials, n)))
    H1 = np.sum(X * F.conj(), axis=1) / np.sum(np.abs(F) ** 2, axis=1)
    gamma2 = np.abs(H) ** 2 * 2 / (np.abs(H) ** 2 * 2 + 2 * noise**2)   # true coherence |H|²Gff/Gxx
    sigma = h1_standard_deviation(np.array([H]), np.array([gamma2]), n)[0]
    # the large-n formula; at n = 8 the exact variance is larger by n/(n − 1) (complex F-statistics)
    assert np.std(H1.real) == pytest.approx(sigma * np.sqrt(n / (n - 1)), rel=0.03)
    assert np.std(H1.imag) == pytest.approx(sigma * np.sqrt(n / (n - 1)), rel=0.03)

def test_clopper_pearson_equals_scipys_exact_binomial_interval():
    from scipy.stats import binomtest

    for k, n in ((0, 200), (3, 200), (17, 50), (50, 50), (1, 1)):
        ci = binomtest(k, n).proportion_ci(confidence_level=0.95, method="exact")
        assert clopper_pearson(k, n) == pytest.approx((ci.low, ci.high), abs=1e-12)

@pytest.mark.parametrize("samples", [19, 60])
def test_the_basic_interval_covers_exactly_when_the_samples_scatter_as_the_measurement(samples):
    """θ̂ = θ + b + e and θ̂* = θ̂ + b + e* with e, e* i.i.d. (skewed: exponential) and a bias b of
    one spread: the basic interval at Weibull positions covers θ in 90 % of 20 000 simulated
    experiments exactly for S = 19 (rank of e among S + 1 exchangeable values: (S + 1 − 2)/(S + 1))
    and within 1/(S + 1) for S = 60; the percentile interval, centred at θ + 2b, covers far less."""
    from recepfl.uncertainty import interval

    rng = np.random.default_rng(11)
    trials, theta, b = 20_000, 1.0, 1.0
    e = rng.exponential(1.0, trials) - 1.0
    nominal = theta + b + e
    stars = nominal[None] + b + rng.exponential(1.0, (samples, trials)) - 1.0
    low, high = interval(stars, np.ones(samples, bool), nominal)
    covered = np.mean((low <= theta) & (theta <= high))
    sd = np.sqrt(0.9 * 0.1 / trials)                    # binomial sd of the coverage estimate
    assert abs(covered - 0.9) < 4 * sd + (0 if samples == 19 else 1 / (samples + 1)), covered
    q_low, q_high = np.quantile(stars, [0.05, 0.95], axis=0)
    assert np.mean((q_low <= theta) & (theta <= q_high)) < 0.75


def test_a_sample_draw_is_a_pure_function_of_seed_and_index():
    H = np.ones((4, 2, 2), complex)
    noise = CoherenceNoise(np.arange(4.0), H, np.full(H.shape, 0.1), np.array([1, 2]), np.array([1, 2]),
                           filled=((1, 2),))
    a, b, c = noise.draw(5, 3), noise.draw(5, 3), noise.draw(5, 4)
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    assert np.array_equal(a[:, 0, 1], a[:, 1, 0])      # a reciprocity-filled entry is its mirror
    # the i-th child of SeedSequence(seed).spawn(): any worker, any order, the same stream
    assert sample_seed(5, 3).generate_state(4).tolist() == np.random.SeedSequence(5).spawn(4)[3].generate_state(4).tolist()

def test_batches_hold_enough_work_and_every_worker_several_tasks():
    assert batch_size(200, 2, 0.25) == 4          # ≥ 1 s of work per task
    assert batch_size(200, 2, 0.001) == 13        # ≥ 8 tasks per worker
    assert batch_size(3, 8, 5.0) == 1

def test_samples_scatter_around_the_nominal_fit_and_are_reproducible(small):
    problem, nominal = small
    table = run_serial(problem, 4)
    assert table["ok"].all() and table["index"].tolist() == [0, 1, 2, 3]
    # reference rig modes (DESIGN.md): 7.59, 11.16, 17.73 Hz
    assert nominal["fn"] == pytest.approx([7.59, 11.16, 17.73], abs=0.01)
    spread = np.abs(table["fn"] / nominal["fn"] - 1)
    assert 0 < spread.max() < 1e-3
    assert nominal["zd_stable"] and table["zd_stable"].all()
    # the gains of eq (25) on the actuated column: Kx11 = k11 − m11 ω², per case and sample
    omega = 2 * np.pi * np.array([16.0, 19.0])
    np.testing.assert_allclose(table["Kx"][:, :, 0, 0], table["k"][:, None, 0, 0] - table["m"][:, None, 0, 0] * omega**2)
    # the sampled-data prediction of the loop as built (the rig's [loop]: 10 kHz) puts the assigned
    # mode near the assignment; its stability is |z| < 1 of every pole (the 16 Hz, 5 % case is
    # marginal: an internal mode sits at |z| ≈ 1 ± 4e-5 and some samples tip it over)
    np.testing.assert_allclose(table["cl_fn"], [[16.0, 19.0]] * 4, rtol=0.02)
    np.testing.assert_allclose(table["cl_zeta"], [[0.05, 0.2]] * 4, rtol=0.25)
    assert np.array_equal(table["cl_stable"], table["cl_radius"] < 1) and table["cl_stable"][:, 1].all()
    again = run_serial(problem, 4)
    for name in ("fn", "zeta", "zd_poles", "Kx"):
        assert np.array_equal(table[name], again[name], equal_nan=True)

def test_threads_cluster_gives_the_serial_result_bit_for_bit(small):
    """Two in-process workers, batches of one, tasks finishing in any order: the same table."""
    from distributed import Client, LocalCluster

    from recepfl.uncertainty import engine

    problem, _ = small
    serial = run_serial(problem, 3)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=False, dashboard_address=None,
                      scheduler_kwargs={"dashboard_address": "127.0.0.1:0"}) as cluster, Client(cluster) as client:
        table, info = engine.run(problem, 3, batch=1, progress=False, client=client)
    assert info.tasks == 3 and info.workers == 2
    for name in serial:
        if name not in ("seconds", "cpu_seconds"):
            assert np.array_equal(serial[name], table[name], equal_nan=serial[name].dtype.kind in "fc"), name

def test_hit_bootstrap_reproduces_the_import_and_resamples_hits(tmp_path):
    from recepfl import io
    from recepfl.uncertainty.population import hit_bootstrap_of

    matrix = io.import_files([SAMPLE_DATA / "time_bin.uff"], io.ImportOptions(exp_window=0.0936166))
    path = tmp_path / "frf.h5"
    store.write(path, "frf", matrix.datasets(), group_attrs=matrix.group_attrs(),
                inputs=[SAMPLE_DATA / "time_bin.uff"], command="test")
    source = hit_bootstrap_of(store.read(path, "frf"))
    assert source.hits == {1: 5, 2: 5, 3: 5}
    assert np.array_equal(source.nominal(), matrix.H)
    a, b = source.draw(0, 1), source.draw(0, 1)
    assert np.array_equal(a, b) and not np.array_equal(a, matrix.H)
    # the H1 of the chosen hits, by hand at DOF 1 for sample 1
    chosen = np.random.default_rng(sample_seed(0, 1, 1)).integers(0, 5, 5)
    picked = io.import_files([SAMPLE_DATA / "time_bin.uff"], io.ImportOptions(
        exp_window=0.0936166, hit_selection=lambda dof, n: chosen if dof == 1 else range(n)))
    assert np.array_equal(a[:, :, 0], picked.H[:, :, 0])

def test_robust_result_datasets_follow_the_contract(small, tmp_path):
    from recepfl.uncertainty import RobustResult

    problem, nominal = small
    result = RobustResult(run_serial(problem, 3), nominal, problem)
    datasets, attrs = result.to_datasets()
    path = store.write(tmp_path / "robust.h5", "robust", datasets, group_attrs=attrs, command="test")
    back = store.read(path, "robust")
    assert back["robust/modal/fn"].shape == (3, 3)
    a = back.group_attrs("robust")
    assert a["p_unstable"] == 0.0 and a["p_unstable_low"] == 0.0
    assert a["p_unstable_high"] == pytest.approx(1 - 0.025 ** (1 / 3))      # Clopper–Pearson, k = 0
    assert back["robust/summary/fn"].shape == (5, 3)

def test_cli_refuses_an_frf_without_noise_information(tmp_path, rig):
    from recepfl.cli import main

    path = tmp_path / "frf.h5"
    H = rig.receptance(np.arange(3.0, 25.0, 0.1))
    store.write(path, "frf", {"frf/freq": np.arange(3.0, 25.0, 0.1), "frf/H": H, "frf/out_dofs": np.arange(1, 4),
                              "frf/in_dofs": np.arange(1, 4)}, command="test")
    result = CliRunner().invoke(main, ["robust", str(path), "-o", str(tmp_path / "r.h5"), "--samples", "2",
                                       "--config", str(PIPELINES / "gap_rig.toml")])
    assert result.exit_code == 1 and "no /frf/coherence" in result.output
    assert not (tmp_path / "r.h5").exists()
    bad = CliRunner().invoke(main, ["robust", str(path), "-o", str(tmp_path / "r.h5"), "--scheduler", "localhost"])
    assert bad.exit_code == 2 and "tcp://HOST:PORT" in bad.output


def test_the_report_draws_the_stored_bands_and_states_the_probability(small, tmp_path):
    from recepfl.report import compute_figures, load_study, verdicts
    from recepfl.uncertainty import RobustResult

    problem, nominal = small
    datasets, attrs = RobustResult(run_serial(problem, 5), nominal, problem).to_datasets()
    store.write(tmp_path / "robust.h5", "robust", datasets, group_attrs=attrs, command="test")
    study = load_study(tmp_path)
    specs, notes = compute_figures(study)
    by_name = {spec.name: spec for spec in specs}
    band = {s.key: s for s in by_name["fig09_robust_zero_dynamics_margin"].panels[0].series}
    np.testing.assert_array_equal(band["margin_q05"].y, datasets["robust/summary/margin"][0])
    np.testing.assert_array_equal(band["margin_q95"].y, datasets["robust/summary/margin"][-1])
    assert "robust_modal_spread" in by_name
    zeta = {s.key: s for s in by_name["fig13_robust_closed_loop_zeta"].panels[0].series}
    np.testing.assert_array_equal(zeta["zeta_median_16"].y, 100 * datasets["robust/summary/cl_zeta"][2, :1])
    found = [v for v in verdicts(study, {}) if v.topic == "robustness of the zero dynamics"]
    assert found[0].ok is True and "0 of 5" in found[0].text


def test_unknown_averages_take_the_widest_noise_model_and_warn(tmp_path, rig):
    from recepfl.uncertainty.population import coherence_noise_of

    path = synthetic_frf(tmp_path / "frf.h5", rig, averages=1)
    noise = coherence_noise_of(store.read(path, "frf"))
    assert noise.averages == 2 and "assumed n = 2" in noise.assumed
    given = coherence_noise_of(store.read(path, "frf"), averages=5)
    np.testing.assert_allclose(noise.sigma, given.sigma * np.sqrt(5 / 2))
    assert given.assumed == ""


@pytest.mark.parametrize("samples, env, message", [
    (100_000_000, {}, "above the limit"),                               # the table alone: memory
    (20_000, {"RECEPFL_MAX_CORE_HOURS": "1e-6"}, "core-hours"),         # the work: time
])
def test_a_population_too_large_is_refused_before_any_task(tmp_path, monkeypatch, rig, samples, env, message):
    from recepfl.cli import main

    for key, value in env.items():
        monkeypatch.setenv(key, value)
    path = synthetic_frf(tmp_path / "frf.h5", rig, lines=np.arange(3.0, 25.0, 0.1))
    result = CliRunner().invoke(main, ["robust", str(path), "-o", str(tmp_path / "r.h5"), "--samples", str(samples),
                                       "--config", str(PIPELINES / "gap_rig.toml"), "--band", "3", "25",
                                       "--amplitudes", "2e-5,1e-4"])
    assert result.exit_code == 1, result.output
    lines = [line for line in result.stderr.splitlines() if line.startswith("error:")]
    assert len(lines) == 1 and message in lines[0] and "--samples" in lines[0]
    assert not (tmp_path / "r.h5").exists()


def test_small_runs_are_computed_in_process_and_say_so(tmp_path, rig):
    """The choice of engine: in this process when the work ends before a local cluster would be
    up and done (always for one worker); --batch (or --scheduler) asks for Dask."""
    from recepfl.cli import main
    from recepfl.uncertainty.engine import CLUSTER_START_SECONDS, in_process_is_faster

    assert in_process_is_faster(10**6, 1, 1.0)                    # one worker: never a cluster
    assert in_process_is_faster(10, 2, CLUSTER_START_SECONDS / 10)  # 1 start-up of work on 2: here
    assert not in_process_is_faster(100, 2, CLUSTER_START_SECONDS / 10)   # 10 start-ups: the cluster
    path = synthetic_frf(tmp_path / "frf.h5", rig, lines=np.arange(3.0, 25.0, 0.1))
    result = CliRunner().invoke(main, ["robust", str(path), "-o", str(tmp_path / "r.h5"), "--samples", "2",
                                       "--config", str(PIPELINES / "gap_rig.toml"), "--band", "3", "25",
                                       "--amplitudes", "2e-5,1e-4", "--workers", "2"])
    assert result.exit_code == 0, result.output
    said = [line for line in result.stderr.splitlines() if "computed in this process" in line]
    assert len(said) == 1 and "2 samples" in said[0]
    assert "in this process in" in result.stdout
    info = json.loads(store.read(tmp_path / "r.h5", "robust").attrs["robust_run"])
    assert info["scheduler"] == "in-process" and info["tasks"] == 1


def test_the_actuated_dofs_default_to_the_rig_file_s_loop(tmp_path):
    """robust --config RIG.toml used DOF 1 beside a rig actuated at DOF 4 ([loop] actuated_dofs) and
    said nothing of it; the library's recepfl.robust(…, rig=…) the same. Now the rig file's loop
    (as simulate and export), named in the output; --actuated-dofs still wins."""
    import recepfl
    from conftest import ROOT
    from recepfl.cli import main
    from recepfl.rig import load_rig

    rig_path = ROOT / "tests" / "rigs" / "gap_rig_4dof.toml"
    frf = synthetic_frf(tmp_path / "frf.h5", load_rig(rig_path))
    base = ["robust", str(frf), "--config", str(rig_path), "--samples", "4", "--modes", "4"]
    result = CliRunner().invoke(main, base + ["-o", str(tmp_path / "r4.h5")])
    assert result.exit_code == 0, result.output
    assert store.read(tmp_path / "r4.h5", "robust").group_attrs("robust")["actuated_dofs"].tolist() == [4]
    assert "zero dynamics (actuated DOF 4)" in result.output
    result = CliRunner().invoke(main, base + ["--actuated-dofs", "3", "-o", str(tmp_path / "r3.h5")])
    assert result.exit_code == 0, result.output
    assert store.read(tmp_path / "r3.h5", "robust").group_attrs("robust")["actuated_dofs"].tolist() == [3]
    population = recepfl.robust(frf, samples=4, rig=rig_path, cases=[(16.0, 0.1)], modes=4)
    assert population.attrs["actuated_dofs"].tolist() == [4]
