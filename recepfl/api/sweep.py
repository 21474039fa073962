"""``recepfl.GapFriction`` and ``recepfl.sweep``: the nonlinearity and H_nl(X, iω) over amplitude (sweep.h5)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..dofs import entry_name
from .base import StageResult, dof_position, draw_spec_panel, in_memory, panel_index

#: the axes of :attr:`Sweep.H`, in order
H_AXES = ("amplitude", "freq", "out_dof", "in_dof")


@dataclass(frozen=True)
class GapFriction:
    """The gap spring with friction at one DOF (eqs 7–8): f_K of the setting spring beyond ±g and
    Coulomb friction ε|f_K| sign(ẋ) while a gap is closed.

    Parameters
    ----------
    dof : int
        DOF number (label, as in ``/frf/out_dofs``) where the nonlinearity acts.
    gap : float
        g, m (symmetric).
    k2 : float
        Setting-spring stiffness, N/m.
    eps : float
        Friction coefficient ε of eq (7), in [0, 1).

    Examples
    --------
    >>> import recepfl
    >>> nl = recepfl.GapFriction(dof=3, gap=35e-6, k2=1722.6, eps=0.3954)
    >>> nl
    GapFriction(dof=3, gap=3.5e-05, k2=1722.6, eps=0.3954)
    >>> N = nl.describing_function(70e-6)  # X = 2g
    >>> round(float(N.real), 1), round(float(N.imag), 1)  # k2 (1 − α(1/2)) (eqs 5–6), (2 ε k2 / π)(1 − 1/2)² (eqs 9–10)
    (673.5, 108.4)
    """

    dof: int
    gap: float
    k2: float
    eps: float = 0.0

    def __post_init__(self):
        from ..errors import ConfigError
        from .base import _whole

        if not _whole(self.dof) or float(self.dof) < 1:   # GapFriction(dof=3.5) acted at DOF 3, stored nl_dof 3.5
            raise ConfigError(f"the nonlinear DOF is a DOF label (a whole number ≥ 1, as in /frf/out_dofs), "
                              f"got {self.dof!r}")
        object.__setattr__(self, "dof", int(self.dof))
        self.law(dofs=[self.dof])  # validates gap > 0, k2 ≥ 0, 0 ≤ ε < 1 (ConfigError)

    def law(self, dofs):
        """The describing function and force laws (:class:`recepfl.nonlinear.GapDescribingFunction`)
        at the position of :attr:`dof` among the model's DOF labels ``dofs``."""
        from ..nonlinear import GapDescribingFunction

        return GapDescribingFunction(self.gap, self.k2, self.eps, dof_position(dofs, self.dof, "the nonlinear DOF"),
                                     label=self.dof)

    def describing_function(self, X, omega=1.0):
        """N(X, ω) = N_K(X) + N_C(X, ω) of eq (11) (dissipative friction sign), N/m."""
        return self.law([self.dof]).describing_function(X, omega)

    def __call__(self, x, v):
        """The force f_K(x) + f_C(x, ẋ) of eqs (7)–(8), N."""
        return self.law([self.dof])(x, v)

    @classmethod
    def from_law(cls, law) -> "GapFriction":
        """From a :class:`recepfl.nonlinear.GapDescribingFunction` (its ``label`` is the DOF number)."""
        return cls(int(law.label), law.gap, law.k2, law.eps)

    @classmethod
    def from_toml(cls, path) -> "GapFriction":
        """The ``[nonlinearity]`` table of a rig TOML file (``pipelines/gap_rig.toml``)."""
        from ..nonlinear import nonlinearity_from_settings
        from ..tomlfile import read_table

        return cls.from_law(nonlinearity_from_settings(read_table(path, "nonlinearity"), where=str(path)))


