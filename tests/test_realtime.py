"""The controller export for a real-time target (recepfl.realtime, ``recepfl export``).

The proof that the export is the controller that was simulated: the generated C, compiled with
the system compiler, and the simulator's own compiled kernel (not a re-implementation) are
driven with the same measured displacements — a recorded closed-loop hammer hit of the gap rig
and random sequences, 10⁵ steps with the filter, a computation delay and the saturator on — and
must give the same commands to 1e-12; and a closed-loop simulation built from controller.json
alone must reproduce the case of a sim.h5 written by ``recepfl simulate``.
"""

import json
import shutil
import subprocess
from dataclasses import replace

import jsonschema
import numpy as np
import pytest
import scipy.io
from click.testing import CliRunner

from recepfl import closedloop, control, realtime, store
from recepfl.cli import main
from recepfl.errors import ConfigError, DataError, UnstableError
from recepfl.modal import fit_dynamic_stiffness, modal_from_mck, to_datasets

from conftest import PIPELINES, ROOT

FREQ = np.linspace(0.5, 40.0, 400)
SCHEMA = json.loads((ROOT / "docs" / "controller.schema.json").read_text())
#: the loop of the comparison: 21 Hz Butterworth (2nd order) on the velocities, 2 samples of
#: computation delay, a 0.8 N saturator (binds on part of a 20 N hit and of the noise runs)
LOOP = control.LoopConfig(filter="butter", filter_order=2, filter_cutoff=21.0, filter_place="velocity",
                          delay_samples=2, force_limit=0.8)
FN, ZETA = 19.0, 0.1
STEPS = 100_000

DRIVER = r"""
#include <stdio.h>
#include <stdlib.h>
#include "controller.h"
/* reads T samples of CONTROLLER_N_MEASURED doubles on stdin, writes per sample the
   CONTROLLER_N_ACTUATED commands and the return code of controller_step (as a double) */
int main(int argc, char **argv)
{
    long T = argc > 1 ? atol(argv[1]) : 0, k;
    controller_state s;
    double x[CONTROLLER_N_MEASURED], out[CONTROLLER_N_ACTUATED + 1];
    controller_init(&s);
    for (k = 0; k < T; ++k) {
        if (k == 0) fprintf(stderr, "%s\n", controller_provenance);
        if (fread(x, sizeof(double), CONTROLLER_N_MEASURED, stdin) != CONTROLLER_N_MEASURED) return 2;
        out[CONTROLLER_N_ACTUATED] = (double)controller_step(&s, x, out);
        fwrite(out, sizeof(double), CONTROLLER_N_ACTUATED + 1, stdout);
    }
    return 0;
}
"""
CFLAGS = ["-std=c99", "-Wall", "-Wextra", "-pedantic", "-Werror", "-O2"]


def _modal_file(path, rig, dofs=None):
    dyn = fit_dynamic_stiffness(FREQ, rig.receptance(FREQ))
    model = modal_from_mck(rig.M, rig.C, rig.K, dofs=dofs)
    store.write(path, "modal", to_datasets(model, FREQ, dyn))
    return path


@pytest.fixture(scope="module")
def modal_path(tmp_path_factory, rig):
    return _modal_file(tmp_path_factory.mktemp("export") / "modal.h5", rig)


@pytest.fixture(scope="module")
def target(modal_path):
    return realtime.design_target(modal_path, FN, ZETA, loop=LOOP)


@pytest.fixture(scope="module")
def exported(target, tmp_path_factory):
    folder = tmp_path_factory.mktemp("ctl") / "ctl"
    realtime.export(target, folder, command="recepfl export (test)")
    return folder


@pytest.fixture(scope="module")
def compiled(exported):
    """controller.c and a driver compiled once with the system compiler (warnings are errors)."""
    cc = shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")
    if cc is None:
        pytest.skip("no C compiler (cc, gcc or clang) on PATH: the exported C cannot be compiled here")
    (exported / "driver.c").write_text(DRIVER)
    obj = subprocess.run([cc, *CFLAGS, "-c", "controller.c", "-o", "controller.o"], cwd=exported,
                         capture_output=True, text=True)
    assert obj.returncode == 0 and obj.stderr == "", obj.stderr
    exe = subprocess.run([cc, *CFLAGS, "driver.c", "controller.o", "-o", "driver"], cwd=exported,
                         capture_output=True, text=True)
    assert exe.returncode == 0 and exe.stderr == "", exe.stderr
    return {"exe": exported / "driver", "obj": exported / "controller.o", "cc": cc, "warnings": obj.stderr}


