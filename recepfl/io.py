"""Hammer-test data in: UFF58 (FRF or time sets), CSV → the receptance matrix of ``frf.h5``.

What is read (DESIGN.md "Import rules" and point 1):

* **UFF58 FRF sets** (function type 4, ascii or binary 58b, through :mod:`recepfl.uff`). The
  ordinate specific data type says what was measured: 8 displacement (receptance, kept as
  is), 11 velocity (mobility Y, H = Y/(iω)), 12 acceleration (accelerance A, H = −A/ω²); the
  denominator must be 13 (force). The 0 Hz line is dropped when A or Y are converted.
  Coherence sets (function type 6) of the same response/reference pair are kept.
* **UFF58 time sets** (function type 1) of force (ordinate 13) and responses, several hits:
  :func:`h1_estimate` applies a force window and an optional exponential window e^{−σ_w t}
  (to force and responses alike, so the windowed FRF is exactly H(σ_w + iω): every pole moves
  by −σ_w, which the fit corrects), averages the hits per excitation DOF into the H1 estimate
  H1 = Σ X F* / Σ |F|² and the coherence γ² = |Σ X F*|² / (Σ|F|² Σ|X|²). It warns on double
  hits, overloaded (clipped) channels and responses that have not decayed.
* **CSV** in the layout of ``docs/import.md`` (:func:`write_csv` / :func:`read_csv`).

Records map to DOFs through a :class:`DofMap` (``NODE:DIR=DOF``; without one, DOF = node
number when all records share one direction). Direction codes are signed: −3 is Z−, and
the channel changes sign. A record the map does not cover is an error naming it (unless
``ignore_unmapped``); several files merge into one matrix; a missing entry is an error naming
it unless reciprocity (H_ij = H_ji) fills it; frequency axes must agree unless ``resample``.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from . import uff, units
from .errors import DataError, InputFileError
from .spectra import h1_from_spectra
from .uff import ACCELERATION, DISPLACEMENT, FORCE, FUNC_COHERENCE, FUNC_FRF, FUNC_TIME, VELOCITY, Record

#: measured quantity per ordinate specific data type
QUANTITY = {DISPLACEMENT: "receptance", VELOCITY: "mobility", ACCELERATION: "accelerance"}
#: window decay written by recepfl synth into the id2 line of a windowed FRF set
_SIGMA_TAG = re.compile(r"sigma_w\s*=\s*(\S*)")
#: the largest sample of a time record that H1 can square and sum without overflow
_MAX_SAMPLE = 1e150


def strict_number(text, where: str, field: str, *, minimum: float | None = None) -> float:
    """A finite number parsed strictly from ``text``; an :class:`InputFileError` naming ``where``
    and ``field`` otherwise (``0,0936``, ``abc``, ``inf``; below ``minimum``)."""
    try:
        value = float(str(text).strip())
    except ValueError:
        hint = " (use a decimal point)" if "," in str(text) else ""
        raise InputFileError(f"{where}: {field} = {str(text)!r} is not a number{hint}") from None
    if not np.isfinite(value):
        raise InputFileError(f"{where}: {field} = {str(text)!r} is not a finite number")
    if minimum is not None and value < minimum:
        raise InputFileError(f"{where}: {field} = {value:g} must be at least {minimum:g}")
    return value


def _check_frequency_axis(r: Record) -> None:
    """An FRF record's abscissa: finite, ≥ 0, strictly increasing (no repeated or unsorted lines)."""
    from .validate import check_axis

    try:
        check_axis(r.x, r.where, "the frequency axis", min_lines=2)
    except InputFileError as exc:
        raise DataError(str(exc)) from None


def _check_values(r: Record, data, coherence) -> None:
    """Coherence in [0, 1] and no implausible FRF magnitude (:func:`recepfl.validate.implausible_magnitude`)."""
    from .validate import implausible_magnitude

    if coherence is not None and np.any((coherence < 0) | (coherence > 1)):
        k = int(np.argmax((coherence < 0) | (coherence > 1)))
        raise DataError(f"{r.where}: coherence {coherence[k]:.6g} at {r.x[k]:g} Hz is outside [0, 1]")
    hit = implausible_magnitude(data)
    if hit is not None:
        line, _, value, ref = hit
        raise DataError(f"{r.where}: implausible magnitude {value:.3g} at {r.x[line]:g} Hz, {value / ref:.3g} × "
                        "the neighbouring lines (a corrupt value, not a resonance); fix or drop that line")


# ---------------------------------------------------------------------------------------------
# DOF map
# ---------------------------------------------------------------------------------------------
@dataclass
class DofMap:
    """(node, |direction|) → (DOF, sign); parsed from ``NODE:DIR=DOF,...``.

    A negative DIR in the map says that the DOF's positive sense is the axis' negative one. The
    sign applied to a record is sign(direction in file) × sign(direction in map).
    """

    entries: dict[tuple[int, int], tuple[int, int]]

    @classmethod
    def parse(cls, text: str) -> "DofMap":
        entries = {}
        for item in filter(None, (part.strip() for part in text.split(","))):
            match = re.fullmatch(r"(\d+)\s*:\s*([+-]?\d+)\s*=\s*(\d+)", item)
            if not match:
                raise DataError(f"--dof-map: cannot read {item!r} (expected NODE:DIR=DOF, e.g. 12:+3=1)")
            node, direction, dof = int(match[1]), int(match[2]), int(match[3])
            if dof < 1:
                raise DataError(f"--dof-map: {item!r}: DOFs are numbered from 1")
            key = (node, abs(direction))
            if key in entries:
                raise DataError(f"--dof-map: node {node} direction {abs(direction)} is mapped twice")
            entries[key] = (dof, -1 if direction < 0 else 1)
        if not entries:
            raise DataError("--dof-map is empty")
        return cls(entries)

    def lookup(self, node: int, direction: int) -> tuple[int, int] | None:
        hit = self.entries.get((node, abs(direction)))
        if hit is None:
            return None
        dof, sign = hit
        return dof, sign * (-1 if direction < 0 else 1)


