"""H1 from time records (UFF58 function type 1): hits grouped per force record, force and
exponential windows, double-hit / overload / decay warnings, the averaged H1 and coherence."""

from __future__ import annotations

import numpy as np

from .. import uff
from ..errors import DataError
from ..spectra import h1_from_spectra
from ..uff import FORCE, Record
from .assemble import QUANTITY, Entry
from .options import ImportOptions
from .record import _force_sign, _unit_factor

#: the largest sample of a time record that H1 can square and sum without overflow
_MAX_SAMPLE = 1e150


def group_hits(records: list[Record]) -> list[list[Record]]:
    """Split time records into hits: one force record and its responses.

    Records sharing a load case id belong together; within a load case, each force record
    starts a new hit (file order), taking the responses that follow it.
    """
    by_case: dict[tuple, list[Record]] = {}
    for r in records:
        by_case.setdefault((str(r.path), r.load_case), []).append(r)
    hits = []
    for group in by_case.values():
        forces = [k for k, r in enumerate(group) if r.ordinate == FORCE]
        if not forces:
            raise DataError(f"{group[0].where}: time records of load case {group[0].load_case} have no force "
                            "channel (ordinate type 13)")
        if len(forces) == 1:
            hits.append([group[forces[0]]] + [r for r in group if r.ordinate != FORCE])
            continue
        bounds = forces + [len(group)]
        for a, b in zip(bounds[:-1], bounds[1:]):
            hits.append(group[a:b])
        orphans = group[:forces[0]]
        if orphans:
            raise DataError(f"{orphans[0].where}: response record before any force record of its load case")
    return hits


