"""Universal File Format dataset 58 (function at nodal DOF): checked reading, and writing.

Values are parsed by pyuff (``pyuff.UFF``). pyuff is lenient: it silently drops a last set
whose closing ``-1`` is missing and happily returns a set with fewer values than its header
announces. :func:`scan` therefore checks the file's structure itself before pyuff reads it
(every set opened and closed by a ``-1`` line, the value count of every dataset 58 equal to
the one its header announces), and :func:`read` turns every problem into one
:class:`~recepfl.errors.InputFileError` naming the file, the set and the problem.

UFF58 fields used here (record 6 and records 8–10 of the dataset)::

    func_type                 1 time response, 4 frequency response function, 6 coherence
    rsp_node, rsp_dir         response node and signed direction (1 X, 2 Y, 3 Z, 4–6 rotations;
                              −3 is Z−)
    ref_node, ref_dir         reference (excitation) node and direction
    ordinate_spec_data_type   8 displacement, 11 velocity, 12 acceleration, 13 force
    orddenom_spec_data_type   13 force for an FRF
    abscissa_spec_data_type   17 time, 18 frequency
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import units
from .errors import InputFileError

#: UFF58 function types
FUNC_TIME, FUNC_FRF, FUNC_COHERENCE = 1, 4, 6
FUNC_NAMES = {0: "general", 1: "time response", 2: "auto spectrum", 3: "cross spectrum",
              4: "frequency response function", 5: "transmissibility", 6: "coherence",
              7: "auto correlation", 8: "cross correlation", 9: "power spectral density"}
#: UFF58 specific data types (ordinate, denominator, abscissa)
DISPLACEMENT, VELOCITY, ACCELERATION, FORCE = 8, 11, 12, 13
TIME_AXIS, FREQUENCY_AXIS = 17, 18
DATA_TYPE_NAMES = {0: "unknown", 1: "general", 8: "displacement", 11: "velocity", 12: "acceleration",
                   13: "force", 17: "time", 18: "frequency", 21: "pressure"}
#: SI units of the response quantities, for writing
SI_UNITS = {DISPLACEMENT: "m", VELOCITY: "m/s", ACCELERATION: "m/s2", FORCE: "N"}

_DELIMITER = b"    -1"
_DELIMITER_RE = re.compile(rb"    -1(?=[\r\n]| {74}|\Z)")


@dataclass
class Record:
    """One UFF58 function (or one CSV column group) as read from a file.

    ``x`` is the abscissa (s for time records, Hz for spectra), ``data`` the ordinate
    (real for time records and coherence, complex for FRFs), in the file's units.
    """

    path: Path
    index: int
    func_type: int
    rsp_node: int
    rsp_dir: int
    ref_node: int
    ref_dir: int
    ordinate: int
    denominator: int
    x: np.ndarray
    data: np.ndarray
    load_case: int = 0
    func_id: int = 0
    version: int = 0
    label: str = ""
    ordinate_units: str = ""
    denominator_units: str = ""
    binary: bool = False
    extra: dict = field(default_factory=dict)

    @property
    def where(self) -> str:
        """``file, set k (node N dir D)`` for messages."""
        return (f"{self.path}, set {self.index + 1} ({FUNC_NAMES.get(self.func_type, self.func_type)}, "
                f"response node {self.rsp_node} dir {self.rsp_dir:+d}"
                + (f", reference node {self.ref_node} dir {self.ref_dir:+d}" if self.ref_node else "") + ")")

    @property
    def dx(self) -> float:
        return float(self.x[1] - self.x[0]) if len(self.x) > 1 else 0.0


@dataclass
class ScanResult:
    """What :func:`scan` found: the type of every set and its byte range; :func:`read` adds the
    SHA-256 (hex) of the bytes it checked and parsed (for the provenance of the output)."""

    path: Path
    set_types: list[int]
    blocks: list[tuple[int, int]]
    sha256: str | None = None


def _fail(path, message) -> InputFileError:
    return InputFileError(f"{path}: {message}")


def scan(path: str | Path, data: bytes | None = None) -> ScanResult:
    """Check the structure of a UFF file without parsing its values.

    Raises :class:`InputFileError` for a missing file, a file that is not UFF (no ``-1``
    delimiter line first), a set that is not closed (truncated file) or a dataset 58 with fewer
    values than its header announces (truncated record).
    """
    path = Path(path)
    if data is None:
        data = _read_bytes(path)
    if not _START_RE.match(data):
        if not data.strip():
            raise _fail(path, "empty file")
        raise _fail(path, "not a UFF file (the first line is not the set delimiter '    -1')")
    starts = _delimiters(data)
    if len(starts) % 2:
        raise _fail(path, f"truncated UFF file: set {len(starts) // 2 + 1} is not closed by a '-1' line")
    blocks = [(int(starts[2 * k]), int(starts[2 * k + 1])) for k in range(len(starts) // 2)]
    set_types = []
    for k, (start, stop) in enumerate(blocks):
        header = _lines(data, start, stop, 13)
        try:
            set_type = int(header[1][:6])
        except (IndexError, ValueError):
            raise _fail(path, f"set {k + 1} has no valid dataset number") from None
        set_types.append(set_type)
        if set_type == 58:
            _check_58(path, k, data, start, stop, header)
    return ScanResult(path, set_types, blocks)


_START_RE = re.compile(rb"[\r\n]*    -1[ \t]*\r?\n")


def _read_bytes(path: Path) -> bytes:
    """The bytes of a UFF file; :class:`InputFileError` for a missing file or a folder."""
    if not path.exists():
        raise _fail(path, "no such file")
    if path.is_dir():
        raise _fail(path, "is a folder, not a UFF file")
    return path.read_bytes()


def _lines(data: bytes, start: int, stop: int, count: int) -> list[bytes]:
    """The first ``count`` lines of data[start:stop] (with their line ends), without copying the rest.

    Split as ``bytes.splitlines`` splits (``\\n``, ``\\r``, ``\\r\\n``): pyuff's rule for the set
    type and the dataset 58 header, so that both read the same line as the same record.
    """
    size = 2048
    while True:
        end = min(stop, start + size)
        lines = data[start:end].splitlines(True)
        if len(lines) > count or end == stop:   # the first ``count`` lines are whole
            return lines[:count]
        size *= 4


def _delimiters(data: bytes) -> np.ndarray:
    """Byte offsets of the ``    -1`` delimiters.

    The rule pyuff applies (so that both agree on the sets): the tag followed by a line end,
    the end of the file, or blanks up to column 80. In a binary 58b set the closing tag follows
    the last data byte directly.
    """
    found = [m.start() for m in _DELIMITER_RE.finditer(data)]
    return np.asarray(found, dtype=np.int64)


def _check_58(path, k, data: bytes, start: int, stop: int, lines: list[bytes]):
    """Value count of one dataset 58 block against its header (records 1–11)."""
    if len(lines) < 13:
        raise _fail(path, f"set {k + 1} (dataset 58) is truncated: its header has {len(lines) - 1} of 12 lines")
    try:
        ord_type = int(lines[8][0:10])
        num_pts = int(lines[8][10:20])
        even = int(lines[8][20:30])
    except ValueError:
        raise _fail(path, f"set {k + 1} (dataset 58) has an unreadable record 7 (data type and length)") from None
    if num_pts <= 0:
        raise _fail(path, f"set {k + 1} (dataset 58) is a zero-length record (0 values)")
    complex_data = ord_type in (5, 6)
    per_point = (2 if complex_data else 1) + (0 if even else 1)
    expected = num_pts * per_point
    body_start = start + sum(len(line) for line in lines)
    binary = len(lines[1]) > 6 and lines[1][6:7].lower() == b"b"
    if binary:
        width = 4 if ord_type in (2, 5) else 8
        available = (stop - body_start) // width
        if available < expected:
            raise _fail(path, f"truncated record: set {k + 1} (dataset 58b) holds {available} of the "
                              f"{expected} values its header announces")
        return
    # ascii: every value in E format carries one exponent letter; count them in place (no copy
    # of the block; the other letters only while short), and only when that falls short (NaN,
    # Inf or F-format values) count the fields properly
    count = 0
    for letter in (b"E", b"e", b"D", b"d"):
        count += data.count(letter, body_start, stop)
        if count >= expected:
            break
    if count < expected:
        count = len(data[body_start:stop].split())
    if count < expected:
        raise _fail(path, f"truncated record: set {k + 1} (dataset 58) holds {count} of the "
                          f"{expected} values its header announces")


def read(path: str | Path) -> tuple[list[Record], ScanResult]:
    """Read every dataset 58 of a UFF file (ascii or binary) as :class:`Record`.

    Returns the records and the :class:`ScanResult` (types of all the sets in the file).
    Raises :class:`InputFileError` on a structural problem, a value pyuff cannot parse, NaN or
    Inf values, or a zero-length record.

    The file is read once: :func:`scan` checks its bytes, and pyuff's dataset 58 parser
    (``pyuff.datasets.dataset_58._extract58``, what ``pyuff.UFF.read_sets`` calls on each set)
    parses the very blocks that were checked — the sets split by the delimiter rule and the
    header lines by the line rule pyuff applies itself, so both read the same set as the same
    record (no second delimiter scan and re-read of the file by ``pyuff.UFF``).
    """
    from concurrent.futures import ThreadPoolExecutor

    path = Path(path)
    data = _read_bytes(path)
    # the SHA-256 of these very bytes, in a second thread while they are checked and parsed
    # (hashlib releases the GIL): the provenance of the output without reading the file again
    with ThreadPoolExecutor(1, thread_name_prefix="recepfl-sha") as pool:
        digest = pool.submit(lambda: hashlib.sha256(data).hexdigest())
        info = scan(path, data)
        indices = [k for k, t in enumerate(info.set_types) if t == 58]
        try:
            from pyuff.datasets.dataset_58 import _extract58
        except ImportError:  # a pyuff whose layout differs: its public reader (reads the file again)
            records = _read_public(path, indices, info) if indices else []
        else:
            records = []
            with contextlib.redirect_stdout(io.StringIO()):    # pyuff prints some of its complaints
                for k in indices:
                    start, stop = info.blocks[k]
                    try:
                        dset = _extract58(data[start:stop])
                    except Exception as exc:  # pyuff raises bare Exception
                        raise _fail(path, f"cannot read the UFF58 sets (set {k + 1}: {exc})") from None
                    records.append(_record(path, k, dset))
        info.sha256 = digest.result()
    return records, info


def _read_public(path: Path, indices: list[int], info: ScanResult) -> list[Record]:
    """The dataset 58 sets at ``indices`` through ``pyuff.UFF.read_sets`` (the fallback of
    :func:`read` when pyuff's per-set parser is not where this version of recepfl expects it);
    pyuff splits the file again, so its sets are checked to be the ones :func:`scan` checked."""
    import pyuff

    with contextlib.redirect_stdout(io.StringIO()):
        try:
            uff = pyuff.UFF(str(path))
            found = [int(t) for t in uff.get_set_types()]
            if found != info.set_types:
                raise _fail(path, f"pyuff sees the sets {found}, the structure check {info.set_types}")
            sets = uff.read_sets(indices)
        except InputFileError:
            raise
        except Exception as exc:  # pyuff raises bare Exception
            raise _fail(path, f"cannot read the UFF58 sets ({exc})") from None
    sets = [sets] if isinstance(sets, dict) else sets
    return [_record(path, k, dset) for k, dset in zip(indices, sets)]


def model_info(path: str | Path, info: ScanResult) -> dict:
    """What the non-function sets of a file hold: node count (15, 2411), units (164), traces (82)."""
    import pyuff

    wanted = [k for k, t in enumerate(info.set_types) if t in (15, 2411, 164, 82)]
    out = {"nodes": 0, "units": None, "trace_lines": 0}
    if not wanted:
        return out
    try:
        sets = pyuff.UFF(str(path)).read_sets(wanted)
    except Exception as exc:  # pyuff raises bare Exception
        raise _fail(path, f"cannot read its geometry or unit sets ({exc})") from None
    for dset in [sets] if isinstance(sets, dict) else sets:
        if dset.get("type") in (15, 2411):
            out["nodes"] += len(np.atleast_1d(dset.get("node_nums", [])))
        elif dset.get("type") == 164:
            out["units"] = {"description": str(dset.get("units_description", "")).strip(),
                            "length": float(dset.get("length", 1.0)), "force": float(dset.get("force", 1.0)),
                            "temp": float(dset.get("temp", 1.0))}
        elif dset.get("type") == 82:
            out["trace_lines"] += 1
    return out


def _record(path: Path, index: int, dset: dict) -> Record:
    data = np.asarray(dset.get("data"))
    x = np.asarray(dset.get("x"), dtype=float)
    where = f"{path}, set {index + 1}"
    func_type = int(dset.get("func_type", 0))
    if data.size == 0:
        raise _fail(where, "zero-length record (0 values)")
    if data.size != int(dset.get("num_pts", data.size)):
        raise _fail(where, f"holds {data.size} of the {dset['num_pts']} values its header announces")
    # a NaN or ±Inf anywhere makes the sum non-finite (so does an overflow of finite values near
    # 1e308: the elementwise test decides then); one reduction per array, no mask in the common case
    with np.errstate(over="ignore", invalid="ignore"):
        suspect = not (np.isfinite(data.sum()) and np.isfinite(x.sum()))
    if suspect and (not np.all(np.isfinite(data)) or not np.all(np.isfinite(x))):
        bad = int(np.count_nonzero(~np.isfinite(data)))
        raise _fail(where, f"holds {bad} NaN or Inf value(s)")
    factor = units.axis_factor(str(dset.get("abscissa_axis_units_lab", "")), func_type == FUNC_TIME, where)
    if factor != 1.0:
        x = x * factor
    return Record(
        path=path, index=index, func_type=func_type,
        rsp_node=int(dset.get("rsp_node", 0)), rsp_dir=int(dset.get("rsp_dir", 0)),
        ref_node=int(dset.get("ref_node", 0)), ref_dir=int(dset.get("ref_dir", 0)),
        ordinate=int(dset.get("ordinate_spec_data_type", 0)),
        denominator=int(dset.get("orddenom_spec_data_type", 0)),
        x=x, data=data, load_case=int(dset.get("load_case_id", 0)), func_id=int(dset.get("func_id", 0)),
        version=int(dset.get("ver_num", 0)), label=str(dset.get("id1", "")).strip(),
        ordinate_units=str(dset.get("ordinate_axis_units_lab", "")).strip(),
        denominator_units=str(dset.get("orddenom_axis_units_lab", "")).strip(),
        binary=bool(dset.get("binary", 0)),
        extra={"abscissa_type": int(dset.get("abscissa_spec_data_type", 0)),
               "abscissa_label": str(dset.get("abscissa_axis_units_lab", "")).strip(),
               "ordinate_label": str(dset.get("ordinate_axis_lab", "")).strip(),
               "response_name": str(dset.get("rsp_ent_name", "")).strip(),
               "id2": str(dset.get("id2", "")).strip(),
               # record 9/10 unit exponents (length, force), applied with a dataset 164 to unlabelled records
               "unit_exponents": tuple(int(dset.get(k, 0) or 0) for k in (
                   "ordinate_len_unit_exp", "ordinate_force_unit_exp", "orddenom_len_unit_exp",
                   "orddenom_force_unit_exp"))},
    )


def dataset_58(*, func_type: int, data, abscissa_min: float, abscissa_inc: float, rsp_node: int, rsp_dir: int,
               ref_node: int = 0, ref_dir: int = 0, ordinate: int, denominator: int = 0, binary: bool = False,
               id1: str = "NONE", id2: str = "NONE", load_case: int = 0, func_id: int = 0, version: int = 0,
               single: bool = False) -> dict:
    """A pyuff dataset-58 dictionary with the data types and SI unit labels filled in.

    ``func_type`` 1 (time, abscissa in s), 4 (FRF) or 6 (coherence) (abscissa in Hz).
    ``single`` writes real data in single precision (ord_data_type 2), halving ascii size.
    """
    data = np.asarray(data)
    is_complex = np.iscomplexobj(data)
    abscissa_type = TIME_AXIS if func_type == FUNC_TIME else FREQUENCY_AXIS
    x = abscissa_min + abscissa_inc * np.arange(len(data))
    num_units = SI_UNITS.get(ordinate, "NONE")
    den_units = SI_UNITS.get(denominator, "NONE")
    ordinate_label = DATA_TYPE_NAMES.get(ordinate, "NONE").capitalize()
    if func_type == FUNC_COHERENCE:
        num_units, ordinate_label = "-", "Coherence"
    dset = {
        "type": 58, "binary": int(bool(binary)), "func_type": func_type, "func_id": func_id,
        "ver_num": version, "load_case_id": load_case,
        "id1": id1[:80], "id2": id2[:80], "id3": "NONE", "id4": "NONE", "id5": "NONE",
        "rsp_ent_name": "NONE", "rsp_node": int(rsp_node), "rsp_dir": int(rsp_dir),
        "ref_ent_name": "NONE", "ref_node": int(ref_node), "ref_dir": int(ref_dir),
        "ord_data_type": (6 if is_complex else (2 if single else 4)), "num_pts": len(data),
        "abscissa_spacing": 1, "abscissa_min": float(abscissa_min), "abscissa_inc": float(abscissa_inc),
        "z_axis_value": 0.0, "abscissa_spec_data_type": abscissa_type,
        "abscissa_axis_lab": "Time" if abscissa_type == TIME_AXIS else "Frequency",
        "abscissa_axis_units_lab": "s" if abscissa_type == TIME_AXIS else "Hz",
        "ordinate_spec_data_type": ordinate, "ordinate_axis_lab": ordinate_label,
        "ordinate_axis_units_lab": num_units,
        "orddenom_spec_data_type": denominator,
        "orddenom_axis_lab": DATA_TYPE_NAMES.get(denominator, "NONE").capitalize() if denominator else "NONE",
        "orddenom_axis_units_lab": den_units,
        "orddenom_len_unit_exp": 0, "orddenom_force_unit_exp": 1 if denominator == FORCE else 0,
        "ordinate_len_unit_exp": 1 if ordinate in (DISPLACEMENT, VELOCITY, ACCELERATION) else 0,
        "ordinate_force_unit_exp": 1 if ordinate == FORCE else 0,
        "x": x, "data": data,
    }
    return dset


def write(path: str | Path, datasets: list[dict]) -> Path:
    """Write dataset-58 dictionaries (see :func:`dataset_58`) to a new UFF file with pyuff."""
    import pyuff

    path = Path(path)
    if path.exists():
        path.unlink()
    single = any(d.get("ord_data_type") in (2, 5) for d in datasets)
    pyuff.UFF(str(path)).write_sets(datasets, mode="add", force_double=not single)
    return path