def _default_lookup(records: list[Record]):
    """DOF = node number, when all records share one |direction| (the synth convention)."""
    directions = {abs(d) for r in records for d in _directions(r)}
    if len(directions) > 1:
        first = records[0]
        raise DataError(
            f"{first.path}: the records use several directions ({', '.join(map(str, sorted(directions)))}): "
            "give --dof-map NODE:DIR=DOF,... to say which node and direction is which DOF"
        )

    def lookup(node, direction):
        if node < 1:
            return None
        return node, (-1 if direction < 0 else 1)

    return lookup


def _directions(r: Record):
    if r.func_type == FUNC_TIME:
        return [r.rsp_dir]
    return [r.rsp_dir, r.ref_dir]


# ---------------------------------------------------------------------------------------------
# options and result
# ---------------------------------------------------------------------------------------------
@dataclass
class ImportOptions:
    """How to read and assemble (see the CLI options of ``recepfl import``)."""

    dof_map: DofMap | None = None
    dofs: list[int] | None = None
    reciprocity: bool = False
    ignore_unmapped: bool = False
    resample: bool = False
    window_decay: float | None = None   #: σ_w (1/s) of windowed FRF files (declared by the user)
    exp_window: float = 0.0             #: σ_w (1/s) that H1 applies to time records
    force_window: float | None = None   #: force window length after the pulse, s; None = automatic
    units: str | None = None            #: unit label replacing the files' (RESPONSE[/FORCE], recepfl.units)
    force_sensitivity: float | None = None     #: N/V of a force channel recorded in V or mV
    response_sensitivity: float | None = None  #: SI unit per V of a response channel recorded in V or mV
    flip_force: bool = False            #: change the sign of every force (reference) channel
    flip_force_at: list[int] | None = None     #: … of the force channels at these DOFs only
    #: time records: (excitation DOF, number of hits) → indices of the hits to average, with
    #: repetition (a bootstrap resample, :mod:`recepfl.uncertainty`); None = every hit once
    hit_selection: Callable[[int, int], Sequence[int]] | None = None


@dataclass
class Entry:
    """One measured FRF column entry before assembly (native quantity, file units → SI)."""

    out_dof: int
    in_dof: int
    freq: np.ndarray
    data: np.ndarray          #: complex FRF, SI units, sign applied
    ordinate: int             #: 8, 11 or 12
    coherence: np.ndarray | None
    source: str
    window_decay: float
    averages: int = 1
    force_spectrum: np.ndarray | None = None   #: Σ_h |F|² of an H1 estimate (N²), for the fit's band


@dataclass
class FrfMatrix:
    """The assembled receptance matrix, as stored in ``frf.h5``.

    freq : (F,) Hz; H : (F, n_out, n_in) complex receptance in m/N; coherence : (F, n_out, n_in)
    or None; out_dofs, in_dofs : DOF numbers from 1.
    """

    freq: np.ndarray
    H: np.ndarray
    out_dofs: np.ndarray
    in_dofs: np.ndarray
    coherence: np.ndarray | None
    window_decay: float
    window: dict
    quantity: str
    estimator: str
    filled: list = field(default_factory=list)
    warnings: list = field(default_factory=list)
    sources: list = field(default_factory=list)
    averages: int = 1
    force_spectrum: np.ndarray | None = None   #: (F, n_in) Σ|F|² of H1 estimates, or None

    def datasets(self) -> dict:
        out = {"frf/freq": self.freq, "frf/H": self.H, "frf/out_dofs": self.out_dofs.astype(np.int64),
               "frf/in_dofs": self.in_dofs.astype(np.int64)}
        if self.coherence is not None:
            out["frf/coherence"] = self.coherence
        if self.force_spectrum is not None:
            out["frf/force_spectrum"] = self.force_spectrum
        return out

    def group_attrs(self) -> dict:
        return {"frf": {
            "window_decay": float(self.window_decay),
            "window": json.dumps(self.window),
            "quantity_measured": self.quantity,
            "estimator": self.estimator,
            "averages": int(self.averages),
            "reciprocity_filled": json.dumps(self.filled),
            "warnings": json.dumps(self.warnings),
        }}

    def summary(self) -> dict:
        return {
            "lines": int(self.freq.size), "fmin": float(self.freq[0]), "fmax": float(self.freq[-1]),
            "df": float(self.freq[1] - self.freq[0]) if self.freq.size > 1 else 0.0,
            "out_dofs": self.out_dofs.tolist(), "in_dofs": self.in_dofs.tolist(),
            "quantity_measured": self.quantity, "estimator": self.estimator, "averages": self.averages,
            "window_decay": self.window_decay, "window": self.window,
            "min_coherence": None if self.coherence is None else float(np.min(self.coherence)),
            "reciprocity_filled": self.filled, "warnings": self.warnings, "files": self.sources,
        }


# ---------------------------------------------------------------------------------------------
# reading files
# ---------------------------------------------------------------------------------------------
def read_records(path: str | Path) -> tuple[list[Record], list[int]]:
    """Records of one file (UFF or CSV) and the dataset numbers it holds."""
    records, info = _read(path)
    return records, info.set_types


