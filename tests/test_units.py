"""The unit table (recepfl.units) and its use by ``recepfl import`` (issue 9, point 5).

References: the SI definitions (NIST SP 811: 1 in = 0.0254 m, 1 ft = 0.3048 m, 1 lbf =
4.4482216152605 N, g_n = 9.80665 m/s²), against which every label is checked; the FRFs are
the closed-form single-DOF oscillator of test_io.
"""

from __future__ import annotations

import numpy as np
import pytest

from recepfl import io, store, uff, units
from recepfl.errors import DataError

from test_io import assert_cli_error, imported, pyuff_frf_set, sdof_frf, write_pyuff

IN, FT, LBF, G = 0.0254, 0.3048, 4.4482216152605, 9.80665


@pytest.mark.parametrize("label, quantity, factor", [
    ("m", "displacement", 1.0), ("mm", "displacement", 1e-3), ("µm", "displacement", 1e-6),
    ("um", "displacement", 1e-6), ("in", "displacement", IN), ("mm/s", "velocity", 1e-3),
    ("in/s", "velocity", IN), ("ips", "velocity", IN), ("m/s2", "acceleration", 1.0),
    ("m/s^2", "acceleration", 1.0), ("m/s²", "acceleration", 1.0), ("M/S**2", "acceleration", 1.0),
    ("m/s/s", "acceleration", 1.0), ("ms-2", "acceleration", 1.0), ("m·s-2", "acceleration", 1.0),
    ("m.s^-2", "acceleration", 1.0), ("cm/s²", "acceleration", 1e-2), ("mm/s^2", "acceleration", 1e-3),
    ("in/s^2", "acceleration", IN), ("in/sec^2", "acceleration", IN), ("ft/s2", "acceleration", FT),
    ("g", "acceleration", G), ("G", "acceleration", G), ("N", "force", 1.0), ("kN", "force", 1e3),
    ("lbf", "force", LBF), ("V", "voltage", 1.0), ("mV", "voltage", 1e-3),
])
def test_table_factors(label, quantity, factor):
    unit = units.lookup(label)
    assert unit is not None and unit.quantity == quantity
    assert unit.factor == pytest.approx(factor, rel=1e-15)


@pytest.mark.parametrize("label, response, force", [
    ("g/N", G, 1.0), ("in/s^2/lbf", IN, LBF), ("(m/s2)/N", 1.0, 1.0), ("mm/s/kN", 1e-3, 1e3),
    ("m/N", 1.0, 1.0), ("cm/s2/N", 1e-2, 1.0), ("m/s/s/lbf", 1.0, LBF),
])
def test_ratio_converts_both_halves(label, response, force):
    ratio = units.parse_ratio(label)
    assert ratio is not None and ratio.force is not None
    assert ratio.response.factor / ratio.force.factor == pytest.approx(response / force, rel=1e-15)


def _accelerance_file(tmp_path, scale, num_label, den_label="", name="a.uff"):
    df = 0.5
    freq = df * np.arange(1, 101)
    A, H = sdof_frf(freq, 12)
    dset = pyuff_frf_set(A * scale, df, 1, 3, 1, 3, 12, f0=df)
    dset["ordinate_axis_units_lab"] = num_label
    dset["orddenom_axis_units_lab"] = den_label
    return write_pyuff(tmp_path / name, [dset]), H


@pytest.mark.parametrize("num, den, scale", [
    ("cm/s2", "N", 100.0), ("in/s^2", "lbf", LBF / IN), ("m/s/s", "N", 1.0), ("ms-2", "kN", 1e3),
    ("g", "N", 1 / G), ("mm/s^2/N", "", 1e3),
])
def test_import_converts_odd_units(tmp_path, num, den, scale):
    path, H = _accelerance_file(tmp_path, scale, num, den)
    stored, _ = imported(tmp_path, path)
    np.testing.assert_allclose(stored["frf/H"][:, 0, 0], H, rtol=1e-9)


