"""The first rule on measured data written by other tools (session 4, wt-realdata): records a careless
user or another tool's export brings to ``recepfl import`` / ``recepfl fit`` that gave a wrong answer
with exit 0 before. Each case is built the way other tools write it (pyuff datasets 58, closed-form
structures) and checked against the answer it should give."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner
from hypothesis import given, settings, strategies as st

from recepfl import io, uff
from recepfl.cli import main
from recepfl.errors import DataError, InputFileError
from recepfl.uff import Record


def run(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


def assert_refused(tmp_path, args, *needles, command="import"):
    """Exit 1, one ``error:`` line holding every needle, no output file."""
    out = tmp_path / "out.h5"
    result = run(command, *args, "-o", out)
    lines = [line for line in result.output.splitlines() if line.startswith("error:")]
    assert result.exit_code == 1 and len(lines) == 1, result.output
    for needle in needles:
        assert needle in lines[0], (needle, lines[0])
    assert not out.exists()
    return lines[0]


# ---------------------------------------------------------------------------------------------
# time records: a single-DOF oscillator hit three times (closed-form impulse response)
# ---------------------------------------------------------------------------------------------
FS, N = 256.0, 2048


def hit_records(scales=(0.6, 1.0, 1.4), edit=None):
    """Force and displacement records of hits on m = 1 kg, f_n = 10 Hz, ζ = 2 % (one load case each);
    ``edit(k, kind, record)`` may change hit k's ``"force"`` or ``"response"`` dataset."""
    t = np.arange(N) / FS
    wn, zeta = 2 * np.pi * 10, 0.02
    wd = wn * np.sqrt(1 - zeta**2)
    impulse = np.exp(-zeta * wn * t) * np.sin(wd * t) / wd
    records = []
    for k, scale in enumerate(scales, start=1):
        force = np.zeros(N)
        force[0] = scale * FS
        for kind, data, ordinate in (("force", force, 13), ("response", scale * impulse, 8)):
            dset = uff.dataset_58(func_type=1, data=data, abscissa_min=0, abscissa_inc=1 / FS, rsp_node=1,
                                  rsp_dir=3, ordinate=ordinate, load_case=k)
            records.append(edit(k, kind, dset) if edit else dset)
    return records


def test_the_hits_import(tmp_path):
    matrix = io.import_files([uff.write(tmp_path / "hits.uff", hit_records())])
    assert matrix.averages == 3 and not any("abscissa" in w for w in matrix.warnings)


@pytest.mark.parametrize("kind", ["force", "response"])
@pytest.mark.parametrize("value", [0.0, 0.37])
def test_a_dead_channel_in_one_hit_is_refused(tmp_path, kind, value):
    # before: a response of zeros averaged in lowered H1 by that hit's share of Σ|F|² (here 28 %),
    # exit 0; a constant force was called an overload
    def dead(k, which, dset):
        if k == 2 and which == kind:
            dset["data"] = np.full(N, value)
        return dset

    path = uff.write(tmp_path / "dead.uff", hit_records(edit=dead))
    assert_refused(tmp_path, [path], "set " + ("3" if kind == "force" else "4"), f"{kind} channel holds {value:g} in "
                   "every sample", "dead")


def test_an_unevenly_sampled_time_record_is_refused(tmp_path):
    # before: dt taken from the first two samples, the FFT of a drifting clock read as even
    def drift(k, which, dset):
        x = np.arange(N) / FS
        dset.update(abscissa_spacing=0, x=x * (1 + 0.05 * x))
        return dset

    path = uff.write(tmp_path / "uneven.uff", hit_records(edit=drift))
    assert_refused(tmp_path, [path], "set 1", "not evenly sampled", "resample")


def test_the_same_hit_twice_is_refused(tmp_path):
    # before: averaged twice (averages 4, coherence of a copy), exit 0
    records = hit_records()
    path = uff.write(tmp_path / "twice.uff", records + [dict(r) for r in records[2:4]])
    assert_refused(tmp_path, [path], "set 7", "repeats", "set 3", "the same record twice")


@settings(max_examples=60, deadline=None)
@given(dt=st.floats(1e-6, 1e3), start=st.floats(-1e3, 1e3), n=st.integers(3, 5000),
       digits=st.sampled_from([None, 6, 12, 16]))
