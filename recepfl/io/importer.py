"""The import stage: files (UFF58 or CSV) → records → entries (FRF sets here, time sets through
:mod:`~recepfl.io.timerecords`) → the assembled matrix (:func:`import_files`)."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from .. import uff, units
from ..errors import DataError, InputFileError
from ..uff import FORCE, FUNC_COHERENCE, FUNC_FRF, FUNC_TIME, Record
from .assemble import QUANTITY, Entry, FrfMatrix, assemble, check_magnitudes, reciprocity_warnings
from .csvfile import read_csv
from .options import ImportOptions, _default_lookup
from .record import (_check_coherence, _check_frequency_axis, _force_sign, _unit_factor, strict_number,
                     unlabelled_units)
from .timerecords import _time_entries

#: window decay written by recepfl synth into the id2 line of a windowed FRF set
_SIGMA_TAG = re.compile(r"sigma_w\s*=\s*(\S*)")


def read_records(path: str | Path) -> tuple[list[Record], list[int]]:
    """Records of one file (UFF or CSV) and the dataset numbers it holds."""
    records, info = read_file(path)
    return records, info.set_types


def read_file(path):
    """``(records, scan)`` of one UFF or CSV file (:func:`recepfl.uff.read`; a CSV through :func:`read_csv`)."""
    path = Path(path)
    if not path.exists():
        raise InputFileError(f"{path}: no such file")
    if path.suffix.lower() == ".csv":
        return read_csv(path), uff.ScanResult(path, [58], [])
    return uff.read(path)


def describe_file(path: str | Path) -> dict:
    """What a UFF/CSV file holds (set types, functions, nodes, units), for messages and tests."""
    records, info = read_file(path)
    return {
        "path": str(path), "set_types": info.set_types, "model": uff.model_info(path, info),
        "functions": [{"func_type": r.func_type, "node": r.rsp_node, "dir": r.rsp_dir,
                       "ref_node": r.ref_node, "ref_dir": r.ref_dir, "ordinate": r.ordinate,
                       "units": r.ordinate_units, "points": int(r.data.size), "dx": r.dx,
                       "label": r.label} for r in records],
    }


def unlabelled_axis(path, records: list[Record]) -> str | None:
    """A warning line for the FRF and time records of one file whose abscissa carries no unit
    label: taken as Hz (time: s); rad/s or ms read so would put every mode 2π or 1000 × off."""
    bare = [r for r in records if r.func_type in (FUNC_FRF, FUNC_TIME)
            and units.is_absent(r.extra.get("abscissa_label", "Hz"))]
    if not bare:
        return None
    kinds = sorted({"Hz" if r.func_type == FUNC_FRF else "s" for r in bare})
    return (f"{path}: {len(bare)} record(s) carry no abscissa unit label: taken as {' and '.join(kinds)} (an axis in "
            "rad/s, rpm or ms would put every f_n 2π, 60 or 1000 × off; the numbers cannot tell)")


def assumed_quantity(path, records: list[Record]) -> str | None:
    """A warning line for a CSV without a ``# quantity =`` line: its FRFs are taken as accelerance
    (receptance read so is −X/ω², 180° off; mobility 90° off)."""
    if not any(r.extra.get("quantity_assumed") for r in records):
        return None
    return (f"{path}: no '# quantity = …' line: the FRFs taken as accelerance ((m/s²)/N); add "
            "'# quantity = receptance' (or mobility) if they are not")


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
    digests: dict[str, str] = {}
    for path in paths:
        if progress:
            progress(f"reading {path}")
        records, info = (read or read_file)(path)
        if getattr(info, "sha256", None):
            digests[str(path)] = info.sha256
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
        for note in (unlabelled_units(path, records, info, options), unlabelled_axis(path, records),
                     assumed_quantity(path, records)):
            if note:
                warnings.append(note)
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

    frf_records, coh_records, time_records = _chosen_records(frf_records, coh_records, time_records, options,
                                                             warnings)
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
    if time_records and options.conjugate:
        raise DataError(f"{time_records[0].where}: --conjugate applies to FRF records; time records have no sign "
                        "convention (H1 follows e^{+iωt}): import them without it")
    if time_records:
        from_time = _time_entries(time_records, map_dof, options, warnings, progress)
        _refuse_frf_and_time_of_one_entry(entries, from_time)
        entries += from_time
    if options.dof_map:
        absent = sorted({dof for dof, _ in options.dof_map.entries.values()} - seen_dofs)
        if absent:
            where = ", ".join(str(p) for p in paths)
            names = ", ".join(f"DOF {d} (node {n} dir {di})" for (n, di), (d, _) in options.dof_map.entries.items()
                              if d in absent)
            raise DataError(f"{where}: --dof-map asks for {names}, which no record holds")
    matrix = assemble(entries, options, warnings)
    check_magnitudes(matrix, entries)
    matrix.warnings.extend(reciprocity_warnings(matrix))
    matrix.sources = [str(p) for p in paths]
    matrix.input_sha256 = digests
    return matrix


def _chosen_records(frf_records, coh_records, time_records, options, warnings):
    """``--records frf|time``: keep one kind of a file holding both a test's FRFs and its time records
    (an export of the processed FRFs with the raw hits, e.g. Simcenter Testlab or PAK throughput with
    FRFs), the other left out with a warning line."""
    if options.records is None or not (frf_records and time_records):
        return frf_records, coh_records, time_records
    if options.records == "frf":
        warnings.append(f"--records frf: {len(time_records)} time record(s) left out (first: {time_records[0].where})")
        return frf_records, coh_records, []
    warnings.append(f"--records time: {len(frf_records)} FRF record(s)"
                    + (f" and {len(coh_records)} coherence record(s)" if coh_records else "")
                    + f" left out (first: {frf_records[0].where})")
    return [], [], time_records


def _refuse_frf_and_time_of_one_entry(frf_entries, time_entries) -> None:
    """An entry given both as an FRF record and by time records (one export holding the FRFs and
    their hits) is refused with the choice that resolves it, before assembly says "measured twice"."""
    measured = {(e.out_dof, e.in_dof): e for e in frf_entries}
    both = [(measured[(e.out_dof, e.in_dof)], e) for e in time_entries if (e.out_dof, e.in_dof) in measured]
    if both:
        frf, hits = both[0]
        more = f" and {len(both) - 1} more" if len(both) > 1 else ""
        raise DataError(f"H[{frf.out_dof},{frf.in_dof}]{more} is given both as an FRF ({frf.source}) and by time records "
                        f"({hits.source}): import one kind, --records frf (the FRFs as exported) or --records time "
                        "(H1 of the hits)")


#: the UFF58 ordinate type of a response quantity of recepfl.units
_ORDINATE_OF = {units.DISPLACEMENT: uff.DISPLACEMENT, units.VELOCITY: uff.VELOCITY, units.ACCELERATION: uff.ACCELERATION}


def _ordinate_from_label(r: Record, options, warnings) -> None:
    """An FRF whose ordinate type is 0 (unknown) or 1 (general) takes its quantity from its unit
    label (``--units`` or the file's ``g/N``, ``mm/s/N`` …), with a warning; without a response
    label it is refused."""
    named = uff.DATA_TYPE_NAMES.get(r.ordinate, "unknown")
    label = options.units or r.ordinate_units
    ratio = None if units.is_absent(label) else units.parse_ratio(label)
    if r.ordinate not in (0, 1) or ratio is None or ratio.response.quantity not in _ORDINATE_OF:
        raise DataError(f"{r.where}: ordinate type {r.ordinate} ({named}) is not displacement (8), velocity (11) or "
                        "acceleration (12)" + ("; name the unit with --units LABEL (e.g. --units m/s2/N): it gives "
                                               "the quantity" if r.ordinate in (0, 1) else ""))
    warnings.append(f"{r.where}: ordinate type {r.ordinate} ({named}) taken as {ratio.response.quantity} from the "
                    f"unit label {label!r}")
    r.ordinate = _ORDINATE_OF[ratio.response.quantity]


def _frf_entries(frf_records, coh_records, map_dof, options, warnings) -> list[Entry]:
    """The FRF records checked (types, dead channel, real data, axis, coherence) as entries, SI and
    signed; their magnitudes are checked on the assembled receptance (:func:`check_magnitudes`)."""
    entries = []
    factors: dict[tuple, float] = {}
    coherence_of = {}
    for r in coh_records:
        key = (r.path, r.rsp_node, abs(r.rsp_dir), r.ref_node, abs(r.ref_dir))
        if key in coherence_of:
            raise DataError(f"{r.where}: a second coherence of this response and reference (the first: "
                            f"{coherence_of[key].where}): leave one out")
        coherence_of[key] = r
    for r in frf_records:
        if r.ordinate == FORCE and r.denominator in QUANTITY:
            raise DataError(f"{r.where}: an inverse FRF (force over {uff.DATA_TYPE_NAMES[r.denominator]}: dynamic "
                            "stiffness, impedance or apparent mass); recepfl needs response over force: export "
                            "the FRF as such")
        if r.ordinate not in QUANTITY:
            _ordinate_from_label(r, options, warnings)
        if r.denominator not in (FORCE, 0):
            raise DataError(f"{r.where}: denominator type {r.denominator} is not force (13)")
        if r.denominator == 0:
            warnings.append(f"{r.where}: denominator data type unknown (0), taken as force")
        if r.extra.get("abscissa_type") not in (0, uff.FREQUENCY_AXIS):
            raise DataError(f"{r.where}: FRF abscissa type {r.extra.get('abscissa_type')} is not frequency (18)")
        # the first lines settle both checks for almost every record (no pass over the data)
        if r.data.size > 1 and r.data.flat[1] == r.data.flat[0] and np.all(r.data == r.data.flat[0]):
            raise DataError(f"{r.where}: the FRF holds {complex(r.data.flat[0]):g} on every line (a dead channel or an "
                            "empty export): fix the channel or leave the record out")
        if not np.iscomplexobj(r.data) or (r.data.flat[0].imag == 0 and not np.any(np.imag(r.data))):
            raise DataError(f"{r.where}: the FRF is real (no imaginary part: a magnitude or dB export?); a modal fit "
                            "needs the complex FRF: export it as real and imaginary parts")
        out = map_dof(r, r.rsp_node, r.rsp_dir, "response")
        inp = map_dof(r, r.ref_node, r.ref_dir, "reference")
        if out is None or inp is None:
            continue
        sign = out[1] * inp[1] * _force_sign(options, inp[0])
        # the SI factor depends on the unit labels and exponents only: computed once per kind of record
        key = (r.func_type, r.ordinate, r.ordinate_units, r.denominator_units, r.extra.get("unit_exponents"),
               tuple(sorted((r.extra.get("uff164") or {}).items())))
        factor = factors.get(key)
        if factor is None:
            factor = factors[key] = _unit_factor(r, options)
        data = np.asarray(r.data, dtype=complex)
        if sign * factor != 1.0:
            data = data * (sign * factor)
        if options.conjugate:
            data = np.conj(data)
        coh = coherence_of.get((r.path, r.rsp_node, abs(r.rsp_dir), r.ref_node, abs(r.ref_dir)))
        coherence = None
        if coh is not None:
            if coh.data.size != data.size:
                raise DataError(f"{coh.where}: {coh.data.size} lines, its FRF has {data.size}")
            coherence = np.asarray(coh.data.real, dtype=float)
        _check_frequency_axis(r)
        if coherence is not None:
            _check_coherence(r, coherence)
        sigma = options.window_decay
        if sigma is None:
            match = _SIGMA_TAG.search(r.extra.get("id2", "") or "")
            sigma = strict_number(match[1], r.where, "id2 field sigma_w", minimum=0.0) if match else 0.0
        entries.append(Entry(out[0], inp[0], np.asarray(r.x, float), data, r.ordinate, coherence,
                             r.where, sigma))
    return entries