def test_volt_force_needs_a_sensitivity(tmp_path):
    # a hammer of 225.5 N/V recorded in mV: 1 mV is 0.2255 N, so A per mV = 0.2255 × A per N
    path, H = _accelerance_file(tmp_path, 0.2255, "m/s2", "mV")
    assert_cli_error(tmp_path, [path], "'mV'", "--force-sensitivity")
    stored, _ = imported(tmp_path, path, "--force-sensitivity", "225.5")
    np.testing.assert_allclose(stored["frf/H"][:, 0, 0], H, rtol=1e-9)


def test_volt_response_needs_a_sensitivity(tmp_path):
    path, H = _accelerance_file(tmp_path, 0.1, "V", "N")          # 0.1 V per m/s²
    assert_cli_error(tmp_path, [path], "'V'", "--response-sensitivity")
    stored, _ = imported(tmp_path, path, "--response-sensitivity", "10")
    np.testing.assert_allclose(stored["frf/H"][:, 0, 0], H, rtol=1e-9)


def test_unit_of_the_wrong_quantity_is_refused(tmp_path):
    path, _ = _accelerance_file(tmp_path, 1.0, "lbf", "N")
    assert_cli_error(tmp_path, [path], "force unit", "--units")


def test_units_option_replaces_the_label_and_is_checked(tmp_path):
    path, H = _accelerance_file(tmp_path, 1 / G, "furlongs", "N")
    stored, _ = imported(tmp_path, path, "--units", "g/N")
    np.testing.assert_allclose(stored["frf/H"][:, 0, 0], H, rtol=1e-9)
    out = tmp_path / "x.h5"
    from test_io import run

    code, text = run("import", path, "-o", out, "--units", "parsecs")
    assert code == 2 and "--units" in text and not out.exists()


def test_flip_force_inverts_frf_and_time_records(tmp_path):
    path, H = _accelerance_file(tmp_path, -1.0, "m/s2", "N")
    stored, _ = imported(tmp_path, path, "--flip-force")
    np.testing.assert_allclose(stored["frf/H"][:, 0, 0], H, rtol=1e-9)
    stored, _ = imported(tmp_path, path, "--flip-force-at", "1", name="b.h5")
    np.testing.assert_allclose(stored["frf/H"][:, 0, 0], H, rtol=1e-9)
    stored, _ = imported(tmp_path, path, "--flip-force-at", "2", name="c.h5")
    np.testing.assert_allclose(stored["frf/H"][:, 0, 0], -H, rtol=1e-9)
    fs, N = 256.0, 1024
    t = np.arange(N) / fs
    force = np.where(t < 0.01, 50 * np.sin(np.pi * t / 0.01), 0.0)
    resp = np.exp(-3 * t) * np.sin(2 * np.pi * 12 * t)
    sets = [uff.dataset_58(func_type=1, data=force, abscissa_min=0, abscissa_inc=1 / fs, rsp_node=1, rsp_dir=3,
                           ordinate=13),
            uff.dataset_58(func_type=1, data=resp, abscissa_min=0, abscissa_inc=1 / fs, rsp_node=1, rsp_dir=3,
                           ordinate=12)]
    hits = uff.write(tmp_path / "hits.uff", sets)
    plain = io.import_files([hits])
    flipped = io.import_files([hits], io.ImportOptions(flip_force=True))
    np.testing.assert_allclose(flipped.H, -plain.H, rtol=1e-12)


def test_time_force_channel_in_volts(tmp_path):
    fs, N = 256.0, 1024
    t = np.arange(N) / fs
    force = np.where(t < 0.01, 50 * np.sin(np.pi * t / 0.01), 0.0)
    resp = np.exp(-3 * t) * np.sin(2 * np.pi * 12 * t)
    volts = uff.dataset_58(func_type=1, data=force / 200.0, abscissa_min=0, abscissa_inc=1 / fs, rsp_node=1,
                           rsp_dir=3, ordinate=13)
    volts["ordinate_axis_units_lab"] = "V"
    sets = [volts, uff.dataset_58(func_type=1, data=resp, abscissa_min=0, abscissa_inc=1 / fs, rsp_node=1,
                                  rsp_dir=3, ordinate=12)]
    path = uff.write(tmp_path / "v.uff", sets)
    with pytest.raises(DataError, match="--force-sensitivity"):
        io.import_files([path])
    newtons = io.import_files([uff.write(tmp_path / "n.uff", [dict(volts, data=force, ordinate_axis_units_lab="N"),
                                                               sets[1]])])
    converted = io.import_files([path], io.ImportOptions(force_sensitivity=200.0))
    np.testing.assert_allclose(converted.H, newtons.H, rtol=1e-9)