def test_even_time_axes_pass_whatever_their_rounding(dt, start, n, digits):
    # an even axis, stored with 6, 12 or 16 significant digits (ascii 58: %13.5e single, %20.11e double), passes
    x = start + dt * np.arange(n)
    if digits:
        x = np.array([float(f"{v:.{digits - 1}e}") for v in x])
    record = Record(path="p", index=0, func_type=1, rsp_node=1, rsp_dir=3, ref_node=0, ref_dir=0, ordinate=8,
                    denominator=0, x=x, data=np.sin(np.arange(n)))
    io.timerecords.check_channel(record)


@settings(max_examples=60, deadline=None)
@given(dt=st.floats(1e-6, 1e3), n=st.integers(3, 5000), at=st.floats(0, 1), off=st.floats(0.02, 0.5),
       sign=st.sampled_from([-1, 1]))
def test_a_sample_two_percent_of_a_step_off_is_refused(dt, n, at, off, sign):
    # (plus the 6-digit rounding allowance of the axis' largest value, 1e-5 × n steps)
    x = dt * np.arange(n, dtype=float)
    k = 1 + int(at * (n - 3))                    # an inner sample: the end points set the grid
    x[k] += sign * (off + 1e-5 * n) * dt         # beyond the rounding of 6-digit text at the end of the axis
    record = Record(path="p", index=0, func_type=1, rsp_node=1, rsp_dir=3, ref_node=0, ref_dir=0, ordinate=8,
                    denominator=0, x=x, data=np.sin(np.arange(n)))
    with pytest.raises(DataError, match="not evenly sampled"):
        io.timerecords.check_channel(record)


# ---------------------------------------------------------------------------------------------
# FRF records: a column of a two-mode structure, accelerance as analysers export it
# ---------------------------------------------------------------------------------------------
FREQ = np.arange(1, 401) * 0.25


CHAIN_M = np.diag([1.0, 1.5, 2.0])
CHAIN_K = 4e4 * np.array([[2.0, -1, 0], [-1, 3.3, -1], [0, -1, 2.6]])
CHAIN_C = 2e-4 * CHAIN_K + 0.5 * CHAIN_M


def chain_modes():
    """(f_n, ζ) of the chain from the eigenvalues of its state matrix (independent of the fit)."""
    n = 3
    A = np.block([[np.zeros((n, n)), np.eye(n)],
                  [-np.linalg.solve(CHAIN_M, CHAIN_K), -np.linalg.solve(CHAIN_M, CHAIN_C)]])
    lam = np.linalg.eigvals(A)
    lam = lam[lam.imag > 0]
    lam = lam[np.argsort(np.abs(lam))]
    return np.abs(lam) / (2 * np.pi), -lam.real / np.abs(lam)


def chain_fn():
    return chain_modes()[0]


def accelerance_column(dofs=(1, 2, 3), freq=FREQ, column=1):
    """(F, n) accelerance of a 3-mass chain (m 1, 1.5, 2 kg; closed form inv(K − ω²M + iωC))."""
    M, K, C = CHAIN_M, CHAIN_K, CHAIN_C
    w = 2 * np.pi * freq
    H = np.linalg.inv(K[None] - (w**2)[:, None, None] * M + 1j * w[:, None, None] * C)
    return -(w**2)[:, None] * H[:, [d - 1 for d in dofs], column - 1]


def frf_sets(A, dofs=(1, 2, 3), freq=FREQ, column=1, **changes):
    return [dict(uff.dataset_58(func_type=4, data=A[:, k], abscissa_min=freq[0], abscissa_inc=freq[1] - freq[0],
                                rsp_node=d, rsp_dir=3, ref_node=column, ref_dir=3, ordinate=12, denominator=13,
                                binary=True), **changes) for k, d in enumerate(dofs)]


@pytest.mark.parametrize("value", [0.0, 1e-9 + 1e-9j])
def test_a_dead_frf_is_refused(tmp_path, value):
    # before: zeros were "real"; a constant complex record imported, and fit said only "fit error above 0.2"
    sets = frf_sets(accelerance_column())
    sets[1]["data"] = np.full(FREQ.size, value, dtype=complex)
    assert_refused(tmp_path, [uff.write(tmp_path / "dead.uff", sets)], "set 2", "on every line", "dead channel")


