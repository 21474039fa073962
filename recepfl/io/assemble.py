"""Assembly: measured entries (native quantity, SI) → the receptance matrix :class:`FrfMatrix`
of ``frf.h5`` (H = X/F, Y/(iω), −A/ω²; common frequency axis; reciprocity)."""

from __future__ import annotations

import json
from dataclasses import dataclass, field

import numpy as np

from ..errors import DataError
from ..uff import ACCELERATION, DISPLACEMENT, VELOCITY
from .options import ImportOptions

#: measured quantity per ordinate specific data type
QUANTITY = {DISPLACEMENT: "receptance", VELOCITY: "mobility", ACCELERATION: "accelerance"}


@dataclass
class Entry:
    """One measured FRF column entry before assembly (native quantity, file units → SI)."""

    out_dof: int
    in_dof: int
    freq: np.ndarray
    data: np.ndarray          #: complex FRF, SI units, sign applied
    ordinate: int             #: 8, 11 or 12
    coherence: np.ndarray | None
    source: str
    window_decay: float
    averages: int = 1
    force_spectrum: np.ndarray | None = None   #: Σ_h |F|² of an H1 estimate (N²), for the fit's band


@dataclass
class FrfMatrix:
    """The assembled receptance matrix, as stored in ``frf.h5``.

    freq : (F,) Hz; H : (F, n_out, n_in) complex receptance in m/N; coherence : (F, n_out, n_in)
    or None; out_dofs, in_dofs : DOF numbers from 1.
    """

    freq: np.ndarray
    H: np.ndarray
    out_dofs: np.ndarray
    in_dofs: np.ndarray
    coherence: np.ndarray | None
    window_decay: float
    window: dict
    quantity: str
    estimator: str
    filled: list = field(default_factory=list)
    warnings: list = field(default_factory=list)
    sources: list = field(default_factory=list)
    averages: int = 1
    force_spectrum: np.ndarray | None = None   #: (F, n_in) Σ|F|² of H1 estimates, or None
    #: path → SHA-256 of the bytes read (UFF files), for frf.h5's provenance (``store.write(digests=…)``)
    input_sha256: dict = field(default_factory=dict)

    def datasets(self) -> dict:
        out = {"frf/freq": self.freq, "frf/H": self.H, "frf/out_dofs": self.out_dofs.astype(np.int64),
               "frf/in_dofs": self.in_dofs.astype(np.int64)}
        if self.coherence is not None:
            out["frf/coherence"] = self.coherence
        if self.force_spectrum is not None:
            out["frf/force_spectrum"] = self.force_spectrum
        return out

    def group_attrs(self) -> dict:
        return {"frf": {
            "window_decay": float(self.window_decay),
            "window": json.dumps(self.window),
            "quantity_measured": self.quantity,
            "estimator": self.estimator,
            "averages": int(self.averages),
            "reciprocity_filled": json.dumps(self.filled),
            "warnings": json.dumps(self.warnings),
        }}

    def summary(self) -> dict:
        return {
            "lines": int(self.freq.size), "fmin": float(self.freq[0]), "fmax": float(self.freq[-1]),
            "df": float(self.freq[1] - self.freq[0]) if self.freq.size > 1 else 0.0,
            "out_dofs": self.out_dofs.tolist(), "in_dofs": self.in_dofs.tolist(),
            "quantity_measured": self.quantity, "estimator": self.estimator, "averages": self.averages,
            "window_decay": self.window_decay, "window": self.window,
            "min_coherence": None if self.coherence is None else float(np.min(self.coherence)),
            "reciprocity_filled": self.filled, "warnings": self.warnings, "files": self.sources,
        }



def receptance_factor(freq: np.ndarray, ordinate: int) -> np.ndarray:
    """(F,) factor that turns an FRF of the given ordinate type into receptance.

    H = X/F (8, factor 1); H = Y/(iω) from mobility Y (11); H = −A/ω² from accelerance A (12)
    (DESIGN.md point 1). ``freq`` in Hz, without the 0 Hz line for 11 and 12.
    """
    omega = 2 * np.pi * np.asarray(freq, dtype=float)
    if ordinate == DISPLACEMENT:
        return np.ones(omega.shape, dtype=complex)
    if ordinate == VELOCITY:
        return 1.0 / (1j * omega)
    if ordinate == ACCELERATION:
        return (-1.0 / omega ** 2).astype(complex)
    raise DataError(f"ordinate type {ordinate} is not displacement, velocity or acceleration")