@pytest.mark.parametrize("label, factor", [
    ("Hz", 1.0), ("", 1.0), ("NONE", 1.0), ("kHz", 1e3), ("rad/s", 1 / (2 * np.pi)), ("RPM", 1 / 60), ("cpm", 1 / 60),
])
def test_frequency_axis_label_is_converted_to_hz(tmp_path, label, factor):
    # the same oscillator written on an abscissa in `label`: after import its resonance is where it
    # was in Hz (read as Hz, rad/s put every mode 2π too high, kHz 1000× too low)
    df = 0.5
    freq = df * np.arange(1, 101)
    A, H = sdof_frf(freq, 12)
    dset = pyuff_frf_set(A, df / factor, 1, 3, 1, 3, 12, f0=df / factor)
    dset["abscissa_axis_units_lab"] = label
    path = write_pyuff(tmp_path / "a.uff", [dset])
    stored, _ = imported(tmp_path, path)
    # the abscissa is written with 6-7 significant digits (UFF record 8), hence rtol 1e-6 / 1e-5
    np.testing.assert_allclose(stored["frf/freq"], freq, rtol=1e-6)
    np.testing.assert_allclose(stored["frf/H"][:, 0, 0], H, rtol=1e-5)


@pytest.mark.parametrize("label, needle", [("s", "time unit"), ("furlongs", "not known")])
def test_frequency_axis_label_that_is_not_a_frequency_is_refused(tmp_path, label, needle):
    freq = 0.5 * np.arange(1, 101)
    dset = pyuff_frf_set(sdof_frf(freq, 12)[0], 0.5, 1, 3, 1, 3, 12, f0=0.5)
    dset["abscissa_axis_units_lab"] = label
    assert_cli_error(tmp_path, [write_pyuff(tmp_path / "a.uff", [dset])], repr(label), needle)


def test_axis_factor_of_time_records():
    assert units.axis_factor("ms", True, "x") == 1e-3 and units.axis_factor("s", True, "x") == 1.0
    with pytest.raises(DataError, match="frequency unit"):
        units.axis_factor("Hz", True, "x")


def _unlabelled_file(tmp_path, scale, system=None, exponents=(0, 0, 0, 0)):
    """An SDOF accelerance record with no unit label, written as `scale` × SI, with an optional
    dataset 164 (code, description, length factor, force factor) in the UFF convention
    (SI = file value / factor^exponent)."""
    import pyuff

    df = 0.5
    freq = df * np.arange(1, 101)
    A, H = sdof_frf(freq, 12)
    dset = pyuff_frf_set(A * scale, df, 1, 3, 1, 3, 12, f0=df)
    for key, value in zip(("ordinate_len_unit_exp", "ordinate_force_unit_exp", "orddenom_len_unit_exp",
                           "orddenom_force_unit_exp"), exponents):
        dset[key] = value
    sets = [dset]
    if system is not None:
        code, description, length, force = system
        sets.insert(0, pyuff.prepare_164(units_code=code, units_description=description, temp_mode=1, length=length,
                                         force=force, temp=1.0, temp_offset=273.15))
    return write_pyuff(tmp_path / "a.uff", sets), H