def test_a_second_coherence_of_one_frf_is_refused(tmp_path):
    # before: the last one silently replaced the first (and set the automatic band)
    coherence = [uff.dataset_58(func_type=6, data=np.full(FREQ.size, c), abscissa_min=FREQ[0], abscissa_inc=0.25,
                                rsp_node=2, rsp_dir=3, ref_node=1, ref_dir=3, ordinate=0) for c in (0.99, 0.2)]
    path = uff.write(tmp_path / "coh.uff", frf_sets(accelerance_column()) + coherence)
    assert_refused(tmp_path, [path], "set 5", "second coherence", "set 4")


def test_an_unlabelled_abscissa_is_warned_of(tmp_path):
    # rad/s numbers without a label fitted to modes 2π too high with exit 0 and not a word
    sets = frf_sets(accelerance_column(), abscissa_axis_units_lab="NONE")
    result = run("import", uff.write(tmp_path / "bare.uff", sets), "-o", tmp_path / "frf.h5", "--json")
    assert result.exit_code == 0, result.output
    warnings = [w for w in json.loads(result.stdout)["warnings"] if "no abscissa unit label" in w]
    assert len(warnings) == 1 and "3 record(s)" in warnings[0] and "taken as Hz" in warnings[0], warnings
    labelled = io.import_files([uff.write(tmp_path / "hz.uff", frf_sets(accelerance_column()))])
    assert not any("abscissa" in w for w in labelled.warnings)


# ---------------------------------------------------------------------------------------------
# fit: an FRF of another quantity than its record says
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("which", [[2], [0, 1, 2]])
def test_an_frf_of_another_quantity_than_declared_is_refused(tmp_path, which):
    # accelerance data in records of ordinate type 11 (velocity): import divides by iω instead of
    # −ω², the same poles fit with a fit error of 1e-15 and exit 0 — f_n and ζ right, every residue
    # of those FRFs turned by 90° (mode shapes, modal masses and any dynamic stiffness wrong)
    sets = frf_sets(accelerance_column())
    for k in which:
        sets[k].update(ordinate_spec_data_type=11, ordinate_axis_units_lab="m/s")
    frf = tmp_path / "frf.h5"
    assert run("import", uff.write(tmp_path / "mixed.uff", sets), "-o", frf).exit_code == 0
    names = ", ".join(f"H{k + 1},1" for k in which)
    assert_refused(tmp_path, [frf], f"{len(which)} FRF(s) ({names})", "another quantity", "ordinate type",
                   command="fit")
    right = tmp_path / "right.h5"
    assert run("import", uff.write(tmp_path / "right.uff", frf_sets(accelerance_column())), "-o", right).exit_code == 0
    result = run("fit", right, "-o", tmp_path / "modal.h5", "--json")
    assert result.exit_code == 0, result.output
    fn = [m["fn"] for m in json.loads(result.stdout)["modes"]]
    np.testing.assert_allclose(fn, chain_fn(), rtol=1e-6)


# ---------------------------------------------------------------------------------------------
# complex-conjugated FRFs (a tool of the e^{−iωt} convention) and CSVs that name nothing
# ---------------------------------------------------------------------------------------------
def test_conjugated_frfs_are_refused_naming_conjugate_which_fixes_them(tmp_path):
    # before: "no mode in the band … check the band, raise --max-order" — no band or order helps
    A = accelerance_column()
    path = uff.write(tmp_path / "conj.uff", frf_sets(np.conj(A)))
    frf = tmp_path / "frf.h5"
    assert run("import", path, "-o", frf).exit_code == 0
    assert_refused(tmp_path, [frf], "complex conjugates of the FRFs have 3", "--conjugate", command="fit")
    fixed = tmp_path / "fixed.h5"
    assert run("import", path, "-o", fixed, "--conjugate").exit_code == 0
    result = run("fit", fixed, "-o", tmp_path / "modal.h5", "--json")
    assert result.exit_code == 0, result.output
    np.testing.assert_allclose([m["fn"] for m in json.loads(result.stdout)["modes"]], chain_fn(), rtol=1e-6)
    assert_refused(tmp_path, [uff.write(tmp_path / "hits.uff", hit_records()), "--conjugate"], "--conjugate applies "
                   "to FRF records")


