"""How to read and assemble: :class:`ImportOptions` (the options of ``recepfl import``) and the
record → DOF map (:class:`DofMap`, ``NODE:DIR=DOF``; without one, DOF = node number)."""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Callable, Sequence

from ..errors import DataError
from ..uff import FUNC_TIME, Record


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
    conjugate: bool = False             #: complex-conjugate every FRF record (a tool's e^{−iωt} convention)
    #: files holding both a test's FRFs and its time records: ``"frf"`` reads the FRF (and coherence)
    #: records only, ``"time"`` the time records only; None = both (refused where they measure one entry)
    records: str | None = None
    #: time records: (excitation DOF, number of hits) → indices of the hits to average, with
    #: repetition (a bootstrap resample, :mod:`recepfl.uncertainty`); None = every hit once
    hit_selection: Callable[[int, int], Sequence[int]] | None = None

