"""The contract between stages as data (DESIGN.md, "The contract between stages"): which datasets
each stage file holds, their axes and kinds, and :func:`check`, the validation of a file's
shapes, kinds and values against them (on write and on read, :mod:`recepfl.store`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Mapping

import numpy as np

from .errors import ContractError

SCHEMA = "recepfl/1"

#: Root attributes that every contract file carries.
PROVENANCE_ATTRS = ("schema", "recepfl_version", "created", "command", "inputs")


@dataclass(frozen=True)
class DatasetSpec:
    """One dataset of a contract file.

    ``dims`` names each axis with a symbol (``"F"``, ``"n"``…); a symbol that occurs in several
    datasets of one file must have the same length everywhere. ``kind`` is ``"real"``,
    ``"complex"``, ``"int"``, ``"any"``.
    """

    path: str
    dims: tuple[str, ...]
    kind: str = "real"
    required: bool = True
    #: real and complex values must be finite (NaN marks "not identified" only where False)
    finite: bool = True


@dataclass(frozen=True)
class FileSpec:
    kind: str
    datasets: tuple[DatasetSpec, ...]
    group_attrs: Mapping[str, tuple[str, ...]] = field(default_factory=dict)
    #: groups that must exist with free content (checked loosely)
    groups: tuple[str, ...] = ()


def _ds(path, dims, kind="real", required=True, finite=True):
    return DatasetSpec(path, tuple(dims), kind, required, finite)


_MODAL_DATASETS = (
    _ds("modal/poles", ["P"], "complex"),
    _ds("modal/residues", ["P", "n", "n"], "complex", required=False),   # absent: poles-only fit (issue 9)
    _ds("modal/fn", ["P"]),
    _ds("modal/zeta", ["P"]),
    _ds("modal/dofs", ["n"], "int"),
    _ds("modal/freq", ["Fm"]),
    _ds("modal/dynamic_stiffness/m", ["n", "n"], required=False, finite=False),   # NaN: rows not fitted
    _ds("modal/dynamic_stiffness/c", ["n", "n"], required=False, finite=False),   # NaN: rows not fitted
    _ds("modal/dynamic_stiffness/k", ["n", "n"], required=False, finite=False),   # NaN: rows not fitted
)

SPECS: dict[str, FileSpec] = {
    "frf": FileSpec(
        "frf",
        (
            _ds("frf/freq", ["F"]),
            _ds("frf/H", ["F", "n_out", "n_in"], "complex"),
            _ds("frf/out_dofs", ["n_out"], "int"),
            _ds("frf/in_dofs", ["n_in"], "int"),
            _ds("frf/coherence", ["F", "n_out", "n_in"], required=False),
            _ds("frf/force_spectrum", ["F", "n_in"], required=False),   # H1 imports: Σ|F|² per input (issue 9)
        ),
    ),
    "modal": FileSpec("modal", _MODAL_DATASETS),
    "sweep": FileSpec(
        "sweep",
        (
            _ds("sweep/amplitude", ["A"]),
            _ds("sweep/freq", ["F"]),
            _ds("sweep/H", ["A", "F", "n", "n"], "complex"),
        )
        + _MODAL_DATASETS,
        group_attrs={"sweep": ("nl_dof", "k2", "eps", "gap")},
    ),
    "zerodyn": FileSpec(
        "zerodyn",
        (
            _ds("zerodyn/amplitude", ["A"]),
            _ds("zerodyn/poles", ["A", "P"], "complex", finite=False),   # NaN: a branch lost
            _ds("zerodyn/freq", ["F"]),
            _ds("zerodyn/H", ["A", "F", "p", "p"], "complex"),
        ),
        group_attrs={"zerodyn": ("stable", "max_real_part", "worst_amplitude", "actuated_dofs")},
    ),
    "nl": FileSpec(
        "nl",
        (
            _ds("nl/freq", ["S"]),
            _ds("nl/force", ["S"], "complex"),
            _ds("nl/response", ["S", "m"], "complex"),
            _ds("nl/dofs", ["m"], "int"),
            _ds("nl/amplitude", ["S"]),
            _ds("nl/N", ["S", "m"], "complex"),
            _ds("nl/N_step", ["S"], "complex"),
            _ds("nl/param_names", ["P"], "any"),
            _ds("nl/params", ["P"], finite=False),                    # NaN: k2, eps not identified
            _ds("nl/ci_jacobian", ["P", "two"], finite=False),        # NaN: not identified
            _ds("nl/ci_bootstrap", ["P", "two"], finite=False),       # NaN: not identified, no bootstrap
            _ds("nl/check/H_model", ["S", "m"], "complex", finite=False),   # NaN: no model identified
        ),
        group_attrs={"nl": ("law", "nl_dof", "force_dof", "identified", "gap", "k2", "eps")},
    ),
    "sim": FileSpec(
        "sim",
        (
            _ds("sim/summary/fn_assigned", ["C"]),
            _ds("sim/summary/zeta_assigned", ["C"]),
            _ds("sim/summary/fn_identified", ["C"], finite=False),       # NaN: a diverged case
            _ds("sim/summary/zeta_identified", ["C"], finite=False),
            _ds("sim/summary/saturated", ["C"], "any"),
            _ds("sim/summary/max_abs_u", ["C"], finite=False),
        ),
        groups=("sim/cases",),
    ),
    # recepfl robust (docs/robust.md): S samples, P modes, A amplitudes, Q quantile levels
    "robust": FileSpec(
        "robust",
        (
            _ds("robust/samples/index", ["S"], "int"),
            _ds("robust/samples/ok", ["S"], "any"),
            _ds("robust/modal/fn", ["S", "P"]),
            _ds("robust/modal/zeta", ["S", "P"]),
            _ds("robust/zerodyn/amplitude", ["A"]),
            _ds("robust/zerodyn/margin", ["S", "A"]),
            _ds("robust/zerodyn/stable", ["S"], "any"),
            _ds("robust/summary/levels", ["Q"]),
            _ds("robust/summary/fn", ["Q", "P"]),
            _ds("robust/summary/zeta", ["Q", "P"]),
            _ds("robust/summary/margin", ["Q", "A"]),
            _ds("robust/closed_loop/zeta", ["S", "C"], required=False),
            _ds("robust/closed_loop/fn", ["S", "C"], required=False),
        ),
        group_attrs={"robust": ("method", "samples", "seed", "p_unstable", "p_unstable_low", "p_unstable_high")},
    ),
}


def check(kind: str, datasets: Mapping[str, np.ndarray], group_attrs: Mapping[str, Mapping] | None = None,
          where: str = "<memory>") -> dict[str, int]:
    """Validate datasets (and group attributes) against the spec of ``kind``.

    Returns the size of every dimension symbol. Raises :class:`ContractError`.
    """
    spec = _spec(kind)
    sizes: dict[str, int] = {}
    origin: dict[str, str] = {}
    for ds in spec.datasets:
        if ds.path not in datasets:
            if ds.required:
                raise ContractError(f"{where}: not a valid {kind} file: dataset /{ds.path} is missing")
            continue
        arr = np.asarray(datasets[ds.path])
        if arr.ndim != len(ds.dims):
            raise ContractError(
                f"{where}: dataset /{ds.path} has {arr.ndim} dimension(s), expected {len(ds.dims)} "
                f"({', '.join(ds.dims)})"
            )
        if ds.kind == "complex" and not np.iscomplexobj(arr) and arr.dtype.kind not in "fi":
            raise ContractError(f"{where}: dataset /{ds.path} must be complex, not {arr.dtype}")
        if ds.kind in ("real", "int") and np.iscomplexobj(arr):
            raise ContractError(f"{where}: dataset /{ds.path} must be real, not complex")
        for axis, (symbol, length) in enumerate(zip(ds.dims, arr.shape)):
            if symbol in sizes and sizes[symbol] != length:
                raise ContractError(
                    f"{where}: dataset /{ds.path} axis {axis} has length {length}, but /{origin[symbol]} "
                    f"gives {symbol} = {sizes[symbol]}"
                )
            sizes.setdefault(symbol, length)
            origin.setdefault(symbol, ds.path)
    for group, names in spec.group_attrs.items():
        attrs = (group_attrs or {}).get(group, {})
        missing = [name for name in names if name not in attrs]
        if missing:
            raise ContractError(
                f"{where}: group /{group} lacks the attribute(s) {', '.join(missing)}"
            )
    from .validate import check_values

    loaded = datasets._loaded if isinstance(datasets, _ShapeView) else datasets
    check_values(kind, loaded, group_attrs or {}, tuple(ds.path for ds in spec.datasets if ds.finite), where)
    return sizes


def _spec(kind: str) -> FileSpec:
    try:
        return SPECS[kind]
    except KeyError:
        raise ValueError(f"unknown contract file kind {kind!r}; known: {', '.join(SPECS)}") from None


class _ShapeView(Mapping):
    """Mapping used by :func:`check` on read: dataset path → object with ``shape`` and ``dtype``."""

    def __init__(self, shapes, loaded):
        self._shapes = shapes
        self._loaded = loaded

    def __getitem__(self, key):
        if key in self._loaded:
            return self._loaded[key]
        shape, dtype = self._shapes[key]
        return np.broadcast_to(np.zeros((), dtype=dtype), shape)

    def __iter__(self):
        return iter(self._shapes)

    def __len__(self):
        return len(self._shapes)

    def __contains__(self, key):
        return key in self._shapes
