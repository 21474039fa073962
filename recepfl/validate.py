"""What a contract file's numbers must satisfy beyond their shapes (used on write and on read).

:func:`recepfl.store.check` calls :func:`check_values` on every dataset it holds in memory, so
a stage refuses to write what the next stage would refuse to read, and the next stage refuses
a file that was edited or written by another program: "what import accepts, fit accepts".

Rules (docs/errors.md lists them with the message each gives):

* every dataset of the contract marked ``finite`` holds finite values only;
* frequency axes (``/frf/freq``, ``/modal/freq``, ``/sweep/freq``, ``/zerodyn/freq``) are ≥ 0
  and strictly increasing, with at least two lines;
* coherence lies in [0, 1]; amplitudes are ≥ 0; DOF labels are distinct positive integers;
* the window decay σ_w (``/frf`` attribute ``window_decay``) is a finite number ≥ 0;
* the receptance holds no implausible magnitude (:func:`implausible_magnitude`);
* boolean attributes (``/zerodyn`` ``stable``) are stored as booleans, never as text.
"""

from __future__ import annotations

from typing import Mapping

import numpy as np

from .errors import ContractError

#: an FRF line more than this factor above both neighbours (and above the entry's median) is
#: taken as a corrupt value, not a resonance: a resonance of damping ratio ζ sampled at any
#: resolution rises at most ~1/(2ζ) between adjacent lines, and ζ < 5e-4 is not a structure
SPIKE_FACTOR = 1e3
#: no receptance reaches this (m/N); beyond it |H|² overflows in the fit
MAX_RECEPTANCE = 1e100

FREQ_AXES = ("frf/freq", "modal/freq", "sweep/freq", "zerodyn/freq")
DOF_LABELS = ("frf/out_dofs", "frf/in_dofs", "modal/dofs", "zerodyn/dofs")
#: attributes that must be stored as booleans: group → names
BOOLEAN_ATTRS = {"zerodyn": ("stable",)}
#: attributes that must be finite numbers ≥ 0: group → names
NONNEGATIVE_ATTRS = {"frf": ("window_decay",), "sweep": ("gap", "k2", "eps")}


def _fail(where: str, message: str) -> ContractError:
    return ContractError(f"{where}: {message}")


def check_axis(freq, where: str, name: str, unit: str = "Hz", min_lines: int = 2) -> None:
    """A frequency axis: finite, ≥ 0, strictly increasing, at least ``min_lines`` lines."""
    freq = np.asarray(freq)
    if freq.size < min_lines:
        raise _fail(where, f"{name} has {freq.size} line(s); at least {min_lines} are needed")
    # one comparison pass settles a sound axis: strictly increasing (NaN fails every comparison)
    # from a first line ≥ 0 to a finite last one means finite throughout
    if freq.ndim == 1 and freq.size and freq[0] >= 0 and np.isfinite(freq[-1]) and bool(np.all(freq[1:] > freq[:-1])):
        return
    if not np.all(np.isfinite(freq)):
        raise _fail(where, f"{name} holds NaN or Inf")
    if freq[0] < 0:
        raise _fail(where, f"{name} starts at a negative frequency ({freq[0]:g} {unit})")
    steps = np.diff(freq)
    if np.any(steps <= 0):
        k = int(np.argmax(steps <= 0))
        what = "repeats" if steps[k] == 0 else "decreases"
        raise _fail(where, f"{name} is not strictly increasing: it {what} at line {k + 2} "
                           f"({freq[k]:.6g} then {freq[k + 1]:.6g} {unit}); sort the lines and drop duplicates")


