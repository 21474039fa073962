"""Safe outputs: no input overwritten, no file removed that recepfl did not write, no litter.

Every stage writes through :func:`atomic_file` (one file) or :func:`atomic_folder` (the report
folder, the synth folder):

* the output is checked **before anything is written**: it must not name one of the inputs
  (same path or same file through a link), an existing output must be a regular file (not a
  symbolic link, a folder or a device), its folder must exist;
* the data go to a temporary ``.NAME.<pid>.<random>.tmp`` beside the output and are renamed
  over it only when complete;
* SIGTERM (and SIGHUP) while a temporary exists: the signal handler removes the temporary
  itself, prints ``error: terminated by signal N (nothing was written)`` and ends the process
  with 128 + N (an exception raised from a handler can land in a finaliser or a weakref
  callback, where Python prints it and carries on), ending its forked workers first (simulate
  streams sim.h5 while they run; a worker that inherited the handler just dies by the signal);
  after a SIGKILL, the next run on the same output removes the temporaries of dead processes
  (:func:`remove_stale`);
* a folder output replaces only an empty folder or an earlier output of the same command,
  marked by the file :data:`MARKER` that lists what it wrote (a synth folder by its
  ``synth.json``); a folder holding anything else is refused, never removed.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import shutil
import signal
import tempfile
import threading
from pathlib import Path
from typing import Iterable, Iterator

from .errors import InputFileError

#: file written into every output folder: which command made it and which files it holds
MARKER = ".recepfl-output.json"
#: commands that add their files to a folder (keeping the others) and the file that marks it as theirs
ADDING_MARKS = {"synth": "synth.json", "export": "controller.json"}


class OutputError(InputFileError):
    """The output path is not safe to write (names an input, is a link or a device, ...)."""


def check_output(path: str | os.PathLike, inputs: Iterable[str | os.PathLike] = (), *, folder: bool = False,
                 option: str = "-o", kind: str | None = None) -> Path:
    """Refuse an unsafe output path before anything is computed or written.

    Parameters
    ----------
    path : the output file (or folder when ``folder``).
    inputs : files (or folders) the command reads; the output must be none of them and, for a
        folder output, contain none of them.
    option : the option name used in messages.
    kind : the kind of stage file written (``"frf"`` …): an existing file at ``path`` is replaced
        only when it is an earlier recepfl file of that kind (or empty), never a user's CSV, UFF
        or notes, nor a stage file of another kind (:func:`check_replaceable`).
    """
    path = Path(path)
    if path.is_symlink():
        raise OutputError(f"{path}: {option} names a symbolic link; give the path of a regular "
                          f"{'folder' if folder else 'file'} (the link is not followed or replaced)")
    if path.exists():
        if folder and not path.is_dir():
            raise OutputError(f"{path}: {option} exists and is not a folder; remove it or choose another {option}")
        if not folder and not path.is_file():
            kind = "a folder" if path.is_dir() else "not a regular file (a device, socket or pipe)"
            raise OutputError(f"{path}: {option} exists and is {kind}; give the path of a regular file")
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        raise OutputError(f"{path}: the output folder {parent} does not exist; create it first")
    target = path.resolve()
    for item in inputs:
        if item is None:
            continue
        item = Path(item)
        same = False
        try:
            same = item.exists() and path.exists() and os.path.samefile(item, path)
        except OSError:
            pass
        resolved = item.resolve()
        if same or resolved == target:
            raise OutputError(f"{path}: {option} names the input {item}; write the output to another path")
        if folder and target in resolved.parents:
            raise OutputError(f"{path}: {option} holds the input {item}; write the output to another folder")
    if kind is not None:
        check_replaceable(path, kind, option)
    return path


#: the first bytes of an HDF5 file (without a user block, as recepfl writes them)
HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"


def check_replaceable(path: Path, kind: str, option: str = "-o") -> None:
    """Refuse to replace an existing ``path`` unless it is empty or an earlier recepfl stage file of
    ``kind`` (its root attributes ``schema`` recepfl/… and ``kind``): ``fit frf.h5 -o data.csv`` or
    ``-o sim.h5`` replaced the user's file or an hour of simulation without a word."""
    try:
        if not path.is_file() or path.stat().st_size == 0:
            return
        with open(path, "rb") as handle:
            head = handle.read(len(HDF5_SIGNATURE))
    except OSError:
        return      # unreadable: the rename decides (and fails without touching it)
    fix = f"remove it or choose another {option}"
    if head != HDF5_SIGNATURE:
        raise OutputError(f"{path}: {option} exists and is not a recepfl file (not HDF5): it is not replaced; {fix}")
    import h5py

    try:
        with h5py.File(path, "r") as h5:
            schema, found = h5.attrs.get("schema"), h5.attrs.get("kind")
    except OSError:
        raise OutputError(f"{path}: {option} exists and is an HDF5 file that cannot be read: it is not replaced; {fix}") from None
    schema, found = (v.decode() if isinstance(v, bytes) else v for v in (schema, found))
    if not (isinstance(schema, str) and schema.startswith("recepfl/")):
        raise OutputError(f"{path}: {option} exists and is an HDF5 file that recepfl did not write: it is not replaced; {fix}")
    if found != kind:
        raise OutputError(f"{path}: {option} exists and is a recepfl {found} file, not the {kind} file this stage writes: "
                          f"it is not replaced; {fix}")


