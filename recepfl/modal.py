"""The modal model of eq (2): poles, residues, synthesis.

Conventions (DESIGN.md, contract): poles λ_j in rad/s with Im λ_j > 0, residue matrices R_j
(n, n) complex, and

    H(s) = Σ_j R_j / (s − λ_j) + R_j* / (s − λ_j*),     R_j = ψ_j ψ_jᵀ / a_j      (eq 2)

with λ_j = −ζ_j ω_j + i ω_j √(1 − ζ_j²).

Fitting measured FRFs (rational fraction polynomials, stabilisation) lives in
:mod:`recepfl.rfp`; this module holds what every stage needs of a modal model.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class ModalModel:
    """Poles and residues of eq (2) on a set of DOFs.

    Attributes
    ----------
    poles : (P,) complex, rad/s, Im > 0
    residues : (P, n, n) complex, m/N·rad/s
    dofs : (n,) int, DOF numbers from 1
    lower, upper : (n, n) complex or None, residual terms: ``lower/s²`` (mass line) and
        ``upper`` (constant, stiffness line) added to eq (2) when the band does not contain
        every mode.
    """

    poles: np.ndarray
    residues: np.ndarray
    dofs: np.ndarray
    lower: np.ndarray | None = None
    upper: np.ndarray | None = None
    meta: dict = field(default_factory=dict)

    @property
    def fn(self) -> np.ndarray:
        return natural_frequency_damping(self.poles)[0]

    @property
    def zeta(self) -> np.ndarray:
        return natural_frequency_damping(self.poles)[1]

    def receptance(self, freq) -> np.ndarray:
        """Synthesised receptance (F, n, n) on ``freq`` (Hz), eq (2)."""
        return synthesise(self.poles, self.residues, freq=freq, lower=self.lower, upper=self.upper)

    def receptance_s(self, s) -> np.ndarray:
        """Eq (2) at arbitrary Laplace points ``s`` (F,): (F, n, n)."""
        return synthesise(self.poles, self.residues, s=s, lower=self.lower, upper=self.upper)


def natural_frequency_damping(poles) -> tuple[np.ndarray, np.ndarray]:
    """f_n (Hz) and ζ of poles λ = −ζω + iω√(1−ζ²)."""
    poles = np.asarray(poles, dtype=complex)
    omega = np.abs(poles)
    with np.errstate(invalid="ignore", divide="ignore"):
        zeta = -poles.real / omega
    return omega / (2 * np.pi), zeta


def poles_from_fn_zeta(fn, zeta) -> np.ndarray:
    """λ = −ζω_n + iω_n√(1−ζ²), ω_n = 2π f_n."""
    omega = 2 * np.pi * np.asarray(fn, dtype=float)
    zeta = np.asarray(zeta, dtype=float)
    return -zeta * omega + 1j * omega * np.sqrt(1 - zeta**2)


def synthesise(poles, residues, *, freq=None, s=None, lower=None, upper=None) -> np.ndarray:
    """Modal synthesis of eq (2), vectorised over frequency lines.

    Parameters
    ----------
    poles : (P,) complex, rad/s
    residues : (P, n, n) complex
    freq : (F,) Hz — evaluates at s = i2πf; or
    s : (F,) complex Laplace points
    lower : (n, n), lower residual: adds ``lower / s²`` (``−lower/ω²`` on the iω axis)
    upper : (n, n), upper residual: adds a constant

    Returns
    -------
    H : (F, n, n) complex, receptance in m/N
    """
    if (freq is None) == (s is None):
        raise ValueError("give exactly one of freq and s")
    if s is None:
        s = 2j * np.pi * np.asarray(freq, dtype=float)
    s = np.atleast_1d(np.asarray(s, dtype=complex))
    poles = np.asarray(poles, dtype=complex)
    residues = np.asarray(residues, dtype=complex)
    # (F, P) partial fractions, then one contraction over P for both conjugate halves
    direct = 1.0 / (s[:, None] - poles[None, :])
    mirror = 1.0 / (s[:, None] - poles.conj()[None, :])
    H = np.einsum("fp,pij->fij", direct, residues) + np.einsum("fp,pij->fij", mirror, residues.conj())
    if lower is not None:
        H = H + np.asarray(lower)[None] / s[:, None, None] ** 2
    if upper is not None:
        H = H + np.asarray(upper)[None]
    return H


def modal_from_mck(M, C, K, dofs=None) -> ModalModel:
    """Exact modal model of M q̈ + C q̇ + K q = f (any damping, not only proportional).

    State-space form x = [q; q̇], A = [[0, I], [−M⁻¹K, −M⁻¹C]], B = [0; M⁻¹], output [I 0]:
    with A = V Λ V⁻¹ the receptance is Σ_k (C v_k)(w_k B)/(s − λ_k), so R_k = (C v_k)(w_k B),
    the eq (2) residues. The poles with Im > 0 are kept (an underdamped model is assumed).

    Returns
    -------
    ModalModel with poles sorted by natural frequency.
    """
    M = np.asarray(M, dtype=float)
    C = np.asarray(C, dtype=float)
    K = np.asarray(K, dtype=float)
    n = M.shape[0]
    Minv = np.linalg.inv(M)
    A = np.block([[np.zeros((n, n)), np.eye(n)], [-Minv @ K, -Minv @ C]])
    lam, V = np.linalg.eig(A)
    W = np.linalg.inv(V)
    keep = lam.imag > 0
    if keep.sum() != n:
        raise ValueError("modal_from_mck expects an underdamped model (n complex pole pairs)")
    lam, V, W = lam[keep], V[:, keep], W[keep, :]
    order = np.argsort(np.abs(lam))
    lam, V, W = lam[order], V[:, order], W[order, :]
    out = V[:n, :]                # (n, P): C v_k
    inp = W[:, n:] @ Minv         # (P, n): w_k B
    residues = np.einsum("ip,pj->pij", out, inp)
    dofs = np.arange(1, n + 1) if dofs is None else np.asarray(dofs)
    return ModalModel(poles=lam, residues=residues, dofs=dofs)


def fit_dynamic_stiffness(freq, H, band=None, rows=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Least-squares fit of each inverse-receptance entry as m s² + c s + k (DESIGN.md point 7, Fig. 6).

    The dynamic stiffness Z(iω) = H(iω)⁻¹ is formed on every line (one batched inverse), and
    for each entry Re Z = k − ω² m and Im Z = ω c are fitted over the band. For an exact
    receptance of M, C, K this returns M, C, K.

    Parameters
    ----------
    freq : (F,) Hz
    H : (F, n, n) complex receptance, m/N
    band : (fmin, fmax) Hz, default the whole grid
    rows : DOF indices (from 0) whose rows are fitted; default all

    Returns
    -------
    m, c, k : (n, n) each (rows not fitted are NaN)
    """
    freq = np.asarray(freq, dtype=float)
    H = np.asarray(H, dtype=complex)
    if band is not None:
        sel = (freq >= band[0]) & (freq <= band[1])
        freq, H = freq[sel], H[sel]
    sel = freq > 0
    freq, H = freq[sel], H[sel]
    if freq.size < 3:
        from .errors import FitError

        raise FitError("the dynamic-stiffness fit needs at least 3 frequency lines above 0 Hz in the band")
    n = H.shape[1]
    Z = np.linalg.inv(H)
    omega = 2 * np.pi * freq
    # Re Z = k·1 + m·(−ω²): one real least-squares problem for all entries at once
    design = np.column_stack([np.ones_like(omega), -omega**2])
    coef, *_ = np.linalg.lstsq(design, Z.real.reshape(freq.size, -1), rcond=None)
    k = coef[0].reshape(n, n)
    m = coef[1].reshape(n, n)
    c = (omega @ Z.imag.reshape(freq.size, -1) / (omega @ omega)).reshape(n, n)
    if rows is not None:
        mask = np.ones(n, bool)
        mask[list(rows)] = False
        for a in (m, c, k):
            a[mask] = np.nan
    return m, c, k


