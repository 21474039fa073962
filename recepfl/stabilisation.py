"""Stabilisation diagram of the global RFP poles and the choice of the physical poles.

For each model order N the poles in the band are compared with those of order N − 1
(nearest in frequency) and classified (the ``/modal/stabilisation/status`` codes):

    0  new
    1  stable in frequency          |Δf| / f ≤ tol_freq
    2  … and in damping             |Δζ| / ζ ≤ tol_damping
    3  … and in residue (vector)    ‖Δr‖ / ‖r‖ ≤ tol_residue, r the residues of the pole in all FRFs

Physical poles are those of status 3 with 0 < ζ < 1 that recur over several orders: the
candidates are clustered in frequency (a gap wider than tol_freq separates two clusters) and
a cluster found in at least ``min_stable`` orders is a mode. ``--near`` picks, for each
given frequency, the cluster (or, failing that, the physical-looking pole) nearest to it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .errors import FitError
from .lsfd import modal_constants
from .modal import natural_frequency_damping

NEW, FREQUENCY, DAMPING, RESIDUE = 0, 1, 2, 3


@dataclass(frozen=True)
class Tolerances:
    """User tolerances of the stabilisation diagram (relative)."""

    freq: float = 0.01
    damping: float = 0.05
    residue: float = 0.05
    min_stable: int = 3


@dataclass
class Diagram:
    """Poles per model order, NaN-padded, with their stability status.

    Attributes
    ----------
    orders : (O,) int, numbers of modes of the denominator
    poles : (O, Pmax) complex, poles in the band (Im > 0) sorted by frequency, NaN-padded
    status : (O, Pmax) int8, 0–3 as in the module docstring (−1 padding)
    residues : (O, Pmax, K) complex, residues of each pole in the K FRFs (NaN-padded)
    """

    orders: np.ndarray
    poles: np.ndarray
    status: np.ndarray
    residues: np.ndarray = field(repr=False)

    def fn_zeta(self) -> tuple[np.ndarray, np.ndarray]:
        """(O, Pmax) natural frequencies (Hz) and damping ratios of the diagram's poles (NaN padding)."""
        return natural_frequency_damping(self.poles)


def build_diagram(freq, H, order_poles, band, tolerances: Tolerances, *, residuals: bool = False) -> Diagram:
    """Classify the poles of every order (:class:`recepfl.rfp.OrderPoles`) against the previous order.

    Parameters
    ----------
    freq : (F,) Hz, band lines;  H : (F, K) complex FRFs
    band : (fmin, fmax) Hz — poles outside are dropped
    """
    fmin, fmax = band
    kept = []
    for roots in order_poles.poles:
        f = np.abs(roots) / (2 * np.pi)
        kept.append(roots[(f >= fmin) & (f <= fmax)])
    O = len(kept)
    K = np.asarray(H).shape[1]
    Pmax = max([p.size for p in kept] + [1])
    poles = np.full((O, Pmax), np.nan + 1j * np.nan)
    residues = np.full((O, Pmax, K), np.nan + 1j * np.nan)
    status = np.full((O, Pmax), -1, dtype=np.int8)
    for o, roots in enumerate(kept):  # loop over model orders; each step vectorised
        if roots.size == 0:
            continue
        poles[o, : roots.size] = roots
        residues[o, : roots.size] = modal_constants(freq, H, roots, residuals=residuals, fast=True,
                                                         synthesise=False).residues
        status[o, : roots.size] = NEW
    fn, zeta = natural_frequency_damping(poles)
    for o in range(1, O):
        n_now, n_prev = kept[o].size, kept[o - 1].size
        if n_now == 0 or n_prev == 0:
            continue
        f_now, f_prev = fn[o, :n_now], fn[o - 1, :n_prev]
        nearest = np.argmin(np.abs(f_now[:, None] - f_prev[None, :]), axis=1)
        df = np.abs(f_now - f_prev[nearest]) / f_now
        with np.errstate(divide="ignore", invalid="ignore"):
            dz = np.abs(zeta[o, :n_now] - zeta[o - 1, nearest]) / np.abs(zeta[o, :n_now])
            r_now, r_prev = residues[o, :n_now], residues[o - 1, nearest]
            dr = np.linalg.norm(r_now - r_prev, axis=1) / np.linalg.norm(r_now, axis=1)
        s = np.zeros(n_now, dtype=np.int8)
        ok_f = df <= tolerances.freq
        ok_z = ok_f & (dz <= tolerances.damping)
        ok_r = ok_z & (dr <= tolerances.residue)
        s[ok_f] = FREQUENCY
        s[ok_z] = DAMPING
        s[ok_r] = RESIDUE
        status[o, :n_now] = s
    return Diagram(orders=np.asarray(order_poles.orders), poles=poles, status=status, residues=residues)


