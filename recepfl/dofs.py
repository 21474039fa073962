"""DOF numbers at the public boundary, array positions inside (the ``index``).

A DOF is named everywhere a user or a file sees it by its **label**: the number in
``/frf/out_dofs`` (and ``/modal/dofs``), i.e. the DOF as the user knows it (``--dof-map
1:3=1,2:3=3,3:3=5`` gives the labels 1, 3, 5). CLI options, TOML files, HDF5 attributes and the
library's arguments and results carry labels; array positions are internal and named
``index``. :func:`index_of` is the one place where a label becomes a position.
"""

from __future__ import annotations

import numpy as np

from .errors import DataError


def index_of(labels, dofs, what: str = "DOF", where: str = "", error: type = DataError) -> np.ndarray:
    """Positions of the DOF ``labels`` in ``dofs`` (the model's labels, e.g. ``/modal/dofs``).

    Parameters
    ----------
    labels : int or sequence of int, DOF numbers as the user knows them
    dofs : (n,) int, the labels of the model's DOFs in array order
    what : how the DOFs are called in messages ("actuated DOF", "nonlinear DOF")
    where : prefix of the messages (the file or option, with its ": ")
    error : the :class:`~recepfl.errors.RecepflError` subclass raised (a bad option: ``ConfigError``)

    Returns
    -------
    index : (k,) int, positions in ``dofs``. Raises ``error`` (:class:`DataError`) naming the label
    and the model's labels when one is not among them.
    """
    dofs = [int(d) for d in np.atleast_1d(dofs)]
    index = []
    for label in np.atleast_1d(labels):
        if isinstance(label, (bool, np.bool_)) or not float(label).is_integer():
            raise error(f"{where}{what} {label!r} is not a DOF number")
        label = int(label)
        if label not in dofs:
            raise error(f"{where}{what} {label} is not one of the model's DOFs {dofs} "
                            "(DOFs are numbered as in /frf/out_dofs)")
        index.append(dofs.index(label))
    return np.asarray(index, dtype=int)


def entry_name(symbol: str, out, inp) -> str:
    """The name of the matrix entry (out, inp) by DOF labels: ``H13`` for one-digit labels, ``H101,205``
    otherwise (``H111`` was both H1,11 and H11,1 on a model of DOFs 1 and 11: the report's panel
    titles, which ``.plot(entry=…)`` looks up, named two entries alike)."""
    out, inp = int(out), int(inp)
    return f"{symbol}{out}{inp}" if out < 10 and inp < 10 else f"{symbol}{out},{inp}"


def label_of(index, dofs) -> list[int]:
    """The labels of the positions ``index`` in ``dofs``."""
    dofs = np.atleast_1d(np.asarray(dofs, dtype=int))
    return [int(dofs[i]) for i in np.atleast_1d(index)]