def csv_text(A, header, freq_column="freq_hz"):
    rows = "\n".join(f"{f:.12e}," + ",".join(f"{a.real:.12e},{a.imag:.12e}" for a in line)
                     for f, line in zip(FREQ, A))
    names = ",".join(f"re({d}:+3/1:+3),im({d}:+3/1:+3)" for d in (1, 2, 3))
    return header + f"{freq_column},{names}\n{rows}\n"


def test_a_csv_that_names_no_quantity_or_frequency_unit_is_warned_of(tmp_path):
    # receptance in a CSV without "# quantity =" was read as accelerance (−X/ω²: 180° off) in silence
    A = accelerance_column()
    named = tmp_path / "named.csv"
    named.write_text(csv_text(A, "# recepfl-csv 1\n# quantity = accelerance\n"))
    assert not io.import_files([named]).warnings
    bare = tmp_path / "bare.csv"
    bare.write_text(csv_text(A, "", freq_column="frequency"))
    matrix = io.import_files([bare])
    assert len(matrix.warnings) == 2, matrix.warnings
    assert "no '# quantity = …' line: the FRFs taken as accelerance" in matrix.warnings[1]
    assert "no abscissa unit label: taken as Hz" in matrix.warnings[0]
    np.testing.assert_allclose(matrix.H, io.import_files([named]).H)


def test_resample_keeps_the_coarse_axis_so_no_resonance_is_cut_flat(tmp_path):
    # column 1 at 0.25 Hz, column 2 at 1 Hz: the 1 Hz FRF interpolated onto 0.25 Hz lines cut its
    # peaks flat — ζ₁ 1.99 % fitted as 2.57 % (fit error 0.16, under the 0.2 limit), exit 0
    fine = uff.write(tmp_path / "fine.uff", frf_sets(accelerance_column()))
    coarse_freq = np.arange(1, 101, 1.0)
    coarse = uff.write(tmp_path / "coarse.uff", frf_sets(accelerance_column(freq=coarse_freq, column=2),
                                                         freq=coarse_freq, column=2))
    frf = tmp_path / "frf.h5"
    assert run("import", fine, coarse, "--resample", "-o", frf).exit_code == 0
    result = run("fit", frf, "-o", tmp_path / "modal.h5", "--json")
    assert result.exit_code == 0, result.output
    modes = json.loads(result.stdout)["modes"]
    fn, zeta = chain_modes()
    np.testing.assert_allclose([m["fn"] for m in modes], fn, rtol=1e-6)
    np.testing.assert_allclose([m["zeta"] for m in modes], zeta, rtol=1e-3)


def test_a_csv_column_given_twice_is_refused(tmp_path):
    # before: the second re(2:+3/1:+3) and im(…) replaced the first without a word
    A = accelerance_column()
    text = csv_text(A, "# recepfl-csv 1\n# quantity = accelerance\n").splitlines()
    head, rows = text[:-FREQ.size], text[-FREQ.size:]
    head[-1] += ",re(2:+3/1:+3),im(2:+3/1:+3)"
    rows = [row + f",{1.1 * a.real:.12e},{1.1 * a.imag:.12e}" for row, a in zip(rows, A[:, 1])]
    path = tmp_path / "twice.csv"
    path.write_text("\n".join(head + rows) + "\n")
    assert_refused(tmp_path, [path], "re(2:+3/1:+3)", "appears twice", "column 8")