def to_datasets(model: ModalModel, freq, dynamic_stiffness=None) -> dict[str, np.ndarray]:
    """The ``/modal`` datasets of the contract for ``store.write(path, "modal", …)``.

    ``dynamic_stiffness`` is ``(m, c, k)`` (n, n) each, or None; its band goes in the group
    attributes (``{"modal/dynamic_stiffness": {"band": [fmin, fmax]}}``) written by the caller.
    """
    fn, zeta = natural_frequency_damping(model.poles)
    data = {
        "modal/poles": np.asarray(model.poles, complex),
        "modal/fn": fn,
        "modal/zeta": zeta,
        "modal/dofs": np.asarray(model.dofs, dtype=np.int64),
        "modal/freq": np.asarray(freq, dtype=float),
    }
    if model.residues is not None:      # None: a poles-only fit (no driving point measured)
        data["modal/residues"] = np.asarray(model.residues, complex)
    if model.lower is not None:
        data["modal/lower_residual"] = np.asarray(model.lower, complex)
    if model.upper is not None:
        data["modal/upper_residual"] = np.asarray(model.upper, complex)
    if dynamic_stiffness is not None:
        for name, value in zip("mck", dynamic_stiffness):
            data[f"modal/dynamic_stiffness/{name}"] = np.asarray(value, dtype=float)
    return data


def require_controller_data(stored, command: str) -> None:
    """Refuse, in one line, a modal.h5 whose fit wrote no controller data (``controller_ready`` false).

    Files of a poles-only fit (no driving point), of a non-passive driving point or of fewer modes
    than DOFs carry no dynamic stiffness; ``sweep`` and ``simulate`` need it (issue 9).
    """
    attrs = stored.group_attrs("modal")
    if "controller_ready" in attrs and not bool(attrs["controller_ready"]):
        from .errors import DataError

        note = str(attrs.get("controller_note", "")) or "no dynamic stiffness"
        raise DataError(f"{getattr(stored, 'path', 'modal.h5')}: no controller data in this fit ({note}); "
                        f"{command} needs a fit with a passive driving point and as many modes as DOFs")


def from_stored(stored) -> ModalModel:
    """A :class:`ModalModel` from a read ``modal`` (or ``sweep``) contract file.

    A poles-only file (no ``/modal/residues``: no driving point was measured) is refused in one line.
    """
    if "modal/residues" not in stored:
        from .errors import DataError

        note = ""
        try:
            note = str(stored.group_attrs("modal").get("controller_note", ""))
        except Exception:  # noqa: BLE001 — an attribute-less file just gets the plain message
            note = ""
        raise DataError(f"{getattr(stored, 'path', 'modal.h5')}: holds poles and mode data only, no residue matrices "
                        f"({note or 'no driving point measured'}): fit FRFs that include a driving point")
    return ModalModel(
        poles=np.asarray(stored["modal/poles"], complex),
        residues=np.asarray(stored["modal/residues"], complex),
        dofs=np.asarray(stored["modal/dofs"]).astype(int),
        lower=stored.get("modal/lower_residual"),
        upper=stored.get("modal/upper_residual"),
    )
