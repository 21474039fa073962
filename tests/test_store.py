"""The HDF5 contract: provenance, atomic writes, validation on read."""

import json

import h5py
import numpy as np
import pytest

from recepfl import store
from recepfl.errors import ContractError, InputFileError


def _frf(F=5, n_out=3, n_in=1):
    rng = np.random.default_rng(0)
    return {
        "frf/freq": np.linspace(1, 5, F),
        "frf/H": rng.normal(size=(F, n_out, n_in)) + 1j * rng.normal(size=(F, n_out, n_in)),
        "frf/out_dofs": np.arange(1, n_out + 1),
        "frf/in_dofs": np.arange(1, n_in + 1),
    }


def test_round_trip_with_provenance(tmp_path):
    src = tmp_path / "in.txt"
    src.write_text("hello")
    data = _frf()
    path = store.write(tmp_path / "frf.h5", "frf", data, inputs=[src], command="recepfl import in.txt -o frf.h5")
    back = store.read(path, "frf")
    np.testing.assert_array_equal(back["frf/H"], data["frf/H"])
    assert back["frf/H"].dtype == np.complex128
    assert back.attrs["schema"] == "recepfl/1"
    assert back.attrs["command"] == "recepfl import in.txt -o frf.h5"
    inputs = json.loads(back.attrs["inputs"])
    # sha256("hello")
    assert inputs == [{"path": str(src), "sha256": "2cf24dba5fb0a30e26e83b2ac5b9e29e1b161e5c1fa7425e73043362938b9824"}]
    assert back.sizes == {"F": 5, "n_out": 3, "n_in": 1}
    assert not list(tmp_path.glob(".*.tmp"))


def test_failed_write_leaves_nothing(tmp_path):
    data = _frf()
    data["frf/H"] = data["frf/H"][:, :, 0]  # wrong rank
    with pytest.raises(ContractError, match="dimension"):
        store.write(tmp_path / "frf.h5", "frf", data)
    assert list(tmp_path.iterdir()) == []


def test_exception_during_write_removes_temporary(tmp_path, monkeypatch):
    def boom(*args, **kwargs):
        raise RuntimeError("disk full")

    monkeypatch.setattr(store, "_attr_value", boom)
    with pytest.raises(RuntimeError):
        store.write(tmp_path / "sweep.h5", "frf", _frf(), group_attrs={"frf": {"x": 1}})
    assert list(tmp_path.iterdir()) == []


def test_inconsistent_dimension_is_named(tmp_path):
    data = _frf()
    data["frf/freq"] = np.linspace(1, 5, 6)
    with pytest.raises(ContractError, match=r"/frf/H axis 0 has length 5"):
        store.write(tmp_path / "frf.h5", "frf", data)


def test_read_rejects_foreign_and_incomplete_files(tmp_path):
    foreign = tmp_path / "foreign.h5"
    with h5py.File(foreign, "w") as h5:
        h5["x"] = 1
    with pytest.raises(ContractError, match="not a recepfl file"):
        store.read(foreign, "frf")
    path = store.write(tmp_path / "frf.h5", "frf", _frf())
    with h5py.File(path, "a") as h5:
        del h5["frf/in_dofs"]
    with pytest.raises(ContractError, match="/frf/in_dofs is missing"):
        store.read(path, "frf")
    with pytest.raises(ContractError, match="is a frf file, expected a modal file"):
        store.read(store.write(tmp_path / "b.h5", "frf", _frf()), "modal")


@pytest.mark.parametrize("kind", [None, "other"])
def test_a_recepfl_schema_without_a_stage_kind_is_refused(tmp_path, kind):
    """``inspect`` on an HDF5 file with schema recepfl/1 and no (or an unknown) kind printed
    'recepfl None file … created None' and its datasets, exit 0: no contract was checked."""
    from click.testing import CliRunner

    from recepfl.cli import main

    path = tmp_path / "odd.h5"
    with h5py.File(path, "w") as h5:
        h5["x"] = np.arange(3)
        h5.attrs["schema"] = store.SCHEMA
        if kind:
            h5.attrs["kind"] = kind
    with pytest.raises(ContractError, match="not a recepfl stage file"):
        store.read(path)
    res = CliRunner().invoke(main, ["inspect", str(path)])
    assert res.exit_code == 1 and res.output.strip().startswith("error: ") and "stage file" in res.output


def test_read_missing_and_non_hdf5(tmp_path):
    with pytest.raises(InputFileError, match="no such file"):
        store.read(tmp_path / "nope.h5")
    bad = tmp_path / "bad.h5"
    bad.write_text("not hdf5")
    with pytest.raises(InputFileError, match="not an HDF5 file"):
        store.read(bad)


def test_group_attributes_required(tmp_path):
    sweep = {
        "sweep/amplitude": np.array([1e-5, 2e-5]),
        "sweep/freq": np.linspace(1, 2, 4),
        "sweep/H": np.zeros((2, 4, 3, 3), complex),
        "modal/poles": np.array([1j]), "modal/residues": np.zeros((1, 3, 3), complex),
        "modal/fn": np.array([1.0]), "modal/zeta": np.array([0.01]), "modal/dofs": np.array([1, 2, 3]),
        "modal/freq": np.linspace(1, 2, 4),
    }
    with pytest.raises(ContractError, match="lacks the attribute"):
        store.write(tmp_path / "s.h5", "sweep", sweep, group_attrs={"sweep": {"nl_dof": 3}})
    store.write(tmp_path / "s.h5", "sweep", sweep,
                group_attrs={"sweep": {"nl_dof": 3, "k2": 1.0, "eps": 0.1, "gap": 1e-5}})
    back = store.read(tmp_path / "s.h5", "sweep", load=["sweep/amplitude"])
    assert back.group_attrs("sweep")["nl_dof"] == 3
    assert "sweep/H" not in back and "sweep/amplitude" in back