def test_a_roving_sensor_test_gives_each_channel_the_hits_that_measured_it(tmp_path):
    # the hammer fixed at DOF 1, a reference sensor there throughout and a second sensor roving over
    # DOFs 2 and 3 (two hits each): refused before ("other channels than the first hit")
    t = np.arange(N) / FS
    wn, zeta = 2 * np.pi * 10, 0.02
    wd = wn * np.sqrt(1 - zeta**2)
    impulse = np.exp(-zeta * wn * t) * np.sin(wd * t) / wd
    shape = {1: 1.0, 2: 0.6, 3: -0.4}                  # x_d = shape_d × impulse response per N s at DOF 1
    records, case = [], 0
    for roving in (2, 3):
        for scale in (0.8, 1.2):
            case += 1
            force = np.zeros(N)
            force[0] = scale * FS
            records.append(uff.dataset_58(func_type=1, data=force, abscissa_min=0, abscissa_inc=1 / FS, rsp_node=1,
                                          rsp_dir=3, ordinate=13, load_case=case))
            for node in (1, roving):
                records.append(uff.dataset_58(func_type=1, data=scale * shape[node] * impulse, abscissa_min=0,
                                              abscissa_inc=1 / FS, rsp_node=node, rsp_dir=3, ordinate=8, load_case=case))
    matrix = io.import_files([uff.write(tmp_path / "roving.uff", records)])
    assert list(matrix.out_dofs) == [1, 2, 3] and list(matrix.in_dofs) == [1]
    # every hit is the same impulse × its strength: each H1 is the DFT ratio of one hit (the force an
    # impulse at sample 0, untouched by the force window)
    single = np.fft.rfft(impulse) / FS
    for k, d in enumerate((1, 2, 3)):
        np.testing.assert_allclose(matrix.H[:, k, 0], shape[d] * single, rtol=1e-9, atol=1e-12 * abs(single).max())
    assert matrix.averages == 4


def test_an_inverse_frf_is_refused_as_such(tmp_path):
    # apparent mass (force over acceleration) said only "ordinate type 13 (force) is not displacement …"
    A = accelerance_column()
    dset = uff.dataset_58(func_type=4, data=1 / A[:, 0], abscissa_min=FREQ[0], abscissa_inc=0.25, rsp_node=1,
                          rsp_dir=3, ref_node=1, ref_dir=3, ordinate=13, denominator=12, binary=True)
    assert_refused(tmp_path, [uff.write(tmp_path / "mass.uff", [dset])], "an inverse FRF (force over acceleration",
                   "response over force")


@settings(max_examples=40, deadline=None)
@given(keys=st.lists(st.tuples(st.integers(1, 4), st.sampled_from([3, -3]), st.integers(1, 2)), min_size=1, max_size=6),
       quantity=st.sampled_from([None, "accelerance", "mobility", "receptance"]),
       first=st.sampled_from(["freq_hz", "freq", "frequency"]))
def test_csv_columns_read_back_or_a_repeat_is_refused(tmp_path_factory, keys, quantity, first):
    # any set of FRF columns: each distinct one comes back as a record with its values; a column
    # name given twice is refused; what the header leaves unsaid is marked for the importer's warning
    from recepfl.io.csvfile import read_csv

    rng = np.random.default_rng(len(keys))
    freq = np.arange(1, 6) * 0.5
    names, values = [], []
    for node, direction, ref in keys:
        tag = f"{node}:{direction:+d}/{ref}:+3"
        names += [f"re({tag})", f"im({tag})"]
        values += [rng.normal(size=freq.size), rng.normal(size=freq.size)]
    header = "# recepfl-csv 1\n" + (f"# quantity = {quantity}\n" if quantity else "")
    rows = "\n".join(",".join(f"{v:.17g}" for v in row) for row in np.column_stack([freq] + values))
    path = tmp_path_factory.mktemp("csv") / "p.csv"
    path.write_text(f"{header}{first},{','.join(names)}\n{rows}\n")
    if len(set(keys)) < len(keys):
        with pytest.raises(InputFileError, match="appears twice"):
            read_csv(path)
        return
    records = read_csv(path)
    assert [(r.rsp_node, r.rsp_dir, r.ref_node) for r in records] == keys
    for k, r in enumerate(records):
        np.testing.assert_array_equal(r.data, values[2 * k] + 1j * values[2 * k + 1])
        assert r.extra["quantity_assumed"] == (quantity is None)
        assert r.extra["abscissa_label"] == ("Hz" if first == "freq_hz" else "")