def to_receptance(freq: np.ndarray, data: np.ndarray, ordinate: int) -> np.ndarray:
    """Receptance from an FRF ``data`` (F, ...) complex of ordinate type 8, 11 or 12."""
    factor = receptance_factor(freq, ordinate)
    return np.asarray(data) * factor.reshape(factor.shape + (1,) * (np.ndim(data) - 1))


def _axis_text(entry: Entry) -> str:
    f = entry.freq
    step = f[1] - f[0] if f.size > 1 else 0.0
    return f"{f.size} lines {f[0]:g}–{f[-1]:g} Hz step {step:g}"


def assemble(entries: list[Entry], options: ImportOptions, warnings: list) -> FrfMatrix:
    """Entries → the receptance matrix over (out_dofs, in_dofs), with reciprocity if asked."""
    if not entries:
        raise DataError("no FRF left after mapping the records to DOFs (every record was unmapped)")
    if options.dofs:
        wanted = set(options.dofs)
        present = {e.out_dof for e in entries} | {e.in_dof for e in entries}
        absent = sorted(wanted - present)
        if absent:
            sources = sorted({e.source.split(",")[0] for e in entries})
            raise DataError(f"{', '.join(sources)}: DOF(s) {', '.join(map(str, absent))} asked for with --dofs "
                            "are in none of the records")
        entries = [e for e in entries if e.out_dof in wanted and e.in_dof in wanted]
    table: dict[tuple[int, int], Entry] = {}
    for e in entries:
        key = (e.out_dof, e.in_dof)
        if key in table:
            raise DataError(f"H[{key[0]},{key[1]}] is measured twice: {table[key].source} and {e.source}: leave one "
                            "out (an export of the H1 and the H2 of a test, or of two runs: export one) or map them to "
                            "different DOFs with --dof-map")
        table[key] = e
    # frequency axes
    ref = entries[0]
    mismatched = [e for e in entries
                  if e.freq.size != ref.freq.size or not (np.array_equal(e.freq, ref.freq)
                                                          or np.allclose(e.freq, ref.freq, rtol=1e-9, atol=1e-9))]
    freq = ref.freq
    if mismatched:
        if not options.resample:
            bad = mismatched[0]
            raise DataError(f"frequency axes differ: {bad.source} has {_axis_text(bad)}, {ref.source} has "
                            f"{_axis_text(ref)} (use --resample to interpolate onto a common axis)")
        fmin = max(e.freq[0] for e in entries)
        fmax = min(e.freq[-1] for e in entries)
        # onto the coarsest axis: the finer FRFs are interpolated between lines that resolve the peaks;
        # interpolating the coarse one onto a fine axis invented the lines it lacks (a resonance's
        # top cut flat: ζ 2.0 % fitted as 2.6 % with exit 0)
        coarsest = max(entries, key=lambda e: (e.freq[-1] - e.freq[0]) / max(e.freq.size - 1, 1))
        freq = coarsest.freq[(coarsest.freq >= fmin - 1e-12) & (coarsest.freq <= fmax + 1e-12)]
        if freq.size < 2:
            raise DataError("frequency axes do not overlap: cannot resample onto a common axis")
        for e in entries:
            if e.freq.size != freq.size or not np.allclose(e.freq, freq):
                e.data = np.interp(freq, e.freq, e.data.real) + 1j * np.interp(freq, e.freq, e.data.imag)
                if e.coherence is not None:
                    e.coherence = np.interp(freq, e.freq, e.coherence)
                e.freq = freq
        warnings.append(f"frequency axes resampled onto the coarsest, {coarsest.source.split(' (')[0]}: {freq.size} "
                        f"lines {freq[0]:g}–{freq[-1]:g} Hz")
    sigmas = {round(e.window_decay, 12) for e in entries}
    if len(sigmas) > 1:
        raise DataError(f"the FRFs carry different exponential-window decays {sorted(sigmas)} 1/s: import them "
                        "separately or state one with --window-decay")
    keep = np.ones(freq.size, bool)
    if any(e.ordinate != DISPLACEMENT for e in entries):
        keep = freq > 0.0     # the 0 Hz line has no receptance from A or Y
    freq_out = freq[keep]
    out_dofs = sorted({e.out_dof for e in entries})
    in_dofs = sorted({e.in_dof for e in entries})
    if options.reciprocity:
        union = sorted(set(out_dofs) | set(in_dofs))
        lacking = [(o, i) for o in union for i in union if o <= i and (o, i) not in table and (i, o) not in table]
        if not lacking:
            out_dofs = in_dofs = union
        elif not any((i, o) in table and (o, i) not in table for o in out_dofs for i in in_dofs):
            # a roving-hammer row (or a roving-sensor column) holds no H[j,i] whose mirror is asked for:
            # the option changed nothing, and said nothing
            warnings.append(f"--reciprocity filled nothing: the square matrix over DOFs {union} also needs "
                            + ", ".join(f"H[{o},{i}]" for o, i in lacking[:4]) + (" …" if len(lacking) > 4 else "")
                            + f"; kept as measured (outputs {out_dofs}, inputs {in_dofs})")
    missing = [(o, i) for o in out_dofs for i in in_dofs if (o, i) not in table]
    filled = []
    if missing and options.reciprocity:
        filled = [(o, i) for o, i in missing if (i, o) in table]
        missing = [(o, i) for o, i in missing if (i, o) not in table]
    if missing:
        names = ", ".join(f"H[{o},{i}]" for o, i in missing)
        hint = "" if options.reciprocity else " (use --reciprocity to fill them from H[j,i] where measured)"
        sources = sorted({e.source.split(",")[0].split(" (")[0] for e in entries})
        raise DataError(f"{', '.join(sources)}: the FRF matrix (outputs {out_dofs}, inputs {in_dofs}) lacks "
                        f"{names}{hint}")
    chosen = [table.get((o, i)) or table[(i, o)] for o in out_dofs for i in in_dofs]
    have_coherence = all(e.coherence is not None for e in entries)
    lines = (slice(None) if keep.all() else slice(1, None) if (not keep[0] and keep[1:].all())
             else keep)                                                       # a slice copies nothing
    # (F, E), filled column by column: one copy of the data, converted to receptance on the way
    # (displacement stays); no (E, F) buffer transposed afterwards (that pass cost 2–3× the fill)
    H = np.empty((freq_out.size, len(chosen)), dtype=complex)
    factors = {o: receptance_factor(freq_out, o) for o in {e.ordinate for e in chosen} if o != DISPLACEMENT}
    for k, e in enumerate(chosen):
        if e.ordinate in factors:
            np.multiply(e.data[lines], factors[e.ordinate], out=H[:, k])
        else:
            H[:, k] = e.data[lines]
    H = H.reshape(freq_out.size, len(out_dofs), len(in_dofs))
    coherence = None
    if have_coherence:
        coherence = np.empty((freq_out.size, len(chosen)))
        for k, e in enumerate(chosen):
            coherence[:, k] = e.coherence[lines]
        coherence = coherence.reshape(H.shape)
    quantities = {QUANTITY[e.ordinate] for e in chosen}
    averages = max(e.averages for e in chosen)
    if any(e.coherence is not None for e in entries) and not have_coherence:
        warnings.append("coherence is not stored: some FRFs came without it")
    sigma = entries[0].window_decay
    estimator = "H1" if any(e.averages > 1 or "H1" in e.source for e in entries) else "imported"
    window = {"type": "exponential" if sigma > 0 else "none", "decay": sigma,
              "applies_to": "force and response", "by": "import" if estimator == "H1" else "file"}
    if estimator == "H1":
        window["force_window"] = {"type": "rectangular with cosine taper",
                                  "length_after_pulse_s": options.force_window if options.force_window else "auto"}
    force_spectrum = None
    by_input = {}
    for e in chosen:
        if e.force_spectrum is not None and e.freq.size == freq.size:
            by_input.setdefault(e.in_dof, e.force_spectrum[lines])
    if all(d in by_input for d in in_dofs):
        force_spectrum = np.column_stack([by_input[d] for d in in_dofs])
    return FrfMatrix(freq=freq_out, H=H, out_dofs=np.asarray(out_dofs), in_dofs=np.asarray(in_dofs),
                     force_spectrum=force_spectrum,
                     coherence=coherence, window_decay=float(sigma), window=window,
                     quantity="+".join(sorted(quantities)), estimator=estimator,
                     filled=[list(p) for p in filled], warnings=warnings, averages=averages)