def _run_c(compiled, x_measured, na=1):
    x = np.ascontiguousarray(x_measured, dtype=np.float64)
    res = subprocess.run([str(compiled["exe"]), str(x.shape[0])], input=x.tobytes(), capture_output=True)
    assert res.returncode == 0, res.stderr
    assert res.stderr.decode().startswith("recepfl ") and "sha256" in res.stderr.decode()  # controller_provenance
    out = np.frombuffer(res.stdout, dtype=np.float64).reshape(x.shape[0], na + 1)
    return out[:, :na], out[:, na]


def _kernel_run(target, rig, noise_rms=0.0, peak=20.0, seed=3):
    """One 10 s hit (10⁵ steps) of the simulator's kernel with the exported controller; the
    measured displacements it fed its controller are x + the sensor noise it drew."""
    hammer = closedloop.HammerConfig(peak_forces=(peak,), record=STEPS / target.loop.rate)
    sensors = closedloop.SensorConfig(noise_rms=noise_rms, seed=seed)
    run = realtime.simulate_exported(target, rig, hammer=hammer, sensors=sensors)
    x = run["x"][0]
    measured = x.copy()
    if noise_rms > 0:  # the kernel's own draw (closedloop.simulate_hits: one normal block per hit)
        measured += np.random.default_rng(seed).normal(0.0, noise_rms, x.shape)
    return measured, run["u"][0], x


# ---------------------------------------------------------------------------------------------
# the C against the simulator
# ---------------------------------------------------------------------------------------------
def test_c_compiles_warning_free_without_libraries(compiled):
    assert compiled["warnings"] == ""
    nm = shutil.which("nm")
    if nm is not None:  # no external symbol at all: no libm, no libc, no allocation
        undefined = subprocess.run([nm, "-u", str(compiled["obj"])], capture_output=True, text=True).stdout.split()
        assert [s for s in undefined if not s.startswith("_GLOBAL_OFFSET_TABLE_")] == [], undefined


@pytest.mark.parametrize("kind, noise, seed", [("recorded hit", 0.0, 0), ("random", 3e-5, 3), ("random", 1e-6, 11)])
def test_c_commands_equal_the_simulator_kernel(compiled, target, rig, kind, noise, seed):
    measured, u_kernel, x = _kernel_run(target, rig, noise_rms=noise, seed=seed)
    u_c, code = _run_c(compiled, measured)
    assert measured.shape == (STEPS, 3)
    saturated = np.abs(u_kernel) == LOOP.force_limit
    assert 0 < saturated.sum() < STEPS  # the saturator binds on part of the run, not all of it
    if kind == "recorded hit":
        assert np.abs(x[:, 2]).max() > 2 * rig.nonlinearity.gap_right  # the hit closes the gaps
    err = np.abs(u_c[:, 0] - u_kernel).max()
    assert err <= 1e-12 * np.abs(u_kernel).max(), err
    np.testing.assert_array_equal(code, saturated.astype(float))  # step returns the saturated channels


def test_c_mimo_with_a_command_filter_equals_the_kernel(compiled, modal_path, rig, tmp_path):
    # two actuated DOFs, the filter on the command (the post block: filter states and a delay
    # line per channel), compiled once more; the kernel stores the first channel's force
    loop = control.LoopConfig(filter="butter", filter_place="command", filter_cutoff=200.0, delay_samples=1,
                              force_limit=0.8)
    mimo = realtime.design_target(modal_path, FN, ZETA, loop=loop, actuated_dofs=[1, 2])
    folder = tmp_path / "mimo"
    realtime.export(mimo, folder, command="test")
    (folder / "driver.c").write_text(DRIVER)
    build = subprocess.run([compiled["cc"], *CFLAGS, "controller.c", "driver.c", "-o", "driver"], cwd=folder,
                           capture_output=True, text=True)
    assert build.returncode == 0 and build.stderr == "", build.stderr
    assert "controller_actuated_dofs[CONTROLLER_N_ACTUATED] = {1, 2}" in (folder / "controller.c").read_text()
    measured, u_kernel, _ = _kernel_run(mimo, rig, noise_rms=3e-5)
    u_c, code = _run_c({"exe": folder / "driver"}, measured, na=2)
    assert 0 < np.sum(np.abs(u_kernel) == 0.8) < STEPS and np.any(code == 2)  # both channels saturate at times
    assert np.abs(u_c[:, 0] - u_kernel).max() <= 1e-12 * np.abs(u_kernel).max()


