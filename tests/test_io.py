"""recepfl.io and recepfl.uff: UFF58/CSV import, H1, DOF map, reciprocity, bad input, real files."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner

from recepfl import io, store, uff
from recepfl.cli import main
from recepfl.errors import DataError, InputFileError
from recepfl.rig import receptance_mck

from conftest import PIPELINES, REAL_UFF, SAMPLE_DATA

RIG_TOML = PIPELINES / "gap_rig.toml"


# ---------------------------------------------------------------------------------------------
# helpers
# ---------------------------------------------------------------------------------------------
def run(*args):
    result = CliRunner().invoke(main, [str(a) for a in args])
    return result.exit_code, result.output


def assert_cli_error(tmp_path, args, *needles):
    """Exit 1, one line ``error: …`` naming what it should, no output file."""
    out = tmp_path / "out.h5"
    code, text = run("import", *args, "-o", out)
    lines = [line for line in text.splitlines() if line.startswith("error:")]
    assert code == 1, text
    assert len(lines) == 1, text
    assert "Traceback" not in text
    for needle in needles:
        assert needle in lines[0], (needle, lines[0])
    assert not out.exists()
    assert not list(tmp_path.glob(".out.h5*"))
    return lines[0]


def sdof_frf(freq, ordinate, m=2.0, k=8.0e4, c=12.0):
    """Independent model: a single-DOF oscillator, H = 1/(k − mω² + icω) (closed form)."""
    omega = 2 * np.pi * freq
    H = 1.0 / (k - m * omega ** 2 + 1j * c * omega)
    if ordinate == 8:
        return H, H
    if ordinate == 11:
        return 1j * omega * H, H
    return -(omega ** 2) * H, H


def pyuff_frf_set(data, df, rsp_node, rsp_dir, ref_node, ref_dir, ordinate, binary=0, f0=0.0):
    """A dataset 58 dictionary made with pyuff's own prepare_58 (not recepfl's writer)."""
    import pyuff

    x = f0 + df * np.arange(len(data))
    return pyuff.prepare_58(binary=binary, func_type=4, rsp_node=rsp_node, rsp_dir=rsp_dir, ref_node=ref_node,
                            ref_dir=ref_dir, ordinate_spec_data_type=ordinate, orddenom_spec_data_type=13,
                            abscissa_spec_data_type=18, abscissa_spacing=1, abscissa_min=f0, abscissa_inc=df,
                            data=np.asarray(data, complex), x=x, id1="independent model")


def write_pyuff(path, sets):
    import pyuff

    # mode "add" on a fresh file: pyuff's "overwrite" reopens the file "wb" for binary data and
    # so truncates what it wrote before (pyuff 2.5)
    if path.exists():
        path.unlink()
    pyuff.UFF(str(path)).write_sets(sets, mode="add")
    return path


def band_mask(freq, H_exact, fmin=2.0, fmax=40.0, halfwidth=0.5):
    """(F, n, m) bool: fmin..fmax Hz, more than ``halfwidth`` Hz from every anti-resonance
    (local minimum of the exact |H_ij|)."""
    inside = (freq >= fmin) & (freq <= fmax)
    mask = np.broadcast_to(inside[:, None, None], H_exact.shape).copy()
    mag = np.abs(H_exact)
    for o in range(H_exact.shape[1]):
        for i in range(H_exact.shape[2]):
            a = mag[:, o, i]
            minima = np.flatnonzero((a[1:-1] < a[:-2]) & (a[1:-1] < a[2:])) + 1
            for k in minima:
                mask[np.abs(freq - freq[k]) < halfwidth, o, i] = False
    return mask


@pytest.fixture(scope="module")
def synth_dir(tmp_path_factory):
    folder = tmp_path_factory.mktemp("synth")
    code, text = run("synth", RIG_TOML, "-o", folder)
    assert code == 0, text
    return folder


def imported(tmp_path, *args, name="frf.h5"):
    out = tmp_path / name
    code, text = run("import", *args, "-o", out, "--json")
    assert code == 0, text
    summary = json.loads(text[text.index("{"):])
    return store.read(out, "frf"), summary


# ---------------------------------------------------------------------------------------------
# Must show: synth output → receptance within 2 % of the exact one, coherence > 0.95
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("source", ["time_bin.uff", "time_ascii.uff", "frf_bin.uff", "frf_ascii.uff", "frf.csv"])
def test_synth_output_imports_to_exact_receptance(rig, synth_dir, tmp_path, source):
    sigma_w = json.loads((synth_dir / "synth.json").read_text())["window_decay"]
    args = [synth_dir / source]
    if source.startswith("time"):
        args += ["--exp-window", sigma_w]     # the same window as synth's own FRF files
    data, summary = imported(tmp_path, *args)
    freq, H, coherence = data["frf/freq"], data["frf/H"], data["frf/coherence"]
    assert data.group_attrs("frf")["window_decay"] == pytest.approx(sigma_w, rel=1e-9)
    assert json.loads(data.group_attrs("frf")["window"])["type"] == "exponential"
    assert list(data["frf/out_dofs"]) == [1, 2, 3] and list(data["frf/in_dofs"]) == [1, 2, 3]
    assert freq[0] > 0                                       # 0 Hz line dropped
    # reference: the exact receptance of the linear rig, of the windowed record. The window
    # e^{-σ_w t} on force and acceleration gives exactly A(s) = s² H(s) at s = σ_w + iω; import
    # converts with iω (H = −A/ω², frf.h5 quantity_measured = accelerance), so what is stored is
    # (s/iω)² H(s) — the factor the fit divides out (|factor| − 1 < 6e-5 over 2–40 Hz)
    s = sigma_w + 2j * np.pi * freq
    H_exact = (s / (2j * np.pi * freq))[:, None, None] ** 2 * receptance_mck(rig.M, rig.C, rig.K, s)
    assert data.group_attrs("frf")["quantity_measured"] == "accelerance"
    mask = band_mask(freq, H_exact)
    rel = np.abs(np.abs(H) - np.abs(H_exact)) / np.abs(H_exact)
    assert rel[mask].max() < 0.02
    assert coherence[mask].min() > 0.95
    assert summary["averages"] == (5 if source.startswith("time") else 1)


def test_synth_time_import_without_window_is_close_to_rig_receptance(rig, synth_dir, tmp_path):
    """No exponential window: H1 against rig.receptance() itself. The 32 s records have decayed
    to 7e-4 of their start, the leakage and noise left are below 3 % (below 2 % on the
    direct FRFs), and no 'not decayed' warning is given."""
    data, summary = imported(tmp_path, synth_dir / "time_bin.uff")
    freq, H = data["frf/freq"], data["frf/H"]
    H_exact = rig.receptance(freq)
    mask = band_mask(freq, H_exact)
    rel = np.abs(np.abs(H) - np.abs(H_exact)) / np.abs(H_exact)
    assert rel[mask].max() < 0.03
    for j in range(3):
        assert rel[:, j, j][mask[:, j, j]].max() < 0.02
    assert data["frf/coherence"][mask].min() > 0.95
    assert data.group_attrs("frf")["window_decay"] == 0.0
    assert not any("decayed" in w for w in summary["warnings"])


def test_ascii_binary_and_csv_of_synth_agree(synth_dir, tmp_path):
    a, _ = imported(tmp_path, synth_dir / "frf_ascii.uff", name="a.h5")
    b, _ = imported(tmp_path, synth_dir / "frf_bin.uff", name="b.h5")
    c, _ = imported(tmp_path, synth_dir / "frf.csv", name="c.h5")
    # ascii UFF carries 12 significant digits (E20.11), the CSV 13 (%.12e)
    np.testing.assert_allclose(a["frf/H"], b["frf/H"], rtol=1e-10)
    np.testing.assert_allclose(c["frf/H"], b["frf/H"], rtol=1e-11)
    np.testing.assert_allclose(a["frf/coherence"], b["frf/coherence"], rtol=1e-10)
    ta, _ = imported(tmp_path, synth_dir / "time_ascii.uff", name="ta.h5")
    tb, _ = imported(tmp_path, synth_dir / "time_bin.uff", name="tb.h5")
    # 12 digits per time sample; lines far below the peak lose a few more in the DFT sums
    np.testing.assert_allclose(ta["frf/H"], tb["frf/H"], rtol=1e-6, atol=1e-10 * np.abs(tb["frf/H"]).max())


def test_committed_sample_data_is_the_synth_output(synth_dir, tmp_path):
    """sample_data/ holds what `recepfl synth pipelines/gap_rig.toml` makes (fixed seed)."""
    committed, _ = imported(tmp_path, SAMPLE_DATA / "frf_bin.uff", name="committed.h5")
    fresh, _ = imported(tmp_path, synth_dir / "frf_bin.uff", name="fresh.h5")
    np.testing.assert_allclose(committed["frf/H"], fresh["frf/H"], rtol=1e-9)


# ---------------------------------------------------------------------------------------------
# Must show: an accelerance file written with pyuff from an independent model → −A/ω²
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("binary", [0, 1])
@pytest.mark.parametrize("ordinate", [12, 11, 8])
def test_independent_pyuff_file_converts_to_receptance(tmp_path, binary, ordinate):
    df = 0.05
    freq = df * np.arange(2001)                      # 0 … 100 Hz, with the 0 Hz line
    data, H = sdof_frf(freq, ordinate)
    path = write_pyuff(tmp_path / "sdof.uff", [pyuff_frf_set(data, df, 7, 3, 7, 3, ordinate, binary)])
    stored, summary = imported(tmp_path, path, "--dof-map", "7:3=1")
    expected_freq = freq[1:] if ordinate != 8 else freq   # 0 Hz dropped for A and Y only
    np.testing.assert_allclose(stored["frf/freq"], expected_freq, rtol=1e-12)
    keep = slice(1, None) if ordinate != 8 else slice(None)
    rel = np.abs(stored["frf/H"][:, 0, 0] - H[keep]) / np.abs(H[keep])
    assert rel.max() < 1e-6
    assert summary["quantity_measured"] == {12: "accelerance", 11: "mobility", 8: "receptance"}[ordinate]


def test_signed_directions_flip_the_sign(tmp_path):
    df = 0.25
    freq = df * np.arange(1, 201)
    A, H = sdof_frf(freq, 12)
    sets = [pyuff_frf_set(A, df, 1, 3, 1, 3, 12, f0=df),
            pyuff_frf_set(A, df, 2, -3, 1, 3, 12, f0=df),      # response Z−: sign flips
            pyuff_frf_set(A, df, 3, -3, 1, -3, 12, f0=df)]     # both Z−: sign stays
    path = write_pyuff(tmp_path / "signs.uff", sets)
    stored, _ = imported(tmp_path, path)
    Hs = stored["frf/H"][:, :, 0]
    np.testing.assert_allclose(Hs[:, 0], H, rtol=1e-9)
    np.testing.assert_allclose(Hs[:, 1], -H, rtol=1e-9)
    np.testing.assert_allclose(Hs[:, 2], H, rtol=1e-9)
    # a negative direction in the map flips it back
    stored, _ = imported(tmp_path, path, "--dof-map", "1:3=1,2:-3=2,3:3=3", name="m.h5")
    np.testing.assert_allclose(stored["frf/H"][:, 1, 0], H, rtol=1e-9)


# ---------------------------------------------------------------------------------------------
# Must show: recepfl-written UFF is read back by pyuff with the same values
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("binary", [False, True])
def test_recepfl_uff_read_back_by_pyuff(tmp_path, binary):
    import pyuff

    rng = np.random.default_rng(5)
    frf = rng.standard_normal(300) + 1j * rng.standard_normal(300)
    coh = rng.random(300)
    force = rng.standard_normal(512) * 10
    sets = [uff.dataset_58(func_type=4, data=frf, abscissa_min=0.5, abscissa_inc=0.5, rsp_node=2, rsp_dir=3,
                           ref_node=1, ref_dir=3, ordinate=12, denominator=13, binary=binary),
            uff.dataset_58(func_type=6, data=coh, abscissa_min=0.5, abscissa_inc=0.5, rsp_node=2, rsp_dir=3,
                           ref_node=1, ref_dir=3, ordinate=0, binary=binary),
            uff.dataset_58(func_type=1, data=force, abscissa_min=0.0, abscissa_inc=1 / 256, rsp_node=1,
                           rsp_dir=-3, ordinate=13, binary=binary, load_case=4)]
    path = uff.write(tmp_path / "w.uff", sets)
    back = pyuff.UFF(str(path)).read_sets()
    rtol = 0 if binary else 1e-10                     # ascii: E20.11
    np.testing.assert_allclose(back[0]["data"], frf, rtol=rtol, atol=0 if binary else 1e-10)
    np.testing.assert_allclose(back[1]["data"], coh, rtol=rtol, atol=0 if binary else 1e-10)
    np.testing.assert_allclose(back[2]["data"], force, rtol=rtol, atol=0 if binary else 1e-9)
    np.testing.assert_allclose(back[0]["x"], 0.5 + 0.5 * np.arange(300))
    assert [b["func_type"] for b in back] == [4, 6, 1]
    assert (back[0]["ordinate_spec_data_type"], back[0]["orddenom_spec_data_type"]) == (12, 13)
    assert back[2]["ordinate_spec_data_type"] == 13 and back[2]["rsp_dir"] == -3
    assert (back[0]["rsp_node"], back[0]["ref_node"]) == (2, 1)
    assert back[0]["abscissa_spec_data_type"] == 18 and back[2]["abscissa_spec_data_type"] == 17
    assert back[2]["load_case_id"] == 4


# ---------------------------------------------------------------------------------------------
# H1 estimate against scipy.signal (independent reference)
# ---------------------------------------------------------------------------------------------
def test_h1_and_coherence_match_scipy_csd():
    from scipy import signal

    rng = np.random.default_rng(2)
    hits, N = 4, 1024
    impulse = np.exp(-np.arange(N) / 40.0) * np.sin(np.arange(N) / 5.0)
    force = rng.standard_normal((hits, N))
    # circular convolution: H1 of a noise-free output is exactly DFT(impulse)
    clean = np.fft.irfft(np.fft.rfft(force) * np.fft.rfft(impulse), n=N)
    noisy = clean + 0.3 * rng.standard_normal(clean.shape)
    freq, H1, coh = io.h1_estimate(force, clean[:, None, :], dt=0.01, force_window_length=0)
    np.testing.assert_allclose(H1[:, 0], np.fft.rfft(impulse), rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(coh[:, 0], 1.0, atol=1e-9)
    freq, H1, coh = io.h1_estimate(force, noisy[:, None, :], dt=0.01, force_window_length=0)
    kw = dict(fs=100.0, window="boxcar", nperseg=N, noverlap=0, detrend=False)
    f_ref, Pff = signal.welch(force.ravel(), **kw)
    _, Pfx = signal.csd(force.ravel(), noisy.ravel(), **kw)
    _, coh_ref = signal.coherence(force.ravel(), noisy.ravel(), **kw)
    np.testing.assert_allclose(freq, f_ref)
    inner = slice(1, -1)      # welch's one-sided scaling differs at 0 Hz and Nyquist; the ratio does not
    np.testing.assert_allclose(H1[inner, 0], (Pfx / Pff)[inner], rtol=1e-9)
    np.testing.assert_allclose(coh[inner, 0], coh_ref[inner], rtol=1e-9)
    assert coh[inner, 0].mean() < 0.99


def test_exponential_window_gives_h_at_shifted_s():
    """An exponential window on force and response moves every pole by −σ_w: H(σ_w + iω)
    (closed form of a single-DOF oscillator, its impulse response sampled fine)."""
    m, k, c = 1.0, (2 * np.pi * 5) ** 2, 0.2
    fs, N, sigma = 400.0, 40000, 0.3
    t = np.arange(N) / fs
    wn = np.sqrt(k / m)
    zeta = c / (2 * np.sqrt(k * m))
    wd = wn * np.sqrt(1 - zeta ** 2)
    impulse = np.exp(-zeta * wn * t) * np.sin(wd * t) / (m * wd)       # displacement per unit impulse
    force = np.zeros(N)
    force[0] = fs                                                      # unit impulse
    freq, H1, _ = io.h1_estimate(force[None], impulse[None, None, :], 1 / fs, exp_window=sigma,
                                 force_window_length=0)
    s = sigma + 2j * np.pi * freq
    H_shifted = 1 / (m * s ** 2 + c * s + k)
    band = (freq > 1) & (freq < 20)
    # the sampled impulse response differs from the continuous one by O(dt): 1 % at most here
    assert np.max(np.abs(H1[band, 0] - H_shifted[band]) / np.abs(H_shifted[band])) < 0.01
    H_plain = 1 / (m * (2j * np.pi * freq) ** 2 + c * 2j * np.pi * freq + k)
    peak = np.argmin(np.abs(freq - 5))
    assert abs(H1[peak, 0]) < 0.5 * abs(H_plain[peak])     # the window really damps


def test_double_hit_and_overload_warnings(tmp_path):
    fs, N = 256.0, 2048
    t = np.arange(N) / fs
    pulse = lambda t0: np.where((t >= t0) & (t < t0 + 0.01), 50 * np.sin(np.pi * (t - t0) / 0.01), 0.0)  # noqa: E731
    response = np.exp(-2 * t) * np.sin(2 * np.pi * 10 * t) * (t > 0.1)
    clipped = np.clip(3 * response, -1.0, 1.0)
    records = []
    for k, (force, resp) in enumerate([(pulse(0.1) + pulse(0.6), response), (pulse(0.1), clipped)], start=1):
        records.append(uff.dataset_58(func_type=1, data=force, abscissa_min=0, abscissa_inc=1 / fs, rsp_node=1,
                                      rsp_dir=3, ordinate=13, load_case=k))
        records.append(uff.dataset_58(func_type=1, data=resp, abscissa_min=0, abscissa_inc=1 / fs, rsp_node=1,
                                      rsp_dir=3, ordinate=12, load_case=k))
    path = uff.write(tmp_path / "hits.uff", records)
    matrix = io.import_files([path])
    text = "\n".join(matrix.warnings)
    assert "double hit" in text and "t = 0.6" in text
    assert "overload" in text
    assert matrix.averages == 2


def test_responses_not_decayed_are_flagged(tmp_path):
    fs, N = 256.0, 1024
    t = np.arange(N) / fs
    force = np.where(t < 0.01, 20 * np.sin(np.pi * t / 0.01), 0.0)
    response = np.exp(-0.05 * t) * np.sin(2 * np.pi * 8 * t)
    path = uff.write(tmp_path / "leak.uff", [
        uff.dataset_58(func_type=1, data=force, abscissa_min=0, abscissa_inc=1 / fs, rsp_node=1, rsp_dir=3,
                       ordinate=13),
        uff.dataset_58(func_type=1, data=response, abscissa_min=0, abscissa_inc=1 / fs, rsp_node=1, rsp_dir=3,
                       ordinate=12)])
    assert any("not decayed" in w for w in io.import_files([path]).warnings)
    assert not any("not decayed" in w for w in io.import_files([path], io.ImportOptions(exp_window=2.0)).warnings)


# ---------------------------------------------------------------------------------------------
# assembly: merging, reciprocity, DOF map
# ---------------------------------------------------------------------------------------------
def rig_accelerance_sets(rig, pairs, df=0.25, nlines=200, binary=0):
    freq = df * np.arange(1, nlines + 1)
    A = -(2 * np.pi * freq)[:, None, None] ** 2 * rig.receptance(freq)
    return freq, [pyuff_frf_set(A[:, o - 1, i - 1], df, o, 3, i, 3, 12, binary, f0=df) for o, i in pairs]


def test_files_merge_into_one_matrix(rig, tmp_path):
    freq, first = rig_accelerance_sets(rig, [(1, 1), (2, 1), (3, 1)])
    _, rest = rig_accelerance_sets(rig, [(o, i) for i in (2, 3) for o in (1, 2, 3)], binary=1)
    a = write_pyuff(tmp_path / "col1.uff", first)
    b = write_pyuff(tmp_path / "col23.uff", rest)
    stored, summary = imported(tmp_path, a, b)
    np.testing.assert_allclose(stored["frf/H"], rig.receptance(freq), rtol=1e-9)
    assert summary["files"] == [str(a), str(b)]


def test_reciprocity_fills_missing_entries(rig, tmp_path):
    freq, sets = rig_accelerance_sets(rig, [(1, 1), (2, 1), (2, 2), (3, 1), (3, 2), (3, 3)])  # lower triangle
    path = write_pyuff(tmp_path / "partial.uff", sets)
    line = assert_cli_error(tmp_path, [path], str(path), "H[1,2]", "H[1,3]", "H[2,3]", "--reciprocity")
    assert "H[2,1]" not in line
    stored, summary = imported(tmp_path, path, "--reciprocity")
    H = rig.receptance(freq)
    np.testing.assert_allclose(stored["frf/H"], H, rtol=1e-9)   # the rig is reciprocal: H = Hᵀ
    assert sorted(map(tuple, summary["reciprocity_filled"])) == [(1, 2), (1, 3), (2, 3)]
    assert [1, 2] in json.loads(stored.group_attrs("frf")["reciprocity_filled"])


def test_one_column_with_reciprocity_stays_a_column(rig, tmp_path):
    freq, sets = rig_accelerance_sets(rig, [(1, 1), (2, 1), (3, 1)])
    path = write_pyuff(tmp_path / "column.uff", sets)
    stored, _ = imported(tmp_path, path, "--reciprocity")
    assert stored["frf/H"].shape == (freq.size, 3, 1)


def test_dof_map_and_unmapped_records(rig, tmp_path):
    df = 0.25
    freq = df * np.arange(1, 101)
    A = -(2 * np.pi * freq)[:, None, None] ** 2 * rig.receptance(freq)
    sets = [pyuff_frf_set(A[:, 0, 0], df, 101, 3, 101, 3, 12, f0=df),
            pyuff_frf_set(A[:, 1, 0], df, 102, 3, 101, 3, 12, f0=df),
            pyuff_frf_set(A[:, 1, 0], df, 999, 3, 101, 3, 12, f0=df)]
    path = write_pyuff(tmp_path / "nodes.uff", sets)
    assert_cli_error(tmp_path, [path, "--dof-map", "101:3=1,102:3=2"], str(path), "set 3", "node 999",
                     "--ignore-unmapped")
    stored, _ = imported(tmp_path, path, "--dof-map", "101:3=1,102:3=2", "--ignore-unmapped")
    np.testing.assert_allclose(stored["frf/H"][:, :, 0], rig.receptance(freq)[:, :2, 0], rtol=1e-9)
    assert list(stored["frf/out_dofs"]) == [1, 2]


def test_dof_map_parse():
    dmap = io.DofMap.parse("101:3=1, 102:-3=2,5:+1=3")
    assert dmap.lookup(101, 3) == (1, 1)
    assert dmap.lookup(101, -3) == (1, -1)
    assert dmap.lookup(102, 3) == (2, -1)
    assert dmap.lookup(102, -3) == (2, 1)
    assert dmap.lookup(5, 1) == (3, 1)
    assert dmap.lookup(7, 3) is None
    for bad in ["1:3", "a:3=1", "1:3=0", "1:3=1,1:-3=2"]:
        with pytest.raises(DataError):
            io.DofMap.parse(bad)


def test_resample_onto_a_common_axis(rig, tmp_path):
    _, coarse = rig_accelerance_sets(rig, [(1, 1)], df=0.5, nlines=80)
    _, fine = rig_accelerance_sets(rig, [(2, 1)], df=0.25, nlines=160)
    a = write_pyuff(tmp_path / "coarse.uff", coarse)
    b = write_pyuff(tmp_path / "fine.uff", fine)
    assert_cli_error(tmp_path, [a, b], "frequency axes differ", "--resample", str(a))
    stored, summary = imported(tmp_path, a, b, "--resample")
    freq = stored["frf/freq"]
    # onto the coarse axis (its lines are lines of the fine one: every value exact); the fine axis
    # would invent the coarse FRF's missing lines
    assert freq[1] - freq[0] == pytest.approx(0.5)
    H = rig.receptance(freq)
    np.testing.assert_allclose(stored["frf/H"][:, :, 0], H[:, :2, 0], rtol=1e-9)
    assert any("resampled onto the coarsest" in w and str(a) in w for w in summary["warnings"])


# ---------------------------------------------------------------------------------------------
# Must show: bad input → exit 1, one line `error: …` naming the file and the problem, no output
# ---------------------------------------------------------------------------------------------
@pytest.fixture()
def good_uff(rig, tmp_path):
    _, sets = rig_accelerance_sets(rig, [(1, 1), (2, 1)], nlines=64)
    return write_pyuff(tmp_path / "good.uff", sets)


def test_missing_file(tmp_path):
    missing = tmp_path / "nope.uff"
    assert_cli_error(tmp_path, [missing], str(missing), "no such file")


def test_non_uff_file(tmp_path):
    path = tmp_path / "notes.uff"
    path.write_text("this is not a universal file\n1 2 3\n")
    assert_cli_error(tmp_path, [path], str(path), "not a UFF file")
    binary = tmp_path / "image.uff"
    binary.write_bytes(bytes(range(256)) * 10)
    assert_cli_error(tmp_path, [binary], str(binary), "not a UFF file")


@pytest.mark.parametrize("cut", [40, 400, 1500])
def test_truncated_ascii_uff(good_uff, tmp_path, cut):
    data = good_uff.read_bytes()
    path = tmp_path / "cut.uff"
    path.write_bytes(data[:-cut])
    assert_cli_error(tmp_path, [path], str(path), "truncated")


def test_truncated_record_with_its_delimiter(good_uff, tmp_path):
    """Values missing but the closing -1 still there: the value count catches it."""
    text = good_uff.read_text().splitlines(True)
    # drop three data lines of the last set, keep its closing '    -1'
    path = tmp_path / "short.uff"
    path.write_text("".join(text[:-5] + text[-2:]))
    assert_cli_error(tmp_path, [path], str(path), "truncated record", "set 2")


def test_truncated_binary_uff(rig, tmp_path):
    _, sets = rig_accelerance_sets(rig, [(1, 1), (2, 1)], nlines=64, binary=1)
    good = write_pyuff(tmp_path / "bin.uff", sets)
    path = tmp_path / "cutbin.uff"
    path.write_bytes(good.read_bytes()[:-300])
    assert_cli_error(tmp_path, [path], str(path), "truncated")


def test_uff_without_frf_or_time_sets(tmp_path):
    import pyuff

    path = tmp_path / "spectrum.uff"
    autospectrum = uff.dataset_58(func_type=2, data=np.ones(10), abscissa_min=0.0, abscissa_inc=1.0, rsp_node=1,
                                  rsp_dir=3, ref_node=1, ref_dir=3, ordinate=12)
    write_pyuff(path, [autospectrum])
    assert_cli_error(tmp_path, [path], str(path), "no FRF or time sets", "auto spectrum")
    nodes = tmp_path / "nodes.uff"
    write_pyuff(nodes, [pyuff.prepare_15(node_nums=[1, 2], x=[0.0, 1.0], y=[0.0, 0.0], z=[0.0, 0.0])])
    assert_cli_error(tmp_path, [nodes], str(nodes), "no function data")


@pytest.mark.parametrize("bad", ["NaN", "Inf"])
def test_nan_or_inf_values(good_uff, tmp_path, bad):
    lines = good_uff.read_text().splitlines(True)
    k = 15                                      # a data line of the first set
    width = 20
    lines[k] = f"{bad:>{width}}" + lines[k][width:]
    path = tmp_path / f"{bad}.uff"
    path.write_text("".join(lines))
    assert_cli_error(tmp_path, [path], str(path), "NaN or Inf")


def test_implausible_magnitude_names_the_record(tmp_path):
    """A corrupt line of one FRF among several: refused by import_files (not only by the write),
    naming the file's set, the entry and the line's frequency."""
    freq = 0.5 * np.arange(1, 61)
    A, _ = sdof_frf(freq, 12)
    spiky = A.copy()
    spiky[30] *= 1e5
    path = write_pyuff(tmp_path / "spike.uff", [pyuff_frf_set(A, 0.5, 1, 3, 1, 3, 12, f0=0.5),
                                                 pyuff_frf_set(spiky, 0.5, 2, 3, 1, 3, 12, f0=0.5)])
    with pytest.raises(DataError, match=r"spike\.uff, set 2 .*implausible magnitude .* m/N of H\[2,1\] at 15\.5 Hz"):
        io.import_files([path])


def test_implausible_magnitude_is_a_limit_on_the_receptance(tmp_path):
    """The 1e100 limit is in m/N, on what frf.h5 stores: an accelerance below it whose receptance
    −A/ω² (lines under 0.16 Hz) reaches it is refused by the import itself."""
    freq = 0.01 * np.arange(1, 11)
    A, H = sdof_frf(freq, 12)
    scale = 1.2e105
    assert np.abs(A * scale).max() < 1e100 <= np.abs(H * scale).max()
    path = write_pyuff(tmp_path / "huge.uff", [pyuff_frf_set(A * scale, 0.01, 1, 3, 1, 3, 12, f0=0.01)])
    with pytest.raises(DataError, match=r"huge\.uff, set 1 .*implausible magnitude .* m/N of H\[1,1\] at 0\.01 Hz "
                                        r"\(no structure reaches 1e\+100 m/N"):
        io.import_files([path])


def test_provenance_is_the_sha256_of_the_bytes_read(tmp_path):
    """frf.h5 records the SHA-256 of the bytes import read and parsed (hashed from them, the file
    not read again): a file rewritten between import and write does not lend its digest."""
    import hashlib

    freq = 0.5 * np.arange(1, 61)
    path = write_pyuff(tmp_path / "a.uff", [pyuff_frf_set(sdof_frf(freq, 12)[0], 0.5, 1, 3, 1, 3, 12, f0=0.5)])
    read = hashlib.sha256(path.read_bytes()).hexdigest()
    matrix = io.import_files([path])
    assert matrix.input_sha256 == {str(path): read}
    path.write_bytes(path.read_bytes() + b"\n")
    out = store.write(tmp_path / "frf.h5", "frf", matrix.datasets(), group_attrs=matrix.group_attrs(),
                      inputs=[path], digests=matrix.input_sha256)
    assert json.loads(store.read(out, "frf").attrs["inputs"]) == [{"path": str(path), "sha256": read}]
    code, text = run("import", path, "-o", tmp_path / "cli.h5")
    assert code == 0, text
    recorded = json.loads(store.read(tmp_path / "cli.h5", "frf").attrs["inputs"])[0]["sha256"]
    assert recorded == hashlib.sha256(path.read_bytes()).hexdigest()


def test_huge_finite_values_are_not_taken_for_nan(tmp_path):
    """uff.read tests finiteness by one sum per record; a sum that overflows on finite values
    (1e308) is decided value by value: read, then refused as an implausible magnitude."""
    freq = 0.5 * np.arange(1, 17)
    path = write_pyuff(tmp_path / "huge.uff", [pyuff_frf_set((1 + 0.01 * freq) * (1e308 + 1e308j), 0.5, 1, 3, 1, 3, 8, f0=0.5)])
    records, _ = uff.read(path)
    with np.errstate(over="ignore"):
        assert np.all(np.isfinite(records[0].data)) and np.isinf(records[0].data.sum())
    np.testing.assert_array_equal(records[0].x, freq)
    with pytest.raises(DataError, match="implausible magnitude"):
        io.import_files([path])


def test_nan_in_csv(tmp_path):
    path = tmp_path / "bad.csv"
    path.write_text("# recepfl-csv 1\n# quantity = accelerance\nfreq_hz,re(1:+3/1:+3),im(1:+3/1:+3)\n"
                    "1.0,0.1,0.2\n2.0,nan,0.1\n")
    assert_cli_error(tmp_path, [path], str(path), "NaN or Inf")


def test_zero_length_record(good_uff, tmp_path):
    lines = good_uff.read_text().splitlines(True)
    # set 1: delimiter, 58, 11 header lines (ids, record 6, record 7 …), data, delimiter
    header = lines[:13]
    record7 = header[8]
    header[8] = record7[:10] + f"{0:10d}" + record7[20:]
    path = tmp_path / "empty.uff"
    path.write_text("".join(header) + "    -1\n")
    assert_cli_error(tmp_path, [path], str(path), "zero-length")
    csv = tmp_path / "empty.csv"
    csv.write_text("# recepfl-csv 1\nfreq_hz,re(1:+3/1:+3),im(1:+3/1:+3)\n")
    assert_cli_error(tmp_path, [csv], str(csv), "zero-length")


def test_dof_asked_for_and_absent(good_uff, tmp_path):
    assert_cli_error(tmp_path, [good_uff, "--dofs", "1,3"], str(good_uff), "DOF(s) 3")
    assert_cli_error(tmp_path, [good_uff, "--dof-map", "1:3=1,2:3=2,9:3=3"], str(good_uff), "DOF 3 (node 9")


def test_missing_entries_name_them(rig, tmp_path):
    _, sets = rig_accelerance_sets(rig, [(1, 1), (2, 2)], nlines=32)
    path = write_pyuff(tmp_path / "diag.uff", sets)
    assert_cli_error(tmp_path, [path], str(path), "H[1,2]", "H[2,1]")
    assert_cli_error(tmp_path, [path, "--reciprocity"], str(path), "H[1,2]")


def test_usage_error_is_exit_2(tmp_path):
    code, _ = run("import", "-o", tmp_path / "x.h5")
    assert code == 2
    code, _ = run("import", "a.uff", "-o", tmp_path / "x.h5", "--no-such-option")
    assert code == 2


# ---------------------------------------------------------------------------------------------
# real files from other tools (../shared/real_uff)
# ---------------------------------------------------------------------------------------------
def real(name):
    path = REAL_UFF / name
    assert path.is_file(), f"{path} missing: ../shared/real_uff is beside every clone (README)"
    return path


def test_real_measurement_system_file_reads_and_refuses_frf(tmp_path):
    path = real("MPSTD_Set001_2024_10_08_10_27_07.uff")
    info = io.describe_file(path)
    functions = info["functions"]
    assert len(functions) == 4
    assert all(f["func_type"] == 1 and f["ordinate"] == 12 and f["units"] == "m/s2" for f in functions)
    assert all(f["points"] == 222400 and f["dx"] == pytest.approx(3.125e-4) for f in functions)  # 3.2 kHz, 69.5 s
    assert [f["node"] for f in functions[:3]] == [1, 2, 3] and all(f["dir"] == 3 for f in functions)
    assert_cli_error(tmp_path, [path], str(path), "no force channel")


def test_real_testlab_file_has_no_function_data(tmp_path):
    path = real("TestLab_161_164_18_15_82.uff")
    records, set_types = io.read_records(path)
    assert records == [] and set_types == [151, 164, 18, 15, 82, 82, 82]
    model = io.describe_file(path)["model"]
    # README of real_uff: units 164, nodes 15, trace lines 82 (the file: 36 nodes, 3 traces, unit factors 1)
    assert model["nodes"] == 36 and model["trace_lines"] == 3
    assert model["units"] == {"description": "USER_DEFINED", "length": 1.0, "force": 1.0, "temp": 1.0}
    assert_cli_error(tmp_path, [path], str(path), "no function data", "164", "36 nodes")


def test_real_ascii_and_binary_versions_agree(tmp_path):
    ascii_path, binary_path = real("Sample_UFF58_ascii.uff"), real("Sample_UFF58b_bin.uff")
    (a,), _ = uff.read(ascii_path)
    (b,), _ = uff.read(binary_path)
    assert a.data.size == b.data.size == 79292
    assert (a.func_type, a.ordinate, a.ordinate_units) == (b.func_type, b.ordinate, b.ordinate_units) == (1, 21, "Pa")
    # ascii E13.5 carries 6 significant digits; the binary is single precision
    np.testing.assert_allclose(a.data, b.data, rtol=1e-5, atol=1e-5 * np.max(np.abs(b.data)))
    np.testing.assert_allclose(a.x, b.x)
    for path in (ascii_path, binary_path):
        assert_cli_error(tmp_path, [path], str(path), "no force channel")


def test_real_8byte_binary(tmp_path):
    path = real("binary8byte.uff")
    (r,), _ = uff.read(path)
    assert r.data.size == 250 and r.dx == pytest.approx(0.01) and r.ordinate == 12 and r.ordinate_units == "g"
    assert np.all(np.abs(r.data) <= 1.0 + 1e-12)     # a unit sine "sine 5 Hz"
    assert_cli_error(tmp_path, [path], str(path), "no force channel")


@pytest.mark.parametrize("name", ["Sample_UFF58_ascii.uff", "Sample_UFF58b_bin.uff",
                                  "MPSTD_Set001_2024_10_08_10_27_07.uff"])
def test_real_files_truncated(tmp_path, name):
    """pyuff silently drops a cut last set; recepfl names the file and says it is truncated."""
    import pyuff

    data = real(name).read_bytes()
    path = tmp_path / name
    path.write_bytes(data[: len(data) - 1000])
    n_sets = len(pyuff.UFF(str(real(name))).get_set_types())
    assert len(pyuff.UFF(str(path)).get_set_types()) == n_sets - 1     # pyuff silently drops the cut set
    with pytest.raises(InputFileError, match="truncated"):
        uff.read(path)
    assert_cli_error(tmp_path, [path], str(path), "truncated")


def test_windowed_accelerance_convention(rig):
    """frf.h5 stores −A_w/ω² with A_w the windowed accelerance: (s/iω)² H(s), s = σ_w + iω
    (noise-free synth, complex comparison: the factor matters in phase, 2σ_w/ω at 2 Hz)."""
    from recepfl import synth

    config = synth.SynthConfig(noise=0.0, force_noise=0.0)
    test = synth.hammer_test(rig, config)
    freq, A, _ = synth.frfs_of(test)
    keep = freq > 0
    freq, A = freq[keep], A[keep]
    H_stored = io.to_receptance(freq, A, 12)
    s = config.window_decay + 2j * np.pi * freq
    H_s = receptance_mck(rig.M, rig.C, rig.K, s)
    expected = (s / (2j * np.pi * freq))[:, None, None] ** 2 * H_s
    band = (freq >= 2) & (freq <= 40)
    for j in range(3):
        rel = np.abs(H_stored[band, j, j] - expected[band, j, j]) / np.abs(expected[band, j, j])
        assert rel.max() < 2e-3
    at2 = np.argmin(np.abs(freq - 2.0))
    off = abs(H_stored[at2, 0, 0] - H_s[at2, 0, 0]) / abs(H_s[at2, 0, 0])
    assert off == pytest.approx(2 * config.window_decay / (2 * np.pi * 2.0), rel=0.05)


def test_time_records_with_signed_directions(tmp_path):
    """Force along Z− (dir −3) flips the sign of the FRF, a response along Z− too."""
    fs, N = 256.0, 4096
    t = np.arange(N) / fs
    force = np.where(t < 0.01, 20 * np.sin(np.pi * t / 0.01), 0.0)
    kernel = np.exp(-3 * t) * np.sin(2 * np.pi * 12 * t)
    response = np.fft.irfft(np.fft.rfft(force) * np.fft.rfft(kernel), n=N)
    sets = [uff.dataset_58(func_type=1, data=-force, abscissa_min=0, abscissa_inc=1 / fs, rsp_node=1, rsp_dir=-3,
                           ordinate=13),
            uff.dataset_58(func_type=1, data=response, abscissa_min=0, abscissa_inc=1 / fs, rsp_node=1, rsp_dir=3,
                           ordinate=8),
            uff.dataset_58(func_type=1, data=-response, abscissa_min=0, abscissa_inc=1 / fs, rsp_node=2,
                           rsp_dir=-3, ordinate=8)]
    path = uff.write(tmp_path / "signs_time.uff", sets)
    matrix = io.import_files([path], io.ImportOptions(force_window=0))
    expected = np.fft.rfft(kernel)          # displacement per force: the kernel's DFT
    np.testing.assert_allclose(matrix.H[:, 0, 0], expected, rtol=1e-8, atol=1e-10 * np.abs(expected).max())
    np.testing.assert_allclose(matrix.H[:, 1, 0], expected, rtol=1e-8, atol=1e-10 * np.abs(expected).max())
    assert matrix.quantity == "receptance" and matrix.freq[0] == 0.0     # displacement keeps 0 Hz


def test_window_decay_option_and_conflicts(rig, tmp_path):
    _, sets = rig_accelerance_sets(rig, [(1, 1)], nlines=32)
    a = write_pyuff(tmp_path / "a.uff", sets)
    stored, summary = imported(tmp_path, a, "--window-decay", "0.25")
    assert stored.group_attrs("frf")["window_decay"] == 0.25
    assert json.loads(stored.group_attrs("frf")["window"]) == {"type": "exponential", "decay": 0.25,
                                                              "applies_to": "force and response", "by": "file"}
    plain, _ = imported(tmp_path, a, name="plain.h5")
    assert plain.group_attrs("frf")["window_decay"] == 0.0
    # a recepfl file tagged with σ_w and an untagged one do not merge
    _, other = rig_accelerance_sets(rig, [(2, 1)], nlines=32)
    tagged = [dict(d, id2="recepfl synth H1, exponential window sigma_w=0.1 1/s") for d in other]
    b = write_pyuff(tmp_path / "b.uff", tagged)
    assert_cli_error(tmp_path, [a, b], "different exponential-window decays")
    stored, _ = imported(tmp_path, b, name="tagged.h5")
    assert stored.group_attrs("frf")["window_decay"] == 0.1


def test_units_are_converted_to_si(tmp_path):
    df = 0.5
    freq = df * np.arange(1, 101)
    A, H = sdof_frf(freq, 12)
    dset = pyuff_frf_set(A / 9.80665, df, 1, 3, 1, 3, 12, f0=df)     # accelerance in g/N
    dset["ordinate_axis_units_lab"] = "g/N"
    path = write_pyuff(tmp_path / "g.uff", [dset])
    stored, summary = imported(tmp_path, path)
    np.testing.assert_allclose(stored["frf/H"][:, 0, 0], H, rtol=1e-9)
    dset["ordinate_axis_units_lab"] = "furlongs"
    path = write_pyuff(tmp_path / "odd.uff", [dset])
    assert_cli_error(tmp_path, [path], "'furlongs'", "--units")     # unknown label: refused (issue 9)
    stored, _ = imported(tmp_path, path, "--units", "g/N", name="odd.h5")
    np.testing.assert_allclose(stored["frf/H"][:, 0, 0], H, rtol=1e-9)


def test_frf_of_another_quantity_is_refused(tmp_path):
    df = 0.5
    data = np.ones(20, complex)
    path = write_pyuff(tmp_path / "pressure.uff", [pyuff_frf_set(data, df, 1, 3, 1, 3, 15, f0=df)])
    assert_cli_error(tmp_path, [path], str(path), "ordinate type 15")


def test_inspect_reads_the_import_output(synth_dir, tmp_path):
    out = tmp_path / "frf.h5"
    code, text = run("import", synth_dir / "frf_bin.uff", "-o", out)
    assert code == 0, text
    code, text = run("inspect", out)
    assert code == 0 and "frf" in text


def test_crlf_line_ends_and_uneven_abscissa(rig, tmp_path):
    """Files from Windows tools (CR LF) and FRFs with an uneven abscissa (x stored per line)."""
    import pyuff

    freq, sets = rig_accelerance_sets(rig, [(1, 1), (2, 1)], nlines=64)
    good = write_pyuff(tmp_path / "lf.uff", sets)
    crlf = tmp_path / "crlf.uff"
    crlf.write_bytes(good.read_bytes().replace(b"\n", b"\r\n"))
    stored, _ = imported(tmp_path, crlf)
    np.testing.assert_allclose(stored["frf/H"], rig.receptance(freq)[:, :2, :1], rtol=1e-9)
    f = np.sort(np.r_[np.linspace(1.0, 20.0, 50), np.linspace(20.5, 40.0, 30)])
    A = -(2 * np.pi * f) ** 2 * rig.receptance(f)[:, 0, 0]
    dset = pyuff.prepare_58(binary=1, func_type=4, rsp_node=1, rsp_dir=3, ref_node=1, ref_dir=3,
                            ordinate_spec_data_type=12, orddenom_spec_data_type=13, abscissa_spec_data_type=18,
                            abscissa_spacing=0, abscissa_min=1.0, abscissa_inc=0.0, data=A, x=f)
    path = write_pyuff(tmp_path / "uneven.uff", [dset])
    stored, _ = imported(tmp_path, path, name="uneven.h5")
    np.testing.assert_allclose(stored["frf/freq"], f)
    np.testing.assert_allclose(stored["frf/H"][:, 0, 0], rig.receptance(f)[:, 0, 0], rtol=1e-9)


@pytest.mark.parametrize("transform", [np.abs, lambda a: 20 * np.log10(np.abs(a)), np.real])
def test_real_frf_export_is_refused(tmp_path, transform):
    # a magnitude, dB or real-part export has no phase: fitting it gives poles of nothing
    freq = 0.5 * np.arange(1, 101)
    A, _ = sdof_frf(freq, 12)
    dset = pyuff_frf_set(A, 0.5, 1, 3, 1, 3, 12, f0=0.5)
    dset["data"] = transform(A).astype(float)
    assert_cli_error(tmp_path, [write_pyuff(tmp_path / "a.uff", [dset])], "the FRF is real", "imaginary")


@pytest.mark.parametrize("flipped", ["force", "response"])
def test_a_hit_of_opposite_polarity_is_refused(tmp_path, flipped):
    # three hits of one SDOF oscillator (closed-form impulse response, 0.6-1.4× the force); one
    # with an inverted channel lowers the H1 by 2/(sum of the others) of its share — refused
    fs, N = 256.0, 2048
    t = np.arange(N) / fs
    wn, zeta = 2 * np.pi * 10, 0.02
    wd = wn * np.sqrt(1 - zeta**2)
    impulse = np.exp(-zeta * wn * t) * np.sin(wd * t) / wd      # x per unit impulse (m = 1)
    records = []
    for k, scale in enumerate([0.6, 1.0, 1.4], start=1):
        force = np.zeros(N)
        force[0] = scale * fs                                      # an impulse of `scale` N s
        response = scale * impulse
        if k == 2:
            force, response = (-force, response) if flipped == "force" else (force, -response)
        records.append(uff.dataset_58(func_type=1, data=force, abscissa_min=0, abscissa_inc=1 / fs, rsp_node=1,
                                      rsp_dir=3, ordinate=13, load_case=k))
        records.append(uff.dataset_58(func_type=1, data=response, abscissa_min=0, abscissa_inc=1 / fs, rsp_node=1,
                                      rsp_dir=3, ordinate=8, load_case=k))
    path = uff.write(tmp_path / "hits.uff", records)
    assert_cli_error(tmp_path, [path], "hit 2 at DOF 1", "opposite polarity")
    good = uff.write(tmp_path / "good.uff", [r for r in records if r.get("load_case_id") != 2])
    matrix = io.import_files([good])                             # the two consistent hits: accepted
    assert matrix.averages == 2


@pytest.mark.parametrize("name", ["frf_bin.uff", "frf_ascii.uff", "time_bin.uff"])
def test_uff_read_without_pyuffs_per_set_parser_gives_the_same_records(name, monkeypatch):
    """uff.read parses with pyuff's dataset-58 parser, a name pyuff does not promise to keep:
    without it, pyuff.UFF.read_sets reads the same records (values, units, DOFs)."""
    import builtins

    path = SAMPLE_DATA / name
    fast, info = uff.read(path)
    real_import = builtins.__import__

    def no_per_set_parser(module, *args, **kwargs):
        if module == "pyuff.datasets.dataset_58":
            raise ImportError(module)
        return real_import(module, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_per_set_parser)
    slow, info_slow = uff.read(path)
    assert info_slow.set_types == info.set_types
    assert len(slow) == len(fast) > 0
    for a, b in zip(fast, slow):
        assert (a.index, a.func_type, a.ordinate, a.denominator) == (b.index, b.func_type, b.ordinate, b.denominator)
        assert (a.ref_node, a.ref_dir, a.rsp_node, a.rsp_dir) == (b.ref_node, b.ref_dir, b.rsp_node, b.rsp_dir)
        np.testing.assert_array_equal(a.data, b.data)
        np.testing.assert_array_equal(a.x, b.x)


def _sample_with(tmp_path, rsp, ref, change):
    """sample_data/frf_bin.uff (the reference rig's full 3×3 accelerance) with the record H[rsp, ref]
    passed through ``change(freq, data)``, written as another UFF58b file."""
    import pyuff

    sets = []
    for record in pyuff.UFF(str(SAMPLE_DATA / "frf_bin.uff")).read_sets():
        record = dict(record)
        if record["rsp_node"] == rsp and record["ref_node"] == ref and record["func_type"] == 4:
            record["data"] = change(record["x"], record["data"])
        sets.append(record)
    path = tmp_path / "changed.uff"
    pyuff.UFF(str(path)).write_sets(sets, mode="add")
    return path


def _receptance_as_accelerance(freq, data):
    w = 2 * np.pi * freq
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(w > 0, data / -(w ** 2), 0)


@pytest.mark.parametrize("change, needles", [
    (_receptance_as_accelerance, ("H12 is a median 4", "× H21", "growing as f^2", "accelerance not converted")),
    (lambda f, data: data / 9.80665, ("H12 is a median 9.81 × H21", "check the two records' units")),   # in g
])
def test_a_reciprocal_pair_that_disagrees_is_warned_of(tmp_path, change, needles):
    """One record of a full matrix in other units — the receptance exported under an accelerance
    header, or an acceleration in g read as m/s² — was imported without a word: the fit gave
    three modes with fit errors of 1e-5 from it. Its measured mirror H[j,i] says otherwise."""
    code, text = run("import", _sample_with(tmp_path, 2, 1, change), "-o", tmp_path / "frf.h5")
    assert code == 0, text
    line = next((row for row in text.splitlines() if "reciprocity" in row), "")
    assert line.startswith("warning: ") and all(n in line for n in needles), text
    assert ("growing" in line) == ("growing as f^2" in needles)          # a constant factor names no power
    code, text = run("import", SAMPLE_DATA / "frf_bin.uff", "-o", tmp_path / "good.h5")
    assert code == 0 and "reciprocity" not in text, text                 # within noise: no word


def test_read_frf_raises_the_import_warnings_in_python(tmp_path):
    """recepfl.read_frf dropped the lines `recepfl import` prints as warnings (a notebook saw none)."""
    import recepfl
    from recepfl.errors import RecepflWarning

    with pytest.warns(RecepflWarning, match="reciprocity: H_ij = H_ji"):
        recepfl.read_frf(_sample_with(tmp_path, 2, 1, _receptance_as_accelerance))
