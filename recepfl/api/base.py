"""What every result object of the public API shares: the stage file it stands for.

A result holds its contract file in memory (a :class:`~recepfl.store.StoredFile`: datasets and
group attributes exactly as ``store.read`` gives them), so that ``to_h5`` writes the file of the
contract, ``from_h5`` reads one back, and the report's figure functions draw it unchanged.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from .. import store


def in_memory(kind: str, datasets: dict, group_attrs: dict | None = None, where: str | None = None) -> store.StoredFile:
    """A validated :class:`~recepfl.store.StoredFile` that was never written.

    The attributes are encoded and decoded as ``store.write`` and ``store.read`` would (lists
    as arrays, JSON strings kept), so in-memory and read-back objects behave the same.
    """
    where = where or f"the computed {kind} result (nothing written)"
    datasets = {k.strip("/"): np.asarray(v) for k, v in datasets.items()}
    groups = {"": {}}
    for group, attrs in (group_attrs or {}).items():
        groups[group.strip("/")] = {key: store._decode(store._attr_value(value)) for key, value in attrs.items()}
    sizes = store.check(kind, datasets, groups, where=where)
    return store.StoredFile(Path(where), kind, datasets, {}, groups, sizes)


class StageResult:
    """Base of the API's result objects: a stage file of ``KIND`` in memory.

    Subclasses set ``KIND`` and implement ``__repr__`` and ``plot``.
    """

    KIND = ""

    def __init__(self, file: store.StoredFile):
        if file.kind != self.KIND:
            raise TypeError(f"{type(self).__name__} holds a {self.KIND} file, not a {file.kind} file")
        self.file = file

    # ---- the stage file
    def _written_groups(self) -> dict:
        return {g: a for g, a in self.file._groups.items() if g not in ("",)}

    def to_h5(self, path: str | os.PathLike, inputs=(), command: str | None = None, digests=None) -> Path:
        """Write the stage file of the contract (atomically, with provenance); returns the path.
        ``digests``: path → SHA-256 of inputs already hashed (:func:`recepfl.store.provenance`)."""
        return store.write(path, self.KIND, self.file.datasets, group_attrs=self._written_groups(),
                           inputs=inputs, command=command or f"recepfl (python API) {type(self).__name__}.to_h5",
                           digests=digests)

    @classmethod
    def from_h5(cls, path: str | os.PathLike):
        """Read a stage file of the contract (validated by :func:`recepfl.store.read`)."""
        return cls(store.read(path, cls.KIND))

    @property
    def attrs(self) -> dict:
        """The attributes of the stage's own group (``/frf``, ``/modal`` …)."""
        return self.file.group_attrs(self.KIND)

    @property
    def warnings(self) -> list[str]:
        """The stage's warnings (its group attribute ``warnings``: a list, or the JSON text of one)."""
        raw = self.attrs.get("warnings", [])
        if isinstance(raw, str):        # a list attribute may come back from the file as its JSON text
            try:
                raw = json.loads(raw)
            except ValueError:
                raw = [raw]
        return [str(w) for w in np.atleast_1d(np.asarray(raw, dtype=object))] if len(raw) else []

    # ---- drawing
    def _study(self, **others):
        from ..report.study import Study

        files = {self.KIND: self.file}
        files.update({k: (v.file if isinstance(v, StageResult) else v) for k, v in others.items() if v is not None})
        return Study(Path(str(self.file.path)).parent, files)


def warn_lines(lines, warn: bool = True) -> None:
    """Each of a result's warning lines as a :class:`~recepfl.errors.RecepflWarning` (what the
    command prints as ``warning:`` lines; a notebook saw none of them), unless ``warn`` is False
    (the CLI, which prints them itself, alike ones grouped)."""
    if not warn:
        return
    import warnings

    from ..errors import RecepflWarning

    for line in lines:
        warnings.warn(line, RecepflWarning, stacklevel=3)


def axes(ax=None):
    """``ax``, or a new Axes of a new pyplot figure (shown inline in Jupyter)."""
    if ax is not None:
        return ax
    import matplotlib.pyplot as plt

    return plt.subplots(layout="constrained")[1]


def draw_spec_panel(spec, index: int, ax=None) -> list:
    """Draw panel ``index`` of a report :class:`~recepfl.report.spec.FigureSpec` on ``ax``; the lines drawn."""
    from ..report.plot import draw_panel

    ax = axes(ax)
    return draw_panel(ax, spec.panels[index])


def panel_index(spec, title: str) -> int:
    """Index of the panel of ``spec`` whose title is ``title`` (ValueError naming the titles when absent)."""
    titles = [p.title for p in spec.panels]
    if title not in titles:
        raise ValueError(f"no panel {title!r}; the figure has {', '.join(titles)}")
    return titles.index(title)


def _whole(value) -> bool:
    """A whole number (an int, or a float without fraction), not a bool."""
    if isinstance(value, (bool, np.bool_)):
        return False
    try:
        return float(value).is_integer()
    except (TypeError, ValueError):
        return False


def dof_position(dofs, dof, what: str = "DOF") -> int:
    """The position (index) of the DOF label ``dof`` in ``dofs``; a clear error when it is not there."""
    from ..errors import DataError

    labels = [int(d) for d in np.asarray(dofs).ravel()]
    if not _whole(dof):         # 3.5 was truncated to DOF 3, True taken as DOF 1
        shown = repr(dof) if isinstance(dof, str) else str(dof)
        raise DataError(f"{what} {shown} is not a DOF number (a whole DOF label, as in /frf/out_dofs)")
    try:
        return labels.index(int(dof))
    except ValueError:
        raise DataError(f"{what} {dof} is not one of the DOFs {labels}") from None