def test_c_step_refuses_a_non_finite_measurement(compiled):
    x = np.zeros((5, 3))
    x[2, 1] = np.nan
    u, code = _run_c(compiled, x)
    assert code.tolist()[:3] == [0.0, 0.0, -1.0] and u[2, 0] == 0.0


# ---------------------------------------------------------------------------------------------
# controller.json: schema, round trip, JSON-driven simulation
# ---------------------------------------------------------------------------------------------
def test_json_follows_the_schema(exported):
    jsonschema.Draft202012Validator.check_schema(SCHEMA)
    doc = json.loads((exported / "controller.json").read_text())
    jsonschema.validate(doc, SCHEMA, cls=jsonschema.Draft202012Validator)
    bad = dict(doc, measured=[dict(doc["measured"][0], unit="mm")])
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(bad, SCHEMA, cls=jsonschema.Draft202012Validator)


def test_json_round_trip_is_exact(exported, target, modal_path):
    again = realtime.load(exported / "controller.json")
    for name in ("Kx", "Kv", "mass", "fn", "zeta", "actuated"):
        np.testing.assert_array_equal(getattr(again.controller, name), getattr(target.controller, name))
    assert again.loop == target.loop
    np.testing.assert_array_equal(again.prediction.poles, target.prediction.poles)
    doc = json.loads((exported / "controller.json").read_text())
    assert doc["source"]["sha256"] == store.sha256_of(modal_path)
    scipy_sos = __import__("scipy.signal").signal.butter(2, 21.0, output="sos", fs=10_000.0)
    np.testing.assert_allclose(doc["filter"]["sos"], scipy_sos, rtol=1e-13, atol=0)
    assert doc["delay_samples"] == 2 and doc["force_limit_n"] == 0.8
    assert doc["measured"][0] == {"dof": 1, "index": 0, "quantity": "displacement", "unit": "m",
                                  "sign": "positive along the DOF"}


def test_a_file_with_scipy_butter_sections_still_loads(exported, tmp_path):
    # controller.json of earlier versions holds scipy.signal.butter's sections, rounded otherwise
    # than recepfl.control.butterworth's (3e-16 apart): it loads; a section edited by 1e-9 does not
    doc = json.loads((exported / "controller.json").read_text())
    doc["filter"]["sos"] = __import__("scipy.signal").signal.butter(2, 21.0, output="sos", fs=10_000.0).tolist()
    assert doc["filter"]["sos"] != json.loads((exported / "controller.json").read_text())["filter"]["sos"]
    path = tmp_path / "controller.json"
    path.write_text(json.dumps(doc))
    realtime.load(path)
    doc["filter"]["sos"][0][4] *= 1 + 1e-9
    path.write_text(json.dumps(doc))
    with pytest.raises(DataError, match="filter.sos"):
        realtime.load(path)


@pytest.mark.parametrize("edit, message", [
    (lambda d: d["gains"]["displacement"][0].__setitem__(0, d["gains"]["displacement"][0][0] * 1.001), "realisation"),
    (lambda d: d["filter"].__setitem__("cutoff_hz", 25.0), "filter.sos"),
    (lambda d: d["prediction"]["poles"].pop(), "prediction.poles"),
    (lambda d: d.__setitem__("schema", "recepfl/controller/0"), "schema"),
    (lambda d: d["actuated"][0].__setitem__("fn_hz", 19.5), "eqs \\(22\\)-\\(25\\)"),
    (lambda d: d["realisation"].__setitem__("pre", "none"), "states"),
    (lambda d: d["measured"].__setitem__(0, "x1"), "malformed"),
])
def test_load_refuses_an_edited_file(exported, tmp_path, edit, message):
    doc = json.loads((exported / "controller.json").read_text())
    edit(doc)
    path = tmp_path / "controller.json"
    path.write_text(json.dumps(doc))
    with pytest.raises(DataError, match=message):
        realtime.load(path)


