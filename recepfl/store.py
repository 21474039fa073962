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

import contextlib
import datetime as _dt
import hashlib
import json
import os
import sys
from pathlib import Path
from typing import Any, Iterable, Mapping

import numpy as np

from . import __version__
from .contract import (PROVENANCE_ATTRS, SCHEMA, SPECS, DatasetSpec, FileSpec, _ShapeView, _spec,  # noqa: F401
                       check)
from .errors import ContractError, InputFileError

def sha256_of(path: str | os.PathLike) -> str:
    """SHA-256 of a file's bytes, read in chunks."""
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for chunk in iter(lambda: handle.read(1 << 20), b""):
            digest.update(chunk)
    return digest.hexdigest()


def provenance(inputs: Iterable[str | os.PathLike] = (), command: str | None = None,
               digests: Mapping[str, str] | None = None) -> dict:
    """The root attributes of a contract file (schema, version, time, command, inputs).

    ``digests`` (path → hex SHA-256) gives inputs already hashed from the bytes that were read
    (``recepfl.io.FrfMatrix.input_sha256``): recorded as they are, without reading the file again.
    """
    if command is None:
        command = _command_line()
    known = {str(Path(k)): v for k, v in (digests or {}).items()}
    records = []
    for path in inputs:
        path = Path(path)
        sha = known.get(str(path))
        records.append({"path": str(path), "sha256": sha if sha else sha256_of(path) if path.is_file() else None})
    return {
        "schema": SCHEMA,
        "recepfl_version": __version__,
        "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "command": command,
        "inputs": json.dumps(records),
    }


def _command_line() -> str:
    return " ".join(["recepfl", *sys.argv[1:]])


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