class Sweep(StageResult):
    """Receptances of the nonlinear system over amplitude, H_nl(X, iω) of eq (13): sweep.h5.

    Attributes
    ----------
    H : (A, F, n, n) ndarray
        H_nl, m/N; axes :data:`H_AXES` (amplitude, frequency, output DOF, input DOF), checked
        against the lengths of :attr:`amplitude`, :attr:`freq` and :attr:`dofs`.
    amplitude : (A,) ndarray
        Displacement amplitudes X at the nonlinear DOF, m.
    freq : (F,) ndarray
        Hz.
    dofs : (n,) ndarray of int
    nonlinearity : GapFriction
    modal : ModalFit
        The linear model the sweep was computed from (its copy of ``/modal``).

    Made by :func:`recepfl.sweep` (an example there).
    """

    KIND = "sweep"
    H_AXES = H_AXES

    def __init__(self, file, modal=None):
        super().__init__(file)
        self._modal = modal

    amplitude = property(lambda self: self.file["sweep/amplitude"])
    freq = property(lambda self: self.file["sweep/freq"])
    dofs = property(lambda self: self.file["modal/dofs"].astype(int))

    @property
    def H(self) -> np.ndarray:
        H = self.file["sweep/H"]
        expected = (self.amplitude.size, self.freq.size, self.dofs.size, self.dofs.size)
        if H.shape != expected:
            from ..errors import ContractError

            raise ContractError(f"{self.file.path}: /sweep/H has shape {H.shape}, expected {expected} {H_AXES}")
        return H

    @property
    def nonlinearity(self) -> GapFriction:
        from ..nonlinear import nonlinearity_from_settings

        attrs = self.attrs
        return GapFriction.from_law(nonlinearity_from_settings(attrs, dof=attrs.get("nl_dof"), dofs=self.dofs,
                                                               where=f"{self.file.path}: /sweep attributes"))

    @property
    def modal(self):
        from .modal import ModalFit

        if self._modal is None:
            data = {k: v for k, v in self.file.datasets.items() if k.startswith("modal/")}
            groups = {g: a for g, a in self.file._groups.items() if g.startswith("modal")}
            self._modal = ModalFit(in_memory("modal", data, groups, where=str(self.file.path)))
        return self._modal

    @property
    def stepped_sine(self):
        """The time-domain check of the describing function (:class:`recepfl.steppedsine.SteppedSineResult`:
        stepped sine against H_nl at the nonlinear resonance), or None when the sweep ran without it."""
        from ..steppedsine import stored_check

        return stored_check(self.file) if "sweep/stepped_sine/H" in self.file else None

    def entry(self, out_dof: int, in_dof: int) -> np.ndarray:
        """H_nl,{out,in}(X, f) (A, F) by DOF numbers."""
        return self.H[:, :, dof_position(self.dofs, out_dof), dof_position(self.dofs, in_dof)]

    def __repr__(self) -> str:
        X, f = self.amplitude, self.freq
        return (f"Sweep: H_nl ({X.size} amplitudes {X.min():.3g}–{X.max():.3g} m × {f.size} lines "
                f"{f.min():g}–{f.max():g} Hz, DOFs {self.dofs.tolist()}), {self.nonlinearity!r}"
                + (", with a stepped-sine check" if "sweep/stepped_sine/H" in self.file else ""))

    def plot(self, ax=None, entry=None) -> list:
        """The report's Figure 7 panel of one entry: |H_nl| over frequency, one curve per amplitude
        (at most ten, coloured by log X); default entry the nonlinear DOF's driving point.

        Returns
        -------
        list of matplotlib Line2D
        """
        from ..report.figures_nonlinear import figure_sweep

        d = self.nonlinearity.dof
        out, inp = entry or (d, d)
        spec = figure_sweep(self._study())
        return draw_spec_panel(spec, panel_index(spec, entry_name("H", out, inp)), ax)


#: k2 outside this range × the fitted stiffness k_dd at the nonlinear DOF is taken as a unit slip
K2_PLAUSIBLE = (1e-3, 1e3)


#: m: a larger gap is taken for a unit slip (35 for 35 µm or 35 mm) and warned of; the reference
#: rig's is 35 µm, and a hammer or shaker test moves a structure by micrometres to millimetres
GAP_PLAUSIBLE = 0.1


def _warn_implausible(modal, nonlinearity: GapFriction, X) -> None:
    """One-line warnings (:func:`warnings.warn`) for settings that give a valid but likely unmeant
    sweep: no amplitude reaching the gap (H_nl = H_L everywhere: a gap in mm given as m?) and a
    setting spring k2 orders of magnitude off the fitted stiffness at its DOF (N/mm for N/m?)."""
    import warnings

    from ..errors import RecepflWarning

    if nonlinearity.gap > GAP_PLAUSIBLE:   # the default amplitudes scale with the gap: they reach it anyway
        warnings.warn(f"gap {nonlinearity.gap:.4g} m is more than {GAP_PLAUSIBLE:g} m, a clearance no vibration test "
                      f"closes (amplitudes {np.min(X):.3g}–{np.max(X):.3g} m): is it in mm or µm? The gap is in metres",
                      RecepflWarning, stacklevel=3)
    if np.max(X) <= nonlinearity.gap:
        warnings.warn(f"no amplitude reaches the gap (largest X {np.max(X):.3g} m ≤ gap {nonlinearity.gap:.3g} m): "
                      "H_nl is the linear receptance at every amplitude; check the gap and the amplitudes (m)",
                      RecepflWarning, stacklevel=3)
    stiffness = modal.dynamic_stiffness
    if stiffness is None or nonlinearity.k2 <= 0:
        return
    index = dof_position(modal.dofs, nonlinearity.dof, "the nonlinear DOF")
    k_dd = abs(float(stiffness[2][index, index]))
    ratio = nonlinearity.k2 / k_dd if k_dd > 0 else np.inf
    if not K2_PLAUSIBLE[0] <= ratio <= K2_PLAUSIBLE[1]:
        warnings.warn(f"k2 = {nonlinearity.k2:.4g} N/m is {ratio:.3g} × the fitted stiffness k{nonlinearity.dof}"
                      f"{nonlinearity.dof} = {k_dd:.4g} N/m at the nonlinear DOF: check its unit (N/m)", RecepflWarning,
                      stacklevel=3)


