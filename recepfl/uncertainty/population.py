"""Plausible measurements: the FRF noise model from the coherence and the bootstrap over hits.

Two sources of a population of "other hammer tests of the same structure" (docs/robust.md):

* **Coherence noise model** (FRF files). The H1 estimate of n averages has the random error
  of Bendat & Piersol: its magnitude and its phase (in rad) each have the normalised standard
  deviation sqrt((1 − γ²)/(2nγ²)), so the complex error of H1 at a line has independent real
  and imaginary parts with variance σ² = (1 − γ²)/(2nγ²) |H|² each (the issue's H1 variance).
  A perturbed FRF is H + σ (z₁ + i z₂) with z standard normal, independent per line and entry
  (the lines of a windowed record are in fact slightly correlated; see docs/robust.md).
  Entries that ``import --reciprocity`` filled from H[j,i] get the perturbation of H[j,i].
* **Bootstrap over hits** (time records). The hits at each excitation DOF are drawn with
  replacement and H1 is recomputed by :func:`recepfl.io.import_files` itself (same windows,
  units, signs and assembly as the import that made frf.h5).

Every draw is a pure function of the data and a seed: sample ``i`` of a run with root entropy
``seed`` uses ``numpy.random.SeedSequence(seed, spawn_key=(i,))`` — the ``i``-th child of
``SeedSequence(seed).spawn(...)`` — so a sample reproduces bit for bit wherever it runs.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from .. import io, store
from ..errors import DataError

#: coherence below this is taken as this (γ² = 0 would give an infinite variance)
COHERENCE_FLOOR = 1e-3


def sample_seed(seed: int, index: int, *extra: int) -> np.random.SeedSequence:
    """The seed sequence of sample ``index`` (and of a sub-stream ``extra``, e.g. a DOF)."""
    return np.random.SeedSequence(int(seed), spawn_key=(int(index), *map(int, extra)))


def h1_standard_deviation(H, coherence, averages: int) -> np.ndarray:
    """σ of the real and of the imaginary part of the H1 error, sqrt((1 − γ²)/(2nγ²)) |H|.

    Parameters
    ----------
    H : (F, n_out, n_in) complex receptance, m/N
    coherence : (F, n_out, n_in) γ² in [0, 1] (floored at :data:`COHERENCE_FLOOR`)
    averages : n, the number of hits averaged into H1

    Returns
    -------
    sigma : (F, n_out, n_in) m/N
    """
    if averages < 1:
        raise DataError(f"the number of averages must be at least 1, got {averages}")
    gamma2 = np.clip(np.asarray(coherence, float), COHERENCE_FLOOR, 1.0)
    return np.sqrt((1.0 - gamma2) / (2.0 * averages * gamma2)) * np.abs(H)


@dataclass(frozen=True)
class CoherenceNoise:
    """The coherence noise model of one frf.h5 (module docstring).

    freq : (F,) Hz; H : (F, n_out, n_in) receptance; sigma : (F, n_out, n_in) from
    :func:`h1_standard_deviation`; filled : (o, i) DOF pairs that reciprocity filled from (i, o).
    """

    freq: np.ndarray
    H: np.ndarray
    sigma: np.ndarray
    out_dofs: np.ndarray
    in_dofs: np.ndarray
    filled: tuple = ()
    averages: int = 1
    assumed: str = ""     #: what was assumed for lack of information (a warning of the run)
    method = "coherence"

    def draw(self, seed: int, index: int) -> np.ndarray:
        """Perturbed receptance (F, n_out, n_in) of sample ``index``."""
        rng = np.random.default_rng(sample_seed(seed, index))
        z = rng.standard_normal((2,) + self.H.shape)
        H = self.H + self.sigma * (z[0] + 1j * z[1])
        out, inp = list(self.out_dofs), list(self.in_dofs)
        for o, i in self.filled:       # a filled entry is the same measurement as its mirror
            H[:, out.index(o), inp.index(i)] = H[:, out.index(i), inp.index(o)]
        return H

    def nominal(self) -> np.ndarray:
        return self.H


@dataclass(frozen=True)
class HitBootstrap:
    """The bootstrap over hits of the time records frf.h5 was imported from.

    records : {path: (records, scan)} read once; options : the import options that reproduce
    frf.h5 (checked by :func:`hit_bootstrap_of`).
    """

    paths: tuple
    records: dict
    options: io.ImportOptions
    freq: np.ndarray
    hits: dict        #: excitation DOF → number of hits
    method = "bootstrap"

    def _import(self, selection) -> np.ndarray:
        options = replace(self.options, hit_selection=selection)
        return io.import_files(self.paths, options, read=lambda path: self.records[str(path)]).H

    def draw(self, seed: int, index: int) -> np.ndarray:
        """H1 of hits drawn with replacement at every excitation DOF (F, n_out, n_in)."""
        def selection(dof, count):
            return np.random.default_rng(sample_seed(seed, index, dof)).integers(0, count, count)
        return self._import(selection)

    def nominal(self) -> np.ndarray:
        return self._import(None)


def coherence_noise_of(frf: store.StoredFile, averages: int | None = None) -> CoherenceNoise:
    """The noise model of a read frf.h5; ``averages`` overrides its ``/frf`` attribute ``averages``."""
    where = str(frf.path)
    if "frf/coherence" not in frf:
        raise DataError(f"{where}: no /frf/coherence, so no noise model: import the FRFs with their "
                        "coherence, or the time records (bootstrap)")
    attrs = frf.group_attrs("frf")
    coherence = np.asarray(frf["frf/coherence"], float)
    assumed = ""
    if averages is None:
        averages = int(attrs.get("averages", 1) or 1)
        if averages < 2 and np.any(coherence < 1 - 1e-9):
            # γ² < 1 needs n ≥ 2 (one hit has γ² ≡ 1); n = 2 is the widest noise model the data allow
            averages = 2
            assumed = (f"{where}: the number of averages behind /frf/coherence is not recorded (a UFF FRF file does "
                       "not say it): assumed n = 2, the widest noise model γ² < 1 allows; give --averages N")
    if not np.all(np.isfinite(coherence)) or np.any((coherence < 0) | (coherence > 1)):
        raise DataError(f"{where}: /frf/coherence holds values outside [0, 1]")
    H = np.asarray(frf["frf/H"], complex)
    try:
        filled = tuple(tuple(int(d) for d in pair) for pair in json.loads(attrs.get("reciprocity_filled", "[]")))
    except (TypeError, ValueError):
        filled = ()
    return CoherenceNoise(np.asarray(frf["frf/freq"], float), H, h1_standard_deviation(H, coherence, averages),
                          np.asarray(frf["frf/out_dofs"]).astype(int), np.asarray(frf["frf/in_dofs"]).astype(int),
                          filled, int(averages), assumed)


def hit_bootstrap_of(frf: store.StoredFile, time_records=None, dof_map: str | None = None) -> HitBootstrap:
    """The hit bootstrap of a frf.h5 made from time records, checked to reproduce its /frf/H.

    The time records are the files frf.h5 names as its inputs (their SHA-256 must match), or
    ``time_records``. The import options are those frf.h5 records (exponential window, force
    window, reciprocity) plus ``dof_map``; the H1 of all hits must equal /frf/H, or the import
    options are not known well enough to resample (a clear error, no silent difference).
    """
    where = str(frf.path)
    attrs = frf.group_attrs("frf")
    if attrs.get("estimator") != "H1" and time_records is None:
        raise DataError(f"{where}: not an H1 estimate from time records (estimator "
                        f"{attrs.get('estimator')!r}): the hit bootstrap needs them; use the coherence noise model")
    if time_records is None:
        time_records = []
        for record in frf.inputs:
            path = Path(record.get("path", ""))
            if not path.is_file():
                raise DataError(f"{where}: its time records {path} are not there: give them with --time-records")
            if record.get("sha256") and store.sha256_of(path) != record["sha256"]:
                raise DataError(f"{where}: {path} has changed since the import (SHA-256 differs)")
            time_records.append(path)
    paths = tuple(Path(p) for p in time_records)
    try:
        window = json.loads(attrs.get("window", "{}"))
    except (TypeError, ValueError):
        window = {}
    force_window = (window.get("force_window") or {}).get("length_after_pulse_s")
    options = io.ImportOptions(
        dof_map=io.DofMap.parse(dof_map) if dof_map else None,
        reciprocity=bool(json.loads(attrs.get("reciprocity_filled", "[]") or "[]")),
        exp_window=float(attrs.get("window_decay", 0.0)) if window.get("by") == "import" else 0.0,
        force_window=force_window if isinstance(force_window, (int, float)) else None, records="time")
    records = {str(p): io.read_file(p) for p in paths}
    counts: dict = {}

    def count(dof, n):
        counts[int(dof)] = int(n)
        return range(n)

    source = HitBootstrap(paths, records, options, np.asarray(frf["frf/freq"], float), counts)
    H = source._import(count)
    if H.shape != frf["frf/H"].shape or not np.allclose(H, frf["frf/H"], rtol=1e-9, atol=0):
        raise DataError(f"{where}: the H1 of its time records ({', '.join(map(str, paths))}) does not reproduce "
                        "/frf/H (an import option frf.h5 does not record, e.g. --dof-map, --units, --flip-force): "
                        "give --dof-map, or use --method coherence")
    if min(counts.values()) < 2:
        raise DataError(f"{where}: a bootstrap over hits needs at least 2 hits per excitation DOF "
                        f"(hits per DOF: {counts})")
    return source