@pytest.fixture(scope="module")
def sim_case(tmp_path_factory, modal_path):
    """``recepfl simulate`` of one case (2 s records) and ``recepfl export`` of the same case."""
    folder = tmp_path_factory.mktemp("simexport")
    rig_path = folder / "rig.toml"
    rig_path.write_text((PIPELINES / "gap_rig.toml").read_text().replace("record = 10.0", "record = 2.0"))
    loop = ["--filter", "butter", "--filter-order", "1", "--filter-cutoff", "21", "--filter-place", "velocity",
            "--delay", "1", "--force-limit", "1.0"]
    runner = CliRunner()
    sim = runner.invoke(main, ["simulate", str(rig_path), "--controller", str(modal_path), "--fn", str(FN), "--zeta",
                               str(ZETA), "--no-open-loop", "--workers", "1", "-o", str(folder / "sim.h5"), *loop])
    assert sim.exit_code == 0, sim.output
    exp = runner.invoke(main, ["export", str(modal_path), "--fn", str(FN), "--zeta", str(ZETA), "--config",
                               str(rig_path), "-o", str(folder / "ctl"), *loop, "--verify-sim", str(folder / "sim.h5")])
    assert exp.exit_code == 0, exp.output
    return {"rig": rig_path, "sim": folder / "sim.h5", "json": folder / "ctl" / "controller.json", "loop": loop,
            "modal": modal_path, "dir": folder}


def test_json_driven_simulation_reproduces_the_sim_h5_case(sim_case):
    from recepfl.rig import load_rig

    data = store.read(sim_case["sim"], "sim")
    target = realtime.load(sim_case["json"])  # the JSON alone: no modal.h5 from here on
    run = realtime.simulate_exported(target, load_rig(sim_case["rig"]))
    strongest = int(np.argmax(closedloop.HammerConfig().peak_forces))
    assert data["sim/summary/saturated"][0]  # the saturator binds in this case
    np.testing.assert_array_equal(run["x"][strongest], data["sim/cases/0/x"])  # bit for bit
    np.testing.assert_array_equal(run["u"][strongest], data["sim/cases/0/u"])
    assert run["saturated"] == bool(data["sim/summary/saturated"][0])
    # the export's prediction (around the measured model) against simulate's (around the rig)
    assert target.prediction.fn[0] == pytest.approx(data["sim/summary/fn_predicted"][0], rel=1e-6)
    assert target.prediction.zeta[0] == pytest.approx(data["sim/summary/zeta_predicted"][0], rel=1e-5)


def test_cli_verify_sim(sim_case):
    doc = json.loads(sim_case["json"].read_text())
    jsonschema.validate(doc, SCHEMA, cls=jsonschema.Draft202012Validator)
    check = doc["verification"]
    assert check["case"] == 0 and check["bit_identical"] and check["max_abs_du_n"] == 0.0
    assert check["gains_equal"] is True  # sim.h5 stores the case's gains: the same doubles
    assert check["sha256"] == store.sha256_of(sim_case["sim"])
    # another loop than the simulated one: refused, one line naming the difference, no output
    out = sim_case["dir"] / "other"
    res = _export([sim_case["modal"], "--fn", FN, "--zeta", ZETA, "--config", sim_case["rig"], "-o", out,
                   "--verify-sim", sim_case["sim"]])
    assert res.exit_code == 1 and not out.exists()
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "loop differs" in lines[0] and "delay_samples" in lines[0], res.stderr
    res = _export([sim_case["modal"], "--fn", FN, "--zeta", 0.3, "--config", sim_case["rig"], "-o", out,
                   *sim_case["loop"], "--verify-sim", sim_case["sim"]])
    assert res.exit_code == 1 and "no case with" in res.stderr


