"""Stabilisation diagram of the global RFP poles and the choice of the physical poles.

For each model order N the poles in the band are compared with those of order N − 1
(nearest in frequency) and classified (the ``/modal/stabilisation/status`` codes):

    0  new
    1  stable in frequency          |Δf| / f ≤ tol_freq
    2  … and in damping             |Δζ| / ζ ≤ tol_damping
    3  … and in residue (vector)    ‖Δr‖ / ‖r‖ ≤ tol_residue, r the residues of the pole in all FRFs

Physical poles (issue 9, PolyMAX-style automatic choice): the poles stable in frequency and
damping (status ≥ 2) with 0 < ζ ≤ 0.2 are clustered hierarchically across orders on frequency,
damping and the MAC of their residue vectors (:func:`physical_clusters`), so that two modes
0.3 % apart with different shapes stay apart. A cluster is a mode when it is found in
``min_stable`` orders and in 40 % of the orders from its first one on, with a collinear residue
vector (MPC ≥ 0.5); of two modes less than a line apart the better-found one is kept. ``--near``
picks, for each given frequency, the best cluster within 10 % of it or half the distance to the
neighbouring requests, whichever is smaller.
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
    #: members (M, 2) of the cluster each automatically chosen pole (order index, pole index) stands for
    cluster_members: dict = field(default_factory=dict, repr=False)

    def cluster_labels(self, chosen) -> np.ndarray:
        """(O, Pmax) int: k where a pole belongs to the cluster of chosen pole k, −1 elsewhere."""
        labels = np.full(self.poles.shape, -1, dtype=np.int64)
        for k, (o, p) in enumerate(np.asarray(chosen, dtype=int)):
            members = self.cluster_members.get((int(o), int(p)), np.array([[o, p]]))
            labels[members[:, 0], members[:, 1]] = k
        return labels

    def fn_zeta(self) -> tuple[np.ndarray, np.ndarray]:
        """(O, Pmax) natural frequencies (Hz) and damping ratios of the diagram's poles (NaN padding)."""
        return natural_frequency_damping(self.poles)


