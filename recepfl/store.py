"""The HDF5 contract files between stages (DESIGN.md, "The contract between stages").

Every file carries the root attributes ``schema = "recepfl/1"``, ``recepfl_version``,
``created`` (ISO 8601), ``command`` and ``inputs`` (JSON list of ``{"path", "sha256"}``) and is
written atomically: a temporary file in the same folder, renamed over the target only when
complete, so that a failed run leaves no partial output.

Reading validates: a file of another schema, a missing dataset or a wrong shape raises one
:class:`~recepfl.errors.ContractError` naming the file and the problem.

Usage::

    store.write("frf.h5", "frf", {"frf/freq": f, "frf/H": H, ...}, inputs=[...], command=...)
    data = store.read("frf.h5", "frf")
    data["frf/H"], data.attrs["created"], data.group_attrs("frf")
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Mapping

import numpy as np

from . import __version__
from .errors import ContractError, InputFileError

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


def sha256_of(path: str | os.PathLike) -> str:
    """SHA-256 of a file's bytes, read in chunks."""
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for chunk in iter(lambda: handle.read(1 << 20), b""):
            digest.update(chunk)
    return digest.hexdigest()


def provenance(inputs: Iterable[str | os.PathLike] = (), command: str | None = None) -> dict:
    """The root attributes of a contract file (schema, version, time, command, inputs)."""
    if command is None:
        command = " ".join(["recepfl", *sys.argv[1:]])
    records = []
    for path in inputs:
        path = Path(path)
        records.append({"path": str(path), "sha256": sha256_of(path) if path.is_file() else None})
    return {
        "schema": SCHEMA,
        "recepfl_version": __version__,
        "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "command": command,
        "inputs": json.dumps(records),
    }


def _attr_value(value: Any):
    """Convert a Python value into something h5py stores as an attribute."""
    if value is None:
        return "null"
    if isinstance(value, (dict, list, tuple)) and not isinstance(value, np.ndarray):
        if isinstance(value, (list, tuple)) and all(
            isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool) for v in value
        ) and len(value) > 0:
            return np.asarray(value)
        return json.dumps(value)
    if isinstance(value, Path):
        return str(value)
    return value


def _decode(value: Any):
    if isinstance(value, bytes):
        return value.decode()
    if isinstance(value, np.ndarray) and value.dtype.kind in "SO":
        return [v.decode() if isinstance(v, bytes) else v for v in value.tolist()]
    if isinstance(value, np.bool_):
        return bool(value)
    if isinstance(value, np.generic):
        return value.item()
    return value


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