def test_compensated_design_export_reproduces_its_simulation(sim_case, tmp_path):
    """--design compensated (issue 15): the gains solved on the modal model for the sampled loop;
    the JSON carries that model, load rechecks the gains, and the export reruns the case of
    ``recepfl simulate --design compensated`` from the JSON alone bit for bit."""
    runner = CliRunner()
    args = ["--fn", str(FN), "--zeta", str(ZETA), *sim_case["loop"], "--design", "compensated"]
    sim = runner.invoke(main, ["simulate", str(sim_case["rig"]), "--controller", str(sim_case["modal"]), *args,
                               "--no-open-loop", "--workers", "1", "-o", str(tmp_path / "sim.h5")])
    assert sim.exit_code == 0, sim.output
    exp = runner.invoke(main, ["export", str(sim_case["modal"]), *args, "--config", str(sim_case["rig"]),
                               "--verify-sim", str(tmp_path / "sim.h5"), "-o", str(tmp_path / "ctl")])
    assert exp.exit_code == 0, exp.output
    doc = json.loads((tmp_path / "ctl" / "controller.json").read_text())
    jsonschema.validate(doc, SCHEMA, cls=jsonschema.Draft202012Validator)
    assert doc["design"] == "compensated" and doc["verification"]["bit_identical"]
    target = realtime.load(tmp_path / "ctl" / "controller.json")
    paper = realtime.load(sim_case["json"])
    # the coupling gains are the paper's, the actuated DOF's two gains are solved for the loop
    np.testing.assert_array_equal(target.controller.Kx[0, 1:], paper.controller.Kx[0, 1:])
    assert target.controller.Kx[0, 0] != paper.controller.Kx[0, 0]
    # and its predicted assigned pole (around the measured dynamic stiffness) sits at μ
    assert target.prediction.fn[0] == pytest.approx(FN, rel=1e-3)
    assert target.prediction.zeta[0] == pytest.approx(ZETA, rel=1e-2)
    doc["design_model"]["poles"][0]["re"] *= 1.001  # another modal model: not these gains
    path = tmp_path / "edited.json"
    path.write_text(json.dumps(doc))
    with pytest.raises(DataError, match="compensated design"):
        realtime.load(path)
    # a paper export does not reproduce the compensated simulation: refused, one line
    res = _export([sim_case["modal"], "--fn", FN, "--zeta", ZETA, *sim_case["loop"], "--config", sim_case["rig"],
                   "--verify-sim", tmp_path / "sim.h5", "-o", tmp_path / "paper"])
    assert res.exit_code == 1 and "design" in res.stderr and not (tmp_path / "paper").exists()


def test_mat_file_holds_the_json_fields(exported):
    doc = json.loads((exported / "controller.json").read_text())
    mat = scipy.io.loadmat(exported / "controller.mat", squeeze_me=False, struct_as_record=False)
    gains = mat["gains"][0, 0]
    np.testing.assert_array_equal(gains.displacement, np.array(doc["gains"]["displacement"]))
    np.testing.assert_array_equal(gains.velocity, np.array(doc["gains"]["velocity"]))
    assert float(mat["sample_rate_hz"][0, 0]) == doc["sample_rate_hz"]
    np.testing.assert_array_equal(mat["measured"][0, 0].dof.ravel(), [1, 2, 3])
    pre = mat["realisation"][0, 0].pre[0, 0]
    np.testing.assert_array_equal(pre.A, np.array(doc["realisation"]["pre"]["A"]))
    post = mat["realisation"][0, 0].post[0, 0]
    assert post.A.shape == (2, 2) and post.B.shape == (2, 1)
    np.testing.assert_array_equal(mat["filter"][0, 0].sos, np.array(doc["filter"]["sos"]))
    poles = mat["prediction"][0, 0].poles[0, 0]
    np.testing.assert_array_equal(poles.re.ravel(), [p["re"] for p in doc["prediction"]["poles"]])
    assert str(mat["source"][0, 0].sha256[0]) == doc["source"]["sha256"]


# ---------------------------------------------------------------------------------------------
# prediction and margins against independent references
# ---------------------------------------------------------------------------------------------
def test_prediction_around_the_measured_model_equals_the_rigs(target, rig):
    # the exact receptance's dynamic stiffness is M, C, K: the two predictions coincide
    ref = control.predict(rig.M, rig.C, rig.K, target.controller, target.loop)
    np.testing.assert_allclose(np.sort_complex(target.prediction.poles), np.sort_complex(ref.poles), rtol=1e-7)