def _read(path):
    path = Path(path)
    if not path.exists():
        raise InputFileError(f"{path}: no such file")
    if path.suffix.lower() == ".csv":
        return read_csv(path), uff.ScanResult(path, [58], [])
    return uff.read(path)


def describe_file(path: str | Path) -> dict:
    """What a UFF/CSV file holds (set types, functions, nodes, units), for messages and tests."""
    records, info = _read(path)
    return {
        "path": str(path), "set_types": info.set_types, "model": uff.model_info(path, info),
        "functions": [{"func_type": r.func_type, "node": r.rsp_node, "dir": r.rsp_dir,
                       "ref_node": r.ref_node, "ref_dir": r.ref_dir, "ordinate": r.ordinate,
                       "units": r.ordinate_units, "points": int(r.data.size), "dx": r.dx,
                       "label": r.label} for r in records],
    }


#: physical quantity (recepfl.units) of the UFF58 ordinate data types
_QUANTITY_OF_TYPE = {DISPLACEMENT: units.DISPLACEMENT, VELOCITY: units.VELOCITY, ACCELERATION: units.ACCELERATION,
                     FORCE: units.FORCE}


def _unit_factor(record: Record, options: "ImportOptions") -> float:
    """SI factor of a record's values from its unit labels (:mod:`recepfl.units`, both halves of an FRF).

    ``options.units`` (``--units``) replaces the file's labels; an empty or ``NONE`` label counts
    as SI; an unknown label is a :class:`DataError` that asks for ``--units``; a channel in volts
    needs its sensitivity (``--force-sensitivity`` N/V, ``--response-sensitivity`` SI/V).
    """
    quantity = _QUANTITY_OF_TYPE.get(record.ordinate)
    given = units.parse_ratio(options.units) if options.units else None
    if record.func_type == FUNC_TIME and quantity == units.FORCE:
        if given is not None and given.force is not None:
            unit = given.force
        elif given is not None and units.lookup(options.units) and units.lookup(options.units).quantity == units.FORCE:
            unit = units.lookup(options.units)
        else:
            unit = _file_unit(record, record.ordinate_units, "force")
        return 1.0 if unit is None else units.channel_factor(unit, units.FORCE, options.force_sensitivity,
                                                             record.where, "--force-sensitivity N_PER_V")
    if quantity is None:
        return 1.0          # refused elsewhere (not a response quantity)
    force_unit = None
    if given is not None:
        response_unit, force_unit = given.response, given.force
    else:
        ratio = None if units.is_absent(record.ordinate_units) else units.parse_ratio(record.ordinate_units)
        if ratio is None:
            response_unit = _file_unit(record, record.ordinate_units, quantity)   # a unit of another quantity
        else:
            response_unit, force_unit = ratio.response, ratio.force
    factor = 1.0 if response_unit is None else units.channel_factor(
        response_unit, quantity, options.response_sensitivity, record.where, "--response-sensitivity SI_PER_V")
    if record.func_type != FUNC_FRF:
        return factor
    if force_unit is None:
        force_unit = _file_unit(record, record.denominator_units, "force")
    if force_unit is not None:
        factor /= units.channel_factor(force_unit, units.FORCE, options.force_sensitivity, record.where,
                                       "--force-sensitivity N_PER_V")
    return factor


def _file_unit(record: Record, label: str, quantity: str):
    """The :class:`~recepfl.units.Unit` of a file label, None when absent; unknown → :class:`DataError`."""
    if units.is_absent(label):
        return None
    unit = units.lookup(label)
    if unit is None:
        raise _unknown_unit(record, label)
    return unit


def _unknown_unit(record: Record, label: str) -> DataError:
    return DataError(f"{record.where}: unit {label!r} is not in recepfl's unit table ({units.known_labels()}): "
                     "name the unit with --units LABEL (e.g. --units g/N)")


def _force_sign(options: "ImportOptions", in_dof: int) -> int:
    """−1 where ``--flip-force`` (all) or ``--flip-force-at`` (these DOFs) inverts the force channel."""
    if options.flip_force or (options.flip_force_at and in_dof in options.flip_force_at):
        return -1
    return 1


def _describe_sets(set_types):
    names = sorted(set(set_types))
    return ", ".join(str(t) for t in names) if names else "none"