def check_magnitudes(matrix: FrfMatrix, entries: list[Entry]) -> None:
    """No implausible magnitude in the assembled receptance (:func:`recepfl.validate.implausible_magnitude`):
    one vectorised pass over ``matrix.H`` (what frf.h5 stores, in m/N), the refusal naming the
    record or H1 estimate the entry came from."""
    from ..validate import MAX_RECEPTANCE, implausible_magnitude

    hit = implausible_magnitude(matrix.H)
    if hit is None:
        return
    line, (row, col), value, ref = hit
    out_dof, in_dof = int(matrix.out_dofs[row]), int(matrix.in_dofs[col])
    source = next((e.source for e in entries if (e.out_dof, e.in_dof) == (out_dof, in_dof)), None) or next(
        (e.source for e in entries if (e.out_dof, e.in_dof) == (in_dof, out_dof)), "the assembled matrix")
    at = f"H[{out_dof},{in_dof}] at {matrix.freq[line]:g} Hz"
    if ref == MAX_RECEPTANCE:
        raise DataError(f"{source}: implausible magnitude {value:.3g} m/N of {at} (no structure reaches "
                        f"{MAX_RECEPTANCE:.0e} m/N: a corrupt value); fix or drop that line")
    raise DataError(f"{source}: implausible magnitude {value:.3g} m/N of {at}, {value / ref:.3g} × the neighbouring "
                    "lines (a corrupt value, not a resonance); fix or drop that line")