def write(
    path: str | os.PathLike,
    kind: str,
    datasets: Mapping[str, Any],
    *,
    group_attrs: Mapping[str, Mapping[str, Any]] | None = None,
    inputs: Iterable[str | os.PathLike] = (),
    command: str | None = None,
    validate: bool = True,
) -> Path:
    """Write a contract file atomically.

    Parameters
    ----------
    path : output file.
    kind : ``"frf"``, ``"modal"``, ``"sweep"``, ``"zerodyn"`` or ``"sim"``.
    datasets : mapping of dataset path (``"frf/H"``, no leading slash) to array. Extra
        datasets beyond the contract are allowed and stored as given.
    group_attrs : mapping of group path to its attributes (``{"sweep": {"gap": 3.5e-5}}``);
        ``""`` or ``"/"`` addresses the root.
    inputs : files this one was computed from (their SHA-256 is recorded).
    command : the command line; default ``recepfl`` plus ``sys.argv[1:]``.

    A numpy array object given under several names (``datasets`` values that are the same
    object, e.g. the time axis shared by every case of sim.h5) is stored once and hard-linked
    under the other names: every name reads as a dataset of its own (:func:`read` reads it
    once). A :class:`Blocks` value is written block by block (a dataset larger than memory).
    Data are stored uncompressed; datasets over 1 MiB in chunks of about 1 MiB.
    """
    import h5py

    path = Path(path)
    datasets = {k.strip("/"): v for k, v in datasets.items()}
    group_attrs = {k.strip("/"): v for k, v in (group_attrs or {}).items()}
    if validate:   # a Blocks dataset: its shape here, its values block by block as written
        shapes = {k: (v.shape, v.dtype) if isinstance(v, Blocks) else (np.shape(v), None) for k, v in datasets.items()}
        check(kind, _ShapeView(shapes, {k: v for k, v in datasets.items() if not isinstance(v, Blocks)}),
              group_attrs, where=str(path))
        finite = {ds.path for ds in _spec(kind).datasets if ds.finite}
    from .outputs import atomic_file

    with atomic_file(path, inputs) as tmp_name:
        with h5py.File(tmp_name, "w") as h5:
            for key, value in provenance(inputs, command).items():
                h5.attrs[key] = value
            h5.attrs["kind"] = kind
            written: dict[int, str] = {}
            for name, value in datasets.items():
                first = written.get(id(value))
                if first is not None:   # the same array object again: stored once, hard-linked
                    h5[name] = h5[first]
                    continue
                if isinstance(value, np.ndarray):
                    written[id(value)] = name
                if isinstance(value, Blocks):
                    _write_blocks(h5, name, value, validate and name in finite, str(path))
                    continue
                arr = np.asarray(value)
                if arr.dtype.kind == "U":
                    arr = arr.astype(h5py.string_dtype())
                if arr.dtype == bool:
                    arr = arr.astype(np.uint8)
                # uncompressed: gzip saved 4-10 % of float data and cost most of the write time
                # (benchmarks/RESULTS.md, store); large arrays are chunked (≈ 1 MiB chunks)
                h5.create_dataset(name, data=arr, chunks=_chunks(arr))
            for group, attrs in group_attrs.items():
                target = h5 if group in ("", "/") else h5.require_group(group)
                for key, value in attrs.items():
                    target.attrs[key] = _attr_value(value)
    return path


class Blocks:
    """A dataset that :func:`write` fills block by block, never held whole in memory.

    ``shape``, ``dtype`` as the dataset's; ``blocks`` an iterable of (index, array): each array
    is written to ``dataset[index]`` before the next is asked for (so a producer may reuse
    one buffer). A producer that cycles through ``buffers`` ≥ 2 buffers (a block stays valid
    until ``buffers`` − 1 more have been asked for:
    :func:`recepfl.nonlinear.nonlinear_receptance_blocks` has two) lets :func:`write` store one
    block while the next is computed. Validation sees the
    shape and dtype before the file is opened, and the values block by block as they are
    written (a non-finite block fails the write: no file is left)
    """

    def __init__(self, shape, dtype, blocks, buffers: int = 1):
        self.shape = tuple(int(n) for n in shape)
        self.dtype = np.dtype(dtype)
        self.blocks = blocks
        self.buffers = int(buffers)

    def placeholder(self) -> np.ndarray:
        """A zero-byte stand-in of the same shape and dtype (for :func:`check`)."""
        return np.broadcast_to(np.zeros((), dtype=self.dtype), self.shape)


def _write_blocks(h5, name: str, value: Blocks, finite: bool, where: str) -> None:
    """Write a :class:`Blocks` dataset: each block checked finite (when the contract says so),
    then stored by :func:`_store_block`; with a producer of two or more buffers
    (``value.buffers``) a block is stored in a second thread while the next one is computed."""
    from concurrent.futures import ThreadPoolExecutor

    from .validate import check_values

    chunks = _chunks(value.placeholder())
    target = h5.create_dataset(name, shape=value.shape, dtype=value.dtype, chunks=chunks)
    per_chunk = chunks[0] if chunks is not None and chunks[1:] == value.shape[1:] else None
    with ThreadPoolExecutor(1, thread_name_prefix="recepfl-store") as writer:
        pending = None
        for index, block in value.blocks:
            block = np.asarray(block)
            # NaN or ±Inf anywhere makes the sum non-finite (a finite sum overflows only beyond
            # 1e308, far past any plausible value); the exact count is taken only then
            if finite and block.dtype.kind in "fc" and not np.isfinite(block.sum()):
                check_values("", {name: block}, {}, (name,), where)
            if pending is not None:
                pending.result()   # the previous block is stored: its buffer may be reused
            pending = None
            if value.buffers >= 2:
                pending = writer.submit(_store_block, h5, target, index, block, per_chunk)
            else:
                _store_block(h5, target, index, block, per_chunk)
        if pending is not None:
            pending.result()