def import_files(paths, options: ImportOptions | None = None, progress=None, read=None) -> FrfMatrix:
    """Read UFF/CSV files and assemble the receptance matrix (module docstring for the rules).

    ``read`` (optional) returns ``(records, scan)`` of a path in place of reading the file: the
    records read once and reused (:mod:`recepfl.uncertainty` resamples the hits of time records).
    Raises :class:`InputFileError` / :class:`DataError` naming the file and the problem.
    """
    options = options or ImportOptions()
    paths = [Path(p) for p in paths]
    if not paths:
        raise DataError("no input file given")
    warnings: list[str] = []
    frf_records: list[Record] = []
    coh_records: list[Record] = []
    time_records: list[Record] = []
    for path in paths:
        if progress:
            progress(f"reading {path}")
        records, info = (read or _read)(path)
        if not records:
            model = uff.model_info(path, info) if info.set_types else {}
            held = [f"{model['nodes']} nodes"] if model.get("nodes") else []
            held += [f"units {model['units']['description'] or 'unnamed'}"] if model.get("units") else []
            held += [f"{model['trace_lines']} trace lines"] if model.get("trace_lines") else []
            raise InputFileError(
                f"{path}: no function data (no dataset 58; the file holds datasets {_describe_sets(info.set_types)}"
                + (f": {', '.join(held)}" if held else "") + ")")
        kinds = {r.func_type for r in records}
        usable = kinds & {FUNC_FRF, FUNC_TIME}
        if not usable:
            names = ", ".join(sorted({uff.FUNC_NAMES.get(k, str(k)) for k in kinds}))
            raise InputFileError(f"{path}: no FRF or time sets (its dataset 58 functions are: {names})")
        for r in records:
            if r.func_type == FUNC_FRF:
                frf_records.append(r)
            elif r.func_type == FUNC_COHERENCE:
                coh_records.append(r)
            elif r.func_type == FUNC_TIME:
                time_records.append(r)
            else:
                warnings.append(f"{r.where}: function type {r.func_type} ignored")
        if FUNC_TIME in kinds and not any(r.ordinate == FORCE for r in records if r.func_type == FUNC_TIME) \
                and FUNC_FRF not in kinds:
            responses = [r for r in records if r.func_type == FUNC_TIME]
            quantities = sorted({uff.DATA_TYPE_NAMES.get(r.ordinate, str(r.ordinate)) for r in responses})
            raise DataError(
                f"{path}: {len(responses)} time record(s) of {', '.join(quantities)} but no force channel "
                "(ordinate type 13): an FRF needs the hammer force")

    all_records = frf_records + coh_records + time_records
    lookup = options.dof_map.lookup if options.dof_map else _default_lookup(all_records)
    seen_dofs: set[int] = set()

    def map_dof(r: Record, node: int, direction: int, role: str):
        hit = lookup(node, direction)
        if hit is None:
            if options.ignore_unmapped:
                return None
            raise DataError(
                f"{r.where}: {role} node {node} direction {direction:+d} is not in the DOF map "
                "(give --dof-map NODE:DIR=DOF or --ignore-unmapped)")
        seen_dofs.add(hit[0])
        return hit

    entries: list[Entry] = []
    entries += _frf_entries(frf_records, coh_records, map_dof, options, warnings)
    if time_records:
        entries += _time_entries(time_records, map_dof, options, warnings, progress)
    if options.dof_map:
        absent = sorted({dof for dof, _ in options.dof_map.entries.values()} - seen_dofs)
        if absent:
            where = ", ".join(str(p) for p in paths)
            names = ", ".join(f"DOF {d} (node {n} dir {di})" for (n, di), (d, _) in options.dof_map.entries.items()
                              if d in absent)
            raise DataError(f"{where}: --dof-map asks for {names}, which no record holds")
    matrix = assemble(entries, options, warnings)
    matrix.sources = [str(p) for p in paths]
    return matrix


def _frf_entries(frf_records, coh_records, map_dof, options, warnings) -> list[Entry]:
    entries = []
    coherence_of = {}
    for r in coh_records:
        coherence_of[(r.path, r.rsp_node, abs(r.rsp_dir), r.ref_node, abs(r.ref_dir))] = r
    for r in frf_records:
        if r.ordinate not in QUANTITY:
            raise DataError(
                f"{r.where}: ordinate type {r.ordinate} ({uff.DATA_TYPE_NAMES.get(r.ordinate, 'unknown')}) "
                "is not displacement (8), velocity (11) or acceleration (12)")
        if r.denominator not in (FORCE, 0):
            raise DataError(f"{r.where}: denominator type {r.denominator} is not force (13)")
        if r.denominator == 0:
            warnings.append(f"{r.where}: denominator data type unknown (0), taken as force")
        if r.extra.get("abscissa_type") not in (0, uff.FREQUENCY_AXIS):
            raise DataError(f"{r.where}: FRF abscissa type {r.extra.get('abscissa_type')} is not frequency (18)")
        out = map_dof(r, r.rsp_node, r.rsp_dir, "response")
        inp = map_dof(r, r.ref_node, r.ref_dir, "reference")
        if out is None or inp is None:
            continue
        sign = out[1] * inp[1] * _force_sign(options, inp[0])
        factor = _unit_factor(r, options)
        data = np.asarray(r.data, dtype=complex)
        if sign * factor != 1.0:
            data = data * (sign * factor)
        coh = coherence_of.get((r.path, r.rsp_node, abs(r.rsp_dir), r.ref_node, abs(r.ref_dir)))
        coherence = None
        if coh is not None:
            if coh.data.size != data.size:
                raise DataError(f"{coh.where}: {coh.data.size} lines, its FRF has {data.size}")
            coherence = np.asarray(coh.data.real, dtype=float)
        _check_frequency_axis(r)
        _check_values(r, data, coherence)
        sigma = options.window_decay
        if sigma is None:
            match = _SIGMA_TAG.search(r.extra.get("id2", "") or "")
            sigma = strict_number(match[1], r.where, "id2 field sigma_w", minimum=0.0) if match else 0.0
        entries.append(Entry(out[0], inp[0], np.asarray(r.x, float), data, r.ordinate, coherence,
                             r.where, sigma))
    return entries


