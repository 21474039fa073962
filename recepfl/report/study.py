"""Data of a report: the stage files of a study folder, read once (:class:`Study`).

A study folder holds any of ``frf.h5``, ``modal.h5``, ``sweep.h5``, ``zerodyn.h5``, ``sim.h5``;
``sim_loop.h5`` and ``sim_comp.h5`` (further ``sim`` files: the loop as built with the paper's and the
compensated design) are read like sim.h5. Also the
small readers of stored attributes and the grouping of the closed-loop cases of a sim file, which
decides which time histories are loaded.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .. import store
from ..errors import InputFileError
from .spec import _subset

#: the stage files of a study folder, in pipeline order
KINDS = ("frf", "modal", "sweep", "zerodyn", "sim")
#: further stage files a study folder may hold: name → contract kind
EXTRA_FILES = {"sim_loop": "sim", "sim_comp": "sim", "robust": "robust", "nl": "nl"}


@dataclass
class Study:
    """The stage files found in a study folder (``None`` for the missing ones)."""

    folder: Path
    files: dict = field(default_factory=dict)

    def __getattr__(self, kind):
        if kind in KINDS or kind in EXTRA_FILES:
            return self.files.get(kind)
        raise AttributeError(kind)

    def has(self, *kinds) -> bool:
        return all(self.files.get(k) is not None for k in kinds)

    def missing(self) -> list[str]:
        return [k for k in KINDS if self.files.get(k) is None]


def load_study(folder: str | os.PathLike) -> Study:
    """Read the stage files of ``folder`` (``frf.h5`` … ``sim.h5``); missing ones stay ``None``.

    A file that exists but breaks the contract raises :class:`~recepfl.errors.ContractError`.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise InputFileError(f"{folder}: no such study folder")
    study = Study(folder)
    for kind in KINDS:
        path = folder / f"{kind}.h5"
        if not path.exists():
            study.files[kind] = None
        elif kind == "sim":
            study.files[kind] = _read_sim(path)
        else:
            study.files[kind] = store.read(path, kind)
    for name, kind in EXTRA_FILES.items():
        path = folder / f"{name}.h5"
        # the loop as built and the compensated design: drawn beside the ideal loop (Figs 11–16)
        if kind == "sim":
            study.files[name] = _read_sim(path) if path.exists() else None
            continue
        load = None if kind == "nl" else ["robust/modal", "robust/zerodyn", "robust/summary", "robust/control/fn",
                                          "robust/control/zeta", "robust/closed_loop"]
        study.files[name] = store.read(path, kind, load=load) if path.exists() else None
    from .exported import read_exported  # recepfl export's ctl/controller.json (not an HDF5 stage file)

    study.files["controller"] = read_exported(folder, {name: data for name, data in study.files.items()
                                                       if data is not None and data.kind == "sim"})
    if all(v is None for v in study.files.values()):
        raise InputFileError(f"{folder}: holds none of {', '.join(k + '.h5' for k in KINDS)}")
    mixed = mixed_runs(study)
    if mixed:
        import warnings

        from ..errors import RecepflWarning

        warnings.warn(f"{folder}: its stage files are of different runs ({'; '.join(mixed)}): the report puts "
                      "side by side results of different models — rerun the stages after the file that changed",
                      RecepflWarning, stacklevel=2)
    return study


def mixed_runs(study: Study) -> list[str]:
    """'B.h5 was made from another A.h5' for every stage file B of the folder whose recorded input
    (``inputs``: path and SHA-256) named A.h5 — a stage file of this folder by its name — with
    another SHA-256 than that file has now."""
    names = {f"{kind}.h5" for kind in (*KINDS, *EXTRA_FILES)}
    digests: dict[str, str] = {}
    out = []
    for name, stored in study.files.items():
        if stored is None or not hasattr(stored, "inputs"):
            continue
        for record in stored.inputs:
            base = Path(str(record.get("path", ""))).name
            path = study.folder / base
            if base not in names or base == f"{name}.h5" or not record.get("sha256") or not path.is_file():
                continue
            if base not in digests:
                digests[base] = store.sha256_of(path)
            if record["sha256"] != digests[base]:
                out.append(f"{name}.h5 was made from another {base}")
    return sorted(set(out) | set(_other_models(study)))


def _other_models(study: Study) -> list[str]:
    """'B.h5 was made from another modal.h5' for sweep.h5 (its copy of ``/modal``), zerodyn.h5 and the
    sim files (their ``model_fingerprint``: the controller's model) when they hold another modal
    model than the folder's modal.h5: the files a notebook writes (``to_h5``) record no inputs, and
    a stale zerodyn.h5 names only its sweep.h5."""
    modal = study.files.get("modal")
    if modal is None:
        return []
    ours = store.model_fingerprint(modal)
    out = []
    sweep, zerodyn = study.files.get("sweep"), study.files.get("zerodyn")
    if sweep is not None and store.model_fingerprint(sweep) != ours:
        out.append("sweep.h5 was made from another modal.h5")
    recorded = zerodyn.group_attrs("zerodyn").get("model_fingerprint") if zerodyn is not None else None
    if recorded is not None and recorded != ours:
        out.append("zerodyn.h5 was made from another modal.h5")
    for name in ("sim", *(n for n, kind in EXTRA_FILES.items() if kind == "sim")):
        sim = study.files.get(name)          # its controller's model (sim.h5 of recepfl ≥ session 6)
        recorded = sim.group_attrs("sim").get("model_fingerprint") if sim is not None else None
        if recorded is not None and recorded != ours:
            out.append(f"{name}.h5 was made with a controller from another modal.h5")
    return out