@dataclass
class Cluster:
    """Stable physical-looking poles of one mode across orders."""

    members: np.ndarray  # (M, 2) int: (order index, pole index)
    fn: float            # median natural frequency, Hz
    count: int           # number of distinct orders
    strength: float      # median ‖r‖, the residue-vector size


def physical_clusters(diagram: Diagram, tolerances: Tolerances) -> list[Cluster]:
    """Clusters in frequency of the status-3 poles with 0 < ζ < 1, sorted by frequency."""
    fn, zeta = diagram.fn_zeta()
    with np.errstate(invalid="ignore"):
        candidate = (diagram.status == RESIDUE) & (zeta > 0) & (zeta < 1)
    idx = np.argwhere(candidate)
    if idx.size == 0:
        return []
    f = fn[idx[:, 0], idx[:, 1]]
    order = np.argsort(f)
    idx, f = idx[order], f[order]
    breaks = np.flatnonzero(np.diff(f) / f[1:] > tolerances.freq) + 1
    clusters = []
    for members in np.split(np.arange(f.size), breaks):
        ids = idx[members]
        strength = np.linalg.norm(diagram.residues[ids[:, 0], ids[:, 1]], axis=1)
        clusters.append(Cluster(members=ids, fn=float(np.median(f[members])),
                                count=int(np.unique(ids[:, 0]).size), strength=float(np.median(strength))))
    return clusters


def representative(diagram: Diagram, cluster: Cluster) -> tuple[int, int]:
    """The member of a cluster from the highest order (ties: the nearest to the cluster's median f_n)."""
    top = cluster.members[cluster.members[:, 0] == cluster.members[:, 0].max()]
    f = diagram.fn_zeta()[0][top[:, 0], top[:, 1]]
    o, p = top[np.argmin(np.abs(f - cluster.fn))]
    return int(o), int(p)


def choose_poles(diagram: Diagram, tolerances: Tolerances, *, modes: int | None = None,
                 near=None, where: str = "") -> tuple[np.ndarray, np.ndarray, list[str]]:
    """The physical poles: automatic, ``modes`` strongest stable clusters, or nearest to ``near`` (Hz).

    Returns
    -------
    poles : (P,) complex, rad/s, sorted by frequency
    chosen : (P, 2) int, (order index, pole index) in the diagram
    notes : list of warnings
    """
    notes: list[str] = []
    clusters = physical_clusters(diagram, tolerances)
    if near is not None:
        near = [float(f) for f in near]
        chosen = []
        stable = [c for c in clusters if c.count >= 2]
        fn, zeta = diagram.fn_zeta()
        for target in near:
            if stable:
                best = min(stable, key=lambda c: abs(c.fn - target))
                if abs(best.fn - target) <= 0.1 * target:
                    chosen.append(representative(diagram, best))
                    continue
            with np.errstate(invalid="ignore"):
                ok = np.isfinite(fn) & (zeta > 0) & (zeta < 1)
            if not ok.any():
                raise FitError(f"{where}no pole with positive damping in the band, none near {target:g} Hz")
            dist = np.where(ok, np.abs(fn - target), np.inf)
            o, p = np.unravel_index(np.argmin(dist), dist.shape)
            notes.append(f"no stable pole near {target:g} Hz: took the nearest pole, {fn[o, p]:.4g} Hz at order "
                         f"{int(diagram.orders[o])}")
            chosen.append((int(o), int(p)))
        chosen = np.asarray(chosen, dtype=int)
        if len({tuple(c) for c in chosen}) < len(chosen):
            raise FitError(f"{where}two of the --near frequencies {near} pick the same pole")
    else:
        physical = [c for c in clusters if c.count >= tolerances.min_stable]
        if not physical:
            raise FitError(
                f"{where}no stable pole found (none stable in frequency, damping and residue over "
                f"{tolerances.min_stable} orders): raise --max-order, relax the tolerances or use --near"
            )
        if modes is not None:
            if len(physical) < modes:
                raise FitError(f"{where}only {len(physical)} stable mode(s) found "
                               f"({', '.join(f'{c.fn:.4g} Hz' for c in physical)}), --modes {modes} asked: "
                               "raise --max-order, relax the tolerances or use --near")
            physical = sorted(physical, key=lambda c: (c.count, c.strength), reverse=True)[:modes]
        chosen = np.asarray([representative(diagram, c) for c in physical], dtype=int)
    poles = diagram.poles[chosen[:, 0], chosen[:, 1]]
    order = np.argsort(np.abs(poles))
    return poles[order], chosen[order], notes