# ---------------------------------------------------------------------------------------------
# H1 from time histories
# ---------------------------------------------------------------------------------------------
def group_hits(records: list[Record]) -> list[list[Record]]:
    """Split time records into hits: one force record and its responses.

    Records sharing a load case id belong together; within a load case, each force record
    starts a new hit (file order), taking the responses that follow it.
    """
    by_case: dict[tuple, list[Record]] = {}
    for r in records:
        by_case.setdefault((str(r.path), r.load_case), []).append(r)
    hits = []
    for group in by_case.values():
        forces = [k for k, r in enumerate(group) if r.ordinate == FORCE]
        if not forces:
            raise DataError(f"{group[0].where}: time records of load case {group[0].load_case} have no force "
                            "channel (ordinate type 13)")
        if len(forces) == 1:
            hits.append([group[forces[0]]] + [r for r in group if r.ordinate != FORCE])
            continue
        bounds = forces + [len(group)]
        for a, b in zip(bounds[:-1], bounds[1:]):
            hits.append(group[a:b])
        orphans = group[:forces[0]]
        if orphans:
            raise DataError(f"{orphans[0].where}: response record before any force record of its load case")
    return hits


def force_window(force: np.ndarray, dt: float, length: float | None = None) -> np.ndarray:
    """Force window of each hit: 1 over the pulse (with a margin), 0 elsewhere.

    force : (h, N) real. The pulse is where |f| exceeds 5 % of its peak around the peak; the
    window opens ``max(32, N/200)`` samples before it and closes ``length`` seconds after its
    end (default max(5 % of the record, 32 samples)), with an 8-sample half-cosine taper.
    ``length`` ≤ 0 means no force window (all ones). Returns (h, N) real.
    """
    force = np.atleast_2d(force)
    h, N = force.shape
    if length is not None and length <= 0:
        return np.ones_like(force, dtype=float)
    k = np.arange(N)
    magnitude = np.abs(force)
    peak_idx = np.argmax(magnitude, axis=1)
    peak = magnitude[np.arange(h), peak_idx][:, None]
    below = magnitude < 0.05 * peak
    after = below & (k[None, :] > peak_idx[:, None])
    end = np.where(after.any(axis=1), np.argmax(after, axis=1), N - 1)
    before = below & (k[None, :] < peak_idx[:, None])
    start = np.where(before.any(axis=1), N - 1 - np.argmax(before[:, ::-1], axis=1), 0)
    margin = max(32, N // 200)
    tail = max(int(round(0.05 * N)), 32) if length is None else max(int(round(length / dt)), 1)
    open_at = np.maximum(start - margin, 0)[:, None]
    close_at = np.minimum(end + tail, N - 1)[:, None]
    taper = 8
    window = ((k[None, :] >= open_at) & (k[None, :] <= close_at)).astype(float)
    ramp = (k[None, :] > close_at) & (k[None, :] <= close_at + taper)
    window = np.where(ramp, 0.5 * (1 + np.cos(np.pi * (k[None, :] - close_at) / (taper + 1))), window)
    return window


def hit_warnings(force: np.ndarray, responses: np.ndarray, dt: float, names: list[str], decayed_check: bool) -> list[str]:
    """Double hits, overloads (clipping) and responses not decayed by the record end.

    force : (h, N); responses : (h, c, N); names[k] describes hit k.
    """
    out = []
    h, N = force.shape
    magnitude = np.abs(force)
    peak_idx = np.argmax(magnitude, axis=1)
    peak = magnitude[np.arange(h), peak_idx]
    k = np.arange(N)
    below = (magnitude < 0.05 * peak[:, None]) & (k[None, :] > peak_idx[:, None])
    end = np.where(below.any(axis=1), np.argmax(below, axis=1), N - 1)
    guard = end + np.maximum(end - peak_idx, 1) + 4
    later = (magnitude > 0.2 * peak[:, None]) & (k[None, :] > guard[:, None])
    for j in np.flatnonzero(later.any(axis=1)):
        second = int(np.argmax(later[j]))
        out.append(f"{names[j]}: double hit, a second impact at t = {second * dt:.4g} s "
                   f"({magnitude[j, second] / peak[j]:.0%} of the first)")
    channels = np.concatenate([force[:, None, :], responses], axis=1)
    level = np.max(np.abs(channels), axis=2, keepdims=True)
    at_limit = np.count_nonzero(np.abs(channels) >= level * (1 - 1e-12), axis=2)
    for j, c in zip(*np.nonzero((at_limit >= 3) & (level[..., 0] > 0))):
        which = "force" if c == 0 else f"response channel {c}"
        out.append(f"{names[j]}: overload, the {which} sits at its maximum for {at_limit[j, c]} samples (clipped?)")
    if decayed_check:
        tail = max(N // 20, 1)
        rms_tail = np.sqrt(np.mean(responses[..., -tail:] ** 2, axis=2))
        level_r = np.max(np.abs(responses), axis=2)
        for j, c in zip(*np.nonzero(rms_tail > 0.01 * level_r)):
            out.append(f"{names[j]}: response channel {c + 1} has not decayed by the end of the record "
                       f"({rms_tail[j, c] / level_r[j, c]:.1%} of its peak): leakage; use an exponential window")
    return out


def h1_estimate(force: np.ndarray, responses: np.ndarray, dt: float, exp_window: float = 0.0,
                force_window_length: float | None = None, with_force_spectrum: bool = False):
    """H1 estimate and coherence from several hits at one excitation DOF (windows, then
    :func:`recepfl.spectra.h1_from_spectra`).

    Parameters
    ----------
    force : (h, N) real, force of each hit (N).
    responses : (h, c, N) real, the c response channels of each hit.
    dt : sampling interval (s).
    exp_window : σ_w (1/s) of the exponential window e^{−σ_w t} applied to force and responses
        (t from the record start); the estimate is then H(σ_w + iω).
    force_window_length : see :func:`force_window`.

    Returns
    -------
    freq : (F,) Hz, F = N//2 + 1.
    H1 : (F, c) complex, Σ_h X F* / Σ_h |F|² in the responses' quantity per force.
    coherence : (F, c) real, |Σ X F*|² / (Σ |F|² Σ |X|²).
    force_spectrum : (F,) Σ_h |F|² (windowed force), only with ``with_force_spectrum``.
    """
    force = np.atleast_2d(np.asarray(force, dtype=float))
    responses = np.asarray(responses, dtype=float)
    h, N = force.shape
    t = np.arange(N) * dt
    exp = np.exp(-exp_window * t)
    force_w = force * force_window(force, dt, force_window_length) * exp
    resp_w = responses * exp
    F = np.fft.rfft(force_w, axis=-1)                     # (h, F)
    X = np.fft.rfft(resp_w, axis=-1)                      # (h, c, F)
    H1, coherence, Gff = h1_from_spectra(F, np.swapaxes(X, 1, 2))
    coherence = np.clip(np.nan_to_num(coherence, nan=0.0), 0.0, 1.0)
    freq = np.fft.rfftfreq(N, dt)
    if with_force_spectrum:
        return freq, H1, coherence, Gff
    return freq, H1, coherence


def _time_entries(records, map_dof, options: ImportOptions, warnings, progress) -> list[Entry]:
    hits = group_hits(records)
    by_input: dict[int, list] = {}
    for hit in hits:
        force_rec = hit[0]
        dt, n = force_rec.dx, force_rec.data.size
        if not (np.isfinite(dt) and dt > 0) or n < 2:
            raise DataError(f"{force_rec.where}: the time axis needs at least 2 samples and a positive "
                            f"increment (dt = {dt:g} s, {n} samples)")
        for r in hit:
            peak = float(np.max(np.abs(r.data)))
            if peak >= _MAX_SAMPLE:
                raise DataError(f"{r.where}: a sample of {peak:.3g} is implausible (the H1 sums would overflow)")
        for r in hit[1:]:
            if r.data.size != n or not np.isclose(r.dx, dt, rtol=1e-6):
                raise DataError(f"{r.where}: {r.data.size} samples at dt = {r.dx:g} s, but its force record "
                                f"{force_rec.where} has {n} at dt = {dt:g} s")
            if r.ordinate not in QUANTITY:
                raise DataError(f"{r.where}: response ordinate type {r.ordinate} "
                                f"({uff.DATA_TYPE_NAMES.get(r.ordinate, 'unknown')}) is not displacement, velocity "
                                "or acceleration")
        inp = map_dof(force_rec, force_rec.rsp_node, force_rec.rsp_dir, "force")
        if inp is None:
            continue
        outs = []
        for r in hit[1:]:
            out = map_dof(r, r.rsp_node, r.rsp_dir, "response")
            if out is not None:
                outs.append((out, r))
        if not outs:
            raise DataError(f"{force_rec.where}: a force record with no response record beside it")
        by_input.setdefault(inp[0], []).append((inp[1], force_rec, outs))
    entries = []
    for in_dof, group in sorted(by_input.items()):
        if options.hit_selection is not None:
            group = [group[int(k)] for k in options.hit_selection(in_dof, len(group))]
        layout = [(o[0], r.ordinate) for o, r in group[0][2]]
        n, dt = group[0][1].data.size, group[0][1].dx
        for sign, force_rec, outs in group[1:]:
            if [(o[0], r.ordinate) for o, r in outs] != layout or force_rec.data.size != n \
                    or not np.isclose(force_rec.dx, dt, rtol=1e-6):
                raise DataError(f"{force_rec.where}: this hit at DOF {in_dof} has other channels or another "
                                "record length than the first hit at that DOF")
        force_units = [_unit_factor(f, options) * _force_sign(options, in_dof) for _, f, _ in group]
        force = np.stack([s * u * f.data for (s, f, _), u in zip(group, force_units)])
        responses = np.stack([[o[1] * _unit_factor(r, options) * r.data for o, r in outs]
                              for _, _, outs in group])
        names = [f"{f.where} (hit {k + 1} at DOF {in_dof})" for k, (_, f, _) in enumerate(group)]
        warnings.extend(hit_warnings(force, responses, dt, names, decayed_check=options.exp_window == 0.0))
        freq, H1, coherence, gff = h1_estimate(force, responses, dt, options.exp_window, options.force_window,
                                               with_force_spectrum=True)
        if not (np.all(np.isfinite(H1)) and np.all(np.isfinite(coherence))):
            lines = int(np.count_nonzero(~np.isfinite(H1).all(axis=1)))
            raise DataError(f"{group[0][1].where}: the H1 estimate at DOF {in_dof} is not finite on {lines} line(s): "
                            "the force spectrum is zero there or the samples overflow; check the force channel")
        for c, (out_dof, ordinate) in enumerate(layout):
            entries.append(Entry(out_dof, in_dof, freq, H1[:, c], ordinate, coherence[:, c],
                                 f"{group[0][1].path} (H1 of {len(group)} hit(s) at DOF {in_dof})",
                                 options.exp_window, averages=len(group), force_spectrum=gff))
    return entries


# ---------------------------------------------------------------------------------------------
# assembly
# ---------------------------------------------------------------------------------------------
def receptance_factor(freq: np.ndarray, ordinate: int) -> np.ndarray:
    """(F,) factor that turns an FRF of the given ordinate type into receptance.

    H = X/F (8, factor 1); H = Y/(iω) from mobility Y (11); H = −A/ω² from accelerance A (12)
    (DESIGN.md point 1). ``freq`` in Hz, without the 0 Hz line for 11 and 12.
    """
    omega = 2 * np.pi * np.asarray(freq, dtype=float)
    if ordinate == DISPLACEMENT:
        return np.ones(omega.shape, dtype=complex)
    if ordinate == VELOCITY:
        return 1.0 / (1j * omega)
    if ordinate == ACCELERATION:
        return (-1.0 / omega ** 2).astype(complex)
    raise DataError(f"ordinate type {ordinate} is not displacement, velocity or acceleration")


def to_receptance(freq: np.ndarray, data: np.ndarray, ordinate: int) -> np.ndarray:
    """Receptance from an FRF ``data`` (F, ...) complex of ordinate type 8, 11 or 12."""
    factor = receptance_factor(freq, ordinate)
    return np.asarray(data) * factor.reshape(factor.shape + (1,) * (np.ndim(data) - 1))


def _axis_text(entry: Entry) -> str:
    f = entry.freq
    step = f[1] - f[0] if f.size > 1 else 0.0
    return f"{f.size} lines {f[0]:g}–{f[-1]:g} Hz step {step:g}"


def assemble(entries: list[Entry], options: ImportOptions, warnings: list) -> FrfMatrix:
    """Entries → the receptance matrix over (out_dofs, in_dofs), with reciprocity if asked."""
    if not entries:
        raise DataError("no FRF left after mapping the records to DOFs (every record was unmapped)")
    if options.dofs:
        wanted = set(options.dofs)
        present = {e.out_dof for e in entries} | {e.in_dof for e in entries}
        absent = sorted(wanted - present)
        if absent:
            sources = sorted({e.source.split(",")[0] for e in entries})
            raise DataError(f"{', '.join(sources)}: DOF(s) {', '.join(map(str, absent))} asked for with --dofs "
                            "are in none of the records")
        entries = [e for e in entries if e.out_dof in wanted and e.in_dof in wanted]
    table: dict[tuple[int, int], Entry] = {}
    for e in entries:
        key = (e.out_dof, e.in_dof)
        if key in table:
            raise DataError(f"H[{key[0]},{key[1]}] is measured twice: {table[key].source} and {e.source}")
        table[key] = e
    # frequency axes
    ref = entries[0]
    mismatched = [e for e in entries
                  if e.freq.size != ref.freq.size or not (np.array_equal(e.freq, ref.freq)
                                                          or np.allclose(e.freq, ref.freq, rtol=1e-9, atol=1e-9))]
    freq = ref.freq
    if mismatched:
        if not options.resample:
            bad = mismatched[0]
            raise DataError(f"frequency axes differ: {bad.source} has {_axis_text(bad)}, {ref.source} has "
                            f"{_axis_text(ref)} (use --resample to interpolate onto a common axis)")
        fmin = max(e.freq[0] for e in entries)
        fmax = min(e.freq[-1] for e in entries)
        finest = min(entries, key=lambda e: (e.freq[-1] - e.freq[0]) / max(e.freq.size - 1, 1))
        freq = finest.freq[(finest.freq >= fmin - 1e-12) & (finest.freq <= fmax + 1e-12)]
        if freq.size < 2:
            raise DataError("frequency axes do not overlap: cannot resample onto a common axis")
        for e in entries:
            if e.freq.size != freq.size or not np.allclose(e.freq, freq):
                e.data = np.interp(freq, e.freq, e.data.real) + 1j * np.interp(freq, e.freq, e.data.imag)
                if e.coherence is not None:
                    e.coherence = np.interp(freq, e.freq, e.coherence)
                e.freq = freq
        warnings.append(f"frequency axes resampled onto {freq.size} lines {freq[0]:g}–{freq[-1]:g} Hz")
    sigmas = {round(e.window_decay, 12) for e in entries}
    if len(sigmas) > 1:
        raise DataError(f"the FRFs carry different exponential-window decays {sorted(sigmas)} 1/s: import them "
                        "separately or state one with --window-decay")
    keep = np.ones(freq.size, bool)
    if any(e.ordinate != DISPLACEMENT for e in entries):
        keep = freq > 0.0     # the 0 Hz line has no receptance from A or Y
    freq_out = freq[keep]
    out_dofs = sorted({e.out_dof for e in entries})
    in_dofs = sorted({e.in_dof for e in entries})
    if options.reciprocity:
        union = sorted(set(out_dofs) | set(in_dofs))
        if all((o, i) in table or (i, o) in table for o in union for i in union):
            out_dofs = in_dofs = union
    missing = [(o, i) for o in out_dofs for i in in_dofs if (o, i) not in table]
    filled = []
    if missing and options.reciprocity:
        filled = [(o, i) for o, i in missing if (i, o) in table]
        missing = [(o, i) for o, i in missing if (i, o) not in table]
    if missing:
        names = ", ".join(f"H[{o},{i}]" for o, i in missing)
        hint = "" if options.reciprocity else " (use --reciprocity to fill them from H[j,i] where measured)"
        sources = sorted({e.source.split(",")[0].split(" (")[0] for e in entries})
        raise DataError(f"{', '.join(sources)}: the FRF matrix (outputs {out_dofs}, inputs {in_dofs}) lacks "
                        f"{names}{hint}")
    chosen = [table.get((o, i)) or table[(i, o)] for o in out_dofs for i in in_dofs]
    have_coherence = all(e.coherence is not None for e in entries)
    lines = slice(1, None) if (not keep[0] and keep[1:].all()) else keep     # a slice copies nothing
    native = np.empty((len(chosen), freq_out.size), dtype=complex)          # (E, F), one copy of the data
    for k, e in enumerate(chosen):
        native[k] = e.data[lines]
    ordinates = np.array([e.ordinate for e in chosen])
    for ordinate in (ACCELERATION, VELOCITY):      # receptance in place (displacement stays)
        if np.any(ordinates == ordinate):
            native[ordinates == ordinate] *= receptance_factor(freq_out, ordinate)
    H = np.ascontiguousarray(native.T).reshape(freq_out.size, len(out_dofs), len(in_dofs))
    coherence = None
    if have_coherence:
        coherence = np.ascontiguousarray(np.stack([e.coherence[lines] for e in chosen]).T).reshape(H.shape)
    quantities = {QUANTITY[e.ordinate] for e in chosen}
    averages = max(e.averages for e in chosen)
    if any(e.coherence is not None for e in entries) and not have_coherence:
        warnings.append("coherence is not stored: some FRFs came without it")
    sigma = entries[0].window_decay
    estimator = "H1" if any(e.averages > 1 or "H1" in e.source for e in entries) else "imported"
    window = {"type": "exponential" if sigma > 0 else "none", "decay": sigma,
              "applies_to": "force and response", "by": "import" if estimator == "H1" else "file"}
    if estimator == "H1":
        window["force_window"] = {"type": "rectangular with cosine taper",
                                  "length_after_pulse_s": options.force_window if options.force_window else "auto"}
    force_spectrum = None
    by_input = {}
    for e in chosen:
        if e.force_spectrum is not None and e.freq.size == freq.size:
            by_input.setdefault(e.in_dof, e.force_spectrum[lines])
    if all(d in by_input for d in in_dofs):
        force_spectrum = np.column_stack([by_input[d] for d in in_dofs])
    return FrfMatrix(freq=freq_out, H=H, out_dofs=np.asarray(out_dofs), in_dofs=np.asarray(in_dofs),
                     force_spectrum=force_spectrum,
                     coherence=coherence, window_decay=float(sigma), window=window,
                     quantity="+".join(sorted(quantities)), estimator=estimator,
                     filled=[list(p) for p in filled], warnings=warnings, averages=averages)


# ---------------------------------------------------------------------------------------------
# CSV
# ---------------------------------------------------------------------------------------------
_CSV_COLUMN = re.compile(r"(re|im|coh)\((\d+):([+-]?\d+)/(\d+):([+-]?\d+)\)")
_CSV_QUANTITY = {"receptance": DISPLACEMENT, "displacement": DISPLACEMENT, "mobility": VELOCITY,
                 "velocity": VELOCITY, "accelerance": ACCELERATION, "acceleration": ACCELERATION}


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


def read_csv(path) -> list[Record]:
    """FRF records from a CSV file in recepfl's layout (docs/import.md)."""
    path = Path(path)
    lines, meta, body_start = csv_header(path)
    columns = [c.strip() for c in lines[body_start].split(",")]
    if not columns or columns[0].lower() not in ("freq_hz", "freq", "frequency"):
        raise InputFileError(f"{path}: not a recepfl CSV file (the first column must be freq_hz; see docs/import.md)")
    quantity = meta.get("quantity", "accelerance").lower()
    if quantity not in _CSV_QUANTITY:
        raise InputFileError(f"{path}: quantity {quantity!r} is not one of {', '.join(_CSV_QUANTITY)}")
    ordinate = _CSV_QUANTITY[quantity]
    rows = [line for line in lines[body_start + 1:] if line.strip()]
    if not rows:
        raise InputFileError(f"{path}: zero-length record (no data rows)")
    try:
        table = np.loadtxt(rows, delimiter=",", ndmin=2)
    except ValueError as exc:
        raise InputFileError(f"{path}: unreadable CSV values ({exc})") from None
    if table.shape[1] != len(columns):
        raise InputFileError(f"{path}: {table.shape[1]} values per row but {len(columns)} column names")
    if not np.all(np.isfinite(table)):
        raise InputFileError(f"{path}: holds {np.count_nonzero(~np.isfinite(table))} NaN or Inf value(s)")
    parts: dict[tuple, dict] = {}
    for k, name in enumerate(columns[1:], start=1):
        match = _CSV_COLUMN.fullmatch(name.replace(" ", ""))
        if not match:
            raise InputFileError(f"{path}: column {name!r} is not re(NODE:DIR/NODE:DIR), im(...) or coh(...)")
        key = tuple(int(match[j]) for j in range(2, 6))
        parts.setdefault(key, {})[match[1]] = table[:, k]
    freq = table[:, 0]
    sigma = meta.get("window_decay")
    if sigma is not None:
        sigma = strict_number(sigma, str(path), "header field window_decay", minimum=0.0)
    records = []
    for index, (key, cols) in enumerate(parts.items()):
        if "re" not in cols or "im" not in cols:
            raise InputFileError(f"{path}: FRF {key} needs both re(...) and im(...) columns")
        common = dict(path=path, index=index, rsp_node=key[0], rsp_dir=key[1], ref_node=key[2], ref_dir=key[3],
                      x=freq, extra={"abscissa_type": uff.FREQUENCY_AXIS,
                                     "id2": f"sigma_w={sigma!r}" if sigma else ""})
        records.append(Record(func_type=FUNC_FRF, ordinate=ordinate, denominator=FORCE,
                              data=cols["re"] + 1j * cols["im"], **common))
        if "coh" in cols:
            records.append(Record(func_type=FUNC_COHERENCE, ordinate=0, denominator=0, data=cols["coh"], **common))
    return records