def write(
    path: str | os.PathLike,
    kind: str,
    datasets: Mapping[str, Any],
    *,
    group_attrs: Mapping[str, Mapping[str, Any]] | None = None,
    inputs: Iterable[str | os.PathLike] = (),
    command: str | None = None,
    validate: bool = True,
    digests: Mapping[str, str] | None = None,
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
    digests : path → SHA-256 of inputs already hashed from the bytes read (:func:`provenance`).

    A numpy array object given under several names (``datasets`` values that are the same
    object, e.g. the time axis shared by every case of sim.h5) is stored once and hard-linked
    under the other names: every name reads as a dataset of its own (:func:`read` reads it
    once). A :class:`Blocks` value is written block by block (a dataset larger than memory).
    Data are stored uncompressed; datasets over 1 MiB in chunks of about 1 MiB. Everything is
    validated before the file is opened (a :class:`Blocks` dataset's values as it is written);
    :func:`writing` writes a file piece by piece instead.
    """
    path = Path(path)
    datasets = {k.strip("/"): v for k, v in datasets.items()}
    group_attrs = {k.strip("/"): v for k, v in (group_attrs or {}).items()}
    if validate:   # a Blocks dataset: its shape here, its values block by block as written
        shapes = {k: (v.shape, v.dtype) if isinstance(v, Blocks) else (np.shape(v), None) for k, v in datasets.items()}
        check(kind, _ShapeView(shapes, {k: v for k, v in datasets.items() if not isinstance(v, Blocks)}),
              group_attrs, where=str(path))
    with writing(path, kind, inputs=inputs, command=command, validate=False, check_blocks=validate,
                 digests=digests) as out:
        written: dict[int, str] = {}
        for name, value in datasets.items():
            first = written.get(id(value))
            if first is not None:   # the same array object again: stored once, hard-linked
                out.link(name, first)
                continue
            if isinstance(value, np.ndarray):
                written[id(value)] = name
            out.add(name, value)
        for group, attrs in group_attrs.items():
            out.group_attrs(group, attrs)
    return path


@contextlib.contextmanager
def writing(path: str | os.PathLike, kind: str, *, inputs: Iterable[str | os.PathLike] = (),
            command: str | None = None, validate: bool = True, check_blocks: bool | None = None,
            digests: Mapping[str, str] | None = None):
    """Write a contract file piece by piece (a stage that streams its results, e.g. simulate's
    cases as they finish): yields a :class:`Writer`; the file gets its provenance first and is
    renamed over ``path`` only when the block ends without an exception (a failed, interrupted
    or terminated run leaves no file, :func:`recepfl.outputs.atomic_file`).

    With ``validate``, every dataset's values are checked as it is added, and the whole file
    (required datasets, shapes, group attributes) when the block ends, before the rename.
    """
    import h5py

    from .outputs import atomic_file

    from concurrent.futures import ThreadPoolExecutor

    path = Path(path)
    inputs = list(inputs)
    with atomic_file(path, inputs, kind) as tmp_name, ThreadPoolExecutor(1, thread_name_prefix="recepfl-sha") as pool:
        # the inputs' SHA-256 computed while the datasets are written (hashlib releases the GIL)
        attrs = pool.submit(provenance, inputs, command if command is not None else _command_line(), digests)
        with h5py.File(tmp_name, "w") as h5:
            h5.attrs["kind"] = kind
            out = Writer(h5, kind, str(path), validate, validate if check_blocks is None else check_blocks)
            yield out
            if validate:
                check(kind, _ShapeView(out.shapes, {}), out.attrs, where=str(path))
            for key, value in attrs.result().items():
                h5.attrs[key] = value


class Writer:
    """The open file of :func:`writing`: :meth:`add` a dataset, :meth:`link` a name to one
    already written (stored once), :meth:`group_attrs`."""

    def __init__(self, h5, kind: str, where: str, validate: bool, check_blocks: bool):
        self._h5, self.kind, self.where = h5, kind, where
        self._validate, self._check_blocks = validate, check_blocks
        self._finite = {ds.path for ds in _spec(kind).datasets if ds.finite} if kind in SPECS else set()
        self.shapes: dict[str, tuple] = {}   #: name → (shape, dtype) of what was written
        self.attrs: dict[str, dict] = {}     #: group → the attributes set

    def add(self, name: str, value) -> None:
        """Store ``value`` (an array, or :class:`Blocks`) under ``name`` now."""
        import h5py

        from .validate import check_values

        name = name.strip("/")
        if isinstance(value, Blocks):
            _write_blocks(self._h5, name, value, self._check_blocks and name in self._finite, self.where)
            self.shapes[name] = (value.shape, value.dtype)
            return
        arr = np.asarray(value)
        if self._validate:
            check_values(self.kind, {name: arr}, {}, tuple(self._finite & {name}), self.where)
        self.shapes[name] = (arr.shape, arr.dtype)
        if arr.dtype.kind == "U":
            arr = arr.astype(h5py.string_dtype())
        if arr.dtype == bool:
            arr = arr.astype(np.uint8)
        # uncompressed: gzip saved 4-10 % of float data and cost most of the write time
        # (benchmarks/RESULTS.md, store); large arrays are chunked (≈ 1 MiB chunks), their whole
        # chunks written as they are (write_direct_chunk, no HDF5 gather pass)
        chunks = _chunks(arr)
        if chunks is None or not arr.flags.c_contiguous or arr.dtype.kind not in "fciu":
            self._h5.create_dataset(name, data=arr, chunks=chunks)
            return
        target = self._h5.create_dataset(name, shape=arr.shape, dtype=arr.dtype, chunks=chunks)
        _store_block(self._h5, target, slice(0, arr.shape[0]), arr, chunks[0])

    def link(self, name: str, existing: str) -> None:
        """``name`` as a hard link to the dataset ``existing`` (written before): stored once."""
        name, existing = name.strip("/"), existing.strip("/")
        self._h5[name] = self._h5[existing]
        self.shapes[name] = self.shapes[existing]

    def group_attrs(self, group: str, attrs: Mapping[str, Any]) -> None:
        """Attributes of ``group`` (``""`` the root), created when missing."""
        group = group.strip("/")
        target = self._h5 if group == "" else self._h5.require_group(group)
        for key, value in attrs.items():
            target.attrs[key] = _attr_value(value)
        self.attrs.setdefault(group, {}).update(attrs)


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
    _refuse_temporary(path)
    try:
        h5 = h5py.File(path, "r")
    except OSError as exc:
        raise InputFileError(f"{path}: not an HDF5 file or unreadable ({exc})") from None
    prefixes = tuple(p.strip("/") for p in load) if load is not None else None
    with h5:
        attrs = {key: _decode(value) for key, value in h5.attrs.items()}
        schema = attrs.get("schema")
        if schema != SCHEMA:
            raise ContractError(_schema_message(path, schema))
        file_kind = attrs.get("kind")
        if kind is not None and file_kind is not None and file_kind != kind:
            made_by = PRODUCERS.get(kind)
            raise ContractError(f"{path}: is a {file_kind} file, expected a {kind} file"
                                + (f" (the output of {made_by})" if made_by else ""))
        kind = kind or file_kind
        if kind not in SPECS:
            raise ContractError(f"{path}: not a recepfl stage file (schema {SCHEMA!r} but kind {file_kind!r}, "
                                f"not one of {', '.join(SPECS)})")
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
    sizes = check(kind, _ShapeView(shapes, datasets), groups, where=str(path))
    return StoredFile(path, kind, datasets, attrs, groups, sizes)


#: the command whose output each kind of stage file is (named when another kind is given)
PRODUCERS = {"frf": "recepfl import", "modal": "recepfl fit", "sweep": "recepfl sweep", "zerodyn": "recepfl zerodyn",
             "sim": "recepfl simulate", "nl": "recepfl identify", "robust": "recepfl robust"}


def _refuse_temporary(path: Path) -> None:
    """Refuse the temporary ``.NAME.<pid>.<random>.tmp`` of a run (:func:`recepfl.outputs.atomic_file`):
    a file still being written, or the remains of a killed run — neither is a checked stage file."""
    from .outputs import _alive, temporary_of

    found = temporary_of(path)
    if found is None:
        return
    target, pid = found
    if _alive(pid):
        raise InputFileError(f"{path}: the temporary file of a recepfl run still writing it (process {pid}), "
                             f"not a stage file: read {target} once that run has finished")
    raise InputFileError(f"{path}: the temporary file of a recepfl run that was killed (process {pid}), not a "
                         f"stage file: rerun the stage that writes {target}")


def _schema_message(path: Path, schema) -> str:
    """Why a file of another ``schema`` attribute is refused: a newer or older recepfl contract, or none."""
    import re

    ours = int(SCHEMA.split("/")[1])
    version = re.fullmatch(r"recepfl/(\d+)", schema) if isinstance(schema, str) else None
    if version is not None and int(version[1]) > ours:
        return (f"{path}: written by a newer recepfl (contract {schema!r}; recepfl {__version__} reads {SCHEMA!r}): "
                "upgrade recepfl, or rerun the stage that wrote it with this one")
    if version is not None:
        return f"{path}: an older recepfl contract ({schema!r}; this recepfl reads {SCHEMA!r}): rerun the stage that wrote it"
    return f"{path}: not a recepfl file (schema {schema!r}, expected {SCHEMA!r})"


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
    rms = float(attrs.get("prediction_error_rms", float("nan")))
    check = f"; H_nl within {100 * rms:.3g} % rms of the steps" if rms == rms else ""
    return [f"{data['nl/freq'].size} stepped-sine steps; {attrs.get('law')} law at DOF {attrs.get('nl_dof')} "
            f"{state}: {values}{check}"]


def _summary_robust(data: StoredFile) -> list[str]:
    a = data.group_attrs("robust")
    return [f"{a.get('samples')} samples ({a.get('method')}, seed {a.get('seed')}): P(zero dynamics unstable) = "
            f"{_short(a.get('p_unstable'))} [{_short(a.get('p_unstable_low'))}, {_short(a.get('p_unstable_high'))}]"]


_SUMMARIES = {"nl": _summary_nl, "robust": _summary_robust, "frf": _summary_frf, "modal": _summary_modal, "sweep": _summary_sweep,
              "zerodyn": _summary_zerodyn, "sim": _summary_sim}