def _store_block(h5, target, index, block: np.ndarray, per_chunk: int | None) -> None:
    """``target[index] = block``: chunk by chunk with ``write_direct_chunk`` where the block covers
    whole chunks of the first axis (its bytes go to the file as they are: no HDF5 conversion or
    gather pass; an uncompressed chunk is the array's own bytes), else by slice assignment."""
    rows = index if isinstance(index, slice) else None
    first = (rows.start or 0) if rows is not None else 0
    direct = 0
    if (per_chunk and rows is not None and rows.step in (None, 1) and first % per_chunk == 0
            and block.dtype == target.dtype and block.flags.c_contiguous):
        direct = block.shape[0] // per_chunk * per_chunk   # whole chunks (a partial last one by slice)
        for start in range(0, direct, per_chunk):
            target.id.write_direct_chunk((first + start,) + (0,) * (block.ndim - 1), block[start:start + per_chunk])
    if direct == 0:
        target[index] = block
    elif direct < block.shape[0]:
        target[first + direct:first + block.shape[0]] = block[direct:]
    if block.nbytes >= FLUSH_BYTES:
        _release_written(h5)


#: a block of a :class:`Blocks` dataset at least this large is sent to disk and dropped from the
#: page cache once written (:func:`_release_written`)
FLUSH_BYTES = 1 << 25


def _release_written(h5) -> None:
    """Start the write-back of what has been written of ``h5`` and drop what is on disk already
    from the page cache (``posix_fadvise(DONTNEED)``, Linux; elsewhere nothing is done).

    A streamed dataset then holds about two blocks of the page cache instead of growing it by
    the whole file (a sweep larger than memory needs no page cache of its size), and the disk
    writes overlap with the computing of the next block. On the 2-core test machine, a virtual
    machine whose fresh memory pages are slow to touch, 1.4 GB through the page cache took
    3–24 s, this way 1.1–2 s (benchmarks/RESULTS.md, sweep).
    """
    if not hasattr(os, "posix_fadvise"):
        return
    try:
        fd = h5.id.get_vfd_handle()
    except (AttributeError, TypeError, ValueError, RuntimeError):   # a driver without a file descriptor
        return
    if isinstance(fd, int) and fd >= 0:
        os.posix_fadvise(fd, 0, 0, os.POSIX_FADV_DONTNEED)   # dirty pages: write-back started; clean: dropped