def check_text_output(path: str | os.PathLike, head: str, inputs: Iterable[str | os.PathLike] = (),
                      option: str = "--toml") -> Path:
    """A small text output (``identify``'s nl.toml): as :func:`check_output`, and an existing file is
    replaced only when it starts with ``head`` (written by the same command before)."""
    path = check_output(path, inputs, option=option)
    if path.is_file() and path.stat().st_size > 0:
        try:
            with open(path, encoding="utf-8", errors="replace") as handle:
                ours = handle.read(len(head)) == head
        except OSError:
            ours = False
        if not ours:
            raise OutputError(f"{path}: {option} exists and was not written by recepfl (it does not start with "
                              f"{head[:40]!r}…): it is not replaced; remove it or choose another {option}")
    return path


# ---------------------------------------------------------------------------------------------
# temporaries
# ---------------------------------------------------------------------------------------------
#: what follows ``.NAME`` in a temporary's name: ``.<pid>.<random>[.old].tmp``
_TMP_TAIL = r"\.(\d+)\.[A-Za-z0-9_]+(?:\.old)?\.tmp"


def _tmp_pattern(name: str) -> re.Pattern:
    return re.compile(rf"\.{re.escape(name)}{_TMP_TAIL}")


def temporary_of(path: Path) -> tuple[Path, int] | None:
    """(the output it becomes, the pid of the run writing it) when ``path`` is the name of a run's
    temporary ``.NAME.<pid>.<random>.tmp``; None for any other name."""
    match = re.fullmatch(rf"\.(.+){_TMP_TAIL}", path.name)
    return None if match is None else (path.with_name(match[1]), int(match[2]))


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    except OverflowError:
        return False
    return True


def remove_stale(path: str | os.PathLike) -> list[Path]:
    """Remove the temporaries of ``path`` left by killed runs (their process is gone).

    Only names of the form ``.NAME.<pid>.<random>.tmp`` whose process no longer exists are
    removed; a concurrent run's temporary is left alone. Returns what was removed.
    """
    path = Path(path)
    parent = path.parent if str(path.parent) else Path(".")
    pattern = _tmp_pattern(path.name)
    removed = []
    try:
        names = os.listdir(parent)
    except OSError:
        return removed
    for entry in names:
        match = pattern.fullmatch(entry)
        if not match or _alive(int(match[1])):
            continue
        stale = parent / entry
        if stale.is_dir() and not stale.is_symlink():
            shutil.rmtree(stale, ignore_errors=True)
        else:
            with contextlib.suppress(OSError):
                stale.unlink()
        removed.append(stale)
    return removed