def test_gain_margin_against_python_control(target, rig):
    # the loop assembled independently with python-control: plant (ZOH) and controller as
    # discrete state-space systems, closed with positive feedback (the law adds u as force)
    import control as ct  # a test extra (pyproject.toml)
    dt = target.loop.dt
    Phi, Gam = control.plant_discrete(rig.M, rig.C, rig.K, dt)
    n = rig.n
    plant = ct.ss(Phi, Gam[:, :1], np.hstack([np.eye(n), np.zeros((n, n))]), np.zeros((n, 1)), dt)
    blk = target.blocks
    pre = ct.ss(blk.Ap, blk.Bp, blk.Cp, blk.Dp, dt)
    post = ct.ss(blk.Aq, blk.Bq, blk.Cq, blk.Dq, dt)
    upper = target.margins.gain_upper
    assert upper is not None and 1.0 < upper < 1.1  # the 15.3 Hz internal mode: a narrow margin

    def radius(kappa):
        ctrl = post * ct.ss([], [], [], kappa * blk.law, dt) * pre
        loop = ct.feedback(plant, ctrl, sign=+1)
        return np.max(np.abs(ct.poles(loop)))

    assert radius(upper * (1 - 1e-4)) < 1 < radius(upper * (1 + 1e-4))
    assert radius(1.0) == pytest.approx(target.margins.spectral_radius, abs=1e-12)


def test_delay_margin_is_the_first_unstable_delay(target, rig):
    d = target.margins.delay_margin
    assert d is not None
    for extra, stable in ((d, True), (d + 1, False)):
        loop = replace(target.loop, delay_samples=target.loop.delay_samples + extra)
        assert control.predict(rig.M, rig.C, rig.K, target.controller, loop).stable is stable


def test_dof_labels_carry_through(tmp_path, rig):
    path = _modal_file(tmp_path / "modal.h5", rig, dofs=np.array([1, 5, 10]))
    tgt = realtime.design_target(path, 16.0, 0.1, actuated_dofs=[1])
    doc = realtime.to_document(tgt, command="test")
    assert [ch["dof"] for ch in doc["measured"]] == [1, 5, 10] and doc["actuated"][0]["dof"] == 1
    assert "controller_measured_dofs[CONTROLLER_N_MEASURED] = {1, 5, 10}" in realtime.c99.source(tgt, doc)
    with pytest.raises(ConfigError, match="--actuated-dofs: DOF 2 is not one of the model's DOFs"):
        realtime.design_target(path, 16.0, 0.1, actuated_dofs=[2])


# ---------------------------------------------------------------------------------------------
# recepfl export
# ---------------------------------------------------------------------------------------------
def _export(args):
    return CliRunner().invoke(main, ["export", *map(str, args)])


def test_cli_writes_the_three_files(modal_path, tmp_path):
    res = _export([modal_path, "--fn", 16, "--zeta", 0.1, "-o", tmp_path / "ctl", "--json"])
    assert res.exit_code == 0, res.output
    summary = json.loads(res.stdout)
    assert summary["stable"] is True
    assert sorted(p.name for p in (tmp_path / "ctl").iterdir()) == sorted(realtime.FILES)


def test_cli_refuses_an_unstable_design_unless_forced(modal_path, tmp_path):
    # one sample of delay at 16 Hz, ζ = 10 % makes the 15.3 Hz internal mode unstable (docs/control.md)
    args = [modal_path, "--fn", 16, "--zeta", 0.1, "--delay", 1, "--filter", "butter", "-o", tmp_path / "ctl"]
    res = _export(args)
    assert res.exit_code == 1
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: the design is predicted unstable") and "--force" in lines[0]
    assert not (tmp_path / "ctl").exists()
    res = _export([*args, "--force"])
    assert res.exit_code == 0 and "warning:" in res.stderr and "UNSTABLE" in res.stderr
    assert json.loads((tmp_path / "ctl" / "controller.json").read_text())["prediction"]["stable"] is False
    with pytest.raises(UnstableError):
        realtime.export(realtime.load(tmp_path / "ctl" / "controller.json"), tmp_path / "again")


@pytest.mark.parametrize("extra, code", [(["--fn", "0"], 2), (["--zeta", "nan"], 2), (["--actuated-dofs", "1,1"], 2),
                                         (["--delay", "-1"], 2), (["--rate", "inf"], 2)])
def test_cli_malformed_options_exit_2(modal_path, tmp_path, extra, code):
    res = _export([modal_path, "--fn", 16, "--zeta", 0.1, "-o", tmp_path / "ctl", *extra])
    assert res.exit_code == code, res.output
    assert not (tmp_path / "ctl").exists()


def test_cli_force_limit_zero_is_none(modal_path, tmp_path):
    res = _export([modal_path, "--fn", 16, "--zeta", 0.1, "-o", tmp_path / "ctl", "--force-limit", 0])
    assert res.exit_code == 0, res.output
    assert json.loads((tmp_path / "ctl" / "controller.json").read_text())["force_limit_n"] is None