# ---------------------------------------------------------------------------------------------
# one export holding a test's FRFs and its time records (Simcenter Testlab, PAK: FRFs with throughput)
# ---------------------------------------------------------------------------------------------
def frf_and_hits(tmp_path):
    """The hits of :func:`hit_records` and, in the same file, the FRF H[1,1] a tool computed from them
    (the closed-form receptance of the oscillator, m/N)."""
    freq = np.arange(1, N // 2 + 1) * FS / N
    s = 2j * np.pi * freq
    wn, zeta = 2 * np.pi * 10, 0.02
    H = 1.0 / (s**2 + 2 * zeta * wn * s + wn**2)
    frf = uff.dataset_58(func_type=4, data=H, abscissa_min=freq[0], abscissa_inc=freq[1] - freq[0], rsp_node=1,
                         rsp_dir=3, ref_node=1, ref_dir=3, ordinate=8, denominator=13)
    return uff.write(tmp_path / "frf_and_hits.uff", [frf] + hit_records()), freq, H


def test_a_file_of_frfs_and_their_time_records_is_refused_naming_the_choice(tmp_path):
    # before: "H[1,1] is measured twice: …, set 1 … and … (H1 of 3 hit(s) at DOF 1)" — nothing says
    # what to do short of editing the export
    path, _, _ = frf_and_hits(tmp_path)
    line = assert_refused(tmp_path, [path], "H[1,1]", "set 1", "time records", "--records frf", "--records time")
    assert "measured twice" not in line


@pytest.mark.parametrize("kind", ["frf", "time"])
def test_records_chooses_the_frfs_or_the_time_records_of_such_a_file(tmp_path, kind):
    path, freq, H = frf_and_hits(tmp_path)
    result = run("import", path, "-o", tmp_path / "frf.h5", "--records", kind, "--json")
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout)
    left_out = [w for w in summary["warnings"] if w.startswith(f"--records {kind}:")]
    assert len(left_out) == 1 and ("6 time record(s)" if kind == "frf" else "1 FRF record(s)") in left_out[0]
    matrix = io.import_files([path], io.ImportOptions(records=kind))
    if kind == "frf":
        assert matrix.averages == 1 and np.allclose(matrix.H[:, 0, 0], H[-matrix.H.shape[0]:], rtol=1e-6)
    else:
        alone = io.import_files([uff.write(tmp_path / "hits.uff", hit_records())])
        assert matrix.averages == 3 and np.array_equal(matrix.H, alone.H)


# ---------------------------------------------------------------------------------------------
# fit's automatic band on a free-free test exported as receptance or mobility
# ---------------------------------------------------------------------------------------------
def free_free_test(quantity, seed=1):
    """A free-free beam's FRF on 1 Hz lines as the real one of ../shared/real_frf (rigid-body mass line of
    2 kg, a first mode at 51.5 Hz with ζ = 0.025 % between lines, weaker than the next two, accelerometer
    noise), exported as ``quantity`` (8 receptance, 11 mobility, 12 accelerance)."""
    f = np.arange(1.0, 1001.0)
    s = 2j * np.pi * f
    H = 1 / (2.0 * s**2)
    for fn, zeta, r in [(51.5, 0.00025, 0.2), (142.2, 0.0003, 1.0), (278.7, 0.0002, 1.0)]:
        wn = 2 * np.pi * fn
        H = H + r / (s**2 + 2 * zeta * wn * s + wn**2)
    rng = np.random.default_rng(seed)
    A = s**2 * H + 0.08 * (rng.standard_normal(f.size) + 1j * rng.standard_normal(f.size))
    data = {8: A / s**2, 11: A / s, 12: A}[quantity]
    return [uff.dataset_58(func_type=4, data=data, abscissa_min=1.0, abscissa_inc=1.0, rsp_node=1, rsp_dir=3, ref_node=1,
                           ref_dir=3, ordinate=quantity, denominator=13)]


