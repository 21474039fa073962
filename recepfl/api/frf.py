"""``recepfl.read_frf``: hammer-test data in, an :class:`FRFMatrix` out (the contents of frf.h5)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from .base import StageResult, axes, dof_position, in_memory


class FRFMatrix(StageResult):
    """Measured receptances with what belongs to them: DOFs, measured quantity, window, coherence.

    The contents of ``frf.h5`` (DESIGN.md contract). The window decay σ_w and the quantity it
    was applied to travel with the matrix, so :func:`recepfl.fit` corrects the poles for it
    without being told.

    Attributes
    ----------
    freq : (F,) ndarray
        Frequency lines, Hz.
    H : (F, n_out, n_in) ndarray
        Receptance, m/N, complex.
    out_dofs, in_dofs : (n_out,), (n_in,) ndarray of int
        DOF numbers (labels) of the rows and columns of ``H``.
    coherence : (F, n_out, n_in) ndarray or None
        Ordinary coherence of the H1 estimate, when the data carried it.
    quantity : str
        What was measured before the conversion to receptance (``"accelerance"``, ``"mobility"``,
        ``"receptance"``): the exponential window acted on that quantity.
    window_decay : float
        σ_w (1/s) of the exponential window of the test; 0 when none.

    Examples
    --------
    >>> import recepfl
    >>> frf = recepfl.read_frf("sample_data/frf_bin.uff")
    >>> frf
    FRFMatrix: 3×3 receptance (outputs [1, 2, 3], inputs [1, 2, 3]), 2048 lines 0.03125–64 Hz, from accelerance, window σ_w = 0.0936166 1/s
    >>> abs(frf.entry(1, 1)[frf.freq == 10.0]).round(7)  # |H11| at 10 Hz, m/N
    array([0.0001002])
    """

    KIND = "frf"

    freq = property(lambda self: self.file["frf/freq"])
    H = property(lambda self: self.file["frf/H"])
    out_dofs = property(lambda self: self.file["frf/out_dofs"].astype(int))
    in_dofs = property(lambda self: self.file["frf/in_dofs"].astype(int))
    coherence = property(lambda self: self.file.get("frf/coherence"))

    @property
    def quantity(self) -> str:
        return str(self.attrs.get("quantity_measured", "receptance"))

    @property
    def window_decay(self) -> float:
        from ..errors import FitError

        value = self.attrs.get("window_decay", 0.0)
        try:
            return float(value)
        except (TypeError, ValueError):
            raise FitError(f"{self.file.path}: /frf attribute window_decay is not a number ({value!r})") from None

    def entry(self, out_dof: int, in_dof: int) -> np.ndarray:
        """H_{out,in}(f) (F,) by DOF numbers (labels), m/N."""
        return self.H[:, dof_position(self.out_dofs, out_dof, "output DOF"), dof_position(self.in_dofs, in_dof, "input DOF")]

    def __repr__(self) -> str:
        f = self.freq
        return (f"FRFMatrix: {self.out_dofs.size}×{self.in_dofs.size} receptance (outputs {self.out_dofs.tolist()}, "
                f"inputs {self.in_dofs.tolist()}), {f.size} lines {f[0]:g}–{f[-1]:g} Hz, from {self.quantity}, "
                f"window σ_w = {self.window_decay:g} 1/s")

    def plot(self, ax=None, entries=None) -> list:
        """|H| of the measured entries (the measured curves of the report's Figure 5) on ``ax``.

        Parameters
        ----------
        ax : matplotlib Axes, optional
            Where to draw; a new figure's Axes when None.
        entries : list of (out_dof, in_dof), optional
            DOF numbers of the entries to draw; default the driving points (or all, when none is).

        Returns
        -------
        list of matplotlib Line2D
            The lines drawn, ``gid`` ``measured_OUT_IN``.
        """
        ax = axes(ax)
        if entries is None:
            entries = [(d, d) for d in self.out_dofs if d in self.in_dofs] or \
                      [(o, i) for o in self.out_dofs for i in self.in_dofs]
        shown = self.freq > 0
        lines = []
        for out, inp in entries:
            (line,) = ax.semilogy(self.freq[shown], np.abs(self.entry(out, inp)[shown]), lw=1.0, label=f"H{out}{inp}")
            line.set_gid(f"measured_{out}_{inp}")
            lines.append(line)
        ax.set_xlabel("frequency (Hz)")
        ax.set_ylabel("|H| (m/N)")
        ax.grid(True, lw=0.3, alpha=0.6)
        ax.legend(fontsize=7)
        return lines


def read_frf(path, *more: str | os.PathLike, **options) -> FRFMatrix:
    """Read hammer-test data, or an ``frf.h5``, into an :class:`FRFMatrix`.

    Parameters
    ----------
    path, *more : str or path-like
        UFF58 (ascii or binary) FRF or time records, CSV (``docs/import.md``), or one ``frf.h5``.
        Several files merge into one matrix.
    **options
        The options of ``recepfl import`` as keywords (:class:`recepfl.io.ImportOptions`):
        ``dof_map`` (a :class:`~recepfl.io.DofMap` or its text ``"101:3=1,…"``), ``dofs``,
        ``reciprocity``, ``window_decay``, ``exp_window``, ``units``, ``flip_force`` …

    Returns
    -------
    FRFMatrix

    Examples
    --------
    >>> import recepfl
    >>> recepfl.read_frf("sample_data/frf.csv", window_decay=0.5).in_dofs
    array([1, 2, 3])
    """
    from .. import io

    paths = [Path(path), *map(Path, more)]
    if len(paths) == 1 and paths[0].suffix.lower() in (".h5", ".hdf5"):
        if options:
            raise TypeError(f"{paths[0]}: an frf.h5 is read as stored; import options ({', '.join(options)}) "
                            "apply to measurement files")
        return FRFMatrix.from_h5(paths[0])
    if isinstance(options.get("dof_map"), str):
        options["dof_map"] = io.DofMap.parse(options["dof_map"])
    progress = options.pop("progress", None)
    matrix = io.import_files(paths, io.ImportOptions(**options), progress=progress)
    import warnings

    from ..errors import RecepflWarning

    for line in matrix.warnings:   # what `recepfl import` prints as warning lines (a notebook saw none)
        warnings.warn(line, RecepflWarning, stacklevel=2)
    frf = from_import(matrix, where=str(paths[0]))
    frf.summary = matrix.summary()
    return frf


def from_import(matrix, where: str = "<memory>") -> FRFMatrix:
    """An :class:`FRFMatrix` from an assembled :class:`recepfl.io.FrfMatrix`."""
    result = FRFMatrix(in_memory("frf", matrix.datasets(), matrix.group_attrs(), where=where))
    result.summary = matrix.summary()
    return result