def _warn_outside_band(band, freq) -> None:
    """A one-line warning when a chosen frequency grid (``sweep --freq``) reaches outside the band the
    modal model was fitted in: H_nl there is eq (2) extrapolated, checked against no measurement
    (``--freq 100:200:50`` on a 3–25 Hz fit was swept without a word)."""
    import warnings

    from ..errors import RecepflWarning

    if band is None or freq.size == 0:
        return
    outside = int(np.count_nonzero((freq < band[0]) | (freq > band[1])))
    if outside:
        warnings.warn(f"{outside} of {freq.size} lines of the frequency grid {freq.min():g}–{freq.max():g} Hz lie "
                      f"outside the fitted band {band[0]:g}–{band[1]:g} Hz: H_nl there is the modal model "
                      "extrapolated (zerodyn judges only the lines within the band)", RecepflWarning, stacklevel=4)


def _contents(modal, nonlinearity: GapFriction, amplitudes=None, freq=None, stepped_sine=None,
              stepped_sine_amplitudes=None, progress=None, streamed=False) -> tuple[dict, dict]:
    """The datasets and group attributes of sweep.h5, H_nl as :class:`recepfl.store.Blocks`
    (computed block by block when written or materialised); arguments of :func:`sweep`."""
    from .. import store
    from ..errors import DataError
    from ..limits import check_memory
    from ..nonlinear import BLOCK_BYTES, check_amplitudes, default_amplitudes, nonlinear_receptance_blocks
    from .modal import ModalFit

    if not isinstance(modal, ModalFit):
        raise TypeError(f"sweep() takes a ModalFit (recepfl.fit), not {type(modal).__name__}")
    if not isinstance(nonlinearity, GapFriction):
        raise TypeError(f"sweep() takes a GapFriction, not {type(nonlinearity).__name__}")
    from ..modal import require_controller_data

    require_controller_data(modal.file, "sweep")     # a poles-only or non-passive fit: no H_L to update
    model = modal.model
    law = nonlinearity.law(modal.dofs)
    X = check_amplitudes(amplitudes, "amplitudes") if amplitudes is not None else default_amplitudes(law.gap)
    _warn_implausible(modal, nonlinearity, X)
    if freq is not None:
        _warn_outside_band(modal.band, np.asarray(freq, float))
    freq = np.asarray(modal.file["modal/freq"] if freq is None else freq, float)
    n = modal.dofs.size
    # streamed: two blocks of amplitudes (one written while the next is computed, and their
    # describing function) and the model's receptance; in memory: the output besides
    block = min(X.size * freq.size * n * n * 16, max(BLOCK_BYTES, freq.size * n * n * 16))
    need = 2.2 * block + 3 * freq.size * n * n * 16 + (0 if streamed else X.size * freq.size * n * n * 16)
    check_memory(f"sweep of {X.size} amplitudes × {freq.size} lines × {n}² DOFs", need,
                 "the number of amplitudes or frequency lines (--amplitudes, --freq)")
    if progress:
        progress(f"sweep: {X.size} amplitudes × {freq.size} lines, nonlinearity at DOF {nonlinearity.dof}")
    datasets = {k: v for k, v in modal.file.datasets.items() if k.startswith("modal/")}
    shape = (X.size, freq.size, modal.dofs.size, modal.dofs.size)
    H = store.Blocks(shape, complex, nonlinear_receptance_blocks(model, freq, law, X), buffers=2)
    datasets.update({"sweep/amplitude": X, "sweep/freq": freq, "sweep/H": H,
                     "sweep/describing_function": law.describing_function(X, 1.0)})
    attrs = {"sweep": {"nl_dof": nonlinearity.dof, "k2": law.k2, "eps": law.eps, "gap": law.gap,
                       "friction_sign": "dissipative: N = N_K + i (2 eps k2 / pi)(1 - g/X)^2 (paper eqs 9, 12: -i)"}}
    for group in ("modal", "modal/dynamic_stiffness"):
        if modal.file.group_attrs(group):
            attrs[group] = modal.file.group_attrs(group)
    if stepped_sine is not None:
        from ..rig import Rig, load_rig
        from ..steppedsine import check_describing_function

        rig = stepped_sine if isinstance(stepped_sine, Rig) else load_rig(stepped_sine)
        where, n = rig.path or stepped_sine, modal.dofs.size
        if rig.n != n:
            raise DataError(f"{where}: the rig has {rig.n} DOFs, the modal model {n}")
        if modal.dofs.tolist() != list(range(1, n + 1)):
            raise DataError(f"{where}: the rig's DOFs are 1..{rig.n}, the modal model's {modal.dofs.tolist()}: "
                            "the stepped-sine check needs a model of the rig's own DOFs")
        points = None if stepped_sine_amplitudes is None else check_amplitudes(stepped_sine_amplitudes,
                                                                               "stepped-sine amplitudes")
        check = check_describing_function(rig.M, rig.C, rig.K, model, law, points, progress=progress)
        for key in ("amplitude", "freq", "force", "H", "H_df", "magnitude_error", "sticks"):
            datasets[f"sweep/stepped_sine/{key}"] = getattr(check, key)
        attrs["sweep/stepped_sine"] = {"force_dof": check.force_label, "rig": str(where)}
    return datasets, attrs


