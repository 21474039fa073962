"""FRFs in recepfl's CSV layout (docs/import.md): :func:`write_csv`, :func:`read_csv` and the
header reader :func:`csv_header` shared with the stepped-sine CSV (:mod:`recepfl.steppeddata`)."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from .. import uff
from ..errors import InputFileError
from ..uff import ACCELERATION, DISPLACEMENT, FORCE, FUNC_COHERENCE, FUNC_FRF, VELOCITY, Record
from .record import strict_number

_CSV_COLUMN = re.compile(r"(re|im|coh)\((\d+):([+-]?\d+)/(\d+):([+-]?\d+)\)")
_CSV_QUANTITY = {"receptance": DISPLACEMENT, "displacement": DISPLACEMENT, "mobility": VELOCITY,
                 "velocity": VELOCITY, "accelerance": ACCELERATION, "acceleration": ACCELERATION}


#: a column of a magnitude/phase export (a plotted FRF digitised, a spreadsheet of |H| in dB):
#: ``mag_db``, ``magnitude``, ``abs(...)``, ``amplitude``, ``dB``, ``phase_deg``
_MAGNITUDE_COLUMN = re.compile(r"(?i)(mag|abs|ampl|db\b|db_|\(db\)|phase|phi|deg)")


def write_csv(path, freq, frfs: dict, coherence: dict | None = None, quantity: str = "accelerance",
              window_decay: float = 0.0, comment: str = "") -> Path:
    """Write FRFs in recepfl's CSV layout (docs/import.md).

    frfs : {(rsp_node, rsp_dir, ref_node, ref_dir): (F,) complex}; coherence likewise (real).
    """
    path = Path(path)
    columns = ["freq_hz"]
    values = [np.asarray(freq, float)]
    for key, data in frfs.items():
        tag = f"{key[0]}:{key[1]:+d}/{key[2]}:{key[3]:+d}"
        columns += [f"re({tag})", f"im({tag})"]
        values += [np.real(data), np.imag(data)]
        if coherence and key in coherence:
            columns.append(f"coh({tag})")
            values.append(np.asarray(coherence[key], float))
    header = [f"# recepfl-csv 1", f"# quantity = {quantity}", f"# window_decay = {window_decay!r}"]
    if comment:
        header.append(f"# {comment}")
    table = np.column_stack(values)
    with open(path, "w") as handle:
        handle.write("\n".join(header) + "\n" + ",".join(columns) + "\n")
        np.savetxt(handle, table, delimiter=",", fmt="%.12e")
    return path


def csv_header(path: Path) -> tuple[list[str], dict[str, str], int]:
    """The lines of a recepfl CSV file, its ``# key = value`` fields (keys lower case) and the
    index of its column-name row (the first line that is not a comment)."""
    try:
        lines = path.read_text().splitlines()
    except UnicodeDecodeError:
        raise InputFileError(f"{path}: not a text CSV file") from None
    meta = {}
    for body_start, line in enumerate(lines):
        if not line.startswith("#"):
            return lines, meta, body_start
        key, sep, value = line[1:].partition("=")
        if sep:
            meta[key.strip().lower()] = value.strip()
    raise InputFileError(f"{path}: CSV has no header row")


def csv_quantity(path: Path, meta: dict[str, str], ordinates: dict[str, int], default: str) -> int:
    """The UFF58 ordinate type of the ``# quantity = …`` header field (``default`` when absent);
    an :class:`InputFileError` naming the file unless it is one of ``ordinates``."""
    quantity = meta.get("quantity", default).lower()
    if quantity not in ordinates:
        raise InputFileError(f"{path}: quantity {quantity!r} is not one of {', '.join(ordinates)}")
    return ordinates[quantity]


def csv_table(path: Path, lines: list[str], body_start: int, columns: list[str], empty: str = "no data rows"):
    """(rows, columns) float array of the data rows after the column-name row ``body_start``: every
    row read, as many values as ``columns``, all finite; an :class:`InputFileError` naming the file
    otherwise (``empty``: the message for a file without data rows)."""
    rows = [line for line in lines[body_start + 1:] if line.strip()]
    if not rows:
        raise InputFileError(f"{path}: {empty}")
    try:
        table = np.loadtxt(rows, delimiter=",", ndmin=2)
    except ValueError as exc:
        raise InputFileError(f"{path}: unreadable CSV values ({exc})") from None
    if table.shape[1] != len(columns):
        raise InputFileError(f"{path}: {table.shape[1]} values per row but {len(columns)} column names")
    if not np.all(np.isfinite(table)):
        raise InputFileError(f"{path}: holds {np.count_nonzero(~np.isfinite(table))} NaN or Inf value(s)")
    return table


def read_csv(path) -> list[Record]:
    """FRF records from a CSV file in recepfl's layout (docs/import.md)."""
    path = Path(path)
    lines, meta, body_start = csv_header(path)
    columns = [c.strip() for c in lines[body_start].split(",")]
    if not columns or columns[0].lower() not in ("freq_hz", "freq", "frequency"):
        raise InputFileError(f"{path}: not a recepfl CSV file (the first column must be freq_hz; see docs/import.md)")
    ordinate = csv_quantity(path, meta, _CSV_QUANTITY, "accelerance")
    table = csv_table(path, lines, body_start, columns, empty="zero-length record (no data rows)")
    parts: dict[tuple, dict] = {}
    for k, name in enumerate(columns[1:], start=1):
        match = _CSV_COLUMN.fullmatch(name.replace(" ", ""))
        if not match:
            if _MAGNITUDE_COLUMN.search(name):
                raise InputFileError(f"{path}: column {name!r} is a magnitude or phase, not a complex FRF (a modal fit "
                                     "needs both parts on every line): export re(NODE:DIR/NODE:DIR) and im(...) columns")
            raise InputFileError(f"{path}: column {name!r} is not re(NODE:DIR/NODE:DIR), im(...) or coh(...)")
        key = tuple(int(match[j]) for j in range(2, 6))
        if match[1] in parts.get(key, {}):
            raise InputFileError(f"{path}: column {name!r} appears twice (column {k + 1}): the same FRF with two sets "
                                 "of values; leave one out")
        parts.setdefault(key, {})[match[1]] = table[:, k]
    freq = table[:, 0]
    sigma = meta.get("window_decay")
    if sigma is not None:
        sigma = strict_number(sigma, str(path), "header field window_decay", minimum=0.0)
    # values are SI by the layout's definition unless the header names a unit (``# units = g/N``)
    label = meta.get("units") or f"{uff.SI_UNITS[ordinate]}/N"
    records = []
    for index, (key, cols) in enumerate(parts.items()):
        if "re" not in cols or "im" not in cols:
            raise InputFileError(f"{path}: FRF {key} needs both re(...) and im(...) columns")
        # a "freq" or "frequency" column names no unit, a CSV without "# quantity =" no quantity: the
        # importer warns of what it takes them as (Hz, accelerance)
        common = dict(path=path, index=index, rsp_node=key[0], rsp_dir=key[1], ref_node=key[2], ref_dir=key[3],
                      x=freq, extra={"abscissa_type": uff.FREQUENCY_AXIS,
                                     "abscissa_label": "Hz" if columns[0].lower() == "freq_hz" else "",
                                     "quantity_assumed": "quantity" not in meta,
                                     "id2": f"sigma_w={sigma!r}" if sigma else ""})
        records.append(Record(func_type=FUNC_FRF, ordinate=ordinate, denominator=FORCE, ordinate_units=label,
                              data=cols["re"] + 1j * cols["im"], **common))
        if "coh" in cols:
            records.append(Record(func_type=FUNC_COHERENCE, ordinate=0, denominator=0, data=cols["coh"], **common))
    return records