@pytest.mark.parametrize("extra, message", [
    (["--rate", "20"], "Nyquist"),
    (["--actuated-dofs", "4"], "actuated DOF 4 is not one of the model's DOFs [1, 2, 3]: check --actuated-dofs"),
])
def test_cli_bad_input(modal_path, tmp_path, extra, message):
    res = _export([modal_path, "--fn", 16, "--zeta", 0.1, "-o", tmp_path / "ctl", *extra])
    assert res.exit_code == 1, res.output
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error:") and message in lines[0], res.stderr
    assert not (tmp_path / "ctl").exists()


def test_cli_refuses_a_nonlinearity_on_the_actuated_dof(modal_path, tmp_path):
    rig_path = tmp_path / "rig.toml"
    rig_path.write_text((PIPELINES / "gap_rig.toml").read_text().replace("dof = 3 ", "dof = 1 "))
    res = _export([modal_path, "--fn", 16, "--zeta", 0.1, "--config", rig_path, "-o", tmp_path / "ctl"])
    assert res.exit_code == 1 and "sits on the actuated DOF 1" in res.stderr and not (tmp_path / "ctl").exists()


def test_cli_modal_file_without_dynamic_stiffness(tmp_path, rig):
    bare = tmp_path / "bare.h5"
    store.write(bare, "modal", to_datasets(modal_from_mck(rig.M, rig.C, rig.K), FREQ))
    res = _export([bare, "--fn", 16, "--zeta", 0.1, "-o", tmp_path / "ctl"])
    assert res.exit_code == 1 and "dynamic-stiffness" in res.stderr


def test_library_face(target, tmp_path, modal_path):
    import recepfl

    paths = recepfl.export(target, tmp_path / "ctl", command="test")
    assert sorted(paths) == sorted(realtime.FILES) and all(p.is_file() for p in paths.values())
    # the public API's controller (recepfl.design) exports the same gains and loop
    ctl = recepfl.design(recepfl.ModalFit.from_h5(modal_path), fn=FN, zeta=ZETA, loop=LOOP)
    recepfl.export(ctl, tmp_path / "api", command="test")
    again = realtime.load(tmp_path / "api" / "controller.json")
    np.testing.assert_array_equal(again.controller.Kx, target.controller.Kx)
    assert again.loop == target.loop and again.source["sha256"] == store.sha256_of(modal_path)


def _leaves(node, path=()):
    if isinstance(node, dict):
        for k, v in node.items():
            yield from _leaves(v, (*path, k))
    elif isinstance(node, list) and node:
        for i, v in enumerate(node):
            yield from _leaves(v, (*path, i))
    else:
        yield path


def test_load_never_accepts_a_changed_controller(exported):
    """Seeded random edits of controller.json (a value replaced by another number, a string, null,
    a list, or removed): loading either refuses with a RecepflError, or — for a descriptive field —
    gives the very controller and loop of the file, never a changed one and never a traceback."""
    from recepfl.errors import RecepflError

    original = json.loads((exported / "controller.json").read_text())
    ref = realtime.from_document(original)
    paths = [p for p in _leaves(original) if p]
    rng = np.random.default_rng(7)
    refused = 0
    for trial in range(40):
        doc = json.loads(json.dumps(original))
        path = paths[rng.integers(len(paths))]
        parent = doc
        for key in path[:-1]:
            parent = parent[key]
        old = parent[path[-1]]
        choice = trial % 5
        if choice == 0 and isinstance(old, (int, float)) and not isinstance(old, bool):
            parent[path[-1]] = old * (1 + 1e-9) + 1e-300 if old else 1.0
        elif choice == 1:
            parent[path[-1]] = "text"
        elif choice == 2:
            parent[path[-1]] = None
        elif choice == 3:
            parent[path[-1]] = [1.0, 2.0]
        elif isinstance(parent, dict):
            del parent[path[-1]]
        else:
            parent.pop(path[-1])
        try:
            got = realtime.from_document(doc)
        except RecepflError:
            refused += 1
            continue
        for name in ("Kx", "Kv", "mass", "fn", "zeta", "actuated"):
            np.testing.assert_array_equal(getattr(got.controller, name), getattr(ref.controller, name), err_msg=str(path))
        assert got.loop == ref.loop, path
    assert refused > 10