@pytest.mark.parametrize("system, exponents, scale", [
    ((9, "mm, newton", 1000.0, 1.0), (1, 0, 0, 1), 1000.0),          # (mm/s²)/N
    ((5, "mm, millinewton", 1000.0, 1000.0), (1, 0, 0, 1), 1.0),       # (mm/s²)/mN = (m/s²)/N
    ((7, "inch, pound-force", 1 / IN, 1 / LBF), (1, 0, 0, 1), LBF / IN),   # (in/s²)/lbf
    ((9, "mm, newton", 1000.0, 1.0), (1, -1, 0, 0), 1000.0),         # the whole ratio on the ordinate
])
def test_unlabelled_records_in_a_dataset_164_system_are_converted(tmp_path, system, exponents, scale):
    path, H = _unlabelled_file(tmp_path, scale, system, exponents)
    from test_io import run

    code, text = run("import", path, "-o", tmp_path / "frf.h5")
    assert code == 0 and "dataset 164" in text and "warning" in text, text
    np.testing.assert_allclose(store.read(tmp_path / "frf.h5", "frf")["frf/H"][:, 0, 0], H, rtol=1e-9)


def test_unlabelled_records_without_exponents_in_a_non_si_system_are_refused(tmp_path):
    path, _ = _unlabelled_file(tmp_path, 1000.0, (9, "mm, newton", 1000.0, 1.0))
    assert_cli_error(tmp_path, [path], "dataset 164", "not SI", "--units")


def test_unlabelled_records_are_si_with_a_warning_unless_the_file_says_si(tmp_path):
    from test_io import run

    path, H = _unlabelled_file(tmp_path, 1.0)
    code, text = run("import", path, "-o", tmp_path / "frf.h5")
    assert code == 0 and "no unit label" in text and "taken as SI" in text, text
    np.testing.assert_allclose(store.read(tmp_path / "frf.h5", "frf")["frf/H"][:, 0, 0], H, rtol=1e-9)
    path, H = _unlabelled_file(tmp_path, 1.0, (1, "SI", 1.0, 1.0))
    code, text = run("import", path, "-o", tmp_path / "b.h5")
    # pyuff's prepare_58 leaves the abscissa unlabelled: that warning alone remains
    assert code == 0 and [line for line in text.splitlines() if line.startswith("warning")
                          and "no abscissa unit label" not in line] == [], text


def test_csv_units_header_line(tmp_path):
    from test_io import run

    freq = 0.5 * np.arange(1, 101)
    A, H = sdof_frf(freq, 12)
    rows = "\n".join(f"{f:.12e},{a.real:.12e},{a.imag:.12e}" for f, a in zip(freq, A / G))
    path = tmp_path / "g.csv"
    path.write_text(f"# recepfl-csv 1\n# quantity = accelerance\n# units = g/N\nfreq_hz,re(1:+3/1:+3),im(1:+3/1:+3)\n{rows}\n")
    code, text = run("import", path, "-o", tmp_path / "frf.h5")
    assert code == 0 and "warning" not in text, text
    np.testing.assert_allclose(store.read(tmp_path / "frf.h5", "frf")["frf/H"][:, 0, 0], H, rtol=1e-9)


@pytest.mark.parametrize("ordinate, label, scale", [(0, "g/N", 1 / G), (1, "mm/s^2/N", 1e3), (0, "m/s2/N", 1.0)])
def test_unknown_ordinate_type_takes_the_quantity_from_the_label(tmp_path, ordinate, label, scale):
    from test_io import run

    path, H = _accelerance_file(tmp_path, scale, label)
    import pyuff

    dset = pyuff.UFF(str(path)).read_sets(0)
    dset["ordinate_spec_data_type"] = ordinate
    write_pyuff(path, [dset])
    code, text = run("import", path, "-o", tmp_path / "frf.h5")
    assert code == 0 and "taken as acceleration from the unit label" in text, text
    np.testing.assert_allclose(store.read(tmp_path / "frf.h5", "frf")["frf/H"][:, 0, 0], H, rtol=1e-9)


def test_unknown_ordinate_type_without_a_label_is_refused(tmp_path):
    path, _ = _accelerance_file(tmp_path, 1.0, "")
    import pyuff

    dset = pyuff.UFF(str(path)).read_sets(0)
    dset["ordinate_spec_data_type"] = 0
    write_pyuff(path, [dset])
    assert_cli_error(tmp_path, [path], "ordinate type 0", "--units")