def temp_prefix(path: Path) -> str:
    """Prefix of the temporaries of ``path`` (``.NAME.<pid>.``)."""
    return f".{path.name}.{os.getpid()}."


@contextlib.contextmanager
def removed_on_termination(cleanup) -> Iterator[None]:
    """While inside, SIGTERM and SIGHUP call ``cleanup()`` and end the process with 128 + N.

    The handler does the cleanup itself rather than raising an exception: one
    raised from a signal handler can land in a finaliser or a weakref callback, where Python
    prints "Exception ignored …" and the run goes on. An enclosing block's handler (a file
    written inside a temporary folder) is called after ours, so every temporary goes.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    owner = os.getpid()

    def handler(signum, frame):
        if os.getpid() != owner:   # a forked worker (simulate's) inherited the handler: the default
            signal.signal(signum, signal.SIG_DFL)   # action, never the parent's temporary
            os.kill(os.getpid(), signum)
            return
        with contextlib.suppress(BaseException):
            cleanup()
        with contextlib.suppress(BaseException):   # forked workers would outlive the process
            import multiprocessing

            for child in multiprocessing.active_children():
                child.terminate()
        outer = previous.get(signum)
        if callable(outer) and getattr(outer, "_recepfl_cleanup", False):
            outer(signum, frame)
        with contextlib.suppress(OSError):
            os.write(2, f"error: terminated by signal {signum} (nothing was written)\n".encode())
        os._exit(128 + signum)

    handler._recepfl_cleanup = True

    previous = {}
    for sig in (signal.SIGTERM, getattr(signal, "SIGHUP", None)):
        if sig is None:
            continue
        with contextlib.suppress(ValueError, OSError):
            previous[sig] = signal.signal(sig, handler)
    try:
        yield
    finally:
        for sig, old in previous.items():
            with contextlib.suppress(ValueError, OSError):
                signal.signal(sig, old)


def _readable(path) -> None:
    umask = os.umask(0)
    os.umask(umask)
    mode = 0o777 if Path(path).is_dir() else 0o666
    os.chmod(path, mode & ~umask)   # mkstemp/mkdtemp make 0600/0700; a result is as readable as any other


@contextlib.contextmanager
def atomic_file(path: str | os.PathLike, inputs: Iterable[str | os.PathLike] = (), kind: str | None = None) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it over ``path`` when the block succeeds.

    The output is checked first (:func:`check_output`; with ``kind``, an existing file must be an
    earlier stage file of that kind); stale temporaries of dead runs are
    removed; on any exception, SIGINT or SIGTERM the temporary is removed and ``path`` is
    left as it was.
    """
    path = check_output(path, inputs, kind=kind)
    remove_stale(path)
    parent = path.parent if str(path.parent) else Path(".")
    fd, tmp_name = tempfile.mkstemp(prefix=temp_prefix(path), suffix=".tmp", dir=parent)
    os.close(fd)
    with removed_on_termination(lambda: os.unlink(tmp_name)):
        try:
            yield Path(tmp_name)
            _readable(tmp_name)
            check_output(path, inputs, kind=kind)   # still safe (nothing replaced it by a link meanwhile)
            os.replace(tmp_name, path)
        except BaseException:
            with contextlib.suppress(OSError):
                os.unlink(tmp_name)
            raise


# ---------------------------------------------------------------------------------------------
# folders
# ---------------------------------------------------------------------------------------------
def _marker_files(folder: Path, command: str) -> set[str] | None:
    """The files an earlier ``command`` output folder lists in its marker, or None when unmarked."""
    marker = folder / MARKER
    if not marker.is_file():
        return None
    try:
        content = json.loads(marker.read_text())
    except (OSError, ValueError, UnicodeDecodeError):
        return None
    if not isinstance(content, dict) or content.get("command") != command:
        return None
    files = content.get("files")
    if not isinstance(files, list) or not all(isinstance(f, str) for f in files):
        return None
    return set(files) | {MARKER}