@pytest.mark.parametrize("quantity", [8, 11, 12])
def test_the_automatic_band_keeps_the_first_mode_of_a_free_free_receptance(tmp_path, quantity):
    # before: exported as receptance (or mobility), the rising 1/ω² of the rigid-body modes set the
    # level the first mode had to stand 20 dB above, and its top was read off a 3-line smoothing that
    # lowers a mode narrower than a line by up to 10 dB: the band began at 71 Hz and the 51.5 Hz mode
    # was left out with exit 0 (the real free beam as receptance: five of its six modes, three
    # "negative modal masses")
    path = uff.write(tmp_path / "beam.uff", free_free_test(quantity))
    assert run("import", path, "-o", tmp_path / "frf.h5").exit_code == 0
    result = run("fit", tmp_path / "frf.h5", "-o", tmp_path / "modal.h5", "--json", "--max-error", "1")
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout)
    assert summary["band"][0] == 26.0 and "first resonance (52 Hz)" in summary["band_note"], summary["band_note"]


def test_a_resonance_the_fit_left_out_is_warned_of(tmp_path):
    # before: the free-free test's first mode (51.5 Hz, between two 1 Hz lines) stood 20 dB above the lines
    # below it, the automatic band began at half of it, and the fit kept two modes with a fit error of
    # 0.025, controller data and not a word (the real hammer hits of shared/real_frf: their clear
    # resonances at 851 and 4470 Hz, antiresonance beside each, coherence 1.00, left out likewise)
    path = uff.write(tmp_path / "beam.uff", free_free_test(12))
    assert run("import", path, "-o", tmp_path / "frf.h5").exit_code == 0
    result = run("fit", tmp_path / "frf.h5", "-o", tmp_path / "modal.h5", "--json")
    assert result.exit_code == 0, result.output
    missed = [w for w in json.loads(result.stdout)["warnings"] if w.startswith("no fitted mode at the resonance")]
    assert len(missed) == 1 and "at 52 Hz" in missed[0] and "--near" in missed[0], missed
    result = run("fit", tmp_path / "frf.h5", "-o", tmp_path / "modal.h5", "--json", "--near", "51.5,142.2,278.7")
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout)
    assert not any("no fitted mode" in w for w in summary["warnings"])
    assert np.allclose([m["fn"] for m in summary["modes"]], [51.5, 142.2, 278.7], rtol=1e-4)


@pytest.mark.parametrize("header", ["freq_hz,mag_db", "freq_hz,magnitude,phase_deg", "freq_hz,abs(1:+3/1:+3)"])
def test_a_csv_of_magnitudes_is_refused_as_such(tmp_path, header):
    # a published "measured FRF" CSV (a plot digitised: freq_hz,mag_db, its axis not even increasing)
    # was refused as "column 'mag_db' is not re(NODE:DIR/NODE:DIR), im(...) or coh(...)": a riddle
    rows = ["4.75561,32.83471", "520.533,56.95639", "520.533,67.08209", "542.91755,71.85242", "540.11948,62.49177"]
    width = header.count(",")
    path = tmp_path / "digitised.csv"
    path.write_text("\n".join([header] + [",".join([r] + ["0.5"] * (width - 1)) for r in rows]) + "\n")
    assert_refused(tmp_path, [path], header.split(",")[1], "magnitude or phase", "not a complex FRF", "re(", "im(")


def test_a_heavily_damped_mode_is_named_with_the_near_that_takes_it(tmp_path):
    # before: a structure of ζ = 30 % (elastomer mounts, a foam) got "no mode in the band (… 0 < ζ ≤ 0.2):
    # check the band (--band FMIN FMAX), raise --max-order or use --near" — neither band nor order helps
    f = np.arange(1.0, 401.0)
    s = 2j * np.pi * f
    wn = 2 * np.pi * 60
    rng = np.random.default_rng(3)
    A = s**2 / (s**2 + 2 * 0.3 * wn * s + wn**2) * (1 + 0.005 * (rng.standard_normal(f.size)
                                                                + 1j * rng.standard_normal(f.size)))
    path = uff.write(tmp_path / "mount.uff", [uff.dataset_58(func_type=4, data=A, abscissa_min=1.0, abscissa_inc=1.0,
                                                            rsp_node=1, rsp_dir=3, ref_node=1, ref_dir=3, ordinate=12,
                                                            denominator=13)])
    assert run("import", path, "-o", tmp_path / "frf.h5").exit_code == 0
    line = assert_refused(tmp_path, [tmp_path / "frf.h5"], "damped above 20%", "60.03 Hz (ζ 30%)", "--near 60.03",
                          command="fit")
    assert "raise --max-order" not in line
    result = run("fit", tmp_path / "frf.h5", "-o", tmp_path / "modal.h5", "--json", "--near", "60.03")
    assert result.exit_code == 0, result.output
    (mode,) = json.loads(result.stdout)["modes"]
    assert abs(mode["fn"] - 60) < 0.1 and abs(mode["zeta"] - 0.3) < 0.01, mode


