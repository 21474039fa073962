"""Stepped-sine measurements of the nonlinear structure: first harmonics per step, UFF58 and CSV.

One step of a stepped-sine test is an excitation frequency, the first harmonic (phasor) of the
force at the driven DOF and the first harmonics of the displacements at the measured DOFs.
A phasor is any complex amplitude that force and responses share the convention of: the
identification uses only ratios P_k / F and the modulus |P_d|, so x = Im(P e^{iωt}) (recepfl's,
:mod:`recepfl.nonlinear`) and x = Re(Q e^{iωt}) (Q = −i P) give the same result.

Layouts (docs/import.md, "Stepped-sine data"):

* **UFF58 time records** (whole records per step): function type 1, one load case per step holding
  the force record (ordinate 13) and the response records; the step frequency and the phasors are
  least-squares sines of the records (:func:`sine_frequency`, :func:`sine_phasor`).

* **UFF58** (``stepped.uff``): per sweep (one force level, one direction) one complex record of
  function type 12 (spectrum) or 0 (general; what recepfl writes, in 58b) for the force (ordinate 13, response node = the driven DOF) and one per
  measured DOF (ordinate 8 displacement, 11 velocity or 12 acceleration, converted to
  displacement by 1/(iω) and −1/ω²), complex, with an uneven abscissa holding the step
  frequencies in test order; all records of a sweep share its load case number. Signed
  directions (−3) flip the sign. Node numbers are DOF labels.
* **CSV** (``stepped.csv``): ``# recepfl-stepped-csv 1``, ``# quantity = displacement``,
  ``# force = NODE:DIR`` header lines, then the columns ``sweep,freq_hz,re(F),im(F)`` and
  ``re(NODE:DIR),im(NODE:DIR)`` per measured DOF, one row per step in test order.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import uff
from .errors import DataError, InputFileError
from .io import csv_header, csv_quantity, csv_table, receptance_factor

__all__ = ["SteppedSineData", "FUNC_SPECTRUM", "read_stepped", "write_stepped_uff", "write_stepped_csv",
           "concatenate"]

#: UFF58 function types read as stepped-sine phasors over the step frequencies: 12 (spectrum) and
#: 0 (general, what is written: pyuff writes no type 12)
FUNC_SPECTRUM, FUNC_GENERAL = 12, 0
_RESPONSE_TYPES = (uff.DISPLACEMENT, uff.VELOCITY, uff.ACCELERATION)
_SI = {uff.DISPLACEMENT: ("m",), uff.VELOCITY: ("m/s",), uff.ACCELERATION: ("m/s2", "m/s^2", "m/s²"),
       uff.FORCE: ("n",)}


@dataclass
class SteppedSineData:
    """First harmonics of a stepped-sine test, one row per step in test order.

    Attributes
    ----------
    freq : (S,) excitation frequency, Hz
    force : (S,) complex, force phasor at ``force_dof``, N
    response : (S, m) complex, displacement phasors at ``dofs``, m
    dofs : (m,) int, the measured DOF labels
    force_dof : the driven DOF label
    sweep : (S,) int, sweep number (one force level and direction each)
    source : where the data came from (for messages)
    """

    freq: np.ndarray
    force: np.ndarray
    response: np.ndarray
    dofs: np.ndarray
    force_dof: int
    sweep: np.ndarray
    source: str = "<memory>"

    def __post_init__(self):
        self.freq = np.asarray(self.freq, dtype=float)
        self.force = np.asarray(self.force, dtype=complex)
        self.response = np.asarray(self.response, dtype=complex)
        self.dofs = np.asarray(self.dofs, dtype=int)
        self.sweep = np.asarray(self.sweep, dtype=int)
        S = self.freq.size
        if self.freq.ndim != 1 or S == 0:
            raise DataError(f"{self.source}: no stepped-sine steps")
        if self.force.shape != (S,) or self.response.shape != (S, self.dofs.size) or self.sweep.shape != (S,):
            raise DataError(f"{self.source}: force {self.force.shape}, response {self.response.shape} and "
                            f"sweep {self.sweep.shape} do not match {S} steps × {self.dofs.size} DOFs")
        if len(set(self.dofs.tolist())) != self.dofs.size:
            raise DataError(f"{self.source}: a measured DOF appears twice ({self.dofs.tolist()})")
        for name, value in (("frequency", self.freq), ("force", self.force), ("response", self.response)):
            if not np.all(np.isfinite(value)):
                raise DataError(f"{self.source}: the {name} holds NaN or infinite values")
        if np.any(self.freq <= 0):
            raise DataError(f"{self.source}: step frequencies must be positive")
        if np.any(self.force == 0):
            raise DataError(f"{self.source}: a step has zero force (no excitation)")

    @property
    def receptance(self) -> np.ndarray:
        """(S, m) complex, the measured H_nl = P / F of every step, m/N."""
        return self.response / self.force[:, None]


def concatenate(parts: list[SteppedSineData]) -> SteppedSineData:
    """One data set from several files (same force DOF and measured DOFs; sweeps renumbered)."""
    first = parts[0]
    for k, part in enumerate(parts):
        for earlier in parts[:k]:
            if part.freq.shape == earlier.freq.shape and all(
                    np.allclose(getattr(part, name), getattr(earlier, name), rtol=1e-9, atol=0)
                    for name in ("freq", "force")) and part.response.shape == earlier.response.shape \
                    and np.allclose(part.response, earlier.response, rtol=1e-9, atol=0):
                raise DataError(f"{part.source} holds the same steps as {earlier.source} (the same test twice, "
                                "e.g. its .uff and its .csv): give each test once")
    offset = 0
    sweeps = []
    for part in parts:
        if part.force_dof != first.force_dof or part.dofs.tolist() != first.dofs.tolist():
            raise DataError(f"{part.source}: driven DOF {part.force_dof} and measured DOFs {part.dofs.tolist()} "
                            f"differ from {first.source} ({first.force_dof}, {first.dofs.tolist()})")
        sweeps.append(part.sweep - part.sweep.min() + 1 + offset)
        offset = int(sweeps[-1].max())
    return SteppedSineData(np.concatenate([p.freq for p in parts]), np.concatenate([p.force for p in parts]),
                           np.concatenate([p.response for p in parts]), first.dofs, first.force_dof,
                           np.concatenate(sweeps), ", ".join(p.source for p in parts))


def _check_units(record, where):
    label = record.ordinate_units.strip().lower().replace(" ", "")
    if label in ("", "none") or record.ordinate not in _SI:
        return
    if label not in _SI[record.ordinate]:
        raise InputFileError(f"{where}: unit {record.ordinate_units!r} is not SI "
                             f"({_SI[record.ordinate][0]}); convert the file to SI units")


def sine_phasor(t, x, freq):
    """First harmonic a + i b of x ≈ a sin ωt + b cos ωt + c by least squares (any record length)."""
    omega = 2 * np.pi * freq
    A = np.column_stack([np.sin(omega * t), np.cos(omega * t), np.ones_like(t)])
    coef = np.linalg.lstsq(A, np.asarray(x, float).T, rcond=None)[0]
    return coef[0] + 1j * coef[1]


def sine_frequency(t, x) -> float:
    """The frequency (Hz) of the sine in a record: the FFT peak, refined by the least-squares fit."""
    import scipy.optimize

    x = np.asarray(x, float) - np.mean(x)
    dt = float(t[1] - t[0])
    pad = 8 * x.size
    spectrum = np.abs(np.fft.rfft(x * np.hanning(x.size), n=pad))
    spectrum[0] = 0.0
    peak = np.argmax(spectrum) / (pad * dt)
    df = 1.0 / (x.size * dt)

    def misfit(f):
        omega = 2 * np.pi * f
        A = np.column_stack([np.sin(omega * t), np.cos(omega * t), np.ones_like(t)])
        return float(np.sum((A @ np.linalg.lstsq(A, x, rcond=None)[0] - x) ** 2))

    return float(scipy.optimize.minimize_scalar(misfit, bounds=(peak - df, peak + df), method="bounded",
                                                options={"xatol": 1e-10 * max(peak, 1.0)}).x)


def _load_cases(path: Path, records, what: str, kind: str, axis: str, atol: float):
    """The steps (time records) or sweeps (phasors) of a stepped-sine UFF: one per load case.

    Each holds one force record and responses of displacement, velocity or acceleration (sorted
    by node) on the force record's abscissa (``axis``: the message when not), with units recepfl
    reads, and every case the same DOFs driven at the same one. Returns ([(load case, force
    record, responses)], DOFs, driven DOF); an :class:`InputFileError` naming what is wrong.
    """
    groups: dict[int, list] = {}
    for record in records:
        groups.setdefault(record.load_case, []).append(record)
    cases = []
    dofs = force_dof = None
    for number, group in sorted(groups.items()):
        forces = [r for r in group if r.ordinate == uff.FORCE]
        if len(forces) != 1:
            raise InputFileError(f"{path}: {what} (load case) {number} has {len(forces)} force {kind}records, needs one")
        fr = forces[0]
        _check_units(fr, fr.where)
        responses = sorted((r for r in group if r.ordinate != uff.FORCE), key=lambda r: r.rsp_node)
        for r in responses:
            if r.ordinate not in _RESPONSE_TYPES:
                raise InputFileError(f"{r.where}: ordinate type {r.ordinate} is not displacement, velocity or "
                                     "acceleration")
            if r.x.shape != fr.x.shape or not np.allclose(r.x, fr.x, rtol=1e-9, atol=atol):
                raise InputFileError(f"{r.where}: {axis}")
            _check_units(r, r.where)
        nodes = [r.rsp_node for r in responses]
        if not nodes:
            raise InputFileError(f"{path}: {what} {number} has no response {kind}records")
        if dofs is None:
            dofs, force_dof = nodes, fr.rsp_node
        elif nodes != dofs or fr.rsp_node != force_dof:
            raise InputFileError(f"{path}: {what} {number} measures DOFs {nodes} driven at {fr.rsp_node}, "
                                 f"the first {what} DOFs {dofs} driven at {force_dof}")
        cases.append((number, fr, responses))
    return cases, dofs, force_dof


def _from_time_records(path: Path, records) -> SteppedSineData:
    """One step per load case of UFF58 time records: the force and the responses of that step.

    The step frequency is the force record's (FFT peak refined by least squares); every channel's
    phasor is the least-squares sine at that frequency (with an offset), in the record's time base.
    The version number of the records, when set, is the sweep number.
    """
    cases, dofs, force_dof = _load_cases(path, records, "step", "time ", "its time axis differs from the step's "
                                         "force record", atol=1e-12)
    freq, force, response, sweep = [], [], [], []
    for _, fr, responses in cases:
        t = np.asarray(fr.x, float)
        f = sine_frequency(t, fr.data)
        freq.append(f)
        force.append(sine_phasor(t, fr.data, f) * np.sign(fr.rsp_dir or 1))
        P = sine_phasor(t, np.stack([r.data for r in responses]), f)
        factor = np.array([receptance_factor(np.array([f]), r.ordinate)[0] * np.sign(r.rsp_dir or 1)
                           for r in responses])
        response.append(P * factor)
        sweep.append(fr.version or 1)
    return SteppedSineData(np.array(freq), np.array(force), np.array(response), np.asarray(dofs), int(force_dof),
                           np.array(sweep), str(path))


def _read_uff(path: Path) -> SteppedSineData:
    records, _ = uff.read(path)
    spectra = [r for r in records if r.func_type in (FUNC_SPECTRUM, FUNC_GENERAL) and np.iscomplexobj(r.data)]
    times = [r for r in records if r.func_type == uff.FUNC_TIME]
    if not spectra and times:
        return _from_time_records(path, times)
    if not spectra:
        raise InputFileError(f"{path}: no stepped-sine phasors (complex UFF58 records of function type 0 or 12) "
                             "in the file; see docs/import.md for the layout")
    cases, dofs, force_dof = _load_cases(path, spectra, "sweep", "", "its step frequencies differ from the force "
                                         "record's", atol=0)
    freq, force, response, sweep_ids = [], [], [], []
    for number, fr, responses in cases:
        f = np.asarray(fr.x, dtype=float)
        freq.append(f)
        force.append(np.asarray(fr.data, complex) * np.sign(fr.rsp_dir or 1))
        response.append(np.column_stack([
            np.asarray(r.data, complex) * receptance_factor(f, r.ordinate) * np.sign(r.rsp_dir or 1)
            for r in responses]))
        sweep_ids.append(np.full(f.size, number))
    return SteppedSineData(np.concatenate(freq), np.concatenate(force), np.concatenate(response),
                           np.asarray(dofs), int(force_dof), np.concatenate(sweep_ids), str(path))


_CSV_RESPONSE = re.compile(r"(re|im)\((\d+):([+-]?\d+)\)")
_CSV_QUANTITY = {"displacement": uff.DISPLACEMENT, "velocity": uff.VELOCITY, "acceleration": uff.ACCELERATION}


def _read_csv(path: Path) -> SteppedSineData:
    lines, meta, body = csv_header(path)
    columns = [c.strip().replace(" ", "") for c in lines[body].split(",")]
    if columns[:4] != ["sweep", "freq_hz", "re(F)", "im(F)"]:
        raise InputFileError(f"{path}: not a recepfl stepped-sine CSV (columns must start "
                             "sweep,freq_hz,re(F),im(F); see docs/import.md)")
    ordinate = csv_quantity(path, meta, _CSV_QUANTITY, "displacement")
    match = re.fullmatch(r"(\d+):([+-]?\d+)", meta.get("force", ""))
    if not match:
        raise InputFileError(f"{path}: the header needs '# force = NODE:DIR' (the driven DOF)")
    force_dof, force_dir = int(match[1]), int(match[2])
    table = csv_table(path, lines, body, columns)
    parts: dict[tuple, dict] = {}
    for k, name in enumerate(columns[4:], start=4):
        m = _CSV_RESPONSE.fullmatch(name)
        if not m:
            raise InputFileError(f"{path}: column {name!r} is not re(NODE:DIR) or im(NODE:DIR)")
        parts.setdefault((int(m[2]), int(m[3])), {})[m[1]] = table[:, k]
    if not parts:
        raise InputFileError(f"{path}: no response columns")
    freq = table[:, 1]
    factor = receptance_factor(freq, ordinate) if np.all(freq > 0) else np.ones(freq.size)
    keys = sorted(parts)
    for key in keys:
        if set(parts[key]) != {"re", "im"}:
            raise InputFileError(f"{path}: DOF {key[0]}:{key[1]:+d} needs both re(...) and im(...) columns")
    response = np.column_stack([(parts[key]["re"] + 1j * parts[key]["im"]) * factor * np.sign(key[1] or 1)
                                for key in keys])
    force = (table[:, 2] + 1j * table[:, 3]) * np.sign(force_dir or 1)
    return SteppedSineData(freq, force, response, np.array([key[0] for key in keys]), force_dof,
                           table[:, 0].astype(int), str(path))


def read_stepped(paths) -> SteppedSineData:
    """Stepped-sine data from UFF58 (``.uff``, ``.unv``) or CSV files (module docstring)."""
    if isinstance(paths, (str, Path)):
        paths = [paths]
    parts = []
    for path in map(Path, paths):
        if not path.is_file():
            raise InputFileError(f"{path}: no such file")
        parts.append(_read_csv(path) if path.suffix.lower() == ".csv" else _read_uff(path))
    return parts[0] if len(parts) == 1 else concatenate(parts)


def write_stepped_uff(path, data: SteppedSineData, labels: dict | None = None) -> Path:
    """Write the data as UFF58b records, one group of records per sweep (module docstring).

    Binary (58b), function type 0, uneven abscissa: the step frequencies are stored as doubles
    (an ascii UFF58 header or abscissa keeps 6 digits, too few near a lightly damped resonance).
    """
    sets = []
    labels = labels or {}
    for number in np.unique(data.sweep):
        sel = data.sweep == number
        freq = data.freq[sel]
        text = labels.get(int(number), f"sweep {number}")
        common = dict(func_type=FUNC_GENERAL, abscissa_min=float(freq[0]), abscissa_inc=0.0, binary=True,
                      ref_node=int(data.force_dof), ref_dir=3, load_case=int(number), func_id=int(number),
                      id2="recepfl stepped sine: first harmonics, uneven abscissa = step frequencies")
        records = [uff.dataset_58(data=data.force[sel], rsp_node=int(data.force_dof), rsp_dir=3, ordinate=uff.FORCE,
                                  id1=f"{text}: force", **common)]
        for c, dof in enumerate(data.dofs):
            records.append(uff.dataset_58(data=data.response[sel, c], rsp_node=int(dof), rsp_dir=3,
                                          ordinate=uff.DISPLACEMENT, id1=f"{text}: displacement DOF {dof}", **common))
        for record in records:
            record["abscissa_spacing"] = 0
            record["x"] = freq
            record["abscissa_inc"] = 0.0
        sets.extend(records)
    return uff.write(path, sets)


def write_stepped_csv(path, data: SteppedSineData, comment: str = "") -> Path:
    """Write the data in the stepped-sine CSV layout (module docstring)."""
    path = Path(path)
    columns = ["sweep", "freq_hz", "re(F)", "im(F)"]
    values = [data.sweep.astype(float), data.freq, data.force.real, data.force.imag]
    for c, dof in enumerate(data.dofs):
        columns += [f"re({dof}:+3)", f"im({dof}:+3)"]
        values += [data.response[:, c].real, data.response[:, c].imag]
    header = ["# recepfl-stepped-csv 1", "# quantity = displacement", f"# force = {data.force_dof}:+3"]
    if comment:
        header.append(f"# {comment}")
    with open(path, "w") as handle:
        handle.write("\n".join(header) + "\n" + ",".join(columns) + "\n")
        np.savetxt(handle, np.column_stack(values), delimiter=",", fmt="%.15e")
    return path