def _legacy_report(folder: Path) -> set[str] | None:
    """A report folder written before the marker existed: only figures, tables and its index."""
    index = folder / "index.html"
    try:
        if "<title>recepfl report</title>" not in index.read_text(errors="replace")[:2000]:
            return None
    except OSError:
        return None
    names = set()
    for entry in folder.iterdir():
        if entry.is_symlink() or not entry.is_file() or entry.suffix.lower() not in (".png", ".pdf", ".csv", ".html"):
            return None
        names.add(entry.name)
    return names


def check_folder_output(path: str | os.PathLike, command: str, inputs: Iterable = (), *,
                        replace: bool = True, option: str = "-o") -> Path:
    """Refuse a folder output that would remove or overwrite what ``command`` did not write.

    An existing folder is accepted when it is empty or holds only what an earlier run of
    ``command`` wrote (listed in its :data:`MARKER`). With ``replace`` False (synth), files
    beside the outputs are kept, and only the outputs' own names must be free or earlier outputs.
    """
    path = check_output(path, inputs, folder=True, option=option)
    if not path.is_dir():
        return path
    entries = sorted(os.listdir(path))
    if not entries:
        return path
    ours = _marker_files(path, command)
    if ours is None and command == "report":
        ours = _legacy_report(path)
    if ours is None and not replace and command in ADDING_MARKS and (path / ADDING_MARKS[command]).is_file():
        ours = set()            # an earlier synth/export folder: its other files are kept
    if ours is None:
        raise OutputError(f"{path}: {option} is a folder that is neither empty nor an earlier recepfl {command} "
                          f"output (it holds {entries[0]!r}{' …' if len(entries) > 1 else ''}); "
                          f"nothing is removed: choose a new or empty folder")
    if replace:
        foreign = [e for e in entries if e not in ours]
        if foreign:
            raise OutputError(f"{path}: {option} holds {foreign[0]!r}, which the earlier recepfl {command} did not "
                              f"write; nothing is removed: move it away or choose another folder")
    return path


@contextlib.contextmanager
def atomic_folder(path: str | os.PathLike, command: str, inputs: Iterable = (), *,
                  replace: bool = True) -> Iterator[Path]:
    """Yield a temporary folder beside ``path``; move its files into place when the block succeeds.

    With ``replace`` (report) the whole folder is swapped: the old one, holding only files an
    earlier run wrote (checked by :func:`check_folder_output`), is removed afterwards. Without
    (synth, whose ``synth.json`` marks the folder), the files are moved into ``path`` one by one
    and anything else there is kept.
    """
    inputs = list(inputs)
    path = check_folder_output(path, command, inputs, replace=replace)
    remove_stale(path)
    parent = path.parent if str(path.parent) else Path(".")
    tmp = Path(tempfile.mkdtemp(prefix=temp_prefix(path), suffix=".tmp", dir=parent))
    swap = {"old": None}      # the earlier folder while it is set aside (put back if terminated)

    def cleanup():
        shutil.rmtree(tmp, ignore_errors=True)
        old = swap["old"]
        if old is not None:
            if not path.exists() and (old / path.name).exists():
                os.replace(old / path.name, path)
            shutil.rmtree(old, ignore_errors=True)

    with removed_on_termination(cleanup):
        try:
            yield tmp
            names = sorted(e.name for e in tmp.iterdir())
            check_folder_output(path, command, inputs, replace=replace)
            if replace:
                (tmp / MARKER).write_text(json.dumps({"command": command, "files": names}, indent=1) + "\n")
                _readable(tmp)
                if path.exists():
                    swap["old"] = Path(tempfile.mkdtemp(prefix=temp_prefix(path), suffix=".old.tmp", dir=parent))
                    os.replace(path, swap["old"] / path.name)
                os.replace(tmp, path)
            else:
                path.mkdir(exist_ok=True)
                for name in names:
                    os.replace(tmp / name, path / name)
        finally:
            cleanup()