#: measured H_ij and H_ji whose median magnitude ratio over the lines is beyond this factor are not
#: the reciprocal pair of one passive linear structure (Maxwell–Betti: H_ij = H_ji); a real test
#: keeps them within some 10–30 % away from antiresonances, a unit slip puts them 9.81 (g for m/s²),
#: 1000 (mm for m) or ω, ω² (an accelerance left unconverted: 10³–10⁷ over a band) apart
RECIPROCITY_FACTOR = 2.0


def reciprocity_warnings(matrix: FrfMatrix) -> list[str]:
    """One warning line per measured pair H_ij, H_ji (i ≠ j, neither filled by ``--reciprocity``)
    whose median |H_ij| / |H_ji| over the lines is beyond :data:`RECIPROCITY_FACTOR` either way,
    naming the factor and, when the ratio grows as a power of the frequency (the slope of log|ratio|
    over log f near 1 or 2), the conversion it points to."""
    from ..dofs import entry_name

    filled = {tuple(p) for p in matrix.filled}
    rows = {int(d): k for k, d in enumerate(matrix.out_dofs)}
    cols = {int(d): k for k, d in enumerate(matrix.in_dofs)}
    lines = []
    for i in rows:
        for j in cols:
            if not (i < j and j in rows and i in cols) or (i, j) in filled or (j, i) in filled:
                continue
            a, b = np.abs(matrix.H[:, rows[i], cols[j]]), np.abs(matrix.H[:, rows[j], cols[i]])
            ok = (a > 0) & (b > 0) & np.isfinite(a) & np.isfinite(b) & (matrix.freq > 0)
            if np.count_nonzero(ok) < 3:
                continue
            ratio = np.log10(a[ok] / b[ok])
            median = float(np.median(ratio))
            if abs(median) <= np.log10(RECIPROCITY_FACTOR):
                continue
            slope = float(np.polyfit(np.log10(matrix.freq[ok]), ratio, 1)[0])
            big, small = (entry_name("H", i, j), entry_name("H", j, i)) if median > 0 else \
                (entry_name("H", j, i), entry_name("H", i, j))
            power = round(abs(slope))
            trend = (f", growing as f^{power} (one of the two an {'accelerance' if power == 2 else 'mobility'} "
                     "not converted, or its ordinate type wrong?)" if power in (1, 2) and abs(abs(slope) - power) < 0.3
                     else "")
            lines.append(f"{big} is a median {10 ** abs(median):.3g} × {small} (reciprocity: H_ij = H_ji for a "
                         f"passive linear structure){trend}: check the two records' units and quantities")
    return lines