def sweep(modal, nonlinearity: GapFriction, amplitudes=None, freq=None, stepped_sine=None,
          stepped_sine_amplitudes=None, progress=None) -> Sweep:
    """H_nl(X, iω) of eqs (5)–(13) from a modal model and the gap nonlinearity (``recepfl sweep``).

    Parameters
    ----------
    modal : ModalFit
    nonlinearity : GapFriction
    amplitudes : array_like, optional
        X, m; default 200 points 0.2 g–20 g, dense above g.
    freq : array_like, optional
        Hz; default the modal file's grid.
    stepped_sine : str, path or recepfl.rig.Rig, optional
        A rig (TOML file) to check the describing function on in time: an amplitude-controlled
        stepped sine at the DF resonance of the nonlinear mode, stored in ``/sweep/stepped_sine``.
    stepped_sine_amplitudes : array_like, optional
        X of that check, m; default 1.5 g, 3 g, 8 g.

    Returns
    -------
    Sweep

    Examples
    --------
    >>> import recepfl
    >>> modal = recepfl.fit(recepfl.read_frf("sample_data/frf_bin.uff"), band=(3, 25), modes=3)
    >>> sw = recepfl.sweep(modal, recepfl.GapFriction(dof=3, gap=35e-6, k2=1722.6, eps=0.3954),
    ...                    amplitudes=[20e-6, 70e-6, 1e-3])
    >>> sw
    Sweep: H_nl (3 amplitudes 2e-05–0.001 m × 705 lines 3–25 Hz, DOFs [1, 2, 3]), GapFriction(dof=3, gap=3.5e-05, k2=1722.6, eps=0.3954)
    """
    datasets, attrs = _contents(modal, nonlinearity, amplitudes, freq, stepped_sine, stepped_sine_amplitudes,
                                progress)
    H = np.empty(datasets["sweep/H"].shape, dtype=complex)
    for index, block in datasets["sweep/H"].blocks:
        H[index] = block
    datasets["sweep/H"] = H
    return Sweep(in_memory("sweep", datasets, attrs), modal=modal)


def write_sweep(path, modal, nonlinearity: GapFriction, amplitudes=None, freq=None, stepped_sine=None,
                stepped_sine_amplitudes=None, progress=None, inputs=(), command=None) -> dict:
    """:func:`sweep` streamed to the file ``path``: H_nl computed and written in blocks of
    amplitudes (64 MiB each, :func:`recepfl.nonlinear.nonlinear_receptance_blocks`), never
    held whole — a sweep larger than memory runs in two blocks (one stored while the next is
    computed) and the model's receptance.
    What ``recepfl sweep`` does.

    Returns
    -------
    dict of the datasets written except ``sweep/H`` (amplitude, freq, the stepped-sine check …)
    """
    from .. import store

    import shutil
    from pathlib import Path

    from ..limits import LimitError

    datasets, attrs = _contents(modal, nonlinearity, amplitudes, freq, stepped_sine, stepped_sine_amplitudes,
                                progress, streamed=True)
    size = int(np.prod(datasets["sweep/H"].shape)) * 16
    folder = Path(path).parent if str(Path(path).parent) else Path(".")
    free = shutil.disk_usage(folder).free if folder.is_dir() else None
    if free is not None and size > 0.9 * free:
        raise LimitError(f"{path}: the sweep's H_nl takes {size / 1e9:.3g} GB, more than the {free / 1e9:.3g} GB "
                         f"free in {folder}; reduce the number of amplitudes or frequency lines "
                         "(--amplitudes, --freq) or write elsewhere")
    store.write(path, "sweep", datasets, group_attrs=attrs, inputs=inputs,
                command=command or "recepfl (python API) write_sweep")
    return {k: v for k, v in datasets.items() if k != "sweep/H"}