def force_window(force: np.ndarray, dt: float, length: float | None = None) -> np.ndarray:
    """Force window of each hit: 1 over the pulse (with a margin), 0 elsewhere.

    force : (h, N) real. The pulse is where |f| exceeds 5 % of its peak around the peak; the
    window opens ``max(32, N/200)`` samples before it and closes ``length`` seconds after its
    end (default max(5 % of the record, 32 samples)), with an 8-sample half-cosine taper.
    ``length`` ≤ 0 means no force window (all ones). Returns (h, N) real.
    """
    force = np.atleast_2d(force)
    h, N = force.shape
    if length is not None and length <= 0:
        return np.ones_like(force, dtype=float)
    k = np.arange(N)
    magnitude = np.abs(force)
    peak_idx = np.argmax(magnitude, axis=1)
    peak = magnitude[np.arange(h), peak_idx][:, None]
    below = magnitude < 0.05 * peak
    after = below & (k[None, :] > peak_idx[:, None])
    end = np.where(after.any(axis=1), np.argmax(after, axis=1), N - 1)
    before = below & (k[None, :] < peak_idx[:, None])
    start = np.where(before.any(axis=1), N - 1 - np.argmax(before[:, ::-1], axis=1), 0)
    margin = max(32, N // 200)
    tail = max(int(round(0.05 * N)), 32) if length is None else max(int(round(length / dt)), 1)
    open_at = np.maximum(start - margin, 0)[:, None]
    close_at = np.minimum(end + tail, N - 1)[:, None]
    taper = 8
    window = ((k[None, :] >= open_at) & (k[None, :] <= close_at)).astype(float)
    ramp = (k[None, :] > close_at) & (k[None, :] <= close_at + taper)
    window = np.where(ramp, 0.5 * (1 + np.cos(np.pi * (k[None, :] - close_at) / (taper + 1))), window)
    return window


def hit_warnings(force: np.ndarray, responses: np.ndarray, dt: float, names: list[str], decayed_check: bool) -> list[str]:
    """Double hits, overloads (clipping) and responses not decayed by the record end.

    force : (h, N); responses : (h, c, N); names[k] describes hit k.
    """
    out = []
    h, N = force.shape
    magnitude = np.abs(force)
    peak_idx = np.argmax(magnitude, axis=1)
    peak = magnitude[np.arange(h), peak_idx]
    k = np.arange(N)
    below = (magnitude < 0.05 * peak[:, None]) & (k[None, :] > peak_idx[:, None])
    end = np.where(below.any(axis=1), np.argmax(below, axis=1), N - 1)
    guard = end + np.maximum(end - peak_idx, 1) + 4
    later = (magnitude > 0.2 * peak[:, None]) & (k[None, :] > guard[:, None])
    for j in np.flatnonzero(later.any(axis=1)):
        second = int(np.argmax(later[j]))
        out.append(f"{names[j]}: double hit, a second impact at t = {second * dt:.4g} s "
                   f"({magnitude[j, second] / peak[j]:.0%} of the first)")
    channels = np.concatenate([force[:, None, :], responses], axis=1)
    level = np.max(np.abs(channels), axis=2, keepdims=True)
    at_limit = np.count_nonzero(np.abs(channels) >= level * (1 - 1e-12), axis=2)
    for j, c in zip(*np.nonzero((at_limit >= 3) & (level[..., 0] > 0))):
        which = "force" if c == 0 else f"response channel {c}"
        out.append(f"{names[j]}: overload, the {which} sits at its maximum for {at_limit[j, c]} samples (clipped?)")
    if decayed_check:
        tail = max(N // 20, 1)
        rms_tail = np.sqrt(np.mean(responses[..., -tail:] ** 2, axis=2))
        level_r = np.max(np.abs(responses), axis=2)
        for j, c in zip(*np.nonzero(rms_tail > 0.01 * level_r)):
            out.append(f"{names[j]}: response channel {c + 1} has not decayed by the end of the record "
                       f"({rms_tail[j, c] / level_r[j, c]:.1%} of its peak): leakage; use an exponential window")
    return out


def opposite_hits(F: np.ndarray, X: np.ndarray) -> np.ndarray:
    """Indices of the hits whose cross spectrum X F* points against the sum over the hits.

    For consistent hits each X_k F_k* is a positive multiple of the one H (times |F_k|²), so its
    normalised correlation with the sum, Re ⟨S_k, S⟩ / (‖S_k‖ ‖S‖), is near +1; a hit with an inverted
    force or response channel gives near −1 (and an H1 lowered by twice its share).

    F : (h, F) and X : (h, c, F), the spectra of :func:`hit_spectra`. Returns the indices with a
    negative correlation.
    """
    if F.shape[0] < 2:
        return np.array([], dtype=int)
    S = X * np.conj(F)[:, None, :]                            # (h, c, F)
    total = S.sum(axis=0)
    inner = np.real(np.sum(S * np.conj(total)[None], axis=(1, 2)))
    norm = np.sqrt(np.sum(np.abs(S) ** 2, axis=(1, 2)) * np.sum(np.abs(total) ** 2))
    with np.errstate(invalid="ignore", divide="ignore"):
        correlation = np.where(norm > 0, inner / norm, 1.0)
    return np.flatnonzero(correlation < 0)


def hit_spectra(force: np.ndarray, responses: np.ndarray, dt: float, exp_window: float = 0.0,
                force_window_length: float | None = None):
    """The windowed spectra of the hits (force window on the force, e^{−σ_w t} on both):
    freq (F,) Hz, F (h, F), X (h, c, F); arguments of :func:`h1_estimate`."""
    force = np.atleast_2d(np.asarray(force, dtype=float))
    responses = np.asarray(responses, dtype=float)
    h, N = force.shape
    t = np.arange(N) * dt
    exp = np.exp(-exp_window * t)
    force_w = force * force_window(force, dt, force_window_length) * exp
    resp_w = responses * exp
    return np.fft.rfftfreq(N, dt), np.fft.rfft(force_w, axis=-1), np.fft.rfft(resp_w, axis=-1)


def h1_estimate(force: np.ndarray, responses: np.ndarray, dt: float, exp_window: float = 0.0,
                force_window_length: float | None = None, with_force_spectrum: bool = False, spectra=None):
    """H1 estimate and coherence from several hits at one excitation DOF (windows, then
    :func:`recepfl.spectra.h1_from_spectra`).

    Parameters
    ----------
    force : (h, N) real, force of each hit (N).
    responses : (h, c, N) real, the c response channels of each hit.
    dt : sampling interval (s).
    exp_window : σ_w (1/s) of the exponential window e^{−σ_w t} applied to force and responses
        (t from the record start); the estimate is then H(σ_w + iω).
    force_window_length : see :func:`force_window`.
    spectra : (freq, F, X) of :func:`hit_spectra` for these arguments, when already computed.

    Returns
    -------
    freq : (F,) Hz, F = N//2 + 1.
    H1 : (F, c) complex, Σ_h X F* / Σ_h |F|² in the responses' quantity per force.
    coherence : (F, c) real, |Σ X F*|² / (Σ |F|² Σ |X|²).
    force_spectrum : (F,) Σ_h |F|² (windowed force), only with ``with_force_spectrum``.
    """
    freq, F, X = spectra if spectra is not None else hit_spectra(force, responses, dt, exp_window,
                                                                 force_window_length)
    H1, coherence, Gff = h1_from_spectra(F, np.swapaxes(X, 1, 2))
    coherence = np.clip(np.nan_to_num(coherence, nan=0.0), 0.0, 1.0)
    if with_force_spectrum:
        return freq, H1, coherence, Gff
    return freq, H1, coherence


def check_channel(r: Record) -> None:
    """A time record must be evenly sampled and alive: a :class:`DataError` for an abscissa whose
    samples stray more than 1 % of a step from an even grid (the FFT of H1 assumes one dt) and for
    a channel that holds one value in every sample (dead, disconnected or an empty export). The
    abscissa of an uneven record written as single-precision text (6 digits) passes."""
    n = r.x.size
    if n > 2:
        dt = (r.x[-1] - r.x[0]) / (n - 1)
        stray = float(np.max(np.abs(r.x - (r.x[0] + dt * np.arange(n)))))
        if not stray <= 0.01 * abs(dt) + 1e-5 * float(np.max(np.abs(r.x))):   # 6 digits of single-precision text
            raise DataError(f"{r.where}: the time axis is not evenly sampled (a sample {stray / abs(dt):.3g} steps "
                            f"off an even grid of dt = {dt:g} s): resample the record onto an even time axis")
    if r.data.size > 1 and np.all(r.data == r.data.flat[0]):
        kind = "force" if r.ordinate == FORCE else "response"
        raise DataError(f"{r.where}: the {kind} channel holds {float(r.data.flat[0]):g} in every sample (a dead or "
                        "disconnected channel): fix the channel or leave this hit out of the file")


def repeated_hits(hits: list[list[Record]]) -> None:
    """A :class:`DataError` for a hit whose force and responses repeat an earlier hit's sample for
    sample (the same record exported or pasted twice: averaged twice, it fakes coherence)."""
    import hashlib

    seen: dict[bytes, Record] = {}
    for hit in hits:
        digest = hashlib.sha1()
        for r in hit:
            digest.update(np.ascontiguousarray(r.data).tobytes())
        key = digest.digest()
        if key in seen:
            raise DataError(f"{hit[0].where}: this hit repeats {seen[key].where} sample for sample (the same record "
                            "twice): leave the copy out")
        seen[key] = hit[0]


def _time_entries(records, map_dof, options: ImportOptions, warnings, progress) -> list[Entry]:
    hits = group_hits(records)
    repeated_hits(hits)
    by_input: dict[int, list] = {}
    for hit in hits:
        force_rec = hit[0]
        dt, n = force_rec.dx, force_rec.data.size
        if not (np.isfinite(dt) and dt > 0) or n < 2:
            raise DataError(f"{force_rec.where}: the time axis needs at least 2 samples and a positive "
                            f"increment (dt = {dt:g} s, {n} samples)")
        for r in hit:
            peak = float(np.max(np.abs(r.data)))
            if peak >= _MAX_SAMPLE:
                raise DataError(f"{r.where}: a sample of {peak:.3g} is implausible (the H1 sums would overflow)")
            check_channel(r)
        for r in hit[1:]:
            if r.data.size != n or not np.isclose(r.dx, dt, rtol=1e-6):
                raise DataError(f"{r.where}: {r.data.size} samples at dt = {r.dx:g} s, but its force record "
                                f"{force_rec.where} has {n} at dt = {dt:g} s")
            if r.ordinate not in QUANTITY:
                raise DataError(f"{r.where}: response ordinate type {r.ordinate} "
                                f"({uff.DATA_TYPE_NAMES.get(r.ordinate, 'unknown')}) is not displacement, velocity "
                                "or acceleration")
        inp = map_dof(force_rec, force_rec.rsp_node, force_rec.rsp_dir, "force")
        if inp is None:
            continue
        outs = []
        for r in hit[1:]:
            out = map_dof(r, r.rsp_node, r.rsp_dir, "response")
            if out is not None:
                outs.append((out, r))
        if not outs:
            raise DataError(f"{force_rec.where}: a force record with no response record beside it")
        by_input.setdefault(inp[0], []).append((inp[1], force_rec, outs))
    entries = []
    for in_dof, group in sorted(by_input.items()):
        if options.hit_selection is not None:
            group = [group[int(k)] for k in options.hit_selection(in_dof, len(group))]
        n, dt = group[0][1].data.size, group[0][1].dx
        layouts = [[(o[0], r.ordinate) for o, r in outs] for _, _, outs in group]
        for (sign, force_rec, outs), layout in zip(group, layouts):
            if force_rec.data.size != n or not np.isclose(force_rec.dx, dt, rtol=1e-6):
                raise DataError(f"{force_rec.where}: this hit at DOF {in_dof} has another record length or sampling "
                                "than the first hit at that DOF")
            if len(set(layout)) != len(layout):
                raise DataError(f"{force_rec.where}: this hit holds one response DOF twice")
        force_units = [_unit_factor(f, options) * _force_sign(options, in_dof) for _, f, _ in group]
        force_all = [s * u * f.data for (s, f, _), u in zip(group, force_units)]
        response_of = [{(o[0], r.ordinate): o[1] * _unit_factor(r, options) * r.data for o, r in outs}
                       for _, _, outs in group]
        names_all = [f"{f.where} (hit {k + 1} at DOF {in_dof})" for k, (_, f, _) in enumerate(group)]
        # a roving sensor: each channel averages the hits that measured it; channels measured by the
        # same hits (all of them, in a fixed-sensor test) share one estimate
        by_hits: dict[tuple, list] = {}
        for channel in dict.fromkeys(c for layout in layouts for c in layout):
            by_hits.setdefault(tuple(k for k, layout in enumerate(layouts) if channel in layout), []).append(channel)
        for members, channels in by_hits.items():
            force = np.stack([force_all[k] for k in members])
            responses = np.stack([[response_of[k][c] for c in channels] for k in members])
            names = [names_all[k] for k in members]
            warnings.extend(w for w in hit_warnings(force, responses, dt, names,
                                                    decayed_check=options.exp_window == 0.0) if w not in warnings)
            spectra = hit_spectra(force, responses, dt, options.exp_window, options.force_window)
            opposite = opposite_hits(*spectra[1:])
            if opposite.size:
                raise DataError(f"{names[opposite[0]]}: this hit has the opposite polarity to the other hits at DOF "
                                f"{in_dof} ({opposite.size} of {len(members)} such): its force or response channel is "
                                "inverted, and averaging it in lowers the H1; fix its sign or leave it out of the file")
            freq, H1, coherence, gff = h1_estimate(force, responses, dt, with_force_spectrum=True, spectra=spectra)
            if not (np.all(np.isfinite(H1)) and np.all(np.isfinite(coherence))):
                lines = int(np.count_nonzero(~np.isfinite(H1).all(axis=1)))
                raise DataError(f"{group[members[0]][1].where}: the H1 estimate at DOF {in_dof} is not finite on "
                                f"{lines} line(s): the force spectrum is zero there or the samples overflow; check the "
                                "force channel")
            for c, (out_dof, ordinate) in enumerate(channels):
                entries.append(Entry(out_dof, in_dof, freq, H1[:, c], ordinate, coherence[:, c],
                                     f"{group[0][1].path} (H1 of {len(members)} hit(s) at DOF {in_dof})",
                                     options.exp_window, averages=len(members), force_spectrum=gff))
    return entries


