"""Passivity of the driving points of a modal fit (issue 9, DESIGN.md "Trust before convenience").

At a driving point q (response and force at the same DOF and direction) a passive structure
has Im H_qq(iω) < 0 around every resonance (receptance): the input power ½ ω Im(−H)|F|² is
positive. In eq (2) with R_j = ψ_j ψ_jᵀ / a_j, the driving-point residue of a lightly damped
mode is R_qq,j ≈ ψ_qj² / (2i m_j ω_dj): Im R_qq,j < 0 with a positive modal mass m_j. So the
fitted residues give the check, line-free (the measured lines of a lightly damped mode may
miss its half-power band):

    modal mass  m_j = −1 / (2 ω_dj Im R_qq,j)   (per unit ψ_qj², > 0 when passive)

* every mode negative at a driving point — the force (or response) sign is inverted, as with
  a charge amplifier that inverts: refuse, and say ``recepfl import --flip-force``;
* some modes negative — the "driving point" is not collocated (hammer and sensor at different
  points or faces), or those modes are not fitted well: modes can still be given, but no
  controller data (dynamic stiffness) is written.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: a driving point whose negative modes carry this share of its response is taken as inverted
INVERTED_SHARE = 0.75
#: a mode whose driving-point peak is below this share of the strongest one there is not judged
SEEN = 0.02


@dataclass
class DrivingPointCheck:
    """Result of :func:`check_driving_points`.

    Attributes
    ----------
    dofs : DOF numbers of the measured driving points
    modal_mass : (n_dp, P) m_j per unit ψ², NaN where a mode is not seen at that point
    inverted : DOF numbers whose response is dominated by negative modal masses (polarity)
    not_passive : {dof: [f_n of the negative modes]} for the others
    """

    dofs: list
    modal_mass: np.ndarray
    inverted: list
    not_passive: dict

    @property
    def passive(self) -> bool:
        return not self.inverted and not self.not_passive


def check_driving_points(poles, residues, out_dofs, in_dofs) -> DrivingPointCheck:
    """Modal masses of the fitted poles at every measured driving point.

    Parameters
    ----------
    poles : (P,) complex, rad/s
    residues : (P, n_out, n_in) complex, receptance residues of the measured FRFs
    out_dofs, in_dofs : DOF numbers
    """
    poles = np.asarray(poles, dtype=complex)
    residues = np.asarray(residues, dtype=complex)
    out_dofs = [int(d) for d in out_dofs]
    in_dofs = [int(d) for d in in_dofs]
    dofs = [d for d in out_dofs if d in in_dofs]
    P = poles.size
    mass = np.full((len(dofs), P), np.nan)
    inverted, not_passive = [], {}
    fn = np.abs(poles) / (2 * np.pi)
    for k, d in enumerate(dofs):  # loop over driving points (a few), each vectorised over modes
        r = residues[:, out_dofs.index(d), in_dofs.index(d)]
        # peak height |R| / σ of each mode at the driving point: its share of the response
        height = np.abs(r) / np.maximum(-poles.real, np.finfo(float).tiny)
        # a mode whose ψ_q²/m_j = 2 ω_d |R_qq| is below SEEN of the largest (a node there) cannot be
        # judged at this point; the peak height, ∝ 1/(ζ ω²) besides, left out the upper modes of the
        # real free beam of shared/real_frf (460 and 958 Hz, as negative as 142 Hz: every
        # antisymmetric mode, the hammer at the sensor's mirror point) and named 142 Hz alone
        shape = np.abs(r) * np.abs(poles.imag)
        seen = shape >= SEEN * max(shape.max(), np.finfo(float).tiny)
        with np.errstate(divide="ignore", invalid="ignore"):
            mass[k] = np.where(seen, -1.0 / (2 * poles.imag * r.imag), np.nan)
        negative = seen & (mass[k] < 0)
        if not negative.any():
            continue
        if height[negative].sum() >= INVERTED_SHARE * height[seen].sum():
            inverted.append(d)
        else:
            not_passive[d] = [float(f) for f in fn[negative]]
    return DrivingPointCheck(dofs=dofs, modal_mass=mass, inverted=inverted, not_passive=not_passive)


def polarity_message(check: DrivingPointCheck, where: str = "") -> str:
    """One line for an inverted driving point: cause and fix."""
    points = ", ".join(f"H{d},{d}" for d in check.inverted)
    return (f"{where}the driving point {points} is not passive (Im H > 0 at its resonances, negative modal masses): "
            "the force or response sign is inverted (a charge amplifier?), or the file names the wrong quantity "
            "(accelerance read as receptance has the opposite sign); check the quantity, else re-import with "
            f"--flip-force (or --flip-force-at {','.join(map(str, check.inverted))})")


def not_passive_message(check: DrivingPointCheck) -> str:
    """One line for driving points with some negative modal masses (no controller data)."""
    parts = [f"H{d},{d} at {', '.join(f'{f:.4g}' for f in fs)} Hz" for d, fs in check.not_passive.items()]
    return ("negative modal mass (Im H > 0) at " + "; ".join(parts) + ": sensor and hammer not collocated, or "
            "those modes poorly fitted; no dynamic stiffness written (modes only)")


#: an FRF whose residues lie this far (degrees) from the ±90° of a receptance in every mode it shows
QUANTITY_PHASE = 60.0


def quantity_mismatch(poles, residues) -> tuple[np.ndarray, np.ndarray]:
    """FRFs whose residues are about 90° off those of a receptance in every mode: of another quantity.

    A receptance residue of a mode of light or proportional damping, R = ψ ψᵀ / (2i m ω_d), is
    imaginary (±90°; the sign is the shape's). An FRF of one power of iω more or less than its
    record says (a velocity stored as acceleration, a mobility as accelerance) was converted with
    the wrong power: its residues are multiplied by λ^{±1} ≈ ±iω_d, turned by 90° — real. A
    record of the right quantity stays within a few degrees (the real beam: 5°; the five hammer
    hits: 21°; complex modes of weak entries more, but not in every mode).

    Parameters
    ----------
    poles : (P,) complex;  residues : (P, K) complex receptance residues of K FRFs

    Returns
    -------
    (indices, deviation) : the FRFs (into K) off by more than ``QUANTITY_PHASE`` in every one of at
    least two modes they show (peak |R|/σ ≥ 10 % of their strongest), and each one's median deviation
    in degrees.
    """
    poles = np.asarray(poles, dtype=complex)
    residues = np.asarray(residues, dtype=complex).reshape(poles.size, -1)
    height = np.abs(residues) / np.maximum(-poles.real, np.finfo(float).tiny)[:, None]      # (P, K)
    seen = height >= 0.1 * np.maximum(height.max(axis=0, keepdims=True), np.finfo(float).tiny)
    deviation = np.abs((np.degrees(np.angle(residues / 1j)) + 90.0) % 180.0 - 90.0)        # 0 for ±90°
    off = np.all((deviation > QUANTITY_PHASE) | ~seen, axis=0) & (seen.sum(axis=0) >= 2)
    indices = np.flatnonzero(off)
    median = np.array([np.median(deviation[seen[:, k], k]) for k in indices])
    return indices, median