def implausible_magnitude(H, freq=None) -> tuple | None:
    """The first implausible value of an FRF array (F, ...), or None.

    Implausible: not below :data:`MAX_RECEPTANCE`, or an isolated spike, more than
    :data:`SPIKE_FACTOR` times both neighbouring lines and the median of its entry. Returns
    ``(line, entry index tuple, value, reference)``.
    """
    H = np.asarray(H)
    if H.size == 0:
        return None
    # |H| in one pass (np.abs of complex data: 1.3 ms on 100 × 8192 lines, re² + im² from the
    # strided real and imaginary views 2.4–7 ms); the median only for the entries with a candidate
    with np.errstate(over="ignore", invalid="ignore"):
        mag = np.abs(H)
    if mag.dtype.kind != "f":
        mag = mag.astype(float)
    if not mag.max() < MAX_RECEPTANCE:          # one reduction; NaN or a value over the limit: look
        over = mag >= MAX_RECEPTANCE
        if np.any(over):
            k = np.unravel_index(int(np.argmax(over)), mag.shape)
            return int(k[0]), tuple(int(i) for i in k[1:]), float(mag[k]), MAX_RECEPTANCE
    if mag.shape[0] < 3:
        return None

    def neighbours(rows):   # the larger magnitude of the lines either side (one at the ends)
        before, after = np.maximum(rows - 1, 0), np.minimum(rows + 1, mag.shape[0] - 1)
        before[rows == 0] = 1
        after[rows == mag.shape[0] - 1] = mag.shape[0] - 2
        return before, after

    with np.errstate(invalid="ignore", over="ignore"):
        spike = np.empty(mag.shape, dtype=bool)   # no neighbour array of the data's size but one
        near = np.maximum(mag[:-2], mag[2:])
        near *= SPIKE_FACTOR
        np.greater(mag[1:-1], near, out=spike[1:-1])
        np.greater(mag[:1], SPIKE_FACTOR * mag[1:2], out=spike[:1])
        np.greater(mag[-1:], SPIKE_FACTOR * mag[-2:-1], out=spike[-1:])
        if np.any(spike):   # the median (most of the cost) only for the entries with a candidate
            flat = mag.reshape(mag.shape[0], -1)
            entries = np.any(spike.reshape(flat.shape), axis=0)
            median = np.zeros(flat.shape[1])
            median[entries] = np.median(flat[:, entries], axis=0)
            spike &= mag > SPIKE_FACTOR * median.reshape(mag.shape[1:])[None]
    if np.any(spike):
        k = np.unravel_index(int(np.argmax(spike)), mag.shape)
        before, after = neighbours(np.array([k[0]]))
        ref = max(mag[(int(before[0]),) + k[1:]], mag[(int(after[0]),) + k[1:]])
        return int(k[0]), tuple(int(i) for i in k[1:]), float(mag[k]), float(ref)
    return None


def check_values(kind: str, datasets: Mapping[str, np.ndarray], group_attrs: Mapping[str, Mapping],
                 finite: tuple[str, ...], where: str) -> None:
    """The value rules of the module docstring on the datasets present in memory."""
    for name in finite:
        if name not in datasets:
            continue
        arr = np.asarray(datasets[name])
        if arr.dtype.kind in "fc" and not np.all(np.isfinite(arr)):
            bad = int(np.count_nonzero(~np.isfinite(arr)))
            raise _fail(where, f"dataset /{name} holds {bad} NaN or Inf value(s) of {arr.size}; "
                               "it must be finite (re-run the stage that wrote it on valid input)")
    for name in FREQ_AXES:
        if name in datasets:
            check_axis(datasets[name], where, f"/{name}")
    for name in DOF_LABELS:
        if name in datasets:
            dofs = np.asarray(datasets[name])
            if dofs.dtype.kind not in "iu" or np.any(dofs < 1) or np.unique(dofs).size != dofs.size:
                raise _fail(where, f"/{name} = {dofs.tolist()} must be distinct positive whole DOF numbers")
    if "frf/coherence" in datasets:
        coh = np.asarray(datasets["frf/coherence"])
        if np.any((coh < 0) | (coh > 1)):
            k = np.unravel_index(int(np.argmax((coh < 0) | (coh > 1))), coh.shape)
            raise _fail(where, f"/frf/coherence is {float(coh[k]):.6g} at line {k[0] + 1}; coherence lies in [0, 1]")
    for name in ("sweep/amplitude", "zerodyn/amplitude"):
        if name in datasets and np.any(np.asarray(datasets[name]) < 0):
            raise _fail(where, f"/{name} holds a negative amplitude")
    if "frf/H" in datasets:
        hit = implausible_magnitude(datasets["frf/H"])
        if hit is not None:
            line, entry, value, ref = hit
            freq = datasets.get("frf/freq")
            at = f" ({float(np.asarray(freq)[line]):.6g} Hz)" if freq is not None and line < len(freq) else ""
            raise _fail(where, f"/frf/H entry {list(entry)} has an implausible magnitude {value:.3g} m/N at line "
                               f"{line + 1}{at}, {value / ref:.3g} × its neighbours' (a corrupt value, not a "
                               "resonance); fix or drop that line")
    for group, names in BOOLEAN_ATTRS.items():
        attrs = group_attrs.get(group, {})
        for name in names:
            if name in attrs and not isinstance(attrs[name], (bool, np.bool_)):
                raise _fail(where, f"/{group} attribute {name} = {attrs[name]!r} is not a boolean")
    for group, names in NONNEGATIVE_ATTRS.items():
        attrs = group_attrs.get(group, {})
        for name in names:
            if name not in attrs:
                continue
            value = attrs[name]
            ok = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, (bool, np.bool_))
            if not ok or not np.isfinite(value) or value < 0:
                raise _fail(where, f"/{group} attribute {name} = {value!r} must be a finite number ≥ 0")
