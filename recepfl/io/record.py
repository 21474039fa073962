"""Checks and conversions of one record: strict numbers, its frequency axis and values, the SI
factor of its unit labels and the sign of its force channel."""

from __future__ import annotations

import numpy as np

from .. import units
from ..errors import DataError, InputFileError
from ..uff import ACCELERATION, DISPLACEMENT, FORCE, FUNC_FRF, FUNC_TIME, VELOCITY, Record
from .options import ImportOptions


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
    from ..validate import check_axis

    try:
        check_axis(r.x, r.where, "the frequency axis", min_lines=2)
    except InputFileError as exc:
        raise DataError(str(exc)) from None


def _check_coherence(r: Record, coherence) -> None:
    """Coherence in [0, 1]."""
    if np.any((coherence < 0) | (coherence > 1)):
        k = int(np.argmax((coherence < 0) | (coherence > 1)))
        raise DataError(f"{r.where}: coherence {coherence[k]:.6g} at {r.x[k]:g} Hz is outside [0, 1]")


#: physical quantity (recepfl.units) of the UFF58 ordinate data types
_QUANTITY_OF_TYPE = {DISPLACEMENT: units.DISPLACEMENT, VELOCITY: units.VELOCITY, ACCELERATION: units.ACCELERATION,
                     FORCE: units.FORCE}


def _unit_factor(record: Record, options: "ImportOptions") -> float:
    """SI factor of a record's values from its unit labels (:mod:`recepfl.units`, both halves of an FRF).

    ``options.units`` (``--units``) replaces the file's labels; an empty or ``NONE`` label counts
    as SI, or as the file's dataset 164 unit system by the record's unit exponents
    (:func:`unlabelled_units`); an unknown label is a :class:`DataError` that asks for ``--units``; a channel in volts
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
        if unit is None:
            return 1.0 / _system_factor(record, 0)
        return units.channel_factor(unit, units.FORCE, options.force_sensitivity, record.where,
                                    "--force-sensitivity N_PER_V")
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
    if response_unit is None:
        factor /= _system_factor(record, 0)
    if record.func_type != FUNC_FRF:
        return factor
    if force_unit is None:
        force_unit = _file_unit(record, record.denominator_units, "force")
    if force_unit is not None:
        factor /= units.channel_factor(force_unit, units.FORCE, options.force_sensitivity, record.where,
                                       "--force-sensitivity N_PER_V")
    elif given is None:
        factor *= _system_factor(record, 2)
    return factor


def _system_factor(record: Record, first: int) -> float:
    """File units → SI of an unlabelled half of a record (``first`` 0: ordinate, 2: denominator)
    from its unit exponents and the file's dataset 164 (``record.extra["uff164"]``, set by the
    importer): SI = value / (L^length_exp · F^force_exp), with L and F the 164 factors. 1 when the
    file has no non-SI dataset 164."""
    system = record.extra.get("uff164")
    if not system:
        return 1.0
    length_exp, force_exp = record.extra.get("unit_exponents", (0, 0, 0, 0))[first:first + 2]
    return float(system["length"]) ** length_exp * float(system["force"]) ** force_exp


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


def unlabelled_units(path, records: list[Record], info, options: ImportOptions) -> str | None:
    """What the records of one file without a unit label are taken as; a warning line, or None.

    Without ``--units``, an FRF or time record whose ordinate label is empty or ``NONE`` is in SI
    when the file says so (a dataset 164 of factors 1) — no warning; in the file's dataset 164
    units by the record's unit exponents (records 9–10) when that system is not SI — converted,
    with a warning; a non-SI system and all exponents 0 is a :class:`DataError`; no dataset 164 at
    all: taken as SI, with a warning that names the assumption.
    """
    from .. import uff

    if options.units:
        return None
    bare = [r for r in records if r.func_type in (FUNC_FRF, FUNC_TIME) and units.is_absent(r.ordinate_units)]
    if not bare:
        return None
    system = uff.model_info(path, info).get("units") if 164 in info.set_types else None
    if system is None:
        return (f"{path}: {len(bare)} record(s) carry no unit label and the file no units set (dataset 164): "
                "taken as SI (m, N; accelerance (m/s²)/N); give --units LABEL (e.g. g/N) if they are not")
    if np.isclose(system["length"], 1.0) and np.isclose(system["force"], 1.0):
        return None
    described = f"{system['description'] or 'unnamed'}, length factor {system['length']:g}, force {system['force']:g}"
    if not any(any(r.extra.get("unit_exponents", ())) for r in bare):
        raise DataError(f"{path}: the file's units (dataset 164: {described}) are not SI and its records carry "
                        "no unit label and no unit exponents: name the unit with --units LABEL (e.g. --units mm/s2/N)")
    for r in bare:
        r.extra["uff164"] = system
    return (f"{path}: {len(bare)} record(s) without a unit label converted to SI from the file's units "
            f"(dataset 164: {described}) by their unit exponents")