def build_diagram(freq, H, order_poles, band, tolerances: Tolerances, *, residuals: bool = False,
                  weight=None) -> Diagram:
    """Classify the poles of every order (:class:`recepfl.rfp.OrderPoles`) against the previous order.

    Parameters
    ----------
    freq : (F,) Hz, band lines;  H : (F, K) complex FRFs
    band : (fmin, fmax) Hz — poles outside are dropped
    weight : (F,) line weights of the residue fits (:func:`recepfl.band.line_weight`)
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
                                                    synthesise=False, weight=weight).residues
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
    """Stable physical-looking poles of one mode across orders.

    Attributes
    ----------
    members : (M, 2) int, (order index, pole index), at most one pole per order
    fn, zeta : medians over the members (Hz, –)
    count : number of orders the mode is found in
    strength : median ‖r‖, the residue-vector size
    mpc : mode phase collinearity of the median member's residue vector (1 for a real mode)
    """

    members: np.ndarray
    fn: float
    count: int
    strength: float
    zeta: float = float("nan")
    mpc: float = 1.0


#: clustering scales (issue 9): poles of one mode across orders lie within these of each other
CLUSTER_FREQ = 0.002     #: relative frequency
CLUSTER_DAMPING = 0.5    #: relative damping
CLUSTER_MAC = 0.2        #: 1 − MAC of the residue vectors
ZETA_MAX = 0.2           #: physical damping range 0 < ζ ≤ ZETA_MAX
MIN_MPC = 0.5            #: a mode's residue vector must be this collinear
PERSISTENCE = 0.4        #: a mode is found in this share of the orders from its first appearance on


def mac_matrix(a, b) -> np.ndarray:
    """MAC between the rows of a (M, K) and b (N, K), complex: |aᴴb|² / (‖a‖²‖b‖²)."""
    num = np.abs(np.conj(a) @ b.T) ** 2
    den = np.outer(np.sum(np.abs(a) ** 2, axis=1), np.sum(np.abs(b) ** 2, axis=1))
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(den > 0, num / den, 0.0)


def mpc(vectors) -> np.ndarray:
    """Mode phase collinearity of residue vectors (M, K): 1 when all entries share one phase (±180°)."""
    v = np.atleast_2d(vectors)
    re, im = v.real, v.imag
    sxx, syy, sxy = np.sum(re * re, axis=1), np.sum(im * im, axis=1), np.sum(re * im, axis=1)
    root = np.sqrt((sxx - syy) ** 2 + 4 * sxy**2)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(sxx + syy > 0, (root / (sxx + syy)) ** 2, 0.0)


def _heavily_damped(diagram: Diagram) -> str | None:
    """What to do when the only poles stable over orders (status ≥ 2) have ζ above ``ZETA_MAX``: name
    them (those of the highest order that has any: f_n and ζ) and ``--near``, which takes them; None
    when there are none. A heavily damped structure (elastomer mounts, a foam, a sandwich panel) was
    told to check its band and raise --max-order, which nothing fixes."""
    fn, zeta = diagram.fn_zeta()
    with np.errstate(invalid="ignore"):
        damped = (diagram.status >= DAMPING) & (zeta > ZETA_MAX) & (zeta < 1)
    rows = np.flatnonzero(damped.any(axis=1))
    if not rows.size:
        return None
    at = np.flatnonzero(damped[rows[-1]])
    found = ", ".join(f"{fn[rows[-1], p]:.4g} Hz (ζ {zeta[rows[-1], p]:.0%})" for p in at)
    targets = ",".join(f"{fn[rows[-1], p]:.4g}" for p in at)
    return (f"the poles stable over orders are damped above {ZETA_MAX:.0%}: {found}; a heavily damped structure? "
            f"take them with --near {targets}")


def physical_clusters(diagram: Diagram, tolerances: Tolerances) -> list[Cluster]:
    """Clusters of the stable physical-looking poles across orders, sorted by frequency.

    Candidates: status ≥ 2 (stable in frequency and damping against the order below) with 0 < ζ ≤ ``ZETA_MAX``.
    They are clustered hierarchically (average linkage) on the distance
    √((Δf/f / CLUSTER_FREQ)² + (Δζ/ζ / CLUSTER_DAMPING)²) + (1 − MAC)/CLUSTER_MAC with a cut at 1, so
    that two modes 0.3 % apart with different shapes stay two clusters; a cluster keeps one pole
    per order (the nearest to its median frequency).
    """
    from scipy.cluster.hierarchy import fcluster, linkage
    from scipy.spatial.distance import squareform

    fn, zeta = diagram.fn_zeta()
    with np.errstate(invalid="ignore"):
        candidate = (diagram.status >= DAMPING) & (zeta > 0) & (zeta <= ZETA_MAX)
    idx = np.argwhere(candidate)
    if idx.size == 0:
        return []
    f = fn[idx[:, 0], idx[:, 1]]
    z = zeta[idx[:, 0], idx[:, 1]]
    r = diagram.residues[idx[:, 0], idx[:, 1]]
    if idx.shape[0] == 1:
        labels = np.ones(1, dtype=int)
    else:
        df = np.abs(f[:, None] - f[None, :]) / np.maximum(f[:, None], f[None, :]) / CLUSTER_FREQ
        dz = np.abs(z[:, None] - z[None, :]) / np.maximum(z[:, None], z[None, :]) / CLUSTER_DAMPING
        dm = np.clip(1.0 - mac_matrix(r, r), 0.0, 1.0) / CLUSTER_MAC if r.shape[1] > 1 else 0.0
        distance = np.nan_to_num(np.sqrt(df**2 + dz**2) + dm, nan=1e6, posinf=1e6)
        distance = 0.5 * (distance + distance.T)
        np.fill_diagonal(distance, 0.0)
        labels = fcluster(linkage(squareform(distance, checks=False), method="average"), t=1.0,
                          criterion="distance")
    clusters = []
    for label in np.unique(labels):
        members = np.flatnonzero(labels == label)
        centre = np.median(f[members])
        # one pole per order: the nearest to the cluster's median frequency
        order_of = idx[members, 0]
        keep = []
        for o in np.unique(order_of):
            same = members[order_of == o]
            keep.append(same[np.argmin(np.abs(f[same] - centre))])
        keep = np.asarray(keep)
        strength = np.linalg.norm(r[keep], axis=1)
        middle = keep[np.argsort(f[keep])[keep.size // 2]]
        clusters.append(Cluster(members=idx[keep], fn=float(np.median(f[keep])), count=int(keep.size),
                                strength=float(np.median(strength)), zeta=float(np.median(z[keep])),
                                mpc=float(mpc(r[middle][None])[0]) if r.shape[1] > 1 else 1.0))
    return sorted(clusters, key=lambda c: c.fn)


def is_mode(cluster: Cluster, diagram: Diagram, tolerances: Tolerances) -> bool:
    """Stable over ``min_stable`` orders and over ``PERSISTENCE`` of the orders from its first one on,
    with 0 < ζ ≤ ``ZETA_MAX`` and a collinear residue vector (MPC ≥ ``MIN_MPC``)."""
    first = int(cluster.members[:, 0].min())
    span = diagram.orders.size - first
    return (cluster.count >= tolerances.min_stable and cluster.count >= PERSISTENCE * span
            and 0 < cluster.zeta <= ZETA_MAX and cluster.mpc >= MIN_MPC)


def representative(diagram: Diagram, cluster: Cluster) -> tuple[int, int]:
    """The member from the upper half of the cluster's orders nearest to the cluster's median f_n."""
    orders = cluster.members[:, 0]
    upper = cluster.members[orders >= np.median(orders)]
    f = diagram.fn_zeta()[0][upper[:, 0], upper[:, 1]]
    o, p = upper[np.argmin(np.abs(f - cluster.fn))]
    return int(o), int(p)


def _near_windows(near) -> np.ndarray:
    """Search half-width (Hz) for each --near frequency: 10 % of it, at most half the gap to its neighbours."""
    near = np.asarray(near, dtype=float)
    window = 0.1 * near
    if near.size > 1:
        order = np.argsort(near)
        sorted_f = near[order]
        gaps = np.diff(sorted_f)
        left = np.r_[np.inf, gaps]
        right = np.r_[gaps, np.inf]
        half = 0.5 * np.minimum(left, right)
        window[order] = np.minimum(window[order], half)
    return window


def resolvable(clusters: list[Cluster], resolution: float) -> list[Cluster]:
    """Of clusters closer than ``resolution`` (Hz, the line spacing) the one found in more orders (then
    the stronger): two modes less than a line apart are not resolved by the data."""
    kept: list[Cluster] = []
    for c in sorted(clusters, key=lambda c: c.fn):
        if kept and c.fn - kept[-1].fn < resolution:
            if (c.count, c.strength) > (kept[-1].count, kept[-1].strength):
                kept[-1] = c
            continue
        kept.append(c)
    return kept


def choose_poles(diagram: Diagram, tolerances: Tolerances, *, modes: int | None = None,
                 near=None, where: str = "", resolution: float = 0.0) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """The physical poles: automatic, ``modes`` strongest stable clusters, or nearest to ``near`` (Hz).

    ``resolution`` (Hz, the line spacing): of two automatic modes closer than this, one is kept.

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
        windows = _near_windows(near)
        chosen = []
        stable = [c for c in clusters if c.count >= 2]
        fn, zeta = diagram.fn_zeta()
        for target, window in zip(near, windows):
            inside = [c for c in stable if abs(c.fn - target) <= window]
            if inside:
                best = max(inside, key=lambda c: (c.count, -abs(c.fn - target)))
                chosen.append(representative(diagram, best))
                continue
            with np.errstate(invalid="ignore"):
                ok = np.isfinite(fn) & (zeta > 0) & (zeta < 1) & (np.abs(fn - target) <= window)
            if not ok.any():
                raise FitError(f"{where}--near {target:g} Hz: no pole with positive damping within ±{window:.3g} Hz "
                               "(raise --max-order or check the band)")
            dist = np.where(ok, np.abs(fn - target), np.inf)
            o, p = np.unravel_index(np.argmin(dist), dist.shape)
            notes.append(f"no stable pole near {target:g} Hz: took the nearest pole, {fn[o, p]:.4g} Hz at order "
                         f"{int(diagram.orders[o])}")
            chosen.append((int(o), int(p)))
        seen: dict[tuple, float] = {}
        for target, c in zip(near, chosen):
            if tuple(c) in seen:
                raise FitError(f"{where}--near {seen[tuple(c)]:g} Hz and {target:g} Hz pick the same pole "
                               f"({fn[c[0], c[1]]:.4g} Hz): raise --max-order to separate them")
            seen[tuple(c)] = target
        chosen = np.asarray(chosen, dtype=int)
    else:
        physical = resolvable([c for c in clusters if is_mode(c, diagram, tolerances)], resolution)
        if not physical:
            raise FitError(
                f"{where}no mode in the band (no pole stable in frequency over {tolerances.min_stable} orders with "
                f"0 < ζ ≤ {ZETA_MAX:g}): " + (_heavily_damped(diagram) or "check the band (--band FMIN FMAX), "
                                              "raise --max-order or use --near")
            )
        if modes is not None:
            if len(physical) < modes:
                raise FitError(f"{where}only {len(physical)} stable mode(s) found "
                               f"({', '.join(f'{c.fn:.4g} Hz' for c in physical)}), --modes {modes} asked: "
                               "raise --max-order, relax the tolerances or use --near")
            physical = sorted(physical, key=lambda c: (c.count, c.strength), reverse=True)[:modes]
        chosen = np.asarray([representative(diagram, c) for c in physical], dtype=int)
        diagram.cluster_members = {tuple(int(v) for v in rep): c.members for rep, c in zip(chosen, physical)}
    poles = diagram.poles[chosen[:, 0], chosen[:, 1]]
    order = np.argsort(np.abs(poles))
    return poles[order], chosen[order], notes
