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


#: values of |H| taken at a time by :func:`implausible_magnitude` (≈ 1 MiB of float64): its
#: temporaries stay cache-sized and do not grow with the data
_MAGNITUDE_BLOCK = 1 << 17


def implausible_magnitude(H, freq=None) -> tuple | None:
    """The first implausible value of an FRF array (F, ...), or None.

    Implausible: not below :data:`MAX_RECEPTANCE` (first priority), or an isolated spike, more
    than :data:`SPIKE_FACTOR` times both neighbouring lines (the one neighbour at the ends) and
    the median of its entry. Returns ``(line, entry index tuple, value, reference)``.

    |H| is taken block by block of lines (:data:`_MAGNITUDE_BLOCK` values, one line of overlap
    for the neighbours): the temporaries stay a fixed size whatever the size of ``H``, and the
    median only for the entries with a spike candidate.
    """
    H = np.asarray(H)
    if H.size == 0:
        return None
    lines = H.shape[0]
    flat = H.reshape(lines, -1)
    width = flat.shape[1]
    step = max(1, _MAGNITUDE_BLOCK // width)
    candidate = None          # (lines, width) bool, allocated at the first spike candidate

    def hit(line, entry, value, ref):
        return int(line), tuple(int(i) for i in np.unravel_index(int(entry), H.shape[1:])), float(value), float(ref)

    with np.errstate(over="ignore", invalid="ignore"):
        for start in range(0, lines, step):
            stop = min(start + step, lines)
            lo = max(start - 1, 0)
            mag = np.abs(flat[lo:min(stop + 1, lines)])      # these lines and one either side
            if mag.dtype.kind != "f":
                mag = mag.astype(float)
            own = mag[start - lo:stop - lo]
            if not own.max() < MAX_RECEPTANCE:                # NaN or a value over the limit: look
                over = own >= MAX_RECEPTANCE
                if np.any(over):                              # the first over the limit, in line order
                    line, entry = divmod(int(np.argmax(over)), width)
                    return hit(start + line, entry, own[line, entry], MAX_RECEPTANCE)
            if lines < 3:
                continue
            found = []                                        # (line, candidate mask of the entries)
            if start == 0:
                found.append((0, mag[0] > SPIKE_FACTOR * mag[1]))
            first, last = max(start, 1), min(stop, lines - 1)   # the interior lines of this block
            if last > first:
                near = np.maximum(mag[first - lo - 1:last - lo - 1], mag[first - lo + 1:last - lo + 1])
                near *= SPIKE_FACTOR
                inner = mag[first - lo:last - lo] > near
                if np.any(inner):
                    found.append((slice(first, last), inner))
            if stop == lines:
                found.append((lines - 1, mag[lines - 1 - lo] > SPIKE_FACTOR * mag[lines - 2 - lo]))
            for rows, mask in found:
                if np.any(mask):
                    if candidate is None:
                        candidate = np.zeros(flat.shape, dtype=bool)
                    candidate[rows] = mask
    if candidate is None:
        return None
    # a candidate is a spike when it is also above SPIKE_FACTOR × its entry's median
    entries = np.flatnonzero(np.any(candidate, axis=0))
    median = np.zeros(width)
    median[entries] = np.median(np.abs(flat[:, entries]), axis=0)
    rows, cols = np.nonzero(candidate)                        # C order: the first line first
    with np.errstate(over="ignore", invalid="ignore"):
        values = np.abs(flat[rows, cols])
        spikes = np.flatnonzero(values > SPIKE_FACTOR * median[cols])
    if spikes.size == 0:
        return None
    line, entry = int(rows[spikes[0]]), int(cols[spikes[0]])
    before = line - 1 if line > 0 else 1
    after = line + 1 if line < lines - 1 else lines - 2
    return hit(line, entry, values[spikes[0]], max(abs(flat[before, entry]), abs(flat[after, entry])))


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