def test_describe(tmp_path):
    path = store.write(tmp_path / "frf.h5", "frf", _frf())
    text = "\n".join(store.describe(path))
    assert "frf file" in text and "5 lines" in text and "/frf/H  5×3×1" in text


def test_written_file_has_ordinary_permissions(tmp_path):
    import os
    import stat

    umask = os.umask(0o022)
    try:
        path = store.write(tmp_path / "frf.h5", "frf", _frf())
    finally:
        os.umask(umask)
    assert stat.S_IMODE(path.stat().st_mode) == 0o644


def _blocks(H, rows, buffers):
    """H as :class:`store.Blocks` of ``rows`` lines each, produced into ``buffers`` reused arrays."""
    pool = [np.empty((rows,) + H.shape[1:], H.dtype) for _ in range(buffers)]

    def produce():
        for count, start in enumerate(range(0, H.shape[0], rows)):
            part = slice(start, min(start + rows, H.shape[0]))
            out = pool[count % buffers][:part.stop - part.start]
            out[...] = H[part]
            yield part, out

    return store.Blocks(H.shape, H.dtype, produce(), buffers=buffers)


@pytest.mark.parametrize("rows, buffers", [(8000, 2), (16000, 1), (4000, 2), (7001, 2)])
def test_blocks_are_written_as_the_whole_array(tmp_path, monkeypatch, rows, buffers):
    """A dataset streamed block by block (whole chunks by write_direct_chunk, misaligned or
    partial blocks by slice, one stored while the next is produced) reads back bit for bit."""
    monkeypatch.setattr(store, "FLUSH_BYTES", 1)   # the page-cache release after every block too
    data = _frf(F=40000, n_in=3)     # 5.8 MB of H: 6 chunks of 6667 lines
    whole = data["frf/H"]
    data["frf/H"] = _blocks(whole, rows, buffers)
    store.write(tmp_path / "frf.h5", "frf", data)
    np.testing.assert_array_equal(store.read(tmp_path / "frf.h5", "frf")["frf/H"], whole)
    with h5py.File(tmp_path / "frf.h5") as h5:
        assert h5["frf/H"].chunks == (6667, 3, 3)


def test_a_non_finite_block_fails_the_write_and_leaves_no_file(tmp_path):
    data = _frf(F=40000, n_in=3)
    whole = data["frf/H"].copy()
    whole[33333, 1, 2] = np.nan
    data["frf/H"] = _blocks(whole, 8000, 2)
    with pytest.raises(ContractError, match=r"/frf/H holds 1 NaN or Inf value"):
        store.write(tmp_path / "frf.h5", "frf", data)
    assert list(tmp_path.iterdir()) == []


def _implausible_reference(H, spike=1e3, limit=1e100):
    """The rule of recepfl.validate.implausible_magnitude written out line by line (whole array)."""
    mag = np.abs(np.asarray(H)).reshape(len(H), -1)
    over = np.argwhere(mag >= limit)
    if over.size:
        return int(over[0, 0]), int(over[0, 1])
    if len(mag) < 3:
        return None
    median = np.median(mag, axis=0)
    for k in range(len(mag)):
        neighbours = [mag[1]] if k == 0 else [mag[-2]] if k == len(mag) - 1 else [mag[k - 1], mag[k + 1]]
        for j in range(mag.shape[1]):
            if all(mag[k, j] > spike * n[j] for n in neighbours) and mag[k, j] > spike * median[j]:
                return k, j
    return None


@pytest.mark.parametrize("block", [1, 2, 5, 1 << 17])
def test_implausible_magnitude_block_by_block_is_the_rule(monkeypatch, block):
    """Taken block by block of lines (any block size), the first implausible value is the one the
    rule gives on the whole array: the limit first, then spikes in line order."""
    from recepfl import validate

    monkeypatch.setattr(validate, "_MAGNITUDE_BLOCK", block)
    rng = np.random.default_rng(block)
    for _ in range(400):
        shape = (int(rng.integers(1, 30)), int(rng.integers(1, 4)))
        H = (rng.standard_normal(shape) + 1j * rng.standard_normal(shape)) * 1e-5
        for _ in range(int(rng.integers(0, 4))):
            H[int(rng.integers(0, shape[0])), int(rng.integers(0, shape[1]))] *= rng.choice([1e2, 2e3, 1e6, 1e110, 0.0])
        got = validate.implausible_magnitude(H)
        want = _implausible_reference(H)
        assert (None if got is None else (got[0], got[1][0])) == want, (H, got, want)


def test_implausible_magnitude_temporaries_do_not_grow_with_the_data():
    """The check of a 12.8 MB and of a 51 MB receptance allocates the same few MiB (its blocks),
    not arrays of the data's size (the whole |H|² and its neighbour array were 2 × 6.4 MB and
    2 × 26 MB on top of everything import holds)."""
    import tracemalloc

    from recepfl import validate

    peaks = []
    for lines in (8000, 32000):
        H = np.full((lines, 100), 1e-6 + 1e-6j)
        tracemalloc.start()
        try:
            assert validate.implausible_magnitude(H) is None
            peaks.append(tracemalloc.get_traced_memory()[1])
        finally:
            tracemalloc.stop()
    assert max(peaks) < 4 * 2 ** 20, peaks
