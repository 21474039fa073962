"""``controller.mat``: the fields of ``controller.json`` for MATLAB / Simulink (``scipy.io.savemat``).

The document maps onto MATLAB values one to one: an object becomes a struct, a matrix a double
array, a list of channel objects (``measured``, ``actuated``, poles) a struct of column arrays
(``measured.dof`` is the vector of measured DOF labels), a pole ``{re, im}`` a complex number,
``null`` an empty array. Matrices keep their shape, also when empty (the realisation's blocks
carry their size in ``states``).
"""

from __future__ import annotations

import numpy as np
import scipy.io

#: matrix fields (name of the field → it is a 2-D array even when empty or a single row)
_MATRICES = {"A", "B", "C", "D", "law", "displacement", "velocity", "mass", "sos", "m", "c", "k"}


def _complex(value):
    return isinstance(value, dict) and set(value) == {"re", "im"}


def _columns(items: list) -> dict:
    """A list of objects with the same keys as one struct of column arrays."""
    keys = list(items[0])
    return {key: _mat([item.get(key) for item in items], key) for key in keys}


def _mat(value, key: str = ""):
    if value is None:
        return np.zeros((0, 0))
    if isinstance(value, dict):
        if _complex(value):  # a complex number, or a complex matrix stored as its real and imaginary parts
            if isinstance(value["re"], list):
                return np.asarray(value["re"], float) + 1j * np.asarray(value["im"], float)
            return complex(value["re"], value["im"])
        return {k: _mat(v, k) for k, v in value.items()}
    if isinstance(value, list):
        if value and all(isinstance(v, dict) for v in value):
            if all(_complex(v) for v in value):
                return np.array([complex(v["re"], v["im"]) for v in value])
            return _columns(value)
        if key in _MATRICES:
            return np.array(value, dtype=float).reshape(len(value), -1) if value else np.zeros((0, 0))
        if value and all(isinstance(v, str) for v in value):
            return np.array(value, dtype=object)
        if any(v is None for v in value):
            return np.array([np.nan if v is None else v for v in value], dtype=float)
        if value and all(isinstance(v, int) and not isinstance(v, bool) for v in value):
            return np.array(value, dtype=np.int64)
        return np.array(value, dtype=float) if value else np.zeros((0, 0))
    if isinstance(value, bool):
        return value
    return value


def mat_fields(doc: dict) -> dict:
    """The document as MATLAB values (module docstring)."""
    out = {k: _mat(v, k) for k, v in doc.items()}
    real = out["realisation"]
    for name in ("pre", "post"):  # keep empty blocks' shapes: A (q, q), B (q, nin), C (nout, q)
        block = doc["realisation"][name]
        q = block["states"]
        nout, nin = np.shape(block["D"])
        for key, shape in (("A", (q, q)), ("B", (q, nin)), ("C", (nout, q)), ("D", (nout, nin))):
            real[name][key] = np.asarray(block[key], dtype=float).reshape(shape)
    return out


def write_mat(path, doc: dict) -> None:
    """Write ``controller.mat`` (MATLAB 5 format, one top-level variable per document field)."""
    scipy.io.savemat(path, mat_fields(doc), long_field_names=True, do_compression=True, oned_as="column")


__all__ = ["mat_fields", "write_mat"]