def _chunks(arr):
    """Chunk shape of about 1 MiB along the first axis for arrays over 1 MiB, else contiguous."""
    if arr.dtype.kind in "SOU" or arr.ndim == 0 or arr.size * arr.dtype.itemsize <= 1 << 20:
        return None
    pieces = -(-(arr.size * arr.dtype.itemsize) // (1 << 20))   # equal chunks: none partly filled
    return (max(1, -(-arr.shape[0] // pieces)),) + arr.shape[1:]


def model_fingerprint(stored) -> str:
    """SHA-256 of a modal model's poles, residues and DOF labels (``/modal`` of modal.h5 or sweep.h5).

    sweep copies ``/modal`` unchanged, so a zerodyn.h5 records the fingerprint of the model it was
    made from and ``simulate`` can refuse one made for another model.
    """
    digest = hashlib.sha256()
    for name, dtype in (("modal/dofs", "<i8"), ("modal/poles", "<c16"), ("modal/residues", "<c16")):
        digest.update(np.ascontiguousarray(np.asarray(stored[name]), dtype=dtype).tobytes())
    return digest.hexdigest()


class StoredFile:
    """A contract file read into memory: ``f["frf/H"]``, ``f.attrs``, ``f.group_attrs("sweep")``."""

    def __init__(self, path: Path, kind: str, datasets: dict, attrs: dict, groups: dict, sizes: dict):
        self.path = path
        self.kind = kind
        self.datasets = datasets
        self.attrs = attrs
        self._groups = groups
        self.sizes = sizes

    def __getitem__(self, key: str) -> np.ndarray:
        key = key.strip("/")
        try:
            return self.datasets[key]
        except KeyError:
            raise ContractError(f"{self.path}: dataset /{key} is missing") from None

    def __contains__(self, key: str) -> bool:
        return key.strip("/") in self.datasets

    def get(self, key: str, default=None):
        return self.datasets.get(key.strip("/"), default)

    def group_attrs(self, group: str) -> dict:
        return dict(self._groups.get(group.strip("/"), {}))

    def keys(self):
        return self.datasets.keys()

    @property
    def inputs(self) -> list[dict]:
        try:
            return json.loads(self.attrs.get("inputs", "[]"))
        except (TypeError, ValueError):
            return []

    def __repr__(self) -> str:
        return f"StoredFile({str(self.path)!r}, kind={self.kind!r}, {len(self.datasets)} datasets)"


def read(path: str | os.PathLike, kind: str | None = None, *, load: Iterable[str] | None = None) -> StoredFile:
    """Read and validate a contract file.

    Parameters
    ----------
    path : the file.
    kind : the expected kind; ``None`` accepts any kind named in the file's ``kind`` attribute.
    load : dataset path prefixes to read (default all). Validation still sees every shape.
    """
    import h5py

    path = Path(path)
    if not path.exists():
        raise InputFileError(f"{path}: no such file")
    if path.is_dir():
        raise InputFileError(f"{path}: is a folder, not an HDF5 file")
    try:
        h5 = h5py.File(path, "r")
    except OSError as exc:
        raise InputFileError(f"{path}: not an HDF5 file or unreadable ({exc})") from None
    prefixes = tuple(p.strip("/") for p in load) if load is not None else None
    with h5:
        attrs = {key: _decode(value) for key, value in h5.attrs.items()}
        schema = attrs.get("schema")
        if schema != SCHEMA:
            raise ContractError(f"{path}: not a recepfl file (schema {schema!r}, expected {SCHEMA!r})")
        file_kind = attrs.get("kind")
        if kind is not None and file_kind is not None and file_kind != kind:
            raise ContractError(f"{path}: is a {file_kind} file, expected a {kind} file")
        kind = kind or file_kind
        datasets: dict[str, np.ndarray] = {}
        shapes: dict[str, tuple] = {}
        groups: dict[str, dict] = {"": attrs}

        by_address: dict[int, np.ndarray] = {}

        def visit(name, link):
            obj = h5.get(name)
            if isinstance(obj, h5py.Dataset):
                if prefixes is None or name.startswith(prefixes):
                    address = h5py.h5o.get_info(obj.id).addr
                    value = by_address.get(address)
                    if value is None:
                        value = obj[()]
                        if obj.dtype.kind in "SO":
                            value = _decode(np.asarray(value))
                        value = by_address[address] = np.asarray(value)
                    else:    # hard-linked: the array read under its first name, read-only
                        value.flags.writeable = False
                    datasets[name] = value
                shapes[name] = (obj.shape, obj.dtype)
            elif isinstance(obj, h5py.Group):
                groups[name] = {key: _decode(value) for key, value in obj.attrs.items()}

        h5.visititems_links(visit)  # every name, also the hard links to one dataset
    sizes = check(kind, _ShapeView(shapes, datasets), groups, where=str(path)) if kind in SPECS else {}
    return StoredFile(path, kind, datasets, attrs, groups, sizes)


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


def describe(path: str | os.PathLike) -> list[str]:
    """A few readable lines on what a contract file holds (``recepfl inspect``)."""
    data = read(path)
    lines = [f"{data.path}: recepfl {data.kind} file (schema {data.attrs.get('schema')}, "
             f"recepfl {data.attrs.get('recepfl_version')}, created {data.attrs.get('created')})"]
    lines.append(f"  command: {data.attrs.get('command')}")
    for record in data.inputs:
        digest = (record.get("sha256") or "")[:12]
        lines.append(f"  input:   {record.get('path')}" + (f" (sha256 {digest}…)" if digest else ""))
    summary = _SUMMARIES.get(data.kind)
    if summary is not None:
        lines.extend("  " + line for line in summary(data))
    lines.append("  datasets:")
    for name in sorted(data.keys()):
        arr = data[name]
        shape = "×".join(str(s) for s in arr.shape) or "scalar"
        lines.append(f"    /{name}  {shape}  {arr.dtype}")
    for group, attrs in sorted(data._groups.items()):
        if group and attrs:
            text = ", ".join(f"{k}={_short(v)}" for k, v in attrs.items())
            lines.append(f"  /{group} attributes: {text}")
    return lines


def _short(value) -> str:
    if isinstance(value, float):
        return f"{value:.6g}"
    if isinstance(value, np.ndarray):
        return np.array2string(value, precision=4, separator=",", threshold=8)
    text = str(value)
    return text if len(text) < 60 else text[:57] + "…"


def _summary_frf(data: StoredFile) -> list[str]:
    freq = data["frf/freq"]
    out, inp = data["frf/out_dofs"], data["frf/in_dofs"]
    return [f"receptance H: {freq.size} lines, {freq.min():.4g}–{freq.max():.4g} Hz; "
            f"outputs DOF {list(map(int, out))} × inputs DOF {list(map(int, inp))}"]


def _summary_modal(data: StoredFile) -> list[str]:
    lines = [f"{data['modal/poles'].size} modes on DOFs {list(map(int, data['modal/dofs']))}:"]
    for j, (fn, zeta) in enumerate(zip(data["modal/fn"], data["modal/zeta"]), 1):
        lines.append(f"  mode {j}: f_n = {fn:.4f} Hz, zeta = {100 * zeta:.3f} %")
    return lines


def _summary_sweep(data: StoredFile) -> list[str]:
    amp = data["sweep/amplitude"]
    attrs = data.group_attrs("sweep")
    return [f"{amp.size} amplitudes {amp.min():.3g}–{amp.max():.3g} m × {data['sweep/freq'].size} lines; "
            f"nonlinearity at DOF {attrs.get('nl_dof')}, gap {attrs.get('gap')} m, k2 {attrs.get('k2')} N/m, "
            f"eps {attrs.get('eps')}"]


def _summary_zerodyn(data: StoredFile) -> list[str]:
    attrs = data.group_attrs("zerodyn")
    verdict = "STABLE for all amplitudes" if attrs.get("stable") else "UNSTABLE"
    return [f"zero dynamics (actuated DOFs {_short(attrs.get('actuated_dofs'))}): {verdict}; "
            f"max Re(pole) = {_short(attrs.get('max_real_part'))} rad/s at X = {_short(attrs.get('worst_amplitude'))} m"]


def _summary_sim(data: StoredFile) -> list[str]:
    lines = [f"{data['sim/summary/fn_assigned'].size} closed-loop cases:"]
    rows = zip(data["sim/summary/fn_assigned"], data["sim/summary/zeta_assigned"],
               data["sim/summary/fn_identified"], data["sim/summary/zeta_identified"],
               data["sim/summary/saturated"])
    for fa, za, fi, zi, sat in rows:
        lines.append(f"  assigned {fa:6.2f} Hz {100 * za:5.1f} %  →  identified {fi:7.3f} Hz {100 * zi:6.2f} %"
                     + ("  (saturated)" if sat else ""))
    return lines


def _summary_nl(data: StoredFile) -> list[str]:
    attrs = data.group_attrs("nl")
    names = data["nl/param_names"]
    values = ", ".join(f"{n} = {v:.6g}" for n, v in zip(names, data["nl/params"]))
    state = "identified" if attrs.get("identified") else "NOT identified"
    return [f"{data['nl/freq'].size} stepped-sine steps; {attrs.get('law')} law at DOF {attrs.get('nl_dof')} "
            f"{state}: {values}"]


def _summary_robust(data: StoredFile) -> list[str]:
    a = data.group_attrs("robust")
    return [f"{a.get('samples')} samples ({a.get('method')}, seed {a.get('seed')}): P(zero dynamics unstable) = "
            f"{_short(a.get('p_unstable'))} [{_short(a.get('p_unstable_low'))}, {_short(a.get('p_unstable_high'))}]"]


_SUMMARIES = {"nl": _summary_nl, "robust": _summary_robust, "frf": _summary_frf, "modal": _summary_modal, "sweep": _summary_sweep,
              "zerodyn": _summary_zerodyn, "sim": _summary_sim}