def _read_sim(path: Path):
    """sim.h5, loading the time histories (``t``, ``x``…) only of the cases Figure 15 draws.

    A full test matrix at 10 kHz holds a few hundred MB of time data; the frequency-domain
    datasets and the summary are small and always loaded.
    """
    import h5py

    try:
        with h5py.File(path, "r") as h5:
            group = h5.get("sim/cases")
            names = list(group.keys()) if isinstance(group, h5py.Group) else []
            attrs = {name: (float(group[name].attrs.get("fn_assigned", np.nan)),
                            float(group[name].attrs.get("zeta_assigned", np.nan))) for name in names}
    except OSError as exc:
        raise InputFileError(f"{path}: not an HDF5 file or unreadable ({exc})") from None
    load = ["sim/summary", "sim/open_loop/freq", "sim/open_loop/H1"]
    for name in names:
        load += [f"sim/cases/{name}/freq", f"sim/cases/{name}/H1", f"sim/cases/{name}/coherence",
                 f"sim/cases/{name}/poles", f"sim/cases/{name}/poles_predicted"]   # the last for the exported controller
    if names:
        cases = _group_cases(names, np.array([attrs[n][0] for n in names]), np.array([attrs[n][1] for n in names]))
        load += [f"sim/cases/{cases.names[i]}/" for i in _time_group(cases)[1]]
    return store.read(path, "sim", load=load)



def _attr_values(value) -> list:
    """An attribute that holds a list: stored as an array, a JSON string, a scalar or absent."""
    if value is None:
        return []
    if isinstance(value, str):
        try:
            value = json.loads(value)
        except ValueError:
            return [value]
    return list(np.atleast_1d(value))


def _attr_list(value) -> list[int]:
    return [int(v) for v in _attr_values(value)]



def _attr_list_text(value) -> list[str]:
    return [str(v) for v in _attr_values(value)]


def actuated_text(sim) -> str:
    """The actuated DOFs of a sim file ("1", "1, 3"), as the rig file numbers them."""
    return ", ".join(_attr_list_text(sim.group_attrs("sim").get("actuated_dofs"))) or "1"



# ---- the cases of a sim file


@dataclass
class ClosedLoop:
    """The cases of sim.h5, grouped by assigned natural frequency."""

    names: list[str]
    fn: np.ndarray
    zeta: np.ndarray
    groups: list[tuple[float, list[int]]]  # (f_n, case indices sorted by ζ)


def closed_loop_cases(sim) -> ClosedLoop:
    """The cases of a read sim.h5 (names from its datasets, f_n and ζ from the case attributes)."""
    names = sorted({k.split("/")[2] for k in sim.keys() if k.startswith("sim/cases/") and k.count("/") >= 3})
    fn, zeta = [], []
    for name in names:
        attrs = sim.group_attrs(f"sim/cases/{name}")
        fn.append(float(attrs.get("fn_assigned", np.nan)))
        zeta.append(float(attrs.get("zeta_assigned", np.nan)))
    return _group_cases(names, np.asarray(fn), np.asarray(zeta))


def _group_cases(names, fn, zeta) -> ClosedLoop:
    order = sorted(range(len(names)), key=lambda i: (len(names[i]), names[i]))
    names, fn, zeta = [names[i] for i in order], fn[order], zeta[order]
    groups = []
    for value in np.unique(np.round(fn[np.isfinite(fn)], 6)):
        members = np.flatnonzero(np.isclose(fn, value))
        groups.append((float(value), [int(i) for i in members[np.argsort(zeta[members])]]))
    return ClosedLoop(names, fn, zeta, groups)



def _time_group(cases: ClosedLoop, near_hz: float = 16.0, n_cases: int = 3):
    """The f_n group nearest ``near_hz`` and up to ``n_cases`` of its cases (lowest to highest ζ)."""
    fn, members = min(cases.groups, key=lambda g: abs(g[0] - near_hz))
    return fn, [members[i] for i in _subset(len(members), n_cases)]


def _case(sim, name, what):
    return sim.get(f"sim/cases/{name}/{what}")


def _summary(sim, name):
    return sim.get(f"sim/summary/{name}")


def compute_available(registry: dict, study: Study, label: str, verb: str, errors=(ValueError,)):
    """Run every ``name: (compute, stage files it needs)`` of ``registry`` whose files ``study`` holds.

    Returns ``({name: result}, notes)``: a note ``"<label>: not <verb>, X.h5 missing"`` for each
    left out, ``"<label>: not <verb> (why)"`` for each whose compute raised one of ``errors`` (an
    optional group the stage file does not hold); ``label`` is formatted with ``name``.
    """
    done, notes = {}, []
    for name, (compute, needs) in registry.items():
        missing = [k + ".h5" for k in needs if not study.has(k)]
        what = label.format(name=name)
        if missing:
            notes.append(f"{what}: not {verb}, {', '.join(missing)} missing")
            continue
        try:
            done[name] = compute(study)
        except errors as exc:
            notes.append(f"{what}: not {verb} ({exc})")
    return done, notes