def test_reciprocity_that_fills_nothing_says_so(tmp_path):
    # the real roving-hammer beam (1 output × 3 inputs) imported with --reciprocity came out 1×3 as without
    # it, not a word: the square matrix also needs H22, H23, H33, which no reciprocity gives
    column = uff.write(tmp_path / "column.uff", frf_sets(accelerance_column()))
    result = run("import", column, "-o", tmp_path / "frf.h5", "--reciprocity", "--json")
    assert result.exit_code == 0, result.output
    said = [w for w in json.loads(result.stdout)["warnings"] if w.startswith("--reciprocity filled nothing")]
    assert len(said) == 1 and "H[2,2], H[2,3], H[3,3]" in said[0] and "outputs [1, 2, 3], inputs [1]" in said[0], said
    # a 2-DOF test with one transfer measured each way round but H[1,2] only: completed, no warning
    sets = frf_sets(accelerance_column(dofs=(1, 2)), dofs=(1, 2)) + frf_sets(accelerance_column(dofs=(2,), column=2),
                                                                          dofs=(2,), column=2)
    matrix = io.import_files([uff.write(tmp_path / "two.uff", sets)], io.ImportOptions(reciprocity=True))
    assert matrix.H.shape[1:] == (2, 2) and not any("--reciprocity" in w for w in matrix.warnings)


def test_every_negative_modal_mass_of_a_mirror_point_is_named(tmp_path):
    # the real free beam of shared/real_frf: its "driving point" H1,1 has the antisymmetric modes 2, 4, 6
    # negative (sdypy-EMA's modal constants likewise: the hammer at the sensor's mirror point), but the
    # warning named 142.2 Hz alone — the 460 and 958 Hz modes were "not seen" by their receptance peak
    # height, ∝ 1/(ζ ω²), 2 % of the first mode's at most
    fn = np.array([51.5, 142.2, 278.7, 460.4, 687.2, 958.5])
    f = np.arange(1.0, 1001.0)
    s = 2j * np.pi * f
    wn = 2 * np.pi * fn
    sign = np.array([1, -1, 1, -1, 1, -1])       # φ(x) φ(L − x) of a free beam's modes at mirror points
    H = np.sum(sign / (s[:, None] ** 2 + 2 * 0.003 * wn * s[:, None] + wn**2), axis=1)
    path = uff.write(tmp_path / "mirror.uff", [uff.dataset_58(func_type=4, data=s**2 * H, abscissa_min=1.0,
                                                             abscissa_inc=1.0, rsp_node=1, rsp_dir=3, ref_node=1,
                                                             ref_dir=3, ordinate=12, denominator=13)])
    assert run("import", path, "-o", tmp_path / "frf.h5").exit_code == 0
    result = run("fit", tmp_path / "frf.h5", "-o", tmp_path / "modal.h5", "--json")
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout)
    assert np.allclose([m["fn"] for m in summary["modes"]], fn, rtol=1e-4), summary["modes"]
    (negative,) = [w for w in summary["warnings"] if w.startswith("negative modal mass")]
    assert "at H1,1 at 142.2, 460.4, 958.5 Hz:" in negative, negative
    assert summary["controller_ready"] is False


def test_an_frf_given_twice_is_refused_saying_what_to_do(tmp_path):
    # an export holding the H1 and the H2 of one test (two FRF records of one response and reference)
    # said "H[2,1] is measured twice: … and …", and stopped there
    sets = frf_sets(accelerance_column())
    second = dict(sets[1], data=sets[1]["data"] * 1.02, id1="H2")
    line = assert_refused(tmp_path, [uff.write(tmp_path / "h1h2.uff", sets + [second])], "H[2,1] is measured twice",
                          "set 2", "set 4", "leave one out", "--dof-map")
    assert line.count("error:") == 1