def test_inspect_a_controller_file(exported):
    res = CliRunner().invoke(main, ["inspect", str(exported / "controller.json")])
    assert res.exit_code == 0, res.output
    assert "paper design" in res.stdout and "force limit 0.8 N" in res.stdout and "predicted stable" in res.stdout
    res = CliRunner().invoke(main, ["inspect", str(exported / "controller.json"), "--json"])
    assert res.exit_code == 0 and json.loads(res.stdout)["schema"] == "recepfl/controller/1"


def test_export_warns_of_a_thin_gain_margin(target, tmp_path):
    # this loop goes unstable for a command < 10 % stronger (python-control check above): the
    # person switching it on is told, in one line
    from recepfl.errors import RecepflWarning

    with pytest.warns(RecepflWarning, match=r"stronger than designed .* \(gain margin 1\.0\d+, less than 2\)"):
        realtime.export(target, tmp_path / "ctl", command="recepfl export (test)")


@pytest.mark.parametrize("lower, upper, delay, needles", [
    (None, None, None, []), (0.1, 3.0, 5, []), (None, 1.5, None, ["gain margin 1.5"]),
    (0.6, None, None, ["weaker"]), (None, None, 0, ["delay margin 0"]),
])
def test_margin_doubts(lower, upper, delay, needles):
    from recepfl.realtime.design import margin_doubts

    doubts = margin_doubts(lower, upper, delay)
    assert len(doubts) == len(needles) and all(n in d for n, d in zip(needles, doubts))


def test_export_warns_of_an_assignment_outside_the_fitted_band_or_overdamped(rig, tmp_path):
    """export --fn 100 on a 3–25 Hz fit, or --zeta 10 (10 % given as a percentage), exported with
    exit 0 and no word (recepfl.design warned of the band, export did not): now one warning each."""
    path = tmp_path / "modal.h5"
    store.write(path, "modal", to_datasets(modal_from_mck(rig.M, rig.C, rig.K), FREQ,
                                           fit_dynamic_stiffness(FREQ, rig.receptance(FREQ))),
                group_attrs={"modal": {"band": [3.0, 25.0]}})
    res = _export([path, "--fn", 100, "--zeta", 0.1, "-o", tmp_path / "a"])
    assert res.exit_code == 0 and "warning: assigned f_n 100 Hz outside the fitted band 3–25 Hz" in res.stderr
    res = _export([path, "--fn", 16, "--zeta", 10, "-o", tmp_path / "b", "--force"])
    assert res.exit_code == 0 and "warning: assigned damping ratio ζ = 10 ≥ 1" in res.stderr, res.stderr
    # the reference: ζ = 10 assigns two real poles −ζω ± ω√(ζ² − 1) (eq 24), not a mode at 16 Hz
    # the slow one dominates: the predicted pole of the sampled loop is real, at −ω(ζ − √(ζ² − 1))
    doc = json.loads((tmp_path / "b" / "controller.json").read_text())
    omega = 2 * np.pi * 16
    (pole,) = doc["prediction"]["assigned"]
    assert pole["im"] == 0 and pole["re"] == pytest.approx(-omega * (10 - np.sqrt(99)), rel=1e-3)
    res = _export([path, "--fn", 16, "--zeta", 0.1, "-o", tmp_path / "c"])
    assert res.exit_code == 0 and "fitted band" not in res.stderr and "ζ = " not in res.stderr


def test_export_of_a_fit_without_controller_data_says_why(tmp_path, rig):
    """A fit of 2 modes on 3 DOFs writes no dynamic stiffness and says why (controller_note); export
    and recepfl.design answered 'refit with a recepfl fit that writes it', which it had."""
    import recepfl

    path = tmp_path / "modal.h5"
    note = "no dynamic stiffness: 2 mode(s) on 3 DOFs give a singular receptance matrix"
    store.write(path, "modal", to_datasets(modal_from_mck(rig.M, rig.C, rig.K), FREQ),
                group_attrs={"modal": {"controller_ready": False, "controller_note": note, "band": [3.0, 13.0]}})
    res = _export([path, "--fn", 16, "--zeta", 0.1, "-o", tmp_path / "ctl"])
    assert res.exit_code == 1 and note in res.stderr and "as many modes as DOFs" in res.stderr, res.stderr
    with pytest.raises(DataError, match="2 mode.s. on 3 DOFs"):
        recepfl.design(recepfl.ModalFit.from_h5(path), fn=16, zeta=0.1)
